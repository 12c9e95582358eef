"""The estimate's covariance in the parameter file, in a form ROS 2 loads.

``calibration.covariance.names`` (string array) and ``calibration.covariance.values``
(double array: the lower triangle, row-major, ``n (n + 1) / 2`` values) hold the
joint covariance of the identified plant parameters. ``calibrate`` writes it, and
every reader of the file draws from it (``calib validate FILE`` as ``calibrate``
does), so one file is validated one way (issue 17 item 2). Parameters with a std but
no covariance entry (a measured backlash, a file from before this key) enter with
their variance alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.model.params import ParameterFile, PlantParams

_PLANT = set(PlantParams().as_dict())


def pack(cov: np.ndarray, names: Sequence[str]) -> dict[str, list]:
    """``{"names", "values"}`` of ``cov`` (lower triangle, row-major)."""
    cov = np.asarray(cov, dtype=float)
    rows, cols = np.tril_indices(len(names))
    return {"names": [str(n) for n in names], "values": [float(x) for x in cov[rows, cols]]}


def unpack(raw: Any) -> tuple[np.ndarray, list[str]]:
    """The matrix and names of a ``calibration.covariance`` entry.

    Raises:
        ValueError: one line naming the key: not the documented shape, an unknown or
            repeated name, a wrong count, a value that is not finite, or a
            non-positive variance.
    """
    if not isinstance(raw, dict) or set(raw) != {"names", "values"}:
        raise ValueError("calibration.covariance: must hold exactly 'names' and 'values'")
    names, values = raw["names"], raw["values"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError("calibration.covariance.names: must be a list of parameter names")
    bad = [n for n in names if n not in _PLANT]
    if bad or len(set(names)) != len(names):
        what = f"unknown parameter {bad[0]!r}" if bad else "a name appears twice"
        raise ValueError(f"calibration.covariance.names: {what}")
    n = len(names)
    if not isinstance(values, list) or len(values) != n * (n + 1) // 2:
        raise ValueError(f"calibration.covariance.values: must be {n * (n + 1) // 2} numbers "
                         f"(the lower triangle of {n} names, row-major)")  # fmt: skip
    try:
        v = np.array([float(x) for x in values], dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError("calibration.covariance.values: must be numbers") from None
    if not np.all(np.isfinite(v)):
        raise ValueError("calibration.covariance.values: must be finite")
    cov = np.zeros((n, n))
    cov[np.tril_indices(n)] = v
    cov = cov + np.tril(cov, -1).T
    if n and not np.all(np.diag(cov) > 0):
        raise ValueError("calibration.covariance.values: a variance is not > 0")
    return cov, list(names)


def file_covariance(pf: ParameterFile) -> tuple[np.ndarray | None, list[str]]:
    """The covariance a file's values are drawn from: its ``covariance``, else its std.

    Raises:
        ValueError: a malformed ``calibration.covariance`` (see :func:`unpack`).
    """
    cal = pf.calibration or {}
    cov, names = unpack(cal["covariance"]) if cal.get("covariance") is not None else (
        np.zeros((0, 0)), [])  # fmt: skip
    std = {n: float(s) for n, s in (cal.get("std") or {}).items()
           if s is not None and n in _PLANT and n not in names}  # fmt: skip
    extra = list(std)
    if not names and not extra:
        return None, []
    full = np.zeros((len(names) + len(extra),) * 2)
    full[: len(names), : len(names)] = cov
    for k, n in enumerate(extra, start=len(names)):
        full[k, k] = std[n] ** 2
    return full, names + extra

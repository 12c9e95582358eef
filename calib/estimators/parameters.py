"""Estimated parameters: one :class:`Parameter` record each, with its unit, bounds and
prior uncertainty (as mujoco.sysid keeps a record per parameter).

``PARAMETERS`` is the one table; ``ESTIMATED``, ``BOUNDS``, ``METHOD_BIAS``,
``MAX_REL_STD``, ``PRIOR_REL`` and ``EXCESS_OVER`` are views of it for the estimators.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from calib.model.params import PLANT_UNITS, ParameterFile


@dataclass(frozen=True)
class Parameter:
    """One estimated plant parameter (plant key ``name``, docs/data.md).

    Attributes:
        name: the plant key.
        unit: its SI unit (``-``: dimensionless), ``PLANT_UNITS`` of the key.
        lower, upper: its physical bounds, in ``unit``.
        method_bias: the estimate's systematic floor relative to the value
            (``METHOD_BIAS``, below).
        prior_rel: the relative prior std where the file gives none (``PRIOR_REL``).
        max_rel_std: the relative std above which it counts as not identified, where
            it is stricter than the estimator's own limit (``MAX_REL_STD``); None: the
            estimator's.
        value: its value in a given file (NaN in the table: no file).
        prior_std: its std before the data, in ``unit`` (NaN in the table).
        frozen: kept at ``value`` by the fit.
        fitted_as_excess_over: the parameter the fit carries this one above: it fits
            ``self - that`` (>= 0), so that mu_s >= mu_d holds by construction; None:
            fitted as itself.
    """

    name: str
    unit: str
    lower: float
    upper: float
    method_bias: float
    prior_rel: float = 0.20
    max_rel_std: float | None = None
    value: float = float("nan")
    prior_std: float = float("nan")
    frozen: bool = False
    fitted_as_excess_over: str | None = None

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.lower, self.upper)


#: systematic floor of the LS estimate (``method_bias``), relative to the value: the
#: method's own bias where the estimator's checks (quantization, timing) do not see it
#: (mean error over 50 seeds of the quantized calibration set, rounded up;
#: benchmarks/RESULTS.md, "Estimators"): the worm inertias -0.1 %. mu_d and the
#: dampings have none left over: the timing check covers them. epsilon from the
#: breakaway run-ups (calib/estimators/runup.py): +3.7 %, so 4 %. The other Stribeck
#: and link terms keep coarse floors for when they are identified.
#: Added in quadrature to the std, so that a bias the noise model cannot see is not
#: reported as a significant change.
#:
#: ``max_rel_std`` of the dampings: a damping enters the controller only as
#: ``C_T theta_dot``, a few % of the balance: a value known to 25 % (the estimator's
#: ``max_rel_std``) would replace the file's with noise. At 5 % an identified damping
#: is within 10 % at 2 std, the accuracy the mismatch matrix asks of it
#: (benchmarks/RESULTS.md, "Mismatch matrix").
#:
#: ``prior_rel``: a value never calibrated (Table 1, a datasheet) is known to about
#: 20 %; epsilon, the Stribeck speed, only to its order of magnitude (issue 13,
#: deliverable 3). Geometry (r_*, gamma) is known and fixed: not in the table.
def _record(name: str, lower: float, upper: float, **kw: Any) -> Parameter:
    return Parameter(name, PLANT_UNITS[name], lower, upper, **kw)  # the unit: one table


PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    _record("mu_s_alpha", 0.01, 0.6, method_bias=0.05, fitted_as_excess_over="mu_d_alpha"),
    _record("mu_s_beta", 0.01, 0.6, method_bias=0.05, fitted_as_excess_over="mu_d_beta"),
    _record("mu_d_alpha", 0.01, 0.6, method_bias=0.0),
    _record("mu_d_beta", 0.01, 0.6, method_bias=0.0),
    _record("epsilon", 1e-5, 0.02, method_bias=0.04, prior_rel=0.50),
    _record("J_theta", 0.0, 1.0, method_bias=0.10),
    _record("J_alpha", 0.0, 0.05, method_bias=0.001),
    _record("J_beta", 0.0, 0.05, method_bias=0.001),
    _record("C_theta", 0.0, 1.0, method_bias=0.15),
    _record("C_alpha", 0.0, 0.05, method_bias=0.0, max_rel_std=0.05),
    _record("C_beta", 0.0, 0.05, method_bias=0.0, max_rel_std=0.05),
)}  # fmt: skip

#: the plant keys the estimators may change
ESTIMATED: tuple[str, ...] = tuple(PARAMETERS)
BOUNDS: dict[str, tuple[float, float]] = {n: p.bounds for n, p in PARAMETERS.items()}
METHOD_BIAS: dict[str, float] = {n: p.method_bias for n, p in PARAMETERS.items()}
MAX_REL_STD: dict[str, float] = {
    n: p.max_rel_std for n, p in PARAMETERS.items() if p.max_rel_std is not None
}
PRIOR_REL: dict[str, float] = {n: p.prior_rel for n, p in PARAMETERS.items()}
#: parameter -> the one it is fitted in excess of (mu_s_alpha -> mu_d_alpha)
EXCESS_OVER: dict[str, str] = {
    n: p.fitted_as_excess_over for n, p in PARAMETERS.items() if p.fitted_as_excess_over
}


def prior_std(param_file: ParameterFile) -> dict[str, float]:
    """Std of each ``ESTIMATED`` plant parameter before the data (SI units of each).

    The file's ``calibration.std`` where it has a positive finite number, else
    ``PRIOR_REL`` of the value (20 %, 50 % for epsilon).
    """
    given = (param_file.calibration or {}).get("std") or {}
    out = {}
    for n in ESTIMATED:
        s = given.get(n) if isinstance(given, dict) else None
        ok = isinstance(s, int | float) and not isinstance(s, bool) and 0 < s < float("inf")
        out[n] = float(s) if ok else PRIOR_REL[n] * abs(float(getattr(param_file.plant, n)))
    return out


def parameters(param_file: ParameterFile, frozen: Iterable[str] = ()) -> dict[str, Parameter]:
    """The ``PARAMETERS`` records with the file's values and prior std (``prior_std``)."""
    std, held = prior_std(param_file), set(frozen)
    plant = param_file.plant
    return {
        n: dataclasses.replace(p, value=float(getattr(plant, n)), prior_std=s, frozen=n in held)
        for (n, p), s in zip(PARAMETERS.items(), std.values(), strict=True)
    }

"""The calibration record: everything a report draws, stored once, as JSON.

``calibrate`` / ``recalibrate`` (through :func:`calib.evidence.make_record`)
compute it where the data are; the history database keeps it with the job
(``History.save_record``); :func:`calib.report.report_of_record` draws it and
computes nothing. A report made later from the stored record is the same report.

Each section field holds JSON-ready numbers (lists, not arrays), or a string
that says why the section has no data, or None (no input for it). Series meant
for plotting are decimated to at most :data:`PLOT_POINTS` samples (:func:`thin`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

RECORD_VERSION = 1
PLOT_POINTS = 4000
#: plant keys taken from a test log (calib.measure), not estimated from motion
MEASURED = ("backlash", "end_float_compliance", "link_compliance")

#: a section's data: its numbers, or why it has none (str), or None (no input given)
SectionData = dict[str, Any] | str | None


class RecordInputError(ValueError):
    """Bad input to a record or a report (a file, a log, a database). One line, file first."""


def thin(n: int, most: int = PLOT_POINTS) -> NDArray[np.int64]:
    """At most ``most`` evenly spread indices of ``n`` samples (plots need no more)."""
    if n <= most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most).astype(np.int64))


def plain(x: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays unwrapped, NaN and inf as None."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return [plain(v) for v in x.tolist()]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    if x is None or isinstance(x, str):
        return x
    return str(x)


@dataclass
class Decision:
    """What the calibration decided per parameter, and its recorded validation."""

    std: dict[str, float]
    updated: list[str]
    reasons: dict[str, str]
    identified: list[str]
    validation: dict[str, Any] | None
    validation_source: str
    status: str | None = None
    message: str = ""
    #: the estimator's own fit figures ("ls" diagnostics), when a calibration made them
    estimator_fit: dict[str, Any] | None = None


@dataclass
class CalibrationRecord:
    """The stored results one report draws (see the module docstring).

    ``new_yaml`` / ``previous_yaml``: the parameter files as written (dump_params);
    ``inputs``: the files and digests the record was made from.
    Sections: ``torque`` (eq 7 fit), ``residuals``, ``replay``, ``data_gate``,
    ``friction`` (per-speed-bin points, the estimator's slow sliding, breakaway),
    ``ekf`` (trajectories), ``backlash``, ``static`` (measurements and loops),
    ``closed_loop`` (eq 21 simulations), ``history`` (the database as of the job).
    """

    new_yaml: str
    new_path: str | None
    previous_yaml: str | None
    previous_path: str | None
    decision: Decision
    inputs: dict[str, Any]
    single_worm: bool = False
    torque: SectionData = None
    residuals: SectionData = None
    replay: SectionData = None
    data_gate: SectionData = None
    friction: SectionData = None
    ekf: SectionData = None
    backlash: SectionData = None
    static: SectionData = None
    closed_loop: SectionData = None
    history: SectionData = None
    warnings: list[str] = field(default_factory=list)
    version: int = RECORD_VERSION

    def as_dict(self) -> dict[str, Any]:
        return plain(dataclasses.asdict(self))

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CalibrationRecord:
        if int(d.get("version", 0)) > RECORD_VERSION:
            raise RecordInputError(
                f"calibration record version {d.get('version')} is newer than this tool's "
                f"{RECORD_VERSION}; upgrade dualworm-calib"
            )
        d = dict(d)
        d["decision"] = Decision(**d["decision"])
        return cls(**d)

    @classmethod
    def from_json(cls, text: str) -> CalibrationRecord:
        return cls.from_dict(json.loads(text))

    def stored(self) -> CalibrationRecord:
        """This record as it reads back from its JSON form (what the history keeps)."""
        return CalibrationRecord.from_json(self.to_json())

"""What every section builder reads: the record and its parameter files, loaded."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calib import ParameterFile, params_from_yaml_dict
from calib.record import CalibrationRecord, Decision
from calib.report.model import Section, absent


def arr(x: Any) -> np.ndarray:
    """A stored series as a float array (None: NaN)."""
    return np.asarray(x, dtype=float)


def _pf(text: str, path: str | None) -> ParameterFile:
    return params_from_yaml_dict(Path(path or "<record>"), yaml.safe_load(text), node=None)


@dataclass
class View:
    """A record with its parameter files parsed (``new``, ``previous``) and its warnings."""

    rec: CalibrationRecord
    new: ParameterFile = field(init=False)
    previous: ParameterFile | None = field(init=False)
    warnings: list[str] = field(init=False)

    def __post_init__(self) -> None:
        r = self.rec
        self.new = _pf(r.new_yaml, r.new_path)
        self.previous = None if r.previous_yaml is None else _pf(r.previous_yaml, r.previous_path)
        self.warnings = list(r.warnings)

    @property
    def decision(self) -> Decision:
        return self.rec.decision

    @property
    def has_logs(self) -> bool:
        return bool(self.rec.inputs.get("logs_sha256"))

    def data(self, name: str, sid: str, no_input: str) -> dict[str, Any] | Section:
        """Section ``sid``'s stored data, or the section left out: ``no_input`` when its input
        was not given, the record's reason when it has one."""
        d = getattr(self.rec, name)
        if d is None:
            return absent(sid, no_input)
        if isinstance(d, str):
            return absent(sid, d)
        return d

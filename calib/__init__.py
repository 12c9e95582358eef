"""dualworm-calib: recalibration of a dual-worm robotic joint's controller parameters.

The library API (the CLI is a thin layer over it); names are imported on first use,
so ``import calib`` stays cheap:

- :func:`read_run` / :func:`write_run` -> :class:`Run`: a log in SI units.
- :func:`load_params` / :func:`save_params` -> :class:`ParameterFile` (its
  :class:`PlantParams`): the ROS 2 parameter file.
- :func:`estimate` -> :class:`Estimate`: friction, inertia and damping with std from
  runs (frozen; ``as_dict`` is the JSON); an estimator's learned attribute read
  before ``fit`` raises :class:`NotFittedError`; :class:`Parameter`: one estimated
  parameter's unit, bounds, prior std and frozen flag.
- :func:`calibrate` -> :class:`CalibrationResult`: estimate, validate, write a file.
- :func:`recalibrate` -> :class:`RecalibrationResult`: the scheduled job on a folder.
- :func:`validate` -> :class:`ValidationResult`: closed-loop validation of a file.
- :func:`simulate` -> :class:`SimResult`: the closed-loop rig.
- :func:`measure_backlash` -> :class:`BacklashResult`, :func:`measure_static` ->
  :class:`StaticResult`: the test-log measurements.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API: dict[str, str] = {
    "read_run": "calib.io",
    "write_run": "calib.io",
    "Run": "calib.io.run",
    "load_params": "calib.model.params",
    "save_params": "calib.model.params",
    "ParameterFile": "calib.model.params",
    "PlantParams": "calib.model.params",
    "estimate": "calib.estimators.api",
    "Estimate": "calib.estimators.result",
    "NotFittedError": "calib.estimators.fitted",
    "Parameter": "calib.estimators.parameters",
    "calibrate": "calib.jobs.calibrate",
    "CalibrationResult": "calib.jobs.calibrate",
    "recalibrate": "calib.jobs.recalibrate",
    "RecalibrationResult": "calib.jobs.recalibrate",
    "validate": "calib.validation.closed_loop",
    "ValidationResult": "calib.validation.closed_loop",
    "simulate": "calib.sim.simulate",
    "SimResult": "calib.sim.simulate",
    "measure_backlash": "calib.measure.backlash",
    "BacklashResult": "calib.measure.backlash",
    "measure_static": "calib.measure.static",
    "StaticResult": "calib.measure.static",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'calib' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

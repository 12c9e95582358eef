"""dualworm-calib: recalibration of a dual-worm robotic joint's controller parameters.

The library API. The CLI (``calib.cli``) and the report (``calib.report``) use only
these names (``tests/test_public_api.py``). Names are imported on first use, so
``import calib`` stays cheap. By stage, as the data flow (docs/architecture.md):

Logs:
    :func:`read_run` / :func:`write_run` -> :class:`Run`: a log in SI units;
    :func:`load_runs` -> :class:`Loaded`: several logs, bad ones skipped with the
    reason; :class:`Mapping` / :func:`with_time`: a mapping file (``--map``,
    ``--time``); :func:`summarize`: what a log holds (``calib inspect``);
    :class:`LogError`: a log or mapping that cannot be used.
Parameter file:
    :func:`load_params` / :func:`save_params` -> :class:`ParameterFile` (its
    :class:`PlantParams`): the ROS 2 parameter file; :func:`params_from_yaml_dict`:
    the same from a parsed YAML document; :func:`file_covariance`: its stored
    covariance; :data:`PLANT_KEYS`, :data:`PLANT_UNITS`; :class:`ParameterFileError`.
    :func:`mu_stribeck`: the friction law μ(v) (physics: ``calib.model.mechanics``).
Estimate:
    :func:`estimate` -> :class:`Estimate`: friction, inertia and damping with std
    from runs (frozen; ``as_dict`` is the JSON), by one of :data:`ESTIMATORS`; an
    estimator's learned attribute read before ``fit`` raises
    :class:`NotFittedError`; :class:`Parameter`: one estimated parameter's unit,
    bounds, prior std and frozen flag (all of them: :data:`PARAMETERS`, their names
    :data:`ESTIMATED`); :func:`prior_std`: a file's std before the data.
Calibrate:
    :func:`calibrate` -> :class:`CalibrationResult`: estimate, validate, write a file
    (:class:`CalibrationInputError`: bad input); :func:`recalibrate` ->
    :class:`RecalibrationResult`: the scheduled job on a folder.
Validate:
    :func:`validate` -> :class:`ValidationResult`: closed-loop validation of a file,
    against :data:`PAPER_ERROR`; :func:`data_gate` -> :class:`GateResult`: does the
    plant explain held-out logs (:func:`has_user`: a log with a user's torque;
    :data:`HOLDOUT`), :func:`with_gate` joins it to a validation; :func:`compare`
    -> :class:`FileComparison`: the gate's figures of several files;
    :func:`figures_text`: those figures as text lines.
Simulate:
    :func:`simulate` -> :class:`SimResult`: the closed-loop rig, set up by
    :class:`SimConfig`, driven by a profile (:func:`from_spec`: eq21, excite,
    const:TAU or a log to replay).
Measure:
    :func:`measure_backlash` -> :class:`BacklashResult` (:data:`WORMS`),
    :func:`measure_static` -> :class:`StaticResult` (:data:`DEFAULT_LEVER_M`): the
    test-log measurements.
History and fleet:
    :class:`History`: the jobs' database (:class:`HistoryError`; :func:`default_db`:
    its path beside a parameter file); :func:`rollback` -> :class:`RollbackResult`;
    :func:`load_manifest` / :func:`run_fleet` (:class:`JobOptions`) ->
    :class:`FleetResult`: every joint of a fleet (:class:`FleetError`).
Records and reports:
    :class:`CalibrationRecord`: everything a report draws (:class:`RecordInputError`),
    made by :func:`record_from_files`, :func:`record_of_calibration` or kept in the
    history (:func:`record_from_history`, :func:`read_history`);
    :func:`report_of_record` -> :class:`Report`, and :func:`build_report`,
    :func:`report_of_history`, :func:`write_calibration_report`; :func:`write_report`
    (:func:`format_of`) writes one (:class:`ReportInputError`);
    :func:`write_fleet_index`: a fleet's index page; :func:`gate_regimes`: the data
    gate's figures as a PNG.
Exit codes:
    ``EXIT_*``, every code of the ``calib`` commands (README, "Exit codes").
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API: dict[str, str] = {
    # logs
    "read_run": "calib.io",
    "write_run": "calib.io",
    "Run": "calib.io.run",
    "load_runs": "calib.io.load",
    "Loaded": "calib.io.load",
    "Mapping": "calib.io.mapping",
    "with_time": "calib.io.mapping",
    "summarize": "calib.io.summary",
    "LogError": "calib.io.errors",
    # parameter file and physics
    "load_params": "calib.model.params",
    "save_params": "calib.model.params",
    "params_from_yaml_dict": "calib.model.params",
    "ParameterFile": "calib.model.params",
    "PlantParams": "calib.model.params",
    "ParameterFileError": "calib.model.params",
    "PLANT_KEYS": "calib.model.params",
    "PLANT_UNITS": "calib.model.params",
    "file_covariance": "calib.model.covariance",
    "mu_stribeck": "calib.model.mechanics",
    # estimate
    "estimate": "calib.estimators.api",
    "ESTIMATORS": "calib.estimators.api",
    "JOB_ESTIMATOR": "calib.estimators.api",
    "Estimate": "calib.estimators.result",
    "NotFittedError": "calib.estimators.fitted",
    "Parameter": "calib.estimators.parameters",
    "PARAMETERS": "calib.estimators.parameters",
    "ESTIMATED": "calib.estimators.parameters",
    "prior_std": "calib.estimators.parameters",
    # calibrate
    "calibrate": "calib.jobs.calibrate",
    "CalibrationResult": "calib.jobs.calibrate",
    "CalibrationInputError": "calib.jobs.calibrate",
    "recalibrate": "calib.jobs.recalibrate",
    "RecalibrationResult": "calib.jobs.recalibrate",
    # validate
    "validate": "calib.validation.closed_loop",
    "ValidationResult": "calib.validation.closed_loop",
    "with_gate": "calib.validation.closed_loop",
    "PAPER_ERROR": "calib.validation.criteria",
    "data_gate": "calib.validation.data_gate",
    "GateResult": "calib.validation.data_gate",
    "has_user": "calib.validation.data_gate",
    "HOLDOUT": "calib.validation.data_gate",
    "compare": "calib.validation.data_gate",
    "FileComparison": "calib.validation.data_gate",
    "figures_text": "calib.validation.data_gate",
    # simulate
    "simulate": "calib.sim.simulate",
    "SimResult": "calib.sim.simulate",
    "SimConfig": "calib.sim.config",
    "from_spec": "calib.sim.profiles",
    # measure
    "measure_backlash": "calib.measure.backlash",
    "BacklashResult": "calib.measure.backlash",
    "WORMS": "calib.measure.backlash",
    "measure_static": "calib.measure.static",
    "StaticResult": "calib.measure.static",
    "DEFAULT_LEVER_M": "calib.measure.static",
    # history and fleet
    "History": "calib.history",
    "HistoryError": "calib.history",
    "default_db": "calib.history",
    "rollback": "calib.jobs.rollback",
    "RollbackResult": "calib.jobs.rollback",
    "load_manifest": "calib.jobs.fleet",
    "run_fleet": "calib.jobs.fleet",
    "JobOptions": "calib.jobs.fleet",
    "FleetResult": "calib.jobs.fleet",
    "FleetError": "calib.jobs.fleet",
    # records and reports
    "CalibrationRecord": "calib.record",
    "RecordInputError": "calib.record",
    "record_from_files": "calib.evidence",
    "record_of_calibration": "calib.evidence",
    "record_from_history": "calib.evidence",
    "read_history": "calib.evidence",
    "Report": "calib.report",
    "ReportInputError": "calib.report",
    "report_of_record": "calib.report",
    "build_report": "calib.report",
    "report_of_history": "calib.report",
    "write_calibration_report": "calib.report",
    "write_report": "calib.report",
    "format_of": "calib.report",
    "write_fleet_index": "calib.report.fleet",
    "gate_regimes": "calib.report.plots",
    # exit codes
    "EXIT_OK": "calib.exitcodes",
    "EXIT_VALIDATION_FAILED": "calib.exitcodes",
    "EXIT_BAD_INPUT": "calib.exitcodes",
    "EXIT_BAD_CONFIG": "calib.exitcodes",
    "EXIT_SOME_SKIPPED": "calib.exitcodes",
    "EXIT_LOCKED": "calib.exitcodes",
    "EXIT_ATTENTION": "calib.exitcodes",
    "EXIT_CRASHED": "calib.exitcodes",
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

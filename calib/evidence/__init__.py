"""Evidence: what a report draws, computed once where the calibration is made.

:func:`record_of_calibration` (``calibrate`` / ``recalibrate``) and
:func:`record_from_files` (``calib report`` on a file, with logs) return a
:class:`~calib.record.CalibrationRecord`; :func:`calib.report.report_of_record`
then draws it without computing anything. One module per kind of evidence:
``fit`` (eq 7: torque fit, residuals, friction per speed bin, breakaway onsets),
``closed_loop`` (replay, data gate, eq 21 simulations), ``ekf``, ``tests``
(backlash and static test logs), ``history`` (the job database, read only).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calib.evidence.closed_loop import closed_loop_data, data_gate_data, replay_data
from calib.evidence.ekf import ekf_data
from calib.evidence.fit import equation_fit, friction_data, residual_data, torque_data
from calib.evidence.history import read_history, record_from_history
from calib.evidence.tests import measure_test, reread, test_data
from calib.io.run import Run
from calib.model.params import ParameterFile, dump_params
from calib.record import MEASURED, CalibrationRecord, Decision

if TYPE_CHECKING:
    from calib.io.mapping import Mapping
    from calib.jobs.calibrate import CalibrationResult

__all__ = [
    "keep_record",
    "make_record",
    "read_history",
    "record_from_files",
    "record_from_history",
    "record_of_calibration",
]


def decision_of(
    new: ParameterFile, new_path: str | None, calibration: CalibrationResult | None
) -> Decision:
    """What was decided: from the calibration just made, else the file's ``calibration``."""
    r = calibration
    if r is not None:
        d = r.as_dict()
        ident = set(r.identified) | {k for k in MEASURED if k in d["std"] or k in d["updated"]}
        diag = (r.estimates.get("diagnostics") or {}).get("ls")
        fitd = None
        if diag:
            cv = diag.get("cross_validation") or {}
            fitd = {
                "fit_percent": diag.get("fit_percent"),
                "cross_validation_fit_percent": cv.get("fit_percent"),
                "band_99": diag.get("band_99"),
            }
        v = r.validation.as_dict() if r.validation is not None else None
        if v is not None and r.validation.data_gate is not None:
            # the gate's figures as the file records them (its verdict is a property,
            # which asdict leaves out: the summary read "data gate FAILED" on a pass)
            v["data_gate"] = r.validation.data_gate.summary()
        return Decision(
            dict(d["std"]),
            list(d["updated"]),
            dict(d["not_identified"]),
            sorted(ident),
            v,
            "this calibration",
            d["status"],
            d["message"],
            fitd,
        )
    cal = new.calibration or {}
    std = {k: float(v) for k, v in (cal.get("std") or {}).items() if v is not None}
    updated = [str(x) for x in (cal.get("updated") or [])]
    reasons = {str(k): str(v) for k, v in (cal.get("not_identified") or {}).items()}
    ident = set(std) | {n for n in updated if n not in reasons}
    v = cal.get("validation")
    src = f"recorded in {new_path}" if new_path else "recorded in the parameter file"
    return Decision(std, updated, reasons, sorted(ident), v if isinstance(v, dict) else None, src)


def make_record(
    new: ParameterFile,
    new_path: str | None,
    previous: ParameterFile | None,
    previous_path: str | None,
    runs: Sequence[Run],
    log_paths: Sequence[str],
    skipped: Sequence[str] = (),
    *,
    calibration: CalibrationResult | None = None,
    backlash: tuple | None = None,
    static: tuple | None = None,
    history: dict[str, Any] | None = None,
    warnings: Sequence[str] = (),
    seed: int = 0,
) -> CalibrationRecord:
    """Compute every section's data (see calib/record.py).

    ``backlash`` / ``static``: (measurement dict, log, run or None, why no run);
    ``history``: :func:`read_history`'s rows (with ``db``), or None.
    """
    warn = list(warnings)
    old = previous.plant if previous is not None else None
    estimates = calibration.estimates if calibration is not None else None
    fit = equation_fit(runs, new.plant, old) if runs else None
    single = bool(runs) and all("tau_m_beta" not in r.data for r in runs)
    cal = new.calibration or {}
    rec = CalibrationRecord(
        new_yaml=dump_params(new),
        new_path=new_path,
        previous_yaml=None if previous is None else dump_params(previous),
        previous_path=previous_path,
        decision=decision_of(new, new_path, calibration),
        inputs={
            "params": new_path,
            "previous": previous_path,
            "logs": list(log_paths),
            "logs_sha256": [r.sha256 for r in runs],
            "skipped": list(skipped),
            "db": None if history is None else history["db"],
            "backlash": None if backlash is None else backlash[1],
            "static": None if static is None else static[1],
            "calibration_created": cal.get("created"),
            "estimator": cal.get("estimator"),
        },
        single_worm=single,
    )
    sections = {
        "torque": lambda: fit if not hasattr(fit, "rhs") else torque_data(fit),
        "residuals": lambda: fit if not hasattr(fit, "rhs") else residual_data(fit),
        "replay": lambda: replay_data(runs, new, previous) if runs else None,
        "data_gate": lambda: data_gate_data(runs, new.plant, old) if runs else None,
        "friction": lambda: friction_data(new.plant, old, fit, estimates),
        "ekf": lambda: ekf_data(
            runs,
            estimates,
            new.plant,
            old,
            None if history is None else history["trajectories"],
            warn,
        ),
        "backlash": lambda: (
            None if backlash is None else test_data("backlash", *backlash, new.plant)
        ),
        "static": lambda: None if static is None else test_data("static", *static, new.plant),
        "closed_loop": lambda: closed_loop_data(new, previous, single, seed),
        "history": lambda: (
            None if history is None else {k: v for k, v in history.items() if k != "trajectories"}
        ),
    }
    for name, build in sections.items():
        try:
            setattr(rec, name, build())
        except Exception as exc:  # a report must not die on one plot: say so, in the open
            why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            warn.append(f"{name.replace('_', ' ')} evidence could not be computed ({why})")
            setattr(rec, name, f"This section could not be built ({why}).")
    rec.warnings = warn
    return rec.stored()


def record_of_calibration(
    result: CalibrationResult,
    runs: Sequence[Run] | None = None,
    mapping: Mapping | None = None,
    history: dict[str, Any] | None = None,
    seed: int = 0,
) -> CalibrationRecord:
    """The record of what calibrate / recalibrate decided (``runs``: its logs, read)."""
    from calib.io.load import load_runs
    from calib.io.mapping import load_mapping

    mp = mapping if mapping is not None else load_mapping(None)
    warnings = []
    if runs is None:
        loaded = load_runs(result.logs, mp)
        runs = loaded.runs
        warnings += [f"log not read again for the plots: {e}" for e in loaded.skipped]
    meas = result.measurements or {}
    tests = {}
    for kind in ("backlash", "static"):
        if kind in meas:
            run, why = reread(kind, meas[kind], mp)
            tests[kind] = (meas[kind], str(meas[kind].get("log", "")), run, why)
    cal = result.candidate.calibration or {}
    return make_record(
        result.candidate,
        None if result.out is None else str(result.out),
        result.current,
        str(cal.get("previous_params") or "") or None,
        runs,
        list(result.logs),
        (),
        calibration=result,
        backlash=tests.get("backlash"),
        static=tests.get("static"),
        history=history,
        warnings=warnings,
        seed=seed,
    )


def record_from_files(
    params: str | Path | ParameterFile,
    previous: str | Path | ParameterFile | None = None,
    logs: Sequence[str | Path] = (),
    db: str | Path | None = None,
    backlash: str | Path | None = None,
    static: str | Path | None = None,
    mapping: str | Path | Mapping | None = None,
    *,
    calibration: CalibrationResult | None = None,
    runs: Sequence[Run] | None = None,
    seed: int = 0,
) -> CalibrationRecord:
    """The record of a parameter file as it stands, judged on the logs given (``calib report``).

    Raises:
        RecordInputError: a bad parameter file, mapping, database or test log, or
            logs of which none could be read.
    """
    from calib.evidence.files import expand_logs, load_motion_runs, load_pf, mapping_of

    new, new_path = load_pf(params)
    prev, prev_path = load_pf(previous)
    assert new is not None
    mp = mapping_of(mapping)
    paths = expand_logs(logs)
    loaded_runs, skipped = load_motion_runs(paths, mp, runs)
    hist = None if db is None else read_history(Path(db))  # fail early, before any work
    tests = {}
    for kind, path in (("backlash", backlash), ("static", static)):
        if path is not None:
            res, run = measure_test(kind, path, mp, new.plant)
            tests[kind] = (res, str(path), run, "")
    return make_record(
        new,
        new_path,
        prev,
        prev_path,
        loaded_runs,
        [str(p) for p in paths] or [str(r.source) for r in loaded_runs if r.source],
        skipped,
        calibration=calibration,
        backlash=tests.get("backlash"),
        static=tests.get("static"),
        history=hist,
        seed=seed,
    )


def keep_record(
    history: Any,
    db: str | Path,
    job_id: int,
    result: CalibrationResult,
    runs: Sequence[Run],
    mapping: Mapping | None = None,
    seed: int = 0,
) -> CalibrationResult:
    """Make a job's record (with the database as of the job) and keep it with the job.

    ``history``: the job's open :class:`calib.history.History`. Returns
    ``result`` with its ``record`` (a new result; ``result`` is left as it was). A
    record that cannot be made leaves the job as it is: ``result`` is returned.
    """
    rows = {
        "db": str(db),
        "jobs": history.jobs(),
        "estimates": history.estimates(scope="batch"),
        "trajectories": history.trajectories(),
    }
    try:
        rec = record_of_calibration(result, runs, mapping, rows, seed)
    except Exception:  # the job's decision stands without its report's record
        return result
    history.save_record(job_id, rec.to_json())
    return dataclasses.replace(result, record=rec)

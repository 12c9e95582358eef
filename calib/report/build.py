"""Collect a report: :func:`build_report`, :func:`write_calibration_report`.

Two entry points share every section builder (calib/report/sections.py):

- :func:`build_report`: a parameter file on its own (``calib report``), with,
  optionally, the file it replaces, motion logs, the history database and the
  backlash and static test logs. The file's ``calibration`` section supplies the
  std, what was updated, the reasons and the recorded validation; the logs are
  evaluated under the file (nothing is re-estimated).
- :func:`write_calibration_report`: what ``calib calibrate`` / ``recalibrate``
  just decided (a :class:`~calib.jobs.calibrate.CalibrationResult`); its logs are
  read again for the plots.

Bad input raises :class:`~calib.report.model.ReportInputError` (one line, file
first). A section whose data is absent is kept as a one-line note; a section
that fails to build is kept as a note too, and the failure is a warning.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from calib import __version__
from calib.io.errors import LogError
from calib.io.load import load_runs
from calib.io.mapping import Mapping, load_mapping
from calib.io.run import Run
from calib.model.params import ParameterFile
from calib.report import sections as sec
from calib.report.inputs import (
    MOTION_CHANNELS,
    Inputs,
    expand_logs,
    load_pf,
    measure_test,
    parameter_rows,
    read_history,
    record,
    reread_test,
    summary,
)
from calib.report.model import TITLES, Report, ReportInputError, absent

if TYPE_CHECKING:
    from calib.jobs.calibrate import CalibrationResult


# ---------------------------------------------------------------------- assembly
def _assemble(inp: Inputs, now: datetime | None) -> Report:
    rec = record(inp)
    rows = parameter_rows(inp, rec)
    fit: sec.EquationFit | str | None = None
    if inp.runs:
        old = inp.previous.plant if inp.previous is not None else None
        fit = sec.equation_fit(inp.runs, inp.new.plant, old)
    builders = [
        ("model-fit", lambda: sec.model_fit_section(inp, fit)),
        ("residuals", lambda: sec.residual_section(inp, fit)),
        ("data-gate", lambda: sec.data_gate_section(inp)),
        ("stribeck", lambda: sec.stribeck_section(inp, fit)),
        ("ekf", lambda: sec.ekf_section(inp)),
        ("backlash", lambda: sec.backlash_section(inp)),
        ("static", lambda: sec.static_section(inp)),
        ("validation", lambda: sec.validation_section(inp, rec)),
        ("history", lambda: sec.history_section(inp)),
    ]
    sections = []
    for sid, build in builders:
        try:
            sections.append(build())
        except ReportInputError:
            raise
        except Exception as exc:  # a report must not die on one plot: say so, in the open
            why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            inp.warnings.append(f"section {TITLES[sid]!r} could not be built ({why})")
            sections.append(absent(sid, f"This section could not be built ({why})."))
    summ = summary(inp, rec, rows)
    stamp = (now or datetime.now(UTC)).strftime("%Y-%m-%dT%H:%M:%SZ")
    cal = inp.new.calibration or {}
    inputs = {
        "params": inp.new_path,
        "previous": inp.previous_path,
        "logs": inp.log_paths,
        "logs_sha256": [r.sha256 for r in inp.runs],
        "skipped": inp.skipped,
        "db": None if inp.db is None else str(inp.db),
        "backlash": None if inp.backlash is None else inp.backlash.log,
        "static": None if inp.static is None else inp.static.log,
        "calibration_created": cal.get("created"),
        "estimator": cal.get("estimator"),
    }
    name = Path(inp.new_path).name if inp.new_path else "candidate parameter file"
    return Report(f"Calibration report: {name}", stamp, __version__, inputs, summ, rows, sections)


def build_report(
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
    now: datetime | None = None,
) -> Report:
    """The report of the parameter file ``params`` (see the module docstring).

    Args:
        params: the new parameter file (path or loaded).
        previous: the file it replaces, for the previous values and the comparisons.
        logs: motion logs (files, rosbag2 folders, or folders searched recursively)
            evaluated under the new file; bad ones are skipped with a warning.
        db: the recalibration job's history database (read only).
        backlash, static: test logs, measured with calib.measure.
        mapping: mapping file for every log.
        calibration: what calibrate just decided (replaces the file's record).
        runs: already loaded motion logs (instead of ``logs``).
        seed: seeds the report's closed-loop simulations.

    Raises:
        ReportInputError: a bad parameter file, mapping, database or test log, or
            logs of which none could be read.
    """
    new, new_path = load_pf(params)
    prev, prev_path = load_pf(previous)
    assert new is not None
    try:
        mp = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    except LogError as exc:
        raise ReportInputError(str(exc)) from None
    paths = expand_logs(logs)
    loaded_runs, skipped = list(runs or []), []
    if paths:
        loaded = load_runs(paths, mp)
        errors = [str(e) for e in loaded.skipped]
        for run in loaded.runs:
            missing = [c for c in MOTION_CHANNELS if c not in run.data]
            if not missing:
                loaded_runs.append(run)
                continue
            why = "missing channel: a motion log needs " + ", ".join(MOTION_CHANNELS)
            errors.append(str(LogError(run.source or "<run>", ", ".join(missing), why)))
        if not loaded_runs:
            raise ReportInputError(errors[0])
        skipped = errors
    db_path = None if db is None else Path(db)
    if db_path is not None:
        read_history(db_path)  # fail early, before any work, on a bad database
    inp = Inputs(
        new,
        new_path,
        prev,
        prev_path,
        loaded_runs,
        [str(p) for p in paths] or [str(r.source) for r in loaded_runs if r.source],
        skipped,
        db_path,
        None if backlash is None else measure_test("backlash", backlash, mp, new.plant),
        None if static is None else measure_test("static", static, mp, new.plant),
        calibration,
        seed=seed,
    )
    return _assemble(inp, now)


def report_of_calibration(
    result: CalibrationResult,
    db: str | Path | None = None,
    mapping: str | Path | Mapping | None = None,
    runs: Sequence[Run] | None = None,
    seed: int = 0,
    now: datetime | None = None,
) -> Report:
    """The report of what calibrate / recalibrate decided (its logs read again for plots)."""
    try:
        mp = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    except LogError as exc:
        raise ReportInputError(str(exc)) from None
    warnings = []
    if runs is None:
        loaded = load_runs(result.logs, mp)
        runs = loaded.runs
        warnings += [f"log not read again for the plots: {e}" for e in loaded.skipped]
    db_path = None if db is None else Path(db)
    if db_path is not None:
        read_history(db_path)
    meas = result.measurements or {}
    out = result.out if result.out is not None else None
    inp = Inputs(
        result.candidate,
        None if out is None else str(out),
        result.current,
        str((result.candidate.calibration or {}).get("previous_params") or "") or None,
        list(runs),
        list(result.logs),
        [],
        db_path,
        reread_test("backlash", meas["backlash"], mp) if "backlash" in meas else None,
        reread_test("static", meas["static"], mp) if "static" in meas else None,
        result,
        warnings,
        seed,
    )
    return _assemble(inp, now)


def write_calibration_report(
    result: CalibrationResult, path: str | Path, db: str | Path | None = None
) -> Path:
    """Write the report of ``result`` to ``path`` (format from the extension; html by default)."""
    from calib.report.render import write_report

    return write_report(report_of_calibration(result, db), path)

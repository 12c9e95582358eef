"""A report's inputs and what the calibration decided per parameter.

:class:`Inputs` gathers the files (loaded and checked), :func:`record` reads what
was decided (from a CalibrationResult, or the file's ``calibration`` section),
:func:`parameter_rows` and :func:`summary` turn that into the table and the
summary. The history database is only ever read (:func:`read_history`).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

from calib.io import read_run
from calib.io.errors import LogError
from calib.io.mapping import Mapping
from calib.io.run import Run
from calib.model.params import (
    PLANT_KEYS,
    ParameterFile,
    ParameterFileError,
    PlantParams,
    load_params,
)
from calib.report.model import ReportInputError, fmt, fmt_interval

if TYPE_CHECKING:
    from calib.jobs.calibrate import CalibrationResult

Z95 = 1.959963984540054  # two-sided 95 % point of the standard normal
GEOMETRY = ("r_theta", "r_alpha", "r_beta", "gamma")
MEASURED = ("backlash", "end_float_compliance", "link_compliance")
UNITS = {
    "J_theta": "kg m²",
    "J_alpha": "kg m²",
    "J_beta": "kg m²",
    "C_theta": "N m s/rad",
    "C_alpha": "N m s/rad",
    "C_beta": "N m s/rad",
    "r_theta": "m",
    "r_alpha": "m",
    "r_beta": "m",
    "gamma": "rad",
    "mu_s_alpha": "-",
    "mu_s_beta": "-",
    "mu_d_alpha": "-",
    "mu_d_beta": "-",
    "epsilon": "m/s",
    "backlash": "rad",
    "end_float_compliance": "rad/(N m)",
    "link_compliance": "m/N",
}
#: docs/model.md / the paper's Table 3: force (N), tip deflection total, end-float, link (m)
TABLE3 = ((10.0, 0.36e-3, 0.16e-3, 0.20e-3), (20.0, 0.74e-3, 0.32e-3, 0.42e-3))
MOTION_CHANNELS = ("theta", "tau_u", "tau_m_alpha")


# ---------------------------------------------------------------------- inputs
@dataclass
class Measured:
    """A test log's measurement (``as_dict`` of calib.measure) and, if readable, its run."""

    result: dict[str, Any]
    run: Run | None
    log: str
    why_no_run: str = ""


@dataclass
class Inputs:
    new: ParameterFile
    new_path: str | None
    previous: ParameterFile | None
    previous_path: str | None
    runs: list[Run]
    log_paths: list[str]
    skipped: list[str]
    db: Path | None
    backlash: Measured | None
    static: Measured | None
    calibration: CalibrationResult | None = None
    warnings: list[str] = field(default_factory=list)
    seed: int = 0


def load_pf(p: str | Path | ParameterFile | None) -> tuple[ParameterFile | None, str | None]:
    if p is None or isinstance(p, ParameterFile):
        return p, None
    try:
        return load_params(p, node=None), str(p)
    except ParameterFileError as exc:
        raise ReportInputError(str(exc)) from None


def expand_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Log paths; a folder stands for the logs in it (searched recursively, as recalibrate)."""
    from calib.jobs.recalibrate import find_logs

    out: list[Path] = []
    for p in map(Path, paths):
        is_bag = p.is_dir() and (p / "metadata.yaml").exists()
        if p.is_dir() and not is_bag:
            found = find_logs(p)
            if not found:
                raise ReportInputError(f"{p}: no logs (.csv, .csv.gz, .mcap) in this folder")
            out += found
        else:
            out.append(p)
    return out


def measure_test(kind: str, path: str | Path, mapping: Mapping, plant: PlantParams) -> Measured:
    """Read a backlash or static test log and measure it (calib.measure)."""
    try:
        run = read_run(path, mapping)
    except LogError as exc:
        raise ReportInputError(str(exc)) from None
    try:
        if kind == "backlash":
            from calib.measure.backlash import measure_backlash

            res = measure_backlash(run, plant).as_dict()
        else:
            from calib.measure.static import measure_static

            res = measure_static(run).as_dict()
    except ImportError as exc:
        raise ReportInputError(f"{path}: file: calib.measure is not available ({exc})") from None
    except LogError as exc:
        raise ReportInputError(str(exc)) from None
    return Measured(res, run, str(path))


def reread_test(kind: str, m_dict: dict[str, Any], mapping: Mapping) -> Measured:
    """A calibration's measurement, with its test log read again for the plot."""
    log = str(m_dict.get("log", ""))
    try:
        run = read_run(log, mapping)
        return Measured(m_dict, run, log)
    except LogError as exc:
        return Measured(m_dict, None, log, f"the {kind} log could not be read again: {exc}")


# ---------------------------------------------------------------------- record
@dataclass
class Record:
    """What the calibration decided per parameter, and its validation."""

    std: dict[str, float]
    updated: list[str]
    reasons: dict[str, str]
    identified: set[str]
    validation: dict[str, Any] | None
    validation_source: str
    status: str | None = None
    message: str = ""


def record(inp: Inputs) -> Record:
    r = inp.calibration
    if r is not None:
        ident = set(r.identified) | {k for k in MEASURED if k in r.std or k in r.updated}
        v = r.validation.as_dict() if r.validation is not None else None
        return Record(
            dict(r.std),
            list(r.updated),
            dict(r.reasons),
            ident,
            v,
            "this calibration",
            r.status,
            r.message,
        )
    cal = inp.new.calibration or {}
    std = {k: float(v) for k, v in (cal.get("std") or {}).items() if v is not None}
    updated = [str(x) for x in (cal.get("updated") or [])]
    reasons = {str(k): str(v) for k, v in (cal.get("not_identified") or {}).items()}
    ident = set(std) | {n for n in updated if n not in reasons}
    v = cal.get("validation")
    src = f"recorded in {inp.new_path}" if inp.new_path else "recorded in the parameter file"
    return Record(std, updated, reasons, ident, v if isinstance(v, dict) else None, src)


def _status(n: str, rec: Record) -> tuple[str, str | None]:
    if n in GEOMETRY:
        return "fixed", "geometry, not estimated"
    if n in MEASURED:
        if n in rec.identified:
            return "measured", None
        return "not measured", "no test log in this calibration"
    if n in rec.updated and n in rec.reasons:
        return "derived", rec.reasons[n]
    if n in rec.reasons:
        return "no", rec.reasons[n]
    if n in rec.identified:
        return "yes", None
    return "no record", "not in the file's calibration record"


def parameter_rows(inp: Inputs, rec: Record) -> list[dict[str, Any]]:
    """The parameter table, one dict per plant key (raw numbers: the JSON)."""
    rows = []
    for n in PLANT_KEYS:
        v = float(getattr(inp.new.plant, n))
        sd = rec.std.get(n)
        prev = float(getattr(inp.previous.plant, n)) if inp.previous is not None else None
        change = None if prev is None else v - prev
        z = None if change is None or not sd else change / sd
        status, reason = _status(n, rec)
        rows.append(
            {
                "name": n,
                "unit": UNITS.get(n, ""),
                "value": v,
                "std": sd,
                "ci95": None if sd is None else [v - Z95 * sd, v + Z95 * sd],
                "previous": prev,
                "change": change,
                "change_in_std": z,
                "identified": status in ("yes", "measured"),
                "updated": n in rec.updated,
                "status": status,
                "reason": reason,
            }
        )
    return rows


def parameter_cells(row: dict[str, Any]) -> list[str]:
    """The formatted cells of one parameter row, in PARAMETER_COLUMNS order."""
    ci = row["ci95"]
    status = row["status"] + (f": {row['reason']}" if row["reason"] else "")
    return [
        row["name"],
        row["unit"],
        fmt(row["value"]),
        fmt(row["std"]),
        fmt_interval(*(ci if ci else (None, None))),
        fmt(row["previous"]),
        fmt(row["change_in_std"], 3),
        status,
    ]


# ---------------------------------------------------------------------- summary
def verdict(v: dict[str, Any] | None, source: str) -> dict[str, Any]:
    if v is None:
        return {"recorded": False, "text": "no closed-loop validation recorded"}
    passed = bool(v.get("passed"))
    crit = v.get("criterion_rad", 1.5e-3)
    text = (
        f"{'PASSED' if passed else 'FAILED'} ({source}): max tracking error "
        f"{fmt(v.get('max_tracking_error_rad'), 3)} rad with the new file, "
        f"{fmt(v.get('old_max_tracking_error_rad'), 3)} rad with the previous one "
        f"(criterion {fmt(crit, 3)} rad)"
    )
    g = v.get("data_gate") or {}
    if g:
        text += (
            f"; data gate {'PASSED' if g.get('passed') else 'FAILED'} on the held-out data: "
            f"weighted rms residual {fmt(g.get('weighted_rms'), 3)} "
            f"(previous file {fmt(g.get('old_weighted_rms'), 3)}), worst regime "
            f"{g.get('worst_regime', '-')}: bias {fmt(g.get('worst_bias_Nm'), 3)} N m "
            f"within bound {fmt(g.get('worst_bound_Nm'), 3)}"
        )
    return {
        "recorded": True,
        "passed": passed,
        "source": source,
        "text": text,
        "max_tracking_error_rad": v.get("max_tracking_error_rad"),
        "old_max_tracking_error_rad": v.get("old_max_tracking_error_rad"),
        "rms_tracking_error_rad": v.get("rms_tracking_error_rad"),
        "old_rms_tracking_error_rad": v.get("old_rms_tracking_error_rad"),
        "criterion_rad": crit,
        "data_gate": g or None,
        "draws": v.get("draws"),
        "inputs": v.get("inputs"),
        "violations": list(v.get("violations") or [])[:10],
    }


def summary(inp: Inputs, rec: Record, rows: list[dict[str, Any]]) -> dict[str, Any]:
    by = {r["name"]: r for r in rows}
    changed = []
    for n in rec.updated:
        r = by.get(n)
        if r is None:
            continue
        pct = None
        if r["previous"] not in (None, 0.0):
            pct = 100.0 * r["change"] / abs(r["previous"])
        changed.append(
            {
                "name": n,
                "previous": r["previous"],
                "value": r["value"],
                "change_percent": pct,
                "change_in_std": r["change_in_std"],
            }
        )
    warnings: list[str] = []
    for n, why in rec.reasons.items():
        warnings.append(f"{n} not identified: {why}")
    for s in inp.skipped:
        warnings.append(f"log skipped: {s}")
    for kind, meas in (("backlash", inp.backlash), ("static", inp.static)):
        if meas is not None:
            warnings += [f"{kind} test: {x}" for x in meas.result.get("notes") or []]
            if meas.why_no_run:
                warnings.append(meas.why_no_run)
    if not (inp.new.calibration or rec.updated or rec.std):
        warnings.append("the parameter file has no calibration record")
    if inp.previous is None:
        warnings.append("no previous parameter file given: no previous values to compare")
    warnings += inp.warnings
    if rec.status in ("nothing_identified", "validation_failed", "forced") and rec.message:
        warnings.insert(0, rec.message)
    vd = verdict(rec.validation, rec.validation_source)
    if vd.get("recorded") and not vd["passed"]:
        warnings.insert(0, "closed-loop validation FAILED: " + "; ".join(vd["violations"][:3]))
    return {
        "status": rec.status,
        "message": rec.message,
        "changed": changed,
        "verdict": vd,
        "warnings": warnings,
    }


def read_history(db: Path) -> dict[str, list[dict[str, Any]]]:
    """Jobs, batch estimates and trajectories, read only (the report never writes the DB)."""
    from calib.jobs.history import SCHEMA_VERSION, History

    if not db.is_file():
        raise ReportInputError(f"{db}: no such history database")
    uri = f"file:{quote(str(db.resolve()))}?mode=ro"
    try:
        conn = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise ReportInputError(f"{db}: cannot open the history database ({exc})") from None
    try:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version == 0:
            raise ReportInputError(f"{db}: not a history database (no schema)")
        if version > SCHEMA_VERSION:
            raise ReportInputError(
                f"{db}: schema version {version} is newer than this tool's "
                f"{SCHEMA_VERSION}; upgrade dualworm-calib"
            )
        h = History(db)
        h.db = conn
        return {
            "jobs": h.jobs(),
            "estimates": h.estimates(scope="batch"),
            "trajectories": h.trajectories(),
        }
    except sqlite3.DatabaseError as exc:
        raise ReportInputError(f"{db}: not a usable history database ({exc})") from None
    finally:
        conn.close()

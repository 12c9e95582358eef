"""``calib recalibrate`` and ``calib history``: thin layers over :func:`calib.recalibrate`
and :class:`calib.History`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from calib import (
    EXIT_BAD_CONFIG,
    JOB_ESTIMATOR,
    PAPER_ERROR,
    History,
    HistoryError,
    default_db,
    recalibrate,
)
from calib.cli.jobopts import DrawsOpt, EstimatorOpt, JsonOpt, MinChangeOpt, SeedOpt, TrackingOpt
from calib.cli.jsonout import dumps
from calib.cli.logopts import TimeOpt, mapping_for
from calib.cli.progress import progress_bar


def recalibrate_command(
    logs: Annotated[Path, typer.Option("--logs", help="folder of logs (searched recursively)")],
    params: Annotated[Path, typer.Option(help="the parameter file in use (updated in place)")],
    db: Annotated[
        Path | None, typer.Option(help="history database (default: beside --params)")
    ] = None,
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    min_change: MinChangeOpt = 3.0,
    tracking_threshold: TrackingOpt = PAPER_ERROR,
    estimator: EstimatorOpt = JOB_ESTIMATOR,
    draws: DrawsOpt = 20,
    report: Annotated[Path | None, typer.Option(help="write a report here")] = None,
    as_json: JsonOpt = False,
    seed: SeedOpt = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bars")] = False,
    node: Annotated[
        str | None, typer.Option(help="node of --params to recalibrate (default: its only one)")
    ] = None,
    time: TimeOpt = None,
) -> None:
    """Recalibrate from the new logs in a folder; update the file if needed and valid.

    Exit codes: 0 nothing to do, no change needed, or updated; 1 an update was
    needed but failed validation (alert); 2 bad configuration; 3 another job holds
    the lock on this parameter file.
    """
    db = db or default_db(params)
    map = mapping_for(map, time, EXIT_BAD_CONFIG)  # type: ignore[assignment]
    with progress_bar(quiet) as bar:
        r = recalibrate(logs, params, db, map, min_change, tracking_threshold, estimator,
                        draws, seed, bar, node=node)  # fmt: skip
    if report is not None and r.calibration is not None and r.calibration.validation:
        from calib.cli.calibrate import _write_report

        _write_report(r.calibration, report, db=db, quiet=quiet)
    if as_json:
        typer.echo(dumps(r.as_dict()))
    else:
        typer.echo(f"{r.decision}: {r.reason}")
        for s in r.skipped:
            typer.echo(f"skipped: {s['error']}")
    if r.exit_code != 0 and not as_json:
        typer.echo(f"error: {r.reason}", err=True)
    for s in r.skipped:
        typer.echo(f"skipped: {s['error']}", err=True)
    raise typer.Exit(r.exit_code)


def history_rows(db: Path, param: str | None = None) -> dict[str, Any]:
    """Jobs and per-parameter batch estimates, the updates marked (the --json object)."""
    with History(db) as h:
        jobs = h.jobs()
        est = h.estimates(param=param, scope="batch")
        logs = h.logs()
        versions = [{k: v for k, v in f.items() if k != "content"} for f in h.param_files()]
    return {"jobs": jobs, "estimates": est, "logs": logs, "versions": versions}


def history_command(
    db: Annotated[Path, typer.Option(help="history database")],
    param: Annotated[str | None, typer.Option(help="only this parameter")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Past recalibration jobs, parameter file versions and estimates per parameter.

    Updates are marked with '*'. Each version (a file a job replaced or wrote) has a
    number N for 'calib rollback --to N'.

    Exit codes: 0 listed; 2 bad input: no such database, or not one of this tool's.
    """
    if not db.exists():
        typer.echo(f"error: {db}: no such history database", err=True)
        raise typer.Exit(EXIT_BAD_CONFIG)
    try:
        rows = history_rows(db, param)
    except HistoryError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_CONFIG) from None
    if as_json:
        typer.echo(dumps(rows))
        return
    typer.echo(f"{'job':>4} {'started (UTC)':<21} {'decision':<18} reason")
    for j in rows["jobs"]:
        mark = "*" if j["decision"] == "updated" else " "
        typer.echo(f"{j['id']:>4}{mark}{j['started_utc']:<21} {j['decision']:<18} {j['reason']}")
    if rows["versions"]:
        typer.echo("\nparameter file versions ('calib rollback --params P --to N' restores one)")
        typer.echo(f"  {'N':>4} {'job':>4} {'started (UTC)':<21} {'role':<9} {'sha256':<12} path")
        for f in rows["versions"]:
            typer.echo(f"  {f['version']:>4} {f['job_id']:>4} {f['started_utc']:<21} "
                       f"{f['role']:<9} {f['sha256'][:12]:<12} {f['path']}")  # fmt: skip
    by_param: dict[str, list[dict]] = {}
    for e in rows["estimates"]:
        by_param.setdefault(e["param"], []).append(e)
    decisions = {j["id"]: j["decision"] for j in rows["jobs"]}
    for name, es in by_param.items():
        typer.echo(f"\n{name}")
        typer.echo(f"  {'job':>4} {'current':>12} {'estimate':>12} {'std':>10}  identified")
        for e in es:
            mark = "*" if decisions.get(e["job_id"]) == "updated" else " "
            sd = "-" if e["std"] is None else f"{e['std']:.3g}"
            typer.echo(f"  {e['job_id']:>4}{mark}{e['current']:12.6g} {e['value']:12.6g} "
                       f"{sd:>10}  {'yes' if e['identified'] else 'no'}")  # fmt: skip

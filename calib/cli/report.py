"""``calib report``: thin layer over :func:`calib.build_report` (or
:func:`calib.report_of_history` with ``--job``) and :func:`calib.write_report`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calib import (
    EXIT_BAD_INPUT,
    RecordInputError,
    ReportInputError,
    build_report,
    format_of,
    report_of_history,
    write_report,
)
from calib.cli.logopts import TimeOpt, mapping_for
from calib.cli.progress import progress_bar, step


def report_command(
    out: Annotated[Path, typer.Option("--out", help="report file (.html, .md or .json)")],
    params: Annotated[
        Path | None, typer.Option("--params", help="the new parameter file (YAML)")
    ] = None,
    previous: Annotated[
        Path | None, typer.Option("--previous", help="the file it replaces (for comparison)")
    ] = None,
    logs: Annotated[
        list[Path] | None,
        typer.Option("--logs", help="motion log or folder of logs (repeat for more)"),
    ] = None,
    db: Annotated[Path | None, typer.Option("--db", help="history database (read only)")] = None,
    job: Annotated[
        int | None,
        typer.Option("--job", help="redraw this job's report from --db alone (its kept record)"),
    ] = None,
    backlash: Annotated[Path | None, typer.Option(help="backlash test log")] = None,
    static: Annotated[Path | None, typer.Option(help="static deflection test log")] = None,
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    fmt: Annotated[
        str | None, typer.Option("--format", help="html, md or json (default: from --out)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the report's simulations")] = 0,
    time: TimeOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bars")] = False,
) -> None:
    """Write the review report of a parameter file: summary, table, plots.

    ``--params`` judges a file on the logs given; ``--db DB --job N`` redraws the
    report of a job that calibrate/recalibrate kept (the same report as that night's,
    from the database alone, no logs read).

    Exit codes: 0 written; 2 bad input (a parameter file, log, database, test log or
    job without a kept record; neither --params nor --job), or the report could not
    be written.
    """
    if (params is None) == (job is None) or (job is not None and db is None):
        typer.echo("error: give --params FILE, or --db DB --job N (not both)", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    mp = mapping_for(map, time)
    with progress_bar(quiet) as bar:
        try:
            kind = format_of(out, fmt)
            with step(bar, "building the report"):
                if job is not None:
                    report = report_of_history(db, job)
                else:
                    report = build_report(params, previous, logs or [], db, backlash, static,
                                          mp, seed=seed)  # fmt: skip
        except (ReportInputError, RecordInputError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        for s in report.inputs.get("skipped", []):
            typer.echo(f"skipped: {s}", err=True)
        try:
            with step(bar, "writing the report"):
                write_report(report, out, kind)
        except OSError as exc:
            typer.echo(f"error: {out}: cannot write the report ({exc.strerror or exc})", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    shown = sum(s.present for s in report.sections)
    typer.echo(
        f"wrote {out} ({kind}, {shown} of {len(report.sections)} plot sections, "
        f"{len(report.figures)} plots)"
    )

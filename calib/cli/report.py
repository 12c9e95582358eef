"""``calib report``: thin layer over :func:`calib.report.build_report` / ``write_report``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calib.cli.logopts import TimeOpt, mapping_for
from calib.cli.progress import progress_bar, step
from calib.exitcodes import EXIT_BAD_INPUT
from calib.report import ReportInputError, build_report, format_of, write_report


def report_command(
    params: Annotated[Path, typer.Option("--params", help="the new parameter file (YAML)")],
    out: Annotated[Path, typer.Option("--out", help="report file (.html, .md or .json)")],
    previous: Annotated[
        Path | None, typer.Option("--previous", help="the file it replaces (for comparison)")
    ] = None,
    logs: Annotated[
        list[Path] | None,
        typer.Option("--logs", help="motion log or folder of logs (repeat for more)"),
    ] = None,
    db: Annotated[Path | None, typer.Option("--db", help="history database (read only)")] = None,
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

    Exit codes: 0 written; 2 bad input (a parameter file, log, database or test log),
    or the report could not be written.
    """
    mp = mapping_for(map, time)
    with progress_bar(quiet) as bar:
        try:
            kind = format_of(out, fmt)
            with step(bar, "building the report"):
                report = build_report(params, previous, logs or [], db, backlash, static, mp,
                                      seed=seed)  # fmt: skip
        except ReportInputError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        for s in report.inputs["skipped"]:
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

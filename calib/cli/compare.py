"""``calib compare``: the data gate's figures of parameter files on logs (thin layer)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import typer

from calib import (
    EXIT_VALIDATION_FAILED,
    HOLDOUT,
    LogError,
    ParameterFileError,
    compare,
    figures_text,
    load_params,
    load_runs,
)
from calib.cli.calibrate import bad_input
from calib.cli.jsonout import dumps
from calib.cli.logopts import TimeOpt, mapping_for


def compare_command(
    logs: Annotated[list[Path], typer.Argument(help="motion logs (CSV, MCAP, rosbag2)")],
    params: Annotated[list[Path], typer.Option("--params", help="parameter file(s) to compare")],
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    held_out: Annotated[
        bool, typer.Option("--held-out", help="only the last 30 % of each segment")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="write a PNG of the figures")] = None,
    all_regimes: Annotated[bool, typer.Option("--all", help="list untested regimes too")] = False,
    time: TimeOpt = None,
) -> None:
    """Does each file's plant explain the logs? The data gate's figures per file and log.

    Exit codes: 0 every file passes the gate on every log; 1 one does not; 2 bad input.
    """
    try:
        files = [(str(p), load_params(p, node=None).plant) for p in params]
        loaded = load_runs(logs, mapping_for(map, time))
    except (ParameterFileError, LogError) as exc:
        bad_input(exc)
    if loaded.skipped:
        bad_input(loaded.skipped[0])
    result = compare(loaded.runs, files, holdout=HOLDOUT if held_out else None)
    if not any(fc.logs for fc in result):
        bad_input("no log with a user's torque to compare on")
    if plot is not None:
        from calib import gate_regimes  # matplotlib: on use

        try:
            plot.write_bytes(gate_regimes([(fc.params, fc.logs) for fc in result]))
        except OSError as exc:
            bad_input(f"{plot}: cannot write ({exc})")
    if as_json:
        typer.echo(dumps({"files": [{**asdict(fc), "passed": fc.passed} for fc in result]}))
    else:
        for fc in result:
            typer.echo(f"{fc.params}: {'PASSED' if fc.passed else 'FAILED'}")
            typer.echo("\n".join(figures_text(fc.logs, "  ", all_regimes)))
    if not all(fc.passed for fc in result):
        raise typer.Exit(EXIT_VALIDATION_FAILED)

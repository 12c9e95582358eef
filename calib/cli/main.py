"""The ``calib`` command line: thin typer layer over library functions."""

from __future__ import annotations

from typing import Annotated

import typer

from calib import __version__
from calib.cli.calibrate import calibrate_command, validate_command
from calib.cli.compare import compare_command
from calib.cli.estimate import estimate_command
from calib.cli.fleet import fleet_command
from calib.cli.inspect import inspect_command
from calib.cli.logopts import one_line_warnings
from calib.cli.measure import measure_app
from calib.cli.recalibrate import history_command, recalibrate_command
from calib.cli.report import report_command
from calib.cli.rollback import rollback_command
from calib.cli.simulate import simulate_command

# plain click help: flags shown as flags (`--json`, not `--json <bool>`)
app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__, rich_markup_mode=None)
app.command("inspect")(inspect_command)
app.command("simulate")(simulate_command)
app.command("estimate")(estimate_command)
app.command("calibrate")(calibrate_command)
app.command("validate")(validate_command)
app.command("compare")(compare_command)
app.command("recalibrate")(recalibrate_command)
app.command("history")(history_command)
app.command("rollback")(rollback_command)
app.command("fleet")(fleet_command)
app.command("report")(report_command)
app.add_typer(measure_app, name="measure")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"calib {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="print the version"),
    ] = False,
) -> None:
    """dualworm-calib: recalibration of a dual-worm joint's controller parameters.

    Each command's --help lists its exit codes (2 is always bad input).
    """
    one_line_warnings()

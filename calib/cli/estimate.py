"""``calib estimate``: friction, inertia and damping from logs, with uncertainty."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calib import (
    ESTIMATORS,
    EXIT_BAD_INPUT,
    EXIT_SOME_SKIPPED,
    Estimate,
    LogError,
    ParameterFileError,
    estimate,
    load_params,
    load_runs,
    prior_std,
    with_time,
)
from calib.cli.jobopts import ESTIMATOR_HELP
from calib.cli.jsonout import dumps
from calib.cli.logopts import TimeOpt
from calib.cli.progress import progress_bar, step
from calib.cli.simulate import DEFAULT_PARAMS


def _text(result: Estimate) -> str:
    lines = [f"{'parameter':<12} {'value':>12} {'std':>10}  identified"]
    for n, v in result.params.items():
        sd = result.std.get(n)
        ok = result.identified[n]
        sd_text = f"{sd:10.3g}" if sd is not None else " " * 10
        why = "" if ok else f"  ({result.reasons.get(n, '')})"
        lines.append(f"{n:<12} {v:12.6g} {sd_text}  {'yes' if ok else 'no'}{why}")
    ls = result.diagnostics.get("ls")
    if ls:
        lines.append(f"fit {ls['fit_percent']:.1f} % on {ls['samples_used']} samples")
    return "\n".join(lines)


def estimate_command(
    logs: Annotated[list[Path], typer.Argument(help="motion logs")],
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    prior: Annotated[Path, typer.Option(help="prior parameter file")] = DEFAULT_PARAMS,
    estimator: Annotated[
        str,
        typer.Option(help=ESTIMATOR_HELP),
    ] = "ls",
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
    time: TimeOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bars")] = False,
) -> None:
    """Estimate friction, inertia and damping with std, identified flags and diagnostics.

    Exit codes: 0 estimated from every log; 3 some logs were skipped (estimated from
    the rest); 2 bad input (no readable log, a bad prior, mapping or option).
    """
    if estimator not in ESTIMATORS:
        typer.echo(f"error: --estimator must be one of {', '.join(ESTIMATORS)}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    with progress_bar(quiet) as bar:
        try:
            prior_file = load_params(prior, node=None)
            plant = prior_file.plant
            loaded = load_runs(logs, with_time(map, time), bar)
        except (ParameterFileError, LogError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        for skipped in loaded.skipped:
            typer.echo(f"skipped: {skipped}", err=True)
        if not loaded.runs:
            raise typer.Exit(EXIT_BAD_INPUT)
        try:
            std0 = prior_std(prior_file)
            with step(bar, f"estimating ({estimator})"):
                result = estimate(loaded.runs, plant, estimator, std0)
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    if as_json:
        typer.echo(dumps(result.as_dict()))
    else:
        typer.echo(_text(result))
    if loaded.skipped:
        raise typer.Exit(EXIT_SOME_SKIPPED)

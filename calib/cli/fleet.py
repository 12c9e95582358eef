"""``calib fleet``: thin layer over :func:`calib.run_fleet`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from calib import (
    EXIT_BAD_INPUT,
    JOB_ESTIMATOR,
    PAPER_ERROR,
    FleetError,
    JobOptions,
    load_manifest,
    run_fleet,
    write_fleet_index,
)
from calib.cli.jobopts import DrawsOpt, EstimatorOpt, JsonOpt, MinChangeOpt, SeedOpt, TrackingOpt
from calib.cli.jsonout import dumps


def fleet_command(
    manifest: Annotated[Path, typer.Argument(help="the joints (docs/recalibrate.md)")],
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="address of a running Dask scheduler, tcp://HOST:PORT "
            "(default: start a local cluster)"
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="local cluster's worker processes (default: the cores)")
    ] = None,
    report: Annotated[
        Path | None, typer.Option(help="folder: each joint's HTML report and index.html")
    ] = None,
    as_json: JsonOpt = False,
    min_change: MinChangeOpt = 3.0,
    tracking_threshold: TrackingOpt = PAPER_ERROR,
    estimator: EstimatorOpt = JOB_ESTIMATOR,
    draws: DrawsOpt = 20,
    seed: SeedOpt = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="no live count on stderr")] = False,
) -> None:
    """Recalibrate every joint of a fleet, one job per joint, on a Dask cluster.

    Each joint is 'calib recalibrate' with its own lock, history and validation.
    A live count of joints done / running / failed goes to stderr.

    Exit codes: 0 every joint ended 0; 4 a joint needs attention: a non-zero code of
    its own (in --json), or new logs of which none could be used; 2 bad input: a bad
    manifest or option, or no cluster.
    """
    if workers is not None and workers < 1:
        typer.echo("error: --workers must be >= 1", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    if draws < 1 or min_change <= 0:
        typer.echo("error: --draws must be >= 1 and --min-change > 0", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    console = Console(stderr=True)
    status = None if quiet or not console.is_terminal else console.status("starting")

    def progress(c: dict[str, int]) -> None:
        text = (f"joints: {c['done']} done, {c['running']} running, {c['failed']} failed, "
                f"{c['queued']} queued of {c['total']}")  # fmt: skip
        if status is not None:
            status.update(text)
        elif not quiet:
            typer.echo(text, err=True)

    opts = JobOptions(min_change, tracking_threshold, estimator, draws, seed, report)
    try:
        joints = load_manifest(manifest)
        if status is not None:
            status.start()
        try:
            result = run_fleet(joints, opts, scheduler, workers, progress)
        finally:
            if status is not None:
                status.stop()
    except FleetError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    if report is not None:
        write_fleet_index(result.joints, report, result.wall_s, result.workers)
    if as_json:
        typer.echo(dumps(result.as_dict()))
    else:
        for j in result.joints:
            typer.echo(f"{j.id}: {j.decision} (exit {j.exit_code}, {j.wall_s:.0f} s): {j.reason}")
        s = result.as_dict()["summary"]
        typer.echo(f"{s['ok']} of {s['joints']} joints ok, {len(s['attention'])} need "
                   f"attention; {result.workers} workers, {result.wall_s:.0f} s")  # fmt: skip
    raise typer.Exit(result.exit_code)

"""``calib simulate``: run the closed-loop rig and write a docs/data.md log."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated

import typer

from calib import (
    EXIT_BAD_INPUT,
    LogError,
    ParameterFileError,
    SimConfig,
    from_spec,
    load_params,
    simulate,
    write_run,
)
from calib.cli.logopts import TimeOpt, mapping_for

#: the paper's Table 1 and 2, shipped inside the package (an installed wheel has no
#: datasets/ folder); datasets/params/paper-table1.yaml is the same file
DEFAULT_PARAMS = Path(str(resources.files("calib").joinpath("data", "paper-table1.yaml")))


def run_simulation(
    plant_file: Path,
    controller_file: Path,
    profile: str,
    duration: float,
    out: Path,
    single_worm: bool = False,
    backlash: float | None = None,
    seed: int = 0,
    fmt: str | None = None,
    mapping: Path | None = None,
) -> tuple[float, float]:
    """Simulate and write the log; returns (max tracking error in rad, duration in s)."""
    plant = load_params(plant_file, node=None).plant
    if backlash is not None:
        plant = plant.with_values(backlash=backlash)
    controller = load_params(controller_file, node=None)
    prof, log_duration = from_spec(profile, duration, seed, mapping)
    if log_duration is not None and duration <= 0:
        duration = log_duration
    cfg = SimConfig(single_worm=single_worm)
    res = simulate(
        plant, controller, prof, duration, cfg, seed=seed,
        metadata={"profile": profile, "plant_file": str(plant_file),
                  "controller_file": str(controller_file)},
    )  # fmt: skip
    write_run(res.run, out, fmt)
    return res.max_tracking_error(), duration


def simulate_command(
    out: Annotated[Path, typer.Option("--out", help="run.csv, run.csv.gz or run.mcap")],
    plant: Annotated[Path, typer.Option(help="true plant parameter file")] = DEFAULT_PARAMS,
    controller: Annotated[Path, typer.Option(help="controller parameter file")] = DEFAULT_PARAMS,
    profile: Annotated[
        str, typer.Option(help="eq21, excite, const:TAU or a log to replay")
    ] = "eq21",
    duration: Annotated[
        float, typer.Option(help="simulated time, s (0 = the replayed log's)")
    ] = 30.0,
    single_worm: Annotated[bool, typer.Option("--single-worm", help="alpha worm only")] = False,
    backlash: Annotated[float | None, typer.Option(help="gap, rad at the link")] = None,
    seed: Annotated[int, typer.Option(help="sensor-noise seed")] = 0,
    format: Annotated[
        str | None, typer.Option("--format", help="MCAP layout: json or ros2")
    ] = None,
    map: Annotated[
        Path | None, typer.Option("--map", help="mapping file of a replayed log")
    ] = None,
    time: TimeOpt = None,
) -> None:
    """Run the closed-loop simulator and write a log (docs/data.md) with the plant as truth.

    Exit codes: 0 written; 2 bad input (a parameter file, profile, replayed log or
    option), or the log could not be written.
    """
    try:
        err, duration = run_simulation(
            plant,
            controller,
            profile,
            duration,
            out,
            single_worm,
            backlash,
            seed,
            format,
            mapping_for(map, time),
        )
    except (ParameterFileError, LogError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    except OSError as exc:
        typer.echo(f"error: {exc.filename or out}: file: {exc.strerror}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    typer.echo(f"wrote {out} ({duration:g} s); max tracking error {err:.3e} rad", err=True)

"""``calib measure``: backlash and static deflection from test logs (thin over calib.measure)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from calib import (
    DEFAULT_LEVER_M,
    EXIT_BAD_INPUT,
    WORMS,
    BacklashResult,
    LogError,
    ParameterFileError,
    PlantParams,
    StaticResult,
    load_params,
    measure_backlash,
    measure_static,
    read_run,
)
from calib.cli.logopts import TimeOpt, mapping_for

measure_app = typer.Typer(
    add_completion=False,
    rich_markup_mode=None,
    no_args_is_help=True,
    help="Backlash (reversal test) and end-float / link flexibility (static test) from logs.",
)

LogArg = Annotated[Path, typer.Argument(help="log file (.csv, .csv.gz, .mcap, rosbag2)")]
MapOpt = Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")]
ParamsOpt = Annotated[
    Path | None, typer.Option("--params", help="parameter file for N / r_theta (default Table 1)")
]
LEVER_HELP = f"axis to tool tip, m (default: the log's lever_m, else {DEFAULT_LEVER_M})"
JsonOpt = Annotated[bool, typer.Option("--json", help="one JSON object on stdout, nothing else")]


def _fail(message: object) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def _plant(params: Path | None) -> PlantParams | None:
    return load_params(params, node=None).plant if params is not None else None


def _emit(payload: dict[str, Any]) -> None:
    typer.echo(json.dumps(payload, indent=2, allow_nan=False))


def _fmt(x: float | None, unit: str = "rad", digits: int = 5) -> str:
    return "n/a" if x is None else f"{x:.{digits}g} {unit}"


def _backlash_text(log: Path, r: BacklashResult) -> str:
    lines = [f"{log}: {r.rig}"]
    lines.append(
        f"  backlash b = {_fmt(r.backlash)} +- {_fmt(r.backlash_std, '', 2).strip()} "
        f"(rad at the link)"
    )
    lines.append(
        f"  reversal value B = {_fmt(r.reversal_value)} +- "
        f"{_fmt(r.reversal_value_std, '', 2).strip()}, repeatability R = {_fmt(r.repeatability)}"
    )
    for w, wb in r.per_worm.items():
        lines.append(
            f"  worm {w}: b = {_fmt(wb.backlash)} +- {wb.backlash_std:.2g}, {wb.n_reversals} "
            f"reversal(s), {wb.drive}-driven, ISO from {wb.reversal_source} ({wb.n_dwells} stops)"
        )
    for t in r.per_target:
        lines.append(
            f"    target {t.position:+.4f} rad ({t.worm}): B = {_fmt(t.reversal)}, "
            f"R = {_fmt(t.repeatability)}, {t.n_from_below} up / {t.n_from_above} down"
        )
    lines += [f"  note: {n}" for n in r.notes]
    return "\n".join(lines)


def _static_text(log: Path, r: StaticResult) -> str:
    kind = "force ramp" if r.test_kind == "ramp" else "force steps"
    lines = [
        f"{log}: static test ({kind}), lever {r.lever_m:g} m, end-float from {r.end_float_source}"
    ]
    lines.append(
        f"  end-float: {r.end_float_mm_per_N:.4g} +- {r.end_float_mm_per_N_std:.2g} mm/N at the "
        f"tip = {r.end_float_compliance:.4g} +- {r.end_float_compliance_std:.2g} rad/(N m)"
    )
    lines.append(
        f"  link/shaft: {r.link_mm_per_N:.4g} +- {r.link_mm_per_N_std:.2g} mm/N "
        f"(total {r.total_mm_per_N:.4g} mm/N)"
    )
    play = "n/a" if r.end_float_play is None else f"{r.end_float_play * 1e6:.3g} um"
    play_std = "" if r.end_float_play_std is None else f" +- {r.end_float_play_std * 1e6:.2g} um"
    lines.append(f"  end-float play (worm axial): {play}{play_std}")
    if r.link_hysteresis is not None:
        lines.append(
            f"  hysteresis at the tip: link {r.link_hysteresis * 1e3:.3g} mm, "
            f"end-float {(r.end_float_hysteresis or 0.0) * 1e3:.3g} mm"
        )
    for row in r.table:
        lines.append(
            f"  at {row['force_N']:g} N: total {row['total_mm']:.3f} mm = end-float "
            f"{row['end_float_mm']:.3f} + link/shaft {row['link_mm']:.3f}"
        )
    if r.test_kind == "ramp":
        lines.append(f"  {r.n_steps} force sweeps, {r.n_points} samples fitted")
    else:
        lines.append(f"  {r.n_steps} force steps, {r.n_points} points fitted")
    lines += [f"  note: {n}" for n in r.notes]
    return "\n".join(lines)


@measure_app.command("backlash")
def backlash_command(
    log: LogArg,
    map: MapOpt = None,
    params: ParamsOpt = None,
    worm: Annotated[str | None, typer.Option("--worm", help="alpha or beta (default: all)")] = None,
    as_json: JsonOpt = False,
    time: TimeOpt = None,
) -> None:
    """Lost motion b (play-operator fit), ISO 230-2 reversal value and repeatability.

    From a reversal test or a motion log with worm encoders (phi_alpha/phi_beta).
    Exit codes: 0 measured; 2 bad input (one line on stderr).
    """
    if worm is not None and worm not in WORMS:
        _fail(f"--worm: must be alpha or beta (got {worm!r})")
    try:
        result = measure_backlash(read_run(log, mapping_for(map, time)), _plant(params), worm)
    except (LogError, ParameterFileError) as exc:
        _fail(exc)
    if as_json:
        _emit(result.as_dict())
    else:
        typer.echo(_backlash_text(log, result))


@measure_app.command("static")
def static_command(
    log: LogArg,
    lever: Annotated[float | None, typer.Option("--lever", help=LEVER_HELP)] = None,
    map: MapOpt = None,
    params: ParamsOpt = None,
    as_json: JsonOpt = False,
    time: TimeOpt = None,
) -> None:
    """End-float compliance and play, link/shaft flexibility from a static deflection test.

    A step test (force plateaus) or a slow continuous ramp (0 -> +F -> 0 -> -F -> 0),
    detected from f_tip. Needs f_tip, d_tip and d_axial or theta.

    Exit codes: 0 measured; 2 bad input, one line on stderr (also a force record
    that is neither a step test nor a ramp).
    """
    if lever is not None and not lever > 0.0:
        _fail(f"--lever: must be > 0 m (got {lever!r})")
    try:
        plant = _plant(params)
        run = read_run(log, mapping_for(map, time))
        r_theta = plant.r_theta if plant is not None else None
        result = measure_static(run, lever, r_theta)
    except (LogError, ParameterFileError) as exc:
        _fail(exc)
    if as_json:
        _emit(result.as_dict())
    else:
        typer.echo(_static_text(log, result))

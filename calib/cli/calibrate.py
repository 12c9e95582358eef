"""``calib calibrate`` and ``calib validate``: thin layers over :func:`calib.calibrate` and
:func:`calib.validate`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from calib import (
    ESTIMATORS,
    EXIT_BAD_INPUT,
    EXIT_VALIDATION_FAILED,
    JOB_ESTIMATOR,
    CalibrationInputError,
    CalibrationResult,
    LogError,
    ParameterFileError,
    ValidationResult,
    calibrate,
    data_gate,
    figures_text,
    file_covariance,
    has_user,
    load_params,
    load_runs,
    prior_std,
    validate,
    with_gate,
)
from calib.cli.jobopts import ESTIMATOR_HELP
from calib.cli.jsonout import dumps
from calib.cli.logopts import TimeOpt, mapping_for
from calib.cli.progress import progress_bar, step
from calib.cli.simulate import DEFAULT_PARAMS


def bad_input(message: object) -> NoReturn:
    """One line ``error: ...`` on stderr, exit code 2 (bad input or usage)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def _fmt(x: float | None, unit: str = "") -> str:
    return "-" if x is None else f"{x:.3g}{unit}"


def _gate_text(v: ValidationResult) -> list[str]:
    g = v.data_gate
    if g is None:
        return []
    lines = [f"data gate: {'PASSED' if g.passed else 'FAILED'} (eq 7 residual per regime, "
             f"{len(g.new)} log(s); |bias| must stay within its bound)", "  new file:",
             *figures_text(g.new, "    ")]  # fmt: skip
    if g.old is not None:
        lines += ["  current file:", *figures_text(g.old, "    ")]
    if g.not_gated:
        lines.append(f"  not gated (no user in the log): {', '.join(g.not_gated)}")
    return lines


def _validation_text(v: ValidationResult) -> list[str]:
    closed = v.passed if v.closed_loop_passed is None else v.closed_loop_passed
    lines = [
        *_gate_text(v),
        f"closed loop: {'PASSED' if closed else 'FAILED'} ({v.draws} draws x "
        f"{len(v.inputs)} inputs: {', '.join(v.inputs)})",
        f"  max tracking error  new {_fmt(v.max_tracking_error_rad, ' rad')}"
        f"  old {_fmt(v.old_max_tracking_error_rad, ' rad')}  (criterion {v.criterion_rad:g})",
        f"  rms tracking error  new {_fmt(v.rms_tracking_error_rad, ' rad')}"
        f"  old {_fmt(v.old_rms_tracking_error_rad, ' rad')}",
        f"validation: {'PASSED' if v.passed else 'FAILED'}",
    ]
    lines += [f"  violation: {x}" for x in v.violations[:10]]
    if len(v.violations) > 10:
        lines.append(f"  ... {len(v.violations) - 10} more")
    return lines


def _text(r: CalibrationResult) -> str:
    lines = [f"{'parameter':<22} {'old':>12} {'new':>12} {'std':>10}  updated"]
    old, new = r.current.plant, r.candidate.plant
    for n, value in new.as_dict().items():
        if n in r.updated or n in r.reasons or n in r.std:
            sd = r.std.get(n)
            if n in r.updated and n in r.reasons:
                mark = "derived (moved with mu_d at the file's mu_s/mu_d ratio)"
            elif n in r.updated:
                mark = "yes"
            else:
                mark = f"no ({r.reasons[n]})" if n in r.reasons else "no"
            lines.append(f"{n:<22} {getattr(old, n):12.6g} {value:12.6g} "
                         f"{_fmt(sd):>10}  {mark}")  # fmt: skip
    if r.validation is not None:
        lines += _validation_text(r.validation)
    lines.append(r.message)
    return "\n".join(lines)


def calibrate_command(
    logs: Annotated[list[Path], typer.Argument(help="motion logs (CSV, MCAP, rosbag2)")],
    out: Annotated[Path, typer.Option("--out", help="new parameter file (YAML)")],
    params: Annotated[Path, typer.Option(help="current parameter file")] = DEFAULT_PARAMS,
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    estimator: Annotated[
        str,
        typer.Option(help=ESTIMATOR_HELP),
    ] = JOB_ESTIMATOR,
    backlash: Annotated[Path | None, typer.Option(help="backlash test log")] = None,
    static: Annotated[Path | None, typer.Option(help="static deflection test log")] = None,
    report: Annotated[Path | None, typer.Option(help="write a report here")] = None,
    draws: Annotated[int, typer.Option(help="validation plants drawn")] = 20,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
    force: Annotated[bool, typer.Option(help="write even if validation fails")] = False,
    seed: Annotated[int, typer.Option(help="seed of draws and sensor noise")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bars")] = False,
    node: Annotated[
        str | None, typer.Option(help="node of --params to read and write (default: its only one)")
    ] = None,
    time: TimeOpt = None,
) -> None:
    """Estimate, validate in closed loop, and write an updated parameter file.

    Exit codes: 0 validated and written (or nothing identified: nothing changed);
    1 validation failed (nothing written), or written with --force although it
    failed; 2 bad input (logs, parameter file, mapping, option), or the output or
    the report could not be written.
    """
    if estimator not in ESTIMATORS:
        typer.echo(f"error: --estimator must be one of {', '.join(ESTIMATORS)}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    if draws < 1:
        typer.echo("error: --draws must be >= 1", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    map = mapping_for(map, time)  # type: ignore[assignment]
    try:
        with progress_bar(quiet) as bar:
            r = calibrate(logs, out, params, map, estimator, backlash, static, draws, seed,
                          force, bar, node=node, keep_record=report is not None)  # fmt: skip
    except CalibrationInputError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    except OSError as exc:  # the output could not be written: the old file stands
        typer.echo(f"error: {out}: cannot write ({exc})", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    report_failed = report is not None and not _write_report(r, report, quiet=quiet)
    if as_json:
        typer.echo(dumps(r.as_dict()))
    else:
        typer.echo(_text(r))
    if r.status == "nothing_identified":
        typer.echo(r.message, err=True)
    if r.status == "validation_failed":
        typer.echo(f"error: {r.message}", err=True)
        raise typer.Exit(EXIT_VALIDATION_FAILED)
    if r.status == "forced":
        raise typer.Exit(EXIT_VALIDATION_FAILED)
    if report_failed:
        raise typer.Exit(EXIT_BAD_INPUT)


def _write_report(r: CalibrationResult, path: Path, db: Path | None = None,
                  quiet: bool = False) -> bool:  # fmt: skip
    """Write the report; a failure is one line on stderr (the parameter file stands)."""
    from calib import ReportInputError, write_calibration_report  # matplotlib: on use

    try:
        with progress_bar(quiet) as bar, step(bar, "writing the report"):
            write_calibration_report(r, path, db=db)
    except (ReportInputError, OSError) as exc:
        typer.echo(f"error: report not written: {exc}", err=True)
        return False
    return True


def validate_command(
    params: Annotated[Path, typer.Argument(help="parameter file to validate")],
    plant: Annotated[Path | None, typer.Option(help="true plant to simulate")] = None,
    log: Annotated[
        list[Path] | None, typer.Option("--log", help="log to gate on and replay")
    ] = None,
    current: Annotated[Path | None, typer.Option(help="file to compare with")] = None,
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    draws: Annotated[int, typer.Option(help="plants drawn")] = 20,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
    seed: Annotated[int, typer.Option(help="seed of draws and sensor noise")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bars")] = False,
    time: TimeOpt = None,
) -> None:
    """Validate a parameter file: the data gate on the logs, and the closed loop (see calibrate).

    Exit codes: 0 passed; 1 the file's plant does not explain the logs (the data
    gate) or a closed-loop criterion fails; 2 bad input.
    """
    try:
        pf = load_params(params, node=None)
        truth = load_params(plant, node=None).plant if plant is not None else pf.plant
        cur = load_params(current, node=None) if current is not None else None
        loaded = load_runs(log or [], mapping_for(map, time))
    except (ParameterFileError, LogError) as exc:
        bad_input(exc)
    if loaded.skipped:
        bad_input(loaded.skipped[0])
    if draws < 1:
        typer.echo("error: --draws must be >= 1", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    # without a truth file, the plant is drawn from the file's own covariance (else its
    # std), as calibrate drew it; what it has no std for (never identified) from its
    # prior std (20 %, 50 % epsilon)
    try:
        cov, names = (None, []) if plant is not None else file_covariance(pf)
    except ValueError as exc:
        bad_input(f"{params}: {exc}")
    frozen = ({} if plant is not None else
              {n: sd for n, sd in prior_std(pf).items() if n not in names})  # fmt: skip
    with progress_bar(quiet) as bar:
        v = validate(pf, truth, cov, names, loaded.runs, cur, draws, seed,
                     progress=(lambda d, t: bar("validating", d, t)) if bar else None,
                     frozen_std=frozen)  # fmt: skip
    # the data gate: logs given to validate were not fitted with this file
    runs = loaded.runs
    if runs:
        used = [r for r in runs if has_user(r)]
        skipped = [str(p) for r, p in zip(runs, log or [], strict=True) if not has_user(r)]
        gate = data_gate(pf.plant, used, cur.plant if cur is not None else None,
                         not_gated=skipped)  # fmt: skip
        v = with_gate(v, gate)
    result: dict[str, Any] = v.as_dict()
    if as_json:
        typer.echo(dumps(result))
    else:
        typer.echo("\n".join(_validation_text(v)))
    if not v.passed:
        raise typer.Exit(EXIT_VALIDATION_FAILED)

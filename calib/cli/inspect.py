"""``calib inspect``: what a log holds and what it can be used for."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from calib import (
    EXIT_BAD_INPUT,
    EXIT_SOME_SKIPPED,
    LogError,
    Mapping,
    load_runs,
    summarize,
    with_time,
)
from calib.cli.jsonout import dumps
from calib.cli.logopts import TimeOpt


def inspect_logs(paths: list[Path], mapping: Path | Mapping | None = None) -> dict[str, Any]:
    """Summaries of the readable logs and the one-line reason for each skipped one."""
    loaded = load_runs(paths, mapping)
    return {
        "logs": [summarize(r) for r in loaded.runs],
        "skipped": [{"file": str(e.path), "error": str(e)} for e in loaded.skipped],
    }


def _text(s: dict[str, Any]) -> str:
    lines = [f"{s['file']}  (sha256 {s['sha256'][:12]}...)"]
    lines.append(
        f"  {s['samples']} samples, {s['duration_s']:.3f} s at {s['rate_hz']:.1f} Hz, "
        f"{s['segments']} segment(s)"
    )
    for g in s["gaps"]:
        lines.append(f"  gap of {g['length_s']:.3f} s at t = {g['t']:.3f} s: run split there")
    for name, ch in s["channels"].items():
        lines.append(f"  {name:<12} {ch['unit']:<4} {ch['rate_hz']:.1f} Hz")
    lines.append(
        f"  motion: {100 * s['moving_fraction']:.0f} % of the time, "
        f"{s['direction_changes']} direction change(s), {s['dwells']} dwell(s)"
    )
    for key, value in s["ingest"].items():
        if not key.startswith("rate."):
            lines.append(f"  {key}: {value}")
    for use, v in s["uses"].items():
        lines.append(f"  {use:<9} {'yes' if v['ok'] else 'no '}  {v['why']}")
    if s["metadata"]:
        lines.append("  metadata: " + ", ".join(f"{k}={v}" for k, v in s["metadata"].items()))
    return "\n".join(lines)


def inspect_command(
    logs: Annotated[list[Path], typer.Argument(help="log files (.csv, .csv.gz, .mcap, rosbag2)")],
    map: Annotated[Path | None, typer.Option("--map", help="mapping file (YAML)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
    time: TimeOpt = None,
) -> None:
    """Channels, rates, duration, gaps, motion and uses of each log. Run it on a new log first.

    Exit codes: 0 every log was read; 3 some were skipped; 2 bad input: none could
    be read, or a bad mapping.
    """
    try:
        result = inspect_logs(logs, with_time(map, time))
    except LogError as exc:  # a bad mapping file concerns every log
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    if as_json:
        typer.echo(dumps(result))
    else:
        typer.echo("\n\n".join(_text(s) for s in result["logs"]))
    for skipped in result["skipped"]:
        typer.echo(f"skipped: {skipped['error']}", err=True)
    if not result["logs"]:
        raise typer.Exit(EXIT_BAD_INPUT)
    if result["skipped"]:
        raise typer.Exit(EXIT_SOME_SKIPPED)

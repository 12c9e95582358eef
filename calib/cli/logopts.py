"""Options shared by the commands that read logs: ``--time`` and its mapping."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from calib import LogError, Mapping, with_time

TimeOpt = Annotated[
    str | None,
    typer.Option(
        "--time",
        help="time base of ROS 2 logs: log (receive times, the default) or header (header stamps)",
    ),
]


def mapping_for(map: Path | None, time: str | None, code: int = 2) -> Mapping | Path | None:
    """``--map`` with ``--time`` applied; a bad one is one line on stderr and exit ``code``."""
    try:
        return with_time(map, time)  # type: ignore[return-value]
    except LogError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code) from None


def _show(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
    typer.echo(f"warning: {message}", err=True)


def one_line_warnings() -> None:
    """Warnings (e.g. :class:`calib.io.TimingWarning`) as ``warning: ...`` lines on stderr."""
    warnings.showwarning = _show
    warnings.simplefilter("always", UserWarning)

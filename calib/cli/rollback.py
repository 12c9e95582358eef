"""``calib rollback``: thin layer over :func:`calib.rollback`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calib import default_db, rollback
from calib.cli.jsonout import dumps


def rollback_command(
    params: Annotated[Path, typer.Option(help="the parameter file to restore (in place)")],
    to: Annotated[int, typer.Option("--to", help="version number, as 'calib history' lists")],
    db: Annotated[
        Path | None, typer.Option(help="history database (default: beside --params)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object on stdout")] = False,
) -> None:
    """Restore an earlier version of the parameter file from the history database.

    The version is restored byte for byte through the same atomic write as an
    update, under the job's lock; the replaced file is kept as a numbered copy,
    and the rollback is recorded in the history (so it can be undone).

    Exit codes: 0 restored, or already that version; 2 bad configuration (no such
    file, database or version; a version of another file); 3 a job holds the lock.
    """
    r = rollback(params, db or default_db(params), to)
    if as_json:
        typer.echo(dumps(r.as_dict()))
    else:
        typer.echo(f"{r.decision}: {r.reason}")
    if r.exit_code != 0 and not as_json:
        typer.echo(f"error: {r.reason}", err=True)
    raise typer.Exit(r.exit_code)

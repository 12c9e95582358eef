"""The job database as a record holds it: read only, never created or changed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from calib.history import HistoryError, read_only
from calib.record import CalibrationRecord, RecordInputError


def read_history(db: Path, until_job: int | None = None) -> dict[str, Any]:
    """Jobs, batch estimates and trajectories (up to ``until_job``), with ``db``."""
    try:
        rows = read_only(db, until_job)
    except HistoryError as exc:
        raise RecordInputError(str(exc)) from None
    rows.pop("record", None)
    return {"db": str(db), **rows}


def record_from_history(db: str | Path, job_id: int | None = None) -> CalibrationRecord:
    """The calibration record kept with job ``job_id`` (default: the latest that has one)."""
    try:
        got = read_only(Path(db), job_id).get("record")
    except HistoryError as exc:
        raise RecordInputError(str(exc)) from None
    if got is None or (job_id is not None and got["job_id"] != job_id):
        which = "any job" if job_id is None else f"job {job_id}"
        raise RecordInputError(f"{db}: no calibration record kept for {which}")
    return CalibrationRecord.from_json(got["json"])

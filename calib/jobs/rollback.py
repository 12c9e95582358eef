"""Roll a parameter file back to a version kept in the history database.

Every job that replaced the file stored the text it replaced (``previous``) and
the text it wrote (``written``); ``calib history`` lists them as numbered
versions. ``rollback(params, db, version)`` restores one byte for byte, under the
same per-file lock as the scheduled job and through the same atomic write. The
file it replaces is kept as a numbered copy beside it (as an update does), and
the rollback is recorded as a job (decision ``rolled_back``) with both texts, so
a rollback can itself be undone.

Exit codes: 0 restored (or already that version); 2 bad configuration (no such
file, database or version, a version of another file, a stored text that no
longer matches its digest or is not a parameter file); 3 another job holds the lock.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from calib import __version__
from calib.atomic import atomic_write_text, numbered_copy
from calib.exitcodes import EXIT_BAD_CONFIG, EXIT_LOCKED, EXIT_OK
from calib.history import History, HistoryError, JobRecord
from calib.jobs.lock import LockedError, job_lock
from calib.model.params import ParameterFileError, params_from_yaml_dict


@dataclass
class RollbackResult:
    """What a rollback did; ``as_dict`` is the CLI's ``--json`` object."""

    exit_code: int
    decision: str  # rolled_back | no_change | bad_config | locked
    reason: str
    version: int | None = None
    job_id: int | None = None
    previous_copy: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def rollback(params: str | Path, db: str | Path, version: int,
             now: Callable[[], datetime] | None = None) -> RollbackResult:  # fmt: skip
    """Restore version ``version`` of ``params`` from ``db`` (module docstring). Never raises."""
    params, db = Path(params), Path(db)
    clock = now or (lambda: datetime.now(UTC))
    if not params.is_file():
        return RollbackResult(EXIT_BAD_CONFIG, "bad_config", f"{params}: file: not found")
    if not db.is_file():
        return RollbackResult(EXIT_BAD_CONFIG, "bad_config", f"{db}: no such history database")
    try:
        with job_lock(params), History(db) as h:
            return _restore(params, h, version, clock)
    except LockedError as exc:
        return RollbackResult(EXIT_LOCKED, "locked", str(exc))
    except HistoryError as exc:
        return RollbackResult(EXIT_BAD_CONFIG, "bad_config", str(exc))


def _restore(params: Path, h: History, version: int,
             clock: Callable[[], datetime]) -> RollbackResult:  # fmt: skip
    def bad(reason: str) -> RollbackResult:
        return RollbackResult(EXIT_BAD_CONFIG, "bad_config", reason, version)

    rows = h.param_files(version)
    if not rows:
        return bad(f"{h.path}: no version {version} (calib history --db {h.path} lists them)")
    row = rows[0]
    stored = Path(row["path"])  # a relative path is the job's: compare names then
    same = (
        stored.resolve() == params.resolve()
        if stored.is_absolute()
        else (stored.name == params.name)
    )
    if not same:
        return bad(f"{h.path}: version {version} is of {row['path']}, not {params}")
    text = row["content"]
    if _sha(text) != row["sha256"]:
        return bad(f"{h.path}: version {version}: stored text does not match its sha256")
    try:
        params_from_yaml_dict(params, yaml.safe_load(text))
    except (ParameterFileError, yaml.YAMLError) as exc:
        return bad(f"{h.path}: version {version} is not a parameter file ({exc})".split("\n")[0])
    started = clock().strftime("%Y-%m-%dT%H:%M:%SZ")
    old = params.read_text(encoding="utf-8")
    if old == text:
        return RollbackResult(EXIT_OK, "no_change", f"{params} is version {version} already",
                              version)  # fmt: skip
    copy = numbered_copy(params, old.encode())
    atomic_write_text(params, text)
    reason = (f"restored version {version} ({row['role']} by job {row['job_id']}, "
              f"{row['started_utc']}); the replaced file kept as {copy}")  # fmt: skip
    files = [
        {"role": "previous", "path": str(params), "sha256": _sha(old), "content": old},
        {"role": "written", "path": str(params), "sha256": row["sha256"], "content": text},
    ]
    jid = h.record(JobRecord(started, clock().strftime("%Y-%m-%dT%H:%M:%SZ"), str(params),
                             _sha(old), "rolled_back", reason, EXIT_OK, __version__, [], [], [],
                             None, files))  # fmt: skip
    return RollbackResult(EXIT_OK, "rolled_back", reason, version, jid, str(copy))

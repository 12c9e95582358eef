"""History database of the recalibration job (SQLite, stdlib ``sqlite3``).

Below every package but ``record``: ``calib.jobs`` writes it, ``calib.evidence`` (so the
report) reads it (:func:`read_only`), without importing the jobs.

Schema version in ``PRAGMA user_version`` (migrations in ``_MIGRATIONS``). One job
writes everything it decided in one transaction, so a job killed at any point
leaves either all of its records or none. Tables:

- ``jobs``: one row per job run: times, parameter file, decision, exit code;
- ``logs``: every log seen, by sha256 (a renamed file is not processed twice):
  path, job, ``processed`` or ``skipped`` with the error;
- ``estimates``: per job, per scope (``log`` with its sha256, or ``batch``), per
  parameter: value, std, identified;
- ``trajectories``: the EKF's parameter trajectories within each log (drift);
- ``validations``: the closed-loop validation of each candidate;
- ``param_files``: the text and sha256 of every parameter file replaced and
  written, so any earlier file can be restored from the database alone.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

SCHEMA_VERSION = 2
#: ``PRAGMA application_id`` of this tool's databases ("DWC1"): another
#: application's SQLite file is refused, never taken over
APPLICATION_ID = 0x44574331
#: the tables of schema 1: a file with exactly these and no application id was
#: written by a version of this tool from before the id
OUR_TABLES = frozenset({"jobs", "logs", "estimates", "trajectories", "validations",
                        "param_files"})  # fmt: skip

_MIGRATIONS = {
    1: """
    CREATE TABLE jobs (
        id INTEGER PRIMARY KEY,
        started_utc TEXT NOT NULL,
        finished_utc TEXT,
        params_path TEXT NOT NULL,
        params_sha256 TEXT,
        decision TEXT,
        reason TEXT,
        exit_code INTEGER,
        tool_version TEXT
    );
    CREATE TABLE logs (
        sha256 TEXT PRIMARY KEY,
        path TEXT NOT NULL,
        job_id INTEGER NOT NULL REFERENCES jobs(id),
        status TEXT NOT NULL CHECK (status IN ('processed', 'skipped')),
        error TEXT,
        duration_s REAL,
        max_tracking_error_rad REAL
    );
    CREATE TABLE estimates (
        job_id INTEGER NOT NULL REFERENCES jobs(id),
        scope TEXT NOT NULL CHECK (scope IN ('log', 'batch')),
        log_sha256 TEXT,
        param TEXT NOT NULL,
        value REAL NOT NULL,
        std REAL,
        identified INTEGER NOT NULL,
        current REAL
    );
    CREATE INDEX estimates_param ON estimates(param, job_id);
    CREATE TABLE trajectories (
        job_id INTEGER NOT NULL REFERENCES jobs(id),
        log_sha256 TEXT NOT NULL,
        param TEXT NOT NULL,
        t REAL NOT NULL,
        value REAL NOT NULL,
        std REAL
    );
    CREATE TABLE validations (
        job_id INTEGER NOT NULL REFERENCES jobs(id),
        passed INTEGER NOT NULL,
        max_tracking_error_rad REAL,
        old_max_tracking_error_rad REAL,
        fit_percent REAL,
        detail TEXT
    );
    CREATE TABLE param_files (
        id INTEGER PRIMARY KEY,
        job_id INTEGER NOT NULL REFERENCES jobs(id),
        role TEXT NOT NULL CHECK (role IN ('previous', 'written')),
        path TEXT NOT NULL,
        sha256 TEXT NOT NULL,
        content TEXT NOT NULL
    );
    """,
    # the calibration record of a job (calib/record.py, JSON): what its report draws
    2: """
    CREATE TABLE records (
        job_id INTEGER PRIMARY KEY REFERENCES jobs(id),
        record TEXT NOT NULL
    );
    """,
}


def default_db(params: str | Path) -> Path:
    """The history database of a parameter file when none is given: ``NAME.history.sqlite``."""
    params = Path(params)
    return params.with_name(params.name.split(".")[0] + ".history.sqlite")


def safe_text(text: str | None) -> str | None:
    """``text`` with undecodable file-name bytes as ``\\xNN`` (SQLite takes UTF-8 only).

    A file name that is not UTF-8 reaches Python with surrogate escapes, which
    SQLite refuses (fuzz audit R6); the log is still processed and named.
    """
    if text is None:
        return None
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


class HistoryError(RuntimeError):
    """The database cannot be used (newer schema, not a database). One line."""


@dataclass
class JobRecord:
    """Everything one job decided, written in one transaction by :meth:`History.record`."""

    started_utc: str
    finished_utc: str
    params_path: str
    params_sha256: str | None
    decision: str  # nothing_to_do | no_change | updated | validation_failed
    reason: str
    exit_code: int
    tool_version: str
    logs: list[dict[str, Any]]  # sha256, path, status, error, duration_s, max_tracking...
    estimates: list[dict[str, Any]]  # scope, log_sha256, param, value, std, identified, current
    trajectories: list[dict[str, Any]]  # log_sha256, param, t (list), value (list), std (list)
    validation: dict[str, Any] | None
    param_files: list[dict[str, Any]]  # role, path, sha256, content


class History:
    """The job's SQLite database; ``with History(path) as h:`` opens and migrates it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.db: sqlite3.Connection | None = None

    def __enter__(self) -> History:
        """Open, check and migrate the database; :class:`HistoryError` if it is unusable.

        Before anything is written to it (WAL mode, the schema) the file must pass
        ``PRAGMA quick_check`` and be ours or empty; then one write (the application
        id) proves it writable, so a job never replaces the parameter file only to
        fail at recording it (fuzz audit R1-R3).
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self._check_ours()
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.execute("PRAGMA foreign_keys=ON")
            self._migrate()
            with self.transaction() as c:  # the write probe
                c.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        except sqlite3.DatabaseError as exc:
            self.__exit__()
            raise HistoryError(f"{self.path}: not a usable history database ({exc})") from None
        except HistoryError:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self.db is not None:
            self.db.close()
            self.db = None

    @property
    def conn(self) -> sqlite3.Connection:
        if self.db is None:
            raise RuntimeError("History used outside 'with'")
        return self.db

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        c = self.conn
        c.execute("BEGIN IMMEDIATE")
        try:
            yield c
        except BaseException:
            c.execute("ROLLBACK")
            raise
        c.execute("COMMIT")

    def _check_ours(self) -> None:
        """Refuse a damaged file or another application's (reads only: left as it was)."""
        c = self.conn
        try:
            check = [r[0] for r in c.execute("PRAGMA quick_check").fetchall()]
        except sqlite3.DatabaseError as exc:
            if "not a database" in str(exc):
                raise
            check = [str(exc)]
        if check != ["ok"]:
            raise HistoryError(f"{self.path}: damaged database (PRAGMA quick_check: {check[0]})")
        app = c.execute("PRAGMA application_id").fetchone()[0]
        if app == APPLICATION_ID:
            return
        tables = {r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
                  if not r[0].startswith("sqlite_")}  # fmt: skip
        version = c.execute("PRAGMA user_version").fetchone()[0]
        if app == 0 and (not tables or (tables - {"records"} == OUR_TABLES and version >= 1)):
            return  # new or empty, or ours from before the application id
        raise HistoryError(
            f"{self.path}: not a dualworm-calib history database (application_id {app:#x}, "
            f"user_version {version}, {len(tables)} other tables); left unchanged"
        )

    def _migrate(self) -> None:
        version = self.conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise HistoryError(
                f"{self.path}: schema version {version} is newer than this tool's "
                f"{SCHEMA_VERSION}; upgrade dualworm-calib"
            )
        for v in range(version + 1, SCHEMA_VERSION + 1):
            with self.transaction() as c:
                for stmt in _MIGRATIONS[v].split(";"):
                    if stmt.strip():
                        c.execute(stmt)
                c.execute(f"PRAGMA user_version = {v}")

    # ------------------------------------------------------------------ reads
    def known(self, sha256s: Sequence[str]) -> set[str]:
        """Which of these log digests the database has seen (processed or skipped)."""
        out: set[str] = set()
        rows = self.conn.execute("SELECT sha256 FROM logs").fetchall()
        have = {r[0] for r in rows}
        for s in sha256s:
            if s in have:
                out.add(s)
        return out

    def last_written(self, params_path: str) -> dict[str, Any] | None:
        row = self.conn.execute(
            "SELECT job_id, sha256, path FROM param_files WHERE role = 'written' "
            "AND path = ? ORDER BY id DESC LIMIT 1",
            (safe_text(params_path),),
        ).fetchone()
        return None if row is None else {"job_id": row[0], "sha256": row[1], "path": row[2]}

    def jobs(self) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT * FROM jobs ORDER BY id")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def estimates(self, param: str | None = None, scope: str | None = None) -> list[dict]:
        q = (
            "SELECT e.job_id, j.started_utc, j.decision, e.scope, e.log_sha256, l.path, "
            "e.param, e.value, e.std, e.identified, e.current FROM estimates e "
            "JOIN jobs j ON j.id = e.job_id LEFT JOIN logs l ON l.sha256 = e.log_sha256"
        )
        where, args = [], []
        if param is not None:
            where.append("e.param = ?")
            args.append(param)
        if scope is not None:
            where.append("e.scope = ?")
            args.append(scope)
        if where:
            q += " WHERE " + " AND ".join(where)
        q += " ORDER BY e.job_id, e.scope, e.param"
        cur = self.conn.execute(q, args)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def trajectories(self, param: str | None = None) -> list[dict]:
        q = "SELECT job_id, log_sha256, param, t, value, std FROM trajectories"
        args: list[Any] = []
        if param is not None:
            q += " WHERE param = ?"
            args.append(param)
        cur = self.conn.execute(q + " ORDER BY job_id, log_sha256, param, t", args)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def logs(self) -> list[dict]:
        cur = self.conn.execute("SELECT * FROM logs ORDER BY job_id, path")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def param_files(self, version: int | None = None) -> list[dict[str, Any]]:
        """The parameter file versions (every file a job replaced or wrote), oldest first.

        A version's number is its row id; ``content`` is the file's text.
        """
        q = (
            "SELECT f.id AS version, f.job_id, j.started_utc, j.decision, f.role, f.path, "
            "f.sha256, f.content FROM param_files f JOIN jobs j ON j.id = f.job_id"
        )
        args: tuple[int, ...] = ()
        if version is not None:
            q, args = q + " WHERE f.id = ?", (version,)
        cur = self.conn.execute(q + " ORDER BY f.id", args)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    # ------------------------------------------------------------------ write
    def record(self, job: JobRecord) -> int:
        """Write one job and everything it decided in one transaction; returns its id."""
        with self.transaction() as c:
            cur = c.execute(
                "INSERT INTO jobs (started_utc, finished_utc, params_path, params_sha256, "
                "decision, reason, exit_code, tool_version) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (job.started_utc, job.finished_utc, safe_text(job.params_path),
                 job.params_sha256, job.decision, safe_text(job.reason), job.exit_code,
                 job.tool_version),
            )  # fmt: skip
            jid = int(cur.lastrowid)
            c.executemany(
                "INSERT INTO logs (sha256, path, job_id, status, error, duration_s, "
                "max_tracking_error_rad) VALUES (?, ?, ?, ?, ?, ?, ?)",
                [(g["sha256"], safe_text(g["path"]), jid, g["status"], safe_text(g.get("error")),
                  g.get("duration_s"), g.get("max_tracking_error_rad")) for g in job.logs],
            )  # fmt: skip
            c.executemany(
                "INSERT INTO estimates (job_id, scope, log_sha256, param, value, std, "
                "identified, current) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [(jid, e["scope"], e.get("log_sha256"), e["param"], e["value"], e.get("std"),
                  int(bool(e["identified"])), e.get("current")) for e in job.estimates],
            )  # fmt: skip
            for tr in job.trajectories:
                c.executemany(
                    "INSERT INTO trajectories (job_id, log_sha256, param, t, value, std) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    [(jid, tr["log_sha256"], tr["param"], float(t), float(v),
                      None if s is None else float(s))
                     for t, v, s in zip(tr["t"], tr["value"], tr["std"], strict=True)],
                )  # fmt: skip
            if job.validation is not None:
                v = job.validation
                c.execute(
                    "INSERT INTO validations (job_id, passed, max_tracking_error_rad, "
                    "old_max_tracking_error_rad, fit_percent, detail) VALUES (?, ?, ?, ?, ?, ?)",
                    (jid, int(bool(v["passed"])), v.get("max_tracking_error_rad"),
                     v.get("old_max_tracking_error_rad"), v.get("fit_percent"),
                     json.dumps(v, default=str)),
                )  # fmt: skip
            c.executemany(
                "INSERT INTO param_files (job_id, role, path, sha256, content) "
                "VALUES (?, ?, ?, ?, ?)",
                [(jid, f["role"], safe_text(f["path"]), f["sha256"], f["content"])
                 for f in job.param_files],
            )  # fmt: skip
        return jid

    def save_record(self, job_id: int, record_json: str) -> None:
        """Keep a job's calibration record (calib.record.CalibrationRecord.to_json)."""
        with self.transaction() as c:
            c.execute("INSERT OR REPLACE INTO records (job_id, record) VALUES (?, ?)",
                      (job_id, record_json))  # fmt: skip

    def record_json(self, job_id: int | None = None) -> tuple[int, str] | None:
        """(job id, record JSON) of ``job_id``, or of the latest job with one; None: none."""
        q = "SELECT job_id, record FROM records"
        args: tuple[int, ...] = ()
        if job_id is not None:
            q, args = q + " WHERE job_id = ?", (job_id,)
        row = self.conn.execute(q + " ORDER BY job_id DESC LIMIT 1", args).fetchone()
        return None if row is None else (int(row[0]), str(row[1]))


def read_only(db: Path, until_job: int | None = None) -> dict[str, Any]:
    """Jobs, batch estimates and trajectories of ``db`` (up to ``until_job``), read only.

    Raises HistoryError: no such file, not a history database, a newer schema.
    """
    if not db.is_file():
        raise HistoryError(f"{db}: no such history database")
    uri = f"file:{quote(str(db.resolve()))}?mode=ro"
    try:
        conn = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise HistoryError(f"{db}: cannot open the history database ({exc})") from None
    try:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version == 0:
            raise HistoryError(f"{db}: not a history database (no schema)")
        if version > SCHEMA_VERSION:
            raise HistoryError(
                f"{db}: schema version {version} is newer than this tool's "
                f"{SCHEMA_VERSION}; upgrade dualworm-calib"
            )
        h = History(db)
        h.db = conn
        rows = {"jobs": h.jobs(), "estimates": h.estimates(scope="batch"),
                "trajectories": h.trajectories()}  # fmt: skip
        if version >= 2:
            got = h.record_json(until_job)
            rows["record"] = None if got is None else {"job_id": got[0], "json": got[1]}
        if until_job is not None:
            rows = {k: [r for r in v if r.get("job_id", r.get("id")) <= until_job]
                    if isinstance(v, list) else v for k, v in rows.items()}  # fmt: skip
        return rows
    except sqlite3.DatabaseError as exc:
        raise HistoryError(f"{db}: not a usable history database ({exc})") from None
    finally:
        conn.close()

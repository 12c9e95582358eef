"""The scheduled job's database checked before anything is written (fuzz audit
R1-R3, R6 of the robustness audit, issue 16): a read-only, foreign or damaged database is
refused with one line and exit 2, and neither it nor the parameter file changes."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest
from typer.testing import CliRunner

import calib.history as history_mod
from calib.cli.main import app
from calib.history import APPLICATION_ID, History, safe_text
from calib.jobs.recalibrate import EXIT_BAD_CONFIG, recalibrate
from tests.conftest import DATASETS

WORN = DATASETS / "params" / "worn-truth.yaml"
runner = CliRunner()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def joint(tmp_path: Path) -> tuple[Path, Path]:
    """A logs folder with one shipped log, and a parameter file."""
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copyfile(DATASETS / "logs" / "worn-excite.mcap", logs / "worn-excite.mcap")
    params = tmp_path / "joint.yaml"
    shutil.copyfile(DATASETS / "params" / "paper-table1.yaml", params)
    return logs, params


def _refused(logs: Path, params: Path, db: Path, text: str) -> None:
    before_params, before_db = params.read_bytes(), _digest(db)
    r = recalibrate(logs, params, db, draws=2)
    assert (r.exit_code, r.decision) == (EXIT_BAD_CONFIG, "bad_config"), r.reason
    assert text in r.reason and "\n" not in r.reason, r.reason
    assert params.read_bytes() == before_params
    assert _digest(db) == before_db  # byte-identical
    assert not list(params.parent.glob("joint.1.yaml"))


def test_R1_a_read_only_database_is_refused_before_the_file_is_replaced(joint, monkeypatch):
    """Root ignores mode 0444, so the database is opened read-only as SQLite opens a
    file it may not write: the job used to replace P.yaml, then fail at recording."""
    logs, params = joint
    db = params.with_name("joint.history.sqlite")
    with History(db):
        pass
    real = sqlite3.connect

    def read_only(path, **kw):
        return real(f"file:{path}?mode=ro", uri=True, **kw)

    monkeypatch.setattr(history_mod.sqlite3, "connect", read_only)
    _refused(logs, params, db, "readonly database")


@pytest.mark.parametrize("user_version", [0, 1])
def test_R2_another_applications_database_is_refused_and_left_byte_identical(joint, user_version):
    logs, params = joint
    db = params.with_name("other.sqlite")
    with closing(sqlite3.connect(db)) as c, c:
        c.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)")
        c.execute("INSERT INTO notes (text) VALUES ('keep me')")
        c.execute(f"PRAGMA user_version = {user_version}")
    _refused(logs, params, db, "not a dualworm-calib history database")
    res = runner.invoke(app, ["history", "--db", str(db)])
    assert res.exit_code == EXIT_BAD_CONFIG
    assert "not a dualworm-calib history database" in res.output


def test_R2_ours_and_empty_databases_are_used_and_claimed(tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    legacy = tmp_path / "legacy.sqlite"  # schema 1 from before the application id
    with History(legacy) as h:
        h.conn.execute("PRAGMA application_id = 0")
    for db in (empty, legacy):
        with History(db) as h:
            assert h.conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
            assert h.jobs() == []


def test_R3_a_damaged_database_is_refused_before_the_job_runs(joint):
    logs, params = joint
    db = params.with_name("joint.history.sqlite")
    with History(db) as h:
        h.conn.execute("PRAGMA journal_mode=DELETE")
        h.conn.executemany("INSERT INTO jobs (started_utc, params_path) VALUES (?, ?)",
                           [("2026-12-01T00:00:00Z", "x" * 500)] * 200)  # fmt: skip
    raw = bytearray(db.read_bytes())
    page = 4096
    assert len(raw) > 20 * page
    raw[-page:] = b"\xa5" * page  # the file header is valid, a page of the jobs table is not
    db.write_bytes(bytes(raw))
    _refused(logs, params, db, "damaged database")


def test_R6_a_file_name_that_is_not_utf8_is_stored_safely(tmp_path):
    name = (tmp_path / b"day\xff.csv".decode("utf-8", "surrogateescape")).as_posix()
    assert safe_text(name).endswith("day\\xff.csv")
    assert safe_text("plain") == "plain" and safe_text(None) is None
    logs = tmp_path / "logs"
    logs.mkdir()
    odd = logs / b"day\xff.csv.gz".decode("utf-8", "surrogateescape")
    shutil.copyfile(DATASETS / "logs" / "worn-eq21.csv.gz", odd)
    params = tmp_path / "joint.yaml"
    shutil.copyfile(WORN, params)
    db = tmp_path / "h.sqlite"
    r = recalibrate(logs, params, db, draws=2)
    assert r.exit_code in (0, 1) and r.new_logs == [str(odd)], r.reason
    with History(db) as h:
        assert [Path(g["path"]).name for g in h.logs()] == ["day\\xff.csv.gz"]


def test_R4_R5_odd_entries_in_the_logs_folder_are_skipped_and_named(tmp_path):
    """A symlink loop, a dangling link and a FIFO named like a log: each skipped with its
    reason, never a hang or an aborted job; the good log is processed."""
    import os

    logs = tmp_path / "logs"
    logs.mkdir()
    good = logs / "day0.csv.gz"
    shutil.copyfile(DATASETS / "logs" / "worn-eq21.csv.gz", good)
    (logs / "loop.csv").symlink_to(logs / "loop.csv")
    (logs / "dangling.mcap").symlink_to(tmp_path / "gone.mcap")
    os.mkfifo(logs / "pipe.csv")
    params = tmp_path / "joint.yaml"
    shutil.copyfile(WORN, params)
    r = recalibrate(logs, params, tmp_path / "h.sqlite", draws=2)
    assert r.exit_code in (0, 1) and r.new_logs == [str(good)], r.reason
    assert sorted(Path(s["file"]).name for s in r.skipped) == [
        "dangling.mcap", "loop.csv", "pipe.csv"]  # fmt: skip
    for s in r.skipped:
        assert "\n" not in s["error"] and s["error"].startswith(s["file"])

"""The recalibration job's history database and ``calib history``."""

from __future__ import annotations

import json
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.history import SCHEMA_VERSION, History, HistoryError, JobRecord

runner = CliRunner()
TABLES = ("jobs", "logs", "estimates", "trajectories", "validations", "param_files")


def _job(decision: str, n: int, mu_d: float, current: float, **over) -> JobRecord:
    """A job record with one log, batch estimates of two parameters and a trajectory."""
    sha = f"{n:064x}"
    fields = dict(
        started_utc=f"2026-01-0{n}T02:00:00Z", finished_utc=f"2026-01-0{n}T02:01:00Z",
        params_path="/etc/rig/params.yaml", params_sha256="ab" * 32, decision=decision,
        reason=f"{decision} on day {n}", exit_code=0, tool_version="0.1.0",
        logs=[{"sha256": sha, "path": f"/logs/day{n}.csv", "status": "processed",
               "duration_s": 60.0, "max_tracking_error_rad": 3e-4}],
        estimates=[
            {"scope": "batch", "log_sha256": None, "param": "mu_d_alpha", "value": mu_d,
             "std": 2e-4, "identified": True, "current": current},
            {"scope": "batch", "log_sha256": None, "param": "mu_s_alpha", "value": 0.15,
             "std": None, "identified": False, "current": 0.15},
            {"scope": "log", "log_sha256": sha, "param": "mu_d_alpha", "value": mu_d,
             "std": 2e-4, "identified": True, "current": current},
        ],
        trajectories=[{"log_sha256": sha, "param": "mu_d_alpha", "t": [0.0, 30.0, 60.0],
                       "value": [current, mu_d, mu_d], "std": [1e-2, 1e-3, None]}],
        validation=None,
        param_files=[],
    )  # fmt: skip
    if decision == "updated":
        fields["validation"] = {
            "passed": True,
            "max_tracking_error_rad": 3.5e-4,
            "old_max_tracking_error_rad": 3.6e-4,
            "fit_percent": 20.0,
        }
        fields["param_files"] = [
            {"role": "previous", "path": "/etc/rig/params.yaml", "sha256": "ab" * 32,
             "content": "old: 1\n"},
            {"role": "written", "path": "/etc/rig/params.yaml", "sha256": "cd" * 32,
             "content": "new: 2\n"},
        ]  # fmt: skip
    fields.update(over)
    return JobRecord(**fields)


def _counts(db: Path) -> dict[str, int]:
    with closing(sqlite3.connect(db)) as c:
        return {t: c.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in TABLES}


@pytest.fixture
def db(tmp_path) -> Path:
    """Two jobs: day 1 no change, day 2 an update of mu_d_alpha."""
    path = tmp_path / "history.sqlite"
    with History(path) as h:
        h.record(_job("no_change", 1, 0.12505, 0.125))
        h.record(_job("updated", 2, 0.1328, 0.125))
    return path


def test_new_database_has_the_schema_version_and_all_tables(tmp_path):
    path = tmp_path / "sub" / "h.sqlite"  # the folder is created
    with History(path):
        pass
    with closing(sqlite3.connect(path)) as c:
        assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        names = {r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert set(TABLES) <= names
    with History(path) as h:  # reopening migrates nothing and keeps the version
        assert h.jobs() == []
    with closing(sqlite3.connect(path)) as c:
        assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION


def test_a_schema_1_database_gains_the_records_table_and_keeps_its_jobs(db):
    """Schema 2 keeps each job's calibration record (what its report draws)."""
    with closing(sqlite3.connect(db)) as c:
        c.execute("DROP TABLE records")
        c.execute("PRAGMA user_version = 1")
    with History(db) as h:
        jobs = h.jobs()
        assert jobs and h.record_json() is None
        h.save_record(jobs[-1]["id"], '{"version": 1}')
        assert h.record_json() == (jobs[-1]["id"], '{"version": 1}')
        assert h.record_json(jobs[0]["id"]) is None  # the first job kept none
    with closing(sqlite3.connect(db)) as c:
        assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 2


def test_a_newer_schema_is_refused_with_one_line(db):
    with closing(sqlite3.connect(db)) as c:
        c.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(HistoryError) as info:
        History(db).__enter__()
    msg = str(info.value)
    assert "\n" not in msg and str(db) in msg and "newer" in msg
    res = runner.invoke(app, ["history", "--db", str(db)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [f"error: {msg}"]


def test_a_file_that_is_not_a_database_is_refused(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"definitely not sqlite\n" * 200)
    with pytest.raises(HistoryError, match="not a usable history database"):
        History(junk).__enter__()


def test_record_is_all_or_nothing(db):
    before = _counts(db)
    # a failure in the middle (estimates: CHECK on scope, after the job and its log rows)
    middle = _job("no_change", 3, 0.14, 0.1328)
    middle.estimates[1]["scope"] = "weekly"
    # and one at the very end (param_files: CHECK on role, the last statement)
    last = _job("updated", 4, 0.14, 0.1328)
    last.param_files[-1]["role"] = "newest"
    with History(db) as h:
        for bad in (middle, last):
            with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
                h.record(bad)
        assert [j["id"] for j in h.jobs()] == [1, 2]
        assert h.known([f"{3:064x}", f"{4:064x}"]) == set()  # their logs would be redone
        # the connection is usable afterwards: a good record goes in
        assert h.record(_job("no_change", 5, 0.1329, 0.1328)) == 3
    # only the good job's rows were added (1 job, 1 log, 3 estimates, 3 trajectory points)
    added = {"jobs": 1, "logs": 1, "estimates": 3, "trajectories": 3}
    assert _counts(db) == {t: before[t] + added.get(t, 0) for t in TABLES}
    with closing(sqlite3.connect(db)) as c:
        assert c.execute("SELECT count(*) FROM estimates WHERE value = 0.14").fetchone() == (0,)
        assert c.execute("SELECT count(*) FROM param_files WHERE role = 'newest'").fetchone() == (
            0,
        )


def test_a_log_row_violating_its_check_fails_the_whole_record(db):
    before = _counts(db)
    with History(db) as h:
        with pytest.raises(sqlite3.IntegrityError):
            bad_log = {"sha256": "e" * 64, "path": "/x.csv", "status": "eaten"}
            h.record(_job("no_change", 3, 0.14, 0.1328, logs=[bad_log]))
    assert _counts(db) == before


def test_reads_filter_and_join(db):
    with History(db) as h:
        assert [j["decision"] for j in h.jobs()] == ["no_change", "updated"]
        batch = h.estimates("mu_d_alpha", "batch")
        assert [(e["job_id"], e["value"], e["decision"]) for e in batch] == [
            (1, 0.12505, "no_change"), (2, 0.1328, "updated")]  # fmt: skip
        per_log = h.estimates(scope="log")
        assert [e["path"] for e in per_log] == ["/logs/day1.csv", "/logs/day2.csv"]
        assert {e["param"] for e in h.estimates(scope="batch")} == {"mu_d_alpha", "mu_s_alpha"}
        traj = h.trajectories("mu_d_alpha")
        assert len(traj) == 6 and traj[2]["std"] is None  # a missing std stays missing
        assert h.trajectories("mu_s_alpha") == []
        assert h.known([f"{1:064x}", "f" * 64]) == {f"{1:064x}"}
        assert h.last_written("/etc/rig/params.yaml") == {
            "job_id": 2, "sha256": "cd" * 32, "path": "/etc/rig/params.yaml"}  # fmt: skip


def test_history_json(db):
    res = runner.invoke(app, ["history", "--db", str(db), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert [j["decision"] for j in out["jobs"]] == ["no_change", "updated"]
    assert {e["scope"] for e in out["estimates"]} == {"batch"}
    assert {e["param"] for e in out["estimates"]} == {"mu_d_alpha", "mu_s_alpha"}
    assert len(out["logs"]) == 2

    res = runner.invoke(app, ["history", "--db", str(db), "--json", "--param", "mu_d_alpha"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert [(e["param"], e["job_id"]) for e in out["estimates"]] == [
        ("mu_d_alpha", 1), ("mu_d_alpha", 2)]  # fmt: skip


def test_history_text_marks_the_updates(db):
    res = runner.invoke(app, ["history", "--db", str(db)])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    job_lines = [ln for ln in lines if "on day" in ln]
    assert len(job_lines) == 2
    assert job_lines[0].startswith("   1 ") and "no_change" in job_lines[0]
    assert job_lines[1].startswith("   2*") and "updated" in job_lines[1]
    assert "mu_d_alpha" in lines and "mu_s_alpha" in lines
    section = lines[lines.index("mu_d_alpha") + 2 : lines.index("mu_d_alpha") + 4]
    assert section[0].split()[:3] == ["1", "0.125", "0.12505"]
    assert section[1].split()[:3] == ["2*", "0.125", "0.1328"]

    res = runner.invoke(app, ["history", "--db", str(db), "--param", "mu_d_alpha"])
    assert res.exit_code == 0
    assert "mu_d_alpha" in res.output.splitlines()
    assert "mu_s_alpha" not in res.output


def test_history_of_a_missing_database_exits_2(tmp_path):
    res = runner.invoke(app, ["history", "--db", str(tmp_path / "none.sqlite")])
    assert res.exit_code == 2
    assert "no such history database" in res.output
    assert not (tmp_path / "none.sqlite").exists()  # not created by looking

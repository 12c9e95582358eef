"""``calib rollback`` (issue 15 item 3): a version from the history database restored
byte for byte, through the atomic write, under the lock, and recorded."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.history import History, JobRecord
from calib.jobs.lock import job_lock
from calib.jobs.rollback import EXIT_BAD_CONFIG, EXIT_LOCKED, EXIT_OK, rollback
from calib.model.params import load_params
from tests.conftest import DATASETS

TABLE1 = DATASETS / "params" / "paper-table1.yaml"
WORN = DATASETS / "params" / "worn-truth.yaml"
runner = CliRunner()


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.fixture
def joint(tmp_path: Path) -> tuple[Path, Path]:
    """A joint whose one update replaced Table 1 with the worn file (versions 1 and 2)."""
    params, db = tmp_path / "joint.yaml", tmp_path / "joint.history.sqlite"
    shutil.copyfile(WORN, params)
    old, new = TABLE1.read_text(), WORN.read_text()
    files = [
        {"role": "previous", "path": str(params), "sha256": _sha(old), "content": old},
        {"role": "written", "path": str(params), "sha256": _sha(new), "content": new},
    ]
    with History(db) as h:
        h.record(JobRecord("2026-12-01T02:00:00Z", "2026-12-01T02:01:00Z", str(params),
                           _sha(old), "updated", "updated (moved)", 0, "test", [], [], [],
                           None, files))  # fmt: skip
    return params, db


def test_rollback_restores_a_version_keeps_the_replaced_file_and_records_it(joint):
    params, db = joint
    res = runner.invoke(app, ["history", "--db", str(db)])
    assert res.exit_code == 0, res.output
    assert "parameter file versions" in res.output
    assert f"     1    1 2026-12-01T02:00:00Z  previous  {_sha(TABLE1.read_text())[:12]}" in (
        res.output
    )

    res = runner.invoke(app, ["rollback", "--params", str(params), "--to", "1"])
    assert res.exit_code == EXIT_OK, res.output
    assert params.read_bytes() == TABLE1.read_bytes()  # byte for byte
    copy = params.with_name("joint.1.yaml")
    assert copy.read_bytes() == WORN.read_bytes()  # the replaced file is kept
    assert res.output.startswith("rolled_back: restored version 1 (previous by job 1")
    assert str(copy) in res.output
    assert load_params(params).plant == load_params(TABLE1).plant
    assert not list(params.parent.glob(".*partial*"))
    with History(db) as h:
        job = h.jobs()[-1]
        versions = h.param_files()
    assert (job["decision"], job["exit_code"]) == ("rolled_back", 0)
    assert [(v["version"], v["role"], v["sha256"]) for v in versions[2:]] == [
        (3, "previous", _sha(WORN.read_text())),
        (4, "written", _sha(TABLE1.read_text())),
    ]
    # a rollback can be undone, and restoring the version on disk changes nothing
    assert rollback(params, db, 2).decision == "rolled_back"
    assert params.read_bytes() == WORN.read_bytes()
    again = rollback(params, db, 2)
    assert (again.exit_code, again.decision) == (EXIT_OK, "no_change")
    assert params.with_name("joint.2.yaml").read_bytes() == TABLE1.read_bytes()
    assert not params.with_name("joint.3.yaml").exists()


def test_rollback_refuses_what_it_cannot_restore_and_changes_nothing(joint, tmp_path):
    params, db = joint
    before = params.read_bytes()
    other = tmp_path / "other.yaml"
    shutil.copyfile(WORN, other)
    cases = {
        "no such version": (params, db, 9, "no version 9 (calib history --db"),
        "another file's version": (other, db, 1, f"version 1 is of {params}, not {other}"),
        "no database": (params, tmp_path / "nope.sqlite", 1, "no such history database"),
        "no file": (tmp_path / "missing.yaml", db, 1, "missing.yaml: file: not found"),
    }
    for name, (p, d, n, text) in cases.items():
        r = rollback(p, d, n)
        assert (r.exit_code, r.decision) == (EXIT_BAD_CONFIG, "bad_config"), name
        assert text in r.reason and "\n" not in r.reason, (name, r.reason)
    with closing(sqlite3.connect(db)) as c, c:
        c.execute("UPDATE param_files SET content = content || '#' WHERE id = 1")
    r = rollback(params, db, 1)
    assert (r.exit_code, "does not match its sha256" in r.reason) == (EXIT_BAD_CONFIG, True)
    with job_lock(params):
        assert rollback(params, db, 2).exit_code == EXIT_LOCKED
    res = runner.invoke(app, ["rollback", "--params", str(params), "--to", "9"])
    assert res.exit_code == EXIT_BAD_CONFIG and "no version 9" in res.output
    assert params.read_bytes() == before
    assert not params.with_name("joint.1.yaml").exists()  # no copy of a refused rollback

"""The scheduled recalibration job (issue 7): drift over five days, reruns, the lock,
kill -9, corrupt logs and bad configuration.

The five-day scenario is simulated once per module (``five_days``); the process
tests reuse its logs. Run with ``-s`` to see the per-day table.
"""

from __future__ import annotations

import fcntl
import gzip
import hashlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.history import History
from calib.io import write_run
from calib.jobs.recalibrate import (
    EXIT_BAD_CONFIG,
    EXIT_LOCKED,
    EXIT_OK,
    RecalibrationResult,
    recalibrate,
)
from calib.model.params import PlantParams, load_params
from calib.sim.config import SimConfig
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate
from tests.conftest import DATASETS

WORN = DATASETS / "params" / "worn-truth.yaml"
DAYS = 5
DURATION = 60.0  # s per daily log: an excitation profile, motion both ways
DRAWS = 3  # validation plants per job (the CLI default is 20; 3 keeps the tests quick)
MIN_CHANGE = 3.0  # the CLI default
#: the job run as a real process, exactly as the installed ``calib`` script does
CLI = [sys.executable, "-c", "from calib.cli.main import app; app()"]
runner = CliRunner()


def day_truth(worn: PlantParams, d: int) -> PlantParams:
    """Day d's plant: worn-truth with both alpha friction coefficients up 25 % * d/4."""
    s = 1.0 + 0.25 * d / 4
    return worn.with_values(mu_s_alpha=worn.mu_s_alpha * s, mu_d_alpha=worn.mu_d_alpha * s)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass
class Day:
    truth: PlantParams
    result: RecalibrationResult
    file_before: PlantParams
    file_after: PlantParams
    estimate: float = float("nan")  # batch estimate of mu_d_alpha (history DB)
    std: float = float("nan")
    current: float = float("nan")
    z: float = float("nan")
    mu_s: dict = field(default_factory=dict)  # the DB's batch row of mu_s_alpha


@dataclass
class Scenario:
    root: Path
    logs: Path
    params: Path
    db: Path
    original: bytes
    days: list[Day]


@pytest.fixture(scope="module")
def five_days(tmp_path_factory) -> Scenario:
    """Five nightly jobs over a folder that gets one new log per day.

    The rig runs with whatever parameter file is on disk (worn-truth on day 0), so
    each day's log is closed-loop data of that day's controller on that day's plant.
    """
    root = tmp_path_factory.mktemp("five_days")
    logs = root / "logs"
    logs.mkdir()
    params = root / "params.yaml"
    shutil.copyfile(WORN, params)
    db = root / "history.sqlite"
    worn = load_params(WORN).plant
    days: list[Day] = []
    for d in range(DAYS):
        truth = day_truth(worn, d)
        controller = load_params(params)
        res = simulate(truth, controller, excitation(DURATION, seed=10 + d), DURATION,
                       SimConfig(), seed=20 + d)  # fmt: skip
        write_run(res.run, logs / f"day{d}.csv.gz")
        r = recalibrate(logs, params, db, min_change=MIN_CHANGE, draws=DRAWS, seed=d)
        days.append(Day(truth, r, controller.plant, load_params(params).plant))
    with History(db) as h:
        for day in days:
            rows = {e["param"]: e for e in h.estimates(scope="batch")
                    if e["job_id"] == day.result.job_id}  # fmt: skip
            e = rows["mu_d_alpha"]
            day.estimate, day.std, day.current = e["value"], e["std"], e["current"]
            day.z = (e["value"] - e["current"]) / e["std"]
            day.mu_s = rows["mu_s_alpha"]
    return Scenario(root, logs, params, db, WORN.read_bytes(), days)


def test_five_days_of_drift_update_the_file_only_past_the_threshold(five_days):
    s = five_days
    # every file the job wrote (the updated one and its numbered copies) loads in ROS 2
    from calib.model.ros2 import ros2_problems, type_conflicts

    written = {str(p): p.read_text(encoding="utf-8") for p in s.params.parent.glob("*.yaml")}
    assert len(written) >= 2
    for path, text in written.items():
        assert ros2_problems(text) == [], path
    assert type_conflicts(written) == []
    # the updated file points at its numbered copy (the file it replaced), not at itself
    prev = Path(load_params(s.params).calibration["previous_params"])
    assert prev != s.params and prev.parent == s.params.parent and prev.exists()
    assert load_params(prev).plant == s.days[-1].file_before
    print(f"\n{'day':>3} {'truth':>8} {'estimate':>9} {'std':>9} {'z':>7} {'file after':>10} "
          f"{'mu_s file':>9} {'mu_s true':>9}  decision")  # fmt: skip
    for d, day in enumerate(s.days):
        print(f"{d:>3} {day.truth.mu_d_alpha:8.5f} {day.estimate:9.5f} {day.std:9.2e} "
              f"{day.z:7.1f} {day.file_after.mu_d_alpha:10.5f} {day.file_after.mu_s_alpha:9.5f} "
              f"{day.truth.mu_s_alpha:9.5f}  {day.result.decision}")  # fmt: skip
    for d, day in enumerate(s.days):
        r = day.result
        assert r.exit_code == EXIT_OK, (d, r.reason)
        assert r.new_logs == [str(s.logs / f"day{d}.csv.gz")]  # only that day's log is new
        # the DB's "current" is the file the job started from
        assert day.current == day.file_before.mu_d_alpha
        # the decision is the threshold rule on the DB's z (tracking never triggered:
        # the logged error stays ~3e-4 rad, well under 1.5e-3)
        assert " rad > " not in r.reason
        assert r.decision == ("updated" if abs(day.z) > MIN_CHANGE else "no_change"), (d, day.z)
        if r.decision == "no_change":
            assert day.file_after == day.file_before
        else:
            # the written value is the batch estimate (YAML float round trip: a few ulp)
            assert day.file_after.mu_d_alpha == pytest.approx(day.estimate, rel=1e-12)
    # day 0: the estimate agrees with the file (worn-truth = day 0's truth)
    assert s.days[0].result.decision == "no_change"
    assert abs(s.days[0].z) <= MIN_CHANGE
    first = next(d for d, day in enumerate(s.days) if day.result.decision == "updated")
    assert first == next(d for d, day in enumerate(s.days) if abs(day.z) > MIN_CHANGE)
    assert first >= 1  # never before the drift
    print(f"first update on day {first}")

    final = load_params(s.params).plant
    truth4 = s.days[-1].truth
    err_d = final.mu_d_alpha / truth4.mu_d_alpha - 1.0
    err_s = final.mu_s_alpha / truth4.mu_s_alpha - 1.0
    print(f"final mu_d_alpha {final.mu_d_alpha:.5f} vs truth {truth4.mu_d_alpha:.5f}: "
          f"{100 * err_d:+.2f} %")  # fmt: skip
    print(f"final mu_s_alpha {final.mu_s_alpha:.5f} vs truth {truth4.mu_s_alpha:.5f}: "
          f"{100 * err_s:+.2f} %")  # fmt: skip
    assert abs(err_d) < 0.05  # the acceptance bound

    # mu_s: least squares leaves it at the prior on these closed-loop logs, and the
    # output error fills it (the jobs' ls+oe): each day's estimate within the issue's
    # 3 % of that day's truth, and within 3 std of it
    for d, day in enumerate(s.days):
        assert day.mu_s["identified"] == 1, d
        err = day.mu_s["value"] - day.truth.mu_s_alpha
        assert abs(err / day.truth.mu_s_alpha) < 0.03, (d, err)
        assert abs(err) <= 3 * day.mu_s["std"], (d, err, day.mu_s["std"])
        if day.result.calibration is not None:
            assert day.result.calibration.estimates.identified["mu_s_alpha"], d
        # the Stribeck shape stays: never below mu_d
        assert day.file_after.mu_s_alpha >= day.file_after.mu_d_alpha, d
    assert abs(err_s) < 0.03

    # every update left a numbered copy and both texts in the DB
    updates = [day.result for day in s.days if day.result.decision == "updated"]
    copies = [s.params.with_name(f"params.{n}.yaml") for n in range(1, len(updates) + 1)]
    assert [r.previous_copy for r in updates] == [str(c) for c in copies]
    assert not s.params.with_name(f"params.{len(updates) + 1}.yaml").exists()
    assert copies[0].read_bytes() == s.original  # day 0 did not touch the file
    with closing(sqlite3.connect(s.db)) as c:
        files = c.execute("SELECT job_id, role, sha256, content FROM param_files "
                          "ORDER BY id").fetchall()  # fmt: skip
    assert [(j, role) for j, role, _, _ in files] == [
        (r.job_id, role) for r in updates for role in ("previous", "written")
    ]
    for k in range(len(updates)):
        prev, written = files[2 * k], files[2 * k + 1]
        assert prev[3].encode() == copies[k].read_bytes()
        assert prev[2] == sha256(copies[k])
        nxt = copies[k + 1] if k + 1 < len(updates) else s.params
        assert written[3].encode() == nxt.read_bytes()
        assert written[2] == sha256(nxt)

    # drift: EKF trajectories within each log and per-job estimates across logs
    with History(s.db) as h:
        traj = h.trajectories("mu_d_alpha")
        logs = h.logs()
    assert {t["job_id"] for t in traj} == {day.result.job_id for day in s.days}
    assert [g["status"] for g in logs] == ["processed"] * DAYS


def test_second_run_processes_nothing_and_a_renamed_log_is_not_reprocessed(five_days, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(five_days.root, root)
    params, db, logs = root / "params.yaml", root / "history.sqlite", root / "logs"
    before = params.read_bytes()
    with History(db) as h:
        n_jobs, n_est, n_logs = len(h.jobs()), len(h.estimates()), len(h.logs())

    r = recalibrate(logs, params, db, draws=DRAWS)
    assert (r.exit_code, r.decision, r.new_logs) == (EXIT_OK, "nothing_to_do", [])
    shutil.copyfile(logs / "day0.csv.gz", logs / "renamed-yesterday.csv.gz")
    r2 = recalibrate(logs, params, db, draws=DRAWS)
    assert (r2.exit_code, r2.decision, r2.new_logs) == (EXIT_OK, "nothing_to_do", [])

    assert params.read_bytes() == before
    with History(db) as h:
        jobs = h.jobs()
        assert len(jobs) == n_jobs + 2  # each run is recorded ...
        assert [j["decision"] for j in jobs[-2:]] == ["nothing_to_do"] * 2
        assert len(h.estimates()) == n_est  # ... with no estimate
        assert len(h.logs()) == n_logs  # the renamed copy is the same sha256
        assert "renamed" not in " ".join(g["path"] for g in h.logs())


# ------------------------------------------------------------------ real processes
@pytest.fixture
def drifted(five_days, tmp_path) -> tuple[Path, Path, Path]:
    """Day 4's log against the day-0 file: an update (and validation) is needed.

    One day: days 3 and 4 together (alpha friction 19 and 25 % up) give a pooled plant
    that explains neither day, and the data gate refuses it (day 3's held-out part: a
    -0.25 N m bias, 24 standard errors).
    """
    logs = tmp_path / "logs"
    logs.mkdir()
    for d in (4,):
        shutil.copyfile(five_days.logs / f"day{d}.csv.gz", logs / f"day{d}.csv.gz")
    params = tmp_path / "p.yaml"
    shutil.copyfile(WORN, params)
    return logs, params, tmp_path / "history.sqlite"


def _job_cmd(logs: Path, params: Path, db: Path, draws: int = DRAWS) -> list[str]:
    return [*CLI, "recalibrate", "--logs", str(logs), "--params", str(params), "--db", str(db),
            "--draws", str(draws), "--quiet"]  # fmt: skip


def _wait_for_lock(proc: subprocess.Popen, params: Path, timeout: float = 60.0) -> None:
    """Until ``proc`` holds ``<params>.lock`` (its pid written there, flock taken)."""
    lock = Path(f"{params}.lock")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the job ended before it was seen holding the lock"
        if lock.exists() and lock.read_text().strip() == str(proc.pid):
            fd = os.open(lock, os.O_RDONLY)
            try:
                with pytest.raises(BlockingIOError):  # someone holds it
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            finally:
                os.close(fd)
            return
        time.sleep(0.02)
    pytest.fail(f"{lock} not taken by pid {proc.pid} within {timeout} s")


def test_two_concurrent_jobs_on_one_file_the_second_exits_3(drifted, tmp_path):
    logs, params, db = drifted
    # 6 draws: the first job validates for several seconds after taking the lock
    first = subprocess.Popen(_job_cmd(logs, params, db, draws=6), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, cwd=tmp_path)  # fmt: skip
    try:
        _wait_for_lock(first, params)
        second = subprocess.run(_job_cmd(logs, params, db), capture_output=True, text=True,
                                cwd=tmp_path, timeout=120)  # fmt: skip
        # the scenario was real: the first was still at work when the second gave up
        assert first.poll() is None
        out, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    assert second.returncode == EXIT_LOCKED, second.stderr
    assert f"{params}.lock" in second.stderr and f"pid {first.pid}" in second.stderr
    assert first.returncode == EXIT_OK, err
    assert out.startswith("updated:")
    with History(db) as h:
        jobs = h.jobs()
    assert len(jobs) == 1 and jobs[0]["decision"] == "updated"


_DIE_IN_RECORD = """
import os, signal, sys
from calib import history
def die(self, job):  # kill -9 between the file's replacement and the DB transaction
    os.kill(os.getpid(), signal.SIGKILL)
history.History.record = die
from calib.cli.main import app
app()
"""


@pytest.mark.parametrize("when", ["after 2 s of work", "between file write and DB record"])
def test_kill_9_leaves_file_and_db_consistent_and_a_rerun_finishes(drifted, tmp_path, when):
    logs, params, db = drifted
    old = params.read_bytes()
    # the timed kill gets a long validation (10 draws) to land in; the other runs to its end
    cmd = _job_cmd(logs, params, db, draws=10 if when.startswith("after") else DRAWS)
    if when.startswith("between"):
        cmd = [sys.executable, "-c", _DIE_IN_RECORD, *cmd[3:]]
    job = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=tmp_path)  # fmt: skip
    try:
        if when.startswith("after"):
            _wait_for_lock(job, params)
            # ~1 s of estimates, then several seconds of validation (60 simulations)
            time.sleep(2.0)
            assert job.poll() is None, "the job finished before it could be killed"
            os.kill(job.pid, signal.SIGKILL)
        _, err = job.communicate(timeout=300)
    finally:
        if job.poll() is None:
            job.kill()
    assert job.returncode == -signal.SIGKILL, err

    text = params.read_bytes()
    pf = load_params(params)  # a complete file either way
    if when.startswith("between"):
        assert text != old and "validation" in pf.calibration  # the new file landed whole
        assert params.with_name("p.1.yaml").read_bytes() == old
    else:
        assert text == old or "validation" in pf.calibration
    with closing(sqlite3.connect(db)) as c:
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert c.execute("SELECT count(*) FROM jobs").fetchone()[0] == 0  # nothing half-done

    r = recalibrate(logs, params, db, draws=DRAWS)
    assert r.exit_code == EXIT_OK, r.reason
    # the rerun redid the killed job's work against the file on disk
    assert r.new_logs == [str(f) for f in sorted(logs.iterdir())]
    assert r.decision == ("updated" if text == old else "no_change"), r.reason
    assert load_params(params).plant.mu_d_alpha != load_params(WORN).plant.mu_d_alpha
    with History(db) as h:
        recorded = h.logs()
    files = sorted(logs.iterdir())
    assert sorted(g["sha256"] for g in recorded) == sorted(sha256(f) for f in files)
    assert sorted(g["path"] for g in recorded) == [str(f) for f in files]
    assert {g["status"] for g in recorded} == {"processed"}


# ------------------------------------------------------------------ bad input
def _corrupt_logs(folder: Path, good: Path) -> dict[str, str]:
    """A garbage MCAP, a CSV cut mid-row and a cut .csv.gz; name -> expected error text."""
    rng = np.random.default_rng(7)
    (folder / "garbage.mcap").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    raw = gzip.decompress(good.read_bytes())
    (folder / "truncated.csv").write_bytes(raw[: len(raw) // 2])
    blob = good.read_bytes()
    (folder / "truncated.csv.gz").write_bytes(blob[: len(blob) // 2])
    return {
        "garbage.mcap": "not an MCAP file",
        "truncated.csv": "NaN or missing value",
        "truncated.csv.gz": "unreadable CSV",
    }


def test_corrupt_logs_are_skipped_recorded_and_reported(five_days, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    good = logs / "day0.csv.gz"
    shutil.copyfile(five_days.logs / "day0.csv.gz", good)
    expected = _corrupt_logs(logs, good)
    params = tmp_path / "p.yaml"
    shutil.copyfile(WORN, params)
    db = tmp_path / "h.sqlite"

    r = recalibrate(logs, params, db, draws=DRAWS)
    assert (r.exit_code, r.decision) == (EXIT_OK, "no_change"), r.reason
    assert r.new_logs == [str(good)]
    assert {Path(s["file"]).name for s in r.skipped} == set(expected)
    for s in r.skipped:
        assert expected[Path(s["file"]).name] in s["error"]
        assert "\n" not in s["error"]
    with History(db) as h:
        rows = {Path(g["path"]).name: g for g in h.logs()}
    assert rows["day0.csv.gz"]["status"] == "processed"
    for name, text in expected.items():
        assert rows[name]["status"] == "skipped" and text in rows[name]["error"]
    # recorded: not tried again
    again = recalibrate(logs, params, db, draws=DRAWS)
    assert (again.exit_code, again.decision, again.skipped) == (EXIT_OK, "nothing_to_do", [])

    # only corrupt logs: still exit 0, reported on the command line
    only = tmp_path / "only_bad"
    only.mkdir()
    _corrupt_logs(only, good)
    res = runner.invoke(app, ["recalibrate", "--logs", str(only), "--params", str(params),
                              "--db", str(tmp_path / "h2.sqlite"), "--quiet"])  # fmt: skip
    assert res.exit_code == EXIT_OK, res.output
    assert res.output.startswith("nothing_to_do: no usable new logs (3 skipped)")
    assert "skipped: " in res.output and "garbage.mcap: file: not an MCAP file" in res.output


def test_csv_cut_right_after_its_header_is_skipped(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "cut.csv").write_text("# source: rig\nt,theta,tau_u,theta_d\n")
    params = tmp_path / "p.yaml"
    shutil.copyfile(WORN, params)
    r = recalibrate(logs, params, tmp_path / "h.sqlite", draws=DRAWS)
    assert (r.exit_code, r.decision) == (EXIT_OK, "nothing_to_do")
    assert [Path(s["file"]).name for s in r.skipped] == ["cut.csv"]


def test_a_log_that_cannot_join_the_batch_is_skipped_and_the_rest_used(five_days, tmp_path):
    """Issue 15 item 9: the shipped single-worm log in a folder of dual-worm logs made
    the whole batch 'nothing_to_do' (naming another file) and marked every log used."""
    logs = tmp_path / "logs"
    logs.mkdir()
    good = logs / "day0.csv.gz"
    shutil.copyfile(five_days.logs / "day0.csv.gz", good)
    single = logs / "single-worm-backlash.csv.gz"
    shutil.copyfile(DATASETS / "logs" / single.name, single)
    params = tmp_path / "p.yaml"
    shutil.copyfile(WORN, params)
    db = tmp_path / "h.sqlite"
    r = recalibrate(logs, params, db, draws=DRAWS)
    assert (r.exit_code, r.decision) == (EXIT_OK, "no_change"), r.reason
    assert r.new_logs == [str(good)]
    assert [s["file"] for s in r.skipped] == [str(single)]
    assert r.skipped[0]["error"] == (
        f"{single}: rig: a single-worm log cannot join the batch "
        "(1 of the 2 new logs are dual-worm)"
    )
    with History(db) as h:
        rows = {Path(g["path"]).name: g for g in h.logs()}
    assert rows["day0.csv.gz"]["status"] == "processed"
    assert rows[single.name]["status"] == "skipped"
    assert rows[single.name]["error"] == r.skipped[0]["error"]


def test_batch_misfits_keeps_the_rig_most_logs_come_from():
    import pandas as pd

    from calib.io.run import Run
    from calib.jobs.recalibrate import batch_misfits

    cols = {"t": [0.0, 1.0], "theta": [0.0, 0.0], "tau_u": [0.0, 0.0], "tau_m_alpha": [0.0, 0.0]}
    single = Run(pd.DataFrame(cols))
    dual = Run(pd.DataFrame({**cols, "tau_m_beta": [0.0, 0.0]}))
    static = Run(pd.DataFrame({"t": [0.0, 1.0], "f_tip": [0.0, 1.0], "d_tip": [0.0, 0.0]}))
    assert batch_misfits([dual, single, dual]) == {
        1: "rig: a single-worm log cannot join the batch (2 of the 3 new logs are dual-worm)"
    }
    assert set(batch_misfits([single, single, dual])) == {2}
    assert set(batch_misfits([single, dual])) == {0}  # a tie: the dual-worm joint
    assert batch_misfits([static, dual])[0].startswith("theta: missing channel")
    assert batch_misfits([dual, single]) == {
        1: "rig: a single-worm log cannot join the batch (1 of the 2 new logs are dual-worm)"
    }


def test_bad_configuration_exits_2(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    params = tmp_path / "p.yaml"
    shutil.copyfile(WORN, params)
    db = tmp_path / "h.sqlite"
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not sqlite at all, " * 100)
    cases = {
        "missing params": (logs, tmp_path / "missing.yaml", db, "missing.yaml: file: not found"),
        "logs not a folder": (params, params, db, "not a folder"),
        "logs missing": (tmp_path / "nope", params, db, "not a folder"),
        "db not a database": (logs, params, junk, "not a usable history database"),
    }
    for name, (lg, pf, d, text) in cases.items():
        r = recalibrate(lg, pf, d)
        assert (r.exit_code, r.decision) == (EXIT_BAD_CONFIG, "bad_config"), name
        assert text in r.reason, (name, r.reason)
    assert recalibrate(logs, params, db, min_change=0).exit_code == EXIT_BAD_CONFIG
    assert params.read_bytes() == WORN.read_bytes()
    res = runner.invoke(app, ["recalibrate", "--logs", str(logs), "--params",
                              str(tmp_path / "missing.yaml"), "--quiet"])  # fmt: skip
    assert res.exit_code == EXIT_BAD_CONFIG
    assert "missing.yaml: file: not found" in res.output


# ------------------------------------------------------------------ a breakaway test
def test_a_breakaway_test_in_the_folder_moves_mu_s_and_epsilon(tmp_path):
    """The technician drops the breakaway test beside a day's motion log: the batch
    estimate takes mu_s and epsilon from its run-ups, and the test log (no controller,
    no theta_d) does not count as degraded tracking."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("worn-excite.mcap", "worn-breakaway.mcap"):
        shutil.copyfile(DATASETS / "logs" / name, logs / name)
    params = tmp_path / "joint.yaml"
    shutil.copyfile(DATASETS / "params" / "paper-table1.yaml", params)
    r = recalibrate(logs, params, tmp_path / "history.sqlite", draws=DRAWS)
    assert (r.exit_code, r.decision) == (EXIT_OK, "updated"), r.reason
    # the worn log's own tracking error is one link count (3e-4 rad), below 1.5e-3: the
    # update is for the parameters alone (a test log with theta_d = 0 read 0.17 rad)
    assert "tracking error" not in r.reason
    new = load_params(params).plant
    truth = load_params(DATASETS / "params" / "worn-truth.yaml").plant
    updated = set(r.calibration.updated)
    for name, tol in (("mu_s_alpha", 0.05), ("mu_s_beta", 0.05), ("epsilon", 0.30),
                      ("C_alpha", 0.10), ("C_beta", 0.10)):  # fmt: skip
        assert name in updated, name  # identified, not derived from mu_d
        assert getattr(new, name) == pytest.approx(getattr(truth, name), rel=tol), name

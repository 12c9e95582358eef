"""``calib fleet`` on Dask (issue 18): a LocalCluster of 2 workers, a cluster of
separate ``dask scheduler``/``dask worker`` processes on loopback, and a worker
killed with SIGKILL mid-job followed by a rerun.

The fleet is 4 simulated joints (``calib.sim.fleet.write_fleet``, 20 s logs), the
last with only a bad log. Each test works on its own copy.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest

from calib.history import History
from calib.jobs.fleet import (
    EXIT_ATTENTION,
    FleetError,
    JobOptions,
    load_manifest,
    report_name,
    run_fleet,
)
from calib.model.params import load_params
from calib.sim.fleet import write_fleet
from tests.test_report import chromium, console_errors, render  # noqa: F401  (fixture)

CLI = [sys.executable, "-c", "from calib.cli.main import app; app()"]
BIN = Path(sys.executable).parent
DRAWS = 2  # validation plants per job (the CLI default is 20)
IDS = ["robot1/j1", "robot1/j2", "robot1/j3", "robot1/j4"]


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return write_fleet(tmp_path_factory.mktemp("fleet") / "fleet", 4, duration=20.0, bad=(3,))


@pytest.fixture
def fleet(template: Path, tmp_path: Path) -> Path:
    """A fresh copy of the 4-joint fleet; returns its manifest."""
    root = tmp_path / "fleet"
    shutil.copytree(template.parent, root)
    return root / template.name


def _consistent(manifest: Path) -> None:
    """Every joint's file loads and its history passes quick_check."""
    for j in load_manifest(manifest):
        load_params(j.params)
        if j.db.exists():
            with closing(sqlite3.connect(j.db)) as c:
                assert c.execute("PRAGMA quick_check").fetchone()[0] == "ok"


def _check_outcomes(joints: list[dict]) -> None:
    assert [j["id"] for j in joints] == IDS
    bad = joints[3]
    assert bad["attention"] and bad["decision"] == "nothing_to_do"
    assert len(bad["skipped"]) == 1 and "broken.csv" in bad["skipped"][0]
    for j in joints[:3]:
        assert (j["exit_code"], j["attention"]) == (0, False), j
        assert j["decision"] in ("no_change", "updated"), j
        assert j["times_s"]["reading"] > 0 and j["times_s"]["estimating"] > 0


def test_manifest_errors_are_one_line(tmp_path):
    cases = {
        "joints: []": "joints: a non-empty list",
        "joints: [{id: a, logs: l}]": "joints[0]: params: a non-empty string",
        "joints: [{id: a, logs: l, params: p, extra: 1}]": "unknown key 'extra'",
        "joints: [{id: a, logs: l, params: p}, {id: a, logs: m, params: q}]": "id 'a'",
        "joints: [{id: a, logs: l, params: p}, {id: b, logs: m, params: p}]": "params",
        "[1, 2": "unreadable",
    }
    for text, want in cases.items():
        m = tmp_path / "m.yaml"
        m.write_text(text)
        with pytest.raises(FleetError) as err:
            load_manifest(m)
        assert want in str(err.value) and "\n" not in str(err.value), (text, err.value)
    res = subprocess.run([*CLI, "fleet", str(tmp_path / "none.yaml")], capture_output=True,
                         text=True, check=False)  # fmt: skip
    assert res.returncode == 2 and res.stderr.startswith("error: ") and "not found" in res.stderr


def test_local_cluster_of_two_workers_with_one_bad_joint_and_the_fleet_page(
    fleet,
    tmp_path,
    chromium,  # noqa: F811
):
    report = tmp_path / "report"
    opts = JobOptions(draws=DRAWS, report_dir=report)
    result = run_fleet(load_manifest(fleet), opts, workers=2)
    d = result.as_dict()
    _check_outcomes(d["joints"])
    assert result.exit_code == EXIT_ATTENTION and d["summary"]["attention"] == ["robot1/j4"]
    assert result.workers == 2
    assert len({j.worker for j in result.joints}) == 2  # both workers took joints
    for j in load_manifest(fleet):
        with History(j.db) as h:
            assert len(h.jobs()) == 1
    _consistent(fleet)
    # the fleet page: every joint, its decision, a link to its report
    from calib.report.fleet import write_fleet_index

    index = write_fleet_index(result.joints, report, result.wall_s, result.workers)
    page = index.read_text()
    for j in result.joints:
        assert j.id in page and f'href="{report_name(j.id)}"' in page
        assert (report / report_name(j.id)).is_file()
    assert "1 need attention" in page
    stderr = render(chromium, index, tmp_path / "index.png", tmp_path / "profile", (1280, 800))
    assert console_errors(stderr) == []


def _wait_for(pred, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_separate_scheduler_and_worker_processes_on_loopback(fleet, tmp_path):
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file",
                               str(sched_file)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        address = _wait_for(lambda: sched_file.is_file() and json.loads(
            sched_file.read_text() or "{}").get("address"), 60, "the scheduler")  # fmt: skip
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--no-nanny"], env=env, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))  # fmt: skip
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        res = subprocess.run([*CLI, "fleet", str(fleet), "--scheduler", address, "--json",
                              "--draws", str(DRAWS)], capture_output=True, text=True,
                             timeout=600, check=False)  # fmt: skip
        assert res.returncode == EXIT_ATTENTION, res.stderr[-2000:]
        d = json.loads(res.stdout)
        _check_outcomes(d["joints"])
        assert d["summary"]["scheduler"] == address and d["summary"]["workers"] == 2
        assert "joints: 4 done" not in res.stderr and "1 failed" in res.stderr
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:  # a worker slow to leave on a loaded machine is killed, not waited on
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=60)
    _consistent(fleet)


def _held_lock_pids(files: list[Path]) -> dict[Path, int]:
    """The pid holding each file's flock, from /proc/locks (read only: taking the lock
    to test it would make the job itself fail with 'locked')."""
    inodes = {f.stat().st_ino: f for f in files if f.exists()}
    held: dict[Path, int] = {}
    for line in Path("/proc/locks").read_text().splitlines():
        parts = line.split()
        if "FLOCK" not in parts:
            continue
        k = parts.index("FLOCK")
        pid, dev_ino = int(parts[k + 3]), parts[k + 4]
        ino = int(dev_ino.rsplit(":", 1)[1])
        if ino in inodes:
            held[inodes[ino]] = pid
    return held


def test_a_worker_killed_mid_job_leaves_the_joint_consistent_and_a_rerun_finishes(fleet):
    joints = load_manifest(fleet)
    locks = [Path(f"{j.params}.lock") for j in joints[:3]]
    cmd = [*CLI, "fleet", str(fleet), "--workers", "2", "--json", "--draws", str(DRAWS)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        held = _wait_for(lambda: _held_lock_pids(locks), 300, "a joint's job to start")
        pid = next(iter(held.values()))
        assert pid != proc.pid  # a worker process, not the client
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (0, EXIT_ATTENTION), err[-2000:]
    first = json.loads(out)
    assert [j["id"] for j in first["joints"]] == IDS
    _consistent(fleet)
    # the rerun finishes whatever the kill left: afterwards every log is recorded once
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode in (0, EXIT_ATTENTION), res.stderr[-2000:]
    _consistent(fleet)
    for j in joints[:3]:
        with History(j.db) as h:
            logs = h.logs()
        assert [(Path(g["path"]).name, g["status"]) for g in logs] == [("day0.csv.gz",
                                                                        "processed")]  # fmt: skip


def test_a_job_on_a_dask_worker_simulates_on_the_worker_threads_only():
    """Under a fleet worker the validation pool is the worker's thread count, so N
    workers of one thread use N cores, not N x cores (issue 18's scaling)."""
    from distributed import Client, LocalCluster

    from calib.validation.closed_loop import simulation_threads

    assert simulation_threads() == len(os.sched_getaffinity(0))
    for threads in (1, 3):
        with LocalCluster(n_workers=1, threads_per_worker=threads, processes=False,
                          dashboard_address=None) as cluster, Client(cluster) as c:  # fmt: skip
            assert c.submit(simulation_threads, pure=False).result() == threads
    assert simulation_threads() == len(os.sched_getaffinity(0))

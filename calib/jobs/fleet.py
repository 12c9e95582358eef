"""Fleet recalibration on Dask: every joint of a manifest, one recalibration job each.

Each joint is the scheduled job of :mod:`calib.jobs.recalibrate` (its lock, its
history database, validation, the atomic write), run as one Dask task. Without a
scheduler address a :class:`distributed.LocalCluster` of worker processes is
started; with one (``tcp://HOST:PORT``) the operator's cluster is used. The same
task runs either way.

Isolation: a joint's failure is its own outcome (bad logs, a failed validation, an
exception, a worker lost mid-job) and the other joints finish. The per-file lock
(``flock`` on ``<params>.lock``) keeps two workers, on one machine or on several
sharing the filesystem, from processing a joint at once; the second one ends
``locked`` (exit 3). A worker killed mid-job leaves the joint's file complete and its
history consistent (the job's atomic write and one-transaction record), and Dask
runs the task again on another worker (``ALLOWED_FAILURES`` times), or a rerun of
the fleet finishes it.

Exit codes (:attr:`FleetResult.exit_code`): 0 when every joint ended 0; 4 when any
joint needs attention (:attr:`JointOutcome.attention`: its own code, in its outcome,
is recalibrate's 1, 2, 3 or :data:`EXIT_CRASHED`; or it had new logs and none could
be used, which recalibrate itself ends 0); 2 a bad manifest or no cluster.
"""

from __future__ import annotations

import logging
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from calib.estimators.api import JOB_ESTIMATOR
from calib.exitcodes import EXIT_ATTENTION, EXIT_CRASHED, EXIT_OK
from calib.history import default_db
from calib.jobs.recalibrate import recalibrate
from calib.validation.criteria import PAPER_ERROR

MAX_MANIFEST_BYTES = 1 << 20
#: times the scheduler reruns a task whose worker died (distributed's own default)
ALLOWED_FAILURES = 3
#: recalibrate's progress steps, grouped for the per-joint time split
STEP_GROUP = {"reading logs": "reading", "per-log estimates": "estimating",
              "batch estimate": "estimating", "validating": "validating"}  # fmt: skip

Progress = Callable[[dict[str, int]], None]


class FleetError(RuntimeError):
    """A bad manifest or an unreachable cluster. One line."""


@dataclass(frozen=True)
class Joint:
    """One joint of the manifest (paths absolute)."""

    id: str
    logs: Path
    params: Path
    db: Path


@dataclass(frozen=True)
class JobOptions:
    """The recalibration options every joint is run with (``calib recalibrate``'s)."""

    min_change: float = 3.0
    tracking_threshold: float = PAPER_ERROR
    estimator: str = JOB_ESTIMATOR
    draws: int = 20
    seed: int = 0
    report_dir: Path | None = None


@dataclass
class JointOutcome:
    """What one joint's job did; one row of ``--json``'s ``joints``."""

    id: str
    exit_code: int
    decision: str
    reason: str
    updated: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    max_change_std: float | None = None  # largest |change| of an identified parameter, in std
    report: str | None = None  # the joint's report, relative to the report folder
    worker: str | None = None
    times_s: dict[str, float] = field(default_factory=dict)  # reading, estimating, validating
    skipped: list[str] = field(default_factory=list)  # new logs skipped, each with its reason

    @property
    def attention(self) -> bool:
        """Someone must look: a non-zero code, or new logs of which none could be used."""
        return self.exit_code != EXIT_OK or (bool(self.skipped) and self.decision ==
                                             "nothing_to_do")  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "attention": self.attention}


@dataclass
class FleetResult:
    """Every joint's outcome, in manifest order."""

    joints: list[JointOutcome]
    wall_s: float
    workers: int
    scheduler: str

    @property
    def exit_code(self) -> int:
        return EXIT_ATTENTION if any(j.attention for j in self.joints) else EXIT_OK

    def as_dict(self) -> dict[str, Any]:
        decisions: dict[str, int] = {}
        for j in self.joints:
            decisions[j.decision] = decisions.get(j.decision, 0) + 1
        summary = {
            "joints": len(self.joints),
            "ok": sum(not j.attention for j in self.joints),
            "attention": [j.id for j in self.joints if j.attention],
            "decisions": decisions,
            "exit_code": self.exit_code,
            "wall_s": self.wall_s,
            "workers": self.workers,
            "scheduler": self.scheduler,
        }
        return {"joints": [j.as_dict() for j in self.joints], "summary": summary}


# ---------------------------------------------------------------------- manifest
def load_manifest(path: str | Path) -> list[Joint]:
    """The joints of a manifest (README, "Fleet"); relative paths are the manifest's.

    Raises:
        FleetError: unreadable, too large, not the documented shape, a joint without
            ``id``/``logs``/``params``, or two joints with one id or one parameter file.
    """
    path = Path(path)
    try:
        if not path.is_file():
            raise FleetError(f"{path}: file: not found (or not a regular file)")
        if path.stat().st_size > MAX_MANIFEST_BYTES:
            raise FleetError(f"{path}: file: larger than {MAX_MANIFEST_BYTES} bytes")
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise FleetError(f"{path}: file: unreadable ({type(exc).__name__})") from None
    joints = doc.get("joints") if isinstance(doc, dict) else None
    if not isinstance(joints, list) or not joints:
        raise FleetError(f"{path}: joints: a non-empty list of joints is required")
    base = path.resolve().parent
    out: list[Joint] = []
    for k, raw in enumerate(joints):
        where = f"{path}: joints[{k}]"
        if not isinstance(raw, dict):
            raise FleetError(f"{where}: not a mapping")
        unknown = set(raw) - {"id", "logs", "params", "db"}
        if unknown:
            raise FleetError(f"{where}: unknown key {sorted(unknown)[0]!r}")
        for key in ("id", "logs", "params"):
            if not isinstance(raw.get(key), str) or not raw[key].strip():
                raise FleetError(f"{where}: {key}: a non-empty string is required")
        if raw.get("db") is not None and not isinstance(raw["db"], str):
            raise FleetError(f"{where}: db: a string is required")
        params = base / raw["params"]
        db = base / raw["db"] if raw.get("db") else default_db(params)
        out.append(Joint(raw["id"].strip(), base / raw["logs"], params, db))
    for attr in ("id", "params"):
        seen: dict[Any, int] = {}
        for k, j in enumerate(out):
            key = getattr(j, attr)
            if key in seen:
                raise FleetError(f"{path}: joints[{k}]: {attr} {str(key)!r} is joints"
                                 f"[{seen[key]}]'s too")  # fmt: skip
            seen[key] = k
    return out


def report_name(joint_id: str) -> str:
    """The joint's report file name: its id with every unsafe character as ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", joint_id).strip(".") + ".html"


# -------------------------------------------------------------------------- task
def run_joint(joint: Joint, opts: JobOptions) -> JointOutcome:
    """One joint's recalibration job (the Dask task). Never raises."""
    t0 = time.perf_counter()
    marks: list[tuple[str, float]] = []

    def progress(step: str, done: int, total: int) -> None:
        if not marks or marks[-1][0] != step:
            marks.append((step, time.perf_counter()))

    worker = _worker_address()
    try:
        r = recalibrate(joint.logs, joint.params, joint.db, None, opts.min_change,
                        opts.tracking_threshold, opts.estimator, opts.draws, opts.seed,
                        progress)  # fmt: skip
    except Exception as exc:  # a bug in one joint's job must not end the fleet's
        reason = f"crashed: {type(exc).__name__}: {exc}".splitlines()[0]
        return JointOutcome(joint.id, EXIT_CRASHED, "crashed", reason,
                            wall_s=time.perf_counter() - t0, worker=worker)  # fmt: skip
    end = time.perf_counter()
    times: dict[str, float] = {}
    for (step, start), nxt in zip(marks, [*marks[1:], ("", end)], strict=True):
        group = STEP_GROUP.get(step, "validating")
        times[group] = times.get(group, 0.0) + (nxt[1] - start)
    moved = [abs(z) for z in r.moved.values()]
    out = JointOutcome(
        joint.id, r.exit_code, r.decision, r.reason,
        updated=list(r.calibration.updated) if r.decision == "updated" and r.calibration
        else [],
        wall_s=end - t0, max_change_std=max(moved) if moved else None, worker=worker,
        times_s=times, skipped=[s["error"] for s in r.skipped],
    )  # fmt: skip
    if opts.report_dir is not None:
        out.report = _write_joint_report(joint, r, opts.report_dir, out)
        out.times_s["report"] = time.perf_counter() - end
        out.wall_s = time.perf_counter() - t0
    return out


def _worker_address() -> str | None:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return None


def _write_joint_report(joint: Joint, r, report_dir: Path, out: JointOutcome) -> str | None:
    """The candidate's report where one was validated, else the file's own with its history."""
    from calib.report import ReportInputError, build_report, write_calibration_report
    from calib.report.render import write_report

    name = report_name(joint.id)
    path = Path(report_dir) / name
    try:
        if r.calibration is not None and r.calibration.validation is not None:
            write_calibration_report(r.calibration, path, db=joint.db)
        elif joint.params.is_file():
            db = joint.db if joint.db.is_file() else None
            write_report(build_report(joint.params, db=db), path)
        else:
            return None
    except (ReportInputError, OSError) as exc:
        out.reason += f" (report not written: {exc})".split("\n")[0]
        return None
    return name


# ------------------------------------------------------------------------- fleet
def run_fleet(joints: list[Joint], opts: JobOptions, scheduler: str | None = None,
              workers: int | None = None, progress: Progress | None = None,
              ) -> FleetResult:  # fmt: skip
    """Run every joint's job on a Dask cluster and return their outcomes.

    ``scheduler``: the address of a running scheduler; without it a LocalCluster of
    ``workers`` single-threaded worker processes (default: the cores) is started and
    stopped. ``progress({"done", "running", "failed", "queued", "total"})`` is called
    as the counts change.

    Raises:
        FleetError: the scheduler cannot be reached, or the cluster cannot start.
    """
    import dask
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    if opts.report_dir is not None:
        Path(opts.report_dir).mkdir(parents=True, exist_ok=True)
    cluster = None
    # the joint's work is one numba/numpy thread: keep BLAS from oversubscribing the cores
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    # one task per worker thread at a time: a joint is minutes of work, and a queued
    # joint must go to whichever worker frees first
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.daemon": False}):  # fmt: skip
        try:
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR,
                                       env=env)  # fmt: skip
                client = Client(cluster)
            else:
                client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError, ValueError) as exc:
            if cluster is not None:
                cluster.close()
            where = scheduler or "a local cluster"
            raise FleetError(f"{where}: cannot connect ({type(exc).__name__}: {exc})"
                             .split("\n")[0]) from None  # fmt: skip
        try:
            n_workers = len(client.scheduler_info()["workers"])
            outcomes = _gather(client, joints, opts, progress)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    address = scheduler or "local"
    return FleetResult(outcomes, time.perf_counter() - t0, n_workers, address)


def _gather(client, joints: list[Joint], opts: JobOptions,
            progress: Progress | None) -> list[JointOutcome]:  # fmt: skip
    from distributed import wait

    token = f"{os.getpid()}-{time.time_ns()}"
    futures = {client.submit(run_joint, j, opts, key=f"recalibrate-{j.id}-{token}",
                             pure=False): j for j in joints}  # fmt: skip
    outcomes: dict[str, JointOutcome] = {}
    pending = set(futures)
    last: dict[str, int] | None = None
    while pending:
        try:
            done, pending = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
        except TimeoutError:  # none finished within the poll: refresh the counts
            done = set()
        for f in done:
            j = futures[f]
            try:
                outcomes[j.id] = f.result()
            except Exception as exc:  # KilledWorker: its worker died ALLOWED_FAILURES times
                reason = f"worker lost: {type(exc).__name__}: {exc}".splitlines()[0]
                outcomes[j.id] = JointOutcome(j.id, EXIT_CRASHED, "crashed", reason)
        if progress is not None:
            counts = _counts(client, futures, outcomes, len(joints))
            if counts != last:
                progress(counts)
                last = counts
    return [outcomes[j.id] for j in joints]


def _counts(client, futures, outcomes: dict[str, JointOutcome], total: int) -> dict[str, int]:
    try:
        busy = {k for keys in client.processing().values() for k in keys}
    except Exception:  # the scheduler's view is a nicety for the count, never fatal
        busy = set()
    running = sum(1 for f, j in futures.items() if j.id not in outcomes and f.key in busy)
    failed = sum(o.attention for o in outcomes.values())
    return {"done": len(outcomes) - failed, "failed": failed, "running": running,
            "queued": total - len(outcomes) - running, "total": total}  # fmt: skip

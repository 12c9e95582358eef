"""Scheduled recalibration over a folder of logs, with a history database.

``recalibrate(logs_dir, params, db, ...)``: under a per-file lock, finds the logs
in the folder the database has not seen (by sha256: a renamed file is not
processed twice), estimates from each log and from the new batch together,
decides whether the parameter file needs an update (an identified parameter
moved by more than ``min_change`` of its std from the current value, or the
logged tracking ``theta_d - theta`` degraded past ``tracking_threshold``),
validates the candidate in closed loop as ``calibrate`` does, and replaces the
file only if validation passed (the previous file kept as a numbered copy and in
the database). Everything the job decided is recorded in one transaction after
the file is written: a job killed before that leaves no record, and the next job
redoes its work against whatever parameter file is then on disk (always a
complete one: the write is atomic).

Exit codes (``RecalibrationResult.exit_code``): 0 nothing to do, no change
needed, or updated; 1 an update was needed and failed validation (alert);
2 bad configuration; 3 another job holds the lock.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from calib import __version__
from calib.estimators.api import JOB_ESTIMATOR
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.exitcodes import EXIT_BAD_CONFIG, EXIT_LOCKED, EXIT_OK, EXIT_VALIDATION_FAILED
from calib.history import History, JobRecord
from calib.io import find_logs, log_sha256, read_run
from calib.io.errors import LogError
from calib.io.mapping import Mapping
from calib.io.run import Run
from calib.jobs.calibrate import (
    MOTION_CHANNELS,
    CalibrationInputError,
    CalibrationResult,
    load_current,
    propose,
    validate_proposal,
    write_proposal,
)
from calib.jobs.lock import job_lock
from calib.model.params import PlantParams
from calib.validation.criteria import PAPER_ERROR

TRAJECTORY_POINTS = 200  # EKF trajectory points kept per log and parameter

Progress = Callable[[str, int, int], None]


@dataclass
class RecalibrationResult:
    """What one job found and decided; ``as_dict`` is the CLI's ``--json`` object."""

    exit_code: int
    decision: str  # nothing_to_do | no_change | updated | validation_failed | locked | bad_config
    reason: str
    new_logs: list[str] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    moved: dict[str, float] = field(default_factory=dict)  # param -> change in std
    calibration: CalibrationResult | None = None
    job_id: int | None = None
    previous_copy: str | None = None

    def as_dict(self) -> dict[str, Any]:
        c = self.calibration
        out = {
            "exit_code": self.exit_code,
            "decision": self.decision,
            "reason": self.reason,
            "new_logs": self.new_logs,
            "skipped": self.skipped,
            "moved_sigmas": self.moved,
            "job_id": self.job_id,
            "previous_copy": self.previous_copy,
        }
        if c is not None:
            d = c.as_dict()
            out.update({k: d[k] for k in ("params", "std", "updated", "validation")})
        return out


def _tracking_error(run: Run) -> float | None:
    d = run.data
    if "theta_d" not in d:
        return None
    return float(np.max(np.abs(d["theta_d"].to_numpy() - d["theta"].to_numpy())))


def _estimate_rows(scope: str, sha: str | None, params: dict, std: dict, identified: dict,
                   current) -> list[dict]:  # fmt: skip
    return [{"scope": scope, "log_sha256": sha, "param": n, "value": float(v),
             "std": None if std.get(n) is None or not np.isfinite(std[n]) else float(std[n]),
             "identified": bool(identified.get(n)), "current": float(getattr(current, n))}
            for n, v in params.items()]  # fmt: skip


def _trajectories(run: Run, sha: str, prior) -> list[dict]:
    """The EKF's parameter trajectories through one log (dual-worm logs only)."""
    from calib.estimators.ekf import TRACKED, DriftEKF

    if "tau_m_beta" not in run.data:
        return []
    try:
        ekf = DriftEKF().fit([run], prior)
    except ValueError:
        return []
    t = ekf.trajectory_["t"]
    if t.size == 0:
        return []
    keep = np.unique(np.linspace(0, t.size - 1, min(TRAJECTORY_POINTS, t.size)).astype(int))
    return [{"log_sha256": sha, "param": n, "t": t[keep].tolist(),
             "value": ekf.trajectory_[n][keep].tolist(),
             "std": ekf.trajectory_[f"{n}_std"][keep].tolist()}
            for n in TRACKED if ekf.identified_.get(n)]  # fmt: skip


def recalibrate(logs_dir: str | Path, params: str | Path, db: str | Path,
                mapping: str | Path | Mapping | None = None, min_change: float = 3.0,
                tracking_threshold: float = PAPER_ERROR, estimator: str = JOB_ESTIMATOR,
                draws: int = 20, seed: int = 0, progress: Progress | None = None,
                now: Callable[[], datetime] | None = None,
                node: str | None = None) -> RecalibrationResult:  # fmt: skip
    """Run one recalibration job (module docstring). Never raises on a bad log.

    ``node``: the node of ``params`` to recalibrate (see ``calibrate``).
    """
    from calib.jobs.lock import LockedError

    params = Path(params)
    logs_dir = Path(logs_dir)
    clock = now or (lambda: datetime.now(UTC))
    if not logs_dir.is_dir():
        return RecalibrationResult(EXIT_BAD_CONFIG, "bad_config", f"{logs_dir}: not a folder")
    if min_change <= 0:
        return RecalibrationResult(EXIT_BAD_CONFIG, "bad_config", "--min-change must be > 0")
    try:
        with job_lock(params):
            return _job(logs_dir, params, Path(db), mapping, min_change, tracking_threshold,
                        estimator, draws, seed, progress, clock, node)  # fmt: skip
    except LockedError as exc:
        return RecalibrationResult(EXIT_LOCKED, "locked", str(exc))
    except CalibrationInputError as exc:
        return RecalibrationResult(EXIT_BAD_CONFIG, "bad_config", str(exc))


def batch_misfits(runs: list[Run]) -> dict[int, str]:
    """Which runs cannot join one batch fit, by index, with the reason.

    A run without the motion channels (a static test) cannot be fitted, and single-
    and dual-worm runs cannot be fitted together: the batch is the rig most of the
    new logs come from (the dual-worm joint on a tie). One such log must not sink
    the others (issue 15 item 9).
    """
    out: dict[int, str] = {}
    for k, run in enumerate(runs):
        missing = [c for c in MOTION_CHANNELS if c not in run.data]
        if missing:
            out[k] = (f"{missing[0]}: missing channel: cannot join the batch (friction "
                      f"calibration needs {', '.join(MOTION_CHANNELS)})")  # fmt: skip
    rest = [k for k in range(len(runs)) if k not in out]
    n_single = sum(runs[k].single_worm for k in rest)
    single = n_single > len(rest) - n_single
    for k in rest:
        if runs[k].single_worm != single:
            rig, batch = ("single", "dual") if runs[k].single_worm else ("dual", "single")
            n_batch = n_single if single else len(rest) - n_single
            out[k] = (f"rig: a {rig}-worm log cannot join the batch ({n_batch} of the "
                      f"{len(rest)} new logs are {batch}-worm)")  # fmt: skip
    return out


def _stamp(t: datetime) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class _Batch:
    """The new logs of one job: the usable runs and their paths, a history row per log."""

    runs: list[Run] = field(default_factory=list)
    paths: list[Path] = field(default_factory=list)
    log_rows: list[dict] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)


@dataclass
class _Job:
    """One job's fixed context: the file it updates, its history and its options."""

    params: Path
    history: History
    started: str
    params_text: str
    clock: Callable[[], datetime]
    min_change: float
    tracking_threshold: float
    draws: int
    seed: int
    progress: Progress | None
    note: str = ""  # said after every reason: the file changed since the job that wrote it
    db: Path | None = None  # the history's file (the record keeps the database as of the job)
    mapping: Mapping | None = None  # the logs' channel mapping

    @property
    def params_sha(self) -> str:
        return hashlib.sha256(self.params_text.encode()).hexdigest()

    def step(self, name: str, done: int = 0, total: int = 1) -> None:
        if self.progress is not None:
            self.progress(name, done, total)

    def record(self, decision: str, reason: str, code: int, logs: list, estimates: list,
               trajectories: list, validation, files: list) -> int:  # fmt: skip
        return self.history.record(JobRecord(
            self.started, _stamp(self.clock()), str(self.params), self.params_sha, decision,
            reason + self.note, code, __version__, logs, estimates, trajectories, validation,
            files))  # fmt: skip


def _job(logs_dir, params, db, mapping, min_change, tracking_threshold, estimator, draws,
         seed, progress, clock, node=None) -> RecalibrationResult:  # fmt: skip
    from calib.history import HistoryError

    started = _stamp(clock())
    current, mp = load_current(params, mapping, node)
    params_text = params.read_text(encoding="utf-8")
    try:
        history = History(db).__enter__()
    except HistoryError as exc:
        return RecalibrationResult(EXIT_BAD_CONFIG, "bad_config", str(exc))
    job = _Job(params, history, started, params_text, clock, min_change, tracking_threshold,
               draws, seed, progress, db=Path(db), mapping=mp)  # fmt: skip
    try:
        new, unhashable = _new_logs(logs_dir, history)
        last = history.last_written(str(params))
        if last is not None and last["sha256"] != job.params_sha:
            job.note = " (the parameter file changed since the job that wrote it)"
        if not new:
            reason = "no new logs"
            jid = job.record("nothing_to_do", reason, EXIT_OK, [], [], [], None, [])
            return RecalibrationResult(EXIT_OK, "nothing_to_do", reason + job.note,
                                       skipped=unhashable, job_id=jid)  # fmt: skip
        batch = _read_new(new, mp, unhashable, job)
        if not batch.runs:
            reason = f"no usable new logs ({len(batch.skipped)} skipped)"
            jid = job.record("nothing_to_do", reason, EXIT_OK, batch.log_rows, [], [], None, [])
            return RecalibrationResult(EXIT_OK, "nothing_to_do", reason + job.note, [],
                                       batch.skipped, job_id=jid)  # fmt: skip
        sha_of = {str(p): s for s, p in new.items()}
        estimates, trajectories = _per_log(batch, sha_of, current.plant, job)
        job.step("batch estimate")
        try:
            prop = propose(batch.runs, batch.paths, current, estimator)
        except CalibrationInputError as exc:
            reason = f"the batch could not be estimated: {exc}"
            for row in batch.log_rows:  # recorded as skipped, with the reason, not as used
                if row["status"] == "processed":
                    row.update(status="skipped", error=reason)
            jid = job.record("nothing_to_do", reason, EXIT_OK, batch.log_rows, estimates,
                             trajectories, None, [])  # fmt: skip
            return RecalibrationResult(EXIT_OK, "nothing_to_do", reason,
                                       [str(p) for p in batch.paths], batch.skipped,
                                       job_id=jid)  # fmt: skip
        estimates += _batch_rows(prop, batch, sha_of, current.plant)
        return _decide(job, batch, prop, estimates, trajectories)
    finally:
        history.__exit__(None, None, None)


def _new_logs(logs_dir: Path, history: History) -> tuple[dict[str, Path], list[dict[str, str]]]:
    """The logs in ``logs_dir`` that ``history`` has not seen, by sha256, and the unreadable."""
    digests: dict[Path, str] = {}
    unhashable: list[dict[str, str]] = []
    for p in find_logs(logs_dir):  # a folder that is not a readable bag is skipped and said
        try:
            digests[p] = log_sha256(p)
        except (LogError, OSError) as exc:
            if not isinstance(exc, LogError):
                exc = LogError(p, "file", f"unreadable ({exc.strerror or exc})")
            unhashable.append({"file": str(p), "error": str(exc)})
    seen = history.known(list(digests.values()))
    # one log per digest (the same bytes under two names are one log)
    new: dict[str, Path] = {}
    for p, s in digests.items():
        if s not in seen and s not in new:
            new[s] = p
    return new, unhashable


def _read_new(new: dict[str, Path], mp: Mapping, skipped: list[dict[str, str]],
              job: _Job) -> _Batch:  # fmt: skip
    """Read the new logs; one that is bad or cannot join the batch is skipped and recorded."""
    batch = _Batch(skipped=list(skipped))
    for k, (sha, p) in enumerate(sorted(new.items(), key=lambda kv: str(kv[1]))):
        job.step("reading logs", k, len(new))
        try:
            run = read_run(p, mp)
        except Exception as exc:  # a bad log is skipped, never fatal
            if not isinstance(exc, LogError):
                exc = LogError(p, "file", f"unreadable ({type(exc).__name__}: {exc})")
            batch.skipped.append({"file": str(p), "error": str(exc)})
            batch.log_rows.append({"sha256": sha, "path": str(p), "status": "skipped",
                                   "error": str(exc)})  # fmt: skip
            continue
        t = run.data["t"].to_numpy()
        batch.runs.append(run)
        batch.paths.append(p)
        batch.log_rows.append({"sha256": sha, "path": str(p), "status": "processed",
                               "duration_s": float(t[-1] - t[0]),
                               "max_tracking_error_rad": _tracking_error(run)})  # fmt: skip
    misfits = batch_misfits(batch.runs)
    for k in sorted(misfits, reverse=True):  # skipped, named and recorded; the rest used
        p = batch.paths.pop(k)
        batch.runs.pop(k)
        row = next(r for r in batch.log_rows if r["path"] == str(p))
        row.update(status="skipped", error=f"{p}: {misfits[k]}")
        batch.skipped.append({"file": str(p), "error": row["error"]})
    return batch


def _per_log(batch: _Batch, sha_of: dict[str, str], prior: PlantParams,
             job: _Job) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """Each log's own least-squares rows (with several logs) and its EKF trajectories."""
    estimates: list[dict] = []
    trajectories: list[dict] = []
    for k, (run, p) in enumerate(zip(batch.runs, batch.paths, strict=True)):
        job.step("per-log estimates", k, len(batch.runs))
        sha = sha_of[str(p)]
        if len(batch.runs) > 1:  # with one log the batch estimate is this one
            try:
                ls = LeastSquaresEstimator().fit([run], prior)
                estimates += _estimate_rows("log", sha, ls.params_, ls.std_, ls.identified_,
                                            prior)  # fmt: skip
            except ValueError:
                pass
        trajectories += _trajectories(run, sha, prior)
    return estimates, trajectories


def _batch_rows(prop: CalibrationResult, batch: _Batch, sha_of: dict[str, str],
                prior: PlantParams) -> list[dict]:  # fmt: skip
    """The batch estimate's rows: ``batch`` scope, and ``log`` too when it is one log's."""
    est = prop.estimates
    if len(batch.runs) > 1:
        return _estimate_rows("batch", None, est.params, est.std, est.identified, prior)
    # also as the batch, so "batch" rows are every job's decision basis
    sha = sha_of[str(batch.paths[0])]
    return [*_estimate_rows("log", sha, est.params, est.std, est.identified, prior),
            *_estimate_rows("batch", None, est.params, est.std, est.identified, prior)]  # fmt: skip


def _moved(prop: CalibrationResult, prior: PlantParams) -> dict[str, float]:
    """How far each identified parameter moved from ``prior``, in its std."""
    est, moved = prop.estimates, {}
    for n in prop.identified:
        sd = est.std.get(n)
        if sd is None or not sd > 0:
            continue
        moved[n] = float((est.params[n] - getattr(prior, n)) / sd)
    return moved


def _decide(job: _Job, batch: _Batch, prop: CalibrationResult, estimates: list[dict],
            trajectories: list[dict]) -> RecalibrationResult:  # fmt: skip
    """No change, or validate and write the candidate: the decision, recorded (with the
    calibration record its report draws, for an update or a failed validation)."""
    from calib.evidence import keep_record

    moved = _moved(prop, prop.current.plant)
    big = {n: z for n, z in moved.items() if abs(z) > job.min_change}
    errs = [e for e in (_tracking_error(r) for r in batch.runs) if e is not None]
    degraded = bool(errs) and max(errs) > job.tracking_threshold
    new_names = [str(p) for p in batch.paths]
    rows = (batch.log_rows, estimates, trajectories)
    if not big and not degraded:
        reason = (
            f"no identified parameter moved by more than {job.min_change:g} std "
            f"(largest {max((abs(z) for z in moved.values()), default=0.0):.2g})"
        )
        if errs:
            reason += (
                f"; logged tracking error {max(errs):.2e} rad within {job.tracking_threshold:g}"
            )
        jid = job.record("no_change", reason, EXIT_OK, *rows, None, [])
        return RecalibrationResult(EXIT_OK, "no_change", reason + job.note, new_names,
                                   batch.skipped, moved, prop, jid)  # fmt: skip
    why = []
    if big:
        why.append("moved: " + ", ".join(f"{n} {z:+.1f} std" for n, z in big.items()))
    if degraded:
        why.append(f"logged tracking error {max(errs):.2e} rad > {job.tracking_threshold:g}")
    prop = validate_proposal(prop, batch.runs, batch.paths, job.params, job.draws, job.seed,
                      job.progress, job.clock())  # fmt: skip
    v = prop.validation
    vdict = prop.as_dict()["validation"]
    if not v.passed:
        reason = (
            "update needed ("
            + "; ".join(why)
            + ") but validation failed: "
            + (v.violations[0] if v.violations else "?")
        )
        jid = job.record("validation_failed", reason, EXIT_VALIDATION_FAILED, *rows, vdict, [])
        prop = keep_record(job.history, job.db, jid, prop, batch.runs, job.mapping, job.seed)
        return RecalibrationResult(EXIT_VALIDATION_FAILED, "validation_failed",
                                   reason + job.note, new_names, batch.skipped, moved, prop,
                                   jid)  # fmt: skip
    prop = write_proposal(prop, job.params)
    written = job.params.read_text(encoding="utf-8")
    files = [
        {"role": "previous", "path": str(job.params), "sha256": job.params_sha,
         "content": job.params_text},
        {"role": "written", "path": str(job.params),
         "sha256": hashlib.sha256(written.encode()).hexdigest(), "content": written},
    ]  # fmt: skip
    reason = "updated (" + "; ".join(why) + ")"
    jid = job.record("updated", reason, EXIT_OK, *rows, vdict, files)
    prop = keep_record(job.history, job.db, jid, prop, batch.runs, job.mapping, job.seed)
    return RecalibrationResult(EXIT_OK, "updated", reason + job.note, new_names, batch.skipped,
                               moved, prop, jid, None if prop.previous_copy is None
                               else str(prop.previous_copy))  # fmt: skip

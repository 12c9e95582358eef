"""Validate a candidate parameter file in closed loop before it goes on the robot.

The plant is the new estimate, drawn ``draws`` times from its covariance (draw 0
is the estimate itself), with the measured backlash and end-float and the rig's
sensor models; the controller runs the candidate file and, for comparison, the
current one, on the same draws and inputs: the paper's eq (21) (two periods,
then the user lets go for 3 s) and the logged
``tau_u`` of each log (its first ``replay_s`` seconds). Every run is checked by
:func:`calib.validation.criteria.check_run`; the candidate passes when every
draw on every input passes. Figures: worst max and overall rms of
``theta_d - theta`` over draws and inputs.

This simulation shows the controller is safe on plants like the estimate; it
cannot show that the estimate is the joint's. That is the data gate's
(:mod:`calib.validation.data_gate`), combined with this result by
:func:`with_gate`: the file passes when both pass.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.estimators.parameters import ESTIMATED
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21, replay
from calib.sim.simulate import simulate
from calib.validation.criteria import PAPER_ERROR, RunCheck, check_run
from calib.validation.data_gate import USER_MIN, GateResult
from calib.validation.draws import draw_plants, with_frozen

EQ21_S = 4 * np.pi * 2  # s: two periods of eq (21)
HOLD_S = 3.0  # s of zero user torque after eq (21): the joint must stop and stay


def eq21_then_release(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq (21) for two periods, then the user lets go (no motion without the user)."""
    return np.where(t < EQ21_S, eq21(t), 0.0)


@dataclass
class ValidationResult:
    """Outcome of :func:`validate` (and :func:`with_gate`); ``summary`` is what a file records.

    ``passed``: the closed-loop criteria, and the data gate when one ran
    (``closed_loop_passed`` and ``data_gate.passed`` separately).
    """

    passed: bool
    max_tracking_error_rad: float
    old_max_tracking_error_rad: float | None
    violations: list[str]
    rms_tracking_error_rad: float
    old_rms_tracking_error_rad: float | None
    draws: int
    inputs: list[str]
    per_input: dict[str, dict] = field(default_factory=dict)
    old_violations: list[str] = field(default_factory=list)
    #: the candidate's violations on a drawn plant (not draw 0) where the current file
    #: fails the same criteria at least as badly: reported, not held against the update
    shared_violations: list[str] = field(default_factory=list)
    criterion_rad: float = PAPER_ERROR
    data_gate: GateResult | None = None
    closed_loop_passed: bool | None = None

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self, max_violations: int | None = None) -> dict:
        """The figures a parameter file and the ``--json`` output record.

        No ``None`` and no empty list (docs/data.md's ROS 2 loading rules): a figure
        that does not apply is left out.
        """
        out = {
            "passed": self.passed,
            "closed_loop_passed": self.passed
            if self.closed_loop_passed is None
            else self.closed_loop_passed,
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "old_max_tracking_error_rad": self.old_max_tracking_error_rad,
            "rms_tracking_error_rad": self.rms_tracking_error_rad,
            "old_rms_tracking_error_rad": self.old_rms_tracking_error_rad,
            "draws": self.draws,
            "inputs": self.inputs,
            "violations": self.violations[:max_violations],
            "shared_with_current": self.shared_violations[:max_violations],
        }
        if self.data_gate is not None:
            out["data_gate"] = self.data_gate.summary()
        return {k: v for k, v in out.items() if v is not None and v != []}


def with_gate(v: ValidationResult, gate: GateResult) -> ValidationResult:
    """``v`` with the data gate's verdict: passes when both pass; gate violations first."""
    return dataclasses.replace(
        v, passed=v.passed and gate.passed, violations=gate.violations + v.violations,
        data_gate=gate, closed_loop_passed=v.passed,
    )  # fmt: skip


def _inputs(logs: Sequence[Run], replay_s: float) -> list[tuple[str, Callable, float]]:
    out: list[tuple[str, Callable, float]] = [("eq21", eq21_then_release, EQ21_S + HOLD_S)]
    for i, run in enumerate(logs):
        d = run.data
        if np.max(np.abs(d["tau_u"].to_numpy())) < USER_MIN:
            continue  # no user in this log (a breakaway or static test): nothing to replay
        t = d["t"].to_numpy()
        keep = t - t[0] <= replay_s
        name = run.source.name if run.source is not None else f"log{i}"
        out.append((f"replay:{name}", replay(t[keep], d["tau_u"].to_numpy()[keep]),
                    float(t[keep][-1] - t[0])))  # fmt: skip
    return out


class _Memo:
    """A profile evaluated once per time grid: every draw and both files simulate the
    same input on the same grid (the user torque at 12 kHz, a fifth of a short run)."""

    def __init__(self, profile: Callable) -> None:
        self.profile = profile
        self.lock = threading.Lock()
        self.t: NDArray[np.float64] | None = None
        self.v: NDArray[np.float64] | None = None

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        with self.lock:
            if self.t is None or self.t.shape != t.shape or not np.array_equal(self.t, t):
                self.t, self.v = t.copy(), np.asarray(self.profile(t), dtype=np.float64)
            return self.v.copy()


def simulation_threads() -> int:
    """Simulations run at once: the threads this process is given.

    Inside a Dask worker (``calib fleet``) that is the worker's thread count, as Dask
    means it: a fleet's workers share the machine's cores, and a job that took every
    core under each worker would oversubscribe them (issue 18). Elsewhere it is the
    cores this process may use.
    """
    dask_threads = _dask_worker_threads()
    if dask_threads is not None:
        return dask_threads
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _dask_worker_threads() -> int | None:
    """The running Dask worker's thread count, or None outside one."""
    distributed = sys.modules.get("distributed")  # never imported just to ask
    if distributed is None:
        return None
    try:
        return max(1, int(distributed.get_worker().state.nthreads))
    except (ValueError, AttributeError):  # not in a worker's task
        return None


def validate(candidate: ParameterFile, plant: PlantParams,
             cov: NDArray[np.float64] | None = None, cov_names: Sequence[str] = (),
             logs: Sequence[Run] = (), current: ParameterFile | None = None,
             draws: int = 20, seed: int = 0, replay_s: float = 60.0,
             progress: Callable[[int, int], None] | None = None,
             frozen_std: Mapping[str, float] | None = None,
             around_current: bool = False) -> ValidationResult:  # fmt: skip
    """Run the closed-loop validation of the module docstring.

    Args:
        candidate: the parameter file to validate (its plant section is what the
            controller believes).
        plant: the plant to simulate (the new estimate, with backlash and
            end-float as measured); drawn from ``cov`` over ``cov_names``.
        logs: runs whose ``tau_u`` is replayed.
        current: the file in use now, run on the same draws for comparison.
        draws: number of plants (>= 1); seed: seeds the draws and sensor noise.
        replay_s: seconds of each log replayed.
        progress: called with (done, total) after each simulation.
        frozen_std: prior std of parameters ``cov`` does not cover (frozen by the
            estimator): drawn too, independently (:func:`draws.prior_std`).
        around_current: also ``max(1, draws // 4)`` plants drawn around the current
            file's values (the logs were recorded with it), draw 0 its values.
    """
    if draws < 1:
        raise ValueError("draws must be >= 1")
    single = any("tau_m_beta" not in r.data for r in logs)
    cfg = SimConfig(single_worm=single)
    cov, cov_names = with_frozen(cov, cov_names, frozen_std or {})
    plants = draw_plants(plant, cov, cov_names, draws, seed)
    if around_current and current is not None:
        # the logs' plant ran under the current file: its neighbourhood too (the
        # measured backlash and end-float kept)
        here = plant.with_values(**{n: getattr(current.plant, n) for n in ESTIMATED})
        plants += draw_plants(here, cov, cov_names, max(1, draws // 4), seed + 7919)
    inputs = [
        (name, _Memo(profile), duration) for name, profile, duration in _inputs(logs, replay_s)
    ]
    files = [("new", candidate)] + ([("old", current)] if current is not None else [])
    total, done = len(plants) * len(inputs) * len(files), 0
    checks: dict[str, dict[str, list[RunCheck]]] = {f: {n: [] for n, _, _ in inputs}
                                                     for f, _ in files}  # fmt: skip
    violations: dict[str, list[str]] = {f: [] for f, _ in files}
    shared: list[str] = []
    jobs = [(k, p, name, profile, duration, tag, pf) for k, p in enumerate(plants)
            for name, profile, duration in inputs for tag, pf in files]  # fmt: skip

    def one(job: tuple) -> RunCheck:
        k, p, _name, profile, duration, _tag, pf = job
        res = simulate(p, pf, profile, duration, cfg, seed=seed + 1000 * k + 1)
        return check_run(res, pf.controller.torque_limit)

    # the runs are independent and the kernel releases the GIL: one per core at a time,
    # each seeded by its own draw, taken back in order (the same result as one by one)
    with ThreadPoolExecutor(max_workers=simulation_threads()) as pool:
        results = iter(pool.map(one, jobs))
        for k, _p in enumerate(plants):
            run: dict[str, list[RunCheck]] = {tag: [] for tag, _ in files}
            lines: dict[str, list[str]] = {tag: [] for tag, _ in files}
            for name, _profile, _duration in inputs:
                for tag, _pf in files:
                    c = next(results)
                    checks[tag][name].append(c)
                    run[tag].append(c)
                    lines[tag] += [f"draw {k}, {name}: {v}" for v in c.violations]
                    done += 1
                    if progress is not None:
                        progress(done, total)
            for tag in lines:
                if tag == "new" and k > 0 and not_worse(run["new"], run.get("old")):
                    shared += lines[tag]
                else:
                    violations[tag] += lines[tag]

    def worst(tag: str) -> float:
        return max(c.max_tracking_error_rad for cs in checks[tag].values() for c in cs)

    def rms(tag: str) -> float:
        e2 = [c.rms_tracking_error_rad**2 for cs in checks[tag].values() for c in cs]
        return float(np.sqrt(np.mean(e2)))

    per_input = {
        name: {
            tag: {
                "max_tracking_error_rad": max(c.max_tracking_error_rad for c in checks[tag][name]),
                "rms_tracking_error_rad": float(
                    np.sqrt(np.mean([c.rms_tracking_error_rad**2 for c in checks[tag][name]]))
                ),
                "max_motor_torque_Nm": max(c.max_motor_torque_Nm for c in checks[tag][name]),
                "failed_draws": sum(not c.passed for c in checks[tag][name]),
            }
            for tag, _ in files
        }
        for name, _, _ in inputs
    }
    return ValidationResult(
        passed=not violations["new"],
        max_tracking_error_rad=worst("new"),
        old_max_tracking_error_rad=worst("old") if current is not None else None,
        violations=violations["new"],
        rms_tracking_error_rad=rms("new"),
        old_rms_tracking_error_rad=rms("old") if current is not None else None,
        draws=len(plants),
        inputs=[n for n, _, _ in inputs],
        per_input=per_input,
        old_violations=violations.get("old", []),
        shared_violations=shared,
    )


def _kinds(checks: Sequence[RunCheck]) -> set[str]:
    """The criteria the runs violated (their messages without their numbers)."""
    return {re.sub(r"[-+0-9.e]+", "#", v.split(" at t =")[0]) for c in checks
            for v in c.violations}  # fmt: skip


def not_worse(new: Sequence[RunCheck], old: Sequence[RunCheck] | None) -> bool:
    """On a drawn plant the current file fails too, the same criteria, at least as badly.

    ``new``, ``old``: the two files' runs on one drawn plant, every input. A draw
    varies what the data did not pin down (the frozen parameters at their prior
    std) as well as what they did; the update changes only the latter. Where the
    file in use already fails on that plant, refusing the update removes no risk:
    the candidate's violations there are reported (``shared_violations``) and not
    counted, provided it violates no criterion the current file does not and its
    worst tracking error is no larger, to one link-encoder count (a smaller
    difference is the encoder's quantization, not the file's). Draw 0, the estimate
    itself, is always judged on its own (docs/validation.md, "Safety draws").
    """
    if not old or all(c.passed for c in new):
        return False
    worst = max(c.max_tracking_error_rad for c in new)
    count = SimConfig().res_link
    return (
        _kinds(new) <= _kinds(old) and worst <= max(c.max_tracking_error_rad for c in old) + count
    )

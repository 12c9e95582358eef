"""Validate a candidate parameter file in closed loop before it goes on the robot.

The plant is the new estimate, drawn ``draws`` times from its covariance (draw 0
is the estimate itself), with the measured backlash and end-float and the rig's
sensor models; the controller runs the candidate file and, for comparison, the
current one, on the same draws and inputs: the paper's eq (21) (two periods,
then the user lets go for 3 s) and the logged
``tau_u`` of each log (its first ``replay_s`` seconds). Every run is checked by
:func:`calib.validation.criteria.check_run`; the candidate passes when every
draw on every input passes. The prediction check (held-out fit % of ``theta``)
is reported beside, for the new and the current plant, not a pass criterion of
its own: its figure depends on how much the held-out part moves. Figures:
worst max and overall rms of ``theta_d - theta`` over draws and inputs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21, replay
from calib.sim.simulate import simulate
from calib.validation.criteria import DEADBAND, PAPER_ERROR, RunCheck, check_run
from calib.validation.draws import draw_plants
from calib.validation.prediction import prediction_check

EQ21_S = 4 * np.pi * 2  # s: two periods of eq (21)
RELEASE_S = 3.0  # s of zero user torque after eq (21): the joint must stop and stay


def eq21_then_release(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq (21) for two periods, then the user lets go (no motion without the user)."""
    return np.where(t < EQ21_S, eq21(t), 0.0)


@dataclass
class ValidationResult:
    """Outcome of :func:`validate`; ``as_dict`` is what the parameter file records."""

    passed: bool
    max_tracking_error_rad: float
    old_max_tracking_error_rad: float | None
    fit_percent: float | None
    violations: list[str]
    rms_tracking_error_rad: float
    old_rms_tracking_error_rad: float | None
    old_fit_percent: float | None
    draws: int
    inputs: list[str]
    per_input: dict[str, dict] = field(default_factory=dict)
    old_violations: list[str] = field(default_factory=list)
    prediction: list[dict] = field(default_factory=list)
    criterion_rad: float = PAPER_ERROR

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self, max_violations: int | None = None) -> dict:
        """The figures a parameter file and the ``--json`` output record."""
        return {
            "passed": self.passed,
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "old_max_tracking_error_rad": self.old_max_tracking_error_rad,
            "fit_percent": self.fit_percent,
            "old_fit_percent": self.old_fit_percent,
            "rms_tracking_error_rad": self.rms_tracking_error_rad,
            "old_rms_tracking_error_rad": self.old_rms_tracking_error_rad,
            "draws": self.draws,
            "inputs": self.inputs,
            "violations": self.violations[:max_violations],
        }


def _inputs(logs: Sequence[Run], replay_s: float) -> list[tuple[str, Callable, float]]:
    out: list[tuple[str, Callable, float]] = [("eq21", eq21_then_release, EQ21_S + RELEASE_S)]
    for i, run in enumerate(logs):
        d = run.data
        if np.max(np.abs(d["tau_u"].to_numpy())) < 2 * DEADBAND:
            continue  # no user in this log (a breakaway or static test): nothing to replay
        t = d["t"].to_numpy()
        keep = t - t[0] <= replay_s
        name = run.source.name if run.source is not None else f"log{i}"
        out.append((f"replay:{name}", replay(t[keep], d["tau_u"].to_numpy()[keep]),
                    float(t[keep][-1] - t[0])))  # fmt: skip
    return out


def validate(candidate: ParameterFile, plant: PlantParams,
             cov: NDArray[np.float64] | None = None, cov_names: Sequence[str] = (),
             logs: Sequence[Run] = (), current: ParameterFile | None = None,
             draws: int = 20, seed: int = 0, replay_s: float = 60.0,
             progress: Callable[[int, int], None] | None = None) -> ValidationResult:  # fmt: skip
    """Run the closed-loop validation of the module docstring.

    Args:
        candidate: the parameter file to validate (its plant section is what the
            controller believes).
        plant: the plant to simulate (the new estimate, with backlash and
            end-float as measured); drawn from ``cov`` over ``cov_names``.
        logs: runs whose ``tau_u`` is replayed and that get the prediction check.
        current: the file in use now, run on the same draws for comparison.
        draws: number of plants (>= 1); seed: seeds the draws and sensor noise.
        replay_s: seconds of each log replayed.
        progress: called with (done, total) after each simulation.
    """
    if draws < 1:
        raise ValueError("draws must be >= 1")
    single = any("tau_m_beta" not in r.data for r in logs)
    cfg = SimConfig(single_worm=single)
    plants = draw_plants(plant, cov, cov_names, draws, seed)
    inputs = _inputs(logs, replay_s)
    files = [("new", candidate)] + ([("old", current)] if current is not None else [])
    total, done = len(plants) * len(inputs) * len(files), 0
    checks: dict[str, dict[str, list[RunCheck]]] = {f: {n: [] for n, _, _ in inputs}
                                                     for f, _ in files}  # fmt: skip
    violations: dict[str, list[str]] = {f: [] for f, _ in files}
    for k, p in enumerate(plants):
        for name, profile, duration in inputs:
            for tag, pf in files:
                res = simulate(p, pf, profile, duration, cfg, seed=seed + 1000 * k + 1)
                c = check_run(res, pf.controller.torque_limit)
                checks[tag][name].append(c)
                violations[tag] += [f"draw {k}, {name}: {v}" for v in c.violations]
                done += 1
                if progress is not None:
                    progress(done, total)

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
    pred = [prediction_check(r, plant, candidate) for r in logs]
    fits = [p["fit_percent"] for p in pred if p.get("fit_percent") is not None]
    old_fits = []
    if current is not None:  # what the current file's plant predicts on the same windows
        old = [prediction_check(r, current.plant, current) for r in logs]
        old_fits = [p["fit_percent"] for p in old if p.get("fit_percent") is not None]
        for p, o in zip(pred, old, strict=True):
            p["old_fit_percent"] = o.get("fit_percent")
    return ValidationResult(
        passed=not violations["new"],
        max_tracking_error_rad=worst("new"),
        old_max_tracking_error_rad=worst("old") if current is not None else None,
        fit_percent=float(np.min(fits)) if fits else None,
        violations=violations["new"],
        rms_tracking_error_rad=rms("new"),
        old_rms_tracking_error_rad=rms("old") if current is not None else None,
        old_fit_percent=float(np.min(old_fits)) if old_fits else None,
        draws=len(plants),
        inputs=[n for n, _, _ in inputs],
        per_input=per_input,
        old_violations=violations.get("old", []),
        prediction=pred,
    )

"""Closed-loop logs under conditions the estimators do not assume (the mismatch matrix).

An estimator tuned until it matches its own generator has learned the generator.
A :class:`Mismatch` describes one way the rig that produced a log differs from
what the estimators take for granted: the controller's velocity feedback, the
current loop, the logging's torque timing, and a plant whose Stribeck curve and
link terms are not the prior's. :func:`operation_log` simulates an ordinary
closed-loop session ("normal use", not an excitation designed for the
estimator) under it: the user pushes the handle to random plateaus, about half
of them slow (0.0012 to 0.0055 rad/s with ``K_u`` = 0.01, in the Stribeck region
below 0.006 rad/s), in both directions, with a small multisine on the fast ones.

The controller always runs the prior file (the paper's Table 1 by default); the
truth is the prior moved by a worn joint's friction and dampings and then by the
case's plant changes, so every frozen parameter is stale.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import Profile
from calib.sim.simulate import SimResult, simulate

#: a worn joint relative to Table 1 (as ``calib.sim.examples.WORN``, friction and
#: damping only; the mesh stays rigid so that the cases isolate one effect each)
WORN_FRICTION = {
    "mu_s_alpha": 0.15,
    "mu_d_alpha": 0.125,
    "mu_s_beta": 0.176,
    "mu_d_beta": 0.154,
    "C_alpha": 0.0013,
    "C_beta": 0.0012,
}


@dataclass(frozen=True)
class Mismatch:
    """One cell of the mismatch matrix (defaults: the estimators' own assumptions).

    Attributes:
        name: label of the cell.
        velocity_source: the rig controller's speed feedback, ``worm`` (encoders / N)
            or ``link`` (the link encoder).
        velocity_cutoff_hz: low-pass on the controller's backward-difference speed.
        position_source: the PID's position error from the ``worm`` encoders / N
            (slow sliding is steady) or the ``link`` encoder, whose count makes it
            stick-slip (``docs/model.md``, "Slow sliding can be steady or stick-slip").
        t_current: the motors' current-loop time constant, s.
        timing_skew: samples by which the logged motor torques are late (+) or
            early (-) against the angles, beyond docs/data.md's "held" convention.
        mu_ratio: factor on the true ``mu_s/mu_d - 1`` per worm, relative to the
            worn joint's (1.15 = the Stribeck excess 15 % larger than assumed).
        link_scale: factor on the true ``C_theta`` and ``J_theta`` (never
            identified, so always frozen at the prior's).
        epsilon_scale: factor on the true ``epsilon``.
        slow_fraction: probability that a plateau is slow (Stribeck region).
    """

    name: str = "nominal"
    velocity_source: str = "worm"
    velocity_cutoff_hz: float = 40.0
    position_source: str = "worm"
    t_current: float = 1.0e-3
    timing_skew: float = 0.0
    mu_ratio: float = 1.0
    link_scale: float = 1.0
    epsilon_scale: float = 1.0
    slow_fraction: float = 0.45

    def truth(self, prior: PlantParams) -> PlantParams:
        """The true plant of this cell: the prior worn, then moved by the cell."""
        worn = prior.with_values(**WORN_FRICTION)
        values: dict[str, float] = {}
        for worm in ("alpha", "beta"):
            mu_d = getattr(worn, f"mu_d_{worm}")
            excess = getattr(worn, f"mu_s_{worm}") / mu_d - 1.0
            values[f"mu_s_{worm}"] = mu_d * (1.0 + self.mu_ratio * excess)
        values["C_theta"] = prior.C_theta * self.link_scale
        values["J_theta"] = prior.J_theta * self.link_scale
        values["epsilon"] = prior.epsilon * self.epsilon_scale
        return worn.with_values(**values)


def operation_profile(duration: float, seed: int, slow_fraction: float = 0.45) -> Profile:
    """User torque of ordinary use: random plateaus, about ``slow_fraction`` slow (N m)."""
    rng = np.random.default_rng(seed)
    knots_t, knots_v = [0.0], [0.0]
    t, i = 0.0, 0
    while t < duration:
        sign = 1.0 if i % 2 == 0 else -1.0
        slow = rng.uniform() < slow_fraction
        level = rng.uniform(0.12, 0.55) if slow else rng.uniform(0.8, 4.0)
        for span, value in (
            (rng.uniform(0.3, 0.8), 0.0),
            (0.4, sign * level),
            (rng.uniform(2.0, 4.0), sign * level),
            (0.4, 0.0),
        ):
            t += span
            knots_t.append(t)
            knots_v.append(value)
        i += 1
    kt, kv = np.asarray(knots_t), np.asarray(knots_v)
    freqs = np.array([0.7, 1.3, 2.9])
    phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)

    def profile(tt: NDArray[np.float64]) -> NDArray[np.float64]:
        base = np.interp(tt, kt, kv)
        ms = np.sum(np.sin(2 * np.pi * freqs[:, None] * tt[None, :] + phases[:, None]), axis=0)
        amp = 0.15 * np.clip(np.abs(base) - 0.8, 0.0, None)
        return base + np.sign(base) * amp * ms / freqs.size

    return profile


def skew_torques(run: Run, samples: float) -> Run:
    """The run with its motor-torque channels ``samples`` periods late (linear interp.)."""
    if samples == 0.0:
        return run
    d = run.data.copy()
    k = np.arange(len(d), dtype=float)
    for ch in ("tau_m_alpha", "tau_m_beta"):
        if ch in d:
            d[ch] = np.interp(k - samples, k, d[ch].to_numpy())
    meta = {**run.metadata, "mismatch.timing_skew": repr(float(samples))}
    return dataclasses.replace(run, data=d, metadata=meta)


def operation_log(
    case: Mismatch,
    prior_file: ParameterFile,
    seed: int,
    duration: float = 60.0,
) -> SimResult:
    """A closed-loop log of ordinary use under ``case``, the controller on ``prior_file``."""
    extra = {
        **prior_file.controller.extra,
        "velocity_source": case.velocity_source,
        "velocity_cutoff_hz": case.velocity_cutoff_hz,
        "position_source": case.position_source,
    }
    ctrl = dataclasses.replace(
        prior_file, controller=dataclasses.replace(prior_file.controller, extra=extra)
    )
    truth = case.truth(prior_file.plant)
    res = simulate(
        truth,
        ctrl,
        operation_profile(duration, seed, case.slow_fraction),
        duration,
        SimConfig(t_current=case.t_current),
        seed=seed,
        metadata={"mismatch": case.name},
    )
    return dataclasses.replace(res, run=skew_torques(res.run, case.timing_skew))

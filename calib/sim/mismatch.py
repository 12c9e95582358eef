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
from calib.model.mechanics import SLOW_SPEED
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.examples import WORN
from calib.sim.profiles import Profile
from calib.sim.simulate import SimResult, simulate

#: a worn joint relative to Table 1 (``calib.sim.examples.WORN``, friction and
#: damping only; the mesh stays rigid so that the cases isolate one effect each)
WORN_FRICTION = {k: v for k, v in WORN.items() if k.startswith(("mu_", "C_"))}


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
        mu_ratio: factor on the true ``mu_s/mu_d`` per worm, relative to the prior's
            ratio (the issue's "ratio +-15 % from the prior's": 1.15 = ``mu_s/mu_d``
            15 % above the prior file's; with Table 1, alpha 1.2 -> 1.38, beta
            1.143 -> 1.314; 0.85 gives 1.02 and 0.971, i.e. the beta worm's friction
            then rises slightly out of rest).
        link_scale: factor on the true ``C_theta`` and ``J_theta`` (never
            identified, so always frozen at the prior's).
        epsilon_scale: factor on the true ``epsilon``.
        slow_fraction: probability that a plateau is slow (Stribeck region).
        link_counts: counts per revolution of the rig's link encoder, which the
            controller's ``link`` speed (and, with ``position_source="link"``, its
            position loop) reads; the estimators use the worm encoders. In the
            position loop the paper's 20 000 counts make every count a ``Kp`` x
            0.31 mrad step of the acceleration demand, and slow sliding then stalls
            and restarts (about 12 stops/s on slow plateaus); ``link`` speed at
            40 Hz from 2^20 counts slides steadily (:func:`slow_sliding`).
        worm_counts: counts per revolution of the worm encoders (the estimators' and
            the ``worm`` speed feedback's).
        rate_hz: the rig's control and logging rate, Hz (None: the prior file's
            ``controller.rate_hz``, 600 Hz for Table 1).
        adc_bits: resolution of the torque channels and the DAC (12: the paper's rig).
        steady: what the cell's slow sliding is (``True`` steady, ``False``
            stick-slip, ``None`` either: it stalls on some seeds only), checked from
            the truth columns by :func:`slow_sliding` in the tests.
    """

    name: str = "nominal"
    velocity_source: str = "link"
    velocity_cutoff_hz: float = 40.0
    position_source: str = "worm"
    t_current: float = 1.0e-3
    timing_skew: float = 0.0
    mu_ratio: float = 1.0
    link_scale: float = 1.0
    epsilon_scale: float = 1.0
    slow_fraction: float = 0.45
    link_counts: int = 2**20
    worm_counts: int = SimConfig.worm_counts
    rate_hz: float | None = None
    adc_bits: int = SimConfig.adc_bits
    steady: bool | None = True

    def truth(self, prior: PlantParams) -> PlantParams:
        """The true plant of this cell: the prior worn, then moved by the cell."""
        worn = prior.with_values(**WORN_FRICTION)
        values: dict[str, float] = {}
        for worm in ("alpha", "beta"):
            ratio = getattr(prior, f"mu_s_{worm}") / getattr(prior, f"mu_d_{worm}")
            values[f"mu_s_{worm}"] = getattr(worn, f"mu_d_{worm}") * ratio * self.mu_ratio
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
    rate = prior_file.controller.rate_hz if case.rate_hz is None else case.rate_hz
    ctrl = dataclasses.replace(
        prior_file,
        controller=dataclasses.replace(prior_file.controller, extra=extra, rate_hz=rate),
    )
    truth = case.truth(prior_file.plant)
    res = simulate(
        truth,
        ctrl,
        operation_profile(duration, seed, case.slow_fraction),
        duration,
        SimConfig(
            t_current=case.t_current,
            link_counts=case.link_counts,
            worm_counts=case.worm_counts,
            adc_bits=case.adc_bits,
        ),
        seed=seed,
        metadata={"mismatch": case.name},
    )
    return dataclasses.replace(res, run=skew_torques(res.run, case.timing_skew))


#: true link speed (rad/s) from which sliding is usable by the estimators (least
#: squares' ``min_speed``: slower, the encoders count too seldom)
MIN_SLOW = 0.001
#: true link speed (rad/s) below which the plant is stuck (stiction holds it at 0)
STUCK_SPEED = 1e-7


def slow_sliding(res: SimResult) -> dict[str, float]:
    """How the log's slow motion slides, from its truth columns.

    ``slow_share``: fraction of the sliding time (true speed above ``STUCK_SPEED``)
    below ``SLOW_SPEED`` (the issue asks for at least 20 %). On the slow plateaus
    of the user's torque (constant, 0.1 to 0.6 N m, after their first 0.3 s):
    ``stuck_share``, the fraction of time the link is stuck, and ``stops_per_s``,
    how often it stalls (sliding -> stuck; each stall is followed by a restart or
    the plateau's end). Steady sliding: no stops. ``slow_s_each_way``: the shorter
    of the two directions' slow sliding time, s (true speed from ``MIN_SLOW`` to
    ``SLOW_SPEED``): the two worms' Stribeck excesses need both directions.
    """
    tu = res.truth["tau_u_true"].to_numpy()
    signed = res.truth["theta_dot_true"].to_numpy()
    v = np.abs(signed)
    period = float(np.median(np.diff(res.run.data["t"].to_numpy())))
    moving = v > STUCK_SPEED
    slow_share = float(np.sum(moving & (v < SLOW_SPEED)) / max(np.sum(moving), 1))
    band = (v >= MIN_SLOW) & (v < SLOW_SPEED)
    each_way = float(min(np.sum(band & (signed > 0)), np.sum(band & (signed < 0))) * period)
    const = np.r_[False, np.abs(np.diff(tu)) < 1e-12] & (np.abs(tu) > 0.1) & (np.abs(tu) < 0.6)
    idx = np.flatnonzero(const)
    if idx.size == 0:
        return {"slow_share": slow_share, "slow_s_each_way": each_way,
                "stuck_share": float("nan"), "stops_per_s": float("nan")}  # fmt: skip
    start = np.r_[True, np.diff(idx) > 1]
    first = np.flatnonzero(start)[np.cumsum(start) - 1]
    use = idx[(np.arange(idx.size) - first) * period > 0.3]
    stuck = v[use] <= STUCK_SPEED
    stops = np.sum(stuck[1:] & ~stuck[:-1] & (np.diff(use) == 1))
    return {
        "slow_share": slow_share,
        "slow_s_each_way": each_way,
        "stuck_share": float(stuck.mean()) if use.size else float("nan"),
        "stops_per_s": float(stops / max(use.size * period, period)),
    }


#: the mismatch matrix of issue 13: one condition moved per cell, from a nominal
#: cell whose slow sliding is steady (see ``Mismatch.link_counts``)
MATRIX: tuple[Mismatch, ...] = (
    Mismatch("nominal"),
    # stalls on some seeds (seed 0: 5.8 stops/s on slow plateaus, seed 1: none)
    Mismatch("velocity from the worm encoders", velocity_source="worm", steady=None),
    Mismatch("current loop 0 ms", t_current=0.0),
    # stalls on some seeds (seed 0: 0.6 stops/s on slow plateaus)
    Mismatch("current loop 3 ms", t_current=3.0e-3, steady=None),
    Mismatch("torque skew +0.25 sample", timing_skew=0.25),
    Mismatch("torque skew -0.25 sample", timing_skew=-0.25),
    Mismatch("mu_s/mu_d x0.85", mu_ratio=0.85),
    Mismatch("mu_s/mu_d x1.15", mu_ratio=1.15),
    Mismatch("C_theta, J_theta x0.7", link_scale=0.7),
    Mismatch("C_theta, J_theta x1.3", link_scale=1.3),
    Mismatch("epsilon x0.5", epsilon_scale=0.5),
    Mismatch("epsilon x2", epsilon_scale=2.0),
    Mismatch(
        "stick-slip (20 000-count link encoder)",
        velocity_source="worm",
        position_source="link",
        link_counts=20000,
        slow_fraction=0.6,
        steady=False,
    ),
)

#: beyond the issue's list: rigs that sample, count and convert otherwise. The
#: estimators' numbers were set at 600 Hz with 2000-count worm encoders and 12-bit
#: torques (the paper's rig and this project's simulator); in these cells they are
#: not. The controller runs at the rig's rate too. Coarser worm encoders stall the
#: slow plateaus on some seeds (the position loop reads them), as does 300 Hz
#: (measured over 20 seeds: up to 6.2 and 0.4 stops/s).
RIGS: tuple[Mismatch, ...] = (
    Mismatch("sampled at 1000 Hz", rate_hz=1000.0),
    Mismatch("sampled at 300 Hz", rate_hz=300.0, steady=None),
    Mismatch("worm encoders 1000 counts", worm_counts=1000, steady=None),
    Mismatch("worm encoders 8192 counts", worm_counts=8192),
    Mismatch("torques 10-bit", adc_bits=10),
)

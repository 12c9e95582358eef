"""A static deflection test with known truth, built from the paper's Table 3.

Table 3 (tool tip at L = 0.4 m): 10 N gives 0.36 mm = 0.16 mm end-float +
0.20 mm link/shaft flexibility; 20 N gives 0.74 mm = 0.32 + 0.42 mm. The
generator is linear with the least-squares slopes through the origin of those
two rows (0.016 mm/N end-float, 0.0208 mm/N link/shaft: Table 3 to 4 %), plus
optional axial play of the worm (a dead band at load reversal) and a
friction hysteresis of the link/shaft (a play operator on the force).

Physics (docs/measurement.md): end-float turns the wheel, and so the link, by
``delta_theta = c_ef f L + x_p / r_theta`` (``x_p`` the worm's position in its
axial play); the worm's axial displacement is ``d_axial = r_theta delta_theta``
(the thread's axial travel equals the wheel's surface travel, docs/model.md's
``z = x tan(gamma)``); the tip moves by ``L delta_theta`` plus the link/shaft
bending ``d_link``. Sensors: link encoder (floor, 20 000 counts/rev), dial or
LVDT gauges (1 um resolution, 0.5 um noise), load cell (0.02 N noise).

:func:`static_test` holds the force in steps; :func:`ramp_test` drives it along a
slow continuous ramp (a motorised stand: 0 -> +20 -> 0 -> -20 -> 0 N) through the
same joint and instruments, with a force gauge read to 0.01 N and, optionally, a
slow AR(1) drift of the gauges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.signal import lfilter

from calib.io.run import Run
from calib.measure.backlash import play_state

#: Table 3: force (N), tip deflection total, due to end-float, due to link/shaft (m)
TABLE3: tuple[tuple[float, float, float, float], ...] = (
    (10.0, 0.36e-3, 0.16e-3, 0.20e-3),
    (20.0, 0.74e-3, 0.32e-3, 0.42e-3),
)
TABLE3_LEVER_M = 0.4


def table3_slope(column: int) -> float:
    """Least-squares slope through the origin of a Table 3 column (1 total, 2 end-float,
    3 link), m of tip deflection per N."""
    f = np.array([row[0] for row in TABLE3])
    d = np.array([row[column] for row in TABLE3])
    return float(f @ d / (f @ f))


END_FLOAT_M_PER_N = table3_slope(2)  # 1.6e-5 m/N
LINK_M_PER_N = table3_slope(3)  # 2.08e-5 m/N


def load_steps(max_force: float = 20.0, step: float = 2.5, both_directions: bool = True) -> list:
    """The force levels of the procedure (N): 0, loading to max, unloading to 0,
    then the same pushing the other way (docs/measurement.md)."""
    n = round(max_force / step)
    up = [step * k for k in range(n + 1)]
    levels = up + up[-2::-1]
    if both_directions:
        levels += [-x for x in up[1:]] + [-x for x in up[-2::-1]]
    return levels


def _trajectory(levels, dwell_s, ramp_s, rate_hz):
    """Force (N) against time (s): dwell at each level, linear ramp to the next."""
    knots_t, knots_f = [0.0], [levels[0]]
    t = 0.0
    for k, level in enumerate(levels):
        if k:
            t += ramp_s
            knots_t.append(t)
            knots_f.append(level)
        t += dwell_s
        knots_t.append(t)
        knots_f.append(level)
    tt = np.arange(round(t * rate_hz)) / rate_hz
    return tt, np.interp(tt, knots_t, knots_f)


def _sides(f: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sign of the last nonzero force (0 before any): the worm's end of its play."""
    s = np.sign(f)
    idx = np.where(s != 0, np.arange(s.size), 0)
    np.maximum.accumulate(idx, out=idx)
    return s[idx]


@dataclass(frozen=True)
class Rig:
    """The joint under test (SI): lever, wheel radius, the two compliances (m/N at
    the tip), worm axial play (m) and link/shaft friction hysteresis (m at the tip)."""

    lever_m: float = TABLE3_LEVER_M
    r_theta: float = 0.025
    end_float_m_per_N: float = END_FLOAT_M_PER_N
    link_m_per_N: float = LINK_M_PER_N
    axial_play_m: float = 0.0
    hysteresis_m: float = 0.0


@dataclass(frozen=True)
class Sensors:
    """Link encoder (counts/rev, read by floor), gauges (resolution, white noise,
    and an optional AR(1) part of std ``gauge_drift_m`` and time constant
    ``gauge_drift_s``), load cell or force gauge (noise, resolution; 0: none)."""

    link_counts: int = 20000
    gauge_resolution_m: float = 1e-6
    gauge_sigma_m: float = 0.5e-6
    force_sigma_N: float = 0.02
    force_resolution_N: float = 0.0
    gauge_drift_m: float = 0.0
    gauge_drift_s: float = 1.0


def _ar1(rng: np.random.Generator, n: int, sigma: float, a: float) -> NDArray[np.float64]:
    """Stationary AR(1) noise of std ``sigma`` and lag-one correlation ``a``."""
    w = sigma * rng.standard_normal(n)
    w[1:] *= math.sqrt(1.0 - a * a)
    return lfilter([1.0], [1.0, -a], w)


def _measure(t, f, rig: Rig, sensors: Sensors, channels, rng, seed: int) -> Run:
    """The readings of a static test under the true force ``f`` (N) at times ``t`` (s)."""
    L, r_theta, k_link = rig.lever_m, rig.r_theta, rig.link_m_per_N
    c_ef = rig.end_float_m_per_N / L**2  # rad/(N m): L delta_theta = c_ef L^2 f
    x_play = 0.5 * rig.axial_play_m * _sides(f)  # the worm's place in its play, m
    d_theta = c_ef * f * L + x_play / r_theta
    if rig.hysteresis_m > 0.0:  # link/shaft as a Prandtl element: a play of width w on f
        w = rig.hysteresis_m / k_link
        reset = np.zeros(f.size, dtype=bool)
        reset[0] = True
        z, _, _ = play_state(np.ascontiguousarray(f), w, reset)
        d_link = k_link * (f - z)
    else:
        d_link = k_link * f
    d_tip = L * d_theta + d_link
    period = float(t[1] - t[0]) if t.size > 1 else 1.0
    s = sensors

    def gauge(x: NDArray[np.float64]) -> NDArray[np.float64]:
        noisy = x + s.gauge_sigma_m * rng.standard_normal(x.size)
        if s.gauge_drift_m > 0.0:
            noisy += _ar1(rng, x.size, s.gauge_drift_m, math.exp(-period / s.gauge_drift_s))
        return np.round(noisy / s.gauge_resolution_m) * s.gauge_resolution_m

    f_read = f + s.force_sigma_N * rng.standard_normal(f.size)
    if s.force_resolution_N > 0.0:
        f_read = np.round(f_read / s.force_resolution_N) * s.force_resolution_N
    data = {"t": t, "f_tip": f_read, "d_tip": gauge(d_tip)}
    if "d_axial" in channels:
        data["d_axial"] = gauge(r_theta * d_theta)
    if "theta" in channels:
        res = 2.0 * math.pi / s.link_counts
        th0 = rng.uniform(0.0, res) + 0.5  # where the link stands on the encoder, rad
        data["theta"] = np.floor((th0 + d_theta) / res) * res
    meta = {
        "source": "calib.measure.static_sim",
        "rig": "static-test",
        "seed": str(seed),
        "lever_m": repr(float(L)),
        "r_theta": repr(float(r_theta)),
        "link_counts": str(s.link_counts),
        "gauge_resolution_m": repr(float(s.gauge_resolution_m)),
        "truth.end_float_compliance": repr(float(c_ef)),
        "truth.link_compliance": repr(float(k_link)),
        "truth.end_float_play": repr(float(rig.axial_play_m)),
        "truth.end_float_mm_per_N": repr(float(rig.end_float_m_per_N * 1e3)),
        "truth.link_mm_per_N": repr(float(k_link * 1e3)),
        "truth.link_hysteresis": repr(float(rig.hysteresis_m)),
    }
    return Run(pd.DataFrame(data), meta)


def static_test(
    *,
    lever_m: float = TABLE3_LEVER_M,
    r_theta: float = 0.025,
    end_float_m_per_N: float = END_FLOAT_M_PER_N,
    link_m_per_N: float = LINK_M_PER_N,
    axial_play_m: float = 0.0,
    hysteresis_m: float = 0.0,
    levels: Sequence[float] | None = None,
    cycles: int = 2,
    dwell_s: float = 3.0,
    ramp_s: float = 1.0,
    rate_hz: float = 50.0,
    link_counts: int = 20000,
    gauge_resolution_m: float = 1e-6,
    gauge_sigma_m: float = 0.5e-6,
    force_sigma_N: float = 0.02,
    channels: Sequence[str] = ("d_axial", "theta"),
    seed: int = 0,
) -> Run:
    """Simulate a static deflection test (a Run of ``t, f_tip, d_tip`` + ``channels``).

    Args:
        lever_m: centre of rotation to the tip, m.
        r_theta: wheel pitch radius, m (converts the worm's axial travel to link rotation).
        end_float_m_per_N: tip deflection due to end-float per N at the tip, m/N.
        link_m_per_N: tip deflection due to link/shaft flexibility per N, m/N.
        axial_play_m: worm axial play (dead band taken up at load reversal), m.
        hysteresis_m: link/shaft friction hysteresis, unloading minus loading
            tip deflection at the same force, m.
        levels: force steps, N (default :func:`load_steps`: 0 to 20 N in 2.5 N
            steps and back, both directions); repeated ``cycles`` times.
        dwell_s, ramp_s, rate_hz: time at each step and between steps (s), log rate (Hz).
        link_counts: link encoder counts per revolution (reading = floor).
        gauge_resolution_m, gauge_sigma_m: gauges' resolution and noise (1 sigma), m.
        force_sigma_N: load-cell noise (1 sigma), N.
        channels: which of ``d_axial`` and ``theta`` are logged besides f_tip, d_tip.
        seed: seeds every random draw (numpy Generator).

    Returns:
        The run, with metadata ``lever_m``, ``r_theta`` and the truth:
        ``truth.end_float_compliance`` (rad/(N m)), ``truth.link_compliance`` (m/N),
        ``truth.end_float_play`` (m, axial), ``truth.end_float_mm_per_N``,
        ``truth.link_mm_per_N``, ``truth.link_hysteresis`` (m at the tip).
    """
    rng = np.random.default_rng(seed)
    steps = list(levels) if levels is not None else load_steps()
    t, f = _trajectory(steps * cycles, dwell_s, ramp_s, rate_hz)
    rig = Rig(lever_m, r_theta, end_float_m_per_N, link_m_per_N, axial_play_m, hysteresis_m)
    sensors = Sensors(link_counts, gauge_resolution_m, gauge_sigma_m, force_sigma_N)
    return _measure(t, f, rig, sensors, channels, rng, seed)


def ramp_profile(
    max_force: float = 20.0, leg_s: float = 10.0, hold_s: float = 2.0, cycles: int = 1
) -> tuple[tuple[float, float], ...]:
    """Knots (t s, f N) of the ramp test: ``hold_s`` at zero, then 0 -> +F -> 0 -> -F -> 0
    at a constant rate (``leg_s`` per leg), ``cycles`` times, then ``hold_s`` at zero."""
    knots = [(0.0, 0.0), (hold_s, 0.0)]
    t = hold_s
    for _ in range(cycles):
        for level in (max_force, 0.0, -max_force, 0.0):
            t += leg_s
            knots.append((t, level))
    knots.append((t + hold_s, 0.0))
    return tuple(knots)


def ramp_test(
    *,
    rig: Rig | None = None,
    sensors: Sensors | None = None,
    knots: Sequence[tuple[float, float]] | None = None,
    rate_hz: float = 50.0,
    channels: Sequence[str] = ("d_axial", "theta"),
    seed: int = 0,
) -> Run:
    """Simulate a static test from a slow continuous force ramp (a motorised stand).

    The force follows ``knots`` (default :func:`ramp_profile`: 0 -> +20 -> 0 -> -20
    -> 0 N, 10 s per leg) linearly; the joint, gauges and link encoder are those of
    :func:`static_test`. Default sensors here: force gauge of 0.02 N noise read to
    0.01 N, gauges of 1 um with 0.5 um white noise.

    Args:
        rig: the joint (default :class:`Rig`: Table 3, no play, no hysteresis).
        sensors: the instruments (default :class:`Sensors` with ``force_resolution_N=0.01``).
        knots: (t s, f N) of the force, piecewise linear.
        rate_hz: log rate, Hz.
        channels: which of ``d_axial`` and ``theta`` are logged besides f_tip, d_tip.
        seed: seeds every random draw (numpy Generator).

    Returns:
        The run, with the same metadata and truth as :func:`static_test`.
    """
    rng = np.random.default_rng(seed)
    k = np.asarray(knots if knots is not None else ramp_profile(), dtype=np.float64)
    t = np.arange(round(k[-1, 0] * rate_hz) + 1) / rate_hz
    f = np.interp(t, k[:, 0], k[:, 1])
    rig = rig if rig is not None else Rig()
    sensors = sensors if sensors is not None else Sensors(force_resolution_N=0.01)
    return _measure(t, f, rig, sensors, channels, rng, seed)

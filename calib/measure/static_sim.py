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
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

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
    c_ef = end_float_m_per_N / lever_m**2  # rad/(N m): L delta_theta = c_ef L^2 f
    x_play = 0.5 * axial_play_m * _sides(f)  # the worm's place in its play, m
    d_theta = c_ef * f * lever_m + x_play / r_theta
    if hysteresis_m > 0.0:  # link/shaft as a Prandtl element: a play of width w on f
        w = hysteresis_m / link_m_per_N
        reset = np.zeros(f.size, dtype=bool)
        reset[0] = True
        z, _, _ = play_state(np.ascontiguousarray(f), w, reset)
        d_link = link_m_per_N * (f - z)
    else:
        d_link = link_m_per_N * f
    d_tip = lever_m * d_theta + d_link

    def gauge(x: NDArray[np.float64]) -> NDArray[np.float64]:
        noisy = x + gauge_sigma_m * rng.standard_normal(x.size)
        return np.round(noisy / gauge_resolution_m) * gauge_resolution_m

    data = {"t": t, "f_tip": f + force_sigma_N * rng.standard_normal(f.size), "d_tip": gauge(d_tip)}
    if "d_axial" in channels:
        data["d_axial"] = gauge(r_theta * d_theta)
    if "theta" in channels:
        res = 2.0 * math.pi / link_counts
        th0 = rng.uniform(0.0, res) + 0.5  # where the link stands on the encoder, rad
        data["theta"] = np.floor((th0 + d_theta) / res) * res
    meta = {
        "source": "calib.measure.static_sim",
        "rig": "static-test",
        "seed": str(seed),
        "lever_m": repr(float(lever_m)),
        "r_theta": repr(float(r_theta)),
        "link_counts": str(link_counts),
        "gauge_resolution_m": repr(float(gauge_resolution_m)),
        "truth.end_float_compliance": repr(float(c_ef)),
        "truth.link_compliance": repr(float(link_m_per_N)),
        "truth.end_float_play": repr(float(axial_play_m)),
        "truth.end_float_mm_per_N": repr(float(end_float_m_per_N * 1e3)),
        "truth.link_mm_per_N": repr(float(link_m_per_N * 1e3)),
        "truth.link_hysteresis": repr(float(hysteresis_m)),
    }
    return Run(pd.DataFrame(data), meta)

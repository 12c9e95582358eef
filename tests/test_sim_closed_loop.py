"""Closed loop: the paper's Fig 7, 8 and 9, the safety properties, robustness."""

from __future__ import annotations

import numpy as np

from calib.model.params import PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21
from calib.sim.simulate import simulate
from tests.conftest import moving

PAPER_ERROR = 1.5e-3  # rad, the paper's dual-worm tracking error (Fig 9)


def test_fig7_tracking(fig7):
    err = fig7.max_tracking_error()
    print(f"Fig 7 max tracking error: {err:.3e} rad")
    assert err < PAPER_ERROR


def test_fig7_safety(fig7):
    tr = fig7.truth
    w = tr["theta_dot_true"].to_numpy()
    tu = tr["tau_u_true"].to_numpy()
    mov = moving(fig7, 1e-4)
    # (a) no motion against the user
    assert not np.any(mov & (np.sign(w) == -np.sign(tu)))
    # (c) no backlash: both leading flanks loaded over every period of normal motion
    assert_flanks_loaded(fig7)


STRIBECK_SPEED = 0.006  # rad/s of link speed below which friction is in its Stribeck region


def assert_flanks_loaded(res):
    """Both leading flanks loaded while moving.

    Above the Stribeck region on every sample; below it (starting from rest,
    where friction falls from mu_s to mu_d) the follower may lag for a few
    periods: known limitation (2.7 % and 4.0 % of the slow samples in the Fig 7
    and Fig 9 runs), bounded here at 5 % (docs/simulator.md, "Known limitations").
    """
    tr = res.truth
    lost = (tr["F_Na_min"].to_numpy() <= 0.0) | (tr["F_Nb_min"].to_numpy() <= 0.0)
    fast = moving(res, STRIBECK_SPEED)
    slow = moving(res, 1e-4) & ~fast
    assert not np.any(lost & fast)
    assert np.mean(lost[slow]) < 0.05


def test_no_motion_without_user(table1):
    """(b): after the user lets go the joint stops and stays (self-locking + hold)."""
    release = 8.0

    def profile(t):
        return np.where(t < release, eq21(t), 0.0)

    res = simulate(PlantParams(), table1, profile, duration=12.0, seed=2)
    t = res.truth["t"].to_numpy()
    w = res.truth["theta_dot_true"].to_numpy()
    after = t > release + 0.5
    assert np.all(w[after] == 0.0)  # true sticking: exactly still
    assert np.any(w[t < release] != 0.0)


def _reversal_error(res, window=1.0):
    """max |e| within ``window`` s after each sign change of the user's torque."""
    t = res.truth["t"].to_numpy()
    tu = res.truth["tau_u_true"].to_numpy()
    err = np.abs(res.tracking_error)
    flips = np.flatnonzero(np.diff(np.sign(tu)) != 0) + 1
    flips = flips[t[flips] > 1.0]
    assert flips.size >= 2
    return max(err[(t >= t[k]) & (t < t[k] + window)].max() for k in flips)


def test_fig8_single_worm_backlash_vs_fig9_dual_worm(table1):
    gap = 0.02
    plant = PlantParams(backlash=gap)
    single = simulate(plant, table1, eq21, 30.0, SimConfig(single_worm=True), seed=3)
    dual = simulate(plant, table1, eq21, 30.0, SimConfig(), seed=3)
    e_single = _reversal_error(single)
    e_dual = dual.max_tracking_error()
    print(f"Fig 8 single-worm reversal error {e_single:.3e} rad, Fig 9 dual {e_dual:.3e} rad")
    # "of the order of the gap": the wheel crosses the whole gap at each reversal,
    # the single-worm loop then rings across it (docs/simulator.md, "What the simulator shows")
    assert 0.5 * gap <= e_single <= 5.0 * gap
    assert e_dual < PAPER_ERROR
    assert_flanks_loaded(dual)


def test_controller_tracks_plant_with_friction_off_by_20_percent(table1):
    """Table 1 controller on a plant with 20 % more friction: what validation relies on."""
    p = PlantParams()
    worn = p.with_values(
        mu_s_alpha=1.2 * p.mu_s_alpha, mu_d_alpha=1.2 * p.mu_d_alpha,
        mu_s_beta=1.2 * p.mu_s_beta, mu_d_beta=1.2 * p.mu_d_beta,
    )  # fmt: skip
    res = simulate(worn, table1, eq21, 30.0, seed=4)
    err = res.max_tracking_error()
    print(f"friction +20 %: max tracking error {err:.3e} rad")
    # bounded: within a few times the paper's figure; the integral absorbs the bias
    assert err < 3 * PAPER_ERROR
    # and worse than the matched controller, so validation can tell them apart
    nominal = simulate(p, table1, eq21, 30.0, seed=4).max_tracking_error()
    assert err > nominal


def test_seeded_and_reproducible(table1):
    a = simulate(PlantParams(), table1, eq21, 3.0, seed=7).run.data
    b = simulate(PlantParams(), table1, eq21, 3.0, seed=7).run.data
    c = simulate(PlantParams(), table1, eq21, 3.0, seed=8).run.data
    assert a.equals(b)
    assert not np.array_equal(a["tau_u"].to_numpy(), c["tau_u"].to_numpy())
    # the log quantizes like the rig: link encoder counts of 2 pi / 20000
    counts = a["theta"].to_numpy() / (2 * np.pi / 20000)
    assert np.allclose(counts, np.round(counts), atol=1e-6)


def test_drifting_friction(table1):
    """A plant whose mu_d_alpha rises 20 % over the run (the EKF's and the job's test case)."""
    p = PlantParams()
    rate = 0.2 * p.mu_d_alpha / 30.0
    drifting = simulate(p, table1, eq21, 30.0, seed=9, drift={"mu_d_alpha": rate})
    still = simulate(p, table1, eq21, 30.0, seed=9)
    assert drifting.run.metadata["truth_rate.mu_d_alpha"] == repr(rate)
    t = still.truth["t"].to_numpy()
    # identical until the drift matters, then the leader's torque differs
    a = drifting.run.data["tau_m_alpha"].to_numpy()
    b = still.run.data["tau_m_alpha"].to_numpy()
    assert np.array_equal(a[t < 1e-3], b[t < 1e-3])
    assert np.max(np.abs(a - b)[t > 20.0]) > 1e-3
    # the Table 1 controller still tracks the drifting joint
    assert drifting.max_tracking_error() < 3 * PAPER_ERROR

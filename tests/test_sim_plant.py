"""The plant alone (open loop): rigid limit, self-locking, breakaway (11)/(13)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from calib.model import mechanics as m
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import constant
from calib.sim.simulate import simulate

RATE = 600.0
IDEAL = SimConfig(quantize=False, k_tooth=1e12)  # stiff mesh, no sensor effects


def _open_loop(plant, tau_u, torques, duration, config=IDEAL):
    return simulate(plant, ParameterFile(), constant(tau_u), duration, config,
                    open_loop_torques=torques)  # fmt: skip


def test_rigid_limit_matches_eq7():
    """Stiff mesh, no backlash: the 3-DOF plant in case I is eq (7) integrated directly."""
    p = PlantParams()
    tu, ta, tb = 2.0, 0.15, 0.155  # beta unwinds past (13) (0.148 N m), alpha follows
    n = int(4.0 * RATE)
    res = _open_loop(p, tu, np.c_[np.full(n, ta), np.full(n, tb)], 4.0)
    tr = res.truth
    w = tr["theta_dot_true"].to_numpy()
    k0 = int(np.argmax(w > 1e-3))
    assert k0 > 0 and np.all(w[k0:] > 0), "the joint must break away clockwise and keep moving"
    t = tr["t"].to_numpy()[k0:]

    def eq7(_t, y):
        rhs = m.link_torque_of(p, tu, ta, tb, y[1])
        return [y[1], (rhs - m.C_T_of(p, y[1]) * y[1]) / m.J_T_of(p, y[1])]

    th = tr["theta_true"].to_numpy()[k0:]
    sol = solve_ivp(eq7, (t[0], t[-1]), [th[0], w[k0]], t_eval=t, rtol=1e-10, atol=1e-13)
    travel = th[-1] - th[0]
    assert travel > 0.05
    # semi-implicit Euler at 12 kHz against an adaptive RK: global error O(dt) ~ 1e-4
    # of the travel; 1e-3 leaves margin and still fails on any wrong sign or factor
    assert np.max(np.abs(th - sol.y[0])) < 1e-3 * travel


def test_self_locking_unpowered():
    """Motors off, tau_u = +-5 N m for 10 s: the link moves only by the elastic deflection."""
    cfg = SimConfig(quantize=False)
    for tu in (5.0, -5.0):
        n = int(10.0 * RATE)
        res = _open_loop(PlantParams(), tu, np.zeros((n, 2)), 10.0, cfg)
        th = res.truth["theta_true"].to_numpy()
        elastic = tu / cfg.k_tooth  # c * tau_u with end_float_compliance = 0
        # the only motion is the quasi-static deflection (round-off only beyond it)
        assert np.max(np.abs(th - elastic)) < 1e-12
        # true sticking: no creep at all between 5 s and 10 s
        assert th[-1] == th[n // 2]
        assert np.all(res.truth["theta_dot_true"].to_numpy() == 0.0)


def _onset(res, t_min=0.5):
    t = res.truth["t"].to_numpy()
    w = res.truth["theta_dot_true"].to_numpy()
    k = int(np.argmax((w != 0.0) & (t > t_min)))
    assert k > 0, "no breakaway"
    return k


def test_breakaway_matches_eq11_and_eq13():
    """Ramping the leader slowly, motion starts where (11) / (13) say, not before."""
    p = PlantParams()
    ramp = 0.01  # N m/s
    cfg = SimConfig(quantize=False, t_current=1e-6)  # torque = command, no current lag
    for tu, tf in ((-1.0, 0.15), (0.0, 0.1), (-3.0, 0.05)):
        n = int(20.0 * RATE)
        t = np.arange(n) / RATE
        ta = -ramp * t
        res = _open_loop(p, tu, np.c_[ta, np.full(n, -tf)], 20.0, cfg)
        k = _onset(res, 0.0)
        thr = m.breakaway_threshold_alpha(p, tu, -tf)
        # the sample at t_k shows motion begun in [t_(k-1), t_k): the torque held
        # over that period is past the threshold, the one before is not (exact
        # to round-off: the kernel evaluates the same inequality)
        assert ta[k - 2] >= thr - 1e-12, "moved before (11) allowed it"
        assert ta[k - 1] <= thr + 1e-12, "did not move although (11) holds"
        assert res.truth["theta_dot_true"].iloc[k + 10] < 0.0  # anticlockwise
    for tu, tf in ((1.0, 0.15), (2.5, 0.05)):
        n = int(20.0 * RATE)
        t = np.arange(n) / RATE
        tb = ramp * t
        res = _open_loop(p, tu, np.c_[np.full(n, tf), tb], 20.0, cfg)
        k = _onset(res, 0.0)
        thr = m.breakaway_threshold_beta(p, tu, tf)
        assert tb[k - 2] <= thr + 1e-12, "moved before (13) allowed it"
        assert tb[k - 1] >= thr - 1e-12, "did not move although (13) holds"
        assert res.truth["theta_dot_true"].iloc[k + 10] > 0.0  # clockwise


def test_the_kernels_plant_indices_follow_plantparams_field_order():
    """Issue 17 item 5: the flat vector's indices must match PlantParams' fields; a new
    field inserted anywhere but at the end would shift every later parameter silently."""
    from calib.model.params import PLANT_KEYS
    from calib.sim import kernel as kn
    from calib.sim.simulate import plant_vector

    index = {
        "J_theta": kn.J_TH, "J_alpha": kn.J_A, "J_beta": kn.J_B, "C_theta": kn.C_TH,
        "C_alpha": kn.C_A, "C_beta": kn.C_B, "r_theta": kn.R_TH, "r_alpha": kn.R_A,
        "r_beta": kn.R_B, "gamma": kn.GAMMA, "mu_s_alpha": kn.MU_S_A, "mu_s_beta": kn.MU_S_B,
        "mu_d_alpha": kn.MU_D_A, "mu_d_beta": kn.MU_D_B, "epsilon": kn.EPS,
        "backlash": kn.BACKLASH, "end_float_compliance": kn.C_EF,
        "link_compliance": kn.C_LINK,
    }  # fmt: skip
    assert set(index) == set(PLANT_KEYS) and len(PLANT_KEYS) == kn.N_PLANT
    p = PlantParams()
    values = {k: float(k0 + 1) for k0, k in enumerate(PLANT_KEYS)}  # all distinct
    vec = plant_vector(p.with_values(**values))
    for name, i in index.items():
        assert vec[i] == values[name], name

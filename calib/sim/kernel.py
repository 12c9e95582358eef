"""The compiled closed-loop kernel: 3-DOF hybrid plant, sensors and controller.

Everything that runs per sample lives here, compiled with numba: a pure numpy
loop over 10^6 plant steps would run at about real time, far from the 200x the
project needs (README, "Dependencies"). The physics is derived in
``docs/simulator.md``; the friction and mesh formulas are those of
:mod:`calib.model.mechanics`, compiled from the same source.

Plant: wheel ``theta`` and worms ``phi_alpha``, ``phi_beta`` (3 DOF). Each mesh
has a backlash gap ``b`` (rad at the link) and is, per worm, in one of three
states: on its leading flank (case I side), on its trailing flank, or free in
the gap. The wheel and the worms in contact move as one body (eq 7 generalised
to the flanks in contact); a free worm and, with no contact, the wheel move on
their own. Contact is lost when a flank's normal force (eq 1/3) would turn
negative and regained, with a plastic impact, when a worm's flank reaches the
wheel. At rest the contacted system sticks (self-locking, no creep) until the
breakaway conditions hold: eq (7) with ``mu_s`` accelerates in the direction
tried and every contact force stays positive (docs/model.md, "In a simulator").
Mesh and bearing compliance deflect the link quasi-statically,
``theta_link = theta + c tau_u`` with ``c = 1/k_tooth + end_float_compliance``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from calib.model import mechanics

# the variants that take gamma's sine, cosine and tangent, computed once per plant
# step (the same expressions, so the same numbers: ~15 libm calls a step saved)
_mu = njit(cache=True)(mechanics.mu_stribeck_c)
_delta = njit(cache=True)(mechanics.delta_sc)
_reflected = njit(cache=True)(mechanics.reflected_t)
_normal_force = njit(cache=True)(mechanics.normal_force)

# --- plant / controller-estimate vector layout (PlantParams order) ---------
J_TH, J_A, J_B, C_TH, C_A, C_B, R_TH, R_A, R_B, GAMMA = range(10)
MU_S_A, MU_S_B, MU_D_A, MU_D_B, EPS, BACKLASH, C_EF, C_LINK = range(10, 18)
N_PLANT = 18

# --- controller vector layout ----------------------------------------------
(
    K_RATE, K_KU, K_KP_A, K_KI_A, K_KD_A, K_KP_B, K_KI_B, K_KD_B,
    K_TF, K_TH, K_TLIM, K_DEAD, K_VEL_SRC, K_VEL_FC, K_ACC_FC, K_ILIM, K_AMAX, K_SLEW,
    K_POS_SRC,
) = range(19)  # fmt: skip
N_CTRL = 19
VEL_WORM, VEL_LINK = 0.0, 1.0

# --- simulation configuration vector layout ---------------------------------
(
    S_SUBSTEPS, S_K_TOOTH, S_T_CURRENT, S_RES_LINK, S_RES_WORM,
    S_TU_RANGE, S_TU_SIGMA, S_TM_RANGE, S_TM_SIGMA, S_SINGLE, S_OPEN_LOOP, S_ADC_BITS,
    S_TH0, S_QUANTIZE,
) = range(14)  # fmt: skip
N_SIM = 14

# --- output columns (one row per control sample t_k) -----------------------
(
    O_THETA, O_THETA_DOT, O_PHI_A, O_PHI_B, O_THETA_M, O_PHI_A_M, O_PHI_B_M, O_TAU_U_M,
    O_TAU_A_CMD, O_TAU_B_CMD, O_THETA_D, O_NA_MIN, O_NB_MIN, O_TAU_A, O_TAU_B, O_MODE,
    O_TAU_U, O_NA, O_NB, O_PHI_A_DOT, O_PHI_B_DOT, O_LOST_A, O_LOST_B,
    O_TAU_A_LOG, O_TAU_B_LOG,
) = range(25)  # fmt: skip
N_OUT = 25


@njit(cache=True)
def _quantize(value, lsb, full_scale):
    """Mid-tread ADC/DAC: round to ``lsb``, clip to +-full_scale."""
    q = np.round(value / lsb) * lsb
    if q > full_scale:
        q = full_scale
    elif q < -full_scale:
        q = -full_scale
    return q


@njit(cache=True)
def _slew(current, target, step):
    """Move ``current`` towards ``target`` by at most ``step``."""
    if target > current + step:
        return current + step
    if target < current - step:
        return current - step
    return target


# --- plant state vector layout: wheel angle and speed, worm angles and speeds, and
# the contact state of each mesh (+1 on its leading flank, -1 trailing, 0 free)
X_TH, X_THD, X_PA, X_PAD, X_PB, X_PBD, X_CA, X_CB = range(8)

# --- controller state vector layout (carried from one control period to the next):
# leader mode (+1 beta unwinds, -1 alpha, 0 hold), the demand's angle, the PID
# integrals, the filtered speed and demanded acceleration, the previous period's
# position and demanded speed, and the motor commands held over the period
(
    CS_MODE, CS_THETA_D, CS_EI_A, CS_EI_B, CS_V_HAT, CS_THDD_D, CS_POS_PREV,
    CS_THD_D_PREV, CS_TA_CMD, CS_TB_CMD,
) = range(10)  # fmt: skip
N_CS = 10

# --- what the controller derives once from its settings and plant estimates
(
    CC_RATE, CC_TS, CC_SG, CC_CG, CC_TG, CC_N_A, CC_N_B, CC_SLEW, CC_A_V, CC_A_ACC,
) = range(10)  # fmt: skip
N_CC = 10


@njit(cache=True)
def _coupled(plant, sg, cg, tg, tu, tma, tmb, thd, s, static, flank_a, flank_b):
    """Eq (7) generalised to the flanks in contact.

    Returns (J_T, C_T, RHS, mu_a, mu_b) for direction ``s`` at link speed
    ``thd`` (``static``: mu_s); a worm not in contact (``flank_*`` 0) is left out.
    ``sg``, ``cg``, ``tg``: sin, cos, tan of the lead angle ``plant[GAMMA]``.
    """
    rt, ra, rb = plant[R_TH], plant[R_A], plant[R_B]
    v = abs(thd) * rt / tg
    mu_a = plant[MU_S_A] if static else _mu(v, plant[MU_S_A], plant[MU_D_A], plant[EPS], cg)
    mu_b = plant[MU_S_B] if static else _mu(v, plant[MU_S_B], plant[MU_D_B], plant[EPS], cg)
    # flank orientation: alpha lead pushes +theta, beta lead pushes -theta
    da = _delta(mu_a, s, sg, cg, flank_a) if flank_a != 0.0 else 1.0
    db = _delta(mu_b, s, sg, cg, -flank_b) if flank_b != 0.0 else 1.0
    ja = plant[J_A] if flank_a != 0.0 else 0.0
    jb = plant[J_B] if flank_b != 0.0 else 0.0
    damp_a = plant[C_A] if flank_a != 0.0 else 0.0
    damp_b = plant[C_B] if flank_b != 0.0 else 0.0
    jt = _reflected(plant[J_TH], ja, jb, rt, ra, rb, tg, da, db)
    ct = _reflected(plant[C_TH], damp_a, damp_b, rt, ra, rb, tg, da, db)
    rhs = tu
    if flank_a != 0.0:
        rhs += tma * rt / (da * ra)
    if flank_b != 0.0:
        rhs += tmb * rt / (db * rb)
    return jt, ct, rhs, mu_a, mu_b


@njit(cache=True)
def _normal(plant, sg, cg, tg, tau, jw, cw, rw, mu, sigma, s, thd, acc):
    """Normal force (N) on a flank of orientation ``sigma`` (mechanics.normal_force)."""
    return _normal_force(tau, jw, cw, rw, plant[R_TH], sg, cg, tg, mu, sigma, s, thd, acc)


@njit(cache=True)
def _forces(plant, sg, cg, tg, tma, tmb, mu_a, mu_b, s, thd, acc, flank_a, flank_b):
    na = 0.0
    nb = 0.0
    if flank_a != 0.0:
        na = _normal(plant, sg, cg, tg, tma, plant[J_A], plant[C_A], plant[R_A], mu_a, flank_a,
                     s, thd, acc)  # fmt: skip
    if flank_b != 0.0:
        nb = _normal(plant, sg, cg, tg, tmb, plant[J_B], plant[C_B], plant[R_B], mu_b, -flank_b,
                     s, thd, acc)  # fmt: skip
    return na, nb


@njit(cache=True)
def _breakaway(plant, sg, cg, tg, tu, tma, tmb, flank_a, flank_b, forces):
    """Static friction at rest (docs/model.md): the direction in which motion starts, if any.

    For each direction s, eq (7) with mu_s must accelerate in s and every flank
    in contact must keep a positive normal force; a flank that pushes along s
    and would lose its force is left behind (it lifts), one that resists s
    cannot, so the joint stays stuck. Returns (acceleration, contact states
    after onset, Na, Nb); zero acceleration means stuck, with the static forces
    in the direction of the load.
    """
    for s in (1.0, -1.0):
        try_a = flank_a
        try_b = flank_b
        for _ in range(3):
            if try_a == 0.0 and try_b == 0.0:
                acc = tu / plant[J_TH]
                if acc * s > 0.0:
                    return acc, 0.0, 0.0, 0.0, 0.0
                break
            jt, _, rhs, mu_a, mu_b = _coupled(
                plant, sg, cg, tg, tu, tma, tmb, 0.0, s, True, try_a, try_b
            )
            acc = rhs / jt
            if acc * s <= 0.0:
                break
            na, nb = _forces(plant, sg, cg, tg, tma, tmb, mu_a, mu_b, s, 0.0, acc, try_a, try_b)
            bad_a = try_a != 0.0 and na <= 0.0
            bad_b = try_b != 0.0 and nb <= 0.0
            if not bad_a and not bad_b:
                return acc, try_a, try_b, na, nb
            # flank orientation: alpha's pushes +theta when leading, beta's -theta
            if (bad_a and try_a * s < 0.0) or (bad_b and -try_b * s < 0.0):
                break  # a resisting flank would have to pull: no motion this way
            if bad_a:
                try_a = 0.0
            if bad_b:
                try_b = 0.0
    if not forces:  # stuck, and the caller does not use the contact forces
        return 0.0, flank_a, flank_b, 0.0, 0.0
    s = 1.0 if tu >= 0.0 else -1.0
    jt, _ct, rhs, mu_a, mu_b = _coupled(
        plant, sg, cg, tg, tu, tma, tmb, 0.0, s, True, flank_a, flank_b
    )
    na, nb = _forces(plant, sg, cg, tg, tma, tmb, mu_a, mu_b, s, 0.0, 0.0, flank_a, flank_b)
    return 0.0, flank_a, flank_b, abs(na), abs(nb)


@njit(cache=True)
def _plant_step(state, force, plant, sg, cg, tg, tu, tma, tmb, dt, n_a, n_b, gap, single,
                forces):  # fmt: skip
    """Advance the hybrid plant ``state`` (X_* layout) by ``dt``.

    ``force`` receives the signed contact forces: + on a leading flank, - on a
    trailing flank, 0 free. ``sg``, ``cg``, ``tg``: sin, cos, tan of
    ``plant[GAMMA]``, from the caller (once per plant, not per step: they were a
    third of a step's time). ``forces`` False: the caller does not read ``force``
    while the joint is stuck (the state is the same).
    """
    thd = state[X_THD]
    acc = 0.0
    force[0] = 0.0
    force[1] = 0.0
    for _ in range(3):  # contact set may shrink; settle it
        flank_a = state[X_CA]
        flank_b = state[X_CB]
        if flank_a == 0.0 and flank_b == 0.0:
            acc = (tu - plant[C_TH] * thd) / plant[J_TH]
            break
        if thd == 0.0:
            acc, new_a, new_b, na, nb = _breakaway(
                plant, sg, cg, tg, tu, tma, tmb, flank_a, flank_b, forces
            )
            if acc != 0.0:
                # flanks that push along the motion and cannot keep up are left behind
                if new_a != flank_a:
                    _detach(state, X_CA, gap)
                if new_b != flank_b:
                    _detach(state, X_CB, gap)
                if state[X_CA] != new_a or state[X_CB] != new_b:
                    continue  # no gap: the other flank engages, settle again
            force[0] = new_a * na
            force[1] = new_b * nb
            break
        s = 1.0 if thd > 0.0 else -1.0
        jt, ct, rhs, mu_a, mu_b = _coupled(
            plant, sg, cg, tg, tu, tma, tmb, thd, s, False, flank_a, flank_b
        )
        acc = (rhs - ct * thd) / jt
        na, nb = _forces(plant, sg, cg, tg, tma, tmb, mu_a, mu_b, s, thd, acc, flank_a, flank_b)
        if (flank_a != 0.0 and na <= 0.0) or (flank_b != 0.0 and nb <= 0.0):
            if flank_a != 0.0 and na <= 0.0:
                _detach(state, X_CA, gap)
            if flank_b != 0.0 and nb <= 0.0:
                _detach(state, X_CB, gap)
            continue
        force[0] = flank_a * na
        force[1] = flank_b * nb
        break
    _integrate(state, plant, acc, thd, tma, tmb, dt, n_a, n_b, gap, single)


@njit(cache=True)
def _integrate(state, plant, acc, thd, tma, tmb, dt, n_a, n_b, gap, single):
    """Semi-implicit Euler over ``dt``; the joint sticks when its speed crosses zero.

    Worms in contact ride on the wheel, free ones move under their own torque, and a
    free worm whose flank reaches the wheel re-engages (plastic impact).
    """
    flank_a = state[X_CA]
    flank_b = state[X_CB]
    new_thd = thd + acc * dt
    if (flank_a != 0.0 or flank_b != 0.0) and thd != 0.0 and new_thd * thd < 0.0:
        new_thd = 0.0
    state[X_THD] = new_thd
    state[X_TH] += new_thd * dt
    th = state[X_TH]
    if flank_a != 0.0:
        state[X_PAD] = n_a * new_thd
        state[X_PA] = n_a * (th - (0.0 if flank_a > 0.0 else gap))
    else:
        state[X_PAD] += (tma - plant[C_A] * state[X_PAD]) / plant[J_A] * dt
        state[X_PA] += state[X_PAD] * dt
    if not single:
        if flank_b != 0.0:
            state[X_PBD] = n_b * new_thd
            state[X_PB] = n_b * (th + (0.0 if flank_b > 0.0 else gap))
        else:
            state[X_PBD] += (tmb - plant[C_B] * state[X_PBD]) / plant[J_B] * dt
            state[X_PB] += state[X_PBD] * dt
    if flank_a == 0.0:
        d = state[X_PA] / n_a - th  # 0 on the leading flank, -gap on the trailing one
        if d >= 0.0 or d <= -gap:
            _engage(state, plant, X_CA, 1.0 if d >= 0.0 else -1.0, n_a, n_b, gap)
    if not single and state[X_CB] == 0.0:
        d = th - state[X_PB] / n_b
        if d >= 0.0 or d <= -gap:
            _engage(state, plant, X_CB, 1.0 if d >= 0.0 else -1.0, n_a, n_b, gap)


@njit(cache=True)
def _detach(state, idx, gap):
    """A flank lifts: with a gap the worm goes free, without one the other flank takes over."""
    if gap > 0.0:
        state[idx] = 0.0
    else:
        state[idx] = -state[idx]


@njit(cache=True)
def _engage(state, plant, idx, flank, n_a, n_b, gap):
    """Plastic impact of a free worm on the wheel (and the worms riding on it)."""
    i_wheel = plant[J_TH]
    if state[X_CA] != 0.0:
        i_wheel += plant[J_A] * n_a * n_a
    if state[X_CB] != 0.0:
        i_wheel += plant[J_B] * n_b * n_b
    if idx == X_CA:
        i_w = plant[J_A] * n_a * n_a
        w = state[X_PAD] / n_a
    else:
        i_w = plant[J_B] * n_b * n_b
        w = state[X_PBD] / n_b
    v = (i_wheel * state[X_THD] + i_w * w) / (i_wheel + i_w)
    state[idx] = flank
    state[X_THD] = v
    th = state[X_TH]
    if state[X_CA] != 0.0:
        state[X_PAD] = n_a * v
        state[X_PA] = n_a * (th - (0.0 if state[X_CA] > 0.0 else gap))
    if state[X_CB] != 0.0:
        state[X_PBD] = n_b * v
        state[X_PB] = n_b * (th + (0.0 if state[X_CB] > 0.0 else gap))


# --------------------------------------------------------------------------- controller


@njit(cache=True)
def _controller_constants(ctrl):
    """What the controller derives once from ``ctrl`` (CC_* layout): its period, the
    lead angle's sin/cos/tan and the reduction ratios of its estimates, the follower
    ramp per period and the low-pass gains of the speed and acceleration filters."""
    est = ctrl  # the controller's plant estimates: the first N_PLANT entries
    cc = np.zeros(N_CC)
    rate = ctrl[N_PLANT + K_RATE]
    ts = 1.0 / rate
    cc[CC_RATE] = rate
    cc[CC_TS] = ts
    eg = est[GAMMA]
    cc[CC_SG], cc[CC_CG], cc[CC_TG] = np.sin(eg), np.cos(eg), np.tan(eg)
    cc[CC_N_A] = est[R_TH] / (est[R_A] * cc[CC_TG])
    cc[CC_N_B] = est[R_TH] / (est[R_B] * cc[CC_TG])
    cc[CC_SLEW] = ctrl[N_PLANT + K_SLEW] * ts  # N m per control period
    fc_v = ctrl[N_PLANT + K_VEL_FC]
    fc_a = ctrl[N_PLANT + K_ACC_FC]
    cc[CC_A_V] = 1.0 - np.exp(-2.0 * np.pi * fc_v * ts) if fc_v > 0 else 1.0
    cc[CC_A_ACC] = 1.0 - np.exp(-2.0 * np.pi * fc_a * ts) if fc_a > 0 else 1.0
    return cc


@njit(cache=True)
def _read_sensors(sim, noise_k, th, pa, pb, tu, tma, tmb, tu_lsb, tm_lsb, single):
    """What the controller reads at t_k: encoders (floor), torques through the ADC."""
    if not sim[S_QUANTIZE] > 0.5:
        return th, pa, pb, tu, tma, tmb
    res_l, res_w = sim[S_RES_LINK], sim[S_RES_WORM]
    th_m = np.floor(th / res_l) * res_l
    pa_m = np.floor(pa / res_w) * res_w
    pb_m = np.floor(pb / res_w) * res_w if not single else 0.0
    tu_m = _quantize(tu + sim[S_TU_SIGMA] * noise_k[0], tu_lsb, sim[S_TU_RANGE])
    ta_m = _quantize(tma + sim[S_TM_SIGMA] * noise_k[1], tm_lsb, sim[S_TM_RANGE])
    tb_m = _quantize(tmb + sim[S_TM_SIGMA] * noise_k[2], tm_lsb, sim[S_TM_RANGE])
    return th_m, pa_m, pb_m, tu_m, ta_m, tb_m


@njit(cache=True)
def _leader(mode, tu_m, dead):
    """Leader by the sign of the user's torque, with hysteresis: a direction is
    entered above the deadband and kept until |tau_u| falls below half of it."""
    if mode != 0.0 and mode * tu_m > 0.5 * dead:
        return mode
    return 1.0 if tu_m > dead else (-1.0 if tu_m < -dead else 0.0)


@njit(cache=True)
def _track(cs, ctrl, cc, k, tu_m, th_m, pa_m, pb_m, single):
    """The admittance demand (eq 14) and the speed estimate; returns the PID's position
    and speed errors. Updates the CS_* state in place."""
    rate = cc[CC_RATE]
    en_a, en_b = cc[CC_N_A], cc[CC_N_B]
    thd_d = ctrl[N_PLANT + K_KU] * tu_m
    if ctrl[N_PLANT + K_VEL_SRC] == VEL_LINK:
        pos_v = th_m
    elif single:
        pos_v = pa_m / en_a
    else:
        pos_v = 0.5 * (pa_m / en_a + pb_m / en_b)
    if k == 0:
        cs[CS_POS_PREV] = pos_v
        cs[CS_THD_D_PREV] = thd_d
    else:
        cs[CS_THETA_D] += thd_d * cc[CC_TS]
    cs[CS_V_HAT] += cc[CC_A_V] * ((pos_v - cs[CS_POS_PREV]) * rate - cs[CS_V_HAT])
    cs[CS_THDD_D] += cc[CC_A_ACC] * ((thd_d - cs[CS_THD_D_PREV]) * rate - cs[CS_THDD_D])
    cs[CS_POS_PREV] = pos_v
    cs[CS_THD_D_PREV] = thd_d
    # the position error from the link encoder (the paper's) or the worm encoders,
    # N/10 times finer: one link count (3.1e-4 rad) times Kp is a 1.6 rad/s^2 step,
    # which makes slow sliding stick-slip (docs/simulator.md)
    if ctrl[N_PLANT + K_POS_SRC] == VEL_LINK:
        e = cs[CS_THETA_D] - th_m
    elif single:
        e = cs[CS_THETA_D] - pa_m / en_a
    else:
        e = cs[CS_THETA_D] - 0.5 * (pa_m / en_a + pb_m / en_b)
    return e, thd_d - cs[CS_V_HAT]


@njit(cache=True)
def _computed_torque(cs, est, cc, mode, a_dem, tu_m, ta_m, tb_m, tf, single):
    """Laws (17)/(19): the motor torques (alpha, beta) and the leader's, unclipped."""
    esg, ecg, etg = cc[CC_SG], cc[CC_CG], cc[CC_TG]
    ert, era, erb = est[R_TH], est[R_A], est[R_B]
    v_hat = cs[CS_V_HAT]
    v_est = abs(v_hat) * ert / etg  # Delta-hat at the measured speed (eq 17)
    mu_a = _mu(v_est, est[MU_S_A], est[MU_D_A], est[EPS], ecg)
    if single:
        da = _delta(mu_a, mode, esg, ecg, -mode)
        jt = _reflected(est[J_TH], est[J_A], 0.0, ert, era, erb, etg, da, 1.0)
        ct_hat = _reflected(est[C_TH], est[C_A], 0.0, ert, era, erb, etg, da, 1.0)
        ta = (era * da / ert) * (jt * a_dem + ct_hat * v_hat - tu_m)
        return ta, 0.0, ta
    mu_b = _mu(v_est, est[MU_S_B], est[MU_D_B], est[EPS], ecg)
    da = _delta(mu_a, mode, esg, ecg, 1.0)
    db = _delta(mu_b, mode, esg, ecg, -1.0)
    jt = _reflected(est[J_TH], est[J_A], est[J_B], ert, era, erb, etg, da, db)
    ct_hat = _reflected(est[C_TH], est[C_A], est[C_B], ert, era, erb, etg, da, db)
    base = jt * a_dem + ct_hat * v_hat - tu_m
    if mode > 0.0:  # beta unwinding, eq (19); alpha follows
        ta = _slew(cs[CS_TA_CMD], tf, cc[CC_SLEW])
        tb = (erb * db / ert) * (base - ta_m * ert / (era * da))
        return ta, tb, tb
    # alpha unwinding, eq (17); beta follows
    tb = _slew(cs[CS_TB_CMD], -tf, cc[CC_SLEW])
    ta = (era * da / ert) * (base - tb_m * ert / (erb * db))
    return ta, tb, ta


@njit(cache=True)
def _command(cs, ctrl, cc, e, ed, tu_m, ta_m, tb_m, dac_lsb, quantize, single):
    """PID (18)/(20) on the leader with anti-windup, the computed-torque law, the
    torque limit and the DAC: sets CS_TA_CMD, CS_TB_CMD (closed loop, moving)."""
    c0 = N_PLANT
    ts = cc[CC_TS]
    ilim = ctrl[c0 + K_ILIM]
    tlim = ctrl[c0 + K_TLIM]
    mode = cs[CS_MODE]
    if mode > 0.0:
        kp, ki, kd = ctrl[c0 + K_KP_B], ctrl[c0 + K_KI_B], ctrl[c0 + K_KD_B]
        cs[CS_EI_B] += e * ts
        cs[CS_EI_B] = min(max(cs[CS_EI_B], -ilim), ilim)
        ei = cs[CS_EI_B]
    else:
        kp, ki, kd = ctrl[c0 + K_KP_A], ctrl[c0 + K_KI_A], ctrl[c0 + K_KD_A]
        cs[CS_EI_A] += e * ts
        cs[CS_EI_A] = min(max(cs[CS_EI_A], -ilim), ilim)
        ei = cs[CS_EI_A]
    # never demand a transient acceleration along the motion larger than the follower
    # can carry; braking presses both flanks harder and is not limited, nor is the
    # integral, which holds the model's bias
    a_dem = kd * ed + kp * e + cs[CS_THDD_D]
    amax = ctrl[c0 + K_AMAX]
    if mode * a_dem > amax:
        a_dem = mode * amax
    a_dem += ki * ei
    ta, tb, lead = _computed_torque(cs, ctrl, cc, mode, a_dem, tu_m, ta_m, tb_m,
                                    ctrl[c0 + K_TF], single)  # fmt: skip
    # anti-windup: undo this step's integration when the leader saturates
    if abs(lead) > tlim:
        if mode > 0.0:
            cs[CS_EI_B] -= e * ts
        else:
            cs[CS_EI_A] -= e * ts
    ta_cmd = min(max(ta, -tlim), tlim)
    tb_cmd = min(max(tb, -tlim), tlim)
    if quantize:
        ta_cmd = np.round(ta_cmd / dac_lsb) * dac_lsb
        tb_cmd = np.round(tb_cmd / dac_lsb) * dac_lsb
    cs[CS_TA_CMD] = ta_cmd
    cs[CS_TB_CMD] = tb_cmd


# --------------------------------------------------------------------------- one period


@njit(cache=True)
def _record(o, state, th, th_m, pa_m, pb_m, tu_m, tu, cs, motor):
    """The sample at t_k (before the plant moves on): truth, readings, commands."""
    o[O_THETA] = th
    o[O_THETA_DOT] = state[X_THD]
    o[O_PHI_A] = state[X_PA]
    o[O_PHI_B] = state[X_PB]
    o[O_THETA_M] = th_m
    o[O_PHI_A_M] = pa_m
    o[O_PHI_B_M] = pb_m
    o[O_TAU_U_M] = tu_m
    o[O_TAU_A_CMD] = cs[CS_TA_CMD]
    o[O_TAU_B_CMD] = cs[CS_TB_CMD]
    o[O_THETA_D] = cs[CS_THETA_D]
    o[O_TAU_A] = motor[0]
    o[O_TAU_B] = motor[1]
    o[O_MODE] = cs[CS_MODE]
    o[O_TAU_U] = tu
    o[O_PHI_A_DOT] = state[X_PAD]
    o[O_PHI_B_DOT] = state[X_PBD]


@njit(cache=True)
def _plant_period(o, state, force, motor, plant, sg, cg, tg, tau_u_fine, i0, nsub, dt,
                  a_cur, ta_cmd, tb_cmd, n_a, n_b, gap, single):  # fmt: skip
    """The plant over [t_k, t_k + Ts), the commands held: ``nsub`` steps of the current
    loop (``motor``: the two motor torques) and the plant. Fills the contact columns
    of ``o``; returns the sums of the motor torques over the steps."""
    sum_a = 0.0
    sum_b = 0.0
    na_min = 1e300
    nb_min = 1e300
    lost_a = 0.0
    lost_b = 0.0
    for j in range(nsub):
        motor[0] += a_cur * (ta_cmd - motor[0])
        motor[1] += a_cur * (tb_cmd - motor[1])
        sum_a += motor[0]
        sum_b += motor[1]
        _plant_step(state, force, plant, sg, cg, tg, tau_u_fine[i0 + j], motor[0], motor[1],
                    dt, n_a, n_b, gap, single, True)  # fmt: skip
        na_min = min(na_min, force[0])
        nb_min = min(nb_min, force[1])
        if state[X_CA] != 1.0:
            lost_a = 1.0
        if state[X_CB] != 1.0:
            lost_b = 1.0
    o[O_NA_MIN] = na_min
    o[O_NB_MIN] = nb_min if not single else 0.0
    o[O_NA] = force[0]
    o[O_NB] = force[1]
    o[O_LOST_A] = lost_a
    o[O_LOST_B] = lost_b
    return sum_a, sum_b


@njit(cache=True, nogil=True)  # nogil: independent runs can share a thread pool
def run_kernel(plant0, plant_rate, ctrl, sim, tau_u_fine, noise, cmd_open, out):
    """Simulate ``out.shape[0]`` control periods.

    Args:
        plant0: true plant at t = 0 (N_PLANT floats, PlantParams order).
        plant_rate: its drift per second (same layout; zeros for a constant plant):
            the plant of control period k is ``plant0 + t_k plant_rate``.
        ctrl: controller: its plant estimates (first N_PLANT, same order) then
            N_CTRL settings (K_* layout).
        sim: simulation configuration (N_SIM floats, S_* layout).
        tau_u_fine: user torque at every plant step, N m (n_ctrl * substeps).
        noise: standard-normal draws, shape (n_ctrl, 5): tau_u, the two motor-torque
            readings the controller uses, the two logged motor torques.
        cmd_open: motor torques (n_ctrl, 2) used when sim[S_OPEN_LOOP] is set.
        out: (n_ctrl, N_OUT) output, filled in place.
    """
    n_ctrl = out.shape[0]
    plant = plant0.copy()
    drifting = np.any(plant_rate != 0.0)
    nsub = int(sim[S_SUBSTEPS])
    cc = _controller_constants(ctrl)
    ts = cc[CC_TS]
    dt = ts / nsub
    single = sim[S_SINGLE] > 0.5
    open_loop = sim[S_OPEN_LOOP] > 0.5
    quantize = sim[S_QUANTIZE] > 0.5

    # --- true plant constants: lead angle (the plant step's, it drifts), ratios, gap
    tg = np.tan(plant[GAMMA])
    psg, pcg, ptg = np.sin(plant[GAMMA]), np.cos(plant[GAMMA]), tg
    n_a = plant[R_TH] / (plant[R_A] * tg)
    n_b = plant[R_TH] / (plant[R_B] * tg)
    gap = plant[BACKLASH]
    c_mesh = 1.0 / sim[S_K_TOOTH] + plant[C_EF]  # rad/(N m) at the link
    # current loop: first order, or none (the command acts at once) for t_current <= 0
    a_cur = 1.0 - np.exp(-dt / sim[S_T_CURRENT]) if sim[S_T_CURRENT] > 0.0 else 1.0

    # --- converters: the torque readings' ADC and the motor commands' DAC
    levels = 2.0 ** sim[S_ADC_BITS]
    tu_lsb = 2.0 * sim[S_TU_RANGE] / levels
    tm_lsb = 2.0 * sim[S_TM_RANGE] / levels
    dac_lsb = 2.0 * ctrl[N_PLANT + K_TLIM] / levels
    th_hold = ctrl[N_PLANT + K_TH]
    dead = ctrl[N_PLANT + K_DEAD]

    state = np.zeros(8)  # the plant (X_* layout)
    state[X_TH] = sim[S_TH0]
    state[X_PA] = state[X_TH] * n_a
    state[X_PB] = state[X_TH] * n_b
    state[X_CA] = 1.0
    state[X_CB] = 0.0 if single else 1.0
    force = np.zeros(2)  # signed contact forces of the last plant step
    motor = np.zeros(2)  # motor torques (current loop output), alpha and beta
    cs = np.zeros(N_CS)  # the controller (CS_* layout)
    cs[CS_THETA_D] = state[X_TH]

    for k in range(n_ctrl):
        i0 = k * nsub
        if drifting:  # friction and damping that drift with temperature and wear
            plant[:] = plant0 + (k * ts) * plant_rate
            psg, pcg, ptg = np.sin(plant[GAMMA]), np.cos(plant[GAMMA]), np.tan(plant[GAMMA])
        tu = tau_u_fine[i0]
        coupled = state[X_CA] != 0.0 or state[X_CB] != 0.0
        th = state[X_TH] + (c_mesh * tu if coupled else 0.0)  # link angle, rad
        th_m, pa_m, pb_m, tu_m, ta_m, tb_m = _read_sensors(
            sim, noise[k], th, state[X_PA], state[X_PB], tu, motor[0], motor[1], tu_lsb,
            tm_lsb, single,
        )  # fmt: skip
        cs[CS_MODE] = _leader(cs[CS_MODE], tu_m, dead)
        e, ed = _track(cs, ctrl, cc, k, tu_m, th_m, pa_m, pb_m, single)
        if open_loop:
            cs[CS_TA_CMD] = cmd_open[k, 0]
            cs[CS_TB_CMD] = cmd_open[k, 1]
        elif cs[CS_MODE] == 0.0:  # hold: both flanks pressed lightly, no unwinding
            cs[CS_TA_CMD] = th_hold if not single else 0.0
            cs[CS_TB_CMD] = -th_hold if not single else 0.0
        else:
            _command(cs, ctrl, cc, e, ed, tu_m, ta_m, tb_m, dac_lsb, quantize, single)
        o = out[k]
        _record(o, state, th, th_m, pa_m, pb_m, tu_m, tu, cs, motor)
        sum_a, sum_b = _plant_period(
            o, state, force, motor, plant, psg, pcg, ptg, tau_u_fine, i0, nsub, dt, a_cur,
            cs[CS_TA_CMD], cs[CS_TB_CMD], n_a, n_b, gap, single,
        )  # fmt: skip
        # the logged motor torque is the current measured over the period (what
        # acted, docs/data.md's timing), through the 12-bit ADC
        if quantize:
            sigma, fs = sim[S_TM_SIGMA], sim[S_TM_RANGE]
            o[O_TAU_A_LOG] = _quantize(sum_a / nsub + sigma * noise[k, 3], tm_lsb, fs)
            o[O_TAU_B_LOG] = _quantize(sum_b / nsub + sigma * noise[k, 4], tm_lsb, fs)
        else:
            o[O_TAU_A_LOG] = sum_a / nsub
            o[O_TAU_B_LOG] = sum_b / nsub

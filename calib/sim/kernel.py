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


# --- plant state vector layout
X_TH, X_THD, X_PA, X_PAD, X_PB, X_PBD, X_CA, X_CB = range(8)


@njit(cache=True)
def _coupled(P, sg, cg, tg, tu, tma, tmb, thd, s, static, ca, cb):
    """Eq (7) generalised to the flanks in contact.

    Returns (J_T, C_T, RHS, mu_a, mu_b) for direction ``s`` at link speed
    ``thd`` (``static``: mu_s); a worm not in contact (state 0) is left out.
    ``sg``, ``cg``, ``tg``: sin, cos, tan of the lead angle ``P[GAMMA]``.
    """
    rt, ra, rb = P[R_TH], P[R_A], P[R_B]
    v = abs(thd) * rt / tg
    mu_a = P[MU_S_A] if static else _mu(v, P[MU_S_A], P[MU_D_A], P[EPS], cg)
    mu_b = P[MU_S_B] if static else _mu(v, P[MU_S_B], P[MU_D_B], P[EPS], cg)
    # flank orientation: alpha lead pushes +theta, beta lead pushes -theta
    da = _delta(mu_a, s, sg, cg, ca) if ca != 0.0 else 1.0
    db = _delta(mu_b, s, sg, cg, -cb) if cb != 0.0 else 1.0
    ja = P[J_A] if ca != 0.0 else 0.0
    jb = P[J_B] if cb != 0.0 else 0.0
    c_a = P[C_A] if ca != 0.0 else 0.0
    c_b = P[C_B] if cb != 0.0 else 0.0
    jt = _reflected(P[J_TH], ja, jb, rt, ra, rb, tg, da, db)
    ct = _reflected(P[C_TH], c_a, c_b, rt, ra, rb, tg, da, db)
    rhs = tu
    if ca != 0.0:
        rhs += tma * rt / (da * ra)
    if cb != 0.0:
        rhs += tmb * rt / (db * rb)
    return jt, ct, rhs, mu_a, mu_b


@njit(cache=True)
def _normal(P, sg, cg, tg, tau, jw, cw, rw, mu, sigma, s, thd, acc):
    """Normal force (N) on a flank of orientation ``sigma`` (mechanics.normal_force)."""
    return _normal_force(tau, jw, cw, rw, P[R_TH], sg, cg, tg, mu, sigma, s, thd, acc)


@njit(cache=True)
def _forces(P, sg, cg, tg, tma, tmb, mu_a, mu_b, s, thd, acc, ca, cb):
    na = 0.0
    nb = 0.0
    if ca != 0.0:
        na = _normal(P, sg, cg, tg, tma, P[J_A], P[C_A], P[R_A], mu_a, ca, s, thd, acc)
    if cb != 0.0:
        nb = _normal(P, sg, cg, tg, tmb, P[J_B], P[C_B], P[R_B], mu_b, -cb, s, thd, acc)
    return na, nb


@njit(cache=True)
def _breakaway(P, sg, cg, tg, tu, tma, tmb, ca, cb, forces):
    """Static friction at rest (docs/model.md): the direction in which motion starts, if any.

    For each direction s, eq (7) with mu_s must accelerate in s and every flank
    in contact must keep a positive normal force; a flank that pushes along s
    and would lose its force is left behind (it lifts), one that resists s
    cannot, so the joint stays stuck. Returns (acceleration, contact states
    after onset, Na, Nb); zero acceleration means stuck, with the static forces
    in the direction of the load.
    """
    for s in (1.0, -1.0):
        ta_set = ca
        tb_set = cb
        for _ in range(3):
            if ta_set == 0.0 and tb_set == 0.0:
                acc = tu / P[J_TH]
                if acc * s > 0.0:
                    return acc, 0.0, 0.0, 0.0, 0.0
                break
            jt, _, rhs, mu_a, mu_b = _coupled(
                P, sg, cg, tg, tu, tma, tmb, 0.0, s, True, ta_set, tb_set
            )
            acc = rhs / jt
            if acc * s <= 0.0:
                break
            na, nb = _forces(P, sg, cg, tg, tma, tmb, mu_a, mu_b, s, 0.0, acc, ta_set, tb_set)
            bad_a = ta_set != 0.0 and na <= 0.0
            bad_b = tb_set != 0.0 and nb <= 0.0
            if not bad_a and not bad_b:
                return acc, ta_set, tb_set, na, nb
            # flank orientation: alpha's pushes +theta when leading, beta's -theta
            if (bad_a and ta_set * s < 0.0) or (bad_b and -tb_set * s < 0.0):
                break  # a resisting flank would have to pull: no motion this way
            if bad_a:
                ta_set = 0.0
            if bad_b:
                tb_set = 0.0
    if not forces:  # stuck, and the caller does not use the contact forces
        return 0.0, ca, cb, 0.0, 0.0
    s = 1.0 if tu >= 0.0 else -1.0
    jt, _ct, rhs, mu_a, mu_b = _coupled(P, sg, cg, tg, tu, tma, tmb, 0.0, s, True, ca, cb)
    na, nb = _forces(P, sg, cg, tg, tma, tmb, mu_a, mu_b, s, 0.0, 0.0, ca, cb)
    return 0.0, ca, cb, abs(na), abs(nb)


@njit(cache=True)
def _plant_step(st, frc, P, sg, cg, tg, tu, tma, tmb, dt, n_a, n_b, gap, single, forces):
    """Advance the hybrid plant by ``dt``; ``frc`` receives the signed contact forces.

    Contact forces are reported + on a leading flank, - on a trailing flank, 0 free.
    ``sg``, ``cg``, ``tg``: sin, cos, tan of ``P[GAMMA]``, from the caller (once per
    plant, not per step: they were a third of a step's time). ``forces`` False: the
    caller does not read ``frc`` while the joint is stuck (the state is the same).
    """
    ca = st[X_CA]
    cb = st[X_CB]
    thd = st[X_THD]
    acc = 0.0
    frc[0] = 0.0
    frc[1] = 0.0
    for _ in range(3):  # contact set may shrink; settle it
        ca = st[X_CA]
        cb = st[X_CB]
        if ca == 0.0 and cb == 0.0:
            acc = (tu - P[C_TH] * thd) / P[J_TH]
            break
        if thd == 0.0:
            acc, ca_new, cb_new, na, nb = _breakaway(P, sg, cg, tg, tu, tma, tmb, ca, cb, forces)
            if acc != 0.0:
                # flanks that push along the motion and cannot keep up are left behind
                if ca_new != ca:
                    _detach(st, X_CA, gap)
                if cb_new != cb:
                    _detach(st, X_CB, gap)
                if st[X_CA] != ca_new or st[X_CB] != cb_new:
                    continue  # no gap: the other flank engages, settle again
            frc[0] = ca_new * na
            frc[1] = cb_new * nb
            break
        s = 1.0 if thd > 0.0 else -1.0
        jt, ct, rhs, mu_a, mu_b = _coupled(P, sg, cg, tg, tu, tma, tmb, thd, s, False, ca, cb)
        acc = (rhs - ct * thd) / jt
        na, nb = _forces(P, sg, cg, tg, tma, tmb, mu_a, mu_b, s, thd, acc, ca, cb)
        if (ca != 0.0 and na <= 0.0) or (cb != 0.0 and nb <= 0.0):
            if ca != 0.0 and na <= 0.0:
                _detach(st, X_CA, gap)
            if cb != 0.0 and nb <= 0.0:
                _detach(st, X_CB, gap)
            continue
        frc[0] = ca * na
        frc[1] = cb * nb
        break

    # --- integrate (semi-implicit Euler); the joint sticks when speed crosses zero
    ca = st[X_CA]
    cb = st[X_CB]
    new_thd = thd + acc * dt
    if (ca != 0.0 or cb != 0.0) and thd != 0.0 and new_thd * thd < 0.0:
        new_thd = 0.0
    st[X_THD] = new_thd
    st[X_TH] += new_thd * dt
    th = st[X_TH]
    # worms: in contact they ride on the wheel, free they move under their own torque
    if ca != 0.0:
        st[X_PAD] = n_a * new_thd
        st[X_PA] = n_a * (th - (0.0 if ca > 0.0 else gap))
    else:
        st[X_PAD] += (tma - P[C_A] * st[X_PAD]) / P[J_A] * dt
        st[X_PA] += st[X_PAD] * dt
    if not single:
        if cb != 0.0:
            st[X_PBD] = n_b * new_thd
            st[X_PB] = n_b * (th + (0.0 if cb > 0.0 else gap))
        else:
            st[X_PBD] += (tmb - P[C_B] * st[X_PBD]) / P[J_B] * dt
            st[X_PB] += st[X_PBD] * dt
    # --- a free worm whose flank reaches the wheel re-engages (plastic impact)
    if ca == 0.0:
        d = st[X_PA] / n_a - th  # 0 on the leading flank, -gap on the trailing one
        if d >= 0.0 or d <= -gap:
            _engage(st, P, X_CA, 1.0 if d >= 0.0 else -1.0, n_a, n_b, gap)
    if not single and st[X_CB] == 0.0:
        d = th - st[X_PB] / n_b
        if d >= 0.0 or d <= -gap:
            _engage(st, P, X_CB, 1.0 if d >= 0.0 else -1.0, n_a, n_b, gap)


@njit(cache=True)
def _detach(st, idx, gap):
    """A flank lifts: with a gap the worm goes free, without one the other flank takes over."""
    if gap > 0.0:
        st[idx] = 0.0
    else:
        st[idx] = -st[idx]


@njit(cache=True)
def _engage(st, P, idx, flank, n_a, n_b, gap):
    """Plastic impact of a free worm on the wheel (and the worms riding on it)."""
    i_wheel = P[J_TH]
    if st[X_CA] != 0.0:
        i_wheel += P[J_A] * n_a * n_a
    if st[X_CB] != 0.0:
        i_wheel += P[J_B] * n_b * n_b
    if idx == X_CA:
        i_w = P[J_A] * n_a * n_a
        w = st[X_PAD] / n_a
    else:
        i_w = P[J_B] * n_b * n_b
        w = st[X_PBD] / n_b
    v = (i_wheel * st[X_THD] + i_w * w) / (i_wheel + i_w)
    st[idx] = flank
    st[X_THD] = v
    th = st[X_TH]
    if st[X_CA] != 0.0:
        st[X_PAD] = n_a * v
        st[X_PA] = n_a * (th - (0.0 if st[X_CA] > 0.0 else gap))
    if st[X_CB] != 0.0:
        st[X_PBD] = n_b * v
        st[X_PB] = n_b * (th + (0.0 if st[X_CB] > 0.0 else gap))


@njit(cache=True, nogil=True)  # nogil: independent runs can share a thread pool
def run_kernel(P0, P_rate, K, S, tau_u_fine, noise, cmd_open, out):
    """Simulate ``out.shape[0]`` control periods.

    Args:
        P0: true plant at t = 0 (N_PLANT floats, PlantParams order).
        P_rate: its drift per second (same layout; zeros for a constant plant):
            the plant of control period k is ``P0 + t_k P_rate``.
        K: controller: estimates (first N_PLANT, same order) then N_CTRL settings.
        S: simulation configuration (N_SIM floats).
        tau_u_fine: user torque at every plant step, N m (n_ctrl * substeps).
        noise: standard-normal draws, shape (n_ctrl, 5): tau_u, the two motor-torque
            readings the controller uses, the two logged motor torques.
        cmd_open: motor torques (n_ctrl, 2) used when S[S_OPEN_LOOP] is set.
        out: (n_ctrl, N_OUT) output, filled in place.
    """
    n_ctrl = out.shape[0]
    P = P0.copy()
    drifting = np.any(P_rate != 0.0)
    nsub = int(S[S_SUBSTEPS])
    rate = K[N_PLANT + K_RATE]
    Ts = 1.0 / rate
    dt = Ts / nsub
    single = S[S_SINGLE] > 0.5
    open_loop = S[S_OPEN_LOOP] > 0.5
    quantize = S[S_QUANTIZE] > 0.5

    # --- true plant constants
    tg = np.tan(P[GAMMA])
    psg, pcg, ptg = np.sin(P[GAMMA]), np.cos(P[GAMMA]), tg  # the plant step's (drifts)
    rt, ra, rb = P[R_TH], P[R_A], P[R_B]
    n_a = rt / (ra * tg)
    n_b = rt / (rb * tg)
    gap = P[BACKLASH]
    c_mesh = 1.0 / S[S_K_TOOTH] + P[C_EF]  # rad/(N m) at the link
    # current loop: first order, or none (the command acts at once) for t_current <= 0
    a_cur = 1.0 - np.exp(-dt / S[S_T_CURRENT]) if S[S_T_CURRENT] > 0.0 else 1.0

    # --- controller constants (estimates)
    E = K  # estimates in the first N_PLANT entries
    C0 = N_PLANT
    eg = E[GAMMA]
    esg, ecg, etg = np.sin(eg), np.cos(eg), np.tan(eg)
    ert, era, erb = E[R_TH], E[R_A], E[R_B]
    en_a = ert / (era * etg)
    en_b = ert / (erb * etg)
    ku = K[C0 + K_KU]
    tf = K[C0 + K_TF]
    th_hold = K[C0 + K_TH]
    tlim = K[C0 + K_TLIM]
    dead = K[C0 + K_DEAD]
    ilim = K[C0 + K_ILIM]
    amax = K[C0 + K_AMAX]
    slew = K[C0 + K_SLEW] * Ts  # N m per control period
    vel_link = K[C0 + K_VEL_SRC] == VEL_LINK
    pos_link = K[C0 + K_POS_SRC] == VEL_LINK
    a_v = 1.0 - np.exp(-2.0 * np.pi * K[C0 + K_VEL_FC] * Ts) if K[C0 + K_VEL_FC] > 0 else 1.0
    a_acc = 1.0 - np.exp(-2.0 * np.pi * K[C0 + K_ACC_FC] * Ts) if K[C0 + K_ACC_FC] > 0 else 1.0

    # --- sensors
    res_l = S[S_RES_LINK]
    res_w = S[S_RES_WORM]
    levels = 2.0 ** S[S_ADC_BITS]
    tu_fs, tm_fs = S[S_TU_RANGE], S[S_TM_RANGE]
    tu_lsb = 2.0 * tu_fs / levels
    tm_lsb = 2.0 * tm_fs / levels
    dac_lsb = 2.0 * tlim / levels

    # --- state: mesh-side wheel angle, worms, contact states (+1 lead, -1 trail, 0 free)
    st = np.zeros(8)
    st[X_TH] = S[S_TH0]
    st[X_PA] = st[X_TH] * n_a
    st[X_PB] = st[X_TH] * n_b
    st[X_CA] = 1.0
    st[X_CB] = 0.0 if single else 1.0
    frc = np.zeros(2)
    th = st[X_TH]
    tma = 0.0
    tmb = 0.0
    theta_d = th
    ei_a = 0.0
    ei_b = 0.0
    v_hat = 0.0
    thdd_d = 0.0
    pos_prev = 0.0
    thd_d_prev = 0.0
    ta_cmd = 0.0
    tb_cmd = 0.0
    s_mode = 0.0

    for k in range(n_ctrl):
        i0 = k * nsub
        if drifting:  # friction and damping that drift with temperature and wear
            P[:] = P0 + (k * Ts) * P_rate
            psg, pcg, ptg = np.sin(P[GAMMA]), np.cos(P[GAMMA]), np.tan(P[GAMMA])
        tu_true = tau_u_fine[i0]
        coupled = st[X_CA] != 0.0 or st[X_CB] != 0.0
        th = st[X_TH] + (c_mesh * tu_true if coupled else 0.0)  # link angle, rad
        pa = st[X_PA]
        pb = st[X_PB]
        # ---------------- sensors at t_k
        if quantize:
            th_m = np.floor(th / res_l) * res_l
            pa_m = np.floor(pa / res_w) * res_w
            pb_m = np.floor(pb / res_w) * res_w if not single else 0.0
            tu_m = _quantize(tu_true + S[S_TU_SIGMA] * noise[k, 0], tu_lsb, tu_fs)
            ta_meas = _quantize(tma + S[S_TM_SIGMA] * noise[k, 1], tm_lsb, tm_fs)
            tb_meas = _quantize(tmb + S[S_TM_SIGMA] * noise[k, 2], tm_lsb, tm_fs)
        else:
            th_m, pa_m, pb_m, tu_m, ta_meas, tb_meas = th, pa, pb, tu_true, tma, tmb

        # ---------------- controller
        # leader by the sign of the user's torque, with hysteresis: a direction is
        # entered above the deadband and kept until |tau_u| falls below half of it
        if s_mode != 0.0 and s_mode * tu_m > 0.5 * dead:
            pass
        else:
            s_mode = 1.0 if tu_m > dead else (-1.0 if tu_m < -dead else 0.0)
        thd_d = ku * tu_m
        if vel_link:
            pos_v = th_m
        elif single:
            pos_v = pa_m / en_a
        else:
            pos_v = 0.5 * (pa_m / en_a + pb_m / en_b)
        if k == 0:
            pos_prev = pos_v
            thd_d_prev = thd_d
        else:
            theta_d += thd_d * Ts
        v_hat += a_v * ((pos_v - pos_prev) * rate - v_hat)
        thdd_d += a_acc * ((thd_d - thd_d_prev) * rate - thdd_d)
        pos_prev = pos_v
        thd_d_prev = thd_d
        # the position error from the link encoder (the paper's) or the worm encoders,
        # N/10 times finer: one link count (3.1e-4 rad) times Kp is a 1.6 rad/s^2 step,
        # which makes slow sliding stick-slip (docs/simulator.md)
        if pos_link:
            e = theta_d - th_m
        elif single:
            e = theta_d - pa_m / en_a
        else:
            e = theta_d - 0.5 * (pa_m / en_a + pb_m / en_b)
        ed = thd_d - v_hat

        if open_loop:
            ta_cmd = cmd_open[k, 0]
            tb_cmd = cmd_open[k, 1]
        elif s_mode == 0.0:  # hold: both flanks pressed lightly, no unwinding
            ta_cmd = th_hold if not single else 0.0
            tb_cmd = -th_hold if not single else 0.0
        else:
            if s_mode > 0.0:
                kp, ki, kd = K[C0 + K_KP_B], K[C0 + K_KI_B], K[C0 + K_KD_B]
                ei_b += e * Ts
                ei_b = min(max(ei_b, -ilim), ilim)
                ei = ei_b
            else:
                kp, ki, kd = K[C0 + K_KP_A], K[C0 + K_KI_A], K[C0 + K_KD_A]
                ei_a += e * Ts
                ei_a = min(max(ei_a, -ilim), ilim)
                ei = ei_a
            # never demand a transient acceleration along the motion larger than
            # the follower can carry; braking presses both flanks harder and is
            # not limited, nor is the integral, which holds the model's bias
            a_dem = kd * ed + kp * e + thdd_d
            clamped = s_mode * a_dem > amax
            if clamped:
                a_dem = s_mode * amax
            a_dem += ki * ei
            v_est = abs(v_hat) * ert / etg  # Delta-hat at the measured speed (eq 17)
            mu_a = _mu(v_est, E[MU_S_A], E[MU_D_A], E[EPS], ecg)
            if single:
                da = _delta(mu_a, s_mode, esg, ecg, -s_mode)
                jt = _reflected(E[J_TH], E[J_A], 0.0, ert, era, erb, etg, da, 1.0)
                ct_hat = _reflected(E[C_TH], E[C_A], 0.0, ert, era, erb, etg, da, 1.0)
                ta = (era * da / ert) * (jt * a_dem + ct_hat * v_hat - tu_m)
                tb = 0.0
                lead = ta
            else:
                mu_b = _mu(v_est, E[MU_S_B], E[MU_D_B], E[EPS], ecg)
                da = _delta(mu_a, s_mode, esg, ecg, 1.0)
                db = _delta(mu_b, s_mode, esg, ecg, -1.0)
                jt = _reflected(E[J_TH], E[J_A], E[J_B], ert, era, erb, etg, da, db)
                ct_hat = _reflected(E[C_TH], E[C_A], E[C_B], ert, era, erb, etg, da, db)
                base = jt * a_dem + ct_hat * v_hat - tu_m
                if s_mode > 0.0:  # beta unwinding, eq (19); alpha follows
                    ta = _slew(ta_cmd, tf, slew)
                    tb = (erb * db / ert) * (base - ta_meas * ert / (era * da))
                    lead = tb
                else:  # alpha unwinding, eq (17); beta follows
                    tb = _slew(tb_cmd, -tf, slew)
                    ta = (era * da / ert) * (base - tb_meas * ert / (erb * db))
                    lead = ta
            # anti-windup: undo this step's integration when the leader saturates
            if abs(lead) > tlim:
                if s_mode > 0.0:
                    ei_b -= e * Ts
                else:
                    ei_a -= e * Ts
            ta_cmd = min(max(ta, -tlim), tlim)
            tb_cmd = min(max(tb, -tlim), tlim)
            if quantize:
                ta_cmd = np.round(ta_cmd / dac_lsb) * dac_lsb
                tb_cmd = np.round(tb_cmd / dac_lsb) * dac_lsb

        # ---------------- record the sample at t_k
        o = out[k]
        o[O_THETA] = th
        o[O_THETA_DOT] = st[X_THD]
        o[O_PHI_A] = pa
        o[O_PHI_B] = pb
        o[O_THETA_M] = th_m
        o[O_PHI_A_M] = pa_m
        o[O_PHI_B_M] = pb_m
        o[O_TAU_U_M] = tu_m
        o[O_TAU_A_CMD] = ta_cmd
        o[O_TAU_B_CMD] = tb_cmd
        o[O_THETA_D] = theta_d
        o[O_TAU_A] = tma
        o[O_TAU_B] = tmb
        o[O_MODE] = s_mode
        o[O_TAU_U] = tu_true
        o[O_PHI_A_DOT] = st[X_PAD]
        o[O_PHI_B_DOT] = st[X_PBD]
        na_min = 1e300
        nb_min = 1e300
        lost_a = 0.0
        lost_b = 0.0

        # ---------------- plant, command held over [t_k, t_k + Ts)
        sum_a = 0.0
        sum_b = 0.0
        for j in range(nsub):
            tma += a_cur * (ta_cmd - tma)
            tmb += a_cur * (tb_cmd - tmb)
            sum_a += tma
            sum_b += tmb
            _plant_step(
                st, frc, P, psg, pcg, ptg, tau_u_fine[i0 + j], tma, tmb, dt, n_a, n_b, gap,
                single, True,
            )  # fmt: skip
            na_min = min(na_min, frc[0])
            nb_min = min(nb_min, frc[1])
            if st[X_CA] != 1.0:
                lost_a = 1.0
            if st[X_CB] != 1.0:
                lost_b = 1.0
        o[O_NA_MIN] = na_min
        o[O_NB_MIN] = nb_min if not single else 0.0
        o[O_NA] = frc[0]
        o[O_NB] = frc[1]
        o[O_LOST_A] = lost_a
        o[O_LOST_B] = lost_b
        # the logged motor torque is the current measured over the period (what
        # acted, docs/data.md's timing), through the 12-bit ADC
        if quantize:
            o[O_TAU_A_LOG] = _quantize(sum_a / nsub + S[S_TM_SIGMA] * noise[k, 3], tm_lsb, tm_fs)
            o[O_TAU_B_LOG] = _quantize(sum_b / nsub + S[S_TM_SIGMA] * noise[k, 4], tm_lsb, tm_fs)
        else:
            o[O_TAU_A_LOG] = sum_a / nsub
            o[O_TAU_B_LOG] = sum_b / nsub

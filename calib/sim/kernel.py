"""The compiled closed-loop kernel: 3-DOF plant, sensors and controller.

Everything that runs per sample lives here, compiled with numba: a pure numpy
loop over 10^6 plant steps would run at about real time, far from the 200x the
project needs (README, "Why numba"). The physics is written out in
``docs/simulator.md``; the friction and mesh formulas are the ones of
:mod:`calib.model.mechanics`, compiled from the same source.

Plant (per worm w in {alpha, beta}, unwound mesh of MODEL.md):

* mesh deflection ``p_a = r_t cos g (phi_a/N_a - theta)`` (m along the flank
  normal), ``p_b = r_t cos g (theta - phi_b/N_b)``; the leading flank is in
  contact for ``p > 0``, the trailing flank for ``p < -b_n`` with the backlash
  ``b_n = backlash r_t cos g``; signed normal force ``N = k_n p + c_n pdot``;
* sliding speed of the worm on the wheel along the flank
  ``v = r_w phidot_w cos g + r_t thetadot sin g`` (= xdot/cos g in rigid
  case I); friction is an elastic stick spring (Cundall-Strack) clipped at
  ``mu(v cos g) |N|``: true sticking, no creep under a sub-threshold load;
* EOM: ``J_theta thdd = tau_u - C_theta thd + r_t (N_a cos g + f_a sin g - N_b cos g + f_b sin g)``,
  ``J_a phdd_a = tau_a - C_a phd_a + r_a (-N_a sin g + f_a cos g)``,
  ``J_b phdd_b = tau_b - C_b phd_b + r_b (N_b sin g + f_b cos g)``;
  semi-implicit Euler.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from calib.model import mechanics

_mu = njit(cache=True)(mechanics.mu_stribeck)
_delta = njit(cache=True)(mechanics.delta)
_reflected = njit(cache=True)(mechanics.reflected)

# --- plant / controller-estimate vector layout (PlantParams order) ---------
J_TH, J_A, J_B, C_TH, C_A, C_B, R_TH, R_A, R_B, GAMMA = range(10)
MU_S_A, MU_S_B, MU_D_A, MU_D_B, EPS, BACKLASH, C_EF, C_LINK = range(10, 18)
N_PLANT = 18

# --- controller vector layout ----------------------------------------------
(
    K_RATE, K_KU, K_KP_A, K_KI_A, K_KD_A, K_KP_B, K_KI_B, K_KD_B,
    K_TF, K_TH, K_TLIM, K_DEAD, K_VEL_SRC, K_VEL_FC, K_ACC_FC, K_ILIM, K_AMAX, K_SLEW,
) = range(18)  # fmt: skip
N_CTRL = 18
VEL_WORM, VEL_LINK = 0.0, 1.0

# --- simulation configuration vector layout ---------------------------------
(
    S_SUBSTEPS, S_K_TOOTH, S_ZETA_N, S_ZETA_T, S_T_CURRENT, S_RES_LINK, S_RES_WORM,
    S_TU_RANGE, S_TU_SIGMA, S_TM_RANGE, S_TM_SIGMA, S_SINGLE, S_OPEN_LOOP, S_ADC_BITS,
    S_TH0, S_QUANTIZE,
) = range(16)  # fmt: skip
N_SIM = 16

# --- output columns (one row per control sample t_k) -----------------------
(
    O_THETA, O_THETA_DOT, O_PHI_A, O_PHI_B, O_THETA_M, O_PHI_A_M, O_PHI_B_M, O_TAU_U_M,
    O_TAU_A_CMD, O_TAU_B_CMD, O_THETA_D, O_NA_MIN, O_NB_MIN, O_TAU_A, O_TAU_B, O_MODE,
    O_TAU_U, O_NA, O_NB, O_PHI_A_DOT, O_PHI_B_DOT, O_SLIP_A, O_SLIP_B,
) = range(23)  # fmt: skip
N_OUT = 23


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


@njit(cache=True)
def _flank_force(pen, pen_dot, gap, kn, cn):
    """Signed normal force of one mesh: + on the leading flank, - on the trailing one."""
    if pen > 0.0:
        f = kn * pen + cn * pen_dot
        return f if f > 0.0 else 0.0
    if pen < -gap:
        f = kn * (pen + gap) + cn * pen_dot
        return f if f < 0.0 else 0.0
    return 0.0


@njit(cache=True)
def _friction(u, v, n_abs, mu_s, mu_d, eps, gamma, kt, ct, dt):
    """Stick spring clipped at the Stribeck limit. Returns (force on worm along t, new u, slip)."""
    if n_abs == 0.0:
        return 0.0, 0.0, 0.0
    lim = _mu(v * np.cos(gamma), mu_s, mu_d, eps, gamma) * n_abs
    u_trial = u + v * dt
    f = -kt * u_trial - ct * v
    if abs(f) <= lim:
        return f, u_trial, 0.0
    f = lim if f > 0.0 else -lim
    return f, -f / kt, 1.0


@njit(cache=True)
def run_kernel(P, K, S, tau_u_fine, noise, cmd_open, out):  # noqa: C901 - one lean loop
    """Simulate ``out.shape[0]`` control periods.

    Args:
        P: true plant (N_PLANT floats, PlantParams order).
        K: controller: estimates (first N_PLANT, same order) then N_CTRL settings.
        S: simulation configuration (N_SIM floats).
        tau_u_fine: user torque at every plant step, N m (n_ctrl * substeps).
        noise: standard-normal draws, shape (n_ctrl, 3): tau_u, tau_m_alpha, tau_m_beta.
        cmd_open: motor torques (n_ctrl, 2) used when S[S_OPEN_LOOP] is set.
        out: (n_ctrl, N_OUT) output, filled in place.
    """
    n_ctrl = out.shape[0]
    nsub = int(S[S_SUBSTEPS])
    rate = K[N_PLANT + K_RATE]
    Ts = 1.0 / rate
    dt = Ts / nsub
    single = S[S_SINGLE] > 0.5
    open_loop = S[S_OPEN_LOOP] > 0.5
    quantize = S[S_QUANTIZE] > 0.5

    # --- true plant constants
    g = P[GAMMA]
    sg, cg, tg = np.sin(g), np.cos(g), np.tan(g)
    rt, ra, rb = P[R_TH], P[R_A], P[R_B]
    n_a = rt / (ra * tg)
    n_b = rt / (rb * tg)
    k_link = 1.0 / (1.0 / S[S_K_TOOTH] + P[C_EF])  # N m/rad at the link, per mesh
    lever = rt * cg
    kn = k_link / (lever * lever)  # N/m along the flank normal
    m_n = P[J_TH] / (rt * rt)  # the wheel dominates the normal mode
    m_t = P[J_A] / (ra * ra)  # the worm dominates the tangential mode
    cn = 2.0 * S[S_ZETA_N] * np.sqrt(kn * m_n)
    kt = kn
    ct = 2.0 * S[S_ZETA_T] * np.sqrt(kt * m_t)
    gap = P[BACKLASH] * lever
    a_cur = 1.0 - np.exp(-dt / S[S_T_CURRENT])

    # --- controller constants (estimates)
    E = K  # estimates in the first N_PLANT entries
    C0 = N_PLANT
    eg = E[GAMMA]
    etg = np.tan(eg)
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

    # --- state
    th = S[S_TH0]
    thd = 0.0
    pa = th * n_a
    pb = th * n_b
    pad = 0.0
    pbd = 0.0
    ua = 0.0
    ub = 0.0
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

    for k in range(n_ctrl):
        i0 = k * nsub
        tu_true = tau_u_fine[i0]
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
        if single:
            s_mode = 1.0 if tu_m > dead else (-1.0 if tu_m < -dead else 0.0)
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
        e = theta_d - th_m
        ed = thd_d - v_hat

        if open_loop:
            ta_cmd = cmd_open[k, 0]
            tb_cmd = cmd_open[k, 1]
        elif s_mode == 0.0:
            ta_cmd = _slew(ta_cmd, th_hold if not single else 0.0, slew)
            tb_cmd = _slew(tb_cmd, -th_hold if not single else 0.0, slew)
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
            u = kd * ed + kp * e + ki * ei
            # never demand more acceleration along the motion than the follower
            # can carry; braking presses both flanks harder and is not limited
            a_dem = u + thdd_d
            clamped = s_mode * a_dem > amax
            if clamped:
                a_dem = s_mode * amax
            v_est = abs(v_hat) * ert / etg  # Delta-hat at the measured speed (eq 17)
            mu_a = _mu(v_est, E[MU_S_A], E[MU_D_A], E[EPS], eg)
            if single:
                da = _delta(mu_a, s_mode, eg, -s_mode)
                jt = _reflected(E[J_TH], E[J_A], 0.0, ert, era, erb, eg, da, 1.0)
                ct_hat = _reflected(E[C_TH], E[C_A], 0.0, ert, era, erb, eg, da, 1.0)
                ta = (era * da / ert) * (jt * a_dem + ct_hat * v_hat - tu_m)
                tb = 0.0
                lead = ta
            else:
                mu_b = _mu(v_est, E[MU_S_B], E[MU_D_B], E[EPS], eg)
                da = _delta(mu_a, s_mode, eg, 1.0)
                db = _delta(mu_b, s_mode, eg, -1.0)
                jt = _reflected(E[J_TH], E[J_A], E[J_B], ert, era, erb, eg, da, db)
                ct_hat = _reflected(E[C_TH], E[C_A], E[C_B], ert, era, erb, eg, da, db)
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
            if abs(lead) > tlim or clamped:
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
        o[O_THETA_DOT] = thd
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
        o[O_PHI_A_DOT] = pad
        o[O_PHI_B_DOT] = pbd
        na_min = 1e300
        nb_min = 1e300
        slip_a = 0.0
        slip_b = 0.0
        na = 0.0
        nb = 0.0

        # ---------------- plant, command held over [t_k, t_k + Ts)
        for j in range(nsub):
            tu = tau_u_fine[i0 + j]
            tma += a_cur * (ta_cmd - tma)
            tmb += a_cur * (tb_cmd - tmb)
            zd = rt * thd
            # alpha mesh
            pen = lever * (pa / n_a - th)
            pen_dot = lever * (pad / n_a - thd)
            na = _flank_force(pen, pen_dot, gap, kn, cn)
            va = ra * pad * cg + zd * sg
            fa, ua, sl = _friction(ua, va, abs(na), P[MU_S_A], P[MU_D_A], P[EPS], g, kt, ct, dt)
            slip_a = max(slip_a, sl)
            fz = na * cg + fa * sg
            acc_a = (tma - P[C_A] * pad + ra * (-na * sg + fa * cg)) / P[J_A]
            if single:
                nb = 0.0
                acc_b = 0.0
            else:
                pen = lever * (th - pb / n_b)
                pen_dot = lever * (thd - pbd / n_b)
                nb = _flank_force(pen, pen_dot, gap, kn, cn)
                vb = rb * pbd * cg + zd * sg
                fb, ub, sl = _friction(
                    ub, vb, abs(nb), P[MU_S_B], P[MU_D_B], P[EPS], g, kt, ct, dt
                )
                slip_b = max(slip_b, sl)
                fz += -nb * cg + fb * sg
                acc_b = (tmb - P[C_B] * pbd + rb * (nb * sg + fb * cg)) / P[J_B]
            acc_th = (tu - P[C_TH] * thd + rt * fz) / P[J_TH]
            thd += acc_th * dt
            pad += acc_a * dt
            pbd += acc_b * dt
            th += thd * dt
            pa += pad * dt
            pb += pbd * dt
            na_min = min(na_min, na)
            nb_min = min(nb_min, nb)
        o[O_NA_MIN] = na_min
        o[O_NB_MIN] = nb_min
        o[O_NA] = na
        o[O_NB] = nb
        o[O_SLIP_A] = slip_a
        o[O_SLIP_B] = slip_b

"""calib.model.mechanics against docs/model.md: the fact table, the Stribeck curve,
eqs (1) to (7) solved directly, and the breakaway thresholds (11)/(13)."""

from __future__ import annotations

from decimal import Decimal

import numpy as np
import pytest

from calib.model import mechanics as m
from calib.model.params import PlantParams

P = PlantParams()  # Table 1
G = P.gamma
SG, CG, TG = np.sin(G), np.cos(G), np.tan(G)
V_FACT = 0.010  # m/s of worm surface speed, where docs/model.md tabulates its facts
SEED = 20261213


def printed_tol(printed: str) -> float:
    """Half a unit in the last digit docs/model.md prints (3 or 4 significant figures)."""
    return 0.5 * 10.0 ** Decimal(printed).as_tuple().exponent


def link_speed(v: float) -> float:
    """Link speed (rad/s) at worm surface speed ``v`` (m/s): v tan(gamma) / r_theta."""
    return v * TG / P.r_theta


def mu_model(v, mu_s: float, mu_d: float):
    """docs/model.md's corrected Stribeck curve, typed in independently of the code."""
    return mu_d + (mu_s - mu_d) * np.exp(-np.abs(v) / (P.epsilon * CG))


def random_states(rng: np.random.Generator, n: int = 400):
    """Random torques (N m), link speeds (rad/s, some at rest, some in the Stribeck
    region) and accelerations (rad/s^2), and the direction used at rest."""
    tau_u = rng.uniform(-5.0, 5.0, n)
    tau_ma = rng.uniform(-0.4, 0.4, n)
    tau_mb = rng.uniform(-0.4, 0.4, n)
    thd = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-5.0, -1.0, n)
    thd[:20] = 0.0  # at rest: the direction comes from s, friction is static
    thdd = rng.uniform(-2.0, 2.0, n)
    s = rng.choice([-1.0, 1.0], n)
    return tau_u, tau_ma, tau_mb, thd, thdd, s


# --------------------------------------------------------------------------- fact table

FACTS = [
    # (direction s, 1/Delta_a, 1/Delta_b, J_T) as printed in docs/model.md
    (+1, "6.53", "-11.50", "-3.945"),
    (-1, "-21.12", "5.16", "-12.80"),
]


@pytest.mark.parametrize(("s", "inv_da", "inv_db", "j_t"), FACTS, ids=["moving+", "moving-"])
def test_fact_table(s: int, inv_da: str, inv_db: str, j_t: str) -> None:
    thd = s * link_speed(V_FACT)
    # the link speed maps back to 10 mm/s at the worm; round-off only
    assert abs(m.worm_speed(thd, P.r_theta, G)) == pytest.approx(V_FACT, rel=1e-12)
    da, db = m.deltas_of(P, thd)
    # to the digits docs/model.md prints (at least 3 significant figures)
    assert 1.0 / da == pytest.approx(float(inv_da), abs=printed_tol(inv_da))
    assert 1.0 / db == pytest.approx(float(inv_db), abs=printed_tol(inv_db))
    assert m.J_T_of(P, thd) == pytest.approx(float(j_t), abs=printed_tol(j_t))


def test_J_T_negative_and_J_theta_small() -> None:
    for s in (1.0, -1.0):
        j_t = m.J_T_of(P, s * link_speed(V_FACT))
        assert j_t < 0.0
        # docs/model.md: J_theta is "about 1 %" of |J_T|; 0.5 % to 1.6 % with Table 1, so < 2 %
        assert P.J_theta / abs(j_t) < 0.02


def test_reduction_ratio() -> None:
    # to the digits docs/model.md prints (73.39)
    assert P.r_theta / (P.r_alpha * TG) == pytest.approx(73.39, abs=printed_tol("73.39"))
    # the property is the same formula; round-off only
    assert pytest.approx(P.r_theta / (P.r_alpha * TG), rel=1e-12) == P.N
    assert pytest.approx(P.N, rel=1e-12) == P.N_beta  # r_alpha == r_beta in Table 1


def test_sliding_speed_per_link_speed() -> None:
    v_s = m.worm_speed(1.0, P.r_theta, G) / CG  # v_s = xdot / cos(gamma) at 1 rad/s
    # to the digits docs/model.md prints (0.4777 m/s)
    assert v_s == pytest.approx(0.4777, abs=printed_tol("0.4777"))


# --------------------------------------------------------------------------- Stribeck


def test_stribeck_decay_is_the_share_of_the_excess_left() -> None:
    """At worm speed ``epsilon cos(gamma)`` a share 1/e of ``mu_s - mu_d`` is left,
    1 at rest, the same either way; the equation error builds both worms' curves on it."""
    knee = P.epsilon * np.cos(G)
    assert m.stribeck_decay(0.0, P.epsilon, G) == 1.0
    assert m.stribeck_decay(knee, P.epsilon, G) == pytest.approx(np.exp(-1.0), rel=1e-14)
    assert m.stribeck_decay(-2 * knee, P.epsilon, G) == pytest.approx(np.exp(-2.0), rel=1e-14)


@pytest.mark.parametrize("worm", ["alpha", "beta"])
def test_mu_stribeck_curve(worm: str) -> None:
    mu_s, mu_d = getattr(P, f"mu_s_{worm}"), getattr(P, f"mu_d_{worm}")

    def mu(v):
        return m.mu_stribeck(v, mu_s, mu_d, P.epsilon, G)

    # at rest: mu_d + (mu_s - mu_d) differs from mu_s by floating point round-off only
    assert mu(0.0) == pytest.approx(mu_s, rel=1e-14)
    # sliding: 10 epsilon gives exp(-10) of the excess; 1 m/s underflows to mu_d (round-off)
    assert abs(mu(10 * P.epsilon) - mu_d) < 1e-4 * (mu_s - mu_d)
    assert mu(1.0) == pytest.approx(mu_d, rel=1e-14)
    assert mu(-1.0) == pytest.approx(mu_d, rel=1e-14)

    v = np.linspace(0.0, 0.02, 2001)
    mv = mu(v)
    assert np.all(np.diff(mv) < 0.0)  # strictly decreasing where exp has not underflowed
    v_far = np.linspace(0.0, 2.0, 20001)
    assert np.all(np.diff(mu(v_far)) <= 0.0)  # and never increasing beyond
    assert np.all((mv <= mu_s) & (mv >= mu_d))
    # even in v: |v| enters only through np.abs, so exactly equal
    assert np.array_equal(mu(-v_far), mu(v_far))
    # the code is docs/model.md's corrected formula; round-off only
    np.testing.assert_allclose(mv, mu_model(v, mu_s, mu_d), rtol=1e-14)


# --------------------------------------------------------------------------- eqs (1), (3)


def test_contact_forces_solve_eqs_1_and_3() -> None:
    rng = np.random.default_rng(SEED)
    _, tau_ma, tau_mb, thd, thdd, s = random_states(rng)
    f_na, f_nb = m.contact_forces_of(P, tau_ma, tau_mb, thd, thdd, s=s)

    m_a, m_b = P.J_alpha / P.r_alpha**2, P.J_beta / P.r_beta**2
    c_a, c_b = P.C_alpha / P.r_alpha**2, P.C_beta / P.r_beta**2
    for k in range(thd.size):
        xd = thd[k] * P.r_theta / TG  # z = x tan g, rigid case I; y = x
        xdd = thdd[k] * P.r_theta / TG
        sgn = np.sign(xd) if xd != 0.0 else s[k]
        mu_a = mu_model(xd, P.mu_s_alpha, P.mu_d_alpha)
        mu_b = mu_model(xd, P.mu_s_beta, P.mu_d_beta)
        # unknowns (F_Na, F_Sa, F_Nb, F_Sb): eq (1), F_Sa = mu sgn F_Na, eq (3), F_Sb = mu sgn F_Nb
        a = np.array(
            [
                [SG, CG, 0.0, 0.0],
                [-mu_a * sgn, 1.0, 0.0, 0.0],
                [0.0, 0.0, -SG, CG],
                [0.0, 0.0, -mu_b * sgn, 1.0],
            ]
        )
        b = np.array(
            [
                tau_ma[k] / P.r_alpha - m_a * xdd - c_a * xd,
                0.0,
                tau_mb[k] / P.r_beta - m_b * xdd - c_b * xd,
                0.0,
            ]
        )
        f = np.linalg.solve(a, b)
        # closed form vs a well-conditioned 4x4 solve: floating point round-off only
        assert f_na[k] == pytest.approx(f[0], rel=1e-9, abs=1e-9)
        assert f_nb[k] == pytest.approx(f[2], rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------- eqs (2), (7)


def _eq2_minus_eq7(sign_fsb: float):
    """Residuals (N m at the link) of eq (2), built from the forces of (1) and (3),
    and of eq (7); ``sign_fsb`` is the sign of the F_Sb sin(g) term in (2)."""
    rng = np.random.default_rng(SEED + 1)
    tau_u, tau_ma, tau_mb, thd, thdd, s = random_states(rng)
    f_na, f_nb = m.contact_forces_of(P, tau_ma, tau_mb, thd, thdd, s=s)
    d = np.where(thd == 0.0, s, np.sign(thd))
    xd = thd * P.r_theta / TG
    f_sa = mu_model(xd, P.mu_s_alpha, P.mu_d_alpha) * d * f_na
    f_sb = mu_model(xd, P.mu_s_beta, P.mu_d_beta) * d * f_nb
    # eq (2) times r_theta: M_t = J_theta/r_t^2, C_t = C_theta/r_t^2, z = r_t theta, F_u = tau_u/r_t
    forces = tau_u / P.r_theta + f_na * CG - f_sa * SG - f_nb * CG + sign_fsb * f_sb * SG
    r2 = P.r_theta * forces - (P.J_theta * thdd + P.C_theta * thd)

    j_t = m.J_T_of(P, thd, s=s)
    c_t = m.C_T_of(P, thd, s=s)
    r7 = m.link_torque_of(P, tau_u, tau_ma, tau_mb, thd, s=s) - (j_t * thdd + c_t * thd)
    da, db = m.deltas_of(P, thd, s=s)
    scale = np.max(
        np.abs(
            [
                tau_u,
                tau_ma * P.r_theta / (da * P.r_alpha),
                tau_mb * P.r_theta / (db * P.r_beta),
                j_t * thdd,
                c_t * thd,
            ]
        ),
        axis=0,
    )
    return r2, r7, scale


def test_eq7_is_eq2_with_forces_of_eqs_1_3() -> None:
    r2, r7, scale = _eq2_minus_eq7(sign_fsb=-1.0)  # docs/model.md's corrected sign
    # an algebraic identity: equal up to round-off, relative to the largest term of the
    # balance (the residuals are differences of terms up to ~30 N m)
    assert np.all(np.abs(r2 - r7) <= 1e-9 * scale)


def test_paper_printed_sign_of_fsb_is_inconsistent() -> None:
    r2, r7, scale = _eq2_minus_eq7(sign_fsb=+1.0)  # the paper's misprint
    # the erratum matters: the misprinted sign is off by far more than round-off
    assert np.median(np.abs(r2 - r7) / scale) > 1e-3


# --------------------------------------------------------------------------- breakaway


def _static_balance(s: float, tau_u: float, tau_known: float):
    """Solve the static eqs (1)-(3) at the onset of motion in direction ``s``
    (no speed, no acceleration, mu = mu_s at both meshes, friction opposing s).

    s = -1: the unknowns are (F_Na, F_Nb, F_a) with F_b = tau_known/r_beta;
    s = +1: the unknowns are (F_Na, F_Nb, F_b) with F_a = tau_known/r_alpha.
    Returns (F_Na, F_Nb, leader's threshold torque in N m).
    """
    ma, mb = P.mu_s_alpha, P.mu_s_beta
    f_u = tau_u / P.r_theta
    eq2 = [CG - s * ma * SG, -(CG + s * mb * SG)]  # F_Na, F_Nb coefficients of eq (2)
    if s < 0:
        f_b = tau_known / P.r_beta
        a = np.array(
            [
                [-(SG + s * ma * CG), 0.0, 1.0],  # (1): F_a - F_Na sin g - F_Sa cos g = 0
                [*eq2, 0.0],  # (2): F_u + F_Na cos g - F_Sa sin g - F_Nb cos g - F_Sb sin g = 0
                [0.0, SG - s * mb * CG, 0.0],  # (3): F_b + F_Nb sin g - F_Sb cos g = 0
            ]
        )
        f = np.linalg.solve(a, [0.0, -f_u, -f_b])
        return f[0], f[1], f[2] * P.r_alpha
    f_a = tau_known / P.r_alpha
    a = np.array(
        [
            [-(SG + s * ma * CG), 0.0, 0.0],
            [*eq2, 0.0],
            [0.0, SG - s * mb * CG, 1.0],
        ]
    )
    f = np.linalg.solve(a, [-f_a, -f_u, 0.0])
    return f[0], f[1], f[2] * P.r_beta


@pytest.mark.parametrize("s", [-1.0, 1.0], ids=["eq11-negative", "eq13-positive"])
def test_breakaway_threshold_is_static_equilibrium(s: float) -> None:
    rng = np.random.default_rng(SEED + 2)
    for _ in range(200):
        tau_u = rng.uniform(-5.0, 5.0)
        tau_follower = rng.uniform(-0.4, 0.4)
        f_na, f_nb, tau_lead = _static_balance(s, tau_u, tau_follower)
        if s < 0:
            thr = m.breakaway_threshold_alpha(P, tau_u, tau_follower)
            tau_ma, tau_mb = tau_lead, tau_follower
        else:
            thr = m.breakaway_threshold_beta(P, tau_u, tau_follower)
            tau_ma, tau_mb = tau_follower, tau_lead
        scale = abs(tau_u) * P.r_alpha / P.r_theta + abs(tau_follower)
        # closed form vs a 3x3 solve: floating point round-off, relative to the torques involved
        assert thr == pytest.approx(tau_lead, rel=1e-9, abs=1e-12 * scale)
        # the sign conditions of (11)/(13) are the contact forces' signs at onset: the
        # follower's torque pushes its flank in, the threshold's sign says the leader's does
        if s < 0:
            assert (f_nb > 0.0) == (tau_follower < 0.0)
            assert (f_na > 0.0) == (thr < 0.0)
        else:
            assert (f_na > 0.0) == (tau_follower > 0.0)
            assert (f_nb > 0.0) == (thr > 0.0)
        # at the threshold the right-hand side of eq (7) with mu = mu_s vanishes (no motion
        # yet): round-off, relative to the largest term of the sum
        rhs7 = m.link_torque_of(P, tau_u, tau_ma, tau_mb, 0.0, s=s)
        da, db = m.deltas_of(P, 0.0, s=s, static=True)
        terms = [tau_u, tau_ma * P.r_theta / (da * P.r_alpha), tau_mb * P.r_theta / (db * P.r_beta)]
        assert abs(rhs7) <= 1e-9 * max(abs(t) for t in terms)


def test_breakaway_conditions() -> None:
    # user pushes negative, beta follower pushes in: just below the threshold starts motion
    tau_u, tau_mb = -2.0, -0.15
    thr = m.breakaway_threshold_alpha(P, tau_u, tau_mb)
    assert thr < 0.0
    assert m.breakaway_negative(P, tau_u, thr - 1e-6, tau_mb)
    assert not m.breakaway_negative(P, tau_u, thr + 1e-6, tau_mb)
    assert not m.breakaway_negative(P, tau_u, thr - 1e-6, +0.15)  # follower not pushing in
    # mirror: positive motion
    tau_u, tau_ma = 2.0, 0.15
    thr = m.breakaway_threshold_beta(P, tau_u, tau_ma)
    assert thr > 0.0
    assert m.breakaway_positive(P, tau_u, tau_ma, thr + 1e-6)
    assert not m.breakaway_positive(P, tau_u, tau_ma, thr - 1e-6)
    assert not m.breakaway_positive(P, tau_u, -0.15, thr + 1e-6)


# --------------------------------------------------------------------------- self-locking


def test_table1_drive_is_self_locking() -> None:
    for worm in ("alpha", "beta"):
        mu_s = getattr(P, f"mu_s_{worm}")
        assert m.self_locking_factor(mu_s, G) < 0.0
        assert mu_s > TG  # the same statement: friction angle above the lead angle
        # and it stays self-locking while sliding (mu_d > tan g as well)
        assert m.self_locking_factor(getattr(P, f"mu_d_{worm}"), G) < 0.0


def _random_states(n: int, seed: int):
    """Random plants and link states around Table 1 (seeded)."""
    rng = np.random.default_rng(seed)
    base = PlantParams()
    out = []
    for _ in range(n):
        f = rng.uniform(0.7, 1.3, size=6)
        p = base.with_values(mu_s_alpha=base.mu_s_alpha * f[0], mu_d_alpha=base.mu_d_alpha * f[1],
                             mu_s_beta=base.mu_s_beta * f[2], mu_d_beta=base.mu_d_beta * f[3],
                             C_alpha=base.C_alpha * f[4], epsilon=base.epsilon * f[5])  # fmt: skip
        thd = rng.choice([-1, 1]) * 10 ** rng.uniform(-3, 0)
        u = (rng.uniform(-2, 2), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))
        out.append((p, thd, rng.uniform(-5, 5), u))
    return out


def test_the_kernels_contact_forces_are_the_mechanics_ones():
    """Issue 17 item 4: the kernel compiles mechanics.normal_force; pinned over random
    states against contact_forces_of (the vectorised one the estimators use)."""
    from calib.sim import kernel as kn
    from calib.sim.simulate import plant_vector

    for p, thd, acc, (_tu, ta, tb) in _random_states(200, 1):
        g = p.gamma
        v = m.worm_speed(abs(thd), p.r_theta, g)
        mu_a = float(m.mu_stribeck(v, p.mu_s_alpha, p.mu_d_alpha, p.epsilon, g))
        mu_b = float(m.mu_stribeck(v, p.mu_s_beta, p.mu_d_beta, p.epsilon, g))
        s = float(np.sign(thd))
        na, nb = kn._forces(plant_vector(p), np.sin(g), np.cos(g), np.tan(g), ta, tb, mu_a,
                            mu_b, s, thd, acc, 1.0, 1.0)  # fmt: skip
        fa, fb = m.contact_forces_of(p, ta, tb, thd, acc)
        assert na == pytest.approx(float(fa), rel=1e-12, abs=1e-9)
        assert nb == pytest.approx(float(fb), rel=1e-12, abs=1e-9)


def test_the_ekfs_scalar_eq7_is_the_mechanics_one():
    """Issue 17 item 4: the EKF's float-only eq (7) (per-sample speed) is pinned over
    random states to J_T_of, C_T_of and link_torque_of."""
    from calib.estimators.ekf import _Model

    for p, thd, _acc, u in _random_states(200, 2):
        s = float(np.sign(thd))
        a = _Model(p).accel(thd, s, u, p.mu_d_alpha, p.mu_d_beta, p.C_alpha, p.C_beta,
                            p.mu_s_alpha - p.mu_d_alpha, p.mu_s_beta - p.mu_d_beta,
                            p.epsilon)  # fmt: skip
        rhs = m.link_torque_of(p, *u, thd)
        want = (rhs - m.C_T_of(p, thd) * thd) / m.J_T_of(p, thd)
        assert a == pytest.approx(float(want), rel=1e-10)


def test_single_worm_contact_is_the_resisting_flank():
    """The single-worm rig's alpha flank against the motion (sigma = -s). The drive is
    self-locking (mu > tan gamma), so that flank is loaded when the worm's torque drives
    the motion (its sign along s) and lifts when the torque holds it back."""
    p = PlantParams()
    assert p.mu_d_alpha > np.tan(p.gamma)
    for s in (1.0, -1.0):
        assert m.contact_force_single_of(p, s * 0.1, s * 0.05, 0.0, s) > 0
        assert m.contact_force_single_of(p, -s * 0.1, s * 0.05, 0.0, s) < 0

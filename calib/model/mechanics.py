"""Case-I mechanics of the dual-worm joint (docs/model.md), vectorised and defined once.

The primitive kernels (``mu_stribeck``, ``delta``, ``reflected``, ...) take only
floats or numpy arrays and use nothing but numpy ufuncs, so the simulator
compiles the very same functions with numba. The ``*_of`` wrappers take a
:class:`~calib.model.params.PlantParams`.

Notation (docs/model.md): ``s`` is the direction of motion (+1 clockwise, -1
anticlockwise), ``v`` the worm surface speed in m/s (``xdot`` for alpha,
``ydot`` for beta), ``sigma`` the flank orientation (+1 for a flank that pushes
the wheel in +theta, as alpha's leading flank does; -1 for beta's leading
flank, or alpha's trailing flank on a single-worm rig).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.model.params import PlantParams

FloatOrArray = float | NDArray[np.float64]

#: rad/s of link speed above which the Stribeck excess of Table 1's curve is below
#: 0.5 % of mu_d: "sliding at mu_d" for the estimators and the validation criteria
STRIBECK_SPEED = 0.011
#: rad/s of link speed below which sliding is "slow", in the Stribeck region where
#: mu_s and epsilon are seen (docs/model.md; issue 13's "below 0.006 rad/s")
SLOW_SPEED = 0.006


def mu_stribeck(v: ArrayLike, mu_s: float, mu_d: float, epsilon: float, gamma: float):
    """Stribeck friction coefficient (docs/model.md eq 4/5, exponent sign corrected).

    ``mu(v) = mu_d + (mu_s - mu_d) * exp(-|v| / (epsilon cos gamma))``, v in m/s.
    """
    return mu_stribeck_c(v, mu_s, mu_d, epsilon, np.cos(gamma))


def mu_stribeck_c(v: ArrayLike, mu_s: float, mu_d: float, epsilon: float, cos_g: float):
    """``mu_stribeck`` with ``cos(gamma)`` given (the simulator computes it once per step)."""
    return mu_d + (mu_s - mu_d) * np.exp(-np.abs(v) / (epsilon * cos_g))


def stribeck_decay(v: ArrayLike, epsilon: float, gamma: float) -> NDArray[np.float64]:
    """``exp(-|v| / (epsilon cos gamma))``: the share of ``mu_s - mu_d`` left at worm
    speed v (m/s), the same for both worms; ``mu = mu_d + (mu_s - mu_d) * decay``
    (``mu_stribeck`` of a unit excess over zero: the exponential is written once)."""
    return mu_stribeck_c(np.asarray(v, dtype=float), 1.0, 0.0, epsilon, np.cos(gamma))


def delta(mu: ArrayLike, s: ArrayLike, gamma: float, sigma: ArrayLike):
    """Mesh factor Delta of a flank (docs/model.md eq 6).

    ``sigma=+1`` gives Delta_alpha, ``sigma=-1`` Delta_beta:
    ``(sin g + sigma mu s cos g) / (cos g - sigma mu s sin g)``.
    """
    return delta_sc(mu, s, np.sin(gamma), np.cos(gamma), sigma)


def delta_sc(mu: ArrayLike, s: ArrayLike, sin_g: float, cos_g: float, sigma: ArrayLike):
    """``delta`` with ``sin(gamma)``, ``cos(gamma)`` given (computed once per step)."""
    sm = sigma * mu * s
    return (sin_g + sm * cos_g) / (cos_g - sm * sin_g)


def normal_force(tau, j_w, c_w, r_w, r_theta, sin_g, cos_g, tan_g, mu, sigma, s, theta_dot,
                 theta_ddot):  # fmt: skip
    """Normal force (N) on a worm flank of orientation ``sigma`` in rigid contact (eqs 1/3).

    The worm's axial force balance: its motor force ``tau / r_w`` less its inertia and
    damping at the surface speed ``x = theta r_theta / tan g``, over the flank's
    ``sin g + sigma mu s cos g``. ``sigma = +1`` for alpha's leading flank, ``-1`` for
    beta's (or alpha's trailing flank on a single-worm rig). Floats or arrays; the
    simulator compiles this same function.
    """
    k = r_theta / tan_g
    xd = theta_dot * k
    xdd = theta_ddot * k
    f = tau / r_w - (j_w / r_w**2) * xdd - (c_w / r_w**2) * xd
    return sigma * f / (sin_g + sigma * mu * s * cos_g)


def reflected(
    q_theta: float,
    q_alpha: float,
    q_beta: float,
    r_theta: float,
    r_alpha: float,
    r_beta: float,
    gamma: float,
    d_alpha: ArrayLike,
    d_beta: ArrayLike,
):
    """Link-referred total of eq (7): ``q_theta + q_a r_t^2/(D_a r_a^2 tan g) + (beta)``.

    With inertias it is ``J_T`` (kg m^2), with dampings ``C_T`` (N m s/rad).
    Pass ``q_beta = 0`` for a single-worm rig.
    """
    return reflected_t(q_theta, q_alpha, q_beta, r_theta, r_alpha, r_beta, np.tan(gamma),
                       d_alpha, d_beta)  # fmt: skip


def reflected_t(
    q_theta: float,
    q_alpha: float,
    q_beta: float,
    r_theta: float,
    r_alpha: float,
    r_beta: float,
    tg: float,
    d_alpha: ArrayLike,
    d_beta: ArrayLike,
):
    """``reflected`` with ``tan(gamma)`` given (computed once per step)."""
    return (
        q_theta
        + q_alpha * r_theta**2 / (d_alpha * r_alpha**2 * tg)
        + q_beta * r_theta**2 / (d_beta * r_beta**2 * tg)
    )


def worm_speed(theta_dot: ArrayLike, r_theta: float, gamma: float):
    """Worm surface speed (m/s) of rigid case-I motion at link speed ``theta_dot`` (rad/s).

    ``x = theta r_theta / tan(gamma)`` (the same for both worms).
    """
    return np.asarray(theta_dot) * r_theta / np.tan(gamma)


def _direction(theta_dot: ArrayLike, s: ArrayLike | None) -> NDArray[np.float64]:
    """sgn(theta_dot), with ``s`` supplying the direction where the joint is at rest."""
    d = np.sign(np.asarray(theta_dot, dtype=float))
    if s is not None:
        d = np.where(d == 0.0, np.asarray(s, dtype=float), d)
    return d


def deltas_of(
    p: PlantParams, theta_dot: ArrayLike, s: ArrayLike | None = None, static: bool = False
) -> tuple[FloatOrArray, FloatOrArray]:
    """(Delta_alpha, Delta_beta) at link speed ``theta_dot`` (rad/s).

    ``s`` gives the direction where ``theta_dot == 0``; ``static=True`` uses mu_s.
    """
    d = _direction(theta_dot, s)
    v = worm_speed(theta_dot, p.r_theta, p.gamma)
    if static:
        mu_a, mu_b = p.mu_s_alpha, p.mu_s_beta
    else:
        mu_a = mu_stribeck(v, p.mu_s_alpha, p.mu_d_alpha, p.epsilon, p.gamma)
        mu_b = mu_stribeck(v, p.mu_s_beta, p.mu_d_beta, p.epsilon, p.gamma)
    return delta(mu_a, d, p.gamma, 1.0), delta(mu_b, d, p.gamma, -1.0)


def J_T_of(p: PlantParams, theta_dot: ArrayLike, s: ArrayLike | None = None) -> FloatOrArray:
    """Total link-referred inertia J_T (kg m^2) of eq (7), dual-worm rig."""
    da, db = deltas_of(p, theta_dot, s)
    return reflected(
        p.J_theta, p.J_alpha, p.J_beta, p.r_theta, p.r_alpha, p.r_beta, p.gamma, da, db
    )


def C_T_of(p: PlantParams, theta_dot: ArrayLike, s: ArrayLike | None = None) -> FloatOrArray:
    """Total link-referred damping C_T (N m s/rad) of eq (7), dual-worm rig."""
    da, db = deltas_of(p, theta_dot, s)
    return reflected(
        p.C_theta, p.C_alpha, p.C_beta, p.r_theta, p.r_alpha, p.r_beta, p.gamma, da, db
    )


def link_torque_of(
    p: PlantParams,
    tau_u: ArrayLike,
    tau_m_alpha: ArrayLike,
    tau_m_beta: ArrayLike,
    theta_dot: ArrayLike,
    s: ArrayLike | None = None,
) -> FloatOrArray:
    """Right-hand side of eq (7) (N m): ``tau_u + tau_ma r_t/(D_a r_a) + tau_mb r_t/(D_b r_b)``."""
    da, db = deltas_of(p, theta_dot, s)
    return (
        np.asarray(tau_u)
        + np.asarray(tau_m_alpha) * p.r_theta / (da * p.r_alpha)
        + np.asarray(tau_m_beta) * p.r_theta / (db * p.r_beta)
    )


def contact_forces_of(
    p: PlantParams,
    tau_m_alpha: ArrayLike,
    tau_m_beta: ArrayLike,
    theta_dot: ArrayLike,
    theta_ddot: ArrayLike,
    s: ArrayLike | None = None,
) -> tuple[FloatOrArray, FloatOrArray]:
    """Normal contact forces (F_Na, F_Nb) in N from eqs (1) and (3), rigid case I.

    Both must be positive for case I; a negative one means that flank lifts.
    """
    d = _direction(theta_dot, s)
    tg, sg, cg = np.tan(p.gamma), np.sin(p.gamma), np.cos(p.gamma)
    thd, thdd = np.asarray(theta_dot), np.asarray(theta_ddot)
    v = worm_speed(thd, p.r_theta, p.gamma)
    mu_a = mu_stribeck(v, p.mu_s_alpha, p.mu_d_alpha, p.epsilon, p.gamma)
    mu_b = mu_stribeck(v, p.mu_s_beta, p.mu_d_beta, p.epsilon, p.gamma)
    f_na = normal_force(np.asarray(tau_m_alpha), p.J_alpha, p.C_alpha, p.r_alpha, p.r_theta,
                        sg, cg, tg, mu_a, 1.0, d, thd, thdd)  # fmt: skip
    f_nb = normal_force(np.asarray(tau_m_beta), p.J_beta, p.C_beta, p.r_beta, p.r_theta,
                        sg, cg, tg, mu_b, -1.0, d, thd, thdd)  # fmt: skip
    return f_na, f_nb


def contact_force_single_of(p: PlantParams, tau_m_alpha: ArrayLike, theta_dot: ArrayLike,
                            theta_ddot: ArrayLike, s: ArrayLike) -> FloatOrArray:  # fmt: skip
    """Single-worm rig: normal force (N) on the alpha flank that resists the motion.

    That flank's orientation is ``sigma = -s`` (docs/model.md, single-worm rig).
    """
    s = np.asarray(s, dtype=float)
    thd = np.asarray(theta_dot)
    v = worm_speed(np.abs(thd), p.r_theta, p.gamma)
    mu = mu_stribeck(v, p.mu_s_alpha, p.mu_d_alpha, p.epsilon, p.gamma)
    return normal_force(np.asarray(tau_m_alpha), p.J_alpha, p.C_alpha, p.r_alpha, p.r_theta,
                        np.sin(p.gamma), np.cos(p.gamma), np.tan(p.gamma), mu, -s, s, thd,
                        np.asarray(theta_ddot))  # fmt: skip


def self_locking_factor(mu_s: float, gamma: float) -> float:
    """A = (sin g - mu_s cos g)/(cos g + mu_s sin g) of eqs (11)/(13); < 0 when self-locking."""
    return (np.sin(gamma) - mu_s * np.cos(gamma)) / (np.cos(gamma) + mu_s * np.sin(gamma))


def follower_factor(mu_s: float, gamma: float) -> float:
    """B = (cos g - mu_s sin g)/(sin g + mu_s cos g) of eqs (11)/(13)."""
    return (np.cos(gamma) - mu_s * np.sin(gamma)) / (np.sin(gamma) + mu_s * np.cos(gamma))


def breakaway_threshold_alpha(p: PlantParams, tau_u: ArrayLike, tau_m_beta: ArrayLike):
    """Eq (11): alpha torque (N m) below which anticlockwise motion starts.

    Motion in -theta starts when ``tau_m_alpha`` is below the returned value,
    the returned value is negative, and ``tau_m_beta < 0`` (see
    :func:`breakaway_negative`).
    """
    a_a = self_locking_factor(p.mu_s_alpha, p.gamma)
    b_b = follower_factor(p.mu_s_beta, p.gamma)
    rhs = -(np.asarray(tau_u) / p.r_theta) * a_a - (np.asarray(tau_m_beta) / p.r_beta) * a_a * b_b
    return p.r_alpha * rhs


def breakaway_threshold_beta(p: PlantParams, tau_u: ArrayLike, tau_m_alpha: ArrayLike):
    """Eq (13): beta torque (N m) above which clockwise motion starts."""
    a_b = self_locking_factor(p.mu_s_beta, p.gamma)
    b_a = follower_factor(p.mu_s_alpha, p.gamma)
    rhs = -(np.asarray(tau_u) / p.r_theta) * a_b - (np.asarray(tau_m_alpha) / p.r_alpha) * a_b * b_a
    return p.r_beta * rhs


def breakaway_negative(p: PlantParams, tau_u, tau_m_alpha, tau_m_beta):
    """Eq (11) as a condition: anticlockwise motion can start from rest."""
    thr = breakaway_threshold_alpha(p, tau_u, tau_m_beta)
    return (np.asarray(tau_m_alpha) < thr) & (thr < 0.0) & (np.asarray(tau_m_beta) < 0.0)


def breakaway_positive(p: PlantParams, tau_u, tau_m_alpha, tau_m_beta):
    """Eq (13) as a condition: clockwise motion can start from rest."""
    thr = breakaway_threshold_beta(p, tau_u, tau_m_alpha)
    return (np.asarray(tau_m_beta) > thr) & (thr > 0.0) & (np.asarray(tau_m_alpha) > 0.0)

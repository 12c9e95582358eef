"""Eq (7) as an equation error over logged samples, vectorised.

For each sample in case I (moving, both flanks loaded) the link torque balance

    J_T theta_ddot + C_T theta_dot = tau_u + tau_ma r_t/(D_a r_a) + tau_mb r_t/(D_b r_b)

must hold; its residual (N m at the link) is what the least-squares estimator
minimises. A single-worm rig (no ``tau_m_beta``) has only the alpha terms, with
the flank that resists the motion (``sigma = -s``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from calib.model import mechanics as m
from calib.model.params import PlantParams


@dataclass(frozen=True)
class Ripple:
    """Within-window moments of the finely resolved speed, per sample (SI).

    ``sd``: std of the speed about its filtered value (rad/s), 0 where it is not
    resolved or past the Stribeck region; ``cov_m_alpha``/``cov_m_beta``: its
    covariance with each motor torque (N m rad/s). See ``expected_residual``.
    """

    sd: NDArray[np.float64]
    cov_m_alpha: NDArray[np.float64]
    cov_m_beta: NDArray[np.float64]

    def take(self, mask: NDArray[np.bool_]) -> Ripple:
        return Ripple(self.sd[mask], self.cov_m_alpha[mask], self.cov_m_beta[mask])


@dataclass(frozen=True)
class Samples:
    """The logged samples an equation-error fit uses (SI units)."""

    tau_u: NDArray[np.float64]
    tau_m_alpha: NDArray[np.float64]
    tau_m_beta: NDArray[np.float64]  # zeros on a single-worm rig
    theta_dot: NDArray[np.float64]
    theta_ddot: NDArray[np.float64]
    single: bool = False
    # the speed's spread within the filter's window (rad/s) and its covariances with
    # the motor torques (N m rad/s); None: the speed is taken as constant there
    ripple: Ripple | None = None

    @property
    def s(self) -> NDArray[np.float64]:
        return np.sign(self.theta_dot)

    def take(self, mask: NDArray[np.bool_]) -> Samples:
        r = self.ripple.take(mask) if self.ripple is not None else None
        return Samples(self.tau_u[mask], self.tau_m_alpha[mask], self.tau_m_beta[mask],
                       self.theta_dot[mask], self.theta_ddot[mask], self.single, r)  # fmt: skip

    def __len__(self) -> int:
        return self.tau_u.size

    @cached_property
    def ripple_points(self) -> tuple[NDArray[np.int64], Samples]:
        """The samples with a spread, and both points of each (``expected_residual``):
        data only, built once per ``Samples``."""
        r = self.ripple
        assert r is not None
        sub = np.flatnonzero(r.sd > 0.0)
        pm = np.concatenate([np.ones(sub.size), -np.ones(sub.size)])
        both = np.concatenate([sub, sub])
        sd = r.sd[both]
        tma = self.tau_m_alpha[both] + pm * r.cov_m_alpha[both] / sd
        tmb = self.tau_m_beta[both] + pm * r.cov_m_beta[both] / sd
        pts = Samples(self.tau_u[both], tma, tmb, self.theta_dot[both] + pm * sd,
                      self.theta_ddot[both], self.single)  # fmt: skip
        return sub, pts


def terms(p: PlantParams, x: Samples) -> dict[str, NDArray[np.float64]]:
    """Every term of eq (7) at the samples: Deltas, J_T, C_T, right-hand side, residual."""
    s = x.s
    v = m.worm_speed(np.abs(x.theta_dot), p.r_theta, p.gamma)
    decay = m.stribeck_decay(v, p.epsilon, p.gamma)  # once for both worms
    mu_a = p.mu_d_alpha + (p.mu_s_alpha - p.mu_d_alpha) * decay
    if x.single:
        da = m.delta(mu_a, s, p.gamma, -s)
        db = np.ones_like(da)
        jb, cb = 0.0, 0.0
    else:
        mu_b = p.mu_d_beta + (p.mu_s_beta - p.mu_d_beta) * decay
        da = m.delta(mu_a, s, p.gamma, 1.0)
        db = m.delta(mu_b, s, p.gamma, -1.0)
        jb, cb = p.J_beta, p.C_beta
    geo = (p.r_theta, p.r_alpha, p.r_beta, p.gamma)
    jt = m.reflected(p.J_theta, p.J_alpha, jb, *geo, da, db)
    ct = m.reflected(p.C_theta, p.C_alpha, cb, *geo, da, db)
    ka = p.r_theta / (da * p.r_alpha)
    kb = p.r_theta / (db * p.r_beta) if not x.single else np.zeros_like(da)
    rhs = x.tau_u + x.tau_m_alpha * ka + x.tau_m_beta * kb
    resid = rhs - jt * x.theta_ddot - ct * x.theta_dot
    if x.ripple is not None:
        resid = expected_residual(p, x, resid)
    return {"D_a": da, "D_b": db, "J_T": jt, "C_T": ct, "k_a": ka, "k_b": kb, "rhs": rhs,
            "residual": resid}  # fmt: skip


def contact_ok(p: PlantParams, x: Samples) -> NDArray[np.bool_]:
    """Both flanks loaded under ``p`` (eqs 1/3); on a single-worm rig the alpha flank."""
    if x.single:  # the flank that resists the motion (docs/model.md, single-worm rig)
        n = m.contact_force_single_of(p, x.tau_m_alpha, x.theta_dot, x.theta_ddot, x.s)
        return n > 0.0
    na, nb = m.contact_forces_of(p, x.tau_m_alpha, x.tau_m_beta, x.theta_dot, x.theta_ddot)
    return (na > 0.0) & (nb > 0.0)


def expected_residual(p: PlantParams, x: Samples,
                      resid: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
    """The residual's mean over the filter's window, not its value at the mean speed.

    Eq (7) is filtered, but its friction is nonlinear in the speed: where the speed
    ripples within the window, the window's mean of ``tau_m k(theta_dot)`` is not
    ``mean(tau_m) k(mean(theta_dot))``. The residual ``r`` is linear in the torques,
    so to second order its mean is ``r + r_vv var/2 + sum_m k_m' cov(v, tau_m)``,
    which is exactly the mean of ``r`` at the two points ``v +- sd``,
    ``tau_m +- cov_m / sd`` (docs/estimators.md, "Speed ripple"). Only the samples
    with a spread are evaluated again, both points in one call.
    """
    sub, pts = x.ripple_points
    if not sub.size:
        return resid
    g = terms(p, pts)["residual"]
    out = resid.copy()
    out[sub] = 0.5 * (g[: sub.size] + g[sub.size :])
    return out

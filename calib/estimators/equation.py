"""Eq (7) as an equation error over logged samples, vectorised.

For each sample in case I (moving, both flanks loaded) the link torque balance

    J_T theta_ddot + C_T theta_dot = tau_u + tau_ma r_t/(D_a r_a) + tau_mb r_t/(D_b r_b)

must hold; its residual (N m at the link) is what the least-squares estimator
minimises. A single-worm rig (no ``tau_m_beta``) has only the alpha terms, with
the flank that resists the motion (``sigma = -s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.model import mechanics as m
from calib.model.params import PlantParams


@dataclass(frozen=True)
class Samples:
    """The logged samples an equation-error fit uses (SI units)."""

    tau_u: NDArray[np.float64]
    tau_m_alpha: NDArray[np.float64]
    tau_m_beta: NDArray[np.float64]  # zeros on a single-worm rig
    theta_dot: NDArray[np.float64]
    theta_ddot: NDArray[np.float64]
    single: bool = False

    @property
    def s(self) -> NDArray[np.float64]:
        return np.sign(self.theta_dot)

    def take(self, mask: NDArray[np.bool_]) -> Samples:
        return Samples(self.tau_u[mask], self.tau_m_alpha[mask], self.tau_m_beta[mask],
                       self.theta_dot[mask], self.theta_ddot[mask], self.single)  # fmt: skip

    def __len__(self) -> int:
        return self.tau_u.size


def terms(p: PlantParams, x: Samples) -> dict[str, NDArray[np.float64]]:
    """Every term of eq (7) at the samples: Deltas, J_T, C_T, right-hand side, residual."""
    s = x.s
    v = m.worm_speed(np.abs(x.theta_dot), p.r_theta, p.gamma)
    mu_a = m.mu_stribeck(v, p.mu_s_alpha, p.mu_d_alpha, p.epsilon, p.gamma)
    if x.single:
        da = m.delta(mu_a, s, p.gamma, -s)
        db = np.ones_like(da)
        jb, cb = 0.0, 0.0
    else:
        mu_b = m.mu_stribeck(v, p.mu_s_beta, p.mu_d_beta, p.epsilon, p.gamma)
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
    return {"D_a": da, "D_b": db, "J_T": jt, "C_T": ct, "k_a": ka, "k_b": kb, "rhs": rhs,
            "residual": resid}  # fmt: skip


def contact_ok(p: PlantParams, x: Samples) -> NDArray[np.bool_]:
    """Both flanks loaded under ``p`` (eqs 1/3); on a single-worm rig the alpha flank."""
    if x.single:  # the flank that resists the motion (docs/model.md, single-worm rig)
        n = m.contact_force_single_of(p, x.tau_m_alpha, x.theta_dot, x.theta_ddot, x.s)
        return n > 0.0
    na, nb = m.contact_forces_of(p, x.tau_m_alpha, x.tau_m_beta, x.theta_dot, x.theta_ddot)
    return (na > 0.0) & (nb > 0.0)

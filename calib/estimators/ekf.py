"""Extended Kalman filter that tracks friction and damping drift through a run.

State ``[theta, theta_dot, mu_d_alpha, mu_d_beta, C_alpha, C_beta]``: the link
angle and speed, and the parameters as slow random walks. The measured torques
are the inputs, the worm-encoder angle over N the measurement. The transition is
eq (7) over one filter step (``decimate`` control periods, torques averaged over
the step), with ``mu_s - mu_d`` and ``epsilon`` held at the prior (the Stribeck
excess rides on ``mu_d``). filterpy's ``ExtendedKalmanFilter`` does the
covariance algebra (Joseph form, so ``P`` stays symmetric positive definite); the
per-step model is plain ``math`` on floats, and the Jacobian a 5-point finite
difference of the same model, so a step costs tens of microseconds.

At rest the case-I model does not hold (static friction, no direction): the
filter holds its parameters and covariance, and restarts the angle and speed
from the measurement when motion resumes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from calib.estimators.derivatives import differentiate, position_source
from calib.io.run import Run
from calib.model.params import PlantParams

TRACKED = ("mu_d_alpha", "mu_d_beta", "C_alpha", "C_beta")
#: prior uncertainty of the tracked parameters (1 sigma)
INITIAL_STD = {"mu_d_alpha": 0.02, "mu_d_beta": 0.02, "C_alpha": 5e-4, "C_beta": 5e-4}


class _Model:
    """Eq (7) on floats for one direction of motion (dual-worm rig)."""

    def __init__(self, p: PlantParams) -> None:
        self.p = p
        g = p.gamma
        self.sg, self.cg, self.tg = math.sin(g), math.cos(g), math.tan(g)
        self.kv = p.r_theta / self.tg  # worm surface speed per link speed
        self.eps = p.epsilon * self.cg
        self.ds_a = p.mu_s_alpha - p.mu_d_alpha
        self.ds_b = p.mu_s_beta - p.mu_d_beta
        self.fa = p.r_theta**2 / (p.r_alpha**2 * self.tg)
        self.fb = p.r_theta**2 / (p.r_beta**2 * self.tg)

    def accel(self, thd: float, s: float, u: tuple[float, float, float],
              mu_da: float, mu_db: float, ca: float, cb: float) -> float:  # fmt: skip
        p = self.p
        e = math.exp(-abs(thd) * self.kv / self.eps)
        mu_a = mu_da + self.ds_a * e
        mu_b = mu_db + self.ds_b * e
        da = (self.sg + mu_a * s * self.cg) / (self.cg - mu_a * s * self.sg)
        db = (self.sg - mu_b * s * self.cg) / (self.cg + mu_b * s * self.sg)
        jt = p.J_theta + p.J_alpha * self.fa / da + p.J_beta * self.fb / db
        ct = p.C_theta + ca * self.fa / da + cb * self.fb / db
        tu, ta, tb = u
        rhs = tu + ta * p.r_theta / (da * p.r_alpha) + tb * p.r_theta / (db * p.r_beta)
        return (rhs - ct * thd) / jt


class _JointEKF(ExtendedKalmanFilter):
    def __init__(self, model: _Model, dt: float) -> None:
        super().__init__(dim_x=6, dim_z=1)
        self.model = model
        self.dt = dt
        self.s = 1.0
        self.F = np.eye(6)

    def transition(self, x: NDArray, u: tuple[float, float, float]) -> tuple[NDArray, NDArray]:
        th, thd, mda, mdb, ca, cb = (float(v) for v in x[:, 0])
        m, dt, s = self.model, self.dt, self.s
        a = m.accel(thd, s, u, mda, mdb, ca, cb)
        nx = x.copy()
        nx[0, 0] = th + thd * dt + 0.5 * a * dt * dt
        nx[1, 0] = thd + a * dt
        F = np.eye(6)
        F[0, 1] = dt
        # d a / d (theta_dot, mu_d_alpha, mu_d_beta, C_alpha, C_beta): central differences
        base = [thd, mda, mdb, ca, cb]
        steps = [1e-6, 1e-6, 1e-6, 1e-7, 1e-7]
        for j, h in enumerate(steps):
            hi = list(base)
            lo = list(base)
            hi[j] += h
            lo[j] -= h
            da = (m.accel(hi[0], s, u, *hi[1:]) - m.accel(lo[0], s, u, *lo[1:])) / (2 * h)
            F[1, 1 + j] += da * dt
            F[0, 1 + j] += 0.5 * da * dt * dt
        return nx, F

    def step(self, z: float, u: tuple[float, float, float]) -> None:
        self.x, self.F = self.transition(self.x, u)
        self.P = self.F @ self.P @ self.F.T + self.Q
        self.update(np.array([z]), _h_jac, _h)


_H = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])


def _h_jac(x: NDArray) -> NDArray:
    return _H


def _h(x: NDArray) -> NDArray:
    return x[:1]


@dataclass
class DriftEKF:
    """EKF over one or more runs (see module docstring).

    Args:
        decimate: control periods per filter step (600 Hz / 6 = 100 Hz).
        rw_mu: random-walk intensity of ``mu_d`` (1/sqrt(s)).
        rw_c: random-walk intensity of ``C_alpha``, ``C_beta`` (N m s/rad/sqrt(s)).
        accel_sigma: process noise on the link acceleration, rad/s^2 (model error
            and input noise).
        min_speed: link speed (rad/s) below which the joint counts as at rest.
    """

    decimate: int = 6
    rw_mu: float = 2e-4
    rw_c: float = 2e-6
    accel_sigma: float = 0.05
    min_speed: float = 0.004
    initial_std: dict[str, float] = field(default_factory=lambda: dict(INITIAL_STD))

    params_: dict[str, float] = field(init=False, default_factory=dict)
    std_: dict[str, float] = field(init=False, default_factory=dict)
    cov_: NDArray[np.float64] | None = field(init=False, default=None)
    identified_: dict[str, bool] = field(init=False, default_factory=dict)
    reasons_: dict[str, str] = field(init=False, default_factory=dict)
    trajectory_: dict[str, NDArray[np.float64]] = field(init=False, default_factory=dict)
    diagnostics_: dict[str, Any] = field(init=False, default_factory=dict)

    def fit(self, runs: Sequence[Run], prior: PlantParams) -> DriftEKF:
        """Filter the runs in order; the state carries over from one run to the next."""
        model = _Model(prior)
        dec = self.decimate
        ekf: _JointEKF | None = None
        times, values, stds = [], [], []
        steps = 0
        min_eig = np.inf
        for run in runs:
            if "tau_m_beta" not in run.data:
                raise ValueError(f"{run.source}: the EKF needs a dual-worm log")
            x_meas, _ = position_source(run, prior)
            kin = differentiate(run, prior, 0.03)
            dt = dec * run.period
            if ekf is None:
                ekf = _JointEKF(model, dt)
                ekf.x = np.array([[x_meas[0], 0.0, prior.mu_d_alpha, prior.mu_d_beta,
                                   prior.C_alpha, prior.C_beta]]).T  # fmt: skip
                ekf.P = np.diag([1e-8, 1e-6] + [self.initial_std[n] ** 2 for n in TRACKED])
                q = self.accel_sigma**2
                walk = [self.rw_mu**2 * dt] * 2 + [self.rw_c**2 * dt] * 2
                ekf.Q = np.diag([0.25 * q * dt**4, q * dt * dt, *walk])
                res = max(np.min(np.abs(np.diff(x_meas))[np.diff(x_meas) != 0]), 1e-9)
                ekf.R = np.array([[res**2 / 12.0]])
            d = run.data
            n = (len(d) // dec) * dec
            t = d["t"].to_numpy()[:n:dec]
            tu = d["tau_u"].to_numpy()[:n].reshape(-1, dec).mean(axis=1)
            ta = d["tau_m_alpha"].to_numpy()[:n].reshape(-1, dec).mean(axis=1)
            tb = d["tau_m_beta"].to_numpy()[:n].reshape(-1, dec).mean(axis=1)
            z = x_meas[dec - 1 : n : dec]  # the angle at the end of each step
            speed = np.nan_to_num(kin.theta_dot)[:n:dec]
            moving = np.abs(speed) > self.min_speed
            was_moving = False
            for k in range(t.size):
                if not moving[k]:
                    was_moving = False
                    continue
                if not was_moving:  # restart the kinematic states from the measurement
                    ekf.x[0, 0] = x_meas[k * dec]
                    ekf.x[1, 0] = speed[k]
                    ekf.P[:2, :] = 0.0
                    ekf.P[:, :2] = 0.0
                    ekf.P[0, 0], ekf.P[1, 1] = 1e-8, 1e-6
                    was_moving = True
                ekf.s = 1.0 if speed[k] > 0 else -1.0
                ekf.step(z[k], (tu[k], ta[k], tb[k]))
                steps += 1
                if steps % 50 == 0:
                    times.append(t[k])
                    values.append(ekf.x[2:, 0].copy())
                    stds.append(np.sqrt(np.diag(ekf.P)[2:]))
                    min_eig = min(min_eig, float(np.linalg.eigvalsh(ekf.P).min()))
        if ekf is None:
            raise ValueError("no runs")
        self.params_ = {n: float(ekf.x[2 + i, 0]) for i, n in enumerate(TRACKED)}
        self.cov_ = ekf.P[2:, 2:].copy()
        self.std_ = {n: float(np.sqrt(self.cov_[i, i])) for i, n in enumerate(TRACKED)}
        # measured on simulated logs (issue 4 note): the friction tracks to ~1 %, the
        # damping states come out 2-3x the truth; they absorb model error, and are
        # not offered as estimates
        self.identified_ = {n: n.startswith("mu_d") for n in TRACKED}
        self.reasons_ = {
            n: "EKF damping states absorb model error (biased on simulated logs); use ls"
            for n in TRACKED
            if not self.identified_[n]
        }
        self.trajectory_ = {"t": np.asarray(times)}
        vals = np.asarray(values).reshape(-1, len(TRACKED))
        sds = np.asarray(stds).reshape(-1, len(TRACKED))
        for i, n in enumerate(TRACKED):
            self.trajectory_[n] = vals[:, i]
            self.trajectory_[f"{n}_std"] = sds[:, i]
        self.diagnostics_ = {
            "steps": steps,
            "min_eigenvalue_P": min_eig,
            "P_symmetric": bool(np.allclose(ekf.P, ekf.P.T, rtol=0, atol=1e-18)),
        }
        return self

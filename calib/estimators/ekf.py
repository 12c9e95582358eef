"""Extended Kalman filter that tracks friction and damping drift through a run.

State ``[theta, theta_dot, mu_d_alpha, mu_d_beta, C_alpha, C_beta]``: the link
angle and speed, and the parameters as slow random walks. The measured torques
are the inputs, the worm-encoder angle over N the measurement. The transition is
eq (7) over one filter step (``decimate`` control periods, torques averaged over
the step). The Stribeck curve is not estimated: ``mu_s - mu_d`` per worm and
``epsilon`` are held at the prior, so the filter uses only motion faster than
``min_speed`` (0.011 rad/s, where the prior's Stribeck excess is below 0.5 % of
``mu_s - mu_d``, as least squares does with a frozen curve; slow motion is also
where closed-loop sliding stick-slips), and it carries the three as *consider*
states (Schmidt-Kalman): in the state with their prior uncertainty
(:data:`CONSIDER_REL_STD`), propagated through the Jacobian, never updated, so the
reported covariance of ``mu_d`` includes what the frozen curve could move it by
(docs/estimators.md, "EKF honesty"). The per-step model is plain ``math`` on
floats, the Jacobian a central finite difference of the same model, the update
the Joseph form (``P`` stays symmetric positive definite), so a step costs tens
of microseconds.

At rest the case-I model does not hold (static friction, no direction): the
filter holds its parameters and covariance, and restarts the angle and speed
from the measurement when motion resumes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from calib.estimators.derivatives import differentiate, position_source
from calib.estimators.fitted import Fitted
from calib.io.run import Run
from calib.model.mechanics import STRIBECK_SPEED
from calib.model.params import PlantParams

TRACKED = ("mu_d_alpha", "mu_d_beta", "C_alpha", "C_beta")
#: prior uncertainty of the tracked parameters (1 sigma)
INITIAL_STD = {"mu_d_alpha": 0.02, "mu_d_beta": 0.02, "C_alpha": 5e-4, "C_beta": 5e-4}
#: the Stribeck curve, held at the prior and carried as consider states
CONSIDERED = ("mu_s_alpha", "mu_s_beta", "epsilon")
#: their default prior std, relative to the prior's value (issue 13's defaults for a
#: value never calibrated: 20 %, ``epsilon`` 50 %); ``mu_s`` enters as ``mu_s - mu_d``
#: with the std of ``mu_s``
CONSIDER_REL_STD = {"mu_s_alpha": 0.2, "mu_s_beta": 0.2, "epsilon": 0.5}
N_STATE = 6 + len(CONSIDERED)


class _Model:
    """Eq (7) on floats for one direction of motion (dual-worm rig)."""

    def __init__(self, p: PlantParams) -> None:
        self.p = p
        g = p.gamma
        self.sg, self.cg, self.tg = math.sin(g), math.cos(g), math.tan(g)
        self.kv = p.r_theta / self.tg  # worm surface speed per link speed
        self.fa = p.r_theta**2 / (p.r_alpha**2 * self.tg)
        self.fb = p.r_theta**2 / (p.r_beta**2 * self.tg)

    def accel(self, thd: float, s: float, u: tuple[float, float, float],
              mu_da: float, mu_db: float, ca: float, cb: float,
              ds_a: float, ds_b: float, eps: float) -> float:  # fmt: skip
        """Link acceleration (rad/s^2); ``ds_*`` = mu_s - mu_d, ``eps`` in m/s."""
        p = self.p
        e = math.exp(-abs(thd) * self.kv / (max(eps, 1e-9) * self.cg))
        mu_a = mu_da + ds_a * e
        mu_b = mu_db + ds_b * e
        da = (self.sg + mu_a * s * self.cg) / (self.cg - mu_a * s * self.sg)
        db = (self.sg - mu_b * s * self.cg) / (self.cg + mu_b * s * self.sg)
        jt = p.J_theta + p.J_alpha * self.fa / da + p.J_beta * self.fb / db
        ct = p.C_theta + ca * self.fa / da + cb * self.fb / db
        tu, ta, tb = u
        rhs = tu + ta * p.r_theta / (da * p.r_alpha) + tb * p.r_theta / (db * p.r_beta)
        return (rhs - ct * thd) / jt


class _JointEKF(ExtendedKalmanFilter):
    """State ``[theta, theta_dot, mu_d_a, mu_d_b, C_a, C_b | ds_a, ds_b, eps]``.

    The last three are consider states (Schmidt-Kalman): their gain is zero, so
    they stay at the prior, but their covariance with the others is propagated.
    """

    def __init__(self, model: _Model, dt: float) -> None:
        super().__init__(dim_x=N_STATE, dim_z=1)
        self.model = model
        self.dt = dt
        self.s = 1.0
        self.F = np.eye(N_STATE)

    def transition(self, x: NDArray, u: tuple[float, float, float]) -> tuple[NDArray, NDArray]:
        th, thd, *rest = (float(v) for v in x[:, 0])
        m, dt, s = self.model, self.dt, self.s
        a = m.accel(thd, s, u, *rest)
        nx = x.copy()
        nx[0, 0] = th + thd * dt + 0.5 * a * dt * dt
        nx[1, 0] = thd + a * dt
        F = np.eye(N_STATE)
        F[0, 1] = dt
        # d a / d (theta_dot, mu_d_a, mu_d_b, C_a, C_b, ds_a, ds_b, eps): central differences
        base = [thd, *rest]
        steps = [1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-6, 1e-6, 1e-3 * max(rest[-1], 1e-9)]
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
        # Schmidt update of the angle measurement: no gain on the consider states;
        # the Joseph form keeps P right (and symmetric) for this suboptimal gain
        ph = self.P[:, :1]
        self.S = ph[:1] + self.R
        k = ph / self.S[0, 0]
        k[6:] = 0.0
        self.y = np.array([[z - self.x[0, 0]]])
        self.x = self.x + k * self.y[0, 0]
        ikh = np.eye(N_STATE)
        ikh[:, :1] -= k
        p = ikh @ self.P @ ikh.T + (k * self.R[0, 0]) @ k.T
        self.P = 0.5 * (p + p.T)


@dataclass
class DriftEKF(Fitted):
    """EKF over one or more runs (see module docstring).

    Args:
        decimate: control periods per filter step (600 Hz / 6 = 100 Hz).
        rw_mu: random-walk intensity of ``mu_d`` (1/sqrt(s)).
        rw_c: random-walk intensity of ``C_alpha``, ``C_beta`` (N m s/rad/sqrt(s)).
        accel_sigma: process noise on the link acceleration, rad/s^2 (model error
            and input noise).
        min_speed: link speed (rad/s) below which a step is not used: the
            Stribeck curve held at the prior must be negligible there (0.011 rad/s:
            below 0.5 % of ``mu_s - mu_d`` with Table 1's ``epsilon``, the least-squares
            ``stribeck_speed``). With 0.004 the frozen curve and the stick-slip of
            slow closed-loop sliding moved ``mu_d`` by -5 to +3 % at 3 to 10 std
            (docs/estimators.md, "EKF honesty").
        consider_std: prior std of the consider states ``mu_s_alpha``,
            ``mu_s_beta`` (as ``mu_s - mu_d``) and ``epsilon`` (absolute, their
            units); missing ones from :data:`CONSIDER_REL_STD` times the prior value.
    """

    decimate: int = 6
    rw_mu: float = 2e-4
    rw_c: float = 2e-6
    accel_sigma: float = 0.05
    min_speed: float = STRIBECK_SPEED
    initial_std: dict[str, float] = field(default_factory=lambda: dict(INITIAL_STD))
    consider_std: dict[str, float] = field(default_factory=dict)

    cov_: NDArray[np.float64] | None = field(init=False, repr=False, compare=False)
    trajectory_: dict[str, NDArray[np.float64]] = field(init=False, repr=False, compare=False)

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
                ds_a = prior.mu_s_alpha - prior.mu_d_alpha
                ds_b = prior.mu_s_beta - prior.mu_d_beta
                ekf.x = np.array([[x_meas[0], 0.0, prior.mu_d_alpha, prior.mu_d_beta,
                                   prior.C_alpha, prior.C_beta, ds_a, ds_b,
                                   prior.epsilon]]).T  # fmt: skip
                consider = [self.consider_std.get(n, CONSIDER_REL_STD[n] * getattr(prior, n))
                            for n in CONSIDERED]  # fmt: skip
                ekf.P = np.diag([1e-8, 1e-6] + [self.initial_std[n] ** 2 for n in TRACKED]
                                + [c**2 for c in consider])  # fmt: skip
                q = self.accel_sigma**2
                walk = [self.rw_mu**2 * dt] * 2 + [self.rw_c**2 * dt] * 2
                ekf.Q = np.diag([0.25 * q * dt**4, q * dt * dt, *walk, 0.0, 0.0, 0.0])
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
                    values.append(ekf.x[2:6, 0].copy())
                    stds.append(np.sqrt(np.diag(ekf.P)[2:6]))
                    min_eig = min(min_eig, float(np.linalg.eigvalsh(ekf.P).min()))
        if ekf is None:
            raise ValueError("no runs")
        self.params_ = {n: float(ekf.x[2 + i, 0]) for i, n in enumerate(TRACKED)}
        self.cov_ = ekf.P[2:6, 2:6].copy()  # with the consider states' share
        self.std_ = {n: float(np.sqrt(self.cov_[i, i])) for i, n in enumerate(TRACKED)}
        # measured on simulated logs (issue 4 note): the friction tracks to ~1 %, the
        # damping states come out 2-3x the truth; they absorb model error, and are
        # not offered as estimates
        self.identified_ = {n: n.startswith("mu_d") and steps > 0 for n in TRACKED}
        self.reasons_ = {
            n: "EKF damping states absorb model error (biased on simulated logs); use ls"
            if not n.startswith("mu_d")
            else f"no motion faster than {self.min_speed:g} rad/s: the EKF did not update"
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

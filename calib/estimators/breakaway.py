"""Breakaway estimate of ``mu_s`` from stick-to-slip transitions (eqs 11 and 13).

At rest the link starts to move when the leader's torque passes the static
threshold of (11) (negative direction, alpha leads) or (13) (positive, beta
leads). Each onset found in a log is one observation ``tau_leader(t0) =
threshold(mu_s_alpha, mu_s_beta; tau_u, tau_follower)``; both directions are
needed to separate the two worms (one direction fixes only a combination).

Onset time (``_onset_time``): the link is still (no worm-encoder count for
``rest_s``), then the worms turn. Where the rest angle sat within its count step
is unknown, but the angles at the next crossings, relative to the first, are
exact multiples of it; the motion from rest, with acceleration growing as the
ramp goes on, is fitted to those crossing times for the onset ``t0``. The
threshold is the leader torque at ``t0``; its uncertainty is the torque channel's
noise plus the torque's rate of change times the onset-time uncertainty. A slow
ramp (a breakaway test) pins the threshold to ~1e-3 N m; the controller's jump
from hold torque to computed torque in ordinary closed-loop logs gives wide
observations: only onsets under a smooth ramp slower than ``MAX_RATE`` are used
(a jump makes the onset torque an upper bound on the threshold, not a measure).
The onset law is approximate (``ONSET_LAW_FLOOR``); this estimate is the starting
point of the run-up fit, which simulates the breakaway itself.
docs/estimators.md; tests/test_breakaway.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from calib.estimators.fitted import Fitted
from calib.io.run import Run
from calib.model import mechanics as mech
from calib.model.params import PlantParams

NAMES = ("mu_s_alpha", "mu_s_beta")
#: relative std floor of this estimate: the onset law (polynomial motion from rest) is
#: wrong for the Stribeck run-up, which grows from rest exponentially, so the fitted
#: onset comes late when the rest sits inside a count: mu_s +2.0 to +4.2 % (mean
#: +2.9 / +2.2 %) over 12 seeds of the simulated test; the run-up fit
#: (calib/estimators/runup.py) refines it to ~0.1 %.
ONSET_LAW_FLOOR = 0.04
#: N m/s: a leader torque changing faster than this at onset is not a slow ramp
MAX_RATE = 0.5


@dataclass(frozen=True)
class Onset:
    """One stick-to-slip transition: direction, time (s) and torques at onset (N m)."""

    direction: int  # -1: alpha leads (eq 11); +1: beta leads (eq 13)
    t0: float
    tau_leader: float
    tau_follower: float
    tau_u: float
    sigma: float  # std of tau_leader as a threshold observation, N m


def _held(t: NDArray, x: NDArray, tq: float) -> float:
    """Value of a held (zero-order) channel at time ``tq``."""
    k = int(np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 1))
    return float(x[k])


def onsets(run: Run, plant: PlantParams, rest_s: float = 0.3,
           crossings: int = 5) -> list[Onset]:  # fmt: skip
    """Stick-to-slip transitions of a dual-worm log (module docstring)."""
    d = run.data
    need = ("phi_alpha", "phi_beta", "tau_m_alpha", "tau_m_beta", "tau_u")
    if any(c not in d for c in need):
        return []
    t = d["t"].to_numpy()
    x = 0.5 * (d["phi_alpha"].to_numpy() / plant.N + d["phi_beta"].to_numpy() / plant.N_beta)
    ta, tb, tu = (d[c].to_numpy() for c in ("tau_m_alpha", "tau_m_beta", "tau_u"))
    dt = run.period
    change = np.flatnonzero(np.diff(x) != 0) + 1  # samples whose angle differs from the last
    if change.size < crossings + 1:
        return []
    gaps = np.diff(np.r_[0, change]) * dt
    starts = np.flatnonzero(gaps >= rest_s)  # first change after a rest
    noise = _noise(ta)
    out: list[Onset] = []
    censored = 0
    for i in starts:
        if i + crossings > change.size:
            continue
        k0 = change[i]
        x0 = x[k0 - 1]
        ks = change[i : i + crossings]
        travel = x[ks] - x0
        s = int(np.sign(travel[-1]))
        if s == 0 or np.any(np.sign(travel) != s):
            continue  # not a clean start in one direction
        t0, sigma_t = _onset_time(t[ks] - 0.5 * dt, np.abs(x[ks] - x[ks[0]]), dt,
                                  float(t[k0] - t[k0 - 1] + rest_s))  # fmt: skip
        lead, follow = (ta, tb) if s < 0 else (tb, ta)
        tau_lead = _held(t, lead, t0)
        # rate of change of the leader's torque over the 0.2 s before the onset, N m/s
        # (a slope fit: the 12-bit channel moves in steps)
        w = (t >= t0 - 0.2) & (t <= t0 + 2 * dt)
        if w.sum() < 10:
            continue
        # (11)/(13): the leader drives in the direction of motion, the follower holds
        # against it; anything else (start-up, a flank lifting at rest) is no breakaway
        if s * _held(t, lead, t0) <= 0 or s * _held(t, follow, t0) <= 0:
            continue
        fit = np.polyfit(t[w], lead[w], 1)
        rate = abs(float(fit[0]))
        if rate > MAX_RATE or np.max(np.abs(np.polyval(fit, t[w]) - lead[w])) > 6 * noise:
            censored += 1  # a torque jump (closed loop): the onset only bounds the threshold
            continue
        sigma = float(np.hypot(noise, rate * sigma_t))
        pre = slice(max(k0 - int(0.1 / dt), 0), k0)
        out.append(Onset(s, t0, tau_lead, _held(t, follow, t0), float(np.mean(tu[pre])), sigma))
    return out


def _onset_time(tc: NDArray, rel: NDArray, dt: float, window: float) -> tuple[float, float]:
    """Onset time (s) and its std from the first count crossings after a rest.

    ``tc``: crossing times (s); ``rel``: travel at each crossing relative to the
    first (exact multiples of the count step). From rest at ``t0`` at an unknown
    point ``-x0`` (within one step) before the first boundary, with acceleration
    growing linearly (the ramp goes on, friction fades from mu_s to mu_d):
    ``rel_k + x0 = a tau^2/2 + j tau^3/6``, ``tau = tc_k - t0``. Each candidate t0 on
    a grid gets the linear fit of (x0, a, j); the best residual wins, and the
    spread of the candidates within twice the best residual is the std.
    """
    q = float(np.min(np.diff(rel)[np.diff(rel) > 0])) if np.any(np.diff(rel) > 0) else 1.0
    grid = tc[0] - np.linspace(0.0, window, 400)
    # every candidate at once: the minimum-norm least-squares fit by SVD (lstsq's)
    tau = tc[None, :] - grid[:, None]
    m = np.stack([-np.ones_like(tau), 0.5 * tau**2, tau**3 / 6.0], axis=-1)
    u, sv, vt = np.linalg.svd(m, full_matrices=False)
    cut = np.finfo(float).eps * max(m.shape[1:]) * sv[:, :1]
    inv = np.divide(1.0, sv, out=np.zeros_like(sv), where=sv > cut)
    coef = np.einsum("gji,gj,gj->gi", vt, inv, np.einsum("gkj,k->gj", u, rel))
    x0, a, j = coef.T
    fit = np.einsum("gkj,gj->gk", m, coef)
    ok = (-1e-9 <= x0) & (x0 <= q * (1 + 1e-9)) & (a >= 0) & (a + j * tau[:, -1] >= 0)
    cost = np.where(ok, np.sum((fit - rel) ** 2, axis=1), np.inf)
    if not np.isfinite(cost).any():
        return float(tc[0]), float(window / np.sqrt(12.0))
    best = float(np.min(cost))
    ok = cost <= 2.0 * best + (0.05 * q) ** 2 * rel.size
    t0 = float(grid[int(np.argmin(cost))])
    spread = float(np.ptp(grid[ok])) if ok.sum() > 1 else 0.0
    # the motion law is a model: 30 % of the way back from the first crossing is kept as
    # its error (measured: the fitted onset 5 to 13 ms late on 50 ms of way back)
    model = 0.3 * (tc[0] - t0)
    return t0, float(np.sqrt(dt**2 + spread**2 / 12.0 + model**2))


def _noise(x: NDArray) -> float:
    d2 = np.diff(x, 2)
    return float(max(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0), 1e-4))


def threshold(p: PlantParams, o: Onset) -> float:
    """The leader's breakaway torque (N m) of eq (11) or (13) for onset ``o``."""
    if o.direction < 0:
        return float(mech.breakaway_threshold_alpha(p, o.tau_u, o.tau_follower))
    return float(mech.breakaway_threshold_beta(p, o.tau_u, o.tau_follower))


@dataclass
class BreakawayEstimator(Fitted):
    """``fit(runs, prior)``: ``mu_s`` per worm from the onsets (module docstring).

    Args:
        max_rel_std: relative std above which a worm's mu_s is not identified.
        rest_s: stillness before an onset, s.
    """

    max_rel_std: float = 0.1
    rest_s: float = 0.3

    def fit(self, runs: Sequence[Run], prior: PlantParams) -> BreakawayEstimator:
        events = [o for r in runs for o in onsets(r, prior, self.rest_s)]
        self.params_ = {n: float(getattr(prior, n)) for n in NAMES}
        self.std_ = dict.fromkeys(NAMES, float("nan"))
        self.identified_ = dict.fromkeys(NAMES, False)
        neg = [o for o in events if o.direction < 0]
        pos = [o for o in events if o.direction > 0]
        self.diagnostics_ = {"onsets": [o.__dict__ for o in events],
                             "negative": len(neg), "positive": len(pos)}  # fmt: skip
        if not neg or not pos:
            why = "needs breakaways in both directions (one direction fixes only a combination)"
            self.reasons_ = dict.fromkeys(
                NAMES, f"{len(neg)} negative, {len(pos)} positive onsets: {why}"
            )
            return self
        sig = np.array([o.sigma for o in events])
        obs = np.array([o.tau_leader for o in events])

        def fun(m: NDArray) -> NDArray:
            p = prior.with_values(mu_s_alpha=float(m[0]), mu_s_beta=float(m[1]))
            return (np.array([threshold(p, o) for o in events]) - obs) / sig

        x0 = np.array([prior.mu_s_alpha, prior.mu_s_beta])
        sol = least_squares(fun, x0, bounds=([0.01, 0.01], [0.6, 0.6]), x_scale=x0)
        dof = max(len(events) - 2, 1)
        chi2 = float(sol.fun @ sol.fun / dof)
        cov = np.linalg.pinv(sol.jac.T @ sol.jac) * max(chi2, 1.0)
        self.diagnostics_.update({"chi2_per_dof": chi2, "cov": cov.tolist()})
        self.reasons_ = {}
        for i, n in enumerate(NAMES):
            v, s = float(sol.x[i]), float(np.sqrt(max(cov[i, i], 0.0)))
            s = float(np.hypot(s, ONSET_LAW_FLOOR * v))
            if not np.isfinite(s) or s > self.max_rel_std * v:
                self.reasons_[n] = (f"relative std {s / v:.2g} > {self.max_rel_std:g}: onsets too "
                                    "wide (torque jumps); run a breakaway test")  # fmt: skip
                continue
            self.params_[n], self.std_[n], self.identified_[n] = v, s, True
        return self

"""Output-error estimate of ``epsilon`` from the run-ups of a breakaway test.

After a breakaway the friction falls from ``mu_s`` to ``mu_d`` along the Stribeck
curve as the worms speed up: the run-up's shape (how fast the motion grows in its
first ~0.1 s) is set by ``epsilon``. Equation error cannot see it: the smoothing
window straddles the stick, and closed-loop slow motion stick-slips
(docs/estimators.md). Output error can: for every onset of a breakaway test
(``breakaway.onsets``) the simulator's plant (eq 7 with stiction, backlash and the
current loop) is driven open loop by the logged motor torques from the rest
before it, and its worm angles are compared with the encoders.

Encoders are compared at their count crossings, which are exact: the crossing of
the m-th boundary of a channel lies ``o + (m - 1) q`` past the rest angle (``q``
its count at the link, ``o`` in ``(0, q]`` unknown), and the log sees it within one
sample (std ``T / sqrt(12)``). Free: ``epsilon`` (as its log), ``mu_s`` per worm
(the crossing-fit breakaway estimate is the start, with a weak prior), per event a
leader torque offset (the 12-bit channels' rounding of a constant follower torque
moves each threshold by ~1e-3 N m, i.e. the onset by ~20 ms on a 0.05 N m/s ramp)
and per channel ``o``. The other plant parameters are the least-squares estimate.
The std is the Jacobian's with the residual variance (never below the crossing
noise), plus floors measured over 50 seeds of the calibration set: ``MU_S_FLOOR``
and ``METHOD_BIAS["epsilon"]``. tests/test_runup.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from calib.estimators.breakaway import Onset, onsets
from calib.estimators.fitted import Fitted
from calib.estimators.parameters import BOUNDS, METHOD_BIAS
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import constant
from calib.sim.simulate import simulate

#: N m: the largest per-event leader torque offset (a few ADC counts times the gain)
MAX_OFFSET = 0.01
#: relative std of the weak prior on mu_s around the starting value (the breakaway
#: estimate, 2 to 4 % off): it only keeps the fit in range
PRIOR_REL = 0.10
#: relative std floor of the run-up mu_s: its mean error over 50 seeds of the simulated
#: calibration set (+0.10 / +0.08 %, benchmarks/RESULTS.md), rounded up; the
#: statistical std (0.05 %) alone is 1.7x below the spread
MU_S_FLOOR = 0.001
#: the held (least-squares) parameters the run-up depends on, and the relative std
#: each must have for the fit to condition on it: a 1 % error of mu_d_alpha moves
#: epsilon 4 % and mu_s 1 %, 9 % of C_alpha moves epsilon 6.5 %, 3 % of J_alpha mu_s 0.9 %
CONTEXT_REL = {
    "mu_d_alpha": 0.002,
    "mu_d_beta": 0.002,
    "J_alpha": 0.01,
    "J_beta": 0.01,
    "C_alpha": 0.05,
    "C_beta": 0.05,
}
NAMES = ("mu_s_alpha", "mu_s_beta", "epsilon")
#: the logged motor torque is the current measured over each period (docs/data.md): what
#: acted, so it is applied as is, not through the current loop a second time
RUNUP_SIM = SimConfig(quantize=False, t_current=1e-9)


@dataclass
class _Event:
    onset: Onset
    torques: NDArray[np.float64]  # (n, 2) logged motor torques over the window, N m
    tau_u: float  # mean user torque over the window (hands off: ~0)
    duration: float  # s
    period: float  # s
    #: per channel: crossing times from the window's start (s), the count index of each
    #: (1 = the first boundary past the rest angle) and the channel's name
    crossings: list[tuple[NDArray[np.float64], NDArray[np.int64], str]]


def _channels(run: Run, plant: PlantParams) -> list[tuple[str, float]]:
    d = run.data
    out = [(c, n) for c, n in (("phi_alpha", plant.N), ("phi_beta", plant.N_beta)) if c in d]
    return out


def _events(runs: Sequence[Run], plant: PlantParams, pre_s: float,
            post_s: float) -> list[_Event]:  # fmt: skip
    """The window around each onset, inside its segment, with the encoder crossings."""
    out = []
    for run in runs:
        d = run.data
        t = d["t"].to_numpy()
        chans = _channels(run, plant)
        if not chans:
            continue
        count = _count(run, plant)
        for o in onsets(run, plant):
            k0 = int(np.searchsorted(t, o.t0 - pre_s))
            k1 = int(np.searchsorted(t, o.t0 + post_s))
            seg = next((g for g in run.segments() if g.start <= k0 < g.stop), None)
            if seg is None or k1 > seg.stop or k0 < seg.start:
                continue  # the window would span a gap or run off the log
            w = d.iloc[k0:k1]
            tw = w["t"].to_numpy() - w["t"].to_numpy()[0]
            crossings = []
            for c, n in chans:
                x = o.direction * (w[c].to_numpy() - w[c].to_numpy()[0]) / n
                k = np.flatnonzero(np.diff(x) != 0) + 1
                if k.size < 3 or np.any(np.diff(x[k]) <= 0):
                    crossings = []
                    break  # not a clean run-up in one direction
                # the count index after each change: a fast run-up can cross two
                # boundaries within one sample, so count them, do not number changes
                m = np.rint(x[k] / count).astype(np.int64)
                m -= m[0] - 1
                tc = tw[k] - 0.5 * run.period  # the crossing lies within the last period
                # two channels at the same offset cross together: one carries it all
                if any(prev.size == tc.size and np.allclose(prev, tc) for prev, _, _ in crossings):
                    continue
                crossings.append((tc, m, c))
            if not crossings:
                continue
            tm = np.stack([w["tau_m_alpha"].to_numpy(), w["tau_m_beta"].to_numpy()], axis=1)
            out.append(_Event(o, tm, float(w["tau_u"].mean()), len(w) * run.period,
                              run.period, crossings))  # fmt: skip
    return out


@dataclass
class RunupEstimator(Fitted):
    """``fit(runs, plant)``: ``mu_s`` per worm and ``epsilon`` from breakaway run-ups.

    Args:
        pre_s: rest simulated before each onset, s (the breakaway test rests 1 s).
        post_s: run-up compared after each onset, s (~40 counts at the worn joint).
        max_rel_std: relative std above which epsilon is not identified.
        max_nfev: cap on the optimizer's evaluations (each simulates every event).
    """

    pre_s: float = 0.3
    post_s: float = 0.25
    max_rel_std: float = 0.25
    max_nfev: int = 100

    def fit(self, runs: Sequence[Run], plant: PlantParams,
            held_std: dict[str, float] | None = None) -> RunupEstimator:  # fmt: skip
        """``plant``: the current estimate; its ``mu_s`` (the breakaway estimate) and
        ``epsilon`` are the starting point, the rest is held.

        ``held_std``: std of the held ``CONTEXT_REL`` parameters (the least-squares
        std); their uncertainty enters the covariance as a consider term
        ``S P_c S^T`` (``S`` the sensitivity of the fit to them, by differences).
        """
        self.params_ = {n: float(getattr(plant, n)) for n in NAMES}
        self.std_ = dict.fromkeys(NAMES, float("nan"))
        self.identified_ = dict.fromkeys(NAMES, False)
        events = _events(runs, plant, self.pre_s, self.post_s)
        dirs = {e.onset.direction for e in events}
        self.diagnostics_ = {"events": len(events)}
        if dirs != {-1, 1}:
            why = f"{len(events)} clean run-ups, not in both directions: needs a breakaway test"
            self.reasons_ = dict.fromkeys(NAMES, why)
            return self
        mu_s = np.array([plant.mu_s_alpha, plant.mu_s_beta])
        mu_s_std = PRIOR_REL * mu_s
        q = min(_count(run, plant) for run in runs if _channels(run, plant))
        sol, cov, s2, residuals = self._solve(events, plant, mu_s, mu_s_std, q)
        cov, consider = _consider(sol, cov, plant, residuals, held_std or {})
        n = len(events)
        # statistical std (epsilon is fitted as its log: relative std) and floors
        stat = {
            "epsilon": float(np.exp(sol.x[0]) * np.sqrt(cov[0, 0])),
            "mu_s_alpha": float(np.sqrt(cov[1, 1])),
            "mu_s_beta": float(np.sqrt(cov[2, 2])),
        }
        value = {
            "epsilon": float(np.exp(sol.x[0])),
            "mu_s_alpha": float(sol.x[1]),
            "mu_s_beta": float(sol.x[2]),
        }
        floor = {"epsilon": METHOD_BIAS["epsilon"], "mu_s_alpha": MU_S_FLOOR,
                 "mu_s_beta": MU_S_FLOOR}  # fmt: skip
        self.diagnostics_.update({
            "residual_var": s2, "nfev": int(sol.nfev), "status": int(sol.status),
            "statistical_std": stat,
            "consider_std": consider,
            "torque_offsets_Nm": [float(v) for v in sol.x[3 : 3 + n]],
            "crossings": int(sum(c.size for e in events for c, _, _ in e.crossings)),
        })  # fmt: skip
        self.reasons_ = {}
        for name in NAMES:
            v = value[name]
            std = float(np.hypot(stat[name], floor[name] * v))
            lo, hi = BOUNDS[name]
            if not lo * 1.01 < v < hi * 0.99:
                self.reasons_[name] = f"ran onto its bound {BOUNDS[name]}"
            elif std > self.max_rel_std * v:
                self.reasons_[name] = f"relative std {std / v:.2g} > {self.max_rel_std:g}"
            else:
                self.params_[name], self.std_[name], self.identified_[name] = v, std, True
        return self

    def _solve(self, events: list[_Event], plant: PlantParams, mu_s: NDArray,
               mu_s_std: NDArray, q: float):  # fmt: skip
        n = len(events)
        n_o = sum(len(e.crossings) for e in events)
        cache: dict[tuple, list[NDArray]] = {}

        def run_up(p: PlantParams, i: int, offset: float) -> tuple[NDArray, list[NDArray]]:
            e = events[i]
            key = (i, *p.as_dict().values(), offset)
            if key not in cache:
                tm = e.torques.copy()
                tm[:, 0 if e.onset.direction < 0 else 1] += e.onset.direction * offset
                res = simulate(p, ParameterFile(), constant(e.tau_u), e.duration,
                               RUNUP_SIM, seed=0, open_loop_torques=tm)  # fmt: skip
                tr = res.truth
                cache[key] = [tr["t"].to_numpy() - tr["t"].to_numpy()[0]] + [
                    np.maximum.accumulate(
                        e.onset.direction * (tr[f"{c}_true"].to_numpy() - tr[f"{c}_true"].iloc[0])
                        / (p.N if c == "phi_alpha" else p.N_beta)
                    )
                    for c in ("phi_alpha", "phi_beta")
                ]  # fmt: skip
            t, *travel = cache[key]
            return t, travel

        def residuals(x: NDArray, base: PlantParams) -> NDArray:
            p = base.with_values(epsilon=float(np.exp(x[0])), mu_s_alpha=float(x[1]),
                                 mu_s_beta=float(x[2]))  # fmt: skip
            out = [(x[1:3] - mu_s) / mu_s_std]
            k = 3 + n
            for i, e in enumerate(events):
                t, travel = run_up(p, i, float(x[3 + i]))
                for tc, m, c in e.crossings:
                    d = travel[0 if c == "phi_alpha" else 1]
                    levels = x[k] + q * (m - 1)
                    out.append((tc - np.interp(levels, d, t)) / (e.period / np.sqrt(12.0)))
                    k += 1
            return np.concatenate(out)

        def fun(x: NDArray) -> NDArray:
            return residuals(x, plant)

        eps_lo, eps_hi = BOUNDS["epsilon"]
        x0 = np.r_[np.log(plant.epsilon), mu_s, np.zeros(n), np.full(n_o, 0.5 * q)]
        lo = np.r_[np.log(eps_lo), 0.01, 0.01, np.full(n, -MAX_OFFSET), np.full(n_o, 1e-9 * q)]
        hi = np.r_[np.log(eps_hi), 0.6, 0.6, np.full(n, MAX_OFFSET), np.full(n_o, q)]
        x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
        # the plant steps at 12 kHz: differences wider than its onset resolution
        steps = np.r_[1e-3, 1e-4, 1e-4, np.full(n, 1e-2), np.full(n_o, 1e-3)]
        scale = np.r_[0.1, mu_s_std, np.full(n, 1e-3), np.full(n_o, q)]
        sol = least_squares(fun, x0, bounds=(lo, hi), diff_step=steps, x_scale=scale,
                            max_nfev=self.max_nfev, ftol=1e-6, xtol=1e-6)  # fmt: skip
        dof = max(sol.fun.size - sol.x.size, 1)
        s2 = max(float(sol.fun @ sol.fun) / dof, 1.0)
        jac = sol.jac
        norms = np.linalg.norm(jac, axis=0)
        norms[norms == 0] = 1.0
        cov = np.linalg.pinv((jac / norms).T @ (jac / norms)) / np.outer(norms, norms) * s2
        return sol, cov, s2, residuals


def _consider(sol, cov: NDArray, plant: PlantParams, residuals,
              held_std: dict[str, float]) -> tuple[NDArray, dict[str, float]]:  # fmt: skip
    """Add the held parameters' uncertainty: ``cov + S P_c S^T``, ``S = -(J^T J)^-1 J^T J_c``.

    ``J_c`` by central differences of the residuals at the solution, one std of
    each held parameter either side (the run-ups are smooth in them at that scale).
    Returns the covariance and, per held parameter, its contribution to the std of
    epsilon (relative) for the diagnostics.
    """
    held = [n for n in CONTEXT_REL if held_std.get(n, 0.0) > 0.0]
    if not held:
        return cov, {}
    cols = []
    for n in held:
        h = held_std[n]
        up = residuals(sol.x, plant.with_values(**{n: getattr(plant, n) + h}))
        down = residuals(sol.x, plant.with_values(**{n: getattr(plant, n) - h}))
        cols.append((up - down) / (2.0 * h))
    jac = sol.jac
    norms = np.linalg.norm(jac, axis=0)
    norms[norms == 0] = 1.0
    a_inv = np.linalg.pinv((jac / norms).T @ (jac / norms)) / np.outer(norms, norms)
    parts = -a_inv @ (jac.T @ np.stack(cols, axis=1)) * np.array([held_std[n] for n in held])
    eps_part = {n: float(abs(parts[0, j])) for j, n in enumerate(held)}  # in log(epsilon)
    return cov + parts @ parts.T, eps_part


def _count(run: Run, plant: PlantParams) -> float:
    """One worm-encoder count at the link (rad): the smallest step the log shows."""
    steps = [np.abs(np.diff(run.data[c].to_numpy())) / n for c, n in _channels(run, plant)]
    s = np.concatenate(steps)
    s = s[s > 1e-15]
    return float(np.min(s)) if s.size else np.inf

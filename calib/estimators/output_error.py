"""Short-horizon output-error estimate of the plant (multiple shooting).

``OutputErrorEstimator(...).fit(runs, prior)``, scikit-learn style, as
:class:`~calib.estimators.least_squares.LeastSquaresEstimator`: ``params_``,
``std_``, ``cov_``, ``cov_names_``, ``identified_``, ``reasons_``, ``diagnostics_``.

The plant alone (eq 7 with stiction: the simulator's compiled ``_plant_step``,
no physics retyped here) is driven by the logged motor and user torques over
short windows (``window_s``), each started from the logged state and restarted
at the next one, so that no error accumulates. No model of the rig's controller
is needed: its torques are inputs. Windows start either at rest (no encoder
count for ``rest_s``: speed 0, the breakaway is simulated with ``mu_s``) or
moving, one sample before a count crossing (speed from the Gaussian
differentiator, refined per window as a nuisance parameter).

The simulated worm angles are compared with the encoders at their count
crossings, where a quantized angle is exact (``runup.py``): at the crossing
time the angle is on the count boundary. Each channel's start angle inside its
count is eliminated per window (variable projection, clipped to the count the
encoder showed). The residual weight carries the crossing's timing (one sample),
and the torque channels' noise integrated twice over the window. The covariance
is the Newey-West (HAC) sandwich over a window's residuals (``hac_covariance``):
the residuals of one window share the integrated noise. docs/estimators.md,
"Output error, multiple shooting"; tests/test_output_error.py.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit, parallel_chunksize, prange
from numpy.typing import NDArray
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from calib.estimators.derivatives import differentiate, noise_gain
from calib.estimators.fitted import Fitted
from calib.estimators.least_squares import (
    STRIBECK,
    LeastSquaresEstimator,
    _null_direction,
    hac_covariance,
    robust_noise,
)
from calib.estimators.parameters import BOUNDS, ESTIMATED, MAX_REL_STD
from calib.io.run import Run
from calib.model import mechanics
from calib.model.mechanics import SLOW_SPEED
from calib.model.params import PlantParams
from calib.sim import kernel as kn
from calib.sim.simulate import plant_vector

#: the parameters the output error fits; J_theta and C_theta are ~1 % of the
#: reflected worm terms (docs/estimators.md, "Identifiability") and stay at the prior
FITTED: tuple[str, ...] = (
    "mu_s_alpha",
    "mu_s_beta",
    "mu_d_alpha",
    "mu_d_beta",
    "epsilon",
    "J_alpha",
    "J_beta",
    "C_alpha",
    "C_beta",
)
NOT_IDENTIFIABLE = ("J_theta", "C_theta")

#: relative finite-difference steps (of the value; epsilon of its log). The plant
#: steps at 12 kHz and a breakaway moves by whole steps: differences much finer
#: than that see a rough cost
DIFF_STEP = {
    "mu_s_alpha": 2e-3,
    "mu_s_beta": 2e-3,
    "mu_d_alpha": 2e-4,
    "mu_d_beta": 2e-4,
    "epsilon": 1e-2,
    "J_alpha": 2e-3,
    "J_beta": 2e-3,
    "C_alpha": 1e-2,
    "C_beta": 1e-2,
}


@njit(cache=True, parallel=True)
def _shoot(
    P, nsub, rate, tu, tma, tmb, k0, length, v0, ca0, cb0, offs, out_a, out_b
):  # pragma: no cover
    """Simulate every window from its own start; worm angles (rad) at each sample,
    for each of ``P.shape[0]`` plants at once (the finite-difference Jacobian's).

    Window ``w`` of plant ``m`` starts at sample ``k0[w]`` at link speed ``v0[m, w]``
    (rad/s), the worms on the flanks ``ca0[m, w]``, ``cb0[m, w]`` (+1 leading, -1
    trailing),
    angles 0; the torques of row k are held over the period, ``tau_u`` is
    interpolated between samples. ``out_*[m, offs[w] + j]`` is the worm angle at
    sample ``k0[w] + j``, ``j = 0 .. length[w]``.
    """
    n_w = k0.size
    dt = 1.0 / (rate * nsub)
    for q in prange(P.shape[0] * n_w):  # every (plant, window) is independent
        m = q // n_w
        w = q - m * n_w
        g = P[m, kn.GAMMA]
        sg, cg, tg = np.sin(g), np.cos(g), np.tan(g)
        n_a = P[m, kn.R_TH] / (P[m, kn.R_A] * tg)
        n_b = P[m, kn.R_TH] / (P[m, kn.R_B] * tg)
        gap = P[m, kn.BACKLASH]
        pm = P[m]
        st = np.zeros(8)
        frc = np.zeros(2)
        st[kn.X_THD] = v0[m, w]
        st[kn.X_PAD] = n_a * v0[m, w]
        st[kn.X_PBD] = n_b * v0[m, w]
        st[kn.X_CA] = ca0[m, w]
        st[kn.X_CB] = cb0[m, w]
        o = offs[w]
        for j in range(length[w]):
            out_a[m, o + j] = st[kn.X_PA]
            out_b[m, o + j] = st[kn.X_PB]
            i = k0[w] + j
            for sub in range(nsub):
                u = tu[i] + (sub / nsub) * (tu[i + 1] - tu[i])
                # the contact forces are not read: not computed at rest
                kn._plant_step(
                    st, frc, pm, sg, cg, tg, u, tma[i], tmb[i], dt, n_a, n_b, gap, False, False
                )
        out_a[m, o + length[w]] = st[kn.X_PA]
        out_b[m, o + length[w]] = st[kn.X_PB]


@dataclass
class _Windows:
    """The selected windows over the concatenated runs, and their crossings."""

    chosen: list  # (start, length, speed, speed std, moving, direction)
    flank_a: NDArray[np.float64]  # the worms' flanks at the start (+1 leading, -1 trailing)
    flank_b: NDArray[np.float64]
    k0: NDArray[np.int64]  # first sample (into the concatenated arrays)
    length: NDArray[np.int64]  # samples simulated
    offs: NDArray[np.int64]  # start of each window's trajectory in the output arrays
    v0: NDArray[np.float64]  # differentiator speed at the start, rad/s (0: at rest)
    sigma_v0: NDArray[np.float64]  # its std, rad/s
    moving: NDArray[np.bool_]  # started moving (speed a nuisance) or at rest
    slow: NDArray[np.bool_]  # in the Stribeck region (|speed| < STRIBECK_SPEED)
    # per (window, channel) group of crossings: window, channel (0 alpha, 1 beta),
    # feasible start angle [lo, hi] (rad at the worm, relative to the encoder's start)
    g_window: NDArray[np.int64]
    g_chan: NDArray[np.int64]
    g_lo: NDArray[np.float64]
    g_hi: NDArray[np.float64]
    # per crossing: its group, time in samples from the window start, boundary (rad at
    # the worm, relative to the encoder's start) and the timing std (rad at the worm)
    c_group: NDArray[np.int64]
    c_t: NDArray[np.float64]
    c_level: NDArray[np.float64]
    c_sigma_t: NDArray[np.float64]
    # per group: the encoder's last count (relative), for the end-of-window check
    g_end_lo: NDArray[np.float64]
    tu: NDArray[np.float64]
    tma: NDArray[np.float64]
    tmb: NDArray[np.float64]
    sigma_a: float  # white link acceleration noise per sample from the torques, rad/s^2
    period: float
    res: float  # worm encoder count, rad at the worm
    ratio: tuple[float, float]  # N_alpha, N_beta


#: a window whose mean squared residual at the first fit exceeds this many times the
#: median is dropped (3x the typical rms: the plant cannot follow it)
OUTLIER = 9.0

#: relative systematic floor added in quadrature to the std: the error left on the
#: simulated steady-sliding operation logs (docs/estimators.md) beyond the HAC std,
#: which sees the local curvature of a cost that has long, curved, flat valleys
#: (mu_d with the dampings, mu_s with epsilon), rounded up. Two logs, not a sweep
OE_FLOOR = {
    "mu_s_alpha": 0.01,
    "mu_s_beta": 0.01,
    "mu_d_alpha": 0.001,
    "mu_d_beta": 0.001,
    "epsilon": 0.10,
    "J_alpha": 0.003,
    "J_beta": 0.003,
    "C_alpha": 0.15,
    "C_beta": 0.15,
}

#: crossing residual variance (in units of the noise model's) above which the plant
#: does not follow the windows at the fit and nothing is reported as identified:
#: ~0.4 on steady sliding, 150 on the stick-slip log (flank changes, measured)
MAX_RESIDUAL_VAR = 4.0

#: evaluations of the first, short fit after which outlying windows are dropped
REJECT_NFEV = 6

#: evaluations of a fit of the moving windows' start speeds alone, at the start plant,
#: before the plant's parameters move. The differentiator's speeds put the start's
#: cost at ~1e5 (a slow window's speed can be 4x off); from there the first short fit
#: could find no step in its 6 evaluations, and its dropped windows were the ones
#: with bad start speeds: on a drift log the fit then failed (crossing residual
#: variance 11.6) from a start 0.02 % away from one that converged. The speeds alone
#: bring the cost to ~480 in 10 (docs/estimators.md, "Output error, multiple shooting")
SPEED_NFEV = 10

#: link speed (rad/s) below which friction is on the Stribeck curve (docs/model.md)
STRIBECK_SPEED = SLOW_SPEED


def _monotone(x: NDArray[np.float64]) -> int:
    """+1 / -1 if every change of ``x`` has that sign, 0 if none or both."""
    d = np.sign(np.diff(x))
    d = d[d != 0]
    if d.size == 0 or not (np.all(d > 0) or np.all(d < 0)):
        return 0
    return int(d[0])


@dataclass
class OutputErrorEstimator(Fitted):
    """Multiple-shooting output-error fit of the plant (module docstring).

    Args:
        window_s: simulated horizon per window, s. 0.25 s: long enough that 1 % of
            ``mu_d`` moves the end of a window by ~3 counts and a breakaway's run-up
            (friction falling to ``mu_d`` over ~0.1 s) is inside it; short enough
            that the torque noise integrated twice stays below half a count.
        rest_s: no count change for this long before a window's start: at rest.
        pre_rest_s: rest simulated before the first crossing of a breakaway window.
        max_windows: budget of windows (speed): rest-start windows first, then the
            slow moving ones, then fast ones, each spread evenly over the log (150:
            the 10-minute benchmark's; 100 windows with 10 substeps left mu_d 0.4 %
            and the dampings 70 to 90 % off there).
        max_crossings: crossings kept per channel and window (evenly thinned: a fast
            window crosses hundreds, which share the window's integrated noise).
        min_speed: link speed (rad/s) a moving window must have at its start.
        sigma_s: width of the Gaussian differentiator for the start speed, s.
        max_rel_std: relative std above which a parameter is not identified.
        max_rel_std_of: stricter per-parameter limits, judged after the fit and the
            prior check (default ``parameters.MAX_REL_STD``: the dampings' 5 %;
            ``_per_parameter_limits``).
        prior_check: refit once with the estimate as the prior (what the next nightly
            run on the same logs does: its windows, weights and start follow the
            prior) and add each shift to the std (``_prior_check``).
        frozen: parameters kept at the prior from the start.
        max_nfev: cap on the optimizer's evaluations (40: the mismatch matrix's fits
            mostly stop at their tolerance after 18 to 27; at 15 one stick-slip log
            stopped with epsilon -26 %, which converged to -5 %).
        substeps: plant steps per sample (20: the simulator's 12 kHz at 600 Hz; 10
            halves the time; with 100 windows it moved mu_d by -0.2 to -0.9 % and the
            dampings by +70 to +130 % along their valley on the 10-minute log).
    """

    window_s: float = 0.25
    rest_s: float = 0.1
    pre_rest_s: float = 0.1
    max_windows: int = 150
    max_crossings: int = 16
    min_speed: float = 3e-4
    sigma_s: float = 0.03
    max_rel_std: float = 0.25
    max_rel_std_of: dict[str, float] = field(default_factory=lambda: dict(MAX_REL_STD))
    prior_check: bool = True
    frozen: tuple[str, ...] = ()
    max_nfev: int = 40
    substeps: int = 20
    verbose: int = 0

    cov_: NDArray[np.float64] | None = field(init=False, repr=False, compare=False)
    cov_names_: list[str] = field(init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ data
    def _windows(self, runs: Sequence[Run], prior: PlantParams) -> _Windows | None:
        tus, tmas, tmbs, eas, ebs = [], [], [], [], []
        starts: list[tuple[int, int, float, float, bool]] = []
        su, sm = [], []
        res_all, period = [], None
        base = 0
        for run in runs:
            d = run.data
            if not {"phi_alpha", "phi_beta", "tau_m_alpha", "tau_m_beta"} <= set(d.columns):
                continue
            dt = run.period
            period = dt if period is None else period
            n = len(d)
            tus.append(d["tau_u"].to_numpy())
            tmas.append(d["tau_m_alpha"].to_numpy())
            tmbs.append(d["tau_m_beta"].to_numpy())
            su.append(max(robust_noise(tus[-1]), 1e-4))
            sm.append(max(robust_noise(tmas[-1]), robust_noise(tmbs[-1]), 1e-5))
            ea, eb = d["phi_alpha"].to_numpy(), d["phi_beta"].to_numpy()
            eas.append(ea)
            ebs.append(eb)
            steps = np.abs(np.diff(np.r_[ea, eb]))
            res_all.append(float(np.min(steps[steps > 1e-15])) if np.any(steps > 1e-15) else 0.0)
            kin = differentiate(run, prior, self.sigma_s)
            sig_v = kin.resolution / np.sqrt(12.0) * noise_gain(self.sigma_s / dt, 1) / dt
            changed = np.r_[False, (np.diff(ea) != 0) | (np.diff(eb) != 0)]
            length = round(self.window_s / dt)
            pre_n = round(self.pre_rest_s / dt)
            rest_n = round(self.rest_s / dt) if np.isfinite(self.rest_s) else n  # inf: none
            for seg in run.segments():
                a, b = seg.start, seg.stop
                ch = np.flatnonzero(changed[a:b]) + a
                if ch.size < 2:
                    continue
                # at rest: the first change after rest_s without one; window starts pre_n
                # samples before it (still at rest)
                gaps = np.diff(ch)
                for k in ch[1:][gaps > rest_n + pre_n]:
                    s0 = int(k - pre_n)
                    if s0 + length + 1 <= b:
                        starts.append((base + s0, length, 0.0, 0.0, False))
                # moving: a grid of window starts, each moved to one sample before the
                # next crossing, so that one channel's angle is pinned at once
                for g in range(a, b - length - 1, length):
                    j = int(np.searchsorted(ch, g + 1))
                    if j >= ch.size or ch[j] - g > length // 4:
                        continue
                    s0 = int(ch[j] - 1)
                    v = kin.theta_dot[s0]
                    if s0 + length + 1 > b or not kin.valid[s0] or abs(v) < self.min_speed:
                        continue
                    starts.append((base + s0, length, float(v), float(sig_v), True))
            base += n
        if not starts:
            return None
        res = float(np.min(res_all))
        tu, tma, tmb = np.concatenate(tus), np.concatenate(tmas), np.concatenate(tmbs)
        ea_all, eb_all = np.concatenate(eas), np.concatenate(ebs)
        chosen = self._budget(starts, ea_all, eb_all)
        self._context = (
            ea_all,
            eb_all,
            tu,
            tma,
            tmb,
            prior,
            res,
            float(np.median(su)),
            float(np.median(sm)),
            float(period),
        )
        return self._crossings(chosen, *self._context)

    def _budget(self, starts: list, ea: NDArray, eb: NDArray) -> list:
        """Non-overlapping windows in one direction, within ``max_windows``.

        Rest starts (breakaways: ``mu_s``) first, then the slow moving windows
        (the Stribeck curve: ``mu_s``, ``epsilon``), then the fast ones, each class
        thinned evenly over the log.
        """
        ok = []
        for s in starts:
            s0, n = s[0], s[1]
            da, db = _monotone(ea[s0 : s0 + n + 1]), _monotone(eb[s0 : s0 + n + 1])
            if da == 0 or da != db or (s[4] and np.sign(s[2]) != da):
                continue  # no motion, a reversal, or the worms and the speed disagree
            ok.append((*s, da, 1.0, 1.0))
        rest = [s for s in ok if not s[4]]
        slow = [s for s in ok if s[4] and abs(s[2]) < STRIBECK_SPEED]
        fast = [s for s in ok if s[4] and abs(s[2]) >= STRIBECK_SPEED]
        chosen: list = []
        taken = np.zeros(ea.size, dtype=bool)
        left = self.max_windows
        for group in (rest, slow, fast):
            share = left if group is fast else min(len(group), left // 2 if group is rest else left)
            picks = group
            if len(group) > share:
                picks = [
                    group[i] for i in np.linspace(0, len(group) - 1, share).round().astype(int)
                ]
            for s in picks:
                if left <= 0 or taken[s[0] : s[0] + s[1] + 1].any():
                    continue
                taken[s[0] : s[0] + s[1] + 1] = True
                chosen.append(s)
                left -= 1
        chosen.sort(key=lambda s: s[0])
        return chosen

    def _crossings(self, chosen, ea, eb, tu, tma, tmb, prior, res, s_u, s_m, period):
        """Crossings of each channel in each window (module docstring)."""
        k0 = np.array([s[0] for s in chosen], dtype=np.int64)
        length = np.array([s[1] for s in chosen], dtype=np.int64)
        offs = np.r_[0, np.cumsum(length + 1)[:-1]].astype(np.int64)
        g_w, g_c, g_lo, g_hi, g_end = [], [], [], [], []
        c_g, c_t, c_l, c_s = [], [], [], []
        for w, s in enumerate(chosen):
            s0, n, v = s[0], s[1], s[2]
            for c, e in enumerate((ea, eb)):
                x = e[s0 : s0 + n + 1] - e[s0]
                j = np.flatnonzero(np.diff(x) != 0) + 1
                grp = len(g_w)
                g_w.append(w)
                g_c.append(c)
                g_lo.append(0.0)
                g_hi.append(res)  # the angle is somewhere in the count it showed
                g_end.append(float(x[-1]))
                if j.size > self.max_crossings:
                    j = j[np.linspace(0, j.size - 1, self.max_crossings).round().astype(int)]
                up = x[j] > x[j - 1]
                # the first boundary crossed in the period: above the old count going up,
                # the old count's floor going down
                level = np.where(up, x[j - 1] + res, x[j - 1])
                # crossing within the period: uniform, std T/sqrt(12), times the speed
                # (the run-up's measured ratio of a count to the interval between counts)
                gaps = np.diff(np.r_[0, j])
                speed = np.maximum(res / np.maximum(gaps, 1), abs(v) * prior.N * period)
                c_g.extend([grp] * j.size)
                c_t.extend((j - 0.5).tolist())
                c_l.extend(level.tolist())
                c_s.extend((np.asarray(speed) / np.sqrt(12.0)).tolist())
        # white link acceleration noise from the torque channels through eq (7)
        da, db = mechanics.deltas_of(prior, 0.01, 1.0)
        k_a = prior.r_theta / (da * prior.r_alpha)
        k_b = prior.r_theta / (db * prior.r_beta)
        j_t = abs(float(mechanics.J_T_of(prior, 0.01, 1.0)))
        sigma_a = float(np.sqrt(s_u**2 + (k_a * s_m) ** 2 + (k_b * s_m) ** 2) / j_t)
        return _Windows(
            chosen,
            np.array([s[6] for s in chosen]),
            np.array([s[7] for s in chosen]),
            k0,
            length,
            offs,
            np.array([s[2] for s in chosen]),
            np.array([s[3] for s in chosen]),
            np.array([s[4] for s in chosen]),
            np.array([abs(s[2]) < STRIBECK_SPEED for s in chosen]),
            np.array(g_w, dtype=np.int64),
            np.array(g_c, dtype=np.int64),
            np.array(g_lo),
            np.array(g_hi),
            np.array(c_g, dtype=np.int64),
            np.array(c_t),
            np.array(c_l),
            np.array(c_s),
            np.array(g_end),
            np.ascontiguousarray(tu),
            np.ascontiguousarray(tma),
            np.ascontiguousarray(tmb),
            sigma_a,
            period,
            res,
            (prior.N, prior.N_beta),
        )

    # ------------------------------------------------------------------ model
    def _residual_fn(self, win: _Windows, prior: PlantParams, free: list[str], base: PlantParams):
        """``fun(x)``: weighted residuals; ``x`` = free parameters (scaled) then the
        moving windows' start speeds (as a factor on the differentiator's)."""
        T = win.period
        nsub = self.substeps
        rate = 1.0 / T
        mov = np.flatnonzero(win.moving)  # windows whose start speed is a nuisance
        n_c = np.asarray(win.ratio)
        chan = win.g_chan[win.c_group]
        wind = win.g_window[win.c_group]
        pos = win.offs[wind] + win.c_t
        i0 = np.floor(pos).astype(np.int64)
        i1 = np.minimum(i0 + 1, int(win.offs[-1] + win.length[-1]))
        frac = pos - i0
        # integrated torque noise (rad at the worm) at each crossing and window end
        t_c = win.c_t * T
        proc = n_c[chan] ** 2 * win.sigma_a**2 * T * t_c**3 / 3.0
        sigma = np.sqrt(win.c_sigma_t**2 + proc + (0.01 * win.res) ** 2)
        w = 1.0 / sigma**2
        n_g = win.g_window.size
        t_end = win.length[win.g_window] * T
        end_idx = win.offs[win.g_window] + win.length[win.g_window]
        sigma_end = np.sqrt(
            win.res**2 / 12.0 + n_c[win.g_chan] ** 2 * win.sigma_a**2 * T * t_end**3 / 3
        )
        # the start speed's prior: loose (the speed itself). Slow sliding under
        # velocity feedback oscillates within a count (0.0005 to 0.009 rad/s in
        # 20 ms, measured), which the 30 ms Gaussian averages: its speed was 4x the
        # true one at some starts, and a window from it ran 30 counts ahead. Fixed
        # at the differentiator's value (its error in the weights) the crossing
        # residual variance was 20 instead of 0.4 at the fit
        v_sig = np.maximum(win.sigma_v0[mov], np.abs(win.v0[mov]))
        wsum = np.bincount(win.c_group, weights=w, minlength=n_g)
        total = int(win.offs[-1] + win.length[-1] + 1)
        n_free = len(free)

        def fun_many(xs: NDArray[np.float64], flanks: tuple | None = None) -> NDArray[np.float64]:
            """Residuals (rows) at each row of ``xs``, simulated in one parallel call;
            ``flanks``: the start flanks (alpha, beta) per row and window, else the
            windows'."""
            xs = np.atleast_2d(xs)
            m = xs.shape[0]
            if flanks is None:
                flanks = (np.repeat(win.flank_a[None, :], m, axis=0),
                          np.repeat(win.flank_b[None, :], m, axis=0))  # fmt: skip
            P = np.array([plant_vector(self._plant(base, free, x[:n_free], prior)) for x in xs])
            v0 = np.repeat(win.v0[None, :], m, axis=0)
            v0[:, mov] = win.v0[mov] * xs[:, n_free:]
            out_a, out_b = np.zeros((m, total)), np.zeros((m, total))
            with parallel_chunksize(4):  # dynamic: a thread the machine slows holds up none
                _shoot(
                    P,
                    nsub,
                    rate,
                    win.tu,
                    win.tma,
                    win.tmb,
                    win.k0,
                    win.length,
                    v0,
                    np.ascontiguousarray(flanks[0], dtype=np.float64),
                    np.ascontiguousarray(flanks[1], dtype=np.float64),
                    win.offs,
                    out_a,
                    out_b,
                )
            return np.array([post(x, a, b) for x, a, b in zip(xs, out_a, out_b, strict=True)])

        def post(x: NDArray, out_a: NDArray, out_b: NDArray) -> NDArray[np.float64]:
            y = (
                np.where(chan == 0, out_a[i0], out_b[i0]) * (1.0 - frac)
                + np.where(chan == 0, out_a[i1], out_b[i1]) * frac
            )
            # each channel's start angle inside its count: weighted mean, clipped (VP)
            num = np.bincount(win.c_group, weights=w * (win.c_level - y), minlength=n_g)
            o = np.where(wsum > 0, num / np.where(wsum > 0, wsum, 1.0), 0.5 * (win.g_lo + win.g_hi))
            o = np.clip(o, win.g_lo, win.g_hi)
            r_c = (o[win.c_group] + y - win.c_level) / sigma
            # the window's end: the angle inside the count the encoder shows then
            z = o + np.where(win.g_chan == 0, out_a[end_idx], out_b[end_idx])
            r_e = (z - np.clip(z, win.g_end_lo, win.g_end_lo + win.res)) / sigma_end
            r_v = (x[n_free:] - 1.0) * np.abs(win.v0[mov]) / v_sig
            return np.concatenate([r_c, r_e, r_v])

        def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
            return fun_many(x)[0]

        fun.many = fun_many  # type: ignore[attr-defined]

        # the window of each row, for the Jacobian's structure and the HAC ordering
        rows_w = np.concatenate([wind, win.g_window, mov])
        return fun, rows_w, mov

    @staticmethod
    def _plant(
        base: PlantParams, free: list[str], x: NDArray[np.float64], prior: PlantParams
    ) -> PlantParams:
        """Scaled free vector -> plant: values over the prior's, epsilon as its log."""
        values = {}
        for n, v in zip(free, x, strict=True):
            ref = float(getattr(prior, n))
            values[n] = ref * float(np.exp(v)) if n == "epsilon" else ref * float(v)
        return base.with_values(**values)

    # ------------------------------------------------------------------ fit
    def fit(
        self, runs: Sequence[Run], prior: PlantParams, reference: Any = None
    ) -> OutputErrorEstimator:
        """Estimate from ``runs`` starting at (and falling back to) ``prior``.

        ``reference``: another estimate (an estimator with ``params_``, ``std_``,
        ``identified_``, or the dict of ``api.estimate``), e.g. least squares; the
        differences in combined std go to ``diagnostics_["cross_check"]``.
        """
        with threadpool_limits(limits=1, user_api="blas"):
            if reference is None:  # a quick equation-error fit: the start only
                reference = LeastSquaresEstimator(
                    quantization_check=False,
                    timing_check=False,
                    filter_check=False,
                    cross_validate=False,
                    method_bias=False,
                ).fit(runs, prior)
                quick = True
            else:
                quick = False
            self._fit(runs, prior, _start(reference, prior))
            if not quick:
                # at the fit's own std: does it sit where least squares does (the gate
                # of ls+oe)? The prior check's widening would hide a wrong valley
                # (stick-slip seeds 5 and 11 passed the gate with it)
                self.diagnostics_["cross_check"] = cross_check(reference, self)
            if self.prior_check and any(self.identified_[n] for n in FITTED):
                self._prior_check(runs, prior, reference)
            self._per_parameter_limits(prior)
        return self

    def _prior_check(self, runs: Sequence[Run], prior: PlantParams, reference: Any) -> None:
        """Refit with the estimate as the prior; each shift is added to the std.

        The windows' noise weights (the reflected inertia depends on the friction),
        the scaling of the parameters and the start of ``mu_s`` follow the prior, and
        the cost has long valleys (``mu_s``-``epsilon``, ``mu_d``-dampings). A fit
        that is not a fixed point of itself is uncertain by the step, so the step is
        added to its std, and a parameter whose std that takes beyond
        ``max_rel_std`` is not identified (the Stribeck curve goes whole, as in the
        fit). The refit is close to what the next nightly run on the same logs does
        (its prior holds this fill; its ``mu_d``, ``J`` and ``C`` are least squares').
        On the matrix's ``mu_s/mu_d`` x0.85 seed 2, where the Stribeck curve is 2 %
        high, ``epsilon`` moved by more than its value, and the curve is refused
        (docs/estimators.md, "Output error, multiple shooting"). One refit, with the
        estimate's own values as the prior; the refit has no check of its own.
        """
        own = {n: self.params_[n] for n in FITTED if self.identified_[n]}
        again = dataclasses.replace(self, prior_check=False, max_rel_std_of={}, verbose=0)
        again.fit(runs, prior.with_values(**own), reference=reference)
        shift, lost = {}, []
        for n in own:
            if not again.identified_[n]:
                lost.append(n)
                continue
            shift[n] = float(again.params_[n] - own[n])
            self.std_[n] = float(np.hypot(self.std_[n], shift[n]))
        if self.cov_ is not None:
            for k, n in enumerate(self.cov_names_):
                self.cov_[k, k] += shift.get(n, 0.0) ** 2
        # the fit's rule on the widened std: beyond max_rel_std, not identified, and the
        # Stribeck curve goes whole (mu_s was fitted with that epsilon, not the prior's)
        wide = {n: self.std_[n] / abs(self.params_[n]) for n in shift}
        wide = {n: rel for n, rel in wide.items() if not rel <= self.max_rel_std}
        for n, rel in wide.items():
            step = shift[n] / abs(self.params_[n])
            self.reasons_[n] = (f"relative std {rel:.2g} > {self.max_rel_std:g} with the prior "
                                f"check (refitted from its own result it moved {step:+.1%}): "
                                "not pinned down")  # fmt: skip
        self.diagnostics_["prior_check"] = {
            "shift": shift,
            "not_identified_by_refit": lost,
            "not_identified_by_the_check": self._drop(set(wide), prior),
        }

    def _drop(self, names: set[str], prior: PlantParams) -> list[str]:
        """Leave ``names`` (their reasons written) at the prior, out of the covariance.

        The Stribeck curve goes whole (``mu_s`` was fitted with that ``epsilon``). The
        others keep the joint fit's values and std: their marginal does not depend on
        whether the file takes these. Returns what was dropped, sorted.
        """
        drop = set(names)
        first = min((n for n in names if n in STRIBECK), default=None)
        for n in sorted(STRIBECK - drop) if first else []:
            if self.identified_.get(n):
                drop.add(n)
                self.reasons_[n] = _left_with(first)
        for n in drop:
            self.params_[n], self.std_[n] = float(getattr(prior, n)), float("nan")
            self.identified_[n] = False
        if drop and self.cov_ is not None:
            keep = [k for k, n in enumerate(self.cov_names_) if n not in drop]
            self.cov_ = self.cov_[np.ix_(keep, keep)] if keep else None
            self.cov_names_ = [self.cov_names_[k] for k in keep] if keep else []
        return sorted(drop)

    def _per_parameter_limits(self, prior: PlantParams) -> None:
        """The stricter limits of ``max_rel_std_of`` (least squares' ``MAX_REL_STD``).

        A damping needs 5 %, or it would replace the file's with noise
        (``parameters.MAX_REL_STD``); the output error's dampings carry a 15 % floor
        (``OE_FLOOR``), so ``oe`` leaves them at the prior, as ``ls+oe`` always did.
        Judged after the fit: the fit keeps them free, so the others are unchanged.
        """
        over = {}
        for n, limit in self.max_rel_std_of.items():
            v = self.params_.get(n, 0.0)
            if self.identified_.get(n) and v and not self.std_[n] / abs(v) <= limit:
                over[n] = self.std_[n] / abs(v)
                self.reasons_[n] = (f"relative std {over[n]:.2g} > {limit:g}, the limit of "
                                    f"{n}: not known well enough to replace the file's "
                                    "value")  # fmt: skip
        self.diagnostics_["not_identified_by_their_limit"] = self._drop(set(over), prior)

    def _fit(self, runs: Sequence[Run], prior: PlantParams, start: PlantParams) -> None:
        self.params_ = {n: float(getattr(prior, n)) for n in ESTIMATED}
        self.std_ = dict.fromkeys(ESTIMATED, float("nan"))
        self.identified_ = dict.fromkeys(ESTIMATED, False)
        self.cov_, self.cov_names_ = None, []
        self.reasons_ = {
            n: "not identifiable from motion (~1 % of the reflected worm terms)"
            for n in NOT_IDENTIFIABLE
        }
        self.reasons_.update({n: "frozen by the caller" for n in self.frozen if n in FITTED})
        win = self._windows(runs, prior)
        if win is None:
            for n in FITTED:
                self.reasons_.setdefault(
                    n,
                    "no usable window (needs both worm encoders and "
                    "both motor torques, and motion)",
                )
            self.diagnostics_ = {"windows": 0}
            return
        frozen = set(self.frozen)
        estimate = start
        x_prev: dict[str, float] = {}
        rejected = 0
        speeds: dict[int, float] = {}
        win = self._pick_flanks(win, prior, estimate, speeds)
        # the start speeds first (``SPEED_NFEV``), then the windows' flanks at them
        if SPEED_NFEV and win.moving.any():
            sol, _, _, mov = self._solve(win, prior, estimate, [], {}, speeds, SPEED_NFEV,
                                         need_cov=False)  # fmt: skip
            speeds.update(zip(win.k0[mov].tolist(), sol.x.tolist(), strict=True))
            win = self._pick_flanks(win, prior, estimate, speeds)
        for _round in range(len(FITTED) + 1):
            free = [n for n in FITTED if n not in frozen]
            if not free:
                break
            # the first round is short: only to find the windows the plant cannot follow
            nfev = REJECT_NFEV if _round == 0 else self.max_nfev
            sol, cov, rows_w, mov = self._solve(
                win, prior, estimate, free, x_prev, speeds, nfev, need_cov=_round > 0
            )
            estimate = self._plant(estimate, free, sol.x[: len(free)], prior)
            x_prev = dict(zip(free, sol.x[: len(free)], strict=True))
            speeds.update(zip(win.k0[mov].tolist(), sol.x[len(free) :].tolist(), strict=True))
            if _round == 0:
                # windows the plant cannot follow even at the fit (a breakaway at the
                # hold-to-leader switch, where the current's shape within the period
                # decides the onset) would pull the rest: drop them once, refit
                ms = np.bincount(rows_w, weights=sol.fun**2) / np.bincount(rows_w)
                keep = ms <= OUTLIER * np.median(ms)
                rejected = int((~keep).sum())
                win = self._crossings(
                    [c for c, k in zip(win.chosen, keep, strict=True) if k], *self._context
                )
                win = self._pick_flanks(win, prior, estimate, speeds)
                continue
            std = self._std(estimate, free, sol.x, cov)
            jac = sol.jac[:, : len(free)]
            jac = jac.toarray() if hasattr(jac, "toarray") else np.asarray(jac)
            worst = _null_direction(jac, free, free, np.asarray(sol.x[: len(free)]))
            for n in [] if worst else free:
                v = getattr(estimate, n)
                lo, hi = BOUNDS[n]
                if not lo + 1e-3 * (hi - lo) < v < hi - 1e-3 * (hi - lo):
                    worst = (n, np.inf, f"ran onto its bound {BOUNDS[n]}")
                    break
                rel = std[n] / abs(v)
                if not np.isfinite(rel) or rel > self.max_rel_std:
                    if worst is None or rel > worst[1]:
                        worst = (n, rel, f"relative std {rel:.2g} > {self.max_rel_std:g}")
            if worst is None:
                break
            n, _, why = worst
            frozen.add(n)
            self.reasons_[n] = f"{why}: the windows do not pin it down"
            estimate = estimate.with_values(**{n: getattr(prior, n)})
            x_prev.pop(n, None)
            # as least squares: the rest of the Stribeck curve goes with it. Fitted on
            # a stale prior mu_s, epsilon only absorbs that prior's error (windows
            # without slow motion: 0.12x the truth at a 10 % std)
            for other in sorted(STRIBECK - {n} - frozen) if n in STRIBECK else []:
                frozen.add(other)
                self.reasons_[other] = _left_with(n)
                estimate = estimate.with_values(**{other: getattr(prior, other)})
                x_prev.pop(other, None)
            free = []
        if free:
            self._store(estimate, free, std, cov, sol, win, mov)
            self.diagnostics_["windows_rejected"] = rejected
            var = self.diagnostics_["residual_var_crossings"]
            if var is not None and var > MAX_RESIDUAL_VAR:
                why = (
                    f"the plant does not follow the windows (crossing residual variance "
                    f"{var:.3g} > {MAX_RESIDUAL_VAR:g}): not trusted"
                )
                for n in free:
                    self.params_[n], self.std_[n] = float(getattr(prior, n)), float("nan")
                    self.identified_[n], self.reasons_[n] = False, why
                self.cov_, self.cov_names_ = None, []
        else:
            self.diagnostics_ = {"windows": int(win.k0.size)}

    def _pick_flanks(
        self, win: _Windows, prior: PlantParams, est: PlantParams, speeds: Mapping[int, float]
    ) -> _Windows:
        """Each window's starting flanks: the combination the encoders follow best.

        With a rigid mesh a worm on its trailing flank stays there until that
        flank's force turns (the kernel's contact logic), and at rest, or while
        both forces are positive either way, the log cannot tell: in stick-slip
        the follower lifts on ~40 % of the samples (measured), and a window
        started on the wrong flank ran 50 counts behind at the true plant.
        """
        fun, rows_w, mov = self._residual_fn(win, prior, [], est)
        xv = np.array([speeds.get(int(win.k0[w]), 1.0) for w in mov])
        combos = ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0))
        n_w = win.k0.size
        fa = np.array([np.full(n_w, a) for a, _ in combos])
        fb = np.array([np.full(n_w, b) for _, b in combos])
        fs = fun.many(np.repeat(xv[None, :], len(combos), axis=0), (fa, fb))  # at once
        costs = [np.bincount(rows_w, weights=f**2, minlength=n_w) for f in fs]
        best = np.argmin(np.array(costs), axis=0)
        win.flank_a[:] = [combos[k][0] for k in best]
        win.flank_b[:] = [combos[k][1] for k in best]
        win.chosen = [(*c[:6], win.flank_a[w], win.flank_b[w]) for w, c in enumerate(win.chosen)]
        return win

    def _solve(
        self,
        win: _Windows,
        prior: PlantParams,
        start: PlantParams,
        free: list[str],
        x_prev: Mapping[str, float],
        speeds: dict[int, float],
        max_nfev: int,
        need_cov: bool = True,
    ):
        """One least-squares fit; ``need_cov`` False (the rejection round): no
        covariance, and no Jacobian after the last evaluation (nothing reads it)."""
        fun, rows_w, mov = self._residual_fn(
            win,
            prior,
            free,
            prior.with_values(**{n: getattr(start, n) for n in FITTED if n not in free}),
        )
        x0, lo, hi, steps = [], [], [], []
        for n in free:
            ref = float(getattr(prior, n))
            b_lo, b_hi = BOUNDS[n]
            if n == "epsilon":
                x0.append(x_prev.get(n, float(np.log(start.epsilon / ref))))
                lo.append(np.log(b_lo / ref))
                hi.append(np.log(b_hi / ref))
            else:
                x0.append(x_prev.get(n, float(getattr(start, n)) / ref))
                lo.append(b_lo / ref)
                hi.append(b_hi / ref)
            steps.append(DIFF_STEP[n])
        m = mov.size
        x0 = np.r_[x0, [speeds.get(int(win.k0[w]), 1.0) for w in mov]]
        lo = np.r_[lo, np.zeros(m)]
        hi = np.r_[hi, np.full(m, 5.0)]
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        steps = np.r_[steps, np.full(m, 1e-3)]
        n_free = len(free)
        col = np.full(win.k0.size, -1)
        col[mov] = np.arange(m)
        r_idx = np.flatnonzero(col[rows_w] >= 0)
        c_idx = n_free + col[rows_w[r_idx]]
        last: dict[str, Any] = {"calls": 0}

        def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
            last["x"], last["f"] = x.copy(), fun(x)
            last["calls"] += 1
            return last["f"]

        def jac(x: NDArray[np.float64]) -> NDArray[np.float64]:
            """Forward differences: one simulation per plant parameter, one for every
            start speed at once (each touches only its own window's rows)."""
            f0 = last["f"] if "x" in last and np.array_equal(last["x"], x) else fun(x)
            out = np.zeros((f0.size, x.size))
            if not need_cov and last["calls"] >= max_nfev:
                return out  # the optimizer stops here (trf evaluates it all the same)
            xs, hs = [], []
            for k in range(n_free):
                h = steps[k] * max(1.0, abs(x[k]))
                h = h if x[k] + h <= hi[k] else -h
                xp = x.copy()
                xp[k] += h
                xs.append(xp)
                hs.append(h)
            if m:
                h = np.where(x[n_free:] + steps[n_free:] <= hi[n_free:], 1.0, -1.0) * steps[n_free:]
                xp = x.copy()
                xp[n_free:] += h
                xs.append(xp)
            if not xs:
                return out
            fs = fun.many(np.array(xs))  # every perturbed plant in one parallel call
            for k in range(n_free):
                out[:, k] = (fs[k] - f0) / hs[k]
            if m:
                d = fs[n_free] - f0
                out[r_idx, c_idx] = d[r_idx] / h[c_idx - n_free]
            return out

        sol = least_squares(
            f,
            x0,
            jac=jac,
            bounds=(lo, hi),
            max_nfev=max_nfev,
            ftol=1e-8,
            xtol=1e-8,
            method="trf",
            tr_solver="exact",
            verbose=self.verbose,
        )
        if not need_cov:
            return sol, None, rows_w, mov
        # HAC: rows in time order (windows sorted), lags over one window's residuals
        order = np.argsort(rows_w, kind="stable")
        jac = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
        lags = int(np.max(np.bincount(rows_w)))
        cov_full = hac_covariance(jac[order], sol.fun[order], lags)
        return sol, cov_full[:n_free, :n_free], rows_w, mov

    @staticmethod
    def _std(est: PlantParams, free: list[str], x: NDArray, cov: NDArray) -> dict[str, float]:
        """Std in plant units: ``value = prior x`` (epsilon: ``prior exp(x)``)."""
        out = {}
        for k, n in enumerate(free):
            sd = float(np.sqrt(max(cov[k, k], 0.0)))
            v = float(getattr(est, n))
            stat = v * sd if n == "epsilon" else v / x[k] * sd if x[k] else np.inf
            out[n] = float(np.hypot(stat, OE_FLOOR[n] * v))
        return out

    def _store(
        self,
        est: PlantParams,
        free: list[str],
        std: dict[str, float],
        cov: NDArray | None,
        sol,
        win: _Windows,
        mov: NDArray,
    ) -> None:
        for n in free:
            self.params_[n] = float(getattr(est, n))
            self.std_[n] = std[n]
            self.identified_[n] = True
            self.reasons_.pop(n, None)
        if cov is not None and free:
            x = sol.x[: len(free)]
            scale = np.array(
                [
                    float(getattr(est, n)) if n == "epsilon" else float(getattr(est, n)) / x[k]
                    for k, n in enumerate(free)
                ]
            )
            floor = np.array([OE_FLOOR[n] * float(getattr(est, n)) for n in free])
            self.cov_ = cov * np.outer(scale, scale) + np.diag(floor**2)
            self.cov_names_ = list(free)
        n_c = int(win.c_group.size)
        r = sol.fun
        self.diagnostics_ = {
            "windows": int(win.k0.size),
            "windows_at_rest": int((~win.moving).sum()),
            "windows_slow": int((win.moving & win.slow).sum()),
            "window_s": self.window_s,
            "crossings": n_c,
            "residual_var_crossings": float(np.mean(r[:n_c] ** 2)) if n_c else None,
            "start_speed_factor": {
                "median": float(np.median(sol.x[len(free) :])) if mov.size else None,
                "spread": float(np.std(sol.x[len(free) :])) if mov.size else None,
            },
            "optimizer": {
                "status": int(sol.status),
                "nfev": int(sol.nfev),
                "cost": float(sol.cost),
            },
        }


def _left_with(name: str) -> str:
    """Why a Stribeck parameter is left at the prior when ``name`` is (both rules)."""
    return f"left at the prior with {name} (the windows do not resolve the Stribeck region)"


def _start(reference: Any, prior: PlantParams) -> PlantParams:
    """Where the fit starts: the reference's identified values, else the prior's; a
    ``mu_s`` it did not identify keeps the prior's ratio to ``mu_d``.

    From the prior (``mu_d`` 20 % off on a worn joint) the sims stick or run away
    and the trust region wandered into a wrong valley (``mu_d`` -2 %, dampings
    x3, at a cost above the truth's); least squares puts ``mu_d`` within 0.3 %.
    """
    params, _, identified = _as_result(reference)
    values = {n: float(params[n]) for n in FITTED if identified.get(n)}
    p = prior.with_values(**values)
    for worm in ("alpha", "beta"):
        if not identified.get(f"mu_s_{worm}"):
            ratio = getattr(prior, f"mu_s_{worm}") / getattr(prior, f"mu_d_{worm}")
            p = p.with_values(**{f"mu_s_{worm}": ratio * getattr(p, f"mu_d_{worm}")})
    return p


def _as_result(r: Any) -> tuple[Mapping[str, float], Mapping[str, Any], Mapping[str, bool]]:
    if isinstance(r, Mapping):
        return r["params"], r["std"], r["identified"]
    return r.params_, r.std_, r.identified_


#: the parameters least squares pins down on every log it fits (``mu_d``, the worm
#: inertias: rms z 0.1 to 1.35 in every cell of the mismatch matrix). An output error
#: that differs from it on one of them by more than ``AGREE_Z`` combined std has not
#: followed the windows (a wrong valley, or stick-slip its plant does not follow),
#: and its Stribeck curve is not trusted either (docs/estimators.md, "Using the
#: estimators"; benchmarks/RESULTS.md, "Output error where least squares refuses")
AGREE_ON: tuple[str, ...] = ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta")
AGREE_Z = 3.0


def disagreement(cross: Mapping[str, Mapping[str, float]]) -> tuple[str, float] | None:
    """The ``AGREE_ON`` parameter on which ``cross`` (:func:`cross_check`) differs
    most, with its z, if beyond ``AGREE_Z``; None: the two agree."""
    off = {n: float(c["z"]) for n, c in cross.items() if n in AGREE_ON}
    off = {n: z for n, z in off.items() if abs(z) > AGREE_Z}
    if not off:
        return None
    worst = max(off, key=lambda n: abs(off[n]))
    return worst, off[worst]


def cross_check(reference: Any, oe: Any) -> dict[str, dict[str, float]]:
    """Per parameter both identify: ``z = (oe - reference) / sqrt(std_r^2 + std_oe^2)``.

    ``reference`` and ``oe``: estimators (``params_``, ``std_``, ``identified_``) or
    ``api.estimate`` dicts. Equation and output error use the same log but weigh
    it differently (smoothed torque balance against crossing times), so ``|z|``
    above ~3 says one of them is biased (stick-slip, timing) rather than noisy.
    """
    pr, sr, ir = _as_result(reference)
    po, so, io = _as_result(oe)
    out = {}
    for n in ESTIMATED:
        if not (ir.get(n) and io.get(n)) or not sr.get(n) or not so.get(n):
            continue
        comb = float(np.hypot(sr[n], so[n]))
        out[n] = {
            "difference": float(po[n] - pr[n]),
            "combined_std": comb,
            "z": float((po[n] - pr[n]) / comb),
        }
    return out

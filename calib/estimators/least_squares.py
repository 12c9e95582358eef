"""Least-squares estimate of friction, inertia and damping from eq (7)'s equation error.

``LeastSquaresEstimator(...).fit(runs, prior)``, scikit-learn style: results in
``params_``, ``std_``, ``cov_``, ``identified_``, ``reasons_``, ``diagnostics_``.

Per run: link speed and acceleration from a zero-phase Gaussian differentiator
of the finest angle channel (the torques through the same filter), per segment;
the samples in case I (moving, away from stops, both flanks loaded under the
current estimate) enter a bounded ``scipy.optimize.least_squares`` fit, each
residual divided by its predicted standard deviation (sensor noise propagated
through eq (7)). The covariance is the HAC sandwich of the filtered residuals,
plus the systematic parts the estimator measures by refitting: encoder
quantization (``_quantization_bias``), the channels' relative timing
(``_timing_bias``) and the method's floor (``METHOD_BIAS``). A parameter whose
relative standard deviation exceeds ``max_rel_std``, or that lies in a near-null
direction of the Jacobian, is marked not identified, frozen at its prior value,
and the fit is repeated without it (docs/estimators.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from calib.estimators.derivatives import TRUNCATE, differentiate, filt, noise_gain
from calib.estimators.diagnostics import (
    autocorrelation,
    band_99,
    cross_correlation,
    fit_percent,
)
from calib.estimators.equation import Ripple, Samples, contact_ok, terms
from calib.estimators.fitted import Fitted
from calib.estimators.parameters import BOUNDS, ESTIMATED, EXCESS_OVER, MAX_REL_STD, METHOD_BIAS
from calib.estimators.parameters import prior_std as default_prior_std
from calib.estimators.quantization import coarsen
from calib.estimators.sliding import WINDOW_S, stick_slip
from calib.io.run import Run
from calib.model.mechanics import SLOW_SPEED, STRIBECK_SPEED
from calib.model.params import ParameterFile, PlantParams

ACF_LAGS = 25  # lags (in used samples) of the residual correlation diagnostics

#: the timing check's shift of the angle derivatives against the torques, in samples:
#: half a period (0.83 ms at 600 Hz), the difference between docs/data.md's "held" and
#: "sampled" torque conventions, the scale of what a rig's logging leaves ambiguous
TIMING_SHIFT = 0.5
#: the filter check's width, in multiples of ``sigma_s`` (``_filter_bias``)
FILTER_FACTOR = 2.0

#: the Stribeck curve's parameters: seen only in slow motion
STRIBECK = {"mu_s_alpha", "mu_s_beta", "epsilon"}

#: bounds of a parameter fitted as its excess over another (``EXCESS_OVER``: mu_s - mu_d)
EXCESS_BOUNDS = (0.0, 0.3)
#: how far the ripple's filter must average a channel's counts away: at
#: ``2 pi width / T = RESOLVE`` a count every T s is attenuated to 1 % (``ripple_width``)
RESOLVE = 3.0

#: parameters of the beta worm, absent on a single-worm rig
BETA = ("mu_s_beta", "mu_d_beta", "J_beta", "C_beta")


def robust_noise(x: NDArray[np.float64]) -> float:
    """White-noise std of a slowly varying signal: MAD of second differences / sqrt(6)."""
    d2 = np.diff(x, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


@dataclass
class _Prepared:
    samples: Samples
    sigma_u: float
    sigma_m: float
    sigma_v: float
    sigma_a: float
    run_index: NDArray[np.int64]
    t: NDArray[np.float64]

    def take(self, mask: NDArray[np.bool_]) -> _Prepared:
        return _Prepared(self.samples.take(mask), self.sigma_u, self.sigma_m, self.sigma_v,
                         self.sigma_a, self.run_index[mask], self.t[mask])  # fmt: skip


#: the public name of the prepared samples (:func:`prepare_samples`)
Prepared = _Prepared


def flank_lost(run: Run, plant: PlantParams, counts: float = 3.0) -> NDArray[np.bool_] | None:
    """Samples where the two worms do not ride together on the wheel (dual worm).

    In case I both worms follow the wheel, so ``phi_alpha/N - phi_beta/N`` keeps
    its case-I value (the median over the run); a lifted flank moves it by up to
    the backlash. ``counts`` worm-encoder counts of tolerance (at the link).
    """
    d = run.data
    if "phi_alpha" not in d or "phi_beta" not in d:
        return None
    diff = d["phi_alpha"].to_numpy() / plant.N - d["phi_beta"].to_numpy() / plant.N_beta
    steps = np.abs(np.diff(d["phi_alpha"].to_numpy()))
    res = float(np.min(steps[steps > 0])) / plant.N if np.any(steps > 0) else 0.0
    return np.abs(diff - np.median(diff)) > counts * res


def _mid(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Values half a sample later: the mean of samples k and k + 1 (last one NaN)."""
    out = np.full_like(x, np.nan)
    out[:-1] = 0.5 * (x[:-1] + x[1:])
    return out


def _later(x: NDArray[np.float64], f: float) -> NDArray[np.float64]:
    """Values ``f`` samples later (|f| < 1), linear interpolation; smooth signals only."""
    out = np.full_like(x, np.nan)
    if f >= 0:
        out[:-1] = x[:-1] + f * (x[1:] - x[:-1])
    else:
        out[1:] = x[1:] + f * (x[1:] - x[:-1])
    return out


def _dilate(mask: NDArray[np.bool_], n: int) -> NDArray[np.bool_]:
    if n <= 0:
        return mask
    k = np.ones(2 * n + 1)
    return np.convolve(mask.astype(float), k, mode="same") > 0


@dataclass
class LeastSquaresEstimator(Fitted):
    """Bounded nonlinear least squares on eq (7) (see module docstring).

    Args:
        sigma_s: width of the Gaussian filter, s (docs/estimators.md).
        max_samples_per_run: thin a long run's samples evenly to at most this many
            (a 10-minute log has ~45 000 after ``decimate``; its independent
            information is ~T / (2.5 sigma_s) = 8000 samples, so 12 000 lose little).
        decimate: use every n-th sample (the filtered residuals are correlated
            over the filter's width anyway; the covariance accounts for the rest).
        min_speed: link speed (rad/s) below which a sample is not used (0.001 rad/s
            is 0.48 mm/s of worm speed, where the Stribeck excess is still 62 % of
            ``mu_s - mu_d`` with Table 1's epsilon; slower, the encoders count too
            seldom to judge the sliding steady).
        stop_guard_s: samples within this time of a stop are not used (the
            smoothing window would straddle the stick).
        max_rel_std: relative std above which a parameter is not identified (a
            parameter in ``max_rel_std_of`` uses the smaller of the two).
        max_rel_std_of: per-parameter limits (default ``parameters.MAX_REL_STD``).
        stribeck_speed: link speed (rad/s) above which friction is mu_d to 0.5 %
            of ``mu_s - mu_d`` (5.3 epsilon cos(gamma) of worm speed, Table 1).
        frozen: parameters kept at their prior from the start.
        cross_validate: also fit on the first 70 % of the samples and report the
            fit % on the rest (``diagnostics_["cross_validation"]``).
        quantization_check: refit with the encoders at twice their count, correct
            the estimate for the quantization bias and add its systematic std
            (calib/estimators/quantization.py).
        timing_check: refit with the angle derivatives ``TIMING_SHIFT`` of a period
            later than the torques and add the shift to the std (``_timing_bias``).
        filter_check: refit with the filter ``FILTER_FACTOR`` times wider and add the
            shift to the std (``_filter_bias``).
        method_bias: add the method's bias measured on simulated logs
            (``parameters.METHOD_BIAS``) to the std, as a systematic floor.
        timing_shift: samples by which the angle derivatives are moved later (the
            timing check's first refit; 0 otherwise).
        torque_shift: samples by which the motor torques alone are moved later (its
            second refit; 0 otherwise).
        ripple_sigma_s: width (s) of the filter that resolves the speed's ripple
            within the main filter's window, whose effect on the curved friction is
            then modelled (``equation.expected_residual``); None: the narrowest that
            averages the channel's counts away at ``min_speed`` (``ripple_width``);
            0: not modelled.
        max_ripple: a sample whose speed spreads by more than this fraction of its
            value within the window is stick-slip setting in: where the ripple is
            modelled it, and the slow samples of its ``WINDOW_S`` window, are not used
            (in place of the worm encoders' check, ``sliding.stick_slip``).
        ripple_cap_s: the main filter width against which ``ripple_width`` judges
            whether a ripple can be seen (None: ``sigma_s``; the filter check's wider
            refit keeps the shipped fit's, so that it changes the filter alone).
    """

    sigma_s: float = 0.03
    decimate: int = 8
    max_samples_per_run: int = 12000
    min_speed: float = 0.001
    stop_guard_s: float = 0.1
    max_rel_std: float = 0.25
    max_rel_std_of: dict[str, float] = field(default_factory=lambda: dict(MAX_REL_STD))
    stribeck_speed: float = STRIBECK_SPEED
    frozen: tuple[str, ...] = ()
    cross_validate: bool = True
    quantization_check: bool = True
    timing_check: bool = True
    filter_check: bool = True
    method_bias: bool = True
    timing_shift: float = 0.0
    torque_shift: float = 0.0
    noise_bias: bool = True
    ripple_sigma_s: float | None = None
    max_ripple: float = 0.5
    ripple_cap_s: float | None = None

    cov_: NDArray[np.float64] | None = field(init=False, repr=False, compare=False)
    cov_names_: list[str] = field(init=False, repr=False, compare=False)
    prior_: PlantParams | None = field(init=False, repr=False, compare=False)
    prior_std_: dict[str, float] = field(init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ data
    def _prepare(self, runs: Sequence[Run], prior: PlantParams) -> _Prepared:
        parts: list[Samples] = []
        idx, ts = [], []
        su, sm, sv, sa = [], [], [], []
        thin: list[float] = []
        dropped: list[float] = []
        sources: list[str] = []  # per run, the position channel used (derivatives)
        unsteady_dropped: list[float] = []  # per run, share of the usable samples the
        # ripple's stick-slip judgement dropped (0 where no ripple is modelled)
        modelled: list[float] = []  # per run, share of the kept samples with a ripple
        widths: list[float] = []  # per run, s: the ripple's filter (0: not modelled)
        slow_time = np.zeros(2)  # s of usable slow sliding moving + and moving -
        for i, run in enumerate(runs):
            d = run.data
            kin = differentiate(run, prior, self.sigma_s)
            sources.append(kin.source)
            single = "tau_m_beta" not in d
            tmb = np.zeros(len(d)) if single else d["tau_m_beta"].to_numpy()
            dt = run.period
            sig = self.sigma_s / dt
            # noise: the channels' white noise (or quantization) through the filters
            g0 = noise_gain(sig, 0)
            q = kin.resolution / np.sqrt(12.0)
            su.append(max(robust_noise(d["tau_u"].to_numpy()), 1e-4) * g0)
            sm.append(max(robust_noise(d["tau_m_alpha"].to_numpy()), 1e-5) * g0)
            sv.append(q * noise_gain(sig, 1) / dt)
            sa.append(q * noise_gain(sig, 2) / dt**2)

            def f0(v, run=run):
                return filt(run, v, self.sigma_s)

            tu_f, thd, thdd = f0(d["tau_u"].to_numpy()), kin.theta_dot, kin.theta_ddot
            if run.metadata.get("torque_timing", "held") == "held":
                # docs/data.md: row k's motor torques act over [t_k, t_k + 1/f_s); angles and
                # tau_u are sampled at t_k. Put everything at the middle of the period:
                # half a period of skew is a phase lag that J_T turns into a damping
                # error of J_T w^2 T/2 (docs/estimators.md)
                tu_f, thd, thdd = _mid(tu_f), _mid(thd), _mid(thdd)
            tma_f, tmb_f = f0(d["tau_m_alpha"].to_numpy()), f0(tmb)
            ripple, unsteady = None, np.zeros(len(d), dtype=bool)
            width = self.ripple_width(run, kin.pattern)  # the counts it must average away
            widths.append(width)
            if width > 0.0:
                ripple, unsteady = self._ripple(run, kin, f0, width,
                                                (d["tau_m_alpha"].to_numpy(), tmb),
                                                (tma_f, tmb_f))  # fmt: skip
            if self.timing_shift:  # the timing check's refits (_timing_bias)
                thd, thdd = _later(thd, self.timing_shift), _later(thdd, self.timing_shift)
            if self.torque_shift:
                tma_f, tmb_f = _later(tma_f, self.torque_shift), _later(tmb_f, self.torque_shift)
            x = Samples(tu_f, tma_f, tmb_f, thd, thdd, single, ripple)
            n = int(2 * TRUNCATE * sig) | 1
            slow = ~kin.valid | (np.abs(np.nan_to_num(kin.theta_dot)) < self.min_speed)
            guard = round(self.stop_guard_s / dt)
            ok = ~_dilate(slow, guard)
            # one direction over the whole smoothing window
            sgn = np.sign(np.nan_to_num(kin.theta_dot))
            ok &= ~_dilate(np.r_[False, np.diff(sgn) != 0], n // 2)
            lost = flank_lost(run, prior)
            if lost is not None:  # a worm off its leading flank: not case I
                ok &= ~_dilate(lost, n // 2)
            # stick-slip windows (and slow ones too sparse to judge) bias the smoothed
            # balance: drop their slow samples, and only those. A window of fast motion
            # is flagged across a reversal, where the counts turn back, and is fine
            # (calib/estimators/sliding.py; docs/estimators.md, "Stick-slip per window")
            slow_v = np.abs(np.nan_to_num(kin.theta_dot)) < self.stribeck_speed
            before = int(ok.sum())
            if ripple is None:  # the worm encoders' count crossings judge each window
                check = stick_slip(run, prior.N, prior.N_beta)
                flagged = check.stick_slip
                ok &= ~_dilate((check.stick_slip | check.unjudged) & slow_v, n // 2)
            else:
                # the finer channel judges them: a spread of more than ``max_ripple`` of
                # the speed is not a ripple on steady sliding but stick-slip setting in,
                # which no expansion describes; its window's slow samples go with it
                # (docs/estimators.md, "Speed ripple")
                flagged = _dilate(unsteady, round(WINDOW_S / dt / 2))
                ok &= ~(flagged & slow_v) & ~unsteady
            lost_share = 1.0 - int(ok.sum()) / before if before else 0.0
            unsteady_dropped.append(lost_share if ripple is not None else 0.0)
            dropped.append(float(np.mean(flagged[slow_v & kin.valid]))
                           if np.any(slow_v & kin.valid) else 0.0)  # fmt: skip
            ok &= np.arange(ok.size) % self.decimate == 0
            n_ok = int(ok.sum())
            cap = self.max_samples_per_run
            if cap and n_ok > cap:  # thin evenly: the information is in ~T/(2.5 sigma_s)
                keep = np.flatnonzero(ok)[np.linspace(0, n_ok - 1, cap).round().astype(int)]
                ok = np.zeros_like(ok)
                ok[keep] = True
                thin.append(n_ok / cap)
            else:
                thin.append(1.0)
            parts.append(x.take(ok))
            rippled = ripple.sd[ok] > 0.0 if ripple is not None else np.zeros(0, dtype=bool)
            modelled.append(float(np.mean(rippled)) if rippled.size else 0.0)
            v_ok = np.nan_to_num(thd[ok])
            per_sample = dt * self.decimate * thin[-1]
            slow_time += per_sample * np.array(
                [
                    np.sum((v_ok > 0) & (v_ok < SLOW_SPEED)),
                    np.sum((v_ok < 0) & (v_ok > -SLOW_SPEED)),
                ]
            )
            idx.append(np.full(int(ok.sum()), i))
            ts.append(d["t"].to_numpy()[ok])
        if len({p.single for p in parts}) > 1:
            raise ValueError("cannot fit single-worm and dual-worm runs together")
        ripple = None  # a run without one joins a pool with one at zero spread
        if any(p.ripple is not None for p in parts):
            flat = [p.ripple or Ripple(*(np.zeros(len(p)),) * 3) for p in parts]
            ripple = Ripple(*(np.concatenate([getattr(r, f) for r in flat])
                              for f in ("sd", "cov_m_alpha", "cov_m_beta")))  # fmt: skip
        cat = Samples(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                        ("tau_u", "tau_m_alpha", "tau_m_beta", "theta_dot", "theta_ddot")),
                      single=parts[0].single, ripple=ripple)  # fmt: skip
        self._thin = float(np.max(thin))  # extra spacing of the kept samples (HAC lags)
        self._period = float(min(r.period for r in runs))  # s, for the HAC lags
        self._stick_slip = dropped  # per run: fraction of slow samples in stick-slip
        self._sources = sources
        self._ripple_share = (widths, unsteady_dropped, modelled)
        self._slow_time = (float(slow_time[0]), float(slow_time[1]))
        return _Prepared(cat, float(np.median(su)), float(np.median(sm)), float(np.max(sv)),
                         float(np.max(sa)), np.concatenate(idx), np.concatenate(ts))  # fmt: skip

    def ripple_width(self, run: Run, pattern: float) -> float:
        """Width (s) of the filter that resolves the speed's ripple; 0: none does.

        ``pattern``: the channel's count q, ``derivatives.pattern_count`` (rad).

        A channel counting every ``T`` s carries a ripple at 1/T that a Gaussian of
        width s attenuates by ``exp(-(2 pi s / T)^2 / 2)``: at ``s = 3 q / (2 pi v)``
        (q one count, ``T = q / v``) that is 1 % at speed v. The narrowest such filter
        at ``min_speed`` (at least one period) lets the controller's ripple through
        and not the counts; wider than half the main filter, there is no ripple left
        to see, and none is modelled (docs/estimators.md, "Speed ripple").
        """
        if self.ripple_sigma_s is not None:
            return self.ripple_sigma_s
        width = max(run.period, RESOLVE * pattern / (2.0 * np.pi * self.min_speed))
        return width if width <= 0.5 * self._ripple_cap else 0.0

    @property
    def _ripple_cap(self) -> float:
        """s: the main filter width ``ripple_width`` is judged against (``ripple_cap_s``)."""
        return self.sigma_s if self.ripple_cap_s is None else self.ripple_cap_s

    def _ripple(self, run: Run, kin, f0, width: float, tau_m: tuple,
                tau_m_f: tuple) -> tuple[Ripple, NDArray[np.bool_]]:  # fmt: skip
        """The speed's spread within the filter's window, where friction curves.

        From the same channel differentiated with a ``width`` filter
        (``ripple_width``); a sample slower than ``RESOLVE q / (2 pi width)`` keeps
        none, as there the counts would pass for ripple. Past the Stribeck region
        friction is flat and the spread changes nothing. Also returns the samples
        whose spread exceeds ``max_ripple`` of their speed (stick-slip setting in).
        ``kin``: the channel's main-filter kinematics (its ``pattern``, rad, is the
        count q); ``tau_m``: both motor torques (N m); ``tau_m_f``: the same through
        ``f0``.
        """
        v = np.nan_to_num(filt(run, kin.position, width, 1))
        vbar = f0(v)
        var = np.clip(f0(v * v) - vbar**2, 0.0, None)
        cov_a = f0(v * tau_m[0]) - vbar * tau_m_f[0]
        cov_b = f0(v * tau_m[1]) - vbar * tau_m_f[1]
        speed = np.abs(np.nan_to_num(kin.theta_dot))
        resolved = speed >= RESOLVE * kin.pattern / (2.0 * np.pi * width)
        sd = np.where(resolved, np.nan_to_num(np.sqrt(var)), 0.0)
        sd[speed - sd >= self.stribeck_speed] = 0.0
        unsteady = sd > self.max_ripple * speed
        sd = np.minimum(sd, self.max_ripple * speed)  # v - sd keeps the direction
        if run.metadata.get("torque_timing", "held") == "held":  # as theta_dot (_prepare)
            sd, cov_a, cov_b = np.nan_to_num(_mid(sd)), _mid(cov_a), _mid(cov_b)
        return Ripple(sd, np.nan_to_num(cov_a), np.nan_to_num(cov_b)), unsteady

    # ------------------------------------------------------------------ model
    @staticmethod
    def _plant(prior: PlantParams, names: list[str], x: NDArray[np.float64]) -> PlantParams:
        """Free vector -> plant. An ``EXCESS_OVER`` parameter (mu_s) is carried as its
        excess over the other (mu_s - mu_d >= 0)."""
        v = dict(zip(names, x, strict=True))
        values = {n: float(val) for n, val in v.items() if n not in EXCESS_OVER}
        base = prior.with_values(**values)
        for n, over in EXCESS_OVER.items():
            if n in v:
                values[n] = getattr(base, over) + float(v[n])
        return prior.with_values(**values)

    def _sigma(self, p: PlantParams, prep: _Prepared, tt: dict[str, NDArray]) -> NDArray:
        return residual_sigma(prep, tt)

    # ------------------------------------------------------------------ fit
    def fit(self, runs: Sequence[Run], prior: PlantParams,
            prior_std: dict[str, float] | None = None) -> LeastSquaresEstimator:  # fmt: skip
        """Estimate from ``runs`` starting at (and falling back to) ``prior``.

        ``prior_std``: std of the prior's values (plant keys, SI; default
        ``parameters.prior_std`` of the prior alone). The parameters left frozen
        carry it into the others' covariance (``_consider``).
        """
        self.prior_std_ = prior_std or default_prior_std(ParameterFile(plant=prior))
        # small dense problems (12 000 x 10): BLAS threads only contend; on a loaded
        # 2-core machine two threads took 22-51 s, one 2 s (benchmarks/RESULTS.md)
        with threadpool_limits(limits=1, user_api="blas"):
            return self._fit(runs, prior)

    def _fit(self, runs: Sequence[Run], prior: PlantParams) -> LeastSquaresEstimator:
        self.prior_ = prior
        prep, frozen = self._fit_core(runs, prior, set(self.frozen))
        # what the data pin down, before the systematic checks below widen it
        self.diagnostics_["std_before_checks"] = dict(self.std_)
        # s of usable slow steady sliding moving + and moving - (``_slow_note``)
        self.diagnostics_["slow_sliding_s"] = list(self._slow_time)
        self.diagnostics_["stick_slip"] = {
            "window_s": WINDOW_S,
            "slow_fraction_dropped": [float(x) for x in self._stick_slip],
        }
        if self.quantization_check:
            self._quantization_bias(runs, prior, frozen)
        if self.timing_check:
            self._timing_bias(runs, prior, frozen)
        if self.filter_check:
            self._filter_bias(runs, prior, frozen)
        if self.method_bias:
            self._method_bias()
        if self.cross_validate:
            self.diagnostics_["cross_validation"] = self._cross_validate(prep, prior, frozen)
        return self

    def _method_bias(self) -> None:
        """Add the method's measured bias (``METHOD_BIAS``) to the std, in quadrature."""
        floors = {}
        for n in ESTIMATED:
            if self.identified_[n]:
                floors[n] = METHOD_BIAS[n] * abs(self.params_[n])
                self.std_[n] = float(np.hypot(self.std_[n], floors[n]))
        if self.cov_ is not None:
            for k, n in enumerate(self.cov_names_):
                if n in floors:
                    self.cov_[k, k] += floors[n] ** 2
        self.diagnostics_["method_bias_std"] = floors

    def _fit_core(self, runs: Sequence[Run], prior: PlantParams,
                  frozen: set[str]) -> tuple[_Prepared, set[str]]:  # fmt: skip
        prep = self._prepare(runs, prior)
        self.reasons_ = {n: "frozen by the caller" for n in frozen}
        if prep.samples.single:
            for n in BETA:
                frozen.add(n)
                self.reasons_[n] = "single-worm rig: no beta worm"
        estimate = prior
        if frozen & STRIBECK:  # a Stribeck curve from the prior: fast samples only (below)
            for n in STRIBECK - frozen:
                self.reasons_[n] = "left at the prior with the rest of the Stribeck curve"
            frozen |= STRIBECK
            prep = prep.take(np.abs(prep.samples.theta_dot) >= self.stribeck_speed)
        for _round in range(len(ESTIMATED) + 1):  # until nothing more is frozen
            free = [n for n in ESTIMATED if n not in frozen]
            if not free or len(prep.samples) <= len(free):
                return self._nothing(prior, frozen, prep)
            result = self._solve(estimate, prior, free, prep)
            estimate, cov, names, mask, resid_var, sol = result
            cov, consider = self._consider(estimate, prior, names, frozen, prep, mask, sol, cov)
            if self.noise_bias:
                cov = self._regressor_noise(estimate, prior, names, prep, mask, sol, cov)
            std = self._std(estimate, cov, names)
            # (name, inf, reason) or None
            worst = _null_direction(sol.jac, names, free, np.asarray(sol.x))
            for n in [] if worst else free:
                value = getattr(estimate, n)
                lo, hi = BOUNDS[n]
                if n in EXCESS_OVER:  # carried as mu_s - mu_d in EXCESS_BOUNDS
                    lo, hi = EXCESS_BOUNDS
                    value = value - getattr(estimate, EXCESS_OVER[n])
                tol = 1e-4 * (hi - lo)  # trf stays strictly inside: "on" = within 1e-4
                at_bound = value <= lo + tol or value >= hi - tol
                if at_bound:  # the Jacobian's std means nothing on a bound
                    worst = (n, np.inf, f"ran onto its bound {BOUNDS[n]}")
                    break
                rel = std[n] / abs(value) if value != 0 else np.inf
                limit = min(self.max_rel_std, self.max_rel_std_of.get(n, np.inf))
                if not np.isfinite(rel) or rel > limit:
                    if worst is None or rel / limit > worst[1]:
                        worst = (n, rel / limit, f"relative std {rel:.2g} > {limit:g}")
            if worst is None:
                break
            n, _rel, why = worst
            frozen.add(n)
            hint = ""
            if n in STRIBECK:
                hint = (" (needs steady sliding below 0.006 rad/s in both directions, or a "
                        f"breakaway test{self._slow_note()}{self._stick_slip_note()})")  # fmt: skip
            self.reasons_[n] = f"{why}: the data do not pin it down{hint}"
            estimate = estimate.with_values(**{n: getattr(prior, n)})
            if n in STRIBECK and prep.samples.theta_dot.size:
                # the Stribeck excess now rests on a prior: keep only samples where it
                # is below 0.5 % of mu_s - mu_d, so a wrong prior cannot leak into
                # epsilon or the dampings
                for other in sorted(STRIBECK - {n}):  # a set: fixed order for the reasons
                    if other not in frozen:
                        frozen.add(other)
                        self.reasons_[other] = (
                            f"left at the prior with {n} (the Stribeck region is not "
                            f"resolved{self._stick_slip_note()})"
                        )
                        estimate = estimate.with_values(**{other: getattr(prior, other)})
                prep = prep.take(np.abs(prep.samples.theta_dot) >= self.stribeck_speed)
        self._store(estimate, prior, cov, names, std, frozen, prep, mask, resid_var, sol)
        self.diagnostics_["consider"] = consider
        if self.noise_bias:
            self.diagnostics_["regressor_noise"] = dict(self._noise_pull)
        return prep, frozen

    def _consider(self, est: PlantParams, prior: PlantParams, names: list[str], frozen: set[str],
                  prep: _Prepared, mask: NDArray[np.bool_], sol, cov: NDArray):  # fmt: skip
        """Add the frozen parameters' prior uncertainty: ``P = P_stat + S P_c S^T``.

        ``S = -(J^T J)^-1 J^T J_c`` is the sensitivity of the fitted vector to the
        frozen values (``J_c`` by central differences of the weighted residual at
        the solution, one per frozen parameter, step 1e-3 of its prior std), ``P_c``
        the diagonal of their prior variances (``prior_std_``). A stale frozen
        value shifts the fit by ``S d``: without this term more data would shrink
        the std of a biased estimate (docs/estimators.md, "Consider covariance").
        Returns the covariance and, per fitted parameter, its statistical and
        consider std and the frozen parameter that dominates the latter.
        """
        x = prep.samples.take(mask)
        sigma = self._sigma(est, prep, terms(est, x))
        held = [n for n in ESTIMATED if n in frozen and self.prior_std_.get(n, 0.0) > 0.0]
        jc = []
        for n in held:
            h = 1e-3 * self.prior_std_[n]
            r = []
            for sgn in (1.0, -1.0):
                base = prior.with_values(**{n: getattr(est, n) + sgn * h})
                r.append(terms(self._plant(base, names, np.asarray(sol.x)), x)["residual"])
            jc.append((r[0] - r[1]) / (2.0 * h) / sigma)
        stat = self._std(est, cov, names)
        if not held:
            return cov, {}
        s_mat = -np.linalg.pinv(sol.jac.T @ sol.jac) @ (sol.jac.T @ np.stack(jc, axis=1))
        sd = np.array([self.prior_std_[n] for n in held])
        parts = s_mat * sd  # column j: the shift of the fit per 1 std of held[j]
        total = cov + parts @ parts.T
        full = self._std(est, total, names)
        # per plant key: the std each frozen parameter alone contributes (rank-one parts)
        each = [self._std(est, np.outer(parts[:, j], parts[:, j]), names) for j in range(len(held))]
        consider = {}
        for n in full:
            j = int(np.argmax([e[n] for e in each]))
            consider[n] = {"std_statistical": stat[n], "std": full[n],
                           "dominant": held[j], "dominant_std": each[j][n]}  # fmt: skip
        return total, consider

    def _regressor_noise(self, est: PlantParams, prior: PlantParams, names: list[str],
                         prep: _Prepared, mask: NDArray[np.bool_], sol,
                         cov: NDArray) -> NDArray:  # fmt: skip
        """Add the attenuation that noise in the regressors causes (errors in variables).

        The filtered acceleration, speed and motor torques carry noise (``sigma_a``,
        ``sigma_v``, ``sigma_m``) that enters the residual multiplied by the
        parameters: its predicted variance ``v_i(x)`` (``residual_sigma``) grows with
        ``|J_T|``, ``|C_T|``, ``|k|``. So ``E[r_i(x)^2] = (model error)^2 + v_i(x)``
        and least squares is pulled towards the parameters that shrink ``v_i``. To
        first order the pull is ``b = -(J^T J)^-1 beta``, ``beta_j = sum_i
        (d v_i / d x_j) / (2 sigma_i^2)`` (docs/estimators.md, "Noise in the
        regressors"). Its size rests on the white-noise model of the encoders'
        counts, an upper bound for a steady count sequence, so it is not subtracted:
        it is added to the covariance as one fully correlated systematic part
        (``b b^T``). Per parameter: ``diagnostics_["regressor_noise"]``.
        """
        x = prep.samples.take(mask)
        xs = np.asarray(sol.x, dtype=float)
        sigma = self._sigma(est, prep, terms(est, x))
        w = 0.5 / sigma**2
        beta = np.empty(xs.size)
        for j in range(xs.size):  # central differences of the predicted variance
            h = 1e-4 * max(abs(xs[j]), 1e-6)
            v = []
            for sgn in (1.0, -1.0):
                xx = xs.copy()
                xx[j] += sgn * h
                v.append(residual_sigma(prep, terms(self._plant(prior, names, xx), x)) ** 2)
            beta[j] = float(w @ (v[0] - v[1])) / (2.0 * h)
        b = -np.linalg.pinv(sol.jac.T @ sol.jac) @ beta
        self._noise_pull = dict(zip(names, b.tolist(), strict=True))
        return cov + np.outer(b, b)

    def _slow_note(self) -> str:
        """'; slow steady sliding used: X s moving +, Y s moving -' (the usable samples).

        The two worms' Stribeck excesses enter eq (7) with weights that depend on the
        direction of motion, so slow sliding one way alone cannot separate them
        (docs/estimators.md, "mu_s, epsilon not identified on some seeds").
        """
        plus, minus = self._slow_time
        return f"; slow steady sliding used: {plus:.1f} s moving +, {minus:.1f} s moving -"

    def _stick_slip_note(self) -> str:
        """'; slow motion stick-slipped in X % ...' when stick-slip windows were dropped."""
        worst = max(self._stick_slip, default=0.0)
        if worst <= 0.0:
            return ""
        return (f"; slow motion stick-slipped in up to {100 * worst:.0f} % of its windows, "
                "which were dropped")  # fmt: skip

    def _quantization_bias(self, runs: Sequence[Run], prior: PlantParams,
                           frozen: set[str]) -> None:  # fmt: skip
        """Correct the identified parameters for encoder quantization (module docs)."""
        coarse = [coarsen(r) for r in runs]
        if not any(q for _, q in coarse):
            self.diagnostics_["quantization"] = {"applied": False, "why": "no quantized encoder"}
            return
        # the same parameters free, whatever their std there: a parameter the coarser
        # counts lose would carry no quantization std at all
        other = self._refit([r for r, _ in coarse], prior, frozen,
                            max_rel_std=np.inf, max_rel_std_of={})  # fmt: skip
        shift, systematic = {}, {}
        for n in ESTIMATED:
            if not self.identified_[n]:
                continue
            if not other.identified_[n]:  # coarser counts lost it: it rests on resolution
                shift[n] = None
                continue
            d = self.params_[n] - other.params_[n]
            # the coarser fit carries extra, independent noise: its std^2 less ours is
            # the shift's variance with no bias at all (Hausman); only the excess is
            # systematic, half of it spanning the quadratic and linear laws
            noise_var = max(other.std_[n] ** 2 - self.std_[n] ** 2, 0.0)
            systematic[n] = 0.5 * float(np.sqrt(max(d * d - noise_var, 0.0)))
            self.std_[n] = float(np.hypot(self.std_[n], systematic[n]))
            shift[n] = d
        if self.cov_ is not None:
            for k, n in enumerate(self.cov_names_):
                if n in systematic:  # the systematic part is not correlated with the rest
                    self.cov_[k, k] += systematic[n] ** 2
        self.diagnostics_["quantization"] = {
            "applied": True,
            "shift_at_twice_the_count": shift,
            "systematic_std": systematic,
        }

    def _timing_bias(self, runs: Sequence[Run], prior: PlantParams, frozen: set[str]) -> None:
        """Add the estimate's sensitivity to the channels' relative timing to its std.

        docs/data.md's timing (torques held over the period, angles at its start) is
        the model; a rig's latching, and the current loop's shape within the
        period, are known only to a fraction of it. The parameters that rest on
        the phase between speed and torque (the dampings, when speed follows the
        load, docs/estimators.md) move with it: refit with the angle derivatives
        ``TIMING_SHIFT`` of a period later and add the whole shift as a
        systematic std. Then refit with the motor torques alone that much later
        (against the angles and ``tau_u``) and add that shift too: in closed loop
        the user's and the motors' torques are large and opposite, and their
        relative timing moves the inertias, which the first refit does not show
        (torque-skew matrix cell, seed 12: ``J_alpha`` -1.2 % off, first shift
        0.12 %, second -1.6 %).
        """
        shift, systematic = self._refit_shift(runs, prior, frozen, timing_shift=TIMING_SHIFT)
        m_shift, m_systematic = self._refit_shift(runs, prior, frozen, torque_shift=TIMING_SHIFT)
        self.diagnostics_["timing"] = {"shift_samples": TIMING_SHIFT, "shift": shift,
                                       "systematic_std": systematic,
                                       "motor_torque_shift": m_shift,
                                       "motor_torque_systematic_std": m_systematic}  # fmt: skip

    def _filter_bias(self, runs: Sequence[Run], prior: PlantParams, frozen: set[str]) -> None:
        """Add the estimate's sensitivity to the differentiating filter's width to its std.

        The encoders' counts are noise in the filtered speed and acceleration, and
        that noise attenuates the coefficients it multiplies (errors in variables):
        the dampings of a closed-loop log move from -15.6 % at ``sigma_s / 2`` to
        -4.6 % at ``sigma_s`` and -2.7 % at ``2 sigma_s`` (docs/estimators.md,
        "Filter check"). The white-noise pull (``_regressor_noise``) misses a count pattern
        the controller puts into the motion. So refit with the filter
        ``FILTER_FACTOR`` times wider and add the whole shift as a systematic std:
        a parameter that depends on an arbitrary filter width is not known better
        than that dependence. Not the Stribeck curve's (``STRIBECK``): on slow, curved
        friction a wider filter distorts the signal itself (ideal sensors, no noise at
        all: ``mu_s`` -21 %, ``epsilon`` +10 %), which says nothing of the noise.
        """
        wide = FILTER_FACTOR * self.sigma_s
        # the same parameters free, whatever their std there: a parameter the refit
        # froze would move the others by the prior's error, not by the filter
        shift, systematic = self._refit_shift(
            runs, prior, frozen, STRIBECK, sigma_s=wide, max_rel_std=np.inf, max_rel_std_of={},
            ripple_cap_s=self._ripple_cap,
        )  # fmt: skip
        self.diagnostics_["filter"] = {"sigma_s": wide, "shift": shift,
                                       "systematic_std": systematic}  # fmt: skip

    def _refit(self, runs: Sequence[Run], prior: PlantParams, frozen: set[str],
               **change: Any) -> LeastSquaresEstimator:  # fmt: skip
        """The plain fit (no checks, no cross-validation) with ``frozen`` held and
        ``change`` to the settings: the systematic checks' second fit."""
        return dataclasses.replace(
            self, quantization_check=False, timing_check=False, filter_check=False,
            cross_validate=False, method_bias=False, frozen=tuple(sorted(frozen)), **change,
        ).fit(runs, prior)  # fmt: skip

    def _refit_shift(self, runs: Sequence[Run], prior: PlantParams, frozen: set[str],
                     skip: Iterable[str] = (), **change: Any) -> tuple[dict, dict]:  # fmt: skip
        """Refit with ``change`` and add each identified parameter's shift to its std
        (but those in ``skip``).

        Returns the shift per identified parameter (None where the refit lost it)
        and the systematic std added (the whole shift, uncorrelated with the rest).
        """
        other = self._refit(runs, prior, frozen, **change)
        shift, systematic = {}, {}
        for n in ESTIMATED:
            if not self.identified_[n] or n in skip:
                continue
            if not other.identified_[n]:
                shift[n] = None
                continue
            shift[n] = self.params_[n] - other.params_[n]
            systematic[n] = abs(shift[n])
            self.std_[n] = float(np.hypot(self.std_[n], systematic[n]))
        if self.cov_ is not None:
            for k, n in enumerate(self.cov_names_):
                if n in systematic:
                    self.cov_[k, k] += systematic[n] ** 2
        return shift, systematic

    def _nothing(self, prior: PlantParams, frozen: set[str],
                 prep: _Prepared) -> tuple[_Prepared, set[str]]:  # fmt: skip
        """No parameter left to fit (or no samples): everything stays at the prior."""
        self.params_ = {n: float(getattr(prior, n)) for n in ESTIMATED}
        self.identified_ = dict.fromkeys(ESTIMATED, False)
        self.std_ = dict.fromkeys(ESTIMATED, float("nan"))
        self.cov_, self.cov_names_ = None, []
        for n in ESTIMATED:
            self.reasons_.setdefault(
                n, f"only {len(prep.samples)} usable samples (moving, case I): nothing to fit"
            )
        self.diagnostics_ = {"samples_used": len(prep.samples), "fit_percent": None}
        return prep, set(ESTIMATED)

    def _cross_validate(self, prep: _Prepared, prior: PlantParams, frozen: set[str]) -> dict:
        """Fit on the first 70 % of the samples (in time), predict the last 30 %."""
        order = np.lexsort((prep.t, prep.run_index))
        cut = np.zeros(len(prep.samples), dtype=bool)
        cut[order[: int(0.7 * order.size)]] = True
        train, test = prep.take(cut), prep.take(~cut)
        free = [n for n in ESTIMATED if n not in frozen]
        if len(test.samples) < 10 or len(train.samples) < 10 * max(len(free), 1):
            return {"fit_percent": None, "why": "too few samples to hold some out"}
        est = self._solve(prior, prior, free, train)[0]
        tt = terms(est, test.samples)
        pred = tt["J_T"] * test.samples.theta_ddot + tt["C_T"] * test.samples.theta_dot
        return {"fit_percent": fit_percent(tt["rhs"], pred), "held_out": len(test.samples),
                "trained_on": len(train.samples)}  # fmt: skip

    def _solve(self, start: PlantParams, prior: PlantParams, free: list[str], prep: _Prepared):
        names = list(free)  # plant keys; an EXCESS_OVER one's coordinate is its excess
        x0 = []
        lo, hi = [], []
        for n in names:
            if n in EXCESS_OVER:
                x0.append(max(getattr(start, n) - getattr(start, EXCESS_OVER[n]), 1e-4))
                lo.append(EXCESS_BOUNDS[0])
                hi.append(EXCESS_BOUNDS[1])
            else:
                x0.append(getattr(start, n))
                lo.append(BOUNDS[n][0])
                hi.append(BOUNDS[n][1])
        x0 = np.clip(np.array(x0), np.array(lo) + 1e-12, np.array(hi) - 1e-12)
        scale = np.maximum(np.abs(x0), 1e-6)
        mask = np.ones(len(prep.samples), dtype=bool)
        est = start
        for _outer in range(3):
            x = prep.samples.take(mask)
            sigma = self._sigma(est, prep, terms(est, x))

            def fun(xx, x=x, sigma=sigma):
                return terms(self._plant(prior, names, xx), x)["residual"] / sigma

            sol = least_squares(fun, x0, bounds=(lo, hi), x_scale=scale, method="trf")
            est = self._plant(prior, names, sol.x)
            x0 = sol.x
            # case I under the new estimate, and no stick-slip outliers (4 robust sigma)
            allx = prep.samples
            r_all = terms(est, allx)["residual"] / self._sigma(est, prep, terms(est, allx))
            spread = 1.4826 * np.median(np.abs(r_all[mask]))
            new_mask = contact_ok(est, allx) & (np.abs(r_all) < 4.0 * spread)
            if np.array_equal(new_mask, mask) or _outer == 2:
                break  # ``mask`` stays the one ``sol`` was fitted on
            mask = new_mask
        dof = max(sol.fun.size - len(names), 1)
        resid_var = float(sol.fun @ sol.fun / dof)
        self._tau = integrated_autocorrelation(sol.fun)
        # filtered residuals are correlated over the filter's width (and model error is
        # not white): heteroscedasticity- and autocorrelation-consistent covariance
        # the filter's correlation length (4 sigma_s, s) in kept samples: the run's period
        # (the shortest if they differ: more lags, the safe side), decimation and thinning
        lags = int(np.ceil(4 * self.sigma_s / (self._period * self.decimate * self._thin)))
        self._lags = lags
        cov = hac_covariance(sol.jac, sol.fun, lags) * dof / max(dof - 0, 1)
        return est, cov, names, mask, resid_var, sol

    @staticmethod
    def _std(est: PlantParams, cov: NDArray, names: list[str]) -> dict[str, float]:
        """Std per plant key; mu_s = mu_d + excess carries both variances and their covariance."""
        i = {n: k for k, n in enumerate(names)}
        out = {}
        for n in names:
            if n in EXCESS_OVER:
                a, b = i[n], i.get(EXCESS_OVER[n])
                var = cov[a, a] + (cov[b, b] + 2 * cov[a, b] if b is not None else 0.0)
                out[n] = float(np.sqrt(max(var, 0.0)))
            else:
                out[n] = float(np.sqrt(max(cov[i[n], i[n]], 0.0)))
        return out

    def _store(self, est, prior, cov, names, std, frozen, prep, mask, resid_var, sol) -> None:
        self.params_ = {n: float(getattr(est, n)) for n in ESTIMATED}
        self.identified_ = {n: n not in frozen for n in ESTIMATED}
        self.std_ = {n: (std.get(n, float("nan")) if self.identified_[n] else float("nan"))
                     for n in ESTIMATED}  # fmt: skip
        # covariance in plant keys (mu_s = mu_d + excess): linear map T from the free vector
        keys = list(names)
        t = np.eye(len(names))
        for k, n in enumerate(names):
            if n in EXCESS_OVER and EXCESS_OVER[n] in names:
                t[k, names.index(EXCESS_OVER[n])] = 1.0
        self.cov_ = t @ cov @ t.T
        self.cov_names_ = keys
        x = prep.samples.take(mask)
        tt = terms(est, x)
        y = tt["rhs"]
        pred = tt["J_T"] * x.theta_ddot + tt["C_T"] * x.theta_dot
        self.diagnostics_ = {
            "samples_used": int(mask.sum()),
            "samples_case_I_rejected": int((~mask).sum()),
            "residual_rms_Nm": float(np.sqrt(np.mean(tt["residual"] ** 2))),
            "weighted_residual_var": resid_var,
            "residual_correlation_samples": float(self._tau),
            # per run, the angle channel differentiated (the finest: derivatives.py)
            "position_source": list(self._sources),
            # per run: the ripple filter's width, the usable samples dropped as
            # stick-slip by the ripple's judgement, and the share of those kept whose
            # window's speed ripple is modelled ("Speed ripple")
            "ripple": {
                "sigma_s": list(self._ripple_share[0]),
                "unsteady_dropped": list(self._ripple_share[1]),
                "modelled": list(self._ripple_share[2]),
            },
            # Newey-West lags (kept samples) and the time they span, s: 4 sigma_s or just over
            "hac_lags": int(self._lags),
            "hac_lag_s": float(self._lags * self._period * self.decimate * self._thin),
            "noise": {
                "tau_u": prep.sigma_u,
                "tau_m": prep.sigma_m,
                "theta_dot": prep.sigma_v,
                "theta_ddot": prep.sigma_a,
            },
            "fit_percent": fit_percent(y, pred),
            # whiteness of the weighted residuals and their independence of the inputs,
            # in time order, with the 99 % band of a white sequence of that length
            "residual_acf": autocorrelation(sol.fun, ACF_LAGS).tolist(),
            "input_ccf": {
                "tau_u": cross_correlation(sol.fun, x.tau_u, ACF_LAGS).tolist(),
                "theta_dot": cross_correlation(sol.fun, x.theta_dot, ACF_LAGS).tolist(),
            },
            "band_99": band_99(sol.fun.size),
            "optimizer": {
                "status": int(sol.status),
                "nfev": int(sol.nfev),
                "cost": float(sol.cost),
            },
        }


def prepare_samples(runs: Sequence[Run], plant: PlantParams, **settings: Any) -> _Prepared:
    """The samples the least-squares fit uses, and their noise levels (public).

    Exactly what ``LeastSquaresEstimator(**settings)`` selects from ``runs``
    (filtered torques and angle derivatives per segment; moving, away from stops
    and reversals, both worms on their flanks; every ``decimate``-th sample) with
    the channels' white-noise std through the filters (N m, rad/s, rad/s^2).
    ``settings``: the estimator's fields (``sigma_s``, ``decimate``,
    ``max_samples_per_run``, ``min_speed``, ``stop_guard_s``, ``timing_shift``).
    """
    return LeastSquaresEstimator(**settings)._prepare(runs, plant)


def residual_sigma(prep: _Prepared, tt: dict[str, NDArray]) -> NDArray:
    """Predicted std (N m) of eq (7)'s residual per sample: sensor noise through eq (7).

    ``tt`` is :func:`calib.estimators.equation.terms` at ``prep.samples``.
    """
    var = (
        prep.sigma_u**2
        + (tt["k_a"] * prep.sigma_m) ** 2
        + (tt["k_b"] * prep.sigma_m) ** 2
        + (tt["J_T"] * prep.sigma_a) ** 2
        + (tt["C_T"] * prep.sigma_v) ** 2
    )
    return np.sqrt(var)


#: smallest singular value of the column-normalised Jacobian, relative to the largest,
#: below which its direction is "near-null" (the pseudo-inverse would report ~0 std)
NULL_RATIO = 1e-4


def _null_direction(jac: NDArray, names: list[str], free: list[str],
                    values: NDArray | None = None):  # fmt: skip
    """The parameter that loads most on a near-null direction of the Jacobian, if any.

    With columns scaled to unit norm, a singular value below ``NULL_RATIO`` of the
    largest means a combination of parameters the data do not see; the covariance's
    pseudo-inverse then drops that direction and reports a tiny std. Measured: a
    10-minute CSV log gave J_theta +317 % "identified" at 0 relative std (its
    column is a combination of J_alpha and J_beta). Returns ``(name, inf, reason)``.
    """
    norms = np.linalg.norm(jac, axis=0)
    if jac.size == 0 or np.any(norms == 0):
        k = int(np.argmin(norms)) if jac.size else 0
        return (free[k], np.inf, "does not change the residual at all") if free else None
    _, sv, vt = np.linalg.svd(jac / norms, full_matrices=False)
    if sv[-1] >= NULL_RATIO * sv[0]:
        return None
    v = np.abs(vt[-1])
    implicated = np.flatnonzero(v > 0.2 * v.max())
    # of those, the one that contributes least to the residual (|d r / d x| |x|): the
    # link's J_theta and C_theta are ~1 % of the reflected worm terms
    size = norms * (np.abs(values) if values is not None else 1.0)
    k = int(implicated[np.argmin(size[implicated])])
    others = [free[i] for i in implicated if i != k][:3]
    why = (f"lies in a near-null direction of the Jacobian (singular value ratio "
           f"{sv[-1] / sv[0]:.1e}, with {', '.join(others) or 'the others'}), and is "
           "the smallest contributor there")  # fmt: skip
    return free[k], np.inf, why


def hac_covariance(jac: NDArray, r: NDArray, lags: int) -> NDArray:
    """Newey-West covariance of a least-squares estimate: ``A^-1 S A^-1``.

    ``A = J^T J``; ``S`` sums the scores ``g_i = J_i r_i`` and their lagged
    products up to ``lags`` with Bartlett weights. With white residuals it
    reduces to ``sigma^2 (J^T J)^-1``.
    """
    g = jac * r[:, None]
    meat = g.T @ g
    for lag in range(1, min(lags, r.size - 1) + 1):
        w = 1.0 - lag / (lags + 1.0)
        c = g[:-lag].T @ g[lag:]
        meat += w * (c + c.T)
    a_inv = np.linalg.pinv(jac.T @ jac)
    cov = a_inv @ meat @ a_inv
    return 0.5 * (cov + cov.T)  # symmetric to the last bit (the file stores one triangle)


def integrated_autocorrelation(r: NDArray[np.float64], max_lag: int = 200) -> float:
    """1 + 2 sum of the residual autocorrelation up to its first drop below 0.05.

    The variance of a mean of correlated samples is this many times that of
    white ones; the covariance of the estimate is inflated by it.
    """
    if r.size == 0:
        return 1.0
    r = r - r.mean()
    den = float(r @ r)
    if den == 0.0:
        return 1.0
    tau = 1.0
    for k in range(1, min(max_lag, r.size // 4)):
        rho = float(r[:-k] @ r[k:]) / den
        if rho < 0.05:
            break
        tau += 2.0 * rho
    return tau

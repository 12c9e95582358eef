"""The data gate: does a parameter file's plant explain held-out logged data?

On samples the fit never saw (:func:`split_holdout`: the last ``HOLDOUT`` of
each segment of each motion log), eq (7) is evaluated with the logged angles
and torques and the file's plant: ``r = rhs - J_T theta_ddot - C_T theta_dot``
(N m at the link; :func:`calib.estimators.equation.terms`). The samples are
the least-squares fit's own selection (:func:`calib.estimators.least_squares.
prepare_samples`: filtered per segment, moving, away from stops and reversals,
both worms on their flanks), down to ``MIN_SPEED``. They are grouped by regime:
direction of motion, which worm leads (the sign of the user's torque, the
controller's rule), speed band (Stribeck region below ``STRIBECK_SPEED`` or
fast), and phase (plateau, or a transient speeding up or slowing down, by
``|theta_ddot|`` against ``TRANSIENT_ACCEL``). A file whose plant is wrong
leaves a mean residual in some regime: friction in every regime of its
direction, damping in proportion to speed, inertia in the transients with the
sign of the acceleration, epsilon in the slowest fast samples, mu_s in the slow
band only.

The 0.25 s windows whose encoders show stick-slip are left out by that
selection (:mod:`calib.estimators.sliding`): across stick-slip eq (7) of the
filtered signals does not hold. In steady slow sliding it does, to the filter's
averaging of the curved ``mu(v)``: the Stribeck band is tested with a floor
``STRIBECK_FLOOR`` times the fast band's (docs/validation.md, "Stribeck band").

Per regime the bias is the Huber location of the residual (robust to a burst
where a flank lifted), tested against its standard error computed with the
residual's autocorrelation (Newey-West, Bartlett weights up to ``HAC_S`` of
time lag, counting only pairs that lie in the same regime; the filter alone
correlates the residuals over its 8-sigma width). The regime fails when
``|bias| > bound``, ``bound = max(Z * std_error, floor)``: ``Z = 4`` standard
errors (false-alarm rate 6e-5 per regime for Gaussian residuals), and a floor
for what the true plant leaves under the rig's sensor effects: ``FLOOR_ABS``
(torque-channel quantization and encoder counts averaged over a regime) plus
``FLOOR_REL`` of the regime's rms torque (what rigid eq (7) leaves out in
proportion to load) plus the residual's change under half a period of torque
timing (:func:`_timing_sensitivity`). Derivation and check:
docs/validation.md, "Bound" (``python benchmarks/bench_gate.py``). Regimes
with fewer than ``MIN_SAMPLES`` samples are reported, not tested (a count,
not the effective sample size: that is the candidate's, and a larger error,
scattering more, must not make a regime untestable).

Beside the bias, each log's rms residual is reported against the rms residual
the sensor noise alone predicts (:func:`residual_sigma`): a ratio near 1 says
the plant explains all but the noise. When the candidate was fitted on the same
logs it must also explain the held-out part better than the current file: a
lower weighted rms (residual over its predicted std).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.estimators.equation import Samples, terms
from calib.estimators.least_squares import (
    TIMING_SHIFT,
    Prepared,
    prepare_samples,
    residual_sigma,
)
from calib.estimators.sliding import stick_slip
from calib.io.run import Run
from calib.model.mechanics import SLOW_SPEED
from calib.model.params import PlantParams
from calib.sim.config import ControlExtras

HOLDOUT = 0.3  # fraction of each segment held out of the fit (its end)
MIN_SPLIT_SAMPLES = 200  # a shorter segment is not split: it all goes to the fit
STRIBECK_SPEED = SLOW_SPEED  # rad/s of link speed: the Stribeck region below (docs/model.md)
TRANSIENT_ACCEL = 0.02  # rad/s^2: |theta_ddot| above which a sample is a transient
MIN_SPEED = 0.001  # rad/s: slowest sample the gate uses (the fit's is 0.004)
Z = 4.0  # statistical level, standard errors
FLOOR_ABS = 0.002  # N m: model-error floor, absolute part
FLOOR_REL = 0.01  # model-error floor, relative to the regime's rms torque
HUBER_C = 3.0  # Huber's constant, in robust scales of the regime's residual
MIN_SAMPLES = 150  # samples (0.25 s at 600 Hz, one HAC bandwidth) to test a regime
SIGMA_S = 0.03  # s: the differentiator's width (the fit's)
HAC_S = 0.5  # s: Newey-West bandwidth (a demand ramp lasts 0.4 s; the filter alone 0.24 s)
#: the Stribeck band's floor, in multiples of the fast band's: the smoothed balance
#: averages mu(v) over the filter's window, where mu is curved; the true plant reaches
#: 0.86 to 1.02 of the fast band's floor there (calib.sim.mismatch logs with steady
#: slow sliding, 4 cells), wrong files 14 to 43 times (docs/validation.md)
STRIBECK_FLOOR = 2.0

#: the settings of the fit's sample selection the gate uses (all samples, no cap)
SELECTION = {"sigma_s": SIGMA_S, "decimate": 1, "max_samples_per_run": 0, "min_speed": MIN_SPEED}


#: N m of |tau_u| a log must reach to be a log of use: twice the default deadband (a
#: test log without a user, such as a breakaway test, stays at its noise)
USER_MIN = 2 * ControlExtras().deadband


def has_user(run: Run) -> bool:
    """A log of use (a user's torque above ``USER_MIN``), not a test without one."""
    d = run.data
    return "tau_u" in d and bool(np.max(np.abs(d["tau_u"].to_numpy())) >= USER_MIN)


def split_holdout(run: Run, holdout: float = HOLDOUT) -> tuple[Run, Run | None]:
    """The run's fit part and held-out part: the last ``holdout`` of each segment held out.

    Each segment between gaps (docs/data.md) is cut at ``1 - holdout`` of its length;
    the fit part keeps the beginnings, the held-out part the ends, so that both
    keep every regime of a log whose use is stationary, and no filter spans the
    cut (the removed rows are a gap of at least ``MIN_SPLIT_SAMPLES * holdout``
    periods). A segment shorter than ``MIN_SPLIT_SAMPLES`` goes to the fit
    whole. A log without a user (a breakaway or static test: one segment per
    event) is not split: the estimators need its events whole, and the gate
    does not use it (``None``).
    """
    if not has_user(run):
        return run, None
    fit, held = [], []
    for seg in run.segments():
        n = seg.stop - seg.start
        if n < MIN_SPLIT_SAMPLES:
            fit.append(np.arange(seg.start, seg.stop))
            continue
        cut = seg.start + round((1.0 - holdout) * n)
        fit.append(np.arange(seg.start, cut))
        held.append(np.arange(cut, seg.stop))
    if not held:
        return run, None

    def part(rows: list[NDArray[np.int64]]) -> Run:
        d = run.data.iloc[np.concatenate(rows)].reset_index(drop=True)
        return dataclasses.replace(run, data=d)

    return part(fit), part(held)


def split_runs(runs: Sequence[Run], holdout: float = HOLDOUT) -> tuple[list[Run], list[Run]]:
    """:func:`split_holdout` over ``runs``: (fit parts, held-out parts of logs with a user)."""
    fit, held = [], []
    for run in runs:
        f, h = split_holdout(run, holdout)
        fit.append(f)
        if h is not None:
            held.append(h)
    return fit, held


@dataclass(frozen=True)
class RegimeFigures:
    """The gate's figures in one regime of one log (torques in N m at the link)."""

    name: str
    direction: int  # +1 or -1
    leader: str  # "alpha" or "beta"
    band: str  # "stribeck" or "fast"
    phase: str  # "plateau", "speeding up" or "slowing down"
    n: int  # samples
    n_effective: float  # n / (variance inflation by the residual correlation)
    bias: float  # mean residual, N m
    std_error: float  # of the mean, N m: the data's, and the candidate's (param_std_error)
    floor: float  # model-error floor, N m
    bound: float  # max(Z std_error, floor), N m
    tested: bool  # tested against its bound (else reported only; ``why`` says why)
    why: str = ""
    #: N m: the part of ``std_error`` that the candidate's own covariance gives (a file
    #: fitted on the other part of the log is known only to its std); 0 without one
    param_std_error: float = 0.0

    @property
    def passed(self) -> bool:
        return not self.tested or abs(self.bias) <= self.bound

    @property
    def z(self) -> float:
        """Bias in standard errors."""
        return self.bias / self.std_error if self.std_error > 0 else float("inf")


@dataclass(frozen=True)
class LogFigures:
    """The gate's figures of one plant on one (held-out) log."""

    log: str
    n: int
    regimes: list[RegimeFigures]
    rms_residual: float  # N m, over the fast band (the tested samples)
    noise_rms: float  # N m: the rms residual the sensor noise alone predicts there
    weighted_rms: float  # rms of residual / predicted std there (1 = noise only)
    stick_slip_samples: int = 0  # left out: in stick-slip windows (estimators.sliding)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.regimes)

    @property
    def failed(self) -> list[RegimeFigures]:
        return [r for r in self.regimes if not r.passed]


@dataclass(frozen=True)
class GateResult:
    """Outcome of :func:`data_gate` for a candidate (and the current file beside it)."""

    new: list[LogFigures]
    old: list[LogFigures] | None = None
    #: the candidate must explain the held-out data better than the current file
    require_better: bool = False
    not_gated: list[str] = field(default_factory=list)  # logs without a user

    @property
    def better_than_current(self) -> bool | None:
        if self.old is None or not self.new:
            return None
        # a tie (the same plant) is not worse
        return _weighted_rms(self.new) <= _weighted_rms(self.old)

    @property
    def violations(self) -> list[str]:
        out = [
            f"{lf.log}: {r.name}: mean residual {r.bias:+.4f} N m > bound {r.bound:.4f} "
            f"({r.z:+.1f} std errors, n = {r.n})"
            for lf in self.new
            for r in lf.failed
        ]
        if self.require_better and self.better_than_current is False:
            assert self.old is not None
            out.append(
                f"the new file explains the held-out data no better than the current one "
                f"(weighted rms {_weighted_rms(self.new):.3g} vs {_weighted_rms(self.old):.3g})"
            )
        return out

    @property
    def passed(self) -> bool:
        return bool(self.new) and not self.violations

    def summary(self) -> dict:
        """The figures a parameter file records (ROS 2 loading rules: no null, no [])."""
        worst = _worst(self.new)
        out: dict = {
            "passed": self.passed,
            "logs": len(self.new),
            "samples": int(sum(lf.n for lf in self.new)),
            "regimes_tested": int(sum(r.tested for lf in self.new for r in lf.regimes)),
            "regimes_failed": int(sum(not r.passed for lf in self.new for r in lf.regimes)),
            "rms_residual_Nm": _rms_of(self.new, "rms_residual"),
            "noise_rms_Nm": _rms_of(self.new, "noise_rms"),
            "weighted_rms": _weighted_rms(self.new),
        }
        if worst is not None:
            out["worst_regime"] = f"{worst[0]}: {worst[1].name}"
            out["worst_bias_Nm"] = worst[1].bias
            out["worst_bound_Nm"] = worst[1].bound
        if self.old is not None and self.old:
            out["old_rms_residual_Nm"] = _rms_of(self.old, "rms_residual")
            out["old_weighted_rms"] = _weighted_rms(self.old)
            ow = _worst(self.old)
            if ow is not None:
                out["old_worst_bias_Nm"] = ow[1].bias
        return out


def _weighted_rms(logs: Sequence[LogFigures]) -> float:
    n = np.array([lf.n for lf in logs], dtype=float)
    w = np.array([lf.weighted_rms for lf in logs])
    return float(np.sqrt(np.sum(n * w**2) / max(n.sum(), 1.0)))


def _rms_of(logs: Sequence[LogFigures], attr: str) -> float:
    n = np.array([lf.n for lf in logs], dtype=float)
    v = np.array([getattr(lf, attr) for lf in logs])
    return float(np.sqrt(np.sum(n * v**2) / max(n.sum(), 1.0)))


def _worst(logs: Sequence[LogFigures]) -> tuple[str, RegimeFigures] | None:
    """The tested regime whose |bias| is the largest fraction of its bound."""
    cands = [(lf.log, r) for lf in logs for r in lf.regimes if r.tested]
    if not cands:
        return None
    return max(cands, key=lambda c: abs(c[1].bias) / c[1].bound)


def hac_mean_variance(r: NDArray[np.float64], pos: NDArray[np.int64],
                      lags: int) -> tuple[float, float]:  # fmt: skip
    """Variance of the mean of ``r`` under autocorrelation, and the effective sample size.

    ``pos`` is each sample's index in time (int, increasing); pairs count at the
    time lag between them, so samples of one regime split by other regimes are
    not taken for neighbours. Newey-West with Bartlett weights up to ``lags``,
    via the FFT of the zero-filled series. Returns ``(var_of_mean, n_effective)``.
    """
    n = r.size
    if n < 2:
        return float("inf"), float(n)
    x = np.zeros(int(pos[-1] - pos[0]) + 1)
    x[pos - pos[0]] = r - r.mean()
    size = 1 << int(np.ceil(np.log2(2 * max(x.size, lags + 1))))
    f = np.fft.rfft(x, size)
    acov = np.fft.irfft(f * np.conj(f), size)[: lags + 1] / n  # sum over pairs / n
    w = 1.0 - np.arange(lags + 1) / (lags + 1.0)
    long_run = acov[0] + 2.0 * np.sum(w[1:] * acov[1:])
    # never below white noise: a negative sample correlation of a few samples must not
    # make the mean look better known than independent samples would
    long_run = max(long_run, acov[0])
    if long_run <= 0.0:
        return 0.0, float(n)
    return float(long_run / n), float(n * acov[0] / long_run)


def regime_keys(samples: Samples, single: bool) -> dict[str, NDArray]:
    """Per sample: direction (+-1), leader, speed band and phase codes (see module docs)."""
    s = np.sign(samples.theta_dot).astype(int)
    lead_beta = samples.tau_u > 0.0
    if single:
        lead_beta = np.zeros_like(lead_beta)
    slow = np.abs(samples.theta_dot) < STRIBECK_SPEED
    a = samples.theta_ddot * s  # along the motion
    phase = np.where(a > TRANSIENT_ACCEL, 1, np.where(a < -TRANSIENT_ACCEL, 2, 0))
    return {"s": s, "beta": lead_beta, "slow": slow, "phase": phase}


PHASES = ("plateau", "speeding up", "slowing down")


def _regime_name(s: int, beta: bool, slow: bool, phase: int) -> str:
    return (f"{'+' if s > 0 else '-'} {'beta' if beta else 'alpha'} leads, "
            f"{'Stribeck' if slow else 'fast'}, {PHASES[phase]}")  # fmt: skip


def _positions(prep: Prepared, runs: Sequence[Run]) -> NDArray[np.int64]:
    """A time index per sample, unique across runs (runs far apart)."""
    pos = np.zeros(prep.t.size, dtype=np.int64)
    offset = 0
    for i, run in enumerate(runs):
        k = prep.run_index == i
        t0 = float(run.data["t"].iloc[0])
        idx = np.round((prep.t[k] - t0) / run.period).astype(np.int64)
        pos[k] = idx + offset
        offset += int(idx.max(initial=0)) + 10**6
    return pos


def evaluate(plant: PlantParams, runs: Sequence[Run], names: Sequence[str] | None = None,
             hac_lags: int | None = None, cov: NDArray[np.float64] | None = None,
             cov_names: Sequence[str] = ()) -> list[LogFigures]:  # fmt: skip
    """The gate's figures of ``plant`` on each of ``runs`` (held-out parts, logs with a user).

    ``hac_lags``: the Newey-West bandwidth in samples (default: the filter's
    full width, 8 sigma_s, and at least the residual's own correlation length).
    ``cov`` over ``cov_names``: the plant's own covariance (a candidate fitted on the
    other part of these logs); its effect on each regime's mean residual is added to
    the standard error (``RegimeFigures.param_std_error``).
    """
    out = []
    for i, run in enumerate(runs):
        name = names[i] if names is not None else (
            run.source.name if run.source is not None else f"log{i}")  # fmt: skip
        out.append(_evaluate_one(plant, run, name, hac_lags, cov, cov_names))
    return out


def huber_location(r: NDArray[np.float64], pos: NDArray[np.int64], lags: int,
                   c: float = HUBER_C) -> tuple[float, float, float]:  # fmt: skip
    """Huber M-estimate of the mean residual, its HAC standard error, effective n.

    The scale is the MAD about the median (1.4826 MAD); residuals beyond ``c``
    scales are down-weighted, so a burst of samples where a flank lifted (eq 7
    does not hold there) cannot pass for a bias, while a shift of the whole
    regime (a wrong parameter) moves the location fully. Variance of the location:
    the long-run variance of ``s psi((r - m)/s)`` (:func:`hac_mean_variance`)
    over ``mean(psi')^2``.
    """
    m = float(np.median(r))
    s = 1.4826 * float(np.median(np.abs(r - m)))
    if s <= 0.0:
        s = float(np.std(r)) or 1e-12
    for _ in range(20):
        u = (r - m) / s
        step = s * float(np.mean(np.clip(u, -c, c))) / max(float(np.mean(np.abs(u) <= c)), 1e-3)
        m += step
        if abs(step) < 1e-9 * s:
            break
    u = (r - m) / s
    psi = s * np.clip(u, -c, c)
    slope = max(float(np.mean(np.abs(u) <= c)), 1e-3)
    var, n_eff = hac_mean_variance(psi, pos, lags)
    return m, float(np.sqrt(var)) / slope, n_eff


def _timing_sensitivity(tt: dict[str, NDArray], x: Samples, pos: NDArray[np.int64],
                        period: float) -> NDArray[np.float64]:  # fmt: skip
    """Change of the residual (N m) if the angles were ``TIMING_SHIFT`` periods later.

    ``d/dt (J_T theta_ddot + C_T theta_dot) * TIMING_SHIFT * period``: the part of
    the residual that the log's torque timing leaves ambiguous (the fit's timing
    check uses the same half period). The jerk comes from neighbouring samples
    (zero where a sample has no neighbour one period away).
    """
    a = x.theta_ddot
    jerk = np.zeros_like(a)
    both = np.zeros(a.size, dtype=bool)
    if a.size > 2:
        both[1:-1] = (pos[2:] - pos[:-2]) == 2
        jerk[1:-1] = np.where(both[1:-1], (a[2:] - a[:-2]) / (2 * period), 0.0)
    return (tt["J_T"] * jerk + tt["C_T"] * a) * TIMING_SHIFT * period


def _residual_gradient(plant: PlantParams, x: Samples, r: NDArray[np.float64],
                       names: Sequence[str]) -> NDArray[np.float64]:  # fmt: skip
    """d residual / d parameter per sample (N m per unit), forward differences."""
    g = np.zeros((r.size, len(names)))
    for k, n in enumerate(names):
        v = float(getattr(plant, n))
        h = 1e-4 * max(abs(v), 1e-9)
        g[:, k] = (terms(plant.with_values(**{n: v + h}), x)["residual"] - r) / h
    return g


def _evaluate_one(plant: PlantParams, run: Run, name: str, hac_lags: int | None,
                  cov: NDArray[np.float64] | None = None,
                  cov_names: Sequence[str] = ()) -> LogFigures:  # fmt: skip
    prep = prepare_samples([run], plant, **SELECTION)
    check = stick_slip(run, plant.N, plant.N_beta)
    n_stick = int(check.stick_slip.sum())  # samples of the log in stick-slip windows
    x = prep.samples
    if len(x) == 0:
        return LogFigures(name, 0, [], float("nan"), float("nan"), float("nan"), n_stick)
    tt = terms(plant, x)
    r = tt["residual"]
    sig = residual_sigma(prep, tt)
    pos = _positions(prep, [run])
    lags = hac_lags if hac_lags is not None else int(np.ceil(HAC_S / run.period))
    keys = regime_keys(x, x.single)
    code = (keys["s"] > 0) * 12 + keys["beta"] * 6 + keys["slow"] * 3 + keys["phase"]
    scale = np.abs(tt["rhs"])
    grad = _residual_gradient(plant, x, r, cov_names) if cov is not None and cov_names else None
    timing = np.abs(_timing_sensitivity(tt, x, pos, run.period))
    regimes = []
    for c in np.unique(code):
        k = code == c
        s, beta, slow, phase = (
            (1 if c >= 12 else -1),
            bool((c // 6) % 2),
            bool((c // 3) % 2),
            int(c % 3),
        )
        bias, se, n_eff = huber_location(r[k], pos[k], lags)
        se_p = 0.0
        if grad is not None:  # the candidate's own uncertainty, through the regime's mean
            g = grad[k].mean(axis=0)
            se_p = float(np.sqrt(max(g @ np.asarray(cov) @ g, 0.0)))
            se = float(np.hypot(se, se_p))
        floor = (FLOOR_ABS + FLOOR_REL * float(np.sqrt(np.mean(scale[k] ** 2)))
                 + float(np.sqrt(np.mean(timing[k] ** 2))))  # fmt: skip
        if slow:  # only steady sliding is left here: stick-slip windows were dropped
            floor *= STRIBECK_FLOOR
        why = ""
        if int(k.sum()) < MIN_SAMPLES:
            why = f"{int(k.sum())} samples < {MIN_SAMPLES}"
        regimes.append(RegimeFigures(
            name=_regime_name(s, beta, slow, phase), direction=s,
            leader="beta" if beta else "alpha", band="stribeck" if slow else "fast",
            phase=PHASES[phase], n=int(k.sum()), n_effective=n_eff, bias=bias,
            std_error=se, floor=floor, bound=max(Z * se, floor), tested=not why, why=why,
            param_std_error=se_p,
        ))  # fmt: skip
    rf, sf = r, sig
    return LogFigures(
        log=name, n=len(x), regimes=regimes,
        rms_residual=float(np.sqrt(np.mean(rf**2))), noise_rms=float(np.sqrt(np.mean(sf**2))),
        weighted_rms=float(np.sqrt(np.mean((rf / sf) ** 2))), stick_slip_samples=n_stick,
    )  # fmt: skip


def data_gate(plant: PlantParams, held_out: Sequence[Run],
              current: PlantParams | None = None, fitted_on_logs: bool = False,
              not_gated: Sequence[str] = (), cov: NDArray[np.float64] | None = None,
              cov_names: Sequence[str] = ()) -> GateResult:  # fmt: skip
    """Gate ``plant`` on the held-out runs; ``current`` beside it (see module docstring).

    ``fitted_on_logs``: the candidate was fitted on the other part of these logs,
    so it must also beat ``current``'s weighted rms. ``cov`` over ``cov_names``: the
    candidate's covariance (:func:`evaluate`); the current file is gated as it is.
    """
    new = evaluate(plant, held_out, cov=cov, cov_names=cov_names)
    old = evaluate(current, held_out) if current is not None else None
    return GateResult(new, old, require_better=fitted_on_logs and current is not None,
                      not_gated=list(not_gated))  # fmt: skip


@dataclass(frozen=True)
class FileComparison:
    """The gate's figures of one parameter file on each log (:func:`compare`)."""

    params: str
    logs: list[LogFigures]

    @property
    def passed(self) -> bool:
        return bool(self.logs) and all(lf.passed for lf in self.logs)


def compare(runs: Sequence[Run], plants: Sequence[tuple[str, PlantParams]],
            holdout: float | None = None) -> list[FileComparison]:  # fmt: skip
    """The gate's figures of each named plant on each log with a user.

    ``holdout``: evaluate only the held-out part of each log (the part a
    calibration on these logs did not fit); ``None``: the whole log (logs the
    files were not fitted on). Logs without a user are left out.
    """
    used = [r for r in runs if has_user(r)]
    if holdout is not None:
        used = split_runs(used, holdout)[1]
    return [FileComparison(name, evaluate(p, used)) for name, p in plants]


def figures_text(
    logs: Sequence[LogFigures], indent: str = "  ", all_regimes: bool = False
) -> list[str]:
    """Human-readable lines: per log the rms residual vs noise, then the regimes.

    Tested regimes are listed (``all_regimes``: also those reported only), each
    with its bias, standard error, bound, effective samples and verdict.
    """
    lines = []
    for lf in logs:
        lines.append(
            f"{indent}{lf.log}: {lf.n} samples (+{lf.stick_slip_samples} not steady), rms residual "
            f"{lf.rms_residual:.4f} N m vs noise {lf.noise_rms:.4f} (weighted rms "
            f"{lf.weighted_rms:.2f}): {'PASSED' if lf.passed else 'FAILED'}"
        )
        for r in lf.regimes:
            if not (r.tested or all_regimes):
                continue
            verdict = ("ok" if r.passed else "FAIL") if r.tested else f"not tested ({r.why})"
            lines.append(
                f"{indent}  {r.name:<36} bias {r.bias:+.4f} N m  se {r.std_error:.4f}  "
                f"bound {r.bound:.4f}  n_eff {r.n_effective:.0f}/{r.n}  {verdict}"
            )
    return lines

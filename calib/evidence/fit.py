"""Eq (7) under the new file on the least-squares samples: the torque fit, the
residuals and their correlations, and the apparent friction per speed bin.

Computed once, where the calibration is made (the record), from the estimator's
public sample selection (:func:`calib.estimators.least_squares.prepare_samples`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from calib.estimators.diagnostics import autocorrelation, band_99, cross_correlation, fit_percent
from calib.estimators.equation import contact_ok, terms
from calib.estimators.least_squares import (
    ACF_LAGS,
    LeastSquaresEstimator,
    integrated_autocorrelation,
    prepare_samples,
    residual_sigma,
)
from calib.io.run import Run
from calib.model import mechanics as m
from calib.model.params import PlantParams
from calib.record import plain, thin

#: sliding speed (m/s) below which the Stribeck term matters (the curve drops there)
SLOW_SPEED = 3e-3


@dataclass
class EquationFit:
    x: np.ndarray  # plot abscissa: t (one log) or sample number
    xlabel: str
    rhs: np.ndarray
    model: np.ndarray
    old_model: np.ndarray | None
    old_rhs: np.ndarray | None  # eq (7)'s right-hand side under the previous file's friction
    fit: float
    old_fit: float | None
    r: np.ndarray  # weighted residual
    sigma: np.ndarray
    samples: Any  # Samples (case I, used)
    lag_s: float
    n_logs: int


def equation_fit(
    runs: Sequence[Run], new: PlantParams, old: PlantParams | None
) -> EquationFit | str:
    """Eq (7) under the new file on the logs' case-I samples (the LS estimator's selection)."""
    try:
        prep = prepare_samples(runs, new)
    except ValueError as exc:
        return f"the logs cannot be evaluated together: {exc}"
    x = prep.samples
    if len(x) < 30:
        return f"only {len(x)} usable moving samples in the logs (at least 30 needed)"
    tt = terms(new, x)
    sigma = residual_sigma(prep, tt)
    r = tt["residual"] / sigma
    mask = contact_ok(new, x)
    if mask.sum() >= 30:  # no stick-slip outliers (4 robust sigma), as the estimator
        spread = 1.4826 * float(np.median(np.abs(r[mask])))
        mask &= np.abs(r) < 4.0 * spread
    if mask.sum() < 30:
        return f"only {int(mask.sum())} samples in case I under the new file (at least 30 needed)"
    xs = x.take(mask)
    model = tt["J_T"][mask] * xs.theta_ddot + tt["C_T"][mask] * xs.theta_dot
    rhs = tt["rhs"][mask]
    old_fit = old_model = old_rhs = None
    if old is not None:
        to = terms(old, xs)
        old_model = to["J_T"] * xs.theta_ddot + to["C_T"] * xs.theta_dot
        old_rhs = to["rhs"]
        old_fit = fit_percent(old_rhs, old_model)
    if len(runs) == 1:
        ab, label = prep.t[mask] - float(runs[0].data["t"].iloc[0]), "t (s), case-I samples"
    else:
        ab, label = np.arange(int(mask.sum())), f"case-I sample ({len(runs)} logs in order)"
    decimate = LeastSquaresEstimator().decimate
    return EquationFit(
        ab,
        label,
        rhs,
        model,
        old_model,
        old_rhs,
        fit_percent(rhs, model),
        old_fit,
        r[mask],
        sigma[mask],
        xs,
        decimate * runs[0].period,
        len(runs),
    )


def torque_data(fit: EquationFit) -> dict[str, Any]:
    """The torque panel: measured vs model (decimated for plotting) and the fit figures."""
    k = thin(fit.x.size)
    return plain(
        {
            "x": np.asarray(fit.x, dtype=float)[k],
            "xlabel": fit.xlabel,
            "measured": fit.rhs[k],
            "model": fit.model[k],
            "old_model": None if fit.old_model is None else fit.old_model[k],
            "old_measured": None if fit.old_rhs is None else fit.old_rhs[k],
            "fit_percent": fit.fit,
            "old_fit_percent": fit.old_fit,
            "samples": int(fit.rhs.size),
        }
    )


def residual_data(fit: EquationFit) -> dict[str, Any]:
    """Weighted residuals (decimated), their autocorrelation and input cross-correlations."""
    acf = autocorrelation(fit.r, ACF_LAGS)
    ccf = {
        "tau_u": cross_correlation(fit.r, fit.samples.tau_u, ACF_LAGS),
        "theta_dot": cross_correlation(fit.r, fit.samples.theta_dot, ACF_LAGS),
    }
    band = band_99(fit.r.size)
    k = thin(fit.x.size)
    return plain(
        {
            "x": np.asarray(fit.x, dtype=float)[k],
            "xlabel": fit.xlabel,
            "r": fit.r[k],
            "lag_s": fit.lag_s,
            "samples": int(fit.r.size),
            "band_99": band,
            "residual_acf": acf,
            "input_ccf": ccf,
            "acf_fraction_outside_band": float(np.mean(np.abs(acf[1:]) > band)),
            "residual_rms_Nm": float(np.sqrt(np.mean((fit.rhs - fit.model) ** 2))),
        }
    )


def _bin_fit(
    new: PlantParams, fit: EquationFit, worm: str, sel: np.ndarray, v: np.ndarray
) -> dict[str, Any]:
    """The constant mu of ``worm`` that best balances eq (7) on the samples ``sel``."""
    xb, sb = fit.samples.take(sel), fit.sigma[sel]
    vc = float(np.median(v[sel]))
    mu_s, mu_d = getattr(new, f"mu_s_{worm}"), getattr(new, f"mu_d_{worm}")
    mu0 = float(m.mu_stribeck(vc, mu_s, mu_d, new.epsilon, new.gamma))

    def fun(p):
        q = new.with_values(**{f"mu_s_{worm}": float(p[0]), f"mu_d_{worm}": float(p[0])})
        return terms(q, xb)["residual"] / sb

    sol = least_squares(fun, [mu0], bounds=([0.0], [0.6]))
    jtj = float(sol.jac[:, 0] @ sol.jac[:, 0])
    s2 = float(sol.fun @ sol.fun) / max(sol.fun.size - 1, 1)
    sd = float(np.sqrt(s2 / jtj * integrated_autocorrelation(sol.fun))) if jtj > 0 else None
    return {
        "v_mm_s": 1e3 * vc,
        "mu": float(sol.x[0]),
        "mu_std": sd,
        "samples": int(sel.sum()),
        "mu_new_curve": mu0,
    }


def apparent_friction(
    new: PlantParams, fit: EquationFit, worm: str, bins: int = 10, min_count: int = 30
) -> list[dict[str, Any]]:
    """Friction coefficient of one worm fitted per speed bin, the rest at the new file.

    Per bin (equal counts of case-I samples by speed), the constant ``mu`` of that
    worm that best balances eq (7) there. Std: the 1-D least-squares std,
    inflated by the residuals' integrated autocorrelation.
    """
    x = fit.samples
    v = np.abs(m.worm_speed(np.abs(x.theta_dot), new.r_theta, new.gamma))
    nb = max(1, min(bins, v.size // min_count))
    edges = np.quantile(v, np.linspace(0.0, 1.0, nb + 1))
    out = []
    for k in range(nb):
        sel = (v >= edges[k]) & ((v < edges[k + 1]) if k < nb - 1 else (v <= edges[k + 1]))
        if sel.sum() < min_count:
            continue
        out.append(_bin_fit(new, fit, worm, sel, v))
    return out


def slow_friction(
    new: PlantParams, fit: EquationFit, worm: str, bins: int = 4, min_count: int = 30
) -> list[dict[str, Any]]:
    """The apparent mu in the slow range (below :data:`SLOW_SPEED`, the steady slow sliding
    the estimator keeps), in log-spaced speed bins: the points that back ``mu_s``/``epsilon``.
    """
    x = fit.samples
    v = np.abs(m.worm_speed(np.abs(x.theta_dot), new.r_theta, new.gamma))
    slow = v < SLOW_SPEED
    if slow.sum() < min_count:
        return []
    edges = np.geomspace(max(float(v[slow].min()), 1e-6), SLOW_SPEED, bins + 1)
    out = []
    for k in range(bins):
        sel = slow & (v >= edges[k]) & (v <= edges[k + 1])
        if sel.sum() >= min_count:
            out.append(_bin_fit(new, fit, worm, sel, v))
    return out


def friction_data(
    new: PlantParams,
    old: PlantParams | None,
    fit: EquationFit | str | None,
    estimates: dict[str, Any] | None,
) -> dict[str, Any]:
    """The Stribeck panel's points (and the breakaway onsets, if a test was used)."""
    out: dict[str, Any] = {"worms": {}}
    if isinstance(fit, EquationFit):
        worms = ("alpha",) if fit.samples.single else ("alpha", "beta")
        vs = np.abs(m.worm_speed(np.abs(fit.samples.theta_dot), new.r_theta, new.gamma))
        for w in worms:
            out["worms"][w] = {
                "points": apparent_friction(new, fit, w),
                "slow_points": slow_friction(new, fit, w),
                "v_min_mm_s": 1e3 * float(vs.min()),
            }
    else:
        out["why_no_points"] = fit
    out["breakaway"] = breakaway_data(estimates, new, old)
    return plain(out)


def breakaway_data(
    estimates: dict[str, Any] | None, new: PlantParams, old: PlantParams | None
) -> dict[str, Any] | None:
    """The breakaway test's onsets (leader torque at each onset, and the threshold eq (11)/(13)
    predicts under the new and the previous file) and the run-up fit, as estimated."""
    from calib.estimators.breakaway import Onset, threshold

    diag = (estimates or {}).get("diagnostics") or {}
    b = diag.get("breakaway")
    if not b or not b.get("onsets"):
        return None
    ru = diag.get("runup") or {}
    return plain(
        {
            "onsets": b["onsets"],
            "threshold_new": [threshold(new, Onset(**o)) for o in b["onsets"]],
            "threshold_old": None
            if old is None
            else [threshold(old, Onset(**o)) for o in b["onsets"]],
            "params": b.get("params"),
            "std": b.get("std"),
            "identified": b.get("identified"),
            "runup": {
                k: ru.get(k) for k in ("params", "std", "identified", "fitted", "why") if k in ru
            },
        }
    )

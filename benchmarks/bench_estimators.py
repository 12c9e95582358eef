"""Estimator speed, statistical honesty and efficiency (issue 4, deliverables 7 and 8).

    python benchmarks/bench_estimators.py [--seeds 50] [--processes 2] [--repeats 3]
    python benchmarks/bench_estimators.py --matrix [--seeds 20] [--processes 2]
    python benchmarks/bench_estimators.py --matrix --rigs --estimators ls,ekf,ls+oe

Speed: least squares on a 10-minute 600 Hz log (target 5 s or less), as shipped
(its extra fits: quantization check, Stribeck check, cross-validation) and with
those switched off, and as shipped with one BLAS thread; a cProfile of the
shipped fit (top 10 printed, the split into its parts written). The EKF's
real-time factor on the same log (target 100x or better), at its 100 Hz filter
rate and, as the accuracy check of that decimation, at the full 600 Hz. The
1-minute load average is recorded around the timings (a shared 2-core machine).

Honesty: the same calibration set (a 60 s excitation log of the worn joint and a
breakaway test, rig sensors) with ``--seeds`` sensor-noise seeds, estimated as
``calibrate`` does (``api.estimate``); per parameter the empirical spread of the
estimates against the mean reported std (should be within 0.7 to 1.5), also
against its statistical part alone (without the systematic parts the estimators
add), the mean error against the truth (bias) and the fraction of seeds within 3
reported std.

Efficiency: per seed the Cramer-Rao bound of the least-squares parameters, from
the Fisher information of the noise-weighted eq (7) residuals at the true
parameters (the estimator's own sample selection, noise model and parameter
mapping), the information divided by the residuals' integrated autocorrelation
over the filters' whole correlation support (``cramer_rao``; a GLS form and the
HAC sandwich as cross-checks); against the empirical spread over the seeds.

Mismatch matrix (``--matrix``, issue 13; runs alone): per cell of
``calib.sim.mismatch.MATRIX`` and seed a 60 s closed-loop log of ordinary use,
estimated by least squares (as ``calibrate``) and the EKF; per parameter and cell
the identified fraction, mean error, rms z and coverage, and the criteria missed
(``calib.estimators.matrix``). Its seeds are the logs' seeds (profile and noise).
With ``--rigs`` the cells are ``calib.sim.mismatch.RIGS``, beyond the issue's list:
rigs that sample at 1000 or 300 Hz, count 1000 or 8192 per worm revolution, or
convert the torques with 10 bits, where the estimators' numbers were set at 600 Hz,
2000 counts and 12 bits.

Every random number is seeded: the excitation profiles (``SPEED_PROFILE_SEED``,
``PROFILE_SEED``) and the sensor noise of each run (``SPEED_NOISE_SEED``,
``NOISE_SEED0 + seed``); the estimators are deterministic. Results go to
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import dataclasses
import io
import multiprocessing
import os
import pstats
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import nnls

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.estimators.api import JOB_ESTIMATOR, estimate
from calib.estimators.derivatives import kernels
from calib.estimators.ekf import DriftEKF
from calib.estimators.equation import Samples, contact_ok, terms
from calib.estimators.least_squares import (
    STRIBECK,
    LeastSquaresEstimator,
    hac_covariance,
    integrated_autocorrelation,
)
from calib.estimators.matrix import (
    ESTIMATORS,
    MIN_SLOW_S_EACH_WAY,
    CellResult,
    run_cell,
    summarize,
    table,
)
from calib.estimators.parameters import ESTIMATED, EXCESS_OVER
from calib.model.params import ParameterFile, PlantParams, load_params
from calib.sim.breakaway_test import breakaway_runs
from calib.sim.mismatch import MATRIX, RIGS, operation_log
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

WORN = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                 mu_d_beta=0.154, C_alpha=0.0013, C_beta=0.0012)  # fmt: skip
PRIOR = PlantParams()  # Table 1: the estimators start from the unworn joint

SPEED_S = 600.0  # the 10-minute log
SPEED_PROFILE_SEED, SPEED_NOISE_SEED = 7, 3
HONESTY_S = 60.0
PROFILE_SEED = 2
NOISE_SEED0 = 100
BREAKAWAY_SEED0 = 1000  # the breakaway-test runs of each seed (noise seeds 10 s + 1000 ...)

#: the estimator's optional extra fits (each present in the version under test)
EXTRA_FITS = ("quantization_check", "timing_check", "filter_check", "cross_validate")
_FIELDS = {f.name for f in dataclasses.fields(LeastSquaresEstimator)}


def _ls_configs() -> list[tuple[str, str, dict[str, bool]]]:
    """(key, label, constructor arguments) of the timed LS configurations."""
    extras = [k for k in EXTRA_FITS if k in _FIELDS]
    out = [("shipped", f"as shipped ({', '.join(extras)} on)", {})]
    if "quantization_check" in extras:
        out.append(("no_q", "quantization_check=False", {"quantization_check": False}))
    if len(extras) > 1:
        label = ", ".join(f"{k}=False" for k in extras)
        out.append(("no_extras", label, dict.fromkeys(extras, False)))
    return out


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """For spawned workers: one BLAS thread each (they read these at import).

    The parent's BLAS is already set up and keeps its threads.
    """
    keys = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(dict.fromkeys(keys, "1"))
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _spawn_pool(processes: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"))


# ---------------------------------------------------------------------- speed
def _speed_run():
    profile = excitation(SPEED_S, SPEED_PROFILE_SEED)
    return simulate(WORN, ParameterFile(), profile, SPEED_S, seed=SPEED_NOISE_SEED).run


def _timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _ls_times(repeats: int) -> tuple[list[float], dict[str, float]]:
    """Wall times of the shipped LS fit on the 10-minute log (after a warm-up fit)."""
    run = _speed_run()
    fit = LeastSquaresEstimator().fit([run], PRIOR)
    return _timed(lambda: LeastSquaresEstimator().fit([run], PRIOR), repeats), fit.params_


def _profile_ls(run) -> tuple[str, str, dict[str, float]]:
    """cProfile of one shipped LS fit: the top-10 listing, a one-line split, the estimate."""
    prof = cProfile.Profile()
    prof.enable()
    fit = LeastSquaresEstimator().fit([run], PRIOR)
    prof.disable()
    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf)
    st.sort_stats("tottime").print_stats(10)
    st.sort_stats("cumulative").print_stats(15)
    total = st.total_tt

    def cum(fragment: str, func: str) -> float:
        return sum(v[3] for (f, _l, name), v in st.stats.items()
                   if f.endswith(fragment) and name == func)  # fmt: skip

    split = {
        "SVD in scipy's trf trust-region step (exact solver)": cum("_decomp_svd.py", "svd"),
        "eq (7) residual evaluations (mostly the finite-difference Jacobian)": cum(
            "equation.py", "terms"
        ),
        "the consider covariance (frozen parameters)": cum("least_squares.py", "_consider"),
        "the quantization check's refit": cum("least_squares.py", "_quantization_bias"),
        "the timing check's refit": cum("least_squares.py", "_timing_bias"),
        "the filter-width check's refit": cum("least_squares.py", "_filter_bias"),
        "the cross-validation fit": cum("least_squares.py", "_cross_validate"),
        "data preparation (filters, masks)": cum("least_squares.py", "_prepare"),
    }
    parts = "; ".join(f"{k} {v:.2f} s ({100 * v / total:.0f} %)" for k, v in split.items() if v)
    line = f"Profile of one shipped fit ({total:.2f} s under cProfile; parts overlap): {parts}"
    return buf.getvalue(), line, fit.params_


def speed(repeats: int) -> dict[str, Any]:
    run = _speed_run()
    load0 = os.getloadavg()[0]
    LeastSquaresEstimator().fit([run], PRIOR)  # warm caches (imports, first calls)
    rows = [
        "| estimator | configuration | log | wall s: median (runs, min-max) | target |",
        "| --- | --- | --- | --- | --- |",
    ]
    ls_med: dict[str, float] = {}

    def ls_row(key: str, label: str, ts: list[float]) -> None:
        med = float(np.median(ts))
        ls_med[key] = med
        verdict = "met" if med <= 5.0 else "**not met**"
        rows.append(
            f"| least squares | {label} | 10 min, 600 Hz | {med:.2f} ({len(ts)}, "
            f"{min(ts):.2f}-{max(ts):.2f}) | 5 s or less: {verdict} |"
        )

    for key, label, kw in _ls_configs():
        fit = lambda kw=kw: LeastSquaresEstimator(**kw).fit([run], PRIOR)  # noqa: E731
        ls_row(key, label, _timed(fit, repeats))
    with _one_blas_thread(), _spawn_pool(1) as pool:
        times, one_thread = pool.submit(_ls_times, repeats).result()
        ls_row("one_thread", "as shipped, OPENBLAS_NUM_THREADS=1", times)
    # an operation log with a 20-bit link encoder: the speed ripple is modelled there
    # (docs/estimators.md, "Speed ripple"), which the rig-sensor log above never does
    op = operation_log(MATRIX[0], load_params(MATRIX_PRIOR), seed=3, duration=SPEED_S).run
    LeastSquaresEstimator().fit([op], PRIOR)
    for key, label, kw in (("op", "as shipped", {}), ("op_flat", "ripple_sigma_s=0", {})):
        fit = lambda kw=kw: LeastSquaresEstimator(**kw).fit([op], PRIOR)  # noqa: E731
        ts = _timed(fit, repeats)
        med = float(np.median(ts))
        ls_med[key] = med
        rows.append(
            f"| least squares | {label} | 10 min, 600 Hz, operation log, 2^20-count link "
            f'(matrix cell "nominal", seed 3) | {med:.2f} ({len(ts)}, {min(ts):.2f}-'
            f"{max(ts):.2f}) | 5 s or less: {'met' if med <= 5.0 else '**not met**'} |"
        )
    listing, split, shipped = _profile_ls(run)
    same = max(abs(one_thread[n] / shipped[n] - 1.0) for n in ESTIMATED)
    # the EKF: the filter rate (decimate 6 = 100 Hz) and the full 600 Hz for accuracy
    for dec in (6, 1):
        fits: list[DriftEKF] = []
        ts = _timed(
            lambda dec=dec, fits=fits: fits.append(DriftEKF(decimate=dec).fit([run], PRIOR)),
            repeats if dec == 6 else 1,
        )
        med = float(np.median(ts))
        err = ", ".join(
            f"{n} {100 * (fits[-1].params_[n] / getattr(WORN, n) - 1):+.2f} %"
            for n in ("mu_d_alpha", "mu_d_beta")
        )
        verdict = "met" if SPEED_S / med >= 100 else "**not met**"
        target = f"100x: {verdict}" if dec == 6 else "none: the accuracy reference"
        rows.append(
            f"| EKF | {600 // dec} Hz steps (decimate={dec}); final error {err} "
            f"| 10 min, 600 Hz | {med:.2f} ({len(ts)}, {min(ts):.2f}-{max(ts):.2f}) = "
            f"{SPEED_S / med:.0f}x real time | {target} |"
        )
    return {"rows": rows, "listing": listing, "split": split, "ls": ls_med, "same": same,
            "load": (load0, os.getloadavg()[0])}  # fmt: skip


# ---------------------------------------------------------------------- Cramer-Rao
def _to_plant_keys(cov: np.ndarray, names: list[str]) -> np.ndarray:
    """Covariance of the free vector -> plant keys (mu_s = mu_d + excess), as ``_store``."""
    t = np.eye(len(names))
    for k, n in enumerate(names):
        if n in EXCESS_OVER and EXCESS_OVER[n] in names:
            t[k, names.index(EXCESS_OVER[n])] = 1.0
    return t @ cov @ t.T


def _kernel_acf(est: LeastSquaresEstimator) -> np.ndarray:
    """Normalised autocorrelation, per raw lag, of white noise through each filter kernel.

    Rows: the smoother ``k0`` (torques), ``k1`` (speed), ``k2`` (acceleration) of
    the estimator's Gaussian differentiator at 600 Hz; zero beyond the support.
    """
    rows = []
    for k in kernels(est.sigma_s * 600.0):
        c = np.correlate(k, k, "full")[k.size - 1 :]
        rows.append(c / c[0])
    return np.asarray(rows)


def cramer_rao(runs, free: list[str], est: LeastSquaresEstimator | None = None) -> dict[str, Any]:
    """Cramer-Rao bound of the LS parameters ``free`` on ``runs`` at the truth ``WORN``.

    The estimator's own machinery: ``_prepare`` (filters, case-I guards,
    decimation), the Stribeck cut (fast samples only when a Stribeck parameter is
    left at the prior, as the fit does), the case-I mask ``contact_ok`` and the
    4-robust-sigma outlier cut evaluated at the truth, the noise model ``_sigma``
    at the truth, and the free-vector mapping ``_plant``. ``r(p)`` is the
    weighted eq (7) residual; ``J`` its central-difference Jacobian at the truth.

    The residuals at the truth are the noise: their variance ``s2`` is measured
    from them (it holds the filtered sensor noise and quantization, whatever the
    noise model predicts) and so is their autocorrelation ``rho(m)`` at lags of
    ``m`` used samples (pairs exactly ``m * decimate`` control periods apart, so
    gaps are respected; pairs never span two runs). Three forms, all returned as
    variances in plant keys:

    ``var`` (the one reported as the CRB): ``I = J^T J / (s2 tau)`` with
    ``tau = 1 + 2 sum_{m=1..M} rho(m)`` over the whole correlation support of the
    filters (``M`` = two kernel half-widths in used samples), negative lobes
    included: ``n / tau`` independent samples (the zero-frequency form of the
    Gaussian bound, exact for regressors slow against the correlation length).

    ``var_gls``: the Gaussian bound ``(J^T Sigma^-1 J)^-1`` with
    ``Sigma_ij = sum_c a_c rho_c(|t_i - t_j|)``, ``rho_c`` the autocorrelations of
    white noise through the smoother and the two derivative kernels, ``a_c >= 0``
    fitted (NNLS) to the measured autocovariance: positive definite by
    construction, no slow-regressor assumption.

    ``var_hac``: the Newey-West sandwich at the truth with the estimator's lag
    count (what the estimator reports, evaluated at the truth; not a bound).
    ``tau_truncated``: the estimator's ``integrated_autocorrelation`` (it stops
    at the first drop below 0.05, so it misses the negative lobes).
    """
    est = est or LeastSquaresEstimator()
    truth = WORN
    prep = est._prepare(runs, PRIOR)
    if not STRIBECK <= set(free):
        prep = prep.take(np.abs(prep.samples.theta_dot) >= est.stribeck_speed)
    allx: Samples = prep.samples
    tt = terms(truth, allx)
    r_all = tt["residual"] / est._sigma(truth, prep, tt)
    ok = contact_ok(truth, allx)
    spread = 1.4826 * np.median(np.abs(r_all[ok]))
    mask = ok & (np.abs(r_all) < 4.0 * spread)
    x = allx.take(mask)
    sigma = est._sigma(truth, prep, terms(truth, x))
    names = list(free)  # the estimator's free vector: mu_s carried as mu_s - mu_d
    x0 = np.array([
        getattr(truth, n) - getattr(truth, EXCESS_OVER[n]) if n in EXCESS_OVER
        else getattr(truth, n)
        for n in names
    ])  # fmt: skip

    def fun(v: np.ndarray) -> np.ndarray:
        return terms(LeastSquaresEstimator._plant(truth, names, v), x)["residual"] / sigma

    r0 = fun(x0)
    n = r0.size
    jac = np.empty((n, x0.size))
    for j in range(x0.size):
        h = 1e-5 * max(abs(x0[j]), 1e-6)
        up, dn = x0.copy(), x0.copy()
        up[j] += h
        dn[j] -= h
        jac[:, j] = (fun(up) - fun(dn)) / (2.0 * h)
    s2 = float(r0 @ r0 / n)

    # autocovariance at lags of m used samples (m * decimate control periods)
    dec = est.decimate
    # sample index, runs a long way apart: sorted (runs in order, time within each)
    period = runs[0].period
    idx = np.round(prep.t[mask] / period).astype(np.int64) + prep.run_index[mask] * 10**9
    shapes = _kernel_acf(est)
    support = shapes.shape[1]  # raw lags with any filter correlation
    n_lags = -(-support // dec)  # M
    acov = np.empty(n_lags + 3)
    for m in range(acov.size):
        jpos = np.minimum(np.searchsorted(idx, idx + m * dec), n - 1)
        pair = idx[jpos] == idx + m * dec
        acov[m] = float(r0[pair] @ r0[jpos[pair]]) / n
    rho = acov / acov[0]
    tau = float(1.0 + 2.0 * rho[1 : n_lags + 1].sum())
    info = jac.T @ jac / (s2 * tau)
    cov = _to_plant_keys(np.linalg.inv(info), names)

    def shape_at(lag: np.ndarray) -> np.ndarray:
        out = np.zeros((shapes.shape[0], *lag.shape))
        inside = lag < support
        for c in range(shapes.shape[0]):
            out[c][inside] = shapes[c][lag[inside]]
        return out

    a, _ = nnls(shape_at(dec * np.arange(acov.size)).T, acov)
    big_sigma = np.tensordot(a, shape_at(np.abs(idx[:, None] - idx[None, :])), 1)  # 0 across runs
    gls = _to_plant_keys(np.linalg.inv(jac.T @ np.linalg.solve(big_sigma, jac)), names)

    lags = int(np.ceil(4 * est.sigma_s * 600.0 / est.decimate))
    hac = _to_plant_keys(hac_covariance(jac, r0, lags), names)
    keys = names
    return {
        "var": {k: float(cov[i, i]) for i, k in enumerate(keys)},
        "var_gls": {k: float(gls[i, i]) for i, k in enumerate(keys)},
        "var_hac": {k: float(hac[i, i]) for i, k in enumerate(keys)},
        "s2": s2,
        "tau": tau,
        "tau_truncated": integrated_autocorrelation(r0),
        "acf_model_share": float(a.sum() / acov[0]),  # lag-0 variance the Sigma model holds
        "n": int(n),
        "n_lags": int(n_lags),
        "hac_lags": lags,
    }


# ---------------------------------------------------------------------- honesty
def one_seed(seed: int) -> dict[str, Any]:
    """One experiment: simulate, fit, and the Cramer-Rao bound at the truth."""
    profile = excitation(HONESTY_S, PROFILE_SEED)
    run = simulate(WORN, ParameterFile(), profile, HONESTY_S, seed=NOISE_SEED0 + seed).run
    runs = [run, *breakaway_runs(WORN, seed=BREAKAWAY_SEED0 + 10 * seed)]
    # what calibrate runs: least squares, the breakaway mu_s, the run-up epsilon
    out = estimate(runs, PRIOR)
    ls = out["diagnostics"]["ls"]
    free = [n for n in ESTIMATED if ls["identified"][n]]
    # the statistical part of the reported std: without the systematic parts
    floors = [ls.get(k, {}).get("systematic_std", {}) for k in ("quantization", "timing", "filter")]
    floors.append(ls.get("timing", {}).get("motor_torque_systematic_std", {}))
    floors.append(ls.get("method_bias_std", {}))
    stat = {
        n: float(np.sqrt(max(out["std"][n] ** 2 - sum(f.get(n, 0.0) ** 2 for f in floors), 0.0)))
        for n in free
    }
    runup = out["diagnostics"].get("runup", {}).get("statistical_std", {})
    for n in ("mu_s_alpha", "mu_s_beta", "epsilon"):  # the run-up fit's statistical part
        if out["identified"][n] and n not in free:
            # the breakaway onsets alone (run-ups not fitted): their std is all statistical
            stat[n] = runup.get(n, out["std"][n])
    return {
        "seed": seed,
        "params": dict(out["params"]),
        "std": {n: (v if v is not None else float("nan")) for n, v in out["std"].items()},
        "std_stat": stat,
        "identified": dict(out["identified"]),
        "crb": cramer_rao(runs, free),
    }


def _run_seeds(seeds: int, processes: int) -> list[dict[str, Any]]:
    if processes <= 1:
        return [one_seed(s) for s in range(seeds)]
    with _one_blas_thread(), _spawn_pool(processes) as pool:  # the workers fill the cores
        return list(pool.map(one_seed, range(seeds)))


def honesty(seeds: int, processes: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    results = _run_seeds(seeds, processes)
    wall = time.perf_counter() - t0
    rows = [
        "| parameter | truth | identified in | mean error % | empirical std | mean reported std "
        "| ratio (0.7-1.5) | mean statistical std | its ratio | within 3 reported std |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    crb_rows = [
        "| parameter | CRB std (n / tau) | CRB std (GLS) | HAC sandwich std at the truth "
        "| empirical std | efficiency (n / tau) | efficiency (GLS) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    info: dict[str, Any] = {"wall": wall, "ratios": {}, "ratios_stat": {}, "eff": {},
                            "eff_gls": {}}  # fmt: skip
    for n in ESTIMATED:
        truth = getattr(WORN, n)
        got = [r for r in results if r["identified"][n]]
        if len(got) < 3:
            rows.append(f"| {n} | {truth:.4g} | {len(got)}/{seeds} | | | | | | | |")
            crb_rows.append(f"| {n} | not identified ({len(got)}/{seeds}) | | | | | |")
            continue
        e = np.array([r["params"][n] for r in got])
        s = np.array([r["std"][n] for r in got])
        stat = np.array([r["std_stat"][n] for r in got])
        spread = float(np.std(e, ddof=1))
        within = float(np.mean(np.abs(e - truth) <= 3 * s))
        info["ratios"][n] = ratio = spread / float(s.mean())
        info["ratios_stat"][n] = ratio_stat = spread / float(stat.mean())
        rows.append(
            f"| {n} | {truth:.4g} | {len(got)}/{seeds} | {100 * (e.mean() / truth - 1):+.2f} "
            f"| {spread:.3g} | {s.mean():.3g} | {ratio:.2f} | {stat.mean():.3g} "
            f"| {ratio_stat:.2f} | {100 * within:.0f} % |"
        )

        if any(n not in r["crb"]["var"] for r in got):
            crb_rows.append(f"| {n} | not a least-squares parameter here (breakaway / "
                            "run-up estimate) | | | | | |")  # fmt: skip
            continue

        def bound(key: str, got=got, n=n) -> float:  # rms over the seeds
            return float(np.sqrt(np.mean([r["crb"][key][n] for r in got])))

        crb, gls, hac = bound("var"), bound("var_gls"), bound("var_hac")
        info["eff"][n], info["eff_gls"][n] = crb / spread, gls / spread
        crb_rows.append(
            f"| {n} | {crb:.3g} | {gls:.3g} | {hac:.3g} | {spread:.3g} | {crb / spread:.2f} "
            f"| {gls / spread:.2f} |"
        )
    for key in ("s2", "tau", "tau_truncated", "acf_model_share", "n"):
        info[key] = float(np.mean([r["crb"][key] for r in results]))
    info["n_lags"] = results[0]["crb"]["n_lags"]
    # parameters whose bound with the truncated tau would exceed the empirical spread
    factor = np.sqrt(info["tau_truncated"] / info["tau"])
    info["over"] = [n for n, e in info["eff"].items() if e * factor > 1.0]
    info["hac_lags"] = results[0]["crb"]["hac_lags"]
    info["rows"], info["crb_rows"] = rows, crb_rows
    return info


def _range(d: dict[str, float]) -> str:
    return f"{min(d.values()):.2f} to {max(d.values()):.2f}" if d else "n/a"


def _band(d: dict[str, float]) -> str:
    out = [n for n, r in d.items() if not 0.7 <= r <= 1.5]
    return (
        "every identified parameter is within 0.7-1.5"
        if not out
        else (f"outside 0.7-1.5: {', '.join(out)}")
    )


# ---------------------------------------------------------------------- mismatch matrix
MATRIX_PRIOR = Path(__file__).resolve().parents[1] / "datasets" / "params" / "paper-table1.yaml"


def _matrix_job(job: tuple[bool, int, int, tuple[str, ...]]) -> CellResult:
    rigs, cell, seed, estimators = job
    return run_cell((RIGS if rigs else MATRIX)[cell], seed, load_params(MATRIX_PRIOR), estimators)


def mismatch_matrix(seeds: int, processes: int, estimators: tuple[str, ...],
                    rigs: bool = False) -> None:  # fmt: skip
    """The matrix at ``seeds`` seeds per cell; its section of RESULTS.md.

    With least squares among ``estimators`` the section is "Mismatch matrix", for
    the EKF alone "Mismatch matrix (EKF)". ``rigs``: the cells of ``RIGS`` (other
    rates, encoders, torque channels), section "Mismatch matrix, other rigs".
    """
    cells = RIGS if rigs else MATRIX
    jobs = [(rigs, c, s, estimators) for c in range(len(cells)) for s in range(seeds)]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    if processes <= 1:
        results = [_matrix_job(j) for j in jobs]
    else:
        with _one_blas_thread(), _spawn_pool(processes) as pool:
            results = list(pool.map(_matrix_job, jobs))
    wall = time.perf_counter() - t0
    stats = {
        est: {case.name: summarize([r for r in results if r.case == case.name], est)
              for case in cells}
        for est in estimators
    }  # fmt: skip
    slide = []
    for case in cells:
        sl = [r.sliding for r in results if r.case == case.name]
        regime = {True: "steady", False: "stick-slip", None: "either"}[case.steady]
        slide.append(
            f"| {case.name} | {regime} "
            f"| {100 * min(x['slow_share'] for x in sl):.0f} % "
            f"| {sum(x['slow_s_each_way'] < MIN_SLOW_S_EACH_WAY for x in sl)} "
            f"| {100 * np.mean([x['stuck_share'] for x in sl]):.1f} % "
            f"| {np.mean([x['stops_per_s'] for x in sl]):.1f} "
            f"| {max(x['stops_per_s'] for x in sl):.1f} |"
        )
    rows = table(cells, stats)
    print("\n".join(slide))
    print("\n".join(rows))
    body = "\n".join([
        f"`python benchmarks/bench_estimators.py --matrix{' --rigs' if rigs else ''} --seeds "
        f"{seeds} --processes {processes} --estimators {','.join(estimators)}`: "
        f"{len(cells)} cells{' of `calib.sim.mismatch.RIGS`' if rigs else ''} x {seeds} "
        "seeds, each a 60 s closed-loop log of ordinary use "
        "(`calib.sim.mismatch.operation_log`, seed = profile and noise seed), "
        "controller and prior on `datasets/params/paper-table1.yaml`, the truth the cell's "
        "(`Mismatch.truth`: the worn joint, then the cell's change). Estimated with "
        f"`calib.estimators.api.estimate(runs, prior, name)` for {', '.join(estimators)} "
        f"(`calibrate` runs `calib.estimators.api.JOB_ESTIMATOR`, `{JOB_ESTIMATOR}`). "
        f"{wall:.0f} s wall with {processes} processes "
        f"(1-minute load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after, "
        "on 2 shared cores).",
        "",
        "Slow sliding per cell, from the truth columns (`slow_sliding`): the smallest share "
        "of sliding time below 0.006 rad/s over the seeds (the issue asks for 20 % or "
        f"more), the seeds that slide slowly less than {MIN_SLOW_S_EACH_WAY:g} s one way "
        "(`matrix.MIN_SLOW_S_EACH_WAY`: one direction cannot separate the two worms' "
        "Stribeck excesses; mu_s and epsilon need not be identified there), the mean "
        "stuck share and stops per second on the slow plateaus (mean, largest seed).",
        "",
        "| cell | slow sliding | min slow share | one-way seeds | stuck share | stops/s "
        "| max stops/s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *slide,
        "",
        "Per estimator, parameter and cell: identified fraction, mean and largest error "
        "over the identified seeds, rms of z = (estimate - truth) / reported std, coverage "
        "= fraction of the identified seeds with abs z <= 3, and the criteria of issue 13 "
        "missed (`calib.estimators.matrix.failures`: rms z <= 1.5, coverage >= 95 %, every "
        "estimate within mu_d 0.5 %, mu_s 3 %, epsilon 15 %, C_alpha/C_beta 10 %; "
        "mu_s, mu_d and epsilon identified in every seed of a steady cell; the EKF's "
        "mu_d: identified, rms z and coverage).",
        "",
        *rows,
    ])  # fmt: skip
    if rigs:
        write_section("Mismatch matrix, other rigs", body)
        return
    suffix = "" if "ls" in estimators else " (ls+oe)" if "ls+oe" in estimators else " (EKF)"
    write_section("Mismatch matrix" + suffix, body)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds (default 50; 20 per cell with --matrix)")  # fmt: skip
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration")
    ap.add_argument("--matrix", action="store_true",
                    help="run the mismatch matrix alone (issue 13)")  # fmt: skip
    ap.add_argument("--rigs", action="store_true",
                    help="with --matrix: the other rigs' cells (mismatch.RIGS)")  # fmt: skip
    ap.add_argument("--estimators", default=",".join(ESTIMATORS),
                    help="with --matrix: comma-separated, of ls, ekf, ls+oe")  # fmt: skip
    args = ap.parse_args()
    if args.matrix:
        mismatch_matrix(args.seeds or 20, args.processes, tuple(args.estimators.split(",")),
                        rigs=args.rigs)  # fmt: skip
        return
    args.seeds = args.seeds or 50
    sp = speed(args.repeats)
    print("\n".join(sp["rows"]))
    print(sp["listing"])
    print(sp["split"])
    info = honesty(args.seeds, args.processes)
    print("\n".join(info["rows"]))
    print("\n".join(info["crb_rows"]))
    ls = sp["ls"]
    ls_text = (
        f"The shipped least squares takes {ls['shipped']:.2f} s (median) on the 10-minute "
        "log: "
        + ("within" if ls["shipped"] <= 5.0 else "**over**")
        + " the 5 s target. Its extra fits are refits of the same data: without the "
        "quantization check (a second fit at twice the encoder count) "
        f"{ls.get('no_q', float('nan')):.2f} s, without any of them "
        f"{ls.get('no_extras', float('nan')):.2f} s. With one BLAS thread the shipped fit "
        f"takes {ls['one_thread']:.2f} s in a fresh process, with the same estimates (largest "
        f"relative difference {sp['same']:.1e}): the time in scipy's trf step goes to SVDs "
        "of the tall Jacobian, small work that two OpenBLAS threads slow down, badly so "
        "when other jobs load the 2 cores (earlier runs of this benchmark at a load average "
        "of 4 to 6: 22 to 51 s for the shipped fit with two threads, 1.9 to 2.7 s with one). "
        + f"1-minute load average before / after the timings: {sp['load'][0]:.2f} / "
        f"{sp['load'][1]:.2f} (2 cores; above ~1 other work competed with the timed runs). "
        "The EKF's decimation to 100 Hz is checked against its 600 Hz run on the same log "
        "(final mu_d errors in the configuration column). The operation log's rows time "
        "the one case the rig-sensor log cannot show: with a 20-bit link encoder the "
        f"slow plateaus' speed ripple is modelled, {ls.get('op', float('nan')):.2f} s "
        f"against {ls.get('op_flat', float('nan')):.2f} s without it "
        '(docs/estimators.md, "Speed ripple").'
    )
    body = "\n".join([
        f"`python benchmarks/bench_estimators.py` (defaults: {args.seeds} seeds, "
        f"{args.processes} processes, {args.repeats} timed runs). Speed on a 10-minute log "
        "of the worn joint (excitation, rig sensors), after one warm-up fit:",
        "",
        *sp["rows"],
        "",
        ls_text,
        sp["split"] + ".",
        "",
        f"Honesty: the same calibration set, a {HONESTY_S:.0f} s excitation log (profile "
        f"seed {PROFILE_SEED}) and a breakaway test (3 slow leader ramps each way, "
        "`calib.sim.breakaway_test`), the set the README asks for, with "
        f"{args.seeds} sensor-noise seeds ({NOISE_SEED0} to "
        f"{NOISE_SEED0 + args.seeds - 1}; breakaway runs {BREAKAWAY_SEED0} + 10 seed ...), "
        "estimated as `calibrate` does (`calib.estimators.api.estimate`: least squares, "
        "the breakaway onsets, the run-up fit for mu_s and epsilon), prior Table 1; "
        f"{info['wall']:.0f} s wall with {args.processes} processes. Ratio = empirical std "
        "over the seeds / mean reported std: "
        f"{_band(info['ratios'])}. The reported std carries systematic parts (the "
        "quantization check's half shift, the timing and filter-width checks' shifts and "
        "the method-bias floor `METHOD_BIAS`) that no seed-to-seed spread can show; the "
        "statistical std is "
        "the reported one with those removed in quadrature (the HAC part alone): "
        f"{_band(info['ratios_stat'])}. 'Within 3 reported std' also counts the bias "
        "(mean error), which the spread does not.",
        "",
        *info["rows"],
        "",
        "Efficiency against the Cramer-Rao bound (CRB), computed per seed at the true "
        "parameters for the parameters that seed identified, with the same model, samples "
        "and noise as the fit: the estimator's `_prepare` samples (every 8th, case-I "
        "guards), fast samples only when the Stribeck curve is left at the prior (as the "
        "fit does), case I (`contact_ok`) and the 4-robust-sigma outlier cut at the truth, "
        "eq (7) residuals weighted by the estimator's `_sigma` at the truth, Jacobian J by "
        "central differences through `_plant`. The noise is the weighted residual at the "
        f"truth: its variance s2 is measured from it (mean {info['s2']:.3f}; the noise "
        "model predicts 1, it is conservative) and so is its autocorrelation rho(m) at "
        "lags of m used samples (pairs exactly 8 m control periods apart). **Choice "
        "reported as the CRB (n / tau):** Fisher information J^T J / (s2 tau), i.e. the "
        "n used samples count as n / tau independent ones, with tau = 1 + 2 sum rho(m) "
        f"over m = 1..{info['n_lags']}, the whole correlation support of the filters (two "
        "kernel half-widths), negative lobes included (mean tau "
        f"{info['tau']:.2f} on {info['n']:.0f} samples); CRB = (J^T J / (s2 tau))^-1, its "
        "variance averaged over the seeds. The derivative kernels put deep negative lobes "
        "into the residual autocorrelation; the estimator's own "
        "`integrated_autocorrelation` stops at the first drop below 0.05 "
        f"(mean {info['tau_truncated']:.2f}) and would put the bound "
        f"sqrt({info['tau_truncated']:.2f} / {info['tau']:.2f}) = "
        f"{np.sqrt(info['tau_truncated'] / info['tau']):.2f}x higher, "
        + (f"above the estimator's own spread for {', '.join(info['over'])}, i.e. not a bound. "
           if info["over"] else "still below the estimator's spread. ")
        + "Cross-checks: GLS = "
        "the Gaussian bound (J^T Sigma^-1 J)^-1 with Sigma_ij = sum_c a_c rho_c(|t_i - t_j|), "
        "rho_c the autocorrelations of white noise through the smoother and the two "
        "derivative kernels, a_c >= 0 fitted (NNLS) to the measured autocovariance (it "
        f"holds {100 * info['acf_model_share']:.0f} % of the lag-0 variance); HAC = the "
        f"Newey-West sandwich at the truth (Bartlett, {info['hac_lags']} lags, the "
        "estimator's own formula evaluated at the truth: an estimate of the LS variance, "
        "not a bound). The bound is for this equation-error model of the filtered "
        "signals; an output-error or full-likelihood estimator on the raw samples could do "
        "better. Efficiency = CRB std / empirical std (1 = efficient; its square is the "
        f"variance ratio): {_range(info['eff'])} (n / tau), {_range(info['eff_gls'])} "
        "(GLS).",
        "",
        *info["crb_rows"],
    ])  # fmt: skip
    write_section("Estimators (bench_estimators.py)", body)


if __name__ == "__main__":
    main()

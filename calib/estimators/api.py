"""One entry point for the CLI and later stages: run the chosen estimator(s) on runs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.estimators.breakaway import BreakawayEstimator
from calib.estimators.ekf import TRACKED, DriftEKF
from calib.estimators.inputs import check_runs
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OutputErrorEstimator
from calib.estimators.parameters import ESTIMATED
from calib.estimators.parameters import prior_std as default_prior_std
from calib.estimators.runup import CONTEXT_REL, RunupEstimator
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams

ESTIMATORS = ("ls", "ekf", "both", "oe")


def _clean(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def estimate(runs: Sequence[Run], prior: PlantParams, estimator: str = "ls",
             prior_std: dict[str, float] | None = None) -> dict[str, Any]:  # fmt: skip
    """Estimates keyed by docs/data.md plant names: ``params``, ``std``, ``identified``, ...

    ``prior_std``: the prior's std per plant key (``parameters.prior_std`` of the
    input file); the parameters left frozen carry it into the std of the others
    (consider covariance), and it is returned for them as ``frozen_std``.

    ``ls``: least squares; ``ekf``: the drift filter (friction only, see its
    reasons); ``both``: least squares, with the filter's final friction and its
    trajectories under ``diagnostics["ekf"]``; ``oe``: output error over short
    windows (``OutputErrorEstimator``), cross-checked against least squares. A
    parameter not identified keeps the prior value and ``reasons`` says why.

    Raises:
        LogError: a run without a motion channel, or too short (``inputs.check_runs``).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {estimator!r}")
    check_runs(runs)
    prior_std = prior_std or default_prior_std(ParameterFile(plant=prior))
    out: dict[str, Any] = {
        "params": {n: float(getattr(prior, n)) for n in ESTIMATED},
        "std": dict.fromkeys(ESTIMATED),
        "identified": dict.fromkeys(ESTIMATED, False),
        "reasons": {},
        "diagnostics": {},
        "cov": None,  # covariance of the identified parameters, over cov_names
        "cov_names": [],
    }
    if estimator in ("ls", "both"):
        ls = LeastSquaresEstimator().fit(runs, prior, prior_std)
        out["params"] = dict(ls.params_)
        out["std"] = {n: _clean(ls.std_[n]) for n in ESTIMATED}
        out["identified"] = dict(ls.identified_)
        out["reasons"] = dict(ls.reasons_)
        out["diagnostics"]["ls"] = {**ls.diagnostics_, "identified": dict(ls.identified_)}
        keep = [k for k, n in enumerate(ls.cov_names_) if ls.identified_.get(n)]
        if ls.cov_ is not None and keep:
            out["cov"] = ls.cov_[np.ix_(keep, keep)].tolist()
            out["cov_names"] = [ls.cov_names_[k] for k in keep]
    if estimator in ("ls", "both"):
        _with_breakaway(out, runs, prior)
    if estimator == "oe":
        _output_error(out, runs, prior, prior_std)
    if estimator in ("ekf", "both"):
        ekf = DriftEKF().fit(runs, prior)
        ekf_summary = {
            "params": ekf.params_,
            "std": ekf.std_,
            "identified": ekf.identified_,
            "reasons": ekf.reasons_,
            "trajectory": {k: v.tolist() for k, v in ekf.trajectory_.items()},
            **ekf.diagnostics_,
        }
        out["diagnostics"]["ekf"] = ekf_summary
        if estimator == "ekf":
            for n, ok in ekf.identified_.items():
                if ok:
                    out["params"][n] = ekf.params_[n]
                    out["std"][n] = ekf.std_[n]
                    out["identified"][n] = True
                else:
                    out["reasons"][n] = ekf.reasons_[n]
            keep = [k for k, n in enumerate(TRACKED) if ekf.identified_.get(n)]
            if ekf.cov_ is not None and keep:
                out["cov"] = ekf.cov_[np.ix_(keep, keep)].tolist()
                out["cov_names"] = [TRACKED[k] for k in keep]
            for n in ESTIMATED:
                if not out["identified"][n]:
                    out["reasons"].setdefault(n, "not estimated by the EKF (use ls or both)")
    # what the parameters left at the prior are worth: drawn by validation beside the
    # covariance of the identified ones
    out["frozen_std"] = {n: prior_std[n] for n in ESTIMATED if not out["identified"][n]}
    return out


def _output_error(out: dict[str, Any], runs: Sequence[Run], prior: PlantParams,
                  prior_std: dict[str, float]) -> None:  # fmt: skip
    """``oe``: the multiple-shooting output-error fit, started from least squares.

    Least squares gives the start and the cross-check (``diagnostics["oe"]
    ["cross_check"]``: per parameter both identify, the difference in combined std).
    """
    ls = LeastSquaresEstimator().fit(runs, prior, prior_std)
    oe = OutputErrorEstimator().fit(runs, prior, reference=ls)
    out["params"] = dict(oe.params_)
    out["std"] = {n: _clean(oe.std_[n]) for n in ESTIMATED}
    out["identified"] = dict(oe.identified_)
    out["reasons"] = dict(oe.reasons_)
    out["diagnostics"]["oe"] = {**oe.diagnostics_, "identified": dict(oe.identified_)}
    if oe.cov_ is not None:
        out["cov"], out["cov_names"] = oe.cov_.tolist(), list(oe.cov_names_)


def _with_breakaway(out: dict[str, Any], runs: Sequence[Run], prior: PlantParams) -> None:
    """mu_s (and epsilon) from a breakaway test, combined with the least-squares ones.

    The onsets (eqs 11/13, ``BreakawayEstimator``) give a first mu_s; the run-up fit
    (``RunupEstimator``, output error through the breakaway itself) refines it and
    adds epsilon, on the least-squares estimate of the rest. Where least squares
    also identified a parameter the two are combined by inverse variance; else the
    test's value is the estimate. The covariance gains their variances (no
    correlation with the other parameters: separate data).
    """
    b = BreakawayEstimator().fit(runs, prior)
    out["diagnostics"]["breakaway"] = {
        "params": b.params_, "std": b.std_, "identified": b.identified_,
        "reasons": b.reasons_, **b.diagnostics_,
    }  # fmt: skip
    if not any(b.identified_.values()):
        return
    found = {n: (b.params_[n], b.std_[n]) for n in b.identified_ if b.identified_[n]}
    # the run-up fit holds mu_d, J and C at the least-squares values: only if they are tight
    loose = [n for n, rel in CONTEXT_REL.items()
             if not (out["identified"][n] and out["std"][n] is not None
                     and out["std"][n] <= rel * abs(out["params"][n]))]  # fmt: skip
    if all(b.identified_.values()) and loose:
        why = (
            f"breakaway run-ups not fitted: they need {', '.join(loose)} pinned down by a "
            "motion log (give the breakaway test together with one)"
        )
        out["diagnostics"]["runup"] = {"fitted": False, "why": why}
        if not out["identified"]["epsilon"]:
            out["reasons"]["epsilon"] += f"; {why}"
    elif all(b.identified_.values()):
        start = {n: v for n, v in out["params"].items() if n in ESTIMATED}
        start.update({n: v for n, (v, _) in found.items()})
        held = {n: out["std"][n] for n in CONTEXT_REL if out["std"][n] is not None}
        r = RunupEstimator().fit(runs, prior.with_values(**start), held)
        out["diagnostics"]["runup"] = {"params": r.params_, "std": r.std_,
                                       "identified": r.identified_, "reasons": r.reasons_,
                                       **r.diagnostics_}  # fmt: skip
        for n, ok in r.identified_.items():
            if ok:
                found[n] = (r.params_[n], r.std_[n])
            elif n == "epsilon" and not out["identified"][n]:
                out["reasons"][n] += f"; breakaway run-ups: {r.reasons_[n]}"
    for n, (vb, sb) in found.items():
        if out["identified"][n] and out["std"][n]:
            vl, sl = out["params"][n], out["std"][n]
            w = (1 / sb**2) / (1 / sb**2 + 1 / sl**2)
            value, std = w * vb + (1 - w) * vl, float(np.sqrt(1 / (1 / sb**2 + 1 / sl**2)))
        else:
            value, std = vb, sb
        out["params"][n], out["std"][n], out["identified"][n] = float(value), std, True
        out["reasons"].pop(n, None)
        names = list(out["cov_names"])
        if n in names:
            k = names.index(n)
            out["cov"][k][k] = std**2
        else:
            size = len(names) + 1
            cov = np.zeros((size, size))
            if names:
                cov[:-1, :-1] = np.asarray(out["cov"])
            cov[-1, -1] = std**2
            out["cov"], out["cov_names"] = cov.tolist(), [*names, n]

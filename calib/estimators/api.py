"""One entry point for the CLI and later stages: run the chosen estimator(s) on runs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.estimators.ekf import TRACKED, DriftEKF
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.parameters import ESTIMATED
from calib.io.run import Run
from calib.model.params import PlantParams

ESTIMATORS = ("ls", "ekf", "both")


def _clean(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def estimate(runs: Sequence[Run], prior: PlantParams, estimator: str = "ls") -> dict[str, Any]:
    """Estimates keyed by DATA.md plant names: ``params``, ``std``, ``identified``, ...

    ``ls``: least squares; ``ekf``: the drift filter (friction only, see its
    reasons); ``both``: least squares, with the filter's final friction and its
    trajectories under ``diagnostics["ekf"]``. A parameter not identified keeps
    the prior value and ``reasons`` says why.
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {estimator!r}")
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
        ls = LeastSquaresEstimator().fit(runs, prior)
        out["params"] = dict(ls.params_)
        out["std"] = {n: _clean(ls.std_[n]) for n in ESTIMATED}
        out["identified"] = dict(ls.identified_)
        out["reasons"] = dict(ls.reasons_)
        out["diagnostics"]["ls"] = ls.diagnostics_
        keep = [k for k, n in enumerate(ls.cov_names_) if ls.identified_.get(n)]
        if ls.cov_ is not None and keep:
            out["cov"] = ls.cov_[np.ix_(keep, keep)].tolist()
            out["cov_names"] = [ls.cov_names_[k] for k in keep]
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
    return out

"""One entry point for the CLI and later stages: run the chosen estimator(s) on runs."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from calib.estimators.breakaway import BreakawayEstimator
from calib.estimators.ekf import TRACKED, DriftEKF
from calib.estimators.fusion import fuse
from calib.estimators.inputs import check_runs
from calib.estimators.least_squares import STRIBECK as LS_STRIBECK
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OE_FLOOR, OutputErrorEstimator, disagreement
from calib.estimators.parameters import ESTIMATED
from calib.estimators.parameters import prior_std as default_prior_std
from calib.estimators.result import Estimate, merge
from calib.estimators.runup import CONTEXT_REL, RunupEstimator
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams

ESTIMATORS = ("ls", "ekf", "both", "oe", "ls+oe")
#: the estimator of the jobs (``calibrate``, ``recalibrate``, ``fleet``): least squares
#: and a breakaway test, and the output error for the Stribeck curve where they leave
#: it at the prior (``_stribeck_from_output_error``). A rerun from the job's own file
#: leaves the file as it is: the output error's fill no longer moves with the prior
#: it starts from (``output_error.SPEED_NFEV``; docs/estimators.md, "Using the
#: estimators")
JOB_ESTIMATOR = "ls+oe"
#: the Stribeck parameters ``ls+oe`` asks the output error for where least squares and
#: a breakaway test left them at the prior (least squares' own set, in ESTIMATED's order)
STRIBECK = tuple(n for n in ESTIMATED if n in LS_STRIBECK)
#: s of slow steady sliding least squares must have used each way before ``ls+oe``
#: intersects its curve with the output error's. The output error's floor
#: (``OE_FLOOR``) was measured on logs that slide slowly both ways; on a one-way log
#: (the matrix's bound, ``matrix.MIN_SLOW_S_EACH_WAY``) its ``mu_s_beta`` was 4.6 of
#: its std off (docs/estimators.md, "Where it was too sure"), so there least
#: squares' curve and std, which carry the one direction, stand
INTERSECT_MIN_SLOW_S = 3.0


def _clean(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def estimate(runs: Sequence[Run], prior: PlantParams, estimator: str = "ls",
             prior_std: dict[str, float] | None = None) -> Estimate:  # fmt: skip
    """Estimates keyed by docs/data.md plant names (:class:`Estimate`: ``params``, ``std``, ...).

    ``prior_std``: the prior's std per plant key (``parameters.prior_std`` of the
    input file); the parameters left frozen carry it into the std of the others
    (consider covariance), and it is returned for them as ``frozen_std``.

    ``ls``: least squares; ``ekf``: the drift filter (friction only, see its
    reasons); ``both``: least squares, with the filter's final friction and its
    trajectories under ``diagnostics["ekf"]``; ``oe``: output error over short
    windows (``OutputErrorEstimator``), cross-checked against least squares;
    ``ls+oe``: least squares (and a breakaway test), with ``mu_s`` and ``epsilon``
    from the output error where those left them at the prior (stick-slip or a small
    Stribeck excess: the output error fits the windows least squares drops;
    :func:`_stribeck_from_output_error`). A parameter not identified keeps the prior
    value and ``reasons`` says why.
    Several estimators' results are combined by :func:`calib.estimators.result.merge`.

    Raises:
        LogError: a run without a motion channel, or too short (``inputs.check_runs``).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {estimator!r}")
    check_runs(runs)
    prior_std = prior_std or default_prior_std(ParameterFile(plant=prior))
    out = Estimate.at_prior(prior, ESTIMATED, estimator)
    if estimator in ("ls", "both", "ls+oe"):
        ls = LeastSquaresEstimator().fit(runs, prior, prior_std)
        out = _with_breakaway(_least_squares(ls, estimator), runs, prior)
        if estimator == "ls+oe":
            out = _stribeck_from_output_error(out, ls, runs, prior)
    if estimator == "oe":
        out = _output_error(runs, prior, prior_std)
    if estimator in ("ekf", "both"):
        ekf = DriftEKF().fit(runs, prior)
        summary = {
            "params": ekf.params_,
            "std": ekf.std_,
            "identified": ekf.identified_,
            "reasons": ekf.reasons_,
            "trajectory": {k: v.tolist() for k, v in ekf.trajectory_.items()},
            **ekf.diagnostics_,
        }
        out = out.with_diagnostics(ekf=summary)
        if estimator == "ekf":
            out = merge(out, _ekf(ekf))
    # what the parameters left at the prior are worth: drawn by validation beside the
    # covariance of the identified ones
    frozen = {n: prior_std[n] for n in ESTIMATED if not out.identified[n]}
    return dataclasses.replace(out, frozen_std=frozen, estimator=estimator)


def _fitted(e: LeastSquaresEstimator | OutputErrorEstimator, key: str, estimator: str,
            cov: np.ndarray | None, cov_names: list[str]) -> Estimate:  # fmt: skip
    """A fitted least-squares or output-error estimator's result, diagnostics under ``key``."""
    return Estimate(
        params=e.params_,
        std={n: _clean(e.std_[n]) for n in ESTIMATED},
        identified=e.identified_,
        reasons=e.reasons_,
        diagnostics={key: {**e.diagnostics_, "identified": dict(e.identified_)}},
        cov=cov,
        cov_names=cov_names,
        estimator=estimator,
    )


def _least_squares(ls: LeastSquaresEstimator, estimator: str) -> Estimate:
    """A fitted least-squares estimator's result, its covariance over what it identified."""
    keep = [k for k, n in enumerate(ls.cov_names_) if ls.identified_.get(n)]
    if ls.cov_ is None or not keep:
        return _fitted(ls, "ls", estimator, None, [])
    return _fitted(ls, "ls", estimator, ls.cov_[np.ix_(keep, keep)],
                   [ls.cov_names_[k] for k in keep])  # fmt: skip


def _ekf(ekf: DriftEKF) -> Estimate:
    """``ekf`` alone: what the drift filter identified, to merge into the prior.

    The parameters the filter does not track are not estimated: ``reasons`` says so.
    """
    ok = [n for n in TRACKED if ekf.identified_.get(n)]
    keep = [k for k, n in enumerate(TRACKED) if ekf.identified_.get(n)]
    reasons = {n: ekf.reasons_[n] for n, found in ekf.identified_.items() if not found}
    for n in ESTIMATED:
        if n not in ok:
            reasons.setdefault(n, "not estimated by the EKF (use ls or both)")
    has_cov = ekf.cov_ is not None and bool(keep)
    return Estimate(
        params={n: ekf.params_[n] for n in ok},
        std={n: ekf.std_[n] for n in ok},
        identified=dict.fromkeys(ok, True),
        reasons=reasons,
        cov=ekf.cov_[np.ix_(keep, keep)] if has_cov else None,
        cov_names=ok if has_cov else [],
        estimator="ekf",
    )


def _output_error(runs: Sequence[Run], prior: PlantParams,
                  prior_std: dict[str, float]) -> Estimate:  # fmt: skip
    """``oe``: the multiple-shooting output-error fit, started from least squares.

    Least squares gives the start and the cross-check (``diagnostics["oe"]
    ["cross_check"]``: per parameter both identify, the difference in combined std).
    """
    ls = LeastSquaresEstimator().fit(runs, prior, prior_std)
    oe = OutputErrorEstimator().fit(runs, prior, reference=ls)
    names = list(oe.cov_names_) if oe.cov_ is not None else []
    return _fitted(oe, "oe", "oe", oe.cov_, names)


def _stribeck_from_output_error(out: Estimate, ls: LeastSquaresEstimator,
                                runs: Sequence[Run], prior: PlantParams) -> Estimate:  # fmt: skip
    """``ls+oe``: the Stribeck curve from the output error where it adds information.

    The output error (started from and cross-checked against ``ls``) fits the plant
    to the encoders' crossing times over short windows, stick-slip ones included, so
    it sees the slow motion least squares drops. Two uses, both limited to
    ``STRIBECK``; ``mu_d``, ``J`` and ``C`` stay least squares':

    - **fill**: what ``out`` left at the prior is taken from it, with the output
      error's own covariance among those parameters, uncorrelated with the rest
      (``merge``). Measured on the mismatch matrix (benchmarks/RESULTS.md, "Output
      error where least squares refuses", 260 logs): least squares left the curve at
      the prior in 65; 5 fills refused, 4 of them wrong; of the 60 taken, every value
      within 3 std and 57 within the issue's 3 % (``mu_s``) and 15 % (``epsilon``).
    - **intersection**: what ``out`` identified with a std above the output error's
      floor (``OE_FLOOR``: below it the output error cannot be the more certain) is
      intersected with the output error's estimate (``fusion.fuse``, covariance
      intersection: the two use one log, with an unknown correlation). Where the
      output error is the more certain it moves the value, else it leaves it. Only
      where least squares used ``INTERSECT_MIN_SLOW_S`` of slow steady sliding each
      way (``_one_way``).

    Both are refused when the output error differs from least squares on ``mu_d`` or
    ``J`` by more than 3 combined std (``output_error.disagreement``): it did not
    follow the windows. Its full result is under ``diagnostics["oe"]``.
    """
    missing = [n for n in STRIBECK if not out.identified[n]]
    loose = [n for n in STRIBECK if out.identified[n] and n in out.cov_names
             and out.std[n] and out.std[n] > OE_FLOOR[n] * abs(out.params[n])]  # fmt: skip
    one_way = _one_way(ls) if loose else None
    if one_way:
        loose = []
    if not missing and not loose:
        why = one_way or "their std at or below its floor"
        why = f"mu_s and epsilon identified without it, {why}"
        return out.with_diagnostics(oe={"fitted": False, "why": why})
    oe = OutputErrorEstimator().fit(runs, prior, reference=ls)
    found = [n for n in missing if oe.identified_[n]]
    names = list(oe.cov_names_) if oe.cov_ is not None else []
    shared = [n for n in loose if oe.identified_[n] and n in names]
    off = disagreement(oe.diagnostics_.get("cross_check", {}))
    refused = None
    if off and (found or shared):
        refused = (f"it differs from least squares on {off[0]} by {off[1]:+.1f} combined "
                   "std, so its windows' plant did not follow this log: not trusted")  # fmt: skip
        found, shared = [], []
    diag = {**oe.diagnostics_, "params": dict(oe.params_), "std": dict(oe.std_),
            "identified": dict(oe.identified_), "asked": missing, "filled": found,
            "intersected": shared, "refused": refused}  # fmt: skip
    if one_way:
        diag["intersection_skipped"] = one_way
    if shared:
        before = {n: (out.params[n], out.std[n]) for n in shared}
        oe_est = Estimate(params=dict(oe.params_), identified=dict(oe.identified_),
                          cov=oe.cov_, cov_names=names)  # fmt: skip
        try:
            out, w = fuse(out, oe_est, shared)
            diag.update(intersection_weight=w, before_intersection=before)
        except ValueError as e:  # a degenerate block: least squares' curve stays
            diag.update(intersected=[], intersection_skipped=str(e))
    out = out.with_diagnostics(oe=diag)
    if not found:
        if missing:
            reasons = {n: f"{out.reasons[n]}; output error: "
                          f"{refused or oe.reasons_.get(n, 'not identified')}"
                       for n in missing}  # fmt: skip
            out = dataclasses.replace(out, reasons={**out.reasons, **reasons})
        return out
    if all(n in names for n in found):
        idx = [names.index(n) for n in found]
        cov = oe.cov_[np.ix_(idx, idx)]
    else:  # no covariance from the fit: its variances alone
        cov = np.diag([oe.std_[n] ** 2 for n in found])
    fill = Estimate(
        params={n: float(oe.params_[n]) for n in found},
        std={n: _clean(oe.std_[n]) for n in found},
        identified=dict.fromkeys(found, True),
        cov=cov,
        cov_names=found,
    )
    return merge(out, fill)


def _one_way(ls: LeastSquaresEstimator) -> str | None:
    """Why ``ls+oe`` does not intersect on this log, or None: slow sliding one way.

    Least squares' slow steady sliding (``diagnostics_["slow_sliding_s"]``) below
    ``INTERSECT_MIN_SLOW_S`` in either direction: outside the logs the output error's
    floor was measured on.
    """
    plus, minus = ls.diagnostics_["slow_sliding_s"]  # every fit sets it
    if min(plus, minus) >= INTERSECT_MIN_SLOW_S:
        return None
    return (f"least squares' std kept: it used {plus:.1f} s of slow steady sliding "
            f"moving + and {minus:.1f} s moving -, under {INTERSECT_MIN_SLOW_S:g} s one way, "
            "where the output error's floor was not measured")  # fmt: skip


def _with_breakaway(out: Estimate, runs: Sequence[Run], prior: PlantParams) -> Estimate:
    """mu_s (and epsilon) from a breakaway test, merged into the least-squares ones.

    The onsets (eqs 11/13, ``BreakawayEstimator``) give a first mu_s; the run-up fit
    (``RunupEstimator``, output error through the breakaway itself) refines it and
    adds epsilon, on the least-squares estimate of the rest. The test's values
    enter by :func:`~calib.estimators.result.merge` (inverse variance where least
    squares identified the parameter too; separate data, so uncorrelated).
    """
    b = BreakawayEstimator().fit(runs, prior)
    out = out.with_diagnostics(breakaway={
        "params": b.params_, "std": b.std_, "identified": b.identified_,
        "reasons": b.reasons_, **b.diagnostics_,
    })  # fmt: skip
    if not any(b.identified_.values()):
        return out
    found = {n: (b.params_[n], b.std_[n]) for n in b.identified_ if b.identified_[n]}
    # the run-up fit holds mu_d, J and C at the least-squares values: only if the data
    # pin them down. Judged on their std before least squares' systematic checks: the
    # whole std enters the run-up's covariance as a consider term (``held`` below), and
    # a check that is conservative on an excitation log (the filter's, 5 % of C_alpha
    # where the error is 0.6 %) must not cost the run-ups (docs/estimators.md)
    tight = out.diagnostics.get("ls", {}).get("std_before_checks", {})
    loose = [n for n, rel in CONTEXT_REL.items()
             if not (out.identified[n] and tight.get(n) is not None
                     and tight[n] <= rel * abs(out.params[n]))]  # fmt: skip
    note = ""  # why epsilon, left to the prior, still is
    if all(b.identified_.values()) and loose:
        note = (
            f"breakaway run-ups not fitted: they need {', '.join(loose)} pinned down by a "
            "motion log (give the breakaway test together with one)"
        )
        out = out.with_diagnostics(runup={"fitted": False, "why": note})
    elif all(b.identified_.values()):
        start = {n: v for n, v in out.params.items() if n in ESTIMATED}
        start.update({n: v for n, (v, _) in found.items()})
        held = {n: out.std[n] for n in CONTEXT_REL if out.std[n] is not None}
        r = RunupEstimator().fit(runs, prior.with_values(**start), held)
        out = out.with_diagnostics(runup={"params": r.params_, "std": r.std_,
                                          "identified": r.identified_, "reasons": r.reasons_,
                                          **r.diagnostics_})  # fmt: skip
        found.update({n: (r.params_[n], r.std_[n]) for n, ok in r.identified_.items() if ok})
        if not r.identified_.get("epsilon", True):
            note = f"breakaway run-ups: {r.reasons_['epsilon']}"
    if note and not out.identified["epsilon"]:
        out = dataclasses.replace(
            out, reasons={**out.reasons, "epsilon": f"{out.reasons['epsilon']}; {note}"}
        )
    test = Estimate(
        params={n: v for n, (v, _) in found.items()},
        std={n: s for n, (_, s) in found.items()},
        identified=dict.fromkeys(found, True),
        cov=np.diag([s**2 for _, s in found.values()]),
        cov_names=list(found),
    )
    return merge(out, test)

"""The mismatch matrix of issue 13: estimates on logs the estimators were not tuned to.

Per cell of :data:`calib.sim.mismatch.MATRIX` and seed, :func:`run_cell` simulates
an ordinary closed-loop log (:func:`calib.sim.mismatch.operation_log`, the
controller on the prior file, the truth the cell's) and estimates with
:func:`calib.estimators.api.estimate` (least squares as ``calibrate`` runs it, and
the EKF). :func:`summarize` gives per parameter: the identified fraction, the
mean and largest error (%), the rms of ``z = (estimate - truth) / reported std``
over the identified seeds and the coverage (fraction of them with ``|z| <= 3``).
:func:`failures` checks the issue's criteria (:data:`TOLERANCE`, :data:`MAX_RMS_Z`,
:data:`MIN_COVERAGE`). The tests (``tests/test_mismatch_matrix.py``, a few seeds)
and the benchmark (``benchmarks/bench_estimators.py --matrix``, 20 or more) both
call these.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.estimators.api import estimate
from calib.estimators.ekf import TRACKED
from calib.estimators.parameters import ESTIMATED
from calib.model.params import ParameterFile
from calib.sim.mismatch import Mismatch, operation_log, slow_sliding

#: the issue's criteria, for every identified parameter in every cell
MAX_RMS_Z = 1.5
MIN_COVERAGE = 0.95  # fraction of seeds with |z| <= 3
Z_LIMIT = 3.0
#: relative error every identified estimate must be within (issue 13, deliverable 4);
#: ``C_alpha``/``C_beta`` "within 10 % or not identified"
TOLERANCE = {
    "mu_d_alpha": 0.005,
    "mu_d_beta": 0.005,
    "mu_s_alpha": 0.03,
    "mu_s_beta": 0.03,
    "epsilon": 0.15,
    "C_alpha": 0.10,
    "C_beta": 0.10,
}
#: identified in every seed of a cell whose slow sliding is steady (deliverable 1:
#: "mu_s within 3 %, epsilon within 15 %, both identified"); mu_d always
MUST_IDENTIFY_STEADY = ("mu_s_alpha", "mu_s_beta", "mu_d_alpha", "mu_d_beta", "epsilon")
#: ... in every such seed that slides slowly both ways for at least this long, s
#: (``slow_sliding``'s ``slow_s_each_way``). The two worms' Stribeck excesses enter
#: eq (7) with direction-dependent weights: one direction alone cannot separate them,
#: and least squares rightly refuses (nominal cell, 20 seeds: the three refused
#: seeds slide slowly 1.2 to 1.7 s one way, every identified one 4.8 s or more;
#: docs/estimators.md). A log with less must be refused with its slow sliding named.
MIN_SLOW_S_EACH_WAY = 3.0
#: the EKF offers mu_d only; its criterion is the honesty one (deliverable 5)
EKF_PARAMS = tuple(n for n in TRACKED if n.startswith("mu_d"))
ESTIMATORS = ("ls", "ekf")


@dataclass(frozen=True)
class CellResult:
    """One cell and seed: the truth, each estimator's output and the log's sliding."""

    case: str
    seed: int
    truth: dict[str, float]
    estimates: dict[str, dict[str, Any]]  # estimator -> params, std, identified
    sliding: dict[str, float]


def run_cell(
    case: Mismatch,
    seed: int,
    prior_file: ParameterFile,
    estimators: Sequence[str] = ESTIMATORS,
    duration: float = 60.0,
) -> CellResult:
    """Simulate the cell's log for ``seed`` (``duration`` s) and estimate on it."""
    res = operation_log(case, prior_file, seed, duration)
    truth = case.truth(prior_file.plant)
    out: dict[str, dict[str, Any]] = {}
    for name in estimators:
        e = estimate([res.run], prior_file.plant, name)
        out[name] = {k: dict(e[k]) for k in ("params", "std", "identified")}
    return CellResult(
        case=case.name,
        seed=seed,
        truth={n: float(getattr(truth, n)) for n in ESTIMATED},
        estimates=out,
        sliding=slow_sliding(res),
    )


def _params(estimator: str) -> tuple[str, ...]:
    return EKF_PARAMS if estimator == "ekf" else ESTIMATED


def summarize(results: Sequence[CellResult], estimator: str) -> dict[str, dict[str, float]]:
    """Per parameter over the seeds of one cell (``results``): the matrix's statistics.

    ``identified`` (fraction of seeds), ``mean_error_pct`` and ``max_abs_error_pct``
    (relative to the truth, identified seeds), ``rms_z`` and ``coverage`` (fraction
    of the identified seeds with ``|z| <= 3``); NaN where no seed identified it.
    ``z`` is NaN (and counts as not covered) for an identified value without std.
    ``identified_both_ways``: the identified fraction of the seeds that slide slowly
    both ways (:data:`MIN_SLOW_S_EACH_WAY`; NaN if none), ``one_way_seeds`` how many
    do not.
    """
    out: dict[str, dict[str, float]] = {}
    both = [r for r in results if r.sliding["slow_s_each_way"] >= MIN_SLOW_S_EACH_WAY]
    for n in _params(estimator):
        got = [r for r in results if r.estimates[estimator]["identified"].get(n)]
        ok = [r for r in both if r.estimates[estimator]["identified"].get(n)]
        row = {"identified": len(got) / max(len(results), 1), "seeds": float(len(results)),
               "identified_both_ways": len(ok) / len(both) if both else np.nan,
               "one_way_seeds": float(len(results) - len(both))}  # fmt: skip
        if got:
            truth = np.array([r.truth[n] for r in got])
            est = np.array([r.estimates[estimator]["params"][n] for r in got])
            std = np.array([r.estimates[estimator]["std"][n] or np.nan for r in got], float)
            err = est / truth - 1.0
            z = (est - truth) / std
            row.update(
                mean_error_pct=100.0 * float(err.mean()),
                max_abs_error_pct=100.0 * float(np.abs(err).max()),
                rms_z=float(np.sqrt(np.mean(z**2))),
                coverage=float(np.mean(np.abs(z) <= Z_LIMIT)),
            )
        else:
            row.update(
                mean_error_pct=np.nan, max_abs_error_pct=np.nan, rms_z=np.nan, coverage=np.nan
            )
        out[n] = row
    return out


def failures(
    case: Mismatch, stats: dict[str, dict[str, float]], estimator: str, parameter: str
) -> list[str]:
    """The issue's criteria that ``parameter`` misses in this cell ([] if none).

    Least squares (``ls``, and ``ls+oe``, its Stribeck curve filled by the output
    error): identified in every seed where required (the seeds of steady
    cells that slide slowly both ways, :data:`MUST_IDENTIFY_STEADY`); if identified,
    ``rms z <= 1.5``, ``|z| <= 3`` in at least 95 % of the seeds and every estimate
    within :data:`TOLERANCE`. EKF (``mu_d`` only): the honesty criteria, ``rms z``
    and coverage.
    """
    s = stats[parameter]
    bad: list[str] = []
    if estimator == "ekf" and s["identified"] < 1.0:
        bad.append(f"identified in {100 * s['identified']:.0f} % of the seeds (all required)")
    ls_like = estimator in ("ls", "ls+oe")  # least squares, with or without the fill
    steady = ls_like and case.steady is True and parameter in MUST_IDENTIFY_STEADY
    if steady and not s["identified_both_ways"] >= 1.0:  # NaN: no seed slides both ways
        bad.append(f"identified in {100 * s['identified_both_ways']:.0f} % of the seeds that "
                   "slide slowly both ways (all required)")  # fmt: skip
    if s["identified"] == 0.0:
        return bad
    if not s["rms_z"] <= MAX_RMS_Z:
        bad.append(f"rms z {s['rms_z']:.2f} > {MAX_RMS_Z}")
    if not s["coverage"] >= MIN_COVERAGE:
        bad.append(f"|z| <= 3 in {100 * s['coverage']:.0f} % of the seeds (< 95 %)")
    tol = TOLERANCE.get(parameter) if ls_like else None
    if tol is not None and not s["max_abs_error_pct"] <= 100.0 * tol:
        bad.append(f"error up to {s['max_abs_error_pct']:.2f} % (> {100 * tol:g} %)")
    return bad


def table(
    cells: Sequence[Mismatch], stats: dict[str, dict[str, dict[str, dict[str, float]]]]
) -> list[str]:
    """Markdown rows: per estimator, parameter and cell, the matrix's statistics.

    ``stats[estimator][cell name]`` is :func:`summarize`'s output; criteria missed
    are marked in the last column.
    """

    def f(x: float, fmt: str) -> str:
        return "" if not np.isfinite(x) else format(x, fmt)

    rows = [
        "| estimator | parameter | cell | identified | identified, both ways (one-way seeds) "
        "| mean error % | max abs error % | rms z | coverage (abs z <= 3) | criteria missed |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for est, per_cell in stats.items():
        for n in _params(est):
            for case in cells:
                s = per_cell[case.name][n]
                miss = "; ".join(failures(case, per_cell[case.name], est, n))
                rows.append(
                    f"| {est} | {n} | {case.name} | {100 * s['identified']:.0f} % "
                    f"| {f(100 * s['identified_both_ways'], '.0f')} % "
                    f"({s['one_way_seeds']:.0f}) "
                    f"| {f(s['mean_error_pct'], '+.2f')} | {f(s['max_abs_error_pct'], '.2f')} "
                    f"| {f(s['rms_z'], '.2f')} | {f(100 * s['coverage'], '.0f')} "
                    f"| {miss or 'none'} |"
                )
    return rows

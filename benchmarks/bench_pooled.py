"""Pooled logs against single ones: more data must not make a biased estimate look certain.

    python benchmarks/bench_pooled.py [--triples 10] [--processes 2]

Issue 13, deliverable 3's acceptance ("pooled logs stay within 3 std"). The issue's
report: pooling three logs shrank the std by sqrt(3) but not the error, and 10 of
24 identified values were then beyond 3 std. Per cell of a subset of the mismatch
matrix (``CELLS``) and triple ``k``, the logs of seeds ``3k, 3k+1, 3k+2`` (60 s
each, as in the matrix) are estimated together by the jobs' estimator
(``api.estimate(runs, prior, "ls+oe")``) and the EKF, Table 1 prior. The
matrix's statistics (``calib.estimators.matrix.summarize``) over the triples, and
per parameter the median ratio of the pooled reported std to the mean of the three
single-log ones (1/sqrt(3) = 0.58 if the std were statistical alone; the
systematic parts, the method floor and the frozen parameters' consider part do not
shrink with more data). A triple counts as sliding slowly both ways when the sum over its logs of
each log's shorter way is at least ``MIN_SLOW_S_EACH_WAY`` (a lower bound of the
pooled time each way). Results go to the section "Pooled logs" of
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.estimators.api import JOB_ESTIMATOR, estimate
from calib.estimators.matrix import CellResult, summarize, table
from calib.estimators.parameters import ESTIMATED
from calib.model.params import load_params
from calib.sim.mismatch import MATRIX, operation_log, slow_sliding

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
#: the cells where a frozen, stale parameter or the rig biases the most (the
#: matrix's misses and its stick-slip cell), and the nominal one
CELLS = tuple(
    c for c in MATRIX
    if c.name in ("nominal", "velocity from the worm encoders", "torque skew -0.25 sample",
                  "mu_s/mu_d x1.15", "epsilon x0.5", "stick-slip (20 000-count link encoder)")
)  # fmt: skip


def _one(job: tuple[int, int, tuple[str, ...]]) -> tuple[CellResult, dict[str, dict]]:
    """Cell ``c``, triple ``k``: the pooled estimates, and per estimator and parameter
    the pooled std over the single logs' mean std."""
    c, k, estimators = job
    pf = load_params(TABLE1)
    case = CELLS[c]
    sims = [operation_log(case, pf, seed) for seed in (3 * k, 3 * k + 1, 3 * k + 2)]
    runs = [s.run for s in sims]
    estimates, ratio = {}, {}
    for name in estimators:
        pooled = estimate(runs, pf.plant, name)
        singles = [estimate([r], pf.plant, name) for r in runs]
        ratio[name] = {}
        for n in ESTIMATED:
            one = [s.std[n] for s in singles if s.identified[n] and s.std[n]]
            if pooled.identified[n] and pooled.std[n] and len(one) == len(singles):
                ratio[name][n] = float(pooled.std[n] / np.mean(one))
        estimates[name] = {key: dict(pooled[key]) for key in ("params", "std", "identified")}
    truth = case.truth(pf.plant)
    sliding = [slow_sliding(s) for s in sims]
    result = CellResult(
        case=case.name,
        seed=k,
        truth={n: float(getattr(truth, n)) for n in ESTIMATED},
        estimates=estimates,
        sliding={"slow_s_each_way": float(sum(s["slow_s_each_way"] for s in sliding))},
    )
    return result, ratio


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--triples", type=int, default=10)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--estimators", default=f"{JOB_ESTIMATOR},ekf",
                    help="comma-separated, of ls, ekf, ls+oe")  # fmt: skip
    args = ap.parse_args()
    estimators = tuple(args.estimators.split(","))
    jobs = [(c, k, estimators) for c in range(len(CELLS)) for k in range(args.triples)]
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    with ProcessPoolExecutor(args.processes) as pool:
        out = list(pool.map(_one, jobs))
    wall = time.perf_counter() - t0
    stats = {est: {case.name: summarize([r for r, _ in out if r.case == case.name], est)
                   for case in CELLS}
             for est in estimators}  # fmt: skip
    shrink = []
    for est in estimators:
        for case in CELLS:
            for n in ESTIMATED:
                got = [q[est][n] for r, q in out if r.case == case.name and n in q[est]]
                if got:
                    span = f"{min(got):.2f}-{max(got):.2f}"
                    shrink.append(f"| {est} | {case.name} | `{n}` | {len(got)} "
                                  f"| {np.median(got):.2f} | {span} |")  # fmt: skip
    body = "\n".join([
        f"`python benchmarks/bench_pooled.py --triples {args.triples} --processes "
        f"{args.processes} --estimators {args.estimators}`: {len(CELLS)} cells of the "
        f"mismatch matrix x {args.triples} triples; triple k pools the cell's 60 s logs "
        "of seeds 3k, 3k+1, 3k+2 into one `calib.estimators.api.estimate(runs, prior, "
        f"name)` ({JOB_ESTIMATOR}: the jobs' estimator), Table 1 prior; the truth the "
        "cell's. "
        f"{wall:.0f} s wall with {args.processes} processes (1-minute load average "
        f"{load0:.2f} before, {os.getloadavg()[0]:.2f} after, on 2 shared cores).",
        "",
        "The matrix's statistics over the triples (`matrix.summarize`; a 'seed' is a "
        "triple; 'both ways': the sum of its logs' shorter slow way is at least 3 s) "
        "and the issue's criteria missed (`matrix.failures`):",
        "",
        *table(CELLS, stats),
        "",
        "Pooled reported std over the mean of the three single-log ones, where all four "
        "identified the parameter (1/sqrt(3) = 0.58 for a purely statistical std):",
        "",
        "| estimator | cell | parameter | triples | median ratio | range |",
        "| --- | --- | --- | --- | --- | --- |",
        *shrink,
    ])  # fmt: skip
    write_section("Pooled logs", body)
    print(body)


if __name__ == "__main__":
    main()

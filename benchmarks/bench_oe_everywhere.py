"""The output error's Stribeck curve where least squares identifies one too (not adopted).

    python benchmarks/bench_oe_everywhere.py [--cells NAME,NAME,...] [--seeds 20]

``ls+oe`` runs the output error only where least squares leaves the Stribeck curve at
the prior. This measures what it would give on the other logs: per mismatch-matrix
cell and seed, least squares as ``calibrate`` runs it and the output error started
from it (``OutputErrorEstimator().fit(runs, prior, reference=ls)``), and their
inverse-variance combination where both identify a parameter. The combination
treats the two as independent, which they are not (one log): its std is a lower
bound, so read its z as optimistic. Per cell and parameter: identified seeds, mean
and largest error, rms z, coverage (|z| <= 3), and the seeds whose cross-check
refuses (``output_error.disagreement``, the ``ls+oe`` gate). Results go to the
section "Output error where least squares has the curve too" of RESULTS.md.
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

from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OutputErrorEstimator, disagreement
from calib.estimators.parameters import prior_std
from calib.model.params import load_params
from calib.sim.mismatch import MATRIX, operation_log

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
DEFAULT_CELLS = ("nominal", "velocity from the worm encoders", "torque skew -0.25 sample",
                 "epsilon x0.5")  # fmt: skip
NAMES = ("mu_s_alpha", "mu_s_beta", "epsilon", "mu_d_alpha", "mu_d_beta")


def _one(job: tuple[int, int]) -> dict:
    cell, seed = job
    pf = load_params(TABLE1)
    case = MATRIX[cell]
    run = operation_log(case, pf, seed).run
    ls = LeastSquaresEstimator().fit([run], pf.plant, prior_std(pf))
    oe = OutputErrorEstimator().fit([run], pf.plant, reference=ls)

    def values(e) -> dict[str, tuple[float, float, bool]]:
        return {n: (e.params_[n], e.std_[n], bool(e.identified_[n])) for n in NAMES}

    truth = case.truth(pf.plant)
    refused = disagreement(oe.diagnostics_.get("cross_check", {})) is not None
    return {"cell": case.name, "seed": seed, "truth": {n: getattr(truth, n) for n in NAMES},
            "ls": values(ls), "oe": values(oe), "refused": refused}  # fmt: skip


def _estimate(r: dict, key: str, n: str) -> tuple[float, float] | None:
    if key != "combined":
        v, sd, ok = r[key][n]
        return (v, sd) if ok else None
    a, b = _estimate(r, "ls", n), _estimate(r, "oe", n)
    if a is None or b is None:
        return None
    w = np.array([a[1], b[1]]) ** -2.0
    return float((w[0] * a[0] + w[1] * b[0]) / w.sum()), float(w.sum() ** -0.5)


def _row(cell: str, n: str, key: str, rs: list[dict]) -> str:
    got = [(r, e) for r in rs if (e := _estimate(r, key, n)) is not None]
    if not got:
        return f"| {cell} | `{n}` | {key} | 0 | | | | |"
    err = np.array([e[0] / r["truth"][n] - 1.0 for r, e in got])
    z = np.array([(e[0] - r["truth"][n]) / e[1] for r, e in got])
    return (f"| {cell} | `{n}` | {key} | {len(got)} | {100 * err.mean():+.2f} "
            f"| {100 * np.abs(err).max():.2f} | {np.sqrt(np.mean(z**2)):.2f} "
            f"| {100 * np.mean(np.abs(z) <= 3):.0f} |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=str, default=",".join(DEFAULT_CELLS))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args()
    names = [c.name for c in MATRIX]
    cells = [names.index(c) for c in args.cells.split(",")]
    jobs = [(c, s) for c in cells for s in range(args.seeds)]
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    with ProcessPoolExecutor(args.processes) as pool:
        results = list(pool.map(_one, jobs))
    wall = time.perf_counter() - t0
    rows = []
    for c in cells:
        rs = [r for r in results if r["cell"] == names[c]]
        for n in NAMES:
            rows += [_row(names[c], n, key, rs) for key in ("ls", "oe", "combined")]
        rows.append(f"| {names[c]} | cross-check refuses | | {sum(r['refused'] for r in rs)} "
                    f"of {len(rs)} | | | | |")  # fmt: skip
    body = "\n".join([
        f"`python benchmarks/bench_oe_everywhere.py --cells {args.cells} --seeds "
        f"{args.seeds}`: per cell and seed a 60 s closed-loop log of ordinary use "
        "(`calib.sim.mismatch.operation_log`, Table 1 controller and prior), least "
        "squares as `calibrate` runs it, the output error started from it, and their "
        "inverse-variance combination where both identify the parameter (as if "
        "independent: its std is a lower bound). Not what `ls+oe` does: it runs the "
        "output error only where least squares leaves the curve at the prior. "
        f"{wall:.0f} s wall with {args.processes} processes (load average {load0:.2f} "
        f"before, {os.getloadavg()[0]:.2f} after).",
        "",
        "| cell | parameter | estimate | identified seeds | mean error % | max abs error % "
        "| rms z | coverage % |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
    ])  # fmt: skip
    write_section("Output error where least squares has the curve too", body)
    print(body)


if __name__ == "__main__":
    main()

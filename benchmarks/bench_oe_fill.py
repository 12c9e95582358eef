"""Output error where least squares refuses mu_s / epsilon (issue 13, deliverables 1-2).

    python benchmarks/bench_oe_fill.py [--cells 0,12,10,6,1] [--seeds 0-11] [--out rows.jsonl]
    python benchmarks/bench_oe_fill.py --summarize rows.jsonl [--no-write]

Per cell of ``calib.sim.mismatch.MATRIX`` and seed: the 60 s closed-loop operation
log of the mismatch matrix (``operation_log``, prior and controller on Table 1),
least squares as ``calibrate`` runs it, then the multiple-shooting output error
started from and cross-checked against it (``OutputErrorEstimator(reference=ls)``,
as ``--estimator oe``). One JSON row per log: each estimator's error (%) and
z = (estimate - truth) / std for mu_s, epsilon and mu_d, the output error's
diagnostics and wall times. The summary asks: where least squares leaves mu_s or
epsilon unidentified, would the output error's value meet the issue's criteria
(mu_s within 3 %, epsilon within 15 %, |z| <= 3)? Results go to
benchmarks/RESULTS.md, "Output error where least squares refuses". Every random
number is seeded (the log's seed); the estimators are deterministic.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from _results import write_section

from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OutputErrorEstimator
from calib.estimators.parameters import prior_std
from calib.model.params import load_params
from calib.sim.mismatch import MATRIX, operation_log

PRIOR_FILE = Path("datasets/params/paper-table1.yaml")
NAMES = ("mu_s_alpha", "mu_s_beta", "epsilon", "mu_d_alpha", "mu_d_beta")
STRIBECK = ("mu_s_alpha", "mu_s_beta", "epsilon")
#: issue 13's accuracy criteria (calib.estimators.matrix.TOLERANCE)
TOL = {"mu_s_alpha": 3.0, "mu_s_beta": 3.0, "epsilon": 15.0, "mu_d_alpha": 0.5,
       "mu_d_beta": 0.5}  # fmt: skip


def row(cell: int, seed: int) -> dict:
    """One log: least squares and output error, errors (%) and z per parameter."""
    pf = load_params(PRIOR_FILE)
    case = MATRIX[cell]
    truth = case.truth(pf.plant)
    res = operation_log(case, pf, seed, 60.0)
    t0 = time.perf_counter()
    ls = LeastSquaresEstimator().fit([res.run], pf.plant, prior_std(pf))
    t1 = time.perf_counter()
    oe = OutputErrorEstimator().fit([res.run], pf.plant, reference=ls)
    t2 = time.perf_counter()
    out: dict = {"cell": case.name, "seed": seed, "t_ls": round(t1 - t0, 1),
                 "t_oe": round(t2 - t1, 1)}  # fmt: skip
    for n in NAMES:
        tv = getattr(truth, n)

        def err(est, n=n, tv=tv):
            if not est.identified_[n]:
                return None
            return (round((est.params_[n] / tv - 1) * 100, 2),
                    round((est.params_[n] - tv) / est.std_[n], 2))  # fmt: skip

        out[n] = {"ls": err(ls), "oe": err(oe)}
    out["oe_diag"] = {k: v for k, v in oe.diagnostics_.items() if isinstance(v, int | float)}
    return out


def summarize(rows: list[dict]) -> str:
    """The RESULTS.md section body of ``rows``."""
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    lines = [
        "| cell | logs | LS refused mu_s or epsilon | OE filled them | mu_s within 3 % | "
        "epsilon within 15 % | all abs z <= 3 | OE mu_d within 0.5 % / abs z <= 3 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in cells:
        rs = [r for r in rows if r["cell"] == c]
        refused = [r for r in rs if any(r[n]["ls"] is None for n in STRIBECK)]
        filled = [r for r in refused if all(r[n]["oe"] is not None for n in STRIBECK)]
        mu_s = sum(all(abs(r[n]["oe"][0]) <= 3.0 for n in STRIBECK[:2]) for r in filled)
        eps = sum(abs(r["epsilon"]["oe"][0]) <= 15.0 for r in filled)
        z = sum(all(abs(r[n]["oe"][1]) <= 3.0 for n in STRIBECK) for r in filled)
        mu_d = [r[n]["oe"] for r in rs for n in ("mu_d_alpha", "mu_d_beta") if r[n]["oe"]]
        md = (f"{sum(abs(e) <= 0.5 for e, _ in mu_d)} / {sum(abs(zz) <= 3 for _, zz in mu_d)}"
              f" of {len(mu_d)}")  # fmt: skip
        lines.append(f"| {c} | {len(rs)} | {len(refused)} | {len(filled)} | {mu_s} | {eps} | "
                     f"{z} | {md} |")  # fmt: skip
    worst = [(r["cell"], r["seed"], n, *r[n]["oe"]) for r in rows for n in STRIBECK
             if r[n]["ls"] is None and r[n]["oe"] is not None
             and (abs(r[n]["oe"][0]) > TOL[n] or abs(r[n]["oe"][1]) > 3.0)]  # fmt: skip
    lines += ["", "Filled values that miss a criterion (cell, seed, parameter: error %, z):", ""]
    lines += [f"- {c}, seed {s}, `{n}`: {e:+.2f} %, z {zz:+.2f}" for c, s, n, e, zz in worst]
    t = [r["t_oe"] for r in rows]
    lines += ["", f"Output-error fit per 60 s log: median {np.median(t):.1f} s, largest "
              f"{max(t):.1f} s (shared machine)."]  # fmt: skip
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", default="0,12,10,6,1")
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--out", type=Path, default=Path("oe_fill_rows.jsonl"))
    ap.add_argument("--summarize", type=Path, default=None, help="rows written before")
    ap.add_argument("--no-write", action="store_true", help="print only")
    a = ap.parse_args()
    if a.summarize is None:
        with a.out.open("a") as f:
            for c in (int(x) for x in a.cells.split(",")):
                for s in _seeds(a.seeds):
                    f.write(json.dumps(row(c, s)) + "\n")
                    f.flush()
        src = a.out
    else:
        src = a.summarize
    rows = [json.loads(line) for line in src.read_text().splitlines() if line.strip()]
    body = summarize(rows)
    print(body)
    if not a.no_write:
        write_section("Output error where least squares refuses", body)


if __name__ == "__main__":
    main()

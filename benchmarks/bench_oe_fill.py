"""Output error where least squares refuses mu_s / epsilon (issue 13, deliverables 1-2).

    python benchmarks/bench_oe_fill.py [--cells 0-12] [--seeds 0-19] [--processes 2]
                                       [--out rows.jsonl]
    python benchmarks/bench_oe_fill.py --summarize rows.jsonl [--no-write]

Per cell of ``calib.sim.mismatch.MATRIX`` and seed: the 60 s closed-loop operation
log of the mismatch matrix (``operation_log``, prior and controller on Table 1),
estimated as ``calibrate --estimator ls+oe`` does (``estimate(runs, prior,
"ls+oe")``): least squares and the breakaway estimates, then, where those left
``mu_s`` or ``epsilon`` at the prior, the multiple-shooting output error started
from least squares, whose Stribeck curve is taken unless it disagrees with least
squares on ``mu_d`` or ``J`` (``output_error.disagreement``). One JSON row per log:
the final estimate's and the output error's error (%) and z = (estimate - truth) /
std for mu_s, epsilon and mu_d, what was asked, filled and refused, and the wall
time. The summary asks: where the output error fills the Stribeck curve, does it
meet the issue's criteria (mu_s within 3 %, epsilon within 15 %, |z| <= 3), and
what would the fills the cross-check refused have been? Results go to
benchmarks/RESULTS.md, "Output error where least squares refuses". Every random
number is seeded (the log's seed); the estimators are deterministic.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from _results import write_section

from calib.estimators.api import estimate
from calib.estimators.parameters import prior_std
from calib.model.params import load_params
from calib.sim.mismatch import MATRIX, operation_log

PRIOR_FILE = Path("datasets/params/paper-table1.yaml")
NAMES = ("mu_s_alpha", "mu_s_beta", "epsilon", "mu_d_alpha", "mu_d_beta")
STRIBECK = ("mu_s_alpha", "mu_s_beta", "epsilon")
#: issue 13's accuracy criteria (calib.estimators.matrix.TOLERANCE)
TOL = {"mu_s_alpha": 3.0, "mu_s_beta": 3.0, "epsilon": 15.0, "mu_d_alpha": 0.5,
       "mu_d_beta": 0.5}  # fmt: skip


def _err(value: float, std: float | None, truth: float) -> list[float]:
    z = (value - truth) / std if std else float("nan")
    return [round((value / truth - 1.0) * 100.0, 2), round(z, 2)]


def row(job: tuple[int, int]) -> dict:
    """One log: ``ls+oe`` as calibrate runs it; errors (%) and z per parameter."""
    cell, seed = job
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    pf = load_params(PRIOR_FILE)
    case = MATRIX[cell]
    truth = case.truth(pf.plant)
    res = operation_log(case, pf, seed, 60.0)
    t0 = time.perf_counter()
    e = estimate([res.run], pf.plant, "ls+oe", prior_std(pf))
    oe = e.diagnostics.get("oe", {})
    out: dict = {"cell": case.name, "seed": seed, "t": round(time.perf_counter() - t0, 1),
                 "asked": oe.get("asked", []), "filled": oe.get("filled", []),
                 "refused": oe.get("refused")}  # fmt: skip
    for n in NAMES:
        tv = getattr(truth, n)
        final = _err(e.params[n], e.std[n], tv) if e.identified[n] else None
        own = None
        if oe.get("identified", {}).get(n):
            own = _err(oe["params"][n], oe["std"][n], tv)
        out[n] = {"final": final, "oe": own}
    return out


def summarize(rows: list[dict]) -> str:
    """The RESULTS.md section body of ``rows``."""
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    seeds = len({r["seed"] for r in rows})
    lines = [
        f"`python benchmarks/bench_oe_fill.py`: {len(cells)} cells x {seeds} seeds of the "
        "mismatch matrix (60 s closed-loop operation logs, prior and controller on Table 1), "
        "each estimated as `calibrate --estimator ls+oe` does "
        '(`estimate(runs, prior, "ls+oe")`). Where least squares and the breakaway '
        "estimates leave `mu_s` or `epsilon` at the prior, the output "
        "error is fitted; its Stribeck curve fills them unless it differs from least squares "
        "on `mu_d` or `J` by more than 3 combined std (`output_error.disagreement`). Criteria "
        "as issue 13's: `mu_s` within 3 %, `epsilon` within 15 %, |z| <= 3.",
        "",
        "| cell | logs | LS left mu_s or epsilon at the prior | OE identified them | "
        "refused (OE disagrees on mu_d or J) | filled | mu_s within 3 % | epsilon within 15 % "
        "| all abs z <= 3 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in cells:
        rs = [r for r in rows if r["cell"] == c]
        asked = [r for r in rs if r["asked"]]
        found = [r for r in asked if all(r[n]["oe"] for n in r["asked"])]
        refused = [r for r in found if r["refused"]]
        filled = [r for r in asked if r["filled"]]
        mu_s = sum(all(abs(r[n]["final"][0]) <= 3.0 for n in r["filled"] if n != "epsilon")
                   for r in filled)  # fmt: skip
        eps = sum(abs(r["epsilon"]["final"][0]) <= 15.0 for r in filled if "epsilon" in r["filled"])
        z = sum(all(abs(r[n]["final"][1]) <= 3.0 for n in r["filled"]) for r in filled)
        lines.append(f"| {c} | {len(rs)} | {len(asked)} | {len(found)} | {len(refused)} | "
                     f"{len(filled)} | {mu_s} | {eps} | {z} |")  # fmt: skip

    def misses(r: dict, key: str, names: list[str]) -> list[tuple]:
        return [(r["cell"], r["seed"], n, *r[n][key]) for n in names
                if abs(r[n][key][0]) > TOL[n] or abs(r[n][key][1]) > 3.0]  # fmt: skip

    worst = [m for r in rows for m in misses(r, "final", r["filled"])]
    lines += ["", "Filled values that miss a criterion (cell, seed, parameter: error %, z):", ""]
    lines += [f"- {c}, seed {s}, `{n}`: {e:+.2f} %, z {zz:+.2f}" for c, s, n, e, zz in worst]
    lines += [] if worst else ["- none"]
    gone = [r for r in rows if r["refused"]]
    lines += ["", "Fills the cross-check refused (cell, seed: why; what the output error had):", ""]
    for r in gone:
        had = ", ".join(f"`{n}` {r[n]['oe'][0]:+.2f} % (z {r[n]['oe'][1]:+.2f})"
                        for n in r["asked"] if r[n]["oe"])  # fmt: skip
        lines.append(f"- {r['cell']}, seed {r['seed']}: {r['refused'].split(',')[0]}; {had}")
    t = [r["t"] for r in rows if r["asked"]]
    if t:
        lines += ["", f"`ls+oe` per 60 s log where the output error ran: median "
                  f"{np.median(t):.1f} s, largest {max(t):.1f} s."]  # fmt: skip
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", default=f"0-{len(MATRIX) - 1}")
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("oe_fill_rows.jsonl"))
    ap.add_argument("--summarize", type=Path, default=None, help="rows written before")
    ap.add_argument("--no-write", action="store_true", help="print only")
    a = ap.parse_args()
    if a.summarize is None:
        jobs = [(c, s) for c in _seeds(a.cells) for s in _seeds(a.seeds)]
        t0 = time.perf_counter()
        with a.out.open("w") as f, ProcessPoolExecutor(a.processes) as pool:
            for r in pool.map(row, jobs):
                f.write(json.dumps(r) + "\n")
                f.flush()
        print(f"{len(jobs)} logs in {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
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

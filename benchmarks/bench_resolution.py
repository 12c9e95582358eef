"""Least squares' Stribeck curve against the encoders' resolution (``epsilon`` x0.5 cell).

    python benchmarks/bench_resolution.py [--seeds 6,1,3] [--processes 2]

The mismatch matrix's ``epsilon`` x0.5 cell has least squares' worst ``mu_s`` (3.55 %
on seed 6, beyond the issue's 3 %). Each seed's log is simulated twice: with the
cell's encoders (link 2^20 counts, worms 2000) and with encoders 16 and 512 times
finer (link 2^24, worms 2^20); the controller reads the same encoders, so their
counts shape the slow motion itself, not only its record. Least squares as
``calibrate`` runs it (``LeastSquaresEstimator()``, Table 1 prior). Reported per
seed and resolution: the error of ``mu_s`` and ``epsilon``, z against the std
before the systematic checks (``std_before_checks``) and against the reported one,
the quantization check's shift at twice the count, and the output error's error
on the same log (started from least squares). Results go to the section
"Stribeck curve and encoder resolution" of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OutputErrorEstimator
from calib.model.params import load_params
from calib.sim.mismatch import MATRIX, operation_log

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
CELL = next(c for c in MATRIX if c.name == "epsilon x0.5")
FINE = dataclasses.replace(CELL, name="epsilon x0.5, fine encoders", link_counts=2**24,
                           worm_counts=2**20)  # fmt: skip
NAMES = ("mu_s_alpha", "mu_s_beta", "epsilon")
ENCODERS = {False: "link 2^20, worms 2000", True: "link 2^24, worms 2^20"}


def _one(job: tuple[int, bool]) -> list[str]:
    seed, fine = job
    pf = load_params(TABLE1)
    case = FINE if fine else CELL
    truth = case.truth(pf.plant)
    run = operation_log(case, pf, seed).run
    ls = LeastSquaresEstimator().fit([run], pf.plant)
    oe = OutputErrorEstimator().fit([run], pf.plant, reference=ls)
    before = ls.diagnostics_["std_before_checks"]
    shift = (ls.diagnostics_.get("quantization") or {}).get("shift_at_twice_the_count") or {}
    rows = []
    for n in NAMES:
        t = getattr(truth, n)
        label = f"| {seed} | {ENCODERS[fine]} | `{n}` "
        e_oe = (f"{100 * (oe.params_[n] / t - 1):+.2f} ({(oe.params_[n] - t) / oe.std_[n]:+.1f})"
                if oe.identified_[n] else "not identified")  # fmt: skip
        if not ls.identified_[n]:
            rows.append(label + f"| not identified | | | | {e_oe} |")
            continue
        err = ls.params_[n] - t
        q = shift.get(n)
        rows.append(
            label + f"| {100 * err / t:+.2f} | {err / before[n]:+.1f} | {err / ls.std_[n]:+.1f} "
            f"| {'' if q is None else f'{100 * q / t:+.2f}'} | {e_oe} |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=str, default="6,1,3")
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(s, fine) for s in seeds for fine in (False, True)]
    with ProcessPoolExecutor(args.processes) as pool:
        rows = [r for rs in pool.map(_one, jobs) for r in rs]
    body = "\n".join([
        f"`python benchmarks/bench_resolution.py --seeds {args.seeds}`: the mismatch "
        "matrix's `epsilon` x0.5 cell (60 s closed-loop logs of ordinary use, Table 1 "
        "controller and prior), each seed simulated with the cell's encoders and with "
        "encoders 16 (link) and 512 (worms) times finer; the controller reads them too. "
        "`LeastSquaresEstimator()` as `calibrate` runs it. z before the checks: against "
        "the std the fit judges identification on; reported z: against the std with the "
        "systematic checks and the 5 % floor of `mu_s` (4 % of `epsilon`). Quantization "
        "shift: the check's refit at twice the count (half of its excess over noise "
        "enters the std). Output error: `OutputErrorEstimator()` from least squares on "
        "the same log, error % (z), a second look at the same data through the encoders' "
        "crossing times.",
        "",
        "| seed | encoders | parameter | error % | z before the checks | reported z "
        "| quantization shift % | output error % (z) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
    ])  # fmt: skip
    write_section("Stribeck curve and encoder resolution", body)
    print(body)


if __name__ == "__main__":
    main()

"""Output error (multiple shooting) on a 10-minute operation log: time and accuracy.

    python benchmarks/bench_output_error.py [--duration 600] [--seeds 0]

Simulates a closed-loop log of ordinary use (``calib.sim.mismatch.operation_log``,
steady slow sliding, the worn joint with a Stribeck excess 15 % above the prior's
ratio, the Table 1 controller, rig sensors), fits least squares (the start and the
cross-check) and then ``OutputErrorEstimator`` from it, and times each. The numba
kernel is warmed up first (a long-running tool has it cached). Target (issue 13):
the output-error fit on a 10-minute log in 20 s or less. Results go to the section
"Output error (multiple shooting)" of benchmarks/RESULTS.md; every RNG is seeded.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import FITTED, OutputErrorEstimator
from calib.model.params import load_params
from calib.sim.mismatch import Mismatch, operation_log

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
CASE = Mismatch("steady", mu_ratio=1.15)
TARGET_S = 20.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seeds", type=str, default="0")
    args = ap.parse_args()
    pf = load_params(TABLE1)
    truth = CASE.truth(pf.plant)
    warm = operation_log(CASE, pf, seed=99, duration=3.0)
    OutputErrorEstimator(max_windows=4, max_nfev=2).fit([warm.run], pf.plant)
    rows, times = [], []
    for seed in [int(s) for s in args.seeds.split(",")]:
        run = operation_log(CASE, pf, seed=seed, duration=args.duration).run
        t0 = time.perf_counter()
        ls = LeastSquaresEstimator().fit([run], pf.plant)
        t_ls = time.perf_counter() - t0
        t0, c0, load0 = time.perf_counter(), time.process_time(), os.getloadavg()[0]
        oe = OutputErrorEstimator().fit([run], pf.plant, reference=ls)
        t_oe, c_oe = time.perf_counter() - t0, time.process_time() - c0
        times.append((seed, t_ls, t_oe, oe.diagnostics_, c_oe, load0, os.getloadavg()[0]))
        for n in FITTED:
            v, t = oe.params_[n], getattr(truth, n)
            z = (v - t) / oe.std_[n] if oe.identified_[n] else float("nan")
            sd = 100 * oe.std_[n] / t if oe.identified_[n] else float("nan")
            rows.append((seed, n, oe.identified_[n], 100 * (v / t - 1), sd, z))
        print(f"seed {seed}: least squares {t_ls:.1f} s, output error {t_oe:.1f} s "
              f"(CPU {c_oe:.1f} s, load {load0:.1f} -> {os.getloadavg()[0]:.1f})")  # fmt: skip
    lines = [
        f"`python benchmarks/bench_output_error.py --duration {args.duration:g} --seeds "
        f"{args.seeds}`: a {args.duration / 60:g}-minute closed-loop operation log at 600 Hz "
        "(`Mismatch(mu_ratio=1.15)`: steady slow sliding, the worn joint, Stribeck excess "
        "15 % above the prior's ratio, Table 1 controller, rig sensors). Output error "
        "with its defaults, started from and cross-checked against least squares. "
        f"Target: the output-error fit in {TARGET_S:g} s or less. The machine (2 cores) is "
        "shared: CPU s is the fit's process time (both threads), the 1-minute load average "
        "is taken at the fit's start and end. The dampings need a relative std of 5 % "
        "(`parameters.MAX_REL_STD`) and the output error's carry a 15 % floor, so they "
        "are left at the prior (their error the prior's).",
        "",
        "| seed | least squares (s) | output error (s) | its CPU s | load | windows (rest / slow) "
        "| nfev | residual var |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for seed, t_ls, t_oe, d, c_oe, l0, l1 in times:
        lines.append(
            f"| {seed} | {t_ls:.1f} | {t_oe:.1f} | {c_oe:.1f} | {l0:.1f} / {l1:.1f} | "
            f"{d.get('windows')} ({d.get('windows_at_rest')} / {d.get('windows_slow')}) | "
            f"{d.get('optimizer', {}).get('nfev')} | "
            f"{d.get('residual_var_crossings', float('nan')):.2f} |"
        )
    lines += [
        "",
        "| seed | parameter | identified | error % | std % | z |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for seed, n, ok, err, sd, z in rows:
        if ok:
            lines.append(f"| {seed} | `{n}` | yes | {err:+.2f} | {sd:.2f} | {z:+.2f} |")
        else:  # left at the prior: its error is the prior's
            lines.append(f"| {seed} | `{n}` | no (prior) | {err:+.2f} | | |")
    worst = max(t[2] for t in times)
    zs = np.array([z for *_, z in rows if np.isfinite(z)])
    verdict = "meets" if worst <= TARGET_S else "misses"
    load = os.getloadavg()[0]  # the machine is shared: how busy it was
    lines += [
        "",
        f"Slowest output-error fit {worst:.1f} s ({verdict} the {TARGET_S:g} s "
        f"target, load average {load:.1f}); |z| <= 3 for {np.mean(np.abs(zs) <= 3):.0%} of the "
        "identified values.",
    ]
    write_section("Output error (multiple shooting)", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""``calib fleet`` on a local Dask cluster of 1 and of 2 workers (issue 18, deliverable 5).

    python benchmarks/bench_fleet.py [--joints 40] [--duration 600] [--draws 20] [--workers 1,2]
                                     [--fleet DIR] [--estimator ls+oe]

Writes a simulated fleet (``calib.sim.fleet.write_fleet``: joint k's alpha friction
drifted by 30 % * k / n from the worn joint, one ``--duration`` s closed-loop log each,
the worn file as the current one), then runs ``calib.jobs.fleet.run_fleet`` on a fresh
copy of it for each worker count, with ``--estimator`` (default: the jobs',
``JOB_ESTIMATOR``). Reports the wall time, the ratio, and the per-joint
time split (reading, estimating, validating) from the jobs' progress steps, with the
1-minute load average before and after (the machine is shared). Results go to
benchmarks/RESULTS.md, section "Fleet". Every random number is seeded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from _results import write_section

from calib.estimators.api import ESTIMATORS, JOB_ESTIMATOR
from calib.jobs.fleet import JobOptions, load_manifest, run_fleet
from calib.sim.fleet import write_fleet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--joints", type=int, default=40)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--estimator", default=JOB_ESTIMATOR, choices=ESTIMATORS)
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--fleet", type=Path, default=None,
                    help="a fleet folder written before (its fleet.yaml, untouched: each "
                         "run works on a copy); default: write one")  # fmt: skip
    a = ap.parse_args()
    counts = [int(w) for w in a.workers.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        if a.fleet is None:
            template = write_fleet(Path(tmp) / "template", a.joints, a.duration)
        else:
            template = a.fleet / "fleet.yaml"
        t_write = time.perf_counter() - t0
        rows, splits, reasons = [], [], []
        for n in counts:
            root = Path(tmp) / f"w{n}"
            shutil.copytree(template.parent, root)
            load0 = os.getloadavg()[0]
            options = JobOptions(draws=a.draws, estimator=a.estimator)
            r = run_fleet(load_manifest(root / template.name), options, workers=n)
            load1 = os.getloadavg()[0]
            decisions: dict[str, int] = {}
            for j in r.joints:
                decisions[j.decision] = decisions.get(j.decision, 0) + 1
            rows.append((n, r.wall_s, decisions, load0, load1))
            fails = [j for j in r.joints if j.decision == "validation_failed"]
            if fails and not reasons:
                reasons.extend(f"{j.id}: {j.reason}" for j in fails)
            for j in r.joints:
                splits.append((n, j))
            print(f"{n} workers: {r.wall_s:.1f} s {decisions}", flush=True)
    base = rows[0][1]
    lines = [
        f"`python benchmarks/bench_fleet.py --joints {a.joints} --duration {a.duration:g} "
        f"--draws {a.draws} --workers {a.workers} --estimator {a.estimator}`: {a.joints} "
        "simulated joints "
        f"(`calib.sim.fleet.write_fleet`), one {a.duration:g} s log each at 600 Hz, "
        f"recalibrated from the worn file by `run_fleet` on a LocalCluster of single-threaded "
        f"worker processes (each job's validation simulates on its worker's one thread). "
        + (
            f"Writing the fleet took {t_write:.0f} s (not timed below)."
            if a.fleet is None
            else "The fleet was written before (`--fleet`)."
        ),
        "",
        "| workers | wall (s) | ratio to the first | decisions | load before / after |",
        "| --- | --- | --- | --- | --- |",
    ]
    for n, wall, dec, l0, l1 in rows:
        d = ", ".join(f"{k} {v}" for k, v in sorted(dec.items()))
        lines.append(f"| {n} | {wall:.1f} | {base / wall:.2f}x | {d} | {l0:.2f} / {l1:.2f} |")
    lines += ["", "Per-joint time split (mean over the joints, s; 'validating' over the joints "
              "that validated a candidate):", "",
              "| workers | job wall | reading | estimating | validating (n) |",
              "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for n, *_ in rows:
        js = [j for m, j in splits if m == n]
        val = [j.times_s["validating"] for j in js if "validating" in j.times_s]
        lines.append(
            f"| {n} | {np.mean([j.wall_s for j in js]):.1f} | "
            f"{np.mean([j.times_s.get('reading', 0.0) for j in js]):.1f} | "
            f"{np.mean([j.times_s.get('estimating', 0.0) for j in js]):.1f} | "
            f"{np.mean(val) if val else float('nan'):.1f} ({len(val)}) |"
        )
    if reasons:
        lines += ["", f"Joints that ended `validation_failed` (first run, {len(reasons)}):", ""]
        lines += [f"- {r}" for r in reasons]
    body = "\n".join(lines)
    print(body)
    if not a.no_write:
        write_section("Fleet", body)


if __name__ == "__main__":
    main()

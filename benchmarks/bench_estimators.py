"""Estimator speed and statistical honesty (issue 4, deliverables 7 and 8).

    python benchmarks/bench_estimators.py [--seeds 50]

Speed: least squares on a 10-minute 600 Hz log (target 5 s or less) and the EKF's
real-time factor on the same log (target 100x or better).

Honesty: the same 60 s experiment (worn joint, excitation, rig sensors) with
``--seeds`` sensor-noise seeds; per parameter the empirical spread of the
estimates against the mean reported std (should be within 0.7 to 1.5) and the
mean error against the truth (bias). Results go to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.estimators.ekf import DriftEKF
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.parameters import ESTIMATED
from calib.model.params import ParameterFile, PlantParams
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

WORN = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                 mu_d_beta=0.154, C_alpha=0.0013, C_beta=0.0012)  # fmt: skip


def speed() -> list[str]:
    run = simulate(WORN, ParameterFile(), excitation(600.0, 7), 600.0, seed=3).run
    LeastSquaresEstimator().fit([run], PlantParams())  # warm caches
    t0 = time.perf_counter()
    LeastSquaresEstimator().fit([run], PlantParams())
    ls = time.perf_counter() - t0
    t0 = time.perf_counter()
    DriftEKF().fit([run], PlantParams())
    ekf = time.perf_counter() - t0
    return [
        "| estimator | log | wall s | target |",
        "| --- | --- | --- | --- |",
        f"| least squares | 10 min, 600 Hz | {ls:.2f} | 5 s or less |",
        f"| EKF (100 Hz steps) | 10 min, 600 Hz | {ekf:.2f} ({600 / ekf:.0f}x real time) | 100x |",
    ]


def honesty(seeds: int) -> list[str]:
    est = {n: [] for n in ESTIMATED}
    std = {n: [] for n in ESTIMATED}
    ident = {n: 0 for n in ESTIMATED}
    profile = excitation(60.0, 2)
    for seed in range(seeds):
        run = simulate(WORN, ParameterFile(), profile, 60.0, seed=100 + seed).run
        fit = LeastSquaresEstimator().fit([run], PlantParams())
        for n in ESTIMATED:
            if fit.identified_[n]:
                ident[n] += 1
                est[n].append(fit.params_[n])
                std[n].append(fit.std_[n])
    rows = [
        "| parameter | truth | identified in | mean error % | empirical std | mean reported std "
        "| ratio (0.7-1.5) | within 3 std |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for n in ESTIMATED:
        truth = getattr(WORN, n)
        if len(est[n]) < 3:
            rows.append(f"| {n} | {truth:.4g} | {ident[n]}/{seeds} | | | | | |")
            continue
        e, s = np.asarray(est[n]), np.asarray(std[n])
        spread = float(np.std(e, ddof=1))
        within = float(np.mean(np.abs(e - truth) <= 3 * s))
        rows.append(
            f"| {n} | {truth:.4g} | {ident[n]}/{seeds} | {100 * (e.mean() / truth - 1):+.2f} "
            f"| {spread:.3g} | {s.mean():.3g} | {spread / s.mean():.2f} | {100 * within:.0f} % |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=50)
    seeds = ap.parse_args().seeds
    s = speed()
    print("\n".join(s))
    h = honesty(seeds)
    print("\n".join(h))
    body = "\n".join([
        "`python benchmarks/bench_estimators.py`. Speed on a 10-minute log of the worn joint "
        "(excitation, rig sensors):",
        "",
        *s,
        "",
        f"Honesty: the same 60 s experiment with {seeds} sensor-noise seeds, least squares. "
        "The reported std matches the seed-to-seed spread (ratio column), but the mean "
        "error (bias) is not covered by it, so 'within 3 std' falls short where the bias "
        "is large (the dampings). Issue 4 is in progress; the Cramer-Rao comparison is not "
        "done yet.",
        "",
        *h,
    ])  # fmt: skip
    write_section("Estimators (bench_estimators.py)", body)


if __name__ == "__main__":
    main()

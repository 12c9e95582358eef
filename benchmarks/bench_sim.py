"""Simulator speed: simulated seconds per wall second of a 60 s dual-worm run.

    python benchmarks/bench_sim.py

Target (issue 2): at least 200x real time with the plant at 10 kHz or finer.
The first call compiles the numba kernel (cached on disk afterwards); it is
timed separately and not counted.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21, excitation
from calib.sim.simulate import simulate

DURATION = 60.0
REPEATS = 5


def main() -> None:
    pf = ParameterFile()
    t0 = time.perf_counter()
    simulate(PlantParams(), pf, eq21, 1.0)
    first = time.perf_counter() - t0
    rows = []
    for label, profile, cfg in (
        ("eq (21), 12 kHz plant", eq21, SimConfig()),
        ("excitation, 12 kHz plant", excitation(DURATION, 1), SimConfig()),
        ("eq (21), 30 kHz plant", eq21, SimConfig(substeps=50)),
    ):
        best = float("inf")
        for seed in range(REPEATS):
            t0 = time.perf_counter()
            simulate(PlantParams(backlash=0.004), pf, profile, DURATION, cfg, seed=seed)
            best = min(best, time.perf_counter() - t0)
        rate = 600 * cfg.substeps
        rows.append(f"| {label} | {rate / 1000:.0f} kHz | {best:.3f} | {DURATION / best:.0f}x |")
        print(rows[-1])
    body = "\n".join(
        [
            f"`python benchmarks/bench_sim.py`: a {DURATION:.0f} s dual-worm closed-loop run "
            f"(600 Hz controller, sensors, log assembly), best of {REPEATS}. "
            f"First call (numba compile or cache load): {first:.2f} s, not counted.",
            "Target: 200x real time or better with the plant at 10 kHz or finer.",
            "",
            "| run | plant rate | wall s | simulated s per wall s |",
            "| --- | --- | --- | --- |",
            *rows,
        ]
    )
    write_section("Simulator (bench_sim.py)", body)


if __name__ == "__main__":
    main()

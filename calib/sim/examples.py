"""Regenerate the shipped example logs in ``datasets/`` (one command, seeded).

    python -m calib.sim.examples [DATASETS_DIR]

Writes the worn-joint truth file and small simulated logs of a nominal and a
worn joint (CSV, JSON MCAP, ROS 2 MCAP) plus a single-worm reversal test.
"""

from __future__ import annotations

import sys
from pathlib import Path

from calib.io import write_run
from calib.model.params import ParameterFile, load_params, save_params
from calib.sim.breakaway_test import breakaway_log
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21, excitation
from calib.sim.simulate import simulate

#: a worn joint: friction up 25 % on alpha, 10 % on beta, play and end-float grown
WORN = {
    "mu_s_alpha": 0.15,
    "mu_d_alpha": 0.125,
    "mu_s_beta": 0.176,
    "mu_d_beta": 0.154,
    "C_alpha": 0.0013,
    "C_beta": 0.0012,
    "backlash": 0.004,
    "end_float_compliance": 4.0e-5,
}


def main(root: Path) -> None:
    params = root / "params"
    table1 = load_params(params / "paper-table1.yaml")
    worn = ParameterFile(
        plant=table1.plant.with_values(**WORN),
        controller=table1.controller,
        calibration={"note": "truth of the simulated worn joint (calib.sim.examples)"},
    )
    save_params(worn, params / "worn-truth.yaml")
    logs = root / "logs"
    nominal = simulate(table1.plant, table1, eq21, 20.0, seed=11)
    write_run(nominal.run, logs / "nominal-eq21.csv")
    worn_run = simulate(worn.plant, table1, excitation(60.0, seed=5), 60.0, seed=12)
    write_run(worn_run.run, logs / "worn-excite.mcap", "json")
    write_run(worn_run.run, logs / "worn-excite-ros2.mcap", "ros2")
    # the breakaway test of the calibration set (docs/estimators.md, "Using the estimators")
    write_run(breakaway_log(worn.plant, seed=15), logs / "worn-breakaway.mcap", "json")
    worn_eq21 = simulate(worn.plant, table1, eq21, 20.0, seed=13)
    write_run(worn_eq21.run, logs / "worn-eq21.csv.gz")
    single = simulate(
        table1.plant.with_values(backlash=0.02), table1, eq21, 20.0,
        SimConfig(single_worm=True), seed=14,
    )  # fmt: skip
    write_run(single.run, logs / "single-worm-backlash.csv.gz")
    for name, res in (("nominal", nominal), ("worn", worn_run), ("single", single)):
        print(f"{name}: max tracking error {res.max_tracking_error():.3e} rad")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("datasets"))

"""A simulated breakaway test: the joint at rest, the leader's torque ramped slowly.

What a technician runs for ``mu_s`` (docs/estimators.md, "Procedure"): user hands off,
the follower holds ``follower`` N m into its flank, the leader ramps at ``ramp``
N m/s from zero until the joint moves, then both stop; each direction a few
times. The simulator has no controller in this mode (open-loop torques), so the
ramp is stopped at 1.5 times the true threshold instead of at the detected
motion; the estimator sees only the logged channels.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calib.io.run import Run
from calib.model import mechanics as mech
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import constant
from calib.sim.simulate import simulate


def breakaway_runs(plant: PlantParams, cycles: int = 3, follower: float = 0.15,
                   ramp: float = 0.05, rest_s: float = 1.0, after_s: float = 0.3,
                   rate_hz: float = 600.0, seed: int = 0) -> list[Run]:  # fmt: skip
    """One run per event, ``cycles`` in each direction (seeded sensor noise).

    Each event rests at a random angle within one worm-encoder count (seeded), as a
    rig's joint does: where the rest sits within its count shapes the first crossings.
    """
    runs = []
    cfg0 = SimConfig()
    rng = np.random.default_rng(seed)
    rests = rng.uniform(0.0, cfg0.res_worm / plant.N, size=2 * cycles)
    for c in range(cycles):
        for direction in (-1, 1):
            if direction < 0:
                thr = float(mech.breakaway_threshold_alpha(plant, 0.0, -follower))
            else:
                thr = float(mech.breakaway_threshold_beta(plant, 0.0, follower))
            peak = 1.5 * abs(thr)
            n_ramp = int(peak / ramp * rate_hz)
            lead = direction * np.r_[np.zeros(int(rest_s * rate_hz)), np.linspace(0, peak, n_ramp),
                                     np.full(int(after_s * rate_hz), peak)]  # fmt: skip
            fol = np.full(lead.size, direction * follower)
            tm = np.stack([lead, fol], 1) if direction < 0 else np.stack([fol, lead], 1)
            cfg = SimConfig(theta0=float(rests[2 * c + (direction > 0)]))
            res = simulate(plant, ParameterFile(), constant(0.0), tm.shape[0] / rate_hz,
                           cfg, seed=seed + 2 * c + (direction > 0),
                           open_loop_torques=tm, metadata={"test": "breakaway"})  # fmt: skip
            # no controller runs the test: its log has no position demand (docs/data.md:
            # theta_d is the controller's), so nothing reads a tracking error from it
            res.run.data = res.run.data.drop(columns=["theta_d"])
            runs.append(res.run)
    return runs


def breakaway_log(plant: PlantParams, gap_s: float = 1.0, **kwargs) -> Run:
    """The breakaway test as one log: the runs of ``breakaway_runs`` one after another.

    ``gap_s`` of no samples between events splits them into segments (docs/data.md: a gap
    longer than 10 periods), so no filter spans two events; times follow on.
    """
    runs = breakaway_runs(plant, **kwargs)
    parts, t0 = [], 0.0
    for r in runs:
        d = r.data.copy()
        d["t"] = d["t"] - d["t"].iloc[0] + t0
        t0 = float(d["t"].iloc[-1]) + gap_s
        parts.append(d)
    meta = {**runs[0].metadata, "test": "breakaway", "events": str(len(runs))}
    meta.pop("seed", None)
    return Run(pd.concat(parts, ignore_index=True), meta)

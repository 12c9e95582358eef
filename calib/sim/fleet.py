"""A simulated fleet on disk: joints with their logs, parameter files and a manifest.

Used by the fleet tests and ``benchmarks/bench_fleet.py``. Joint k's plant is the
worn joint with its alpha friction up by ``drift * k / n`` (so some joints need an
update and some do not); its controller file is the worn one.
"""

from __future__ import annotations

import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from importlib import resources
from pathlib import Path

import yaml

from calib.io import write_run
from calib.model.params import load_params, save_params
from calib.sim.config import SimConfig
from calib.sim.examples import WORN
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate


def _worn_file(root: Path) -> Path:
    """The worn joint's parameter file: Table 1's controller with the worn plant."""
    table1 = load_params(resources.files("calib") / "data" / "paper-table1.yaml")
    path = root / "worn.yaml"
    save_params(replace(table1, plant=table1.plant.with_values(**WORN)), path)
    return path


def write_fleet(root: str | Path, n: int, duration: float = 20.0, drift: float = 0.3,
                seed: int = 0, bad: tuple[int, ...] = ()) -> Path:  # fmt: skip
    """Write ``n`` joints under ``root`` and ``root/fleet.yaml``; returns the manifest.

    Joint ``k`` (id ``robot{k // 4 + 1}/j{k % 4 + 1}``) has one ``duration``-second
    closed-loop log; a joint in ``bad`` has only an unreadable log instead.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    worn_file = _worn_file(root)
    controller = load_params(worn_file)
    worn = controller.plant
    entries, jobs = [], []
    for k in range(n):
        jid = f"robot{k // 4 + 1}/j{k % 4 + 1}"
        folder = root / jid.replace("/", "-")
        logs = folder / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        params = folder / "dual_worm_joint.yaml"
        shutil.copyfile(worn_file, params)
        if k in bad:
            (logs / "broken.csv").write_text("t,theta\nnot,numbers\n")
        else:
            s = 1.0 + drift * k / max(n - 1, 1)
            truth = worn.with_values(mu_s_alpha=worn.mu_s_alpha * s,
                                     mu_d_alpha=worn.mu_d_alpha * s)  # fmt: skip
            jobs.append((k, truth, logs / "day0.csv.gz"))
        entries.append({"id": jid, "logs": str(logs.relative_to(root)),
                        "params": str(params.relative_to(root))})  # fmt: skip

    def one(job: tuple) -> None:
        k, truth, out = job
        res = simulate(truth, controller, excitation(duration, seed=seed + k), duration,
                       SimConfig(), seed=seed + 100 + k)  # fmt: skip
        write_run(res.run, out)

    # each joint is seeded by its index, so the pool changes the speed, not the logs
    # (the kernel and zlib release the GIL)
    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        list(pool.map(one, jobs))
    manifest = root / "fleet.yaml"
    manifest.write_text(yaml.safe_dump({"joints": entries}, sort_keys=False))
    return manifest

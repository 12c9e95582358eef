"""Log ingest: wall time and peak memory of ``calib.io.read_run`` on a 1-hour 600 Hz log.

    python benchmarks/bench_io.py               # 1 h, writes RESULTS.md
    python benchmarks/bench_io.py --seconds 60  # shorter log, prints only

The log (seeded, realistic: slow sines plus sensor noise and quantisation) has
the channels t, theta, tau_u, tau_m_alpha, tau_m_beta, phi_alpha, phi_beta,
theta_d and is written with ``calib.io.write_run`` as plain CSV, JSON MCAP and
ROS 2 MCAP (both chunked, zstd: the writer's defaults) by one subprocess. Each
file is then loaded in a fresh Python process, so that the peak RSS is that of
the load alone: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after the load
minus the same after the imports. (Linux carries ``ru_maxrss`` over a fork and
exec, so the process that starts the loads must itself stay small: this one
imports neither numpy nor pandas, and leaves the writing to a subprocess.)
Target (issue): each load under 30 s on the 2-core machine.

``--profile FORMAT`` runs the load of that format under cProfile in this process
and prints the top entries (use a short log).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

FS = 600.0  # Hz
SEED = 20261213
TARGET_S = 30.0
FORMATS = {  # label -> (file name, write_run format)
    "CSV": ("run.csv", None),
    "JSON MCAP": ("run_json.mcap", "json"),
    "ROS 2 MCAP": ("run_ros2.mcap", "ros2"),
}


def make_run(seconds: float):
    """A dual-worm motion log at 600 Hz: sines plus noise, float64 SI values."""
    import numpy as np
    import pandas as pd

    from calib.io import Run

    n = round(seconds * FS)
    rng = np.random.default_rng(SEED)
    # whole-ns times, as an MCAP log time holds them
    t = np.rint(np.arange(n) * (1e9 / FS)) / 1e9
    w = 2 * np.pi * np.array([0.05, 0.21, 0.73])
    theta_d = 0.6 * np.sin(w[0] * t) + 0.2 * np.sin(w[1] * t + 0.4)
    enc = 2 * np.pi / 2**17  # 17-bit encoder
    theta = np.round((theta_d + 2e-3 * np.sin(w[2] * t) + rng.normal(0, 5e-5, n)) / enc) * enc
    ratio = 40.0  # worm ratio: the worm shafts turn 40 times the link angle
    phi_alpha = np.round((ratio * theta + rng.normal(0, 1e-3, n)) / enc) * enc
    phi_beta = np.round((ratio * theta - 0.02 + rng.normal(0, 1e-3, n)) / enc) * enc
    tau_u = 1.5 * np.sin(w[1] * t + 1.0) + rng.normal(0, 0.02, n)
    tau_m_alpha = 0.15 + 0.1 * np.sin(w[0] * t) + rng.normal(0, 2e-3, n)
    tau_m_beta = -0.15 + 0.1 * np.sin(w[0] * t + 0.3) + rng.normal(0, 2e-3, n)
    data = pd.DataFrame(
        {
            "t": t,
            "theta": theta,
            "tau_u": tau_u,
            "tau_m_alpha": tau_m_alpha,
            "tau_m_beta": tau_m_beta,
            "phi_alpha": phi_alpha,
            "phi_beta": phi_beta,
            "theta_d": theta_d,
        }
    )
    return Run(data=data, metadata={"rig": "dual-worm", "joint": "j1", "bench": "bench_io"})


CHILD = """
import json, resource, sys, time
from calib.io import read_run


def hwm_kib():  # VmHWM: the peak RSS of this process image only (a cross-check)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0


base, base_hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, hwm_kib()
t0 = time.perf_counter()
run = read_run(sys.argv[1])
wall = time.perf_counter() - t0
peak, peak_hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, hwm_kib()
print(json.dumps({"wall": wall, "base_kib": base, "peak_kib": peak, "base_hwm_kib": base_hwm,
                  "peak_hwm_kib": peak_hwm, "rows": len(run.data)}))
"""


def run_child(args: list[str]) -> dict:
    """Run a Python child, return the JSON object on the last line of its output."""
    out = subprocess.run(
        [sys.executable, *args],
        check=True,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def write_files(seconds: float, folder: Path) -> dict:
    """Write the log in every format into ``folder`` (run in a subprocess by main)."""
    from calib.io import write_run

    run = make_run(seconds)
    out: dict = {"rows": len(run.data), "paths": {}, "write_s": {}}
    for label, (name, fmt) in FORMATS.items():
        path = folder / name
        t0 = time.perf_counter()
        write_run(run, path, format=fmt)
        out["write_s"][label] = time.perf_counter() - t0
        out["paths"][label] = str(path)
        print(f"wrote {label}: {path.stat().st_size / 1e6:.1f} MB", file=sys.stderr)
    return out


def profile(label: str, seconds: float) -> None:
    import cProfile
    import pstats

    from calib.io import read_run

    with tempfile.TemporaryDirectory() as tmp:
        paths = write_files(seconds, Path(tmp))["paths"]
        prof = cProfile.Profile()
        prof.runcall(read_run, Path(paths[label]))
        pstats.Stats(prof).sort_stats("tottime").print_stats(18)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3600.0, help="log length (s)")
    parser.add_argument("--profile", choices=list(FORMATS), help="cProfile one format's load")
    parser.add_argument("--write-to", type=Path, help=argparse.SUPPRESS)  # the writer child
    args = parser.parse_args()
    if args.write_to:
        print(json.dumps(write_files(args.seconds, args.write_to)))
        return
    if args.profile:
        profile(args.profile, args.seconds)
        return
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_io_") as tmp:
        written = run_child([__file__, "--seconds", str(args.seconds), "--write-to", tmp])
        n = written["rows"]
        for label, name in written["paths"].items():
            path = Path(name)
            r = run_child(["-c", CHILD, name])
            if r["rows"] != n:
                raise SystemExit(f"{label}: read {r['rows']} rows, wrote {n}")
            mem = (r["peak_kib"] - r["base_kib"]) / 1024
            hwm = (r["peak_hwm_kib"] - r["base_hwm_kib"]) / 1024
            ok = "yes" if r["wall"] < TARGET_S else "**no**"
            rows.append(
                f"| {label} | {path.stat().st_size / 1e6:.1f} | {written['write_s'][label]:.1f} "
                f"| {r['wall']:.2f} | {mem:.0f} | {hwm:.0f} | {r['base_kib'] / 1024:.0f} | {ok} |"
            )
            print(rows[-1], flush=True)
    body = "\n".join(
        [
            f"`python benchmarks/bench_io.py`: a {args.seconds / 3600:g} h dual-worm log at "
            f"{FS:.0f} Hz ({n:,} samples; t, theta, tau_u, tau_m_alpha, tau_m_beta, "
            "phi_alpha, phi_beta, theta_d), written by `calib.io.write_run` (MCAP: chunked, "
            "zstd), each loaded by `calib.io.read_run` in a fresh process. Peak RSS is "
            "`ru_maxrss` after the load minus after the imports (the baseline column); "
            "VmHWM (from /proc/self/status) likewise, as a cross-check.",
            f"Target: each load under {TARGET_S:.0f} s.",
            "",
            "| format | file MB | write s | load s | load peak RSS MiB | same, VmHWM MiB "
            "| baseline MiB | under target |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
            *rows,
        ]
    )
    print(body)
    if args.seconds == 3600.0:
        from _results import write_section

        write_section("Log ingest (bench_io.py)", body)


if __name__ == "__main__":
    main()

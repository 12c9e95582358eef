"""``calibrate`` end to end on a 10-minute log, validation included (issue 6, deliverable 8).

    python benchmarks/bench_calibrate.py [--draws 20] [--formats mcap,csv] [--repeats 3]

Simulates a 10-minute 600 Hz log of the worn joint (excitation profile, the
worn-truth plant, the Table 1 controller, rig sensors), writes it, and times
``calib.jobs.calibrate.calibrate`` on it from the Table 1 file (default 20
validation draws). The time split comes from the progress callback: reading
(logs loaded and checked), estimating (least squares), validating (the closed-loop
simulations) and the rest (the data gate, provenance, atomic write). The
numba kernel is warmed up before the clock starts (a 1 s simulation), as a
long-running tool would have it cached. Each format is timed ``--repeats`` times
(the machine is shared: the best run is the tool's time, the spread is the
machine's); the table gives the best run's split. Target: 30 s or less (issue 6;
issue 13 asks 45 s or less).
Results go to benchmarks/RESULTS.md; every random number is seeded.

    python benchmarks/bench_calibrate.py --gate [--repeats 3]

times only what the data gate adds to ``calibrate`` on the same 10-minute log (the
split into fit and held-out parts, the gate of the candidate and of the current
file on the held-out 30 %), best of ``--repeats``; own section of RESULTS.md.
Target: 15 s or less.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from _results import write_section

from calib.estimators.api import JOB_ESTIMATOR
from calib.io import write_run
from calib.jobs.calibrate import CalibrationResult, calibrate
from calib.model.params import PlantParams, load_params
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
DURATION_S = 600.0
PROFILE_SEED, NOISE_SEED = 7, 3
TARGET_S = 30.0  # issue 6
TARGET_13_S = 45.0  # issue 13, deliverable 6
#: format -> (file name, write_run format)
FORMATS = {"mcap": ("log.mcap", "json"), "ros2": ("log-ros2.mcap", "ros2"),
           "csv": ("log.csv.gz", None)}  # fmt: skip
SPLIT = ("reading", "estimating", "validating", "data gate + write")
GATE_TARGET_S = 15.0


def run_one(log: Path, out: Path, draws: int) -> tuple[CalibrationResult, float, dict, float]:
    """One timed ``calibrate``; the split from the progress callback's time stamps."""
    marks: list[tuple[str, float]] = []

    def progress(step: str, done: int, total: int) -> None:
        marks.append((step, time.perf_counter()))

    t0, c0 = time.perf_counter(), time.process_time()
    res = calibrate([log], out, TABLE1, draws=draws, seed=0, progress=progress)
    t_end, cpu = time.perf_counter(), time.process_time() - c0

    def first(step: str) -> float:
        return next(t for s, t in marks if s == step)

    t_read, t_est, t_val = first("reading logs"), first("estimating"), first("validating")
    t_sims = max(t for s, t in marks if s == "validating")  # the last simulation done
    split = dict(zip(SPLIT, (t_est - t_read, t_val - t_est, t_sims - t_val, t_end - t_sims),
                     strict=True))  # fmt: skip
    return res, t_end - t0, split, cpu


def _state(res: CalibrationResult, n: str) -> str:
    if n in res.updated and n in res.reasons:
        return "moved with mu_d (file's mu_s/mu_d ratio), not identified"
    if n in res.updated:
        return "identified"
    if n in res.reasons:
        return f"kept: {res.reasons[n]}"
    return "kept: needs a test log"


def truth_table(results: dict[str, CalibrationResult], truth: PlantParams) -> list[str]:
    """Rows: truth, Table 1, then estimate, std, error % and state per log format."""
    first = next(iter(results.values()))
    keys = list(first.candidate.plant.as_dict())
    shown = set().union(*(set(r.updated) | set(r.reasons) for r in results.values()))
    shown |= {"backlash", "end_float_compliance"}
    rows = []
    for n in sorted(shown, key=keys.index):
        tv = getattr(truth, n)
        cells = [n, f"{tv:.6g}", f"{getattr(first.current.plant, n):.6g}"]
        for r in results.values():
            ev, sd = getattr(r.candidate.plant, n), r.std.get(n)
            cells += [f"{ev:.6g}", "" if sd is None else f"{sd:.2g}",
                      f"{100 * (ev - tv) / tv:+.2f}", _state(r, n)]  # fmt: skip
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def _loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"


def gate_only(sim_run, truth: PlantParams, table1: PlantParams, repeats: int, load0: str) -> None:
    """Time what the data gate adds to calibrate (module docstring, ``--gate``)."""
    from calib.io import read_run
    from calib.validation.data_gate import data_gate, split_runs

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log.mcap"
        write_run(sim_run, log, "json")
        run = read_run(log)
    # the candidate's covariance as calibrate passes it (here 1 % on what LS identifies):
    # its cost is one more eq (7) evaluation per parameter
    names = ["mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta", "C_alpha", "C_beta"]
    cov = np.diag([(0.01 * getattr(truth, n)) ** 2 for n in names])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        held = split_runs([run])[1]
        g = data_gate(truth, held, table1, fitted_on_logs=True, cov=cov, cov_names=names)
        times.append(time.perf_counter() - t0)
    best = min(times)
    s = g.summary()
    body = f"""
`python benchmarks/bench_calibrate.py --gate`: what the data gate adds to `calibrate` on
the 10-minute log above (excitation seed {PROFILE_SEED}, noise seed {NOISE_SEED}, worn truth
as the candidate, Table 1 as the current file): the split into fit and held-out parts and
the gate of both files on the held-out 30 % ({s["samples"]} gated samples, the differentiator,
eq (7), regimes and Newey-West per file, the candidate's covariance over 6 parameters).
Best of {repeats} runs; 1-minute load average {load0} at the start, {_loadavg()} at the
end (2 cores, shared). Target: 15 s or less.

| runs s | best s | under target | gate passed | weighted rms new | old |
| --- | --- | --- | --- | --- | --- |
| {", ".join(f"{x:.2f}" for x in times)} | {best:.2f} | {"yes" if best <= GATE_TARGET_S else "NO"} \
| {g.passed} | {s["weighted_rms"]:.2f} | {s["old_weighted_rms"]:.1f} |
"""
    print(body)
    write_section("Data gate in calibrate (bench_calibrate.py --gate)", body)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--formats", default="mcap,csv")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gate", action="store_true", help="time the data gate only")
    args = ap.parse_args()
    load0 = _loadavg()
    truth = load_params(WORN)
    table1 = load_params(TABLE1)
    simulate(truth.plant, table1, excitation(1.0), 1.0, seed=0)  # numba warm-up
    t = time.perf_counter()
    sim = simulate(truth.plant, table1, excitation(DURATION_S, PROFILE_SEED), DURATION_S,
                   seed=NOISE_SEED)  # fmt: skip
    t_sim = time.perf_counter() - t
    print(f"simulated {DURATION_S:.0f} s in {t_sim:.1f} s ({len(sim.run.data)} samples)")
    if args.gate:
        gate_only(sim.run, truth.plant, table1.plant, args.repeats, load0)
        return
    rows: list[str] = []
    results: dict[str, CalibrationResult] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in args.formats.split(","):
            name, kind = FORMATS[fmt]
            log = Path(tmp) / name
            write_run(sim.run, log, kind)
            mb = log.stat().st_size / 1e6
            runs = [run_one(log, Path(tmp) / f"new-{fmt}-{k}.yaml", args.draws)
                    for k in range(args.repeats)]  # fmt: skip
            res, best, split, cpu = min(runs, key=lambda r: r[1])
            results[fmt] = res
            totals = ", ".join(f"{r[1]:.1f}" for r in runs)
            print(f"{fmt}: best {best:.1f} s, CPU {cpu:.1f} s (runs {totals}), {res.status}, "
                  + ", ".join(f"{k} {s:.2f}" for k, s in split.items()))  # fmt: skip
            rows.append(f"| {name} ({mb:.0f} MB) | {best:.1f} | {cpu:.1f} | {totals} | "
                        + " | ".join(f"{s:.1f}" for s in split.values())
                        + f" | {res.status} | {'yes' if best <= TARGET_S else 'NO'} "
                        + f"| {'yes' if best <= TARGET_13_S else 'NO'} |")  # fmt: skip
    vrows = []
    for fmt, r in results.items():
        v = r.validation
        vrows.append(f"| {fmt} | {'yes' if v.passed else 'NO'} "
                     f"| {v.max_tracking_error_rad:.3g} | {v.old_max_tracking_error_rad:.3g} "
                     f"| {v.rms_tracking_error_rad:.3g} | {v.old_rms_tracking_error_rad:.3g} "
                     f"| {v.data_gate.summary()['weighted_rms']:.2f} "
                     f"| {v.data_gate.summary()['old_weighted_rms']:.1f} |")  # fmt: skip
    fmts = list(results)
    head = " | ".join(f"{f} estimate | std | error % | {f}: state" for f in fmts)
    body = f"""
`python benchmarks/bench_calibrate.py`: `calib.jobs.calibrate.calibrate` end to end on a
10-minute 600 Hz log of the worn joint (excitation profile seed {PROFILE_SEED}, sensor noise seed
{NOISE_SEED}, worn-truth plant, Table 1 controller; simulated in {t_sim:.1f} s, not counted),
from the Table 1 file: reading, estimating (the jobs' `{JOB_ESTIMATOR}`: least squares, and the
output error where least squares leaves the Stribeck curve at the prior), validation
with {args.draws} plant draws on
eq (21) and the first 60 s of the log replayed, new and old file, plus a quarter as many
draws around the old file ({4 * (args.draws + max(1, args.draws // 4))} closed-loop
simulations), data gate, atomic write. Numba kernel warmed up before. Split (s) of the
best of {args.repeats} runs, from the progress callback.
The machine is shared with other jobs: the spread between runs is theirs; CPU s is the
process time of the best run (all threads), for comparison with its wall time.
1-minute load average {load0} at the start, {_loadavg()} at the end (2 cores).
Target: 30 s or less (issue 6); 45 s or less (issue 13).

| log | best s | its CPU s | all runs s | {" | ".join(SPLIT)} | status | under 30 s | under 45 s |
| --- | --- | --- | --- | {" | ".join("---" for _ in SPLIT)} | --- | --- | --- |
{chr(10).join(rows)}

Truth vs estimate per log format (the same samples; std as reported by the estimator):

| parameter | truth | Table 1 | {head} |
| --- | --- | --- | {" | ".join("---" for _ in range(4 * len(fmts)))} |
{chr(10).join(truth_table(results, truth.plant))}

Validation (criterion 1.5e-3 rad; a link-encoder count is 3.1e-4 rad):

| log | passed | max tracking new | old | rms new | old | gate weighted rms new | old |
| --- | --- | --- | --- | --- | --- | --- | --- |
{chr(10).join(vrows)}
"""
    print(body)
    write_section("Calibrate end to end (bench_calibrate.py)", body)


if __name__ == "__main__":
    main()

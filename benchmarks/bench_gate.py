"""The data gate on simulated 60 s logs with the truth known: floor check and detection table.

    python benchmarks/bench_gate.py [--seeds 1,2,3] [--quick]

For each seed, two closed-loop logs of ordinary use (``calib.sim.mismatch``): the
estimators' own controller (worm-encoder velocity), and a controller whose details
differ (link-encoder velocity at 10 Hz, deadband 0.08 N m, follower 0.2 N m).
On the held-out last 30 % of each log the gate is applied to the true plant (it
must pass: its largest |bias| / bound is the floor's margin) and to files with one
error each, scaled up in steps until the gate rejects them: the smallest rejected
error per kind and log is the detection table of docs/validation.md. Also the
issue's table: the mean residual of the wrong files on the shipped worn log.
Results go to benchmarks/RESULTS.md ("Data gate"); every random number is seeded.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section

from calib.io import read_run
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams, load_params
from calib.sim.mismatch import Mismatch, operation_log
from calib.validation.data_gate import LogFigures, evaluate, split_holdout

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
WORN_LOG = ROOT / "datasets" / "logs" / "worn-excite.mcap"
DURATION_S = 60.0

#: the controller whose details differ from the gate's (and the simulator's default)
OTHER_CONTROLLER = Mismatch(name="link velocity", velocity_source="link", velocity_cutoff_hz=10.0)
OTHER_EXTRA = {"deadband": 0.08}
OTHER_FOLLOWER = 0.2


def other_controller(pf: ParameterFile) -> ParameterFile:
    """``pf`` with another deadband and follower torque (the rig's controller differs)."""
    c = pf.controller
    c = dataclasses.replace(c, follower_torque=OTHER_FOLLOWER, extra={**c.extra, **OTHER_EXTRA})
    return dataclasses.replace(pf, controller=c)


def _mu_d(p: PlantParams, f: float) -> PlantParams:
    v = {}
    for w in ("alpha", "beta"):
        d = getattr(p, f"mu_d_{w}") * f
        v[f"mu_d_{w}"] = d
        v[f"mu_s_{w}"] = max(getattr(p, f"mu_s_{w}"), d)
    return p.with_values(**v)


def _mu_s(p: PlantParams, f: float) -> PlantParams:
    return p.with_values(**{f"mu_s_{w}": max(getattr(p, f"mu_s_{w}") * f, getattr(p, f"mu_d_{w}"))
                            for w in ("alpha", "beta")})  # fmt: skip


def _dampings(p: PlantParams, f: float) -> PlantParams:
    return p.with_values(C_alpha=p.C_alpha * f, C_beta=p.C_beta * f, C_theta=p.C_theta * f)


#: kind -> (how to apply a factor f, the factors tried in order of size)
KINDS: dict[str, tuple[Callable[[PlantParams, float], PlantParams], list[float]]] = {
    "mu_d +": (_mu_d, [1.001, 1.002, 1.005, 1.01, 1.02, 1.05, 1.10]),
    "mu_d -": (_mu_d, [0.999, 0.998, 0.995, 0.99, 0.98, 0.95, 0.90]),
    "mu_s +": (_mu_s, [1.05, 1.10, 1.20, 1.50]),
    "mu_s -": (_mu_s, [0.95, 0.90, 0.80]),
    "dampings x": (_dampings, [1.02, 1.05, 1.1, 1.2, 1.5, 2.0]),
    "dampings /": (_dampings, [0.98, 0.95, 0.9, 0.8, 0.67, 0.5]),
    "J_alpha +": (lambda p, f: p.with_values(J_alpha=p.J_alpha * f), [1.02, 1.05, 1.1, 1.2, 1.5]),
    "J_alpha -": (lambda p, f: p.with_values(J_alpha=p.J_alpha * f), [0.98, 0.95, 0.9, 0.8, 0.67]),
    "epsilon x": (lambda p, f: p.with_values(epsilon=p.epsilon * f), [1.2, 1.5, 2.0, 3.0, 5.0]),
}  # fmt: skip


def held_log(case: Mismatch, pf: ParameterFile, seed: int) -> tuple[Run, PlantParams]:
    res = operation_log(case, pf, seed, DURATION_S)
    held = split_holdout(res.run)[1]
    assert held is not None
    return dataclasses.replace(held, source=Path(f"{case.name}-seed{seed}")), case.truth(pf.plant)


def worst_ratio(lf: LogFigures) -> float:
    tested = [r for r in lf.regimes if r.tested]
    return max(abs(r.bias) / r.bound for r in tested) if tested else float("nan")


def smallest_detected(run: Run, truth: PlantParams, kind: str) -> str:
    apply, factors = KINDS[kind]
    for f in factors:
        if not evaluate(apply(truth, f), [run])[0].passed:
            return f"{(f - 1) * 100:+.1f} %" if "J" in kind or "mu" in kind else f"x{f:.3g}"
    return "not detected"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    table1 = load_params(TABLE1)
    logs = []
    for seed in seeds:
        logs.append(held_log(Mismatch(name="worm velocity"), table1, seed))
        logs.append(held_log(OTHER_CONTROLLER, other_controller(table1), seed))
    rows = ["| log | true file: passed, max abs(bias)/bound | " + " | ".join(KINDS) + " |",
            "|" + " --- |" * (len(KINDS) + 2)]  # fmt: skip
    for run, truth in logs:
        lf = evaluate(truth, [run])[0]
        cells = [smallest_detected(run, truth, k) for k in KINDS]
        rows.append(f"| {run.source} | {lf.passed}, {worst_ratio(lf):.2f} | "
                    + " | ".join(cells) + " |")  # fmt: skip
        print(rows[-1], flush=True)
    # the issue's table on the shipped worn log (the whole log: independent of both files)
    worn = load_params(WORN).plant
    run = read_run(WORN_LOG)
    files = {"true plant": worn, "mu_d +10 %": _mu_d(worn, 1.1),
             "dampings x2": _dampings(worn, 2.0), "mu_s +20 %": _mu_s(worn, 1.2),
             "Table 1 file": table1.plant}  # fmt: skip
    issue = ["| file | passed | worst regime | its bias (N m) | std error | bound | "
             "weighted rms |", "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for name, p in files.items():
        lf = evaluate(p, [run])[0]
        w = max((r for r in lf.regimes if r.tested), key=lambda r: abs(r.bias) / r.bound)
        issue.append(f"| {name} | {lf.passed} | {w.name} | {w.bias:+.4f} | {w.std_error:.4f} "
                     f"| {w.bound:.4f} | {lf.weighted_rms:.2f} |")  # fmt: skip
        print(issue[-1], flush=True)
    body = (
        "Smallest error of each kind the gate rejects on the held-out 30 % (18 s) of a 60 s "
        "closed-loop log of ordinary use (`calib.sim.mismatch.operation_log`, worn joint, "
        "Table 1 controller; 'link velocity': link-encoder speed at 10 Hz, deadband 0.08 N m, "
        "follower 0.2 N m). Factors tried: "
        + "; ".join(f"{k} {v[1]}" for k, v in KINDS.items())
        + ".\n\n"
        + "\n".join(rows)
        + "\n\nThe issue's files on the shipped worn log (`worn-excite.mcap`, whole log, "
        "worst regime by |bias|/bound):\n\n" + "\n".join(issue)
    )
    write_section("Data gate (bench_gate.py)", body)


if __name__ == "__main__":
    main()

"""The closed-loop evidence: the replay of each log, the data gate per regime and
the eq (21) simulation of each file on the new plant (draw 0 of the validation)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.record import plain, thin

MAX_REPLAY_LOGS = 3


def _traces(tr: Any) -> dict[str, Any]:
    k = thin(tr.t.size)
    return {
        "log": tr.log,
        "theta_rms": tr.theta_rms,
        "tau_rms": tr.tau_rms,
        **{
            f: getattr(tr, f)[k]
            for f in ("t", "theta", "theta_replay", "tau_lead", "tau_lead_replay")
        },
    }


def replay_data(
    runs: Sequence[Run], new: ParameterFile, previous: ParameterFile | None
) -> dict[str, Any]:
    """Closed-loop replay of the first :data:`MAX_REPLAY_LOGS` logs under each file."""
    from calib.validation.replay import replay_traces

    rows = []
    for run in runs[:MAX_REPLAY_LOGS]:
        tn = replay_traces(run, new)
        if tn is None:
            continue
        to = replay_traces(run, previous) if previous is not None else None
        rows.append({"new": _traces(tn), "old": None if to is None else _traces(to)})
    return plain({"rows": rows, "logs": len(runs), "max_logs": MAX_REPLAY_LOGS})


def data_gate_data(
    runs: Sequence[Run], new: PlantParams, previous: PlantParams | None
) -> dict[str, Any] | str:
    """The data gate's figures of the new and the previous file on the held-out part."""
    from calib.validation.data_gate import HOLDOUT, compare

    files = [("new file", new)]
    if previous is not None:
        files.append(("previous file", previous))
    result = compare(runs, files, holdout=HOLDOUT)
    if not result[0].logs:
        return "No log with a user's torque: the data gate not drawn."
    return plain(
        {
            "holdout": HOLDOUT,
            "files": [
                {
                    "params": fc.params,
                    "passed": fc.passed,
                    "logs": [
                        {
                            "log": lf.log,
                            "passed": lf.passed,
                            "rms_residual_Nm": lf.rms_residual,
                            "noise_rms_Nm": lf.noise_rms,
                            "weighted_rms": lf.weighted_rms,
                            "regimes": [
                                {
                                    "name": r.name,
                                    "bias_Nm": r.bias,
                                    "std_error_Nm": r.std_error,
                                    "bound_Nm": r.bound,
                                    "n": r.n,
                                    "tested": r.tested,
                                    "passed": r.passed,
                                }
                                for r in lf.regimes
                            ],
                        }
                        for lf in fc.logs
                    ],
                }
                for fc in result
            ],
        }
    )


def _simulate_eq21(plant: PlantParams, pf: ParameterFile, single: bool, seed: int) -> dict:
    from calib.sim.config import SimConfig
    from calib.sim.simulate import simulate
    from calib.validation.closed_loop import EQ21_S, HOLD_S, eq21_then_release
    from calib.validation.criteria import FAST, MOVING, check_run

    res = simulate(
        plant, pf, eq21_then_release, EQ21_S + HOLD_S, SimConfig(single_worm=single), seed=seed
    )
    tr = res.truth
    c = check_run(res, pf.controller.torque_limit)
    moving = np.abs(tr["theta_dot_true"].to_numpy()) > MOVING
    fa, fb = tr["F_Na"].to_numpy(), tr["F_Nb"].to_numpy()
    fast = np.abs(tr["theta_dot_true"].to_numpy()) > FAST
    lost = tr["F_Na_min"].to_numpy() <= 0.0
    if not single:
        lost |= tr["F_Nb_min"].to_numpy() <= 0.0
    slow = moving & ~fast
    k = thin(len(tr))
    return {
        "t": tr["t"].to_numpy()[k],
        "tau_u": tr["tau_u_true"].to_numpy()[k],
        "error": np.asarray(res.tracking_error)[k],
        "tau_a": tr["tau_m_alpha_true"].to_numpy()[k],
        "tau_b": tr["tau_m_beta_true"].to_numpy()[k],
        "F_Na": fa[k],
        "F_Nb": fb[k],
        "judged": fast[k],
        "fast_speed_rad_s": FAST,
        "min_F_N_fast": float(min(fa[fast].min(), fa[fast].min() if single else fb[fast].min()))
        if fast.any()
        else None,
        "slow_lost_fraction": float(np.mean(lost[slow])) if slow.any() else 0.0,
        "max_error": c.max_tracking_error_rad,
        "rms_error": c.rms_tracking_error_rad,
        "max_motor_torque": c.max_motor_torque_Nm,
        "min_F_Na_moving": float(fa[moving].min()) if moving.any() else None,
        "min_F_Nb_moving": float(fb[moving].min()) if moving.any() and not single else None,
        "min_F_Na": float(fa.min()),
        "min_F_Nb": None if single else float(fb.min()),
        "violations": list(c.violations),
    }


def closed_loop_data(
    new: ParameterFile, previous: ParameterFile | None, single: bool, seed: int
) -> dict[str, Any]:
    """Eq (21) then release, one simulation per file, on the plant of the new file."""
    sims = {"new": _simulate_eq21(new.plant, new, single, seed + 1)}
    if previous is not None:
        sims["old"] = _simulate_eq21(new.plant, previous, single, seed + 1)
    return plain({"sims": sims, "single_worm": single})

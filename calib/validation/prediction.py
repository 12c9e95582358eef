"""Prediction check: the identified plant, driven by the logged inputs, against the log.

On the held-out last part of a log the plant model (eq 7 with stiction, backlash
and end-float: the simulator's plant, no controller) is driven open loop by the
logged motor torques and user torque from a moment of rest, and its link angle
is compared with the logged ``theta``: ``fit % = 100 (1 - ||theta - theta_hat|| /
||theta - mean(theta)||)``. Starting at rest matters: the simulator starts still,
and a self-locking joint at rest has no hidden state but its angle.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.estimators.diagnostics import fit_percent
from calib.io.run import Run
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.profiles import replay
from calib.sim.simulate import simulate

REST_S = 0.2  # s without a worm-encoder count: at rest


def _rest_start(run: Run, t_from: float) -> int | None:
    """First sample after ``t_from`` that ends ``REST_S`` of no encoder change."""
    d = run.data
    ch = "phi_alpha" if "phi_alpha" in d else "theta"
    x = d[ch].to_numpy()
    t = d["t"].to_numpy()
    still = np.r_[True, np.diff(x) == 0]
    # length of the current run of still samples
    idx = np.arange(x.size)
    last_move = np.maximum.accumulate(np.where(still, -1, idx))
    ok = (t - t[np.clip(last_move, 0, None)] >= REST_S) & (last_move >= 0) & (t >= t_from)
    k = np.flatnonzero(ok)
    return int(k[0]) if k.size else None


def prediction_check(run: Run, plant: PlantParams, controller: ParameterFile,
                     holdout: float = 0.3, max_s: float = 60.0) -> dict:  # fmt: skip
    """Fit % of the open-loop plant prediction of ``theta`` on the held-out part.

    Returns ``fit_percent`` (None if no rest point in the held-out part), the
    window's start and length (s) and the rms error (rad).
    """
    tr = prediction_traces(run, plant, controller, holdout, max_s)
    if tr is None:
        return {"fit_percent": None, "why": "no moment of rest in the held-out part"}
    th, pred = tr["theta"], tr["theta_hat"]
    return {
        "fit_percent": fit_percent(th, pred),
        "start_s": tr["start_s"],
        "duration_s": tr["duration_s"],
        "rms_error_rad": float(np.sqrt(np.mean((th - pred) ** 2))),
    }


def prediction_traces(run: Run, plant: PlantParams, controller: ParameterFile,
                      holdout: float = 0.3, max_s: float = 60.0) -> dict | None:  # fmt: skip
    """The traces behind :func:`prediction_check` (for plots), or None without a rest point.

    Returns ``t`` (s from the log's start), ``theta`` (logged) and ``theta_hat``
    (the open-loop prediction) over the held-out window, and ``start_s``,
    ``duration_s`` of that window.
    """
    d = run.data
    t = d["t"].to_numpy()
    k0 = _rest_start(run, t[0] + (1.0 - holdout) * (t[-1] - t[0]))
    if k0 is None or "tau_m_alpha" not in d:
        return None
    k1 = int(np.searchsorted(t, t[k0] + max_s))
    # never across a gap (docs/data.md): a log of several test events restarts in each
    k1 = min(k1, next(g.stop for g in run.segments() if g.start <= k0 < g.stop))
    seg = d.iloc[k0:k1]
    single = "tau_m_beta" not in seg
    tm_b = np.zeros(len(seg)) if single else seg["tau_m_beta"].to_numpy()
    tm = np.stack([seg["tau_m_alpha"].to_numpy(), tm_b], axis=1)
    rate = 1.0 / run.period
    ctrl = dataclasses.replace(
        controller, controller=dataclasses.replace(controller.controller, rate_hz=rate)
    )
    th = seg["theta"].to_numpy()
    cfg = SimConfig(single_worm=single, quantize=False, theta0=float(th[0]))
    profile = replay(seg["t"].to_numpy(), seg["tau_u"].to_numpy())
    res = simulate(plant, ctrl, profile, len(seg) / rate, cfg, seed=0, open_loop_torques=tm)
    pred = res.truth["theta_true"].to_numpy()[: len(seg)]
    return {
        "t": seg["t"].to_numpy()[: pred.size] - t[0],
        "theta": th[: pred.size],
        "theta_hat": pred,
        "start_s": float(t[k0] - t[0]),
        "duration_s": float(pred.size / rate),
    }

"""Closed-loop replay of a log: a plant and this project's controller, the logged ``tau_u``.

For plots, not for the verdict. The replay simulates a parameter file's plant
under a model of the controller (laws 17/19 of docs/model.md, with the file's
gains and estimates) driven by the logged user torque, and compares its link
angle and leader torque with the log. A rig's controller differs from that model
in its details (velocity filter, deadband, follower ramp): on an independent
worn-joint log the motor-torque rms difference was 0.036 N m for the true plant
and for plants 10 to 20 % wrong alike (docs/model.md, "Identification facts").
So it tests the controller model as much as the plant: the data gate
(:mod:`calib.validation.data_gate`) decides, the replay illustrates. It applies
to logs with a user (``data_gate.has_user``) and, for the figures to mean
something, whose controller is known.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run
from calib.model.params import ParameterFile
from calib.sim.profiles import replay
from calib.sim.simulate import simulate
from calib.validation.data_gate import has_user

#: seconds of each log replayed (from its start; the replay needs no held-out part)
REPLAY_S = 30.0


@dataclasses.dataclass(frozen=True)
class ReplayTraces:
    """Logged and replayed traces of one log (SI units, ``t`` from the log's start).

    ``tau_lead`` is the leading worm's torque (alpha when moving negative, beta
    when moving positive; the follower's is a constant). ``theta_rms`` (rad) and
    ``tau_rms`` (N m) are the rms differences replayed - logged.
    """

    log: str
    t: NDArray[np.float64]
    theta: NDArray[np.float64]
    theta_replay: NDArray[np.float64]
    tau_lead: NDArray[np.float64]
    tau_lead_replay: NDArray[np.float64]
    theta_rms: float
    tau_rms: float


def _leader(tau_u: NDArray[np.float64], a: NDArray[np.float64],
            b: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
    """The leading worm's torque: beta moving positive (tau_u > 0), alpha negative."""
    return np.where(tau_u > 0, b, a)


def replay_traces(run: Run, pf: ParameterFile, seconds: float = REPLAY_S) -> ReplayTraces | None:
    """Replay the first ``seconds`` of ``run`` (its first segment) with ``pf``; None without a user.

    The controller runs ``pf`` (its plant section is what it believes) on the
    plant ``pf.plant``: the file's own view of the joint, as a reviewer compares
    an old and a new file on the same log.
    """
    d = run.data
    if not has_user(run) or "tau_m_beta" not in d:
        return None
    t = d["t"].to_numpy()
    first = run.segments()[0]
    stop = min(first.stop, int(np.searchsorted(t, t[0] + seconds)))
    if stop - first.start < 10:
        return None
    seg = d.iloc[first.start : stop]
    ts = seg["t"].to_numpy()
    ctrl = dataclasses.replace(
        pf, controller=dataclasses.replace(pf.controller, rate_hz=1.0 / run.period)
    )
    res = simulate(pf.plant, ctrl, replay(ts, seg["tau_u"].to_numpy()), len(seg) * run.period,
                   seed=0)  # fmt: skip
    n = min(len(seg), len(res.run.data))
    rd = res.run.data.iloc[:n]
    tu = seg["tau_u"].to_numpy()[:n]
    lead = _leader(tu, seg["tau_m_alpha"].to_numpy()[:n], seg["tau_m_beta"].to_numpy()[:n])
    lead_r = _leader(tu, rd["tau_m_alpha"].to_numpy(), rd["tau_m_beta"].to_numpy())
    th = seg["theta"].to_numpy()[:n]
    th_r = rd["theta"].to_numpy() + (th[0] - rd["theta"].to_numpy()[0])
    name = run.source.name if run.source is not None else "log"
    return ReplayTraces(
        log=name, t=ts[:n] - t[0], theta=th, theta_replay=th_r, tau_lead=lead,
        tau_lead_replay=lead_r, theta_rms=float(np.sqrt(np.mean((th_r - th) ** 2))),
        tau_rms=float(np.sqrt(np.mean((lead_r - lead) ** 2))),
    )  # fmt: skip

"""User-torque inputs tau_u(t) (N m) for the simulator."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Profile = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def eq21(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """The paper's Fig 7 input, eq (21): ``2.5 sgn(sin 0.5t) (tanh(3 cos t) - 1)``."""
    return 2.5 * np.sign(np.sin(0.5 * t)) * (np.tanh(3.0 * np.cos(t)) - 1.0)


def constant(value: float) -> Profile:
    """A constant user torque."""
    return lambda t: np.full_like(t, float(value))


def excitation(duration: float, seed: int = 0) -> Profile:
    """Piecewise excitation that exercises every plant parameter.

    Cycles through dwells at zero torque (breakaway), ramps, plateaus of
    increasing magnitude in both directions, with slow plateaus
    (|tau_u| = 0.2 and 0.4 N m, i.e. 0.002 and 0.004 rad/s with K_u = 0.01, in
    the Stribeck region below 0.006 rad/s) and a small multisine on the fast
    plateaus so that speed varies independently of load (damping, inertia).
    """
    rng = np.random.default_rng(seed)
    levels = np.array([0.2, 1.5, 0.4, 3.0, 1.0, 4.5, 2.0])
    knots_t = [0.0]
    knots_v = [0.0]
    t = 0.0
    i = 0
    while t < duration:
        a = levels[i % len(levels)] * (1 if (i // len(levels)) % 2 == 0 else -1)
        a *= 1.0 if i % 2 == 0 else -1.0
        dwell, ramp, hold = 0.6, 0.4, 2.0 + rng.uniform(0.0, 1.0)
        for dt_seg, v in ((dwell, 0.0), (ramp, a), (hold, a), (ramp, 0.0)):
            t += dt_seg
            knots_t.append(t)
            knots_v.append(v)
        i += 1
    kt = np.asarray(knots_t)
    kv = np.asarray(knots_v)
    freqs = np.array([0.7, 1.3, 2.9, 4.1])
    phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)

    def profile(tt: NDArray[np.float64]) -> NDArray[np.float64]:
        base = np.interp(tt, kt, kv)
        ms = (
            np.sum(np.sin(2.0 * np.pi * freqs[:, None] * tt[None, :] + phases[:, None]), axis=0)
            / freqs.size
        )
        # the multisine rides only on plateaus above 1 N m, keeping the sign of the base
        amp = 0.3 * np.clip(np.abs(base) - 1.0, 0.0, None)
        return base + np.sign(base) * amp * ms

    return profile


def replay(t_log: NDArray[np.float64], tau_u_log: NDArray[np.float64]) -> Profile:
    """The ``tau_u`` channel of a recorded log, linearly interpolated, time from 0."""
    t0 = t_log[0]
    return lambda t: np.interp(t, t_log - t0, tau_u_log)


def from_spec(
    spec: str, duration: float, seed: int = 0, mapping: str | Path | None = None
) -> tuple[Profile, float | None]:
    """Parse a CLI profile: ``eq21``, ``excite``, ``const:VALUE`` or a log file path.

    A log is read through ``mapping`` (a mapping file) if given.

    Returns the profile and, for a log, its duration (s).
    """
    if spec == "eq21":
        return eq21, None
    if spec == "excite":
        return excitation(duration, seed), None
    if spec.startswith("const:"):
        return constant(float(spec.split(":", 1)[1])), None
    from calib.io import read_run  # a replay reads a log

    run = read_run(Path(spec), mapping)
    if "tau_u" not in run.data:
        from calib.io.errors import LogError

        raise LogError(spec, "tau_u", "missing channel (needed to replay the user's torque)")
    t = run.data["t"].to_numpy()
    # n samples cover n sample periods (the last torque is held for one period)
    span = float(t[-1] - t[0] + np.median(np.diff(t))) if t.size > 1 else 0.0
    return replay(t, run.data["tau_u"].to_numpy()), span

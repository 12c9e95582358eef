"""Continuous force ramps of a static test: sweeps, side, branch and the samples fitted.

A motorised stand drives the force slowly and steadily, 0 -> +F -> 0 -> -F -> 0.
Every sample is then a point of the branch fit (:mod:`calib.measure.static_fit`)
once it is labelled with the side of the load and the branch (loading when
``|f|`` rises), both read from the force smoothed over 0.5 s. Left out:

- samples within ``band`` of zero force (``max(5 %`` of the peak, ``5 sigma_f)``):
  the worm crosses its axial play there, and before the first load its place in
  the play is unknown;
- the first 10 % of the peak force after each turnaround: a friction
  (Coulomb) hysteresis takes that long to cross from one branch to the other.

Derivations: ``docs/measurement.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.measure.static_steps import robust_sigma

SMOOTH_S = 0.5  # s, moving average of the force for its labels
BAND = 0.05  # of the peak force: dead band around zero force, left out
TURN = 0.10  # of the peak force: crossing between branches after a turnaround, left out
MIN_MOVING = 0.7  # share of the loaded part in which a ramp's force moves
MIN_SPAN = 0.5  # of the peak force: the span of a sweep
MIN_SWEEP = 20  # samples in a sweep (a table of one reading per step has a few)


@dataclass(frozen=True)
class Ramp:
    """What the force did (labels per sample; ``keep`` marks the samples fitted).

    Attributes:
        side: +1/-1 side of the load, kept through zero, 0 before the first load.
        branch: +1 unloading, -1 loading (the direction of ``|f|``, held while still).
        keep: samples fitted.
        moving: share of the loaded part (first to last sample beyond ``band``) in
            which the force moves.
        sweeps: monotone runs of the force spanning at least half the peak, of at
            least ``MIN_SWEEP`` samples.
        sigma_f: force noise (N), from successive differences.
    """

    side: NDArray[np.float64]
    branch: NDArray[np.float64]
    keep: NDArray[np.bool_]
    moving: float
    sweeps: int
    sigma_f: float

    @property
    def is_ramp(self) -> bool:
        return self.moving >= MIN_MOVING and self.sweeps >= 1

    def describe(self) -> str:
        return f"force moving {100 * self.moving:.0f} % of the time, {self.sweeps} sweep(s)"


def _hold(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each zero replaced by the last nonzero value before it (0 before any)."""
    idx = np.where(x != 0, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    return x[idx]


def _smooth(f: NDArray[np.float64], w: int) -> NDArray[np.float64]:
    """Centred moving average over ``w`` samples, edges padded with the end values."""
    if w <= 1:
        return f.copy()
    pad = np.pad(f, (w // 2, w - 1 - w // 2), mode="edge")
    c = np.concatenate(([0.0], np.cumsum(pad)))
    return (c[w:] - c[:-w]) / w


def analyse(f: NDArray[np.float64], period: float) -> Ramp:
    """Sweeps of the force ``f`` (N) sampled every ``period`` s, and the labels."""
    n = f.size
    f_max = float(np.max(np.abs(f)))
    sigma = robust_sigma(f)
    w = max(1, round(SMOOTH_S / period))
    fs = _smooth(f, w)
    i = np.arange(n)
    df = fs[np.minimum(i + w, n - 1)] - fs[np.maximum(i - w, 0)]  # change over ~1 s
    thr = max(0.01 * f_max, 6.0 * sigma * np.sqrt(2.0 / w))
    moving = np.abs(df) > thr
    direction = _hold(np.where(moving, np.sign(df), 0.0))
    band = max(BAND * f_max, 5.0 * sigma)
    loaded = np.abs(fs) > band
    side = _hold(np.where(loaded, np.sign(fs), 0.0))
    if loaded.any():
        a, z = np.flatnonzero(loaded)[[0, -1]]
        share = float(np.mean(moving[a : z + 1]))
    else:
        share = 0.0
    # sweeps: runs of one direction while moving
    run = np.concatenate(([0], np.cumsum(np.diff(direction) != 0)))
    runs = run[moving]
    n_sweeps = 0
    if runs.size:
        lo = np.full(run[-1] + 1, np.inf)
        hi = np.full(run[-1] + 1, -np.inf)
        np.minimum.at(lo, runs, fs[moving])
        np.maximum.at(hi, runs, fs[moving])
        long = np.bincount(runs, minlength=lo.size) >= MIN_SWEEP
        n_sweeps = int(np.sum((hi - lo >= MIN_SPAN * f_max) & long))
    branch = np.where(direction * side > 0, -1.0, 1.0)  # |f| rising: loading
    branch[direction == 0] = -1.0
    # the crossing between branches after a turnaround of |f| (within one side)
    seg = np.concatenate(([0], np.cumsum(np.diff(side) != 0)))
    a_f = np.abs(fs)
    peak = np.maximum.accumulate(a_f + seg * (2.0 * f_max + 1.0)) - seg * (2.0 * f_max + 1.0)
    turning = (branch > 0) & (peak - a_f < TURN * f_max)
    keep = loaded & (side != 0) & ~turning
    return Ramp(side, branch, keep, share, n_sweeps, sigma)

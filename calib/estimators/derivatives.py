"""Link speed and acceleration from encoder angles: one zero-phase Gaussian filter.

The finest position channel is used (``position_source``): the worm encoders
divided by the ratio N (7.3 times finer than the paper's link encoder at 2000
counts/rev; docs/model.md), averaged over both worms on a dual-worm rig, unless the
link encoder counts finer (a 20-bit one), else the link encoder. Speed and
acceleration are the first and second derivatives of the position smoothed by a
Gaussian kernel ``g``: ``theta_dot = g' * theta``, ``theta_ddot = g'' * theta``,
and the torques are smoothed by the same ``g``. Because one linear filter acts on
both sides, eq (7) still holds exactly for the filtered signals wherever it is
linear (one direction of motion, friction past the Stribeck region); a
Savitzky-Golay second derivative is a different filter from the SG smoother and
biases the inertias (docs/estimators.md). Each segment between gaps is filtered
on its own (docs/data.md), and the kernel half-width (4 sigma) at each segment end is
marked invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run
from calib.model.params import PlantParams

TRUNCATE = 4.0  # kernel half-width in sigmas


@dataclass(frozen=True)
class Kinematics:
    """Filtered link angle (rad), speed (rad/s), acceleration (rad/s^2), validity."""

    theta: NDArray[np.float64]
    theta_dot: NDArray[np.float64]
    theta_ddot: NDArray[np.float64]
    valid: NDArray[np.bool_]
    source: str
    resolution: float  # rad at the link of one count of the source
    sigma_s: float  # filter width, s
    position: NDArray[np.float64]  # the source's unfiltered angle, rad
    pattern: float  # rad: the count whose pattern the source carries (pattern_count)


def position_source(run: Run, plant: PlantParams) -> tuple[NDArray[np.float64], str]:
    """The finest link-angle signal of the run (rad) and its name.

    The worm encoders / N (averaged over both worms on a dual-worm rig), unless the
    link encoder counts on a finer grid: with the paper's 20 000 counts the worms
    are 7.3 times finer, but a 20-bit link encoder is 7 times finer than they are,
    and the coarser channel's counts would be noise in the regressors that
    attenuates the dampings (errors in variables; docs/estimators.md, "Position
    channel"). A channel whose steps are not on a grid (an ideal simulation) is
    not compared: the worms are kept.
    """
    d = run.data
    if "phi_alpha" in d and "phi_beta" in d:
        x = 0.5 * (d["phi_alpha"].to_numpy() / plant.N + d["phi_beta"].to_numpy() / plant.N_beta)
        name = "worm encoders / N"
    elif "phi_alpha" in d:
        x, name = d["phi_alpha"].to_numpy() / plant.N, "alpha worm encoder / N"
    else:
        return d["theta"].to_numpy(), "link encoder"
    if "theta" in d:
        link = d["theta"].to_numpy()
        q_link, q_worm = _grid(link), _grid(x)
        if 0.0 < q_link < q_worm:
            return link, "link encoder (finer than the worm encoders / N)"
    return x, name


def pattern_count(run: Run, plant: PlantParams) -> float:
    """The count (rad at the link) whose pattern the position channel carries.

    A channel's own count; for the average of both worms / N, the coarser worm's.
    The average steps at half a count where the two encoders' edges interleave, but
    unless they are offset by exactly half a count its pattern still repeats at the
    full count, and that is what a filter must average away (the speed ripple's
    width, least squares' ``ripple_width``). A channel not on a grid: its smallest step.
    """
    return _pattern(run, plant, *position_source(run, plant))


def _pattern(run: Run, plant: PlantParams, x: NDArray[np.float64], name: str) -> float:
    """``pattern_count`` of the channel ``x`` that ``position_source`` named ``name``."""
    d = run.data
    if name == "worm encoders / N":
        q = max(_grid(d["phi_alpha"].to_numpy()) / plant.N,
                _grid(d["phi_beta"].to_numpy()) / plant.N_beta)  # fmt: skip
    else:
        q = _grid(x)
    return q if q > 0.0 else _resolution(x)


def _resolution(x: NDArray[np.float64]) -> float:
    steps = np.abs(np.diff(x))
    steps = steps[steps > 1e-15]
    return float(np.min(steps)) if steps.size else 0.0


def _grid(x: NDArray[np.float64]) -> float:
    """The count of a quantized channel (its smallest step, when every step is a
    whole number of it to 1 %), else 0 (not on a grid, or never moves)."""
    steps = np.abs(np.diff(x))
    steps = steps[steps > 1e-15]
    if not steps.size:
        return 0.0
    q = float(np.min(steps))  # _resolution's value, from the same differences
    return q if np.all(np.abs(steps / q - np.round(steps / q)) < 0.01) else 0.0


def kernels(sigma_samples: float) -> tuple[NDArray, NDArray, NDArray]:
    """Gaussian smoothing kernel and its first and second derivative kernels.

    Sampled, then corrected so that the discrete moments are exact: ``k0`` sums
    to 1; ``k1`` maps ``n`` to 1 and constants to 0; ``k2`` maps ``n^2`` to 2 and
    ``1``, ``n`` to 0 (for convolution ``y[n] = sum_m k[m] x[n - m]``). Without
    the correction the sampled second-derivative kernel leaks the signal's mean
    into the acceleration (7 % on a sine here).
    """
    half = int(np.ceil(TRUNCATE * sigma_samples))
    m = np.arange(-half, half + 1, dtype=np.float64)
    g = np.exp(-0.5 * (m / sigma_samples) ** 2)
    k0 = g / g.sum()
    k1 = -m * g / np.sum(m * m * g)
    s0, s2, s4 = g.sum(), np.sum(m**2 * g), np.sum(m**4 * g)
    a, b = np.linalg.solve([[s2, s0], [s4, s2]], [0.0, 2.0])
    k2 = (a * m * m + b) * g
    return k0, k1, k2


def _convolve(x: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
    half = k.size // 2
    padded = np.concatenate([np.full(half, x[0]), x, np.full(half, x[-1])])
    return np.convolve(padded, k, mode="valid")


def filt(run: Run, x: NDArray[np.float64], sigma_s: float, order: int = 0,
         gap_periods: float = 10.0) -> NDArray[np.float64]:  # fmt: skip
    """Gaussian filter (``order``-th derivative, SI per s^order) of ``x``, per segment."""
    dt = run.period
    k = kernels(sigma_s / dt)[order]
    out = np.full(x.shape, np.nan)
    for seg in run.segments(gap_periods):
        if seg.stop - seg.start > k.size:
            out[seg] = _convolve(x[seg], k) / dt**order
    return out


def noise_gain(sigma_samples: float, order: int) -> float:
    """||kernel||_2: white-noise gain of the filter, per unit dt^order."""
    return float(np.linalg.norm(kernels(sigma_samples)[order]))


def differentiate(run: Run, plant: PlantParams, sigma_s: float = 0.03,
                  gap_periods: float = 10.0) -> Kinematics:  # fmt: skip
    """Speed and acceleration of the finest angle channel (see module docstring)."""
    x, name = position_source(run, plant)
    th = filt(run, x, sigma_s, 0, gap_periods)
    thd = filt(run, x, sigma_s, 1, gap_periods)
    thdd = filt(run, x, sigma_s, 2, gap_periods)
    valid = np.isfinite(thdd)
    edge = int(np.ceil(TRUNCATE * sigma_s / run.period))  # the kernel half-width
    for seg in run.segments(gap_periods):
        valid[seg.start : seg.start + edge] = False
        valid[max(seg.stop - edge, seg.start) : seg.stop] = False
    return Kinematics(th, thd, thdd, valid, name, _resolution(x), sigma_s, x,
                      _pattern(run, plant, x, name))  # fmt: skip

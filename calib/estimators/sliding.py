"""Steady sliding or stick-slip, per window, from the encoders' count-crossing times.

Slow closed-loop motion is steady on one rig and stick-slips on another (the
controller's feedback decides; docs/model.md, "Identification facts"). Equation error
over stick-slip is biased: the smoothing filter averages a stuck phase, where the
friction is static and indeterminate, with a fast one. Only the windows that
stick-slip are to be dropped, not all slow motion.

The encoders tell the two apart without any model. In steady sliding the count
crossings of a worm encoder come at a smoothly varying rate, so their sample
indices against the count number lie on a low-order polynomial, off it only by
the sampling of the crossing (uniform within one sample: std 1/sqrt(12)). A
stall, or a limit cycle faster than the counts, bunches the crossings: the
residual of the polynomial fit grows to a fraction of the count interval. A
window is stick-slip when the residual rms exceeds ``RESID_MAX`` samples on
either worm channel (docs/estimators.md, "Stick-slip per window";
tests/test_sliding.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run

#: window length, s: several counts at the slowest speed used (0.001 rad/s is one
#: worm count per 26 ms at the link), short against a plateau of ordinary use
WINDOW_S = 0.25
#: crossings a window needs to be judged (a quadratic has 3 coefficients)
MIN_CROSSINGS = 6
#: residual rms (samples) above which a window is stick-slip: sampling alone gives
#: 0.29; a steady controller's speed ripple adds a few tenths (measured on steady
#: slow sliding: 95th percentile 0.6), stick-slip gives 2 to 10 (half a count interval)
RESID_MAX = 1.0
#: rad at the link: a channel finer than this (or not quantized at all, as in an
#: ideal simulation) is counted at this resolution, far finer than any encoder
RES_MIN = 1.0e-6


@dataclass(frozen=True)
class SlidingCheck:
    """Per-sample verdict of :func:`stick_slip` and its per-window figures.

    Attributes:
        stick_slip: True on samples of a window judged stick-slip.
        unjudged: True on samples of a window with too few crossings to judge
            (slower than ``MIN_CROSSINGS`` counts per window, or at rest).
        resid_rms: per window, the larger of the channels' residual rms (samples;
            NaN when unjudged).
        window: samples per window.
    """

    stick_slip: NDArray[np.bool_]
    unjudged: NDArray[np.bool_]
    resid_rms: NDArray[np.float64]
    window: int


def _channel_residual(x: NDArray[np.float64], window: int, n_win: int) -> NDArray[np.float64]:
    """Residual rms (samples) of a quadratic fit of crossing index vs count, per window."""
    step = np.diff(x)
    res = np.min(np.abs(step[step != 0])) if np.any(step != 0) else 0.0
    out = np.full(n_win, np.nan)
    if res == 0.0:
        return out
    counts = np.round((x - x[0]) / res) if res >= RES_MIN else np.floor((x - x[0]) / RES_MIN)
    k = np.flatnonzero(np.diff(counts) != 0) + 1  # first sample showing the new count
    pos = counts[k]  # count number reached (signed)
    w = k // window
    n = np.bincount(w, minlength=n_win).astype(float)
    # centre per window for conditioning, then the 3x3 normal equations per window
    t0 = np.bincount(w, weights=k, minlength=n_win) / np.maximum(n, 1)
    p0 = np.bincount(w, weights=pos, minlength=n_win) / np.maximum(n, 1)
    t, p = k - t0[w], pos - p0[w]
    s = [np.bincount(w, weights=p**j, minlength=n_win) for j in range(5)]
    b = [np.bincount(w, weights=t * p**j, minlength=n_win) for j in range(3)]
    a = np.stack(
        [np.stack([s[0], s[1], s[2]], -1), np.stack([s[1], s[2], s[3]], -1),
         np.stack([s[2], s[3], s[4]], -1)], -2,
    )  # fmt: skip
    ok = n >= MIN_CROSSINGS
    ok &= np.abs(np.linalg.det(np.where(ok[:, None, None], a, np.eye(3)))) > 1e-9
    coef = np.zeros((n_win, 3))
    if np.any(ok):
        coef[ok] = np.linalg.solve(a[ok], np.stack(b, -1)[ok][..., None])[..., 0]
    fit = coef[w, 0] + coef[w, 1] * p + coef[w, 2] * p**2
    ss = np.bincount(w, weights=(t - fit) ** 2, minlength=n_win)
    out[ok] = np.sqrt(ss[ok] / (n[ok] - 3))
    return out


def stick_slip(run: Run, n_alpha: float, n_beta: float,
               window_s: float = WINDOW_S) -> SlidingCheck:  # fmt: skip
    """Judge each window of ``run`` steady or stick-slip from its worm encoders.

    Args:
        run: the log; uses ``phi_alpha`` and ``phi_beta`` (rad at the worm shaft),
            else ``theta``.
        n_alpha, n_beta: reduction ratios (phi / theta), to put counts at the link
            (only the count pattern matters; they keep the units honest).
        window_s: window length, s.
    """
    d = run.data
    window = max(round(window_s / run.period), 2)
    n_win = len(d) // window + 1
    chans = [(c, n) for c, n in (("phi_alpha", n_alpha), ("phi_beta", n_beta)) if c in d]
    if not chans:
        chans = [("theta", 1.0)]
    rms = np.stack([_channel_residual(d[c].to_numpy() / n, window, n_win) for c, n in chans])
    judged = np.all(np.isfinite(rms), axis=0)
    worst = np.where(judged, np.nanmax(np.where(np.isfinite(rms), rms, -1.0), axis=0), np.nan)
    per_sample = np.arange(len(d)) // window
    bad_win = judged & (worst > RESID_MAX)
    return SlidingCheck(bad_win[per_sample], ~judged[per_sample], worst, window)

"""Encoder quantization as a source of bias: measure it by coarsening the encoders.

Encoder counts put an error of up to half a count on every angle. After the
smoothing differentiator that error is small but not independent of the motion
(errors in the regressors of eq (7)). The noise model of the covariance cannot
see a bias, so the estimator looks for one: it refits on the same run with every
encoder re-quantized to twice its count (``coarsen``) and takes the shift.

The coarser fit also carries more noise, independent of ours, so part of the
shift is noise: its variance is the coarse fit's std^2 less ours (a Hausman
comparison). Only the excess counts as systematic; half of it is added to the
std (with a bias growing as the count or as its square, half spans both). The
refit keeps the same parameters free: one the coarser counts would lose would
otherwise carry no quantization std at all (the dampings of an operation log).
It is a check, not a correction: on operation logs about half of the dampings'
bias is quantization (2000-count worm encoders -4.6 % against -2.3 % with
131 072 counts, the same seeds), but the coarser refit's shift scatters by
+-4 % from seed to seed, so shifting the estimate by it would add noise
(docs/estimators.md, "Quantization"; tests/test_ls_estimator.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from calib.io.run import Run

#: the encoder channels of a motion log
ENCODERS = ("theta", "phi_alpha", "phi_beta")


def count_of(x: NDArray[np.float64]) -> float:
    """Encoder count (rad) of a logged angle: its smallest non-zero step; 0 if none."""
    steps = np.abs(np.diff(x))
    steps = steps[steps > 1e-12]
    if steps.size == 0:
        return 0.0
    q = float(np.min(steps))
    # a continuous (unquantized) signal has no common step: its steps are not multiples
    multiples = steps / q
    if np.median(np.abs(multiples - np.round(multiples))) > 0.05:
        return 0.0
    return q


def coarsen(run: Run, factor: int = 2) -> tuple[Run, bool]:
    """The run with every quantized encoder re-quantized to ``factor`` counts.

    Returns the new run and whether any channel was quantized at all (an ideal
    log has nothing to coarsen, and then no quantization bias).
    """
    data = run.data.copy()
    any_quantized = False
    for ch in ENCODERS:
        if ch not in data:
            continue
        x = data[ch].to_numpy()
        q = count_of(x)
        if q == 0.0:
            continue
        any_quantized = True
        step = factor * q
        data[ch] = np.floor(x / step + 0.5) * step
    return dataclasses.replace(run, data=data), any_quantized

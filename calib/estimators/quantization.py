"""Encoder quantization as a source of bias: measure it by coarsening the encoders.

Encoder counts put an error of up to half a count on every angle. After the
smoothing differentiator that error is small but not independent of the motion
(errors in the regressors of eq (7)), and it biases the parameters that rest on
speed differences, the dampings most (10 to 20 % low with 2000-count worm
encoders, docs/estimators.md). The noise model of the covariance cannot see a
bias, so the estimator measures it: it refits on the same run with every encoder
re-quantized to twice its count (``coarsen``) and takes the shift.

If the bias grows as the square of the count (the variance of the quantization
error, as for errors in variables), the fit at count ``q`` carries ``b`` and the
one at ``2q`` carries ``4b``, so ``b = (a - a_2q)/3`` is the correction. If it
grows linearly, ``b = a - a_2q``. The estimator applies the quadratic correction
and adds half the shift, ``|a - a_2q|/2``, as a systematic std that spans both
laws (docs/estimators.md; tests/test_ls_estimator.py checks it on quantized
logs).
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

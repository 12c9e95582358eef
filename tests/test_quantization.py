"""Encoder-count detection and re-quantization used by the quantization check."""

from __future__ import annotations

import numpy as np
import pandas as pd

from calib.estimators.quantization import coarsen, count_of
from calib.io.run import Run


def test_count_of_finds_the_encoder_step_and_rejects_continuous_signals():
    rng = np.random.default_rng(0)
    q = 2 * np.pi / 2000
    x = np.cumsum(rng.normal(0.0, 0.01, 5000))
    assert abs(count_of(np.round(x / q) * q) - q) < 1e-9 * q
    assert count_of(x) == 0.0  # a continuous signal has no common step
    assert count_of(np.zeros(10)) == 0.0


def test_coarsen_doubles_the_count_and_keeps_other_channels():
    q = 2 * np.pi / 2000
    t = np.arange(4000) / 600.0
    phi = np.round(np.sin(t) * 50 / q) * q
    run = Run(pd.DataFrame({"t": t, "phi_alpha": phi, "tau_u": np.sin(t)}))
    out, quantized = coarsen(run)
    assert quantized
    assert abs(count_of(out.data["phi_alpha"].to_numpy()) - 2 * q) < 1e-9
    # re-quantization moves each angle by at most one old count
    assert np.max(np.abs(out.data["phi_alpha"] - phi)) <= q * (1 + 1e-9)
    np.testing.assert_array_equal(out.data["tau_u"], run.data["tau_u"])
    np.testing.assert_array_equal(run.data["phi_alpha"], phi)  # the input is not changed

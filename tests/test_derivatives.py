"""The Gaussian derivative filter: exact moments, accuracy, gaps, noise gain."""

from __future__ import annotations

import numpy as np
import pandas as pd

from calib.estimators.derivatives import differentiate, filt, kernels, noise_gain
from calib.io.run import Run
from calib.model.params import PlantParams


def test_kernel_moments_are_exact():
    for sig in (3.0, 10.0, 18.0):
        k0, k1, k2 = kernels(sig)
        m = np.arange(k0.size) - k0.size // 2
        # convolution y[n] = sum k[m] x[n-m]: k0 keeps constants, k1 maps n -> 1, k2 n^2 -> 2
        assert abs(k0.sum() - 1) < 1e-12
        assert abs(k1.sum()) < 1e-12 and abs(-np.sum(m * k1) - 1) < 1e-12
        assert abs(k2.sum()) < 1e-12 and abs(np.sum(m * k2)) < 1e-12
        assert abs(np.sum(m * m * k2) - 2) < 1e-12


def _run(t, theta):
    return Run(pd.DataFrame({"t": t, "theta": theta}))


def test_derivatives_of_a_sine_match_the_smoothed_analytic_ones():
    dt = 1 / 600
    t = np.arange(6000) * dt
    w = 2.0
    run = _run(t, 0.1 + 0.05 * np.sin(w * t))  # offset: a leaky kernel would show it
    sigma = 0.03
    kin = differentiate(run, PlantParams(), sigma)
    atten = np.exp(-0.5 * (w * sigma) ** 2)  # the Gaussian's response at w
    v = kin.valid
    # the kernels are truncated at 4 sigma and renormalised to exact moments, which
    # moves their response at w by ~0.1 % (the m^2-weighted tail beyond 4 sigma)
    np.testing.assert_allclose(kin.theta_dot[v], 0.05 * w * np.cos(w * t[v]) * atten,
                               atol=3e-3 * 0.05 * w)  # fmt: skip
    np.testing.assert_allclose(kin.theta_ddot[v], -0.05 * w**2 * np.sin(w * t[v]) * atten,
                               atol=3e-3 * 0.05 * w**2)  # fmt: skip
    assert kin.source == "link encoder"


def test_filters_never_span_a_gap():
    dt = 1 / 600
    t = np.r_[np.arange(1200), np.arange(1200) + 1500] * dt  # 300 periods missing
    theta = np.r_[np.zeros(1200), np.ones(1200)]  # a jump across the gap
    run = _run(t, theta)
    kin = differentiate(run, PlantParams(), 0.03)
    # each segment is constant: zero speed everywhere it is valid, no spike at the gap
    assert np.all(np.abs(kin.theta_dot[kin.valid]) < 1e-12)
    assert not kin.valid[1199] and not kin.valid[1200]
    assert np.all(np.isfinite(filt(run, theta, 0.03)))


def test_noise_gain_matches_white_noise_through_the_filter():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(200_000)
    run = _run(np.arange(x.size) / 600, x)
    for order in (0, 1, 2):
        y = filt(run, x, 0.03, order) * (1 / 600) ** order
        # std of filtered white noise = ||k||; 200k samples: 1 % statistical error
        assert abs(np.std(y[1000:-1000]) / noise_gain(0.03 * 600, order) - 1) < 0.02

"""The Gaussian derivative filter: exact moments, accuracy, gaps, noise gain."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from calib.estimators.derivatives import (
    _grid,
    differentiate,
    filt,
    kernels,
    noise_gain,
    pattern_count,
    position_source,
)
from calib.io import read_run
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


def _worm_run(link_counts: int | None, worm_counts: int = 2000) -> Run:
    """A dual-worm run: the link angle read by a ``link_counts`` encoder (None: not
    quantized) and both worms by ``worm_counts`` ones."""
    p = PlantParams()
    t = np.arange(3000) / 600.0
    theta = 0.01 + 0.02 * np.sin(1.3 * t)

    def count(x, n):
        q = 2 * np.pi / n
        return np.floor(x / q) * q

    link = theta if link_counts is None else count(theta, link_counts)
    return Run(pd.DataFrame({"t": t, "theta": link,
                             "phi_alpha": count(p.N * theta, worm_counts),
                             "phi_beta": count(p.N_beta * theta, worm_counts)}))  # fmt: skip


def test_the_finest_position_channel_is_used():
    """Worm encoders / N unless the link encoder counts on a finer grid: the paper's
    20 000-count link is 7.3 times coarser than 2000-count worms / N, a 20-bit one 7
    times finer (docs/estimators.md, "Position channel")."""
    p = PlantParams()
    assert position_source(_worm_run(20_000), p)[1] == "worm encoders / N"
    name = position_source(_worm_run(2**20), p)[1]
    assert name.startswith("link encoder")
    kin = differentiate(_worm_run(2**20), p)
    assert abs(kin.resolution - 2 * np.pi / 2**20) < 1e-3 * 2 * np.pi / 2**20
    # a link channel not on a grid (an ideal simulation's) is not compared
    assert position_source(_worm_run(None), p)[1] == "worm encoders / N"


def test_the_count_pattern_is_the_coarser_worms():
    """The shipped worn-excite log's two 2000-count worms interleave: their average /
    N steps at half a count, but its pattern repeats at the full count, and that is
    what the speed ripple's filter must average away (docs/estimators.md, "Speed
    ripple"): 2 pi / (2000 N), which needs a 20 ms filter, wider than half the 30 ms
    one, so no ripple is modelled on it."""
    from pathlib import Path

    p = PlantParams()
    run = read_run(Path(__file__).resolve().parents[1] / "datasets" / "logs" / "worn-excite.mcap")
    x, name = position_source(run, p)
    assert name == "worm encoders / N"
    count = 2 * np.pi / (2000 * p.N)
    assert _grid(x) == pytest.approx(count / 2, rel=1e-6)
    assert pattern_count(run, p) == pytest.approx(count, rel=1e-6)

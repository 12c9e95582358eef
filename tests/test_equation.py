"""Eq (7) as an equation error: the window's mean where friction curves."""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.estimators.equation import Ripple, Samples, terms
from calib.model.params import PlantParams


def _one(tau_ma: float, tau_mb: float, v: float, ripple: Ripple | None = None) -> Samples:
    return Samples(np.zeros(1), np.full(1, tau_ma), np.full(1, tau_mb), np.full(1, v),
                   np.zeros(1), ripple=ripple)  # fmt: skip


def _ripple_window(p: PlantParams, rel: float) -> tuple[float, float, float]:
    """Residual over one period of a sinusoidal ripple of ``rel`` of the speed at the
    Stribeck curve's knee (worm speed ``epsilon cos gamma``), with the motor torques
    rippling in phase: (exact mean, value at the mean, two-point rule), N m."""
    v0 = p.epsilon * np.cos(p.gamma) * np.tan(p.gamma) / p.r_theta  # rad/s at the link
    tau0, amp_t, amp_v = (0.3, -0.1), (0.05, 0.02), rel * v0
    wave = np.sin(np.linspace(0.0, 2.0 * np.pi, 4001)[:-1])
    period = Samples(np.zeros_like(wave), tau0[0] + amp_t[0] * wave, tau0[1] + amp_t[1] * wave,
                     v0 + amp_v * wave, np.zeros_like(wave))  # fmt: skip
    exact = float(terms(p, period)["residual"].mean())
    at_mean = float(terms(p, _one(*tau0, v0))["residual"][0])
    # sd = A / sqrt(2), cov(v, tau) = A B / 2 for two sines in phase
    ripple = Ripple(np.full(1, amp_v / np.sqrt(2.0)), np.full(1, amp_v * amp_t[0] / 2.0),
                    np.full(1, amp_v * amp_t[1] / 2.0))  # fmt: skip
    two_point = float(terms(p, _one(*tau0, v0, ripple))["residual"][0])
    return exact, at_mean, two_point


def test_two_points_give_the_windows_mean_of_a_curved_friction():
    """docs/estimators.md, "Speed ripple": on a sinusoidal ripple of 10 to 50 % of
    the speed at the Stribeck curve's knee, the residual at the mean speed misses the
    period's mean (the curve is convex). The two points ``v +- sd``,
    ``tau_m +- cov / sd`` carry its second-order terms exactly; what is left is
    fourth order, about ``rel^2 / 96`` of the miss on an exponential curve (the
    sine's fourth moment is 3/8 A^4, the two points' 1/4 A^4)."""
    p = PlantParams()
    for rel in (0.1, 0.2, 0.3, 0.5):
        exact, at_mean, two_point = _ripple_window(p, rel)
        miss = abs(at_mean - exact)
        assert miss > 0.1 * rel**2, rel  # N m at the link: the curve feels the ripple
        assert abs(two_point - exact) < rel**2 / 48 * miss, (rel, miss, two_point - exact)


def test_no_ripple_changes_nothing():
    p = PlantParams()
    v = np.linspace(1e-3, 0.05, 7)
    x = Samples(np.zeros(7), np.full(7, 0.2), np.full(7, -0.1), v, np.ones(7))
    flat = dataclasses.replace(x, ripple=Ripple(np.zeros(7), np.zeros(7), np.zeros(7)))
    assert np.array_equal(terms(p, x)["residual"], terms(p, flat)["residual"])

"""epsilon from the run-ups of a simulated breakaway test (output error), known truth.

The breakaway test is the rig's: 2000-count worm encoders, 12-bit torques with
noise, open-loop leader ramps at 0.05 N m/s against a follower holding 0.15 N m.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimators.api import estimate
from calib.estimators.breakaway import BreakawayEstimator
from calib.estimators.runup import RunupEstimator, _events
from calib.model.params import ParameterFile, PlantParams
from calib.sim.breakaway_test import breakaway_log, breakaway_runs
from calib.sim.config import SimConfig
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

WORN = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                 mu_d_beta=0.154, C_alpha=0.0013, C_beta=0.0012)  # fmt: skip
START = WORN.with_values(epsilon=0.002)  # the fit starts 2x off


def _mu_s(runs):
    b = BreakawayEstimator().fit(runs, WORN)
    names = ("mu_s_alpha", "mu_s_beta")
    return tuple(b.params_[n] for n in names), tuple(b.std_[n] for n in names)


@pytest.fixture(scope="module")
def runs():
    return breakaway_runs(WORN, seed=50)


@pytest.fixture(scope="module")
def fitted(runs):
    return RunupEstimator().fit(runs, START, *_mu_s(runs))


def test_epsilon_within_30_percent_and_3_std(fitted):
    assert fitted.identified_["epsilon"], fitted.reasons_
    eps, std = fitted.params_["epsilon"], fitted.std_["epsilon"]
    # the tolerance with slow segments; measured -15 to +4 % over 12 seeds
    assert abs(eps / WORN.epsilon - 1) < 0.30
    assert abs(eps - WORN.epsilon) < 3 * std
    # the crossing-time residuals are the encoders' one-sample timing noise: the
    # residual variance in units of (T^2 / 12) is near 1 when the model fits
    assert 0.8 < fitted.diagnostics_["residual_var"] < 2.0
    assert fitted.diagnostics_["events"] == 6


def test_one_direction_is_not_enough(runs):
    neg = [r for r in runs if np.mean(r.data["tau_m_alpha"]) < 0]  # alpha leads negative
    assert 0 < len(neg) < len(runs)
    r = RunupEstimator().fit(neg, START, *_mu_s(runs))
    assert not r.identified_["epsilon"]
    assert r.params_["epsilon"] == START.epsilon  # never a number the data did not give
    assert "both" in r.reasons_["epsilon"]


def test_closed_loop_log_has_no_clean_run_ups():
    res = simulate(WORN, ParameterFile(), excitation(20.0, 5), 20.0, SimConfig(), seed=5)
    r = RunupEstimator().fit([res.run], START, (0.15, 0.176), (0.005, 0.005))
    assert not r.identified_["epsilon"]
    assert r.params_["epsilon"] == START.epsilon


def test_one_log_of_events_gives_the_same_epsilon(fitted):
    """The shipped form: the six events in one log, a gap between each (segments)."""
    log = breakaway_log(WORN, seed=50)
    assert len(log.segments()) == 6
    # every window inside its own event: the same crossings as the separate runs
    one = _events([log], START, 0.3, 0.25)
    apart = _events(breakaway_runs(WORN, seed=50), START, 0.3, 0.25)
    assert len(one) == len(apart) == 6
    for a, b in zip(one, apart, strict=True):
        assert np.allclose(a.crossings[0][0], b.crossings[0][0], atol=1e-9)
        assert np.array_equal(a.torques, b.torques)
    r = RunupEstimator().fit([log], START, *_mu_s([log]))
    assert r.identified_["epsilon"]
    # the same samples with times shifted by whole seconds: the optimizer's path over the
    # plant's 12 kHz onset steps differs at the last digit, and the estimates by 3.5 %,
    # inside the statistical std (3.7 %): the fit is that flat there
    stat = fitted.diagnostics_["statistical_rel_std"] * fitted.params_["epsilon"]
    assert abs(r.params_["epsilon"] - fitted.params_["epsilon"]) < 1.5 * stat


def test_estimate_uses_the_run_ups_when_ls_cannot(runs):
    motion = simulate(WORN, ParameterFile(), excitation(60.0, 5), 60.0, SimConfig(), seed=7)
    out = estimate([motion.run, *runs], PlantParams())
    ls = out["diagnostics"]["ls"]
    assert "runup" in out["diagnostics"]
    assert out["identified"]["epsilon"], out["reasons"].get("epsilon")
    assert abs(out["params"]["epsilon"] / WORN.epsilon - 1) < 0.30
    assert abs(out["params"]["epsilon"] - WORN.epsilon) < 3 * out["std"]["epsilon"]
    # it enters the covariance on its own (separate data)
    k = out["cov_names"].index("epsilon")
    assert np.asarray(out["cov"])[k, k] == pytest.approx(out["std"]["epsilon"] ** 2)
    assert ls["samples_used"] > 0

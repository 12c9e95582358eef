"""mu_s and epsilon from the run-ups of a simulated breakaway test (output error).

The breakaway test is the rig's: 2000-count worm encoders, 12-bit torques with
noise, open-loop leader ramps at 0.05 N m/s against a follower holding 0.15 N m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.estimators.api import _least_squares, _with_breakaway, estimate
from calib.estimators.breakaway import BreakawayEstimator
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.runup import RunupEstimator, _events
from calib.model.params import ParameterFile, PlantParams
from calib.sim.breakaway_test import breakaway_log, breakaway_runs
from calib.sim.config import SimConfig
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

WORN = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                 mu_d_beta=0.154, C_alpha=0.0013, C_beta=0.0012)  # fmt: skip
START = WORN.with_values(epsilon=0.002)  # the fit starts 2x off


def _start(runs):
    """The fit's start: epsilon 2x off, mu_s from the onsets (2 to 4 % high)."""
    b = BreakawayEstimator().fit(runs, WORN)
    return START.with_values(mu_s_alpha=b.params_["mu_s_alpha"], mu_s_beta=b.params_["mu_s_beta"])


@pytest.fixture(scope="module")
def runs():
    return breakaway_runs(WORN, seed=50)


@pytest.fixture(scope="module")
def fitted(runs):
    return RunupEstimator().fit(runs, _start(runs))


def test_epsilon_within_30_percent_and_3_std(fitted):
    assert fitted.identified_["epsilon"], fitted.reasons_
    eps, std = fitted.params_["epsilon"], fitted.std_["epsilon"]
    # the tolerance with slow segments; measured -8 to +16 % over 12 seeds
    assert abs(eps / WORN.epsilon - 1) < 0.30
    assert abs(eps - WORN.epsilon) < 3 * std


def test_mu_s_refined_to_well_within_5_percent(fitted, runs):
    b = BreakawayEstimator().fit(runs, WORN)
    for name in ("mu_s_alpha", "mu_s_beta"):
        assert fitted.identified_[name], fitted.reasons_
        truth = getattr(WORN, name)
        # measured within 0.3 % over 12 seeds; the onset fit it starts from is 2 to 4 % high
        assert abs(fitted.params_[name] / truth - 1) < 0.01, name
        assert abs(fitted.params_[name] - truth) < 3 * fitted.std_[name], name
        assert abs(fitted.params_[name] - truth) < abs(b.params_[name] - truth), name
    # the crossing-time residuals are the encoders' one-sample timing noise: the
    # residual variance in units of (T^2 / 12) is near 1 when the model fits
    assert 0.8 < fitted.diagnostics_["residual_var"] < 2.0
    assert fitted.diagnostics_["events"] == 6


def test_one_direction_is_not_enough(runs):
    neg = [r for r in runs if np.mean(r.data["tau_m_alpha"]) < 0]  # alpha leads negative
    assert 0 < len(neg) < len(runs)
    r = RunupEstimator().fit(neg, _start(runs))
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not r.identified_[name]
        assert "both" in r.reasons_[name]
    assert r.params_["epsilon"] == START.epsilon  # never a number the data did not give


def test_closed_loop_log_has_no_clean_run_ups():
    res = simulate(WORN, ParameterFile(), excitation(20.0, 5), 20.0, SimConfig(), seed=5)
    r = RunupEstimator().fit([res.run], START)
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
    r = RunupEstimator().fit([log], _start([log]))
    assert r.identified_["epsilon"]
    # the same samples with times shifted by whole seconds: the optimizer's path over the
    # plant's 12 kHz onset steps differs at the last digit, and the estimates by 3.5 %,
    # inside the statistical std (3.7 %): the fit is that flat there
    stat = fitted.diagnostics_["statistical_std"]["epsilon"]
    assert abs(r.params_["epsilon"] - fitted.params_["epsilon"]) < 1.5 * stat


def test_estimate_uses_the_run_ups_when_ls_cannot(runs):
    motion = simulate(WORN, ParameterFile(), excitation(60.0, 5), 60.0, SimConfig(), seed=7)
    out = estimate([motion.run, *runs], PlantParams())
    ls = out["diagnostics"]["ls"]
    assert "runup" in out["diagnostics"]
    for name, tol in (("epsilon", 0.30), ("mu_s_alpha", 0.05), ("mu_s_beta", 0.05)):
        assert out["identified"][name], out["reasons"].get(name)
        assert abs(out["params"][name] / getattr(WORN, name) - 1) < tol, name
        assert abs(out["params"][name] - getattr(WORN, name)) < 3 * out["std"][name], name
        # each enters the covariance on its own (separate data)
        k = out["cov_names"].index(name)
        assert np.asarray(out["cov"])[k, k] == pytest.approx(out["std"][name] ** 2)
    # the run-up's mu_s, not the onset fit's
    run_up = out["diagnostics"]["runup"]["params"]
    assert out["params"]["mu_s_alpha"] == pytest.approx(run_up["mu_s_alpha"])
    assert ls["samples_used"] > 0


def test_run_ups_need_a_motion_log_for_the_rest_of_the_plant(runs):
    """Alone, the breakaway test leaves mu_d, J and C loose; the run-up fit holds them."""
    out = estimate(runs, PlantParams())
    runup = out["diagnostics"]["runup"]
    assert set(runup) == {"fitted", "why"} and runup["fitted"] is False
    assert "motion log" in runup["why"]
    assert not out["identified"]["epsilon"]
    assert "motion log" in out["reasons"]["epsilon"]
    # mu_s still comes from the onsets, with the onset law's 4 % floor in its std
    for name in ("mu_s_alpha", "mu_s_beta"):
        assert out["identified"][name]
        assert abs(out["params"][name] - getattr(WORN, name)) < 3 * out["std"][name]
        assert out["std"][name] >= 0.04 * out["params"][name]


def test_run_ups_judge_what_they_hold_on_the_data_not_on_the_checks(runs):
    """The gate reads least squares' std before its systematic checks; the whole std
    enters the run-up's covariance (docs/estimators.md, "It conditions on least
    squares"). On an excitation log the filter check is conservative: on the
    benchmark's calibration-set seed 2 it took C_alpha's std to 5.1 % (error 0.6 %,
    1.0 % before the checks) and the run-ups were refused."""
    motion = simulate(WORN, ParameterFile(), excitation(60.0, 5), 60.0, SimConfig(), seed=7)
    both = [motion.run, *runs]
    ls = _least_squares(LeastSquaresEstimator().fit(both, PlantParams()), "ls")
    before = ls.diagnostics["ls"]["std_before_checks"]
    assert ls.identified["C_alpha"] and before["C_alpha"] <= 0.05 * ls.params["C_alpha"]

    def with_c_alpha(std: float, before_checks: float):
        diag = {**ls.diagnostics["ls"],
                "std_before_checks": {**before, "C_alpha": before_checks}}  # fmt: skip
        return dataclasses.replace(ls, std={**ls.std, "C_alpha": std},
                                   diagnostics={**ls.diagnostics, "ls": diag})  # fmt: skip

    c = ls.params["C_alpha"]
    # whole std 8 %, 1 % of it from the data: the run-ups are fitted and carry the 8 %
    wide = _with_breakaway(with_c_alpha(0.08 * c, 0.01 * c), both, PlantParams())
    narrow = _with_breakaway(with_c_alpha(0.01 * c, 0.01 * c), both, PlantParams())
    assert wide.diagnostics["runup"].get("fitted", True), wide.diagnostics["runup"]
    assert wide.identified["epsilon"], wide.reasons["epsilon"]
    assert wide.params["epsilon"] == pytest.approx(narrow.params["epsilon"])
    assert wide.std["epsilon"] > narrow.std["epsilon"]
    # 8 % before the checks: the data do not pin C_alpha down, the run-ups are refused
    loose = _with_breakaway(with_c_alpha(0.08 * c, 0.08 * c), both, PlantParams())
    assert loose.diagnostics["runup"]["fitted"] is False
    assert "C_alpha" in loose.diagnostics["runup"]["why"]

"""Drift-tracking EKF (issue 4): it follows drifting friction, and its std is honest."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimators.ekf import DriftEKF
from calib.model.params import ParameterFile, PlantParams
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

T = 300.0


@pytest.fixture(scope="module")
def drifting():
    p = PlantParams()
    rate = 0.2 * p.mu_d_alpha / T  # a linear 20 % rise over the run
    res = simulate(p, ParameterFile(), excitation(T, 3), T, seed=4, drift={"mu_d_alpha": rate})
    return p, rate, DriftEKF().fit([res.run], p)


def test_follows_a_20_percent_rise_of_mu_d_alpha(drifting):
    p, rate, ekf = drifting
    end = p.mu_d_alpha + rate * T
    # docs/estimators.md: "follows a 20 % linear rise of mu_d_alpha over a 300 s run to
    # 1 % at the end" (measured -0.80 %, 2.0 std), and within 3 of its reported std
    assert abs(ekf.params_["mu_d_alpha"] / end - 1) < 0.01
    assert abs(ekf.params_["mu_d_alpha"] - end) < 3 * ekf.std_["mu_d_alpha"]
    # and it tracks along the way, not only at the end: within 3 of the trajectory's
    # own std (measured at most 2.5)
    traj = ekf.trajectory_
    truth = p.mu_d_alpha + rate * traj["t"]
    late = traj["t"] > 0.2 * T  # after the initial convergence
    err = np.abs(traj["mu_d_alpha"][late] - truth[late])
    assert np.all(err < 3 * traj["mu_d_alpha_std"][late])
    # the other worm did not drift: it stays within 3 std (measured -0.35 %, std 0.39 %)
    assert abs(ekf.params_["mu_d_beta"] - p.mu_d_beta) < 3 * ekf.std_["mu_d_beta"]


def test_covariance_stays_symmetric_positive_definite(drifting):
    _p, _rate, ekf = drifting
    assert ekf.diagnostics_["P_symmetric"]
    assert ekf.diagnostics_["min_eigenvalue_P"] > 0.0
    assert np.all(np.linalg.eigvalsh(ekf.cov_) > 0.0)
    assert all(s > 0 for s in ekf.std_.values())


def test_damping_states_are_not_offered_as_estimates(drifting):
    _p, _rate, ekf = drifting
    assert ekf.identified_["mu_d_alpha"] and ekf.identified_["mu_d_beta"]
    assert not ekf.identified_["C_alpha"] and "absorb model error" in ekf.reasons_["C_alpha"]


def test_no_motion_above_min_speed_identifies_nothing():
    # 0.3 N m with K_u 0.01: 0.003 rad/s, all of it below the EKF's 0.011 rad/s
    p = PlantParams()
    res = simulate(p, ParameterFile(), lambda t: np.full_like(t, 0.3), 5.0, seed=5)
    ekf = DriftEKF().fit([res.run], p)
    assert ekf.diagnostics_["steps"] == 0
    assert not any(ekf.identified_.values())
    assert "did not update" in ekf.reasons_["mu_d_alpha"]

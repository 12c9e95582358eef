"""Breakaway estimate of mu_s (eqs 11/13) on a simulated breakaway test."""

from __future__ import annotations

import pytest

from calib.estimators.breakaway import BreakawayEstimator, onsets, threshold
from calib.model.params import PlantParams
from calib.sim.breakaway_test import breakaway_runs

TRUTH = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                  mu_d_beta=0.154)  # fmt: skip


@pytest.fixture(scope="module")
def runs():
    return breakaway_runs(TRUTH, cycles=3, seed=1)


def test_onsets_found_with_both_directions(runs):
    found = [o for r in runs for o in onsets(r, PlantParams())]
    assert sorted(o.direction for o in found) == [-1, -1, -1, 1, 1, 1]
    for o in found:
        # the observed leader torque at onset is the threshold of (11)/(13) to within a
        # few of its reported std (slow ramp: 0.05 N m/s)
        thr = threshold(TRUTH, o)
        assert abs(o.tau_leader - thr) < 4 * o.sigma, o


def test_mu_s_within_5_percent_and_3_std(runs):
    b = BreakawayEstimator().fit(runs, PlantParams())
    for name in ("mu_s_alpha", "mu_s_beta"):
        assert b.identified_[name], b.reasons_.get(name)
        truth = getattr(TRUTH, name)
        assert abs(b.params_[name] / truth - 1) < 0.05, name  # the mu_s tolerance
        assert abs(b.params_[name] - truth) < 3 * b.std_[name], name


def test_one_direction_is_not_enough(runs):
    neg = [r for r in runs if onsets(r, PlantParams())[0].direction < 0]
    b = BreakawayEstimator().fit(neg, PlantParams())
    assert not any(b.identified_.values())
    assert "both directions" in b.reasons_["mu_s_alpha"]
    assert b.params_["mu_s_alpha"] == PlantParams().mu_s_alpha


def test_closed_loop_torque_jumps_are_not_trusted():
    """In closed loop the leader's first command jumps past the threshold: the onsets
    are wide, and mu_s must not come back identified from them."""
    from calib.io import read_run
    from tests.conftest import DATASETS

    run = read_run(DATASETS / "logs" / "worn-excite.mcap")
    b = BreakawayEstimator().fit([run], PlantParams())
    # no onset of the closed-loop log passes as a threshold measurement (all are jumps
    # from hold torque, or starts that are not a leader breaking away)
    assert b.diagnostics_["onsets"] == []
    assert not any(b.identified_.values())
    assert "both directions" in b.reasons_["mu_s_alpha"]


def test_estimate_uses_the_breakaway_test_for_mu_s(runs):
    """calib estimate on the breakaway test: mu_s comes from (11)/(13), within 5 %."""
    from calib.estimators.api import estimate

    out = estimate(runs, PlantParams(), "ls")
    for name in ("mu_s_alpha", "mu_s_beta"):
        assert out["identified"][name]
        assert abs(out["params"][name] / getattr(TRUTH, name) - 1) < 0.05
    assert out["diagnostics"]["breakaway"]["negative"] == 3

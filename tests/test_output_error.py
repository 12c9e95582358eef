"""Multiple-shooting output error on closed-loop operation logs (calib/sim/mismatch.py).

The logs are ordinary use under a controller that runs the Table 1 file, while the
plant is a worn joint whose Stribeck excess is 15 % larger than the prior's ratio
(``mu_ratio=1.15``: the fit's start, least squares' ``mu_d`` times the prior's
``mu_s/mu_d``, is then 2.4 % off ``mu_s``), so nothing starts at the truth. Sizes are
cut to keep the file near a minute (on a quiet machine): 40 s of log, 60 windows.
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.estimators.output_error import OutputErrorEstimator, cross_check, disagreement
from calib.io.csv_log import write_csv
from calib.model.params import load_params
from calib.sim.mismatch import Mismatch, operation_log

PRIOR_FILE = load_params("datasets/params/paper-table1.yaml")
PRIOR = PRIOR_FILE.plant
STEADY = Mismatch("steady", mu_ratio=1.15)
# the paper's 20 000-count link encoder in the position loop: slow sliding stick-slips
STICK_SLIP = Mismatch("stickslip", velocity_source="worm", position_source="link",
                      link_counts=20000)  # fmt: skip

#: the issue's tolerances (issue 13): mu_s within 3 %, epsilon within 15 %, mu_d within
#: 0.5 %. Physics: a breakaway's run-up through the Stribeck curve takes ~0.1 s, and
#: 1 % of mu_d moves the end of a 0.25 s window by ~3 counts against ~0.3 count of
#: integrated torque noise, so 60 windows resolve mu_d to ~0.05 % and mu_s, epsilon
#: to a few % (measured: +0.9 / +0.9 %, -3.6 %, +0.28 / +0.30 %)
TOL = {"mu_s_alpha": 0.03, "mu_s_beta": 0.03, "epsilon": 0.15, "mu_d_alpha": 0.005,
       "mu_d_beta": 0.005}  # fmt: skip


@pytest.fixture(scope="module")
def steady_log():
    return operation_log(STEADY, PRIOR_FILE, seed=1, duration=40.0).run


@pytest.fixture(scope="module")
def steady(steady_log):
    return OutputErrorEstimator(max_windows=60).fit([steady_log], PRIOR), STEADY.truth(PRIOR)


def test_steady_sliding_meets_the_issue_tolerances(steady):
    oe, truth = steady
    for name, tol in TOL.items():
        assert oe.identified_[name], (name, oe.reasons_.get(name))
        err = oe.params_[name] / getattr(truth, name) - 1
        assert abs(err) < tol, (name, err)


def test_steady_sliding_errors_within_3_std(steady):
    # 3 std: the HAC std, the floor (OE_FLOOR) and the prior check's shift; a Gaussian
    # error leaves it in 0.3 % of cases, so a failure means the std is not honest
    oe, truth = steady
    for name, ok in oe.identified_.items():
        if ok:
            err = oe.params_[name] - getattr(truth, name)
            assert abs(err) <= 3 * oe.std_[name], (name, err, oe.std_[name])
    # the fit is a fixed point of itself: refitted with its own result as the prior,
    # nothing moves by half its std (measured: at most 0.26 std, J_alpha). Before the
    # start speeds were fitted first (SPEED_NFEV) J_alpha moved by 2.4 std here: the
    # estimate depended on the file it started from
    shift = oe.diagnostics_["prior_check"]["shift"]
    limited = oe.diagnostics_["not_identified_by_their_limit"]
    assert set(shift) == {n for n, ok in oe.identified_.items() if ok} | set(limited)
    for name, step in shift.items():
        if name not in limited:  # the dampings' std is gone with them
            assert abs(step) <= 0.5 * np.sqrt(oe.std_[name] ** 2 - step**2), (name, step)
    # J_theta and C_theta are never fitted (~1 % of the reflected worm terms)
    assert not oe.identified_["J_theta"] and not oe.identified_["C_theta"]
    assert oe.cov_ is not None and oe.cov_.shape == (len(oe.cov_names_),) * 2
    assert np.allclose(np.sqrt(np.diag(oe.cov_)), [oe.std_[n] for n in oe.cov_names_])


def test_dampings_need_their_own_limit(steady):
    """A damping needs a relative std of 5 % (``parameters.MAX_REL_STD``), as in least
    squares; the output error's carry a 15 % floor (``OE_FLOOR``), so ``oe`` leaves
    them at the prior. They stay free in the fit (the prior check refitted them), so
    the rest is the joint fit's."""
    oe, _ = steady
    assert oe.diagnostics_["not_identified_by_their_limit"] == ["C_alpha", "C_beta"]
    for name in ("C_alpha", "C_beta"):
        assert not oe.identified_[name] and name not in oe.cov_names_
        assert oe.params_[name] == getattr(PRIOR, name)
        assert "> 0.05, the limit of" in oe.reasons_[name], oe.reasons_[name]
        assert name in oe.diagnostics_["prior_check"]["shift"]
    assert oe.identified_["mu_d_alpha"] and oe.identified_["J_alpha"]


def test_crossing_residuals_match_the_noise_model(steady):
    # the weights are the crossing timing and the torque noise integrated twice; a
    # plant that follows the windows leaves a residual variance of order 1 (0.3
    # measured: the noise model is conservative), not 10 or 100
    oe, _ = steady
    assert 0.05 < oe.diagnostics_["residual_var_crossings"] < 2.0
    assert oe.diagnostics_["windows_at_rest"] > 0 and oe.diagnostics_["windows_slow"] > 0


def test_cross_check_is_the_difference_in_combined_std(steady):
    oe, _ = steady
    ref = {"params": {**oe.params_, "mu_d_alpha": oe.params_["mu_d_alpha"] + 0.001},
           "std": oe.std_, "identified": oe.identified_}  # fmt: skip
    z = cross_check(ref, oe)
    assert set(z) == {n for n, ok in oe.identified_.items() if ok}
    expected = -0.001 / np.hypot(oe.std_["mu_d_alpha"], oe.std_["mu_d_alpha"])
    assert z["mu_d_alpha"]["z"] == pytest.approx(expected)
    assert z["mu_d_beta"]["z"] == 0.0


def test_stribeck_curve_not_identified_without_slow_motion(steady_log):
    # windows that start above 0.01 rad/s and never from rest: the Stribeck excess
    # there is exp(-0.01 * 0.4777 / 0.001) < 1 % of mu_s - mu_d, so mu_s and epsilon
    # must come out "not identified" (and mu_d, which is all of the friction, must not)
    oe = OutputErrorEstimator(rest_s=np.inf, min_speed=0.01, max_windows=25)
    oe.fit([steady_log], PRIOR)
    # one of them not pinned down takes the rest of the curve with it (as least
    # squares: epsilon fitted on a stale mu_s only absorbs its error)
    reasons = [oe.reasons_[name] for name in ("mu_s_alpha", "mu_s_beta", "epsilon")]
    assert any("do not pin it down" in r for r in reasons), reasons
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not oe.identified_[name], (name, oe.params_[name], oe.std_[name])
        r = oe.reasons_[name]
        assert "do not pin it down" in r or "the Stribeck region" in r, r
        assert oe.params_[name] == getattr(PRIOR, name)
    assert oe.identified_["mu_d_alpha"] and oe.identified_["mu_d_beta"]
    assert oe.diagnostics_["windows_at_rest"] == 0 and oe.diagnostics_["windows_slow"] == 0


def test_cli_estimate_oe_json(tmp_path):
    res = operation_log(STEADY, PRIOR_FILE, seed=2, duration=8.0)
    log = tmp_path / "use.csv"
    write_csv(res.run, log)
    out = CliRunner().invoke(app, ["estimate", str(log), "--estimator", "oe", "--json"])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert set(data["params"]) >= {"mu_s_alpha", "mu_d_beta", "epsilon", "C_beta"}
    ident = [n for n, ok in data["identified"].items() if ok]
    assert ident and all(data["std"][n] is not None for n in ident)
    assert all(n in data["reasons"] for n, ok in data["identified"].items() if not ok)
    assert data["cov_names"] == [n for n in data["cov_names"] if data["identified"][n]]
    assert "cross_check" in data["diagnostics"]["oe"]


def test_ls_plus_oe_takes_the_stribeck_curve_from_stick_slip_windows():
    """``ls+oe``: where slow motion stick-slips, least squares drops those windows and
    leaves mu_s and epsilon at the prior; the output error fits them (issue 13,
    deliverables 1-2), and the rest stays least squares'. mu_s within the issue's 3 %,
    all three within 3 of the reported std. Twelve seconds leave epsilon a std of
    about 19 % (seed 1: +18 % at z +0.9; seeds 2 and 3: +0.4 %, -10 %), so its 15 %
    is asserted on the 30 s log of the next test."""
    from calib.estimators.api import estimate

    run = operation_log(STICK_SLIP, PRIOR_FILE, seed=1, duration=12.0).run
    truth = STICK_SLIP.truth(PRIOR)
    ls = estimate([run], PRIOR, "ls")
    both = estimate([run], PRIOR, "ls+oe")
    assert not any(ls.identified[n] for n in ("mu_s_alpha", "mu_s_beta", "epsilon"))
    assert both.diagnostics["oe"]["filled"] == ["mu_s_alpha", "mu_s_beta", "epsilon"]
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert both.identified[name], (name, both.reasons.get(name))
        err = both.params[name] - getattr(truth, name)
        if name != "epsilon":
            assert abs(err / getattr(truth, name)) < TOL[name], (name, err)
        assert abs(err) <= 3 * both.std[name], (name, err, both.std[name])
        assert name in both.cov_names
    for name in ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta"):
        assert both.params[name] == ls.params[name] and both.std[name] == ls.std[name]
    assert both.frozen_std.keys().isdisjoint({"mu_s_alpha", "mu_s_beta", "epsilon"})
    # the output error follows the stick-slip windows: its own mu_d and J, which ls+oe
    # does not take, are within 3 std too (measured: mu_d +0.41 / +0.24 %, z 1.5 / 2.3;
    # on the matrix's stick-slip cell beyond 3 std in 1 of 40, benchmarks/RESULTS.md)
    oe = both.diagnostics["oe"]
    for name in ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta"):
        assert oe["identified"][name], name
        err = oe["params"][name] - getattr(truth, name)
        assert abs(err) <= 3 * oe["std"][name], (name, err, oe["std"][name])


def test_calibrate_with_ls_plus_oe_writes_the_stribeck_curve_of_a_stick_slip_log(tmp_path):
    # calibrate fits on the first 70 % of the log and gates on the rest; the stick-slip
    # log's mu_s and epsilon, frozen under ls, are identified and written under ls+oe
    res = operation_log(STICK_SLIP, PRIOR_FILE, seed=1, duration=30.0)
    log, out = tmp_path / "use.csv", tmp_path / "new.yaml"
    write_csv(res.run, log)
    cli = CliRunner().invoke(app, ["calibrate", str(log), "--params",
                                   "datasets/params/paper-table1.yaml", "--out", str(out),
                                   "--estimator", "ls+oe", "--draws", "4", "--json"])  # fmt: skip
    assert cli.exit_code == 0, cli.output
    d = json.loads(cli.stdout)
    truth = STICK_SLIP.truth(PRIOR)
    assert {"mu_s_alpha", "mu_s_beta", "epsilon"} <= set(d["updated"])
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        err = d["params"][name] - getattr(truth, name)
        assert abs(err / getattr(truth, name)) < TOL[name], (name, err)
        assert abs(err) <= 3 * d["std"][name], (name, err, d["std"][name])
    assert load_params(out).plant.mu_s_alpha == pytest.approx(d["params"]["mu_s_alpha"])


def test_disagreement_names_the_worst_of_mu_d_and_j_beyond_three_std():
    cross = {"mu_d_alpha": {"z": -3.4}, "J_beta": {"z": 4.1}, "C_alpha": {"z": 9.0},
             "mu_s_alpha": {"z": -7.0}, "mu_d_beta": {"z": 2.9}}  # fmt: skip
    # C and mu_s are not least squares' strong parameters: they do not count
    assert disagreement(cross) == ("J_beta", 4.1)
    assert disagreement({"mu_d_alpha": {"z": 3.0}, "J_alpha": {"z": -2.0}}) is None
    assert disagreement({}) is None


@functools.lru_cache(maxsize=4)
def _matrix_run(cell: int, seed: int):
    """A 60 s log of the mismatch matrix's ``cell`` (simulated once per module)."""
    from calib.sim.mismatch import MATRIX

    return operation_log(MATRIX[cell], PRIOR_FILE, seed=seed, duration=60.0).run


def _ls_plus_oe_on_the_matrix(cell: int, seed: int):
    """``ls+oe`` on a 60 s log of the mismatch matrix's ``cell``; the estimate and truth."""
    from calib.estimators.api import estimate
    from calib.sim.mismatch import MATRIX

    return estimate([_matrix_run(cell, seed)], PRIOR, "ls+oe"), MATRIX[cell].truth(PRIOR)


def test_ls_plus_oe_refuses_a_stribeck_curve_whose_fit_disagrees_on_j():
    """The matrix's mu_s/mu_d x1.15 cell, seed 13 (60 s): it slides slowly one way only
    and stick-slips in up to 26 % of the windows, so least squares leaves mu_s and
    epsilon at the prior; the output error's
    J_alpha differs from least squares' by 8.1 combined std, and there its mu_s is
    -8.5 / -12.4 %. The cross-check (at the fit's own std, before the prior check)
    refuses the fill (benchmarks/RESULTS.md, "Output error where least squares
    refuses")."""
    both, truth = _ls_plus_oe_on_the_matrix(7, seed=13)
    oe = both.diagnostics["oe"]
    assert oe["asked"] == ["mu_s_alpha", "mu_s_beta", "epsilon"] and oe["filled"] == []
    assert "differs from least squares on J_alpha" in oe["refused"], oe["refused"]
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not both.identified[name]
        assert both.params[name] == getattr(PRIOR, name)
        assert "differs from least squares" in both.reasons[name], both.reasons[name]
    # what was refused was wrong: beyond the issue's tolerance
    for name in ("mu_s_alpha", "mu_s_beta"):
        own = oe["params"][name] / getattr(truth, name) - 1
        assert abs(own) > TOL[name], (name, own)


def test_prior_check_refuses_a_stribeck_curve_that_moves_with_its_start():
    """The matrix's mu_s/mu_d x0.85 cell, seed 2 (60 s): mu_s/mu_d is 1.02 (alpha) and
    0.971 (beta), so the Stribeck curve is barely there, and the output error's
    epsilon is wherever it starts along the mu_s-epsilon valley (-53 % from the prior,
    z -1.0 with the shift in its std). Refitted from its own result, epsilon moves by
    more than its value, so with that shift in the std it is beyond ``max_rel_std``,
    and the curve is not identified: least squares' prior stays (benchmarks/RESULTS.md,
    "Output error where least squares refuses")."""
    both, truth = _ls_plus_oe_on_the_matrix(6, seed=2)
    oe = both.diagnostics["oe"]
    assert oe["asked"] == ["mu_s_alpha", "mu_s_beta", "epsilon"] and oe["filled"] == []
    check = oe["prior_check"]
    assert {"mu_s_alpha", "mu_s_beta", "epsilon"} <= set(check["not_identified_by_the_check"])
    # the refit's step alone is beyond the issue's 15 %: the log does not hold epsilon
    assert abs(check["shift"]["epsilon"]) > TOL["epsilon"] * truth.epsilon
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not both.identified[name] and both.params[name] == getattr(PRIOR, name)
        assert "output error:" in both.reasons[name], both.reasons[name]
    assert "with the prior check" in both.reasons["epsilon"], both.reasons["epsilon"]


def test_ls_plus_oe_intersects_a_loose_least_squares_curve_with_the_output_errors():
    """The matrix's epsilon x0.5 cell, seed 6 (60 s): least squares identifies the curve
    but extrapolates mu_s from the 6-30 % of the excess the slow plateaus see, +3.55 %
    (std 5.4 %, beyond the issue's 3 %); the output error, on the crossing times,
    +2.89 % (std 1.2 %). Least squares' mu_s std is above the output error's floor
    (1 %), so ``ls+oe`` intersects the two (covariance intersection: one log, unknown
    correlation) and takes the more certain one; epsilon's std (4.5 %) is below the
    output error's floor (10 %) and stays least squares' (docs/estimators.md, "Least
    squares and the output error on one log")."""
    from calib.estimators.api import estimate

    both, truth = _ls_plus_oe_on_the_matrix(10, seed=6)
    ls = estimate([_matrix_run(10, 6)], PRIOR, "ls")
    oe = both.diagnostics["oe"]
    assert oe["filled"] == [] and oe["intersected"] == ["mu_s_alpha", "mu_s_beta"]
    assert abs(ls.params["mu_s_alpha"] / truth.mu_s_alpha - 1) > TOL["mu_s_alpha"]
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert both.identified[name]
        err = both.params[name] - getattr(truth, name)
        assert abs(err / getattr(truth, name)) < TOL[name], (name, err)
        assert abs(err) <= 3 * both.std[name], (name, err, both.std[name])
    # the intersection never claims more than the more certain of the two
    for name in ("mu_s_alpha", "mu_s_beta"):
        assert both.std[name] >= min(ls.std[name], oe["std"][name]) * (1 - 1e-9)
        assert oe["before_intersection"][name][0] == pytest.approx(ls.params[name])
    assert both.params["epsilon"] == ls.params["epsilon"]
    for name in ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta"):
        assert both.params[name] == ls.params[name] and both.std[name] == ls.std[name]
    d = np.sqrt(np.diag(both.cov))
    assert np.linalg.eigvalsh(both.cov / np.outer(d, d)).min() > 0


def test_ls_plus_oe_keeps_least_squares_curve_on_a_log_sliding_slowly_one_way():
    """The rig with 1000-count worm encoders, seed 4 (60 s): least squares used 0.0 s of
    slow steady sliding moving + and 2.9 s moving -, and identifies mu_s at -3.1 /
    -3.9 % with a 5 % std. The output error's there is -2.9 / -4.5 % with a std of
    0.96 %, its floor, measured on logs that slide slowly both ways: intersected, it
    was at z -4.6. So ``ls+oe`` does not intersect under ``INTERSECT_MIN_SLOW_S`` one
    way, and least squares' curve, whose std covers its error, stands
    (docs/estimators.md, "Where it was too sure")."""
    from calib.estimators.api import INTERSECT_MIN_SLOW_S, estimate
    from calib.sim.mismatch import RIGS

    run = operation_log(RIGS[2], PRIOR_FILE, seed=4, duration=60.0).run
    truth = RIGS[2].truth(PRIOR)
    both = estimate([run], PRIOR, "ls+oe")
    ls = estimate([run], PRIOR, "ls")
    plus, minus = both.diagnostics["ls"]["slow_sliding_s"]
    assert min(plus, minus) < INTERSECT_MIN_SLOW_S, (plus, minus)
    oe = both.diagnostics["oe"]
    assert oe["fitted"] is False and "0.0 s of slow steady sliding" in oe["why"], oe
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert both.identified[name]
        assert both.params[name] == ls.params[name] and both.std[name] == ls.std[name]
        err = both.params[name] - getattr(truth, name)
        assert abs(err) <= 3 * both.std[name], (name, err, both.std[name])
    # what the rule keeps out was too sure: the output error's own mu_s_beta there
    own = estimate([run], PRIOR, "oe")
    err = own.params["mu_s_beta"] - truth.mu_s_beta
    assert own.identified["mu_s_beta"] and abs(err) > 3 * own.std["mu_s_beta"], (err, own.std)

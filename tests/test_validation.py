"""Closed-loop validation: the run criteria, the plant draws, validate and the prediction check."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from calib.estimators.parameters import BOUNDS
from calib.io import read_run
from calib.model.params import ParameterFile, PlantParams, load_params
from calib.sim.config import SimConfig
from calib.sim.profiles import eq21
from calib.sim.simulate import SimResult, simulate
from calib.validation.closed_loop import validate
from calib.validation.criteria import PAPER_ERROR, RELEASE_S, check_run
from calib.validation.draws import draw_plants
from calib.validation.replay import replay_traces

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
EXCITE = ROOT / "datasets" / "logs" / "worn-excite.mcap"
RATE = 600.0
LIMIT = 0.4  # N m, Table 1 torque_limit


@pytest.fixture(scope="module")
def table1() -> ParameterFile:
    return load_params(TABLE1)


@pytest.fixture(scope="module")
def worn() -> ParameterFile:
    return load_params(WORN)


@pytest.fixture(scope="module")
def excite_run():
    return read_run(EXCITE)


@pytest.fixture(scope="module")
def good(table1) -> SimResult:
    """Eq (21), Table 1 plant and controller: the paper's Fig 7 case, which passes."""
    return simulate(table1.plant, table1, eq21, 12.0, SimConfig(), seed=1)


def _with_truth(res: SimResult, **columns) -> SimResult:
    truth = res.truth.copy()
    for name, values in columns.items():
        truth[name] = values
    return dataclasses.replace(res, truth=truth)


def _open_loop(table1: ParameterFile, profile, duration: float, torques: tuple[float, float],
               ) -> SimResult:  # fmt: skip
    """The rig with the controller replaced by constant motor torques (N m, alpha, beta)."""
    n = round(duration * RATE)
    tm = np.tile(np.asarray(torques, dtype=float), (n, 1))
    return simulate(table1.plant, table1, profile, duration, SimConfig(), seed=2,
                    open_loop_torques=tm)  # fmt: skip


# ---------------------------------------------------------------- check_run
def test_the_paper_case_passes(good):
    c = check_run(good, LIMIT)
    assert c.passed and c.violations == []
    # Fig 7: within the paper's figure, about one link-encoder count (3.1e-4 rad)
    assert 0.0 < c.max_tracking_error_rad < PAPER_ERROR
    assert c.rms_tracking_error_rad <= c.max_tracking_error_rad
    assert 0.0 < c.max_motor_torque_Nm <= LIMIT


def test_tracking_error_above_the_criterion_is_flagged(good):
    t = good.truth["t"].to_numpy()
    theta = good.truth["theta_true"].to_numpy()
    # the link 2e-3 rad behind for a tenth of a second at t = 5 s
    bad = _with_truth(good, theta_true=theta - 2e-3 * ((t >= 5.0) & (t < 5.1)))
    c = check_run(bad, LIMIT)
    assert len(c.violations) == 1 and c.violations[0].startswith("tracking error")
    assert "t = 5.0" in c.violations[0]  # where it happened
    # the offset adds to the run's own error (< one count) at that instant
    assert 2e-3 - 4e-4 < c.max_tracking_error_rad < 2e-3 + 4e-4
    # the same offset inside the first settle_s (the filters start at zero) is not counted
    early = _with_truth(good, theta_true=theta - 2e-3 * (t < 0.5))
    assert check_run(early, LIMIT).passed
    # and the criterion is a parameter: the unmodified run fails a tenth of its figure
    c = check_run(good, LIMIT, max_error=check_run(good, LIMIT).max_tracking_error_rad / 10)
    assert any(v.startswith("tracking error") for v in c.violations)


def test_motor_torque_above_the_limit_is_flagged(good, table1):
    peak = check_run(good, LIMIT).max_motor_torque_Nm
    c = check_run(good, 0.5 * peak)  # a controller file whose torque_limit is below the peak
    assert [v for v in c.violations if v.startswith("motor torque")]
    assert c.max_motor_torque_Nm == pytest.approx(peak)
    # open loop at 0.5 N m on both worms, above Table 1's 0.4 N m limit
    res = _open_loop(table1, lambda t: np.full_like(t, 1.0), 3.0, (0.5, 0.5))
    c = check_run(res, LIMIT)
    assert any(v.startswith("motor torque 0.500") for v in c.violations)


def test_motion_without_the_user_is_flagged(table1):
    # the user pushes 1 N m for 2 s, then lets go; the motors keep pushing 0.3 N m
    # (what a broken controller would do): the joint slides on after the release
    res = _open_loop(table1, lambda t: np.where(t < 2.0, 1.0, 0.0), 6.0, (0.3, 0.3))
    w = res.truth["theta_dot_true"].to_numpy()
    t = res.truth["t"].to_numpy()
    assert np.all(np.abs(w[t > 3.0]) > 0.1)  # it really moves on (rad/s)
    c = check_run(res, LIMIT)
    without = [v for v in c.violations if v.startswith("motion without the user")]
    assert len(without) == 1
    # flagged at the first moving sample RELEASE_S after the release, to one period
    t_flag = float(without[0].rsplit("= ", 1)[1].split()[0])
    assert t_flag == pytest.approx(2.0 + RELEASE_S, abs=2.0 / RATE + 0.005)
    # with the same torques and no user at all, the self-locking joint stays still: no flag
    still = _open_loop(table1, lambda t: np.zeros_like(t), 3.0, (0.3, 0.3))
    assert np.all(still.truth["theta_dot_true"].to_numpy() == 0.0)
    assert not [v for v in check_run(still, LIMIT).violations if "without the user" in v]


def test_motion_against_the_user_is_flagged(table1):
    # the user pushes -1 N m for 1.5 s, then +0.3 N m; the motors keep driving negative
    res = _open_loop(table1, lambda t: np.where(t < 1.5, -1.0, 0.3), 3.0, (-0.3, -0.3))
    c = check_run(res, LIMIT)
    against = [v for v in c.violations if v.startswith("motion against the user")]
    assert len(against) == 1 and "t = 1.50" in against[0]


def test_a_lost_flank_while_moving_fast_is_flagged(good):
    w = good.truth["theta_dot_true"].to_numpy()
    fast = np.flatnonzero(np.abs(w) > 0.05)[100]  # a sample well past the Stribeck region
    fna = good.truth["F_Na_min"].to_numpy().copy()
    fna[fast] = -1.0  # alpha's leading flank unloaded for one period
    c = check_run(_with_truth(good, F_Na_min=fna), LIMIT)
    assert any(v.startswith("a leading flank lost contact") for v in c.violations)


# ---------------------------------------------------------------- draw_plants
NAMES = ["mu_d_alpha", "mu_d_beta", "J_alpha", "C_alpha"]


def _cov(mean: PlantParams, rel: float) -> np.ndarray:
    """A correlated covariance with std ``rel`` times each value (correlations 0.5, -0.3)."""
    sd = np.array([rel * getattr(mean, n) for n in NAMES])
    corr = np.eye(len(NAMES))
    corr[0, 1] = corr[1, 0] = 0.5
    corr[2, 3] = corr[3, 2] = -0.3
    return corr * np.outer(sd, sd)


def test_draws_are_seeded_and_start_at_the_mean(worn):
    mean, cov = worn.plant, _cov(worn.plant, 0.01)
    a = draw_plants(mean, cov, NAMES, 5, seed=3)
    assert a == draw_plants(mean, cov, NAMES, 5, seed=3)  # same seed, same plants
    assert a[1:] != draw_plants(mean, cov, NAMES, 5, seed=4)[1:]  # another seed, others
    assert len(a) == 5 and a[0] == mean  # the estimate itself first
    assert all(p != mean for p in a[1:])
    # only the named keys are drawn
    for p in a[1:]:
        assert {k for k, v in p.as_dict().items() if v != getattr(mean, k)} <= set(NAMES)
    assert draw_plants(mean, cov, NAMES, 1, seed=3) == [mean]
    assert draw_plants(mean, None, [], 3, seed=3) == [mean] * 3  # no covariance: no spread


def test_sample_covariance_matches(worn):
    n = 4001
    mean, cov = worn.plant, _cov(worn.plant, 0.01)  # 1 %: far from bounds and mu_s
    x = np.array([[getattr(p, k) for k in NAMES] for p in draw_plants(mean, cov, NAMES, n, 7)[1:]])
    m = n - 1
    mu = np.array([getattr(mean, k) for k in NAMES])
    sd = np.sqrt(np.diag(cov))
    # sample mean: standard error sd / sqrt(m); 5 of them (false alarm ~1e-6 per key)
    assert np.all(np.abs(x.mean(axis=0) - mu) < 5 * sd / np.sqrt(m))
    s = np.cov(x, rowvar=False)
    # sample covariance of Gaussians: var(s_ij) = (c_ii c_jj + c_ij^2) / (m - 1)
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / (m - 1))
    assert np.all(np.abs(s - cov) < 5 * se)
    # the correlations are carried (not just the variances): 0.5 drawn as 0.5 +- 0.07
    r01 = s[0, 1] / np.sqrt(s[0, 0] * s[1, 1])
    assert r01 == pytest.approx(0.5, abs=5 * (1 - 0.25) / np.sqrt(m))


def test_draws_keep_mu_s_above_mu_d_and_within_bounds(table1):
    mean = table1.plant  # mu_s_alpha 0.12, mu_d_alpha 0.10
    names = ["mu_s_alpha", "mu_d_alpha", "mu_d_beta", "J_alpha"]
    # mu_d_alpha std 0.02: 16 % of raw draws exceed mu_s_alpha; J_alpha std at 60 % of
    # its value: 5 % of raw draws fall below its lower bound 0
    sd = np.array([0.005, 0.02, 0.02, 0.6 * mean.J_alpha])
    plants = draw_plants(mean, np.diag(sd**2), names, 400, seed=11)
    for p in plants:
        assert p.mu_s_alpha >= p.mu_d_alpha and p.mu_s_beta >= p.mu_d_beta
        for k in names:
            lo, hi = BOUNDS[k]
            assert lo <= getattr(p, k) <= hi
    # the rule had work to do: some draws were lifted to mu_s = mu_d, some clipped at 0
    assert sum(p.mu_s_alpha == p.mu_d_alpha for p in plants) > 20  # ~60 expected of 399
    assert sum(p.J_alpha == 0.0 for p in plants) > 5  # ~20 expected


# ---------------------------------------------------------------- validate
def test_validate_the_truth_as_candidate_passes(worn, table1, excite_run):
    plant = worn.plant
    cov = np.diag([(0.002 * getattr(plant, k)) ** 2 for k in NAMES])  # the LS std, ~0.2 %
    steps: list[tuple[int, int]] = []
    v = validate(worn, plant, cov, NAMES, logs=[excite_run], current=table1, draws=3, seed=5,
                 progress=lambda d, t: steps.append((d, t)))  # fmt: skip
    assert v.passed and v.violations == []
    assert v.draws == 3 and v.inputs == ["eq21", f"replay:{EXCITE.name}"]
    assert steps[-1] == (3 * 2 * 2, 3 * 2 * 2)  # draws x inputs x (new, old)
    # the controller that knows the plant tracks within the paper's figure
    assert v.max_tracking_error_rad < PAPER_ERROR
    assert v.rms_tracking_error_rad <= v.max_tracking_error_rad
    for name in v.inputs:
        assert v.per_input[name]["new"]["failed_draws"] == 0
        assert v.per_input[name]["new"]["max_motor_torque_Nm"] <= LIMIT * (1 + 1e-6)
    assert v.as_dict()["passed"] is True
    # the closed loop alone: no data gate ran (calib.validation.data_gate, with_gate)
    assert v.data_gate is None and "data_gate" not in v.summary()


def test_validate_rejects_zero_draws(worn):
    with pytest.raises(ValueError, match="draws"):
        validate(worn, worn.plant, draws=0)


# ---------------------------------------------------------------- replay (plots only)
def test_replay_follows_the_log_and_tells_the_files_apart(worn, table1, excite_run):
    """The closed-loop replay (report plots) of the log's own controller: the worn
    joint's true file replays it to within a few link counts; Table 1's plant (friction
    10-25 % low) under Table 1's estimates tracks as well (the controller cancels what it
    believes), so the replayed angle cannot tell them apart while the torques can."""
    true = replay_traces(excite_run, dataclasses.replace(table1, plant=worn.plant))
    stale = replay_traces(excite_run, table1)
    assert true is not None and stale is not None
    assert true.t.size == true.theta.size == true.theta_replay.size == true.tau_lead.size
    assert true.t[-1] <= 30.0 + 1e-9 and true.t[0] == 0.0
    count = 2 * math.pi / SimConfig().link_counts
    # the user's torque drives both; tracking is within a few counts of the demand
    assert true.theta_rms < 20 * count and stale.theta_rms < 20 * count
    # the leader torque of the true plant is the logged one up to the controller's
    # noise; the stale plant needs 10-25 % less friction torque
    assert true.tau_rms < stale.tau_rms


def test_replay_needs_a_user(worn):
    run = read_run(ROOT / "datasets" / "logs" / "worn-breakaway.mcap")
    assert replay_traces(run, worn) is None  # a breakaway test: hands off, nothing to replay


# ---------------------------------------------------------------- calib validate
def test_validate_command(tmp_path):
    from typer.testing import CliRunner

    from calib.cli.main import app

    runner = CliRunner()
    res = runner.invoke(app, ["validate", str(WORN), "--plant", str(WORN), "--current",
                              str(TABLE1), "--draws", "1", "--json", "--quiet"])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)  # only the JSON on stdout
    assert doc["passed"] is True and doc["violations"] == [] and doc["draws"] == 1
    assert doc["max_tracking_error_rad"] < PAPER_ERROR
    assert doc["inputs"] == ["eq21"]  # no --log: eq (21) only
    bad = tmp_path / "bad.yaml"
    bad.write_text(WORN.read_text().replace("J_theta: 0.062833", "J_theta: -1.0"))
    res = runner.invoke(app, ["validate", str(WORN), "--plant", str(bad), "--quiet"])
    assert res.exit_code == 2  # bad input
    assert "plant.J_theta" in res.stderr and str(bad) in res.stderr


# ---------------------------------------------------------------- frozen parameters
def test_prior_std_is_the_files_std_else_a_share_of_the_value(table1):
    from calib.estimators.parameters import ESTIMATED, PRIOR_REL, prior_std

    sd = prior_std(table1)  # Table 1 carries no std
    assert set(sd) == set(ESTIMATED)
    assert sd["mu_d_alpha"] == pytest.approx(0.20 * table1.plant.mu_d_alpha)
    assert sd["epsilon"] == pytest.approx(0.50 * table1.plant.epsilon)  # docs/estimators.md
    given = dataclasses.replace(table1, calibration={"std": {"mu_d_alpha": 0.0012}})
    assert prior_std(given)["mu_d_alpha"] == 0.0012
    assert prior_std(given)["C_beta"] == pytest.approx(PRIOR_REL["C_beta"] * table1.plant.C_beta)


def test_frozen_parameters_are_drawn_with_their_prior_std(table1):
    from calib.estimators.parameters import prior_std
    from calib.validation.draws import with_frozen

    mean = table1.plant
    cov = np.diag([1e-6, 1e-6])
    names = ["mu_d_alpha", "mu_d_beta"]
    frozen = {n: s for n, s in prior_std(table1).items() if n not in names}
    c2, n2 = with_frozen(cov, names, frozen)
    assert n2[:2] == names and set(n2[2:]) == set(frozen)
    assert np.array_equal(c2[:2, :2], cov) and np.all(c2[:2, 2:] == 0.0)
    plants = draw_plants(mean, c2, n2, 400, seed=3)
    x = np.array([p.J_theta for p in plants[1:]])
    # J_theta (never identified) now varies with its 20 % prior std: +-10 % at 3 sigma
    # of the std estimate from 399 draws
    assert np.std(x) == pytest.approx(0.2 * mean.J_theta, rel=0.10)
    # without the frozen std it would stay at the file's value
    assert all(p.J_theta == mean.J_theta for p in draw_plants(mean, cov, names, 20, seed=3))


def test_motion_against_the_user_is_judged_with_the_runs_own_deadband():
    """Issue 17 item 5: a file may set controller.deadband, which the simulation uses;
    the criterion used a fixed 0.05 N m, so a run was judged with another deadband."""
    from types import SimpleNamespace

    import pandas as pd

    from calib.sim.config import ControlExtras, SimConfig

    n = 600
    t = np.arange(n) / 600.0
    truth = pd.DataFrame({
        "t": t, "theta_dot_true": np.full(n, 0.01), "tau_u_true": np.full(n, -0.1),
        "F_Na_min": np.ones(n), "F_Nb_min": np.ones(n),
        "tau_m_alpha_true": np.zeros(n), "tau_m_beta_true": np.zeros(n),
    })  # fmt: skip

    def run(deadband: float):
        return SimpleNamespace(truth=truth, tracking_error=np.zeros(n), config=SimConfig(),
                               extras=ControlExtras(deadband=deadband))  # fmt: skip

    # 0.01 rad/s for 1 s against a user pushing 0.1 N m the other way
    assert any("against the user" in v for v in check_run(run(0.05), 0.4).violations)
    # with a 0.2 N m deadband that push is inside it: the controller holds, not resists
    assert not any("against the user" in v for v in check_run(run(0.2), 0.4).violations)

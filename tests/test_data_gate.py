"""The data gate (calib/validation/data_gate.py) on simulated logs with the truth known.

Logs: 60 s of ordinary closed-loop use of a worn joint (``calib.sim.mismatch``), the
controller on the Table 1 file; one with the estimators' own controller (worm-encoder
velocity), one with a controller whose details differ (link-encoder velocity at 10 Hz,
deadband 0.08 N m, follower 0.2 N m). The gate sees the held-out last 30 % (18 s).
Each wrong file has one error; the errors are those of issue 14. Measured margins
(benchmarks/bench_gate.py, docs/validation.md): on these two logs (seed 2) the true
file's largest |bias| is 0.32 / 0.33 of its bound (0.92 on the tightest of six
logs). mu_d 10 %, dampings x2 / x0.5 and J_alpha 20 % are 4 to 100 times the smallest
error the gate detects on any of the six (mu_d <= 0.1 %, dampings x1.1 / x0.9, J_alpha
2-5 %); epsilon x3 is at the limit (the smallest detected on three of the six logs,
these two among them: no margin to spare there).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import read_run
from calib.model.params import ParameterFile, PlantParams, load_params
from calib.sim.mismatch import Mismatch, operation_log
from calib.validation.data_gate import (
    FileComparison,
    GateResult,
    compare,
    data_gate,
    evaluate,
    hac_mean_variance,
    has_user,
    huber_location,
    split_holdout,
    split_runs,
)

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
WORN_LOG = ROOT / "datasets" / "logs" / "worn-excite.mcap"
BREAKAWAY = ROOT / "datasets" / "logs" / "worn-breakaway.mcap"
SEED = 2  # one 60 s session; benchmarks/bench_gate.py runs seeds 1-3


def _other_controller(pf: ParameterFile) -> ParameterFile:
    c = pf.controller
    c = dataclasses.replace(c, follower_torque=0.2, extra={**c.extra, "deadband": 0.08})
    return dataclasses.replace(pf, controller=c)


@pytest.fixture(scope="module")
def table1() -> ParameterFile:
    return load_params(TABLE1)


@pytest.fixture(scope="module", params=["worm velocity", "link velocity"])
def session(request, table1):
    """(whole run, held-out part, true plant) of one 60 s closed-loop session."""
    if request.param == "worm velocity":
        case, pf = Mismatch(name="worm velocity"), table1
    else:
        case = Mismatch(name="link velocity", velocity_source="link", velocity_cutoff_hz=10.0)
        pf = _other_controller(table1)
    res = operation_log(case, pf, SEED, 60.0)
    held = split_holdout(res.run)[1]
    assert held is not None
    return res.run, held, case.truth(table1.plant)


def _mu_d(p: PlantParams, f: float) -> PlantParams:
    return p.with_values(mu_d_alpha=p.mu_d_alpha * f, mu_d_beta=p.mu_d_beta * f,
                         mu_s_alpha=max(p.mu_s_alpha, p.mu_d_alpha * f),
                         mu_s_beta=max(p.mu_s_beta, p.mu_d_beta * f))  # fmt: skip


def _dampings(p: PlantParams, f: float) -> PlantParams:
    return p.with_values(C_alpha=p.C_alpha * f, C_beta=p.C_beta * f, C_theta=p.C_theta * f)


WRONG = {
    "mu_d +10 %": lambda p: _mu_d(p, 1.1),
    "mu_d -10 %": lambda p: _mu_d(p, 0.9),
    "dampings x2": lambda p: _dampings(p, 2.0),
    "dampings x0.5": lambda p: _dampings(p, 0.5),
    "J_alpha +20 %": lambda p: p.with_values(J_alpha=p.J_alpha * 1.2),
    "J_alpha -20 %": lambda p: p.with_values(J_alpha=p.J_alpha * 0.8),
    "epsilon x3": lambda p: p.with_values(epsilon=p.epsilon * 3.0),
}


# ---------------------------------------------------------------- split
def test_split_holds_out_the_end_of_every_segment(session):
    run = session[0]
    # cut the log into two segments (a 1 s gap) to see each split on its own
    d = run.data.copy()
    t = d["t"].to_numpy().copy()
    t[len(t) // 2 :] += 1.0
    d["t"] = t
    gapped = dataclasses.replace(run, data=d)
    segs = gapped.segments()
    assert len(segs) == 2
    fit, held = split_holdout(gapped)
    assert held is not None and len(fit.data) + len(held.data) == len(d)
    tf, th = fit.data["t"].to_numpy(), held.data["t"].to_numpy()
    assert np.intersect1d(tf, th).size == 0
    for seg in segs:
        ts = t[seg]
        cut = ts[0] + 0.7 * (ts[-1] - ts[0])
        inside_f, inside_h = tf[(tf >= ts[0]) & (tf <= ts[-1])], th[(th >= ts[0]) & (th <= ts[-1])]
        # the fit keeps the first 70 %, the gate the last 30 % (to a sample)
        assert inside_f.max() <= cut + run.period and inside_h.min() >= cut - run.period
        assert inside_h.size == pytest.approx(0.3 * ts.size, abs=1)
    # the cut leaves a gap (> 10 periods) in the fit part: no filter spans it
    assert len(fit.segments()) == 2 and len(held.segments()) == 2


def test_a_log_without_a_user_is_fitted_whole_and_not_gated():
    run = read_run(BREAKAWAY)  # one segment per event, hands off
    assert not has_user(run)
    fit, held = split_holdout(run)
    assert fit is run and held is None
    fits, helds = split_runs([run])
    assert fits == [run] and helds == []


# ---------------------------------------------------------------- statistics
def test_hac_standard_error_of_a_correlated_mean():
    """AR(1) with rho = 0.9: var(mean) = sigma^2 (1 + rho) / (1 - rho) / n (19x white)."""
    rng = np.random.default_rng(0)
    rho, n, reps = 0.9, 4000, 300
    e = rng.standard_normal((reps, n))
    x = np.zeros_like(e)
    x[:, 0] = e[:, 0] / np.sqrt(1 - rho**2)
    for k in range(1, n):
        x[:, k] = rho * x[:, k - 1] + e[:, k]
    pos = np.arange(n)
    ses = np.array([np.sqrt(hac_mean_variance(xi, pos, 200)[0]) for xi in x[:40]])
    true_se = np.sqrt((1 + rho) / (1 - rho) / (1 - rho**2) / n)
    empirical = float(np.std(x.mean(axis=1)))  # 300 replicates: +-4 % (1 sigma)
    assert empirical == pytest.approx(true_se, rel=0.15)
    # Bartlett at 200 lags (10 correlation lengths) underestimates by ~1/(L(1-rho)) = 5 %,
    # and a 40-series mean of the estimate scatters by ~5 %: within 20 %
    assert np.mean(ses) == pytest.approx(true_se, rel=0.20)
    # white noise: effective n is n (within the estimate's scatter)
    _, n_eff = hac_mean_variance(e[0], pos, 200)
    assert 0.5 * n < n_eff <= n


def test_huber_location_ignores_a_burst_and_follows_a_shift():
    rng = np.random.default_rng(1)
    r = 0.002 * rng.standard_normal(3000)
    pos = np.arange(r.size)
    m0, se0, _ = huber_location(r, pos, 50)
    burst = r.copy()
    burst[1000:1060] -= 0.3  # 2 % of the samples: a flank lifted (eq 7 does not hold)
    m1, _, _ = huber_location(burst, pos, 50)
    assert abs(m1 - m0) < 4 * se0  # the plain mean would move by 0.3 * 0.02 = 6e-3
    assert abs(np.mean(burst) - np.mean(r)) > 100 * se0
    m2, _, _ = huber_location(r + 0.01, pos, 50)
    assert m2 - m0 == pytest.approx(0.01, abs=1e-9)


# ---------------------------------------------------------------- the gate on the truth
def test_the_true_file_passes(session):
    _, held, truth = session
    lf = evaluate(truth, [held])[0]
    assert lf.passed, [r for r in lf.failed]
    tested = [r for r in lf.regimes if r.tested]
    # both directions, plateaus and transients were tested
    assert {r.direction for r in tested} == {-1, 1}
    assert {r.phase for r in tested} >= {"plateau", "speeding up", "slowing down"}
    for r in tested:
        assert abs(r.bias) <= r.bound and r.bound >= r.floor > 0 and r.std_error > 0
        assert r.n_effective <= r.n
    # what is left in the tested band is mostly the sensor noise: the weighted rms is
    # a few times 1 (measured 0.5-5; 100+ for a 10 % friction error)
    assert lf.weighted_rms < 10.0


@pytest.mark.parametrize("kind", list(WRONG))
def test_a_file_with_one_error_is_rejected(session, kind):
    _, held, truth = session
    wrong = WRONG[kind](truth)
    lf = evaluate(wrong, [held])[0]
    assert not lf.passed, kind
    worst = max(lf.failed, key=lambda r: abs(r.bias) / r.bound)
    assert worst.tested and abs(worst.bias) > worst.bound
    result = data_gate(wrong, [held], current=truth, fitted_on_logs=True)
    assert not result.passed and result.violations
    # the true file explains the data better than every wrong one
    assert result.better_than_current is False


def test_mu_s_is_gated_where_slow_sliding_is_steady(table1):
    """mu_s acts in the Stribeck band only. Where slow sliding is steady (worm encoders
    in the position loop) the band is tested and mu_s +-20 % is rejected there, while
    the true file passes; where it stick-slips (the link encoder in the loop) those
    windows are left out and the band has too few samples to test."""
    case = Mismatch(name="steady")
    res = operation_log(case, table1, 1, 60.0)  # seed 1: steady slow plateaus held out
    held = split_holdout(res.run)[1]
    truth = case.truth(table1.plant)
    lf = evaluate(truth, [held])[0]
    slow = [r for r in lf.regimes if r.band == "stribeck" and r.tested]
    assert slow and lf.passed, [r for r in lf.failed]
    for f in (1.2, 0.8):
        p = truth.with_values(mu_s_alpha=max(truth.mu_s_alpha * f, truth.mu_d_alpha),
                              mu_s_beta=max(truth.mu_s_beta * f, truth.mu_d_beta))  # fmt: skip
        bad = evaluate(p, [held])[0]
        assert not bad.passed
        assert any(r.band == "stribeck" for r in bad.failed)
    stick_case = Mismatch(name="stick-slip", velocity_source="worm", position_source="link",
                          link_counts=20000)  # fmt: skip
    stick = operation_log(stick_case, table1, 1, 60.0)
    lf = evaluate(truth, [split_holdout(stick.run)[1]])[0]
    assert lf.stick_slip_samples > 0
    assert lf.passed


def test_the_stale_table1_file_is_rejected_on_a_worn_log(table1):
    run = read_run(WORN_LOG)  # the worn joint, logged with the Table 1 controller
    worn = load_params(WORN).plant
    g = data_gate(table1.plant, [run], current=worn)
    assert not g.passed
    # friction 10-25 % low: the largest bias is tenths of a N m, tens of std errors
    assert max(abs(r.bias) for r in g.new[0].failed) > 0.1
    assert data_gate(worn, [run], current=table1.plant).passed


def test_summary_obeys_the_ros2_loading_rules(session, table1):
    _, held, truth = session
    g = data_gate(truth, [held], current=table1.plant, fitted_on_logs=True)
    s = g.summary()
    assert g.passed and g.better_than_current and s["passed"] is True

    def leaves(d):
        for v in d.values():
            if isinstance(v, dict):
                yield from leaves(v)
            else:
                yield v

    for v in leaves(s):
        assert v is not None and v != [] and isinstance(v, bool | int | float | str)
    for key in ("rms_residual_Nm", "noise_rms_Nm", "weighted_rms", "worst_bias_Nm",
                "worst_bound_Nm", "old_weighted_rms"):  # fmt: skip
        assert isinstance(s[key], float), key
    assert isinstance(s["samples"], int) and isinstance(s["worst_regime"], str)


# ---------------------------------------------------------------- library and CLI
def test_compare_gives_each_file_on_each_log(session, table1):
    run, _, truth = session
    out = compare([run, read_run(BREAKAWAY)], [("truth", truth), ("table1", table1.plant)],
                  holdout=0.3)  # fmt: skip
    assert [type(fc) for fc in out] == [FileComparison, FileComparison]
    assert [len(fc.logs) for fc in out] == [1, 1]  # the breakaway test has no user
    assert out[0].passed and not out[1].passed


def test_validate_exits_1_when_the_plant_does_not_explain_the_log(tmp_path):
    runner = CliRunner()
    base = ["--log", str(WORN_LOG), "--current", str(TABLE1), "--draws", "1", "--quiet"]
    bad = runner.invoke(app, ["validate", str(TABLE1), *base])
    assert bad.exit_code == 1, bad.output
    assert "data gate: FAILED" in bad.stdout and "closed loop: PASSED" in bad.stdout
    good = runner.invoke(app, ["validate", str(WORN), *base, "--json"])
    assert good.exit_code == 0, good.output
    doc = json.loads(good.stdout)
    assert doc["passed"] is True and doc["data_gate"]["new"][0]["regimes"]


def test_compare_command(tmp_path):
    runner = CliRunner()
    png = tmp_path / "gate.png"
    res = runner.invoke(app, ["compare", str(WORN_LOG), "--params", str(WORN), "--params",
                              str(TABLE1), "--json", "--plot", str(png)])  # fmt: skip
    assert res.exit_code == 1, res.output  # Table 1 does not explain the worn log
    doc = json.loads(res.stdout)
    assert [f["passed"] for f in doc["files"]] == [True, False]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ok = runner.invoke(app, ["compare", str(WORN_LOG), "--params", str(WORN)])
    assert ok.exit_code == 0 and "PASSED" in ok.stdout
    missing = runner.invoke(app, ["compare", str(WORN_LOG), "--params", str(tmp_path / "no.yaml")])
    assert missing.exit_code == 2 and "no.yaml" in missing.stderr
    assert "Traceback" not in missing.output
    nouser = runner.invoke(app, ["compare", str(BREAKAWAY), "--params", str(WORN)])
    assert nouser.exit_code == 2 and "no log with a user" in nouser.stderr


def test_calibrate_does_not_write_a_file_that_fails_the_gate(tmp_path, table1):
    from calib.jobs.calibrate import propose, validate_proposal, write_proposal

    run = read_run(WORN_LOG)
    # least squares alone: mu_s moves with its mu_d at Table 1's ratio (1.2, 1.14). With
    # the jobs' ls+oe the output error pins mu_s, the 10 % below leaves mu_s/mu_d at
    # 1.02 for beta, and a closed-loop draw loses flank contact: refused without the gate
    r = propose([run], [WORN_LOG], table1, estimator="ls")
    # the estimate is replaced by a file 10 % off in mu_d: the gate must stop it
    r = dataclasses.replace(r, candidate=dataclasses.replace(
        r.candidate, plant=_mu_d(r.candidate.plant, 1.1)))  # fmt: skip
    v = validate_proposal(r, [run], [WORN_LOG], TABLE1, draws=1)
    assert r.validation is None and r.status != "validation_failed"  # returned, not mutated
    assert isinstance(v.validation.data_gate, GateResult)
    assert v.status == "validation_failed" and not v.passed
    assert v.validation.closed_loop_passed  # the closed loop alone would have let it through
    out = tmp_path / "new.yaml"
    w = write_proposal(v, out)
    assert not out.exists() and "mean residual" in w.message and v.message == r.message


def test_the_candidates_covariance_widens_its_bound(session):
    """A candidate known to 1 % in mu_d is not refused for a 0.5 % error (2 of its std)."""
    _, held, truth = session
    names = ["mu_d_alpha", "mu_d_beta"]
    cov = np.diag([(0.01 * truth.mu_d_alpha) ** 2, (0.01 * truth.mu_d_beta) ** 2])
    plain = evaluate(truth, [held])[0]
    wide = evaluate(truth, [held], cov=cov, cov_names=names)[0]
    for a, b in zip(plain.regimes, wide.regimes, strict=True):
        assert a.name == b.name and a.param_std_error == 0.0
        assert b.param_std_error > 0.0 and b.std_error >= a.std_error
    off = _mu_d(truth, 1.005)
    assert not evaluate(off, [held])[0].passed  # the gate sees 0.5 % (docs/validation.md)
    assert evaluate(off, [held], cov=cov, cov_names=names)[0].passed

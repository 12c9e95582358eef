"""``calib estimate`` end to end: JSON and text output, prior, EKF, bad input (issue 4, item 9)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.estimators.parameters import BOUNDS, ESTIMATED
from calib.io import write_run
from calib.model.params import PLANT_KEYS, ParameterFile, load_params, save_params
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "datasets" / "logs" / "worn-excite.mcap"
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"  # the CLI's default prior
TRUTH = load_params(ROOT / "datasets" / "params" / "worn-truth.yaml").plant
runner = CliRunner()


def _invoke_json(*args: str) -> str:
    res = runner.invoke(app, ["estimate", *args, "--json"])
    assert res.exit_code == 0, res.output
    return res.stdout


def _estimate(*args: str) -> dict:
    """The whole of stdout as one JSON value (Python's reading: NaN is let through)."""
    return json.loads(_invoke_json(*args))


def _sim_log(path: Path, duration: float, seed: int) -> Path:
    run = simulate(TRUTH, ParameterFile(), excitation(duration, 2), duration, seed=seed).run
    write_run(run, path)
    return path


@pytest.fixture(scope="module")
def shipped_text() -> str:
    """stdout of least squares on the shipped worn-joint log, default prior (Table 1)."""
    return _invoke_json(str(LOG))


@pytest.fixture(scope="module")
def shipped(shipped_text) -> dict:
    return json.loads(shipped_text)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    """30 s of excitation on the worn joint, rig sensors."""
    return _sim_log(tmp_path_factory.mktemp("est") / "small.csv", 30.0, seed=5)


def test_json_is_one_object_keyed_by_the_plant_names(shipped):
    assert set(ESTIMATED) <= set(PLANT_KEYS)  # the docs/data.md plant names
    assert {"params", "std", "identified", "diagnostics"} <= set(shipped)
    for key in ("params", "std", "identified"):
        assert isinstance(shipped[key], dict)
        assert sorted(shipped[key]) == sorted(ESTIMATED), key
    assert all(isinstance(v, bool) for v in shipped["identified"].values())
    assert all(isinstance(v, float) and math.isfinite(v) for v in shipped["params"].values())
    for n, ok in shipped["identified"].items():
        sd = shipped["std"][n]
        assert (isinstance(sd, float) and 0.0 < sd < math.inf) if ok else sd is None, n
    ls = shipped["diagnostics"]["ls"]
    assert 0.0 < ls["fit_percent"] <= 100.0 and ls["samples_used"] > 100


def test_json_output_is_standard_json(shipped_text):
    """NaN and Infinity are not JSON (RFC 8259): jq and JSON.parse reject them."""

    def reject(token: str) -> None:
        raise AssertionError(f"{token} in the JSON output")

    assert isinstance(json.loads(shipped_text, parse_constant=reject), dict)


def test_identified_mu_d_is_within_2_percent_of_the_truth(shipped):
    for n in ("mu_d_alpha", "mu_d_beta"):
        assert shipped["identified"][n], shipped["reasons"].get(n)
        assert shipped["params"][n] == pytest.approx(getattr(TRUTH, n), rel=0.02), n
        # and the truth is within 3 reported std
        assert abs(shipped["params"][n] - getattr(TRUTH, n)) <= 3 * shipped["std"][n], n


def test_not_identified_parameters_keep_the_prior_with_null_std_and_a_reason(shipped):
    prior = load_params(TABLE1).plant
    missing = [n for n in ESTIMATED if not shipped["identified"][n]]
    assert "J_theta" in missing  # normal motion does not pin J_theta down (issue 4, item 4)
    for n in missing:
        assert shipped["params"][n] == getattr(prior, n), n
        assert shipped["std"][n] is None, n
        assert isinstance(shipped["reasons"][n], str) and shipped["reasons"][n].strip(), n


def test_prior_file_supplies_the_values_not_identified(tmp_path, small_log):
    doc = load_params(TABLE1)
    own = doc.plant.with_values(J_theta=0.07, C_theta=0.006, epsilon=0.0012, mu_s_alpha=0.13)
    prior = tmp_path / "prior.yaml"
    save_params(dataclasses.replace(doc, plant=own), prior)
    out = _estimate(str(small_log), "--prior", str(prior))
    missing = [n for n in ESTIMATED if not out["identified"][n]]
    assert {"J_theta", "C_theta"} <= set(missing)
    for n in missing:
        assert out["params"][n] == getattr(own, n), n
        assert out["std"][n] is None and out["reasons"][n], n
    assert out["identified"]["mu_d_alpha"] and out["params"]["mu_d_alpha"] != own.mu_d_alpha


def test_ekf_reports_parameter_trajectories():
    out = _estimate(str(LOG), "--estimator", "ekf")
    assert "ls" not in out["diagnostics"]
    ekf = out["diagnostics"]["ekf"]
    traj = ekf["trajectory"]
    t = traj["t"]
    assert len(t) >= 10 and all(b > a for a, b in itertools.pairwise(t))
    assert 0.0 <= t[0] and t[-1] <= 60.0
    for n in ("mu_d_alpha", "mu_d_beta"):
        assert len(traj[n]) == len(traj[f"{n}_std"]) == len(t)
        assert traj[f"{n}_std"][-1] < traj[f"{n}_std"][0]  # the filter learns
        assert out["identified"][n] and out["params"][n] == ekf["params"][n]
        assert out["params"][n] == pytest.approx(getattr(TRUTH, n), rel=0.05), n
        assert out["std"][n] > 0.0
    prior = load_params(TABLE1).plant
    for n in ESTIMATED:
        if not n.startswith("mu_d"):  # the EKF offers only the friction
            assert not out["identified"][n] and out["std"][n] is None, n
            assert out["params"][n] == getattr(prior, n) and out["reasons"][n], n


def test_text_output_lists_every_parameter(small_log):
    res = runner.invoke(app, ["estimate", str(small_log)])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    prior = load_params(TABLE1).plant
    yes = 0
    for n in ESTIMATED:
        rows = [ln for ln in lines if ln.split()[:1] == [n]]
        assert len(rows) == 1, (n, res.stdout)
        words = rows[0].split()
        value = float(words[1])
        if words[2] == "no":
            assert value == pytest.approx(getattr(prior, n), rel=1e-5), n
            assert "(" in rows[0] and rows[0].rstrip().endswith(")"), rows[0]  # the reason
        else:
            assert float(words[2]) > 0.0 and words[3] == "yes", rows[0]
            yes += 1
    assert yes >= 2  # at least mu_d of both worms
    assert any(ln.startswith("fit ") and "%" in ln for ln in lines)


def _nan_csv(tmp: Path) -> tuple[Path, str]:
    p = tmp / "bad.csv"
    p.write_text("t,theta\n0,0\n0.1,nan\n")
    return p, "theta: NaN"


def _no_such_file(tmp: Path) -> tuple[Path, str]:
    return tmp / "nowhere.mcap", "no such file"


@pytest.mark.parametrize("case", [_nan_csv, _no_such_file], ids=["nan", "missing"])
def test_bad_log_exits_2_with_one_line_naming_it(tmp_path, case):
    log, reason = case(tmp_path)
    res = runner.invoke(app, ["estimate", str(log), "--json"])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert f"{log}: " in lines[0] and reason in lines[0]
    assert res.stdout.strip() == ""  # no half result


def test_bad_prior_exits_2_with_an_error_line_naming_it(tmp_path):
    prior = tmp_path / "prior.yaml"
    prior.write_text("dual_worm_joint: [unclosed\n")
    res = runner.invoke(app, ["estimate", str(LOG), "--prior", str(prior)])
    assert res.exit_code == 2
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and str(prior) in errors[0], res.stderr
    assert res.stdout.strip() == ""


def test_unknown_estimator_exits_2():
    res = runner.invoke(app, ["estimate", str(LOG), "--estimator", "kalman", "--json"])
    assert res.exit_code == 2
    assert "error:" in res.stderr and "ls" in res.stderr and "ekf" in res.stderr
    assert res.stdout.strip() == ""


# Short logs need many freezing rounds: LeastSquaresEstimator._fit_core freezes until
# nothing more fails its checks (once capped at 4 rounds, which left failed parameters
# marked identified, or crashed when the last one frozen was a Stribeck parameter).
def test_short_log_reports_only_parameters_the_data_support(tmp_path):
    out = _estimate(str(_sim_log(tmp_path / "short.csv", 15.0, seed=5)))
    for n in ESTIMATED:
        if out["identified"][n]:
            v, lo, hi = out["params"][n], *BOUNDS[n]
            assert out["std"][n] <= 0.25 * abs(v), n  # the estimator's max_rel_std
            assert lo < v < hi, n


def test_short_log_does_not_crash(tmp_path):
    res = runner.invoke(app, ["estimate", str(_sim_log(tmp_path / "s.csv", 20.0, seed=0))])
    assert res.exit_code == 0, res.output

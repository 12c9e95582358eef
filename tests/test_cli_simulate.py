"""``calib simulate`` end to end, and the shipped example data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import read_run
from calib.model.params import PLANT_KEYS, load_params, save_params

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "datasets" / "params" / "paper-table1.yaml"
WORN = ROOT / "datasets" / "params" / "worn-truth.yaml"
runner = CliRunner()


@pytest.mark.parametrize(
    ("name", "fmt"), [("run.csv", None), ("run.csv.gz", None), ("run.mcap", "json"),
                      ("run.mcap", "ros2")],
)  # fmt: skip
def test_simulate_writes_a_log_with_its_truth(tmp_path, name, fmt):
    out = tmp_path / name
    args = ["simulate", "--plant", str(WORN), "--duration", "3", "--seed", "5", "--out", str(out)]
    if fmt:
        args += ["--format", fmt]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    run = read_run(out)
    assert list(run.data.columns[:2]) == ["t", "theta"]
    for ch in ("tau_u", "tau_m_alpha", "tau_m_beta", "phi_alpha", "phi_beta", "theta_d"):
        assert ch in run.data
    assert len(run.data) == 3 * 600
    truth = run.truth()
    plant = load_params(WORN).plant
    assert set(truth) == set(PLANT_KEYS)
    assert all(truth[k] == getattr(plant, k) for k in PLANT_KEYS)  # repr round-trips


def test_single_worm_log_has_only_alpha_channels(tmp_path):
    out = tmp_path / "single.csv"
    res = runner.invoke(
        app, ["simulate", "--single-worm", "--backlash", "0.01", "--duration", "2",
              "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    run = read_run(out)
    assert "tau_m_beta" not in run.data and "phi_beta" not in run.data
    assert run.metadata["rig"] == "single-worm"
    assert run.truth()["backlash"] == 0.01


def test_replay_reproduces_the_recorded_user_torque(tmp_path):
    first = tmp_path / "first.csv"
    second = tmp_path / "second.csv"
    assert runner.invoke(app, ["simulate", "--duration", "2", "--out", str(first)]).exit_code == 0
    res = runner.invoke(
        app, ["simulate", "--profile", str(first), "--duration", "0", "--seed", "1",
              "--out", str(second)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    a, b = read_run(first).data, read_run(second).data
    assert len(a) == len(b)
    # the replayed torque is the first run's measured tau_u, measured again:
    # 12-bit LSB (4.9e-3 N m) plus 0.01 N m noise, so within 6 sigma + 1 LSB
    assert np.max(np.abs(a["tau_u"] - b["tau_u"])) < 6 * np.sqrt(2) * 0.01 + 0.005


def test_bad_parameter_file_exits_2(tmp_path):
    doc = load_params(TABLE1)
    bad = tmp_path / "bad.yaml"
    save_params(doc, bad)
    bad.write_text(bad.read_text().replace("J_theta: 0.062833", "J_theta: -1.0"))
    out = tmp_path / "out.csv"
    res = runner.invoke(app, ["simulate", "--plant", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert "plant.J_theta" in res.output and str(bad) in res.output
    assert not out.exists()


def test_shipped_examples_are_current():
    """The logs in datasets/ load, carry their truth and match the truth files."""
    logs = ROOT / "datasets" / "logs"
    worn = load_params(WORN).plant
    for name in ("worn-excite.mcap", "worn-excite-ros2.mcap", "worn-eq21.csv.gz"):
        run = read_run(logs / name)
        assert run.truth() == worn.as_dict()
    nominal = read_run(logs / "nominal-eq21.csv")
    assert nominal.truth() == load_params(TABLE1).plant.as_dict()


def test_output_folder_is_created_and_write_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "new" / "dir" / "run.mcap"
    assert runner.invoke(app, ["simulate", "--duration", "1", "--out", str(out)]).exit_code == 0
    before = out.read_bytes()

    import calib.io as cio

    def broken(run, path, *a, **k):
        Path(path).write_bytes(b"half a log")
        raise RuntimeError("disk gone")

    monkeypatch.setattr(cio, "write_mcap_json", broken)
    res = runner.invoke(app, ["simulate", "--duration", "1", "--seed", "3", "--out", str(out)])
    assert res.exit_code != 0
    assert out.read_bytes() == before  # the previous log is intact
    assert sorted(p.name for p in out.parent.iterdir()) == ["run.mcap"]  # no temp left


def test_replay_of_a_log_without_tau_u_exits_2(tmp_path):
    log = tmp_path / "no_tau.csv"
    log.write_text("t,theta\n0.0,0.0\n0.01,0.0\n")
    res = runner.invoke(app, ["simulate", "--profile", str(log), "--out", str(tmp_path / "o.csv")])
    assert res.exit_code == 2
    assert f"{log}: tau_u: missing channel" in res.output

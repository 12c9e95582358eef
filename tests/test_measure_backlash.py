"""Backlash measurement (calib.measure.backlash, ``calib measure backlash``) on known truth.

Truth comes from the closed-loop simulator (real encoder quantization: link
20 000 counts/rev = 3.14e-4 rad/count, worm 2000 counts/rev = 4.3e-5 rad/count
at the link), from the shipped single-worm log, and from a worm-driven play
operator log quantized the same way.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import Run, read_run, write_run
from calib.io.errors import LogError
from calib.measure.backlash import measure_backlash, play_state, reversal_profile
from calib.model.params import ParameterFile, PlantParams
from calib.sim.config import SimConfig
from calib.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "datasets" / "logs" / "single-worm-backlash.csv.gz"
LINK_COUNT = 2 * math.pi / 20000  # rad
GAP = 0.01  # rad at the link: the paper's single-worm error is about +-0.01 rad
runner = CliRunner()


@pytest.fixture(scope="module")
def reversal_run() -> Run:
    """ISO 230-2 style reversal test on the single-worm rig: 5 targets, 3 cycles."""
    profile, duration = reversal_profile()
    plant = PlantParams(backlash=GAP)
    res = simulate(plant, ParameterFile(), profile, duration, SimConfig(single_worm=True), seed=21)
    return res.run


@pytest.fixture(scope="module")
def reversal(reversal_run):
    return measure_backlash(reversal_run)


def test_play_operator_matches_its_definition():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(0.0, 0.3, 400))
    b = 1.0
    reset = np.zeros(x.size, dtype=bool)
    reset[[0, 200]] = True
    z, label, valid = play_state(x, b, reset)
    y, ref = 0.0, np.empty(x.size)
    for k, xk in enumerate(x):  # the textbook recursion, restarted centred at a reset
        y = xk if reset[k] else min(max(y, xk - b / 2), xk + b / 2)
        ref[k] = y
    assert np.allclose(x - z, ref, atol=1e-12)
    assert np.all(np.abs(z) <= b / 2 + 1e-12)
    assert np.allclose(z[label == 1], b / 2) and np.allclose(z[label == -1], -b / 2)
    assert (label == 1).sum() > 50 and (label == -1).sum() > 50
    assert not valid[0] and not valid[200] and valid[199]


def test_reversal_test_recovers_the_gap(reversal):
    b, std = reversal.backlash, reversal.backlash_std
    # 10 %: the bar; 3 std: the std must be honest. The mesh compliance
    # (1e-5 rad/(N m) at +-3 N m) widens the moving gap by 6e-5 rad at most.
    assert abs(b - GAP) < 0.1 * GAP
    assert abs(b - GAP) < 3 * std
    # informative: the std is below a link count (6 reversals, each read to ~1 count)
    assert 0 < std < LINK_COUNT
    alpha = reversal.per_worm["alpha"]
    assert reversal.rig == "single-worm" and list(reversal.per_worm) == ["alpha"]
    assert alpha.drive == "link"  # the user pushes the link, the worm follows
    assert alpha.n_reversals >= 6  # 3 cycles, each reversing at both ends


def test_reversal_test_iso_figures(reversal):
    B, std = reversal.reversal_value, reversal.reversal_value_std
    assert B is not None and abs(B - GAP) < 0.1 * GAP and abs(B - GAP) < 3 * std
    alpha = reversal.per_worm["alpha"]
    assert alpha.reversal_source == "targets"
    # link-driven: approached from above the link rests on the other flank, lower
    assert alpha.reversal_value_signed < 0
    targets = reversal.per_target
    assert len(targets) >= 4  # the 5 targets (the turnarounds are one-way)
    for t in targets:
        assert abs(abs(t.reversal) - GAP) < 0.1 * GAP
        if t.repeatability is not None:  # ISO: R_i >= |B_i|, and a few counts more at most
            assert abs(t.reversal) <= t.repeatability < abs(t.reversal) + 4 * LINK_COUNT
    assert reversal.repeatability is not None


def test_shipped_single_worm_log_eq21():
    """An ordinary motion log (eq 21): reversals of the user's force, no ISO targets."""
    run = read_run(SHIPPED)
    truth = run.truth()["backlash"]
    res = measure_backlash(run)
    assert abs(res.backlash - truth) < 0.1 * truth
    assert abs(res.backlash - truth) < 3 * res.backlash_std
    alpha = res.per_worm["alpha"]
    assert alpha.n_reversals >= 2
    # no target is approached from both sides: the stops are pooled, and it says so
    assert alpha.reversal_source == "pooled" and res.per_target == ()
    assert any("pools" in n for n in res.notes)
    assert abs(res.reversal_value - truth) < 3 * res.reversal_value_std


def _worm_driven(b: float, seed: int) -> Run:
    """The motor drives the worm through the ISO cycle; the link lags by the play."""
    rng = np.random.default_rng(seed)
    profile, duration = reversal_profile()
    fs = 200.0
    t = np.arange(round(duration * fs)) / fs
    u = np.cumsum(0.01 * profile(t)) / fs  # worm angle / N, rad
    reset = np.zeros(t.size, dtype=bool)
    reset[0] = True
    z, _, _ = play_state(u, b, reset)
    theta = u - z + 1.3e-3  # play output plus an offset
    res_w = 2 * math.pi / 2000
    data = {
        "t": t,
        "theta": np.floor((theta + rng.uniform(0, LINK_COUNT)) / LINK_COUNT) * LINK_COUNT,
        "phi_alpha": np.floor(u * PlantParams().N / res_w) * res_w,
    }
    return Run(pd.DataFrame(data), {"rig": "single-worm"})


def test_worm_driven_reversal_test():
    b = 0.008
    res = measure_backlash(_worm_driven(b, seed=4))
    alpha = res.per_worm["alpha"]
    assert alpha.drive == "worm"
    assert abs(res.backlash - b) < 0.1 * b and abs(res.backlash - b) < 3 * res.backlash_std
    assert alpha.reversal_value_signed > 0  # the link lags: from above it reads higher
    assert abs(res.reversal_value - b) < 3 * res.reversal_value_std


def test_dual_worm_per_worm():
    """Both flanks loaded (case I): the 0.01 rad gap is cancelled, per worm."""
    res = simulate(PlantParams(backlash=GAP), ParameterFile(), *reversal_profile(cycles=2),
                   SimConfig(), seed=22)  # fmt: skip
    out = measure_backlash(res.run)
    assert out.rig == "dual-worm" and set(out.per_worm) == {"alpha", "beta"}
    for w in out.per_worm.values():
        # paper: dual-worm errors below 1.5e-3 rad; here below a link count
        assert w.backlash < LINK_COUNT < 0.1 * GAP
    assert any("dual-worm" in n for n in out.notes)
    only_beta = measure_backlash(res.run, worm="beta")
    assert list(only_beta.per_worm) == ["beta"]


def test_missing_worm_encoders_are_named(tmp_path):
    run = read_run(ROOT / "datasets" / "logs" / "nominal-eq21.csv")
    log = tmp_path / "no_worms.csv"
    write_run(Run(run.data.drop(columns=["phi_alpha", "phi_beta"])), log)
    with pytest.raises(LogError, match="phi_alpha, phi_beta: missing channels") as err:
        measure_backlash(read_run(log))
    assert str(log) in str(err.value)
    res = runner.invoke(app, ["measure", "backlash", str(log)])
    assert res.exit_code == 2
    assert res.output.strip() == f"error: {err.value}"  # one line: file, channels, reason


def test_asking_for_a_worm_the_log_lacks(tmp_path):
    res = runner.invoke(app, ["measure", "backlash", str(SHIPPED), "--worm", "beta"])
    assert res.exit_code == 2 and f"{SHIPPED}: phi_beta: missing channel" in res.output
    res = runner.invoke(app, ["measure", "backlash", str(SHIPPED), "--worm", "gamma"])
    assert res.exit_code == 2 and res.output.strip().startswith("error: --worm")


def test_no_reversal_is_an_error(tmp_path):
    t = np.arange(3000) / 600.0
    theta = np.floor(0.02 * t / LINK_COUNT) * LINK_COUNT  # one direction only
    run = Run(pd.DataFrame({"t": t, "theta": theta, "phi_alpha": theta * PlantParams().N}))
    with pytest.raises(LogError, match="phi_alpha: no direction reversal"):
        measure_backlash(run)


def test_cli_json(reversal):
    res = runner.invoke(
        app, ["measure", "backlash", str(SHIPPED), "--json", "--params",
              str(ROOT / "datasets" / "params" / "paper-table1.yaml")],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)  # nothing but the JSON on stdout
    for key in ("backlash", "backlash_std", "reversal_value", "per_target", "per_worm"):
        assert key in out
    assert out["backlash"] == pytest.approx(measure_backlash(read_run(SHIPPED)).backlash)
    assert set(out["per_worm"]) == {"alpha"}
    # JSON of a result with targets: per_target entries carry the ISO figures
    d = json.loads(json.dumps(reversal.as_dict(), allow_nan=False))
    assert {"position", "reversal", "repeatability"} <= set(d["per_target"][0])

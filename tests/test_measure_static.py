"""Static deflection test (calib.measure.static, ``calib measure static``) on Table 3 truth.

The generator (calib.measure.static_sim) is Table 3 made linear: 0.016 mm/N of
tip deflection from end-float and 0.0208 mm/N from link/shaft flexibility at
L = 0.4 m, read through a 20 000 counts/rev link encoder, 1 um gauges with
0.5 um noise and a load cell with 0.02 N noise, all seeded. The ramp tests use
the same joint under a continuous 0 -> +20 -> 0 -> -20 -> 0 N ramp (10 s per
leg, 50 Hz, force gauge 0.02 N noise read to 0.01 N).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import Run, read_run, write_run
from calib.io.errors import LogError
from calib.measure.static import measure_static
from calib.measure.static_sim import TABLE3, Rig, load_steps, ramp_test, static_test

runner = CliRunner()
R_THETA = 0.025  # m, Table 1 wheel pitch radius


def _check(value: float, truth: float, std: float, rel: float = 0.1) -> None:
    """Within ``rel`` of the truth and within 3 reported std."""
    assert abs(value - truth) < rel * abs(truth), (value, truth)
    assert abs(value - truth) < 3 * std, (value, truth, std)


def test_table3_with_axial_gauge():
    run = static_test(seed=1)
    truth = run.truth()
    res = measure_static(run)
    assert res.end_float_source == "d_axial" and res.lever_m == 0.4
    _check(res.end_float_mm_per_N, truth["end_float_mm_per_N"], res.end_float_mm_per_N_std)
    _check(res.link_mm_per_N, truth["link_mm_per_N"], res.link_mm_per_N_std)
    _check(res.end_float_compliance, truth["end_float_compliance"], res.end_float_compliance_std)
    _check(res.link_compliance, truth["link_compliance"], res.link_compliance_std)
    # Table 3 itself, 10 % (the generator is its least-squares line, within 4 %)
    for row, (force, total, end_float, link) in zip(res.table, TABLE3, strict=True):
        assert row["force_N"] == force
        assert row["end_float_mm"] == pytest.approx(end_float * 1e3, rel=0.1)
        assert row["link_mm"] == pytest.approx(link * 1e3, rel=0.1)
        assert row["total_mm"] == pytest.approx(total * 1e3, rel=0.1)
    # rad/(N m) at the link: 0.16 mm at the tip / 0.4 m / (10 N * 0.4 m) = 1e-4
    assert res.end_float_compliance == pytest.approx(1e-4, rel=0.1)
    # no play, no hysteresis in this rig: both found zero within 3 std
    assert abs(res.end_float_play) < 3 * res.end_float_play_std
    assert abs(res.link_hysteresis) < 3 * res.link_hysteresis_std


def test_table3_from_the_link_encoder_only():
    """Without d_axial, end-float is 1.3 link counts at 10 N: coarse, and the std says so."""
    run = static_test(seed=2, channels=("theta",))
    res = measure_static(run)
    # one count at the tip is 0.4 m * 3.1e-4 rad = 0.126 mm: over 64 steps of up
    # to 20 N that leaves a few % on 0.016 mm/N, far more than the gauge (0.1 %)
    _check_encoder_only(res, run.truth(), 0.02)


def _check_encoder_only(res, truth: dict[str, float], rel_min: float) -> None:
    """End-float from theta: both shares' truth within 3 std, a relative std of
    ``rel_min`` to 15 % on end-float (counts, not gauge noise), and the note."""
    assert res.end_float_source == "theta"
    for key in ("end_float_mm_per_N", "link_mm_per_N"):
        assert abs(getattr(res, key) - truth[key]) < 3 * getattr(res, f"{key}_std"), key
    rel = res.end_float_mm_per_N_std / res.end_float_mm_per_N
    assert rel_min < rel < 0.15
    assert any("link encoder" in n for n in res.notes)


def test_axial_play_and_hysteresis_are_recovered():
    play, hyst = 5e-6, 10e-6  # m of worm axial play, m of link hysteresis at the tip
    run = static_test(seed=3, axial_play_m=play, hysteresis_m=hyst)
    truth = run.truth()
    res = measure_static(run)
    _check(res.end_float_play, play, res.end_float_play_std)
    # the same play seen as link rotation: 5 um / 25 mm = 2e-4 rad (0.6 link counts)
    assert res.end_float_play_rad == pytest.approx(play / R_THETA, rel=0.1)
    _check(res.link_hysteresis, hyst, res.link_hysteresis_std)
    assert abs(res.end_float_hysteresis) < 3 * res.end_float_hysteresis_std
    _check(res.end_float_mm_per_N, truth["end_float_mm_per_N"], res.end_float_mm_per_N_std)
    _check(res.link_mm_per_N, truth["link_mm_per_N"], res.link_mm_per_N_std)
    # each branch fitted alone has the same slope (Coulomb hysteresis shifts, not tilts)
    for side in ("loading", "unloading"):
        b = res.branches["link"]
        value, std = b[f"{side}_mm_per_N"], b[f"{side}_mm_per_N_std"]
        _check(value, truth["link_mm_per_N"], std)


def test_one_sided_test_cannot_see_the_play():
    run = static_test(seed=4, axial_play_m=5e-6, levels=load_steps(both_directions=False))
    res = measure_static(run)
    assert res.end_float_play is None and any("never reversed" in n for n in res.notes)
    truth = run.truth()
    _check(res.end_float_mm_per_N, truth["end_float_mm_per_N"], res.end_float_mm_per_N_std)


def test_one_reading_per_step(tmp_path):
    """A technician's table: one row per weight, read off the gauges by hand."""
    levels = np.array(load_steps(step=5.0))
    rng = np.random.default_rng(5)
    d_ef = 0.016e-3 * levels
    d_tip = d_ef + 0.0208e-3 * levels
    count = 2 * math.pi / 20000  # the encoder is read too (the log readers require theta)
    data = pd.DataFrame({
        "t": np.arange(levels.size) * 60.0,  # s: a minute per weight
        "theta": np.floor((0.3 + d_ef / 0.4) / count) * count,
        "f_tip": levels,
        "d_tip": np.round((d_tip + rng.normal(0, 0.5e-6, levels.size)) * 1e6) / 1e6,
        "d_axial": np.round((d_ef * R_THETA / 0.4 + rng.normal(0, 0.1e-6, levels.size)) * 1e7)
        / 1e7,
    })  # fmt: skip
    log = tmp_path / "table.csv"
    write_run(Run(data, {"lever_m": "0.4"}), log)
    res = measure_static(read_run(log))
    assert res.n_steps == levels.size
    _check(res.end_float_mm_per_N, 0.016, res.end_float_mm_per_N_std)
    _check(res.link_mm_per_N, 0.0208, res.link_mm_per_N_std)


def test_missing_channels_are_named(tmp_path):
    run = static_test(seed=6)
    log = tmp_path / "no_force.csv"
    write_run(Run(run.data.drop(columns=["f_tip", "d_tip"])), log)
    with pytest.raises(LogError, match="f_tip, d_tip: missing channels") as err:
        measure_static(read_run(log))
    res = runner.invoke(app, ["measure", "static", str(log)])
    assert res.exit_code == 2 and res.output.strip() == f"error: {err.value}"
    no_ef = Run(run.data.drop(columns=["d_axial", "theta"]))
    with pytest.raises(LogError, match="d_axial, theta: missing channels"):
        measure_static(no_ef)
    # one load step cannot give a slope, let alone play and hysteresis
    with pytest.raises(LogError, match="f_tip: too few load steps"):
        measure_static(static_test(seed=6, levels=[0.0, 10.0], cycles=1))


def test_cli_json_lever_and_mapping(tmp_path):
    lever = 0.5
    run = static_test(seed=7, lever_m=lever, axial_play_m=4e-6)
    log = tmp_path / "static.csv"
    write_run(run, log)  # carries "# lever_m: 0.5"
    res = runner.invoke(app, ["measure", "static", str(log), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)  # nothing but the JSON on stdout
    for key in ("end_float_compliance", "link_compliance", "end_float_play",
                "end_float_mm_per_N", "link_mm_per_N"):  # fmt: skip
        assert isinstance(out[key], float)
    assert out["lever_m"] == lever  # the log's metadata, not the 0.4 default
    assert out["test_kind"] == "steps"
    truth = run.truth()
    assert abs(out["end_float_compliance"] - truth["end_float_compliance"]) < (
        3 * out["end_float_compliance_std"]
    )
    # --lever overrides: the wheel turns by d_axial / r_theta whatever L, under a
    # torque f L, so the compliance (rad/(N m)) scales as 1/L
    res = runner.invoke(app, ["measure", "static", str(log), "--json", "--lever", "0.4"])
    over = json.loads(res.stdout)
    assert over["lever_m"] == 0.4
    assert over["end_float_compliance"] * 0.4 == pytest.approx(
        out["end_float_compliance"] * lever, rel=1e-9
    )
    # a log in other units, through a mapping file (--map)
    raw = pd.DataFrame(
        {
            "time": run.data["t"],
            "theta": run.data["theta"],
            "force_N": run.data["f_tip"],
            "tip_mm": run.data["d_tip"] * 1e3,
            "worm_um": run.data["d_axial"] * 1e6,
        }
    )
    raw_log = tmp_path / "raw.csv"
    raw_log.write_text("# lever_m: 0.5\n" + raw.to_csv(index=False))
    mapping = tmp_path / "map.yaml"
    mapping.write_text(
        "t: {column: time}\nf_tip: {column: force_N}\n"
        "d_tip: {column: tip_mm, unit: mm}\nd_axial: {column: worm_um, unit: um}\n"
    )
    res = runner.invoke(app, ["measure", "static", str(raw_log), "--map", str(mapping), "--json"])
    assert res.exit_code == 0, res.output
    mapped = json.loads(res.stdout)
    assert mapped["end_float_mm_per_N"] == pytest.approx(out["end_float_mm_per_N"], rel=1e-6)
    assert math.isclose(mapped["end_float_play"], out["end_float_play"], rel_tol=1e-6)


def test_cli_bad_lever(tmp_path):
    log = tmp_path / "s.csv"
    write_run(static_test(seed=8, cycles=1), log)
    res = runner.invoke(app, ["measure", "static", str(log), "--lever", "0"])
    assert res.exit_code == 2 and res.output.strip().startswith("error: --lever")
    res = runner.invoke(app, ["measure", "static", str(log)])
    assert res.exit_code == 0 and "end-float" in res.stdout


def test_ramp_with_gauge_noise():
    """A motorised stand's ramp: Table 3 within 5 % and 3 std, play and hysteresis too.

    The slopes' std (0.25 % here: 1 800 samples of 0.5 um noise on a 20 um axial
    range, times 16 at the tip) is far below 5 %, so 5 % tests the model, 3 std the std.
    """
    play, hyst = 5e-6, 10e-6  # m of worm axial play, m of link hysteresis at the tip
    run = ramp_test(seed=11, rig=Rig(axial_play_m=play, hysteresis_m=hyst))
    truth = run.truth()
    res = measure_static(run)
    assert res.test_kind == "ramp" and res.n_steps == 3  # up, down through zero, up
    _check(res.end_float_mm_per_N, truth["end_float_mm_per_N"], res.end_float_mm_per_N_std, 0.05)
    _check(res.link_mm_per_N, truth["link_mm_per_N"], res.link_mm_per_N_std, 0.05)
    _check(res.end_float_compliance, truth["end_float_compliance"],
           res.end_float_compliance_std, 0.05)  # fmt: skip
    _check(res.link_compliance, truth["link_compliance"], res.link_compliance_std, 0.05)
    # the play is the jump at zero force: 5 um, std 0.06 um (3 std and 5 %)
    _check(res.end_float_play, play, res.end_float_play_std, 0.05)
    # the hysteresis is fitted on 1 800 samples but takes 0.5 N of the 2 N cut to cross
    _check(res.link_hysteresis, hyst, res.link_hysteresis_std, 0.2)
    for side in ("loading", "unloading"):
        b = res.branches["link"]
        _check(b[f"{side}_mm_per_N"], truth["link_mm_per_N"], b[f"{side}_mm_per_N_std"], 0.05)


def test_ramp_std_accounts_for_correlation():
    """Over 20 seeds the errors divided by the reported std have an rms near 1.

    The rms of 20 standard normals is 1 +- 0.16; the band [0.65, 1.45] is over 2
    of those std wide each way. A std that ignored the samples' correlation (the
    link share's d_axial quantization, the HAC sandwich) would still pass here; the
    point is that the HAC does not inflate white noise either.
    """
    z = []
    for seed in range(200, 220):
        run = ramp_test(seed=seed)
        truth = run.truth()
        res = measure_static(run)
        z.append(
            (res.end_float_mm_per_N - truth["end_float_mm_per_N"]) / res.end_float_mm_per_N_std
        )
        z.append((res.link_mm_per_N - truth["link_mm_per_N"]) / res.link_mm_per_N_std)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.65 < rms < 1.45, rms


def test_ramp_from_the_link_encoder_only():
    """Without d_axial: 2.5 counts of end-float over the ramp, a few % std, truth in 3 std."""
    run = ramp_test(seed=12, channels=("theta",), rig=Rig(axial_play_m=5e-6))
    res = measure_static(run)
    assert res.test_kind == "ramp"
    # the quantization error follows the slowly moving angle, correlated over
    # seconds: the HAC std is 3.4 % (OLS, as if the 1 800 samples were independent: 0.9 %)
    _check_encoder_only(res, run.truth(), 0.01)
    assert abs(res.end_float_play - 5e-6) < 3 * res.end_float_play_std


def test_neither_steps_nor_ramp_is_refused(tmp_path):
    rng = np.random.default_rng(13)
    n = 2000
    data = pd.DataFrame({
        "t": np.arange(n) * 0.02,
        "theta": np.zeros(n),
        "f_tip": rng.uniform(-20.0, 20.0, n),  # a loose gauge: noise, no load history
        "d_tip": rng.normal(0.0, 1e-5, n),
        "d_axial": rng.normal(0.0, 1e-6, n),
    })  # fmt: skip
    log = tmp_path / "garbage.csv"
    write_run(Run(data, {"lever_m": "0.4"}), log)
    with pytest.raises(LogError, match="f_tip: neither a step test nor a ramp") as err:
        measure_static(read_run(log))
    assert str(log) in str(err.value) and "0 steady force step" in str(err.value)
    res = runner.invoke(app, ["measure", "static", str(log)])
    assert res.exit_code == 2 and res.output.strip() == f"error: {err.value}"
    assert len(res.output.strip().splitlines()) == 1
    # the ramp through the CLI: the same JSON fields, and the kind
    ramp_log = tmp_path / "ramp.csv"
    write_run(ramp_test(seed=14), ramp_log)
    res = runner.invoke(app, ["measure", "static", str(ramp_log), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["test_kind"] == "ramp"
    for key in ("end_float_compliance", "link_compliance", "end_float_play",
                "end_float_mm_per_N", "link_mm_per_N"):  # fmt: skip
        assert isinstance(out[key], float) and isinstance(out[f"{key}_std"], float)


def test_ramp_wide_hysteresis_is_noted():
    """60 um of link hysteresis at 0.0208 mm/N takes 2.9 N to cross between the
    branches, more than the 2 N (10 % of the peak) cut after a turnaround: noted,
    and the slope is still within 5 % (the crossing only bends the branch ends)."""
    run = ramp_test(seed=15, rig=Rig(hysteresis_m=60e-6))
    res = measure_static(run)
    assert any(n.startswith("link: the hysteresis takes 2.9 N") for n in res.notes), res.notes
    assert res.link_mm_per_N == pytest.approx(run.truth()["link_mm_per_N"], rel=0.05)

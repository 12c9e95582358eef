"""Ingest beyond the round trip: mapping files, alignment, gaps, rosbag2 folders, inspect."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from typer.testing import CliRunner

from calib.cli.main import app
from calib.io import LogError, Run, load_mapping, read_run, write_run
from calib.io.load import load_runs
from calib.io.mcap_ros2 import msg_definition
from calib.io.summary import summarize

runner = CliRunner()
RATE = 600.0


def _signals(n: int = 1200, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    return pd.DataFrame(
        {
            "t": t,
            "theta": 0.05 * np.sin(0.5 * t),
            "tau_u": 2.0 * np.sin(0.5 * t) + 0.01 * rng.standard_normal(n),
            "tau_m_alpha": 0.1 * np.cos(0.5 * t),
            "tau_m_beta": -0.1 * np.cos(0.5 * t),
            "phi_alpha": 73.39 * 0.05 * np.sin(0.5 * t),
            "phi_beta": 73.39 * 0.05 * np.sin(0.5 * t),
        }
    )


def _mapfile(tmp_path: Path, doc: dict) -> Path:
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


# ------------------------------------------------------------------ mapping: CSV


def test_csv_mapping_renames_and_converts(tmp_path):
    sig = _signals()
    counts = np.round(sig["theta"] / (2 * np.pi / 20000))
    raw = pd.DataFrame(
        {
            "time_ms": sig["t"] * 1000.0,
            "enc_counts": counts,
            "handle_force_N": sig["tau_u"] / 0.4,
            "ma_mNm": sig["tau_m_alpha"] * 1000.0,
            "mb_mNm": sig["tau_m_beta"] * 1000.0,
            "worm_a_deg": np.degrees(sig["phi_alpha"]),
        }
    )
    log = tmp_path / "rig.csv"
    log.write_text("# rig: bench-3\n" + raw.to_csv(index=False))
    mapping = _mapfile(
        tmp_path,
        {
            "t": {"column": "time_ms", "unit": "ms"},
            "theta": {"column": "enc_counts", "scale": 2 * np.pi / 20000},
            "tau_u": {"column": "handle_force_N", "scale": 0.4},
            "tau_m_alpha": {"column": "ma_mNm", "unit": "mN m"},
            "tau_m_beta": {"column": "mb_mNm", "unit": "mN m"},
            "phi_alpha": {"column": "worm_a_deg", "unit": "deg"},
        },
    )
    run = read_run(log, mapping)
    assert list(run.data.columns) == ["t", "theta", "tau_u", "tau_m_alpha", "tau_m_beta",
                                      "phi_alpha"]  # fmt: skip
    # conversions are exact up to float64 round-off of one multiply (and the CSV text)
    np.testing.assert_allclose(run.data["t"], sig["t"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(run.data["theta"], counts * 2 * np.pi / 20000, rtol=1e-12)
    np.testing.assert_allclose(run.data["tau_u"], sig["tau_u"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(run.data["tau_m_alpha"], sig["tau_m_alpha"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(run.data["phi_alpha"], sig["phi_alpha"], rtol=1e-12, atol=1e-15)
    assert run.metadata == {"rig": "bench-3"}


def test_csv_mapping_offset_is_applied_before_the_unit(tmp_path):
    log = tmp_path / "o.csv"
    log.write_text("t,theta\n0,10\n0.1,20\n")
    mapping = _mapfile(tmp_path, {"theta": {"column": "theta", "offset": -10.0, "unit": "deg"}})
    run = read_run(log, mapping)
    np.testing.assert_allclose(run.data["theta"], [0.0, math.radians(10.0)], rtol=1e-15)


def test_mapped_column_missing_names_log_and_column(tmp_path):
    log = tmp_path / "m.csv"
    log.write_text("t,theta\n0,0\n0.1,0\n")
    mapping = _mapfile(tmp_path, {"tau_u": {"column": "handle"}})
    with pytest.raises(LogError) as err:
        read_run(log, mapping)
    assert str(err.value).startswith(f"{log}: tau_u: ") and "'handle'" in str(err.value)


@pytest.mark.parametrize(
    ("doc", "channel", "what"),
    [
        ({"omega": {"column": "w"}}, "omega", "not a canonical channel"),
        ({"theta": {"colum": "x"}}, "theta", "unknown key"),
        ({"tau_u": {"column": "f", "unit": "deg"}}, "tau_u", "cannot be converted to N m"),
        ({"theta": {"column": "x", "unit": "furlong"}}, "theta", "cannot be converted to rad"),
        ({"theta": {"column": "x", "scale": "two"}}, "theta", "scale must be a finite number"),
        ({"theta": {"column": "x", "topic": "/a"}}, "theta", "not both"),
        ({"theta": 3}, "theta", "expected a mapping"),
        ([1, 2], "file", "YAML mapping"),
    ],
)
def test_bad_mapping_file(tmp_path, doc, channel, what):
    mapping = _mapfile(tmp_path, doc)
    with pytest.raises(LogError) as err:
        load_mapping(mapping)
    msg = str(err.value)
    assert msg.startswith(f"{mapping}: {channel}: ") and what in msg and "\n" not in msg


def test_missing_mapping_file(tmp_path):
    with pytest.raises(LogError, match="no such mapping file"):
        load_mapping(tmp_path / "nope.yaml")


# ------------------------------------------------------------------ mapping: MCAP


def _json_schema(w: McapWriter, name: str) -> int:
    return w.register_schema(name=name, encoding="jsonschema", data=b'{"type": "object"}')


def test_json_mcap_mapping_topics_and_keys(tmp_path):
    sig = _signals(600)
    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = McapWriter(f)
        w.start()
        enc = w.register_channel("/enc", "json", _json_schema(w, "Enc"))
        hand = w.register_channel("/hand", "json", _json_schema(w, "Hand"))
        for _, row in sig.iterrows():
            ns = round(row.t * 1e9)
            w.add_message(enc, ns, json.dumps({"angle_deg": math.degrees(row.theta)}).encode(), ns)
            w.add_message(hand, ns, json.dumps({"force": row.tau_u / 0.4}).encode(), ns)
        w.finish()
    mapping = _mapfile(
        tmp_path,
        {
            "theta": {"topic": "/enc", "field": "angle_deg", "unit": "deg"},
            "tau_u": {"topic": "/hand", "field": "force", "scale": 0.4},
        },
    )
    run = read_run(path, mapping)
    assert list(run.data.columns) == ["t", "theta", "tau_u"]
    # JSON text of a float64 round-trips; deg -> rad is one multiply: round-off only
    np.testing.assert_allclose(run.data["theta"], sig["theta"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(run.data["tau_u"], sig["tau_u"], rtol=1e-12, atol=1e-15)


def test_ros2_mapping_other_topic_joint_names_and_fields(tmp_path):
    sig = _signals(600)
    path = tmp_path / "bag.mcap"
    with path.open("wb") as f:
        w = Ros2Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState",
                               msg_definition("sensor_msgs/msg/JointState"))  # fmt: skip
        ws = w.register_msgdef("geometry_msgs/msg/WrenchStamped",
                               msg_definition("geometry_msgs/msg/WrenchStamped"))  # fmt: skip
        for _, row in sig.iterrows():
            ns = round(row.t * 1e9)
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}
            w.write_message("/rig/joints", js, {
                "header": hdr, "name": ["m_b", "link", "m_a"],
                "position": [row.phi_beta, row.theta, row.phi_alpha], "velocity": [],
                "effort": [row.tau_m_beta, 0.0, row.tau_m_alpha]}, ns, ns)  # fmt: skip
            w.write_message("/ft", ws, {"header": hdr, "wrench": {
                "force": {"x": row.tau_u / 0.4, "y": 0.0, "z": 0.0},
                "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}, ns, ns)  # fmt: skip
        w.finish()
    mapping = _mapfile(
        tmp_path,
        {
            "theta": {"topic": "/rig/joints", "joint": "link", "field": "position"},
            "phi_alpha": {"topic": "/rig/joints", "joint": "m_a", "field": "position"},
            "phi_beta": {"topic": "/rig/joints", "joint": "m_b", "field": "position"},
            "tau_m_alpha": {"topic": "/rig/joints", "joint": "m_a", "field": "effort"},
            "tau_m_beta": {"topic": "/rig/joints", "joint": "m_b", "field": "effort"},
            "tau_u": {"topic": "/ft", "field": "wrench.force.x", "scale": 0.4},
        },
    )
    run = read_run(path, mapping)
    for c in ("theta", "phi_alpha", "phi_beta", "tau_m_alpha", "tau_m_beta", "tau_u"):
        # CDR float64 is exact; the tau_u scale is one multiply
        np.testing.assert_allclose(run.data[c], sig[c], rtol=1e-12, atol=1e-15)


# ------------------------------------------------------------------ alignment, gaps


def test_alignment_interpolates_other_rates_and_reports_them(tmp_path):
    """tau_u at 100 Hz, 0.7 ms late: linear interpolation onto the 600 Hz theta times."""
    path = tmp_path / "rates.mcap"
    n = 1200
    t = np.arange(n) / RATE
    t_u = 0.0007 + np.arange(200) / 100.0
    f_u = 0.3  # Hz

    def tau(x):
        return 2.0 * np.sin(2 * np.pi * f_u * x)

    with path.open("wb") as f:
        w = McapWriter(f)
        w.start()
        st = w.register_channel("/joint/state", "json", _json_schema(w, "S"))
        us = w.register_channel("/joint/user", "json", _json_schema(w, "U"))
        events = [(round(x * 1e9), st, {"theta": 0.001 * k}) for k, x in enumerate(t)]
        events += [(round(x * 1e9), us, {"tau_u": float(tau(x))}) for x in t_u]
        for ns, ch, obj in sorted(events, key=lambda e: e[0]):
            w.add_message(ch, ns, json.dumps(obj).encode(), ns)
        w.finish()
    run = read_run(path)
    tt = run.data["t"].to_numpy()
    assert tt[0] >= t_u[0] and tt[-1] <= t_u[-1]  # trimmed: nothing extrapolated
    # linear interpolation error <= h^2/8 max|f''| with h = 10 ms
    bound = (0.01**2 / 8) * 2.0 * (2 * np.pi * f_u) ** 2
    assert np.max(np.abs(run.data["tau_u"].to_numpy() - tau(tt))) <= bound
    assert float(run.ingest["rate.tau_u"]) == pytest.approx(100.0, rel=1e-6)
    assert float(run.ingest["rate.theta"]) == pytest.approx(600.0, rel=1e-6)
    assert "linear interpolation" in run.ingest["alignment"] and "tau_u" in run.ingest["alignment"]


def test_too_sparse_channel_is_refused(tmp_path):
    path = tmp_path / "sparse.mcap"
    with path.open("wb") as f:
        w = McapWriter(f)
        w.start()
        st = w.register_channel("/joint/state", "json", _json_schema(w, "S"))
        us = w.register_channel("/joint/user", "json", _json_schema(w, "U"))
        for k in range(1200):
            ns = round(k / RATE * 1e9)
            w.add_message(st, ns, json.dumps({"theta": 0.0}).encode(), ns)
            if k % 120 == 0:  # 5 Hz: 120 theta periods apart, tolerance is 10
                w.add_message(us, ns + 1, json.dumps({"tau_u": 1.0}).encode(), ns + 1)
        w.finish()
    with pytest.raises(LogError) as err:
        read_run(path)
    assert str(err.value).startswith(f"{path}: tau_u: too sparse to align")


def test_gap_splits_the_run_into_segments(tmp_path):
    sig = _signals(1200)
    sig.loc[600:, "t"] += 0.5  # a 0.5 s hole: 300 periods > 10
    log = tmp_path / "gap.csv"
    write_run(Run(sig), log)
    run = read_run(log)
    segs = run.segments()
    assert [(s.start, s.stop) for s in segs] == [(0, 600), (600, 1200)]
    summary = summarize(run)
    assert summary["segments"] == 2
    assert summary["gaps"][0]["length_s"] == pytest.approx(0.5 + 1 / RATE)


# ------------------------------------------------------------------ rosbag2 folder


def test_rosbag2_folder_is_one_log(tmp_path):
    sig = _signals(1200)
    bag = tmp_path / "bag"
    bag.mkdir()
    write_run(Run(sig.iloc[:600].reset_index(drop=True)), bag / "bag_0.mcap", "ros2")
    write_run(Run(sig.iloc[600:].reset_index(drop=True)), bag / "bag_1.mcap", "ros2")
    info = {"storage_identifier": "mcap", "relative_file_paths": ["bag_0.mcap", "bag_1.mcap"]}
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    run = read_run(bag)
    assert len(run.data) == 1200
    np.testing.assert_array_equal(run.data["theta"], sig["theta"])
    assert run.source == bag and run.sha256 and len(run.sha256) == 64
    with pytest.raises(LogError, match=r"no metadata\.yaml"):
        read_run(tmp_path)


# ------------------------------------------------------------------ several logs, inspect


def test_bad_log_among_good_ones_is_skipped(tmp_path):
    good = tmp_path / "good.csv"
    write_run(Run(_signals(600)), good)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,theta\n0,0\n0,1\n")
    loaded = load_runs([good, bad])
    assert [r.source for r in loaded.runs] == [good]
    assert len(loaded.skipped) == 1 and "duplicate timestamp" in str(loaded.skipped[0])


def test_inspect_cli_json_and_exit_codes(tmp_path):
    good = Path(__file__).resolve().parents[1] / "datasets" / "logs" / "worn-excite.mcap"
    bad = tmp_path / "bad.csv"
    bad.write_text("t,theta\n0,0\n0.1,nan\n")
    res = runner.invoke(app, ["inspect", str(good), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    s = doc["logs"][0]
    assert s["samples"] == 36000 and s["segments"] == 1
    assert set(s["channels"]) == {"theta", "tau_u", "tau_m_alpha", "tau_m_beta", "phi_alpha",
                                  "phi_beta", "theta_d"}  # fmt: skip
    assert s["channels"]["tau_u"]["unit"] == "N m"
    assert s["uses"]["friction"]["ok"] and s["uses"]["backlash"]["ok"]
    assert not s["uses"]["static"]["ok"]
    # the excitation has 14 plateaus alternating in sign: reversals and dwells are seen
    assert s["direction_changes"] >= 10 and s["dwells"] >= 10
    res = runner.invoke(app, ["inspect", str(good), str(bad)])
    assert res.exit_code == 3
    assert f"skipped: {bad}: theta: NaN" in res.output
    res = runner.invoke(app, ["inspect", str(bad)])
    assert res.exit_code == 2
    res = runner.invoke(app, ["inspect", str(good), "--map", str(tmp_path / "none.yaml")])
    assert res.exit_code == 2 and "no such mapping file" in res.output


def test_inspect_says_why_a_log_cannot_serve(tmp_path):
    sig = _signals(1200)[["t", "theta", "tau_u"]]
    sig["theta"] = 0.0  # never moves
    log = tmp_path / "still.csv"
    write_run(Run(sig), log)
    s = summarize(read_run(log))
    assert not s["uses"]["friction"]["ok"]
    assert "tau_m_alpha" in s["uses"]["friction"]["why"]
    assert "hardly moves" in s["uses"]["friction"]["why"]
    assert "phi_alpha" in s["uses"]["backlash"]["why"]


@pytest.mark.parametrize("bad", ['"1.0"', "true", "null", "[1.0]"])
def test_json_non_numeric_values_are_refused_in_batches(tmp_path, bad):
    """The batched decoder must refuse what the per-message one refuses."""
    path = tmp_path / "j.mcap"
    with path.open("wb") as f:
        w = McapWriter(f)
        w.start()
        st = w.register_channel("/joint/state", "json", _json_schema(w, "S"))
        for k in range(1000):
            ns = round(k / RATE * 1e9)
            value = bad if k == 700 else repr(0.001 * k)
            w.add_message(st, ns, f'{{"theta": {value}}}'.encode(), ns)
        w.finish()
    with pytest.raises(LogError) as err:
        read_run(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: theta: non-numeric value") and "t=1.1666" in msg


def test_ros2_joint_order_change_mid_bag_is_decoded_right(tmp_path):
    """The fixed-layout fast path must not be fooled by a layout change."""
    sig = _signals(1000)
    path = tmp_path / "reorder.mcap"
    with path.open("wb") as f:
        w = Ros2Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState",
                               msg_definition("sensor_msgs/msg/JointState"))  # fmt: skip
        for k, row in sig.iterrows():
            ns = round(row.t * 1e9)
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}
            names = ["joint", "worm_alpha", "worm_beta"]
            pos = [row.theta, row.phi_alpha, row.phi_beta]
            eff = [0.0, row.tau_m_alpha, row.tau_m_beta]
            if k >= 500:  # another driver order after a restart
                names, pos, eff = names[::-1], pos[::-1], eff[::-1]
            w.write_message("/joint_states", js, {"header": hdr, "name": names, "position": pos,
                            "velocity": [], "effort": eff}, ns, ns)  # fmt: skip
        w.finish()
    run = read_run(path)
    for c in ("theta", "phi_alpha", "phi_beta", "tau_m_alpha", "tau_m_beta"):
        np.testing.assert_array_equal(run.data[c], sig[c])  # CDR float64: exact


def test_static_test_csv_without_link_encoder(tmp_path):
    """docs/data.md: theta is a motion-log channel; a static test (f_tip, d_tip, d_axial) may
    omit it, and inspect says what the log can serve."""
    import pandas as pd

    from calib.io import read_run
    from calib.io.summary import summarize

    p = tmp_path / "static.csv"
    n = 50
    pd.DataFrame({"t": np.arange(n) * 0.1, "f_tip": np.linspace(0, 20, n),
                  "d_tip": np.linspace(0, 7e-4, n), "d_axial": np.linspace(0, 4e-5, n)}
                 ).to_csv(p, index=False)  # fmt: skip
    run = read_run(p)
    assert "theta" not in run.data and run.data["f_tip"].iloc[-1] == 20.0
    uses = summarize(run)["uses"]
    assert uses["static"]["ok"], uses["static"]
    assert not uses["friction"]["ok"] and "theta" in uses["friction"]["why"]

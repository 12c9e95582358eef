"""Issue 15, items 4-8: rosbag2 folders and .db3 bags, time base, --map checks, rig check.

The .db3 bags are written with the ``rosbags`` library (SQLite 3 storage, as
``ros2 bag record`` before Jazzy leaves them), from the CDR messages of a ROS 2
MCAP file that this project writes, so every message's bytes are those a
recorder would have stored; the receive times get a jitter where a test needs it.
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from calib.cli.main import app
from calib.history import History
from calib.io import LogError, Run, TimingWarning, log_sha256, read_run, with_time, write_run
from calib.io._files import find_logs
from calib.io.mapping import load_mapping
from calib.jobs.recalibrate import recalibrate
from tests.conftest import DATASETS
from tests.test_io_ingest import _signals as ingest_signals

runner = CliRunner()
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


def _signals(n: int = 1200) -> pd.DataFrame:
    """test_io_ingest's signals from t = 1 s, on the whole-ns grid (exact as ROS 2 times)."""
    sig = ingest_signals(n)
    sig["t"] = np.rint((sig["t"] + 1.0) * 1e9) / 1e9
    return sig


def _db3_bag(
    folder: Path, run: Run, jitter_s: tuple[float, float] | None = None, seed: int = 3
) -> Path:
    """A rosbag2 folder with SQLite 3 storage holding ``run`` in docs/data.md's ROS 2 layout.

    The header stamps are the sample times; the receive times are the stamps plus
    a delay drawn uniformly from ``jitter_s`` (s), or equal to them.
    """
    tmp = folder.parent / f".{folder.name}.mcap"
    write_run(run, tmp, "ros2")
    rng = np.random.default_rng(seed)
    with tmp.open("rb") as f, Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic not in conns:
                conns[channel.topic] = w.add_connection(
                    channel.topic, schema.name, typestore=TYPESTORE
                )
            delay = 0 if jitter_s is None else int(rng.uniform(*jitter_s) * 1e9)
            w.write(conns[channel.topic], message.log_time + delay, message.data)
        for k, v in run.metadata.items():
            w.set_custom_data(k, v)
    tmp.unlink()
    return folder


def _mcap_bag(folder: Path, run: Run, parts: int = 2) -> Path:
    folder.mkdir(parents=True)
    names = []
    for k, chunk in enumerate(np.array_split(np.arange(len(run.data)), parts)):
        names.append(f"bag_{k}.mcap")
        part = Run(run.data.iloc[chunk].reset_index(drop=True), dict(run.metadata))
        write_run(part, folder / names[-1], "ros2")
    info = {"storage_identifier": "mcap", "relative_file_paths": names}
    (folder / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    return folder


def _no_traceback(res) -> None:
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output


def _one_error_line(res, named: Path | str, channel: str, reason: str) -> str:
    assert res.exit_code == 2, (res.exit_code, res.output)
    _no_traceback(res)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert f"{named}: {channel}: " in lines[0] and reason in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ item 6: .db3 bags


def test_db3_bag_folder_and_file_read_like_the_mcap(tmp_path):
    run = Run(_signals(), {"rig": "dual-worm", "joint": "j1"})
    bag = _db3_bag(tmp_path / "bag", run)
    db3 = next(bag.glob("*.db3"))
    for path in (bag, db3):
        back = read_run(path)
        assert back.channels == run.channels
        for c in run.channels:
            np.testing.assert_array_equal(back.data[c].to_numpy(), run.data[c].to_numpy(), c)
        assert back.sha256 == log_sha256(path)
    assert read_run(bag).metadata == run.metadata  # metadata.yaml custom_data
    assert read_run(db3).sha256 == hashlib.sha256(db3.read_bytes()).hexdigest()
    assert find_logs(tmp_path) == [bag]
    res = runner.invoke(app, ["inspect", str(bag), "--json"])
    assert res.exit_code == 0, res.output


def test_unreadable_db3_says_how_to_convert(tmp_path):
    bad = tmp_path / "broken.db3"
    bad.write_bytes(b"SQLite format 3\x00" + bytes(200))
    res = runner.invoke(app, ["inspect", str(bad)])
    line = _one_error_line(res, bad, "file", "cannot read the .db3 bag")
    assert "rosbags-convert" in line and "--dst-storage mcap" in line
    # a compressed bag (file mode) is not read either, and says the same
    bag = _db3_bag(tmp_path / "bag", Run(_signals(60)))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["compression_format"] = "zstd"
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(LogError, match=r"compressed rosbag2 bag.*rosbags-convert"):
        read_run(bag)


# ------------------------------------------------------------------ item 7: time base


def test_time_header_and_the_receive_time_jitter_warning(tmp_path):
    sig = _signals(1800)
    bag = _db3_bag(tmp_path / "bag", Run(sig), jitter_s=(0.2e-3, 1.2e-3))
    with pytest.warns(TimingWarning, match=r"receive-time jitter .*\(--time header\)"):
        received = read_run(bag)
    assert "receive times" in received.ingest["timing"]
    assert not np.array_equal(received.data["t"], sig["t"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimingWarning)  # header stamps: no warning
        stamped = read_run(bag, with_time(None, "header"))
        mapped = read_run(bag, load_mapping(_map(tmp_path, {"t": {"field": "header.stamp"}})))
    for run in (stamped, mapped):
        assert run.ingest["timing"].startswith("header stamps")
        np.testing.assert_array_equal(run.data["t"].to_numpy(), sig["t"].to_numpy())
        np.testing.assert_array_equal(run.data["theta"].to_numpy(), sig["theta"].to_numpy())
    # the CLI: --time header, and the warning as one line on stderr without it
    res = runner.invoke(app, ["inspect", str(bag)])
    assert res.exit_code == 0 and "warning: " in res.stderr and "Traceback" not in res.stderr
    res = runner.invoke(app, ["inspect", str(bag), "--time", "header"])
    assert res.exit_code == 0 and "warning" not in res.stderr, res.stderr
    # small jitter (below 10 % of the 1.67 ms period): no warning
    quiet = _db3_bag(tmp_path / "quiet", Run(sig), jitter_s=(0.1e-3, 0.2e-3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimingWarning)
        read_run(quiet)


def _map(tmp_path: Path, doc: dict) -> Path:
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_map_t_to_header_stamp_works_on_mcap_or_gives_one_line(tmp_path):
    log = tmp_path / "run.mcap"
    write_run(Run(_signals(600)), log, "ros2")
    for doc in ({"t": {"field": "header.stamp"}},
                {"t": {"topic": "/joint_states", "field": "header.stamp"}}):  # fmt: skip
        res = runner.invoke(app, ["inspect", str(log), "--map", str(_map(tmp_path, doc))])
        assert res.exit_code == 0, res.output
    m = _map(tmp_path, {"t": {"topic": "/joint_states", "field": "header.frame_id"}})
    _one_error_line(runner.invoke(app, ["inspect", str(log), "--map", str(m)]), m, "t",
                    "t can only be {field: header.stamp}")  # fmt: skip
    json_log = tmp_path / "json.mcap"
    write_run(Run(_signals(600)), json_log)
    _one_error_line(runner.invoke(app, ["inspect", str(json_log), "--time", "header"]),
                    json_log, "t", "no header stamps")  # fmt: skip


def test_map_joint_or_topic_the_bag_does_not_hold_is_an_error(tmp_path):
    run = Run(_signals(600), {"rig": "dual-worm"})
    for kind, path in (("mcap", tmp_path / "run.mcap"), ("db3", tmp_path / "bag")):
        if kind == "mcap":
            write_run(run, path, "ros2")
        else:
            _db3_bag(path, run)
        typo = _map(tmp_path, {"phi_beta": {"topic": "/joint_states", "joint": "worm_betta",
                                            "field": "position"}})  # fmt: skip
        res = runner.invoke(app, ["inspect", str(path), "--map", str(typo)])
        why = "no joint named 'worm_betta' on /joint_states"
        named = path if kind == "mcap" else next(path.glob("*.db3"))  # the bag's file
        line = _one_error_line(res, named, "phi_beta", why)
        assert "worm_beta" in line  # the names the bag holds
        topic = _map(tmp_path, {"tau_u": {"topic": "/handle/wrenchh", "field": "wrench.torque.z"}})
        _one_error_line(runner.invoke(app, ["inspect", str(path), "--map", str(topic)]),
                        named, "tau_u", "no messages on /handle/wrenchh")  # fmt: skip


# ------------------------------------------------------------------ item 8: rig check


@pytest.mark.parametrize("drop", ["tau_m_beta", "phi_beta"])
def test_dual_worm_log_without_a_beta_channel_is_bad_input(tmp_path, drop):
    log = tmp_path / "run.csv"
    write_run(Run(_signals(600).drop(columns=[drop]), {"rig": "dual-worm"}), log)
    params = tmp_path / "p.yaml"
    params.write_bytes((DATASETS / "params" / "paper-table1.yaml").read_bytes())
    res = runner.invoke(app, ["calibrate", str(log), "--out", str(tmp_path / "o.yaml"),
                              "--params", str(params), "--quiet"])  # fmt: skip
    line = _one_error_line(res, log, drop, "rig: dual-worm")
    assert line.startswith("error: ")
    assert not (tmp_path / "o.yaml").exists()
    # a single-worm rig's log, or one without any worm encoder, is fine
    read_run(_write(tmp_path / "single.csv", _signals(600).drop(columns=[drop]), "single-worm"))
    read_run(_write(tmp_path / "noenc.csv", _signals(600).drop(columns=["phi_alpha", "phi_beta"]),
                    "dual-worm"))  # fmt: skip


def _write(path: Path, data: pd.DataFrame, rig: str) -> Path:
    write_run(Run(data, {"rig": rig}), path)
    return path


# ------------------------------------------------------------------ items 4/5: folders


def test_one_sha256_for_a_folder(tmp_path):
    bag = _mcap_bag(tmp_path / "bag", Run(_signals(1200)))
    run = read_run(bag)
    expected = hashlib.sha256(
        b"".join(hashlib.sha256((bag / n).read_bytes()).digest() for n in ("bag_0.mcap",
                                                                           "bag_1.mcap"))
    ).hexdigest()  # fmt: skip
    assert run.sha256 == log_sha256(bag) == expected
    import calib.jobs.calibrate as jc
    import calib.jobs.recalibrate as jr

    assert not hasattr(jc, "_sha256") and not hasattr(jr, "file_sha256")


def _excite_bag(tmp_path: Path, seconds: float = 20.0) -> Path:
    src = read_run(DATASETS / "logs" / "worn-excite.mcap")
    keep = src.data["t"] < src.data["t"].iloc[0] + seconds
    return _mcap_bag(tmp_path / "logs" / "bag", Run(src.data[keep].reset_index(drop=True),
                                                    src.metadata), parts=2)  # fmt: skip


def test_calibrate_on_a_bag_folder_writes_its_file(tmp_path):
    bag = _excite_bag(tmp_path)
    params = tmp_path / "p.yaml"
    params.write_bytes((DATASETS / "params" / "paper-table1.yaml").read_bytes())
    out = tmp_path / "out.yaml"
    res = runner.invoke(app, ["calibrate", str(bag), "--out", str(out), "--params", str(params),
                              "--draws", "1", "--quiet", "--force"])  # fmt: skip
    _no_traceback(res)
    assert "cannot write" not in res.output, res.output
    assert res.exit_code in (0, 1), res.output  # 1: validation failed, written with --force
    cal = yaml.safe_load(out.read_text())["dual_worm_joint"]["ros__parameters"]["calibration"]
    assert cal["logs"] == [str(bag)] and cal["logs_sha256"] == [read_run(bag).sha256]


def test_recalibrate_on_a_folder_holding_a_bag(tmp_path):
    bag = _excite_bag(tmp_path)
    params = tmp_path / "p.yaml"
    params.write_bytes((DATASETS / "params" / "paper-table1.yaml").read_bytes())
    db = tmp_path / "h.sqlite"
    r = recalibrate(tmp_path / "logs", params, db, draws=1)
    assert r.decision in ("updated", "no_change", "validation_failed"), r.reason
    assert r.new_logs == [str(bag)]
    with History(db) as h:
        assert [g["sha256"] for g in h.logs()] == [read_run(bag).sha256]
    again = recalibrate(tmp_path / "logs", params, db, draws=1)
    assert again.decision == "nothing_to_do", again.reason

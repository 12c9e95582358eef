"""Round trips through every log format, and the LogError cases of calib.io."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from calib.io import LogError, Run, read_run, write_run
from calib.io.csv_log import read_csv, write_csv
from calib.io.mcap_json import read_mcap_json, write_mcap_json
from calib.io.mcap_ros2 import SEPARATOR, read_mcap_ros2, write_mcap_ros2

FS = 600.0  # Hz
N = 400  # samples
DUAL = ["theta", "tau_u", "tau_m_alpha", "tau_m_beta", "phi_alpha", "phi_beta", "theta_d"]
SINGLE = ["theta", "tau_u", "tau_m_alpha", "phi_alpha", "theta_d"]
METADATA = {
    "truth.mu_s_alpha": "0.12",
    "truth.mu_d_beta": "0.14",
    "rig": "dual-worm",
    "joint": "j1",
}


def ns_grid_times(n: int, fs: float = FS, t0: float = 0.25) -> np.ndarray:
    """Sample times (s) on the whole-nanosecond grid MCAP log times can hold exactly."""
    return np.rint((t0 + np.arange(n) / fs) * 1e9) / 1e9


def make_run(channels: list[str] = DUAL, seed: int = 7, n: int = N) -> Run:
    """A random run, 600 Hz, with ``channels`` besides ``t`` (canonical order)."""
    rng = np.random.default_rng(seed)
    data = {"t": ns_grid_times(n)}
    for name in channels:
        # 12 decades of magnitude, within calib.io.limits' plausible ranges (a read refuses more)
        data[name] = rng.normal(scale=0.5, size=n) * 10.0 ** rng.integers(-10, 2, size=n)
    metadata = dict(METADATA)
    if "tau_m_beta" not in channels:  # a dual-worm log without beta is bad input (issue 15)
        metadata["rig"] = "single-worm"
    return Run(data=pd.DataFrame(data), metadata=metadata)


def bits(a: pd.Series | np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns, so that equality means float64-exact (and -0.0 != 0.0)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.int64)


Writer_ = Callable[[Run, Path], None]

FORMATS: dict[str, tuple[str, Writer_]] = {
    "csv": ("run.csv", write_csv),
    "csv.gz": ("run.csv.gz", write_csv),
    "csv-dispatch": ("run.csv", lambda r, p: write_run(r, p)),
    "json-zstd-chunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "zstd", True)),
    "json-lz4-chunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "lz4", True)),
    "json-none-chunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "none", True)),
    "json-zstd-unchunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "zstd", False)),
    "json-lz4-unchunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "lz4", False)),
    "json-none-unchunked": ("run.mcap", lambda r, p: write_mcap_json(r, p, "none", False)),
    "json-dispatch": ("run.mcap", lambda r, p: write_run(r, p)),
    "ros2-zstd": ("run.mcap", lambda r, p: write_mcap_ros2(r, p, "zstd")),
    "ros2-lz4": ("run.mcap", lambda r, p: write_mcap_ros2(r, p, "lz4")),
    "ros2-none": ("run.mcap", lambda r, p: write_mcap_ros2(r, p, "none")),
    "ros2-dispatch": ("run.mcap", lambda r, p: write_run(r, p, format="ros2")),
}


def assert_same_run(back: Run, run: Run, path: Path) -> None:
    assert back.channels == run.channels
    for name in run.channels:
        assert back.data[name].dtype == np.float64, name
        # Exact, bit for bit: CSV and JSON store Python's repr (the shortest text that
        # parses back to the same float64), CDR stores the raw IEEE-754 bytes, and t is
        # on the whole-ns grid, so round(t*1e9)/1e9 gives the very same float64.
        np.testing.assert_array_equal(bits(back.data[name]), bits(run.data[name]), err_msg=name)
    assert back.metadata == run.metadata
    assert back.source == path
    assert back.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("fmt", list(FORMATS))
@pytest.mark.parametrize("channels", [DUAL, SINGLE], ids=["dual", "single-worm"])
def test_roundtrip(tmp_path: Path, fmt: str, channels: list[str]) -> None:
    name, write = FORMATS[fmt]
    run = make_run(channels)
    path = tmp_path / name
    write(run, path)
    assert_same_run(read_run(path), run, path)


@pytest.mark.parametrize(
    ("compression", "chunked", "stored"),
    [
        ("zstd", True, "zstd"),
        ("lz4", True, "lz4"),
        ("none", True, ""),
        ("zstd", False, None),
    ],
)
def test_mcap_json_chunking_and_compression(
    tmp_path: Path, compression: str, chunked: bool, stored: str | None
) -> None:
    path = tmp_path / "run.mcap"
    write_mcap_json(make_run(), path, compression, chunked)  # type: ignore[arg-type]
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    found = {c.compression for c in summary.chunk_indexes}
    assert found == ({stored} if chunked else set())


def test_mcap_json_layout(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    run = make_run()
    write_mcap_json(run, path)
    keys: dict[str, set[str]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        count = 0
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json"
            assert schema is not None and schema.encoding == "jsonschema"
            assert message.log_time == message.publish_time
            keys.setdefault(channel.topic, set()).update(json.loads(message.data))
            count += 1
        records = [m for m in reader.iter_metadata() if m.name == "calib"]
    assert keys == {
        "/joint/state": {"theta", "phi_alpha", "phi_beta", "theta_d"},
        "/joint/torque": {"tau_m_alpha", "tau_m_beta"},
        "/joint/user": {"tau_u"},
    }
    assert count == 3 * N
    assert len(records) == 1 and records[0].metadata == METADATA


def _ros2_messages(path: Path) -> dict[str, list[tuple[object, int, str]]]:
    out: dict[str, list[tuple[object, int, str]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema is not None
            assert schema.encoding == "ros2msg"
            assert message.log_time == message.publish_time
            stamp = decoded.header.stamp
            assert stamp.sec * 1_000_000_000 + stamp.nanosec == message.log_time
            out.setdefault(channel.topic, []).append((decoded, message.log_time, schema.name))
    return out


def test_mcap_ros2_layout(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    run = make_run()
    write_mcap_ros2(run, path)
    msgs = _ros2_messages(path)
    assert set(msgs) == {"/joint_states", "/handle/wrench", "/joint_demand"}
    state, log_time, type_name = msgs["/joint_states"][5]
    assert type_name == "sensor_msgs/msg/JointState"
    assert log_time == round(run.data["t"][5] * 1e9)
    assert list(state.name) == ["joint", "worm_alpha", "worm_beta"]
    row = run.data.iloc[5]
    assert list(state.position) == [row["theta"], row["phi_alpha"], row["phi_beta"]]
    assert list(state.effort) == [0.0, row["tau_m_alpha"], row["tau_m_beta"]]
    wrench, _, wrench_type = msgs["/handle/wrench"][5]
    assert wrench_type == "geometry_msgs/msg/WrenchStamped"
    assert wrench.wrench.torque.z == row["tau_u"]
    demand = msgs["/joint_demand"][5][0]
    assert list(demand.name) == ["joint"] and list(demand.position) == [row["theta_d"]]


def test_mcap_ros2_single_worm_names(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_mcap_ros2(make_run(SINGLE), path)
    state = _ros2_messages(path)["/joint_states"][0][0]
    assert list(state.name) == ["joint", "worm_alpha"]


def test_mcap_ros2_schema_text(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_mcap_ros2(make_run(), path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    texts = {s.name: s.data.decode() for s in summary.schemas.values()}
    assert set(texts) == {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"}
    sep = f"\n{SEPARATOR}\n"
    assert len(SEPARATOR) == 80 and set(SEPARATOR) == {"="}
    js = texts["sensor_msgs/msg/JointState"]
    assert js.count(sep) == 2
    assert f"{sep}MSG: std_msgs/Header\n" in js
    assert f"{sep}MSG: builtin_interfaces/Time\n" in js
    assert "std_msgs/Header header\n" in js and "float64[] effort\n" in js
    ws = texts["geometry_msgs/msg/WrenchStamped"]
    for dep in [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Wrench",
        "geometry_msgs/Vector3",
    ]:
        assert f"{sep}MSG: {dep}\n" in ws


def test_mcap_ros2_worm_without_angle_reads_back_without_phi(tmp_path: Path) -> None:
    # JointState has one name list: a worm with torque but no angle gets position NaN,
    # which the reader must treat as "channel absent", not as bad data.
    path = tmp_path / "run.mcap"
    run = make_run(["theta", "tau_u", "tau_m_alpha", "tau_m_beta"])
    write_mcap_ros2(run, path)
    state = _ros2_messages(path)["/joint_states"][0][0]
    assert np.isnan(state.position[1]) and np.isnan(state.position[2])
    assert_same_run(read_mcap_ros2(path), run, path)


def test_mcap_time_off_the_ns_grid_rounds_to_nearest_ns(tmp_path: Path) -> None:
    run = make_run()
    run.data["t"] = 0.25 + np.arange(N) / FS  # k/600 s is not a whole number of ns
    for path, write in [
        (tmp_path / "j.mcap", write_mcap_json),
        (tmp_path / "r.mcap", write_mcap_ros2),
    ]:
        write(run, path)
        t = read_run(path).data["t"].to_numpy()
        err = np.abs(t - run.data["t"].to_numpy())
        assert err.max() <= 0.5e-9 + 1e-15  # half a ns, plus float64 rounding at t < 1 s
        assert err.max() > 0  # the rounding really happened: this is the ns quantisation


def test_csv_extreme_floats_exact(tmp_path: Path) -> None:
    run = make_run(["theta"], n=6)
    extreme = [5e-324, -1.7976931348623157e308, -0.0, 1e-300, 0.1, 2.0**-1074 * 3]
    run.data["theta"] = extreme
    for path in [tmp_path / "x.csv", tmp_path / "x.csv.gz", tmp_path / "x.mcap"]:
        write_run(run, path)
        # the format's own reader: read_run refuses the 1.8e308 (issue 16, L10: a theta
        # outside its plausible range), and that is the only thing it refuses here
        read = read_csv if path.suffix != ".mcap" else read_mcap_json
        back = read(path).data["theta"]
        # bit patterns, so that -0.0 and subnormals count
        np.testing.assert_array_equal(bits(back), bits(extreme), err_msg=path.name)
        with pytest.raises(LogError, match=r"theta: value -1\.7976931348623157e\+308 at"):
            read_run(path)


def test_csv_text_layout(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    write_csv(make_run(SINGLE, n=3), path)
    lines = path.read_text().splitlines()
    assert lines[:4] == [f"# {k}: {v}" for k, v in {**METADATA, "rig": "single-worm"}.items()]
    assert lines[4] == "t," + ",".join(SINGLE)
    assert len(lines) == 4 + 1 + 3


def test_csv_gz_is_reproducible(tmp_path: Path) -> None:
    run = make_run()
    write_csv(run, tmp_path / "a.csv.gz")
    write_csv(run, tmp_path / "b.csv.gz")
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "b.csv.gz").read_bytes()
    assert (tmp_path / "a.csv.gz").read_bytes()[:2] == b"\x1f\x8b"  # really gzip


def test_csv_ignores_unknown_columns_and_comments(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text("# a note without a colon\n# rig: x\nt,theta,extra\n0,1,a\n1,2,b\n")
    back = read_csv(path)
    assert back.channels == ["t", "theta"]
    assert back.metadata == {"rig": "x"}


def _json_mcap(
    path: Path,
    topics: dict[str, list[tuple[int, bytes]]],
    schema_encoding: str = "jsonschema",
    message_encoding: str = "json",
) -> None:
    """Write an MCAP by hand: topic -> [(log_time_ns, payload)]."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", schema_encoding, b"{}")
        for topic, msgs in topics.items():
            cid = w.register_channel(topic, message_encoding, sid)
            for ns, payload in msgs:
                w.add_message(cid, log_time=ns, data=payload, publish_time=ns)
        w.finish()


def _js(**kw: object) -> bytes:
    return json.dumps(kw).encode()


def test_mcap_json_other_rates_are_interpolated(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    state = [(k * 1_000_000, _js(theta=float(k))) for k in range(10)]
    # torque at half-sample offsets, values 10*k: interpolating at the theta times gives
    # 10*k - 5 inside; the theta sample before the torque's first one is dropped
    # (nothing is extrapolated).
    torque = [(k * 1_000_000 + 500_000, _js(tau_m_alpha=10.0 * k)) for k in range(10)]
    _json_mcap(path, {"/joint/state": state, "/joint/torque": torque})
    back = read_run(path)
    assert back.channels == ["t", "theta", "tau_m_alpha"]
    expected = 10.0 * np.arange(1, 10) - 5.0
    np.testing.assert_allclose(back.data["tau_m_alpha"], expected, rtol=0, atol=1e-12)
    assert back.data["t"].iloc[0] == 1e-3
    assert "1 theta samples" in back.ingest["trimmed"]
    assert "tau_m_alpha (/joint/torque" in back.ingest["alignment"]


# ---------------------------------------------------------------- LogError cases


def assert_log_error(err: pytest.ExceptionInfo[LogError], path: Path, channel: str, what: str):
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {channel}: "), msg
    assert what in msg, msg
    assert isinstance(err.value, ValueError)


def test_error_missing_file(tmp_path: Path) -> None:
    for name in ["nope.csv", "nope.csv.gz", "nope.mcap"]:
        path = tmp_path / name
        with pytest.raises(LogError) as err:
            read_run(path)
        assert_log_error(err, path, "file", "no such file")


def test_error_unknown_extension(tmp_path: Path) -> None:
    path = tmp_path / "run.txt"
    path.write_text("t,theta\n0,1\n")
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "file", "unknown extension")
    with pytest.raises(LogError) as err:
        write_run(make_run(), path)
    assert_log_error(err, path, "file", "unknown extension")


def test_error_unknown_format(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(LogError) as err:
        write_run(make_run(), path, format="protobuf")
    assert_log_error(err, path, "file", "unknown MCAP format")


@pytest.mark.parametrize("missing", ["t", "theta"])
def test_error_missing_channel_csv(tmp_path: Path, missing: str) -> None:
    path = tmp_path / "run.csv"
    cols = [c for c in ["t", "theta", "tau_u"] if c != missing]
    path.write_text(",".join(cols) + "\n" + ",".join("1" for _ in cols) + "\n")
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, missing, "missing channel")


def test_error_missing_channel_on_write(tmp_path: Path) -> None:
    run = make_run()
    run.data = run.data.drop(columns=["theta"])
    for name in ["run.csv", "run.mcap"]:
        path = tmp_path / name
        with pytest.raises(LogError) as err:
            write_run(run, path)
        assert_log_error(err, path, "theta", "missing channel")
        assert not path.exists()  # nothing written from a bad run


def test_error_missing_theta_mcap_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _json_mcap(path, {"/joint/user": [(1, _js(tau_u=0.1)), (2, _js(tau_u=0.2))]})
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "theta", "missing channel")


def test_error_missing_theta_mcap_ros2(tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    from calib.io.mcap_ros2 import JOINT_STATE_TYPE, msg_definition

    path = tmp_path / "run.mcap"
    with path.open("wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef(JOINT_STATE_TYPE, msg_definition(JOINT_STATE_TYPE))
        msg = {"header": {"stamp": {"sec": 0, "nanosec": 5}}, "name": ["elbow"], "position": [1.0]}
        w.write_message("/joint_states", schema, msg, log_time=5)
        w.finish()
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "theta", "no joint named 'joint' on /joint_states")


def test_error_metadata_not_writable_as_csv(tmp_path: Path) -> None:
    run = make_run()
    run.metadata["bad: key"] = "1"
    path = tmp_path / "run.csv"
    with pytest.raises(LogError) as err:
        write_run(run, path)
    assert_log_error(err, path, "metadata", "'bad: key'")


def test_error_non_numeric_csv(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text("t,theta,tau_u\n0,1,2\n1,2,abc\n")
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "tau_u", "non-numeric value 'abc' in data row 2")


def test_error_non_numeric_mcap_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _json_mcap(path, {"/joint/state": [(1, _js(theta=0.0)), (2, _js(theta="high"))]})
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "theta", "non-numeric value 'high' on /joint/state")


@pytest.mark.parametrize(
    ("times", "what"),
    [("0,2,1", "not strictly increasing"), ("0,1,1", "duplicate timestamp")],
)
def test_error_time_not_increasing_csv(tmp_path: Path, times: str, what: str) -> None:
    path = tmp_path / "run.csv.gz"
    run = make_run(["theta"], n=3)
    run.data["t"] = [float(x) for x in times.split(",")]
    import gzip

    path.write_bytes(gzip.compress(run.data.to_csv(index=False).encode()))
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "t", what)


def test_error_time_not_increasing_on_write(tmp_path: Path) -> None:
    run = make_run()
    run.data.loc[10, "t"] = run.data.loc[9, "t"]
    path = tmp_path / "run.mcap"
    with pytest.raises(LogError) as err:
        write_run(run, path)
    assert_log_error(err, path, "t", "duplicate timestamp")


def test_error_duplicate_log_time_mcap(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    state = [(1000, _js(theta=0.0)), (2000, _js(theta=1.0)), (2000, _js(theta=2.0))]
    _json_mcap(path, {"/joint/state": state})
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "/joint/state", "duplicate timestamp")


@pytest.mark.parametrize(("value", "what"), [("nan", "NaN"), ("inf", "infinite"), ("", "NaN")])
def test_error_nan_inf_csv(tmp_path: Path, value: str, what: str) -> None:
    path = tmp_path / "run.csv"
    path.write_text(f"t,theta,tau_u\n0,1,2\n1,2,{value}\n")
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "tau_u", what)
    assert "t=1.0 s" in str(err.value)


def test_error_nan_mcap_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    state = [(1000, b'{"theta": 0.0}'), (2000, b'{"theta": 0.1, "phi_alpha": NaN}')]
    _json_mcap(path, {"/joint/state": state})
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "phi_alpha", "NaN value on /joint/state")


def test_error_nan_on_write(tmp_path: Path) -> None:
    run = make_run()
    run.data.loc[3, "tau_u"] = np.inf
    for name, fmt in [("run.csv", None), ("run.mcap", "json"), ("r2.mcap", "ros2")]:
        path = tmp_path / name
        with pytest.raises(LogError) as err:
            write_run(run, path, format=fmt)
        assert_log_error(err, path, "tau_u", "infinite value")


def test_error_unknown_mcap_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _json_mcap(
        path,
        {"/joint/state": [(1, b"\x08\x01")]},
        schema_encoding="protobuf",
        message_encoding="protobuf",
    )
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "file", "unknown MCAP schema")
    assert "protobuf/protobuf" in str(err.value)


def test_error_unexpected_ros2_type_on_topic(tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    path = tmp_path / "run.mcap"
    with path.open("wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("std_msgs/msg/Float64", "float64 data\n")
        w.write_message("/joint_states", schema, {"data": 1.0}, log_time=1)
        w.finish()
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "/joint_states", "unknown schema std_msgs/msg/Float64")


@pytest.mark.parametrize("fmt", ["json", "ros2"])
@pytest.mark.parametrize("damage", ["truncate", "overwrite", "not-mcap"])
def test_error_corrupt_mcap(tmp_path: Path, fmt: str, damage: str) -> None:
    path = tmp_path / "run.mcap"
    write_run(make_run(), path, format=fmt)
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "overwrite":
        mid = len(raw) // 2
        raw[mid : mid + 64] = bytes(range(64))
    else:
        raw = bytearray(b"t,theta\n0,1\n")
    path.write_bytes(bytes(raw))
    with pytest.raises(LogError) as err:
        read_run(path)
    what = {"truncate": "truncated MCAP: cut in the middle of a record",
            "overwrite": "corrupt MCAP", "not-mcap": "not an MCAP file"}[damage]  # fmt: skip
    assert_log_error(err, path, "file", what)


def test_error_corrupt_csv_gz(tmp_path: Path) -> None:
    path = tmp_path / "run.csv.gz"
    write_csv(make_run(), path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(LogError) as err:
        read_run(path)
    assert_log_error(err, path, "file", "unreadable CSV")


def test_error_static_channel_in_ros2(tmp_path: Path) -> None:
    run = make_run(["theta", "f_tip"])
    path = tmp_path / "run.mcap"
    with pytest.raises(LogError) as err:
        write_run(run, path, format="ros2")
    assert_log_error(err, path, "f_tip", "no ROS 2 topic")
    write_run(run, path)  # the JSON layout carries it
    assert read_run(path).channels == ["t", "theta", "f_tip"]


def test_error_negative_time_mcap(tmp_path: Path) -> None:
    run = make_run()
    run.data["t"] -= 1.0
    path = tmp_path / "run.mcap"
    with pytest.raises(LogError) as err:
        write_run(run, path)
    assert_log_error(err, path, "t", "negative time")
    write_run(run, tmp_path / "run.csv")  # CSV has no such limit
    assert read_run(tmp_path / "run.csv").data["t"].iloc[0] < 0

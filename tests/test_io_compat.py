"""MCAP files from independent writers: the mcap library's own writers, not calib's.

JSON layout files come from ``mcap.writer.Writer``, ROS 2 files from
``mcap_ros2.writer.Writer`` (with message definitions written out here, not
taken from calib), some re-written record by record through ``mcap.writer.Writer``
to get the layouts ``mcap_ros2`` cannot produce (unchunked, no summary). Each
layout is covered chunked (zstd, lz4, none) and unchunked, finished with a
summary, finished without one, and cut off before its ``DataEnd`` record (what
a recorder that dies leaves: no summary, no footer, no trailing magic).

Everything is tested through :func:`calib.io._mcap_iter.iter_messages`, and
through :func:`calib.io.read_run` where today's readers can read the file. Tests
named ``test_read_run_after_switch_*`` need the readers switched to
``iter_messages``; until then they are expected to fail (``xfail``, strict, so
that one that passes early is noticed), and once ``calib/io/mcap_json.py`` and
``calib/io/mcap_ros2.py`` use ``_mcap_iter`` they run as ordinary tests:

    pytest tests/test_io_compat.py -k after_switch
"""

from __future__ import annotations

import io
import itertools
import json
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

import calib.io.mcap_json
import calib.io.mcap_ros2
from calib.io import LogError, read_run
from calib.io._mcap_iter import iter_messages, read_channels_tolerant, read_metadata_tolerant

MAGIC = b"\x89MCAP0\r\n"
FS = 600.0  # Hz, /joint/state and /joint_states
N = 240  # samples on the theta topic (0.4 s)
T0_NS = 1_000_000_000  # first sample at t = 1 s
METADATA_NAME = "calib"  # docs/logs.md: "... an MCAP metadata record named calib"
METADATA = {"rig": "dual-worm", "joint": "j1", "lever_m": "0.4"}
CHUNK_SIZE = 2048  # bytes, so that every file has many chunks

# the summary flags that leave the summary section empty: Footer.summary_start = 0
NO_SUMMARY = {
    "repeat_schemas": False,
    "repeat_channels": False,
    "use_statistics": False,
    "use_summary_offsets": False,
    "index_types": IndexType.NONE,
}
COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

OP_CHUNK, OP_MESSAGE, OP_DATA_END, OP_FOOTER = 0x06, 0x05, 0x0F, 0x02
DATA_END_SIZE = 1 + 8 + 4  # opcode, length, data_section_crc


def _switched() -> bool:
    """Whether both MCAP readers read through calib.io._mcap_iter yet."""
    modules = (calib.io.mcap_json, calib.io.mcap_ros2)
    return all("_mcap_iter" in Path(m.__file__).read_text() for m in modules)


after_switch = pytest.mark.xfail(
    not _switched(),
    reason="needs calib.io.mcap_json / mcap_ros2 switched to calib.io._mcap_iter",
    strict=True,
)


# --------------------------------------------------------------------------------------
# Logs: per topic, log times (ns) and values; the analytic signals behind them
# --------------------------------------------------------------------------------------

W_THETA, W_TORQUE, W_USER = 2 * np.pi * 0.5, 2 * np.pi * 3.0, 2 * np.pi * 2.0  # rad/s
A_USER = 1.5  # N m


def theta_of(t: np.ndarray) -> np.ndarray:
    return 0.4 * np.sin(W_THETA * t) + 0.1


def tau_alpha_of(t: np.ndarray) -> np.ndarray:
    return 0.15 + 0.05 * np.sin(W_TORQUE * t)


def tau_beta_of(t: np.ndarray) -> np.ndarray:
    return -0.15 + 0.05 * np.cos(W_TORQUE * t)


def tau_u_of(t: np.ndarray) -> np.ndarray:
    return A_USER * np.sin(W_USER * t + 0.3)


def sample_ns(n: int, rate: float, offset_s: float = 0.0) -> np.ndarray:
    return T0_NS + np.rint((offset_s + np.arange(n) / rate) * 1e9).astype(np.int64)


@dataclass
class Topic:
    ns: np.ndarray  # int64 log times
    values: dict[str, np.ndarray]  # channel -> float64 samples


@dataclass
class Log:
    topics: dict[str, Topic]
    metadata: dict[str, str] = field(default_factory=lambda: dict(METADATA))

    def messages(self) -> list[tuple[int, str, int]]:
        """(log time, topic, sample index) in writing order: by time, then topic order."""
        order = {topic: i for i, topic in enumerate(self.topics)}
        out = [
            (int(ns), topic, k) for topic, tp in self.topics.items() for k, ns in enumerate(tp.ns)
        ]
        return sorted(out, key=lambda m: (m[0], order[m[1]]))


def json_log(
    seed: int = 1,
    n: int = N,
    user_rate: float = FS,
    user_offset: float = 0.0,
    torque_rate: float = FS,
    torque_offset: float = 0.0,
    noise: float = 1e-3,
) -> Log:
    """docs/data.md's JSON layout: /joint/state, /joint/torque, /joint/user; signal + noise."""
    rng = np.random.default_rng(seed)
    span = (n - 1) / FS

    def topic(rate: float, offset: float, fns: dict) -> Topic:
        m = int(np.floor((span - offset) * rate)) + 1 if rate != FS or offset else n
        ns = sample_ns(m, rate, offset)
        t = ns / 1e9
        return Topic(ns, {k: fn(t) + rng.normal(0, noise, m) for k, fn in fns.items()})

    state = topic(
        FS,
        0.0,
        {
            "theta": theta_of,
            "phi_alpha": lambda t: 40 * theta_of(t) + 0.01,
            "phi_beta": lambda t: 40 * theta_of(t) - 0.02,
            "theta_d": lambda t: theta_of(t + 0.005),
        },
    )
    torque = topic(
        torque_rate, torque_offset, {"tau_m_alpha": tau_alpha_of, "tau_m_beta": tau_beta_of}
    )
    user = topic(user_rate, user_offset, {"tau_u": tau_u_of})
    return Log({"/joint/state": state, "/joint/torque": torque, "/joint/user": user})


def json_schema(topic: str, keys: list[str]) -> bytes:
    return json.dumps(
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": topic,
            "type": "object",
            "properties": {k: {"type": "number"} for k in keys},
            "required": keys,
        }
    ).encode()


@dataclass
class Written:
    data: bytes  # the finished file
    snapshots: list[tuple[int, bytes]]  # (messages written, file bytes) after Writer.flush()


def write_json(
    log: Log,
    *,
    chunked: bool = True,
    compression: str = "zstd",
    summary: bool = True,
    chunk_size: int = CHUNK_SIZE,
    data_crcs: bool = False,
    flush_after: tuple[int, ...] = (),
    order: list[tuple[int, str, int]] | None = None,
) -> Written:
    """Write ``log`` with mcap's Writer; snapshot the bytes after ``flush_after`` messages."""
    buf = io.BytesIO()
    writer = Writer(
        buf,
        chunk_size=chunk_size,
        compression=COMPRESSION[compression],
        use_chunking=chunked,
        enable_data_crcs=data_crcs,
        **({} if summary else NO_SUMMARY),
    )
    writer.start(profile="", library="test_io_compat")
    writer.add_metadata(METADATA_NAME, log.metadata)
    ids = {}
    for topic, tp in log.topics.items():
        keys = list(tp.values)
        schema = writer.register_schema(
            f"test{topic.replace('/', '.')}", "jsonschema", json_schema(topic, keys)
        )
        ids[topic] = writer.register_channel(topic, "json", schema)
    snapshots = []
    for i, (ns, topic, k) in enumerate(order or log.messages()):
        tp = log.topics[topic]
        payload = json.dumps({key: float(v[k]) for key, v in tp.values.items()}).encode()
        writer.add_message(ids[topic], log_time=ns, data=payload, publish_time=ns, sequence=k)
        if i + 1 in flush_after:
            writer.flush()
            snapshots.append((i + 1, buf.getvalue()))
    writer.finish()
    return Written(buf.getvalue(), snapshots)


# --------------------------------------------------------------------------------------
# ROS 2 layout: mcap_ros2's writer, message definitions as rosbag2 stores them
# --------------------------------------------------------------------------------------

SEP = "=" * 80
HEADER_DEFS = f"""{SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
JOINT_STATE_DEF = f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{HEADER_DEFS}"""
WRENCH_STAMPED_DEF = f"""std_msgs/Header header
geometry_msgs/Wrench wrench
{HEADER_DEFS}{SEP}
MSG: geometry_msgs/Wrench
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
{SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
NAMES = ["joint", "worm_alpha", "worm_beta"]


def ros2_log(seed: int = 2, n: int = N, user_rate: float = FS, user_offset: float = 0.0) -> Log:
    """/joint_states (theta, phi, motor torques) and /handle/wrench (tau_u)."""
    log = json_log(seed, n, user_rate=user_rate, user_offset=user_offset)
    state, torque, user = (log.topics[k] for k in ("/joint/state", "/joint/torque", "/joint/user"))
    values = {k: state.values[k] for k in ("theta", "phi_alpha", "phi_beta")}
    values.update(torque.values)
    return Log({"/joint_states": Topic(state.ns, values), "/handle/wrench": user})


def _header(ns: int) -> dict:
    return {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}


def write_ros2(log: Log, *, compression: str = "zstd") -> bytes:
    """Write ``log`` with mcap_ros2's Writer (always chunked, with a summary)."""
    buf = io.BytesIO()
    writer = Ros2Writer(buf, chunk_size=CHUNK_SIZE, compression=COMPRESSION[compression])
    writer.add_metadata(METADATA_NAME, log.metadata)
    js = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
    ws = writer.register_msgdef("geometry_msgs/msg/WrenchStamped", WRENCH_STAMPED_DEF)
    for ns, topic, k in log.messages():
        v = {key: float(a[k]) for key, a in log.topics[topic].values.items()}
        if topic == "/joint_states":
            msg = {
                "header": _header(ns),
                "name": NAMES,
                "position": [v["theta"], v["phi_alpha"], v["phi_beta"]],
                "velocity": [],
                "effort": [0.0, v["tau_m_alpha"], v["tau_m_beta"]],
            }
            writer.write_message(topic, js, msg, ns, ns, k)
        else:
            zero = {"x": 0.0, "y": 0.0, "z": 0.0}
            wrench = {"force": zero, "torque": {"x": 0.0, "y": 0.0, "z": v["tau_u"]}}
            writer.write_message(topic, ws, {"header": _header(ns), "wrench": wrench}, ns, ns, k)
    writer.finish()
    return buf.getvalue()


def rewrite(data: bytes, **writer_options: object) -> bytes:
    """Copy every record of an MCAP file into a new one made by mcap's Writer(**options)."""
    out = io.BytesIO()
    writer = Writer(out, **writer_options)
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    for record in StreamReader(io.BytesIO(data)).records:
        kind = type(record).__name__
        if kind == "Header":
            writer.start(profile=record.profile, library=record.library)
        elif kind == "Schema":
            schema_ids[record.id] = writer.register_schema(
                record.name, record.encoding, record.data
            )
        elif kind == "Channel":
            channel_ids[record.id] = writer.register_channel(
                record.topic, record.message_encoding, schema_ids[record.schema_id], record.metadata
            )
        elif kind == "Message":
            writer.add_message(
                channel_ids[record.channel_id],
                log_time=record.log_time,
                data=record.data,
                publish_time=record.publish_time,
                sequence=record.sequence,
            )
        elif kind == "Metadata":
            writer.add_metadata(record.name, record.metadata)
    writer.finish()
    return out.getvalue()


# --------------------------------------------------------------------------------------
# Record structure, read with struct alone (independent of the code under test)
# --------------------------------------------------------------------------------------


def top_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of each complete top-level record after the magic, to the footer."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        out.append((opcode, pos, end))
        pos = end
        if opcode == OP_FOOTER:
            break
    return out


def cut_before_data_end(data: bytes) -> bytes:
    """The file as a recorder that died after its last chunk leaves it: no DataEnd onwards."""
    (start,) = [s for op, s, _ in top_records(data) if op == OP_DATA_END]
    return data[:start]


def summary_start(data: bytes) -> int:
    """Footer.summary_start of a finished file (0: no summary section)."""
    assert data[-8:] == MAGIC
    opcode, length, start = struct.unpack_from("<BQQ", data, len(data) - 8 - 29)
    assert (opcode, length) == (OP_FOOTER, 20)
    return start


def messages_per_record(data: bytes) -> list[tuple[int, int, int]]:
    """(start, end, number of messages) of each top-level record of a (complete) file."""
    counts = []
    chunks = iter(
        r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)
    )
    for opcode, start, end in top_records(data):
        if opcode == OP_CHUNK:
            inner = breakup_chunk(next(chunks))
            counts.append((start, end, sum(isinstance(r, Message) for r in inner)))
        else:
            counts.append((start, end, int(opcode == OP_MESSAGE)))
    return counts


# --------------------------------------------------------------------------------------
# Variants
# --------------------------------------------------------------------------------------

# name -> (chunked, compression, "summary" | "no-summary" | "no-footer")
JSON_VARIANTS = {
    f"{'chunked' if chunked else 'unchunked'}-{comp}-{end}": (chunked, comp, end)
    for chunked, comps in ((True, ("zstd", "lz4", "none")), (False, ("none",)))
    for comp in comps
    for end in ("summary", "no-summary", "no-footer")
}
FINISHED = [k for k, v in JSON_VARIANTS.items() if v[2] != "no-footer"]
FOOTERLESS = [k for k, v in JSON_VARIANTS.items() if v[2] == "no-footer"]


def json_file(variant: str, log: Log) -> bytes:
    chunked, comp, end = JSON_VARIANTS[variant]
    # no-footer: a file with the summary flags on, cut where its DataEnd record starts
    data = write_json(log, chunked=chunked, compression=comp, summary=end != "no-summary").data
    return cut_before_data_end(data) if end == "no-footer" else data


# ROS 2: mcap_ros2's writer as it is, then re-written for the other layouts
ROS2_VARIANTS = {
    **{f"ros2-writer-{c}": (c, None) for c in ("zstd", "lz4", "none")},
    **{f"ros2-writer-{c}-no-footer": (c, "cut") for c in ("zstd", "lz4", "none")},
    "chunked-lz4-no-summary": ("none", {"compression": CompressionType.LZ4, **NO_SUMMARY}),
    "unchunked-summary": ("none", {"use_chunking": False}),
    "unchunked-no-summary": ("none", {"use_chunking": False, **NO_SUMMARY}),
    "unchunked-no-footer": ("none", {"use_chunking": False, "cut": True}),
}
ROS2_FINISHED = [k for k in ROS2_VARIANTS if "no-footer" not in k]
ROS2_FOOTERLESS = [k for k in ROS2_VARIANTS if "no-footer" in k]


def ros2_file(variant: str, log: Log) -> bytes:
    comp, how = ROS2_VARIANTS[variant]
    data = write_ros2(log, compression=comp)
    if how == "cut":
        return cut_before_data_end(data)
    if isinstance(how, dict):
        options = dict(how)
        cut = options.pop("cut", False)
        data = rewrite(data, chunk_size=CHUNK_SIZE, **options)
        return cut_before_data_end(data) if cut else data
    return data


def read_all(data: bytes, topics: list[str] | None = None, path: str = "log.mcap") -> list:
    return list(iter_messages(Path(path), io.BytesIO(data), topics))


def decoded(items: list) -> list[tuple[int, str, dict]]:
    return [(m.log_time, ch.topic, json.loads(m.data)) for _, ch, m in items]


def expected_json(log: Log, order: list[tuple[int, str, int]] | None = None) -> list:
    return [
        (ns, topic, {k: float(v[i]) for k, v in log.topics[topic].values.items()})
        for ns, topic, i in (order or log.messages())
    ]


# --------------------------------------------------------------------------------------
# The writers do make the layouts they are meant to
# --------------------------------------------------------------------------------------


def test_writer_options_give_the_intended_layouts() -> None:
    log = json_log()
    with_summary = write_json(log).data
    without = write_json(log, summary=False).data
    assert summary_start(with_summary) > 0
    assert summary_start(without) == 0
    footerless = cut_before_data_end(with_summary)
    assert footerless[-8:] != MAGIC and footerless[:8] == MAGIC
    ops = [op for op, _, _ in top_records(footerless)]
    assert OP_DATA_END not in ops and OP_FOOTER not in ops
    # many chunks, so that cuts and ordering across chunks are exercised
    assert ops.count(OP_CHUNK) > 10
    assert OP_CHUNK not in [op for op, _, _ in top_records(write_json(log, chunked=False).data)]
    assert summary_start(write_ros2(ros2_log())) > 0


# --------------------------------------------------------------------------------------
# iter_messages on every layout
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", list(JSON_VARIANTS))
def test_iter_messages_json_layouts(variant: str) -> None:
    log = json_log()
    items = read_all(json_file(variant, log))
    # written in time order, so file order and log-time order agree: every message,
    # exact values (JSON holds the shortest repr of each float64, which parses back to it)
    assert decoded(items) == expected_json(log)
    for schema, channel, _ in items:
        assert channel.message_encoding == "json"
        assert schema is not None and schema.encoding == "jsonschema"


@pytest.mark.parametrize("variant", list(ROS2_VARIANTS))
def test_iter_messages_ros2_layouts(variant: str) -> None:
    log = ros2_log()
    items = read_all(ros2_file(variant, log))
    assert [(m.log_time, ch.topic) for _, ch, m in items] == [
        (ns, tp) for ns, tp, _ in log.messages()
    ]
    factory = DecoderFactory()
    state, user = log.topics["/joint_states"], log.topics["/handle/wrench"]
    got: dict[str, list] = {"theta": [], "tau_m_beta": [], "tau_u": [], "stamp": []}
    for schema, channel, message in items:
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        msg = factory.decoder_for("cdr", schema)(message.data)
        got["stamp"].append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        if channel.topic == "/joint_states":
            assert list(msg.name) == NAMES
            got["theta"].append(msg.position[0])
            got["tau_m_beta"].append(msg.effort[2])
        else:
            got["tau_u"].append(msg.wrench.torque.z)
    # CDR holds the IEEE-754 bytes: exact
    np.testing.assert_array_equal(got["theta"], state.values["theta"])
    np.testing.assert_array_equal(got["tau_m_beta"], state.values["tau_m_beta"])
    np.testing.assert_array_equal(got["tau_u"], user.values["tau_u"])
    assert got["stamp"] == [m.log_time for _, _, m in items]


@pytest.mark.parametrize(
    "variant", ["chunked-zstd-summary", "chunked-zstd-no-footer", "unchunked-none-no-summary"]
)
def test_iter_messages_topic_filter(variant: str) -> None:
    log = json_log()
    data = json_file(variant, log)
    want = ["/joint/user", "/joint/state"]
    got = [(m.log_time, ch.topic) for _, ch, m in read_all(data, want)]
    assert got == [(ns, tp) for ns, tp, _ in log.messages() if tp in want]
    assert read_all(data, []) == []


def test_iter_messages_log_time_order_like_the_library() -> None:
    """A finished file with messages out of order is read in log-time order.

    /joint/user messages are written 5 samples late. With one big chunk the chunk
    itself is out of order (this module sorts it); with small chunks the chunks
    overlap in time (the library's merge is used). Both must give exactly what
    ``make_reader(...).iter_messages(log_time_order=True)`` gives, ties in file order.
    """
    log = json_log()
    lag_ns = round(5 / FS * 1e9)
    order = sorted(log.messages(), key=lambda m: m[0] + (lag_ns if m[1] == "/joint/user" else 0))
    assert [m[0] for m in order] != sorted(m[0] for m in order)
    for chunk_size in (1 << 20, CHUNK_SIZE):
        data = write_json(log, chunk_size=chunk_size, order=order).data
        chunks = make_reader(io.BytesIO(data)).get_summary().chunk_indexes
        overlap = any(
            b.message_start_time < a.message_end_time for a, b in itertools.pairwise(chunks)
        )
        # one chunk, out of order inside; or many chunks that overlap in time
        if chunk_size > CHUNK_SIZE:
            assert (len(chunks), overlap) == (1, False)
        else:
            assert overlap
        library = list(make_reader(io.BytesIO(data)).iter_messages(log_time_order=True))
        ours = read_all(data)
        key = [(m.log_time, ch.topic, m.data) for _, ch, m in ours]
        assert key == [(m.log_time, ch.topic, m.data) for _, ch, m in library], chunk_size
        assert [k[0] for k in key] == sorted(k[0] for k in key)
    # without a summary there is no index to merge by: file order
    nosum = write_json(log, summary=False, order=order).data
    assert decoded(read_all(nosum)) == expected_json(log, order)


# --------------------------------------------------------------------------------------
# Truncation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["chunked-zstd", "chunked-lz4", "chunked-none", "unchunked"])
def test_cut_after_a_flush_yields_the_complete_messages(variant: str) -> None:
    """A recorder killed right after Writer.flush(): the file so far, no summary/footer/magic."""
    log = json_log()
    flush_after = (1, 100, 337, 3 * N - 1)
    chunked = variant != "unchunked"
    comp = variant.removeprefix("chunked-") if chunked else "none"
    written = write_json(log, chunked=chunked, compression=comp, flush_after=flush_after)
    assert [k for k, _ in written.snapshots] == list(flush_after)
    for count, data in written.snapshots:
        assert data[-8:] != MAGIC
        assert decoded(read_all(data)) == expected_json(log)[:count], count


@pytest.mark.parametrize("variant", ["ros2-writer-zstd", "ros2-writer-lz4", "unchunked-no-summary"])
def test_ros2_cut_at_each_record_boundary(variant: str) -> None:
    """Cut at every top-level record boundary: the messages of the complete records."""
    log = ros2_log(n=60)
    data = ros2_file(variant, log)
    records = messages_per_record(data)
    expected = [(ns, tp) for ns, tp, _ in log.messages()]
    assert sum(n for *_, n in records) == len(expected)
    for _, end, _ in records:
        complete = sum(n for _, e, n in records if e <= end)
        got = [(m.log_time, ch.topic) for _, ch, m in read_all(data[:end])]
        assert got == expected[:complete], end


@pytest.mark.parametrize(
    "variant", ["chunked-zstd-summary", "chunked-none-no-summary", "unchunked-none-summary"]
)
def test_every_cut_is_read_or_reported(variant: str) -> None:
    """Cut the file at every byte: either all complete messages, or a one-line LogError.

    Cut at a record boundary (or anywhere after DataEnd): no error, and the messages
    of the complete records. Cut inside a record: the messages of the records before
    it are yielded, then LogError names the file and the byte the cut record starts at.
    """
    log = json_log(n=30)
    data = json_file(variant, log)
    records = messages_per_record(data)
    data_end = next(s for s, _, n in records if data[s] == OP_DATA_END)
    boundaries = {len(MAGIC)} | {e for _, e, _ in records}
    total = len(log.messages())
    assert sum(n for *_, n in records) == total
    for cut in range(len(MAGIC), len(data) + 1):
        complete = sum(n for _, e, n in records if e <= cut)
        got = []
        try:
            for item in iter_messages(Path("cut.mcap"), io.BytesIO(data[:cut])):
                got.append(item)
        except LogError as exc:
            start = max(b for b in boundaries if b < cut)
            assert cut not in boundaries and cut < data_end + DATA_END_SIZE, cut
            assert str(exc).startswith(
                f"cut.mcap: file: truncated MCAP: cut in the middle of a record at byte {start} ("
            ), (cut, str(exc))
            assert f"the file ends at byte {cut}); {complete} messages before it" in str(exc)
            assert "\n" not in str(exc)
        else:
            assert cut in boundaries or cut >= data_end + DATA_END_SIZE, cut
        assert len(got) == complete, cut


def test_cut_inside_a_chunk_names_the_chunk() -> None:
    log = json_log()
    data = write_json(log).data
    chunks = [(s, e) for op, s, e in top_records(data) if op == OP_CHUNK]
    start, end = chunks[3]
    before = sum(n for s, _, n in messages_per_record(data) if s < start)
    with pytest.raises(LogError) as err:
        read_all(data[: (start + end) // 2], path="/logs/run7.mcap")
    assert str(err.value) == (
        f"/logs/run7.mcap: file: truncated MCAP: cut in the middle of a record at byte {start} "
        f"(CHUNK record of {end - start} bytes, the file ends at byte {(start + end) // 2}); "
        f"{before} messages before it"
    )


def test_bad_magic_and_tiny_files() -> None:
    for data, words in (
        (b"", "empty file"),
        (MAGIC[:5], "cut inside the leading magic"),
        (b"PK\x03\x04 not an mcap file at all", "not an MCAP file"),
    ):
        with pytest.raises(LogError, match=words):
            read_all(data)
    assert read_all(MAGIC) == []  # the magic and nothing else: cut before the header


# --------------------------------------------------------------------------------------
# CRCs
# --------------------------------------------------------------------------------------


def _flip_digit_in_chunk(data: bytes) -> bytes:
    """Change one digit of a JSON payload inside an uncompressed chunk: still valid JSON."""
    start, end = [(s, e) for op, s, e in top_records(data) if op == OP_CHUNK][2]
    i = data.index(b'"theta": 0.', start, end) + len(b'"theta": 0.') + 1
    assert data[i : i + 1].isdigit()
    digit = b"1" if data[i : i + 1] != b"1" else b"2"
    return data[:i] + digit + data[i + 1 :]


@pytest.mark.parametrize("summary", [True, False], ids=["summary", "no-summary"])
def test_chunk_crc_mismatch_is_reported(summary: bool) -> None:
    data = _flip_digit_in_chunk(write_json(json_log(), compression="none", summary=summary).data)
    with pytest.raises(
        LogError, match=r"^bad\.mcap: file: corrupt MCAP: chunk at byte \d+ fails its CRC"
    ):
        read_all(data, path="bad.mcap")
    with pytest.raises(LogError, match="CRC"):
        read_all(cut_before_data_end(data), path="bad.mcap")


def test_data_section_crc_mismatch_is_reported() -> None:
    data = write_json(json_log(), chunked=False, summary=False, data_crcs=True).data
    first = next(s for op, s, _ in top_records(data) if op == OP_MESSAGE)
    i = data.index(b'"theta": 0.', first) + len(b'"theta": 0.') + 1
    bad = data[:i] + (b"1" if data[i : i + 1] != b"1" else b"2") + data[i + 1 :]
    assert len(read_all(data)) == 3 * N
    with pytest.raises(LogError, match=r"corrupt MCAP.*crc validation failed in DataEnd"):
        read_all(bad)


def test_summary_crc_mismatch_is_reported() -> None:
    data = write_json(json_log()).data
    start = summary_start(data)
    i = data.index(b"test.joint.state", start)  # a schema name repeated in the summary
    bad = data[:i] + b"T" + data[i + 1 :]
    assert len(read_all(data)) == 3 * N
    with pytest.raises(LogError, match=rf"corrupt MCAP: summary section at byte {start} fails"):
        read_all(bad)


def test_corrupt_compressed_chunk_is_reported() -> None:
    data = write_json(json_log(), compression="zstd").data
    start, end = [(s, e) for op, s, e in top_records(data) if op == OP_CHUNK][1]
    mid = (start + end) // 2
    bad = data[:mid] + bytes([data[mid] ^ 0xFF]) + data[mid + 1 :]
    for variant in (bad, cut_before_data_end(bad)):
        with pytest.raises(LogError, match=rf"corrupt MCAP: chunk at byte {start}"):
            read_all(variant)


# --------------------------------------------------------------------------------------
# Metadata and channels without a summary
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", list(JSON_VARIANTS))
def test_read_metadata_tolerant(variant: str) -> None:
    data = json_file(variant, json_log())
    assert read_metadata_tolerant(Path("m.mcap"), io.BytesIO(data), METADATA_NAME) == METADATA
    assert read_metadata_tolerant(Path("m.mcap"), io.BytesIO(data), "other") == {}
    channels = read_channels_tolerant(Path("m.mcap"), io.BytesIO(data))
    assert sorted(ch.topic for _, ch in channels) == [
        "/joint/state",
        "/joint/torque",
        "/joint/user",
    ]
    assert {(ch.message_encoding, s.encoding) for s, ch in channels} == {("json", "jsonschema")}


def test_read_metadata_tolerant_stops_at_a_cut() -> None:
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    writer.add_metadata(METADATA_NAME, {"a": "1", "b": "2"})
    writer.add_metadata(METADATA_NAME, {"b": "3"})
    writer.finish()
    data = buf.getvalue()
    second = [s for op, s, _ in top_records(data) if op == 0x0C][1]
    assert read_metadata_tolerant(Path("m"), io.BytesIO(data), METADATA_NAME) == {
        "a": "1",
        "b": "3",
    }
    assert read_metadata_tolerant(Path("m"), io.BytesIO(data[: second + 5]), None) == {
        "a": "1",
        "b": "2",
    }


# --------------------------------------------------------------------------------------
# read_run: what today's readers can read
# --------------------------------------------------------------------------------------


def _save(tmp_path: Path, data: bytes, name: str = "log.mcap") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _check_json_run(run, log: Log, rows: int | None = None) -> None:
    state = log.topics["/joint/state"]
    rows = len(state.ns) if rows is None else rows
    assert list(run.data.columns) == [
        "t", "theta", "tau_u", "tau_m_alpha", "tau_m_beta", "phi_alpha", "phi_beta", "theta_d",
    ]  # fmt: skip
    np.testing.assert_array_equal(run.data["t"].to_numpy(), state.ns[:rows] / 1e9)
    # every topic at the same times: no interpolation, the values come back exactly
    for topic in log.topics.values():
        for key, values in topic.values.items():
            np.testing.assert_array_equal(run.data[key].to_numpy(), values[:rows], err_msg=key)
    assert {k: run.metadata[k] for k in METADATA} == METADATA


@pytest.mark.parametrize("variant", FINISHED)
def test_read_run_json_layouts(tmp_path: Path, variant: str) -> None:
    log = json_log()
    _check_json_run(read_run(_save(tmp_path, json_file(variant, log))), log)


def _check_ros2_run(run, log: Log) -> None:
    state, user = log.topics["/joint_states"], log.topics["/handle/wrench"]
    np.testing.assert_array_equal(run.data["t"].to_numpy(), state.ns / 1e9)
    for key, values in {**state.values, **user.values}.items():
        np.testing.assert_array_equal(run.data[key].to_numpy(), values, err_msg=key)
    assert {k: run.metadata[k] for k in METADATA} == METADATA


@pytest.mark.parametrize("variant", ROS2_FINISHED)
def test_read_run_ros2_layouts(tmp_path: Path, variant: str) -> None:
    log = ros2_log()
    _check_ros2_run(read_run(_save(tmp_path, ros2_file(variant, log))), log)


# Different rates. /joint/state at 600 Hz; /joint/user at 100 Hz starting 0.7 ms later;
# /joint/torque at 200 Hz starting 1.3 ms later (JSON layout). Noise-free signals, so the
# only error is linear interpolation's: for f = A sin(w t + p) sampled every h,
# |f(t) - L f(t)| <= h^2 / 8 * max|f''| = h^2 / 8 * A w^2 between two samples.
# tau_u: 1e-4 / 8 * 1.5 * (4 pi)^2 = 2.96e-3 N m; tau_m: 2.5e-5 / 8 * 0.05 * (6 pi)^2 =
# 5.55e-5 N m. (Holding the previous sample instead would err by up to A w h = 0.19 N m.)
# Plus 1e-12 for float rounding (values near 1, a few operations).
USER_RATE, USER_OFFSET = 100.0, 0.7e-3
TORQUE_RATE, TORQUE_OFFSET = 200.0, 1.3e-3
BOUNDS = {
    "tau_u": (1 / USER_RATE) ** 2 / 8 * A_USER * W_USER**2,
    "tau_m_alpha": (1 / TORQUE_RATE) ** 2 / 8 * 0.05 * W_TORQUE**2,
    "tau_m_beta": (1 / TORQUE_RATE) ** 2 / 8 * 0.05 * W_TORQUE**2,
}
EXACT = {"tau_u": tau_u_of, "tau_m_alpha": tau_alpha_of, "tau_m_beta": tau_beta_of}


def rates_file(layout: str) -> tuple[bytes, Log]:
    n = 1200  # 2 s of theta, so that the slower topics have 200 and 400 samples
    if layout == "json":
        log = json_log(
            n=n,
            user_rate=USER_RATE,
            user_offset=USER_OFFSET,
            torque_rate=TORQUE_RATE,
            torque_offset=TORQUE_OFFSET,
            noise=0.0,
        )
        return write_json(log).data, log
    log = ros2_log(n=n, user_rate=USER_RATE, user_offset=USER_OFFSET)
    for tp in log.topics.values():  # noise-free: the signal itself
        for key in tp.values:
            if key in EXACT:
                tp.values[key] = EXACT[key](tp.ns / 1e9)
    return write_ros2(log), log


def _check_interpolated(run, log: Log) -> None:
    base = next(iter(log.topics.values())).ns / 1e9  # the theta topic's times
    t = run.data["t"].to_numpy()
    # on the theta topic's time base (rows outside another topic's span may be held,
    # extrapolated or dropped: docs/data.md leaves that open, so they are not checked here)
    assert np.isin(t, base).all()
    slower = list(log.topics.values())[1:]
    lo, hi = max(tp.ns[0] / 1e9 for tp in slower), min(tp.ns[-1] / 1e9 for tp in slower)
    inside = base[(base >= lo) & (base <= hi)]
    assert inside.size > 0.9 * base.size
    assert np.isin(inside, t).all()  # no row inside the span of every topic is lost
    checked = 0
    for topic in slower:
        ts = topic.ns / 1e9
        rows = (t >= ts[0]) & (t <= ts[-1])
        assert rows.sum() >= inside.size
        for key, values in topic.values.items():
            np.testing.assert_array_equal(values, EXACT[key](ts))  # the file holds the signal
            err = np.abs(run.data[key].to_numpy()[rows] - EXACT[key](t[rows]))
            assert err.max() <= BOUNDS[key] + 1e-12, (key, err.max(), BOUNDS[key])
            checked += 1
    assert checked == sum(len(tp.values) for tp in list(log.topics.values())[1:])


@pytest.mark.parametrize("layout", ["json", "ros2"])
def test_read_run_interpolates_slower_topics(tmp_path: Path, layout: str) -> None:
    data, log = rates_file(layout)
    run = read_run(_save(tmp_path, data))
    _check_interpolated(run, log)
    base = next(iter(log.topics.values()))
    kept = np.isin(base.ns / 1e9, run.data["t"].to_numpy())
    np.testing.assert_array_equal(run.data["theta"].to_numpy(), base.values["theta"][kept])


def test_read_run_mid_record_cut_is_a_log_error(tmp_path: Path) -> None:
    data = write_json(json_log()).data
    start, end = [(s, e) for op, s, e in top_records(data) if op == OP_CHUNK][3]
    path = _save(tmp_path, data[: (start + end) // 2], "cut.mcap")
    with pytest.raises(LogError) as err:
        read_run(path)
    assert str(err.value).startswith(f"{path}: file: ")
    assert "truncated" in str(err.value) and "\n" not in str(err.value)


def test_read_run_chunk_crc_with_summary(tmp_path: Path) -> None:
    data = _flip_digit_in_chunk(write_json(json_log(), compression="none").data)
    with pytest.raises(LogError, match=r"CRC|crc"):
        read_run(_save(tmp_path, data))


# --------------------------------------------------------------------------------------
# read_run: needs the readers switched to calib.io._mcap_iter
# --------------------------------------------------------------------------------------


@after_switch
@pytest.mark.parametrize("variant", FOOTERLESS)
def test_read_run_after_switch_json_without_footer(tmp_path: Path, variant: str) -> None:
    log = json_log()
    _check_json_run(read_run(_save(tmp_path, json_file(variant, log))), log)


@after_switch
@pytest.mark.parametrize("variant", ROS2_FOOTERLESS)
def test_read_run_after_switch_ros2_without_footer(tmp_path: Path, variant: str) -> None:
    log = ros2_log()
    _check_ros2_run(read_run(_save(tmp_path, ros2_file(variant, log))), log)


@after_switch
@pytest.mark.parametrize("chunked", [True, False], ids=["chunked", "unchunked"])
def test_read_run_after_switch_boundary_cut_keeps_complete_rows(
    tmp_path: Path, chunked: bool
) -> None:
    log = json_log()
    rows = 101  # the snapshot after 101 complete rows (state, torque, user each)
    written = write_json(log, chunked=chunked, flush_after=(3 * rows,))
    _check_json_run(read_run(_save(tmp_path, written.snapshots[0][1])), log, rows=rows)


@after_switch
def test_read_run_after_switch_mid_record_cut_message(tmp_path: Path) -> None:
    data = write_json(json_log()).data
    start, end = [(s, e) for op, s, e in top_records(data) if op == OP_CHUNK][3]
    path = _save(tmp_path, data[: (start + end) // 2], "cut.mcap")
    message = f"{path}: file: truncated MCAP: cut in the middle of a record at byte {start} ("
    with pytest.raises(LogError, match="^" + re.escape(message)):
        read_run(path)


@after_switch
def test_read_run_after_switch_chunk_crc_without_summary(tmp_path: Path) -> None:
    # today's readers fall back to a NonSeekingReader without CRC checks on such a file,
    # and read the altered value silently
    data = _flip_digit_in_chunk(write_json(json_log(), compression="none", summary=False).data)
    with pytest.raises(LogError, match="CRC"):
        read_run(_save(tmp_path, data))


@after_switch
@pytest.mark.parametrize("layout", ["json", "ros2"])
def test_read_run_after_switch_interpolates_without_footer(tmp_path: Path, layout: str) -> None:
    data, log = rates_file(layout)
    _check_interpolated(read_run(_save(tmp_path, cut_before_data_end(data))), log)

"""MCAP logs in docs/data.md's ROS 2 layout (``message_encoding: cdr``, schema ``ros2msg``).

Layout written and read (what ``ros2 bag record -s mcap`` of these topics gives):

``/joint_states`` -- ``sensor_msgs/msg/JointState``
    ``name``: ``joint``, then ``worm_alpha`` if the run has ``phi_alpha`` or
    ``tau_m_alpha``, then ``worm_beta`` likewise (a single-worm rig has only
    ``joint``, ``worm_alpha``). ``position``: ``theta``, ``phi_alpha``,
    ``phi_beta`` (rad). ``effort``: 0.0 for ``joint``, ``tau_m_alpha``,
    ``tau_m_beta`` (N m, motor torque at the worm shaft). ``velocity`` is empty.
    JointState has one name list for all arrays, so a worm that has a torque but
    no angle channel gets position NaN (and one with an angle but no torque gets
    effort NaN). **The reader treats a worm position or effort that is NaN in
    every message as an absent channel**; NaN in only some messages is an error.
``/handle/wrench`` -- ``geometry_msgs/msg/WrenchStamped``
    ``wrench.torque.z`` = ``tau_u`` (N m); the other components are 0.
    Written only if the run has ``tau_u``.
``/joint_demand`` -- ``sensor_msgs/msg/JointState``
    ``name`` = [``joint``], ``position`` = [``theta_d``] (rad), ``velocity`` and
    ``effort`` empty. Not in docs/data.md's list; written only if the run has
    ``theta_d``.

Header stamps and log times (= publish times) are the sample time,
``round(t * 1e9)`` ns; ``frame_id`` is empty. The reader uses the log time
(docs/data.md) and puts every channel on the ``/joint_states`` time base (see
:func:`calib.io._mcap_common.assemble`). The static-test channels (``f_tip``,
``d_tip``, ``d_axial``) have no ROS 2 topic here: writing them raises
:class:`LogError` (use the JSON layout or CSV). ``Run.metadata`` goes into one
MCAP metadata record named ``calib``.

Schemas are written as ROS 2 writes them: the ``.msg`` text of the type, then
each dependency after a line of 80 ``=`` and a ``MSG: pkg/Type`` line.
"""

from __future__ import annotations

import math
import struct
from array import array
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from calib.io._cdr import decode_batch, joint_state_layout
from calib.io._files import require_file, sha256_file
from calib.io._mcap_common import (
    METADATA_NAME,
    Compression,
    Series,
    assemble,
    check_samples,
    compression_type,
    mcap_errors,
    string_map,
    time_overflow,
    to_ns,
)
from calib.io._mcap_iter import iter_messages, read_metadata_tolerant
from calib.io._timing import STAMPED_TYPES, check_jitter, header_stamps
from calib.io.checks import canonical_order, check_data
from calib.io.errors import LogError
from calib.io.mapping import IDENTITY, Mapping
from calib.io.run import Run

JOINT_STATES = "/joint_states"
HANDLE_WRENCH = "/handle/wrench"
JOINT_DEMAND = "/joint_demand"

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
JOINT_STATE_TYPES = (JOINT_STATE_TYPE, "sensor_msgs/JointState")
WRENCH_STAMPED_TYPE = "geometry_msgs/msg/WrenchStamped"

#: topic -> accepted schema names
TOPIC_TYPES: dict[str, tuple[str, ...]] = {
    JOINT_STATES: (JOINT_STATE_TYPE, "sensor_msgs/JointState"),
    HANDLE_WRENCH: (WRENCH_STAMPED_TYPE, "geometry_msgs/WrenchStamped"),
    JOINT_DEMAND: (JOINT_STATE_TYPE, "sensor_msgs/JointState"),
}

JOINT_NAME = "joint"
#: worm joint name -> (position channel, effort channel)
WORMS: dict[str, tuple[str, str]] = {
    "worm_alpha": ("phi_alpha", "tau_m_alpha"),
    "worm_beta": ("phi_beta", "tau_m_beta"),
}

#: Channels this layout cannot carry.
UNSUPPORTED = ("f_tip", "d_tip", "d_axial")

SEPARATOR = "=" * 80

# .msg texts as shipped with ROS 2 (Humble); dependencies keyed "pkg/Type".
_MSG: dict[str, str] = {
    "sensor_msgs/JointState": """\
# This is a message that holds data to describe the state of a set of torque controlled joints.
#
# The state of each joint (revolute or prismatic) is defined by:
#  * the position of the joint (rad or m),
#  * the velocity of the joint (rad/s or m/s) and
#  * the effort that is applied in the joint (Nm or N).
#
# Each joint is uniquely identified by its name
# The header specifies the time at which the joint states were recorded. All the joint states
# in one message have to be recorded at the same time.
#
# This message consists of a multiple arrays, one for each part of the joint state.
# The goal is to make each of the fields optional. When e.g. your joints have no
# effort associated with them, you can leave the effort array empty.
#
# All arrays in this message should have the same size, or be empty.
# This is the only way to uniquely associate the joint name with the correct
# states.

std_msgs/Header header

string[] name
float64[] position
float64[] velocity
float64[] effort
""",
    "geometry_msgs/WrenchStamped": """\
# A wrench with reference coordinate frame and timestamp

std_msgs/Header header
Wrench wrench
""",
    "std_msgs/Header": """\
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
""",
    "builtin_interfaces/Time": """\
# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9).
uint32 nanosec
""",
    "geometry_msgs/Wrench": """\
# This represents force in free space, separated into its linear and angular parts.

Vector3  force
Vector3  torque
""",
    "geometry_msgs/Vector3": """\
# This represents a vector in free space.

# This is semantically different than a point.
# A vector is always anchored at the origin.
# When a transform is applied to a vector, it is not applied to the translation.

float64 x
float64 y
float64 z
""",
}

_DEPENDENCIES: dict[str, tuple[str, ...]] = {
    "sensor_msgs/JointState": ("std_msgs/Header", "builtin_interfaces/Time"),
    "geometry_msgs/WrenchStamped": (
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Wrench",
        "geometry_msgs/Vector3",
    ),
}


def msg_definition(datatype: str) -> str:
    """Concatenated ROS 2 message definition of ``datatype`` (``pkg/msg/Type``).

    The type's own text comes first, then for each dependency a separator line
    of 80 ``=``, a ``MSG: pkg/Type`` line and that type's text, as rosbag2 writes
    the schema of an MCAP channel.
    """
    pkg, _, name = datatype.split("/")
    short = f"{pkg}/{name}"
    parts = [_MSG[short]]
    for dep in _DEPENDENCIES[short]:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{_MSG[dep]}")
    return "\n".join(parts)


def _header(ns: int) -> dict[str, Any]:
    sec, nanosec = divmod(ns, 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""}


def _column(run: Run, name: str, n: int) -> list[float]:
    if name in run.data.columns:
        return run.data[name].to_numpy(np.float64).tolist()
    return [math.nan] * n


def write_mcap_ros2(run: Run, path: Path, compression: Compression = "zstd") -> None:
    """Write ``run`` as a chunked MCAP file in the ROS 2 layout (see module docstring).

    Args:
        run: the run; ``t`` in s (>= 0), channels in SI units.
        path: output ``.mcap`` file.
        compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``.

    Raises:
        LogError: the run fails :func:`calib.io.checks.check_data`, has negative
            times or samples closer than 1 ns, or has static-test channels.
    """
    path = Path(path)
    check_data(path, run.data)
    for name in UNSUPPORTED:
        if name in run.data.columns:
            raise LogError(
                path, name, "no ROS 2 topic for this channel; write the JSON layout or CSV"
            )
    ctype = compression_type(path, compression)
    cols = set(run.data.columns)
    ns = to_ns(path, run.data["t"].to_numpy(dtype=np.float64)).tolist()
    n = len(ns)
    worms = [w for w, chans in WORMS.items() if cols.intersection(chans)]
    names = [JOINT_NAME, *worms]
    position = [_column(run, "theta", n)] + [_column(run, WORMS[w][0], n) for w in worms]
    effort = [[0.0] * n] + [_column(run, WORMS[w][1], n) for w in worms]
    tau_u = _column(run, "tau_u", n) if "tau_u" in cols else None
    theta_d = _column(run, "theta_d", n) if "theta_d" in cols else None
    with path.open("wb") as f:
        writer = Writer(f, compression=ctype)
        js = writer.register_msgdef(JOINT_STATE_TYPE, msg_definition(JOINT_STATE_TYPE))
        ws = None
        if tau_u is not None:
            ws = writer.register_msgdef(WRENCH_STAMPED_TYPE, msg_definition(WRENCH_STAMPED_TYPE))
        writer.add_metadata(METADATA_NAME, string_map(run.metadata))
        for i, stamp in enumerate(ns):
            header = _header(stamp)
            state = {
                "header": header,
                "name": names,
                "position": [p[i] for p in position],
                "velocity": [],
                "effort": [e[i] for e in effort],
            }
            writer.write_message(JOINT_STATES, js, state, stamp, stamp, i)
            if ws is not None and tau_u is not None:
                wrench = {
                    "header": header,
                    "wrench": {
                        "force": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "torque": {"x": 0.0, "y": 0.0, "z": tau_u[i]},
                    },
                }
                writer.write_message(HANDLE_WRENCH, ws, wrench, stamp, stamp, i)
            if theta_d is not None:
                demand = {
                    "header": header,
                    "name": [JOINT_NAME],
                    "position": [theta_d[i]],
                    "velocity": [],
                    "effort": [],
                }
                writer.write_message(JOINT_DEMAND, js, demand, stamp, stamp, i)
        writer.finish()


_BATCH = 65536  # messages per fast-path decode


def _at(values: Any, i: int) -> float:
    return float(values[i]) if i < len(values) else math.nan


#: channel -> (topic, joint name or None, field path): docs/data.md's ROS 2 layout
DEFAULT_SOURCES: dict[str, tuple[str, str | None, str]] = {
    "theta": (JOINT_STATES, JOINT_NAME, "position"),
    "phi_alpha": (JOINT_STATES, "worm_alpha", "position"),
    "tau_m_alpha": (JOINT_STATES, "worm_alpha", "effort"),
    "phi_beta": (JOINT_STATES, "worm_beta", "position"),
    "tau_m_beta": (JOINT_STATES, "worm_beta", "effort"),
    "tau_u": (HANDLE_WRENCH, None, "wrench.torque.z"),
    "theta_d": (JOINT_DEMAND, JOINT_NAME, "position"),
}


def sources(mapping: Mapping) -> dict[str, tuple[str, str | None, str]]:
    """Where each channel is read from: docs/data.md's defaults overridden by ``mapping``."""
    out = dict(DEFAULT_SOURCES)
    for channel, cm in mapping.channels.items():
        if channel == "t":
            continue  # the time base (Mapping.time), not a channel read from a field
        topic, joint, field = out.get(channel, (None, None, channel))
        if cm.topic or cm.joint or cm.field:
            if cm.topic and cm.topic != topic:
                joint = None  # another message type: the mapping says what to read
            topic = cm.topic or topic
            joint = cm.joint or joint
            field = cm.field or field
        if topic is None:
            continue  # a CSV-only entry
        out[channel] = (topic, joint, field)
    return out


def _getter(path: Path, topic: str, field: str):
    parts = field.split(".")

    def get(msg: Any) -> Any:
        value = msg
        for part in parts:
            try:
                value = getattr(value, part)
            except AttributeError:
                raise LogError(path, topic, f"message has no field {field!r}") from None
        return value

    return get


class _Collector:
    """Accumulates decoded messages into per-channel :class:`Series`."""

    def __init__(self, path: Path, where: dict[str, tuple[str, str | None, str]],
                 mapping: Mapping = IDENTITY) -> None:  # fmt: skip
        self.path = path
        self.mapping = mapping
        self.where = where
        self.time = mapping.time
        self.theta_topic = where["theta"][0]
        # receive times and header stamps of the theta topic, for the jitter
        self.received: list[np.ndarray] = []
        self.stamped: list[np.ndarray] = []
        self.names: dict[str, set[str]] = {}  # topic -> joint names seen
        self.series = {c: Series(topic) for c, (topic, _j, _f) in where.items()}
        # topic -> [(channel, joint, getter)]
        self.by_topic: dict[str, list[tuple[str, str | None, Any]]] = {}
        self.specs: dict[str, list[tuple[str, str | None, str]]] = {}
        for c, (topic, joint, field) in where.items():
            self.by_topic.setdefault(topic, []).append((c, joint, _getter(path, topic, field)))
            self.specs.setdefault(topic, []).append((c, joint, field))

    def handle_batch(self, topic: str, type_name: str, times: array, datas: list[bytes],
                     decode: Any) -> None:  # fmt: skip
        """Many messages of one topic: the fixed-layout fast path, else one by one.

        ``times`` are the receive (log) times; with ``Mapping.time == "header"``
        the header stamps are the times used.
        """
        ns = np.frombuffer(times, dtype=np.int64)
        if self.time == "header" or (topic == self.theta_topic and type_name in STAMPED_TYPES):
            stamps = header_stamps(self.path, topic, type_name, datas)
            if topic == self.theta_topic:
                self.received.append(ns.copy())
                self.stamped.append(stamps)
            if self.time == "header":
                ns = stamps
        if type_name in JOINT_STATE_TYPES:
            try:
                self.names.setdefault(topic, set()).update(joint_state_layout(datas[0])[0])
            except (struct.error, UnicodeDecodeError, IndexError):
                pass  # the generic decoder below reports a message that does not parse
        values = decode_batch(type_name, datas, self.specs[topic])
        if values is None:
            for stamp, data in zip(ns.tolist(), datas, strict=True):
                self.handle(topic, decode(data), stamp)
            return
        for channel, v in values.items():
            if channel == "theta" and np.isnan(v).any():
                k = int(np.argmax(np.isnan(v)))
                joint = next(j for c, j, _ in self.specs[topic] if c == "theta")
                raise LogError(
                    self.path,
                    "theta",
                    f"no joint named {joint!r} on {topic} at t={ns[k] / 1e9!r} s",
                )
            self.series[channel].extend(ns, v)

    def handle(self, topic: str, msg: Any, ns: int) -> None:
        index: dict[str, int] | None = None
        for channel, joint, get in self.by_topic[topic]:
            if joint is None:
                value = float(get(msg))
            else:
                if index is None:
                    try:
                        index = {n: i for i, n in enumerate(msg.name)}
                        self.names.setdefault(topic, set()).update(index)
                    except AttributeError:
                        raise LogError(
                            self.path, topic, "joint given but the message has no name list"
                        ) from None
                i = index.get(joint)
                if i is None and channel == "theta":
                    raise LogError(
                        self.path,
                        "theta",
                        f"no joint named {joint!r} on {topic} at t={ns / 1e9!r} s",
                    )
                value = math.nan if i is None else _at(get(msg), i)
            self.series[channel].append(ns, value)

    def finish(self) -> tuple[Series, dict[str, Series]]:
        """theta and the other channels; a channel NaN in every message is absent.

        Raises:
            LogError: a channel the mapping points at a topic or joint name that
                the log does not hold (a typo must not make a channel absent).
        """
        for channel, cm in self.mapping.channels.items():
            if channel not in self.where or not (cm.topic or cm.joint):
                continue
            topic, joint, _field = self.where[channel]
            mapped = f" (mapped in {self.mapping.source})" if self.mapping.source else ""
            if not self.series[channel].ns:
                raise LogError(self.path, channel, f"no messages on {topic}{mapped}")
            names = self.names.get(topic)
            if joint is not None and names is not None and joint not in names:
                raise LogError(
                    self.path,
                    channel,
                    f"no joint named {joint!r} on {topic}{mapped}; the joints there: "
                    + ", ".join(sorted(names)),
                )
        theta = self.series.pop("theta")
        others = {
            c: s
            for c, s in self.series.items()
            if s.values and not np.isnan(np.frombuffer(s.values, dtype=np.float64)).all()
        }
        return theta, others

    def assemble(self, ingest: dict[str, str]) -> pd.DataFrame:
        """The checked table of every channel on theta's time base; timing in ``ingest``."""
        theta, others = self.finish()
        if not theta.ns:
            raise LogError(self.path, "theta", f"missing channel (no messages on {theta.topic})")
        if self.received:
            check_jitter(self.path, np.concatenate(self.received), np.concatenate(self.stamped),
                         self.time, ingest)  # fmt: skip
        data = canonical_order(assemble(self.path, theta, others, ingest, self.mapping))
        check_data(self.path, data)
        return data


def read_mcap_ros2(path: Path, mapping: Mapping = IDENTITY) -> Run:
    """Read an MCAP file in the ROS 2 layout (see module docstring).

    ``mapping`` can point channels at other topics, joint names and fields
    (dotted paths, e.g. ``wrench.torque.z``) and convert units.

    Returns:
        Run with float64 channels in SI units on the theta topic's time base
        (``t = log_time / 1e9`` s), columns in canonical order, the ``calib``
        metadata record as ``metadata``, ``source`` = ``path``, ``sha256`` = hex
        digest of the file's bytes.

    Raises:
        LogError: missing or corrupt file, a topic with an unexpected schema,
            no ``joint`` position (theta), NaN/inf values, duplicate times.
    """
    path = Path(path)
    require_file(path)
    digest = sha256_file(path)
    ingest: dict[str, str] = {}
    factory = DecoderFactory()
    collect = _Collector(path, sources(mapping), mapping)
    decoders: dict[int, Any] = {}
    batches: dict[int, tuple[str, str, array, list[bytes]]] = {}

    def flush(channel_id: int) -> None:
        topic, type_name, times, datas = batches.pop(channel_id)
        collect.handle_batch(topic, type_name, times, datas, decoders[channel_id])
        check_samples(path, collect.series)

    with mcap_errors(path), path.open("rb") as f:
        metadata = read_metadata_tolerant(path, f, METADATA_NAME)
        for schema, channel, message in iter_messages(path, f, list(collect.by_topic)):
            batch = batches.get(channel.id)
            if batch is None:
                if channel.id not in decoders:
                    expected = TOPIC_TYPES.get(channel.topic)
                    if (
                        schema is None
                        or channel.message_encoding != MessageEncoding.CDR
                        or schema.encoding != SchemaEncoding.ROS2
                        or (expected is not None and schema.name not in expected)
                    ):
                        got = f"{schema.name} ({schema.encoding})" if schema else "no schema"
                        want = expected[0] if expected else "a ROS 2 message"
                        raise LogError(
                            path,
                            channel.topic,
                            f"unknown schema {got}, encoding {channel.message_encoding}; "
                            f"expected {want} (ros2msg, cdr)",
                        )
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                batch = batches[channel.id] = (channel.topic, schema.name, array("q"), [])
            try:
                batch[2].append(message.log_time)
            except OverflowError:
                raise time_overflow(path, channel.topic, message.log_time) from None
            batch[3].append(message.data)
            if len(batch[3]) >= _BATCH:
                flush(channel.id)
        for channel_id in list(batches):
            flush(channel_id)
    data = collect.assemble(ingest)
    return Run(data=data, metadata=metadata, source=path, sha256=digest, ingest=ingest)

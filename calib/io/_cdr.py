"""Fast decoding of fixed-layout ROS 2 messages (JointState, WrenchStamped) in batches.

``mcap_ros2``'s generic CDR decoder is pure Python and costs ~20 us a message,
too slow for a 1-hour 600 Hz bag. A recorder writes the same joint names and
frame id in every message, so all messages of a topic have one byte layout:
this module finds the offsets once (little-endian CDR, alignment relative to
the payload after the 4-byte encapsulation header) and reads every message's
doubles with one numpy view. A batch whose messages do not share the layout is
left to the generic decoder (``None`` is returned).
"""

from __future__ import annotations

import struct

import numpy as np

_U32 = struct.Struct("<I")
_LE_CDR = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE
JOINT_STATE = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")
WRENCH_STAMPED = ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/WrenchStamped")


def _align(o: int, n: int) -> int:
    return (o + n - 1) & ~(n - 1)


def _header_end(b: bytes) -> int:
    """Offset (in the payload) after std_msgs/Header: stamp, then frame_id."""
    n = _U32.unpack_from(b, 4 + 8)[0]
    return 8 + 4 + n


def joint_state_layout(b: bytes) -> tuple[list[str], dict[str, tuple[int, int]], list[int]]:
    """Joint names, ``field -> (absolute offset of the first double, count)``, count offsets."""
    o = _header_end(b)
    o = _align(o, 4)
    count = _U32.unpack_from(b, 4 + o)[0]
    o += 4
    names = []
    for _ in range(count):
        o = _align(o, 4)
        n = _U32.unpack_from(b, 4 + o)[0]
        o += 4
        names.append(b[4 + o : 4 + o + n - 1].decode("utf-8"))
        o += n
    fields: dict[str, tuple[int, int]] = {}
    count_offsets = []
    for f in ("position", "velocity", "effort"):
        o = _align(o, 4)
        count_offsets.append(4 + o)
        cnt = _U32.unpack_from(b, 4 + o)[0]
        o += 4
        if cnt:
            o = _align(o, 8)
        fields[f] = (4 + o, cnt)
        o += 8 * cnt
    return names, fields, count_offsets


def wrench_layout(b: bytes) -> dict[str, int]:
    """``dotted field -> absolute offset`` of the six doubles of WrenchStamped."""
    o = _align(_header_end(b), 8)
    out = {}
    for i, name in enumerate(("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")):
        out[f"wrench.{name}"] = 4 + o + 8 * i
    return out


def _uniform(datas: list[bytes], skeleton: slice, extra: list[int]) -> bool:
    ref = datas[0]
    length = len(ref)
    ref_skel = ref[skeleton]
    ref_extra = [ref[k : k + 4] for k in extra]
    for d in datas:
        if len(d) != length or d[skeleton] != ref_skel:
            return False
        if any(d[k : k + 4] != r for k, r in zip(extra, ref_extra, strict=True)):
            return False
    return True


def _column(matrix: np.ndarray, offset: int) -> np.ndarray:
    return np.ascontiguousarray(matrix[:, offset : offset + 8]).view("<f8")[:, 0]


def decode_batch(
    type_name: str, datas: list[bytes], wanted: list[tuple[str, str | None, str]]
) -> dict[str, np.ndarray] | None:
    """Values of ``wanted`` = [(channel, joint or None, field)] for every message, or None.

    A joint missing from the names, or an empty array, gives NaN (the reader
    then treats the channel as absent or reports it).
    """
    first = datas[0]
    if first[:2] not in _LE_CDR:
        return None
    try:
        if type_name in JOINT_STATE:
            names, fields, counts = joint_state_layout(first)
            start = fields["position"][0] - (8 if fields["position"][1] else 0)
            if not _uniform(datas, slice(12, max(start, 12)), counts):
                return None
            matrix = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), -1)
            index = {n: i for i, n in enumerate(names)}
            out = {}
            for channel, joint, field in wanted:
                if joint is None or field not in fields:
                    return None
                off, cnt = fields[field]
                i = index.get(joint)
                if i is None or i >= cnt:
                    out[channel] = np.full(len(datas), np.nan)
                else:
                    out[channel] = _column(matrix, off + 8 * i)
            return out
        if type_name in WRENCH_STAMPED:
            offsets = wrench_layout(first)
            if not _uniform(datas, slice(12, min(offsets.values())), []):
                return None
            matrix = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), -1)
            out = {}
            for channel, joint, field in wanted:
                if joint is not None or field not in offsets:
                    return None
                out[channel] = _column(matrix, offsets[field])
            return out
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return None

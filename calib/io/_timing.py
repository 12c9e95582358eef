"""The time base of a ROS 2 log: receive (log) times or header stamps, and their jitter.

A recorder stamps each message with the time it received it (MCAP log time,
the ``timestamp`` of a ``.db3`` row); a driver stamps its ``header.stamp`` when
it sampled. Receive times carry the transport's jitter. ``Mapping.time``
(``--time log|header``, or a mapping entry ``t: {field: header.stamp}``) chooses
which one is ``t``. Either way, when the theta topic has header stamps that
increase, the jitter of the receive times (standard deviation of
``receive - header``) is measured, reported in ``Run.ingest["timing"]``, and
with receive times as the base a jitter above :data:`JITTER_LIMIT` of the
sample period gives a :class:`TimingWarning`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from calib.io.errors import LogError

#: Header-first message types whose stamp sits at bytes 4..12 of the CDR payload.
STAMPED_TYPES = (
    "sensor_msgs/msg/JointState",
    "sensor_msgs/JointState",
    "geometry_msgs/msg/WrenchStamped",
    "geometry_msgs/WrenchStamped",
)
#: Receive-time jitter (std) above this fraction of the period gives a warning.
JITTER_LIMIT = 0.10
TIME_BASES = ("log", "header")
_STAMP_LE = np.dtype([("sec", "<i4"), ("nanosec", "<u4")])
_STAMP_BE = np.dtype([("sec", ">i4"), ("nanosec", ">u4")])


class TimingWarning(UserWarning):
    """A log's receive times jitter by more than :data:`JITTER_LIMIT` of its period."""


def header_stamps(path: Path, topic: str, type_name: str, datas: list[bytes]) -> np.ndarray:
    """``header.stamp`` of every message (int64 ns), read from the CDR bytes in one view.

    Raises:
        LogError: a message type without a leading ``std_msgs/Header``, or a
            message too short to hold one.
    """
    if type_name not in STAMPED_TYPES:
        raise LogError(
            path, topic, f"{type_name} has no header stamp to use as time; use --time log"
        )
    if not datas:
        return np.empty(0, dtype=np.int64)
    if min(len(d) for d in datas) < 12:
        raise LogError(path, topic, "message too short to hold a header stamp")
    dtype = _STAMP_LE if datas[0][1] & 1 else _STAMP_BE
    raw = np.frombuffer(b"".join([d[4:12] for d in datas]), dtype=dtype)
    return raw["sec"].astype(np.int64) * 1_000_000_000 + raw["nanosec"].astype(np.int64)


def check_jitter(path: Path, received: np.ndarray, stamped: np.ndarray, time: str,
                 ingest: dict[str, str]) -> None:  # fmt: skip
    """Measure the receive-time jitter of the theta topic; warn if it matters (module doc).

    Args:
        path: the log, named in the warning.
        received: receive (log) times, int64 ns.
        stamped: header stamps of the same messages, int64 ns.
        time: the time base used, ``"log"`` or ``"header"``.
        ingest: ``Run.ingest``; gets ``"timing"``.
    """
    if received.size < 3 or received.size != stamped.size or not (np.diff(stamped) > 0).all():
        ingest["timing"] = f"{'header stamps' if time == 'header' else 'receive times'}"
        return
    period = float(np.median(np.diff(stamped))) / 1e9
    jitter = float(np.std((received - stamped).astype(np.float64))) / 1e9
    share = jitter / period
    base = "header stamps" if time == "header" else "receive times"
    ingest["timing"] = (
        f"{base}; receive-time jitter {jitter * 1e3:.3g} ms ({100 * share:.3g} % of the "
        f"{period * 1e3:.4g} ms period)"
    )
    if time == "log" and share > JITTER_LIMIT:
        warnings.warn(
            f"{path}: t: receive-time jitter {jitter * 1e3:.3g} ms is {100 * share:.3g} % of "
            f"the {period * 1e3:.4g} ms sample period (limit {100 * JITTER_LIMIT:g} %); "
            "the header stamps may be the better time base (--time header)",
            TimingWarning,
            stacklevel=4,
        )

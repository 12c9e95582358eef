"""Pieces shared by the two MCAP layouts: time stamps, errors, metadata, alignment.

Time: a sample at ``t`` seconds is logged at ``round(t * 1e9)`` ns (MCAP log
time, and publish time); reading gives ``t = log_time / 1e9``. Times that are
whole nanoseconds therefore round-trip exactly; others move by at most 0.5 ns.
MCAP times are unsigned, so ``t`` must be >= 0 to be written.
"""

from __future__ import annotations

import struct
from array import array
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from mcap.exceptions import McapError
from mcap.well_known import SchemaEncoding
from mcap.writer import CompressionType

from calib.io._files import require_file
from calib.io.checks import check_finite, check_increasing
from calib.io.errors import LogError
from calib.io.limits import MAX_ROWS, too_many_rows
from calib.io.mapping import IDENTITY, Mapping

#: Name of the MCAP metadata record that holds ``Run.metadata``.
METADATA_NAME = "calib"

#: ``Run.ingest`` key the readers set when a channel had to be interpolated.
ALIGNMENT_KEY = "alignment"

#: A gap longer than this many sample periods splits a run (docs/data.md); a channel
#: sparser than that cannot be interpolated onto theta's times.
GAP_PERIODS = 10.0

Compression = Literal["zstd", "lz4", "none"]

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

# Exceptions the mcap / zstandard / lz4 libraries raise on truncated or corrupt input.
_CORRUPT: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    EOFError,
    ValueError,
    KeyError,
    IndexError,
    UnicodeDecodeError,
    RuntimeError,
    MemoryError,
    OSError,
    OverflowError,
)
try:
    import zstandard

    _CORRUPT = (*_CORRUPT, zstandard.ZstdError)
except ImportError:  # pragma: no cover - zstandard is a dependency
    pass


def compression_type(path: Path, compression: str) -> CompressionType:
    """Map ``"zstd" | "lz4" | "none"`` to the mcap library's enum."""
    try:
        return _COMPRESSION[compression]
    except KeyError:
        raise LogError(
            path, "file", f"unknown compression {compression!r} (use zstd, lz4 or none)"
        ) from None


def to_ns(path: Path, t: np.ndarray) -> np.ndarray:
    """Sample times in s -> int64 ns log times, ``round(t * 1e9)``.

    Raises:
        LogError: negative times, or two samples closer than 1 ns.
    """
    if t.size and t[0] < 0:
        raise LogError(path, "t", f"negative time {float(t[0])!r} s cannot be an MCAP log time")
    ns = np.rint(t * 1e9).astype(np.int64)
    if ns.size > 1 and not (np.diff(ns) > 0).all():
        raise LogError(path, "t", "samples closer than 1 ns collide as MCAP log times")
    return ns


def to_seconds(ns: np.ndarray) -> np.ndarray:
    """int64 ns log times -> float64 s."""
    return ns.astype(np.float64) / 1e9


@contextmanager
def mcap_errors(path: Path) -> Iterator[None]:
    """Turn the mcap library's (and codecs') exceptions into a one-line :class:`LogError`."""
    try:
        yield
    except LogError:
        raise
    except _CORRUPT as exc:
        raise LogError(
            path, "file", f"corrupt or truncated MCAP ({type(exc).__name__}: {exc})"
        ) from exc


def string_map(metadata: dict[str, str]) -> dict[str, str]:
    """``Run.metadata`` as the str -> str map an MCAP metadata record needs."""
    return {str(k): str(v) for k, v in metadata.items()}


Layout = Literal["json", "ros2"]


def detect_layout(path: Path) -> Layout:
    """Which of docs/data.md's two MCAP layouts ``path`` uses, from its schemas.

    Channels with ``message_encoding: json`` (schema ``jsonschema``) mean the
    JSON layout; ``cdr`` with ``ros2msg`` schemas mean ROS 2. Other channels
    (for example a camera topic) are ignored.

    Raises:
        LogError: missing/corrupt file, both layouts present, or neither.
    """
    require_file(path)
    from calib.io._mcap_iter import read_channels_tolerant  # it imports this module

    with mcap_errors(path), path.open("rb") as f:
        encodings = {
            (ch.message_encoding, schema.encoding if schema else "")
            for schema, ch in read_channels_tolerant(path, f)
        }
    is_json = any(m == "json" and s in (SchemaEncoding.JSONSchema, "") for m, s in encodings)
    is_ros2 = any(m == "cdr" and s == SchemaEncoding.ROS2 for m, s in encodings)
    if is_json and is_ros2:
        raise LogError(path, "file", "both JSON and ROS 2 channels present; cannot choose a layout")
    if is_json:
        return "json"
    if is_ros2:
        return "ros2"
    found = ", ".join(sorted(f"{m}/{s or 'no schema'}" for m, s in encodings)) or "no channels"
    raise LogError(
        path,
        "file",
        f"unknown MCAP schema: need json/jsonschema or cdr/ros2msg channels, found {found}",
    )


def time_overflow(path: Path, topic: str, ns: int) -> LogError:
    """The error for a log time the int64 time base cannot hold (MCAP allows uint64)."""
    return LogError(
        path, "t", f"log time {ns} ns on {topic} is above 2^63 - 1 ns (year 2262): "
        "not a plausible time",
    )  # fmt: skip


def check_samples(path: Path, series: dict[str, Series]) -> None:
    """:class:`LogError` if a channel holds more than ``MAX_ROWS`` samples (after each batch)."""
    for name, s in series.items():
        if len(s.ns) > MAX_ROWS:
            raise too_many_rows(path, name, len(s.ns))


class Series:
    """Samples of one channel as it arrives: ns log times and values, appended per message.

    Typed arrays (``array('q')``, ``array('d')``) hold 16 bytes per sample, not
    the ~60 of Python lists of boxed numbers: a 1-hour 600 Hz log stays lean.
    """

    __slots__ = ("ns", "topic", "values")

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.ns = array("q")
        self.values = array("d")

    def append(self, ns: int, value: float) -> None:
        """Add one sample (``ns``: log time in ns; ``value``: SI units)."""
        self.ns.append(ns)
        self.values.append(value)

    def extend(self, ns: np.ndarray, values: np.ndarray) -> None:
        """Add many samples (int64 ns, float64 values)."""
        self.ns.frombytes(np.ascontiguousarray(ns, dtype=np.int64).tobytes())
        self.values.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())


def rate_hz(t: np.ndarray) -> float:
    """Sample rate (Hz) from the median interval of ``t`` (s); 0 for fewer than 2 samples."""
    if t.size < 2:
        return 0.0
    return float(1.0 / np.median(np.diff(t)))


def assemble(
    path: Path,
    base: Series,
    others: dict[str, Series],
    ingest: dict[str, str],
    mapping: Mapping = IDENTITY,
    max_periods: float = GAP_PERIODS,
) -> pd.DataFrame:
    """Put every channel on the time base of ``base`` (the theta topic), in SI.

    A channel whose log times equal the base's is used as it is (files from our
    writers: the round trip is exact). Any other channel is measured, so it is
    linearly interpolated (``numpy.interp``) at the base times; the run is
    trimmed to the span all channels cover (nothing is extrapolated). The rates
    found go into ``ingest["rate.<channel>"]`` (Hz) and the method into
    ``ingest[ALIGNMENT_KEY]`` (``Run.ingest``: what loading did).

    Raises:
        LogError: NaN/inf values, time not strictly increasing on any topic, a
            channel too sparse to align (median interval above ``max_periods``
            periods of the base), or no common time span.
    """
    base_ns = np.frombuffer(base.ns, dtype=np.int64)
    t = to_seconds(base_ns)
    check_increasing(path, base.topic, t)
    theta = np.frombuffer(base.values, dtype=np.float64)
    check_finite(path, "theta", theta, t)
    base_rate = rate_hz(t)
    ingest["rate.theta"] = f"{base_rate:.6g}"
    columns: dict[str, np.ndarray] = {"t": t, "theta": mapping.to_si("theta", theta)}
    interpolated: list[str] = []
    lo, hi = t[0], t[-1]
    for name, series in others.items():
        ns = np.frombuffer(series.ns, dtype=np.int64)
        values = np.frombuffer(series.values, dtype=np.float64)
        ts = to_seconds(ns)
        check_finite(path, name, values, ts)
        if values.size == 0:
            continue
        if ns.shape == base_ns.shape and np.array_equal(ns, base_ns):
            ingest[f"rate.{name}"] = f"{base_rate:.6g}"
            columns[name] = mapping.to_si(name, values)
            continue
        check_increasing(path, series.topic, ts)
        rate = rate_hz(ts)
        ingest[f"rate.{name}"] = f"{rate:.6g}"
        if values.size < 2 or (base_rate > 0 and rate * max_periods < base_rate):
            raise LogError(
                path,
                name,
                f"too sparse to align: {values.size} samples at {rate:.3g} Hz on "
                f"{series.topic}, theta at {base_rate:.3g} Hz (need at least 1/{max_periods:g} "
                "of theta's rate)",
            )
        lo, hi = max(lo, ts[0]), min(hi, ts[-1])
        columns[name] = (ts, mapping.to_si(name, values))  # interpolated below
        interpolated.append(f"{name} ({series.topic}, {rate:.4g} Hz)")
    if interpolated:
        keep = (t >= lo) & (t <= hi)
        if keep.sum() < 2:
            raise LogError(path, "t", "the channels have no common time span")
        if not keep.all():
            ingest["trimmed"] = (
                f"{int((~keep).sum())} theta samples outside the span of all channels dropped"
            )
        tk = t[keep]
        for name, col in list(columns.items()):
            if isinstance(col, tuple):
                columns[name] = np.interp(tk, col[0], col[1])
            else:
                columns[name] = col[keep]
        ingest[ALIGNMENT_KEY] = (
            f"linear interpolation onto {base.topic} times ({base_rate:.4g} Hz): "
            + ", ".join(interpolated)
        )
    return pd.DataFrame(columns)

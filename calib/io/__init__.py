"""Log input/output: read any supported log into a :class:`Run`, write a run back.

Formats, chosen by file name (case-insensitive):

- ``.csv``, ``.csv.gz``: :mod:`calib.io.csv_log`.
- ``.mcap``: JSON layout (:mod:`calib.io.mcap_json`, the default for writing)
  or ROS 2 layout (:mod:`calib.io.mcap_ros2`, ``format="ros2"``); on reading,
  the layout is detected from the schemas in the file.
- ``.db3`` (rosbag2 SQLite 3, read only) and rosbag2 folders:
  :mod:`calib.io.rosbag2`.

All channels are SI (s, rad, N m, N, m); see docs/data.md.
"""

from __future__ import annotations

from pathlib import Path

from calib.atomic import atomic_output
from calib.io._files import LOG_SUFFIXES, find_logs, log_sha256, require_file
from calib.io._mcap_common import detect_layout
from calib.io._timing import TimingWarning
from calib.io.checks import check_rig
from calib.io.csv_log import read_csv, write_csv
from calib.io.errors import LogError
from calib.io.limits import check_plausible
from calib.io.mapping import Mapping, load_mapping, with_time
from calib.io.mcap_json import read_mcap_json, write_mcap_json
from calib.io.mcap_ros2 import read_mcap_ros2, write_mcap_ros2
from calib.io.rosbag2 import read_db3, read_rosbag2
from calib.io.run import CHANNEL_UNITS, Run

__all__ = [
    "CHANNEL_UNITS",
    "LOG_SUFFIXES",
    "LogError",
    "Mapping",
    "Run",
    "TimingWarning",
    "find_logs",
    "load_mapping",
    "log_kind",
    "log_sha256",
    "read_rosbag2",
    "read_run",
    "with_time",
    "write_run",
]

_CSV_SUFFIXES = (".csv", ".csv.gz")
_MCAP_FORMATS = ("json", "ros2")


def log_kind(path: Path) -> str:
    """``"csv"``, ``"mcap"`` or ``"db3"`` from the file name; :class:`LogError` otherwise."""
    name = Path(path).name.lower()
    if name.endswith(_CSV_SUFFIXES):
        return "csv"
    if name.endswith(".mcap"):
        return "mcap"
    if name.endswith(".db3"):
        return "db3"
    raise LogError(path, "file", "unknown extension (expected .csv, .csv.gz, .mcap or .db3)")


def read_run(path: Path | str, mapping: Mapping | str | Path | None = None) -> Run:
    """Read a log into a :class:`Run` (SI units, ``t`` in s).

    Args:
        path: ``.csv``, ``.csv.gz``, ``.mcap``, ``.db3``, or a rosbag2 folder
            (``metadata.yaml`` beside its ``.mcap`` or ``.db3`` files), read as
            one log.
        mapping: a :class:`Mapping` or the path of a mapping file, for logs
            that use other names or units; its ``time`` chooses the time base of
            ROS 2 logs (receive times or header stamps, :mod:`calib.io._timing`).

    Raises:
        LogError: missing file, unknown extension, or any problem the format's
            reader finds (one line: ``"<path>: <channel or 'file'>: <reason>"``),
            including a ``rig: dual-worm`` log with one worm's channel missing,
            fewer than 2 samples, a sample rate or a value outside the plausible
            ranges of :mod:`calib.io.limits` (docs/data.md).
    """
    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    run = _read(path, mapping)
    check_rig(path, run.data, run.metadata)
    check_plausible(path, run.data)
    return run


def _read(path: Path, mapping: Mapping) -> Run:
    if path.is_dir():
        return read_rosbag2(path, mapping)
    require_file(path)
    kind = log_kind(path)
    if kind == "csv":
        return read_csv(path, mapping)
    if kind == "db3":
        return read_db3(path, mapping)
    if detect_layout(path) == "ros2":
        return read_mcap_ros2(path, mapping)
    if mapping.time == "header":
        raise LogError(path, "t", "the JSON layout has no header stamps; use --time log")
    return read_mcap_json(path, mapping)


def write_run(run: Run, path: Path | str, format: str | None = None) -> None:
    """Write ``run`` to ``path``, the format chosen by extension.

    Args:
        run: the run to write (SI units, ``t`` in s).
        path: ``.csv``, ``.csv.gz`` or ``.mcap``.
        format: for ``.mcap``, ``"json"`` (default) or ``"ros2"``; for CSV, None or
            ``"csv"``. MCAP files are written chunked with zstd compression.

    Raises:
        LogError: unknown extension or format, or a run the format cannot hold.
    """
    path = Path(path)
    kind = log_kind(path)
    if kind == "csv":
        if format not in (None, "csv"):
            raise LogError(path, "file", f"format {format!r} does not fit a CSV file name")
        writer = write_csv
    elif (format or "json") == "json":
        writer = write_mcap_json
    elif format == "ros2":
        writer = write_mcap_ros2
    else:
        raise LogError(path, "file", f"unknown MCAP format {format!r} (expected json or ros2)")
    # written beside the target and renamed: a failed write never leaves half a log
    with atomic_output(path) as tmp:
        try:
            writer(run, tmp)
        except LogError as exc:
            raise LogError(path, exc.channel, exc.reason) from None

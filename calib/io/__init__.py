"""Log input/output: read any supported log into a :class:`Run`, write a run back.

Formats, chosen by file name (case-insensitive):

- ``.csv``, ``.csv.gz``: :mod:`calib.io.csv_log`.
- ``.mcap``: JSON layout (:mod:`calib.io.mcap_json`, the default for writing)
  or ROS 2 layout (:mod:`calib.io.mcap_ros2`, ``format="ros2"``); on reading,
  the layout is detected from the schemas in the file.

All channels are SI (s, rad, N m, N, m); see docs/data.md.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pandas as pd
import yaml

from calib.atomic import atomic_output
from calib.io._files import require_file, sha256_file
from calib.io._mcap_common import detect_layout
from calib.io.checks import canonical_order, check_data
from calib.io.csv_log import read_csv, write_csv
from calib.io.errors import LogError
from calib.io.mapping import IDENTITY, Mapping, load_mapping
from calib.io.mcap_json import read_mcap_json, write_mcap_json
from calib.io.mcap_ros2 import read_mcap_ros2, write_mcap_ros2
from calib.io.run import CHANNEL_UNITS, Run

__all__ = [
    "CHANNEL_UNITS",
    "LogError",
    "Mapping",
    "Run",
    "load_mapping",
    "log_kind",
    "read_rosbag2",
    "read_run",
    "write_run",
]

_CSV_SUFFIXES = (".csv", ".csv.gz")
_MCAP_FORMATS = ("json", "ros2")


def log_kind(path: Path) -> str:
    """``"csv"`` or ``"mcap"`` from the file name; :class:`LogError` otherwise."""
    name = Path(path).name.lower()
    if name.endswith(_CSV_SUFFIXES):
        return "csv"
    if name.endswith(".mcap"):
        return "mcap"
    raise LogError(path, "file", "unknown extension (expected .csv, .csv.gz or .mcap)")


def read_run(path: Path | str, mapping: Mapping | str | Path | None = None) -> Run:
    """Read a log into a :class:`Run` (SI units, ``t`` in s).

    Args:
        path: ``.csv``, ``.csv.gz``, ``.mcap``, or a rosbag2 folder
            (``metadata.yaml`` beside its ``.mcap`` files), read as one log.
        mapping: a :class:`Mapping` or the path of a mapping file, for logs
            that use other names or units.

    Raises:
        LogError: missing file, unknown extension, or any problem the format's
            reader finds (one line: ``"<path>: <channel or 'file'>: <reason>"``).
    """
    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    if path.is_dir():
        return read_rosbag2(path, mapping)
    require_file(path)
    if log_kind(path) == "csv":
        return read_csv(path, mapping)
    if detect_layout(path) == "ros2":
        return read_mcap_ros2(path, mapping)
    return read_mcap_json(path, mapping)


def read_rosbag2(folder: Path, mapping: Mapping = IDENTITY) -> Run:
    """A rosbag2 folder as one log: its ``.mcap`` files in order, concatenated.

    The order is ``metadata.yaml``'s ``relative_file_paths`` when present, else by
    name. ``sha256`` covers the files' bytes in that order.
    """
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        raise LogError(folder, "file", "a folder must be a rosbag2 bag (no metadata.yaml)")
    try:
        info = yaml.safe_load(meta.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise LogError(
            meta, "file", f"unreadable rosbag2 metadata ({type(exc).__name__})"
        ) from None
    names = (info.get("rosbag2_bagfile_information") or {}).get("relative_file_paths") or []
    files = [folder / n for n in names] or sorted(folder.glob("*.mcap"))
    if not files:
        raise LogError(folder, "file", "rosbag2 folder without .mcap files")
    parts = [read_run(f, mapping) for f in files]
    data = pd.concat([p.data for p in parts], ignore_index=True)
    check_data(folder, canonical_order(data))
    digest = hashlib.sha256()
    for f in files:
        digest.update(bytes.fromhex(sha256_file(f)))
    metadata: dict[str, str] = {}
    ingest: dict[str, str] = {"files": ", ".join(f.name for f in files)}
    for p in parts:
        metadata.update(p.metadata)
        for k, v in p.ingest.items():
            ingest.setdefault(k, v)
    return Run(canonical_order(data), metadata, folder, digest.hexdigest(), ingest)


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

"""File helpers shared by the readers and the jobs: existence, finding logs, SHA-256.

:func:`log_sha256` is the one definition of a log's digest (``Run.sha256``):
the SHA-256 of a file's bytes, or for a rosbag2 folder the SHA-256 of its data
files' digests (32 bytes each) in the bag's order (:func:`bag_files`).
``metadata.yaml`` is not part of it: ``ros2 bag`` rewrites it (for example on
``reindex``) while the recorded messages stay the same.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import yaml

from calib.io.errors import LogError
from calib.io.limits import MAX_LOG_BYTES
from calib.safefile import MAX_YAML_BYTES, UnsafeFileError, check_regular, read_bounded
from calib.strict_yaml import StrictYAMLError, strict_load

_BLOCK = 1 << 20

#: Log file names the tool reads (case-insensitive).
LOG_SUFFIXES = (".csv", ".csv.gz", ".mcap", ".db3")
#: Data files of a rosbag2 folder, per storage plugin.
BAG_SUFFIXES = (".mcap", ".db3")
BAG_METADATA = "metadata.yaml"


def require_file(path: Path) -> None:
    """Raise :class:`LogError` unless ``path`` is a regular file of at most ``MAX_LOG_BYTES``.

    Symlinks are followed; a dangling link, a symlink loop, a FIFO or a device
    is refused before anything opens it (:mod:`calib.safefile`).
    """
    try:
        check_regular(path, MAX_LOG_BYTES)
    except UnsafeFileError as exc:
        raise LogError(path, "file", exc.reason) from None


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of the file's bytes (as stored, i.e. before any decompression).

    Raises:
        LogError: the file cannot be read (one line, never an ``OSError``).
    """
    h = hashlib.sha256()
    try:
        with path.open("rb") as f:
            while block := f.read(_BLOCK):
                h.update(block)
    except OSError as exc:
        raise LogError(path, "file", f"cannot read ({exc.strerror or exc})") from None
    return h.hexdigest()


def bag_info(folder: Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of a rosbag2 folder's ``metadata.yaml``.

    Raises:
        LogError: no ``metadata.yaml``, or one that cannot be read or parsed.
    """
    meta = folder / BAG_METADATA
    if not os.path.lexists(meta):
        raise LogError(folder, "file", "a folder must be a rosbag2 bag (no metadata.yaml)")
    try:
        doc = strict_load(read_bounded(meta, MAX_YAML_BYTES).decode("utf-8")) or {}
    except UnsafeFileError as exc:
        raise LogError(meta, "file", exc.reason) from None
    except StrictYAMLError as exc:
        raise LogError(meta, "file", f"unreadable rosbag2 metadata ({exc})") from None
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise LogError(
            meta, "file", f"unreadable rosbag2 metadata ({type(exc).__name__})"
        ) from None
    if not isinstance(doc, dict):
        raise LogError(meta, "file", f"rosbag2 metadata is a {type(doc).__name__}, not a mapping")
    info = doc.get("rosbag2_bagfile_information")
    if info is None:
        return {}
    if not isinstance(info, dict):
        raise LogError(meta, "rosbag2_bagfile_information", "not a mapping")
    return info


def bag_files(folder: Path) -> list[Path]:
    """The data files of a rosbag2 folder, in order.

    ``metadata.yaml``'s ``relative_file_paths`` when it lists them, else the
    ``.mcap`` and ``.db3`` files by name.

    Raises:
        LogError: not a rosbag2 folder, unreadable metadata, no data file, or a
            listed file that is missing.
    """
    info = bag_info(folder)
    names = info.get("relative_file_paths") or []
    meta = folder / BAG_METADATA
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise LogError(meta, "relative_file_paths", "not a list of file names")
    files = [folder / n for n in names] or sorted(
        p for p in folder.iterdir() if p.is_file() and p.name.lower().endswith(BAG_SUFFIXES)
    )
    if not files:
        raise LogError(folder, "file", "rosbag2 folder without .mcap or .db3 files")
    for f in files:
        if not os.path.lexists(f):
            raise LogError(f, "file", f"listed in {meta} but not there")
        if not f.name.lower().endswith(BAG_SUFFIXES):
            raise LogError(f, "file", f"listed in {meta}: not a .mcap or .db3 file")
        require_file(f)
    return files


def log_sha256(path: Path | str) -> str:
    """The digest of a log, as :class:`calib.io.Run` ``.sha256`` holds it (module docstring).

    Raises:
        LogError: missing or unreadable file, or a folder that is not a rosbag2 bag.
    """
    path = Path(path)
    if path.is_dir():
        digest = hashlib.sha256()
        for f in bag_files(path):
            digest.update(bytes.fromhex(sha256_file(f)))
        return digest.hexdigest()
    require_file(path)
    return sha256_file(path)


def is_bag_folder(folder: Path, files: list[str]) -> bool:
    """True if ``files`` (the names in ``folder``) make it a rosbag2 bag."""
    return BAG_METADATA in files and any(f.lower().endswith(BAG_SUFFIXES) for f in files)


def find_logs(folder: Path) -> list[Path]:
    """Log files and rosbag2 folders in ``folder`` and below, sorted by name.

    A rosbag2 folder is one log (its files are not listed on their own); hidden
    files and folders are left out.
    """
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        r = Path(root)
        if is_bag_folder(r, files):
            found.append(r)
            dirs[:] = []
            continue
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [r / f for f in files
                  if f.lower().endswith(LOG_SUFFIXES) and not f.startswith(".")]  # fmt: skip
    return sorted(found)

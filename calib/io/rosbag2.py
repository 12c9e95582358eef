"""rosbag2 bags: folders (``metadata.yaml`` beside its data files) and ``.db3`` files.

A folder is one log: its data files (``.mcap`` or ``.db3``) are read in the
bag's order (:func:`calib.io._files.bag_files`) and concatenated, and its
``sha256`` is :func:`calib.io._files.log_sha256`'s. The ``custom_data`` of
``metadata.yaml`` (rosbag2 Iron and later) is metadata of the run, like the
``calib`` metadata record of an MCAP file.

``.db3`` files (SQLite 3, the rosbag2 default before Jazzy) are read with the
``rosbags`` library (no ROS installation needed). Messages are collected per
topic as the MCAP reader does: the fixed-layout fast path decodes a batch of
JointState / WrenchStamped messages with one numpy view (:mod:`calib.io._cdr`),
``rosbags``'s own CDR decoder is the fallback. A ``.db3`` has no metadata
records. A bag that cannot be read this way (compressed, corrupt, an unknown
message type) gets one line that says how to convert it to MCAP.
"""

from __future__ import annotations

import sqlite3
import struct
from array import array
from pathlib import Path
from typing import Any

import pandas as pd

from calib.io._files import bag_files, bag_info, require_file, sha256_file
from calib.io.checks import canonical_order, check_data
from calib.io.errors import LogError
from calib.io.mapping import IDENTITY, Mapping
from calib.io.mcap_ros2 import _BATCH, TOPIC_TYPES, _Collector, sources
from calib.io.run import Run

#: What to do with a bag this tool cannot read.
CONVERT = (
    "convert it to MCAP: rosbags-convert --src BAG --dst BAG-mcap --dst-storage mcap "
    "(or ros2 bag convert with storage_id: mcap)"
)


def _unreadable(path: Path, exc: BaseException) -> LogError:
    first = str(exc).splitlines()[0] if str(exc) else ""
    return LogError(path, "file", f"cannot read the .db3 bag ({type(exc).__name__}: {first}); "
                    + CONVERT)  # fmt: skip


def read_db3(path: Path, mapping: Mapping = IDENTITY) -> Run:
    """Read a rosbag2 SQLite 3 file (``.db3``) in docs/data.md's ROS 2 layout.

    Times are the recorder's receive times (the ``timestamp`` column), or the
    header stamps with ``mapping.time == "header"``; channels as for
    :func:`calib.io.mcap_ros2.read_mcap_ros2`.

    Raises:
        LogError: missing file, a bag that does not open or decode (with how to
            convert it), a topic of an unexpected type, the reader's checks.
    """
    path = Path(path)
    require_file(path)
    digest = sha256_file(path)
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.LATEST)
    collect = _Collector(path, sources(mapping), mapping)
    batches: dict[int, tuple[str, str, array, list[bytes]]] = {}

    def flush(conn_id: int) -> None:
        topic, msgtype, times, datas = batches.pop(conn_id)

        def decode(raw: bytes) -> Any:
            return typestore.deserialize_cdr(raw, msgtype)

        collect.handle_batch(topic, msgtype, times, datas, decode)

    try:
        with Reader(path) as reader:
            wanted = [c for c in reader.connections if c.topic in collect.by_topic]
            for c in wanted:
                expected = TOPIC_TYPES.get(c.topic)
                if (expected is not None and c.msgtype not in expected) or (
                    c.ext.serialization_format != "cdr"
                ):
                    want = expected[0] if expected else "a ROS 2 message"
                    fmt = c.ext.serialization_format
                    raise LogError(
                        path, c.topic, f"unknown type {c.msgtype} ({fmt}); expected {want} (cdr)"
                    )
            for conn, ns, raw in reader.messages(wanted):
                batch = batches.get(conn.id)
                if batch is None:
                    batch = batches[conn.id] = (conn.topic, conn.msgtype, array("q"), [])
                batch[2].append(ns)
                batch[3].append(bytes(raw))
                if len(batch[3]) >= _BATCH:
                    flush(conn.id)
            for conn_id in list(batches):
                flush(conn_id)
    except LogError:
        raise
    except (ReaderError, sqlite3.Error, OSError, KeyError, ValueError, IndexError,
            struct.error, AttributeError) as exc:  # fmt: skip
        raise _unreadable(path, exc) from None
    ingest: dict[str, str] = {}
    data = collect.assemble(ingest)
    return Run(data=data, metadata={}, source=path, sha256=digest, ingest=ingest)


def read_rosbag2(folder: Path, mapping: Mapping = IDENTITY) -> Run:
    """A rosbag2 folder as one log: its data files in order, concatenated (module doc).

    Raises:
        LogError: not a bag, unreadable or compressed (with how to convert), or
            any problem of its files.
    """
    from calib.io import read_run
    from calib.io._files import log_sha256

    folder = Path(folder)
    info = bag_info(folder)
    compression = info.get("compression_format") or ""
    if compression:
        raise LogError(
            folder, "file", f"compressed rosbag2 bag ({compression}, "
            f"{info.get('compression_mode') or 'file'} mode) cannot be read; {CONVERT}",
        )  # fmt: skip
    files = bag_files(folder)
    parts = [read_run(f, mapping) for f in files]
    data = pd.concat([p.data for p in parts], ignore_index=True)
    check_data(folder, canonical_order(data))
    custom = info.get("custom_data")
    metadata: dict[str, str] = {}
    ingest: dict[str, str] = {"files": ", ".join(f.name for f in files)}
    for p in parts:
        metadata.update(p.metadata)
        for k, v in p.ingest.items():
            ingest.setdefault(k, v)
    if isinstance(custom, dict):
        metadata.update({str(k): str(v) for k, v in custom.items()})
    return Run(canonical_order(data), metadata, folder, log_sha256(folder), ingest)

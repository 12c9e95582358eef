"""MCAP logs in docs/data.md's JSON layout (``message_encoding: json``, schema ``jsonschema``).

Topics and keys (each message a flat JSON object; keys are channel names, values
numbers in SI units):

=================  ==============================================================
``/joint/state``   ``theta`` (rad); ``phi_alpha``, ``phi_beta``, ``theta_d`` (rad)
``/joint/torque``  ``tau_m_alpha``, ``tau_m_beta`` (N m)
``/joint/user``    ``tau_u`` (N m)
``/joint/static``  ``f_tip`` (N), ``d_tip`` (m), ``d_axial`` (m)
=================  ==============================================================

The writer registers a topic only if the run has one of its channels, and puts
only the channels the run has in its messages and schema. ``t`` is not a key: it
is the log time (= publish time) ``round(t * 1e9)`` ns, and reads back as
``log_time / 1e9`` s. ``Run.metadata`` goes into one MCAP metadata record named
``calib``. Each channel's MCAP channel metadata maps key -> unit.

The reader accepts any JSON channel, takes canonical keys from it (other keys
are ignored; a key on two topics is an error), and puts every channel on the
time base of the topic that carries ``theta`` (see
:func:`calib.io._mcap_common.assemble`). Columns come back in canonical order
(:data:`calib.io.run.CHANNEL_UNITS`).
"""

from __future__ import annotations

import json
import math
from array import array
from operator import itemgetter
from pathlib import Path

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer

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
from calib.io._mcap_iter import iter_chunk_spans, iter_messages, read_metadata_tolerant
from calib.io.checks import canonical_order, check_data
from calib.io.errors import LogError
from calib.io.mapping import IDENTITY, Mapping
from calib.io.run import CHANNEL_UNITS, Run

#: topic -> (schema name, channel keys in message order)
TOPICS: dict[str, tuple[str, tuple[str, ...]]] = {
    "/joint/state": ("calib.JointState", ("theta", "phi_alpha", "phi_beta", "theta_d")),
    "/joint/torque": ("calib.JointTorque", ("tau_m_alpha", "tau_m_beta")),
    "/joint/user": ("calib.JointUser", ("tau_u",)),
    "/joint/static": ("calib.JointStatic", ("f_tip", "d_tip", "d_axial")),
}

#: The topic whose log times are the run's time base.
THETA_TOPIC = "/joint/state"


def json_schema(topic: str, keys: list[str]) -> bytes:
    """JSON Schema (draft 2020-12) of a message on ``topic`` carrying ``keys``."""
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": topic,
        "type": "object",
        "properties": {
            k: {"type": "number", "description": f"{k} [{CHANNEL_UNITS[k]}]"} for k in keys
        },
        "required": keys,
    }
    return json.dumps(schema, separators=(",", ":")).encode()


def write_mcap_json(
    run: Run,
    path: Path,
    compression: Compression = "zstd",
    chunked: bool = True,
) -> None:
    """Write ``run`` as an MCAP file in the JSON layout.

    Args:
        run: the run; ``t`` in s (>= 0), channels in SI units.
        path: output ``.mcap`` file.
        compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``
            (ignored when ``chunked`` is False).
        chunked: group messages in (compressed) chunks with message indexes.

    Raises:
        LogError: the run fails :func:`calib.io.checks.check_data`, has negative
            times, or samples closer than 1 ns.
    """
    path = Path(path)
    check_data(path, run.data)
    ctype = compression_type(path, compression)
    data = run.data
    ns = to_ns(path, data["t"].to_numpy(dtype=np.float64)).tolist()
    with path.open("wb") as f:
        writer = Writer(f, compression=ctype, use_chunking=chunked)
        writer.start(profile="", library="calib.io.mcap_json")
        plan: list[tuple[int, list[str], list[list[float]]]] = []
        for topic, (schema_name, all_keys) in TOPICS.items():
            keys = [k for k in all_keys if k in data.columns]
            if not keys:
                continue
            schema_id = writer.register_schema(
                schema_name, SchemaEncoding.JSONSchema, json_schema(topic, keys)
            )
            channel_id = writer.register_channel(
                topic,
                MessageEncoding.JSON,
                schema_id,
                metadata={k: CHANNEL_UNITS[k] for k in keys},
            )
            plan.append((channel_id, keys, [data[k].to_numpy(np.float64).tolist() for k in keys]))
        writer.add_metadata(METADATA_NAME, string_map(run.metadata))
        dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
        for i, stamp in enumerate(ns):
            for channel_id, keys, cols in plan:
                payload = dumps({k: col[i] for k, col in zip(keys, cols, strict=True)})
                writer.add_message(
                    channel_id,
                    log_time=stamp,
                    data=payload.encode(),
                    publish_time=stamp,
                    sequence=i,
                )
        writer.finish()


def _number(path: Path, key: str, value: object, topic: str, ns: int) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise LogError(path, key, f"non-numeric value {value!r} on {topic} at t={ns / 1e9!r} s")
    try:
        out = float(value)
    except OverflowError:  # a JSON integer beyond float64 (10**400)
        raise LogError(
            path, key, f"integer of {int(value).bit_length()} bits on {topic} at "
            f"t={ns / 1e9!r} s is beyond the float64 range",
        ) from None  # fmt: skip
    if not math.isfinite(out):
        kind = "NaN" if math.isnan(out) else "infinite"
        raise LogError(path, key, f"{kind} value on {topic} at t={ns / 1e9!r} s")
    return out


_BATCH = 65536  # messages decoded per json.loads call


def _decode_batch(
    path: Path,
    topic: str,
    times: array,
    datas: list[bytes],
    series: dict[str, Series],
    mapped: dict[tuple[str, str], str],
    by_key: set[str],
) -> None:
    """Decode many messages of one topic with one ``json.loads`` (C speed).

    Messages that all carry the same keys take the fast path; anything unusual
    (invalid JSON, a non-object, differing keys, a non-numeric value) is
    replayed message by message so that the error names the exact sample.
    """
    joined = b"[" + b",".join(datas) + b"]"
    try:
        # JSON booleans would pass as 1.0/0.0 through numpy: leave them to the slow path
        objs = None if b"true" in joined or b"false" in joined else json.loads(joined)
    except (ValueError, UnicodeDecodeError):
        objs = None
    # (set(map(...)): the per-message checks at C speed)
    if objs is not None and set(map(type, objs)) == {dict}:
        keys = list(objs[0])
        n0 = len(keys)
        if set(map(len, objs)) == {n0}:
            try:
                cols = {k: list(map(itemgetter(k), objs)) for k in keys}
            except KeyError:
                cols = None
            if cols is not None:
                ns = np.frombuffer(times, dtype=np.int64)
                for key, col in cols.items():
                    name = mapped.get((topic, key)) or (key if key in by_key else None)
                    if name is None:
                        continue
                    try:
                        values = np.array(col)
                    except ValueError:  # ragged lists
                        break
                    if values.dtype.kind not in "fi" or values.ndim != 1:
                        break  # a string, null, list...: the slow path names it
                    _series(path, series, name, topic).extend(ns, values)
                else:
                    return
    # slow path: exact errors (and any key layout)
    for ns, data in zip(times, datas, strict=True):
        try:
            obj = json.loads(data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogError(path, topic, f"message is not valid JSON ({exc})") from exc
        if not isinstance(obj, dict):
            raise LogError(path, topic, "message is not a JSON object")
        for key, value in obj.items():
            name = mapped.get((topic, key)) or (key if key in by_key else None)
            if name is not None:
                _series(path, series, name, topic).append(ns, _number(path, name, value, topic, ns))


def _series(path: Path, series: dict[str, Series], name: str, topic: str) -> Series:
    s = series.get(name)
    if s is None:
        s = series[name] = Series(topic)
    elif s.topic != topic:
        raise LogError(path, name, f"channel on two topics, {s.topic} and {topic}")
    return s


def read_mcap_json(path: Path, mapping: Mapping = IDENTITY) -> Run:
    """Read an MCAP file in the JSON layout (``mapping``: other topics/keys/units).

    Returns:
        Run with float64 channels in SI units on the ``theta`` topic's time base
        (``t = log_time / 1e9`` s), the ``calib`` metadata record as ``metadata``,
        ``source`` = ``path``, ``sha256`` = hex digest of the file's bytes.

    Raises:
        LogError: missing or corrupt file, no ``theta``, a non-object message,
            non-numeric or non-finite value, duplicate or decreasing times.
    """
    path = Path(path)
    require_file(path)
    digest = sha256_file(path)
    ingest: dict[str, str] = {}
    series: dict[str, Series] = {}
    # (topic, key) -> channel for mapped channels; unmapped ones by their own key
    mapped = {(cm.topic, cm.field or c): c for c, cm in mapping.channels.items() if cm.topic}
    by_key = {c for c in CHANNEL_UNITS if c != "t"} - {c for _, c in mapped.items()}
    batches: dict[str, tuple[array, list[bytes]]] = {}

    def flush(topic: str) -> None:
        times, datas = batches.pop(topic)
        _decode_batch(path, topic, times, datas, series, mapped, by_key)
        check_samples(path, series)

    with mcap_errors(path), path.open("rb") as f:
        metadata = read_metadata_tolerant(path, f, METADATA_NAME)
        spans = iter_chunk_spans(path, f)
        # an indexed file in time order (any recorder's): whole chunks at a time,
        # each topic's payloads sliced out of the chunk in one go (about 3x faster)
        for known, buf, ids, times, starts, stops in spans or ():
            json_topic = {cid: ch.topic for cid, (_s, ch) in known.items()
                          if ch.message_encoding == MessageEncoding.JSON}  # fmt: skip
            present, first = np.unique(ids, return_index=True)  # by first appearance
            here = [c for c in present[np.argsort(first)].tolist() if c in json_topic]
            for topic in dict.fromkeys(json_topic[c] for c in here):
                # the topic's messages (of all its channels) in the chunk's order
                sel = np.flatnonzero(np.isin(ids, [c for c in here if json_topic[c] == topic]))
                batch = batches.get(topic)
                if batch is None:
                    batch = batches[topic] = (array("q"), [])
                batch[0].extend(times[sel].tolist())
                a, b = starts[sel].tolist(), stops[sel].tolist()
                batch[1].extend([buf[a[k] : b[k]] for k in range(len(a))])
                if len(batch[1]) >= _BATCH:
                    flush(topic)
        for _schema, channel, message in () if spans is not None else iter_messages(path, f):
            if channel.message_encoding != MessageEncoding.JSON:
                continue
            batch = batches.get(channel.topic)
            if batch is None:
                batch = batches[channel.topic] = (array("q"), [])
            try:
                batch[0].append(message.log_time)
            except OverflowError:
                raise time_overflow(path, channel.topic, message.log_time) from None
            batch[1].append(message.data)
            if len(batch[1]) >= _BATCH:
                flush(channel.topic)
        for topic in list(batches):
            flush(topic)
    if "theta" not in series:
        have = ", ".join(series) or "none"
        raise LogError(path, "theta", f"missing channel (channels present: {have})")
    base = series.pop("theta")
    data = canonical_order(assemble(path, base, series, ingest, mapping))
    check_data(path, data)
    return Run(data=data, metadata=metadata, source=path, sha256=digest, ingest=ingest)

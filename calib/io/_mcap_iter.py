"""Read the messages (and metadata) of an MCAP file, finished or cut off.

A recorder that crashes or loses power leaves an MCAP file without its summary
section, footer and trailing magic. The issue asks that "a file cut off before
its summary must still read what it has, or fail with a clear message if it is
cut mid-record". :func:`iter_messages` does that. What happens, case by case:

Finished file with chunk indexes (a ``ros2 bag record -s mcap`` file, a file from
:func:`calib.io.write_run`)
    The chunks are located through the summary (``make_reader(f,
    validate_crcs=True).get_summary()``); messages come in **log-time order**,
    ties in file order, exactly as ``McapReader.iter_messages(topics,
    log_time_order=True)`` gives them. When the chunks follow each other in
    time (chunk ``k + 1`` starts no earlier than chunk ``k`` ends, the case for
    any recorder), the chunks are read in file order and each one is parsed by
    this module with ``struct`` (and sorted by log time only if its messages
    are out of order), because the library's heap of Python objects costs about
    8 us per message, 50-60 s on a 1-hour 600 Hz log (this: about 1.5 us);
    otherwise the library's own ``iter_messages`` does the merge. Either way the
    summary's CRC (from the footer) and each chunk's uncompressed CRC are
    checked, and chunks without a wanted topic (per the chunk index) are skipped.

Anything else -- a finished file without a summary section or without chunk
indexes (for example unchunked), a file cut off at a record boundary
    Read front to back with :class:`mcap.stream_reader.StreamReader`, which also
    checks the data-section CRC of the ``DataEnd`` record when it is non-zero;
    chunks are decompressed, CRC-checked and parsed one at a time as above.
    Messages come in **file order** (recorders write in time order; a consumer
    that needs log-time order here must sort, as ``make_reader`` would have by
    loading the whole file into a list). A file that ends exactly after a
    complete record yields every message it holds and raises nothing, as does
    one that ends anywhere after its ``DataEnd`` record (in the summary, footer
    or trailing magic: every message is there). ``make_reader`` cannot read a
    file without a footer at all: it takes the last 37 bytes for the footer and
    fails on whatever is there.

A file cut in the middle of a record
    (including inside a chunk, whose messages are then all lost: a chunk is
    compressed as a whole) yields the messages before that record, then raises
    :class:`~calib.io.errors.LogError` (one line), for example::

        run.mcap: file: truncated MCAP: cut in the middle of a record at byte 1048611
        (CHUNK record of 512338 bytes, the file ends at byte 1311232); 21600 messages
        before it

Corrupt data
    A chunk, data-section or summary CRC mismatch, a chunk that does not decompress, a
    record that does not parse, a message on a channel never defined:
    :class:`~calib.io.errors.LogError` naming the file and the byte offset.

``f`` must be seekable (a file opened ``"rb"``); the functions seek in it
freely. Per message they allocate only what the mcap library would yield (the
``(schema, channel, message)`` tuple, the :class:`mcap.records.Message` and its
``data`` bytes). Messages outside chunks in a file that also has chunk indexes
are not read (as with ``make_reader``).

:func:`read_metadata_tolerant` finds the metadata records the same way: through
the summary's metadata index when there is one, otherwise by a scan of the
record headers that seeks past everything that is not metadata (no chunk is
read or decompressed), stopping quietly at a truncation.
:func:`read_channels_tolerant` lists the channels (for choosing a layout): from
the summary if it has them, else by a front-to-back read as above that builds no
message.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import struct
import zlib
from array import array
from collections.abc import Iterator
from operator import attrgetter
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader, make_reader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.summary import Summary
from numba import njit

from calib.io.errors import LogError

__all__ = [
    "MAGIC",
    "iter_chunk_spans",
    "iter_messages",
    "read_channels_tolerant",
    "read_metadata_tolerant",
]

#: The 8 bytes an MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"

# Footer record (opcode, length, summary_start, summary_offset_start, summary_crc)
# followed by the trailing magic: the last 37 bytes of a finished file.
_TAIL = struct.Struct("<BQQQI8s")
_FOOTER_LENGTH = 8 + 8 + 4
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
# Message record: opcode, length, channel_id, sequence, log_time, publish_time, then data
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - _RECORD_HEAD.size  # 22 bytes before the data

# What the mcap library and its codecs raise on bytes that do not parse.
_BAD_BYTES: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    zlib.error,
    ValueError,  # includes CRCValidationError and UnicodeDecodeError
    KeyError,
    IndexError,
    RuntimeError,  # lz4
    MemoryError,
    EOFError,
    OverflowError,  # a record length beyond an index (a flipped length field)
)
try:
    import zstandard

    _BAD_BYTES = (*_BAD_BYTES, zstandard.ZstdError)
except ImportError:  # pragma: no cover - zstandard is a dependency
    zstandard = None
try:
    import lz4.frame as lz4_frame
except ImportError:  # pragma: no cover - lz4 is a dependency
    lz4_frame = None

Item = tuple[Schema | None, Channel, Message]

_MESSAGE_FIELDS = ["channel_id", "log_time", "data", "publish_time", "sequence"]
if [f.name for f in dataclasses.fields(Message)] == _MESSAGE_FIELDS:
    _new_message = Message  # positional: twice as fast as by keyword
else:  # pragma: no cover - another mcap version's field order

    def _new_message(
        channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> Message:
        return Message(
            channel_id=channel_id,
            log_time=log_time,
            data=data,
            publish_time=publish_time,
            sequence=sequence,
        )


def _late(path: Path, log_time: int, topic: str) -> LogError:
    return LogError(path, "t", f"log time {log_time} ns on {topic} is above 2^63 - 1 ns "
                    "(year 2262): not a plausible time")  # fmt: skip


def _corrupt(path: Path, where: str, exc: BaseException) -> LogError:
    if isinstance(exc, CRCValidationError):
        return LogError(path, "file", f"corrupt MCAP: {where}: {exc}")
    return LogError(path, "file", f"corrupt MCAP: {where} ({type(exc).__name__}: {exc})")


def _size(f: BinaryIO) -> int:
    return f.seek(0, io.SEEK_END)


def _check_magic(path: Path, f: BinaryIO, size: int) -> None:
    f.seek(0)
    head = f.read(len(MAGIC))
    if head == MAGIC:
        return
    if size == 0:
        raise LogError(path, "file", "empty file (0 bytes), not an MCAP file")
    if MAGIC.startswith(head):
        raise LogError(path, "file", f"truncated MCAP: {size} bytes, cut inside the leading magic")
    raise LogError(path, "file", f"not an MCAP file (bad magic {head!r})")


def _footer(f: BinaryIO, size: int) -> Footer | None:
    """The footer of a finished file (footer record + trailing magic), else None."""
    if size < len(MAGIC) + _TAIL.size:
        return None
    f.seek(size - _TAIL.size)
    opcode, length, start, offset_start, crc, magic = _TAIL.unpack(f.read(_TAIL.size))
    if magic != MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_LENGTH:
        return None
    return Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc)


def _summary(path: Path, f: BinaryIO) -> tuple[SeekingReader, Summary] | None:
    """The reader and summary of a finished file that has a summary section, else None."""
    size = _size(f)
    _check_magic(path, f, size)
    footer = _footer(f, size)
    if footer is None or footer.summary_start == 0:
        return None
    if footer.summary_crc:
        # the CRC covers the summary section and the footer up to its CRC field
        tail = size - _TAIL.size
        f.seek(footer.summary_start)
        section = f.read(max(tail - footer.summary_start, 0))
        f.seek(tail)
        crc = zlib.crc32(f.read(_TAIL.size - 4 - len(MAGIC)), zlib.crc32(section))
        if crc != footer.summary_crc:
            raise LogError(
                path,
                "file",
                f"corrupt MCAP: summary section at byte {footer.summary_start} fails its CRC "
                f"check (expected {footer.summary_crc:#010x}, computed {crc:#010x})",
            )
    try:
        f.seek(0)
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
    except _BAD_BYTES as exc:
        raise _corrupt(path, f"summary section at byte {footer.summary_start}", exc) from exc
    if summary is None or not isinstance(reader, SeekingReader):
        return None
    return reader, summary


class _Channels:
    """Schemas and channels seen so far, and where each channel's messages go."""

    def __init__(self, path: Path, topics: list[str] | None) -> None:
        self.path = path
        self.wanted = None if topics is None else frozenset(topics)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, tuple[Schema | None, Channel]] = {}
        # channel id -> (schema, channel) if its messages are wanted, else False
        self.routes: dict[int, tuple[Schema | None, Channel] | bool] = {}

    def define(self, record: Schema | Channel) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
            return
        schema = None
        if record.schema_id:
            schema = self.schemas.get(record.schema_id)
            if schema is None:
                raise LogError(
                    self.path,
                    "file",
                    f"corrupt MCAP: channel {record.topic!r} refers to schema id "
                    f"{record.schema_id}, which is not defined before it",
                )
        self.channels[record.id] = (schema, record)
        wanted = self.wanted is None or record.topic in self.wanted
        self.routes[record.id] = (schema, record) if wanted else False

    def unknown(self, channel_id: int, where: int) -> LogError:
        return LogError(
            self.path,
            "file",
            f"corrupt MCAP: a message in the record at byte {where} is on channel id "
            f"{channel_id}, which is not defined before it",
        )


def _decompress(path: Path, chunk: Chunk, where: int) -> bytes:
    """A chunk's records, decompressed and CRC-checked (as mcap.stream_reader does it)."""
    compression = chunk.compression
    try:
        if compression == "zstd" and zstandard is not None:
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif compression == "lz4" and lz4_frame is not None:
            data = lz4_frame.decompress(chunk.data)
        elif compression == "":
            data = chunk.data
        else:
            raise LogError(
                path, "file", f"MCAP chunk at byte {where}: unsupported compression {compression!r}"
            )
    except _BAD_BYTES as exc:
        raise _corrupt(path, f"chunk at byte {where} does not decompress", exc) from exc
    if len(data) != chunk.uncompressed_size:
        raise LogError(
            path,
            "file",
            f"corrupt MCAP: chunk at byte {where} holds {len(data)} bytes, "
            f"its header says {chunk.uncompressed_size}",
        )
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogError(
            path,
            "file",
            f"corrupt MCAP: chunk at byte {where} fails its CRC check "
            f"(expected {chunk.uncompressed_crc:#010x}, computed {zlib.crc32(data):#010x})",
        )
    return data


def _other_record(buf: bytes, pos: int, end: int, channels: _Channels) -> int:
    """Skip a chunk's non-message record at ``pos``, defining it if a schema or channel.

    Returns the offset after it. Raises ValueError for a record past the chunk's end.
    """
    opcode, length = _RECORD_HEAD.unpack_from(buf, pos)
    body = pos + _RECORD_HEAD.size
    stop = body + length
    if stop > end:
        raise ValueError(f"record of length {length} at chunk offset {body - 9}")
    if opcode == Opcode.SCHEMA or opcode == Opcode.CHANNEL:
        stream = ReadDataStream(io.BytesIO(buf[body:stop]))
        channels.define((Schema if opcode == Opcode.SCHEMA else Channel).read(stream))
    return stop


def _chunk_items(
    path: Path, buf: bytes, where: int, channels: _Channels, sort: bool
) -> tuple[list[Item], int]:
    """The wanted messages of one decompressed chunk, and the count of all its messages.

    In file order, or (``sort``) in log-time order, ties in file order.
    """
    items: list[Item] = []
    append = items.append
    routes = channels.routes
    unpack_message = _MESSAGE_HEAD.unpack_from
    new_message = _new_message
    # plain ints in locals: this loop runs once per message
    message_op, head, fixed, data_at = int(Opcode.MESSAGE), 9, _MESSAGE_FIXED, _MESSAGE_HEAD.size
    end = len(buf)
    pos = 0
    last = -1
    ordered = True
    count = 0
    try:
        while pos < end:
            if buf[pos] == message_op:
                _, length, channel_id, sequence, log_time, publish_time = unpack_message(buf, pos)
                stop = pos + head + length
                if length < fixed or stop > end:
                    raise ValueError(f"message record of length {length} at chunk offset {pos}")
                count += 1
                route = routes.get(channel_id)
                if route:
                    append(
                        (
                            route[0],  # type: ignore[index]
                            route[1],  # type: ignore[index]
                            new_message(
                                channel_id,
                                log_time,
                                buf[pos + data_at : stop],
                                publish_time,
                                sequence,
                            ),
                        )
                    )
                    if log_time < last:
                        ordered = False
                    last = log_time
                elif route is None:
                    raise channels.unknown(channel_id, where)
                pos = stop
                continue
            pos = _other_record(buf, pos, end, channels)
    except LogError:
        raise
    except _BAD_BYTES as exc:
        raise _corrupt(path, f"chunk at byte {where}", exc) from exc
    if sort and not ordered:
        items.sort(key=lambda item: item[2].log_time)  # stable: ties stay in file order
    return items, count


def _schemas_complete(summary: Summary) -> bool:
    """True if the summary holds the schema of every channel it lists.

    A writer may repeat the channels in the summary but not the schemas (the mcap
    library's ``Writer(repeat_schemas=False)``): the file is valid, and the schemas
    are in the data section, so it is read front to back like a file without one.
    """
    return all(ch.schema_id == 0 or ch.schema_id in summary.schemas
               for ch in summary.channels.values())  # fmt: skip


@njit(cache=True, nogil=True)
def _scan_messages(buf):  # pragma: no cover - compiled
    """Record heads of a decompressed chunk: (ok, opcode, start, length, channel, log time).

    ``ok`` is False when anything but message records is there or a record does not
    fit: the caller then reads the chunk record by record (exact errors, definitions).
    """
    n = buf.size
    cap = n // 31 + 1
    start = np.empty(cap, np.int64)
    length = np.empty(cap, np.int64)
    chan = np.empty(cap, np.int64)
    when = np.empty(cap, np.int64)
    k = 0
    pos = 0
    while pos < n:
        if buf[pos] != 0x05 or pos + 31 > n:
            return False, start[:0], length[:0], chan[:0], when[:0]
        ln = np.uint64(0)
        t = np.uint64(0)
        for b in range(8):
            ln |= np.uint64(buf[pos + 1 + b]) << np.uint64(8 * b)
            t |= np.uint64(buf[pos + 15 + b]) << np.uint64(8 * b)
        if ln < 22 or ln > np.uint64(n - pos - 9) or t > np.uint64(2**63 - 1):
            return False, start[:0], length[:0], chan[:0], when[:0]
        start[k] = pos
        length[k] = np.int64(ln)
        chan[k] = np.int64(buf[pos + 9]) | (np.int64(buf[pos + 10]) << 8)
        when[k] = np.int64(t)
        k += 1
        pos += 9 + np.int64(ln)
    return True, start[:k], length[:k], chan[:k], when[:k]


def _chunk_spans(path: Path, buf: bytes, where: int, channels: _Channels) -> tuple:
    """:func:`_chunk_items` without a record per message: the wanted messages of one
    decompressed chunk as arrays (channel id, log time, payload start and stop in
    ``buf``), in log-time order, ties in file order (as ``_chunk_items(sort=True)``)."""
    ok, at, length, chan, when = _scan_messages(np.frombuffer(buf, dtype=np.uint8))
    if ok:  # only messages (the usual chunk): routes checked per channel, not per message
        routes = channels.routes
        ids = np.unique(chan).tolist()
        unknown = [c for c in ids if routes.get(c) is None]
        if unknown:
            first = int(chan[np.flatnonzero(np.isin(chan, unknown))[0]])
            raise channels.unknown(first, where)
        keep = np.isin(chan, [c for c in ids if routes[c]])
        out = [chan[keep], when[keep], at[keep] + _MESSAGE_HEAD.size, at[keep] + 9 + length[keep]]
        if out[1].size > 1 and np.any(np.diff(out[1]) < 0):
            order = np.argsort(out[1], kind="stable")  # ties stay in file order
            out = [a[order] for a in out]
        return tuple(out)
    ids, times, starts, stops = array("q"), array("q"), array("q"), array("q")
    routes = channels.routes
    unpack_message = _MESSAGE_HEAD.unpack_from
    message_op, head, fixed, data_at = int(Opcode.MESSAGE), 9, _MESSAGE_FIXED, _MESSAGE_HEAD.size
    end = len(buf)
    pos = 0
    try:
        while pos < end:
            if buf[pos] == message_op:
                _, length, channel_id, _seq, log_time, _pub = unpack_message(buf, pos)
                stop = pos + head + length
                if length < fixed or stop > end:
                    raise ValueError(f"message record of length {length} at chunk offset {pos}")
                route = routes.get(channel_id)
                if route:
                    ids.append(channel_id)
                    try:
                        times.append(log_time)
                    except OverflowError:  # legal uint64, beyond the int64 time base
                        raise _late(path, log_time, route[1].topic) from None  # type: ignore[index]
                    starts.append(pos + data_at)
                    stops.append(stop)
                elif route is None:
                    raise channels.unknown(channel_id, where)
                pos = stop
                continue
            pos = _other_record(buf, pos, end, channels)
    except LogError:
        raise
    except _BAD_BYTES as exc:
        raise _corrupt(path, f"chunk at byte {where}", exc) from exc
    out = [np.frombuffer(a, dtype=np.int64) for a in (ids, times, starts, stops)]
    if out[1].size > 1 and np.any(np.diff(out[1]) < 0):
        order = np.argsort(out[1], kind="stable")  # ties stay in file order
        out = [a[order] for a in out]
    return tuple(out)


def iter_chunk_spans(path: Path, f: BinaryIO) -> Iterator[tuple] | None:
    """Every message of a finished, indexed file with chunks in time order, by chunk.

    Yields ``(channels, buf, ids, times, starts, stops)`` per chunk: the channel id
    -> (schema, channel) map so far, the decompressed chunk and :func:`_chunk_spans`'s
    arrays (message ``i`` is ``buf[starts[i]:stops[i]]``). The messages, their order
    and the checks (CRCs, records, channels) are those of :func:`iter_messages`,
    without a Python object per message (readers that decode in bulk). Returns None
    for any other file: use :func:`iter_messages`.
    """
    path = Path(path)
    found = _summary(path, f)
    if found is None or not found[1].chunk_indexes or not _schemas_complete(found[1]):
        return None
    summary = found[1]
    indexes = sorted(summary.chunk_indexes, key=attrgetter("chunk_start_offset"))
    if not _in_time_order(indexes):
        return None
    channels = _Channels(path, None)
    for schema in summary.schemas.values():
        channels.define(schema)
    for channel in summary.channels.values():
        channels.define(channel)

    def chunks() -> Iterator[tuple]:
        for index in indexes:
            where = index.chunk_start_offset
            try:
                f.seek(where)
                opcode, _length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
                if opcode != Opcode.CHUNK:
                    raise ValueError(f"opcode {opcode:#04x} where the chunk index points")
                chunk = Chunk.read(ReadDataStream(f))
                if len(chunk.data) != index.compressed_size:
                    raise ValueError(f"{len(chunk.data)} of {index.compressed_size} chunk bytes")
            except _BAD_BYTES as exc:
                raise _corrupt(path, f"indexed chunk at byte {where}", exc) from exc
            buf = _decompress(path, chunk, where)
            yield (channels.channels, buf, *_chunk_spans(path, buf, where, channels))

    return chunks()


def _in_time_order(indexes: list[ChunkIndex]) -> bool:
    """True if, in file order, each chunk starts no earlier than the previous one ends."""
    for prev, nxt in itertools.pairwise(indexes):
        if nxt.message_start_time < prev.message_end_time:
            return False
    return True


def iter_messages(path: Path, f: BinaryIO, topics: list[str] | None = None) -> Iterator[Item]:
    """Yield ``(schema, channel, message)`` for every message of the MCAP file ``f``.

    Args:
        path: the file's name, for error messages.
        f: the file, opened ``"rb"`` (seekable).
        topics: only messages on these topics (None: all).

    Yields:
        The mcap library's records: schema (None for a channel without one),
        channel and message. Log-time order for a finished file with chunk
        indexes, file order otherwise (see the module docstring).

    Raises:
        LogError: bad magic, a file cut in the middle of a record (after the
            messages before it have been yielded), a CRC mismatch, or any record
            that does not parse. One line, naming ``path``.
    """
    path = Path(path)
    found = _summary(path, f)
    if found is None or not found[1].chunk_indexes or not _schemas_complete(found[1]):
        yield from _stream(path, f, _Channels(path, topics))
        return
    reader, summary = found
    indexes = sorted(summary.chunk_indexes, key=attrgetter("chunk_start_offset"))
    if not _in_time_order(indexes):
        try:
            yield from reader.iter_messages(topics=topics, log_time_order=True)
        except _BAD_BYTES as exc:
            raise _corrupt(path, "indexed chunk", exc) from exc
        return
    channels = _Channels(path, topics)
    for schema in summary.schemas.values():
        channels.define(schema)
    for channel in summary.channels.values():
        channels.define(channel)
    for index in indexes:
        if channels.wanted is not None and index.message_index_offsets:
            # skip a chunk whose message indexes name only unwanted (known) channels
            inside = [summary.channels.get(i) for i in index.message_index_offsets]
            if all(ch is not None and ch.topic not in channels.wanted for ch in inside):
                continue
        where = index.chunk_start_offset
        try:
            f.seek(where)
            opcode, _length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
            if opcode != Opcode.CHUNK:
                raise ValueError(f"opcode {opcode:#04x} where the chunk index points")
            chunk = Chunk.read(ReadDataStream(f))
            if len(chunk.data) != index.compressed_size:
                raise ValueError(f"{len(chunk.data)} of {index.compressed_size} chunk bytes")
        except _BAD_BYTES as exc:
            raise _corrupt(path, f"indexed chunk at byte {where}", exc) from exc
        items, _ = _chunk_items(path, _decompress(path, chunk, where), where, channels, True)
        yield from items


def _cut(path: Path, f: BinaryIO, start: int, size: int, messages: int) -> LogError:
    """The error for a file that ends inside the record starting at byte ``start``."""
    f.seek(start)
    head = f.read(_RECORD_HEAD.size)
    if len(head) == _RECORD_HEAD.size:
        opcode, length = _RECORD_HEAD.unpack(head)
        try:
            kind = Opcode(opcode).name
        except ValueError:
            kind = f"opcode {opcode:#04x}"
        what = f"{kind} record of {_RECORD_HEAD.size + length} bytes"
    else:
        what = f"only {len(head)} bytes of its 9-byte record header"
    return LogError(
        path,
        "file",
        f"truncated MCAP: cut in the middle of a record at byte {start} ({what}, "
        f"the file ends at byte {size}); {messages} messages before it",
    )


def _stream(path: Path, f: BinaryIO, channels: _Channels) -> Iterator[Item]:
    """Front-to-back read, tolerant of a file cut at a record boundary."""
    size = _size(f)
    _check_magic(path, f, size)
    f.seek(0)
    routes = channels.routes
    records = StreamReader(f, validate_crcs=True, emit_chunks=True).records
    tell = f.tell
    end = len(MAGIC)  # end of the last complete record
    messages = 0
    data_end = False  # the data section is complete: what follows is only the summary
    while True:
        start = end
        try:
            record = next(records)
        except StopIteration:
            return
        except (EndOfFile, struct.error) as exc:
            # Out of bytes. At a record boundary, or anywhere after the DataEnd
            # record, the file simply ends; else a record was cut.
            if tell() < size:
                raise _corrupt(path, f"record at byte {start}", exc) from exc
            if start == size or data_end:
                return
            raise _cut(path, f, start, size, messages) from None
        except InvalidMagic as exc:  # the trailing magic after the footer
            raise _corrupt(path, f"trailing magic at byte {start}", exc) from exc
        except _BAD_BYTES as exc:
            raise _corrupt(path, f"record at byte {start}", exc) from exc
        end = tell()
        kind = type(record)
        if kind is Message:
            messages += 1
            route = routes.get(record.channel_id)
            if route:
                yield route[0], route[1], record  # type: ignore[index]
            elif route is None:
                raise channels.unknown(record.channel_id, start)
        elif kind is Chunk:
            buf = _decompress(path, record, start)
            items, count = _chunk_items(path, buf, start, channels, False)
            messages += count
            yield from items
        elif kind is Schema or kind is Channel:
            channels.define(record)
        elif kind is DataEnd or kind is Footer:
            data_end = True


def read_metadata_tolerant(path: Path, f: BinaryIO, name: str | None = None) -> dict[str, str]:
    """Merge the metadata records of ``f`` (later records win), finished or cut off.

    Args:
        path: the file's name, for error messages.
        f: the file, opened ``"rb"`` (seekable).
        name: only records with this name (None: all records).

    Returns:
        key -> value of the matching records, in file order. A record that the
        file's end cuts off is left out, silently: :func:`iter_messages` reports
        the truncation.

    Raises:
        LogError: bad magic, or a metadata record or summary that does not parse.
    """
    path = Path(path)
    out: dict[str, str] = {}
    found = _summary(path, f)
    if found is not None:
        reader, summary = found
        stats = summary.statistics
        # Trust the index if it is there, or if the statistics say there is nothing.
        if summary.metadata_indexes or (stats is not None and stats.metadata_count == 0):
            try:
                for record in reader.iter_metadata():
                    if name is None or record.name == name:
                        out.update(record.metadata)
            except _BAD_BYTES as exc:
                raise _corrupt(path, "metadata record", exc) from exc
            return out
    size = _size(f)
    pos = len(MAGIC)
    f.seek(pos)
    while pos + _RECORD_HEAD.size <= size:
        opcode, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
        body = pos + _RECORD_HEAD.size
        pos = body + length
        if pos > size or opcode == Opcode.FOOTER or opcode == Opcode.DATA_END:
            break
        if opcode != Opcode.METADATA:
            f.seek(pos)
            continue
        try:
            record = Metadata.read(ReadDataStream(io.BytesIO(f.read(length))))
        except _BAD_BYTES as exc:
            raise _corrupt(path, f"metadata record at byte {body - 9}", exc) from exc
        if name is None or record.name == name:
            out.update(record.metadata)
    return out


def read_channels_tolerant(path: Path, f: BinaryIO) -> list[tuple[Schema | None, Channel]]:
    """Every channel of ``f`` with its schema (None if it has none), finished or cut off.

    From the summary when it lists the channels; otherwise by reading the file
    front to back (chunks are decompressed, their messages skipped without being
    built), which is what a layout check on a file without a summary needs.

    Raises:
        LogError: as :func:`iter_messages` (bad magic, a cut in the middle of a
            record, a CRC mismatch, a record that does not parse).
    """
    path = Path(path)
    found = _summary(path, f)
    if found is not None and found[1].channels and _schemas_complete(found[1]):
        summary = found[1]
        return [(summary.schemas.get(ch.schema_id), ch) for ch in summary.channels.values()]
    channels = _Channels(path, [])  # no topic wanted: no message is built
    for _ in _stream(path, f, channels):
        pass
    return list(channels.channels.values())

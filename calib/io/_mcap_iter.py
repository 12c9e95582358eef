"""Read the messages (and metadata) of an MCAP file, finished or cut off.

A recorder that crashes or loses power leaves an MCAP file without its summary
section, footer and trailing magic. The issue asks that "a file cut off before
its summary must still read what it has, or fail with a clear message if it is
cut mid-record". :func:`iter_messages` does that; what happens in each case:

Finished file with chunk indexes (any ``ros2 bag record -s mcap`` file, any file
from :func:`calib.io.write_run`)
    Read through the summary with ``make_reader(f, validate_crcs=True)``:
    messages come in **log-time order** (ties in file order), each chunk's
    uncompressed CRC is checked.

Anything else -- a finished file without a summary section or without chunk
indexes (for example unchunked), a file cut off at a record boundary
    Read front to back with :class:`mcap.stream_reader.StreamReader` (which also
    checks the data-section CRC of the ``DataEnd`` record when it is non-zero);
    chunks are decompressed and CRC-checked one at a time with
    :func:`mcap.stream_reader.breakup_chunk`. Messages come in **file order**
    (writers write them in time order; a consumer that needs log-time order on
    such a file has to sort, as ``make_reader`` itself would have done by
    loading the whole file into a list). A file that ends exactly after a
    complete record yields every message it holds and raises nothing.
    (``make_reader`` cannot read such a file at all: it looks for the footer in
    the last 37 bytes and fails on whatever bytes are there.)

A file cut in the middle of a record
    (including inside a chunk, whose messages are then lost: a chunk is
    compressed as a whole) yields the messages before that record, then raises
    :class:`~calib.io.errors.LogError`, for example::

        run.mcap: file: truncated MCAP: cut in the middle of a record at byte 1048611
        (CHUNK record of 512338 bytes, the file ends at byte 1311232);
        21600 messages before it

    (one line). A file that ends inside the trailing magic, after a complete
    footer, counts as complete.

Corrupt data
    A chunk or data-section CRC mismatch, a chunk that does not decompress, a
    record that does not parse, a message on a channel that was never defined:
    :class:`~calib.io.errors.LogError` with the byte offset where known.

``f`` must be seekable (a file opened ``"rb"``); the functions seek in it
freely. They allocate nothing per message beyond what the mcap library yields
(the ``(schema, channel, message)`` tuple and the :class:`mcap.records.Message`).

:func:`read_metadata_tolerant` finds the metadata records the same way: through
the summary's metadata index when there is one, otherwise by a scan of the
record headers that seeks past everything that is not metadata (chunks are
neither read into memory nor decompressed), stopping quietly at a truncation.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader, make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.summary import Summary

from calib.io.errors import LogError

__all__ = ["MAGIC", "iter_messages", "read_metadata_tolerant"]

#: The 8 bytes an MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"

# Footer record (opcode, length, summary_start, summary_offset_start, summary_crc)
# followed by the trailing magic: the last 37 bytes of a finished file.
_TAIL = struct.Struct("<BQQQI8s")
_FOOTER_LENGTH = 8 + 8 + 4
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length

# What the mcap library and its codecs raise on bytes that do not parse.
_BAD_BYTES: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    ValueError,  # includes CRCValidationError and UnicodeDecodeError
    KeyError,
    IndexError,
    RuntimeError,  # lz4
    MemoryError,
    EOFError,
)
try:
    import zstandard

    _BAD_BYTES = (*_BAD_BYTES, zstandard.ZstdError)
except ImportError:  # pragma: no cover - zstandard is a dependency
    pass

Item = tuple[Schema | None, Channel, Message]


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
    try:
        f.seek(0)
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
    except _BAD_BYTES as exc:
        raise _corrupt(path, f"summary section at byte {footer.summary_start}", exc) from exc
    if summary is None or not isinstance(reader, SeekingReader):
        return None
    return reader, summary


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
    if found is not None and found[1].chunk_indexes:
        reader, _ = found
        try:
            yield from reader.iter_messages(topics=topics, log_time_order=True)
        except _BAD_BYTES as exc:
            raise _corrupt(path, "indexed chunk", exc) from exc
        return
    yield from _stream(path, f, topics)


def _cut(path: Path, f: BinaryIO, start: int, size: int, messages: int) -> LogError:
    """The error for a file that ends inside the record starting at byte ``start``."""
    f.seek(start)
    head = f.read(_RECORD_HEAD.size)
    if len(head) == _RECORD_HEAD.size:
        opcode, length = _RECORD_HEAD.unpack(head)
        try:
            kind = Opcode(opcode).name
        except ValueError:
            kind = f"opcode 0x{opcode:02x}"
        what = f"{kind} record of {_RECORD_HEAD.size + length} bytes"
    else:
        what = f"only {len(head)} bytes of its 9-byte record header"
    return LogError(
        path,
        "file",
        f"truncated MCAP: cut in the middle of a record at byte {start} ({what}, "
        f"the file ends at byte {size}); {messages} messages before it",
    )


def _stream(path: Path, f: BinaryIO, topics: list[str] | None) -> Iterator[Item]:
    """Front-to-back read, tolerant of a file cut at a record boundary."""
    size = _size(f)
    _check_magic(path, f, size)
    f.seek(0)
    wanted = None if topics is None else frozenset(topics)
    schemas: dict[int, Schema] = {}
    # channel id -> (schema, channel) if its messages are wanted, else False
    routes: dict[int, tuple[Schema | None, Channel] | bool] = {}
    records = StreamReader(f, validate_crcs=True, emit_chunks=True).records
    tell = f.tell
    end = len(MAGIC)  # end of the last complete record
    messages = 0
    data_end = False  # the data section is complete: what follows is only the summary

    def define(record: Schema | Channel) -> None:
        if type(record) is Schema:
            schemas[record.id] = record
            return
        schema = None
        if record.schema_id:
            schema = schemas.get(record.schema_id)
            if schema is None:
                raise LogError(
                    path,
                    "file",
                    f"corrupt MCAP: channel {record.topic!r} refers to schema id "
                    f"{record.schema_id}, which is not defined before it",
                )
        routes[record.id] = (schema, record) if wanted is None or record.topic in wanted else False

    def unknown(message: Message, where: int) -> LogError:
        return LogError(
            path,
            "file",
            f"corrupt MCAP: message in the record at byte {where} is on channel id "
            f"{message.channel_id}, which is not defined before it",
        )

    while True:
        start = end
        try:
            record = next(records)
        except StopIteration:
            return
        except (EndOfFile, struct.error) as exc:
            # Out of bytes. At a record boundary, or anywhere after the DataEnd
            # record (in the summary, footer or trailing magic: every message is
            # there), the file simply ends; else a record was cut.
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
                raise unknown(record, start)
        elif kind is Chunk:
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except _BAD_BYTES as exc:
                raise _corrupt(path, f"chunk at byte {start}", exc) from exc
            for item in inner:
                if type(item) is Message:
                    messages += 1
                    route = routes.get(item.channel_id)
                    if route:
                        yield route[0], route[1], item  # type: ignore[index]
                    elif route is None:
                        raise unknown(item, start)
                elif type(item) is Schema or type(item) is Channel:
                    define(item)
        elif kind is Schema or kind is Channel:
            define(record)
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
        indexed = len(summary.metadata_indexes)
        # Trust the index if it is there, or if the statistics say there is nothing.
        if indexed or (stats is not None and stats.metadata_count == 0):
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
        body_start = pos + _RECORD_HEAD.size
        pos = body_start + length
        if pos > size or opcode == Opcode.FOOTER:
            break
        if opcode != Opcode.METADATA:
            f.seek(pos)
            continue
        try:
            record = Metadata.read(ReadDataStream(io.BytesIO(f.read(length))))
        except _BAD_BYTES as exc:
            raise _corrupt(path, f"metadata record at byte {body_start - 9}", exc) from exc
        if name is None or record.name == name:
            out.update(record.metadata)
    return out

"""CSV logs (docs/data.md, "CSV"): ``.csv`` or gzip-compressed ``.csv.gz``.

Layout written and read::

    # key: value            <- zero or more metadata lines (Run.metadata)
    t,theta,tau_u,...       <- one header row, canonical channel names, ``t`` first
    0,0.0123,0.5,...        <- one row per sample, SI units (s, rad, N m, N, m)

Floats are written as Python ``repr`` (the shortest text that parses back to the
same float64), and read with pandas' round-trip parser, so values survive a
write/read cycle bit for bit. Gzip output has a zero timestamp in its header, so
the same run always gives the same bytes.

Reading: lines before the header that start with ``#`` are metadata; a ``#`` line
without a ``:`` is a comment and is skipped, as are blank lines. Columns whose
names are not canonical channels are ignored (a mapping file renames them;
docs/data.md, "CSV"). Columns come back in canonical order
(:data:`calib.io.run.CHANNEL_UNITS`).
"""

from __future__ import annotations

import csv
import gzip
import io
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from calib.io._files import require_file, sha256_file
from calib.io._mcap_common import rate_hz
from calib.io.checks import canonical_order, check_data
from calib.io.errors import LogError
from calib.io.limits import MAX_LINE, MAX_ROWS, too_many_rows
from calib.io.mapping import IDENTITY, Mapping
from calib.io.run import CHANNEL_UNITS, Run


def _pandas_version() -> tuple[int, int]:
    major, minor = (
        int("".join(ch for ch in p if ch.isdigit()) or 0) for p in pd.__version__.split(".")[:2]
    )
    return major, minor


# pandas < 3.1 needs the round-trip converter for exact float64 parsing; from 3.1 every
# mode uses it and the argument is deprecated.
_EXACT_FLOATS: dict[str, str] = (
    {"float_precision": "round_trip"} if _pandas_version() < (3, 1) else {}
)


#: Lines before the header (metadata, comments, blanks) read at most.
_MAX_HEAD_LINES = 10_000


def is_gzip_path(path: Path) -> bool:
    """True if the name ends in ``.gz`` (case-insensitive)."""
    return path.name.lower().endswith(".gz")


def _metadata_lines(run: Run, path: Path) -> list[str]:
    lines = []
    for key, value in run.metadata.items():
        key, value = str(key), str(value)
        if not key or key != key.strip() or ":" in key or "\n" in key or "\r" in key:
            raise LogError(path, "metadata", f"key {key!r} cannot be written as '# key: value'")
        if value != value.strip() or "\n" in value or "\r" in value:
            raise LogError(path, "metadata", f"value of {key!r} would not survive a round trip")
        lines.append(f"# {key}: {value}\n" if value else f"# {key}:\n")
    return lines


def write_csv(run: Run, path: Path) -> None:
    """Write ``run`` as CSV; gzip-compressed if ``path`` ends in ``.gz``.

    Args:
        run: the run; channels in SI units, ``t`` in s.
        path: output file (``.csv`` or ``.csv.gz``).

    Raises:
        LogError: if the run fails the checks of :func:`calib.io.checks.check_data`
            or a metadata entry cannot be written as a ``# key: value`` line.
    """
    path = Path(path)
    check_data(path, run.data)
    cols = ["t"] + [c for c in run.data.columns if c != "t"]
    header = _metadata_lines(run, path)
    body = run.data[cols].astype(np.float64).to_csv(index=False, lineterminator="\n")
    text = "".join(header) + body
    if is_gzip_path(path):
        with (
            path.open("wb") as raw,
            gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as gz,
        ):
            gz.write(text.encode("utf-8"))
    else:
        with path.open("w", encoding="utf-8", newline="") as f:
            f.write(text)


class _Guard(io.RawIOBase):
    """A raw byte stream that refuses NUL bytes and endless lines as they are read.

    A CSV is text: a NUL byte is a corrupt or binary file (``truncate -s 1G``
    leaves a gigabyte of them after the last row), and a line longer than
    :data:`~calib.io.limits.MAX_LINE` is not a row. Both are found in the first
    block that holds them, before the parser buffers the line.
    """

    def __init__(self, raw: IO[bytes], path: Path) -> None:
        super().__init__()
        self._raw = raw
        self._path = path
        self._pos = 0  # bytes read so far
        self._line = 0  # bytes since the last newline

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        n = self._raw.readinto(b)  # type: ignore[attr-defined]
        if not n:
            return 0
        block = bytes(memoryview(b)[:n])
        nul = block.find(b"\0")
        if nul >= 0:
            raise LogError(
                self._path, "file", f"NUL byte at byte {self._pos + nul} of the text: not a CSV "
                "file (binary data, or zeros after a crash or a truncate)",
            )  # fmt: skip
        last = block.rfind(b"\n")
        first = block.find(b"\n")
        longest = self._line + (first if first >= 0 else n)
        self._line = n - last - 1 if last >= 0 else self._line + n
        if max(longest, self._line) > MAX_LINE:
            raise LogError(
                self._path, "file", f"a line longer than {MAX_LINE} characters near byte "
                f"{self._pos}: not a CSV row",
            )  # fmt: skip
        self._pos += n
        return n


def _readline(f: IO[str], path: Path, number: int) -> str:
    line = f.readline(MAX_LINE + 1)
    if len(line) > MAX_LINE:
        raise LogError(path, "file", f"line {number} is longer than {MAX_LINE} characters")
    return line


def _parse_metadata(f: IO[str], path: Path) -> tuple[dict[str, str], list[str]]:
    """Consume metadata/comment/blank lines and the header row; return both."""
    metadata: dict[str, str] = {}
    for number in range(1, _MAX_HEAD_LINES + 1):
        line = _readline(f, path, number)
        if not line:
            raise LogError(path, "file", "no header row")
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped[1:].partition(":")
            if sep and key.strip():
                metadata[key.strip()] = value.strip()
            continue
        try:
            header = next(csv.reader([stripped]))
        except csv.Error as exc:
            raise LogError(path, "file", f"unreadable header row ({exc})") from None
        return metadata, [h.strip() for h in header]
    raise LogError(path, "file", f"no header row in the first {_MAX_HEAD_LINES} lines")


def _no_known_column(path: Path, header: list[str]) -> LogError:
    """Why a header names no channel: separator, letter case, or other names."""
    shown = ", ".join(repr(h[:40]) for h in header[:6]) + (", ..." if len(header) > 6 else "")
    if len(header) == 1:
        for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars"), (" ", "spaces")):
            if sep in header[0].strip():
                return LogError(
                    path, "file", f"the header is one column {shown}: separated by {name}? "
                    "columns must be separated by commas (docs/data.md, CSV)",
                )  # fmt: skip
    cased = [h for h in header if h.lower() in CHANNEL_UNITS]
    if cased:
        return LogError(
            path, "file", f"no known column: channel names are lower case (found {shown}); "
            "rename the columns or use a mapping file (--map)",
        )  # fmt: skip
    return LogError(
        path, "file", f"no known column in the header (found {shown}; expected "
        f"{', '.join(CHANNEL_UNITS)}, or a mapping file --map)",
    )  # fmt: skip


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:36]}...{text[-1]}"


def _numeric_column(path: Path, name: str, col: pd.Series) -> np.ndarray:
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return col.to_numpy(dtype=np.float64)
    num = pd.to_numeric(col, errors="coerce")
    bad = num.isna() & col.notna()
    k = int(np.argmax(bad.to_numpy())) if bad.any() else 0
    raise LogError(path, name, f"non-numeric value {_short(col.iloc[k])} in data row {k + 1}")


def _read_table(f: IO[str], path: Path, header: list[str], keep: list[str]) -> pd.DataFrame:
    """The data rows; parsing stops one row past ``MAX_ROWS`` (a gzip bomb stops there)."""
    table = pd.read_csv(
        f,
        header=None,
        names=header,
        usecols=keep,
        **_EXACT_FLOATS,
        index_col=False,
        skip_blank_lines=True,
        nrows=MAX_ROWS + 1,
    )
    if len(table) > MAX_ROWS:
        raise too_many_rows(path, "file", len(table))
    return table


def read_csv(path: Path, mapping: Mapping = IDENTITY) -> Run:
    """Read a CSV log written by :func:`write_csv` or any tool following docs/data.md.

    Args:
        path: ``.csv`` or ``.csv.gz`` file.
        mapping: column names and unit conversions for logs that use other
            names (:mod:`calib.io.mapping`); default docs/data.md's names in SI.

    Returns:
        Run with float64 channels in SI units (``t`` in s), the ``# key: value``
        lines as ``metadata`` (str -> str), ``source`` = ``path`` and ``sha256`` =
        hex digest of the file's bytes (compressed bytes for ``.gz``).

    Raises:
        LogError: missing file, malformed or corrupt file, missing ``t``/``theta``,
            non-numeric value, NaN/inf or empty cell, time not strictly increasing,
            a NUL byte, a line longer than ``MAX_LINE``, more than ``MAX_ROWS`` rows.
    """
    path = Path(path)
    require_file(path)
    try:
        raw: IO[bytes] = gzip.open(path, "rb") if is_gzip_path(path) else path.open("rb")
        guarded = io.BufferedReader(_Guard(raw, path), buffer_size=1 << 16)
        # utf-8-sig: a byte-order mark (spreadsheet exports) is dropped, not taken as text
        with raw, io.TextIOWrapper(guarded, encoding="utf-8-sig", newline="") as f:
            metadata, header = _parse_metadata(f, path)
            seen: set[str] = set()
            for name in header:
                if name in seen:
                    raise LogError(path, name, "duplicate column")
                seen.add(name)
            # canonical channel -> the column that holds it (mapping or docs/data.md name)
            sources = {c: mapping.column(c) for c in CHANNEL_UNITS}
            sources = {c: col for c, col in sources.items() if col in seen}
            for c in mapping.channels:
                if c not in sources and mapping.channels[c].column:
                    raise LogError(
                        path, c, f"mapped column {mapping.column(c)!r} not in the header"
                    )
            if not sources:
                raise _no_known_column(path, header)
            keep = sorted(set(sources.values()), key=header.index)
            table = _read_table(f, path, header, keep)
    except LogError:
        raise
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise LogError(path, "file", f"unreadable CSV ({type(exc).__name__}: {exc})") from exc
    except pd.errors.EmptyDataError:
        raise LogError(path, "file", "no data rows after the header") from None
    if len(table) == 0:
        raise LogError(path, "file", "no data rows after the header")
    digest = sha256_file(path)  # after the parse: a file refused early is not read twice
    data = pd.DataFrame(
        {c: mapping.to_si(c, _numeric_column(path, c, table[col])) for c, col in sources.items()},
        index=None,
    )
    data = canonical_order(data)
    check_data(path, data)
    rate = rate_hz(data["t"].to_numpy())
    ingest = {f"rate.{c}": f"{rate:.6g}" for c in data.columns if c != "t"}
    ingest["alignment"] = "one row per sample: all channels on the same time base"
    return Run(data=data, metadata=metadata, source=path, sha256=digest, ingest=ingest)

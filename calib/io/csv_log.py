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
from typing import IO

import numpy as np
import pandas as pd

from calib.io._files import require_file, sha256_file
from calib.io._mcap_common import rate_hz
from calib.io.checks import canonical_order, check_data
from calib.io.errors import LogError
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


def _parse_metadata(f: IO[str], path: Path) -> tuple[dict[str, str], list[str]]:
    """Consume metadata/comment/blank lines and the header row; return both."""
    metadata: dict[str, str] = {}
    while True:
        line = f.readline()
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
        header = next(csv.reader([stripped]))
        return metadata, [h.strip() for h in header]


def _numeric_column(path: Path, name: str, col: pd.Series) -> np.ndarray:
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return col.to_numpy(dtype=np.float64)
    num = pd.to_numeric(col, errors="coerce")
    bad = num.isna() & col.notna()
    k = int(np.argmax(bad.to_numpy())) if bad.any() else 0
    raise LogError(path, name, f"non-numeric value {col.iloc[k]!r} in data row {k + 1}")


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
            non-numeric value, NaN/inf or empty cell, time not strictly increasing.
    """
    path = Path(path)
    require_file(path)
    digest = sha256_file(path)
    try:
        raw: IO[bytes] = gzip.open(path, "rb") if is_gzip_path(path) else path.open("rb")
        with raw, io.TextIOWrapper(raw, encoding="utf-8", newline="") as f:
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
            keep = sorted(set(sources.values()), key=header.index)
            table = pd.read_csv(
                f,
                header=None,
                names=header,
                usecols=keep,
                **_EXACT_FLOATS,
                index_col=False,
                skip_blank_lines=True,
            )
    except LogError:
        raise
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise LogError(path, "file", f"unreadable CSV ({type(exc).__name__}: {exc})") from exc
    except pd.errors.EmptyDataError:
        raise LogError(path, "file", "no data rows after the header") from None
    if len(table) == 0:
        raise LogError(path, "file", "no data rows after the header")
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

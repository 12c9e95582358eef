"""Atomic file output: write beside the target, fsync, then rename over it.

A failure at any point leaves an existing file at the target untouched and no
temporary file behind (docs/data.md: files are written atomically).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_SUFFIXES = (".csv.gz", ".csv", ".mcap", ".yaml", ".yml", ".json", ".html", ".md")


def _suffix(name: str) -> str:
    """The target's (possibly double) extension, kept so writers see the right format."""
    low = name.lower()
    return next((s for s in _SUFFIXES if low.endswith(s)), "")


def _mode_for(target: Path) -> int:
    try:
        return target.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success it replaces the target.

    The temporary name ends with the target's extension (``.csv.gz``, ``.mcap``,
    ...), so format-by-extension writers can be pointed at it. The target keeps
    its permissions (a new file gets the umask's).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.partial{_suffix(target.name)}")
    try:
        yield tmp
        with tmp.open("rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _mode_for(target))
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def next_numbered(path: str | os.PathLike[str]) -> Path:
    """``<stem>.<n><ext>`` beside ``path`` with the next free number ``n``."""
    src = Path(path)
    ext = _suffix(src.name) or src.suffix
    stem = src.name[: len(src.name) - len(ext)] if ext else src.name
    n = 1
    while (dst := src.with_name(f"{stem}.{n}{ext}")).exists():
        n += 1
    return dst


def numbered_copy(path: str | os.PathLike[str], data: bytes | None = None,
                  dst: Path | None = None) -> Path | None:  # fmt: skip
    """Write ``data`` (default: the file's bytes) to ``<stem>.<n><ext>`` beside ``path``.

    ``n`` is the next free number (or ``dst``, chosen before by :func:`next_numbered`);
    the copy is written atomically. Used to keep the previous parameter file when it
    is replaced (docs/data.md). Returns the copy, or None if there is nothing to copy.
    """
    src = Path(path)
    if data is None:
        if not src.exists():
            return None
        data = src.read_bytes()
    dst = dst if dst is not None else next_numbered(src)
    with atomic_output(dst) as tmp:
        tmp.write_bytes(data)
    return dst

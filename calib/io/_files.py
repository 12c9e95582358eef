"""Small file helpers shared by the readers: existence check and SHA-256 of the bytes."""

from __future__ import annotations

import hashlib
from pathlib import Path

from calib.io.errors import LogError

_BLOCK = 1 << 20


def require_file(path: Path) -> None:
    """Raise :class:`LogError` unless ``path`` is an existing regular file."""
    if not path.exists():
        raise LogError(path, "file", "no such file")
    if not path.is_file():
        raise LogError(path, "file", "not a regular file")


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of the file's bytes (as stored, i.e. before any decompression)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(_BLOCK):
            h.update(block)
    return h.hexdigest()

"""An exclusive, non-blocking lock per parameter file (``fcntl.flock``).

The lock lives on ``<params>.lock`` beside the file. The kernel drops it when the
process ends in any way (kill -9 included), so a dead job never blocks the next.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class LockedError(RuntimeError):
    """Another job holds the lock. One line."""


@contextmanager
def job_lock(params: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold ``<params>.lock`` for the block; :class:`LockedError` if another job has it."""
    path = Path(f"{params}.lock")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise LockedError(
                f"{params}: another recalibration job holds {path} (pid {holder})"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing the descriptor releases the lock

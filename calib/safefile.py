"""Input files read only if they are regular files of a bounded size.

A FIFO blocks ``open`` until a writer comes, ``/dev/zero`` never ends, a
symlink loop or a dangling link is an ``OSError``: none of them is a log or a
parameter file. :func:`check_regular` looks at the file with ``os.stat`` (which
follows symlinks, so a link to a regular file is fine) *before* it is opened,
and :func:`read_bounded` reads at most the limit (the file could grow, or be
swapped, between the check and the read).
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

#: Byte limit of YAML inputs (parameter files, mapping files, rosbag2 metadata):
#: a parameter file is about 2 kB; 1 MiB is room for any plausible ``calibration``
#: section and far below what would take noticeable time or memory to parse.
MAX_YAML_BYTES = 1 << 20


class UnsafeFileError(ValueError):
    """A path that is not a readable regular file within the size limit.

    ``reason`` is one short phrase, without the path (callers add it).
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path: Path | str, max_bytes: int | None = None) -> os.stat_result:
    """``os.stat`` of ``path`` if it is a regular file of at most ``max_bytes``.

    Raises:
        UnsafeFileError: missing, a dangling symlink, a symlink loop, not a
            regular file (directory, FIFO, device, socket), or too large.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        if os.path.lexists(p):
            raise UnsafeFileError("dangling symlink (its target does not exist)") from None
        raise UnsafeFileError("no such file") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafeFileError("symlink loop") from None
        raise UnsafeFileError(f"cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = _kind(st.st_mode)
        raise UnsafeFileError(f"not a regular file ({kind})" if kind[0] == "a" else kind)
    if max_bytes is not None and st.st_size > max_bytes:
        raise UnsafeFileError(f"{st.st_size} bytes, above the limit of {max_bytes} bytes")
    return st


def read_bounded(path: Path | str, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (checked before and while reading).

    Raises:
        UnsafeFileError: as :func:`check_regular`, or the file is (or grew) larger.
    """
    check_regular(path, max_bytes)
    try:
        with open(path, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):  # swapped since the check
                raise UnsafeFileError("not a regular file")
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise UnsafeFileError(f"cannot read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise UnsafeFileError(f"more than the limit of {max_bytes} bytes")
    return data

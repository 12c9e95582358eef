"""Errors raised by the log readers and writers."""

from __future__ import annotations

from pathlib import Path

#: Characters of a reason kept in the one-line message (a value or a parser's
#: message can be megabytes long: the line stays short).
MAX_REASON = 300


def one_line(text: str, limit: int = MAX_REASON) -> str:
    """``text`` on one line (whitespace runs collapsed), cut to ``limit`` characters."""
    line = " ".join(str(text)[: 4 * limit].split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


class LogError(ValueError):
    """A log file that cannot be used (or a run that cannot be written).

    The message is always one line, ``"<path>: <channel or 'file'>: <reason>"``,
    so that the CLI can print it as it is (docs/data.md, "Bad input"); the
    reason is cut to :data:`MAX_REASON` characters.

    Attributes:
        path: the file concerned.
        channel: canonical channel (or MCAP topic) the problem is in, or
            ``"file"`` when it concerns the file as a whole.
        reason: what is wrong, without the path and channel.
    """

    def __init__(self, path: Path | str, channel: str | None, reason: str) -> None:
        self.path = Path(path)
        self.channel = channel or "file"
        self.reason = one_line(reason)
        super().__init__(f"{self.path}: {self.channel}: {self.reason}")

"""Errors raised by the log readers and writers."""

from __future__ import annotations

from pathlib import Path


class LogError(ValueError):
    """A log file that cannot be used (or a run that cannot be written).

    The message is always one line, ``"<path>: <channel or 'file'>: <reason>"``,
    so that the CLI can print it as it is (docs/data.md, "Bad input").

    Attributes:
        path: the file concerned.
        channel: canonical channel (or MCAP topic) the problem is in, or
            ``"file"`` when it concerns the file as a whole.
        reason: what is wrong, without the path and channel.
    """

    def __init__(self, path: Path | str, channel: str | None, reason: str) -> None:
        self.path = Path(path)
        self.channel = channel or "file"
        self.reason = " ".join(str(reason).split())
        super().__init__(f"{self.path}: {self.channel}: {self.reason}")

"""Loading several logs: good ones are kept, bad ones skipped with their reason."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from calib.io import read_run
from calib.io.errors import LogError
from calib.io.mapping import Mapping, load_mapping
from calib.io.run import Run


@dataclass
class Loaded:
    """Runs read, and the logs skipped with the one-line reason for each."""

    runs: list[Run] = field(default_factory=list)
    skipped: list[LogError] = field(default_factory=list)


def load_runs(paths: Iterable[str | Path], mapping: Mapping | str | Path | None = None,
              progress: Callable[[str, int, int], None] | None = None) -> Loaded:  # fmt: skip
    """Read every log; a bad one is skipped (docs/data.md, "Bad input"), never fatal here.

    ``progress("reading logs", done, total)`` is called before each log and at the end.

    Raises:
        LogError: only for a bad mapping file, which concerns every log.
    """
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    paths = list(paths)
    out = Loaded()
    for k, p in enumerate(paths):
        if progress is not None:
            progress("reading logs", k, len(paths))
        try:
            out.runs.append(read_run(p, mapping))
        except LogError as exc:
            out.skipped.append(exc)
    if progress is not None:
        progress("reading logs", len(paths), len(paths))
    return out

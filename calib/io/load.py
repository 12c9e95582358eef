"""Loading several logs: good ones are kept, bad ones skipped with their reason."""

from __future__ import annotations

from collections.abc import Iterable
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


def load_runs(paths: Iterable[str | Path], mapping: Mapping | str | Path | None = None) -> Loaded:
    """Read every log; a bad one is skipped (docs/data.md, "Bad input"), never fatal here.

    Raises:
        LogError: only for a bad mapping file, which concerns every log.
    """
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    out = Loaded()
    for p in paths:
        try:
            out.runs.append(read_run(p, mapping))
        except LogError as exc:
            out.skipped.append(exc)
    return out

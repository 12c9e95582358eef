"""The inputs of ``calib report`` on a file: parameter files, mapping, motion logs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from calib.io import find_logs
from calib.io.errors import LogError
from calib.io.load import load_runs
from calib.io.mapping import Mapping, load_mapping
from calib.io.run import Run
from calib.model.params import ParameterFile, ParameterFileError, load_params
from calib.record import RecordInputError

MOTION_CHANNELS = ("theta", "tau_u", "tau_m_alpha")


def load_pf(p: str | Path | ParameterFile | None) -> tuple[ParameterFile | None, str | None]:
    if p is None or isinstance(p, ParameterFile):
        return p, None
    try:
        return load_params(p, node=None), str(p)
    except ParameterFileError as exc:
        raise RecordInputError(str(exc)) from None


def mapping_of(mapping: str | Path | Mapping | None) -> Mapping:
    try:
        return mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    except LogError as exc:
        raise RecordInputError(str(exc)) from None


def expand_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Log paths; a folder stands for the logs in it (searched recursively, as recalibrate)."""
    out: list[Path] = []
    for p in map(Path, paths):
        is_bag = p.is_dir() and (p / "metadata.yaml").exists()
        if p.is_dir() and not is_bag:
            found = find_logs(p)
            if not found:
                raise RecordInputError(f"{p}: no logs (.csv, .csv.gz, .mcap) in this folder")
            out += found
        else:
            out.append(p)
    return out


def load_motion_runs(
    paths: Sequence[Path], mp: Mapping, runs: Sequence[Run] | None
) -> tuple[list[Run], list[str]]:
    """The motion logs that can be read (and ``runs``), and the skipped ones with why."""
    loaded_runs, skipped = list(runs or []), []
    if paths:
        loaded = load_runs(paths, mp)
        errors = [str(e) for e in loaded.skipped]
        for run in loaded.runs:
            missing = [c for c in MOTION_CHANNELS if c not in run.data]
            if not missing:
                loaded_runs.append(run)
                continue
            why = "missing channel: a motion log needs " + ", ".join(MOTION_CHANNELS)
            errors.append(str(LogError(run.source or "<run>", ", ".join(missing), why)))
        if not loaded_runs:
            raise RecordInputError(errors[0])
        skipped = errors
    return loaded_runs, skipped

"""Checks shared by all readers and writers: required channels, finiteness, time order."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from calib.io.errors import LogError
from calib.io.run import CHANNEL_UNITS

#: Channels every motion log must have (docs/data.md, "Canonical channels").
REQUIRED_CHANNELS: tuple[str, ...] = ("t", "theta")


def check_finite(path: Path, channel: str, values: np.ndarray, t: np.ndarray | None) -> None:
    """Raise :class:`LogError` if ``values`` holds NaN or an infinity.

    Args:
        path: file named in the error.
        channel: channel named in the error.
        values: samples of that channel (any unit).
        t: sample times in s, used to say where the first bad value is; may be None.
    """
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argmax(bad))
        where = f"t={float(t[k])!r} s" if t is not None and np.isfinite(t[k]) else f"sample {k}"
        kind = "NaN or missing" if np.isnan(values[k]) else "infinite"
        raise LogError(
            path,
            channel,
            f"{kind} value at {where} ({int(bad.sum())} of {values.size} samples bad)",
        )


def check_increasing(path: Path, channel: str, t: np.ndarray) -> None:
    """Raise :class:`LogError` unless ``t`` (s, or ns) is strictly increasing."""
    if t.size < 2:
        return
    dt = np.diff(t)
    if (dt > 0).all():
        return
    k = int(np.argmax(dt <= 0))
    if dt[k] == 0:
        raise LogError(
            path, channel, f"duplicate timestamp {float(t[k])!r} at samples {k} and {k + 1}"
        )
    raise LogError(
        path,
        channel,
        f"time not strictly increasing: {float(t[k + 1])!r} follows {float(t[k])!r} "
        f"at sample {k + 1}",
    )


def check_data(path: Path, data: pd.DataFrame, required: Iterable[str] = REQUIRED_CHANNELS) -> None:
    """Validate a run's table: required channels, canonical names, float values, time order.

    Args:
        path: file named in the errors (the one read, or the one to be written).
        data: table with canonical channels in SI units (``t`` in s).
        required: channels that must be present.

    Raises:
        LogError: on the first problem found.
    """
    static_test = "f_tip" in data.columns and "d_tip" in data.columns
    for name in required:
        if name == "theta" and static_test:
            continue  # docs/data.md: theta is a motion-log channel; a static test may omit it
        if name not in data.columns:
            have = ", ".join(map(str, data.columns)) or "none"
            raise LogError(path, name, f"missing channel (channels present: {have})")
    if data.columns.duplicated().any():
        dup = data.columns[data.columns.duplicated()][0]
        raise LogError(path, str(dup), "duplicate channel")
    for name in data.columns:
        if name not in CHANNEL_UNITS:
            raise LogError(path, str(name), "not a canonical channel")
    if len(data) == 0:
        raise LogError(path, "file", "no samples")
    t = data["t"].to_numpy(dtype=np.float64)
    for name in data.columns:
        col = data[name]
        if not pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col):
            raise LogError(path, str(name), f"non-numeric values (dtype {col.dtype})")
        check_finite(path, str(name), col.to_numpy(dtype=np.float64), t)
    check_increasing(path, "t", t)


def canonical_order(data: pd.DataFrame) -> pd.DataFrame:
    """Columns reordered as in :data:`calib.io.run.CHANNEL_UNITS` (``t`` first)."""
    order = [c for c in CHANNEL_UNITS if c in data.columns]
    order += [c for c in data.columns if c not in CHANNEL_UNITS]
    return data[order]


#: Channels a dual-worm rig logs for each worm, as (alpha, beta) pairs.
WORM_PAIRS = (("tau_m_alpha", "tau_m_beta"), ("phi_alpha", "phi_beta"))


def check_rig(path: Path, data: pd.DataFrame, metadata: dict[str, str]) -> None:
    """A log whose metadata says ``rig: dual-worm`` must hold both worms' channels.

    Without this, a log that lost ``tau_m_beta`` (or ``phi_beta``) would pass for
    a single-worm rig (docs/data.md: a single-worm rig logs only the alpha channels).
    A pair that is absent altogether is fine (a static test has no motor
    torques; a log without worm encoders has no angles).

    Raises:
        LogError: one worm's channel of a pair present, the other's missing.
    """
    rig = str(metadata.get("rig", "")).strip().lower()
    if rig != "dual-worm":
        return
    for pair in WORM_PAIRS:
        have = [c in data.columns for c in pair]
        if any(have) and not all(have):
            missing, present = (pair[1], pair[0]) if have[0] else pair
            raise LogError(
                path,
                missing,
                f"missing channel: the metadata says rig: dual-worm and the log has "
                f"{present} but not {missing}",
            )

"""What a log may hold: size limits, the plausible sample rate, each channel's range.

docs/data.md, "Limits and plausible values", is the user's copy of these numbers
(``tests/test_docs.py`` checks it). The ranges are not the sensors' full scales
but generous bounds around them (docs/model.md, "The paper's hardware"): a value
beyond them is a corrupt cell or a unit error, never a measurement, and would
overflow or swamp the estimators' arithmetic (a theta of 1e308).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calib.io.errors import LogError
from calib.io.run import CHANNEL_UNITS

#: Sample rates a log may have (median interval of ``t``): a 1 Hz logger is already
#: too slow for a 600 Hz controller's dynamics, 100 kHz is above any joint's
#: current loop. Times in ms, us or ns read as s land outside (L7, L8 of issue 16).
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 100_000.0

#: Samples (rows, or messages per channel) one log may hold: 1 hour at the paper's
#: 600 Hz, 2 % to spare. Issue 16 bounds reading any input to about 500 MB, and a
#: 1-hour 600 Hz log (2.16 M samples) is the largest the benchmarks read: 572 MiB as
#: MCAP (benchmarks/RESULTS.md, "Log ingest"); 3.6 M samples would be about 1 GB. A
#: day of logging is many files (the scheduled job reads a folder of them): a day at
#: 600 Hz in one file would be 52 M samples.
MAX_ROWS = 2_200_000

#: Bytes of one log file (compressed size for .csv.gz, .mcap, .db3): 2.2 M rows of
#: all 11 channels as ``repr`` floats are about 460 MB of CSV.
MAX_LOG_BYTES = 1 << 30

#: Characters of one CSV line (header, metadata or data row); a row of 11 floats
#: is under 300 characters.
MAX_LINE = 65_536

#: Largest magnitude of each channel, SI (docs/data.md): angles up to what the
#: link's 24-bit counter of a 20 000 count/rev encoder holds (+-2635 rad, so
#: 1e4 rad), worm angles N (73) times that; torques and forces 100 times and
#: more the 12-bit channels' and motors' full scale (10 N m, 0.4 N m, 20 N);
#: deflections of a metre; times up to 1e10 s (year 2286 as a Unix time).
CHANNEL_LIMITS: dict[str, float] = {
    "t": 1e10,
    "theta": 1e4,
    "tau_u": 1e3,
    "tau_m_alpha": 100.0,
    "tau_m_beta": 100.0,
    "phi_alpha": 1e6,
    "phi_beta": 1e6,
    "theta_d": 1e4,
    "f_tip": 1e5,
    "d_tip": 1.0,
    "d_axial": 1.0,
}

assert set(CHANNEL_LIMITS) == set(CHANNEL_UNITS)


def too_many_rows(path: Path, channel: str, n: int) -> LogError:
    """The error for a log past :data:`MAX_ROWS`."""
    return LogError(
        path, channel, f"more than {MAX_ROWS} samples (the limit of one log, docs/data.md); "
        "split the log into shorter files",
    )  # fmt: skip


def check_rate(path: Path, t: np.ndarray, min_rate: float = MIN_RATE_HZ) -> float:
    """The sample rate (Hz, median interval); :class:`LogError` outside the plausible range."""
    if t.size < 2:
        raise LogError(
            path, "t", f"too short: {t.size} sample; a log needs at least 2 (a sample rate)"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        dt = float(np.median(np.diff(t)))
    rate = 1.0 / dt if dt > 0 else float("inf")
    if not min_rate <= rate <= MAX_RATE_HZ:
        raise LogError(
            path, "t", f"implausible sample rate {rate:.3g} Hz (median interval {dt:.3g} s; "
            f"expected {min_rate:g} Hz to {MAX_RATE_HZ:g} Hz): is t in s? A mapping file "
            "converts ms, us or ns (unit: ms)",
        )  # fmt: skip
    return rate


def check_ranges(path: Path, data: pd.DataFrame) -> None:
    """:class:`LogError` naming the first channel with a value beyond :data:`CHANNEL_LIMITS`."""
    t = data["t"].to_numpy(dtype=np.float64)
    for name in data.columns:
        limit = CHANNEL_LIMITS.get(str(name))
        if limit is None:
            continue
        values = np.abs(data[name].to_numpy(dtype=np.float64))
        k = int(np.argmax(values))
        if values[k] > limit:
            bad = int((values > limit).sum())
            raise LogError(
                path, str(name), f"value {float(data[name].iloc[k])!r} at t={float(t[k])!r} s "
                f"outside the plausible range +-{limit:g} {CHANNEL_UNITS[str(name)]} "
                f"({bad} of {values.size} samples)",
            )  # fmt: skip


def check_plausible(path: Path, data: pd.DataFrame) -> None:
    """Sample rate and channel ranges of a run read from ``path`` (docs/data.md).

    A static test (``f_tip`` and ``d_tip``, docs/data.md) may be a table read off
    the gauges by hand, a row a minute: it has no lower rate bound.

    Raises:
        LogError: fewer than 2 samples, a sample rate outside
            [:data:`MIN_RATE_HZ`, :data:`MAX_RATE_HZ`], or a value out of range.
    """
    if len(data) > MAX_ROWS:
        raise too_many_rows(path, "t", len(data))
    static = "f_tip" in data.columns and "d_tip" in data.columns
    check_rate(path, data["t"].to_numpy(dtype=np.float64), 0.0 if static else MIN_RATE_HZ)
    check_ranges(path, data)

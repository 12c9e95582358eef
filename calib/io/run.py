"""The canonical run: one logged (or simulated) experiment in SI units.

Every stage after ingest consumes a :class:`Run`. Channels are the canonical
names of docs/data.md (``t``, ``theta``, ``tau_u``, ``tau_m_alpha``, ...), all SI.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

#: Canonical channels and their SI units (docs/data.md, "Canonical channels").
CHANNEL_UNITS: dict[str, str] = {
    "t": "s",
    "theta": "rad",
    "tau_u": "N m",
    "tau_m_alpha": "N m",
    "tau_m_beta": "N m",
    "phi_alpha": "rad",
    "phi_beta": "rad",
    "theta_d": "rad",
    "f_tip": "N",
    "d_tip": "m",
    "d_axial": "m",
}


@dataclass
class Run:
    """One run: a DataFrame of canonical channels plus metadata.

    Attributes:
        data: one row per sample; column ``t`` (s, strictly increasing) and any
            of the canonical channels in :data:`CHANNEL_UNITS`, SI units.
        metadata: flat ``key -> str`` map (CSV ``# key: value`` lines, MCAP
            metadata records). The simulator stores the plant it ran as
            ``truth.<plant key>``.
        source: file the run was read from, if any.
        sha256: hex digest of the log, if any (:func:`calib.io.log_sha256`: a
            file's bytes; for a rosbag2 folder, its data files' digests in order).
        ingest: what loading did, for the user: sample rates found
            (``rate.<channel>``, Hz), how channels were aligned, trimming.
    """

    data: pd.DataFrame
    metadata: dict[str, str] = field(default_factory=dict)
    source: Path | None = None
    sha256: str | None = None
    ingest: dict[str, str] = field(default_factory=dict)

    @property
    def channels(self) -> list[str]:
        """Canonical channel names present, ``t`` first."""
        return [c for c in self.data.columns]

    @property
    def single_worm(self) -> bool:
        """A single-worm rig's log: no beta motor torque (docs/data.md)."""
        return "tau_m_beta" not in self.data

    @property
    def period(self) -> float:
        """Median sample period, s."""
        t = self.data["t"].to_numpy()
        return float(np.median(np.diff(t))) if t.size > 1 else float("nan")

    def segments(self, tolerance_periods: float = 10.0) -> list[slice]:
        """Row slices between gaps in time longer than ``tolerance_periods`` periods.

        docs/data.md: a gap is not an error; derivatives and filters never span one.
        """
        t = self.data["t"].to_numpy()
        if t.size < 2:
            return [slice(0, t.size)]
        cut = np.flatnonzero(np.diff(t) > tolerance_periods * self.period) + 1
        edges = [0, *cut.tolist(), t.size]
        return [slice(a, b) for a, b in itertools.pairwise(edges)]

    def truth(self) -> dict[str, float]:
        """Plant parameters the run was simulated with (``truth.*`` metadata)."""
        out: dict[str, float] = {}
        for key, value in self.metadata.items():
            if key.startswith("truth."):
                out[key[len("truth.") :]] = float(value)
        return out

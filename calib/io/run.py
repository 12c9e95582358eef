"""The canonical run: one logged (or simulated) experiment in SI units.

Every stage after ingest consumes a :class:`Run`. Channels are the canonical
names of DATA.md (``t``, ``theta``, ``tau_u``, ``tau_m_alpha``, ...), all SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

#: Canonical channels and their SI units (DATA.md, "Canonical channels").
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
        sha256: hex digest of that file's bytes, if any.
    """

    data: pd.DataFrame
    metadata: dict[str, str] = field(default_factory=dict)
    source: Path | None = None
    sha256: str | None = None

    @property
    def channels(self) -> list[str]:
        """Canonical channel names present, ``t`` first."""
        return [c for c in self.data.columns]

    def truth(self) -> dict[str, float]:
        """Plant parameters the run was simulated with (``truth.*`` metadata)."""
        out: dict[str, float] = {}
        for key, value in self.metadata.items():
            if key.startswith("truth."):
                out[key[len("truth.") :]] = float(value)
        return out

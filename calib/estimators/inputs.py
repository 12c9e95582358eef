"""What a run must hold before an estimator sees it: the motion channels and enough samples.

Checked by :func:`calib.estimators.api.estimate` so that a log without ``tau_u``
or one of two rows gives ``FILE: CHANNEL: reason`` (:class:`calib.io.LogError`),
not a ``KeyError`` or numpy's ``operands could not be broadcast``.
"""

from __future__ import annotations

from collections.abc import Sequence

from calib.io.errors import LogError
from calib.io.run import Run

#: Channels every estimator reads (calibrate's and report's list too).
MOTION_CHANNELS = ("theta", "tau_u", "tau_m_alpha")

#: Shortest run an estimator takes: the least-squares derivatives lose 4 sigma
#: (0.12 s) at each end of a segment, so below 1 s (or 100 samples) little is left.
MIN_SECONDS = 1.0
MIN_SAMPLES = 100


def check_runs(runs: Sequence[Run]) -> None:
    """Raise :class:`LogError` naming the first run that lacks a channel or is too short."""
    for k, run in enumerate(runs):
        where = run.source if run.source is not None else f"run {k + 1}"
        missing = [c for c in MOTION_CHANNELS if c not in run.data]
        if missing:
            raise LogError(
                where, missing[0], f"missing channel (estimation needs "
                f"{', '.join(MOTION_CHANNELS)}; missing {', '.join(missing)})",
            )  # fmt: skip
        t = run.data["t"].to_numpy()
        span = float(t[-1] - t[0]) if t.size else 0.0
        if t.size < MIN_SAMPLES or span < MIN_SECONDS:
            raise LogError(
                where, "t", f"too short for estimation: {t.size} samples over {span:.3g} s "
                f"(need at least {MIN_SAMPLES} samples and {MIN_SECONDS:g} s)",
            )  # fmt: skip

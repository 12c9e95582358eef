"""What a log holds and what it can serve: the data behind ``calib inspect``."""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.io.run import CHANNEL_UNITS, Run

DWELL_S = 0.3  # rest at least this long between motions counts as a dwell (breakaway)
WINDOW_S = 0.5  # displacement window for the direction of motion (2 counts: 1.3 mrad/s)


def _motion(run: Run) -> tuple[np.ndarray, float]:
    """Direction of motion per sample (+1, -1, 0 at rest) from the link encoder."""
    t = run.data["t"].to_numpy()
    if "theta" not in run.data:  # a static test without the link encoder: no motion seen
        return np.zeros(t.size), 0.0
    theta = run.data["theta"].to_numpy()
    steps = np.abs(np.diff(theta))
    steps = steps[steps > 0]
    res = float(steps.min()) if steps.size else 0.0
    n = max(1, round(WINDOW_S / run.period)) if t.size > 1 else 1
    direction = np.zeros(t.size)
    v_min = 0.0
    for seg in run.segments():
        th = theta[seg]
        if th.size <= n:
            continue
        d = th[n:] - th[:-n]  # displacement over the window, centred
        thr = max(2.0 * res, 1e-3 * WINDOW_S)  # two counts, or 1 mrad/s
        v_min = thr / WINDOW_S
        s = np.where(d > thr, 1.0, np.where(d < -thr, -1.0, 0.0))
        direction[seg.start + n // 2 : seg.start + n // 2 + s.size] = s
    return direction, v_min


def _runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def summarize(run: Run, gap_periods: float = 10.0) -> dict[str, Any]:
    """Channels, rates, duration, gaps, direction changes, dwells, uses (JSON-ready)."""
    data = run.data
    t = data["t"].to_numpy()
    segs = run.segments(gap_periods)
    gaps = [
        {"t": float(t[s.start - 1]), "length_s": float(t[s.start] - t[s.start - 1])}
        for s in segs[1:]
    ]
    channels = {
        c: {
            "unit": CHANNEL_UNITS[c],
            "rate_hz": float(run.ingest.get(f"rate.{c}", 1.0 / run.period)),
        }
        for c in data.columns
        if c != "t"
    }
    out: dict[str, Any] = {
        "file": str(run.source) if run.source else None,
        "sha256": run.sha256,
        "samples": int(t.size),
        "duration_s": float(t[-1] - t[0] + run.period) if t.size > 1 else 0.0,
        "rate_hz": float(1.0 / run.period) if t.size > 1 else 0.0,
        "channels": channels,
        "segments": len(segs),
        "gaps": gaps,
        "metadata": dict(run.metadata),
        "ingest": dict(run.ingest),
    }
    direction, v_min = _motion(run)
    moving = direction != 0
    signs = direction[moving]
    out["direction_changes"] = int(np.count_nonzero(np.diff(signs) != 0)) if signs.size else 0
    rests = _runs_of(~moving)
    dwell_n = max(1, round(DWELL_S / run.period)) if t.size > 1 else 1
    # a dwell is a rest between two motions (a breakaway follows it)
    out["dwells"] = sum(1 for a, b in rests if b - a >= dwell_n and a > 0 and b < t.size)
    out["moving_fraction"] = float(moving.mean()) if t.size else 0.0
    out["min_detectable_speed_rad_s"] = v_min
    out["uses"] = uses(run, out, direction)
    return out


def uses(run: Run, summary: dict[str, Any], direction: np.ndarray) -> dict[str, dict[str, Any]]:
    """Whether the log can serve friction, backlash or static calibration, and why not."""
    have = set(run.data.columns)

    def need(channels: list[str]) -> list[str]:
        return [c for c in channels if c not in have]

    out: dict[str, dict[str, Any]] = {}
    motors = ["tau_m_alpha"] + (["tau_m_beta"] if "tau_m_beta" in have else [])
    missing = need(["theta", "tau_u", *motors])
    reasons = [f"missing {', '.join(missing)}"] if missing else []
    if summary["moving_fraction"] < 0.05:
        reasons.append("the joint hardly moves")
    both = set(np.unique(direction)) >= {1.0, -1.0}
    if not both:
        reasons.append("motion in one direction only")
    out["friction"] = {"ok": not reasons, "why": "; ".join(reasons) or "motion logged both ways"}
    missing = need(["theta", "phi_alpha"])
    reasons = [f"missing {', '.join(missing)} (worm encoders)"] if missing else []
    if summary["direction_changes"] == 0:
        reasons.append("no direction reversal")
    out["backlash"] = {
        "ok": not reasons,
        "why": "; ".join(reasons) or "worm encoders and reversals",
    }
    missing = need(["f_tip", "d_tip"])
    if "d_axial" not in have and "theta" not in have:
        missing.append("d_axial or theta")
    out["static"] = {
        "ok": not missing,
        "why": f"missing {', '.join(missing)}" if missing else "tip force and deflection",
    }
    return out

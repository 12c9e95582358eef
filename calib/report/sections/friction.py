"""Stribeck friction: the curves of both files, the apparent mu per speed bin (fast and
slow sliding) and, with a breakaway test, its onsets against each file's threshold."""

from __future__ import annotations

from typing import Any

import numpy as np

from calib import PlantParams, mu_stribeck
from calib.report import plots
from calib.report.model import TITLES, Figure, Section, Table, fmt
from calib.report.sections.view import View


def _mu(p: PlantParams, w: str, v_mm: np.ndarray) -> np.ndarray:
    return mu_stribeck(
        v_mm * 1e-3, getattr(p, f"mu_s_{w}"), getattr(p, f"mu_d_{w}"), p.epsilon, p.gamma
    )


def _values(p: PlantParams | None, w: str) -> dict[str, float] | None:
    if p is None:
        return None
    return {"mu_s": getattr(p, f"mu_s_{w}"), "mu_d": getattr(p, f"mu_d_{w}"), "epsilon": p.epsilon}


def stribeck_section(v: View) -> Section:
    new = v.new.plant
    old = v.previous.plant if v.previous is not None else None
    fr: dict[str, Any] = v.rec.friction if isinstance(v.rec.friction, dict) else {"worms": {}}
    pts = fr.get("worms") or {}
    worms = tuple(pts) or (("alpha",) if v.rec.single_worm else ("alpha", "beta"))
    v_mm = np.logspace(-2, np.log10(60.0), 300)
    s = Section("stribeck", TITLES["stribeck"])
    curves: dict[str, dict[str, Any]] = {}
    for w in worms:
        c: dict[str, Any] = {
            "new": _mu(new, w, v_mm),
            "old": None if old is None else _mu(old, w, v_mm),
        }
        c.update(pts.get(w) or {})
        curves[w] = c
        s.numbers[w] = {
            "new": _values(new, w),
            "previous": _values(old, w),
            "points": c.get("points", []),
            "slow_points": c.get("slow_points", []),
        }
    cap = (
        "μ(v) = μ_d + (μ_s − μ_d) exp(−|v|/(ε cos γ)) per worm, new file (solid) and "
        "previous (dashed)"
    )
    if pts:
        n_slow = sum(len(c.get("slow_points", [])) for c in curves.values())
        cap += (
            "; points: the apparent μ of that worm fitted to eq (7) in each speed bin of "
            "the logs' case-I samples (the other parameters at the new file), ±1 std; "
            "squares: the same below 3 mm/s, in the estimator's steady slow sliding "
            f"({n_slow} bins with 30 samples or more); grey: speeds below the slowest "
            "sample used"
        )
        s.tables.append(
            Table(
                ["worm", "range", "v (mm/s)", "apparent μ", "std", "new curve", "samples"],
                [
                    [
                        w,
                        kind,
                        fmt(p["v_mm_s"], 3),
                        fmt(p["mu"], 4),
                        fmt(p["mu_std"], 2),
                        fmt(p["mu_new_curve"], 4),
                        str(p["samples"]),
                    ]
                    for w in worms
                    for kind, key in (("all", "points"), ("slow", "slow_points"))
                    for p in curves[w].get(key, [])
                ],
                "Apparent friction per speed bin",
            )
        )
        if not n_slow:
            s.text.append(
                "No slow points: the estimator kept fewer than 30 steady samples below 3 mm/s, "
                "so the Stribeck drop (mu_s, epsilon) is not backed by the motion logs."
            )
    else:
        why = fr.get("why_no_points")
        s.text.append(
            "No motion log given (--logs): curves only, no measured points."
            if not why
            else f"No measured points: {why}."
        )
    s.figures.append(Figure("stribeck", cap + ".", plots.stribeck(curves, v_mm)))
    b = fr.get("breakaway")
    if b:
        s.numbers["breakaway"] = b
        s.figures.append(Figure("breakaway", _breakaway_caption(b, new), plots.breakaway(b)))
    return s


def _breakaway_caption(b: dict[str, Any], new: PlantParams) -> str:
    ru = b.get("runup") or {}
    eps = ""
    if (ru.get("identified") or {}).get("epsilon"):
        eps = (
            f" The run-up fit through the same breakaways gives epsilon "
            f"{fmt(ru['params']['epsilon'], 3)} ± {fmt(ru['std']['epsilon'], 2)} m/s "
            f"(file: {fmt(new.epsilon, 3)})."
        )
    elif ru.get("why"):
        eps = f" Epsilon: {ru['why']}."
    return (
        f"Breakaway test: the leading worm's motor torque at each of the {len(b['onsets'])} "
        "stick-to-slip onsets (±1 std) against the breakaway threshold of eq (11)/(13) "
        "under the new file (filled) and the previous one (hollow), at the onset's user "
        "and follower torques. Points on the diagonal: the file's mu_s explains the onsets." + eps
    )

"""Force steps of a static test: plateaus of the force, their side and branch.

A step test holds the force at levels (2.5 N apart in the procedure) for a few
seconds each; each plateau, averaged over its settled part, is one point of the
branch fit (:mod:`calib.measure.static_fit`). Derivations: ``docs/measurement.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Point:
    f: float  # N
    side: float  # +1 / -1
    branch: float  # +1 unloading, -1 loading
    y: dict[str, float]  # share -> mean deflection, m at the tip
    static: dict[str, bool]  # share -> its reading did not change over the plateau


def robust_sigma(x: NDArray[np.float64]) -> float:
    """White-noise std from successive differences (MAD / sqrt 2), 0 for a clean signal."""
    if x.size < 3:
        return 0.0
    d = np.diff(x)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def plateaus(f: NDArray[np.float64], period: float, min_s: float) -> list[tuple[int, int]]:
    """Steps of the force: runs whose force stays within a noise band, settled part only.

    A sample is steady when the force's range over the surrounding 0.2 s is below
    ``6 sigma + 0.5 %`` of the largest force, capped at 2 % of it (load steps are
    larger; the cap keeps a log of one reading per step, whose differences are
    all steps, from looking noisy); runs of at least ``min_s`` are steps (one
    sample is enough in such a log). The first fifth of each run is dropped
    (settling, creep).
    """
    f_max = float(np.max(np.abs(f)))
    tol = min(6.0 * robust_sigma(f) + 0.005 * f_max, 0.02 * f_max)
    w = max(1, round(0.2 / period))
    steady = np.ones(f.size, dtype=bool)
    if f.size > w > 1:
        win = np.lib.stride_tricks.sliding_window_view(f, w)
        moving = np.ptp(win, axis=1) > tol
        for k in range(w):  # a sample is moving if any window holding it moves
            steady[k : k + moving.size] &= ~moving
    cut = np.flatnonzero(np.abs(np.diff(f)) > tol) + 1  # one reading per step
    brk = np.zeros(f.size, dtype=bool)
    brk[cut] = True
    edges = np.flatnonzero((np.diff(steady.astype(np.int8)) != 0) | brk[1:]) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [f.size]))
    min_n = max(1, round(min_s / period))
    out = []
    for a, z in zip(starts, stops, strict=True):
        if steady[a] and z - a >= min_n:
            out.append((a + (z - a) // 5, z))
    return out


def label(forces: list[float], tol: float) -> list[tuple[float, float]]:
    """(side, branch) of each step: side kept at zero load, branch by |f| rising or falling."""
    out = []
    side, branch, prev = 0.0, -1.0, 0.0
    for f in forces:
        new_side = math.copysign(1.0, f) if abs(f) > tol else side
        a = new_side * f
        if new_side != side:
            branch = -1.0
        elif a > prev + tol:
            branch = -1.0
        elif a < prev - tol:
            branch = 1.0
        side, prev = new_side, (a if new_side != 0.0 else 0.0)
        out.append((side, branch))
    return out


def group(points: list[Point], tol: float) -> list[Point]:
    """Average the steps of one side, branch and force (repeated cycles)."""
    out: list[Point] = []
    keys = sorted({(p.side, p.branch) for p in points})
    for side, branch in keys:
        ps = sorted((p for p in points if (p.side, p.branch) == (side, branch)), key=lambda p: p.f)
        groups: list[list[Point]] = [[ps[0]]]
        for p in ps[1:]:
            if p.f - groups[-1][-1].f > tol:
                groups.append([p])
            else:
                groups[-1].append(p)
        for g in groups:
            y = {k: float(np.mean([p.y[k] for p in g])) for k in g[0].y}
            st = {k: all(p.static[k] for p in g) for k in g[0].static}
            out.append(Point(float(np.mean([p.f for p in g])), side, branch, y, st))
    return out


def floor(pts: list[Point], key: str, res: float) -> float:
    """Reading error of a step whose reading never changed: uniform over one count."""
    if not pts:
        return 0.0
    frac = np.mean([p.static[key] for p in pts])
    return res / math.sqrt(12.0) if frac > 0.5 else 0.0


def step_points(
    f: NDArray[np.float64],
    shares: dict[str, NDArray[np.float64]],
    res: dict[str, float],
    steps: list[tuple[int, int]],
) -> list[Point]:
    """One point per step (side, branch, mean of each share), steps of one side,
    branch and force averaged; the steps before the first load are left out (the
    worm's place in its play is unknown there)."""
    forces = [float(np.mean(f[a:z])) for a, z in steps]
    f_tol = 0.02 * float(np.max(np.abs(forces)))  # steps are larger; plateau means are not
    points = []
    for (a, z), (side, branch), fm in zip(steps, label(forces, f_tol), forces, strict=True):
        if side == 0.0:
            continue
        y = {k: float(np.mean(v[a:z])) for k, v in shares.items()}
        static = {k: bool(np.ptp(v[a:z]) < 0.25 * max(res[k], 1e-300)) for k, v in shares.items()}
        points.append(Point(fm, side, branch, y, static))
    return group(points, f_tol) if points else []

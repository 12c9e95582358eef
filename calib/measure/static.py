"""End-float and link/shaft flexibility from a static deflection test.

The joint stands still (self-locking) while a force ``f_tip`` (N) loads the tool
tip, at ``L`` (m) from the axis, in steps, loading then unloading, both ways.
Per step (a plateau of the force) the test logs the tip deflection ``d_tip``
(m, external gauge) and either the worm's axial displacement ``d_axial`` (m) or
the link angle ``theta`` (rad). The wheel's rotation due to end-float is
``delta_theta = d_axial / r_theta`` (the thread's axial travel equals the
wheel's surface travel, ``z = x tan(gamma)`` in docs/model.md) or ``delta_theta``
read from the encoder; its share of the tip deflection is ``L delta_theta``;
link/shaft flexibility is the rest, ``d_tip - L delta_theta`` (docs/model.md).

Each share ``q`` (m at the tip) is fitted over the steps by linear least squares:

    q = a + k f + (p/2) sigma + (h/2) beta sigma

``sigma`` the side of the load (+1/-1, kept at zero load: the worm stays at the
end of its play where the last load put it), ``beta`` +1 unloading, -1 loading:
``k`` the compliance (m/N), ``p`` the dead band at load reversal (play), ``h``
the hysteresis (unloading minus loading). ``end_float_compliance = k_ef / L^2``
(rad/(N m) at the link). Derivations and the procedure: ``docs/measurement.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.io.errors import LogError
from calib.io.run import Run
from calib.measure.backlash import resolution
from calib.model.params import PlantParams

DEFAULT_LEVER_M = 0.4  # docs/model.md: link length to the tool tip


@dataclass(frozen=True)
class Share:
    """One share of the tip deflection, fitted over the load steps (SI, m at the tip).

    Attributes:
        m_per_N, m_per_N_std: compliance at the tip, m/N.
        play, play_std: dead band at load reversal, m at the tip (None: the load
            never reversed).
        hysteresis, hysteresis_std: unloading minus loading deflection, m (None:
            no unloading steps).
        loading_m_per_N, unloading_m_per_N (+ ``_std``): the branches fitted alone.
        rms_residual: rms residual of the fit over the steps, m.
    """

    m_per_N: float
    m_per_N_std: float
    play: float | None
    play_std: float | None
    hysteresis: float | None
    hysteresis_std: float | None
    loading_m_per_N: float | None
    loading_m_per_N_std: float | None
    unloading_m_per_N: float | None
    unloading_m_per_N_std: float | None
    rms_residual: float


@dataclass(frozen=True)
class StaticResult:
    """Static test result (SI; ``*_mm_per_N`` in mm of tip deflection per N at the tip).

    Attributes:
        lever_m: lever used, m. r_theta: wheel pitch radius used, m.
        end_float_source: ``"d_axial"`` or ``"theta"``.
        end_float_compliance(_std): rad/(N m) at the link.
        end_float_mm_per_N(_std), link_mm_per_N(_std), total_mm_per_N(_std): mm/N.
        link_compliance(_std): m/N at the tip (docs/data.md ``link_compliance``).
        end_float_play(_std): worm axial play, m (None if the load never reversed);
            ``end_float_play_rad``: the same as link rotation, rad.
        end_float_hysteresis(_std), link_hysteresis(_std): m at the tip.
        branches: per share, the loading and unloading slopes, mm/N.
        table: Table 3 style deflections from zero, mm, at ``table_forces``.
        n_steps, n_points: force plateaus found, and points fitted (steps of
            the same side, branch and force averaged).
        notes: anything the user should know.
    """

    lever_m: float
    r_theta: float
    end_float_source: str
    end_float_compliance: float
    end_float_compliance_std: float
    end_float_mm_per_N: float
    end_float_mm_per_N_std: float
    link_compliance: float
    link_compliance_std: float
    link_mm_per_N: float
    link_mm_per_N_std: float
    total_mm_per_N: float
    total_mm_per_N_std: float
    end_float_play: float | None
    end_float_play_std: float | None
    end_float_play_rad: float | None
    end_float_hysteresis: float | None
    end_float_hysteresis_std: float | None
    link_hysteresis: float | None
    link_hysteresis_std: float | None
    branches: dict[str, dict[str, float | None]]
    table: tuple[dict[str, float], ...]
    n_steps: int
    n_points: int
    source: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: floats (SI, or mm/N where the key says so) or None."""
        out: dict[str, Any] = {}
        for key, value in self.__dict__.items():
            if isinstance(value, float | np.floating):
                out[key] = float(value) if math.isfinite(value) else None
            else:
                out[key] = value
        out["table"] = [dict(row) for row in self.table]
        out["notes"] = list(self.notes)
        return out


@dataclass(frozen=True)
class _Point:
    f: float  # N
    side: float  # +1 / -1
    branch: float  # +1 unloading, -1 loading
    y: dict[str, float]  # share -> mean deflection, m at the tip
    static: dict[str, bool]  # share -> its reading did not change over the plateau


def _robust_sigma(x: NDArray[np.float64]) -> float:
    """White-noise std from successive differences (MAD / sqrt 2), 0 for a clean signal."""
    if x.size < 3:
        return 0.0
    d = np.diff(x)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def _plateaus(f: NDArray[np.float64], period: float, min_s: float) -> list[tuple[int, int]]:
    """Steps of the force: runs whose force stays within a noise band, settled part only.

    A sample is steady when the force's range over the surrounding 0.2 s is below
    ``6 sigma + 0.5 %`` of the largest force, capped at 2 % of it (load steps are
    larger; the cap keeps a log of one reading per step, whose differences are
    all steps, from looking noisy); runs of at least ``min_s`` are steps (one
    sample is enough in such a log). The first fifth of each run is dropped
    (settling, creep).
    """
    f_max = float(np.max(np.abs(f)))
    tol = min(6.0 * _robust_sigma(f) + 0.005 * f_max, 0.02 * f_max)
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


def _label(forces: list[float], tol: float) -> list[tuple[float, float]]:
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


def _group(points: list[_Point], tol: float) -> list[_Point]:
    """Average the steps of one side, branch and force (repeated cycles)."""
    out: list[_Point] = []
    keys = sorted({(p.side, p.branch) for p in points})
    for side, branch in keys:
        ps = sorted((p for p in points if (p.side, p.branch) == (side, branch)), key=lambda p: p.f)
        groups: list[list[_Point]] = [[ps[0]]]
        for p in ps[1:]:
            if p.f - groups[-1][-1].f > tol:
                groups.append([p])
            else:
                groups[-1].append(p)
        for g in groups:
            y = {k: float(np.mean([p.y[k] for p in g])) for k in g[0].y}
            st = {k: all(p.static[k] for p in g) for k in g[0].static}
            out.append(_Point(float(np.mean([p.f for p in g])), side, branch, y, st))
    return out


def _ols(X: NDArray[np.float64], y: NDArray[np.float64], floor: float):
    """Least squares with covariance ``s^2 (X^T X)^-1``, ``s`` at least ``floor``."""
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ beta
    dof = max(1, X.shape[0] - X.shape[1])
    s2 = max(float(r @ r) / dof, floor**2)
    cov = s2 * np.linalg.pinv(X.T @ X)
    return beta, np.sqrt(np.diag(cov)), float(np.sqrt(np.mean(r**2)))


def _fit_share(pts: list[_Point], key: str, floor: float, path, n_min: int) -> Share:
    f = np.array([p.f for p in pts])
    side = np.array([p.side for p in pts])
    br = np.array([p.branch for p in pts])
    y = np.array([p.y[key] for p in pts])
    has_play = bool(f.size) and np.ptp(side) > 0
    has_hyst = bool(f.size) and np.ptp(br) > 0
    cols = [np.ones_like(f), f]
    if has_play:
        cols.append(0.5 * side)
    if has_hyst:
        cols.append(0.5 * br * side)
    need = max(n_min, len(cols) + 2)
    if len(pts) < need:
        raise LogError(
            path, "f_tip",
            f"too few load steps: {len(pts)} distinct steps found, at least {need} needed "
            "(loading and unloading, docs/measurement.md)",
        )  # fmt: skip
    X = np.column_stack(cols)
    beta, std, rms = _ols(X, y, floor)
    i = 2
    play = play_std = hyst = hyst_std = None
    if has_play:
        play, play_std = float(beta[i]), float(std[i])
        i += 1
    if has_hyst:
        hyst, hyst_std = float(beta[i]), float(std[i])
    branch: dict[float, tuple[float | None, float | None]] = {}
    for b in (-1.0, 1.0):
        m = br == b
        two_sided = m.any() and np.ptp(side[m]) > 0
        cols_b = [np.ones(m.sum()), f[m]] + ([0.5 * side[m]] if two_sided else [])
        if m.sum() >= len(cols_b) + 1:
            bb, sb, _ = _ols(np.column_stack(cols_b), y[m], floor)
            branch[b] = (float(bb[1]), float(sb[1]))
        else:
            branch[b] = (None, None)
    return Share(
        float(beta[1]), float(std[1]), play, play_std, hyst, hyst_std,
        *branch[-1.0], *branch[1.0], rms,
    )  # fmt: skip


def _floor(pts: list[_Point], key: str, res: float) -> float:
    """Reading error of a step whose reading never changed: uniform over one count."""
    if not pts:
        return 0.0
    frac = np.mean([p.static[key] for p in pts])
    return res / math.sqrt(12.0) if frac > 0.5 else 0.0


def measure_static(
    run: Run,
    lever_m: float | None = None,
    r_theta: float | None = None,
    table_forces: tuple[float, ...] = (10.0, 20.0),
    min_plateau_s: float = 0.5,
) -> StaticResult:
    """End-float compliance, axial play and link/shaft flexibility from a static test.

    Args:
        run: a log with ``f_tip`` (N), ``d_tip`` (m) and ``d_axial`` (m) or ``theta`` (rad).
        lever_m: axis to tip, m (default: the log's ``lever_m`` metadata, else 0.4).
        r_theta: wheel pitch radius, m, for ``d_axial`` (default: the log's
            ``r_theta`` metadata, else Table 1's 0.025).
        table_forces: forces (N) of the Table 3 style summary.
        min_plateau_s: shortest force step used, s.

    Raises:
        LogError: missing channels (named), no load, or too few load steps.
    """
    path = run.source or "<run>"
    have = ", ".join(map(str, run.data.columns))
    missing = [c for c in ("f_tip", "d_tip") if c not in run.data]
    if missing:
        raise LogError(
            path, ", ".join(missing),
            f"missing channel{'s' if len(missing) > 1 else ''}: a static test needs f_tip "
            f"and d_tip (channels present: {have})",
        )  # fmt: skip
    ef_key = "d_axial" if "d_axial" in run.data else "theta" if "theta" in run.data else None
    if ef_key is None:
        raise LogError(
            path, "d_axial, theta",
            f"missing channels: end-float needs d_axial or theta (channels present: {have})",
        )  # fmt: skip
    L = float(lever_m if lever_m is not None else run.metadata.get("lever_m", DEFAULT_LEVER_M))
    r_meta = run.metadata.get("r_theta", PlantParams().r_theta)
    r_th = float(r_theta if r_theta is not None else r_meta)
    if not (L > 0.0 and r_th > 0.0):
        raise LogError(path, "file", f"lever ({L} m) and r_theta ({r_th} m) must be > 0")
    f = run.data["f_tip"].to_numpy(dtype=np.float64)
    if np.max(np.abs(f)) <= 0.0:
        raise LogError(path, "f_tip", "no load applied (f_tip is zero throughout)")
    d_tip = run.data["d_tip"].to_numpy(dtype=np.float64)
    raw = run.data[ef_key].to_numpy(dtype=np.float64)
    to_tip = L / r_th if ef_key == "d_axial" else L  # reading -> m at the tip
    d_ef = raw * to_tip
    shares = {"end_float": d_ef, "link": d_tip - d_ef, "total": d_tip}
    res = {"end_float": resolution(raw) * to_tip, "total": resolution(d_tip)}
    res["link"] = math.hypot(res["end_float"], res["total"])
    steps = _plateaus(f, run.period, min_plateau_s)
    if not steps:
        raise LogError(path, "f_tip", "no steady force step found (docs/measurement.md)")
    forces = [float(np.mean(f[a:z])) for a, z in steps]
    f_tol = 0.02 * float(np.max(np.abs(forces)))  # steps are larger; plateau means are not
    points = []
    for (a, z), (side, branch), fm in zip(steps, _label(forces, f_tol), forces, strict=True):
        if side == 0.0:
            continue  # before the first load: the worm's place in its play is unknown
        y = {k: float(np.mean(v[a:z])) for k, v in shares.items()}
        static = {k: bool(np.ptp(v[a:z]) < 0.25 * max(res[k], 1e-300)) for k, v in shares.items()}
        points.append(_Point(fm, side, branch, y, static))
    pts = _group(points, f_tol) if points else []
    fits = {k: _fit_share(pts, k, _floor(pts, k, res[k]), path, 4) for k in shares}
    ef, link, tot = fits["end_float"], fits["link"], fits["total"]
    notes = []
    if ef.play is None:
        notes.append("the load never reversed: end-float play not observable")
    if ef.hysteresis is None:
        notes.append("no unloading steps: hysteresis not observable")
    if ef.m_per_N < 0 or link.m_per_N < 0:
        notes.append("negative compliance: a gauge or the force is signed the other way")
    if ef_key == "theta":
        notes.append("end-float from the link encoder: coarse at these loads, and it includes "
                     "the mesh (tooth) compliance")  # fmt: skip
    mm = 1e3
    play_ax = None if ef.play is None else ef.play * r_th / L

    def scaled(x: float | None, k: float) -> float | None:
        return None if x is None else x * k

    return StaticResult(
        lever_m=L,
        r_theta=r_th,
        end_float_source=ef_key,
        end_float_compliance=ef.m_per_N / L**2,
        end_float_compliance_std=ef.m_per_N_std / L**2,
        end_float_mm_per_N=ef.m_per_N * mm,
        end_float_mm_per_N_std=ef.m_per_N_std * mm,
        link_compliance=link.m_per_N,
        link_compliance_std=link.m_per_N_std,
        link_mm_per_N=link.m_per_N * mm,
        link_mm_per_N_std=link.m_per_N_std * mm,
        total_mm_per_N=tot.m_per_N * mm,
        total_mm_per_N_std=tot.m_per_N_std * mm,
        end_float_play=play_ax,
        end_float_play_std=scaled(ef.play_std, r_th / L),
        end_float_play_rad=scaled(ef.play, 1.0 / L),
        end_float_hysteresis=ef.hysteresis,
        end_float_hysteresis_std=ef.hysteresis_std,
        link_hysteresis=link.hysteresis,
        link_hysteresis_std=link.hysteresis_std,
        branches={
            name: {
                "loading_mm_per_N": scaled(s.loading_m_per_N, mm),
                "loading_mm_per_N_std": scaled(s.loading_m_per_N_std, mm),
                "unloading_mm_per_N": scaled(s.unloading_m_per_N, mm),
                "unloading_mm_per_N_std": scaled(s.unloading_m_per_N_std, mm),
            }
            for name, s in fits.items()
        },
        table=tuple(
            {
                "force_N": float(F),
                "total_mm": tot.m_per_N * F * mm,
                "end_float_mm": ef.m_per_N * F * mm,
                "link_mm": link.m_per_N * F * mm,
            }
            for F in table_forces
        ),
        n_steps=len(steps),
        n_points=len(pts),
        source=str(run.source) if run.source else None,
        notes=tuple(notes),
    )

"""Backlash (lost motion) of each worm mesh from a reversal test or a motion log.

Per worm ``w`` the deviation ``e = theta - phi_w / N_w`` (rad at the link) is
fitted with a play (backlash) operator ``P_b`` of width ``b``:

- worm-driven (the motor moves the worm, the link lags):  ``theta = c + P_b[phi_w/N]``;
- link-driven (the user or a load moves the link, the worm follows, the usual
  case on this admittance-controlled joint): ``phi_w/N = P_b[theta] - c``.

Both read ``e = c + s z_b(x)`` with ``z_b(x) = x - P_b[x]`` (+-b/2 on a flank),
``s = -1, x = phi/N`` or ``s = +1, x = theta``. ``b`` (rad) and ``c`` (rad) are
fitted by a 1-D grid over ``b`` then ``scipy.optimize.least_squares`` (soft-L1
loss, so that the transients across the gap do not pull the fit); the mode
with the lower cost is kept. The std of ``b`` comes from the spread of the
per-reversal estimates (level on one flank minus level on the other), divided
by the square root of their number, with the encoders' quantization as a floor.

The ISO 230-2 style figures come from the dwells: positional deviation
``x = theta - phi/N`` at each stop, grouped by target and approach direction;
reversal value ``B_i = mean(x from above) - mean(x from below)`` and the
bidirectional repeatability ``R_i = max(2 s_up + 2 s_down + |B_i|, 4 s_up, 4 s_down)``.
Derivations and the rig procedure: ``docs/measurement.md``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.optimize import least_squares

from calib.io.errors import LogError
from calib.io.run import Run
from calib.model.params import PlantParams

WORMS: tuple[str, ...] = ("alpha", "beta")

#: a worm whose angle over N spans less than this fraction of the link's travel
#: is taken as not engaged (disengaged, or a dead encoder)
ENGAGED_FRACTION = 0.5


@njit(cache=True)
def play_state(x, b, reset):  # pragma: no cover - compiled
    """Play operator of width ``b`` on ``x``: state, flank label and validity.

    Returns ``z = x - P_b[x]`` (in [-b/2, b/2]), ``label`` (+1 when the output was
    last dragged by a rising input, i.e. ``z = +b/2``; -1 for ``z = -b/2``; 0 inside
    the band) and ``valid`` (False until the input has spanned ``b`` since the
    last reset, before which the unknown initial state matters). ``reset`` is True
    at the first sample of each segment; the operator restarts centred there.
    """
    n = x.size
    z = np.empty(n)
    label = np.zeros(n, np.int8)
    valid = np.zeros(n, np.bool_)
    h = 0.5 * b
    y = 0.0
    last = 0
    lo = 0.0
    hi = 0.0
    for k in range(n):
        xk = x[k]
        if reset[k]:
            y = xk
            last = 0
            lo = xk
            hi = xk
        if xk < lo:
            lo = xk
        if xk > hi:
            hi = xk
        if xk - h > y:
            y = xk - h
            last = 1
        elif xk + h < y:
            y = xk + h
            last = -1
        z[k] = xk - y
        if last == 1 and y == xk - h:
            label[k] = 1
        elif last == -1 and y == xk + h:
            label[k] = -1
        valid[k] = hi - lo >= b
    return z, label, valid


@dataclass(frozen=True)
class TargetDeviation:
    """ISO 230-2 figures at one target position (rad at the link).

    Attributes:
        worm: the worm whose encoder gives the reference ``phi/N``.
        position: mean link angle of the stops at this target, rad.
        n_from_below, n_from_above: approaches in + and in - direction.
        mean_from_below, mean_from_above: mean deviation ``theta - phi/N``, rad.
        std_from_below, std_from_above: their sample std, rad (None below 2 approaches).
        reversal: ``B_i = mean_from_above - mean_from_below``, rad.
        reversal_std: std of ``B_i``, rad.
        repeatability: bidirectional ``R_i`` (ISO 230-2), rad.
    """

    worm: str
    position: float
    n_from_below: int
    n_from_above: int
    mean_from_below: float
    mean_from_above: float
    std_from_below: float | None
    std_from_above: float | None
    reversal: float
    reversal_std: float | None
    repeatability: float | None

    def as_dict(self) -> dict[str, Any]:
        return {k: _json(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class WormBacklash:
    """Lost motion of one worm mesh (all angles rad at the link).

    Attributes:
        worm: ``"alpha"`` or ``"beta"``.
        ratio: the reduction ratio ``N`` used (phi / theta).
        backlash, backlash_std: play-operator width ``b`` and its std, rad.
        offset: ``c``, the mean deviation between the two flanks, rad.
        drive: ``"link"`` (link leads, the worm follows) or ``"worm"`` (link lags).
        n_reversals: flank changes used for the std.
        reversal_estimates: per-reversal estimates of ``b``, rad.
        rms_residual: rms of the fit's residual, rad.
        reversal_value: ``|mean B_i|``, rad; ``reversal_value_signed`` keeps the sign
            (negative when the link leads); ``reversal_value_max``: ISO's
            ``B = max |B_i|``; ``repeatability``: ISO's ``R = max R_i``.
        reversal_source: ``"targets"`` (targets approached both ways), ``"pooled"``
            (all stops pooled: no target approached both ways) or ``"none"``.
        per_target: the targets approached from both directions.
        n_dwells: stops used (approaches).
    """

    worm: str
    ratio: float
    backlash: float
    backlash_std: float
    offset: float
    drive: str
    n_reversals: int
    reversal_estimates: tuple[float, ...]
    rms_residual: float
    reversal_value: float | None
    reversal_value_std: float | None
    reversal_value_signed: float | None
    reversal_value_max: float | None
    repeatability: float | None
    reversal_source: str
    per_target: tuple[TargetDeviation, ...]
    n_dwells: int

    def as_dict(self) -> dict[str, Any]:
        out = {k: _json(v) for k, v in self.__dict__.items() if k != "per_target"}
        out["reversal_estimates"] = [float(v) for v in self.reversal_estimates]
        out["per_target"] = [p.as_dict() for p in self.per_target]
        return out


@dataclass(frozen=True)
class BacklashResult:
    """Backlash of a joint: combined over the engaged worms, and per worm.

    Attributes:
        backlash, backlash_std: lost motion ``b``, rad at the link (mean over the
            worms measured; std includes half their difference).
        reversal_value, reversal_value_std: ISO 230-2 style ``|mean B|``, rad.
        repeatability: ISO bidirectional repeatability, rad (worst worm).
        per_target: every worm's targets.
        per_worm: worm name -> :class:`WormBacklash`.
        rig: ``"single-worm"`` or ``"dual-worm"`` (channels present).
        source: the log, if any.
        notes: what the user should know (unobservable parts, worms skipped).
    """

    backlash: float
    backlash_std: float
    reversal_value: float | None
    reversal_value_std: float | None
    repeatability: float | None
    per_target: tuple[TargetDeviation, ...]
    per_worm: dict[str, WormBacklash]
    rig: str
    source: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: floats (rad) or None, lists, strings."""
        return {
            "backlash": float(self.backlash),
            "backlash_std": float(self.backlash_std),
            "reversal_value": _json(self.reversal_value),
            "reversal_value_std": _json(self.reversal_value_std),
            "repeatability": _json(self.repeatability),
            "per_target": [p.as_dict() for p in self.per_target],
            "per_worm": {k: v.as_dict() for k, v in self.per_worm.items()},
            "rig": self.rig,
            "source": self.source,
            "notes": list(self.notes),
            "units": "rad at the link",
        }


def _json(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def resolution(x: NDArray[np.float64]) -> float:
    """Quantization step of a channel: the smallest step between its distinct values.

    0.0 for a channel with fewer than two distinct values.
    """
    v = np.unique(x)
    d = np.diff(v)
    scale = max(1.0, float(np.max(np.abs(v)))) if v.size else 1.0
    d = d[d > 1e-12 * scale]
    return float(np.min(d)) if d.size else 0.0


def _reset_mask(run: Run) -> NDArray[np.bool_]:
    reset = np.zeros(len(run.data), dtype=bool)
    for s in run.segments():
        reset[s.start] = True
    return reset


def _soft_l1(r: NDArray[np.float64], scale: float) -> float:
    return float(0.5 * scale**2 * np.sum(2.0 * (np.sqrt(1.0 + (r / scale) ** 2) - 1.0)))


@dataclass(frozen=True)
class _Fit:
    b: float
    c: float
    s: float  # -1 worm-driven, +1 link-driven
    scale: float  # soft-L1 scale, rad
    cost: float
    z: NDArray[np.float64]
    label: NDArray[np.int8]
    valid: NDArray[np.bool_]


def _fit_mode(e, x, reset, s, b_max, scale, min_run) -> _Fit:
    """Least-squares (soft-L1) fit of ``e = c + s z_b(x)`` over ``b`` in [0, b_max].

    A grid over ``b`` (offset: median) starts ``least_squares`` on every valid
    sample; a second fit keeps only the samples of the flank runs that are on a
    flank (:func:`_flank_runs`), so that the loop ringing across the gap and a
    wheel floating in the gap at rest do not bias ``b``.
    """
    grid = np.linspace(0.0, b_max, 61)
    costs = np.empty(grid.size)
    offsets = np.empty(grid.size)
    for i, b in enumerate(grid):
        z, _, valid = play_state(x, b, reset)
        r = (e - s * z)[valid]
        offsets[i] = np.median(r)
        costs[i] = _soft_l1(r - offsets[i], scale)
    i = int(np.argmin(costs))
    p0 = np.array([grid[i], offsets[i]])
    use = np.ones(e.size, dtype=bool)

    def residual(p: NDArray[np.float64]) -> NDArray[np.float64]:
        z, _, valid = play_state(x, p[0], reset)
        return np.where(valid & use, e - p[1] - s * z, 0.0)

    for _ in range(2):
        sol = least_squares(
            residual, p0, bounds=([0.0, -np.inf], [b_max, np.inf]),
            loss="soft_l1", f_scale=scale, x_scale=[scale, scale],
        )  # fmt: skip
        p0 = sol.x
        z, label, valid = play_state(x, p0[0], reset)
        fit = _Fit(float(p0[0]), float(p0[1]), s, scale, 0.0, z, label, valid)
        use = np.zeros(e.size, dtype=bool)
        for _, idx in _flank_runs(e, fit, min_run):
            use[idx] = True
    cost = _soft_l1(np.where(valid, e - fit.c - s * z, 0.0), scale)
    return _Fit(fit.b, fit.c, s, scale, cost, z, label, valid)


def _flank_runs(e, fit: _Fit, min_run: int) -> list[tuple[int, NDArray[np.int64]]]:
    """Stretches on one flank: (label, sample indices), same-label neighbours merged.

    A stretch is a run of one nonzero label at least ``min_run`` samples long
    whose median deviation is within ``max(b/4, 2 f_scale)`` of the flank's level
    ``c + s label b/2``; others are the wheel floating in the gap or the loop
    ringing across it, where the play model does not hold.
    """
    lab = np.where(fit.valid, fit.label, 0)
    edges = np.flatnonzero(np.diff(lab) != 0) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [lab.size]))
    tol = max(0.25 * fit.b, 2.0 * fit.scale)
    runs: list[tuple[int, NDArray[np.int64]]] = []
    for a, z in zip(starts, stops, strict=True):
        lab_a = int(lab[a])
        if lab_a == 0 or z - a < min_run:
            continue
        level = fit.c + fit.s * lab_a * 0.5 * fit.b
        if abs(float(np.median(e[a:z])) - level) > tol:
            continue
        idx = np.arange(a, z)
        if runs and runs[-1][0] == lab_a:
            runs[-1] = (lab_a, np.concatenate((runs[-1][1], idx)))
        else:
            runs.append((lab_a, idx))
    return runs


def _reversal_estimates(e, fit: _Fit, min_run: int) -> NDArray[np.float64]:
    """Per flank change: level on the + flank minus level on the - flank, rad."""
    levels = [(lab, float(np.median(e[idx]))) for lab, idx in _flank_runs(e, fit, min_run)]
    out = [fit.s * l2 * (v2 - v1) for (_, v1), (l2, v2) in itertools.pairwise(levels)]
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True)
class _Options:
    """Tuning of :func:`measure_worm` (see its docstring)."""

    window_s: float = 0.1
    min_dwell_s: float = 0.3
    min_run_s: float = 0.5
    stop_speed: float | None = None
    target_tol: float | None = None


@dataclass(frozen=True)
class _Dwell:
    x: float  # deviation theta - phi/N, rad
    position: float  # clustering position (link angle or worm angle / N), rad
    theta: float
    direction: int  # +1 approached from below, -1 from above


def _still(x, tol, w) -> NDArray[np.bool_]:
    moving = np.zeros(x.size, dtype=bool)
    if x.size > w:
        d = np.abs(x[w:] - x[:-w]) > tol
        moving[w:] |= d
        moving[:-w] |= d
    return ~moving


def _dwells(run, th, u, reset, res_th, res_u, min_travel, by_link, opts: _Options):
    """The stops of the log with their deviation and approach direction.

    A stop is a run of at least ``min_dwell_s`` in which the demand ``theta_d``
    (else the worm, ``phi/N``) moves slower than ``stop_speed`` over ``window_s``
    (default: 15 % of its 90th-percentile speed, so that the creep of a holding
    single-worm joint still counts as a stop) and the deviation ``e`` stays
    within 1.5 counts (the wheel does not cross the gap). Its approach direction
    is the sign of the worm's last move of more than 10 link counts before the
    stop; a stop with less than ``min_travel`` (rad) of worm travel since the
    previous one is not a new approach and is skipped.
    """
    period = run.period
    w = max(1, round(opts.window_s / period))
    ref_sig = run.data["theta_d"].to_numpy(dtype=np.float64) if "theta_d" in run.data else u
    v_stop = opts.stop_speed
    if v_stop is None:
        moved = np.abs(ref_sig[w:] - ref_sig[:-w]) if u.size > w else np.zeros(1)
        v_stop = 0.15 * float(np.quantile(moved, 0.9)) / (w * period)
    e = th - u
    res_ref = res_u if ref_sig is u else resolution(ref_sig)
    still = _still(ref_sig, max(1.5 * res_ref, v_stop * w * period), w)
    still &= _still(e, 1.5 * (res_th + res_u) + 1e-12, w)
    seg_id = np.cumsum(reset) - 1
    edges = np.flatnonzero((np.diff(still.astype(np.int8)) != 0) | (np.diff(seg_id) != 0)) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [still.size]))
    min_n = max(2, round(opts.min_dwell_s / period))
    seg_first = np.flatnonzero(reset)
    tol_dir = 10.0 * res_th
    out: list[_Dwell] = []
    seg, ref = -1, 0.0
    for a, z in zip(starts, stops, strict=True):
        if seg_id[a] != seg:
            seg = int(seg_id[a])
            ref = float(u[seg_first[seg]])
        if not still[a] or z - a < min_n:
            continue
        travel = float(u[a]) - ref
        ref = float(u[z - 1])
        back = np.flatnonzero(np.abs(u[seg_first[seg] : a] - u[a]) > tol_dir)
        if abs(travel) < min_travel or back.size == 0:
            continue
        direction = 1 if u[a] > u[seg_first[seg] + back[-1]] else -1
        pos = float(np.median(th[a:z])) if by_link else float(np.median(u[a:z]))
        theta = float(np.median(th[a:z]))
        out.append(_Dwell(float(np.median(e[a:z])), pos, theta, direction))
    return out


def _clusters(pos: NDArray[np.float64], tol: float) -> NDArray[np.int64]:
    """Cluster index of each position: sorted, split where neighbours are > tol apart."""
    order = np.argsort(pos)
    ids = np.empty(pos.size, dtype=np.int64)
    ids[order] = np.concatenate(([0], np.cumsum(np.diff(pos[order]) > tol)))
    return ids


def _side_stats(x: NDArray[np.float64]) -> tuple[float, float | None]:
    return float(np.mean(x)), (float(np.std(x, ddof=1)) if x.size >= 2 else None)


def _target(worm: str, dwells: list[_Dwell], q: float) -> TargetDeviation | None:
    up = np.array([d.x for d in dwells if d.direction > 0])
    down = np.array([d.x for d in dwells if d.direction < 0])
    if up.size == 0 or down.size == 0:
        return None
    m_up, s_up = _side_stats(up)
    m_dn, s_dn = _side_stats(down)
    rev = m_dn - m_up
    # each stop is read to the encoders' resolution: q is the std of one reading
    v_up = max(s_up or 0.0, q) ** 2 / up.size
    v_dn = max(s_dn or 0.0, q) ** 2 / down.size
    rep = None
    if s_up is not None and s_dn is not None:
        rep = max(2 * s_up + 2 * s_dn + abs(rev), 4 * s_up, 4 * s_dn)
    return TargetDeviation(
        worm, float(np.mean([d.theta for d in dwells])), int(up.size), int(down.size),
        m_up, m_dn, s_up, s_dn, rev, math.sqrt(v_up + v_dn), rep,
    )  # fmt: skip


@dataclass(frozen=True)
class _Iso:
    value: float | None = None
    std: float | None = None
    signed: float | None = None
    max: float | None = None
    repeatability: float | None = None
    source: str = "none"
    targets: tuple[TargetDeviation, ...] = ()


def _iso(worm: str, dwells: list[_Dwell], tol: float, q: float, res_th: float) -> _Iso:
    """ISO 230-2 reversal value and repeatability over the targets of the stops.

    The std of the mean reversal value adds, to the readings' scatter, the
    systematic error of a joint that servoes on its link encoder: it stops on a
    count edge that depends on the approach direction, so each ``B_i`` may be off
    by up to one count (``res_th / sqrt(3)``, a uniform error in +-1 count).
    """
    if not dwells:
        return _Iso()
    ids = _clusters(np.array([d.position for d in dwells]), tol)
    groups = [[d for d, i in zip(dwells, ids, strict=True) if i == k] for k in range(ids.max() + 1)]
    targets = tuple(t for t in (_target(worm, g, q) for g in groups) if t is not None)
    source = "targets"
    if not targets:  # no target approached both ways: pool the stops
        pooled = _target(worm, dwells, q)
        if pooled is None:
            return _Iso()
        targets, source = (pooled,), "pooled"
    b = np.array([t.reversal for t in targets])
    std = math.sqrt(sum((t.reversal_std or 0.0) ** 2 for t in targets)) / b.size
    std = math.hypot(std, res_th / math.sqrt(3.0))
    reps = [t.repeatability for t in targets if t.repeatability is not None]
    return _Iso(
        abs(float(np.mean(b))), std, float(np.mean(b)), float(np.max(np.abs(b))),
        max(reps) if reps else None, source, targets if source == "targets" else (),
    )  # fmt: skip


def _meta_resolution(run: Run, key: str) -> float | None:
    try:
        counts = float(run.metadata[key])
    except (KeyError, ValueError):
        return None
    return 2.0 * math.pi / counts if counts > 0 else None


def measure_worm(
    run: Run,
    worm: str,
    ratio: float,
    window_s: float = 0.1,
    min_dwell_s: float = 0.3,
    min_run_s: float = 0.5,
    stop_speed: float | None = None,
    target_tol: float | None = None,
) -> WormBacklash:
    """Lost motion of one worm mesh: play-operator fit, per-reversal std, ISO figures.

    Args:
        run: the log, with ``theta`` and ``phi_<worm>`` (rad).
        worm: ``"alpha"`` or ``"beta"``.
        ratio: reduction ratio ``N`` of that worm (phi / theta).
        window_s: window of the stop detector, s.
        min_dwell_s: shortest stop used as a target reading, s.
        min_run_s: shortest stretch on one flank used for a per-reversal
            estimate, s (shorter ones are the loop ringing across the gap).
        stop_speed: speed below which the joint counts as stopped, rad/s
            (default: 15 % of the worm's 90th-percentile speed).
        target_tol: stops closer than this are the same target, rad (default
            ``max(b/2, 10 link counts)``).

    Raises:
        LogError: no direction reversal (the lost motion is not observable).
    """
    opts = _Options(window_s, min_dwell_s, min_run_s, stop_speed, target_tol)
    path = run.source or "<run>"
    th = run.data["theta"].to_numpy(dtype=np.float64)
    u = run.data[f"phi_{worm}"].to_numpy(dtype=np.float64) / ratio
    e = th - u
    reset = _reset_mask(run)
    res_th = _meta_resolution(run, "link_counts") or resolution(th)
    res_phi = _meta_resolution(run, "worm_counts")
    res_u = res_phi / ratio if res_phi else resolution(u)
    q = math.sqrt((res_th**2 + res_u**2) / 12.0)  # std of one reading of e
    lo, hi = np.quantile(e, [0.001, 0.999])
    b_max = max(float(hi - lo) * 1.2 + 4.0 * (res_th + res_u), 10.0 * res_th, 1e-6)
    scale = max(2.0 * (res_th + res_u), 1e-7)
    min_run = max(2, round(opts.min_run_s / run.period))
    fits = [_fit_mode(e, x, reset, s, b_max, scale, min_run) for x, s in ((u, -1.0), (th, 1.0))]
    fit = min(fits, key=lambda f: f.cost)
    est = _reversal_estimates(e, fit, min_run)
    if est.size == 0:
        raise LogError(
            path, f"phi_{worm}",
            "no direction reversal with the worm on each flank: the lost motion is not "
            "observable (run a reversal test, docs/measurement.md)",
        )  # fmt: skip
    # std of one per-reversal estimate: their spread, at least the difference of
    # two readings of e (each quantized); the fit's offset from their mean adds
    spread = float(np.std(est, ddof=1)) if est.size >= 2 else abs(fit.b - float(est[0]))
    stat = max(spread, math.sqrt(2.0) * q) / math.sqrt(est.size)
    std = math.hypot(stat, fit.b - float(np.mean(est)))
    resid = np.where(fit.valid, e - fit.c - fit.s * fit.z, 0.0)[fit.valid]
    by_link = fit.s > 0
    # an approach must travel: driven by the worm, across the gap first
    min_travel = 10.0 * res_th + (0.0 if by_link else fit.b)
    dwells = _dwells(run, th, u, reset, res_th, res_u, min_travel, by_link, opts)
    tol = opts.target_tol if opts.target_tol is not None else max(0.5 * fit.b, 10.0 * res_th)
    iso = _iso(worm, dwells, tol, q, res_th)
    return WormBacklash(
        worm, float(ratio), fit.b, std, fit.c, "link" if by_link else "worm", int(est.size),
        tuple(float(v) for v in est), float(np.sqrt(np.mean(resid**2))) if resid.size else 0.0,
        iso.value, iso.std, iso.signed, iso.max, iso.repeatability, iso.source, iso.targets,
        len(dwells),
    )  # fmt: skip


def measure_backlash(
    run: Run,
    plant: PlantParams | None = None,
    worm: str | None = None,
    **options: Any,
) -> BacklashResult:
    """Backlash of the joint from a reversal test or a motion log with worm encoders.

    Args:
        run: a log with ``theta`` and ``phi_alpha`` and/or ``phi_beta`` (rad).
        plant: gives the reduction ratios ``N`` (default: Table 1, N = 73.39).
        worm: ``"alpha"`` or ``"beta"`` to measure one worm only; None measures
            every worm encoder present.
        options: passed to :func:`measure_worm` (``window_s``, ``min_dwell_s``,
            ``min_run_s``, ``stop_speed``, ``target_tol``).

    Returns:
        The lost motion ``b`` (rad at the link) with its std, the ISO 230-2 style
        reversal value and repeatability, per target and per worm.

    Raises:
        LogError: no ``theta``, no worm encoder (names ``phi_alpha``, ``phi_beta``),
            the requested worm's channel missing, no worm engaged, or no reversal.
    """
    plant = plant or PlantParams()
    path = run.source or "<run>"
    have = list(run.data.columns)
    if "theta" not in run.data:
        raise LogError(path, "theta", f"missing channel (channels present: {', '.join(have)})")
    if worm is not None and worm not in WORMS:
        raise LogError(path, "file", f"unknown worm {worm!r} (expected alpha or beta)")
    present = [w for w in WORMS if f"phi_{w}" in run.data]
    if not present:
        raise LogError(
            path, "phi_alpha, phi_beta",
            f"missing channels: backlash needs the worm encoders (channels present: "
            f"{', '.join(have)})",
        )  # fmt: skip
    if worm is not None and worm not in present:
        raise LogError(
            path, f"phi_{worm}", f"missing channel (channels present: {', '.join(have)})"
        )
    rig = "dual-worm" if len(present) == 2 else "single-worm"
    ratios = {"alpha": plant.N, "beta": plant.N_beta}
    th = run.data["theta"].to_numpy(dtype=np.float64)
    notes: list[str] = []
    per_worm: dict[str, WormBacklash] = {}
    for w in [worm] if worm else present:
        u = run.data[f"phi_{w}"].to_numpy(dtype=np.float64) / ratios[w]
        if np.ptp(u) < ENGAGED_FRACTION * np.ptp(th):
            notes.append(f"worm {w} skipped: its angle / N does not follow the link (disengaged?)")
            continue
        per_worm[w] = measure_worm(run, w, ratios[w], **options)
    if not per_worm:
        raise LogError(
            path, ", ".join(f"phi_{w}" for w in present),
            "no worm encoder follows the link: no engaged worm to measure",
        )  # fmt: skip
    res = list(per_worm.values())
    b = float(np.mean([r.backlash for r in res]))
    std = math.sqrt(sum(r.backlash_std**2 for r in res)) / len(res)
    if len(res) == 2:
        std = math.hypot(std, 0.5 * (res[0].backlash - res[1].backlash))
    if rig == "dual-worm" and len(res) == 2:
        notes.append(
            "dual-worm: with both flanks loaded the lost motion is cancelled; the mesh gap "
            "itself is seen only with the other worm disengaged (docs/measurement.md)"
        )
    iso = [r for r in res if r.reversal_value is not None]
    rev = float(np.mean([r.reversal_value for r in iso])) if iso else None
    rev_std = math.sqrt(sum(r.reversal_value_std**2 for r in iso)) / len(iso) if iso else None
    reps = [r.repeatability for r in res if r.repeatability is not None]
    if not iso:
        notes.append("no stop approached from both directions: no ISO 230-2 reversal value")
    elif any(r.reversal_source == "pooled" for r in iso):
        notes.append("no target approached from both directions: reversal value pools all stops")
    targets = tuple(t for r in res for t in r.per_target)
    return BacklashResult(
        b, std, rev, rev_std, max(reps) if reps else None, targets, per_worm, rig,
        str(run.source) if run.source else None, tuple(notes),
    )  # fmt: skip


def reversal_profile(
    n_targets: int = 5,
    spacing: float = 0.03,
    cycles: int = 3,
    overtravel: float | None = None,
    torque: float = 3.0,
    dwell: float = 1.5,
    K_u: float = 0.01,
) -> tuple[Any, float]:
    """ISO 230-2 linear cycle as a user-torque profile for the admittance joint.

    The link moves at ``K_u tau_u``, so a raised-cosine torque pulse of peak
    ``torque`` (N m) and length ``T`` moves it by ``K_u torque T / 2``. Each cycle
    approaches targets ``0, spacing, ..., (n-1) spacing`` (rad from the start)
    upwards then downwards, with an overtravel (default ``spacing``; it must
    exceed the lost motion) beyond each end so that every target is approached
    from both sides, and a dwell (s) after every move.

    Returns:
        ``(profile, duration)``: ``tau_u(t)`` in N m (t in s from 0) and its length, s.
    """
    o = spacing if overtravel is None else overtravel
    moves = []
    for _ in range(cycles):
        moves += [-o, o] + [spacing] * (n_targets - 1) + [o, -o] + [-spacing] * (n_targets - 1)
    lengths = np.array([2.0 * abs(m) / (K_u * torque) for m in moves])
    signs = np.sign(moves)
    starts = np.concatenate(([dwell], dwell + np.cumsum(lengths[:-1] + dwell)))
    duration = float(starts[-1] + lengths[-1] + dwell)

    def profile(t: NDArray[np.float64]) -> NDArray[np.float64]:
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(moves) - 1)
        tau = (t - starts[k]) / lengths[k]
        inside = (tau >= 0.0) & (tau < 1.0)
        return np.where(inside, signs[k] * torque * np.sin(np.pi * tau) ** 2, 0.0)

    return profile, duration

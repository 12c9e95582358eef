"""End-float and link/shaft flexibility from a static deflection test.

The joint stands still (self-locking) while a force ``f_tip`` (N) loads the tool
tip, at ``L`` (m) from the axis, loading then unloading, both ways: in steps
(plateaus of the force, :mod:`calib.measure.static_steps`) or along a slow
continuous ramp (a motorised stand, :mod:`calib.measure.static_ramp`). The test
logs the tip deflection ``d_tip`` (m, external gauge) and either the worm's
axial displacement ``d_axial`` (m) or the link angle ``theta`` (rad). The
wheel's rotation due to end-float is ``delta_theta = d_axial / r_theta`` (the
thread's axial travel equals the wheel's surface travel, ``z = x tan(gamma)`` in
docs/model.md) or ``delta_theta`` read from the encoder; its share of the tip
deflection is ``L delta_theta``; link/shaft flexibility is the rest,
``d_tip - L delta_theta`` (docs/model.md).

Each share ``q`` (m at the tip) is fitted over the steps, or the ramp's samples,
by linear least squares (:mod:`calib.measure.static_fit`):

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
from calib.measure import static_ramp, static_steps
from calib.measure.backlash import resolution
from calib.measure.static_fit import Share, fit_share
from calib.model.params import PlantParams

DEFAULT_LEVER_M = 0.4  # docs/model.md: link length to the tool tip
STEP_SHARE = 1 / 3  # of the samples: held on force plateaus in a step test


@dataclass(frozen=True)
class StaticResult:
    """Static test result (SI; ``*_mm_per_N`` in mm of tip deflection per N at the tip).

    Attributes:
        lever_m: lever used, m. r_theta: wheel pitch radius used, m.
        end_float_source: ``"d_axial"`` or ``"theta"``.
        test_kind: ``"steps"`` (force plateaus) or ``"ramp"`` (continuous ramp).
        end_float_compliance(_std): rad/(N m) at the link.
        end_float_mm_per_N(_std), link_mm_per_N(_std), total_mm_per_N(_std): mm/N.
        link_compliance(_std): m/N at the tip (docs/data.md ``link_compliance``).
        end_float_play(_std): worm axial play, m (None if the load never reversed);
            ``end_float_play_rad``: the same as link rotation, rad.
        end_float_hysteresis(_std), link_hysteresis(_std): m at the tip.
        branches: per share, the loading and unloading slopes, mm/N.
        table: Table 3 style deflections from zero, mm, at ``table_forces``.
        n_steps, n_points: steps: force plateaus found, and points fitted (steps
            of the same side, branch and force averaged); ramp: sweeps of the
            force (monotone runs over half the peak or more), and samples fitted.
        notes: anything the user should know.
    """

    lever_m: float
    r_theta: float
    end_float_source: str
    test_kind: str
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
class _Inputs:
    """A static test's channels, read and converted (m at the tip)."""

    path: str
    ef_key: str
    lever_m: float
    r_theta: float
    f: NDArray[np.float64]
    shares: dict[str, NDArray[np.float64]]
    res: dict[str, float]


def _inputs(run: Run, lever_m: float | None, r_theta: float | None) -> _Inputs:
    path = str(run.source or "<run>")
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
    if not np.all(np.isfinite(f)):
        raise LogError(path, "f_tip", f"{int(np.sum(~np.isfinite(f)))} samples are not finite")
    if np.max(np.abs(f)) <= 0.0:
        raise LogError(path, "f_tip", "no load applied (f_tip is zero throughout)")
    d_tip = run.data["d_tip"].to_numpy(dtype=np.float64)
    raw = run.data[ef_key].to_numpy(dtype=np.float64)
    to_tip = L / r_th if ef_key == "d_axial" else L  # reading -> m at the tip
    d_ef = raw * to_tip
    shares = {"end_float": d_ef, "link": d_tip - d_ef, "total": d_tip}
    res = {"end_float": resolution(raw) * to_tip, "total": resolution(d_tip)}
    res["link"] = math.hypot(res["end_float"], res["total"])
    return _Inputs(path, ef_key, L, r_th, f, shares, res)


def _fit_steps(inp: _Inputs, steps: list[tuple[int, int]]) -> tuple[dict[str, Share], int]:
    pts = static_steps.step_points(inp.f, inp.shares, inp.res, steps)

    def too_few(n: int, need: int) -> LogError:
        return LogError(
            inp.path, "f_tip",
            f"too few load steps: {n} distinct steps found, at least {need} needed "
            "(loading and unloading, docs/measurement.md)",
        )  # fmt: skip

    f = np.array([p.f for p in pts])
    side = np.array([p.side for p in pts])
    br = np.array([p.branch for p in pts])
    fits = {}
    for k in inp.shares:
        y = np.array([p.y[k] for p in pts])
        fits[k] = fit_share(f, side, br, y, static_steps.floor(pts, k, inp.res[k]), too_few, 4)
    return fits, len(pts)


def _fit_ramp(inp: _Inputs, ramp: static_ramp.Ramp) -> tuple[dict[str, Share], int]:
    idx = np.flatnonzero(ramp.keep)

    def too_few(n: int, need: int) -> LogError:
        return LogError(
            inp.path, "f_tip",
            f"too few ramp samples away from zero force and the turnarounds: {n} kept, "
            f"at least {need} needed (docs/measurement.md)",
        )  # fmt: skip

    f, side, br = inp.f[idx], ramp.side[idx], ramp.branch[idx]
    fits = {k: fit_share(f, side, br, v[idx], 0.0, too_few, 20, idx) for k, v in inp.shares.items()}
    return fits, idx.size


def _ramp_notes(fits: dict[str, Share], f_max: float) -> list[str]:
    """A friction hysteresis ``h`` takes ``|h| / k`` of force to cross between the
    branches; more than the turnaround cut biases the branches."""
    out = []
    for name, s in fits.items():
        if s.hysteresis is not None and s.m_per_N > 0:
            width = abs(s.hysteresis) / s.m_per_N
            if width > static_ramp.TURN * f_max:
                out.append(
                    f"{name}: the hysteresis takes {width:.2g} N to cross between the branches, "
                    f"more than the {static_ramp.TURN * f_max:.2g} N left out after a turnaround"
                )
    return out


def _result(
    inp: _Inputs,
    kind: str,
    fits: dict[str, Share],
    counts: tuple[int, int],
    table_forces: tuple[float, ...],
    source: object,
    notes: list[str],
) -> StaticResult:
    """The fitted shares in the result's units (end-float at the link, mm/N, axial play)."""
    L, r_th, ef_key = inp.lever_m, inp.r_theta, inp.ef_key
    ef, link, tot = fits["end_float"], fits["link"], fits["total"]
    if ef.play is None:
        notes.append("the load never reversed: end-float play not observable")
    if ef.hysteresis is None:
        notes.append("no unloading branch: hysteresis not observable")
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
        test_kind=kind,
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
        n_steps=counts[0],
        n_points=counts[1],
        source=str(source) if source else None,
        notes=tuple(notes),
    )


def measure_static(
    run: Run,
    lever_m: float | None = None,
    r_theta: float | None = None,
    table_forces: tuple[float, ...] = (10.0, 20.0),
    min_plateau_s: float = 0.5,
) -> StaticResult:
    """End-float compliance, axial play and link/shaft flexibility from a static test.

    The test is a ramp when the force moves at least 70 % of the time through at
    least one sweep over half its peak (:mod:`calib.measure.static_ramp`), else a
    step test when its plateaus hold at least a third of the samples.

    Args:
        run: a log with ``f_tip`` (N), ``d_tip`` (m) and ``d_axial`` (m) or ``theta`` (rad).
        lever_m: axis to tip, m (default: the log's ``lever_m`` metadata, else 0.4).
        r_theta: wheel pitch radius, m, for ``d_axial`` (default: the log's
            ``r_theta`` metadata, else Table 1's 0.025).
        table_forces: forces (N) of the Table 3 style summary.
        min_plateau_s: shortest force step used, s.

    Raises:
        LogError: missing channels (named), no load, a force that is neither steps
            nor a ramp, or too few load steps / ramp samples.
    """
    inp = _inputs(run, lever_m, r_theta)
    ramp = static_ramp.analyse(inp.f, run.period)
    notes: list[str] = []
    if ramp.is_ramp:
        kind, n_steps = "ramp", ramp.sweeps
        fits, n_points = _fit_ramp(inp, ramp)
        notes += _ramp_notes(fits, float(np.max(np.abs(inp.f))))
    else:
        steps = static_steps.plateaus(inp.f, run.period, min_plateau_s)
        held = sum(z - a for a, z in steps) * 5 / 4 / inp.f.size  # before the settling cut
        if not steps or held < STEP_SHARE:
            raise LogError(
                inp.path, "f_tip",
                f"neither a step test nor a ramp: {len(steps)} steady force step(s) holding "
                f"{100 * held:.0f} % of the log (a step test needs {100 * STEP_SHARE:.0f} %), "
                f"{ramp.describe()} (a ramp needs {100 * static_ramp.MIN_MOVING:.0f} % and "
                "one sweep over half the peak force; docs/measurement.md)",
            )  # fmt: skip
        kind, n_steps = "steps", len(steps)
        fits, n_points = _fit_steps(inp, steps)
    return _result(inp, kind, fits, (n_steps, n_points), table_forces, run.source, notes)

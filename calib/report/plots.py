"""The report's plots: matplotlib on the Agg canvas, returned as PNG bytes.

No pyplot and no global backend switch: each figure is a bare
:class:`matplotlib.figure.Figure` on its own Agg canvas, so making a report
never touches the caller's matplotlib state. The PNG carries no metadata (no
``Software`` text with the library's web address).
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from calib import PLANT_UNITS
from calib.record import thin

DPI = 100
NEW, OLD, DATA, REF = "#1f5fa8", "#c0392b", "#555555", "#e08e0b"
ALPHA_C, BETA_C = "#1f5fa8", "#2e8b57"


def _figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png(fig: Figure) -> bytes:
    """The figure as PNG bytes (no metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _grid(ax) -> None:
    ax.grid(True, color="#dddddd", linewidth=0.6)


def torque_fit(
    x: NDArray,
    measured: NDArray,
    model: NDArray,
    xlabel: str,
    fit: float,
    old_fit: float | None,
    old_model: NDArray | None = None,
    old_measured: NDArray | None = None,
) -> bytes:
    """Measured link torque (eq 7's right-hand side) against the new (and the previous)
    model, in time and 1:1."""
    fig = _figure(11, 3.8)
    a, b = fig.subplots(1, 2, width_ratios=[2.2, 1])
    k = thin(x.size)
    a.plot(
        x[k],
        measured[k],
        "o",
        ms=3.5,
        mfc="none",
        mec=DATA,
        mew=0.6,
        label="measured (eq 7 right-hand side)",
    )
    a.plot(x[k], model[k], ".", ms=1.6, color=NEW, label=f"new model, fit {fit:.1f} %")
    if old_model is not None:
        a.plot(x[k], old_model[k], "x", ms=2.2, mew=0.5, color=OLD,
               label=f"previous model, fit {old_fit:.1f} %")  # fmt: skip
        a.set_title("measured torque, the new and the previous model on the same samples",
                    fontsize=9)  # fmt: skip
    elif old_fit is not None:
        a.set_title(f"previous model (not drawn) on the same samples: fit {old_fit:.1f} %",
                    fontsize=9)  # fmt: skip
    a.set_xlabel(xlabel)
    a.set_ylabel("link torque (N m)")
    a.legend(loc="upper right", fontsize=8, markerscale=4)
    _grid(a)
    b.plot(measured[k], model[k], ".", ms=2.0, color=NEW, label="new model")
    ends = [measured.min(), model.min(), measured.max(), model.max()]
    if old_model is not None:
        om = measured if old_measured is None else old_measured  # its own right-hand side
        b.plot(om[k], old_model[k], "x", ms=2.2, mew=0.5, color=OLD, label="previous model")
        ends += [old_model.min(), old_model.max(), om.min(), om.max()]
    lo, hi = float(min(ends)), float(max(ends))
    b.plot([lo, hi], [lo, hi], "-", color="black", lw=0.8)
    b.set_xlabel("measured (N m)")
    b.set_ylabel("model J_T θ̈ + C_T θ̇ (N m)")
    b.set_title("models against measured" if old_model is not None else
                "new model against measured", fontsize=9)  # fmt: skip
    if old_model is not None:
        b.legend(loc="upper left", fontsize=7, markerscale=3)
    _grid(b)
    return png(fig)


def replay(rows: Sequence[tuple[Any, Any]]) -> bytes:
    """Logged vs closed-loop replayed link angle and leader torque, per log (new, old)."""
    n = len(rows)
    fig = _figure(11, 4.6 * n)
    axes = fig.subplots(2 * n, 1, squeeze=False)[:, 0]
    for i, (new, old) in enumerate(rows):
        k = thin(new.t.size)
        for ax, (logged, rep, oldrep, unit) in zip(
            axes[2 * i : 2 * i + 2],
            (
                (new.theta, new.theta_replay, None if old is None else old.theta_replay,
                 "θ (rad)"),
                (new.tau_lead, new.tau_lead_replay, None if old is None else old.tau_lead_replay,
                 "leader torque (N m)"),
            ),
            strict=True,
        ):  # fmt: skip
            ax.plot(new.t[k], logged[k], "-", color=DATA, lw=1.6, label="logged")
            ax.plot(new.t[k], rep[k], "-", color=NEW, lw=1.0, label="replayed, new file")
            if oldrep is not None:
                ax.plot(new.t[k], oldrep[k], "--", color=OLD, lw=1.0,
                        label="replayed, previous file")  # fmt: skip
            ax.set_ylabel(unit)
            ax.set_xlabel("t (s)")
            ax.legend(loc="best", fontsize=8)
            _grid(ax)
        axes[2 * i].set_title(f"{new.log}: closed-loop replay (illustration)", fontsize=9)
    return png(fig)


def residuals(
    x: NDArray,
    r: NDArray,
    xlabel: str,
    acf: NDArray,
    ccf: dict[str, NDArray],
    band: float,
    lag_s: float,
) -> bytes:
    """Weighted residuals in time, their autocorrelation and input cross-correlations."""
    fig = _figure(11, 6.5)
    gs = fig.add_gridspec(2, 2)
    a = fig.add_subplot(gs[0, :])
    k = thin(x.size)
    a.plot(x[k], r[k], ".", ms=2.0, color=DATA)
    a.axhline(0.0, color="black", lw=0.8)
    a.set_xlabel(xlabel)
    a.set_ylabel("residual / predicted std")
    a.set_title("weighted equation error of eq (7) under the new file", fontsize=9)
    _grid(a)
    b = fig.add_subplot(gs[1, 0])
    lags = np.arange(acf.size)
    b.vlines(lags, 0.0, acf, color=NEW, lw=2)
    b.plot(lags, acf, "o", ms=3, color=NEW)
    b.axhspan(-band, band, color=REF, alpha=0.25, label=f"99 % band ±{band:.3f}")
    b.axhline(0.0, color="black", lw=0.6)
    b.set_xlabel(f"lag (used samples, {1e3 * lag_s:.1f} ms each)")
    b.set_ylabel("autocorrelation")
    b.legend(loc="upper right", fontsize=8)
    _grid(b)
    c = fig.add_subplot(gs[1, 1])
    styles = ((NEW, "o-"), (BETA_C, "s--"), (OLD, "^:"))
    for (name, v), (col, st) in zip(ccf.items(), styles, strict=False):
        lag = np.arange(v.size) - v.size // 2
        c.plot(lag, v, st, ms=2.5, lw=0.8, color=col, mfc="none", label=name)
    c.axhspan(-band, band, color=REF, alpha=0.25, label="99 % band")
    c.axhline(0.0, color="black", lw=0.6)
    c.set_xlabel("lag (used samples)")
    c.set_ylabel("cross-correlation with the input")
    c.legend(loc="upper right", fontsize=8)
    _grid(c)
    return png(fig)


def _mu_points(ax, pts, marker: str, color: str, mfc: str, label: str) -> None:
    if pts:
        ax.errorbar([p["v_mm_s"] for p in pts], [p["mu"] for p in pts],
                    yerr=[p["mu_std"] or 0.0 for p in pts], fmt=marker, ms=4, color=color,
                    mfc=mfc, capsize=2, label=label)  # fmt: skip


def stribeck(curves: dict[str, dict[str, Any]], v_mm: NDArray) -> bytes:
    """mu(v) per worm: new and previous curves, apparent friction per speed bin."""
    worms = list(curves)
    fig = _figure(11, 3.8)
    axes = np.atleast_1d(fig.subplots(1, len(worms), squeeze=False)[0])
    for ax, w in zip(axes, worms, strict=True):
        c = curves[w]
        ax.plot(v_mm, c["new"], "-", color=NEW, lw=1.6, label="new file")
        if c.get("old") is not None:
            ax.plot(v_mm, c["old"], "--", color=OLD, lw=1.2, label="previous file")
        _mu_points(ax, c.get("points"), "o", DATA, DATA, "apparent μ per speed bin (logs)")
        _mu_points(ax, c.get("slow_points"), "s", REF, "none",
                   "apparent μ below 3 mm/s (steady slow sliding)")  # fmt: skip
        if c.get("v_min_mm_s") is not None:
            ax.axvspan(v_mm[0], c["v_min_mm_s"], color="#eeeeee", label="below the slowest sample")
        ax.set_xscale("log")
        ax.set_xlabel("worm sliding speed v (mm/s)")
        ax.set_ylabel("μ")
        ax.set_title(f"{w} worm", fontsize=10)
        ax.legend(loc="best", fontsize=8)
        _grid(ax)
    return png(fig)


def _pieces(t: NDArray) -> list[slice]:
    """Stretches where t increases (several logs filtered in a row restart their time)."""
    cut = np.flatnonzero(np.diff(t) < 0) + 1
    edges = [0, *cut.tolist(), t.size]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


#: y-axis symbols of the EKF's tracked parameters (their units: PLANT_UNITS)
EKF_SYMBOLS = {"mu_d_alpha": "μ_d α", "mu_d_beta": "μ_d β", "C_alpha": "C_α", "C_beta": "C_β",
               "C_theta": "C_θ"}  # fmt: skip
LOG_STYLES = ("-", "--", "-.", ":")
LOG_COLORS = (NEW, BETA_C, DATA, REF)


def ekf(traj: dict[str, dict[str, Any]], log_names: Sequence[str] = ()) -> bytes:
    """The EKF's parameter trajectories, one style per log, with ±1 std and the files' values."""
    names = list(traj)
    cols = 2 if len(names) > 1 else 1
    rows = (len(names) + cols - 1) // cols
    fig = _figure(11, 2.9 * rows)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, n in zip(axes, names, strict=False):
        d = traj[n]
        t, v = np.asarray(d["t"]), np.asarray(d["value"])
        sd = np.asarray(d["std"], dtype=float) if d.get("std") is not None else None
        pieces = _pieces(t)
        named = len(log_names) == len(pieces)  # else the logs are numbered
        for i, s in enumerate(pieces):
            col, ls = LOG_COLORS[i % len(LOG_COLORS)], LOG_STYLES[i % len(LOG_STYLES)]
            log = log_names[i] if named else f"log {i + 1}"
            ax.plot(t[s], v[s], ls, color=col, lw=1.4, label=f"EKF, {log}")
            if sd is not None:
                ax.fill_between(t[s], v[s] - sd[s], v[s] + sd[s], color=col, alpha=0.15,
                                label="±1 std" if i == 0 else None)  # fmt: skip
        if d.get("new") is not None:
            ax.axhline(d["new"], color="black", ls=":", lw=1.0, label="new file")
        if d.get("previous") is not None:
            ax.axhline(d["previous"], color=OLD, ls="--", lw=1.0, label="previous file")
        title = n + ("" if d.get("identified", True) else " (not offered as an estimate)")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t in the log (s)")
        ax.set_ylabel(f"{EKF_SYMBOLS[n]} ({PLANT_UNITS[n]})" if n in EKF_SYMBOLS else n, fontsize=8)
        ax.legend(loc="best", fontsize=7)
        _grid(ax)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    return png(fig)


def breakaway(b: dict[str, Any]) -> bytes:
    """Leader torque at each breakaway onset against each file's threshold (eq 11/13)."""
    fig = _figure(11, 3.8)
    axes = np.atleast_1d(fig.subplots(1, 2, squeeze=False)[0])
    ons = b["onsets"]
    for ax, sgn, name in zip(
        axes,
        (-1, 1),
        ("moving negative: α leads (eq 11)", "moving positive: β leads (eq 13)"),
        strict=True,
    ):
        ix = [i for i, o in enumerate(ons) if o["direction"] == sgn]
        obs = np.array([abs(ons[i]["tau_leader"]) for i in ix])
        err = np.array([ons[i]["sigma"] for i in ix])
        for key, col, mfc, label in (
            ("threshold_new", NEW, NEW, "new file"),
            ("threshold_old", OLD, "none", "previous file"),
        ):
            if b.get(key) is None or not ix:
                continue
            pred = np.array([abs(b[key][i]) for i in ix])
            ax.errorbar(
                pred, obs, yerr=err, fmt="o", ms=4, color=col, mfc=mfc, capsize=2, label=label
            )
        if ix:
            vals = [obs] + [
                np.abs(np.asarray(b[k])[ix]) for k in ("threshold_new", "threshold_old") if b.get(k)
            ]
            lo, hi = float(min(x.min() for x in vals)), float(max(x.max() for x in vals))
            ax.plot([lo, hi], [lo, hi], "-", color="black", lw=0.8)
        ax.set_xlabel("predicted breakaway torque |τ_leader| (N m)")
        ax.set_ylabel("logged |τ_leader| at onset (N m)")
        ax.set_title(f"{name}: {len(ix)} onsets", fontsize=9)
        if ix:
            ax.legend(loc="upper left", fontsize=7)
        _grid(ax)
    return png(fig)  # fmt: skip


def backlash(loops: dict[str, dict[str, Any]]) -> bytes:
    """The hysteresis loop theta vs phi/N per worm, and the deviation with the fitted flanks."""
    fig = _figure(11, 4.2)
    a, b = fig.subplots(1, 2)
    for w, d in loops.items():
        col = ALPHA_C if w == "alpha" else BETA_C
        k = thin(d["x"].size, 6000)
        a.plot(d["x"][k], d["theta"][k], "-", lw=0.7, color=col, label=f"{w} worm")
        b.plot(d["x"][k], d["e"][k] * 1e3, "-", lw=0.7, color=col, label=f"{w}: θ - φ/N")
        if d.get("b") is not None:
            for sgn in (-1, 1):
                b.axhline((d["c"] + sgn * 0.5 * d["b"]) * 1e3, color=col, ls="--", lw=1.0)
    a.set_xlabel("worm angle over N, φ/N (rad)")
    a.set_ylabel("link angle θ (rad)")
    a.set_title("hysteresis loop", fontsize=9)
    a.legend(loc="best", fontsize=8)
    _grid(a)
    b.set_xlabel("worm angle over N, φ/N (rad)")
    b.set_ylabel("lost motion θ - φ/N (mrad)")
    b.set_title("deviation; dashed: fitted flanks c ± b/2", fontsize=9)
    b.legend(loc="best", fontsize=8)
    _grid(b)
    return png(fig)


def static(
    f: NDArray,
    shares: dict[str, NDArray],
    slopes: dict[str, float],
    table3: Sequence[tuple[float, float, float, float]],
) -> bytes:
    """Tip deflection against tip force per share, the fitted lines and Table 3."""
    fig = _figure(11, 4.2)
    ax = fig.subplots(1, 1)
    colors = {"total": DATA, "end_float": NEW, "link": BETA_C}
    labels = {"total": "total", "end_float": "end-float (L Δθ)", "link": "link/shaft"}
    k = thin(f.size)
    fl = np.linspace(float(f.min()), float(f.max()), 50)
    for key, y in shares.items():
        ax.plot(f[k], y[k] * 1e3, ".", ms=2, color=colors[key], alpha=0.5)
        ax.plot(
            fl,
            slopes[key] * fl,
            "-",
            color=colors[key],
            lw=1.3,
            label=f"{labels[key]}: {slopes[key]:.4f} mm/N",
        )
    col = {1: "total", 2: "end_float", 3: "link"}
    for j, key in col.items():
        ax.plot(
            [r[0] for r in table3],
            [r[j] * 1e3 for r in table3],
            "D",
            ms=7,
            mfc="none",
            mec=colors[key],
            mew=1.6,
            label="paper Table 3 (L = 0.4 m)" if j == 1 else None,
        )
    ax.axhline(0.0, color="black", lw=0.6)
    ax.axvline(0.0, color="black", lw=0.6)
    ax.set_xlabel("tip force f_tip (N)")
    ax.set_ylabel("tip deflection (mm)")
    ax.legend(loc="upper left", fontsize=8)
    _grid(ax)
    return png(fig)


def closed_loop(sims: dict[str, Any], criterion: float) -> bytes:
    """Eq (21) then release on the new plant: user torque, tracking error, torques, forces.

    The tracking errors of both files share one panel; torques and contact forces
    get one column per file (overlaid, the chattering torques hide each other).
    """
    tags = list(sims)
    label = {"new": "new file", "old": "previous file"}
    fig = _figure(11, 9.5)
    gs = fig.add_gridspec(4, len(tags), height_ratios=[0.7, 1, 1, 1])
    first = sims[tags[0]]
    a0 = fig.add_subplot(gs[0, :])
    a0.plot(first["t"], first["tau_u"], "-", color=DATA, lw=1.0)
    a0.set_ylabel("τ_u (N m)")
    a0.set_title("user torque: eq (21) for two periods, then released", fontsize=9)
    a1 = fig.add_subplot(gs[1, :], sharex=a0)
    for tag in tags:
        s = sims[tag]
        a1.plot(
            s["t"],
            s["error"] * 1e3,
            "-" if tag == "new" else "--",
            color=NEW if tag == "new" else OLD,
            lw=0.9,
            label=f"{label[tag]}: max {1e3 * s['max_error']:.3f} mrad",
        )
    for sgn in (-1, 1):
        a1.axhline(
            sgn * criterion * 1e3,
            color=REF,
            ls=":",
            lw=1.2,
            label=f"criterion ±{1e3 * criterion:g} mrad" if sgn > 0 else None,
        )
    a1.set_ylabel("θ_d - θ (mrad)")
    a1.legend(loc="upper right", fontsize=7, ncol=3)
    torque_axes, force_axes = [], []
    for j, tag in enumerate(tags):
        s = sims[tag]
        at = fig.add_subplot(gs[2, j], sharex=a0, sharey=torque_axes[0] if torque_axes else None)
        af = fig.add_subplot(gs[3, j], sharex=a0, sharey=force_axes[0] if force_axes else None)
        at.plot(s["t"], s["tau_a"], "-", color=ALPHA_C, lw=0.5, label="α")
        at.plot(s["t"], s["tau_b"], "-", color=BETA_C, lw=0.5, label="β")
        af.plot(s["t"], s["F_Na"], "-", color=ALPHA_C, lw=0.5, label="F_Nα")
        af.plot(s["t"], s["F_Nb"], "-", color=BETA_C, lw=0.5, label="F_Nβ")
        af.axhline(0.0, color="black", lw=0.6)
        if s.get("judged") is not None:
            rest = ~np.asarray(s["judged"], dtype=bool)
            af.fill_between(
                s["t"],
                0,
                1,
                where=rest,
                color="#dddddd",
                alpha=0.6,
                lw=0,
                transform=af.get_xaxis_transform(),
                label="slow or at rest (5 % allowance)",
            )
        at.set_title(f"motor torques, {label[tag]}", fontsize=9)
        af.set_title(f"contact forces, {label[tag]}", fontsize=9)
        af.set_xlabel("t (s)")
        if j == 0:
            at.set_ylabel("motor torque (N m)")
            af.set_ylabel("contact force (N)")
        at.legend(loc="upper right", fontsize=7)
        af.legend(loc="upper right", fontsize=7)
        torque_axes.append(at)
        force_axes.append(af)
    for ax in (a0, a1, *torque_axes, *force_axes):
        _grid(ax)
    return png(fig)


def history(series: dict[str, dict[str, Any]]) -> bytes:
    """Batch estimate per job with ±1 std, the value in use, updates marked."""
    names = list(series)
    cols = min(3, len(names))
    rows = (len(names) + cols - 1) // cols
    fig = _figure(11, 2.5 * rows)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, n in zip(axes, names, strict=False):
        s = series[n]
        job = np.asarray(s["job"], dtype=float)
        val = np.asarray(s["value"], dtype=float)
        sd = np.array([np.nan if x is None else x for x in s["std"]], dtype=float)
        ident = np.asarray(s["identified"], dtype=bool)
        if ident.any():
            ax.errorbar(
                job[ident],
                val[ident],
                yerr=np.nan_to_num(sd[ident]),
                fmt="o",
                ms=4,
                color=NEW,
                capsize=2,
                label="estimate ±1 std",
            )
        if (~ident).any():
            ax.plot(
                job[~ident], val[~ident], "o", ms=4, mfc="none", color=DATA, label="not identified"
            )
        ax.step(job, s["current"], where="mid", color=OLD, lw=1.0, ls="--", label="value in use")
        for i, j in enumerate(s["updated_jobs"]):
            ax.axvspan(
                j - 0.12,
                j + 0.12,
                color=REF,
                alpha=0.2,
                lw=0,
                zorder=0,
                label="file updated" if i == 0 else None,
            )
        ax.set_title(n, fontsize=9)
        ax.set_xlabel("job")
        ax.set_xticks(sorted(set(job.astype(int).tolist())))
        ax.set_xlim(float(job.min()) - 0.5, float(job.max()) + 0.5)
        _grid(ax)
    axes[0].legend(loc="best", fontsize=7)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    return png(fig)


def gate_regimes(files: Sequence[tuple[str, Sequence[Any]]]) -> bytes:
    """The data gate per regime: each file's mean residual against its own bound, per log.

    ``files``: (label, list of :class:`calib.validation.data_gate.LogFigures`).
    One panel per log; per tested regime and file a pale bar of +-bound and the
    bias as a marker with its +-1 standard error: a marker outside its bar fails.
    """
    logs = [lf.log for lf in files[0][1]] if files else []
    fig = _figure(11, 1.2 + 3.0 * max(len(logs), 1))
    axes = np.atleast_1d(fig.subplots(max(len(logs), 1), 1, squeeze=False)[:, 0])
    colors = [NEW, OLD, BETA_C, REF, DATA]
    for i, log in enumerate(logs):
        ax = axes[i]
        names = sorted({r.name for _, lfs in files for r in lfs[i].regimes if r.tested})
        h = 0.8 / max(len(files), 1)
        for j, (label, lfs) in enumerate(files):
            c = colors[j % len(colors)]
            regs = [r for r in lfs[i].regimes if r.tested]
            yy = np.array([names.index(r.name) + h * (j - (len(files) - 1) / 2) for r in regs])
            bound = np.array([r.bound for r in regs])
            ax.barh(yy, 2 * bound, left=-bound, height=0.9 * h, color=c, alpha=0.18)
            ax.errorbar([r.bias for r in regs], yy, xerr=[r.std_error for r in regs], fmt="o",
                        ms=4, color=c, label=f"{label}: {'PASSED' if lfs[i].passed else 'FAILED'}"
                        " (bar: +-bound)")  # fmt: skip
        ax.axvline(0.0, color="black", lw=0.6)
        ax.set_yticks(np.arange(len(names)), names, fontsize=7)
        ax.set_xscale("symlog", linthresh=0.01)
        ax.set_xlabel("mean eq (7) residual (N m), symmetric log scale")
        ax.set_title(f"{log}: residual per regime", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
        _grid(ax)
    return png(fig)

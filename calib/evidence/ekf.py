"""The EKF parameter trajectories the report draws: the calibration's own, else a
DriftEKF run on the dual-worm logs, else the latest ones in the history database."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from calib.io.run import Run
from calib.model.params import PlantParams
from calib.record import plain


def _from_estimates(ekf: dict[str, Any]) -> dict[str, dict[str, Any]]:
    from calib.estimators.ekf import TRACKED

    tr, ident = ekf["trajectory"], ekf.get("identified", {})
    return {
        n: {
            "t": tr["t"],
            "value": tr[n],
            "std": tr.get(f"{n}_std"),
            "identified": bool(ident.get(n, True)),
        }
        for n in TRACKED
        if n in tr
    }


def _from_history(rows: list[dict[str, Any]]) -> tuple[dict[str, dict[str, Any]], int | None]:
    if not rows:
        return {}, None
    job = max(r["job_id"] for r in rows)
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r["job_id"] != job:
            continue
        d = out.setdefault(r["param"], {"t": [], "value": [], "std": [], "identified": True})
        d["t"].append(r["t"])
        d["value"].append(r["value"])
        d["std"].append(np.nan if r["std"] is None else r["std"])
    return out, job


def ekf_data(
    runs: Sequence[Run],
    estimates: dict[str, Any] | None,
    new: PlantParams,
    previous: PlantParams | None,
    history_trajectories: list[dict] | None,
    warnings: list[str],
) -> dict[str, Any] | str:
    """The trajectories and where they come from, or why there are none."""
    from calib.estimators.ekf import TRACKED, DriftEKF

    traj: dict[str, dict[str, Any]] = {}
    source = ""
    ekf = ((estimates or {}).get("diagnostics") or {}).get("ekf")
    if ekf and len(ekf.get("trajectory", {}).get("t", [])):
        traj, source = _from_estimates(ekf), "the calibration's EKF (estimator 'ekf' or 'both')"
    dual = [run for run in runs if "tau_m_beta" in run.data]
    if not traj and dual:
        try:
            e = DriftEKF().fit(dual, previous if previous is not None else new)
        except ValueError as exc:
            warnings.append(f"EKF not run: {exc}")
        else:
            if e.trajectory_["t"].size:
                traj = {
                    n: {
                        "t": e.trajectory_["t"],
                        "value": e.trajectory_[n],
                        "std": e.trajectory_[f"{n}_std"],
                        "identified": bool(e.identified_[n]),
                    }
                    for n in TRACKED
                }
                which = "previous" if previous is not None else "new"
                source = (
                    f"DriftEKF run on the {len(dual)} dual-worm log(s), "
                    f"starting at the {which} file"
                )
    if not traj and history_trajectories:
        traj, job = _from_history(history_trajectories)
        if traj:
            source = f"the history database, job {job}"
    if not traj:
        why = (
            "no dual-worm motion log given (--logs)"
            if not runs
            else "the logs are single-worm (the EKF needs both worms)"
            if not dual
            else "the EKF saw no motion"
        )
        if history_trajectories is not None:
            why += " and no trajectories in the history database"
        return f"No EKF trajectories: {why}."
    for n, d in traj.items():
        d["new"] = float(getattr(new, n))
        d["previous"] = None if previous is None else float(getattr(previous, n))
    from_logs = source.startswith(("the cal", "DriftEKF"))
    names = [Path(str(r.source)).name for r in dual if r.source] if from_logs else []
    return plain({"source": source, "trajectories": traj, "log_names": names})

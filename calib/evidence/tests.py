"""The test logs' evidence: the backlash hysteresis loop and the static deflection
against force, from the measurement (calib.measure) and its log."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calib.io import read_run
from calib.io.errors import LogError
from calib.io.mapping import Mapping
from calib.io.run import Run
from calib.model.params import PlantParams
from calib.record import RecordInputError, plain, thin


def measure_test(
    kind: str, path: str | Path, mapping: Mapping, plant: PlantParams
) -> tuple[dict[str, Any], Run]:
    """Read a backlash or static test log and measure it (calib.measure)."""
    try:
        run = read_run(path, mapping)
    except LogError as exc:
        raise RecordInputError(str(exc)) from None
    try:
        if kind == "backlash":
            from calib.measure.backlash import measure_backlash

            return measure_backlash(run, plant).as_dict(), run
        from calib.measure.static import measure_static

        return measure_static(run).as_dict(), run
    except ImportError as exc:
        raise RecordInputError(f"{path}: file: calib.measure is not available ({exc})") from None
    except LogError as exc:
        raise RecordInputError(str(exc)) from None


def reread(kind: str, result: dict[str, Any], mapping: Mapping) -> tuple[Run | None, str]:
    """A calibration's test log read again for its plot, or why it could not be."""
    try:
        return read_run(str(result.get("log", "")), mapping), ""
    except LogError as exc:
        return None, f"the {kind} log could not be read again: {exc}"


def _backlash_loops(res: dict[str, Any], run: Run, plant: PlantParams) -> dict[str, Any]:
    d = run.data
    th = d["theta"].to_numpy(dtype=float)
    k = thin(th.size)
    ratios = {"alpha": plant.N, "beta": plant.N_beta}
    loops = {}
    for w, wd in (res.get("per_worm") or {}).items():
        if f"phi_{w}" not in d:
            continue
        x = d[f"phi_{w}"].to_numpy(dtype=float) / float(wd.get("ratio") or ratios[w])
        loops[w] = {
            "x": x[k],
            "theta": th[k],
            "e": (th - x)[k],
            "b": wd.get("backlash"),
            "c": wd.get("offset") or 0.0,
        }
    return loops


def _static_shares(res: dict[str, Any], run: Run) -> dict[str, Any] | None:
    d = run.data
    L, r_th = float(res["lever_m"]), float(res["r_theta"])
    src = str(res.get("end_float_source", "d_axial"))
    if not {"f_tip", "d_tip", src} <= set(d.columns):
        return None
    f = d["f_tip"].to_numpy(dtype=float)
    d_ef = d[src].to_numpy(dtype=float) * (L / r_th if src == "d_axial" else L)
    raw = {"total": d["d_tip"].to_numpy(dtype=float), "end_float": d_ef}
    raw["link"] = raw["total"] - d_ef
    slopes = {
        "total": float(res["total_mm_per_N"]),
        "end_float": float(res["end_float_mm_per_N"]),
        "link": float(res["link_mm_per_N"]),
    }
    # each share from its fitted zero (the intercept of the fit), in m
    shares = {k: y - float(np.median(y - 1e-3 * slopes[k] * f)) for k, y in raw.items()}
    k = thin(f.size)
    return {
        "f": f[k],
        "shares": {n: y[k] for n, y in shares.items()},
        "slopes": slopes,
        "source": src,
    }


def test_data(
    kind: str,
    result: dict[str, Any],
    log: str,
    run: Run | None,
    why_no_run: str,
    plant: PlantParams,
) -> dict[str, Any]:
    """A test's measurement and, if its log was read, what its plot draws."""
    out: dict[str, Any] = {"result": result, "log": log, "why_no_run": why_no_run}
    if run is not None:
        out["plot"] = (
            _backlash_loops(result, run, plant)
            if kind == "backlash"
            else (_static_shares(result, run))
        )
    return plain(out)

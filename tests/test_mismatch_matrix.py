"""The mismatch matrix of issue 13 at a CI-sized seed count (the full one: the benchmark).

Every cell of ``calib.sim.mismatch.MATRIX``, and of ``RIGS`` (rigs that sample,
count and convert otherwise than the 600 Hz, 2000-count, 12-bit rig the estimators'
numbers were set on), is simulated for ``SEEDS`` (60 s
closed-loop logs of ordinary use, controller and prior on the paper's Table 1)
and estimated by least squares (as ``calibrate``) and by the EKF; the two cells where
least squares leaves the Stribeck curve at the prior (``FILLED_CELLS``) also by
``ls+oe``, which fills it from the output error. The criteria
are the issue's, not looser (``calib.estimators.matrix``): for every identified
parameter rms z <= 1.5 and |z| <= 3 in >= 95 % of the seeds (with two seeds: both),
every estimate of mu_d within 0.5 %, mu_s within 3 %, epsilon within 15 %,
C_alpha/C_beta within 10 % or not identified; mu_s, mu_d and epsilon identified
in every seed of a steady cell; the EKF's mu_d identified, rms z <= 1.5 and
covered.

The cells and parameters least squares still fails are marked ``xfail`` (strict)
one by one in ``LS_FAILING_TODAY``, with the reason: a fix must remove its mark.
The benchmark's table (benchmarks/RESULTS.md, "Mismatch matrix")
has the 20-seed numbers.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.matrix import (
    EKF_PARAMS,
    MIN_SLOW_S_EACH_WAY,
    CellResult,
    failures,
    run_cell,
    summarize,
)
from calib.estimators.parameters import ESTIMATED
from calib.model.params import ParameterFile, load_params
from calib.sim.config import SimConfig
from calib.sim.mismatch import MATRIX, RIGS, SLOW_SPEED, Mismatch, operation_log, slow_sliding

PRIOR = Path(__file__).resolve().parents[1] / "datasets" / "params" / "paper-table1.yaml"
SEEDS = (0, 1)
#: the issue's cells and the other rigs'
CELLS = MATRIX + RIGS
#: the issue: at least 20 % of the sliding time below 0.006 rad/s
MIN_SLOW_SHARE = 0.2
#: a stick-slip cell stalls and restarts on its slow plateaus (measured 12-13 /s);
#: a steady one never stalls there
MIN_STOPS_PER_S = 2.0

_EXCESS = (
    "a Stribeck excess 15 % below the prior's ratio leaves none to fit (2 % of mu_d for "
    "alpha, negative for beta): mu_s and epsilon are rightly refused"
)

#: (cell, parameter) -> why least squares misses the issue's criteria there, at this
#: file's seeds (strict: a fix must remove its mark); the 20-seed figures are in
#: benchmarks/RESULTS.md, "Mismatch matrix"
LS_FAILING_TODAY: dict[tuple[str, str], str] = {
    ("mu_s/mu_d x0.85", "mu_s_alpha"): _EXCESS,
    ("mu_s/mu_d x0.85", "mu_s_beta"): _EXCESS,
    ("mu_s/mu_d x0.85", "epsilon"): _EXCESS,
}


#: the cells where least squares leaves the Stribeck curve at the prior at ``SEEDS``:
#: there ``ls+oe`` fills it from the output error
FILLED_CELLS = ("mu_s/mu_d x0.85", "stick-slip (20 000-count link encoder)")


@pytest.fixture(scope="module")
def prior_file() -> ParameterFile:
    return load_params(PRIOR)


@pytest.fixture(scope="module")
def results(prior_file: ParameterFile) -> dict[str, list[CellResult]]:
    """Every cell at ``SEEDS``: the truth, both estimators, the sliding statistics."""
    return {c.name: [run_cell(c, s, prior_file) for s in SEEDS] for c in CELLS}


@pytest.fixture(scope="module")
def filled(prior_file: ParameterFile) -> dict[str, list[CellResult]]:
    """``FILLED_CELLS`` at ``SEEDS``, estimated as calibrate does (``ls+oe``)."""
    cells = [c for c in MATRIX if c.name in FILLED_CELLS]
    return {c.name: [run_cell(c, s, prior_file, ("ls+oe",)) for s in SEEDS] for c in cells}


def _cases(params: tuple[str, ...], failing: dict[tuple[str, str], str]) -> list:
    out = []
    for case in CELLS:
        for n in params:
            why = failing.get((case.name, n))
            marks = [pytest.mark.xfail(reason=why, strict=True)] if why else []
            out.append(pytest.param(case, n, marks=marks, id=f"{case.name}-{n}"))
    return out


def test_xfail_marks_name_real_cells_and_parameters() -> None:
    cells = {c.name for c in CELLS}
    assert len(cells) == len(CELLS)  # the results are keyed by name
    assert all(c in cells and n in ESTIMATED for c, n in LS_FAILING_TODAY)


def test_mu_ratio_is_the_ratio_against_the_priors(prior_file: ParameterFile) -> None:
    p = prior_file.plant
    for ratio in (0.85, 1.15):
        t = Mismatch(mu_ratio=ratio).truth(p)
        for worm in ("alpha", "beta"):
            got = getattr(t, f"mu_s_{worm}") / getattr(t, f"mu_d_{worm}")
            want = ratio * getattr(p, f"mu_s_{worm}") / getattr(p, f"mu_d_{worm}")
            assert got == pytest.approx(want, rel=1e-12)


def test_slow_sliding_one_way_is_refused_with_its_sliding_named(
    prior_file: ParameterFile,
) -> None:
    """Nominal seed 4 slides slowly about 1 s moving + and 12 s moving -: one
    direction cannot separate the two worms' Stribeck excesses (they enter eq (7)
    with direction-dependent weights), so least squares refuses mu_s and epsilon and
    its reason gives the slow sliding it had each way, which tells the user what
    data to add."""
    res = operation_log(Mismatch(), prior_file, seed=4)
    assert slow_sliding(res)["slow_s_each_way"] < MIN_SLOW_S_EACH_WAY
    # the refusal is made before the checks' refits, which are left out
    quick = {k: False for k in ("quantization_check", "timing_check", "filter_check")}
    ls = LeastSquaresEstimator(cross_validate=False, **quick).fit([res.run], prior_file.plant)
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not ls.identified_[name], name
    found = re.search(r"([\d.]+) s moving \+, ([\d.]+) s moving -", ls.reasons_["mu_s_beta"])
    assert found, ls.reasons_["mu_s_beta"]
    plus, minus = float(found[1]), float(found[2])
    assert min(plus, minus) < MIN_SLOW_S_EACH_WAY < max(plus, minus), (plus, minus)
    assert "both directions" in ls.reasons_["mu_s_beta"]


def test_rigs_log_at_their_rate_and_resolution(prior_file: ParameterFile) -> None:
    """The other rigs' logs are what their cells say: sampled at the rig's rate, the
    worm angles in the rig's counts, the motor torques on the rig's ADC steps."""
    for case in RIGS:
        run = operation_log(case, prior_file, seed=0, duration=2.0).run
        rate = case.rate_hz or prior_file.controller.rate_hz
        assert np.diff(run.data["t"].to_numpy()) == pytest.approx(1.0 / rate, rel=1e-9)
        count = 2 * np.pi / case.worm_counts  # rad at the worm
        lsb = 2 * SimConfig.tau_m_range / 2.0**case.adc_bits  # N m
        for c, q in (("phi_alpha", count), ("tau_m_alpha", lsb)):
            steps = run.data[c].to_numpy() / q
            assert np.abs(steps - np.round(steps)).max() < 1e-6, (case.name, c)
            # and not on a grid twice as coarse: the step is the rig's, not finer
            assert np.abs(steps / 2 - np.round(steps / 2)).max() > 0.4, (case.name, c)


@pytest.mark.parametrize("case", CELLS, ids=[c.name for c in CELLS])
def test_cells_slide_as_labelled(results: dict[str, list[CellResult]], case: Mismatch) -> None:
    for r in results[case.name]:
        s = r.sliding
        assert s["slow_share"] >= MIN_SLOW_SHARE, (r.seed, s, SLOW_SPEED)
        if case.steady is True:
            assert s["stops_per_s"] == 0.0 and s["stuck_share"] == 0.0, (r.seed, s)
        elif case.steady is False:
            assert s["stops_per_s"] >= MIN_STOPS_PER_S, (r.seed, s)


@pytest.mark.parametrize(("case", "name"), _cases(ESTIMATED, LS_FAILING_TODAY))
def test_least_squares_meets_the_criteria(
    results: dict[str, list[CellResult]], case: Mismatch, name: str
) -> None:
    stats = summarize(results[case.name], "ls")
    assert failures(case, stats, "ls", name) == [], stats[name]


@pytest.mark.parametrize(
    ("case", "name"),
    [c for c in _cases(ESTIMATED, {}) if c.values[0].name in FILLED_CELLS],
)
def test_ls_plus_oe_fills_the_stribeck_curve_and_meets_the_criteria(
    filled: dict[str, list[CellResult]], case: Mismatch, name: str
) -> None:
    """Where least squares has no Stribeck curve (stick-slip drops the slow windows;
    at x0.85 there is no excess for eq (7) to fit), ``ls+oe`` takes it from the output
    error, and what it takes meets the same criteria (20 seeds: benchmarks/RESULTS.md,
    "Mismatch matrix (ls+oe)")."""
    stats = summarize(filled[case.name], "ls+oe")
    if name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert stats[name]["identified"] == 1.0, stats[name]
    assert failures(case, stats, "ls+oe", name) == [], stats[name]


@pytest.mark.parametrize(("case", "name"), _cases(EKF_PARAMS, {}))
def test_ekf_mu_d_std_covers_its_error(
    results: dict[str, list[CellResult]], case: Mismatch, name: str
) -> None:
    stats = summarize(results[case.name], "ekf")
    assert failures(case, stats, "ekf", name) == [], stats[name]
    assert np.isfinite(stats[name]["rms_z"])

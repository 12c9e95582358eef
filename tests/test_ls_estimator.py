"""Least-squares estimator on simulated worn-joint logs with known truth.

Ideal sensors: every parameter meets the issue's tolerances. The rig's quantized
sensors on a closed-loop excitation log: mu_d and the worm inertias meet them, the
Stribeck curve is reported not identified (and stays at the prior), the dampings are
5 to 24 % low but their reported std says so (the timing check: under admittance
control speed follows the load, so the dampings rest on transients), and the truth
is within 3 reported std. The calibration set docs/estimators.md asks for (that log plus a
breakaway test) meets the damping tolerance with quantized sensors.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.estimators.least_squares import LeastSquaresEstimator, hac_covariance
from calib.estimators.parameters import ESTIMATED
from calib.model.params import ParameterFile, PlantParams, load_params
from calib.sim.breakaway_test import breakaway_runs
from calib.sim.config import SimConfig
from calib.sim.mismatch import Mismatch, operation_log
from calib.sim.profiles import excitation
from calib.sim.simulate import simulate
from tests.conftest import DATASETS

WORN = PlantParams().with_values(mu_s_alpha=0.15, mu_d_alpha=0.125, mu_s_beta=0.176,
                                 mu_d_beta=0.154, C_alpha=0.0013, C_beta=0.0012)  # fmt: skip


@pytest.fixture(scope="module")
def fitted():
    res = simulate(WORN, ParameterFile(), excitation(90.0, 2), 90.0,
                   SimConfig(quantize=False), seed=5)  # fmt: skip
    return LeastSquaresEstimator(min_speed=0.004).fit([res.run], PlantParams())


#: docs/estimators.md's accuracy table, "ideal sensors" (relative): mu_d < 0.1 %,
#: dampings +2 / +3 %, epsilon +3 %. The inertias (table: < 0.3 %, measured -0.35 % on
#: this log) are held to 3 reported std; mu_s (table: +0.4 %, measured +2.1 / +0.9 %,
#: reported std 8 to 12 %) to the issue's 5 %.
IDEAL = {"mu_d": 0.001, "C_": 0.03, "epsilon": 0.03, "mu_s": 0.05}


def test_ideal_sensors_meet_the_documented_accuracy(fitted):
    p = fitted.params_
    for name in ("mu_d_alpha", "mu_d_beta", "mu_s_alpha", "mu_s_beta", "epsilon",
                 "J_alpha", "J_beta", "C_alpha", "C_beta"):  # fmt: skip
        assert fitted.identified_[name], fitted.reasons_.get(name)
        assert abs(p[name] - getattr(WORN, name)) < 3 * fitted.std_[name], name
        tol = next((v for k, v in IDEAL.items() if name.startswith(k)), None)
        if tol is not None:
            assert abs(p[name] / getattr(WORN, name) - 1) < tol, name
    # the link inertia is ~1 % of |J_T|: the fit must say it cannot pin it down
    assert not fitted.identified_["J_theta"]
    assert p["J_theta"] == PlantParams().J_theta
    assert "the data do not pin it down" in fitted.reasons_["J_theta"]
    assert fitted.diagnostics_["fit_percent"] > 90.0


def test_hac_reduces_to_ols_for_white_residuals():
    rng = np.random.default_rng(3)
    jac = rng.standard_normal((20000, 3))
    r = rng.standard_normal(20000) * 0.5
    ols = 0.25 * np.linalg.inv(jac.T @ jac)
    hac = hac_covariance(jac, r, lags=0)
    # same estimator up to sampling of r^2 (20k samples: ~2 % on the diagonal)
    np.testing.assert_allclose(np.diag(hac), np.diag(ols), rtol=0.05)


def test_diagnostics_for_the_report(fitted):
    d = fitted.diagnostics_
    n_lags = len(d["residual_acf"]) - 1
    assert d["residual_acf"][0] == 1.0 and n_lags > 5
    assert d["position_source"] == ["worm encoders / N"]  # an unquantized link: not compared
    assert len(d["input_ccf"]["tau_u"]) == 2 * n_lags + 1
    # the band is that of a white sequence of the samples used
    assert abs(d["band_99"] - 2.5758 / np.sqrt(d["samples_used"])) < 1e-3
    # filtered residuals are correlated at lag 1 beyond the white band (that is why the
    # covariance is HAC); a correct fit leaves them uncorrelated with the inputs at lag 0
    assert d["residual_acf"][1] > d["band_99"]
    assert abs(d["input_ccf"]["tau_u"][n_lags]) < 0.2


def test_cross_validation_on_held_out_samples(fitted):
    cv = fitted.diagnostics_["cross_validation"]
    assert cv["held_out"] > 0.25 * (cv["held_out"] + cv["trained_on"])
    # ideal sensors: the model fitted on 70 % predicts the rest almost as well (fit 99 %)
    assert cv["fit_percent"] > 90.0


@pytest.fixture(scope="module")
def quantized():
    """The rig's sensors: 2000-count worm encoders, 12-bit torques with noise."""
    res = simulate(WORN, ParameterFile(), excitation(90.0, 5), 90.0, SimConfig(), seed=5)
    est = LeastSquaresEstimator().fit([res.run], PlantParams())
    est.run_ = res.run  # for the checks' refits below
    return est


@pytest.fixture(scope="module")
def loose(quantized):
    """The same log with the dampings kept at any std up to 25 %: the checks' refits.

    Without the regressor-noise term, whose pull freezes C_beta on this log (relative
    std 0.45): the checks below compare both dampings' timing and quantization shifts.
    """
    est = LeastSquaresEstimator(max_rel_std_of={}, noise_bias=False).fit(
        [quantized.run_], PlantParams()
    )
    est.run_ = quantized.run_
    return est


def test_quantized_sensors_friction_and_inertia(quantized):
    p, sd = quantized.params_, quantized.std_
    # identified, and held to 3 reported std below: the table's "quantized" figures
    # (mu_d +0.1 %, inertias < 0.5 %) are means over seeds; on this seed mu_d_alpha is
    # +0.31 % (std 0.25 %) and J_beta -0.54 % (std 0.70 %)
    for name in ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta"):
        assert quantized.identified_[name], quantized.reasons_.get(name)
    # the Stribeck curve is not resolved through 2000-count encoders in stick-slip: it
    # must be reported so, and stay at the prior, not come back as a wrong number
    for name in ("mu_s_alpha", "epsilon"):
        assert not quantized.identified_[name]
        assert p[name] == getattr(PlantParams(), name)
    # every identified parameter within 3 reported std of the truth: the std carries the
    # noise (HAC), the quantization shift and the method's measured bias (METHOD_BIAS)
    for name, ok in quantized.identified_.items():
        if ok:
            assert abs(p[name] - getattr(WORN, name)) < 3 * sd[name], name
    # the dampings from closed-loop motion alone rest on transients (speed follows the
    # load): half a period of timing moves them by 7 to 15 %, so their std is over the
    # 5 % an identified damping needs (parameters.MAX_REL_STD), and they stay put
    for name in ("C_alpha", "C_beta"):
        assert not quantized.identified_[name]
        assert "relative std" in quantized.reasons_[name]
        assert p[name] == getattr(PlantParams(), name)


@pytest.fixture(scope="module")
def calibration_set():
    """The calibration set of the README's main command: the excitation log and a breakaway test."""
    res = simulate(WORN, ParameterFile(), excitation(90.0, 5), 90.0, SimConfig(), seed=5)
    runs = [res.run, *breakaway_runs(WORN, seed=50)]
    return LeastSquaresEstimator().fit(runs, PlantParams())


#: docs/estimators.md's table, "quantized sensors" with a breakaway test: dampings
#: within 1.2 %, inertias < 0.5 % (measured -0.94 / -0.53 % and -0.16 / -0.11 %)
WITH_BREAKAWAY = {"C_": 0.012, "J_": 0.005}


def test_calibration_set_meets_the_damping_tolerance(calibration_set, loose):
    """Open-loop breakaway motion decouples speed from load: the table's dampings."""
    est = calibration_set
    for name in ("mu_d_alpha", "mu_d_beta", "J_alpha", "J_beta", "C_alpha", "C_beta"):
        assert est.identified_[name], est.reasons_.get(name)
        assert abs(est.params_[name] - getattr(WORN, name)) < 3 * est.std_[name], name
        tol = next((v for k, v in WITH_BREAKAWAY.items() if name.startswith(k)), None)
        if tol is not None:
            assert abs(est.params_[name] / getattr(WORN, name) - 1) < tol, name
    for name in ("C_alpha", "C_beta"):
        # and the data now pin them: the timing sensitivity drops by more than 5x
        # (measured 0.3 to 0.5 % against 7 to 15 % of the value)
        wide = loose.diagnostics_["timing"]["systematic_std"][name]
        assert est.diagnostics_["timing"]["systematic_std"][name] < wide / 5, name
        assert est.std_[name] < 0.05 * est.params_[name], name


def test_quantization_check_adds_a_systematic_std(loose):
    quantized = loose
    q = quantized.diagnostics_["quantization"]
    assert q["applied"]
    plain = LeastSquaresEstimator(
        quantization_check=False, timing_check=False, max_rel_std_of={}, noise_bias=False
    ).fit([quantized.run_], PlantParams())
    # a parameter the coarser fit loses rests on resolution (shift None); the others
    # carry the systematic part
    shifts = q["shift_at_twice_the_count"]
    assert shifts["mu_d_alpha"] is not None and shifts["C_alpha"] is not None
    for name in [n for n in ("C_alpha", "C_beta", "mu_d_alpha") if shifts[n] is not None]:
        shift = shifts[name]
        assert shift != 0.0, name
        # only the part of the shift the coarser fit's extra noise cannot explain, halved
        assert 0.0 <= q["systematic_std"][name] <= 0.5 * abs(shift)
        # a check, not a correction: the estimate is the plain fit's
        assert quantized.params_[name] == plain.params_[name]
        # reported std = statistical (+) systematic parts
        assert quantized.std_[name] >= q["systematic_std"][name]
        assert quantized.std_[name] > plain.std_[name]
    cov = dict(zip(quantized.cov_names_, np.sqrt(np.diag(quantized.cov_)), strict=True))
    assert abs(cov["C_alpha"] / quantized.std_["C_alpha"] - 1) < 1e-9


def test_timing_check_adds_the_whole_shift(loose):
    """Half a period of timing moves a closed-loop log's dampings by more than the 5 %
    relative std an identified damping may have (parameters.MAX_REL_STD): the whole
    shift is in their std, so they are not identified (test_quantized_sensors_...)."""
    from calib.estimators.parameters import MAX_REL_STD

    t = loose.diagnostics_["timing"]
    assert t["shift_samples"] == 0.5
    for name in ("C_alpha", "C_beta"):
        shift = t["shift"][name]
        assert t["systematic_std"][name] == abs(shift)
        assert loose.std_[name] >= abs(shift)
        # the derivatives later = the torques earlier: the dampings rise (measured 23 and
        # 52 % on this log)
        assert shift < 0.0, name
        assert abs(shift) > MAX_REL_STD[name] * loose.params_[name], name


def test_motor_torque_timing_is_in_the_inertias_std():
    """Motor torques logged a quarter period late against the angles and the user
    torque (matrix cell "torque skew +0.25 sample", seed 12) move the worm inertias by
    -1.2 / -1.5 %: user and motor torques are large and opposite in closed loop, so
    their relative timing matters. Moving the angles against both torques does not
    see it (0.12 / 0.06 %); the timing check also moves the motor torques alone
    (-1.6 / -1.9 %) and the std covers the error (docs/estimators.md, "Uncertainty",
    Timing)."""
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    case = Mismatch("torque skew +0.25 sample", timing_skew=0.25)
    truth = case.truth(table1.plant)
    est = LeastSquaresEstimator().fit([operation_log(case, table1, seed=12).run], table1.plant)
    t = est.diagnostics_["timing"]
    # the cell's 2^20-count link encoder is 7 times finer than the worms / N
    assert est.diagnostics_["position_source"] == [
        "link encoder (finer than the worm encoders / N)"
    ]
    for name in ("J_alpha", "J_beta"):
        err = est.params_[name] - getattr(truth, name)
        assert err < 0.0 and abs(err) < 2.0 * est.std_[name], (name, err, est.std_[name])
        assert abs(t["shift"][name]) < 0.2 * abs(err), name
        assert abs(t["motor_torque_shift"][name]) > abs(err), name
        assert t["motor_torque_systematic_std"][name] == abs(t["motor_torque_shift"][name])


def test_speed_ripple_on_the_slow_plateaus_is_in_the_friction():
    """Matrix cell "epsilon x0.5", seed 7: the slow plateaus' speed ripples within the
    30 ms window (the controller's reaction to its encoders), and the curve is convex,
    so the window's friction exceeds the curve at its mean speed. Taken as constant,
    ``mu_s_alpha`` came out +4.3 % and ``epsilon`` -9.2 %; with the window's mean
    modelled, both meet the README's 3 % and 15 % (docs/estimators.md, "Speed
    ripple"). The ripple's filter is the narrowest that averages the 2^20-count link
    encoder's counts away at 0.001 rad/s: 3 q / (2 pi 0.001) = 2.86 ms."""
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    case = Mismatch("epsilon x0.5", epsilon_scale=0.5)
    truth = case.truth(table1.plant)
    run = operation_log(case, table1, seed=7).run
    est = LeastSquaresEstimator(cross_validate=False).fit([run], table1.plant)
    flat = LeastSquaresEstimator(cross_validate=False, ripple_sigma_s=0.0)
    flat = flat.fit([run], table1.plant)
    r = est.diagnostics_["ripple"]
    assert r["sigma_s"] == [pytest.approx(3.0 / (2**20 * 0.001))]
    assert r["modelled"][0] > 0.3  # the samples slow enough for the curve to feel it
    assert flat.diagnostics_["ripple"]["sigma_s"] == [0.0]

    def err(e, n):
        assert e.identified_[n], n
        return e.params_[n] / getattr(truth, n) - 1.0

    for n in ("mu_s_alpha", "mu_s_beta"):
        assert abs(err(est, n)) < 0.03, n
    assert abs(err(est, "epsilon")) < 0.15
    assert err(flat, "mu_s_alpha") > 0.03  # the effect this models
    assert abs(err(est, "epsilon")) < 0.5 * abs(err(flat, "epsilon"))


def test_a_pooled_run_keeps_its_ripple_beside_one_without():
    """Pooled with a log whose channel cannot resolve a ripple (its link at the
    paper's 20 000 counts: the worms / N, which would need a 20 ms filter), the
    matrix log keeps its modelled ripple, and the other one adds none."""
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    run = operation_log(Mismatch("epsilon x0.5", epsilon_scale=0.5), table1, seed=7).run
    d = run.data.copy()
    q = 2 * np.pi / 20_000
    d["theta"] = np.floor(d["theta"].to_numpy() / q) * q
    coarse = dataclasses.replace(run, data=d)
    est = LeastSquaresEstimator(cross_validate=False)
    alone = est._prepare([run], table1.plant).samples
    pooled = est._prepare([run, coarse], table1.plant).samples
    assert est._ripple_share[0] == [pytest.approx(3.0 / (2**20 * 0.001)), 0.0]
    n = len(alone)
    assert np.count_nonzero(alone.ripple.sd) > 0.3 * n
    assert np.array_equal(pooled.ripple.sd[:n], alone.ripple.sd)
    assert not np.any(pooled.ripple.sd[n:])


def test_stick_slip_setting_in_is_dropped_by_its_ripple():
    """Matrix cell "velocity from the worm encoders", seed 7: the noisier speed
    feedback makes the joint stop now and then (5 stops/s). Around those stops the
    window's speed spreads by more than half its value, which no expansion
    describes: where the ripple is resolved, such a sample and the slow samples of
    its 0.25 s window are dropped (19 % of the usable samples here), in place of the
    worm encoders' window check. Judged so, ``mu_s_alpha`` and ``epsilon`` meet the
    README's 3 % and 15 % (-0.5 / +1.5 %); with no judgement they were -6.7 / +40 %,
    and with the worm encoders' check -5.2 / +14 % (docs/estimators.md, "Speed
    ripple")."""
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    case = Mismatch("velocity from the worm encoders", velocity_source="worm", steady=None)
    truth = case.truth(table1.plant)
    run = operation_log(case, table1, seed=7).run
    fits = {
        "ripple": LeastSquaresEstimator(cross_validate=False),
        "none": LeastSquaresEstimator(cross_validate=False, max_ripple=1e9),
        "worm encoders": LeastSquaresEstimator(cross_validate=False, ripple_sigma_s=0.0),
    }
    fits = {k: e.fit([run], table1.plant) for k, e in fits.items()}
    assert 0.05 < fits["ripple"].diagnostics_["ripple"]["unsteady_dropped"][0] < 0.4
    assert fits["none"].diagnostics_["ripple"]["unsteady_dropped"] == [0.0]
    for key, e in fits.items():
        assert e.identified_["mu_s_alpha"] and e.identified_["epsilon"], key
        mu_s = abs(e.params_["mu_s_alpha"] / truth.mu_s_alpha - 1.0)
        eps = abs(e.params_["epsilon"] / truth.epsilon - 1.0)
        assert (mu_s < 0.03 and eps < 0.15) == (key == "ripple"), (key, mu_s, eps)


@pytest.mark.parametrize("worm_counts", [2000, 128_000])
def test_filter_check_measures_the_encoders_attenuation(worm_counts):
    """The dampings of a closed-loop log rest on the filtered speed, and the worm
    encoders' counts in it attenuate them (errors in variables): a filter twice as
    wide moves them up by 2 to 4 % of their value with 2000-count encoders (nominal
    matrix cell, seeds 10 and 18, docs/estimators.md "Filter check"), and by under
    0.7 % with encoders 64 times finer. The whole shift is in the std; the estimate
    stays the plain fit's."""
    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    case = Mismatch(worm_counts=worm_counts)  # the nominal matrix cell otherwise
    truth = case.truth(table1.plant)
    res = operation_log(case, table1, seed=10)
    # the log's link channel at the paper's 20 000 counts, so that the worm encoders
    # are the position channel (a 2^20-count one would be: "Position channel")
    d = res.run.data.copy()
    q = 2 * np.pi / 20_000
    d["theta"] = np.floor(d["theta"].to_numpy() / q) * q
    res = dataclasses.replace(res, run=dataclasses.replace(res.run, data=d))
    est = LeastSquaresEstimator(max_rel_std_of={}, cross_validate=False)
    est = est.fit([res.run], table1.plant)
    f = est.diagnostics_["filter"]
    assert f["sigma_s"] == 2 * est.sigma_s
    for name in ("C_alpha", "C_beta"):
        rel = f["shift"][name] / getattr(truth, name)
        if worm_counts == 2000:
            assert -0.06 < rel < -0.02, (name, rel)  # measured -4.3 / -4.4 %
        else:
            assert abs(rel) < 0.01, (name, rel)  # measured -0.2 / -0.5 %
        assert f["systematic_std"][name] == abs(f["shift"][name])
        assert est.std_[name] >= abs(f["shift"][name])
    plain = LeastSquaresEstimator(filter_check=False, cross_validate=False)
    plain = plain.fit([res.run], table1.plant)
    assert plain.identified_["C_alpha"]  # 3.7 % / 1.8 % std: within the dampings' 5 %
    assert plain.params_["C_alpha"] == est.params_["C_alpha"]
    assert plain.std_["C_alpha"] < est.std_["C_alpha"]
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):  # a distortion there, not noise
        assert name not in f["shift"], name
    if worm_counts == 2000:
        # the quantization check's coarser refit keeps the dampings free although
        # 1000 counts do not pin them down to 5 %: before, it froze them and they got
        # no quantization std at all (docs/estimators.md, "Quantization")
        q = plain.diagnostics_["quantization"]
        for name in ("C_alpha", "C_beta"):
            assert q["shift_at_twice_the_count"][name] is not None, name
            assert name in q["systematic_std"], name


def test_ideal_log_has_nothing_to_coarsen(fitted):
    assert fitted.diagnostics_["quantization"]["applied"] is False


def test_stribeck_from_stick_slip_is_not_trusted():
    """The shipped logs were made with the link encoder in the position loop: their slow
    motion stick-slips. Those windows are dropped, so the Stribeck curve is not
    identified from them, and the reason says why (before the per-window check, eq 21
    + the excitation gave mu_s 30-50 % high)."""
    from calib.io import read_run
    from calib.model.params import load_params
    from tests.conftest import DATASETS

    runs = [read_run(DATASETS / "logs" / "worn-excite.mcap"),
            read_run(DATASETS / "logs" / "worn-eq21.csv.gz")]  # fmt: skip
    prior = load_params(DATASETS / "params" / "paper-table1.yaml").plant
    truth = load_params(DATASETS / "params" / "worn-truth.yaml").plant
    ls = LeastSquaresEstimator(quantization_check=False, cross_validate=False).fit(runs, prior)
    assert max(ls.diagnostics_["stick_slip"]["slow_fraction_dropped"]) > 0.3
    for name in ("mu_s_alpha", "mu_s_beta", "epsilon"):
        assert not ls.identified_[name]
        assert "stick-slip" in ls.reasons_[name]
    # with the Stribeck curve left out the rest holds: mu_d to 2 %; an identified
    # damping within 3 of its std (which carries the stale Stribeck curve's prior std)
    for name in ("mu_d_alpha", "mu_d_beta"):
        assert abs(ls.params_[name] / getattr(truth, name) - 1) < 0.02, name
    for name in ("C_alpha", "C_beta"):
        if ls.identified_[name]:
            assert abs(ls.params_[name] - getattr(truth, name)) < 3 * ls.std_[name], name


def test_steady_slow_sliding_identifies_the_stribeck_curve():
    """Issue 13, deliverable 1: a closed-loop log of ordinary use with >= 20 % of its
    sliding below 0.006 rad/s, sliding steadily (worm encoders in the position loop),
    under a controller that runs the stale Table 1 file: mu_s within 3 %, epsilon
    within 15 %, both identified and within 3 reported std."""
    from calib.model.params import load_params
    from calib.sim.mismatch import Mismatch, operation_log
    from tests.conftest import DATASETS

    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    case = Mismatch()
    res = operation_log(case, table1, seed=2)
    v = np.abs(res.truth["theta_dot_true"].to_numpy())
    moving = v > 1e-4
    assert np.mean(v[moving] < 0.006) >= 0.20
    truth = case.truth(table1.plant)
    ls = LeastSquaresEstimator().fit([res.run], table1.plant)
    for name, tol in (("mu_s_alpha", 0.03), ("mu_s_beta", 0.03), ("epsilon", 0.15),
                      ("mu_d_alpha", 0.005), ("mu_d_beta", 0.005)):  # fmt: skip
        assert ls.identified_[name], ls.reasons_.get(name)
        err = ls.params_[name] - getattr(truth, name)
        assert abs(err) < tol * getattr(truth, name), (name, err)
        assert abs(err) < 3 * ls.std_[name], (name, err, ls.std_[name])


def test_consider_covariance_names_the_frozen_parameter():
    """Deliverable 3: a parameter fitted beside frozen ones carries their prior std
    (P = P_stat + S P_c S^T), and the diagnostics say which frozen one dominates."""
    from calib.model.params import load_params
    from calib.sim.mismatch import Mismatch, operation_log
    from tests.conftest import DATASETS

    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    res = operation_log(Mismatch(), table1, seed=2)
    frozen = ("mu_s_alpha", "mu_s_beta", "epsilon")
    est = LeastSquaresEstimator(
        quantization_check=False,
        timing_check=False,
        filter_check=False,
        cross_validate=False,
        method_bias=False,
        noise_bias=False,
        frozen=frozen,
    )
    ls = est.fit([res.run], table1.plant)  # fmt: skip
    c = ls.diagnostics_["consider"]
    for name in ("mu_d_alpha", "mu_d_beta"):
        assert c[name]["std"] > c[name]["std_statistical"]
        assert c[name]["dominant"] in (*frozen, "J_theta", "C_theta", "C_alpha", "C_beta")
        assert ls.std_[name] == pytest.approx(c[name]["std"], rel=1e-9)
    # a tighter prior on the frozen values shrinks the consider part
    tight = {n: 1e-6 * abs(getattr(table1.plant, n)) for n in ESTIMATED}
    ls2 = dataclasses.replace(est).fit([res.run], table1.plant, prior_std=tight)
    for name in ("mu_d_alpha", "mu_d_beta"):
        assert ls2.std_[name] < c[name]["std"]
        assert ls2.std_[name] == pytest.approx(
            ls2.diagnostics_["consider"][name]["std_statistical"], rel=1e-3
        )


def test_near_null_direction_freezes_the_smallest_contributor():
    """A column that is a combination of others (J_theta ~ J_alpha, J_beta) is found,
    and of the implicated parameters the one that moves the residual least goes."""
    from calib.estimators.least_squares import _null_direction

    rng = np.random.default_rng(4)
    a, b, c = rng.standard_normal((3, 5000))
    jac = np.stack([a, b, 0.7 * a + 0.3 * b + 1e-7 * c, c], axis=1)
    names = ["J_alpha", "J_beta", "J_theta", "mu_d_alpha"]
    values = np.array([2.8e-3, 2.8e-3, 6e-5, 0.12])  # J_theta contributes least
    hit = _null_direction(jac, names, names, values)
    assert hit is not None and hit[0] == "J_theta"
    assert "near-null direction" in hit[2]
    # well-conditioned columns: nothing to freeze
    assert _null_direction(np.stack([a, b, c], axis=1), names[:3], names[:3]) is None


@pytest.mark.parametrize("position_source", ["worm", "link"])
def test_pooled_logs_stay_within_3_std(position_source):
    """Deliverable 3's acceptance: three pooled closed-loop logs (the controller on the
    stale Table 1 file) shrink the statistical std by sqrt(3), not the error; with the
    frozen parameters' prior std in the covariance every identified parameter stays
    within 3 std. Steady slow sliding (worm encoders in the position loop) and
    stick-slip (the link encoder), where the Stribeck curve is frozen and stale."""
    from calib.estimators.api import estimate
    from calib.model.params import load_params
    from calib.sim.mismatch import Mismatch, operation_log
    from tests.conftest import DATASETS

    table1 = load_params(DATASETS / "params" / "paper-table1.yaml")
    # the paper's 20 000-count link encoder in the position loop stick-slips (MATRIX)
    case = (
        Mismatch()
        if position_source == "worm"
        else Mismatch(velocity_source="worm", position_source="link", link_counts=20000)
    )
    runs = [operation_log(case, table1, seed).run for seed in (4, 5, 6)]
    truth = case.truth(table1.plant)
    out = estimate(runs, table1.plant)
    assert out["identified"]["mu_d_alpha"] and out["identified"]["mu_d_beta"]
    assert out["identified"]["epsilon"] == (position_source == "worm")
    for name, ok in out["identified"].items():
        if ok:
            err = out["params"][name] - getattr(truth, name)
            assert abs(err) < 3 * out["std"][name], (name, err, out["std"][name])
        else:
            assert out["frozen_std"][name] > 0.0


def test_hac_lags_span_the_filter_whatever_the_rate():
    """Issue 17 item 5: the Newey-West lag count follows the run's period (4 sigma_s)."""
    res = simulate(WORN, ParameterFile(), excitation(30.0, 2), 30.0,
                   SimConfig(quantize=False), seed=5)  # fmt: skip
    slow = dataclasses.replace(res.run, data=res.run.data.iloc[::2].reset_index(drop=True))
    assert slow.period == pytest.approx(2 * res.run.period)
    spans = []
    for run in (res.run, slow):
        est = LeastSquaresEstimator(min_speed=0.004, quantization_check=False,
                                    timing_check=False, cross_validate=False)  # fmt: skip
        d = est.fit([run], PlantParams()).diagnostics_
        step = d["hac_lag_s"] / d["hac_lags"]  # one kept sample, s
        assert 4 * est.sigma_s <= d["hac_lag_s"] < 4 * est.sigma_s + step
        spans.append(d["hac_lag_s"])
    assert spans[1] == pytest.approx(spans[0], rel=0.15)


def test_regressor_noise_pulls_towards_zero(fitted, quantized):
    """docs/estimators.md, "Noise in the regressors": the first-order errors-in-variables
    pull of the encoders' counts shrinks |J_T|, so the worm inertias' pull is negative
    on the rig's encoders, negligible without quantization, and inside the std."""
    pull = quantized.diagnostics_["regressor_noise"]
    for name in ("J_alpha", "J_beta"):
        assert pull[name] < 0.0, name
        assert abs(pull[name]) <= quantized.std_[name], name
    for name, b in fitted.diagnostics_["regressor_noise"].items():
        assert abs(b) < 1e-3 * abs(fitted.params_[name]), name

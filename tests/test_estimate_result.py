"""The typed estimate (issue 17 item 1): a frozen ``Estimate`` whose ``as_dict`` is
the CLI's JSON, one merge rule for several estimators, and estimators that are
not fitted until ``fit`` returns them."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from calib.cli.jsonout import dumps
from calib.estimators.breakaway import BreakawayEstimator
from calib.estimators.ekf import DriftEKF
from calib.estimators.fitted import NotFittedError
from calib.estimators.least_squares import LeastSquaresEstimator
from calib.estimators.output_error import OutputErrorEstimator
from calib.estimators.result import DICT_KEYS, Estimate, merge
from calib.estimators.runup import RunupEstimator
from calib.io import read_run
from calib.io.mapping import load_mapping
from calib.model.params import load_params

from .conftest import DATASETS


@pytest.fixture(scope="module")
def worn():
    run = read_run(DATASETS / "logs" / "worn-excite.mcap", load_mapping(None))
    return run, load_params(DATASETS / "params" / "paper-table1.yaml", node=None)


@pytest.fixture(scope="module")
def est(worn) -> Estimate:
    from calib.estimators.api import estimate

    run, prior = worn
    return estimate([run], prior.plant, "ls")


def test_the_estimate_is_frozen_and_its_dict_is_json(est):
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.params = {}  # type: ignore[misc]
    with pytest.raises(ValueError):
        est.cov[0, 0] = 1.0
    d = est.as_dict()
    assert tuple(d) == DICT_KEYS and "estimator" not in d
    assert isinstance(d["cov"], list) and d["cov_names"] == list(est.cov_names)
    assert np.array_equal(np.asarray(d["cov"]), est.cov)
    assert set(json.loads(dumps(d))) == set(DICT_KEYS)  # the CLI's --json (NaN as null)
    # read as a mapping it is the dict form (what the report reads)
    assert dict(est) == d and est.get("diagnostics") == d["diagnostics"]
    assert est.estimator == "ls"


def test_a_derived_estimate_leaves_the_first_unchanged(est):
    more = est.with_diagnostics(extra={"x": 1})
    assert "extra" in more.diagnostics and "extra" not in est.diagnostics
    cov = np.array(est.cov)
    copy = dataclasses.replace(est, cov=cov)
    cov[0, 0] = -1.0  # the caller's array is not the result's
    assert copy.cov[0, 0] == est.cov[0, 0]


def _est(params, std, cov=None, names=(), reasons=None):
    return Estimate(params=params, std=std, identified={n: s is not None for n, s in std.items()},
                    reasons=reasons or {}, cov=cov, cov_names=names)  # fmt: skip


def test_merge_combines_by_inverse_variance_and_appends_the_rest():
    base = _est({"a": 1.0, "b": 2.0, "c": 3.0}, {"a": 0.2, "b": 0.1, "c": None},
                np.array([[0.04, 0.01], [0.01, 0.01]]), ("a", "b"), {"c": "flat"})  # fmt: skip
    other = _est({"a": 1.5, "c": 2.5}, {"a": 0.1, "c": 0.3}, np.diag([0.01, 0.09]), ("a", "c"))
    m = merge(base, other)
    w = (1 / 0.1**2) / (1 / 0.1**2 + 1 / 0.2**2)  # 0.8
    assert m.params["a"] == pytest.approx(w * 1.5 + (1 - w) * 1.0)
    assert m.std["a"] == pytest.approx(np.sqrt(0.008))
    assert m.params["c"] == 2.5 and m.std["c"] == 0.3  # base had none: other's
    assert m.identified == {"a": True, "b": True, "c": True} and m.reasons == {}
    assert m.cov_names == ("a", "b", "c")
    # a's covariance with b is base's share of it: (1 - w) 0.01
    expected = [[m.std["a"] ** 2, 0.002, 0.0], [0.002, 0.01, 0.0], [0.0, 0.0, 0.09]]
    assert np.allclose(m.cov, expected, rtol=0, atol=1e-15)
    assert base.params["a"] == 1.0 and base.cov.shape == (2, 2)  # base not changed


def test_merge_of_a_strongly_correlated_parameter_stays_a_covariance():
    # base's a and b correlate at 0.95; a much tighter other for a: keeping the old
    # covariance 0.019 beside the combined variance would give a negative determinant
    base = _est({"a": 1.0, "b": 2.0}, {"a": 0.2, "b": 0.1},
                np.array([[0.04, 0.019], [0.019, 0.01]]), ("a", "b"))  # fmt: skip
    other = _est({"a": 1.1}, {"a": 0.05}, np.array([[0.0025]]), ("a",))
    m = merge(base, other)
    w = (1 / 0.05**2) / (1 / 0.05**2 + 1 / 0.2**2)
    assert m.cov[0, 1] == pytest.approx((1 - w) * 0.019) and m.cov[1, 0] == m.cov[0, 1]
    assert np.linalg.eigvalsh(m.cov).min() > 0
    assert m.cov[1, 1] == 0.01  # b's own variance is not touched


def test_merge_into_nothing_is_the_other():
    base = _est({"a": 1.0, "b": 2.0}, {"a": None, "b": None})
    other = _est({"a": 1.5}, {"a": 0.1}, np.array([[0.01]]), ("a",), {"b": "not tracked"})
    m = merge(base, other)
    assert m.params == {"a": 1.5, "b": 2.0} and m.reasons == {"b": "not tracked"}
    assert m.cov_names == ("a",) and m.cov.tolist() == [[0.01]]


@pytest.mark.parametrize("cls", [LeastSquaresEstimator, OutputErrorEstimator,
                                 BreakawayEstimator, RunupEstimator, DriftEKF])  # fmt: skip
def test_an_unfitted_estimator_has_no_learned_attributes(cls):
    e = cls()
    for name in ("params_", "std_", "identified_", "reasons_", "diagnostics_"):
        assert not hasattr(e, name)
        with pytest.raises(NotFittedError, match="fit"):
            getattr(e, name)
    assert isinstance(NotFittedError(), AttributeError)
    with pytest.raises(AttributeError):
        e.no_such_thing  # noqa: B018
    assert "params_" not in repr(e)


def test_fit_returns_the_fitted_estimator(worn):
    run, prior = worn
    for e in (LeastSquaresEstimator(), BreakawayEstimator(), DriftEKF()):
        assert e.fit([run], prior.plant) is e
        assert set(e.params_) == set(e.identified_)

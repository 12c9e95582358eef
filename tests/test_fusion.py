"""Covariance intersection (``calib.estimators.fusion``): consistent for any correlation.

The fused value is a fixed linear combination ``Ga xa + Gb xb`` of the two estimates,
so its true covariance for a given cross-covariance ``Pab`` is
``Ga Pa Ga^T + Gb Pb Gb^T + Ga Pab Gb^T + Gb Pab^T Ga^T``, computed here from the
definition, not by the module. The intersection's covariance must bound it for every
``Pab`` that makes the joint covariance valid (docs/estimators.md, "Least squares and
the output error on one log").
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimators.fusion import fuse, intersect
from calib.estimators.result import Estimate


def _random_cov(rng: np.random.Generator, n: int, scale: np.ndarray) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return (a @ a.T + 0.1 * np.eye(n)) * np.outer(scale, scale)


def test_one_parameter_takes_the_smaller_variance() -> None:
    r = intersect(np.array([1.0]), np.array([[4.0]]), np.array([2.0]), np.array([[1.0]]))
    assert r.w == 0.0 and r.x[0] == pytest.approx(2.0) and r.cov[0, 0] == pytest.approx(1.0)
    r = intersect(np.array([1.0]), np.array([[0.25]]), np.array([2.0]), np.array([[1.0]]))
    assert r.w == 1.0 and r.x[0] == pytest.approx(1.0) and r.cov[0, 0] == pytest.approx(0.25)


def test_equal_estimates_give_themselves() -> None:
    p = np.array([[4e-6, 1e-8], [1e-8, 1e-10]])
    x = np.array([0.15, 1e-3])
    r = intersect(x, p, x, p)
    np.testing.assert_allclose(r.x, x, rtol=1e-12)
    np.testing.assert_allclose(r.cov, p, rtol=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_the_bound_holds_for_every_correlation(seed: int) -> None:
    """Three parameters scaled like mu_s_alpha, mu_s_beta and epsilon; cross-covariances
    from fully correlated to independent, each checked against the true covariance."""
    rng = np.random.default_rng(seed)
    scale = np.array([2e-3, 2e-3, 1e-4])
    pa, pb = _random_cov(rng, 3, scale), _random_cov(rng, 3, scale)
    r = intersect(np.zeros(3), pa, np.ones(3) * 1e-3, pb)
    ga, gb = r.gain_a, r.gain_b
    np.testing.assert_allclose(ga + gb, np.eye(3), atol=1e-9)  # unbiased
    la, lb = np.linalg.cholesky(pa), np.linalg.cholesky(pb)
    for _ in range(50):
        # Pab = La K Lb^T with ||K|| <= 1 is a valid cross-covariance
        k = rng.normal(size=(3, 3))
        k /= np.linalg.norm(k, 2) * rng.uniform(1.0, 3.0)
        pab = la @ k @ lb.T
        true = ga @ pa @ ga.T + gb @ pb @ gb.T + ga @ pab @ gb.T + gb @ pab.T @ ga.T
        s = 1.0 / scale
        gap = np.linalg.eigvalsh((r.cov - true) * np.outer(s, s))
        assert gap.min() >= -1e-9


def test_the_weight_is_in_range_and_det_p_no_larger_than_either_end() -> None:
    rng = np.random.default_rng(3)
    scale = np.array([1e-3, 1e-4])
    pa, pb = _random_cov(rng, 2, scale), _random_cov(rng, 2, scale)
    r = intersect(np.array([0.15, 1e-3]), pa, np.array([0.152, 1.1e-3]), pb)
    assert 0.0 <= r.w <= 1.0
    # the determinant is no larger than either end's (w = 1 gives pa, w = 0 gives pb)
    assert np.linalg.det(r.cov) <= min(np.linalg.det(pa), np.linalg.det(pb)) * (1 + 1e-9)


def test_fuse_replaces_the_block_and_keeps_the_covariance_valid() -> None:
    rng = np.random.default_rng(5)
    names = ["mu_d_alpha", "mu_s_alpha", "epsilon"]
    scale = np.array([3e-4, 2e-3, 1e-4])
    cov = _random_cov(rng, 3, scale)
    base = Estimate(
        params={"mu_d_alpha": 0.125, "mu_s_alpha": 0.15, "epsilon": 1e-3},
        std={n: float(np.sqrt(cov[k, k])) for k, n in enumerate(names)},
        identified=dict.fromkeys(names, True),
        cov=cov,
        cov_names=names,
    )
    ocov = _random_cov(rng, 2, scale[1:]) * 0.2
    other = Estimate(
        params={"mu_s_alpha": 0.149, "epsilon": 0.9e-3},
        std={"mu_s_alpha": float(np.sqrt(ocov[0, 0])), "epsilon": float(np.sqrt(ocov[1, 1]))},
        identified={"mu_s_alpha": True, "epsilon": True},
        cov=ocov,
        cov_names=["mu_s_alpha", "epsilon"],
    )
    out, w = fuse(base, other, ["mu_s_alpha", "epsilon"])
    assert 0.0 <= w <= 1.0
    assert out.params["mu_d_alpha"] == base.params["mu_d_alpha"]
    assert out.cov[0, 0] == base.cov[0, 0]
    assert out.params["mu_s_alpha"] != base.params["mu_s_alpha"]
    assert out.std["mu_s_alpha"] == pytest.approx(np.sqrt(out.cov[1, 1]))
    s = 1.0 / scale
    assert np.linalg.eigvalsh(out.cov * np.outer(s, s)).min() >= -1e-12
    # other more certain here: the fused std is below base's
    assert out.std["epsilon"] < base.std["epsilon"]


def test_a_covariance_that_is_not_positive_definite_is_named() -> None:
    good = np.eye(2)
    singular = np.array([[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(ValueError, match="not positive definite"):
        intersect(np.zeros(2), good, np.zeros(2), singular)
    with pytest.raises(ValueError, match="do not match"):
        intersect(np.zeros(2), good, np.zeros(3), np.eye(3))

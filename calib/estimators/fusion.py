"""Two estimates of the same parameters from the same data: covariance intersection.

``merge`` (``result.py``) combines estimates from separate data by inverse variance.
Two estimators run on one log (least squares and the output error) are correlated
by an unknown amount, and inverse variance would then make the combination look
more certain than it is. Covariance intersection (Julier and Uhlmann 1997) is
consistent for every cross-correlation:

    P^-1 = w Pa^-1 + (1 - w) Pb^-1,    x = P (w Pa^-1 xa + (1 - w) Pb^-1 xb),

with ``w`` in [0, 1] chosen to minimize det P (scale-free: the Stribeck parameters
differ by two orders of magnitude). For one parameter it picks the estimate with the
smaller variance; for a block it may blend them. docs/estimators.md, "Least squares
and the output error on one log", gives the derivation of the covariance
below and the tests that check it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from calib.estimators.result import Estimate


@dataclass(frozen=True)
class Intersection:
    """The covariance intersection of two estimates ``a`` and ``b`` of one vector.

    Attributes:
        x: the fused values.
        cov: their covariance (an upper bound of the true one for any correlation).
        w: the weight of ``a`` (1: ``a`` alone, 0: ``b`` alone).
        gain_a: ``x``'s derivative by ``a``'s values, ``w P Pa^-1``.
        gain_b: by ``b``'s, ``(1 - w) P Pb^-1``.
    """

    x: NDArray[np.float64]
    cov: NDArray[np.float64]
    w: float
    gain_a: NDArray[np.float64]
    gain_b: NDArray[np.float64]


def intersect(xa: NDArray[np.float64], pa: NDArray[np.float64],
              xb: NDArray[np.float64], pb: NDArray[np.float64]) -> Intersection:  # fmt: skip
    """Covariance intersection of ``(xa, pa)`` and ``(xb, pb)``, ``w`` minimizing det P.

    Raises:
        ValueError: shapes that do not match, or a covariance that is not positive definite.
    """
    xa, xb = np.atleast_1d(np.asarray(xa, float)), np.atleast_1d(np.asarray(xb, float))
    pa, pb = np.atleast_2d(np.asarray(pa, float)), np.atleast_2d(np.asarray(pb, float))
    if not (xa.shape == xb.shape and pa.shape == pb.shape == (xa.size, xa.size)):
        raise ValueError("intersect: the two estimates' values and covariances do not match")
    # scaled to unit diagonal of pa, so that the inverses are well conditioned
    s = np.sqrt(np.diag(pa))
    if not np.all(s > 0) or not np.all(np.diag(pb) > 0):
        raise ValueError("intersect: a covariance without a positive variance")
    scale = np.outer(s, s)
    qa, qb = pa / scale, pb / scale
    try:  # Cholesky first: a covariance that is not positive definite is named, not inverted
        for q in (qa, qb):
            np.linalg.cholesky(q)
    except np.linalg.LinAlgError:
        raise ValueError("intersect: a covariance that is not positive definite") from None
    ia, ib = np.linalg.inv(qa), np.linalg.inv(qb)

    def logdet(w: float) -> float:
        sign, value = np.linalg.slogdet(w * ia + (1.0 - w) * ib)
        return -value if sign > 0 else np.inf

    best = minimize_scalar(logdet, bounds=(0.0, 1.0), method="bounded",
                           options={"xatol": 1e-6})  # fmt: skip
    # the bounded search never lands on an end exactly: try both
    w = min((0.0, 1.0, float(best.x)), key=logdet)
    info = w * ia + (1.0 - w) * ib
    p = np.linalg.inv(info)
    ga, gb = p @ (w * ia), p @ ((1.0 - w) * ib)
    # back to the parameters' units: P = S p S, gains S g S^-1
    return Intersection(
        x=(s * (ga @ (xa / s) + gb @ (xb / s))),
        cov=p * scale,
        w=w,
        gain_a=ga * s[:, None] / s[None, :],
        gain_b=gb * s[:, None] / s[None, :],
    )


def fuse(base: Estimate, other: Estimate, names: Sequence[str]) -> tuple[Estimate, float]:
    """``base`` with ``names`` (identified by both, with covariance in both) intersected
    with ``other``'s; the weight of ``base`` is returned with it.

    The fused block's covariance is the intersection's. Its covariances with ``base``'s
    other parameters are ``gain_a`` times ``base``'s: ``other``'s correlation with them
    is unknown and taken as none, and the intersection's block bounds the rest, so the
    whole stays positive semi-definite (docs/estimators.md). The parameters stay
    identified; ``base``'s diagnostics are kept.
    """
    names = list(names)
    ib = [base.cov_names.index(n) for n in names]
    io = [other.cov_names.index(n) for n in names]
    r = intersect(
        np.array([base.params[n] for n in names]), base.cov[np.ix_(ib, ib)],
        np.array([other.params[n] for n in names]), other.cov[np.ix_(io, io)],
    )  # fmt: skip
    cov = np.array(base.cov)
    rest = [k for k in range(len(base.cov_names)) if k not in ib]
    cross = r.gain_a @ cov[np.ix_(ib, rest)]
    cov[np.ix_(ib, rest)] = cross
    cov[np.ix_(rest, ib)] = cross.T
    cov[np.ix_(ib, ib)] = r.cov
    params, std = dict(base.params), dict(base.std)
    for k, n in enumerate(names):
        params[n], std[n] = float(r.x[k]), float(np.sqrt(r.cov[k, k]))
    return dataclasses.replace(base, params=params, std=std, cov=cov), r.w

"""The branch fit of a static test: one share of the tip deflection against the force.

Each share ``q`` (m at the tip) is fitted by linear least squares over the points
(the averaged force steps of a step test, or the samples of a ramp):

    q = a + k f + (p/2) sigma + (h/2) beta sigma

``sigma`` the side of the load (+1/-1), ``beta`` +1 unloading, -1 loading. The
covariance is ``s^2 (X^T X)^-1`` for steps (independent points), and for a ramp,
whose neighbouring samples share their errors (gauge drift, quantization of a
slowly moving reading), the Newey-West (Bartlett kernel) HAC sandwich, its
bandwidth from the residuals' integrated correlation time. Derivations: ``docs/measurement.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.io.errors import LogError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Share:
    """One share of the tip deflection, fitted over the points (SI, m at the tip).

    Attributes:
        m_per_N, m_per_N_std: compliance at the tip, m/N.
        play, play_std: dead band at load reversal, m at the tip (None: the load
            never reversed).
        hysteresis, hysteresis_std: unloading minus loading deflection, m (None:
            no unloading points).
        loading_m_per_N, unloading_m_per_N (+ ``_std``): the branches fitted alone.
        rms_residual: rms residual of the fit over the points, m.
    """

    m_per_N: float
    m_per_N_std: float
    play: float | None
    play_std: float | None
    hysteresis: float | None
    hysteresis_std: float | None
    loading_m_per_N: float | None
    loading_m_per_N_std: float | None
    unloading_m_per_N: float | None
    unloading_m_per_N_std: float | None
    rms_residual: float


def hac_bandwidth(r: FloatArray, t_index: NDArray[np.int64], c: float = 5.0) -> int:
    """Bartlett-kernel lags for the HAC covariance, from the residuals' own correlation.

    The residual ``r`` is laid out on the log's samples (``t_index``; dropped
    samples count as zero), its autocorrelation ``rho_l`` taken by FFT, and the
    window is Sokal's automatic one: the smallest ``M`` with ``M >= c tau(M)``,
    ``tau(M) = 1 + 2 sum_{l<=M} rho_l`` the integrated correlation time. The
    bandwidth is ``2 M`` (the Bartlett kernel halves the weight at ``M``), at
    most ``n / 4``. White residuals give ``M = c``; a plug-in from the lag-one
    correlation alone would miss a slow drift under white gauge noise.
    """
    n = r.size
    if n < 8:
        return 0
    span = int(t_index[-1] - t_index[0]) + 1
    x = np.zeros(span)
    x[t_index - t_index[0]] = r
    size = 1 << (2 * span - 1).bit_length()
    spec = np.fft.rfft(x, size)
    acf = np.fft.irfft(spec * np.conj(spec), size)[:span]
    if acf[0] <= 0.0:
        return 0
    tau = 1.0 + 2.0 * np.cumsum(acf[1:] / acf[0])
    lags = np.arange(1, span)
    ok = np.flatnonzero(lags >= c * tau)
    m = int(lags[ok[0]]) if ok.size else span
    return int(min(2 * m, n // 2))


def hac_cov(X: FloatArray, r: FloatArray, t_index: NDArray[np.int64]) -> FloatArray:
    """Newey-West covariance of least-squares coefficients, lags counted in samples of
    the log (``t_index``), so that gaps left by dropped samples keep their length."""
    n, p = X.shape
    lags = hac_bandwidth(r, t_index)
    u = np.zeros((int(t_index[-1] - t_index[0]) + 1, p))
    u[t_index - t_index[0]] = X * r[:, None]
    meat = u.T @ u
    for lag in range(1, lags + 1):
        g = u[lag:].T @ u[:-lag]
        meat += (1.0 - lag / (lags + 1.0)) * (g + g.T)
    bread = np.linalg.pinv(X.T @ X)
    return bread @ meat @ bread * (n / max(1, n - p))


def ols(
    X: FloatArray, y: FloatArray, floor: float, t_index: NDArray[np.int64] | None = None
) -> tuple[FloatArray, FloatArray, float]:
    """Least squares: coefficients, their std, rms residual.

    Covariance ``s^2 (X^T X)^-1`` with ``s`` at least ``floor`` (independent
    points), or the HAC sandwich when the points are samples at ``t_index``.
    """
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ beta
    rms = float(np.sqrt(np.mean(r**2)))
    if t_index is not None:
        cov = hac_cov(X, r, t_index)
        return beta, np.sqrt(np.maximum(np.diag(cov), 0.0)), rms
    dof = max(1, X.shape[0] - X.shape[1])
    s2 = max(float(r @ r) / dof, floor**2)
    cov = s2 * np.linalg.pinv(X.T @ X)
    return beta, np.sqrt(np.diag(cov)), rms


def fit_share(
    f: FloatArray,
    side: FloatArray,
    branch: FloatArray,
    y: FloatArray,
    floor: float,
    too_few: Callable[[int, int], LogError],
    n_min: int,
    t_index: NDArray[np.int64] | None = None,
) -> Share:
    """Fit one share over its points (force ``f`` N, ``side``, ``branch``, ``y`` m).

    Raises ``too_few(n, need)`` when there are fewer points than the model needs.
    """
    has_play = bool(f.size) and np.ptp(side) > 0
    has_hyst = bool(f.size) and np.ptp(branch) > 0
    cols = [np.ones_like(f), f]
    if has_play:
        cols.append(0.5 * side)
    if has_hyst:
        cols.append(0.5 * branch * side)
    need = max(n_min, len(cols) + 2)
    if f.size < need:
        raise too_few(int(f.size), need)
    beta, std, rms = ols(np.column_stack(cols), y, floor, t_index)
    i = 2
    play = play_std = hyst = hyst_std = None
    if has_play:
        play, play_std = float(beta[i]), float(std[i])
        i += 1
    if has_hyst:
        hyst, hyst_std = float(beta[i]), float(std[i])
    alone: dict[float, tuple[float | None, float | None]] = {}
    for b in (-1.0, 1.0):
        m = branch == b
        two_sided = m.any() and np.ptp(side[m]) > 0
        cols_b = [np.ones(m.sum()), f[m]] + ([0.5 * side[m]] if two_sided else [])
        if m.sum() >= len(cols_b) + 1:
            tb = None if t_index is None else t_index[m]
            bb, sb, _ = ols(np.column_stack(cols_b), y[m], floor, tb)
            alone[b] = (float(bb[1]), float(sb[1]))
        else:
            alone[b] = (None, None)
    return Share(
        float(beta[1]), float(std[1]), play, play_std, hyst, hyst_std,
        *alone[-1.0], *alone[1.0], rms,
    )  # fmt: skip

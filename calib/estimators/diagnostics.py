"""Residual checks for the report: autocorrelation, input cross-correlation, bands, fit %."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Z99 = 2.5758293035489  # two-sided 99 % point of the standard normal


def fit_percent(measured: NDArray, predicted: NDArray) -> float:
    """100 (1 - NRMSE): 100 * (1 - ||y - yhat|| / ||y - mean(y)||)."""
    den = np.linalg.norm(measured - np.mean(measured))
    return float(100.0 * (1.0 - np.linalg.norm(measured - predicted) / den)) if den > 0 else 0.0


def autocorrelation(r: NDArray, lags: int) -> NDArray:
    """Normalised autocorrelation of ``r`` at lags 0..lags (1 at lag 0)."""
    r = r - r.mean()
    den = float(r @ r)
    if den == 0.0:
        return np.zeros(lags + 1)
    return np.array([1.0] + [float(r[:-k] @ r[k:]) / den for k in range(1, lags + 1)])


def cross_correlation(r: NDArray, u: NDArray, lags: int) -> NDArray:
    """Normalised cross-correlation E[r(t) u(t - k)] for k = -lags..lags."""
    r = r - r.mean()
    u = u - u.mean()
    den = float(np.sqrt((r @ r) * (u @ u)))
    out = np.zeros(2 * lags + 1)
    if den == 0.0:
        return out
    for i, k in enumerate(range(-lags, lags + 1)):
        if k >= 0:
            out[i] = float(r[k:] @ u[: u.size - k]) / den
        else:
            out[i] = float(r[:k] @ u[-k:]) / den
    return out


def band_99(n: int) -> float:
    """99 % band of a white sequence's sample correlations: 2.576 / sqrt(n)."""
    return float(Z99 / np.sqrt(max(n, 1)))

"""Plants drawn from an estimate's covariance, for validation under uncertainty.

The draws cover what was identified (its full covariance) and what was not: a
parameter the data left frozen keeps the value of the file, which is only as
good as its prior, so it is drawn with its prior std (``parameters.prior_std``,
independent of the rest: separate knowledge).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from calib.estimators.parameters import BOUNDS
from calib.model.params import PlantParams


def with_frozen(
    cov: NDArray[np.float64] | None, names: Sequence[str], frozen_std: Mapping[str, float]
) -> tuple[NDArray[np.float64] | None, list[str]]:
    """``cov`` over ``names`` extended block-diagonally by the frozen parameters' variances."""
    extra = [n for n in frozen_std if n not in names and frozen_std[n] > 0]
    if not extra:
        return cov, list(names)
    k = len(names)
    out = np.zeros((k + len(extra), k + len(extra)))
    if cov is not None and k:
        out[:k, :k] = np.asarray(cov, dtype=float)
    out[k:, k:] = np.diag([frozen_std[n] ** 2 for n in extra])
    return out, [*names, *extra]


def draw_plants(mean: PlantParams, cov: NDArray[np.float64] | None, names: Sequence[str],
                n: int, seed: int) -> list[PlantParams]:  # fmt: skip
    """``n`` plants: the first is ``mean``, the rest ``mean + N(0, cov)`` over ``names``.

    Each draw is clipped to the estimator's bounds and keeps ``mu_s >= mu_d``
    (a Gaussian tail must not make a physically impossible plant). Seeded.
    """
    plants = [mean]
    if n <= 1:
        return plants
    if cov is None or not len(names):
        return plants * n
    rng = np.random.default_rng(seed)
    mu = np.array([getattr(mean, k) for k in names])
    c = 0.5 * (cov + cov.T)
    # a PSD factor even if rounding left a tiny negative eigenvalue
    vals, vecs = np.linalg.eigh(c)
    factor = vecs * np.sqrt(np.clip(vals, 0.0, None))
    for _ in range(n - 1):
        x = mu + factor @ rng.standard_normal(mu.size)
        values = {}
        for k, v in zip(names, x, strict=True):
            lo, hi = BOUNDS[k]
            values[k] = float(np.clip(v, lo, hi))
        p = mean.with_values(**values)
        for worm in ("alpha", "beta"):
            mu_d = getattr(p, f"mu_d_{worm}")
            if getattr(p, f"mu_s_{worm}") < mu_d:
                p = p.with_values(**{f"mu_s_{worm}": mu_d})
        plants.append(p)
    return plants

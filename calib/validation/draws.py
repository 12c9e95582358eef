"""Plants drawn from an estimate's covariance, for validation under uncertainty."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from calib.estimators.parameters import BOUNDS
from calib.model.params import PlantParams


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

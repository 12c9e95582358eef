"""The typed result of :func:`calib.estimators.api.estimate`, and the one merge rule.

An :class:`Estimate` is frozen: a later stage derives a new one (:func:`merge`,
:meth:`Estimate.with_diagnostics`, ``dataclasses.replace``) instead of changing it.
``as_dict`` is the JSON-able form the CLI's ``estimate --json`` prints; read as a
mapping (``e["params"]``, ``e.get("diagnostics")``) an estimate is that form too,
so code written against the dict keeps working.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.model.params import PlantParams

#: the keys of ``Estimate.as_dict``, in the order the CLI's JSON has them
DICT_KEYS = (
    "params", "std", "identified", "reasons", "diagnostics", "cov", "cov_names", "frozen_std",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Estimate(Mapping[str, Any]):
    """Estimates keyed by plant names (docs/data.md), each in its SI unit.

    Attributes:
        params: the value of each parameter (the prior's where not identified).
        std: its standard deviation, same unit; None where unknown.
        identified: whether the data determined it (else it keeps the prior value).
        reasons: why a parameter was not identified, by name.
        diagnostics: per estimator (``ls``, ``breakaway``, ``runup``, ``oe``, ``ekf``),
            JSON-able; read only.
        cov: covariance of the identified parameters over ``cov_names`` (read-only
            array), None when there is none.
        cov_names: the parameters ``cov`` is over, in its order.
        frozen_std: the prior std of the parameters not identified (validation draws
            them beside ``cov``).
        estimator: the mode of ``estimate`` that produced it (``ls``, ``ekf``,
            ``both``, ``oe``); not in ``as_dict``, whose keys the CLI's JSON fixes.
    """

    params: dict[str, float]
    std: dict[str, float | None] = field(default_factory=dict)
    identified: dict[str, bool] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    cov: NDArray[np.float64] | None = None
    cov_names: tuple[str, ...] = ()
    frozen_std: dict[str, float] = field(default_factory=dict)
    estimator: str = "ls"

    def __post_init__(self) -> None:
        # own copies: a caller's dict or array changed later must not change the result
        set_ = object.__setattr__  # the frozen dataclass's own constructor may
        for name in ("params", "std", "identified", "reasons", "diagnostics", "frozen_std"):
            set_(self, name, dict(getattr(self, name)))
        set_(self, "cov_names", tuple(self.cov_names))
        if self.cov is not None:
            cov = np.array(self.cov, dtype=np.float64)
            cov.flags.writeable = False
            set_(self, "cov", cov)
        if self.cov is not None and self.cov.shape != (len(self.cov_names),) * 2:
            raise ValueError(f"cov does not match the {len(self.cov_names)} cov_names")

    @classmethod
    def at_prior(cls, prior: PlantParams, names: Sequence[str], estimator: str = "ls") -> Estimate:
        """Nothing identified: ``names`` at the values of ``prior``."""
        return cls(
            params={n: float(getattr(prior, n)) for n in names},
            std=dict.fromkeys(names),
            identified=dict.fromkeys(names, False),
            estimator=estimator,
        )

    def with_diagnostics(self, **parts: Any) -> Estimate:
        """The same estimate with ``parts`` added to (or replacing in) ``diagnostics``."""
        return dataclasses.replace(self, diagnostics={**self.diagnostics, **parts})

    def as_dict(self) -> dict[str, Any]:
        """The JSON-able dict: ``cov`` as a list of lists (None), ``cov_names`` a list."""
        return {k: self[k] for k in DICT_KEYS}

    # the read-only mapping view: the values of ``as_dict``
    def __getitem__(self, key: str) -> Any:
        if key not in DICT_KEYS:
            raise KeyError(key)
        if key == "cov":
            return None if self.cov is None else self.cov.tolist()
        value = getattr(self, key)
        return list(value) if key == "cov_names" else dict(value)

    def __iter__(self) -> Iterator[str]:
        return iter(DICT_KEYS)

    def __len__(self) -> int:
        return len(DICT_KEYS)


def merge(base: Estimate, other: Estimate) -> Estimate:
    """``base`` with every parameter that ``other`` identifies merged in (``other`` from
    separate data, so the two are independent).

    The rule, per parameter ``n`` that ``other`` identifies:

    - value and std: where ``base`` identified ``n`` too, with a positive std, the
      inverse-variance combination (weights ``1/std**2``); else ``other``'s value and
      std. ``n`` is then identified and loses its reason.
    - covariance: ``other``'s block over the parameters new to ``base.cov_names`` is
      appended, uncorrelated with ``base``'s (separate data); a combined parameter's
      diagonal entry becomes its combined variance and its covariances with
      ``base``'s other parameters are scaled by ``base``'s weight ``1 - w`` (the
      combined value is ``w other + (1 - w) base``, and ``other`` is independent of
      them), so the covariance stays positive semi-definite. A parameter without an
      entry in ``other.cov`` gets none.

    ``other``'s reasons for parameters still not identified are added where ``base``
    gives none; ``base``'s diagnostics come first, then ``other``'s.
    """
    params, std = dict(base.params), dict(base.std)
    identified, reasons = dict(base.identified), dict(base.reasons)
    combined: dict[str, tuple[float, float]] = {}  # name -> (combined variance, 1 - w)
    for n, ok in other.identified.items():
        if not ok:
            continue
        vb, sb = other.params[n], other.std[n]
        if identified.get(n) and std.get(n):
            vl, sl = params[n], std[n]
            w = (1 / sb**2) / (1 / sb**2 + 1 / sl**2)
            value, sd = w * vb + (1 - w) * vl, float(np.sqrt(1 / (1 / sb**2 + 1 / sl**2)))
            combined[n] = (sd**2, 1 - w)
        else:
            value, sd = vb, sb
        params[n], std[n], identified[n] = float(value), sd, True
        reasons.pop(n, None)
    for n, why in other.reasons.items():
        if not identified.get(n):
            reasons.setdefault(n, why)
    cov, names = _merged_cov(base, other, combined)
    return dataclasses.replace(
        base, params=params, std=std, identified=identified, reasons=reasons,
        diagnostics={**base.diagnostics, **other.diagnostics}, cov=cov, cov_names=names,
    )  # fmt: skip


def _merged_cov(
    base: Estimate, other: Estimate, combined: Mapping[str, tuple[float, float]]
) -> tuple[NDArray[np.float64] | None, list[str]]:
    """``merge``'s covariance: ``base``'s, ``other``'s new block appended, combined diagonals."""
    names = list(base.cov_names)
    src = list(other.cov_names) if other.cov is not None else []
    new = [k for k, n in enumerate(src) if other.identified.get(n) and n not in names]
    new_names = [src[k] for k in new]
    # a combined parameter that base held no covariance for enters with its variance alone
    extra = [n for n in combined if n not in names and n not in new_names]
    size = len(names) + len(new) + len(extra)
    if size == len(names):
        cov = None if base.cov is None else np.array(base.cov)
    else:
        cov = np.zeros((size, size))
        if names:
            cov[: len(names), : len(names)] = base.cov
        if new:
            k = len(names)
            cov[k : k + len(new), k : k + len(new)] = other.cov[np.ix_(new, new)]
    names += new_names + extra
    n_base = len(base.cov_names)
    for n, (var, keep) in combined.items():
        k = names.index(n)
        if k < n_base:  # its covariances with base's parameters: base's share of it
            cov[k, :n_base] *= keep
            cov[:n_base, k] *= keep
        cov[k, k] = var
    return cov, names

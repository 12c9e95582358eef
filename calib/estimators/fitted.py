"""The estimators' fitted state: learned attributes exist only after ``fit``.

As in scikit-learn, a learned attribute is a public name ending in ``_``
(``params_``, ``std_``, ``cov_``, ...), set by ``fit``, which returns the estimator.
Read before that it raises :class:`NotFittedError` (an ``AttributeError``), so an
estimator never looks fitted with empty results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class NotFittedError(AttributeError):
    """A learned attribute read before ``fit``."""


class Learned:
    """Mixin of the estimators: reading a learned attribute before ``fit`` is an error.

    A dataclass declares the learned attributes as ``field(init=False, repr=False,
    compare=False)`` with no default, so they are unset until ``fit`` sets them
    (:class:`Fitted` has the ones every estimator shares).
    """

    def __getattr__(self, name: str) -> Any:  # only called when the attribute is missing
        if name.endswith("_") and not name.startswith("_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet: call fit() before reading {name}"
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


@dataclass
class Fitted(Learned):
    """The learned attributes every estimator sets in ``fit`` (plant keys, SI units).

    Attributes:
        params_: the estimate of each parameter the estimator handles.
        std_: its standard deviation (NaN where not identified).
        identified_: whether the data determined it.
        reasons_: why a parameter was not identified.
        diagnostics_: the estimator's own figures (JSON-able).
    """

    params_: dict[str, float] = field(init=False, repr=False, compare=False)
    std_: dict[str, float] = field(init=False, repr=False, compare=False)
    identified_: dict[str, bool] = field(init=False, repr=False, compare=False)
    reasons_: dict[str, str] = field(init=False, repr=False, compare=False)
    diagnostics_: dict[str, Any] = field(init=False, repr=False, compare=False)

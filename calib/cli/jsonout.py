"""``--json`` output: standard JSON (NaN and infinities become null, numpy scalars plain)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def clean(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None, recursively."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def dumps(x: Any) -> str:
    """One JSON object as text (``allow_nan=False``: a NaN left over is a bug, not output)."""
    return json.dumps(clean(x), indent=2, allow_nan=False, default=str)

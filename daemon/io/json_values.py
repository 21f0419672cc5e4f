"""Plain JSON values from what the daemon holds (numpy arrays and scalars, tuples)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def plain(v: Any) -> Any:
    """``v`` with numpy arrays/scalars as lists/numbers, non-finite floats as None and dict
    keys as strings, ready for ``json.dumps(..., allow_nan=False)``."""
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return plain(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [plain(x) for x in v]
    return v

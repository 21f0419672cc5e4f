"""Array types shared by every package (``(..., 2)`` angle pairs, ``(..., 3)`` rays)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: A float64 numpy array; shapes are given in the docstrings of the functions using it.
FloatArray = NDArray[np.float64]

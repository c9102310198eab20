"""Checked point arrays shared by the geometry and evaluation code."""

from __future__ import annotations

import numpy as np


def as_points(a, what: str) -> np.ndarray:
    """``a`` as a C-contiguous (N, 3) float64 array; ValueError naming ``what`` for another shape."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must be an (N, 3) array, got shape {a.shape}")
    return a

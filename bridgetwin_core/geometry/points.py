"""Checked point arrays shared by the geometry and evaluation code."""

from __future__ import annotations

import numpy as np


def as_points(a, what: str) -> np.ndarray:
    """``a`` as a C-contiguous (N, 3) float64 array; ValueError naming ``what`` for another shape."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must be an (N, 3) array, got shape {a.shape}")
    return a


# Reductions over the points of an (N, d) array, column by column: numpy's ``a.min(axis=0)``
# on a C-ordered (N, 3) array walks it with a stride and is several times slower (on 1 M points
# ~34 ms against ~6 ms).  min / max / ptp are exact either way; the mean sums each column
# pairwise (numpy's axis=0 mean adds row by row: the last bits may differ).

def col_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=0)`` of an (N, d) array."""
    return np.array([a[:, i].min() for i in range(a.shape[1])])


def col_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=0)`` of an (N, d) array."""
    return np.array([a[:, i].max() for i in range(a.shape[1])])


def col_ptp(a: np.ndarray) -> np.ndarray:
    """``np.ptp(a, axis=0)`` of an (N, d) array."""
    return np.array([np.ptp(a[:, i]) for i in range(a.shape[1])])


def col_mean(a: np.ndarray) -> np.ndarray:
    """The mean of each column of an (N, d) array (pairwise sums)."""
    return np.array([a[:, i].mean() for i in range(a.shape[1])])

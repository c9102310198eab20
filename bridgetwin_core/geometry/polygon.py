"""Plane polygons given as rings of vertices (not closed: the last vertex is not the first)."""

from __future__ import annotations

import numpy as np


def polygon_area(ring) -> float | np.ndarray:
    """Signed shoelace area (units squared) of a ring (M, 2), positive when counter-clockwise.

    A stack of rings (..., M, 2) gives an array (...) of their areas."""
    r = np.asarray(ring, dtype=np.float64)
    x, y = r[..., 0], r[..., 1]
    if r.ndim == 2:
        return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return 0.5 * (np.sum(x * np.roll(y, -1, axis=-1), axis=-1)
                  - np.sum(y * np.roll(x, -1, axis=-1), axis=-1))


"""Small point clouds and files the input tests build (a helper module, not a test module)."""

from __future__ import annotations

import numpy as np


def box(lo, hi, n=300, seed=0) -> np.ndarray:
    """(n, 3) float64 points filling the axis-aligned box ``lo``..``hi`` (metres)."""
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))


def write_las(path, xyz, cls=None):
    """``xyz`` (N, 3) as a LAS 1.2 file at millimetre scale, with classification ``cls`` (N,)."""
    import laspy

    h = laspy.LasHeader(point_format=1, version="1.2")
    h.scales = [0.001] * 3
    h.offsets = np.floor(xyz.min(axis=0))
    las = laspy.LasData(h)
    las.x, las.y, las.z = xyz.T
    if cls is not None:
        las.classification = np.asarray(cls, dtype=np.uint8)
    las.write(path)
    return path

"""Order-free, drop-robust point subsets: what makes the fits stable under tiny input changes.

A random subset drawn by index (``rng.choice(n, m)``) is a different subset after the points are
permuted or one of them is dropped, so the fit jumps.  Here every point gets a pseudo-random key
from its own coordinates (quantised to QUANTUM metres, mixed by a 64-bit hash); a subset is the
points with the smallest keys.  Permuting the points changes nothing; dropping a point removes
only that point from the subset; moving points by far less than QUANTUM changes almost no key.
"""

from __future__ import annotations

import numpy as np

#: Coordinates are quantised to this (m) before hashing: far below scanner noise, far above the
#: float rounding of coordinate transforms.
QUANTUM = 1e-4

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, vectorised over uint64."""
    x = x ^ (x >> np.uint64(30))
    x = x * _M2
    x = x ^ (x >> np.uint64(27))
    x = x * _M3
    return x ^ (x >> np.uint64(31))


def point_keys(points: np.ndarray, salt: int = 0) -> np.ndarray:
    """(N,) uint64 pseudo-random key of every point of ``points`` (N, D), a function of the
    point's quantised coordinates and ``salt`` only."""
    q = np.floor(np.asarray(points, dtype=np.float64) / QUANTUM).astype(np.int64).view(np.uint64)
    with np.errstate(over="ignore"):
        h = _mix(np.full(len(q), np.uint64(int(salt) % 2**64), dtype=np.uint64) + _M2)
        for j in range(q.shape[1]):
            h = _mix(h ^ (q[:, j] + _M1))
    return h


def stable_order(points: np.ndarray, salt: int = 0) -> np.ndarray:
    """Indices that sort ``points`` by key: the same order whatever order the points came in."""
    return np.argsort(point_keys(points, salt), kind="stable")


def stable_sample(points: np.ndarray, m: int, salt: int = 0) -> np.ndarray:
    """Indices of the ``m`` points with the smallest keys (all of them when ``m >= N``), in key
    order: an order-free subset of about ``m`` points that loses only the points dropped from the
    input."""
    n = len(points)
    keys = point_keys(points, salt)
    if m >= n:
        return np.argsort(keys, kind="stable")
    part = np.argpartition(keys, m - 1)[:m]
    return part[np.argsort(keys[part], kind="stable")]


def plateau_argmin(candidates: np.ndarray, values: np.ndarray, tol: float) -> float:
    """The candidate minimising ``values``, robustly: the mean of every candidate within ``tol``
    of the least value.  A grid search's plain argmin jumps between far-apart candidates of a
    flat minimum when the data change by a hair; the middle of the near-optimal set moves by
    at most one grid step when one candidate enters or leaves it."""
    values = np.asarray(values, dtype=np.float64)
    near = values <= values.min() + tol
    return float(np.mean(np.asarray(candidates, dtype=np.float64)[near]))

"""Points against line segments: the nearest segment of each point, and the vertices of a ring
that come close to its other edges.

Both are loops over points x segments that the fitters run thousands of times per bridge on small
arrays (a hull's outline, a girder's catalogue section, a deck section's ring), where whole-array
numpy spends its time on a dozen temporaries per call.  With numba (``geometry/_jit.py``, compiled
once and cached on disk) each call is one pass; without it (the Blender extension, or
``BRIDGETWIN_NO_JIT=1``) the numpy versions run, on cache-sized chunks.  Both give the same bits:
the loops do the same operations in the same order.
"""

from __future__ import annotations

import importlib.util
import os
import warnings

import numpy as np

__all__ = ["nearest_on_segments", "close_vertex_edges", "compiled", "jit_requested"]

def jit_requested() -> bool:
    """Whether compiled loops should be used: numba is installed and ``BRIDGETWIN_NO_JIT`` is not
    set.  The one reading of that switch, for these loops and the evaluation's."""
    return (os.environ.get("BRIDGETWIN_NO_JIT", "") in ("", "0")
            and importlib.util.find_spec("numba") is not None)


#: Whether the compiled loops are used (:func:`jit_requested`; off after numba fails to load).
ENABLED = jit_requested()
#: Elements (points x segments) per chunk of the numpy version: its (n, m) temporaries stay in
#: the CPU cache (4x faster than chunks of 2 M elements).
NUMPY_CHUNK = 65536

_kernels = None


def compiled() -> bool:
    """True when the compiled loops are in use (the first call imports numba; a numba that cannot
    load leaves the numpy loops in use, with a warning)."""
    global ENABLED, _kernels
    if ENABLED and _kernels is None:
        try:
            from . import _jit
            _kernels = _jit
        except Exception as exc:                                 # pragma: no cover
            ENABLED = False
            warnings.warn(f"numba cannot be loaded ({exc}); using the numpy loops", stacklevel=2)
    return ENABLED


def nearest_on_segments(points: np.ndarray, ax: np.ndarray, ay: np.ndarray, ex: np.ndarray,
                        ey: np.ndarray, scale: np.ndarray, *, divide: bool
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every point (N, 2): the squared distance to its nearest segment A + t E, t in [0, 1]
    (segments (M,) each: start ``ax, ay``, vector ``ex, ey``), that segment's index (the first
    of equals) and t.  ``t = (P - A) . E / scale`` with ``divide``, else ``* scale`` (a caller
    passes the squared lengths or their inverses, whichever its figures were made with)."""
    pts = np.asarray(points, dtype=np.float64)
    args = [np.ascontiguousarray(v, dtype=np.float64) for v in (ax, ay, ex, ey, scale)]
    n = len(pts)
    if n and len(args[0]) and compiled():
        best_d, best_i, best_t = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
        _kernels.nearest_on_segments(np.ascontiguousarray(pts[:, :2]), *args, bool(divide),
                                     best_d, best_i, best_t)
        return best_d, best_i, best_t
    return _nearest_numpy(pts, *args, divide)


def _nearest_numpy(pts, ax, ay, ex, ey, scale, divide):
    n, m = len(pts), len(ax)
    best_d = np.full(n, np.inf)
    best_i = np.zeros(n, dtype=np.int64)
    best_t = np.zeros(n)
    if m == 0:
        return best_d, best_i, best_t
    chunk = max(1, NUMPY_CHUNK // m)
    for s in range(0, n, chunk):
        P = pts[s:s + chunk]
        rx = P[:, 0:1] - ax                       # (n, m) per coordinate: no 3D temporaries
        ry = P[:, 1:2] - ay
        t = rx * ex
        t += ry * ey
        if divide:
            t /= scale
        else:
            t *= scale
        np.clip(t, 0.0, 1.0, out=t)
        rx -= t * ex
        ry -= t * ey
        d = rx * rx
        d += ry * ry
        i = np.argmin(d, axis=1)
        r = np.arange(len(P))
        best_d[s:s + chunk] = d[r, i]
        best_i[s:s + chunk] = i
        best_t[s:s + chunk] = t[r, i]
    return best_d, best_i, best_t


def close_vertex_edges(p: np.ndarray, radius: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist, q): every vertex i of ring ``p`` (M, 2) closer than ``radius`` to an edge j
    (p[j], p[j+1]) that does not end at it, the distance and the nearest point (K, 2) on the edge;
    sorted by i, then j."""
    p = np.ascontiguousarray(p, dtype=np.float64)
    if len(p) >= 3 and compiled():
        return _close_compiled(p, float(radius))
    return _close_numpy(p, float(radius))


def _close_compiled(p: np.ndarray, radius: float):
    """:func:`close_vertex_edges` by the compiled loop, into arrays of a first guess of room (a
    second call when more pairs are close)."""
    box = np.empty((4, len(p)))
    room = 4 * len(p)
    while True:
        ij, dq = np.empty((room, 2), dtype=np.int64), np.empty((room, 3))
        k = _kernels.close_vertex_edges(p, radius, box, ij, dq)
        if k <= room:
            return ij[:k, 0], ij[:k, 1], dq[:k, 0], dq[:k, 1:]
        room = k


def _close_numpy(p: np.ndarray, radius: float):
    """:func:`close_vertex_edges` in numpy: the candidates are the vertices inside an edge's
    bounding box grown by twice the radius (a sweep over the vertices sorted by x, a test on y)."""
    m = len(p)
    if m < 3:
        z = np.zeros(0, dtype=np.int64)
        return z, z, np.zeros(0), np.zeros((0, 2))
    a, b = p, np.roll(p, -1, axis=0)
    ab = b - a
    pad = 2.0 * radius
    order = np.argsort(p[:, 0], kind="stable")
    xs = p[order, 0]
    lo = np.searchsorted(xs, np.minimum(a[:, 0], b[:, 0]) - pad, side="left")
    hi = np.searchsorted(xs, np.maximum(a[:, 0], b[:, 0]) + pad, side="right")
    count = hi - lo
    j = np.repeat(np.arange(m), count)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    i = order[start + np.arange(len(j))]
    y = p[i, 1]
    keep = (y >= np.minimum(a[j, 1], b[j, 1]) - pad) & (y <= np.maximum(a[j, 1], b[j, 1]) + pad) & \
        (j != i) & (j != (i - 1) % m)
    i, j = i[keep], j[keep]
    t = np.einsum("ik,ik->i", p[i] - a[j], ab[j]) / np.maximum((ab * ab).sum(1), 1e-30)[j]
    q = a[j] + np.clip(t, 0, 1)[:, None] * ab[j]
    dist = np.linalg.norm(p[i] - q, axis=1)
    close = dist < radius
    i, j, dist, q = i[close], j[close], dist[close], q[close]
    o = np.lexsort((j, i))
    return i[o], j[o], dist[o], q[o]

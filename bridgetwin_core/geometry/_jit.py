"""The numba kernels behind :mod:`.segments` (imported only when first needed: numba takes ~0.6 CPU
s to import).  Each loop does the numpy version's operations in the same order, so both give the
same bits (no fastmath: no fused multiply-adds)."""

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def nearest_on_segments(px, py, ax, ay, ex, ey, scale, divide):
    """Per point (px, py): the squared distance to the nearest segment A + t E (first of equals),
    its index and t in [0, 1]; t = (r . E) / scale or (r . E) * scale (``divide``)."""
    n, m = len(px), len(ax)
    best_d = np.empty(n)
    best_i = np.zeros(n, dtype=np.int64)
    best_t = np.zeros(n)
    for k in range(n):
        bd, bi, bt = np.inf, 0, 0.0
        for j in range(m):
            rx = px[k] - ax[j]
            ry = py[k] - ay[j]
            t = rx * ex[j] + ry * ey[j]
            t = t / scale[j] if divide else t * scale[j]
            t = min(max(t, 0.0), 1.0)
            rx = rx - t * ex[j]
            ry = ry - t * ey[j]
            d = rx * rx + ry * ry
            if d < bd or (j == 0):
                bd, bi, bt = d, j, t
        best_d[k] = bd
        best_i[k] = bi
        best_t[k] = bt
    return best_d, best_i, best_t


@njit(cache=True, error_model="numpy")
def close_vertex_edges(p, radius):
    """Every (vertex i, edge j) of ring ``p`` (M, 2) with j not at i and the distance below
    ``radius``: (i, j, dist, q (K, 2)), edge by edge.  A vertex outside the edge's bounding box
    grown by ``radius`` is skipped unmeasured (it cannot be that close)."""
    m = len(p)
    cap = 16
    oi = np.empty(cap, dtype=np.int64)
    oj = np.empty(cap, dtype=np.int64)
    od = np.empty(cap)
    oq = np.empty((cap, 2))
    cnt = 0
    for j in range(m):
        j1 = j + 1 if j + 1 < m else 0
        abx = p[j1, 0] - p[j, 0]
        aby = p[j1, 1] - p[j, 1]
        l2 = max(abx * abx + aby * aby, 1e-30)
        x0, x1 = min(p[j, 0], p[j1, 0]) - radius, max(p[j, 0], p[j1, 0]) + radius
        y0, y1 = min(p[j, 1], p[j1, 1]) - radius, max(p[j, 1], p[j1, 1]) + radius
        for i in range(m):
            if i == j or i == j1:
                continue
            if p[i, 0] < x0 or p[i, 0] > x1 or p[i, 1] < y0 or p[i, 1] > y1:
                continue
            t = ((p[i, 0] - p[j, 0]) * abx + (p[i, 1] - p[j, 1]) * aby) / l2
            t = min(max(t, 0.0), 1.0)
            qx = p[j, 0] + t * abx
            qy = p[j, 1] + t * aby
            dx = p[i, 0] - qx
            dy = p[i, 1] - qy
            d = math.sqrt(dx * dx + dy * dy)
            if not d < radius:
                continue
            if cnt == cap:
                cap *= 2
                oi2 = np.empty(cap, dtype=np.int64)
                oj2 = np.empty(cap, dtype=np.int64)
                od2 = np.empty(cap)
                oq2 = np.empty((cap, 2))
                oi2[:cnt] = oi[:cnt]
                oj2[:cnt] = oj[:cnt]
                od2[:cnt] = od[:cnt]
                oq2[:cnt] = oq[:cnt]
                oi, oj, od, oq = oi2, oj2, od2, oq2
            oi[cnt] = i
            oj[cnt] = j
            od[cnt] = d
            oq[cnt, 0] = qx
            oq[cnt, 1] = qy
            cnt += 1
    return oi[:cnt], oj[:cnt], od[:cnt], oq[:cnt]

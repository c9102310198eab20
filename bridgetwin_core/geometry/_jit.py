"""The numba kernels behind :mod:`.segments` (imported only when first needed: numba takes ~0.6 CPU
s to import).  Each loop does the numpy version's operations in the same order, so both give the
same bits (no fastmath: no fused multiply-adds).

Written for a short first compile (numba compiles them once per install, ~1 s each, then loads them
from the on-disk cache): scalar loops over arrays the caller allocates, no array growth by slice
assignment (that alone took numba ~10 s of type inference), no builtin min/max, no tuples out."""

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def nearest_on_segments(px, py, ax, ay, ex, ey, scale, divide, best_d, best_i, best_t):
    """Per point (px, py): the squared distance to the nearest segment A + t E (first of equals),
    its index and t in [0, 1], into ``best_d, best_i, best_t``; t = (r . E) / scale or
    (r . E) * scale (``divide``)."""
    n, m = px.shape[0], ax.shape[0]
    for k in range(n):
        bd = np.inf
        bi = 0
        bt = 0.0
        for j in range(m):
            rx = px[k] - ax[j]
            ry = py[k] - ay[j]
            t = rx * ex[j] + ry * ey[j]
            if divide:
                t = t / scale[j]
            else:
                t = t * scale[j]
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)      # np.clip, NaN kept
            rx = rx - t * ex[j]
            ry = ry - t * ey[j]
            d = rx * rx + ry * ry
            if d < bd or j == 0:
                bd = d
                bi = j
                bt = t
        best_d[k] = bd
        best_i[k] = bi
        best_t[k] = bt


@njit(cache=True, error_model="numpy")
def close_vertex_edges(p, radius, oi, oj, od, oq):
    """Every (vertex i, edge j) of ring ``p`` (M, 2) with j not at i and the distance below
    ``radius``, vertex by vertex and edge by edge (the (i, j) order the callers want: no sort),
    written into ``oi, oj, od, oq`` (K, 2) when they have room; returns K.  A vertex outside the
    edge's bounding box grown by ``radius`` is skipped unmeasured (it cannot be that close).  The
    caller calls twice: to count (zero-length outputs), then to fill."""
    m = p.shape[0]
    room = oi.shape[0]
    cnt = 0
    for i in range(m):
        xi = p[i, 0]
        yi = p[i, 1]
        for j in range(m):
            j1 = j + 1 if j + 1 < m else 0
            if i == j or i == j1:
                continue
            x0 = p[j, 0]
            y0 = p[j, 1]
            x1 = p[j1, 0]
            y1 = p[j1, 1]
            if x0 < x1:
                if xi < x0 - radius or xi > x1 + radius:
                    continue
            elif xi < x1 - radius or xi > x0 + radius:
                continue
            if y0 < y1:
                if yi < y0 - radius or yi > y1 + radius:
                    continue
            elif yi < y1 - radius or yi > y0 + radius:
                continue
            abx = x1 - x0
            aby = y1 - y0
            l2 = abx * abx + aby * aby
            if l2 < 1e-30:                                   # max(l2, 1e-30)
                l2 = 1e-30
            t = ((xi - x0) * abx + (yi - y0) * aby) / l2
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx = x0 + t * abx
            qy = y0 + t * aby
            dx = xi - qx
            dy = yi - qy
            d = math.sqrt(dx * dx + dy * dy)
            if not d < radius:
                continue
            if cnt < room:
                oi[cnt] = i
                oj[cnt] = j
                od[cnt] = d
                oq[cnt, 0] = qx
                oq[cnt, 1] = qy
            cnt += 1
    return cnt

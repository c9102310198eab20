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
def nearest_on_segments(p, ax, ay, ex, ey, scale, divide, best_d, best_i, best_t):
    """Per point of ``p`` (N, 2): the squared distance to the nearest segment A + t E (first of equals),
    its index and t in [0, 1], into ``best_d, best_i, best_t``; t = (r . E) / scale or
    (r . E) * scale (``divide``)."""
    n, m = p.shape[0], ax.shape[0]
    for k in range(n):
        px = p[k, 0]
        py = p[k, 1]
        bd = np.inf
        bi = 0
        bt = 0.0
        for j in range(m):
            rx = px - ax[j]
            ry = py - ay[j]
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
def close_vertex_edges(p, radius, box, ij, dq):
    """Every (vertex i, edge j) of ring ``p`` (M, 2) with j not at i and the distance below
    ``radius``, vertex by vertex and edge by edge (the (i, j) order the callers want: no sort),
    written as far as there is room into ``ij`` (K, 2) and ``dq`` (K, 3: the distance and the
    nearest point); returns K (the caller calls again with more room when K is larger).  ``box``
    (4, M) is scratch for each edge's bounding box grown by the radius: a vertex outside it is
    skipped unmeasured (it cannot be that close)."""
    m = p.shape[0]
    for j in range(m):
        j1 = j + 1 if j + 1 < m else 0
        a = p[j, 0]
        b = p[j1, 0]
        box[0, j] = (a if a < b else b) - radius
        box[1, j] = (b if a < b else a) + radius
        a = p[j, 1]
        b = p[j1, 1]
        box[2, j] = (a if a < b else b) - radius
        box[3, j] = (b if a < b else a) + radius
    room = ij.shape[0]
    cnt = 0
    for i in range(m):
        xi = p[i, 0]
        yi = p[i, 1]
        for j in range(m):
            if xi < box[0, j] or xi > box[1, j] or yi < box[2, j] or yi > box[3, j]:
                continue
            j1 = j + 1 if j + 1 < m else 0
            if i == j or i == j1:
                continue
            abx = p[j1, 0] - p[j, 0]
            aby = p[j1, 1] - p[j, 1]
            l2 = abx * abx + aby * aby
            if l2 < 1e-30:                                   # max(l2, 1e-30)
                l2 = 1e-30
            t = ((xi - p[j, 0]) * abx + (yi - p[j, 1]) * aby) / l2
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx = p[j, 0] + t * abx
            qy = p[j, 1] + t * aby
            dx = xi - qx
            dy = yi - qy
            d = math.sqrt(dx * dx + dy * dy)
            if not d < radius:
                continue
            if cnt < room:
                ij[cnt, 0] = i
                ij[cnt, 1] = j
                dq[cnt, 0] = d
                dq[cnt, 1] = qx
                dq[cnt, 2] = qy
            cnt += 1
    return cnt

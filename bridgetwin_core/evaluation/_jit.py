"""The numba kernels behind :mod:`.compiled` (imported only when first needed: numba takes
~0.4 s to import, which the commands that never measure C2C should not pay).

All use numpy's error model: a division by zero in a degenerate neighbourhood gives inf or NaN
(and then no model), as in the numpy loops, instead of raising."""

import math

import numpy as np
from numba import njit, prange

#: Centres per block of the parallel fit (each thread takes whole blocks).
FIT_BLOCK = 1024


@njit(cache=True, error_model="numpy")
def voxel_order(points, cells):
    n = len(points)
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(n):
        for c in range(3):
            lo[c] = min(lo[c], points[i, c])
            hi[c] = max(hi[c], points[i, c])
    size = max(max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / cells, 1e-9)
    side = cells + 1
    key = np.empty(n, dtype=np.int64)
    count = np.zeros(side ** 3 + 1, dtype=np.int64)
    for i in range(n):
        k = 0
        for c in range(3):
            f = (points[i, c] - lo[c]) / size
            j = int(f) if f < cells else cells          # (not NaN: f >= 0 holds)
            k = k * side + (j if f >= 0 else 0)
        key[i] = k
        count[k + 1] += 1
    for j in range(side ** 3):
        count[j + 1] += count[j]
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        k = key[i]
        out[count[k]] = i
        count[k] += 1
    return out

@njit(cache=True, error_model="numpy", inline="always")
def _smallest_eigenvector(cxx, cyy, czz, cxy, cxz, cyz, out):
    # the closed form of quadric._smallest_eigenvector, one matrix at a time
    q = (cxx + cyy + czz) / 3.0
    p1 = cxy * cxy + cxz * cxz + cyz * cyz
    p2 = (cxx - q) ** 2 + (cyy - q) ** 2 + (czz - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    if not p > 0.0:
        out[0] = out[1] = out[2] = np.nan
        return
    bxx, byy, bzz = (cxx - q) / p, (cyy - q) / p, (czz - q) / p
    bxy, bxz, byz = cxy / p, cxz / p, cyz / p
    det = bxx * (byy * bzz - byz * byz) - bxy * (bxy * bzz - byz * bxz) \
        + bxz * (bxy * byz - byy * bxz)
    phi = math.acos(min(max(det / 2.0, -1.0), 1.0)) / 3.0
    lam = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    r = ((cxx - lam, cxy, cxz), (cxy, cyy - lam, cyz), (cxz, cyz, czz - lam))
    best = -1.0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        x0, y0, z0 = r[a]
        x1, y1, z1 = r[b]
        vx, vy, vz = y0 * z1 - z0 * y1, z0 * x1 - x0 * z1, x0 * y1 - y0 * x1
        nn = vx * vx + vy * vy + vz * vz
        if nn > best:
            best = nn
            out[0], out[1], out[2] = vx, vy, vz
    s = math.sqrt(best)
    out[0] /= s
    out[1] /= s
    out[2] /= s

@njit(cache=True, error_model="numpy", inline="always")
def _residual(A, x, b, out):
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += A[r, c] * x[c]
        out[r] = acc - b[r]

@njit(cache=True, error_model="numpy")
def _fit_one(i, ref, ref32, single, dist, nbr, xs, nrm, A, b, x, gr, hd, Ah, zero,
             g, axis, coef, valid):
    # row i of a kNN table: its finite entries, nearest first
    K = nbr.shape[1]
    cnt = 0
    while cnt < K and math.isfinite(dist[i, cnt]):
        cnt += 1
    _fit_points(i, nbr[i], cnt, dist[i, max(cnt - 1, 0)] > 0.0, ref, ref32, single, xs, nrm, A,
                b, x, gr, hd, Ah, zero, g, axis, coef, valid)


@njit(cache=True, error_model="numpy", inline="always")
def _centre(i, idx, cnt, ref, ref32, single, xs, g):
    # gravity centre of ref[idx[:cnt]] into g[i], the centred points into xs[:cnt];
    # returns the scatter sums (xx, yy, zz, xy, xz, yz)
    gx = gy = gz = 0.0
    for j in range(cnt):
        t = idx[j]
        gx += ref[t, 0]
        gy += ref[t, 1]
        gz += ref[t, 2]
    c = float(max(cnt, 1))
    gx, gy, gz = gx / c, gy / c, gz / c
    g[i, 0], g[i, 1], g[i, 2] = gx, gy, gz
    gx32, gy32, gz32 = np.float32(gx), np.float32(gy), np.float32(gz)
    cxx = cyy = czz = cxy = cxz = cyz = 0.0
    for j in range(cnt):
        t = idx[j]
        if single:                       # CloudCompare: single-precision centring
            px = np.float64(ref32[t, 0] - gx32)
            py = np.float64(ref32[t, 1] - gy32)
            pz = np.float64(ref32[t, 2] - gz32)
        else:
            px, py, pz = ref[t, 0] - gx, ref[t, 1] - gy, ref[t, 2] - gz
        xs[j, 0], xs[j, 1], xs[j, 2] = px, py, pz
        cxx += px * px
        cyy += py * py
        czz += pz * pz
        cxy += px * py
        cxz += px * pz
        cyz += py * pz
    return cxx, cyy, czz, cxy, cxz, cyz


@njit(cache=True, error_model="numpy", inline="always")
def _height_axis(nrm):
    # the global axis with the largest component of the plane normal nrm
    nx, ny, nz = nrm[0] ** 2, nrm[1] ** 2, nrm[2] ** 2
    if nx > ny:
        return 0 if nx > nz else 2
    return 1 if ny > nz else 2


@njit(cache=True, error_model="numpy", inline="always")
def _normal_equations(xs, cnt, iu, iv, ax, single, A, b):
    # the 6x6 normal equations A x = b of h = x0 + x1 u + x2 v + x3 uu + x4 uv + x5 vv over
    # xs[:cnt]; returns the largest squared centred coordinate
    su = sv = suu = suv = svv = suuu = suuv = suvv = svvv = 0.0
    s40 = s31 = s22 = s13 = s04 = sh = shu = shv = shuu = shuv = shvv = lmax2 = 0.0
    for j in range(cnt):
        u, v, h = xs[j, iu], xs[j, iv], xs[j, ax]
        uu, uv, vv = u * u, u * v, v * v
        if single:                       # CloudCompare's single-precision design matrix
            uu, uv, vv = np.float64(np.float32(uu)), np.float64(np.float32(uv)), \
                np.float64(np.float32(vv))
        su += u
        sv += v
        suu += uu
        suv += uv
        svv += vv
        suuu += uu * u
        suuv += uu * v
        suvv += u * vv
        svvv += vv * v
        s40 += uu * uu
        s31 += uu * uv
        s22 += uu * vv
        s13 += uv * vv
        s04 += vv * vv
        sh += h
        shu += h * u
        shv += h * v
        shuu += h * uu
        shuv += h * uv
        shvv += h * vv
        lmax2 = max(lmax2, uu, vv, h * h)
    A[0, 0] = cnt
    A[1, 0], A[1, 1] = su, suu
    A[2, 0], A[2, 1], A[2, 2] = sv, suv, svv
    A[3, 0], A[3, 1], A[3, 2], A[3, 3] = suu, suuu, suuv, s40
    A[4, 0], A[4, 1], A[4, 2], A[4, 3], A[4, 4] = suv, suuv, suvv, s31, s22
    A[5, 0], A[5, 1], A[5, 2], A[5, 3], A[5, 4], A[5, 5] = svv, suvv, svvv, s22, s13, s04
    for r in range(6):
        for q in range(r):
            A[q, r] = A[r, q]
    b[0], b[1], b[2], b[3], b[4], b[5] = sh, shu, shv, shuu, shuv, shvv
    return lmax2


@njit(cache=True, error_model="numpy", inline="always")
def _solve_cg6(A, b, x, nu, nv, nh, thr, gr, hd, Ah, zero):
    # CloudCompare's conjugate gradient from the LS plane (normal components nu, nv along the
    # base axes, nh along the height), stopped at thr (see quadric._solve_cg6); x: the solution
    for r in range(6):
        x[r] = 0.0
    x[1] = -nu / nh if nh != 0.0 else np.nan
    x[2] = -nv / nh if nh != 0.0 else np.nan
    if x[1] == 0.0 and x[2] == 0.0:
        x[0] = 1.0
    _residual(A, x, b, gr)
    for r in range(6):
        hd[r] = gr[r]
    for _ in range(1500):
        _residual(A, hd, zero, Ah)
        d = e = f = 0.0
        for r in range(6):
            d += hd[r] * gr[r]
            e += hd[r] * Ah[r]
            f += gr[r] * gr[r]
        step = d / e
        for r in range(6):
            x[r] -= hd[r] * step
        _residual(A, x, b, gr)
        e = 0.0
        for r in range(6):
            e += gr[r] * gr[r]
        beta = e / f
        for r in range(6):
            hd[r] = gr[r] + hd[r] * beta
        if not (e / 6.0 >= thr and math.isfinite(e)):
            break


@njit(cache=True, error_model="numpy")
def _fit_points(i, idx, cnt, spread, ref, ref32, single, xs, nrm, A, b, x, gr, hd, Ah, zero,
                g, axis, coef, valid):
    # CloudCompare's quadric of the points ref[idx[:cnt]] into row i of g, axis, coef, valid;
    # spread: the neighbourhood is not all copies of one point (xs holds at least cnt rows)
    cxx, cyy, czz, cxy, cxz, cyz = _centre(i, idx, cnt, ref, ref32, single, xs, g)
    _smallest_eigenvector(cxx, cyy, czz, cxy, cxz, cyz, nrm)
    ax = _height_axis(nrm)
    axis[i] = ax
    iu = (1, 2, 0)[ax]
    iv = (2, 0, 1)[ax]
    lmax2 = _normal_equations(xs, cnt, iu, iv, ax, single, A, b)
    # stopped at 1e-8 of the largest squared centred coordinate
    _solve_cg6(A, b, x, nrm[iu], nrm[iv], nrm[ax], lmax2 * 1e-8, gr, hd, Ah, zero)
    ok = math.isfinite(nrm[0]) and cnt >= 6 and spread
    for r in range(6):
        coef[i, r] = x[r]
        ok = ok and math.isfinite(x[r])
    valid[i] = ok

@njit(cache=True, error_model="numpy", parallel=True)
def fit_all(ref, ref32, single, dist, nbr, g, axis, coef, valid):
    m, K = nbr.shape
    blocks = (m + FIT_BLOCK - 1) // FIT_BLOCK
    for blk in prange(blocks):
        xs = np.empty((K, 3))
        nrm = np.empty(3)
        A = np.empty((6, 6))
        b = np.empty(6)
        x = np.empty(6)
        gr = np.empty(6)
        hd = np.empty(6)
        Ah = np.empty(6)
        zero = np.zeros(6)
        for i in range(blk * FIT_BLOCK, min(m, (blk + 1) * FIT_BLOCK)):
            _fit_one(i, ref, ref32, single, dist, nbr, xs, nrm, A, b, x, gr, hd, Ah, zero,
                     g, axis, coef, valid)

@njit(cache=True, error_model="numpy")
def grid_order(points, lo, cell, dims):
    # counting sort of the points by cell, x-major: (order, starts), cell k's points are
    # order[starts[k]:starts[k + 1]]
    n = len(points)
    nx, ny, nz = dims[0], dims[1], dims[2]
    key = np.empty(n, dtype=np.int64)
    starts = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for i in range(n):
        ix = min(max(int((points[i, 0] - lo[0]) / cell), 0), nx - 1)
        iy = min(max(int((points[i, 1] - lo[1]) / cell), 0), ny - 1)
        iz = min(max(int((points[i, 2] - lo[2]) / cell), 0), nz - 1)
        k = (ix * ny + iy) * nz + iz
        key[i] = k
        starts[k + 1] += 1
    for k in range(nx * ny * nz):
        starts[k + 1] += starts[k]
    fill = starts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[key[i]]] = i
        fill[key[i]] += 1
    return order, starts


@njit(cache=True, error_model="numpy", inline="always")
def _cell_range(q, radius, lo, cell, n):
    # the cells along one axis that a sphere of radius around q reaches
    a = int(math.floor((q - radius - lo) / cell))
    b = int(math.floor((q + radius - lo) / cell))
    return max(a, 0), min(b, n - 1)


@njit(cache=True, error_model="numpy", inline="always")
def _gap(q, lo, cell, i):
    # distance from q to the slab of cell i along one axis (0 inside)
    a = lo + i * cell
    return max(a - q, 0.0, q - a - cell)


@njit(cache=True, error_model="numpy")
def _sphere(c, pts, starts, lo, dims, cell, radius, idx):
    # every point within radius of pts[c] (inclusive) into idx, growing it when full: returns
    # (idx, count, whether any of them lies apart from pts[c])
    nx, ny, nz = dims[0], dims[1], dims[2]
    qx, qy, qz = pts[c, 0], pts[c, 1], pts[c, 2]
    r2 = radius * radius
    x0, x1 = _cell_range(qx, radius, lo[0], cell, nx)
    y0, y1 = _cell_range(qy, radius, lo[1], cell, ny)
    z0, z1 = _cell_range(qz, radius, lo[2], cell, nz)
    n = 0
    apart = False
    for ix in range(x0, x1 + 1):
        gx = _gap(qx, lo[0], cell, ix)
        for iy in range(y0, y1 + 1):
            gy = _gap(qy, lo[1], cell, iy)
            if gx * gx + gy * gy > r2:
                continue
            base = (ix * ny + iy) * nz
            for t in range(starts[base + z0], starts[base + z1 + 1]):
                ex, ey, ez = pts[t, 0] - qx, pts[t, 1] - qy, pts[t, 2] - qz
                d2 = ex * ex + ey * ey + ez * ez
                if d2 <= r2:
                    if n == len(idx):
                        grown = np.empty(2 * n, dtype=idx.dtype)
                        grown[:n] = idx
                        idx = grown
                    idx[n] = t
                    n += 1
                    apart = apart or d2 > 0.0
    return idx, n, apart


@njit(cache=True, error_model="numpy", parallel=True)
def sphere_fit_all(pts, pts32, single, starts, lo, dims, cell, centres, radius,
                   g, axis, coef, valid):
    # CloudCompare's quadric of every point within radius of each centre (indices into the
    # grid-ordered pts), no cap: rows of g, axis, coef, valid as in fit_all
    m = len(centres)
    blocks = (m + FIT_BLOCK - 1) // FIT_BLOCK
    for blk in prange(blocks):
        idx = np.empty(256, dtype=np.int64)
        xs = np.empty((256, 3))
        nrm = np.empty(3)
        A = np.empty((6, 6))
        b = np.empty(6)
        x = np.empty(6)
        gr = np.empty(6)
        hd = np.empty(6)
        Ah = np.empty(6)
        zero = np.zeros(6)
        for i in range(blk * FIT_BLOCK, min(m, (blk + 1) * FIT_BLOCK)):
            idx, n, apart = _sphere(centres[i], pts, starts, lo, dims, cell, radius, idx)
            if len(xs) < n:
                xs = np.empty((len(idx), 3))
            _fit_points(i, idx, n, apart, pts, pts32, single, xs, nrm, A, b, x, gr, hd, Ah,
                        zero, g, axis, coef, valid)


@njit(cache=True, error_model="numpy", parallel=True)
def height_all(query, model, g, axis, coef, valid, out):
    for i in prange(len(query)):
        j = model[i]
        if not valid[j]:
            continue
        ax = axis[j]
        h = query[i, ax] - g[j, ax]
        u = query[i, (1, 2, 0)[ax]] - g[j, (1, 2, 0)[ax]]
        v = query[i, (2, 0, 1)[ax]] - g[j, (2, 0, 1)[ax]]
        z = coef[j, 0] + coef[j, 1] * u + coef[j, 2] * v + coef[j, 3] * u * u \
            + coef[j, 4] * u * v + coef[j, 5] * v * v
        dm = abs(h - z)
        if dm < out[i]:
            out[i] = dm

"""Point distances: nearest neighbour, CloudCompare's local quadric model, exact point-to-mesh.

Three ways to measure how far a point is from a surface that is known only through samples or
through triangles:

* :func:`nn_distance` -- distance to the nearest point of a reference cloud (CloudCompare's plain
  C2C).  It overestimates the distance to the surface by up to about half the sampling spacing.
* :func:`quadric_distance` -- CloudCompare's C2C with a local model (``-MODEL HF``, CCCoreLib
  ``LocalModel``/``Neighbourhood``), the figure the paper reports (Lu & Brilakis, Eq. 10-11).
* :func:`point_to_mesh_distance` -- the exact Euclidean distance to a triangle mesh, the physically
  meaningful figure when the surface is known as triangles (a model or a ground-truth mesh).

All take and return float64 metres; all are vectorised numpy/scipy (no per-point Python loops).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial import cKDTree

from ..progress import report

#: Points per batch in the vectorised steps (bounds the temporary memory to a few hundred MB).
CHUNK = 16384

#: Default cap on the neighbours of a spherical neighbourhood (see :func:`quadric_distance`).
MAX_NEIGHBOURS = 32

#: Fewest neighbours CloudCompare fits a quadric to (CC_LOCAL_MODEL_MIN_SIZE[QUADRIC]).
QUADRIC_MIN_POINTS = 6



def _thread_count(workers: int) -> int:
    """Threads for ``workers`` in scipy's convention (-1: every CPU this process may use)."""
    if workers is None or workers < 0:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:                               # pragma: no cover (not Linux)
            return max(1, os.cpu_count() or 1)
    return max(1, int(workers))


def build_tree(points: np.ndarray) -> cKDTree:
    """A cKDTree built the fast way (unbalanced, not compacted: ~3x faster to build, same queries)."""
    return cKDTree(np.asarray(points, dtype=np.float64).reshape(-1, 3),
                   balanced_tree=False, compact_nodes=False)


def _as_points(a, what: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must be an (N, 3) array, got shape {a.shape}")
    return a


def spatial_order(points: np.ndarray, cells: int = 64) -> np.ndarray:
    """A permutation that visits ``points`` voxel by voxel.

    Tree queries in this order are 2-3x faster than in scan order or random order (the tree nodes
    a query touches stay in the cache).
    """
    lo = points.min(axis=0)
    size = max(float((points.max(axis=0) - lo).max()) / cells, 1e-9)
    c = np.minimum(np.floor((points - lo) / size).astype(np.int64), cells)
    n = cells + 1
    return np.argsort((c[:, 0] * n + c[:, 1]) * n + c[:, 2], kind="stable")


def _query_sorted(tree: cKDTree, points: np.ndarray, workers: int):
    """tree.query(points, k=1) computed in spatial order, returned in the input order."""
    order = spatial_order(points) if len(points) > 50000 else None
    if order is None:
        return tree.query(points, k=1, workers=workers)
    d = np.empty(len(points))
    i = np.empty(len(points), dtype=np.int64)
    d[order], i[order] = tree.query(points[order], k=1, workers=workers)
    return d, i


def nn_distance(query, ref, *, tree: cKDTree | None = None, return_index: bool = False,
                workers: int = -1):
    """Distance from every ``query`` point to its nearest ``ref`` point (plain C2C).

    ``tree`` may be a prebuilt :func:`build_tree` of ``ref``.  With ``return_index`` also returns
    the index of the nearest reference point.
    """
    query = _as_points(query, "query")
    if tree is None:
        tree = build_tree(_as_points(ref, "ref"))
    d, i = _query_sorted(tree, query, workers)
    return (d, i) if return_index else d


def _select_uvh(x0, x1, x2, axis):
    """(u, v, h) per CC's axis choice: height along ``axis`` (0, 1, 2), base plane the other two."""
    a0 = axis == 0
    a1 = axis == 1
    u = np.where(a0, x1, np.where(a1, x2, x0))
    v = np.where(a0, x2, np.where(a1, x0, x1))
    h = np.where(a0, x0, np.where(a1, x1, x2))
    return u, v, h


def _smallest_eigenvector(cxx, cyy, czz, cxy, cxz, cyz):
    """Unit eigenvector of the smallest eigenvalue of symmetric 3x3 matrices given by their six
    entries (arrays (M,)): closed-form eigenvalue, then the largest cross product of two rows of
    (C - lambda I).  Returns (M, 3); rows that cannot be resolved are NaN."""
    q = (cxx + cyy + czz) / 3.0
    p1 = cxy * cxy + cxz * cxz + cyz * cyz
    p2 = (cxx - q) ** 2 + (cyy - q) ** 2 + (czz - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        bxx, byy, bzz = (cxx - q) / p, (cyy - q) / p, (czz - q) / p
        bxy, bxz, byz = cxy / p, cxz / p, cyz / p
        det = bxx * (byy * bzz - byz * byz) - bxy * (bxy * bzz - byz * bxz) \
            + bxz * (bxy * byz - byy * bxz)
        phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
        lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    r0 = np.stack([cxx - lam, cxy, cxz], axis=1)
    r1 = np.stack([cxy, cyy - lam, cyz], axis=1)
    r2 = np.stack([cxz, cyz, czz - lam], axis=1)
    c = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)   # (M, 3, 3)
    nrm = np.einsum("mij,mij->mi", c, c)
    best = nrm.argmax(axis=1)
    vec = c[np.arange(len(c)), best]
    with np.errstate(divide="ignore", invalid="ignore"):
        vec = vec / np.sqrt(nrm[np.arange(len(c)), best])[:, None]
    return vec


def _solve_spd6(m, b):
    """Solve 6x6 symmetric positive (semi)definite systems given as nested lists of (M,) arrays
    (``m[i][j]`` for j <= i) and right-hand sides ``b[i]``: Jacobi scaling, a 1e-10 ridge, and a
    Cholesky factorisation unrolled over the 6x6 entries and vectorised over M."""
    n = 6
    s = [1.0 / np.sqrt(np.where(m[i][i] > 0, m[i][i], 1.0)) for i in range(n)]
    a = [[m[i][j] * s[i] * s[j] for j in range(i + 1)] for i in range(n)]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        acc = a[j][j] + 1e-10
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        L[j][j] = np.sqrt(np.maximum(acc, 1e-12))
        for i in range(j + 1, n):
            acc = a[i][j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = acc / L[j][j]
    y = [None] * n
    for i in range(n):
        acc = b[i] * s[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y[i] = acc / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc / L[i][i]
    return np.stack([x[i] * s[i] for i in range(n)], axis=1)


def _solve_cg6(ata, atb, x0, threshold, max_iter: int = 1500):
    """CloudCompare's solve of the quadric's normal equations, vectorised over M systems: plain
    (Fletcher-Reeves) conjugate gradient from the start ``x0`` (M, 6), stopped after the first
    iteration whose mean squared residual ``|A x - b|^2 / 6`` is below ``threshold`` (M,), at most
    ``max_iter`` iterations (NaN: stopped, no model).  On these badly scaled systems it usually
    stops before the exact least-squares solution: that is the model CloudCompare measures
    against."""
    A = np.empty((len(x0), 6, 6))
    for i in range(6):
        for j in range(i + 1):
            A[:, i, j] = A[:, j, i] = ata[i][j]
    b = np.stack(atb, axis=1)
    x = x0.copy()
    g = np.einsum("mij,mj->mi", A, x) - b
    hd = g.copy()
    Ar, xr, gr, hr, br, thr = A, x, g, hd, b, threshold
    rows = np.arange(len(x))
    run = np.ones(len(x), dtype=bool)                # systems of the working arrays still running
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(max_iter):
            u = np.einsum("mij,mj->mi", Ar, hr)
            d = np.einsum("mi,mi->m", hr, gr)
            e = np.einsum("mi,mi->m", hr, u)
            f = np.einsum("mi,mi->m", gr, gr)
            xr = xr - hr * (d / e)[:, None]
            gr = np.einsum("mij,mj->mi", Ar, xr) - br
            e = np.einsum("mi,mi->m", gr, gr)
            hr = gr + hr * (e / f)[:, None]
            x[rows[run]] = xr[run]
            run &= (e / 6.0 >= thr) & np.isfinite(e)
            if not run.any():
                break
            if run.mean() < 0.5:                     # compress to the systems still running
                rows, Ar, xr, gr, hr, br, thr = (rows[run], Ar[run], xr[run], gr[run], hr[run],
                                                 br[run], thr[run])
                run = np.ones(len(rows), dtype=bool)
    return x


def _fit_quadrics(ref: np.ndarray, tree: cKDTree, centres: np.ndarray, *, k: int | None,
                  radius: float | None, max_neighbours: int, workers: int,
                  exact_fit: bool = False, ref_t: np.ndarray | None = None,
                  ref_single: np.ndarray | None = None):
    """Local height-function models around ``ref[centres]``, as CloudCompare builds them.

    Returns (gravity centres (M, 3), axis of the height (M,), coefficients (M, 6), valid (M,)).
    Spherical neighbourhoods are gathered adaptively (16 nearest, then 4x more only where the
    sphere holds more, up to ``max_neighbours``), so a large cap costs little where it is not hit.
    """
    if k is not None:
        kk = max(1, min(int(k), len(ref)))
        dist, nbr = tree.query(ref[centres], k=kk, workers=workers)
        if kk == 1:
            dist, nbr = dist[:, None], nbr[:, None]
        return _fit_neighbourhoods(ref, dist, nbr, exact_fit, ref_t, ref_single)
    cap = max(1, min(int(max_neighbours), len(ref)))
    m = len(centres)
    g = np.empty((m, 3))
    axis = np.empty(m, dtype=np.int64)
    coef = np.empty((m, 6))
    valid = np.empty(m, dtype=bool)
    rows = np.arange(m)
    kk = min(cap, 16)
    while len(rows):
        # all neighbours inside the sphere (inclusive, like CC), at most the nearest ``kk``
        dist, nbr = tree.query(ref[centres[rows]], k=kk, distance_upper_bound=radius * (1 + 1e-9),
                               workers=workers)
        if kk == 1:
            dist, nbr = dist[:, None], nbr[:, None]
        full = np.isfinite(dist[:, -1]) if kk < cap else np.zeros(len(rows), dtype=bool)
        done = ~full
        if done.any():
            r = rows[done]
            g[r], axis[r], coef[r], valid[r] = _fit_neighbourhoods(ref, dist[done], nbr[done],
                                                                   exact_fit, ref_t, ref_single)
        rows = rows[full]
        kk = min(cap, kk * 4)
    return g, axis, coef, valid


def _fit_neighbourhoods(ref: np.ndarray, dist: np.ndarray, nbr: np.ndarray,
                        exact_fit: bool = False, ref_t: np.ndarray | None = None,
                        ref_single: np.ndarray | None = None):
    """Quadric fits to neighbourhoods given as (M, K) distances (inf = none) and indices.

    ``ref_t``: ``ref.T`` (3, N) contiguous; ``ref_single``: the same in float32 to centre the
    points in single precision as CloudCompare does.  Works on (K, M) arrays, so that every sum
    over the neighbours adds K contiguous rows."""
    m = len(dist)
    ok = np.isfinite(dist).T                                # (K, M)
    count = ok.sum(axis=0)
    w = ok.astype(np.float64)
    idx = np.where(ok, nbr.T, 0)
    cnt = np.maximum(count, 1).astype(np.float64)
    refT = np.ascontiguousarray(ref.T) if ref_t is None else ref_t      # (3, N)
    single = ref_single is not None
    x = []
    for c in range(3):
        xc = refT[c][idx]                                   # (K, M)
        gc = (xc * w).sum(axis=0) / cnt
        if single:
            # CloudCompare: single-precision points minus the single-precision centroid (where
            # its conjugate gradient stops depends on these roundings)
            xc = (ref_single[c][idx] - gc.astype(np.float32)).astype(np.float64)
        else:
            xc = xc - gc
        x.append((xc * w, gc))
    (x0, g0), (x1, g1), (x2, g2) = x
    g = np.stack([g0, g1, g2], axis=1)
    # least-squares plane normal = smallest eigenvector of the covariance (CC: Jacobi)
    normal = _smallest_eigenvector((x0 * x0).sum(0), (x1 * x1).sum(0), (x2 * x2).sum(0),
                                   (x0 * x1).sum(0), (x0 * x2).sum(0), (x1 * x2).sum(0))
    n2 = normal ** 2
    nx, ny, nz = n2[:, 0], n2[:, 1], n2[:, 2]
    axis = np.where(nx > ny, np.where(nx > nz, 0, 2), np.where(ny > nz, 1, 2))
    u, v, h = _select_uvh(x0, x1, x2, axis[None, :])
    del x0, x1, x2
    uu, uv, vv = u * u, u * v, v * v
    if single:                                              # CC's single-precision design matrix
        uu, uv, vv = (a.astype(np.float32).astype(np.float64) for a in (uu, uv, vv))
    S = lambda arr: arr.sum(axis=0)                          # noqa: E731
    su, sv, suu, suv, svv = S(u), S(v), S(uu), S(uv), S(vv)
    suuu, suuv, suvv, svvv = S(uu * u), S(uu * v), S(u * vv), S(vv * v)
    s4 = S(uu * uu), S(uu * uv), S(uu * vv), S(uv * vv), S(vv * vv)
    ata = [[cnt],
           [su, suu],
           [sv, suv, svv],
           [suu, suuu, suuv, s4[0]],
           [suv, suuv, suvv, s4[1], s4[2]],
           [svv, suvv, svvv, s4[2], s4[3], s4[4]]]
    atb = [S(h), S(h * u), S(h * v), S(h * uu), S(h * uv), S(h * vv)]
    if exact_fit:
        coef = _solve_spd6(ata, atb)
    else:
        # CloudCompare: start from the LS plane (no offset: the points are centred), the offset
        # 1 when the plane is exactly level; stop at 1e-8 of the largest squared coordinate
        nu, nv, nh = _select_uvh(normal[:, 0], normal[:, 1], normal[:, 2], axis)
        x0 = np.zeros((m, 6))
        with np.errstate(divide="ignore", invalid="ignore"):
            x0[:, 1] = -nu / nh
            x0[:, 2] = -nv / nh
        x0[:, 0] = np.where((x0[:, 1] == 0) & (x0[:, 2] == 0), 1.0, 0.0)
        lmax2 = np.maximum(np.maximum(uu, vv), h * h).max(axis=0)
        coef = _solve_cg6(ata, atb, x0, lmax2 * 1e-8)
    far = dist[np.arange(m), np.maximum(count - 1, 0)]
    valid = (count >= QUADRIC_MIN_POINTS) & (far > 0) & np.all(np.isfinite(coef), axis=1) \
        & np.all(np.isfinite(normal), axis=1)
    return g, axis, coef, valid


def _height_distance(p: np.ndarray, g: np.ndarray, axis: np.ndarray, coef: np.ndarray) -> np.ndarray:
    x = p - g
    u, v, h = _select_uvh(x[:, 0], x[:, 1], x[:, 2], axis)
    z = coef[:, 0] + coef[:, 1] * u + coef[:, 2] * v + coef[:, 3] * u * u + coef[:, 4] * u * v \
        + coef[:, 5] * v * v
    return np.abs(h - z)


def quadric_distance(query, ref, *, radius: float | None = 0.3, k: int | None = None,
                     max_neighbours: int = MAX_NEIGHBOURS, tree: cKDTree | None = None,
                     return_nn: bool = False, workers: int = -1, progress=None,
                     stage: str = "quadric distances", exact_fit: bool = False):
    """CloudCompare's cloud-to-cloud distance with a local quadric model (``-MODEL HF``).

    For every compared point P (``query``): its nearest reference point Q; Q's neighbours in
    ``ref`` (the ``k`` nearest when ``k`` is given -- CloudCompare's ``KNN k`` -- else all points
    within ``radius`` metres of Q -- ``SPHERE r``, the paper's 0.3 m -- of which at most
    ``max_neighbours``, the nearest, are used); their least-squares plane; the global axis with the
    largest normal component becomes the height axis h and the other two (u, v) the base plane;
    ``h = a + b u + c v + d u^2 + e uv + f v^2`` fitted around the neighbours' centroid; the
    distance along h from P to that surface.  The result is ``min(|PQ|, model distance)``,
    unsigned, as in CCCoreLib (the model can only reduce the noise of the sampling, never add to
    it).  Fewer than 6 neighbours: the plain |PQ|.  Like CloudCompare (without its optional
    "reuse existing models"), every Q gets its own model.

    The fit is CloudCompare's: its normal equations solved by conjugate gradient from the LS
    plane, stopped once the mean squared residual falls below 1e-8 of the largest squared centred
    coordinate -- usually a few iterations before the exact least-squares solution (so on a
    perfect plane it is off by 10-100 um, exactly as CloudCompare).  When the reference
    coordinates are exact in single precision (CloudCompare's own input) the points are centred
    in single precision as CloudCompare does; then ours equals CloudCompare 2.11.3's
    ``-MODEL HF KNN k`` per point (1 M x 1 M: 99.9 % within 1 um, p99 0.1 um).
    ``exact_fit=True`` gives the exact least-squares quadric instead (Cholesky, double).

    The cap on a spherical neighbourhood is for speed: a 0.3 m sphere holds ~1000 points of a 1 cm
    scan, and a quadric over the 32 nearest of them is the same local surface for all but strongly
    curved parts; pass a larger ``max_neighbours`` to get closer to CloudCompare's full sphere.

    One model is fitted per distinct Q (many compared points share one), in batches of
    :data:`CHUNK` spread over ``workers`` threads.  ``return_nn`` also returns the plain
    nearest-neighbour distances.
    """
    query = _as_points(query, "query")
    ref = _as_points(ref, "ref")
    if k is None and (radius is None or radius <= 0):
        raise ValueError("give a neighbour count k or a positive radius")
    if tree is None:
        tree = build_tree(ref)
    report(progress, stage, 0.0)
    d_nn, iq = _query_sorted(tree, query, workers)
    report(progress, stage, 0.25)
    centres, inverse = np.unique(iq, return_inverse=True)
    # fit in the tree's own point order: neighbouring fits touch neighbouring tree nodes
    rank = np.empty(len(ref), dtype=np.int64)
    rank[tree.indices] = np.arange(len(ref))
    by_rank = np.argsort(rank[centres], kind="stable")
    centres = centres[by_rank]
    where = np.empty(len(by_rank), dtype=np.int64)
    where[by_rank] = np.arange(len(by_rank))
    inverse = where[inverse.reshape(-1)]
    g = np.empty((len(centres), 3))
    axis = np.empty(len(centres), dtype=np.int64)
    coef = np.empty((len(centres), 6))
    valid = np.empty(len(centres), dtype=bool)
    ref_t = np.ascontiguousarray(ref.T)
    # coordinates that are exact in single precision (CloudCompare's own input): centre them in
    # single precision too, as CloudCompare does, so that its early-stopped fit is reproduced
    ref_single = None
    if not exact_fit:
        r32 = ref_t.astype(np.float32)
        if np.array_equal(r32, ref_t):
            ref_single = r32

    def fit(start):
        sl = slice(start, start + CHUNK)
        g[sl], axis[sl], coef[sl], valid[sl] = _fit_quadrics(
            ref, tree, centres[sl], k=k, radius=radius, max_neighbours=max_neighbours,
            workers=1 if threads > 1 else workers, exact_fit=exact_fit, ref_t=ref_t,
            ref_single=ref_single)
        return start

    # batches in parallel threads (the tree queries and numpy's array loops release the GIL)
    starts = range(0, len(centres), CHUNK)
    threads = min(len(starts), _thread_count(workers))
    if threads > 1:
        with ThreadPoolExecutor(threads) as pool:
            for done, _ in enumerate(pool.map(fit, starts), 1):
                report(progress, stage, 0.25 + 0.65 * done / len(starts))
    else:
        for done, start in enumerate(starts, 1):
            fit(start)
            report(progress, stage, 0.25 + 0.65 * done / len(starts))
    out = d_nn.copy()
    for start in range(0, len(query), CHUNK * 4):
        sl = slice(start, start + CHUNK * 4)
        j = inverse[sl]
        dm = _height_distance(query[sl], g[j], axis[j], coef[j])
        keep = valid[j] & (dm < out[sl])
        out[sl][keep] = dm[keep]
    report(progress, stage, 1.0)
    return (out, d_nn) if return_nn else out


# ----------------------------------------------------------------------------------------------
# exact point-to-triangle distances
# ----------------------------------------------------------------------------------------------

#: Pairs per batch of the point-triangle kernel: small enough for the temporaries to stay in the
#: CPU cache (4-6x faster than one big batch).
PAIR_CHUNK = 16384

#: Points per batch of the grid search of :class:`MeshDistance`.
POINT_BATCH = 4096

#: Cells of the finest grid of :class:`MeshDistance` per mesh (at least one per triangle).
GRID_CELLS = 60000

#: Far points are compared with every triangle when that makes at most this many pairs.
BRUTE_PAIRS = 20_000_000

#: Grown bounding boxes of at most this many cells are never split (see :class:`_GridLevel`).
SPLIT_MIN_CELLS = 64
SPLIT_FACTOR = 4.0


def _keep_nearest(best, best_t, owner, dist, tri) -> None:
    """For (owner point, candidate triangle, distance) triples, lower ``best``/``best_t`` in place
    where a point's nearest candidate beats its current best."""
    order = np.lexsort((dist, owner))
    rows, first = np.unique(owner[order], return_index=True)
    dmin, tmin = dist[order][first], tri[order][first]
    better = dmin < best[rows]
    best[rows[better]] = dmin[better]
    best_t[rows[better]] = tmin[better]


def _closest_on_triangles(p, a, b, c, return_point: bool = False):
    """Squared distances (M,) from points p to triangles (a, b, c), all (M, 3); with
    ``return_point`` also the closest points (M, 3)."""
    out = np.empty(len(p))
    q = np.empty((len(p), 3)) if return_point else None
    for s in range(0, len(p), PAIR_CHUNK):
        e = s + PAIR_CHUNK
        r = _closest_on_triangles_block(p[s:e], a[s:e], b[s:e], c[s:e], return_point)
        if return_point:
            out[s:e], q[s:e] = r
        else:
            out[s:e] = r
    return (out, q) if return_point else out


def _closest_on_triangles_block(p, a, b, c, return_point=False):
    """Closest points on triangles (a, b, c) to points p, all (M, 3): Ericson's region tests,
    vectorised.  Returns the squared distances (M,)."""
    ab = b - a
    ac = c - a
    ap = p - a
    bp = p - b
    cp = p - c
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        s = vb / denom                                     # interior: weights of ab and ac
        t = vc / denom
        # edge BC
        e43 = d4 - d3
        e56 = d5 - d6
        m = (va <= 0) & (e43 >= 0) & (e56 >= 0)
        wbc = e43 / (e43 + e56)
        s = np.where(m, 1 - wbc, s)
        t = np.where(m, wbc, t)
        # edge AC
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        s = np.where(m, 0.0, s)
        t = np.where(m, d2 / (d2 - d6), t)
        # vertex C
        m = (d6 >= 0) & (d5 <= d6)
        s = np.where(m, 0.0, s)
        t = np.where(m, 1.0, t)
        # edge AB
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        s = np.where(m, d1 / (d1 - d3), s)
        t = np.where(m, 0.0, t)
        # vertex B
        m = (d3 >= 0) & (d4 <= d3)
        s = np.where(m, 1.0, s)
        t = np.where(m, 0.0, t)
        # vertex A
        m = (d1 <= 0) & (d2 <= 0)
        s = np.where(m, 0.0, s)
        t = np.where(m, 0.0, t)
    bad = ~(np.isfinite(s) & np.isfinite(t))
    if bad.any():                                          # degenerate triangle = its three edges
        s[bad] = 0.0
        t[bad] = 0.0
    q = a + s[:, None] * ab + t[:, None] * ac
    r = p - q
    d2q = np.einsum("ij,ij->i", r, r)
    if bad.any():
        rows = np.nonzero(bad)[0]
        pb, ab_, bb, cb = p[rows], a[rows], b[rows], c[rows]
        best_d, best_q = None, None
        for s0, s1 in ((ab_, bb), (bb, cb), (cb, ab_)):
            e = s1 - s0
            ee = np.einsum("ij,ij->i", e, e)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.clip(np.einsum("ij,ij->i", pb - s0, e) / ee, 0.0, 1.0)
            u = np.where(ee > 0, u, 0.0)
            qq = s0 + u[:, None] * e
            dd = np.einsum("ij,ij->i", pb - qq, pb - qq)
            if best_d is None:
                best_d, best_q = dd, qq
            else:
                take = dd < best_d
                best_d = np.where(take, dd, best_d)
                best_q = np.where(take[:, None], qq, best_q)
        d2q[rows] = best_d
        q[rows] = best_q
    return (d2q, q) if return_point else d2q


def _subdivide(V: np.ndarray, F: np.ndarray, max_edge: float, split_if=None):
    """Split triangles at the midpoint of their longest edge until every edge is <= max_edge
    (or, with ``split_if(corners (M, 3, 3), edge lengths (M, 3))`` giving a mask, while the mask
    says so).

    Returns (vertices, faces, original face index).  The surface is unchanged; the pieces are
    small enough for a centroid tree to find the nearest triangle quickly.
    """
    nv = len(V)
    faces = F
    origin = np.arange(len(F))
    done_f, done_o = [], []
    allv = V
    for _ in range(64):
        p = allv[faces]                                    # (M, 3, 3)
        e = np.stack([np.linalg.norm(p[:, 1] - p[:, 0], axis=1),
                      np.linalg.norm(p[:, 2] - p[:, 1], axis=1),
                      np.linalg.norm(p[:, 0] - p[:, 2], axis=1)], axis=1)
        longest = e.argmax(axis=1)
        split = e[np.arange(len(e)), longest] > max_edge
        if split_if is not None:
            split |= split_if(p, e)
        if _ == 63:
            split[:] = False
        done_f.append(faces[~split])
        done_o.append(origin[~split])
        if not split.any():
            break
        faces, origin, longest = faces[split], origin[split], longest[split]
        # rotate so the longest edge is (i0, i1)
        rot = np.stack([faces[np.arange(len(faces)), (longest + j) % 3] for j in range(3)], axis=1)
        mid = 0.5 * (allv[rot[:, 0]] + allv[rot[:, 1]])
        mid_idx = np.arange(nv, nv + len(mid))
        nv += len(mid)
        allv = np.concatenate([allv, mid])
        faces = np.concatenate([np.stack([rot[:, 0], mid_idx, rot[:, 2]], axis=1),
                                np.stack([mid_idx, rot[:, 1], rot[:, 2]], axis=1)])
        origin = np.concatenate([origin, origin])
    return allv, np.concatenate(done_f), np.concatenate(done_o)


class _SphereSearch:
    """The far-point fallback of :class:`MeshDistance`: a cKDTree on the centroids of pieces of
    the mesh proposes the ``k`` nearest; a point's answer is proven exact when no other piece's
    bounding sphere can come closer, otherwise every piece that could is compared (per class of
    piece size).  Its cost grows with the bounding-sphere radii, so it serves only the points
    farther from the surface than the grid levels reach (a few per cent at most)."""

    def __init__(self, V, F, target_pieces: int = 20000):
        p = V[F]
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        total = float(area.sum())
        diag = float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0
        max_edge = max(np.sqrt(4.0 * total / max(target_pieces, len(F))), diag * 1e-4, 1e-6)
        vertices, faces, self.original = _subdivide(V, F, max_edge)
        t = vertices[faces]
        self.a = np.ascontiguousarray(t[:, 0])
        self.b = np.ascontiguousarray(t[:, 1])
        self.c = np.ascontiguousarray(t[:, 2])
        centroid = t.mean(axis=1)
        nrm = np.cross(self.b - self.a, self.c - self.a)
        ln = np.linalg.norm(nrm, axis=1)
        # unit normals (zero for degenerate pieces, whose plane bound is then 0: always checked)
        self.normal = np.where(ln[:, None] > 0, nrm / np.where(ln > 0, ln, 1.0)[:, None], 0.0)
        self.offset = np.einsum("ij,ij->i", self.normal, self.a)
        self.radius = np.linalg.norm(t - centroid[:, None, :], axis=2).max(axis=1)
        self.r_max = float(self.radius.max())
        self.tree = build_tree(centroid)
        cls = np.floor(np.log2(np.maximum(self.r_max / np.maximum(self.radius, 1e-300), 1.0)))
        cls = np.minimum(cls, 7).astype(np.int64)
        self.classes = []
        for j in np.unique(cls):
            idx = np.nonzero(cls == j)[0]
            self.classes.append((float(self.radius[idx].max()), idx, build_tree(centroid[idx])))
        self.n_pieces = len(faces)

    def _nearest_k(self, p, k, workers):
        dk, ik = self.tree.query(p, k=k, workers=workers)
        if k == 1:
            dk, ik = dk[:, None], ik[:, None]
        rows = np.arange(len(p))
        f0 = ik[:, 0]
        best = np.sqrt(_closest_on_triangles(p, self.a[f0], self.b[f0], self.c[f0]))
        best_t = f0.copy()
        if k > 1:
            rest = ik[:, 1:]
            lb = np.abs(np.einsum("mkj,mj->mk", self.normal[rest], p) - self.offset[rest])
            lb = np.maximum(lb, dk[:, 1:] - self.radius[rest])
            r, c = np.nonzero(lb < best[:, None])
            if len(r):
                f = rest[r, c]
                dd = np.sqrt(_closest_on_triangles(p[r], self.a[f], self.b[f], self.c[f]))
                _keep_nearest(best, best_t, r, dd, f)
        return best, best_t, dk[rows, -1]

    def _refine(self, p, best, best_t, dk, cap, workers):
        for r_hi, idx, tree in self.classes:
            todo = np.nonzero((best > dk - r_hi) & (dk - r_hi < cap))[0]
            if not len(todo):
                continue
            lists = tree.query_ball_point(p[todo], np.minimum(best[todo], cap) + r_hi,
                                          workers=workers)
            lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
            total = int(lens.sum())
            if not total:
                continue
            cand = idx[np.fromiter((i for x in lists for i in x), dtype=np.int64, count=total)]
            owner = np.repeat(todo, lens)
            for cs in range(0, total, CHUNK * 4):
                o, c = owner[cs:cs + CHUNK * 4], cand[cs:cs + CHUNK * 4]
                dd = np.sqrt(_closest_on_triangles(p[o], self.a[c], self.b[c], self.c[c]))
                _keep_nearest(best, best_t, o, dd, c)

    def distance(self, p, cap, k, workers):
        """(exact distances, index of the closest original triangle) for points p (M, 3)."""
        k = int(max(1, min(k, self.n_pieces)))
        best, best_t, dk = self._nearest_k(p, k, workers)
        k2 = min(self.n_pieces, 4 * k)
        redo = np.nonzero((best > dk - self.r_max) & (dk - self.r_max < cap))[0]
        if len(redo) and k2 > k:
            b2, t2, d2k = self._nearest_k(p[redo], k2, workers)
            best[redo], best_t[redo], dk[redo] = b2, t2, d2k
        self._refine(p, best, best_t, dk, cap, workers)
        return best, self.original[best_t]


class _Pieces:
    """Triangles prepared for the pair test: corners and a frame per triangle (unit normal and the
    unit in-plane inward normals of its edges), so that ``frame . p + frame_offset`` gives the
    height above the plane and the signed distances to the three edge lines."""

    def __init__(self, t: np.ndarray):
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        self.a = np.ascontiguousarray(a)
        self.b = np.ascontiguousarray(b)
        self.c = np.ascontiguousarray(c)
        nrm = np.cross(b - a, c - a)
        ln = np.linalg.norm(nrm, axis=1)
        el = np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                       np.linalg.norm(a - c, axis=1)], axis=1)
        # nearly degenerate pieces (sine of the smallest angle < 1e-4, where the normal is no
        # longer accurate to rounding) get no frame: always the full point-triangle test
        sine = ln / np.maximum(np.sort(el, axis=1)[:, 1:].prod(axis=1), 1e-300)
        good = sine > 1e-4
        n = np.where(good[:, None], nrm / np.where(ln > 0, ln, 1.0)[:, None], 0.0)
        rows = [n]
        offs = [-np.einsum("ij,ij->i", n, t.mean(axis=1))]
        for s0, s1, opp in ((a, b, c), (b, c, a), (c, a, b)):
            m_ = np.cross(n, s1 - s0)
            lm = np.linalg.norm(m_, axis=1)
            m_ = np.where(good[:, None], m_ / np.where(lm > 0, lm, 1.0)[:, None], 0.0)
            sgn = np.where(np.einsum("ij,ij->i", m_, opp - s0) < 0, -1.0, 1.0)   # inward
            m_ = m_ * sgn[:, None]
            rows.append(m_)
            offs.append(np.where(good, -np.einsum("ij,ij->i", m_, 0.5 * (s0 + s1)), np.nan))
        self.frame = np.ascontiguousarray(np.stack(rows, axis=1))    # (P, 4, 3)
        self.frame_offset = np.ascontiguousarray(np.stack(offs, axis=1))

    def compare(self, p, owner, pc, first, cnt, best2, best_piece):
        """Lower ``best2`` (squared distances, inf = none yet) and ``best_piece`` in place with the
        exact distances from ``p[owner]`` to pieces ``pc``; the pairs come grouped by point
        (point i owns pairs first[i] : first[i] + cnt[i])."""
        # lower bound per pair: height above the piece's plane combined with the distance
        # outside its worst edge line; exact when the foot lies inside the piece
        y = np.einsum("pij,pj->pi", self.frame[pc], p[owner]) + self.frame_offset[pc]
        emin = np.minimum(np.minimum(y[:, 1], y[:, 2]), y[:, 3])
        inside = emin >= 0
        lb2 = y[:, 0] * y[:, 0] + np.fmax(-emin, 0.0) ** 2          # NaN (no frame): 0
        nz = np.nonzero(cnt)[0]
        # exact values where the point projects into the piece
        exact = np.where(inside, lb2, np.inf)
        seg = np.minimum.reduceat(exact, first[nz])
        upd = seg < best2[nz]
        if upd.any():
            best2[nz[upd]] = seg[upd]
            hit = np.nonzero(exact == best2[owner])[0]
            best_piece[owner[hit]] = pc[hit]
        # points still without an answer: the full test on their pieces of least lower bound
        if np.isinf(best2[nz]).any():
            lbmin = np.full(len(p), np.inf)
            lbmin[nz] = np.minimum.reduceat(lb2, first[nz])
            sel = np.nonzero(np.isinf(best2[owner]) & (lb2 == lbmin[owner]))[0]
            self._full(p, sel, owner, pc, best2, best_piece)
        # every other piece that could still be closer: the full test
        tol = best2[owner] * (1.0 + 1e-9) + 1e-30
        sel = np.nonzero(~inside & (lb2 < tol))[0]
        if len(sel):
            self._full(p, sel, owner, pc, best2, best_piece)

    def _full(self, p, sel, owner, pc, best2, best_piece):
        o, c = owner[sel], pc[sel]
        d2 = _closest_on_triangles(p[o], self.a[c], self.b[c], self.c[c])
        np.minimum.at(best2, o, d2)
        win = d2 <= best2[o]
        best_piece[o[win]] = c[win]


class _GridLevel(_Pieces):
    """One level of :class:`MeshDistance`'s search: the mesh split into pieces with no edge longer
    than ``2 h``, and for every cell of a uniform grid of size ``h`` the pieces whose bounding box,
    grown by the margin ``m = h / 4``, meets the cell.  So every piece that comes within ``m`` of
    a point of the cell is listed: a point whose nearest listed piece lies within ``m`` has its
    exact answer."""

    def __init__(self, V, F, h: float, origin: np.ndarray):
        self.h = float(h)
        self.margin = 0.25 * self.h
        h, m = self.h, self.margin

        def wasteful(p, e):
            # split where the grown bounding box spans many more cells than the piece meets
            ext = p.max(axis=1) - p.min(axis=1) + 2 * m
            box = np.prod(ext / h + 1.0, axis=1)
            area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
            return box > np.maximum(SPLIT_MIN_CELLS, SPLIT_FACTOR * (area / h ** 2 + e.sum(axis=1) / h + 1))

        vertices, faces, self.original = _subdivide(V, F, np.inf, split_if=wasteful)
        t = vertices[faces]                                           # (P, 3, 3)
        super().__init__(t)
        # cell registrations
        self.origin = origin
        lo = np.floor((t.min(axis=1) - self.margin - origin) / self.h).astype(np.int64)
        hi = np.floor((t.max(axis=1) + self.margin - origin) / self.h).astype(np.int64)
        lo = np.maximum(lo, 0)
        self.shape = hi.max(axis=0) + 1
        cnt = hi - lo + 1
        per = cnt.prod(axis=1)
        # the cells of each grown bounding box, kept where no axis of the piece's frame
        # separates the cell from the piece by more than the margin; enumerated per group of
        # pieces with the same box size (plain broadcasting)
        thr = self.margin + 0.5 * self.h * np.abs(self.frame).sum(axis=2)         # (P, 4)
        y0 = np.einsum("pij,pj->pi", self.frame, origin + (lo + 0.5) * self.h) + self.frame_offset
        fh = self.frame * self.h
        nx, ny = int(self.shape[0]), int(self.shape[1])
        k0 = self._key(lo[:, 0], lo[:, 1], lo[:, 2])
        shape_id = (cnt[:, 0] * 4096 + cnt[:, 1]) * 4096 + cnt[:, 2]
        by_shape = np.argsort(shape_id, kind="stable")
        ids, first = np.unique(shape_id[by_shape], return_index=True)
        keys, pieces = [], []
        for gi in range(len(ids)):
            g = by_shape[first[gi]:first[gi + 1] if gi + 1 < len(ids) else None]
            cx, cy, cz = (int(v) for v in cnt[g[0]])
            dx = np.arange(cx, dtype=np.float64)[None, :, None, None]
            dy = np.arange(cy, dtype=np.float64)[None, None, :, None]
            dz = np.arange(cz, dtype=np.float64)[None, None, None, :]
            keep = np.ones((len(g), cx, cy, cz), dtype=bool)
            for j in range(4):
                f = fh[g, j]
                y = (y0[g, j][:, None, None, None] + f[:, 0, None, None, None] * dx
                     + f[:, 1, None, None, None] * dy + f[:, 2, None, None, None] * dz)
                t_ = thr[g, j][:, None, None, None]
                if j == 0:
                    keep &= np.abs(y) <= t_
                else:
                    keep &= ~(y < -t_)                                     # NaN (no frame): keep
            gi_, ix, iy, iz = np.nonzero(keep)
            keys.append(k0[g[gi_]] + ix + nx * (iy + ny * iz))
            pieces.append(g[gi_])
        self._enumerated = int(per.sum())
        key = np.concatenate(keys)
        order = np.argsort(key, kind="stable")
        key, self.cell_pieces = key[order], np.concatenate(pieces)[order]
        self.cells, self.cell_start, self.cell_count = np.unique(key, return_index=True,
                                                                 return_counts=True)

    def _key(self, ix, iy, iz):
        nx, ny = int(self.shape[0]), int(self.shape[1])
        return ix + nx * (iy + ny * iz)

    def cell_of(self, p):
        """Index into ``cells`` of each point's cell, -1 where the cell lists no piece."""
        ijk = np.floor((p - self.origin) / self.h).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1)
        key = self._key(ijk[:, 0], ijk[:, 1], ijk[:, 2])
        j = np.minimum(np.searchsorted(self.cells, key), len(self.cells) - 1)
        return np.where(inside & (self.cells[j] == key), j, -1)

    def search(self, p, cell, best2, best_piece):
        """Lower ``best2`` / ``best_piece`` in place (see :meth:`_Pieces.compare`) with the pieces
        listed in each point's ``cell`` (-1: none)."""
        cnt = np.where(cell >= 0, self.cell_count[np.maximum(cell, 0)], 0)
        total = int(cnt.sum())
        if not total:
            return
        owner = np.repeat(np.arange(len(p)), cnt)
        first = np.cumsum(cnt) - cnt
        pos = np.arange(total) - np.repeat(first - self.cell_start[np.maximum(cell, 0)], cnt)
        self.compare(p, owner, self.cell_pieces[pos], first, cnt, best2, best_piece)


class MeshDistance:
    """A triangle mesh prepared for many exact point-to-surface queries.

    The search runs on a hierarchy of uniform grids (cell sizes ``h0``, ``4 h0``, ``16 h0``, ...;
    ``h0`` from the mesh area, or ``cell_size``).  On each level triangles whose bounding box
    would span many more cells than the triangle meets (long diagonal slivers of concave-hull caps
    and extrusions) are split for the search only -- the surface is unchanged -- and every cell
    lists the pieces that come within the level's margin (a quarter cell) of it: grown bounding
    boxes, pruned by the separating axes of the piece's plane and edges.  A point is compared with
    the pieces of its cell: first a cheap lower bound per pair (height above the piece's plane and
    distance outside its edges, which is already the exact distance when the point projects into
    the piece), then Ericson's exact closest-point test only for the pairs that bound cannot rule
    out.  The answer is proven exact when it is within the margin; the other points go to the
    next, coarser level (built when first needed).  The few points beyond the coarsest useful level
    (a tenth of the mesh size) are compared with every triangle, or, when there are many, go
    through a bounding-sphere search on a cKDTree.  The result is exact up to rounding;
    ``max_distance`` makes far points cheap.
    """

    def __init__(self, V, F, *, target_pieces: int = 20000, cell_size: float | None = None):
        V = _as_points(V, "vertices")
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        if len(F) == 0:
            raise ValueError("the mesh has no triangles")
        if F.min() < 0 or F.max() >= len(V):
            raise ValueError("face indices out of range")
        used = np.unique(F)
        self.V, self.F = V, F
        p = V[F]
        area = float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                                          axis=1).sum())
        lo, hi = V[used].min(axis=0), V[used].max(axis=0)
        self.diag = float(np.linalg.norm(hi - lo))
        scale = max(self.diag, 1e-9)
        if cell_size is None:
            cell_size = np.sqrt(area / max(GRID_CELLS, len(F))) if area > 0 else scale / 64
        self.h0 = float(max(cell_size, scale * 1e-4, 1e-6))
        self.origin = lo - 1.5 * self.h0
        self.target_pieces = target_pieces
        self._levels: list[_GridLevel] = []
        self._sphere = None
        self._all = None
        self.n_faces = len(F)

    def _level(self, i: int) -> _GridLevel:
        while len(self._levels) <= i:
            h = self.h0 * 4.0 ** len(self._levels)
            self._levels.append(_GridLevel(self.V, self.F, h, self.origin - 1.5 * h))
        return self._levels[i]

    def _n_levels(self) -> int:
        """Levels up to the one whose margin reaches a tenth of the mesh size (at least one)."""
        n = 1
        while 0.25 * self.h0 * 4.0 ** n <= 0.1 * self.diag:
            n += 1
        return n

    def _search(self, pts, cap, k, workers, progress, stage):
        """(squared distances or inf where clipped, piece index, level index of the piece;
        pieces of level -1 are original triangles)."""
        n = len(pts)
        best2 = np.full(n, np.inf)
        piece = np.zeros(n, dtype=np.int64)
        level = np.zeros(n, dtype=np.int64)
        todo = np.arange(n)
        cap2 = cap * cap
        nl = self._n_levels()
        for li in range(nl):
            lev = self._level(li)
            cell = lev.cell_of(pts[todo])
            if li == 0:                       # visit cell by cell (cache) and in batches
                order = np.argsort(cell, kind="stable")
                todo, cell = todo[order], cell[order]
            b2 = best2[todo]
            pc = np.zeros(len(todo), dtype=np.int64)
            improved_before = b2.copy()
            step = max(1024, POINT_BATCH)

            def run(s, lev=lev, todo=todo, cell=cell, b2=b2, pc=pc):
                sl = slice(s, s + step)                  # views: each batch fills its own slice
                lev.search(pts[todo[sl]], cell[sl], b2[sl], pc[sl])

            starts = range(0, len(todo), step)
            threads = min(len(starts), _thread_count(workers))
            if threads > 1:                              # numpy's array loops release the GIL
                with ThreadPoolExecutor(threads) as pool:
                    for i, _ in enumerate(pool.map(run, starts), 1):
                        if li == 0 and i % 16 == 0:
                            report(progress, stage, 0.9 * i / len(starts))
            else:
                for i, s in enumerate(starts, 1):
                    run(s)
                    if li == 0 and i % 16 == 0:
                        report(progress, stage, 0.9 * i / len(starts))
            moved = b2 < improved_before
            best2[todo], piece[todo[moved]], level[todo[moved]] = b2, pc[moved], li
            m2 = lev.margin ** 2
            # resolved: the answer is within the margin, or clipped (margin past the cap and a
            # triangle already known)
            done = (b2 <= m2) | ((lev.margin >= cap) & np.isfinite(b2))
            todo = todo[~done]
            if not len(todo):
                break
        if len(todo) and len(todo) * self.n_faces <= BRUTE_PAIRS:
            # a few far points: every triangle, with the same lower-bound pruning
            if self._all is None:
                self._all = _Pieces(self.V[self.F])
            per = max(1, BRUTE_PAIRS // 64 // self.n_faces)
            for s in range(0, len(todo), per):
                t = todo[s:s + per]
                b2, pc = best2[t], np.zeros(len(t), dtype=np.int64)
                cnt = np.full(len(t), self.n_faces)
                owner = np.repeat(np.arange(len(t)), self.n_faces)
                before = b2.copy()
                self._all.compare(pts[t], owner, np.tile(np.arange(self.n_faces), len(t)),
                                  np.arange(len(t)) * self.n_faces, cnt, b2, pc)
                moved = b2 < before
                best2[t], piece[t[moved]], level[t[moved]] = b2, pc[moved], -1
        elif len(todo):
            # many far points: bounding spheres of pieces on a cKDTree
            if self._sphere is None:
                self._sphere = _SphereSearch(self.V, self.F, self.target_pieces)
            for s in range(0, len(todo), CHUNK):
                t = todo[s:s + CHUNK]
                d, tri = self._sphere.distance(pts[t], cap, k, workers)
                better = d * d < best2[t]
                best2[t[better]] = d[better] ** 2
                piece[t[better]] = tri[better]
                level[t[better]] = -1
        report(progress, stage, 1.0)
        return best2, piece, level

    def _triangle(self, piece, level):
        out = piece.copy()
        for li, lev in enumerate(self._levels):
            m = level == li
            out[m] = lev.original[piece[m]]
        return out

    def distance(self, points, *, max_distance: float | None = None, k: int = 12,
                 return_triangle: bool = False, workers: int = -1,
                 progress=None, stage: str = "point-to-mesh distances"):
        """Exact distances (N,) from ``points`` to the surface (see :func:`point_to_mesh_distance`).

        ``k`` is the candidate count of the far-point fallback only."""
        pts = _as_points(points, "points")
        cap = np.inf if max_distance is None else float(max_distance)
        best2, piece, level = self._search(pts, cap, k, workers, progress, stage)
        out = np.minimum(np.sqrt(best2), cap)
        return (out, self._triangle(piece, level)) if return_triangle else out

    def closest(self, points, *, progress=None, stage: str = "point-to-mesh distances"):
        """(distances (N,), index of the closest triangle in F (N,), closest points (N, 3))."""
        pts = _as_points(points, "points")
        d, tri = self.distance(pts, return_triangle=True, progress=progress, stage=stage)
        q = np.empty_like(pts)
        for s in range(0, len(pts), CHUNK):
            t = self.V[self.F[tri[s:s + CHUNK]]]
            q[s:s + CHUNK] = _closest_on_triangles(pts[s:s + CHUNK], t[:, 0], t[:, 1], t[:, 2],
                                                   return_point=True)[1]
        return d, tri, q


def point_to_mesh_distance(points, V, F, *, max_distance: float | None = None, k: int = 12,
                           return_triangle: bool = False, progress=None):
    """Exact unsigned distance from every point to a triangle mesh (V (n, 3), F (m, 3)).

    Vectorised (see :class:`MeshDistance`): a uniform grid lists, per cell, the pieces of the mesh
    that come near it; each point is compared with its cell's pieces, first by a cheap lower bound
    (already exact where the point projects into the piece), then by Ericson's closest-point test
    only where needed; points farther than the grid's margin go to coarser grids.
    ``max_distance`` clips: larger distances come back as ``max_distance`` (and cost less).
    ``return_triangle`` also returns the index in ``F`` of the closest triangle.  ``k``: the
    candidate count of the fallback for points far from the mesh.  For many queries on one mesh,
    build a :class:`MeshDistance` once.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    vertices = np.asarray(V, dtype=np.float64)
    if (0 < len(faces) and len(pts) * len(faces) <= BRUTE_FORCE_PAIRS and vertices.ndim == 2
            and vertices.shape[1] == 3 and faces.min() >= 0 and faces.max() < len(vertices)
            and np.isfinite(pts).all()):
        # small problems (a fitter scoring a candidate solid): every pair is cheaper than a grid
        d, tri = _brute_force_distance(pts, vertices, faces)
        if max_distance is not None:
            d = np.minimum(d, max_distance)
        return (d, tri) if return_triangle else d
    return MeshDistance(V, F).distance(points, max_distance=max_distance, k=k,
                                       return_triangle=return_triangle, progress=progress)


#: Below this many (point, triangle) pairs point_to_mesh_distance compares every pair.
BRUTE_FORCE_PAIRS = 1_000_000


def _brute_force_distance(points: np.ndarray, V: np.ndarray, F: np.ndarray):
    """Exact distances and closest triangles by testing every (point, triangle) pair, in chunks."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    m = len(F)
    d = np.empty(len(points))
    tri = np.empty(len(points), dtype=np.int64)
    step = max(1, PAIR_CHUNK // m)
    for s in range(0, len(points), step):
        p = points[s:s + step]
        k = len(p)
        d2 = _closest_on_triangles(np.repeat(p, m, axis=0), np.tile(a, (k, 1)), np.tile(b, (k, 1)),
                                   np.tile(c, (k, 1))).reshape(k, m)
        d2 = np.where(np.isnan(d2), np.inf, d2)          # degenerate triangles: their edges count
        j = np.argmin(d2, axis=1)
        tri[s:s + k] = j
        d[s:s + k] = np.sqrt(d2[np.arange(k), j])
    return d, tri

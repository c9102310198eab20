"""CloudCompare's cloud-to-cloud distance with a local quadric model (``-MODEL HF``).

The figure the paper reports (Lu & Brilakis, section 4.3, Eq. 10-11), computed the way CCCoreLib
(``DistanceComputationTools``, ``LocalModel``, ``Neighbourhood``) computes it, so that the two
agree point by point; see :func:`quadric_distance`.  The fits run compiled when numba is there
(:mod:`.compiled`) and as whole-array numpy otherwise; both give the same model.
"""

from __future__ import annotations

import numpy as np

from ..geometry.points import as_points
from ..params import EVALUATION_RADIUS
from ..progress import report
from . import compiled
from .neighbours import PointIndex

#: Fewest neighbours CloudCompare fits a quadric to (CC_LOCAL_MODEL_MIN_SIZE[QUADRIC]).
QUADRIC_MIN_POINTS = 6

#: Models fitted per batch of the compiled sphere fits (one progress step).
FIT_BATCH = 131072

#: Entries (rows x neighbours) of one neighbourhood table (bounds the numpy fit's memory).
TABLE_ENTRIES = 1 << 20

#: Systems per batch of the numpy fits (their temporaries stay in the cache).
CHUNK = 16384

#: A spherical neighbourhood from the kd-tree is first gathered with this many nearest points,
#: then 4x more where the sphere holds more (a cap of up to twice this: one search of the cap).
SPHERE_FIRST = 16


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


def quadric_distance(query, ref, *, radius: float | None = EVALUATION_RADIUS, k: int | None = None,
                     max_neighbours: int | None = None, index: PointIndex | None = None,
                     nearest=None, return_nn: bool = False, workers: int = -1, progress=None,
                     stage: str = "quadric distances", exact_fit: bool = False):
    """CloudCompare's cloud-to-cloud distance with a local quadric model (``-MODEL HF``).

    For every compared point P (``query``): its nearest reference point Q; Q's neighbours in
    ``ref`` (the ``k`` nearest when ``k`` is given -- CloudCompare's ``KNN k`` -- else every point
    within ``radius`` metres of Q, however many -- ``SPHERE r``, the paper's 0.3 m); their
    least-squares plane; the global axis with the largest normal component becomes the height
    axis h and the other two (u, v) the base plane; ``h = a + b u + c v + d u^2 + e uv + f v^2``
    fitted around the neighbours' centroid; the distance along h from P to that surface.  The
    result is ``min(|PQ|, model distance)``, unsigned, as in CCCoreLib (the model can only reduce
    the noise of the sampling, never add to it).  Fewer than 6 neighbours: the plain |PQ|.  One
    model per distinct Q, used for every P whose nearest point it is (CloudCompare fits the same
    model again for each P).  ``max_neighbours`` caps a sphere at its nearest points: a variant
    for experiments, not CloudCompare's metric.

    The fit is CloudCompare's: its normal equations solved by conjugate gradient from the LS
    plane, stopped once the mean squared residual falls below 1e-8 of the largest squared centred
    coordinate -- usually a few iterations before the exact least-squares solution (so on a
    perfect plane it is off by 10-100 um, exactly as CloudCompare).  When the reference
    coordinates are exact in single precision (CloudCompare's own input) the points are centred
    in single precision as CloudCompare does.  ``exact_fit=True`` gives the exact least-squares
    quadric instead (Cholesky, double).

    Agreement with CloudCompare 2.11.3 on the presets (0.84-0.93 M points each way, README):
    ``SPHERE 0.3`` 99.99-100 % of the points within 0.1 mm, means within 1 um.  Where the two
    part: CloudCompare leaves a sphere's points unsorted yet reads the last as the farthest, and
    fits no model when that one is Q itself (then the plain distance; rare with 0.3 m spheres,
    about 1 % of the points with 5 cm ones); ours always fits.  And in sparse spheres (6-10
    points) the fit is so ill-conditioned that the order of the sums decides it.  ``KNN 12``:
    99.6-99.9 % within 0.1 mm; the others are neighbourhoods whose conjugate gradient stops
    within rounding of its threshold, one or more iterations apart in the two (at the points that
    differ, one of the two has the converged fit, on either side).

    On decks and flanges 0.2-0.3 m thick a 0.3 m sphere holds both faces, its quadric lies
    between them, and the distance falls back towards the plain |PQ|: that is the paper's metric
    as CloudCompare computes it, and ours does the same.

    With numba the spheres are gathered from a grid (:meth:`PointIndex.grid`) and fitted in
    compiled loops; without, from the kd-tree as (M, K) tables for the numpy fit (the same
    neighbours and model; on 0.3 m spheres 3.5-7 minutes a million points instead of 5 s).

    ``index`` may be a prebuilt :class:`PointIndex` of ``ref`` (``ref`` is then not read), and
    ``nearest`` the (distances, indices) that ``nn_distance(query, ref, index=index,
    return_index=True)`` gave, to skip that search.  The neighbour searches run on all cores
    (OpenMP); ``workers`` sets the threads of the compiled fits (-1: all).  ``return_nn`` also
    returns the plain nearest-neighbour distances.
    """
    query = as_points(query, "query")
    if k is None and (radius is None or radius <= 0):
        raise ValueError("give a neighbour count k or a positive radius")
    if index is None:
        index = PointIndex(ref)
    report(progress, stage, 0.0)
    d_nn, nearest = _nearest_ranks(index, query, nearest)
    report(progress, stage, 0.2)
    jit = compiled.available() and not exact_fit
    if jit and not compiled.loaded():
        report(progress, "loading the compiled quadric fits (the first run ever compiles them, "
                         "about 10 s)", 0.0)
    if jit and k is None and max_neighbours is None:
        g, axis, coef, valid, model = _sphere_models(index, nearest, radius, workers, progress,
                                                     stage)
    else:
        g, axis, coef, valid, model = _table_models(index, nearest, k, radius, max_neighbours,
                                                    jit, exact_fit, workers, progress, stage)
    out = _lowered_by_models(query, d_nn, model, g, axis, coef, valid, jit)
    report(progress, stage, 1.0)
    return (out, d_nn) if return_nn else out


def _nearest_ranks(index: PointIndex, query: np.ndarray, nearest):
    """(distances (N,) to the nearest reference point of each query point, that point's rank in
    ``index.sorted``): searched, or from the (distances, indices) ``nearest`` given."""
    if nearest is None:
        return index.nearest(query, sorted_indices=True)
    d_nn, i_nn = (np.asarray(a) for a in nearest)
    if d_nn.shape != (len(query),) or i_nn.shape != (len(query),):
        raise ValueError("nearest must hold one distance and one index per query point")
    return d_nn, index.rank[i_nn]


def _lowered_by_models(query, d_nn, model, g, axis, coef, valid, jit: bool) -> np.ndarray:
    """The plain distances ``d_nn`` (N,), lowered to each query point's height distance from its
    model ``model[i]`` where that model is valid and nearer (a new array)."""
    out = d_nn.copy()
    if jit:
        compiled.height_distances(query, model, g, axis, coef, valid, out)
        return out
    for start in range(0, len(query), CHUNK * 4):
        sl = slice(start, start + CHUNK * 4)
        j = model[sl]
        dm = _height_distance(query[sl], g[j], axis[j], coef[j])
        keep = valid[j] & (dm < out[sl])
        out[sl][keep] = dm[keep]
    return out


def _single_precision(points: np.ndarray) -> np.ndarray | None:
    """``points`` in float32 when they are exact in single precision (CloudCompare's own input):
    the fits then centre them in single precision too, as CloudCompare does, so that its
    early-stopped fit is reproduced; else None."""
    p32 = points.astype(np.float32)
    return p32 if np.array_equal(p32, points) else None


def _one_model_each(nearest: np.ndarray, n: int):
    """(centres, model): the distinct nearest points in ascending order, and for every query point
    the row of its nearest point among them (one model per distinct nearest point)."""
    used = np.zeros(n, dtype=bool)
    used[nearest] = True
    return np.flatnonzero(used), (np.cumsum(used) - 1)[nearest]


def _empty_models(m: int):
    return (np.empty((m, 3)), np.empty(m, dtype=np.int64), np.empty((m, 6)),
            np.empty(m, dtype=bool))


def _sphere_models(index: PointIndex, nearest, radius, workers, progress, stage):
    """Compiled models of whole spheres (every neighbour within ``radius``), gathered from the
    index's grid in grid order."""
    grid = index.grid(radius)
    centres, model = _one_model_each(grid.rank[nearest], len(index))
    ref_single = _single_precision(grid.points)
    g, axis, coef, valid = _empty_models(len(centres))
    for start in range(0, len(centres), FIT_BATCH):
        r = slice(start, start + FIT_BATCH)
        g[r], axis[r], coef[r], valid[r] = compiled.fit_quadric_spheres(
            grid, ref_single, centres[r], radius, workers)
        report(progress, stage, 0.2 + 0.75 * min(start + FIT_BATCH, len(centres)) / len(centres))
    return g, axis, coef, valid, model


def _table_models(index, nearest, k, radius, max_neighbours, jit, exact_fit, workers, progress,
                  stage):
    """Models of neighbourhoods gathered as (M, K) tables from the kd-tree (kNN, a capped sphere,
    and whole spheres without numba), fitted in the index's spatial order."""
    centres, model = _one_model_each(nearest, len(index))
    ref = index.sorted
    ref_single = None if exact_fit else _single_precision(ref)
    fit = _compiled_fit(ref, ref_single, workers) if jit else _numpy_fit(ref, ref_single, exact_fit)
    g, axis, coef, valid = _empty_models(len(centres))
    done = 0
    for sub, dist, nbr in _neighbourhoods(index, centres, k, radius, max_neighbours):
        g[sub], axis[sub], coef[sub], valid[sub] = fit(dist, nbr)
        done += len(sub)
        report(progress, stage, 0.2 + 0.75 * done / len(centres))
    return g, axis, coef, valid, model


def _neighbourhoods(index: PointIndex, centres: np.ndarray, k: int | None, radius: float | None,
                    max_neighbours: int | None):
    """(rows of ``centres``, distances, neighbours) tables, at most :data:`TABLE_ENTRIES` entries
    each: the ``k`` nearest of each centre, or its spherical neighbourhood -- every point within
    ``radius`` (inclusive, in double precision as the compiled grid search), or the
    ``max_neighbours`` nearest of them -- gathered adaptively: :data:`SPHERE_FIRST` nearest,
    then 4x more only where the sphere holds more, so that large spheres cost little where they
    are small."""
    if k is not None:
        step = max(1, TABLE_ENTRIES // k)
        for s in range(0, len(centres), step):
            rows = np.arange(s, min(s + step, len(centres)))
            yield (rows, *index.neighbourhoods(centres[rows], k))
        return
    cap = len(index) if max_neighbours is None else max(1, min(int(max_neighbours), len(index)))
    # the single-precision tree's bound is loosened, the exact test follows in _within
    loose = radius * (1 + 1e-5) + 1e-5
    todo = [(np.arange(len(centres)), cap if cap <= 2 * SPHERE_FIRST else SPHERE_FIRST)]
    while todo:
        rows, kk = todo.pop()
        step = max(1, TABLE_ENTRIES // kk)
        for s in range(0, len(rows), step):
            sub = rows[s:s + step]
            dist, nbr = index.neighbourhoods(centres[sub], kk, radius=loose)
            full = np.isfinite(dist[:, -1]) if kk < cap else np.zeros(len(sub), dtype=bool)
            if (~full).any():
                yield (sub[~full], *_within(index, centres[sub[~full]], dist[~full], nbr[~full],
                                            radius))
            if full.any():
                todo.append((sub[full], min(cap, kk * 4)))


def _within(index: PointIndex, centres, dist, nbr, radius: float):
    """The neighbours of a table that lie within ``radius`` of their centre in double precision
    (squared distance <= radius^2, as the compiled grid search decides), still nearest first with
    the missing ones (inf) at the end."""
    ref = index.sorted
    ok = np.isfinite(dist)
    j = np.where(ok, nbr, 0).astype(np.int64)
    d2 = ((ref[j] - ref[centres][:, None, :]) ** 2).sum(axis=-1)
    inside = ok & (d2 <= radius * radius)
    dist = np.where(inside, np.sqrt(d2), np.inf).astype(np.float32)
    bad = np.flatnonzero((inside[:, 1:] & ~inside[:, :-1]).any(axis=1))
    if len(bad):
        o = np.argsort(~inside[bad], axis=1, kind="stable")
        dist[bad] = np.take_along_axis(dist[bad], o, axis=1)
        nbr[bad] = np.take_along_axis(nbr[bad], o, axis=1)
    return dist, nbr


def _compiled_fit(ref, ref_single, workers):
    return lambda dist, nbr: compiled.fit_quadrics(ref, ref_single, dist, nbr, workers)


def _numpy_fit(ref, ref_single, exact_fit):
    ref_t = np.ascontiguousarray(ref.T)
    single_t = None if ref_single is None else np.ascontiguousarray(ref_single.T)

    def fit(dist, nbr):
        parts = [_fit_neighbourhoods(ref, dist[s:s + CHUNK], nbr[s:s + CHUNK], exact_fit, ref_t,
                                     single_t) for s in range(0, len(dist), CHUNK)]
        return tuple(np.concatenate(p) for p in zip(*parts))
    return fit

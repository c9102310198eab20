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

import numpy as np
from scipy.spatial import cKDTree

from ..progress import report

#: Points per batch in the vectorised steps (bounds the temporary memory to a few hundred MB).
CHUNK = 16384

#: Default cap on the neighbours of a spherical neighbourhood (see :func:`quadric_distance`).
MAX_NEIGHBOURS = 32

#: Fewest neighbours CloudCompare fits a quadric to (CC_LOCAL_MODEL_MIN_SIZE[QUADRIC]).
QUADRIC_MIN_POINTS = 6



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
    c = np.floor((points - lo) / size).astype(np.int64)
    return np.lexsort((c[:, 2], c[:, 1], c[:, 0]))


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


def _fit_quadrics(ref: np.ndarray, tree: cKDTree, centres: np.ndarray, *, k: int | None,
                  radius: float | None, max_neighbours: int, workers: int):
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
        return _fit_neighbourhoods(ref, dist, nbr)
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
            g[r], axis[r], coef[r], valid[r] = _fit_neighbourhoods(ref, dist[done], nbr[done])
        rows = rows[full]
        kk = min(cap, kk * 4)
    return g, axis, coef, valid


def _fit_neighbourhoods(ref: np.ndarray, dist: np.ndarray, nbr: np.ndarray):
    """Quadric fits to neighbourhoods given as (M, K) distances (inf = none) and indices."""
    m = len(dist)
    ok = np.isfinite(dist)
    count = ok.sum(axis=1)
    w = ok.astype(np.float64)
    pts = ref[np.where(ok, nbr, 0)]                         # (M, K, 3)
    cnt = np.maximum(count, 1).astype(np.float64)
    g = np.einsum("mk,mki->mi", w, pts) / cnt[:, None]
    x0 = (pts[:, :, 0] - g[:, 0:1]) * w
    x1 = (pts[:, :, 1] - g[:, 1:2]) * w
    x2 = (pts[:, :, 2] - g[:, 2:3]) * w
    del pts
    # least-squares plane normal = smallest eigenvector of the covariance (CC: Jacobi)
    normal = _smallest_eigenvector((x0 * x0).sum(1), (x1 * x1).sum(1), (x2 * x2).sum(1),
                                   (x0 * x1).sum(1), (x0 * x2).sum(1), (x1 * x2).sum(1))
    n2 = normal ** 2
    nx, ny, nz = n2[:, 0], n2[:, 1], n2[:, 2]
    axis = np.where(nx > ny, np.where(nx > nz, 0, 2), np.where(ny > nz, 1, 2))
    u, v, h = _select_uvh(x0, x1, x2, axis[:, None])
    del x0, x1, x2
    uu, uv, vv = u * u, u * v, v * v
    S = lambda arr: arr.sum(axis=1)                          # noqa: E731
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
    coef = _solve_spd6(ata, atb)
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
                     stage: str = "quadric distances"):
    """CloudCompare's cloud-to-cloud distance with a local quadric model (``-MODEL HF``).

    For every compared point P (``query``): its nearest reference point Q; Q's neighbours in
    ``ref`` (the ``k`` nearest when ``k`` is given -- CloudCompare's ``KNN k`` -- else all points
    within ``radius`` metres of Q -- ``SPHERE r``, the paper's 0.3 m -- of which at most
    ``max_neighbours``, the nearest, are used); their least-squares plane; the global axis with the
    largest normal component becomes the height axis h and the other two (u, v) the base plane;
    ``h = a + b u + c v + d u^2 + e uv + f v^2`` fitted by least squares around the neighbours'
    centroid; the distance along h from P to that surface.  The result is
    ``min(|PQ|, model distance)``, unsigned, as in CCCoreLib (the model can only reduce the noise of
    the sampling, never add to it).  Fewer than 6 neighbours: the plain |PQ|.

    The cap on a spherical neighbourhood is for speed: a 0.3 m sphere holds ~1000 points of a 1 cm
    scan, and a quadric over the 32 nearest of them is the same local surface for all but strongly
    curved parts; pass a larger ``max_neighbours`` to get closer to CloudCompare's full sphere.

    One model is fitted per distinct Q (many compared points share one), in batches of
    :data:`CHUNK`.  ``return_nn`` also returns the plain nearest-neighbour distances.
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
    for start in range(0, len(centres), CHUNK):
        sl = slice(start, start + CHUNK)
        g[sl], axis[sl], coef[sl], valid[sl] = _fit_quadrics(
            ref, tree, centres[sl], k=k, radius=radius, max_neighbours=max_neighbours,
            workers=workers)
        report(progress, stage, 0.25 + 0.65 * min(1.0, (start + CHUNK) / len(centres)))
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


def _subdivide(V: np.ndarray, F: np.ndarray, max_edge: float):
    """Split triangles at the midpoint of their longest edge until every edge is <= max_edge.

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


class MeshDistance:
    """A triangle mesh prepared for many exact point-to-surface queries.

    Long triangles (extrusions produce 30 m slivers) are split until no edge is longer than a size
    chosen from the mesh area (about 60,000 pieces at most); a cKDTree on the piece centroids
    proposes every query point's ``k`` nearest pieces; the point's answer is proven exact when no
    other piece's bounding sphere can come closer, and otherwise the point is compared with every
    piece that could -- per class of piece size, so that a few large pieces do not drag in
    thousands of small ones.  The answer is exact (up to rounding).  Cost grows with a point's
    distance from the surface (about 2 d / piece size candidates), so points far from every
    surface are the slow case; ``max_distance`` makes them cheap.
    """

    def __init__(self, V, F, *, target_pieces: int = 20000):
        V = _as_points(V, "vertices")
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        if len(F) == 0:
            raise ValueError("the mesh has no triangles")
        if F.min() < 0 or F.max() >= len(V):
            raise ValueError("face indices out of range")
        p = V[F]
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        total = float(area.sum())
        diag = float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0
        max_edge = max(np.sqrt(4.0 * total / max(target_pieces, len(F))), diag * 1e-4, 1e-6)
        self.vertices, self.faces, self.original = _subdivide(V, F, max_edge)
        t = self.vertices[self.faces]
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
        # size classes: (upper radius, piece indices, tree on their centroids)
        cls = np.floor(np.log2(np.maximum(self.r_max / np.maximum(self.radius, 1e-300), 1.0)))
        cls = np.minimum(cls, 7).astype(np.int64)
        self.classes = []
        for j in np.unique(cls):
            idx = np.nonzero(cls == j)[0]
            self.classes.append((float(self.radius[idx].max()), idx, build_tree(centroid[idx])))
        self.n_faces = len(F)

    def _nearest_k(self, p, k, workers):
        """Exact distance to the best of the k pieces with the nearest centroids; (best, piece,
        k-th centroid distance).  Only pieces whose lower bound (plane distance, bounding sphere)
        beats the nearest piece's distance go through the full point-triangle kernel."""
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
                order = np.lexsort((dd, r))
                rr, first = np.unique(r[order], return_index=True)
                dmin, fmin = dd[order][first], f[order][first]
                better = dmin < best[rr]
                best[rr[better]] = dmin[better]
                best_t[rr[better]] = fmin[better]
        return best, best_t, dk[rows, -1]

    def _refine(self, p, best, best_t, dk, cap, workers):
        """Compare the unresolved points with every piece that could beat their current best."""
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
                order = np.lexsort((dd, o))
                rows, first = np.unique(o[order], return_index=True)
                dmin, tmin = dd[order][first], c[order][first]
                better = dmin < best[rows]
                best[rows[better]] = dmin[better]
                best_t[rows[better]] = tmin[better]

    def distance(self, points, *, max_distance: float | None = None, k: int = 12,
                 return_triangle: bool = False, return_piece: bool = False, workers: int = -1,
                 progress=None, stage: str = "point-to-mesh distances"):
        """Exact distances (N,) from ``points`` to the surface (see :func:`point_to_mesh_distance`)."""
        pts = _as_points(points, "points")
        n = len(pts)
        k = int(max(1, min(k, len(self.faces))))
        out = np.empty(n)
        tri = np.empty(n, dtype=np.int64)
        cap = np.inf if max_distance is None else float(max_distance)
        order = spatial_order(pts) if n > 50000 else np.arange(n)
        step = max(256, PAIR_CHUNK * 8 // k)
        for start in range(0, n, step):
            sel = order[start:start + step]
            p = pts[sel]
            best, best_t, dk = self._nearest_k(p, k, workers)
            # second pass with more candidates for the points the first could not prove exact
            k2 = min(len(self.faces), 4 * k)
            redo = np.nonzero((best > dk - self.r_max) & (dk - self.r_max < cap))[0]
            if len(redo) and k2 > k:
                b2, t2, d2k = self._nearest_k(p[redo], k2, workers)
                best[redo], best_t[redo], dk[redo] = b2, t2, d2k
            self._refine(p, best, best_t, dk, cap, workers)
            out[sel] = np.minimum(best, cap)
            tri[sel] = best_t
            report(progress, stage, min(1.0, (start + step) / n))
        if return_piece:
            return out, tri
        return (out, self.original[tri]) if return_triangle else out

    def closest(self, points, *, progress=None, stage: str = "point-to-mesh distances"):
        """(distances (N,), index of the closest triangle in F (N,), closest points (N, 3))."""
        pts = _as_points(points, "points")
        d, piece = self.distance(pts, return_piece=True, progress=progress, stage=stage)
        q = np.empty_like(pts)
        for s in range(0, len(pts), CHUNK):
            pc = piece[s:s + CHUNK]
            q[s:s + CHUNK] = _closest_on_triangles(pts[s:s + CHUNK], self.a[pc], self.b[pc],
                                                   self.c[pc], return_point=True)[1]
        return d, self.original[piece], q


def point_to_mesh_distance(points, V, F, *, max_distance: float | None = None, k: int = 12,
                           return_triangle: bool = False, progress=None):
    """Exact unsigned distance from every point to a triangle mesh (V (n, 3), F (m, 3)).

    Vectorised: long triangles are split, a cKDTree on the pieces' centroids proposes the ``k``
    nearest, the closest point on each is found with Ericson's region tests, and points whose
    answer is not proven exact by the bounding-sphere bound are checked against every piece that
    could be closer.  ``max_distance`` clips: larger distances come back as ``max_distance`` (and
    cost less).  ``return_triangle`` also returns the index in ``F`` of the closest triangle.
    For many queries on one mesh, build a :class:`MeshDistance` once.
    """
    return MeshDistance(V, F).distance(points, max_distance=max_distance, k=k,
                                       return_triangle=return_triangle, progress=progress)

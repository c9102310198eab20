"""Exact Euclidean distance from points to a triangle mesh (:class:`MeshDistance`,
:func:`point_to_mesh_distance`): the physically meaningful figure when the surface is known as
triangles (a fitted model or a ground-truth mesh).  The fitters use it (a pier cap's candidates are
scored by it) as well as the evaluation, so it lives here, below both.

The distances to point clouds (nearest neighbour, CloudCompare's local quadric) are the
evaluation's: :mod:`bridgetwin_core.evaluation.neighbours` and :mod:`~bridgetwin_core.evaluation.quadric`.

Takes and returns float64 metres; vectorised (no per-point Python loops).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial import cKDTree

from ..progress import report
from .points import as_points
from .sampling import triangle_areas

#: Points per batch in the vectorised steps (bounds the temporary memory to a few hundred MB).
CHUNK = 16384


def _thread_count(workers: int) -> int:
    """Threads for ``workers`` in scipy's convention (-1: every CPU this process may use)."""
    if workers is None or workers < 0:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:                               # pragma: no cover (not Linux)
            return max(1, os.cpu_count() or 1)
    return max(1, int(workers))


def _ckdtree(points: np.ndarray) -> cKDTree:
    """A cKDTree built the fast way (unbalanced, not compacted: ~3x faster to build, same queries)."""
    return cKDTree(np.asarray(points, dtype=np.float64).reshape(-1, 3),
                   balanced_tree=False, compact_nodes=False)


# ----------------------------------------------------------------------------------------------
# exact point-to-triangle distances
# ----------------------------------------------------------------------------------------------

#: Pairs per batch of the point-triangle kernel: small enough for the temporaries to stay in the
#: CPU cache (4-6x faster than one big batch).
PAIR_CHUNK = 16384

#: Points per batch of the grid search of :class:`MeshDistance`.
POINT_BATCH = 4096

#: Point-piece pairs compared at once at most (a batch whose points sit in cells listing many
#: pieces is halved until it fits): the pairs' temporaries are ~200 bytes each, and a batch of
#: points in a crowded cell (a face meshed into thousands of slivers) once asked for 11 GiB.
PAIR_BATCH = 1_000_000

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
    vectorised.  Returns the squared distances (M,) (and the closest points (M, 3))."""
    ab = b - a
    ac = c - a
    s, t = _region_weights(p, a, b, c, ab, ac)
    bad = ~(np.isfinite(s) & np.isfinite(t))
    if bad.any():                                          # degenerate triangle = its three edges
        s[bad] = 0.0
        t[bad] = 0.0
    q = a + s[:, None] * ab + t[:, None] * ac
    r = p - q
    d2q = np.einsum("ij,ij->i", r, r)
    if bad.any():
        rows = np.nonzero(bad)[0]
        d2q[rows], q[rows] = _closest_on_edges(p[rows], a[rows], b[rows], c[rows])
    return (d2q, q) if return_point else d2q


def _region_weights(p, a, b, c, ab, ac):
    """(s, t) (M,): the closest point of each triangle is ``a + s ab + t ac`` (Ericson's Voronoi
    regions of the vertices, edges and face); not finite for a degenerate triangle."""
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
    return s, t


def _closest_on_edges(p, a, b, c):
    """(squared distances (M,), closest points (M, 3)) of points p to the three edges of the
    (degenerate) triangles (a, b, c)."""
    best_d, best_q = None, None
    for s0, s1 in ((a, b), (b, c), (c, a)):
        e = s1 - s0
        ee = np.einsum("ij,ij->i", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.clip(np.einsum("ij,ij->i", p - s0, e) / ee, 0.0, 1.0)
        u = np.where(ee > 0, u, 0.0)
        qq = s0 + u[:, None] * e
        dd = np.einsum("ij,ij->i", p - qq, p - qq)
        if best_d is None:
            best_d, best_q = dd, qq
        else:
            take = dd < best_d
            best_d = np.where(take, dd, best_d)
            best_q = np.where(take[:, None], qq, best_q)
    return best_d, best_q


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
        total = float(triangle_areas(V, F).sum())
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
        self.tree = _ckdtree(centroid)
        cls = np.floor(np.log2(np.maximum(self.r_max / np.maximum(self.radius, 1e-300), 1.0)))
        cls = np.minimum(cls, 7).astype(np.int64)
        self.classes = []
        for j in np.unique(cls):
            idx = np.nonzero(cls == j)[0]
            self.classes.append((float(self.radius[idx].max()), idx, _ckdtree(centroid[idx])))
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
        if total > PAIR_BATCH and len(p) > 1:        # each point's answer is its own: halve
            mid = len(p) // 2
            self.search(p[:mid], cell[:mid], best2[:mid], best_piece[:mid])
            self.search(p[mid:], cell[mid:], best2[mid:], best_piece[mid:])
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
        V = as_points(V, "vertices")
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        if len(F) == 0:
            raise ValueError("the mesh has no triangles")
        if F.min() < 0 or F.max() >= len(V):
            raise ValueError("face indices out of range")
        used = np.unique(F)
        self.V, self.F = V, F
        area = float(triangle_areas(V, F).sum())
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
        for li in range(self._n_levels()):
            todo = self._search_level(li, pts, todo, cap, best2, piece, level, workers, progress,
                                      stage)
            if not len(todo):
                break
        if len(todo) and len(todo) * self.n_faces <= BRUTE_PAIRS:
            self._search_every_triangle(pts, todo, best2, piece, level)
        elif len(todo):
            self._search_spheres(pts, todo, cap, k, workers, best2, piece, level)
        report(progress, stage, 1.0)
        return best2, piece, level

    def _search_level(self, li, pts, todo, cap, best2, piece, level, workers, progress, stage):
        """Search the points ``todo`` among the pieces of level ``li`` (``best2``, ``piece``,
        ``level`` updated in place); returns the points still unresolved."""
        lev = self._level(li)
        cell = lev.cell_of(pts[todo])
        if li == 0:                       # visit cell by cell (cache) and in batches
            order = np.argsort(cell, kind="stable")
            todo, cell = todo[order], cell[order]
        b2 = best2[todo]
        pc = np.zeros(len(todo), dtype=np.int64)
        improved_before = b2.copy()
        step = max(1024, POINT_BATCH)

        def run(s):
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
        # resolved: the answer is within the margin, or clipped (margin past the cap and a
        # triangle already known)
        done = (b2 <= lev.margin ** 2) | ((lev.margin >= cap) & np.isfinite(b2))
        return todo[~done]

    def _search_every_triangle(self, pts, todo, best2, piece, level):
        """A few far points: every triangle, with the same lower-bound pruning (in place)."""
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

    def _search_spheres(self, pts, todo, cap, k, workers, best2, piece, level):
        """Many far points: bounding spheres of pieces on a cKDTree (in place)."""
        if self._sphere is None:
            self._sphere = _SphereSearch(self.V, self.F, self.target_pieces)
        for s in range(0, len(todo), CHUNK):
            t = todo[s:s + CHUNK]
            d, tri = self._sphere.distance(pts[t], cap, k, workers)
            better = d * d < best2[t]
            best2[t[better]] = d[better] ** 2
            piece[t[better]] = tri[better]
            level[t[better]] = -1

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
        pts = as_points(points, "points")
        cap = np.inf if max_distance is None else float(max_distance)
        best2, piece, level = self._search(pts, cap, k, workers, progress, stage)
        out = np.minimum(np.sqrt(best2), cap)
        return (out, self._triangle(piece, level)) if return_triangle else out

    def closest(self, points, *, progress=None, stage: str = "point-to-mesh distances"):
        """(distances (N,), index of the closest triangle in F (N,), closest points (N, 3))."""
        pts = as_points(points, "points")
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

"""Stray-point removal for labelled clusters, applied by twin() before every fitter.

Real (and the synthetic) scans put a few points where no surface is: *mixed pixels* (a return
averaged between a foreground edge and the background, anywhere along the ray between them) and
segmentation slips (points of another component a little beyond the junction).  A concave hull
contains every point, so one stray point 0.5 m off a pier cap makes a spike of 0.5 m.

:func:`find_outliers` is a vectorised voxel-pyramid filter (no kNN over the whole cloud):

1. **pyramid**: voxels of ``min_cell`` * 2^L (2 cm ... 64 cm), one sort of the points and then of
   the (fewer) occupied voxels per level;
2. **local scale**: per top voxel (0.64 m; a nearly empty one takes its 3x3x3 block) the finest
   level at which at most ``lonely_share`` of its points are alone in their voxel: the region's own
   scale, so a sparsely scanned region is tested at a coarser scale than a dense one;
3. **isolation**: a point alone in its voxel at its region's level with fewer than
   ``min_neighbours`` points (itself included) in the voxel's 3x3x3 block is isolated (a mixed
   pixel hanging off the surface); only those few voxels are looked up;
4. **detached pieces**: the top voxels still holding points are joined when they touch (26
   neighbours); pieces holding less than ``min_component`` of the points and fewer than
   ``max_component_points`` are dropped (small groups away from the main body).

Sparse regions (measured: >= 90-95 % of a 5x sparser patch kept) and thin parts keep their points.
A stray point within about one region cell of a surface cannot be told from it and is kept.
About 0.1-0.3 s per million points (noisy machine).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OutlierResult", "find_outliers", "remove_outliers", "outlier_summary"]

#: Finest voxel of the pyramid (m): below it scanner noise, not isolation, decides.
MIN_CELL = 0.02
#: Pyramid levels (cells MIN_CELL * 2^L; the top one, 0.64 m, also joins detached pieces).
LEVELS = 6
#: A region is dense at a level when at most this share of its points is lonely there.
LONELY_SHARE = 0.1
#: A point alone in its voxel is lonely; with fewer points than this in its 3x3x3 block (itself
#: included), isolated.
MIN_NEIGHBOURS = 3
#: A top voxel holding this many points decides its level alone (else its 3x3x3 block).
OWN_VOXEL_POINTS = 8
#: Pieces holding less than this share of the cluster's points are dropped...
MIN_COMPONENT = 0.02
#: ...when they also hold fewer points than this.
MAX_COMPONENT_POINTS = 2000

_OFFSETS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                     if (dx, dy, dz) != (0, 0, 0)], dtype=np.int64)


@dataclass
class OutlierResult:
    """Which points of a cluster are kept, and why the others were not."""

    keep: np.ndarray          # (N,) bool
    isolated: int             # points dropped as isolated (mixed pixels)
    detached: int             # points dropped in small pieces away from the main body
    spacing: float            # median isolation-test cell of the points (m): ~2-4 local spacings

    @property
    def removed(self) -> int:
        return int(self.isolated + self.detached)


def _keys(ijk: np.ndarray, dims: np.ndarray) -> np.ndarray:
    return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]


def _voxelise(points: np.ndarray, lo: np.ndarray, cell: float):
    """Voxel keys of ``points`` (offset by one cell so neighbour keys never wrap) and the dims."""
    ijk = ((points - lo) * (1.0 / cell)).astype(np.int64) + 1
    dims = ijk.max(axis=0) + 2
    return ijk, dims


def _block_counts(uniq: np.ndarray, counts: np.ndarray, query: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Points in the 3x3x3 block around each voxel key of ``query`` (sorted ``uniq`` with ``counts``)."""
    total = np.zeros(len(query), dtype=np.int64)
    if len(query) == 0:
        return total
    m = len(uniq)
    steps = (_OFFSETS[:, 0] * dims[1] + _OFFSETS[:, 1]) * dims[2] + _OFFSETS[:, 2]
    for step in steps:
        nk = query + step
        pos = np.searchsorted(uniq, nk)
        pos[pos >= m] = m - 1
        hit = uniq[pos] == nk
        total += np.where(hit, counts[pos], 0)
    return total


def _components(uniq: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Connected components (26-neighbourhood) of the occupied voxels ``uniq`` (sorted keys)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(uniq)
    rows, cols = [np.arange(m)], [np.arange(m)]
    for off in _OFFSETS[:13]:                 # half of the 26 neighbours: the graph is undirected
        nk = uniq + (off[0] * dims[1] + off[1]) * dims[2] + off[2]
        pos = np.searchsorted(uniq, nk)
        pos[pos >= m] = m - 1
        hit = uniq[pos] == nk
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(m, m)).tocsr()
    return connected_components(graph, directed=False)[1]


def find_outliers(points: np.ndarray, *, min_cell: float = MIN_CELL, levels: int = LEVELS,
                  lonely_share: float = LONELY_SHARE, min_neighbours: int = MIN_NEIGHBOURS,
                  min_component: float = MIN_COMPONENT,
                  max_component_points: int = MAX_COMPONENT_POINTS) -> OutlierResult:
    """Classify the stray points of one cluster's ``points`` (N, 3); see the module docstring.

    Returns an :class:`OutlierResult` whose ``keep`` mask selects the points to fit.  Clusters of
    fewer than 50 points are returned untouched.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if n < 50 or not np.all(np.isfinite(pts)):
        return OutlierResult(np.ones(n, dtype=bool), 0, 0, 0.0)
    lo = pts.min(axis=0)
    # voxel pyramid: level L has cells of min_cell * 2^L; one sort of the points, then of the
    # (fewer) occupied voxels per level
    ijk = ((pts - lo) * (1.0 / min_cell)).astype(np.int64)
    pyramid = []                       # per level: (unique ijk, counts, point -> voxel index)
    point_vox = None
    cur = ijk
    cur_counts = None
    for L in range(levels):
        if L > 0:
            cur = pyramid[-1][0] >> 1
        dims = cur.max(axis=0) + 1
        key = (cur[:, 0] * dims[1] + cur[:, 1]) * dims[2] + cur[:, 2]
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        if L == 0:
            counts = np.bincount(inv)
            point_vox = inv
        else:
            counts = np.bincount(inv, weights=pyramid[-1][1]).astype(np.int64)
            point_vox = inv[point_vox]
        pyramid.append((cur[first], counts, point_vox))
    top_ijk, top_counts, top_of_point = pyramid[-1]
    n_top = len(top_counts)
    # the share of lonely points (own voxel holds fewer than min_neighbours) per top voxel and level
    lonely = np.empty((levels, n_top))
    for L, (_, counts, pv) in enumerate(pyramid):
        lonely[L] = np.bincount(top_of_point, weights=(counts[pv] < 2),
                                minlength=n_top) / top_counts
    # smooth over the top voxel's 3x3x3 block (a stray point's own top voxel can be nearly empty)
    dims_t = top_ijk.max(axis=0) + 3
    tkey = _keys(top_ijk + 1, dims_t)
    order = np.argsort(tkey)
    tkey_s = tkey[order]
    w_sum = top_counts.astype(np.float64).copy()
    l_sum = lonely * top_counts
    steps = (_OFFSETS[:, 0] * dims_t[1] + _OFFSETS[:, 1]) * dims_t[2] + _OFFSETS[:, 2]
    for step in steps:
        nk = tkey + step
        pos = np.searchsorted(tkey_s, nk)
        pos[pos >= n_top] = n_top - 1
        hit = tkey_s[pos] == nk
        j = order[pos[hit]]
        w_sum[hit] += top_counts[j]
        l_sum[:, hit] += lonely[:, j] * top_counts[j]
    lonely_block = l_sum / w_sum
    # a well-filled top voxel speaks for itself (a sparse patch beside a dense surface keeps its
    # own, coarser level); a nearly empty one (a stray point) takes its block's
    own = top_counts >= OWN_VOXEL_POINTS
    lonely_block[:, own] = lonely[:, own]
    # the finest level at which the region is dense (few lonely points)
    dense = lonely_block <= lonely_share
    dense[-1] = True
    region_level = np.argmax(dense, axis=0)
    level = region_level[top_of_point]

    isolated = np.zeros(n, dtype=bool)
    for L in np.unique(level):
        uijk, counts, pv = pyramid[L]
        mine = np.flatnonzero((level == L) & (counts[pv] < min_neighbours))
        if not len(mine):
            continue
        dims = uijk.max(axis=0) + 3
        ukey = _keys(uijk + 1, dims)          # sorted already (np.unique order), offset by one
        cvox, cinv = np.unique(pv[mine], return_inverse=True)
        total = counts[cvox] + _block_counts(ukey, counts, ukey[cvox], dims)
        isolated[mine[total[cinv.reshape(-1)] < min_neighbours]] = True

    # detached pieces among the top voxels that keep points
    kept_cnt = np.bincount(top_of_point[~isolated], minlength=n_top)
    occupied = np.flatnonzero(kept_cnt > 0)
    detached = np.zeros(n, dtype=bool)
    if len(occupied) > 1:
        okey = tkey[occupied]
        o = np.argsort(okey)
        comp = np.empty(len(occupied), dtype=np.int64)
        comp[o] = _components(okey[o], dims_t)
        sizes = np.bincount(comp, weights=kept_cnt[occupied])
        n_kept = float(sizes.sum())
        small = (sizes < min_component * n_kept) & (sizes < max_component_points)
        small[np.argmax(sizes)] = False
        if np.any(small):
            bad_vox = np.zeros(n_top, dtype=bool)
            bad_vox[occupied[small[comp]]] = True
            detached = bad_vox[top_of_point] & ~isolated
    keep = ~(isolated | detached)
    cell = min_cell * 2.0 ** level
    return OutlierResult(keep, int(isolated.sum()), int(detached.sum()), float(np.median(cell)))


def remove_outliers(points: np.ndarray, **kwargs) -> tuple[np.ndarray, OutlierResult]:
    """``(points[keep], result)`` for :func:`find_outliers` (same keyword arguments)."""
    res = find_outliers(points, **kwargs)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return (pts if res.removed == 0 else pts[res.keep]), res


def outlier_summary(name: str, res: OutlierResult) -> str:
    """Compact one-line record: ``"pier_2: 9 stray points removed (9 isolated, 0 detached)"``."""
    return (f"{name}: {res.removed} stray point{'s' if res.removed != 1 else ''} removed "
            f"({res.isolated} isolated, {res.detached} detached)")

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
Everything after one sort of the points runs on occupied voxels: about 0.1-0.2 s per million
points (noisy machine).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.points import col_max, col_min
from ..voxels import occupied_components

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


def _group(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Equal keys grouped: (group of each element, one element per group, group sizes); the
    groups are numbered in ascending key order (as ``np.unique``), with one unstable sort."""
    n = len(key)
    order = np.argsort(key)
    sk = key[order]
    head = np.empty(n, dtype=bool)
    head[0] = True
    np.not_equal(sk[1:], sk[:-1], out=head[1:])
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.cumsum(head) - 1
    starts = np.flatnonzero(head)
    return inv, order[starts], np.diff(np.append(starts, n))


def _block_counts(uniq: np.ndarray, counts: np.ndarray, query: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Points in the 3x3x3 block around each voxel key of ``query`` (sorted ``uniq`` with ``counts``),
    the voxel itself excluded.  Keys are offset by one cell (no wrap): the three voxels of a
    column (dz = -1, 0, 1) are consecutive keys, so 9 range sums over a prefix sum do it."""
    total = np.zeros(len(query), dtype=np.int64)
    if len(query) == 0:
        return total
    prefix = np.concatenate([[0], np.cumsum(counts)])
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            centre = query + (dx * dims[1] + dy) * dims[2]
            lo = np.searchsorted(uniq, centre - 1, side="left")
            hi = np.searchsorted(uniq, centre + 1, side="right")
            total += prefix[hi] - prefix[lo]
    pos = np.searchsorted(uniq, query)
    return total - counts[np.minimum(pos, len(uniq) - 1)] * (uniq[np.minimum(pos, len(uniq) - 1)] == query)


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
    pyr = _Pyramid.of(pts, min_cell, levels)
    tkey, dims_t = pyr.top_keys()
    region_level = _region_levels(pyr, tkey, dims_t, lonely_share)
    level0 = region_level[pyr.to_top[0]]             # per level-0 voxel
    isolated0 = _isolated(pyr, region_level, level0, min_neighbours)
    detached0 = _detached(pyr, isolated0, tkey, dims_t, min_component, max_component_points)
    counts0 = pyr.counts[0]
    keep = ~(isolated0 | detached0)[pyr.point_vox]
    return OutlierResult(keep, int(counts0[isolated0].sum()), int(counts0[detached0].sum()),
                         _median_cell(level0, counts0, n, min_cell, levels))


@dataclass
class _Pyramid:
    """Occupied voxels of one point set at ``levels`` sizes (min_cell x 2**L).

    Per level L: ``uijk[L]`` (V_L, 3) voxel indices (sorted keys), ``counts[L]`` (V_L,) points;
    ``up[L]`` maps a level-L voxel to its level-(L+1) voxel, ``to_top[L]`` to its top voxel;
    ``point_vox`` (N,) maps a point to its level-0 voxel; ``top0`` (3,) is the largest level-0
    index per axis."""

    point_vox: np.ndarray
    uijk: list[np.ndarray]
    counts: list[np.ndarray]
    up: list[np.ndarray]
    to_top: list[np.ndarray]
    top0: np.ndarray

    @classmethod
    def of(cls, pts: np.ndarray, min_cell: float, levels: int) -> "_Pyramid":
        # Everything runs on occupied voxels, not points: the points are sorted once (level 0,
        # min_cell voxels) and every coarser level is built from the level below's voxels.
        scaled = pts - col_min(pts)
        scaled *= 1.0 / min_cell                         # in place: one temporary (same bits)
        ijk = scaled.astype(np.int64)
        del scaled
        top0 = col_max(ijk)                             # the largest index per axis at level 0
        point_vox, first, counts0 = _group(_keys(ijk, top0 + 1))   # point -> level-0 voxel
        uijk = [ijk[first]]
        counts = [counts0]
        up = []
        for L in range(1, levels):
            cur = uijk[-1] >> 1
            inv, first, _ = _group(_keys(cur, (top0 >> L) + 1))
            up.append(inv)
            uijk.append(cur[first])
            counts.append(np.bincount(inv, weights=counts[-1], minlength=len(first)).astype(np.int64))
        to_top = [None] * levels
        to_top[-1] = np.arange(len(counts[-1]))
        for L in range(levels - 2, -1, -1):
            to_top[L] = to_top[L + 1][up[L]]
        return cls(point_vox=point_vox, uijk=uijk, counts=counts, up=up, to_top=to_top, top0=top0)

    def top_keys(self) -> tuple[np.ndarray, np.ndarray]:
        """Keys of the top voxels offset by one (room for the 3x3x3 block) and their grid dims."""
        dims_t = (self.top0 >> (len(self.counts) - 1)) + 3
        return _keys(self.uijk[-1] + 1, dims_t), dims_t


def _region_levels(pyr: _Pyramid, tkey: np.ndarray, dims_t: np.ndarray, lonely_share: float
                   ) -> np.ndarray:
    """Per top voxel, the finest level at which its region is dense (few lonely points)."""
    levels = len(pyr.counts)
    top_counts = pyr.counts[-1]
    n_top = len(top_counts)
    # the share of lonely points (alone in their voxel) per top voxel and level
    lonely = np.empty((levels, n_top))
    for L in range(levels):
        lonely[L] = np.bincount(pyr.to_top[L][pyr.counts[L] < 2], minlength=n_top) / top_counts
    # smooth over the top voxel's 3x3x3 block (a stray point's own top voxel can be nearly empty)
    order_t = np.argsort(tkey)
    tkey_s = tkey[order_t]
    w_sum = top_counts.astype(np.float64).copy()
    l_sum = lonely * top_counts
    steps = (_OFFSETS[:, 0] * dims_t[1] + _OFFSETS[:, 1]) * dims_t[2] + _OFFSETS[:, 2]
    for step in steps:
        nk = tkey + step
        pos = np.searchsorted(tkey_s, nk)
        pos[pos >= n_top] = n_top - 1
        hit = tkey_s[pos] == nk
        j = order_t[pos[hit]]
        w_sum[hit] += top_counts[j]
        l_sum[:, hit] += lonely[:, j] * top_counts[j]
    lonely_block = l_sum / w_sum
    # a well-filled top voxel speaks for itself (a sparse patch beside a dense surface keeps its
    # own, coarser level); a nearly empty one (a stray point) takes its block's
    own = top_counts >= OWN_VOXEL_POINTS
    lonely_block[:, own] = lonely[:, own]
    dense = lonely_block <= lonely_share
    dense[-1] = True
    return np.argmax(dense, axis=0)


def _isolated(pyr: _Pyramid, region_level: np.ndarray, level0: np.ndarray, min_neighbours: int
              ) -> np.ndarray:
    """Per level-0 voxel: whether its points are isolated (fewer than ``min_neighbours`` points
    in the 3x3x3 block of voxels of its region's level)."""
    isolated0 = np.zeros(len(pyr.counts[0]), dtype=bool)
    for L in np.unique(region_level):
        cnt = pyr.counts[L]
        cand = np.flatnonzero((cnt < min_neighbours) & (region_level[pyr.to_top[L]] == L))
        if not len(cand):
            continue
        dims = (pyr.top0 >> L) + 3
        ukey = _keys(pyr.uijk[L] + 1, dims)          # sorted (np.unique order), offset by one
        total = cnt[cand] + _block_counts(ukey, cnt, ukey[cand], dims)
        bad = np.zeros(len(cnt), dtype=bool)
        bad[cand[total < min_neighbours]] = True
        mine = np.flatnonzero(level0 == L)
        sub = mine                                   # the level-0 voxels of this level only
        for j in range(L):
            sub = pyr.up[j][sub]
        isolated0[mine] = bad[sub]
    return isolated0


def _detached(pyr: _Pyramid, isolated0: np.ndarray, tkey: np.ndarray, dims_t: np.ndarray,
              min_component: float, max_component_points: int) -> np.ndarray:
    """Per level-0 voxel: whether it is in a small detached piece among the top voxels that
    keep points (not the largest piece; under ``min_component`` of the kept points and under
    ``max_component_points``)."""
    counts0, to_top0 = pyr.counts[0], pyr.to_top[0]
    n_top = len(pyr.counts[-1])
    kept_cnt = np.bincount(to_top0, weights=np.where(isolated0, 0, counts0),
                           minlength=n_top).astype(np.int64)
    occupied = np.flatnonzero(kept_cnt > 0)
    detached0 = np.zeros(len(counts0), dtype=bool)
    if len(occupied) <= 1:
        return detached0
    okey = tkey[occupied]
    o = np.argsort(okey)
    comp = np.empty(len(occupied), dtype=np.int64)
    comp[o] = occupied_components(okey[o], dims_t)
    sizes = np.bincount(comp, weights=kept_cnt[occupied])
    n_kept = float(sizes.sum())
    small = (sizes < min_component * n_kept) & (sizes < max_component_points)
    small[np.argmax(sizes)] = False
    if np.any(small):
        bad_vox = np.zeros(n_top, dtype=bool)
        bad_vox[occupied[small[comp]]] = True
        detached0 = bad_vox[to_top0] & ~isolated0
    return detached0


def _median_cell(level0: np.ndarray, counts0: np.ndarray, n: int, min_cell: float,
                 levels: int) -> float:
    """Median over the points of their isolation-test cell, from per-voxel levels and counts."""
    cum = np.cumsum(np.bincount(level0, weights=counts0, minlength=levels))
    mid = [n // 2] if n % 2 else [n // 2 - 1, n // 2]
    lv = np.searchsorted(cum, np.asarray(mid, dtype=np.float64), side="right")
    return float(np.mean(min_cell * 2.0 ** lv))


def remove_outliers(points: np.ndarray, **kwargs) -> tuple[np.ndarray, OutlierResult]:
    """``(points[keep], result)`` for :func:`find_outliers` (same keyword arguments)."""
    res = find_outliers(points, **kwargs)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return (pts if res.removed == 0 else pts[res.keep]), res


def outlier_summary(name: str, res: OutlierResult) -> str:
    """Compact one-line record: ``"pier_2: 9 stray points removed (9 isolated, 0 detached)"``."""
    return (f"{name}: {res.removed} stray point{'s' if res.removed != 1 else ''} removed "
            f"({res.isolated} isolated, {res.detached} detached)")

"""A nearest-neighbour index of a point cloud: built once, queried for every distance.

:class:`PointIndex` keeps the cloud in spatial (voxel by voxel) order and two kd-trees over it
(pykdtree, whose queries run on every core through OpenMP):

* a double-precision tree for nearest-neighbour distances -- exact, the same neighbour and the same
  distance as ``scipy.spatial.cKDTree``;
* a single-precision tree, built on first use, for the neighbourhoods of the local models: about
  twice as fast, and the neighbours it returns differ from the exact ones only where two
  distances agree to single precision (CloudCompare's octree keeps single-precision coordinates
  throughout).

Queries run in spatial order too, which keeps the tree nodes they visit in the cache: 3-4x faster
than scan order on a million points.

For the spheres of the local models (every point within a radius, the paper's 0.3 m holds ~100
points of these scans) a kd-tree's k-nearest search is the wrong tool: :meth:`PointIndex.grid`
adds a uniform grid of cells of half the radius, the points sorted cell by cell, which the
compiled sphere fits (:func:`.compiled.fit_quadric_spheres`) scan directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pykdtree.kdtree import KDTree

from ..geometry.points import as_points
from . import compiled

#: Points per leaf of the kd-trees (32 was the fastest of 16/32/64 for 1 M points, k = 1 and 12).
LEAF_SIZE = 32

#: Below this many query points the spatial sort costs more than it saves.
SORT_MIN = 50000

#: Above this many neighbours per query :meth:`PointIndex.neighbourhoods` uses scipy's tree.
LARGE_K = 64

#: Grid cells per sphere radius of :meth:`PointIndex.grid`.
GRID_CELLS_PER_RADIUS = 2

#: At most this many grid cells per point (larger cells for sparse clouds in a big box).
GRID_CELLS_PER_POINT = 8


@dataclass
class SphereGrid:
    """A point cloud sorted cell by cell on a uniform grid (see :meth:`PointIndex.grid`).

    ``points`` (N, 3) float64 in grid order, ``rank`` (N,) the grid position of each point of
    :attr:`PointIndex.sorted`; cell ``(i, j, k)`` (x-major, ``lo`` + ``cell`` * index) holds
    ``points[starts[c]:starts[c + 1]]`` with ``c = (i * dims[1] + j) * dims[2] + k``."""

    points: np.ndarray
    rank: np.ndarray
    starts: np.ndarray
    lo: np.ndarray
    dims: np.ndarray
    cell: float


def spatial_order(points: np.ndarray, cells: int = 64) -> np.ndarray:
    """A permutation that visits ``points`` voxel by voxel (``cells`` voxels along the longest
    side), in index order within a voxel: queries in this order touch tree nodes that are
    already in the cache."""
    return compiled.voxel_order(points, cells)


class PointIndex:
    """Nearest neighbours and neighbourhoods in a fixed cloud of (N, 3) points (metres).

    >>> index = PointIndex(reference)
    >>> d, i = index.nearest(query)                  # distance to, and index of, the nearest point

    Indices returned by :meth:`nearest` are into the ``points`` given; :meth:`neighbourhoods`
    works in the index's own spatial order (``index.sorted``, ``index.order[j]`` is the given
    index of sorted point ``j``), which is what the local-model fits read from.
    """

    def __init__(self, points, *, leaf_size: int = LEAF_SIZE):
        self.points = as_points(points, "points")
        if len(self.points) == 0:
            raise ValueError("a point index needs at least one point")
        self.order = spatial_order(self.points)
        self.sorted = np.ascontiguousarray(self.points[self.order])
        self.leaf_size = int(leaf_size)
        self._tree = KDTree(self.sorted, leafsize=self.leaf_size)
        self._tree32 = None
        self._sorted32 = None
        self._rank = None
        self._grids = {}
        self._tree_large = None

    def __len__(self) -> int:
        return len(self.points)

    @property
    def rank(self) -> np.ndarray:
        """Where each given point sits in :attr:`sorted` (the inverse of :attr:`order`)."""
        if self._rank is None:
            self._rank = np.empty(len(self.order), dtype=np.int64)
            self._rank[self.order] = np.arange(len(self.order))
        return self._rank

    def grid(self, radius: float) -> SphereGrid:
        """The points on a grid for sphere searches of ``radius`` metres (built once per radius,
        compiled: needs :func:`.compiled.available`).  Cells are ``radius`` / 2, larger when that
        would give more than :data:`GRID_CELLS_PER_POINT` cells per point."""
        radius = float(radius)
        if radius not in self._grids:
            pts = self.sorted
            lo = pts.min(axis=0)
            extent = np.maximum(pts.max(axis=0) - lo, 0.0)
            cell = radius / GRID_CELLS_PER_RADIUS
            budget = GRID_CELLS_PER_POINT * len(pts) + 4096
            while np.prod(np.floor(extent / cell) + 1) > budget:
                cell *= 1.25
            dims = (np.floor(extent / cell) + 1).astype(np.int64)
            order, starts = compiled.grid_order(pts, lo, cell, dims)
            rank = np.empty(len(order), dtype=np.int64)
            rank[order] = np.arange(len(order))
            self._grids[radius] = SphereGrid(np.ascontiguousarray(pts[order]), rank, starts, lo,
                                             dims, cell)
        return self._grids[radius]

    def nearest(self, query, *, max_distance: float | None = None, sorted_indices: bool = False):
        """(distance, index) of every query point's nearest point, in the query's order.

        Distances are float64 and exact; beyond ``max_distance`` (exclusive) the distance is inf
        and the index -1.  ``sorted_indices`` returns indices into :attr:`sorted` instead of
        into the points given."""
        query = as_points(query, "query")
        n = len(query)
        d = np.empty(n)
        i = np.empty(n, dtype=np.int64)
        if n == 0:
            return d, i
        order = spatial_order(query) if n >= SORT_MIN else None
        q = query if order is None else query[order]
        kw = {} if max_distance is None else {"distance_upper_bound": float(max_distance)}
        dd, ii = self._tree.query(q, k=1, **kw)
        ii = ii.astype(np.int64)
        missing = ii >= len(self.points)
        ii[missing] = -1
        if not sorted_indices:
            ii = np.where(missing, -1, self.order[np.maximum(ii, 0)])
        if order is None:
            d[:], i[:] = dd, ii
        else:
            d[order], i[order] = dd, ii
        return d, i

    def _large_k(self, q, k, kw):
        # pykdtree keeps a query's k best in a sorted array (O(k^2)); scipy's heap is 6x faster
        # at k = 1024 (the whole 0.3 m spheres near a scanner station)
        if self._tree_large is None:
            from scipy.spatial import cKDTree
            self._tree_large = cKDTree(self._sorted32, leafsize=self.leaf_size,
                                       balanced_tree=False, compact_nodes=False)
        dist, nbr = self._tree_large.query(q, k=k, workers=-1, **kw)
        return dist.astype(np.float32), nbr.astype(np.uint32)

    def neighbourhoods(self, centres: np.ndarray, k: int, *, radius: float | None = None):
        """The ``k`` nearest neighbours (within ``radius``, inclusive, when given) of the sorted
        points ``centres`` (indices into :attr:`sorted`), from the single-precision tree.

        Returns (distances (M, k) float32, neighbours (M, k) unsigned, indices into
        :attr:`sorted`), nearest first; a missing neighbour has distance inf and index
        ``len(self)``."""
        if self._tree32 is None:
            # single precision relative to the middle of the cloud keeps the most digits
            middle = (self.sorted.min(axis=0) + self.sorted.max(axis=0)) / 2.0
            self._sorted32 = np.ascontiguousarray((self.sorted - middle).astype(np.float32))
            self._tree32 = KDTree(self._sorted32, leafsize=self.leaf_size)
        k = max(1, min(int(k), len(self.points)))
        q = self._sorted32[np.asarray(centres, dtype=np.int64)]
        if len(q) == 0:
            return np.zeros((0, k), dtype=np.float32), np.zeros((0, k), dtype=np.uint32)
        kw = {} if radius is None else {"distance_upper_bound": float(radius) * (1 + 1e-6)}
        if k > LARGE_K:
            dist, nbr = self._large_k(q, k, kw)
        else:
            dist, nbr = self._tree32.query(q, k=k, **kw)
        dist, nbr = dist.reshape(len(q), k), nbr.reshape(len(q), k)
        if radius is not None:
            # the bound above is loose by single-precision rounding; inclusive at the radius
            far = dist > np.float32(radius * (1 + 1e-7))
            dist[far] = np.inf
            nbr[far] = len(self.points)
        return dist, nbr


def nn_distance(query, ref, *, index: PointIndex | None = None, return_index: bool = False):
    """Distance from every ``query`` point to its nearest ``ref`` point (plain C2C), exact.

    It overestimates the distance to the surface by up to about half the sampling spacing.
    ``index`` may be a prebuilt :class:`PointIndex` of ``ref`` (``ref`` is then not read).  With
    ``return_index`` also returns the index of the nearest reference point.
    """
    query = as_points(query, "query")
    if index is None:
        index = PointIndex(ref)
    d, i = index.nearest(query)
    return (d, i) if return_index else d

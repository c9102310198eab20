"""The evaluation's compiled loops (numba), with numpy equivalents where numba is missing.

Some loops are too fine-grained for whole-array numpy to be fast: the voxel-by-voxel order of a
cloud (:func:`voxel_order`, a counting sort) and its grid for sphere searches (:func:`grid_order`),
CloudCompare's quadric fit to each neighbourhood -- a kNN table (:func:`fit_quadrics`) or every
point of a sphere gathered from the grid (:func:`fit_quadric_spheres`) -- and the height distance
of every compared point to its model (:func:`height_distances`).  numba compiles them once
(cached on disk next to this file, or in numba's user cache) and runs the fits on every core; on
1 M x 1 M points the kNN-12 fits take ~0.3 s against ~2.5 s for the numpy version, the 0.3 m
sphere fits of a bridge scan ~5 s against 3.5-7 minutes.

:func:`available` says whether the compiled loops are in use.  They are not in the Blender
extension (numba is not shipped there) or with ``BRIDGETWIN_NO_JIT=1``; the callers then use
their numpy versions, which the tests check give the same figures.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..geometry.segments import jit_requested

#: Whether the compiled loops are used: numba is installed and ``BRIDGETWIN_NO_JIT`` is not set
#: (tests switch it off to check the numpy versions).
ENABLED = jit_requested()

_loaded = None                 # the kernels module, once imported
_used = False                  # whether this process has run the compiled fits yet


def available() -> bool:
    """True when the compiled loops are used (the first call imports numba: a numba that is
    installed but cannot load leaves the numpy loops in use, with a warning)."""
    global ENABLED
    if ENABLED and _loaded is None:
        try:
            _kernels()
        except Exception as exc:                                 # pragma: no cover
            ENABLED = False
            warnings.warn(f"numba cannot be loaded ({exc}); using the numpy loops", stacklevel=2)
    return ENABLED


def loaded() -> bool:
    """Whether this process has used the compiled loops yet (the first use loads them from the
    disk cache, or compiles them once: about 10 s)."""
    return _used


def _kernels():
    """The numba kernels module, imported (and its compiled code loaded from the cache) once."""
    global _loaded
    if _loaded is None:
        from . import _jit
        _loaded = _jit
    return _loaded


def voxel_order(points: np.ndarray, cells: int) -> np.ndarray:
    """A permutation that visits ``points`` (N, 3) voxel by voxel, ``cells`` voxels along the
    longest side of the bounding box, x-major, in index order within a voxel.  Compiled: one pass
    and a counting sort (about 15 ms for 1 M points against 150 ms in numpy)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    if available():
        return _kernels().voxel_order(points, int(cells))
    lo = points.min(axis=0)
    size = max(float((points.max(axis=0) - lo).max()) / cells, 1e-9)
    c = np.minimum(np.floor((points - lo) / size).astype(np.int64), cells)
    n = cells + 1
    return np.argsort((c[:, 0] * n + c[:, 1]) * n + c[:, 2], kind="stable")


def _model_arrays(m: int):
    """Empty outputs for ``m`` local models: gravity centres (m, 3), height axis (m,),
    coefficients (m, 6), valid (m,)."""
    return (np.empty((m, 3)), np.empty(m, dtype=np.int64), np.empty((m, 6)),
            np.empty(m, dtype=np.bool_))


def _mark_used() -> None:
    global _used
    _used = True


def fit_quadrics(ref: np.ndarray, ref_single: np.ndarray | None, dist: np.ndarray,
                 nbr: np.ndarray, workers: int):
    """CloudCompare's local quadric of each neighbourhood (rows of ``nbr``, nearest first;
    missing neighbours have distance inf; as :meth:`PointIndex.neighbourhoods` returns them, in
    single precision) -- the compiled twin of ``quadric._fit_neighbourhoods``.

    ``ref`` (N, 3) float64; ``ref_single`` the same in float32 when the coordinates are exact in
    single precision (the centring is then done in single precision, as CloudCompare does).
    Returns (gravity centres (M, 3), height axis (M,), coefficients (M, 6), valid (M,))."""
    m = len(nbr)
    g, axis, coef, valid = _model_arrays(m)
    single = ref_single is not None
    r32 = ref_single if single else np.zeros((1, 3), dtype=np.float32)
    _mark_used()
    with _threads(workers):
        _kernels().fit_all(np.ascontiguousarray(ref, dtype=np.float64), np.ascontiguousarray(r32),
                           single, np.ascontiguousarray(dist), np.ascontiguousarray(nbr),
                           g, axis, coef, valid)
    return g, axis, coef, valid


def grid_order(points: np.ndarray, lo: np.ndarray, cell: float, dims: np.ndarray):
    """Counting sort of ``points`` (N, 3) into grid cells of ``cell`` metres from ``lo``, ``dims``
    cells along x, y, z (x-major): (order (N,), starts (prod(dims) + 1,)); cell c holds
    ``points[order[starts[c]:starts[c + 1]]]``."""
    return _kernels().grid_order(np.ascontiguousarray(points, dtype=np.float64),
                                 np.asarray(lo, dtype=np.float64), float(cell),
                                 np.asarray(dims, dtype=np.int64))


def fit_quadric_spheres(grid, ref_single: np.ndarray | None, centres: np.ndarray, radius: float,
                        workers: int):
    """CloudCompare's local quadric of every point of ``grid`` (a :class:`~.neighbours.SphereGrid`)
    within ``radius`` metres (inclusive) of each centre (indices into ``grid.points``), however
    many there are -- the sphere counterpart of :func:`fit_quadrics`, gathering each sphere
    from the grid cells it reaches.  ``ref_single``: ``grid.points`` in float32 when exact (see
    :func:`fit_quadrics`).  Returns (gravity centres (M, 3), height axis (M,), coefficients
    (M, 6), valid (M,))."""
    m = len(centres)
    g, axis, coef, valid = _model_arrays(m)
    single = ref_single is not None
    r32 = ref_single if single else np.zeros((1, 3), dtype=np.float32)
    _mark_used()
    with _threads(workers):
        _kernels().sphere_fit_all(grid.points, np.ascontiguousarray(r32), single, grid.starts,
                                  grid.lo, grid.dims, float(grid.cell),
                                  np.ascontiguousarray(centres, dtype=np.int64), float(radius),
                                  g, axis, coef, valid)
    return g, axis, coef, valid


def height_distances(query, model, g, axis, coef, valid, out) -> None:
    """Lower ``out`` (the plain nearest-neighbour distances) in place to the distance along the
    height axis from ``query[i]`` to its model ``model[i]``, where that model is valid."""
    _kernels().height_all(np.ascontiguousarray(query, dtype=np.float64),
                          np.ascontiguousarray(model, dtype=np.int64), g, axis, coef, valid, out)


class _threads:
    """Run numba's parallel loops on ``workers`` threads (scipy's convention: -1 = all)."""

    def __init__(self, workers):
        self.n = None
        if workers is not None and workers > 0:
            import numba
            self.numba = numba
            self.n = max(1, min(int(workers), numba.config.NUMBA_NUM_THREADS))

    def __enter__(self):
        if self.n is not None:
            self.old = self.numba.get_num_threads()
            self.numba.set_num_threads(self.n)

    def __exit__(self, *exc):
        if self.n is not None:
            self.numba.set_num_threads(self.old)

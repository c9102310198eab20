"""2D concave hulls of noisy scanned outlines (cross-sections and plan projections).

Every fitter describes an outline by a concave hull of 2D points, as the method does (paper 3.4).
A literal concave hull of scanned points is biased and fragile, so :func:`fit_hull` runs a small
pipeline (see /work/shared/reference/algorithm-notes.md for the measurements behind it):

1. **cell-mean grid reduction** (``grid``, 1 cm): a dense slice of 10^5-10^6 points becomes a few
   thousand cell means, with equal or better accuracy and ~100x faster triangulation;
2. **moving-least-squares de-biasing**: each point is projected onto the line fitted through its
   ~8 nearest neighbours, where that neighbourhood is line-like.  A hull of raw points follows the
   outermost noisy points (1.6-3.7 sigma outside the surface); after the projection it follows the
   surface itself;
3. **concave hull by length** with GEOS (``shapely.concave_hull``): the hull keeps Delaunay border
   edges up to ``length`` metres.  GEOS takes a *ratio* of the triangulation's edge range, so the
   ratio is derived from the exact min/max Delaunay edge lengths to honour the length in metres;
4. **collapse guard**: scanned outlines are rings of surface points with an empty interior.  Where
   a face was occluded the ring has a gap, and a short length lets the erosion run through the gap
   and eat the interior (the result is a thin band).  The length then grows (x1.6 per step) until
   the outline is a solid region again, then the shortest solid length is located by bisection
   and a margin above it kept (a length that moves continuously with the points, not in steps);
   the gap is bridged by a straight edge (flag ``hull_length_increased``).  Too few points or no solid region at any length fall back to the
   convex hull (flag ``hull_convex_fallback``);
5. **simplify** (Douglas-Peucker, 1 cm): ~1,000-vertex outlines become 5-30 vertices with < 1 mm
   change; the result is always a valid simple polygon (the largest part if anything split),
   counter-clockwise.

The paper's ``alpha = 0.98`` (a kNN concave hull parameter) read as an alpha-shape radius fills the
inside corners of a deck section; here the hull parameter is a **maximum boundary edge length in
metres** (``max_edge``; the paper's ``alpha``), ``None`` meaning adaptive: a few times the
point spacing, a few cm on dense scans.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import shapely
from scipy import ndimage
from scipy.spatial import cKDTree
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.polygon import orient

from ..errors import FitError
from ..geometry.points import col_mean, col_ptp
from ..geometry.segments import nearest_on_segments
from .stable import stable_sample

__all__ = ["Hull", "fit_hull", "concave_hull", "hull_polygon", "polygon_ring",
           "grid_reduce"]

#: Default cell of the grid reduction (m).
DEFAULT_GRID = 0.01
#: Point counts above which the grid reduction is applied.
GRID_MIN_POINTS = 1500
#: Neighbours of the moving-least-squares projection.
MLS_NEIGHBOURS = 8
#: A neighbourhood counts as line-like (and is projected) below this eigenvalue ratio; fully
#: up to MLS_FULL, less and less up to MLS_NONE.
MLS_LINEARITY = 1.0
MLS_FULL = 0.7
MLS_NONE = 0.95
#: Growth factor of the length when the outline collapsed into a band.
LENGTH_GROWTH = 1.6
#: Gap seals: the two ends of a gap in one face: one lies on the other's face within this slope,
#: the other (whose last points may hook away) within ``INLINE_SLOPE_OTHER``.
INLINE_SLOPE = 0.03
INLINE_SLOPE_OTHER = 0.35
#: A hull is collapsed when more of its boundary than this is a thin band.
THIN_FRACTION = 0.03
#: The hull at a length L is built from cell means of the (de-biased) points on a grid of at most
#: this share of L and at most HULL_CELL_MAX (m): a hull of a dense band does not need every point
#: (the edges are re-fitted to all of them afterwards), and a cell mean of many points barely moves
#: when some are dropped.  The cap keeps the two faces of a thin section in separate cells.
HULL_CELL_SHARE = 0.25
HULL_CELL_MAX = 0.04


@dataclass
class Hull:
    """A fitted outline: the polygon, its CCW ring and how it was obtained."""

    polygon: Polygon                      # valid, simple, CCW exterior, no holes
    length: float                         # boundary edge length used (m); inf for convex hulls
    spacing: float                        # point spacing estimated after the grid reduction (m)
    n_points: int                         # input points
    n_used: int                           # points after reduction that went into the hull
    flags: list[str] = field(default_factory=list)

    @property
    def ring(self) -> np.ndarray:
        """(M, 2) counter-clockwise outer ring, not closed."""
        return polygon_ring(self.polygon)

    @property
    def area(self) -> float:
        return float(self.polygon.area)


def polygon_ring(polygon: Polygon) -> np.ndarray:
    """The exterior of ``polygon`` as an (M, 2) counter-clockwise ring, last point not repeated."""
    poly = orient(polygon, 1.0)
    ring = np.asarray(poly.exterior.coords, dtype=np.float64)[:-1, :2]
    return np.ascontiguousarray(ring)


def grid_reduce(points: np.ndarray, cell: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Cell means of ``points`` (N, 2) on a square grid of ``cell`` metres (one point per cell).

    The grid is anchored at the coordinate origin less ``offset`` (cell corners at ``k cell -
    offset``), not at the points' minimum: dropping a point changes only its own cell's mean."""
    pts = np.asarray(points, dtype=np.float64)
    if cell <= 0 or len(pts) == 0:
        return pts
    x, y = pts[:, 0], pts[:, 1]
    i = np.floor((x + offset[0]) / cell).astype(np.int64)
    j = np.floor((y + offset[1]) / cell).astype(np.int64)
    i -= i.min()
    j -= j.min()
    key = i * (int(j.max()) + 1) + j
    # cells numbered in ascending key order (as np.unique), one unstable sort
    order = np.argsort(key)
    sk = key[order]
    head = np.empty(len(sk), dtype=bool)
    head[0] = True
    np.not_equal(sk[1:], sk[:-1], out=head[1:])
    inv = np.empty(len(sk), dtype=np.int64)
    inv[order] = np.cumsum(head) - 1
    counts = np.diff(np.append(np.flatnonzero(head), len(sk)))
    sx = np.bincount(inv, weights=x)
    sy = np.bincount(inv, weights=y)
    return np.column_stack([sx / counts, sy / counts])


def _mls(pts: np.ndarray, idx: np.ndarray, linearity: float) -> tuple[np.ndarray, np.ndarray]:
    """MLS projection given neighbour indices (n, k+1); returns (projected points, line directions)."""
    nb = pts[idx]                                     # (n, k+1, 2) including the point itself
    c = nb.mean(axis=1)
    d = nb - c[:, None, :]
    sxx = np.einsum("ij,ij->i", d[:, :, 0], d[:, :, 0])
    syy = np.einsum("ij,ij->i", d[:, :, 1], d[:, :, 1])
    sxy = np.einsum("ij,ij->i", d[:, :, 0], d[:, :, 1])
    tr = sxx + syy
    disc = np.sqrt(np.maximum((0.5 * (sxx - syy)) ** 2 + sxy ** 2, 0.0))
    lmax = 0.5 * tr + disc
    lmin = 0.5 * tr - disc
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the major axis
    u = np.column_stack([np.cos(theta), np.sin(theta)])
    rel = pts - c
    t = np.einsum("ij,ij->i", rel, u)
    proj = c + t[:, None] * u
    # the share of the projection: all of it where the neighbourhood is a line (lmin/lmax up to
    # MLS_FULL), none where it is round (MLS_NONE), in between linearly.  A yes/no test put the
    # points of round neighbourhoods onto a line whose direction any dropped or re-ordered
    # neighbour turns: 5 mm moves for a 1e-9 m change.
    ratio = lmin / np.maximum(lmax, 1e-300)
    w = np.clip((MLS_NONE - ratio) / (MLS_NONE - MLS_FULL), 0.0, 1.0)
    w[ratio >= linearity] = 0.0
    return pts + w[:, None] * (proj - pts), u


def _gap_seals(pts: np.ndarray, idx: np.ndarray, u: np.ndarray, gap: float, max_gap: float,
               step: float) -> np.ndarray:
    """Points along seals across the occlusion gaps of a scanned outline.

    A point is an *end* of the point band when, along its local line direction, it has no
    neighbour within ``gap`` on one side (its *open* direction).  Each end is joined to another
    end farther than ``gap`` and within ``max_gap``, by the first of:

    1. **in line**: the nearest end that lies on the continuation of its face and faces back (the
       two ends of a gap in one straight face, e.g. a soffit interrupted where a girder touches
       it, or the shadow beside it).  The face direction at an end is the median of its
       neighbours' directions and the offsets are measured between the ends' neighbourhood
       centres: the last points of a band often hook away (mixed pixels, mislabelled points of
       what touches it);
    2. otherwise the nearest end not behind it (relative to its open side).

    Before the in-line rule, an end joined the nearest other end, which on a thin deck section
    is often an end of a small gap in the top surface: the seal then cut diagonally through the
    section and the hull lost the soffit.  The seals are straight, sampled every ``step``.  A missing face then becomes an edge instead of a
    channel the hull erodes into.
    """
    rel = pts[idx[:, 1:]] - pts[:, None, :]
    t = np.einsum("ijk,ik->ij", rel, u)
    big = np.where(t > 0, t, np.inf).min(axis=1)
    small = np.where(t < 0, -t, np.inf).min(axis=1)
    open_pos = big > gap
    open_neg = small > gap
    ends = np.flatnonzero(open_pos ^ open_neg)
    if len(ends) < 2:
        return np.zeros((0, 2))
    E = pts[ends]
    odir = _face_directions(u[ends] * np.where(open_pos[ends], 1.0, -1.0)[:, None], u[idx[ends]])
    k = min(len(ends), 32)
    dd, jj = cKDTree(E).query(E, k=k)
    dd = np.atleast_2d(dd)
    jj = np.atleast_2d(jj)
    finite = np.isfinite(dd)
    jj = np.where(finite, jj, 0)
    score = _seal_scores(E, odir, pts[idx[ends]].mean(axis=1), dd, jj, finite, gap, max_gap)
    choice = np.argmin(score, axis=1)
    rows = np.flatnonzero(np.isfinite(score[np.arange(len(E)), choice]))
    if len(rows) == 0:
        return np.zeros((0, 2))
    return _sample_segments(E[rows], E[jj[rows, choice[rows]]], step, 50 * len(pts))


def _face_directions(odir: np.ndarray, nb_u: np.ndarray) -> np.ndarray:
    """The face direction (n_ends, 2) at each end from its neighbours' line directions ``nb_u``
    (n_ends, k+1, 2): their median axial angle, pointing to the open side ``odir``.  The last
    few points of a band often hook away (mixed pixels, the edge of what occludes it)."""
    ang = np.arctan2(nb_u[:, :, 1], nb_u[:, :, 0])
    ref = np.arctan2(odir[:, 1], odir[:, 0])
    dev = (ang - ref[:, None] + 0.5 * np.pi) % np.pi - 0.5 * np.pi   # axial difference
    face = ref + np.median(dev, axis=1)
    return np.column_stack([np.cos(face), np.sin(face)])


def _seal_scores(E: np.ndarray, odir: np.ndarray, C: np.ndarray, dd: np.ndarray, jj: np.ndarray,
                 finite: np.ndarray, gap: float, max_gap: float) -> np.ndarray:
    """Cost (n_ends, k) of sealing end i (at E, facing ``odir``, neighbourhood centre C) to its
    k-th nearest end jj at distance dd: in-line partners first (nearest, best aligned), then the
    nearest end not behind; inf where no seal may go."""
    vec = E[jj] - E[:, None, :]
    dsafe = np.maximum(dd, 1e-300)
    along = np.einsum("ijk,ik->ij", vec, odir)
    oj = odir[jj]
    facing = np.einsum("ijk,ik->ij", oj, odir)
    back = -np.einsum("ijk,ijk->ij", vec, oj)           # the chord runs along -d_j at j
    # how far each end's face passes the other end, between the ends' neighbourhood centres (an
    # end point itself may sit on a hook)
    cvec = C[jj] - C[:, None, :]
    across_i = np.abs(cvec[:, :, 1] * odir[:, None, 0] - cvec[:, :, 0] * odir[:, None, 1])
    across_j = np.abs(cvec[:, :, 1] * oj[:, :, 0] - cvec[:, :, 0] * oj[:, :, 1])
    off_lo = np.minimum(across_i, across_j)
    off_hi = np.maximum(across_i, across_j)
    in_range = (dd > gap) & (dd <= max_gap) & finite
    inline = (in_range & (along > 0) & (back > 0) & (facing < -0.8)
              & (off_lo <= np.maximum(gap, INLINE_SLOPE * dd))
              & (off_hi <= np.maximum(gap, INLINE_SLOPE_OTHER * dd)))
    near = in_range & (along / dsafe > -0.25)
    return np.where(inline, dd + 10.0 * off_lo, np.where(near, 1e6 + dd, np.inf))


def _sample_segments(A0: np.ndarray, B0: np.ndarray, step: float, max_total: int) -> np.ndarray:
    """Points every ``step`` (at the middles of equal parts) along the segments A0-B0 (S, 2); none
    when there would be more than ``max_total`` (implausible: do not flood the hull)."""
    seg_len = np.linalg.norm(B0 - A0, axis=1)
    n_samples = np.maximum(1, np.ceil(seg_len / step).astype(np.int64))
    total = int(n_samples.sum())
    if total > max_total:
        return np.zeros((0, 2))
    rep = np.repeat(np.arange(len(A0)), n_samples)
    offs = np.arange(total) - np.repeat(np.cumsum(n_samples) - n_samples, n_samples)
    frac = (offs + 0.5) / n_samples[rep]
    return A0[rep] + frac[:, None] * (B0[rep] - A0[rep])


def _largest_polygon(geom) -> Polygon | None:
    """The largest polygonal part of ``geom`` (made valid, holes dropped), or None."""
    if geom is None or geom.is_empty:
        return None
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    polys = []
    for g in getattr(geom, "geoms", [geom]):
        if g.geom_type == "Polygon":
            polys.append(g)
        elif g.geom_type in ("MultiPolygon", "GeometryCollection"):
            polys.extend(p for p in g.geoms if p.geom_type == "Polygon")
    polys = [p for p in polys if p.area > 0]
    if not polys:
        return None
    best = max(polys, key=lambda p: p.area)
    return Polygon(best.exterior)


def _validate(points2d) -> np.ndarray:
    try:
        pts = np.asarray(points2d, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FitError(f"concave hull: points are not numeric ({exc})") from None
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise FitError(f"concave hull: expected an (N, 2) array of points, got shape {pts.shape}")
    pts = pts[:, :2]
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    return pts


def _check_not_degenerate(pts: np.ndarray, what: str) -> None:
    if len(pts) < 3:
        raise FitError(f"{what}: only {len(pts)} point(s); an outline needs at least 3 distinct points",
                       hint="the cluster is too sparse or too small to fit")
    sub = pts[stable_sample(pts, 20000)] if len(pts) > 20000 else pts
    c = sub - col_mean(sub)
    s = np.linalg.svd(c, compute_uv=False)
    extent = float(col_ptp(pts).max())
    if extent <= 0 or s[0] <= 0:
        raise FitError(f"{what}: all {len(pts)} points coincide", hint="the cluster is degenerate")
    if s[1] <= 1e-9 * s[0] or s[1] / np.sqrt(len(sub)) < 1e-9 * max(extent, 1.0):
        raise FitError(f"{what}: the {len(pts)} points are collinear; an outline needs an area",
                       hint="the cluster is degenerate (a single scan line?)")


def _delaunay_edge_range(mp: MultiPoint) -> tuple[float, float]:
    """Min/max edge length of the Delaunay triangulation GEOS' concave hull builds.

    From the triangles (faster in GEOS than the de-duplicated edges; same edges, so the same
    extremes)."""
    tris = shapely.delaunay_triangles(mp)
    co = shapely.get_coordinates(tris)
    if len(co) < 4:
        return 0.0, 0.0
    co = co.reshape(-1, 4, 2)
    d = co[:, 1:, :] - co[:, :-1, :]
    lengths = np.hypot(d[:, :, 0], d[:, :, 1])
    return float(lengths.min()), float(lengths.max())


def _triangulable(pts: np.ndarray, spacing: float) -> tuple[MultiPoint, float, float]:
    """The points as a MultiPoint GEOS can triangulate, with its min/max Delaunay edge lengths.

    GEOS' incremental Delaunay can fail on (near-)duplicate points ("Could not locate vertex"):
    retry with duplicates removed on a 0.1 mm grid, then with a deterministic 0.05 mm jitter.
    """
    last = None
    for attempt in range(3):
        if attempt == 1:
            q = np.round(pts / 1e-4).astype(np.int64)
            _, keep = np.unique(q, axis=0, return_index=True)
            pts = pts[np.sort(keep)]
        elif attempt == 2:
            pts = pts + np.random.default_rng(0).normal(0, 5e-5, pts.shape)
        mp = shapely.multipoints(pts)
        try:
            emin, emax = _delaunay_edge_range(mp)
            return mp, emin, emax
        except shapely.errors.GEOSException as exc:
            last = exc
    raise FitError(f"the points cannot be triangulated ({last})")


class _ConcaveHullByLength:
    """``GEOSConcaveHullByLength`` of the GEOS library shapely ships, through ctypes.

    Shapely only offers the concave hull by *ratio*, which needs the triangulation's edge range
    first (a second Delaunay triangulation per hull).  GEOS itself takes the length in metres.
    Anything unexpected (another shapely layout, no such symbol) disables it: :func:`_by_length`
    returns None and the ratio path runs.
    """

    def __init__(self, path: str):
        import ctypes
        import threading

        lib = ctypes.CDLL(path)
        lib.GEOS_init_r.restype = ctypes.c_void_p
        self._hull = lib.GEOSConcaveHullByLength_r
        self._hull.restype = ctypes.c_void_p
        self._hull.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_uint]
        self._wkb = lib.GEOSGeomToWKB_buf_r
        self._wkb.restype = ctypes.POINTER(ctypes.c_ubyte)
        self._wkb.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)]
        self._free = lib.GEOSFree_r
        self._free.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._destroy = lib.GEOSGeom_destroy_r
        self._destroy.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._init = lib.GEOS_init_r
        self._ctypes = ctypes
        self._local = threading.local()            # a GEOS context per thread

    def __call__(self, geom, length: float):
        ctypes = self._ctypes
        handle = getattr(self._local, "handle", None)
        if handle is None:
            handle = self._local.handle = self._init()
        out = self._hull(handle, geom._geom, float(length), 0)
        if not out:
            raise shapely.errors.GEOSException("GEOSConcaveHullByLength failed")
        try:
            size = ctypes.c_size_t()
            buf = self._wkb(handle, out, ctypes.byref(size))
            if not buf:
                raise shapely.errors.GEOSException("GEOSGeomToWKB failed")
            data = ctypes.string_at(buf, size.value)
            self._free(handle, buf)
        finally:
            self._destroy(handle, out)
        return shapely.from_wkb(data)


_BY_LENGTH: list = []


def _by_length() -> "_ConcaveHullByLength | None":
    """The ctypes binding of GEOS' concave hull by length, or None when it is not available."""
    if not _BY_LENGTH:
        fn = None
        try:
            import glob
            import os

            base = os.path.dirname(shapely.__file__)
            paths = sorted(glob.glob(os.path.join(base, os.pardir, "shapely.libs", "*geos_c*"))
                           + glob.glob(os.path.join(base, ".dylibs", "*geos_c*"))
                           + glob.glob(os.path.join(base, "*geos_c*.dll")))
            if paths and hasattr(shapely.Point(0, 0), "_geom"):
                cand = _ConcaveHullByLength(paths[0])
                square = shapely.multipoints([(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0.9)])
                if abs(cand(square, 10.0).area - 1.0) < 1e-12:       # it works as documented
                    fn = cand
        except Exception:      # noqa: BLE001 - any failure means: use shapely's ratio API
            fn = None
        _BY_LENGTH.append(fn)
    return _BY_LENGTH[0]


def _multipoint(pts: np.ndarray) -> MultiPoint:
    """``shapely.multipoints(pts)`` for (N, 2) float points, built from WKB: GEOS parses one
    multipoint instead of shapely creating N points and cloning them (half the time)."""
    n = len(pts)
    if n == 0:
        return shapely.multipoints(pts)
    body = np.empty(n, dtype=[("order", "u1"), ("type", "<u4"), ("xy", "<f8", (2,))])
    body["order"] = 1                                     # little endian
    body["type"] = 1                                      # Point
    body["xy"] = pts
    head = np.array([1], dtype="u1").tobytes() + np.array([4, n], dtype="<u4").tobytes()
    return shapely.from_wkb(head + body.tobytes())


def _geos_hull(mp: MultiPoint, length: float, emin: float, emax: float) -> Polygon | None:
    if emax <= emin:
        ratio = 1.0
    else:
        ratio = float(np.clip((length - emin) / (emax - emin), 0.0, 1.0))
    return _largest_polygon(shapely.concave_hull(mp, ratio=ratio))


def _boundary_samples(poly: Polygon, step: float, max_n: int = 4000) -> np.ndarray:
    """Points evenly spaced (about ``step``) along the exterior of ``poly``."""
    ring = np.asarray(poly.exterior.coords)[:, :2]
    seg = np.hypot(*np.diff(ring, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    n = int(np.clip(cum[-1] / step, 50, max_n))
    s = np.linspace(0.0, cum[-1], n, endpoint=False)
    return np.column_stack([np.interp(s, cum, ring[:, 0]), np.interp(s, cum, ring[:, 1])])


def _thin_fraction(poly: Polygon, delta: float, samples: np.ndarray | None = None) -> float:
    """Fraction of the boundary of ``poly`` along which the polygon is thinner than ~2 ``delta``.

    A concave hull that ran through an occlusion gap into the (empty) interior of a scanned ring
    keeps a band of the width of the point band along both sides of the ring: that boundary is far
    from ``poly.buffer(-delta)``.  A solid outline is thin only at sharp corners.
    """
    inner = poly.buffer(-delta, quad_segs=2)
    if inner.is_empty:
        return 1.0
    if samples is None:
        samples = _boundary_samples(poly, delta)
    return float(np.mean(_line_distances(samples, inner.boundary) > 2.5 * delta))


#: Above this many vertices the line distances go through a KD-tree of the densified lines.
LINE_DIRECT_MAX = 150


def _sample_step(samples: np.ndarray) -> float:
    """The spacing of boundary samples (consecutive points)."""
    return float(np.median(np.hypot(*np.diff(samples[:50], axis=0).T))) if len(samples) > 1 else 1.0


def _line_distances(samples: np.ndarray, lines) -> np.ndarray:
    """Distance (N,) of every sample point to the nearest segment of the linear geometry
    ``lines``: exact, and on the few-vertex outlines the collapse tests see much cheaper than a
    KD-tree over the densified lines."""
    if shapely.get_num_coordinates(lines) > LINE_DIRECT_MAX:
        dense = shapely.get_coordinates(shapely.segmentize(lines, 0.5 * _sample_step(samples)))
        return cKDTree(dense).query(samples)[0]     # within a quarter sample step of exact
    # every part's consecutive coordinates, in one call (no loop over the parts)
    c, part = shapely.get_coordinates(shapely.get_parts(lines), return_index=True)
    same = part[1:] == part[:-1]
    if not same.any():
        return np.full(len(samples), np.inf)
    A, E = c[:-1][same], c[1:][same] - c[:-1][same]
    L2 = np.maximum(np.einsum("ij,ij->i", E, E), 1e-300)
    return _nearest_edges(samples, A, E, L2)[0]


def _channel_fraction(poly: Polygon, width: float, step: float,
                      samples: np.ndarray | None = None) -> float:
    """Fraction of the boundary of ``poly`` lying in narrow channels (slits) eroded into it.

    A closing (buffer out, buffer back) by ``width`` fills channels narrower than ~2 ``width``; the
    boundary inside them is then deep inside the closed polygon.  Re-entrant 90-degree corners stay
    within 0.41 ``width`` of it.
    """
    closed = poly.buffer(width, quad_segs=3).buffer(-width, quad_segs=3)
    if closed.is_empty:
        return 0.0
    if samples is None:
        samples = _boundary_samples(poly, step)
    d = _line_distances(samples, closed.boundary)
    inside = shapely.contains_xy(closed, samples[:, 0], samples[:, 1])
    return float(np.mean(inside & (d > 0.6 * width)))


def _refine_edges(poly: Polygon, pts: np.ndarray, band: float) -> Polygon:
    """Re-fit every edge of a simplified outline to the points along it; corners by intersection.

    Douglas-Peucker keeps vertices of the dense hull, which sit on rounded, noisy corners; the chords
    between them lie a few mm inside.  Each edge is re-fitted as a total-least-squares line to the
    (de-biased) points within ``band`` of it, away from its corners, and consecutive lines are
    intersected.  Falls back to the input when the result is not a plausible valid polygon.
    """
    V = polygon_ring(poly)
    m = len(V)
    if m < 3 or len(pts) < 3 * m:
        return poly
    A = V
    B = np.roll(V, -1, axis=0)
    E = B - A
    L2 = np.einsum("ij,ij->i", E, E)
    if np.any(L2 <= 0):
        return poly
    best_d, best_i, best_t = _nearest_edges(pts, A, E, L2)
    lengths = np.sqrt(L2)
    margin = np.minimum(0.25, 2.0 * band / lengths)
    ok = (best_d < band) & (best_t > margin[best_i]) & (best_t < 1.0 - margin[best_i])
    centres, dirs = _edge_lines(pts[ok], best_i[ok], 0.5 * (A + B), E / lengths[:, None])
    new = V.copy()
    for j in range(m):
        x = _corner(centres[j - 1], dirs[j - 1], centres[j], dirs[j], V[j])
        new[j] = V[j] if np.hypot(*(x - V[j])) > 3.0 * band else x
    cand = Polygon(new)
    if not cand.is_valid or cand.area <= 0 or abs(cand.area / poly.area - 1.0) > 0.05:
        return poly
    return orient(cand, 1.0)


def _nearest_edges(pts: np.ndarray, A: np.ndarray, E: np.ndarray, L2: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every point (N, 2): its distance to the nearest edge A + t E (edges (M, 2), squared
    lengths L2), that edge's index and the parameter t in [0, 1]."""
    d2, i, t = nearest_on_segments(pts, A[:, 0], A[:, 1], E[:, 0], E[:, 1], L2, divide=True)
    return np.sqrt(d2), i, t


def _edge_lines(pts: np.ndarray, edge: np.ndarray, centres: np.ndarray, dirs: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Each edge's line (centre, unit direction; (M, 2) each, updated in place) re-fitted as the
    total-least-squares line of its points ``pts[edge == j]``, when at least 5 agree with it
    within 15 degrees."""
    m = len(centres)
    order = np.argsort(edge, kind="stable")
    sel_i = edge[order]
    sel_p = pts[order]
    bounds = np.searchsorted(sel_i, np.arange(m + 1))
    for j in range(m):
        q = sel_p[bounds[j]:bounds[j + 1]]
        if len(q) < 5:
            continue
        c = q.mean(axis=0)
        # not geometry.principal_axis: its np.cov differs in the last bit, which changes the
        # random-s0 deck loft's corresponding rings; kept for the same model
        d = q - c
        cov = d.T @ d
        w, vec = np.linalg.eigh(cov)
        u = vec[:, 1]
        if np.dot(u, dirs[j]) < 0:
            u = -u
        if abs(np.dot(u, dirs[j])) < np.cos(np.radians(15.0)):
            continue  # the points disagree with the edge: keep the chord
        centres[j] = c
        dirs[j] = u
    return centres, dirs


def _corner(p0: np.ndarray, u0: np.ndarray, p1: np.ndarray, u1: np.ndarray, v: np.ndarray
            ) -> np.ndarray:
    """The corner between the lines p0 + a u0 and p1 + b u1 (their intersection; where they are
    nearly parallel the mean of the projections of the old vertex ``v`` onto both)."""
    cross = u0[0] * u1[1] - u0[1] * u1[0]
    if abs(cross) > np.sin(np.radians(20.0)):
        # p0 + a u0 = p1 + b u1
        rhs = p1 - p0
        a = (rhs[0] * u1[1] - rhs[1] * u1[0]) / cross
        return p0 + a * u0
    x0 = p0 + np.dot(v - p0, u0) * u0
    x1 = p1 + np.dot(v - p1, u1) * u1
    return 0.5 * (x0 + x1)


def fit_hull(points2d, *, max_edge: float | None = None, simplify: float = 0.01,
             grid: float = DEFAULT_GRID, debias: bool = True, what: str = "concave hull") -> Hull:
    """Fit the outline of 2D scanned points; see the module docstring for the pipeline.

    ``max_edge``: maximum boundary edge length in metres (the paper's ``alpha``); ``None`` = adaptive
    (4x the point spacing after the grid reduction, at least 2 cm).  It grows automatically when the
    outline would collapse through an occlusion gap (flag ``hull_length_increased``).
    ``simplify``: Douglas-Peucker tolerance in metres (0 = none); the simplified edges are re-fitted
    to the points.  ``grid``: cell of the cell-mean reduction in metres (0 = none).  ``debias``:
    moving-least-squares projection and edge re-fit on/off.  ``what`` names the outline in error
    messages.  Raises FitError for fewer than 3 distinct points or collinear input.
    """
    pts = _validate(points2d)
    n_in = len(pts)
    _check_not_degenerate(pts, what)
    # work near the origin (GEOS robustness), shifted by whole grid cells so that the reduction
    # grid stays where it is in world coordinates when points are dropped or moved
    cell = grid if grid and grid > 0 else 1e-3
    shift = np.round(col_mean(pts) / cell) * cell
    pts = pts - shift
    hull = _fit_centred(pts, n_in, max_edge, simplify, grid, debias, what, shift)
    if np.any(shift != 0):
        hull.polygon = shapely.transform(hull.polygon, lambda c: c + shift)
        if not hull.polygon.is_valid:     # a near-touching ring can cross after the rounding
            fixed = _largest_polygon(hull.polygon)
            if fixed is None:
                raise FitError(f"{what}: could not build a valid outline")
            hull.polygon = orient(fixed, 1.0)
    return hull


#: A point is isolated when its second neighbour is this many times farther than its neighbours'.
ISOLATED_RATIO = 3.0
#: Hull points are rounded to this (m) and sorted before the triangulation.
CANONICAL_ROUND = 1e-7


def _canonical(pts: np.ndarray) -> np.ndarray:
    """``pts`` rounded to CANONICAL_ROUND and in lexicographic order.  GEOS' triangulation and
    the erosion's order among equally long edges depend on the input order and on the last bits
    of the coordinates (sums in another order): permuting the points or moving them by 1e-9 m
    moved hulls by up to 45 mm.  Rounded and sorted, the input is the same set either way."""
    q = np.round(pts / CANONICAL_ROUND) * CANONICAL_ROUND
    return q[np.lexsort((q[:, 1], q[:, 0]))]


def _drop_interior(pts: np.ndarray, cell: float, offset: np.ndarray) -> np.ndarray:
    """``pts`` without the points deep inside a filled area: those whose grid cell (``cell``
    metres, anchored like :func:`grid_reduce`) has all 24 cells around it occupied.  With cells of
    at most a quarter of the hull length, points of neighbouring cells are closer than the length,
    so the hull never erodes into such a block: its inner points cannot be on the outline, and a
    filled face (a plan, a visible top) triangulates as its boundary band only."""
    if len(pts) < 200:
        return pts
    ij = np.floor((pts + offset) / cell).astype(np.int64)
    ij -= ij.min(axis=0) - 2
    shape = ij.max(axis=0) + 3
    if shape[0] * shape[1] > 4_000_000:
        return pts
    occ = np.zeros(tuple(shape), dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    deep = ndimage.binary_erosion(occ, structure=np.ones((5, 5), dtype=bool))
    keep = ~deep[ij[:, 0], ij[:, 1]]
    return pts[keep] if keep.sum() >= 8 else pts


def _fit_centred(pts: np.ndarray, n_in: int, max_edge, simplify, grid, debias, what,
                 shift=(0.0, 0.0)) -> Hull:
    flags: list[str] = []
    diag = float(np.hypot(*col_ptp(pts)))
    work = pts
    if grid and grid > 0 and len(pts) > GRID_MIN_POINTS:
        work = grid_reduce(pts, min(grid, 0.02 * diag))
    if len(work) < 8:
        poly = _largest_polygon(MultiPoint(work).convex_hull)
        if poly is None:
            raise FitError(f"{what}: the points do not enclose an area")
        flags.append("hull_convex_fallback")
        return _finish(poly, np.inf, 0.0, n_in, len(work), flags, 0.0, what)

    k = min(MLS_NEIGHBOURS, len(work) - 1)
    dist, idx = cKDTree(work).query(work, k=k + 1)
    spacing = float(np.median(dist[:, 2]))  # 2nd neighbour: ~ the spacing along a scanned curve
    length0 = _start_length(max_edge, spacing, what)
    if debias:
        work, dist, idx = _drop_isolated(work, dist, idx, length0, k)
    hull_pts = work
    if debias:
        work, u = _mls(work, idx, MLS_LINEARITY)
        seals = _gap_seals(work, idx, u, gap=length0, max_gap=min(3.0, 0.5 * diag),
                           step=0.5 * length0)
        hull_pts = np.concatenate([work, seals]) if len(seals) else work
        if len(seals):
            flags.append("hull_gaps_sealed")

    delta = min(float(np.clip(1.5 * spacing, 0.01, 0.05)), 0.02 * diag)
    # thinned hulls only of de-biased points: their cell means stay on the faces
    search = _HullSearch(hull_pts, spacing, delta, cell=grid if debias and grid and grid > 0 else 0.0,
                         anchor=shift)
    poly, cur = search.grow(length0, diag, what)
    if poly is not None and cur > length0 * 1.0001:
        poly, cur = _continuous_length(search.attempt, cur / LENGTH_GROWTH, cur, length0, poly)
    if poly is None:
        poly = _largest_polygon(search.mp.convex_hull)
        if poly is None:
            raise FitError(f"{what}: the points do not enclose an area")
        flags.append("hull_convex_fallback")
        cur = np.inf
    elif cur > length0 * LENGTH_FLAG:
        flags.append("hull_length_increased")

    # outline samples (a scanned ring) or a filled area (e.g. a visible top face)?
    filled = debias and _filled(poly, work, delta)
    if filled:
        flags.append("hull_filled_area")
    refine = debias and not filled and simplify and simplify > 0
    return _finish(poly, cur, spacing, n_in, len(work), flags, simplify, what,
                   refine_points=work if refine else None,
                   band=max(1.5 * simplify, 2.0 * spacing) if refine else 0.0)


def _drop_isolated(work: np.ndarray, dist: np.ndarray, idx: np.ndarray, length: float, k: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points without the isolated ones (stray points, mixed pixels): those with fewer than
    two other points within the hull ``length`` and within ISOLATED_RATIO times their
    neighbours' own such distance, with their neighbours (distances, indices)
    re-found.  Such a point is on no outline the hull can follow with edges of that length; kept,
    it is a vertex the erosion may not pass (GEOS keeps the hull simple), so that whether the
    hull stops at it or cuts in beside it changed with any dropped point nearby."""
    # isolated from its own neighbours too: a sparse face (wider spacing than the hull length,
    # e.g. at a grazing angle under an explicit length) is points whose neighbours are as sparse
    near = np.median(dist[idx[:, 1:], 2], axis=1)
    keep = (dist[:, 2] <= length) | (dist[:, 2] <= ISOLATED_RATIO * near)
    if keep.all() or keep.sum() < max(8, 0.5 * len(work)):
        return work, dist, idx
    work = work[keep]
    k = min(k, len(work) - 1)
    dist, idx = cKDTree(work).query(work, k=k + 1)
    return work, dist, idx


def _start_length(max_edge, spacing: float, what: str) -> float:
    """The first hull length to try (m): ``max_edge``, or 4 x the point spacing (at least 2 cm)."""
    if max_edge is None:
        return max(4.0 * spacing, 0.02)
    length0 = float(max_edge)
    if not np.isfinite(length0) or length0 <= 0:
        raise FitError(f"{what}: the hull's maximum edge length (max_edge) must be a positive "
                       f"number of metres, got {max_edge!r}")
    return length0


def _filled(poly: Polygon, work: np.ndarray, delta: float) -> bool:
    """Whether the points fill an area (a visible face) rather than sample an outline: more than
    20 % of them deep inside the hull (which contains every point), far from its boundary."""
    dense = shapely.get_coordinates(shapely.segmentize(poly.exterior, delta))
    far, _ = cKDTree(dense).query(work, distance_upper_bound=3.0 * delta)
    return float(np.mean(~np.isfinite(far))) > 0.2


class _HullSearch:
    """Concave hulls of one point set (M, 2) at growing lengths until one is a solid region.

    Uses GEOS' concave hull by length when the installed shapely has it (one triangulation per
    try), else :func:`_geos_hull` over the Delaunay edge range.  A triangulation that fails is
    retried on the points without duplicates, then slightly jittered (fixed seed)."""

    def __init__(self, hull_pts: np.ndarray, spacing: float, delta: float, cell: float = 0.0,
                 anchor=(0.0, 0.0)):
        self.by_length = _by_length()
        self.spacing = spacing
        self.delta = delta
        self.cell = cell
        self.anchor = np.asarray(anchor, dtype=np.float64)
        self._triangulate(hull_pts)

    def _triangulate(self, hull_pts: np.ndarray) -> None:
        hull_pts = _canonical(hull_pts)
        self.hull_pts = hull_pts
        self._thinned: dict[int, tuple] = {}
        self._convex_area = None
        if self.by_length is not None:
            self.mp, self.emin, self.emax = _multipoint(hull_pts), 0.0, np.inf
        else:
            self.mp, self.emin, self.emax = _triangulable(hull_pts, self.spacing)

    @property
    def convex_area(self) -> float:
        """The area of the points' convex hull (only a hull that did not turn solid needs it)."""
        if self._convex_area is None:
            self._convex_area = float(self.mp.convex_hull.area)
        return self._convex_area

    def levels(self, length: float) -> tuple[int, int]:
        """The grid levels for a hull of ``length``: cells of ``base * 2**level`` metres.  The
        thinning level (cells of at most HULL_CELL_SHARE of the length and HULL_CELL_MAX; 0 = the
        points as they are) and the level of the interior filter (cells of at most a quarter of
        the length; -1 = none).  Powers of two of one world-anchored cell: a small change of the
        points or of the length does not move the grid, it only rarely switches a level."""
        base = self.cell if self.cell > 0 else DEFAULT_GRID
        top = min(HULL_CELL_SHARE * length, HULL_CELL_MAX) / base
        thin = int(np.floor(np.log2(top))) if self.cell > 0 and top >= 2.0 else 0
        inner = 0.25 * length / base
        return thin, (int(np.floor(np.log2(inner))) if inner >= 1.0 else -1)

    def points_at(self, levels: tuple[int, int]) -> tuple:
        """(MultiPoint, emin, emax) of the hull points thinned and filtered at ``levels``."""
        if levels == (0, -1):
            return self.mp, self.emin, self.emax
        if levels not in self._thinned:
            base = self.cell if self.cell > 0 else DEFAULT_GRID
            pts = self.hull_pts
            if levels[0] > 0:
                c = base * 2.0 ** levels[0]
                pts = grid_reduce(pts, c, offset=np.mod(self.anchor, c))
            if levels[1] >= 0:
                c = base * 2.0 ** levels[1]
                pts = _drop_interior(pts, c, np.mod(self.anchor, c))
            pts = _canonical(pts)
            if self.by_length is not None:
                self._thinned[levels] = (_multipoint(pts), 0.0, np.inf)
            else:
                self._thinned[levels] = _triangulable(pts, self.spacing)
        return self._thinned[levels]

    def hull_at(self, length: float) -> Polygon | None:
        mp, emin, emax = self.points_at(self.levels(length))
        if self.by_length is not None:
            return _largest_polygon(self.by_length(mp, length))
        return _geos_hull(mp, length, emin, emax)

    def solid(self, cand: Polygon | None, length: float) -> bool:
        """Whether the hull is a solid region (not collapsed into a band through a gap)."""
        if cand is None:
            return False
        delta = self.delta
        test = cand.simplify(0.25 * delta, preserve_topology=True)   # fewer vertices: faster
        if test.geom_type != "Polygon" or test.is_empty:
            test = cand
        samples = _boundary_samples(test, delta)         # the same samples serve both tests
        return (_thin_fraction(test, delta, samples) <= THIN_FRACTION
                and _channel_fraction(test, max(0.75 * length, delta), delta, samples)
                <= THIN_FRACTION)

    def attempt(self, length: float) -> Polygon | None:
        try:
            cand = self.hull_at(length)
        except shapely.errors.GEOSException:
            return None
        return cand if self.solid(cand, length) else None

    def _retry(self, failures: int, what: str) -> None:
        if failures > 2 or (failures == 2 and self.by_length is None):
            raise FitError(f"{what}: the points cannot be triangulated") from None
        hull_pts = self.hull_pts
        if self.by_length is not None and failures == 1:    # as _triangulable: duplicates first
            q = np.round(hull_pts / 1e-4).astype(np.int64)
            _, keep = np.unique(q, axis=0, return_index=True)
            hull_pts = hull_pts[np.sort(keep)]
        else:
            hull_pts = hull_pts + np.random.default_rng(0).normal(0, 5e-5, hull_pts.shape)
        self._triangulate(hull_pts)

    def grow(self, length0: float, diag: float, what: str) -> tuple[Polygon | None, float]:
        """The first solid hull from ``length0`` on, growing by LENGTH_GROWTH, and its length;
        (None, last length) when even the convex hull is reached without one."""
        cur, failures = length0, 0
        while True:
            try:
                cand = self.hull_at(cur)
            except shapely.errors.GEOSException:
                failures += 1
                self._retry(failures, what)
                continue
            if self.solid(cand, cur):
                return cand, cur
            if cur >= self.emax:  # already the convex hull
                return None, cur
            if self.by_length is not None and (cur > 2.0 * diag or (
                    cand is not None and cand.area >= self.convex_area * (1.0 - 1e-12))):
                return None, cur  # the convex hull: no longer length changes anything
            cur *= LENGTH_GROWTH


#: Bisection steps that locate the shortest solid length between two growth steps, and the margin
#: kept above it (a share of how far it is above the starting length).
LENGTH_BISECTIONS = 4
LENGTH_MARGIN = 0.5
#: Flag ``hull_length_increased`` above this share of the starting length (not at any increase:
#: a length just above the start is one a tiny change of the points can take away again).
LENGTH_FLAG = 1.25


def _continuous_length(attempt: Callable, lo: float, hi: float, length0: float,
                       poly: Polygon) -> tuple[Polygon, float]:
    """The hull at a length that varies continuously with the points, given a collapsed length
    ``lo`` and a solid one ``hi`` (``poly``): the shortest solid length L* is bisected (in log
    space), and the hull is taken at ``L* + LENGTH_MARGIN * (L* - length0)``.  Growing in fixed
    steps instead made the result jump by a whole step when a tiny change of the points moved
    the collapse across one; here L* moves with the points and the margin vanishes as L* comes
    down to ``length0``, where no growth is needed at all."""
    for _ in range(LENGTH_BISECTIONS):
        mid = float(np.sqrt(lo * hi))
        got = attempt(mid)
        if got is not None:
            hi, poly = mid, got
        else:
            lo = mid
    final = hi + LENGTH_MARGIN * (hi - length0)
    got = attempt(final)
    return (got, final) if got is not None else (poly, hi)


def _finish(poly: Polygon, length: float, spacing: float, n_in: int, n_used: int,
            flags: list[str], simplify: float, what: str, refine_points: np.ndarray | None = None,
            band: float = 0.0) -> Hull:
    if simplify and simplify > 0:
        simp = _largest_polygon(poly.simplify(simplify, preserve_topology=True))
        if simp is not None and len(simp.exterior.coords) >= 4 and simp.area > 0.5 * poly.area:
            poly = simp
            if refine_points is not None:
                poly = _refine_edges(poly, refine_points, band)
    poly = orient(Polygon(poly.exterior), 1.0)
    if not poly.is_valid or poly.area <= 0:
        fixed = _largest_polygon(poly)
        if fixed is None:
            raise FitError(f"{what}: could not build a valid outline")
        poly = orient(fixed, 1.0)
    return Hull(polygon=poly, length=float(length), spacing=spacing, n_points=n_in,
                n_used=n_used, flags=flags)


def hull_polygon(points2d, *, max_edge: float | None = None, simplify: float = 0.01) -> Polygon:
    """The outline of 2D points as a shapely Polygon (CCW, valid, simple); see :func:`fit_hull`."""
    return fit_hull(points2d, max_edge=max_edge, simplify=simplify).polygon


def concave_hull(points2d, *, max_edge: float | None = None, simplify: float = 0.01) -> np.ndarray:
    """The concave hull of 2D points: an (M, 2) counter-clockwise outer ring, not closed.

    ``max_edge`` is the maximum boundary edge length in metres (the paper's ``alpha``; ``None`` =
    adaptive from the point spacing, a few cm on dense scans).  ``simplify`` is the Douglas-Peucker
    tolerance in metres.  Robust to noise (grid reduction + moving-least-squares de-biasing),
    occlusion gaps and sparse points; see :func:`fit_hull`.  Raises FitError for fewer than 3
    distinct points or collinear input.
    """
    return fit_hull(points2d, max_edge=max_edge, simplify=simplify).ring

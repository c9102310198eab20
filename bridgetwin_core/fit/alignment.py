"""IFC 4.3 bodies of the fitted bridge: the deck's alignment as layout segments, and one gap-free
solid per sliced component.

1. Horizontal layout (:func:`fit_horizontal`): the plan curvature of the fitted deck alignment is
   approximated by a continuous piecewise-linear function of length over n equal pieces (a chain of
   clothoids), least squares on the heading; a piece whose curvature is nearly zero becomes a LINE,
   one whose curvature hardly changes a CIRCULARARC.  n grows until the plan residual (largest
   distance between the layout and the fitted curve) is below :data:`TOLERANCE`.
2. Vertical layout (:func:`fit_vertical`): z(d) as a C1 chain of parabolic arcs (gradient linear in
   length, least squares on the heights); a piece with nearly no curvature becomes a
   CONSTANTGRADIENT.  Same stopping rule.
3. Cant stays in the cross-sections: each section is the measured outline (offset, height above
   the alignment), crossfall and superelevation included, so no IfcAlignmentCant is written (it is
   also a railway entity: its RailHeadDistance has no meaning on a road deck).
4. The deck becomes one :class:`~bridgetwin_core.model.Loft` along that alignment
   (:func:`deck_loft`): the paper's slice sections at the slices' mid stations, the end slices' at
   the deck ends, all resampled to one point count with corresponding points
   (:func:`corresponding_rings`), plus interpolated sections every :data:`LOFT_STEP` so a mesh
   follows the curve.  A sliced pier or a catalogue-fallback girder becomes one loft through its
   slices' mid sections (:func:`slices_loft`).
5. Every polygon outline keeps at least :data:`CLEARANCE` between a vertex and the edges not at
   that vertex (:func:`open_narrow` moves the vertex away): OpenCASCADE builds near-self-touching
   profiles too small.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely

from ..geometry.polygon import polygon_area
# every ring vertex near a non-adjacent edge, the O(M log M) sweep compiled where numba is present
from ..geometry.segments import close_vertex_edges
from ..kinds import KINDS
from ..mesh import profile_ring
from ..model import (Alignment, BridgeModel, Element, Extrusion, HorizontalSegment, Loft, Profile,
                     VerticalSegment)

if TYPE_CHECKING:                    # twin builds the contexts and imports this module
    from .twin import SlabContext

__all__ = ["fit_horizontal", "fit_vertical", "fit_deck_alignment", "deck_loft", "slices_loft",
           "corresponding_rings", "canonical_ring", "open_narrow", "keeps_clearance", "min_clearance", "add_bodies", "skew_coordinates",
           "square_cut", "skewed_cut", "square_flaw", "SQUARE_TOLERANCE", "WEDGE_MARGIN"]

#: Largest distance (m) of a fitted layout from the curve it approximates before it gets more pieces.
#: The deck sections are placed relative to the layout with its local residual added back
#: (:func:`deck_loft`), so this bounds the design alignment's deviation, not the deck's.
TOLERANCE = 0.01
#: Most pieces per layout.
MAX_PIECES = 12
#: A piece whose curvature moves the curve less than this (m) from the simpler segment is one
#: (a straight deck's fitted curve has radii of tens of km: noise, and web-ifc 0.0.81 stalls on
#: such arcs).
SNAP = 0.002
SNAP_LINE = 0.01
#: A fitted plan curve whose radius is everywhere above this (m) is a straight line: the paper's
#: parabola gives a straight deck a radius of tens of km from the scan noise alone.
STRAIGHT_RADIUS = 20_000.0
#: A fitted plan curve is one LINE when a straight line through the deck's measured centre points
#: (:func:`deck_centres`) departs from them by at most this much (m) more than the fitted curve does:
#: its curvature is then not significant against the fit's own residual.  Measured on the 'skewed'
#: preset: the fitter's R = 9.85 km (a 4 cm sagitta, pulled by the skewed ends) leaves the centres
#: 34 mm off, a line 7 mm, so it is a line; on 'curved' (R = 236 m) a line is 1.28 m off, the
#: curve 5 mm.  The deck stays where it was fitted: its sections carry the layout's residual.
LINE_SIGNIFICANCE = 0.003
#: Spacing (m) of the interpolated sections of a deck loft along the alignment.
LOFT_STEP = 1.0
#: Least distance (m) between an outline vertex and the outline's other edges.
CLEARANCE = 0.001
#: Least spacing (m) of consecutive resampled section points: OpenCASCADE builds an
#: IfcSectionedSolidHorizontal with faces tens of cm off where points are 1-2 mm apart.
MIN_SPACING = 0.005
#: A section point within this (m) of the line through its neighbours on every section is dropped.
FLAT = 0.002
#: A point sliding past a corner between sections is dropped only if that changes no outline's
#: area by more than this share.
UNTWIST_CUT = 0.002
#: Where an outline turns by more than this (degrees) between the points :data:`FEATURE_SCALE` (m)
#: before and after a vertex along it, the vertex is a corner, a feature the corresponding points
#: of other outlines are matched by (:func:`corresponding_rings`).
FEATURE_TURN = 45.0
FEATURE_SCALE = 0.05
#: A section vertex this close (m, along the outline, once its corners are matched) to a reference
#: vertex is matched to it.
SNAP_ALONG = 0.15
#: A corner is matched to a reference corner at most this share of the reference's size away.
FEATURE_REACH = 0.1
#: :func:`min_clearance` looks for its least distance within this (m) first (an R-tree query), and
#: computes every vertex-edge distance only when nothing is that close.
_CLEARANCE_PROBE = 0.01
#: An outline vertex within this (m) of the line through its neighbours (or of its predecessor) is
#: no vertex of the shape: far below any scanned feature, far above the float noise of points
#: computed on a line (:func:`canonical_ring`).
COLLINEAR = 1e-6
#: The direction whose least vertex starts a canonical ring: generic (no deck edge is square to
#: it), so two vertices tie for it only by coincidence.
_START = np.array([1.0, 0.3183])
_SAMPLES = 801
#: Largest distance (m) between a skewed loft's polyline and its linear interpolation between the
#: sections square to the alignment that replace its skewed ones (:func:`square_cut`).
SQUARE_TOLERANCE = 0.0005
#: Distance (m) of the first / last square section inside the deck from the end section's nearest
#: point along the alignment: no end wedge face degenerates to a point.
WEDGE_MARGIN = 0.05
#: A skewed deck's one sectioned solid (:func:`skewed_cut`) starts and ends this far (m, along the
#: alignment) inside its acute corners: its first and last sections need an area.
CORNER = 0.01
#: ... and starts at most this much (m) farther in where a section nearer the corner is not clean.
CORNER_REACH = 0.1
#: An end-face segment holding fewer than this many CLEARANCEs per point waiting on it spreads
#: them over the whole cut outline beyond the reached points (:func:`_along_cut`); only where
#: the segment cannot hold them: that outline can fold back along the segment (random-s68 at 1.5)
FACE_ROOM = 1.1


# --------------------------------------------------------------------------------------------------
# layouts

def _integrals(d: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(len(d), n+1): the integral from 0 to d of each hat function on ``knots`` (exact)."""
    grid = np.union1d(np.linspace(knots[0], knots[-1], 4 * _SAMPLES), knots)
    hats = np.column_stack([np.interp(grid, knots, np.eye(len(knots))[j]) for j in range(len(knots))])
    cum = np.concatenate([np.zeros((1, len(knots))),
                          np.cumsum(0.5 * (hats[1:] + hats[:-1]) * np.diff(grid)[:, None], axis=0)])
    return np.column_stack([np.interp(d, grid, cum[:, j]) for j in range(len(knots))])


def _horizontal_segments(start, heading0, knots, kappa, at_knots) -> list[HorizontalSegment]:
    """The layout segments of the curvature ``kappa`` at ``knots``; a piece snapped to a LINE runs
    along the chord of the fitted curve (``at_knots``: its points at the knots), not along the
    tangent it starts with."""
    segs, p, th = [], np.asarray(start, dtype=np.float64), float(heading0)
    for j in range(len(knots) - 1):
        L = float(knots[j + 1] - knots[j])
        k0, k1 = float(kappa[j]), float(kappa[j + 1])
        if max(abs(k0), abs(k1)) * L * L / 8.0 < SNAP_LINE:
            kind, k0, k1 = "LINE", 0.0, 0.0
            chord = at_knots[j + 1] - p
            th = float(np.arctan2(chord[1], chord[0]))
            L = float(np.hypot(*chord))
        elif abs(k1 - k0) * L * L / 16.0 < SNAP:
            kind, k0 = "CIRCULARARC", 0.5 * (k0 + k1)
            k1 = k0
        else:
            kind = "CLOTHOID"
        seg = HorizontalSegment(kind, p.copy(), th, k0, k1, L)
        segs.append(seg)
        p, th = seg.point([L])[0], float(seg.heading(L))
    return segs


def _residual(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    e = np.linalg.norm(np.atleast_2d(a - b).reshape(len(a), -1), axis=1)
    return float(e.max()), float(np.sqrt(np.mean(e * e)))


def fit_horizontal(point_xy, tangent_xy, s0: float, s1: float, straight: bool = False):
    """Plan layout of the curve ``point_xy(s) -> (N, 2)`` (unit tangents ``tangent_xy``) over
    stations [s0, s1]: (segments, max residual m, rms residual m); ``straight``: the curve's
    curvature is known not to be significant (one LINE along the chord)."""
    s = np.linspace(s0, s1, _SAMPLES)
    d = s - s0
    p = point_xy(s)
    t = tangent_xy(s)
    theta = np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
    kappa = np.gradient(theta, d)
    if straight or np.max(np.abs(kappa)) < 1.0 / STRAIGHT_RADIUS:   # a straight deck: one LINE along the chord
        segs = _horizontal_segments(p[0], theta[0], np.array([0.0, d[-1]]), np.zeros(2), p[[0, -1]])
        worst, rms = _residual(Alignment("", segs, []).point_xy(d), p)
        return segs, worst, rms
    best = None
    for n in range(1, MAX_PIECES + 1):
        knots = np.linspace(0.0, d[-1], n + 1)
        B = _integrals(d, knots)
        kappa, *_ = np.linalg.lstsq(B, theta - theta[0], rcond=None)
        segs = _horizontal_segments(p[0], theta[0], knots, kappa, point_xy(s0 + knots))
        al = Alignment("", segs, [])
        worst, rms = _residual(al.point_xy(d), p)
        if best is None or worst < best[1]:
            best = (segs, worst, rms)
        if worst <= TOLERANCE:
            break
    return best


def _vertical_segments(knots, z0, g0, c) -> list[VerticalSegment]:
    segs, z, g = [], float(z0), float(g0)
    for j in range(len(knots) - 1):
        L = float(knots[j + 1] - knots[j])
        g1 = g + float(c[j]) * L
        seg = VerticalSegment("PARABOLICARC" if c[j] != 0 else "CONSTANTGRADIENT",
                              float(knots[j]), L, z, g, g1)
        segs.append(seg)
        z, g = float(seg.height(knots[j + 1])), g1
    return segs


def fit_vertical(z_of_s, s0: float, s1: float):
    """Vertical layout of heights ``z_of_s(s)`` over stations [s0, s1] (distance 0 at s0):
    (segments, max residual m, rms residual m)."""
    s = np.linspace(s0, s1, _SAMPLES)
    d = s - s0
    z = np.asarray(z_of_s(s), dtype=np.float64)
    best = None
    for n in range(1, MAX_PIECES + 1):
        knots = np.linspace(0.0, d[-1], n + 1)
        # z = z0 + g0 d + sum_j c_j * (double integral of the box of piece j)
        Q = np.column_stack([_double(d, knots, j) for j in range(n)])
        free = np.ones(n, dtype=bool)
        for _ in range(2):           # fit, snap the nearly straight pieces, refit without them
            A = np.column_stack([np.ones_like(d), d, Q[:, free]])
            coef, *_ = np.linalg.lstsq(A, z, rcond=None)
            c = np.zeros(n)
            c[free] = coef[2:]
            L = np.diff(knots)
            straight = np.abs(c) * L * L / 8.0 < SNAP
            if not np.any(straight & free):
                break
            free &= ~straight
        segs = _vertical_segments(knots, coef[0], coef[1], c)
        al = Alignment("", [], segs)
        worst, rms = _residual(al.z(d)[:, None], z[:, None])
        if best is None or worst < best[1]:
            best = (segs, worst, rms)
        if worst <= TOLERANCE:
            break
    return best


def _double(d: np.ndarray, knots: np.ndarray, j: int) -> np.ndarray:
    """Double integral from 0 of the indicator of piece j: 0 before it, (d-a)^2/2 in it, linear after."""
    a, b = knots[j], knots[j + 1]
    inside = np.clip(d, a, b) - a
    return 0.5 * inside * inside + (b - a) * np.maximum(d - b, 0.0)


def curvature_significant(al, stations: np.ndarray, offsets: np.ndarray) -> bool:
    """Whether the plan curvature of the slab fitter's alignment ``al`` is significant: the deck's
    measured centre points (``offsets`` left of ``al`` at ``stations``) are farther from their best
    straight line than from the fitted curve by more than :data:`LINE_SIGNIFICANCE`."""
    if len(stations) < 3:
        return True
    t = al.tangent_xy(stations)
    p = al.point_xy(stations) + offsets[:, None] * np.column_stack([-t[:, 1], t[:, 0]])
    c = p - p.mean(axis=0)
    direction = np.linalg.svd(c, full_matrices=False)[2][0]
    off_line = c[:, 0] * direction[1] - c[:, 1] * direction[0]
    line = float(np.abs(off_line).max())
    curve = float(np.abs(offsets - offsets.mean()).max())
    return line > curve + LINE_SIGNIFICANCE


def deck_centres(fitted, el: Element, profiles: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(mid stations, offsets): the middle of each slice section's lateral extent, left of the
    fitted curve ``fitted``, the slab fitter's chord shift removed (as :func:`deck_loft` does)."""
    props = el.slice_properties
    mid = np.array([0.5 * (p["Station"] + p["StationEnd"]) for p in props])
    length = np.array([p["StationEnd"] - p["Station"] for p in props])
    shift = -fitted.curvature(mid) * length * length / 16
    centre = np.array([0.5 * (p[:, 0].max() + p[:, 0].min()) for p in profiles])
    return mid, centre - shift


def fit_deck_alignment(name: str, al, s_lo: float, s_hi: float, station0: float,
                       straight: bool = False) -> Alignment:
    """The IFC layouts of the slab fitter's alignment ``al`` (``point_xy``, ``tangent_xy``, ``z``)
    from station ``s_lo`` to ``s_hi``; ``station0`` is the station written at its start;
    ``straight``: its plan curvature is not significant (:func:`curvature_significant`)."""
    h, h_max, h_rms = fit_horizontal(al.point_xy, al.tangent_xy, s_lo, s_hi, straight)
    v, v_max, v_rms = fit_vertical(al.z, s_lo, s_hi)
    return Alignment(name, h, v, start_station=float(station0), residuals={
        "HorizontalMax": h_max, "HorizontalRms": h_rms, "VerticalMax": v_max, "VerticalRms": v_rms,
        "HorizontalSegments": len(h), "VerticalSegments": len(v)})


# --------------------------------------------------------------------------------------------------
# outlines

def open_narrow(ring: np.ndarray, clearance: float = CLEARANCE) -> np.ndarray:
    """``ring`` (M, 2, counter-clockwise) with every vertex at least ``clearance`` from the edges
    not at it: a vertex closer to another edge (a concave hull nearly touching itself across a
    slit or a neck) is moved straight away from that edge's nearest point.  ``ring`` itself is
    returned when it already keeps the clearance."""
    ring = np.asarray(ring, dtype=np.float64)
    if keeps_clearance(ring, clearance):
        return ring
    keep = np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1) > 1e-9     # repeated points
    out = _push_apart(ring[keep], clearance)
    if shapely.Polygon(out).is_valid and keeps_clearance(out, clearance):
        return out
    # a pinch or a crossing: the outline simplified at a few millimetres, which opens it
    poly = shapely.make_valid(shapely.Polygon(ring))
    poly = max(shapely.get_parts(shapely.buffer(poly, 0)), key=lambda g: g.area)
    poly = shapely.simplify(poly, 2 * clearance)
    out = np.asarray(shapely.orient_polygons(poly).exterior.coords)[:-1]
    for _ in range(len(out)):            # last resort: drop the offending vertices (spikes)
        at = _closest_vertex(out, clearance) if len(out) >= 4 else None
        if at is None or len(out) <= 4:
            break
        out = _push_apart(np.delete(out, at, axis=0), clearance)
    return out


def canonical_ring(ring: np.ndarray, tol: float = COLLINEAR, restart: bool = True) -> np.ndarray:
    """``ring`` (M, 2) as its shape alone: without repeated vertices and vertices on a straight
    line through their neighbours (within ``tol``), starting (``restart``) at its least vertex
    along :data:`_START`.  The slab fitter adds bridged-soffit and completed-top points on straight
    lines: a 1e-9 m move of the input (or a permuted input) kept or dropped some of them, or
    started the hull elsewhere, and the lofts' correspondence (which follows vertices) moved the
    deck by 36 mm though every slice's outline was the same to 1e-9 m."""
    r = np.asarray(ring, dtype=np.float64)
    while len(r) > 3:
        r = r[np.linalg.norm(r - np.roll(r, 1, axis=0), axis=1) > tol]
        flat = _bend(r[None]) < tol
        if not flat.any() or len(r) - flat.sum() < 3:
            break
        flat[1:] &= ~flat[:-1]           # never two neighbours at once: each keeps its line
        flat[-1] &= not flat[0]
        r = r[~flat]
    return np.roll(r, -int(np.argmin(r @ _START)), axis=0) if restart else r


def _push_apart(ring: np.ndarray, clearance: float, target: float = 1.5) -> np.ndarray:
    """``ring`` with each vertex closer than ``clearance`` to an edge not at it moved straight away
    from that edge (same vertex count)."""
    out = np.array(ring, dtype=np.float64)
    for _ in range(20):                  # a move can bring another vertex near: repeat
        i, _, dist, near = _nearest_close_edges(out, 1.01 * clearance)    # a margin over rounding
        if not len(i):
            break
        away = out[i] - near
        norm = np.linalg.norm(away, axis=1, keepdims=True)
        away = np.where(norm > 1e-12, away / np.maximum(norm, 1e-300), 0.0)
        out[i] += away * (target * clearance - dist)[:, None]
    return out


def _vertex_edge_distances(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, M) distance of vertex i to edge j (p[j], p[j+1]), inf for the two edges at vertex i,
    and (M, M, 2) the nearest points."""
    m = len(p)
    a, b = p, np.roll(p, -1, axis=0)
    ab = b - a
    t = np.einsum("ijk,jk->ij", p[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-30)
    q = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    dist = np.linalg.norm(p[:, None, :] - q, axis=2)
    i = np.arange(m)
    dist[i, i] = np.inf                                    # edge starting at the vertex
    dist[i, (i - 1) % m] = np.inf                          # edge ending at it
    return dist, q


def _nearest_close_edges(p: np.ndarray, radius: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist, q) for each vertex i (increasing) of ``p`` closer than ``radius`` to an edge not
    at it: its nearest such edge j (the first of equals, as argmin over a row of
    :func:`_vertex_edge_distances`), the distance and the nearest point."""
    i, j, dist, q = close_vertex_edges(p, radius)           # sorted by i, then j
    if not len(i):
        return i, j, dist, q
    # per vertex the least distance, the first j of equals: a segmented min and a first match
    # (linear; a lexsort by (i, dist, j) picks the same pair, and costs most of a push on a ring
    # with thousands of close pairs)
    starts = np.flatnonzero(np.concatenate([[True], i[1:] != i[:-1]]))
    group = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(i))))
    hit = dist == np.minimum.reduceat(dist, starts)[group]
    pick = np.flatnonzero(hit)
    pick = pick[np.concatenate([[True], group[pick][1:] != group[pick][:-1]])]
    return i[pick], j[pick], dist[pick], q[pick]


def _closest_vertex(p: np.ndarray, radius: float) -> int | None:
    """The vertex of ``p`` nearest to an edge not at it when that is closer than ``radius`` (the
    first of equals, as argmin over :func:`_vertex_edge_distances`), else None."""
    i, _, dist, _ = close_vertex_edges(p, radius)
    if not len(i):
        return None
    best = dist == dist.min()
    return int(i[best].min())


def keeps_clearance(ring: np.ndarray, clearance: float = CLEARANCE) -> bool:
    """Whether every vertex of ``ring`` (M, 2) is at least ``clearance`` from the edges not ending
    at it: ``min_clearance(ring) >= clearance``, asked of the vertices within ``clearance`` only
    (the least distance itself needs every vertex-edge pair when nothing is near: O(M^2))."""
    p = np.asarray(ring, dtype=np.float64)
    return len(p) < 4 or not len(close_vertex_edges(p, clearance)[0])


def min_clearance(ring: np.ndarray) -> float:
    """Least distance between a vertex of ``ring`` (M, 2) and an edge not ending at that vertex."""
    p = np.asarray(ring, dtype=np.float64)
    if len(p) < 4:
        return np.inf
    near = close_vertex_edges(p, _CLEARANCE_PROBE)[2]     # the usual case: the least is small
    return float(near.min()) if len(near) else float(_vertex_edge_distances(p)[0].min())


def _project_params(points: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Arc-length parameter in [0, 1) of the nearest point of closed ring ``ref`` to each point
    (each point's nearest edge from an R-tree of the edges: O(n log m))."""
    a, b = ref, np.roll(ref, -1, axis=0)
    ab = b - a
    seg = np.linalg.norm(ab, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
    src, j = tree.query_nearest(shapely.points(points), all_matches=False)
    j = j[np.argsort(src)]
    t = np.einsum("ij,ij->i", points - a[j], ab[j]) / np.maximum(seg[j] * seg[j], 1e-30)
    t = np.clip(t, 0.0, 1.0)
    return ((cum[j] + t * seg[j]) / cum[-1]) % 1.0


def _sample(ring: np.ndarray, params: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Points of ``ring`` whose vertices sit at increasing ``params`` (spanning less than one
    turn), at parameters ``at`` in [0, 1)."""
    closed = np.vstack([ring, ring[:1]])
    tp = np.concatenate([params, [params[0] + 1.0]])
    u = np.where(at < tp[0], at + 1.0, at)
    u = np.where(u >= tp[-1], u - 1.0, u)
    return np.column_stack([np.interp(u, tp, closed[:, 0]), np.interp(u, tp, closed[:, 1])])


def _projected_params(r: np.ndarray, ref: np.ndarray, ref_t: np.ndarray, snap: float):
    """``r`` rolled to start at its first anchor, and an increasing parameter on ``ref`` for each
    of its vertices: vertices near a reference vertex (along ``ref``, within ``snap``, each vertex
    placed where it projects onto ``ref``) are anchors at that vertex's parameter, the others
    spread between anchors by their arc length on ``r``.  O(n log m)."""
    t = _project_params(r, ref)
    j, gap = _nearest_param(t, ref_t)
    near = gap < snap
    anchor = np.full(len(r), -1.0)
    for jj in np.unique(j[near]):                 # each reference vertex once, its nearest
        idx = np.flatnonzero(near & (j == jj))
        anchor[idx[np.argmin(gap[idx])]] = ref_t[jj]
    if (anchor >= 0).sum() < 2:                   # nothing to match: start where vertex 0 projects
        anchor[:] = -1.0
        anchor[0] = t[0]
    return _spread(r, anchor)


def _arc_points(ring: np.ndarray, s: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Points of closed ``ring`` at arc lengths ``at`` (any, taken round the ring; ``s``: the
    arc length at each vertex and once round, (n + 1,))."""
    closed = np.vstack([ring, ring[:1]])
    u = np.mod(at, s[-1])
    return np.column_stack([np.interp(u, s, closed[:, 0]), np.interp(u, s, closed[:, 1])])


def _features(ring: np.ndarray, scale: float = FEATURE_SCALE) -> tuple[np.ndarray, np.ndarray]:
    """(indices, turn (radians, + left)) of the corners of counter-clockwise ``ring``: vertices
    where the outline turns by more than :data:`FEATURE_TURN` between the points ``scale`` before
    and after them along it (so a hull's small steps are no corners, a rounded corner is one),
    each the sharpest within ``scale`` of it.  O(n log n)."""
    seg = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    h = min(scale, 0.1 * s[-1])
    before = ring - _arc_points(ring, s, s[:-1] - h)
    after = _arc_points(ring, s, s[:-1] + h) - ring
    turn = np.arctan2(before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0],
                      np.einsum("ij,ij->i", before, after))
    sharp = np.abs(turn) > np.radians(FEATURE_TURN)
    order = np.argsort(-np.abs(turn))
    taken = np.zeros(len(ring), dtype=bool)
    keep = []
    for i in order[sharp[order]]:            # sharpest first; none within h of a kept one
        if not taken[i]:
            keep.append(i)
            near = np.abs((s[:-1] - s[i] + 0.5 * s[-1]) % s[-1] - 0.5 * s[-1]) < h
            taken |= near
    idx = np.sort(np.array(keep, dtype=int))
    return idx, turn[idx]


def _longest_increasing(u: np.ndarray) -> np.ndarray:
    """Indices of a longest strictly increasing subsequence of ``u`` (patience sorting, O(c log c))."""
    tails, tail_at, prev = [], [], np.full(len(u), -1)
    for i, x in enumerate(u):
        k = int(np.searchsorted(tails, x))
        if k == len(tails):
            tails.append(x)
            tail_at.append(i)
        else:
            tails[k], tail_at[k] = x, i
        prev[i] = tail_at[k - 1] if k else -1
    out, i = [], tail_at[-1] if tail_at else -1
    while i >= 0:
        out.append(i)
        i = prev[i]
    return np.array(out[::-1], dtype=int)


def _matched_features(r: np.ndarray, ref_feats, ref_t: np.ndarray) -> np.ndarray:
    """(n,) reference parameter of each corner of ``r`` matched to a reference corner (-1 for the
    other vertices): the nearest reference corner turning the same way, keeping the largest set
    that goes round both outlines in the same order (a longest increasing subsequence from each
    start)."""
    anchor = np.full(len(r), -1.0)
    idx, turn = _features(r)
    ref_idx, ref_turn = ref_feats[0], ref_feats[1]
    if len(idx) == 0 or len(ref_idx) == 0:
        return anchor
    from scipy.spatial import cKDTree
    k = min(4, len(ref_idx))
    # a corner moves little between sections of one component: farther than a tenth of the
    # reference's size it is another feature (a notch on the far side of a deck)
    radius = FEATURE_REACH * float(np.linalg.norm(np.ptp(ref_feats[3], axis=0)))
    dist, near = cKDTree(ref_feats[2]).query(r[idx], k=k)
    near, dist = near.reshape(len(idx), k), dist.reshape(len(idx), k)
    same = (np.sign(ref_turn[near]) == np.sign(turn)[:, None]) & (dist < radius)
    has = same.any(axis=1)
    pick = near[np.arange(len(idx)), np.argmax(same, axis=1)]
    idx, u = idx[has], ref_t[ref_idx[pick[has]]]
    best = np.array([], dtype=int)
    for start in range(len(idx)):            # a handful of corners: each as the start of the turn
        order = np.roll(np.arange(len(idx)), -start)
        kept = order[_longest_increasing((u[order] - u[start]) % 1.0)]
        if len(kept) > len(best):
            best = kept
    anchor[idx[best]] = u[best]
    return anchor


def _ring_params(r: np.ndarray, ref: np.ndarray, ref_t: np.ndarray, ref_feats, snap: float = 0.0):
    """``r`` rolled to start at its first anchor, and an increasing parameter on ``ref`` for each
    of its vertices: its corners matched to the reference's corners (:func:`_matched_features`)
    are anchors at their parameters, the other vertices spread between anchors by their arc length
    on ``r``, so points follow the outline's features, not the nearest point of another outline
    (on a thin deck plate that can be the other face).  O(n log n)."""
    anchor = _matched_features(r, ref_feats, ref_t)
    if (anchor >= 0).sum() < 2:                   # nothing to match: start where vertex 0 projects
        anchor[:] = -1.0
        anchor[0] = _project_params(r[:1], ref)[0]
    r, u = _spread(r, anchor)
    # then every vertex that lands within snap of a reference vertex (along the reference) is
    # matched to it too: the outlines' gentler features (haunches, soffit curves) correspond
    corners = np.roll(anchor, -_first_anchor(anchor))          # as r is rolled now
    near, gap = _nearest_param(u % 1.0, ref_t)
    snap_to = corners.copy()                      # the corners stay matched as they were
    taken = np.zeros(len(ref_t), dtype=bool)
    taken[_nearest_param(corners[corners >= 0] % 1.0, ref_t)[0]] = True
    for i in np.argsort(gap):                     # each reference vertex once, its nearest
        if gap[i] < snap and corners[i] < 0 and not taken[near[i]]:
            taken[near[i]] = True
            snap_to[i] = ref_t[near[i]]
    return _spread(r, snap_to)


def _first_anchor(anchor: np.ndarray) -> int:
    return int(np.flatnonzero(anchor >= 0)[0])


def _nearest_param(u: np.ndarray, ref_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For parameters ``u`` in [0, 1): the index of the nearest of the increasing reference
    parameters ``ref_t`` (cyclically) and the distance to it.  O(n log m)."""
    k = np.searchsorted(ref_t, u) % len(ref_t)
    cand = np.stack([k, (k - 1) % len(ref_t)])
    gap = np.abs((u[None] - ref_t[cand] + 0.5) % 1.0 - 0.5)
    j = np.argmin(gap, axis=0)
    return cand[j, np.arange(len(u))], gap[j, np.arange(len(u))]


def _spread(r: np.ndarray, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``r`` rolled to start at its first anchor (``anchor`` >= 0: a reference parameter), and an
    increasing parameter for each vertex: the anchors that go on around the ring at theirs, the
    other vertices spread between them by their arc length on ``r``."""
    first = _first_anchor(anchor)
    r, anchor = np.roll(r, -first, axis=0), np.roll(anchor, -first)
    base = anchor[0]
    a_idx = [0]
    for i in np.flatnonzero(anchor >= 0)[1:]:     # keep anchors that go on around the ring
        u = (anchor[i] - base) % 1.0
        if u > (anchor[a_idx[-1]] - base) % 1.0:
            a_idx.append(int(i))
    seg = np.linalg.norm(np.roll(r, -1, axis=0) - r, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])   # arc length at each vertex, and round again
    knots_s = np.array([s[i] for i in a_idx] + [s[-1]])
    knots_u = np.array([(anchor[i] - base) % 1.0 for i in a_idx] + [1.0])
    if len(a_idx) == 1:
        knots_u[-1] = 1.0
    u = np.interp(s[:-1], knots_s, knots_u)
    return r, (u + base)                          # increasing, may pass 1 (cyclic)


def corresponding_rings(rings: list[np.ndarray], clearance: float = CLEARANCE,
                        features: bool | None = None) -> np.ndarray:
    """(K, M, 2): the counter-clockwise ``rings`` resampled to one point count with corresponding
    points (point i of every ring on the same feature).

    A reference ring (the one with the median vertex count) gives every ring a parameter: each
    vertex near a reference vertex (where it projects onto the reference) takes its parameter
    (corners meet corners), the vertices in between spread by arc length; where that leaves a ring
    that is not a clean outline, by the outlines' corners and arc length between them
    (:func:`_ring_params`; ``features`` True: only so, False: never).  Each ring is then sampled at the union of all rings' vertex
    parameters, so it keeps all of its own vertices and gains points on its edges.  Parameters
    closer than :data:`MIN_SPACING` on any ring are merged (no nearly duplicate points), and
    points that are straight on every ring dropped (:func:`_drop_flat`).
    """
    rings = [canonical_ring(r, restart=False) for r in rings]
    ref = rings[int(np.argsort([len(r) for r in rings], kind="stable")[len(rings) // 2])]
    seg = np.linalg.norm(np.roll(ref, -1, axis=0) - ref, axis=1)
    perimeter = float(seg.sum())
    ref_t = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / perimeter     # each vertex's parameter
    snap = SNAP_ALONG / perimeter
    sec = None
    if not features:
        sec = _resampled([_projected_params(r, ref, ref_t, snap) for r in rings], ref_t, clearance)
        if features is False or _clean(sec, clearance):
            return sec
    # a vertex's nearest point on the reference can be on another face (a thin deck plate's
    # soffit for a point of its top): match by the outlines' corners instead
    ref_idx, ref_turn = _features(ref)
    feats = (ref_idx, ref_turn, ref[ref_idx], ref)
    by_features = _resampled([_ring_params(r, ref, ref_t, feats, snap) for r in rings], ref_t, clearance)
    return by_features if sec is None or _clean(by_features, clearance) else sec


def _clean(sec: np.ndarray, clearance: float) -> bool:
    """Every ring of ``sec`` a simple polygon keeping ``clearance`` (as a loft's body needs)."""
    return bool(np.all(shapely.is_valid(shapely.polygons(sec)))) and \
        all(keeps_clearance(s, clearance) for s in sec)


def _resampled(own: list[tuple[np.ndarray, np.ndarray]], ref_t: np.ndarray, clearance: float) -> np.ndarray:
    """(K, M, 2): every ring of ``own`` (rolled ring, its vertices' reference parameters) sampled at
    the union of all parameters, close ones merged, flat and pinching points dropped."""
    union = np.unique(np.concatenate([t % 1.0 for _, t in own] + [ref_t]))
    for _ in range(8):
        out = np.stack([_sample(r, t, union) for r, t in own])
        gap = np.linalg.norm(np.roll(out, -1, axis=1) - out, axis=2).min(axis=0)   # (M,)
        close = gap < MIN_SPACING
        if not close.any() or len(union) <= 4:
            break
        close &= ~np.roll(close, 1)               # of a run of close points keep every other
        # of two close points drop the one that bends the outlines least (keep the corners)
        dev = _bend(out)
        i = np.flatnonzero(close)
        nxt = (i + 1) % len(union)
        union = np.delete(union, np.unique(np.where(dev[i] <= dev[nxt], i, nxt)))
    sec = _untwist(_drop_flat(np.stack([_sample(r, t, union) for r, t in own])))
    sec = np.stack([_kept_apart(r, clearance) for r in sec])      # same count: vertices only move
    return _drop_pinches(sec, clearance)


def _drop_pinches(sec: np.ndarray, clearance: float, max_share: float = 0.15) -> np.ndarray:
    """``sec`` (K, M, 2) without the point at which a ring still comes within ``clearance`` of
    itself after the push (it could not be moved without crossing an edge), dropped from every
    ring so that the rings keep corresponding; at most ``max_share`` of the points."""
    for _ in range(int(max_share * sec.shape[1])):
        if sec.shape[1] <= 8:
            break
        pinch = next((at for ring in sec if (at := _closest_vertex(ring, clearance)) is not None), None)
        if pinch is None:
            break
        sec = np.stack([_kept_apart(r, clearance) for r in np.delete(sec, pinch, axis=1)])
    return sec


def _kept_apart(ring: np.ndarray, clearance: float) -> np.ndarray:
    """``ring`` pushed apart (:func:`_push_apart`), by a shorter move when the push makes it cross
    itself (a vertex moved across an edge it was not measured against), else the ring as it was."""
    if not shapely.is_valid(shapely.Polygon(ring)):
        return _push_apart(ring, clearance)
    for target in (1.5, 1.2, 1.05):      # a shorter move crosses fewer edges
        pushed = _push_apart(ring, clearance, target)
        if shapely.is_valid(shapely.Polygon(pushed)):
            return pushed
    return ring


def _flaw_point(ring: np.ndarray) -> int | None:
    """The point of ``ring`` (M, 2) nearest to where it comes within :data:`CLEARANCE` of itself
    (a vertex near another edge) or else crosses itself, or None when it is a clean outline."""
    at = _closest_vertex(ring, CLEARANCE)
    if at is not None:                                # (nearly) touching itself
        return at
    reason = shapely.is_valid_reason(shapely.Polygon(ring))
    if reason == "Valid Geometry":
        return None
    try:
        at = np.array([float(x) for x in reason[reason.index("[") + 1:reason.index("]")].split()])
    except ValueError:
        return 0
    return int(np.argmin(np.linalg.norm(ring - at[:2], axis=1)))


def _crossing(a: np.ndarray, b: np.ndarray) -> int | None:
    """The point nearest to where a section between rings ``a`` and ``b`` (M, 2) crosses or nearly
    touches itself (checked at every eighth of the way), or None."""
    for f in (0.5, 0.25, 0.75, 0.125, 0.375, 0.625, 0.875):
        at = _flaw_point((1 - f) * a + f * b)
        if at is not None:
            return at
    return None


def _drop_near(sec: np.ndarray, at: int) -> np.ndarray | None:
    """``sec`` (K, M, 2) without point ``at`` of every section, or else a neighbour (up to two
    away), unless that cuts a real feature (changes an outline's area by more than
    :data:`UNTWIST_CUT`); None when each would."""
    m = sec.shape[1]
    areas = np.abs(polygon_area(sec))
    for i in (at + np.array([0, -1, 1, -2, 2])) % m:
        if np.max(np.abs(np.abs(polygon_area(np.delete(sec, i, axis=1))) - areas) / areas) <= UNTWIST_CUT:
            return np.delete(sec, i, axis=1)
    return None


def _untwist(sec: np.ndarray, max_share: float = 0.15) -> np.ndarray:
    """``sec`` (K, M, 2) without the points that slide past a corner between consecutive sections
    (their interpolation crosses itself, and OpenCASCADE then builds faces across the solid): a
    point next to each crossing is dropped from every section (:func:`_drop_near`), at most
    ``max_share`` of them."""
    skip: set[int] = set()
    for _ in range(int(max_share * sec.shape[1])):
        hit = next(((k, i) for k in range(len(sec) - 1) if k not in skip
                    and (i := _crossing(sec[k], sec[k + 1])) is not None), None)
        if hit is None or sec.shape[1] <= 8:
            break
        dropped = _drop_near(sec, hit[1])
        if dropped is None:
            skip.add(hit[0])
        else:
            sec = dropped
    return sec


def _bend(sec: np.ndarray) -> np.ndarray:
    """(M,): the largest distance, over the rings, of point i from the line through its neighbours."""
    a, b, c = np.roll(sec, 1, axis=1), sec, np.roll(sec, -1, axis=1)
    ac = c - a
    cross = np.abs(ac[..., 0] * (b - a)[..., 1] - ac[..., 1] * (b - a)[..., 0])
    return (cross / np.maximum(np.linalg.norm(ac, axis=2), 1e-12)).max(axis=0)


def _drop_flat(sec: np.ndarray, tol: float = FLAT) -> np.ndarray:
    """``sec`` (K, M, 2) without the points that lie within ``tol`` of the line through their
    neighbours on every ring: they carry no shape, and collinear runs of points stall web-ifc's
    IfcSectionedSolidHorizontal."""
    if sec.shape[1] > 4:                  # one pass: each dropped point keeps both neighbours,
        flat = _bend(sec) < tol           # so no ring moves more than tol
        for i in range(1, len(flat)):    # never two neighbours
            flat[i] &= not flat[i - 1]
        flat[-1] &= not flat[0]
        if sec.shape[1] - flat.sum() >= 4:
            sec = sec[:, ~flat]
    # start every ring where its first three points span the largest triangle (smallest over the
    # rings): web-ifc takes a profile's plane from its first points and stalls when they are
    # (nearly) collinear
    a, b, c = sec, np.roll(sec, -1, axis=1), np.roll(sec, -2, axis=1)
    area = np.abs((b - a)[..., 0] * (c - a)[..., 1] - (b - a)[..., 1] * (c - a)[..., 0]).min(axis=0)
    return np.roll(sec, -int(np.argmax(area)), axis=1)


# --------------------------------------------------------------------------------------------------
# lofts

def _clean_profiles(el: Element) -> None:
    for k, ext in enumerate(el.solids):
        p = ext.profile
        if p.kind == "polygon":
            ring = profile_ring(p)
            fixed = open_narrow(ring)
            if fixed is not ring:
                el.solids[k] = Extrusion(Profile("polygon", points=fixed, name=p.name), ext.origin,
                                         ext.x_axis, ext.z_axis, ext.depth, ext.direction)


def slices_loft(el: Element) -> Loft:
    """One loft through the mid sections of the stacked slices of ``el`` (and both end sections)."""
    rings2 = [open_narrow(canonical_ring(profile_ring(e.profile), restart=False)) for e in el.solids]
    rings2 = [rings2[0]] + rings2 + [rings2[-1]]
    sec = corresponding_rings(rings2)
    frames = [(e, 0.0) for e in el.solids[:1]] + [(e, 0.5) for e in el.solids] + \
             [(e, 1.0) for e in el.solids[-1:]]
    rings = np.stack([e.to_world(np.column_stack([s, np.zeros(len(s))])) + f * e.sweep
                      for (e, f), s in zip(frames, sec)])
    return Loft(rings=rings, sections=sec)


def section_points(al: Alignment, d: np.ndarray, x: np.ndarray, y: np.ndarray, tan_skew: float) -> np.ndarray:
    """Bridge-frame points of section coordinates (x offset left, y height) at distances ``d``."""
    cos = 1.0 / np.sqrt(1.0 + tan_skew * tan_skew)
    w = x * cos                                          # x runs along the (skewed) cut line
    dd = d + w * tan_skew
    p = al.point_xy(dd)
    th = al.heading(dd)
    normal = np.column_stack([-np.sin(th), np.cos(th)])
    return np.column_stack([p + w[:, None] * normal, al.z(dd) + y])


def _key_sections(el: Element, al: Alignment, fitted, profiles: list[np.ndarray], d0: float,
                  s_start: float, tan_skew: float) -> tuple[np.ndarray, np.ndarray]:
    """(distances along ``al`` (J,), corresponding sections (J, M, 2)) of the deck's fitted
    sections: slice k's (``profiles[k]``: offset, height above the fitted profile, with the slab
    fitter's chord shift removed) at its mid station, the end slices' at the deck ends; ``d0`` is
    the distance along ``al`` of station ``s_start``."""
    props = el.slice_properties
    # the writer cuts a skewed deck square to its alignment, where x (along the cut line) shrinks
    # by the skew's cosine: so much more clearance here keeps CLEARANCE there (random-s63: points
    # 1.03 mm apart along the cut line were 0.84 mm in every square section, and the deck fell
    # back to a mesh)
    clearance = CLEARANCE * np.sqrt(1.0 + tan_skew * tan_skew)
    rings = []
    for k, (p, pr) in enumerate(zip(profiles, props)):
        L = pr["StationEnd"] - pr["Station"]
        mid = 0.5 * (pr["StationEnd"] + pr["Station"])
        shift = np.array([-float(fitted.curvature(mid)[0]), -float(fitted.z_curvature(mid))]) * L * L / 16
        ring = np.asarray(p, dtype=np.float64) - shift
        if tan_skew:                                     # along the cut line, as the slices were cut
            ring = ring * np.array([np.sqrt(1.0 + tan_skew * tan_skew), 1.0])
        ring = shapely.Polygon(ring)
        ring = np.asarray(shapely.orient_polygons(ring).exterior.coords)[:-1]
        rings.append(open_narrow(canonical_ring(ring), clearance))
    mids = [0.5 * (p["Station"] + p["StationEnd"]) for p in props]
    key_s = np.array([props[0]["Station"]] + mids + [props[-1]["StationEnd"]])
    key_st = key_s - s_start + d0
    sec = corresponding_rings([rings[0]] + rings + [rings[-1]], clearance)
    # the sections were measured from the fitted curve: add back where the layout departs from it
    # (lateral and vertical), so the deck is where it was fitted whatever the layout's residual
    th = al.heading(key_st)
    normal = np.column_stack([-np.sin(th), np.cos(th)])
    dw = np.einsum("ij,ij->i", fitted.point_xy(key_s) - al.point_xy(key_st), normal)
    dz = fitted.z(key_s) - al.z(key_st)
    scale = np.sqrt(1.0 + tan_skew * tan_skew)
    return key_st, sec + np.stack([dw * scale, dz], axis=1)[:, None, :]


def _interpolated(key_st: np.ndarray, sec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stations, sections, keys) of a loft through ``sec`` (J, M, 2) at ``key_st`` (J,) with
    linearly interpolated sections every :data:`LOFT_STEP` between them (``keys``: the indices of
    the given ones)."""
    n_sub = np.maximum(1, np.ceil(np.diff(key_st) / LOFT_STEP).astype(int))
    stations, sections, keys = [], [], []
    for j in range(len(key_st) - 1):
        keys.append(len(stations))
        for f in np.arange(n_sub[j]) / n_sub[j]:
            stations.append(key_st[j] + f * (key_st[j + 1] - key_st[j]))
            sections.append((1 - f) * sec[j] + f * sec[j + 1])
    keys.append(len(stations))
    stations.append(key_st[-1])
    sections.append(sec[-1])
    return np.asarray(stations), np.stack(sections), np.asarray(keys)


def deck_loft(el: Element, al: Alignment, fitted, profiles: list[np.ndarray], d0: float,
              s_start: float, tan_skew: float) -> Loft:
    """The deck ``el`` as one loft along ``al`` through its fitted sections (:func:`_key_sections`),
    plus interpolated sections every :data:`LOFT_STEP`; a skewed deck's without the points at which
    its cut square to the alignment would not be a clean outline (:func:`_untwist_square`)."""
    key_st, sec = _key_sections(el, al, fitted, profiles, d0, s_start, tan_skew)
    if tan_skew:
        sec = _untwist_square(key_st, sec, tan_skew)
    stations, sections, keys = _interpolated(key_st, sec)
    rings3 = np.stack([section_points(al, np.full(sections.shape[1], st), s[:, 0], s[:, 1], tan_skew)
                       for st, s in zip(stations, sections)])
    return Loft(rings=rings3, sections=sections, stations=stations, alignment=al.name,
                keys=keys, tan_skew=float(tan_skew))


# --------------------------------------------------------------------------------------------------
# a skewed deck cut square to its alignment

def skew_coordinates(stations: np.ndarray, sections: np.ndarray, tan_skew: float) -> np.ndarray:
    """(K, M, 3) alignment coordinates (d, w, y) of the points of skewed ``sections`` (K, M, 2) at
    ``stations`` (K,): section x runs along the skewed cut line, so point (x, y) of the section at
    station s sits at w = x cos, d = s + w tan (the skew), as :func:`section_points` places it."""
    t = float(tan_skew)
    w = sections[..., 0] / np.sqrt(1.0 + t * t)
    d = np.asarray(stations, dtype=np.float64)[:, None] + w * t
    return np.stack([d, w, sections[..., 1]], axis=-1)


def _at(dwy: np.ndarray, stations: np.ndarray) -> np.ndarray:
    """(n, M, 2): (w, y) of every polyline i of ``dwy`` (K, M, 3) at distances ``stations`` (n,)."""
    out = np.empty((len(stations), dwy.shape[1], 2))
    for i in range(dwy.shape[1]):
        for c in (0, 1):
            out[:, i, c] = np.interp(stations, dwy[:, i, 0], dwy[:, i, c + 1])
    return out


def _simplified(candidates: np.ndarray, values: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the fewest ``candidates`` (C,) (both ends kept) between which every polyline's
    ``values`` (C, M, 2) are linear within ``tol`` (Douglas-Peucker on all polylines at once)."""
    keep = {0, len(candidates) - 1}
    stack = [(0, len(candidates) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        f = (candidates[a + 1:b] - candidates[a]) / (candidates[b] - candidates[a])
        off = values[a + 1:b] - (values[a] + f[:, None, None] * (values[b] - values[a]))
        # squared distances, as einsum's sum of the two products (its call overhead was most of
        # the cut's time: one split per kept section)
        err = (off[..., 0] * off[..., 0] + off[..., 1] * off[..., 1]).max(axis=1)
        k = int(np.argmax(err))
        if err[k] > tol * tol:
            m = a + 1 + k
            keep.add(m)
            stack += [(a, m), (m, b)]
    return np.array(sorted(keep))


def square_cut(stations: np.ndarray, sections: np.ndarray, tan_skew: float,
               keys: np.ndarray | None = None, tol: float = SQUARE_TOLERANCE
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) square to the alignment inside a skewed loft (its
    ``sections`` at ``stations``, fitted ones at ``keys``), or None when a polyline runs backwards
    (a plane would cut it twice) or the deck has no interior.

    In alignment coordinates point i of the loft's sections runs along a polyline whose d
    increases, so a plane square to the alignment at d = D crosses it once: the square section at
    D is point i of every polyline there, the loft's M points in the same order.  The polylines
    are straight except where they pass a fitted section, so the square sections stand at those
    passes, as few as keep every polyline within ``tol`` (Douglas-Peucker over all at once)."""
    dwy = skew_coordinates(stations, sections, tan_skew)
    d = dwy[..., 0]
    if not np.all(np.diff(d, axis=0) > 0):
        return None
    lo, hi = float(d[0].max()) + WEDGE_MARGIN, float(d[-1].min()) - WEDGE_MARGIN
    if hi - lo < 2 * WEDGE_MARGIN:
        return None
    passes = d[np.arange(len(d)) if keys is None else keys].ravel()
    candidates = np.unique(np.concatenate([[lo, hi], passes[(passes > lo) & (passes < hi)]]))
    values = _at(dwy, candidates)
    keep = _simplified(candidates, values, tol)
    return candidates[keep], values[keep]


def _run_bounds(later: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of every cyclic run of True in ``later`` (M,), not all True."""
    starts = np.flatnonzero(later & ~np.roll(later, 1))
    if not len(starts):
        return []
    ends = np.flatnonzero(later & ~np.roll(later, -1))       # sorted
    # pair each run's start with the first end at or after it, cyclically
    last = ends[np.searchsorted(ends, starts) % len(ends)]
    return list(zip(starts.tolist(), last.tolist()))


def _on_end_face(at: np.ndarray, D: float, end: np.ndarray, later: np.ndarray) -> np.ndarray:
    """``at`` (M, 2: the loft's polylines at distance ``D``) with the points the deck does not
    reach yet there (``later``: their end-section point ``end`` (M, 3: d, w, y) is beyond D) moved
    onto the end face: each run of them spread over the segment where the plane square to the
    alignment at D cuts the end face (between the end outline's edges into and out of the run),
    evenly by count inside it.  The end face is the plane d = s + w tan in alignment coordinates,
    so points on it interpolate on it: the solid's end is that face, and at D = its d a point
    reaches its end-section point, where its polyline starts."""
    m, out = len(end), at.copy()
    for a, b in _run_bounds(later):
        j, k = (a - 1) % m, (b + 1) % m
        c1 = end[j, 1:] + (D - end[j, 0]) / (end[a, 0] - end[j, 0]) * (end[a, 1:] - end[j, 1:])
        c2 = end[k, 1:] + (D - end[k, 0]) / (end[b, 0] - end[k, 0]) * (end[b, 1:] - end[k, 1:])
        run = np.arange(a, a + (b - a) % m + 1) % m
        # evenly by count, not by length along the outline: the segment is short (a cantilever
        # tip's depth near the acute corner) and must keep every point apart (rule GEM111); not
        # on its ends, which are at the run's neighbours when one has just been reached, but
        # MIN_SPACING from them: the edge to a neighbour cuts that much off the deck's end edge
        seg = float(np.linalg.norm(c2 - c1))
        # the neighbours' edges to the end face are the deck's own faces only while the deck is
        # its end section's prism there: both neighbours still where the end section has them
        prism = max(np.linalg.norm(out[j] - end[j, 1:]), np.linalg.norm(out[k] - end[k, 1:])) <= SQUARE_TOLERANCE
        if prism and seg <= FACE_ROOM * CLEARANCE * (len(run) + 1):
            out[run] = _along_cut(np.stack([out[j], c1, c2, out[k]]), len(run))
            continue
        gap = min(MIN_SPACING / seg, 1.0 / (len(run) + 1)) if seg > 0 else 0.5
        t = np.linspace(gap, 1.0 - gap, len(run)) if len(run) > 1 else np.array([0.5])
        out[run] = c1 + t[:, None] * (c2 - c1)
    return out


def _along_cut(path: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) points along ``path`` (4, 2: the reached neighbour before a run, the end-face
    segment's ends, the reached neighbour after it) about evenly by length, the path's corners
    among them (no chord across a corner brings two points closer than their spacing), its ends
    excluded.  Near an acute corner the end-face segment is a thin edge's depth and cannot hold
    every point that waits on it 1 mm apart (random-s63: 62 points on 46 mm); the outline edges
    from the neighbours to it are the deck's own faces cut by the same plane (the deck there is
    its end section's prism), so points on them keep the section's shape."""
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    ideal = (n + 1) * step / max(float(step.sum()), 1e-300)
    q = np.floor(ideal).astype(int)                  # intervals per piece, largest remainders first
    q[np.argsort(q - ideal)[:n + 1 - int(q.sum())]] += 1
    pts = [path[p] + np.outer(np.arange(1, q[p] + 1) / q[p], path[p + 1] - path[p])
           for p in range(3) if q[p]]
    return np.concatenate(pts)[:n]


def skewed_cut(stations: np.ndarray, sections: np.ndarray, tan_skew: float,
               keys: np.ndarray | None = None, tol: float = SQUARE_TOLERANCE
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) square to the alignment through the whole skewed loft,
    its skewed ends included, or None (a polyline runs backwards, or the two end faces overlap
    along the alignment).  Inside the deck they are :func:`square_cut`'s; between an end's
    nearest and farthest point along the alignment a square plane cuts the deck and its end face,
    so the points not reached yet lie on that face (:func:`_on_end_face`): one
    IfcSectionedSolidHorizontal is then the whole deck, its skewed ends swept as its own faces,
    with no end wedges and no faces inside it.  It starts :data:`CORNER` past the acute corner
    (a section needs an area).  Every path is piecewise linear between the end points' and fitted
    sections' distances, so the same Douglas-Peucker keeps the fewest within ``tol``."""
    dwy = skew_coordinates(stations, sections, tan_skew)
    d = dwy[..., 0]
    if not np.all(np.diff(d, axis=0) > 0) or d[0].max() >= d[-1].min():
        return None
    lo, hi = float(d[0].min()) + CORNER, float(d[-1].max()) - CORNER
    # an end point's section just after it is reached, not at it: points reached together (an
    # outline edge parallel to the cut line) would lie on the end-face segment there
    past = 3 * CLEARANCE * abs(float(tan_skew))
    inner = np.arange(len(d)) if keys is None else np.asarray(keys)
    inner = inner[(inner > 0) & (inner < len(d) - 1)]
    passes = np.concatenate([d[inner].ravel(), d[0] + past, d[-1] - past])
    candidates = np.unique(np.concatenate([[lo, hi], passes[(passes > lo) & (passes < hi)]]))
    values = _at(dwy, candidates)
    # only candidates between an end's nearest and farthest point have points waiting on its face
    for c in np.flatnonzero((candidates < d[0].max()) | (candidates > d[-1].min())):
        D = candidates[c]
        for ring, later in ((dwy[0], d[0] > D), (dwy[-1], d[-1] < D)):
            if later.any():
                values[c] = _on_end_face(values[c], D, ring, later)
    a, b = _clean_ends(candidates, values)
    if b - a < 2:
        return None
    keep = a + _simplified(candidates[a:b], values[a:b], tol)
    return candidates[keep], values[keep]


def _clean_ends(candidates: np.ndarray, values: np.ndarray) -> tuple[int, int]:
    """[a, b): the candidate sections without those within :data:`CORNER_REACH` of the deck's
    ends up to the last one there that is not a clean outline: near an acute corner the end-face
    segment is a thin edge's depth and may not hold every point apart; so much of the corner is
    left to the Body-FallBack."""
    def trimmed(order: np.ndarray) -> int:
        near = order[np.abs(candidates[order] - candidates[order[0]]) <= CORNER_REACH]
        flawed = [k for k, c in enumerate(near) if square_flaw(values[c:c + 1]) is not None]
        return flawed[-1] + 1 if flawed else 0
    n = len(candidates)
    return trimmed(np.arange(n)), n - trimmed(np.arange(n)[::-1])


def square_flaw(sections: np.ndarray) -> int | None:
    """A point of the first of ``sections`` (n, M, 2) that is not a clean outline: two consecutive
    points closer than :data:`CLEARANCE` (rule GEM111), a vertex that close to another edge, or a
    crossing (:func:`_flaw_point`); None when every section is clean."""
    flaw = _first_flaw(sections)
    return None if flaw is None else flaw[1]


def _first_flaw(sections: np.ndarray) -> tuple[int, int] | None:
    """(section, point) of :func:`square_flaw`'s flaw, or None."""
    gaps = np.linalg.norm(np.roll(sections, -1, axis=1) - sections, axis=2)
    valid = shapely.is_valid(shapely.polygons(sections))
    for k, (ring, gap, ok) in enumerate(zip(sections, gaps, valid)):
        if gap.min() <= CLEARANCE:
            return k, int(np.argmin(gap))
        at = _closest_vertex(ring, CLEARANCE) if ok else _flaw_point(ring)
        if at is not None:
            return k, at
    return None


def _backwards(stations: np.ndarray, sections: np.ndarray, tan_skew: float) -> int | None:
    """The point whose polyline along a skewed loft runs backwards the most (a point sliding along
    its outline between sections by more than their spacing over tan skew: a square plane would
    cut it twice), or None when every one runs forwards."""
    step = np.diff(skew_coordinates(stations, sections, tan_skew)[..., 0], axis=0)
    return None if np.all(step > 0) else int(np.argmin(step.min(axis=0)))


def _untwist_square(stations: np.ndarray, sec: np.ndarray, tan_skew: float,
                    max_share: float = 0.15) -> np.ndarray:
    """The skewed deck's fitted sections ``sec`` (J, M, 2) at ``stations`` without the points at
    which its cut square to the alignment through the whole deck (:func:`skewed_cut`, the one
    IfcSectionedSolidHorizontal the IFC writer makes of it) is not a clean outline
    (:func:`_cut_flaw`) or a point's polyline runs backwards (:func:`_backwards`).  A square
    section mixes points of fitted sections metres apart (d = s + w tan), so outlines whose small
    notches differ from section to section can fold there although each fitted section and their
    blends are clean: as in :func:`_untwist`, a point there is dropped from every section
    (:func:`_drop_near`), at most ``max_share`` of them, each leaving the fitted sections clean.
    ``sec`` itself when that does not make the cut clean (the deck is then written as its
    tessellated loft, one closed solid with all its points)."""
    out = sec
    for _ in range(int(max_share * sec.shape[1]) + 1):
        along, sections, keys = _interpolated(stations, out)     # the loft's, as the IFC writer cuts it
        at = _backwards(along, sections, tan_skew)
        if at is None:
            at = _cut_flaw(along, sections, tan_skew, keys)
            if at is None:
                return out
            if at < 0:
                return sec
        room = out.shape[1] > 8 and out.shape[1] > (1 - max_share) * sec.shape[1]
        dropped = _drop_near(out, at) if room else None
        # a dropped point's neighbours are joined by a chord: keep the fitted sections clean
        if dropped is None or any(_flaw_point(s) is not None for s in dropped):
            return sec
        out = dropped
    return sec


def _cut_flaw(stations: np.ndarray, sections: np.ndarray, tan_skew: float, keys: np.ndarray) -> int | None:
    """The point to drop so that the skewed loft's whole-deck cut (:func:`skewed_cut`) becomes
    clean: None when it is clean, -1 when no point can make it so.  Inside the deck the flawed
    point itself; where the cut meets an end face, the end point it has just passed (an end
    outline's notch tip brings the end-face segment close to the points on it), unless the
    end-face segment is too short for the points not reached yet (a deck's thin edge at an acute
    corner: one dropped point would not make room)."""
    cut = skewed_cut(stations, sections, tan_skew, keys)
    if cut is None:
        return -1
    flaw = _first_flaw(cut[1])
    if flaw is None:
        return None
    k, at = flaw
    D, ring = float(cut[0][k]), cut[1][k]
    d = skew_coordinates(stations[[0, -1]], sections[[0, -1]], tan_skew)[..., 0]
    on_face = (d[0] > D) | (d[1] < D)
    if not on_face.any():
        return at
    gap = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    if np.count_nonzero((gap <= 2 * CLEARANCE) & on_face & np.roll(on_face, -1)) > 2:
        return -1
    end = d[0] if D - d[0].min() < d[1].max() - D else d[1]
    return int(np.argmin(np.abs(end - D)))


def add_bodies(elements: list[Element], contexts: list[SlabContext]) -> list[Alignment]:
    """Give every sliced element its one-solid :class:`Loft` (in place) and return one
    :class:`Alignment` per deck slab (``contexts``: the twin's slab contexts)."""
    alignments = []
    by_name = {c.slab: c for c in contexts}
    for el in elements:
        _clean_profiles(el)
        ctx = by_name.get(el.name) if el.kind == "slab" else None
        if ctx is not None:
            fitted, profiles = ctx.alignment, ctx.soffit.profiles
            tan_skew = float(np.tan(np.radians(el.psets[KINDS["slab"].element_pset].get("Skew", 0.0))))
            half = max(float(np.abs(p[:, 0]).max()) for p in profiles)
            ext = half * abs(tan_skew) + (0.5 if tan_skew else 0.0)
            s0, s1 = fitted.s_start, fitted.s_end
            straight = not curvature_significant(fitted, *deck_centres(fitted, el, profiles))
            al = fit_deck_alignment(f"{el.name} alignment", fitted, s0 - ext, s1 + ext, -ext, straight)
            _set_body(el, deck_loft(el, al, fitted, profiles, ext, s0, tan_skew))
            alignments.append(al)
        elif len(el.solids) >= 2:
            _set_body(el, slices_loft(el))
    return alignments


def _set_body(el: Element, loft: Loft) -> None:
    """``loft`` as the one solid of ``el`` when its key sections are simple polygons that keep the
    clearance; otherwise ``el`` keeps its stacked slices (a valid solid
    with joint faces) and is flagged ``loft_fallback_slices``.  Sections of very different shape
    (a sparse or thinned scan) can fail to correspond, and a self-touching solid is worse for
    every consumer than the slices it replaces."""
    keys = loft.sections[loft.key_indices]            # the sections the IFC carries
    ok = all(shapely.is_valid(shapely.Polygon(s)) for s in keys) and \
        all(keeps_clearance(s) for s in keys)
    if ok:
        el.body = loft
    elif "loft_fallback_slices" not in el.flags:
        el.flags.append("loft_fallback_slices")


def model_alignment(model: BridgeModel, name: str) -> Alignment | None:
    return next((a for a in model.alignments if a.name == name), None)

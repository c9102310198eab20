"""Cross-section shape descriptors and the pier shape classifier (Lu & Brilakis, section 3.4.3).

The paper classifies a pier by the outline of its points projected on the XY plane:

* thinness ratio ``P_ch^2 / A_ch`` of the concave hull close to ``4*pi``      -> ``"circular"``;
* else ``A_ch / A_er`` close to ``A_lq / A_er`` close to 1                   -> ``"quadrilateral"``;
* else                                                                        -> ``"other"``,

where ``A_er`` is the area of the minimum-area (oriented) enclosing rectangle and ``A_lq`` the area of
the largest quadrilateral whose corners are hull vertices, computed with Bretschneider's formula.

Scanned piers are *shells*: only the surface is sampled and often only from some sides.  The projection
of a partly scanned pier is an open band (an arc, an "L") whose concave hull is a thin strip, not the
section.  :func:`section_polygon` detects such open bands and completes them with the primitive the
points support (a fitted circle, a fitted rectangle) or, failing that, their convex hull; the features
are then those of the completed section.  This is an addition to the paper, which assumed closed
outlines.

Everything here is numpy-vectorised; no per-point Python loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import ConvexHull, QhullError
from shapely.geometry import Polygon

from ..errors import FitError
from ..geometry.polygon import polygon_area
from .hull import fit_hull

FOUR_PI = 4.0 * np.pi

#: A concave hull whose mean width ``2 A / P`` is below this (metres) is an open scanned band.
OPEN_BAND_WIDTH = 0.05

#: fit_hull flags that say the outline bridged an occlusion gap (the scan did not close around it).
OPEN_FLAGS = frozenset({"hull_gaps_sealed", "hull_length_increased", "hull_convex_fallback"})

#: Default classifier tolerances (see :func:`classify_section`).
CIRCLE_TOL = 0.03
QUAD_TOL = 0.15
QUAD_GAP_TOL = 0.06
QUAD_GAP_ABS = 0.04


# --------------------------------------------------------------------------------------------
# small geometry helpers
# --------------------------------------------------------------------------------------------

def _as_points2d(points2d, what: str = "points2d") -> np.ndarray:
    pts = np.asarray(points2d, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise FitError(f"{what} must be an (N, 2) array, got shape {pts.shape}")
    pts = pts[:, :2]
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts


def polygon_ring(poly: Polygon) -> np.ndarray:
    """The CCW exterior ring of ``poly`` as an (M, 2) array, closing vertex dropped."""
    ring = np.asarray(poly.exterior.coords, dtype=np.float64)[:-1, :2]
    if polygon_area(ring) < 0:
        ring = ring[::-1]
    return np.ascontiguousarray(ring)


def convex_ring(points2d: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull, counter-clockwise, (M, 2)."""
    pts = _as_points2d(points2d)
    if len(pts) < 3:
        raise FitError(f"a convex hull needs at least 3 points, got {len(pts)}")
    try:
        hull = ConvexHull(pts)
    except QhullError as exc:
        raise FitError("the points are collinear or coincident: no 2D section can be formed",
                       hint="the cluster is degenerate; check its labels") from exc
    return pts[hull.vertices]          # Qhull gives 2D hull vertices counter-clockwise


def outline(points2d: np.ndarray, *, max_edge: float | None = None, simplify: float = 0.01,
            what: str = "section") -> tuple[Polygon, list[str]]:
    """De-biased concave hull of 2D points (:func:`bridgetwin_core.fit.hull.fit_hull`) and its flags."""
    try:
        hull = fit_hull(points2d, max_edge=max_edge, simplify=simplify, what=what)
    except shapely.errors.GEOSException:
        # GEOS's Delaunay can fail on near-degenerate input: retry once with a 1 micron jitter
        pts = _as_points2d(points2d)
        jitter = np.random.default_rng(0).normal(0.0, 1e-6, pts.shape)
        try:
            hull = fit_hull(pts + jitter, max_edge=max_edge, simplify=simplify, what=what)
        except shapely.errors.GEOSException as exc:
            raise FitError(f"{what}: the outline could not be computed ({exc})") from None
    return hull.polygon, list(hull.flags)


def stray_mask(points, *, k: int = 8, factor: float = 4.0, min_share: float = 0.02,
               min_points: int = 10, local_factor: float = 3.0) -> np.ndarray:
    """Boolean mask of the points that belong to the body of a cluster (True = keep).

    Scans carry strays: mixed pixels (points on the ray between an edge and the background, metres
    away), a few mislabelled points of a neighbouring component.  Every point is linked to its
    ``k`` nearest neighbours closer than ``factor`` x the median k-th neighbour distance; the
    connected groups holding at least ``max(min_points, min_share x N)`` points are kept (several
    may be: two opposite faces of a pier seen without its corners).  Isolated points and small,
    detached groups are dropped, and so is every point whose k-th neighbour is more than
    ``local_factor`` x farther than its neighbours' are (a stray just off the surface) or
    1.5 x ``factor`` x the median (a loose cloud of mixed pixels).  Works in 2D or 3D; O(N k log N).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n <= max(k + 1, 2 * min_points):
        return np.ones(n, dtype=bool)
    d, j = cKDTree(pts).query(pts, k=k + 1)
    d, j = d[:, 1:], j[:, 1:]
    radius = max(factor * float(np.median(d[:, -1])), 1e-6)
    link = d <= radius
    rows = np.repeat(np.arange(n), k)[link.ravel()]
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, j.ravel()[link.ravel()])),
                       shape=(n, n))
    # a point much farther from its neighbours than they are from theirs (a local outlier factor:
    # density falls with range, so the comparison is local) is a stray next to the surface
    local = np.median(d[j, -1], axis=1)
    lone = (d[:, -1] > local_factor * np.maximum(local, 1e-9)) | (d[:, -1] > 1.5 * radius)
    n_comp, comp = connected_components(graph, directed=False)
    if n_comp == 1:
        return ~lone
    sizes = np.bincount(comp, minlength=n_comp)
    big = sizes >= max(min_points, min_share * n)
    if not big.any():
        big = sizes == sizes.max()
    return big[comp] & ~lone


# --------------------------------------------------------------------------------------------
# enclosing rectangle, largest quadrilateral, circle fit
# --------------------------------------------------------------------------------------------

def oriented_bounding_rectangle(points2d) -> tuple[np.ndarray, float]:
    """Minimum-area enclosing rectangle (rotating calipers over the convex-hull edges).

    Returns ``(corners, area)``: corners (4, 2) counter-clockwise.
    """
    hull = convex_ring(points2d)
    edges = np.roll(hull, -1, axis=0) - hull
    lens = np.linalg.norm(edges, axis=1)
    keep = lens > 1e-12
    u = edges[keep] / lens[keep, None]                     # (E, 2) edge directions
    v = np.column_stack([-u[:, 1], u[:, 0]])
    pu = hull @ u.T                                        # (M, E)
    pv = hull @ v.T
    umin, umax = pu.min(axis=0), pu.max(axis=0)
    vmin, vmax = pv.min(axis=0), pv.max(axis=0)
    areas = (umax - umin) * (vmax - vmin)
    e = int(np.argmin(areas))
    uu, vv = u[e], v[e]
    corners = np.array([umin[e] * uu + vmin[e] * vv, umax[e] * uu + vmin[e] * vv,
                        umax[e] * uu + vmax[e] * vv, umin[e] * uu + vmax[e] * vv])
    return corners, float(areas[e])


def best_fit_rectangle(points2d, *, max_points: int = 3000) -> np.ndarray:
    """The enclosing rectangle whose boundary the points lie closest to (for open, partial scans).

    The minimum-area rectangle is ambiguous for an "L" of two scanned faces (its convex hull is a
    right triangle, enclosed equally well along the legs or the hypotenuse).  Here every convex-hull
    edge direction is tried and the one with the smallest median point-to-boundary distance wins.
    Returns the corners (4, 2), counter-clockwise.
    """
    pts = _as_points2d(points2d)
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
    hull = convex_ring(pts)
    edges = np.roll(hull, -1, axis=0) - hull
    lens = np.linalg.norm(edges, axis=1)
    u = edges[lens > 1e-9] / lens[lens > 1e-9, None]
    v = np.column_stack([-u[:, 1], u[:, 0]])
    pu, pv = pts @ u.T, pts @ v.T                                    # (N, E)
    du = np.minimum(pu - pu.min(axis=0), pu.max(axis=0) - pu)
    dv = np.minimum(pv - pv.min(axis=0), pv.max(axis=0) - pv)
    score = np.median(np.minimum(du, dv), axis=0)
    e = int(np.argmin(score))
    uu, vv = u[e], v[e]
    a0, a1, b0, b1 = pu[:, e].min(), pu[:, e].max(), pv[:, e].min(), pv[:, e].max()
    return np.array([a0 * uu + b0 * vv, a1 * uu + b0 * vv, a1 * uu + b1 * vv, a0 * uu + b1 * vv])


def bretschneider_area(quad) -> float:
    """Area of a convex quadrilateral from its sides and two opposite angles (Bretschneider, Eq. 7)."""
    q = np.asarray(quad, dtype=np.float64).reshape(4, 2)
    a, b, c, d = (np.linalg.norm(q[(i + 1) % 4] - q[i]) for i in range(4))

    def angle(i: int) -> float:
        e1, e2 = q[(i + 1) % 4] - q[i], q[(i - 1) % 4] - q[i]
        n = np.linalg.norm(e1) * np.linalg.norm(e2)
        return 0.0 if n == 0 else float(np.arccos(np.clip(np.dot(e1, e2) / n, -1.0, 1.0)))

    alpha, gamma = angle(0), angle(2)
    sp = 0.5 * (a + b + c + d)
    val = (sp - a) * (sp - b) * (sp - c) * (sp - d) - a * b * c * d * np.cos(0.5 * (alpha + gamma)) ** 2
    return float(np.sqrt(max(val, 0.0)))


def densify_ring(ring: np.ndarray, n_total: int) -> np.ndarray:
    """``ring`` with points inserted along its edges (about ``n_total`` vertices in all, originals kept)."""
    ring = np.asarray(ring, dtype=np.float64)
    nxt = np.roll(ring, -1, axis=0)
    lens = np.linalg.norm(nxt - ring, axis=1)
    per = lens.sum()
    if per <= 0 or len(ring) >= n_total:
        return ring
    k = np.maximum(1, np.floor(lens / per * (n_total - len(ring))).astype(int) + 1)
    edge = np.repeat(np.arange(len(ring)), k)
    frac = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    return ring[edge] + frac[:, None] * (nxt - ring)[edge]


def largest_quadrilateral(points2d, *, max_vertices: int = 80) -> tuple[np.ndarray, float]:
    """The largest-area quadrilateral with corners on the convex hull of ``points2d``.

    For every diagonal (i, k) the best quadrilateral takes the farthest vertex on each side of it, so
    the search is O(n^2) diagonals x n vertices, vectorised in blocks.  The hull is thinned to at most
    ``max_vertices / 2`` vertices and then densified to about ``max_vertices`` boundary points, so the
    corners may fall on hull edges (a chamfered rectangle keeps nearly all its area).  Returns ``(quad (4, 2) CCW, area)`` with the area computed by
    Bretschneider's formula.
    """
    hull = convex_ring(points2d)
    if len(hull) > max_vertices // 2:
        tol = 1e-3
        ring = hull
        while len(ring) > max_vertices // 2:
            ring = polygon_ring(shapely.simplify(Polygon(hull), tol))
            tol *= 2.0
        hull = ring
    hull = densify_ring(hull, max_vertices)
    n = len(hull)
    if n < 3:
        raise FitError("the section has fewer than 3 hull vertices")
    if n == 3:
        quad = np.vstack([hull, hull[2]])
        return quad, abs(polygon_area(hull))
    # cross(p_k - p_i, p_j - p_i) = C[k, j] - C[i, j] + const(i, k) with C[a, b] = cross(p_a, p_b):
    # the constant cancels in max_j - min_j, so twice the best area on diagonal (i, k) is the
    # spread over j of C[k, j] - C[i, j]
    cm = np.outer(hull[:, 0], hull[:, 1]) - np.outer(hull[:, 1], hull[:, 0])
    best = (-1.0, 0, 0, 0, 0)
    block = max(1, int(1_000_000 // (n * n)))
    for i0 in range(0, n, block):
        diff = cm[None, :, :] - cm[i0:i0 + block, None, :]          # (B, n_k, n_j)
        twice = diff.max(axis=2) - diff.min(axis=2)
        b, k = np.unravel_index(int(np.argmax(twice)), twice.shape)
        if twice[b, k] > best[0]:
            row = diff[b, k]
            best = (float(twice[b, k]), i0 + b, k, int(np.argmin(row)), int(np.argmax(row)))
    _, i, k, l, j = best
    quad = hull[[i, l, k, j]]                                      # CCW: right side, then left side
    if polygon_area(quad) < 0:
        quad = quad[::-1]
    return quad, bretschneider_area(quad)


@dataclass
class CircleFit:
    """A circle fitted to 2D points (possibly an arc)."""

    center: np.ndarray      # (2,)
    radius: float
    rms: float              # rms of the geometric residuals |p - c| - r (inliers)
    coverage_deg: float     # angular extent of the points around the centre (10-degree bins)
    n_inliers: int


def fit_circle(points2d, *, iterations: int = 8) -> CircleFit:
    """Robust circle fit: algebraic (Kasa) start, outlier trimming, Gauss-Newton on the geometric error.

    Works on arcs (piers scanned from some sides only).
    """
    pts = _as_points2d(points2d)
    if len(pts) < 5:
        raise FitError(f"a circle fit needs at least 5 points, got {len(pts)}")
    mu = pts.mean(axis=0)
    p = pts - mu
    a = np.column_stack([p, np.ones(len(p))])
    rhs = (p ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, rhs, rcond=None)
    c = 0.5 * sol[:2]
    r = float(np.sqrt(max(sol[2] + c @ c, 1e-12)))
    inl = np.ones(len(p), dtype=bool)
    for it in range(iterations):
        d = p[inl] - c
        dist = np.linalg.norm(d, axis=1)
        dist = np.where(dist < 1e-12, 1e-12, dist)
        res = dist - r
        jac = np.column_stack([-d / dist[:, None], -np.ones(len(d))])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c = c + step[:2]
        r = float(abs(r + step[2]))
        if it == 1 or it == 4:                    # trim outliers twice, on a settled estimate
            allres = np.linalg.norm(p - c, axis=1) - r
            mad = 1.4826 * np.median(np.abs(allres - np.median(allres))) + 1e-6
            new = np.abs(allres) <= max(3.0 * mad, 1e-3)
            if new.sum() >= 5:
                inl = new
        if np.linalg.norm(step) < 1e-9:
            break
    res = np.linalg.norm(p[inl] - c, axis=1) - r
    ang = np.arctan2(p[inl, 1] - c[1], p[inl, 0] - c[0])
    bins = np.unique(np.floor((ang + np.pi) / (np.pi / 18)).astype(int) % 36)
    return CircleFit(center=c + mu, radius=r, rms=float(np.sqrt(np.mean(res ** 2))),
                     coverage_deg=10.0 * len(bins), n_inliers=int(inl.sum()))


def circle_is_supported(fit: CircleFit, extent: float) -> bool:
    """Whether a circle fit explains an open band of points (noise-level residual, enough arc)."""
    return (fit.rms <= 0.004 + 0.01 * fit.radius and fit.coverage_deg >= 60.0
            and fit.radius <= 2.0 * max(extent, 1e-9))


# --------------------------------------------------------------------------------------------
# robust quadrilateral (rectangle / trapezoid) profile
# --------------------------------------------------------------------------------------------

def _line_intersection(p1, d1, p2, d2):
    m = np.column_stack([d1, -d2])
    if abs(np.linalg.det(m)) < 1e-9:
        return None
    t = np.linalg.solve(m, p2 - p1)
    return p1 + t[0] * d1


def refine_quadrilateral(points2d, quad, *, band: float | None = None) -> np.ndarray:
    """Refit the four sides of ``quad`` to the points near each side (total least squares).

    Hull-based corners sit on the outer noise band; a line fitted through all the points of a face sits
    on the face.  A side with too few points (an occluded face) keeps its initial line.  Returns the
    refined quadrilateral (4, 2) CCW, or ``quad`` unchanged if the refit is implausible.
    """
    pts = _as_points2d(points2d)
    q = np.asarray(quad, dtype=np.float64).reshape(4, 2)
    if polygon_area(q) < 0:
        q = q[::-1]
    sides = [(q[i], q[(i + 1) % 4]) for i in range(4)]
    lens = np.array([np.linalg.norm(b - a) for a, b in sides])
    if np.any(lens < 1e-6):
        return q
    if band is None:
        band = float(np.clip(0.08 * lens.min(), 0.02, 0.08))
    # distance of every point to every side segment's line, and position along it
    dirs = np.array([(b - a) / n for (a, b), n in zip(sides, lens)])
    normals = np.column_stack([dirs[:, 1], -dirs[:, 0]])          # outward for a CCW ring
    origins = q
    rel = pts[:, None, :] - origins[None, :, :]                    # (N, 4, 2)
    along = (rel * dirs[None]).sum(axis=2) / lens[None]            # 0..1 on the segment
    off = (rel * normals[None]).sum(axis=2)                        # signed, + outside
    dist = np.abs(off) + np.where((along < 0.05) | (along > 0.95), np.inf, 0.0)
    owner = np.argmin(dist, axis=1)
    lines = []
    for s in range(4):
        sel = (owner == s) & (dist[:, s] <= band)
        ok = False
        if sel.sum() >= 10:
            span = np.ptp(along[sel, s])
            if span >= 0.3:
                sp = pts[sel]
                c = sp.mean(axis=0)
                # the one line fit that keeps its own SVD: geometry.principal_axis differs in the
                # last bit here, which starts the skewed pier's loft rings one vertex later (the
                # same rings) and so redraws the benchmark's random surface sample (0.2 mm)
                _, _, vt = np.linalg.svd(sp - c, full_matrices=False)
                d = vt[0] if np.dot(vt[0], dirs[s]) >= 0 else -vt[0]
                if abs(np.dot(d, dirs[s])) > np.cos(np.radians(10)):
                    lines.append((c, d))
                    ok = True
        if not ok:
            lines.append((q[s], dirs[s]))
    out = []
    for s in range(4):
        p = _line_intersection(lines[s - 1][0], lines[s - 1][1], lines[s][0], lines[s][1])
        if p is None:
            return q
        out.append(p)
    out = np.array(out)
    a0, a1 = abs(polygon_area(q)), polygon_area(out)
    if not (0.7 * a0 <= a1 <= 1.3 * a0) or not Polygon(out).is_valid:
        return q
    return out


# --------------------------------------------------------------------------------------------
# the section polygon of a (possibly open) scanned band
# --------------------------------------------------------------------------------------------

@dataclass
class SectionPolygon:
    """The closed section outline recovered from the 2D points of a (possibly partial) scan."""

    polygon: Polygon
    open: bool                    # the concave hull was an open band (partial scan)
    completion: str | None        # None (closed hull) | "circle" | "rectangle" | "hull"
    circle: CircleFit | None = None
    band_width: float = 0.0       # mean width 2A/P of the concave hull

    @property
    def ring(self) -> np.ndarray:
        return polygon_ring(self.polygon)


def _rectangle_supported(pts: np.ndarray, corners: np.ndarray) -> bool:
    """Whether the points lie on the rectangle boundary, covering at least two of its sides."""
    lens = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    if lens.min() < OPEN_BAND_WIDTH:
        return False                           # a single face seen: no depth to complete
    boundary = Polygon(corners).exterior
    d = shapely.distance(shapely.points(pts), boundary)
    tol = 0.01 + 0.01 * lens.min()
    if np.median(d) > tol or np.mean(d <= 2 * tol) < 0.98:
        return False
    # how many sides are covered along at least half their length
    covered = 0
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        u = (b - a) / lens[i]
        nrm = np.array([u[1], -u[0]])
        rel = pts - a
        near = np.abs(rel @ nrm) <= 3 * tol
        if near.sum() >= 10:
            t = (rel[near] @ u) / lens[i]
            hist = np.histogram(np.clip(t, 0, 1), bins=10, range=(0, 1))[0]
            covered += int(np.count_nonzero(hist) >= 5)
    return covered >= 2


#: A rounded-end section's points lie on its outline within this (m) + STADIUM_REL x its radius
#: (median distance; 95 % within 3 x that).
STADIUM_TOL, STADIUM_REL = 0.004, 0.01
#: A rounded end's points lie on its semicircle within STADIUM_ARC_TOL (m) + STADIUM_ARC_REL x
#: its radius (robust sigma of the radial residuals; an octagon's chamfers give about 6 % of the
#: half-thickness, a rectangle's end face has no points beyond its corners' circle centres), and
#: one end at least covers STADIUM_ARC_DEG of its semicircle (a partly seen end only must not
#: contradict it).
STADIUM_ARC_TOL, STADIUM_ARC_REL, STADIUM_ARC_DEG = 0.006, 0.02, 60.0
#: Fewest points on each long face (and on a rounded end) a rounded-end completion needs.
STADIUM_MIN_POINTS = 10


def _face_offset(v: np.ndarray, side: str) -> float:
    """The robust position of the outermost dense face of coordinates ``v`` on ``side``."""
    q = float(np.percentile(v, 1.0 if side == "low" else 99.0))
    sel = v[np.abs(v - q) < 0.01]
    return float(np.median(sel)) if len(sel) >= 5 else q


def stadium_completion(pts: np.ndarray, corners: np.ndarray) -> Polygon | None:
    """The rounded-end wall section (a stadium: two parallel faces, semicircular ends of the
    wall's half-thickness) that an open scan supports, or None.

    The hidden end of a wall scanned from one side is closed with the semicircle the seen end
    has (the class's shape, as a modeller closes it), centred where the long faces' points end,
    instead of with a chord.  ``corners``: the best-fit rectangle (:func:`best_fit_rectangle`),
    whose long side gives the wall's direction.  At least one end must be a scanned semicircle
    (points beyond the faces' end on a circle of the half-thickness, to the noise, over
    STADIUM_ARC_DEG of it) and every point must lie on the stadium's outline."""
    sides = np.roll(corners, -1, axis=0) - corners
    long = sides[int(np.argmax(np.linalg.norm(sides, axis=1)))]
    ax = long / max(float(np.linalg.norm(long)), 1e-12)
    nrm = np.array([-ax[1], ax[0]])
    u, v = pts @ ax, pts @ nrm
    v_lo, v_hi = _face_offset(v, "low"), _face_offset(v, "high")
    r, vc = 0.5 * (v_hi - v_lo), 0.5 * (v_lo + v_hi)
    if r < OPEN_BAND_WIDTH or np.ptp(u) < 2.0 * r:
        return None
    tol = STADIUM_TOL + STADIUM_REL * r
    arc_tol = STADIUM_ARC_TOL + STADIUM_ARC_REL * r
    for face in (v_lo, v_hi):
        if np.count_nonzero(np.abs(v - face) <= 3 * tol) < STADIUM_MIN_POINTS:
            return None
    # the end circles' centres: the farthest a point's circle of radius r through it reaches
    # (a face point's is at the point, a rounded end's at the circle's centre)
    reach = np.sqrt(np.maximum(r * r - (v - vc) ** 2, 0.0))
    c_hi = float(np.percentile(u - reach, 99.0))
    c_lo = float(np.percentile(u + reach, 1.0))
    ends, arcs = [c_lo, c_hi], 0
    for k, sign in ((1, 1.0), (0, -1.0)):
        beyond = sign * (u - ends[k]) > 0.1 * r
        if np.count_nonzero(beyond) < STADIUM_MIN_POINTS:
            continue
        # the centre from the points off the faces' tangents (where r^2 - dv^2 is well posed)
        dv = v[beyond] - vc
        mid = np.abs(dv) < 0.9 * r
        if np.count_nonzero(mid) >= STADIUM_MIN_POINTS:
            ends[k] = float(np.median(u[beyond][mid] - sign * reach[beyond][mid]))
        du = u[beyond] - ends[k]
        res = np.hypot(du, dv) - r
        ang = np.degrees(np.arctan2(dv, np.abs(du)))
        span = np.unique(np.floor((ang + 90.0) / 10.0).astype(int))
        if 1.4826 * float(np.median(np.abs(res))) > arc_tol:
            return None                      # an end of another shape (a chamfer, a face)
        arcs += int(10.0 * len(span) >= STADIUM_ARC_DEG)
    c_lo, c_hi = ends
    if not arcs or c_hi - c_lo < 0.5 * r:
        return None
    local = shapely.LineString([(c_lo, vc), (c_hi, vc)]).buffer(r, quad_segs=16)
    ring = np.asarray(local.exterior.coords)[:-1]
    poly = Polygon(np.outer(ring[:, 0], ax) + np.outer(ring[:, 1], nrm))
    d = shapely.distance(shapely.points(pts), poly.exterior)
    if float(np.median(d)) > tol or float(np.mean(d <= 3 * tol)) < 0.95:
        return None
    return poly


def unsupported_length(poly: Polygon, points2d: np.ndarray, *, distance: float = 0.03) -> float:
    """Length (m) of the outline of ``poly`` farther than ``distance`` from every point.

    A closed scan supports its whole outline; a hull that bridges an occlusion gap has an unsupported
    edge as long as the gap.
    """
    from scipy.spatial import cKDTree

    ring = polygon_ring(poly)
    step = 0.01
    n = max(8, int(np.ceil(poly.length / step)))
    samples = densify_ring(ring, n)
    d, _ = cKDTree(points2d).query(samples, distance_upper_bound=distance)
    return float(np.count_nonzero(~np.isfinite(d)) * poly.length / len(samples))


def section_polygon(points2d, *, max_edge: float | None = None, simplify: float = 0.01,
                    what: str = "section") -> SectionPolygon:
    """The closed section outline of 2D points from a scanned surface.

    The de-biased concave hull is used when the scan closes around the section.  When it does not
    (the hull had to bridge an occlusion gap, or is a band under :data:`OPEN_BAND_WIDTH` wide) the
    section is completed with, in order, a fitted circle (noise-level residuals over at least 60
    degrees of arc), a fitted rectangle (points on two or more sides of their enclosing rectangle)
    or the gap-bridged hull itself (``completion="hull"``; the convex hull when that bridges the gap
    with no more unsupported outline, e.g. the hidden back face of a rounded-end wall).
    """
    pts = _as_points2d(points2d)
    if len(pts) < 10:
        raise FitError(f"a section needs at least 10 points, got {len(pts)}")
    extent = float(np.ptp(pts, axis=0).max())
    if extent < 1e-3:
        raise FitError("the section points are coincident (extent under 1 mm)")
    poly, flags = outline(pts, max_edge=max_edge, simplify=simplify, what=what)
    band = 2.0 * poly.area / max(poly.length, 1e-12)
    poly_unsupported = unsupported_length(poly, pts)          # needed below too: once
    bridged = bool(OPEN_FLAGS.intersection(flags)) or poly_unsupported > max(
        0.05, 0.03 * poly.length)
    if band >= OPEN_BAND_WIDTH and not bridged:
        return SectionPolygon(poly, open=False, completion=None, band_width=band)
    fit = fit_circle(pts)
    if circle_is_supported(fit, extent):
        circ = shapely.Point(fit.center).buffer(fit.radius, quad_segs=32)
        return SectionPolygon(circ, open=True, completion="circle", circle=fit, band_width=band)
    corners = best_fit_rectangle(pts)
    if _rectangle_supported(pts, corners):
        rect = refine_quadrilateral(pts, corners)
        return SectionPolygon(Polygon(rect), open=True, completion="rectangle", band_width=band)
    stadium = stadium_completion(pts, corners)
    if stadium is not None:
        return SectionPolygon(stadium, open=True, completion="stadium", band_width=band)
    convex = Polygon(convex_ring(pts))
    if band < OPEN_BAND_WIDTH:              # still a band: fill it
        poly = convex
    elif unsupported_length(convex, pts) <= 1.1 * poly_unsupported + 0.05:
        # the gap-bridged hull cut across the section (a gap too wide to seal): the convex hull
        # bridges the same gap without cutting into the part the points do support
        poly = convex
    return SectionPolygon(poly, open=True, completion="hull", band_width=band)


# --------------------------------------------------------------------------------------------
# the paper's features and classifier
# --------------------------------------------------------------------------------------------

def polygon_features(poly: Polygon) -> dict:
    """Thinness, enclosing-rectangle and largest-quadrilateral features of a polygon."""
    if poly.is_empty or poly.area <= 0:
        raise FitError("the section polygon has no area")
    ring = polygon_ring(poly)
    p_ch, a_ch = float(poly.length), float(poly.area)
    rect, a_er = oriented_bounding_rectangle(ring)
    quad, a_lq = largest_quadrilateral(ring)
    rect_sides = np.linalg.norm(np.roll(rect, -1, axis=0) - rect, axis=1)
    dense = densify_ring(ring, 400)
    gap = float(shapely.distance(shapely.points(dense), Polygon(quad)).max())
    return {
        "quad_gap": gap, "quad_gap_rel": gap / max(float(rect_sides.min()), 1e-12),
        "thinness": p_ch * p_ch / a_ch,
        "ch_over_er": a_ch / a_er,
        "lq_over_er": a_lq / a_er,
        "P_ch": p_ch, "A_ch": a_ch, "A_er": a_er, "A_lq": a_lq,
        "enclosing_rectangle": rect, "largest_quadrilateral": quad,
    }


def shape_features(points2d_or_polygon, *, max_edge: float | None = None) -> dict:
    """The paper's shape features of a section.

    ``points2d_or_polygon``: (N, 2) points (their section outline is found with
    :func:`section_polygon`) or a shapely Polygon (used as is).  Returns a dict with ``thinness``
    (``P^2/A``), ``ch_over_er`` (``A_ch/A_er``), ``lq_over_er`` (``A_lq/A_er``), ``P_ch``, ``A_ch``,
    ``A_er``, ``A_lq``, the ``enclosing_rectangle`` and ``largest_quadrilateral`` corners, and for
    point input ``open`` / ``completion`` (see :class:`SectionPolygon`) and ``section`` (the polygon).
    """
    if isinstance(points2d_or_polygon, Polygon):
        feats = polygon_features(points2d_or_polygon)
        feats.update(open=False, completion=None, section=points2d_or_polygon)
        return feats
    sec = section_polygon(points2d_or_polygon, max_edge=max_edge)
    feats = polygon_features(sec.polygon)
    feats.update(open=sec.open, completion=sec.completion, section=sec.polygon)
    if sec.circle is not None:
        feats["circle_radius"] = sec.circle.radius
        feats["circle_rms"] = sec.circle.rms
    return feats


def classify_section(features: dict, *, circle_tol: float = CIRCLE_TOL, quad_tol: float = QUAD_TOL,
                     gap_tol: float = QUAD_GAP_TOL, gap_abs: float = QUAD_GAP_ABS) -> str:
    """``"circular"`` | ``"quadrilateral"`` | ``"other"`` from :func:`shape_features` output.

    * circular (Eq. 5): ``thinness <= 4 pi (1 + circle_tol)``.  The default 3 % admits a noisy,
      simplified hull of a circle (+0.5-1.5 % measured) and 12- or 16-gons (+2.3 %, +1.3 %), and
      rejects the regular octagon (13.25, +5.5 %), the square (16, +27 %) and every elongated shape.
    * quadrilateral (Eq. 6): ``A_ch/A_er >= 1 - quad_tol`` and ``A_lq/A_er >= 1 - quad_tol`` (15 %:
      noise, chamfers - a 5 cm chamfer on a 1.2 x 1 m pier already gives A_lq/A_er = 0.92 - and
      trapezoids up to ~15 % taper; the octagon has A_lq/A_er = 0.59, a 2:1 rounded-end wall 0.65,
      a 4:1 one 0.79), *and*, when the features carry it, the outline departs from its largest
      quadrilateral by at most ``max(gap_abs, gap_tol * short side)`` (``quad_gap``: 4 cm or 6 % of
      the thickness).  The ratios alone cannot tell a long rounded-end wall (8:1: 0.97 / 0.88) from a
      chamfered rectangle; its end caps stand 15-20 cm proud of any quadrilateral, chamfers 2-3 cm.
    * other: everything else (hammerheads, T and L shapes, rounded-end walls, octagons).
    """
    try:
        thin = float(features["thinness"])
        ch = float(features["ch_over_er"])
        lq = float(features["lq_over_er"])
    except (KeyError, TypeError, ValueError) as exc:
        raise FitError("shape features need 'thinness', 'ch_over_er' and 'lq_over_er'") from exc
    if thin <= FOUR_PI * (1.0 + circle_tol):
        return "circular"
    if ch >= 1.0 - quad_tol and lq >= 1.0 - quad_tol:
        gap, rel = features.get("quad_gap"), features.get("quad_gap_rel")
        if gap is None or rel is None or gap <= gap_abs or rel <= gap_tol:
            return "quadrilateral"
    return "other"

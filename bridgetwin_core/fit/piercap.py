"""Pier cap: the concave hull of the plan projection extruded vertically (paper 3.4.2), or of
the side elevation swept across the width where the elevation is not a rectangle.

The paper's vertical plan extrusion cannot represent chamfered or dropped cap ends, a sloped top or
a soffit parallel to a cross-fall (upstand diaphragms).  :func:`fit_piercap` therefore also builds
the *elevation* candidate (the outline in the (along-cap, z) plane, swept horizontally across the
cap, sheared by the soffit's grade across the width and the plan skew), and keeps it when the
elevation is not a level rectangle and its surface lies clearly closer to the points
(Pset_PierCapProperties.ExtrusionMode).

Accuracy measures beyond the paper's literal recipe (plan mode):

* the outline comes from the *side faces* where they were scanned: the points between the bottom
  and top faces project onto a ring around the plan outline, which the de-biased hull (:mod:`.hull`)
  follows to ~1-2 mm; the bottom (and top) faces fill the interior and would bias the outline, so
  they are only used when the side band is missing part of the outline;
* the bottom and top elevations are the robust levels of the horizontal faces (the median of the
  lowest / highest few cm) when such a face was scanned, not the extreme noisy point; otherwise the
  0.1 / 99.9 percentile.  In real scans the top of a cap is hidden by the deck, so the top is where
  the scan of the sides ends (the upper envelope of the side faces);
* the deck soffit is the top only of a cap that no girder sits on (an integral crosshead, a
  diaphragm between girder ends) and whose sides reach it.  Girders bearing on the cap (their
  points over its footprint, above its own) bound the top at least MIN_BEARING under their
  bottoms, and the gap is recorded (BearingGap);
* a skewed cap with one end face scanned takes the shear that collapses that face (the sheared
  length alone is flat beyond it); a soffit that was not scanned is closed by the line of its
  lower envelope instead of the sparse lower edge of the side faces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import shapely

from ..clusters import Cluster
from ..errors import FitError
from ..geometry.distance import point_to_mesh_distance
from ..kinds import KINDS
from ..mesh import extrusion_mesh
from ..model import Element, Extrusion, Profile
from .hull import Hull, fit_hull
from .stable import plateau_argmin, stable_sample

__all__ = ["fit_piercap", "face_level"]

#: The least height (m) of a bearing between a cap's top and the bottom of a girder on it.
MIN_BEARING = 0.02
#: Plan inset (m) of the cap's footprint over which girder points count as on the cap: a girder
#: ending at a diaphragm's face lies beside it, within the noise of its outline.
SEAT_INSET = 0.05
#: Girder points over the footprint (at least) that make girders bearing on the cap.
SEAT_MIN_POINTS = 20
#: Plan cell (m) and least points in it over which one girder bottom under a level top is read
#: (:func:`_seat_floor`): a bearing is about as wide as a bottom flange.
SEAT_CELL, SEAT_CELL_POINTS = 0.5, 8
#: An integral crosshead's side faces are scanned up to the soffit where the girders do not shadow
#: them: the number of envelope bins (at least) within this height (m) under the soffit that
#: makes the soffit the top of a cap without girders on it.
INTEGRAL_REACH, INTEGRAL_BINS = 0.06, 2

#: Half-width (m) of the bands at a cap's sheared ends that count its end faces' points, and the
#: relative tolerance of that count between equally good shears.
END_BAND, END_COUNT_TOL = 0.015, 0.05
#: Sheared lengths within this (m) of the least are equally short (less than one coarse shear
#: step changes a cap of 1 m width or more by).
END_RANGE_TOL = 0.01

#: How far (m, at most a tenth of the length) from its ends a cap's outline is filled out to
#: the end faces under a hidden top (:func:`_square_upper_ends`).
END_REACH = 0.5

#: Lower-envelope bins within this height (m) of the soffit line are on the flat soffit.
SOFFIT_REACH = 0.04
#: A soffit plane along the deck's grade fits the soffit's points as well as their own plane
#: when its median residual is at most SOFFIT_TOL (m) + SOFFIT_REL x their own plane's larger:
#: picks that scatter centimetres about their own plane (the sparse lower edges of the side
#: faces of an unscanned soffit) give a grade of noise, which contradicts nothing.
SOFFIT_TOL, SOFFIT_REL = 0.003, 0.25
#: Envelope bins off the soffit line that a flat soffit's stretch runs on over.
SOFFIT_GAP = 3

#: A hidden top line rising more than twice this (m) over the cap's length is not level, and
#: the elevation candidate's score may be up to SLOPED_TOP_ODDS x the plan's (a level top) to be
#: kept; one rising less than this must score under LEVEL_TOP_ODDS x (:func:`_elevation_odds`).
LEVEL_TOP_RISE, SLOPED_TOP_ODDS, LEVEL_TOP_ODDS = 0.04, 2.0, 0.9

#: Candidate axes / shears whose spread of the points is within this (m) of the least are equally
#: good: the middle of them is taken (see :func:`.stable.plateau_argmin`).
PLATEAU_TOL = 0.002


def face_level(z: np.ndarray, side: str, band: float = 0.03) -> tuple[float, bool]:
    """Robust elevation of the bottom (``side="bottom"``) or top face of points with heights ``z``.

    Returns (level, found_face).  A horizontal face scanned with noise gives a tight cluster of
    heights at the extreme: its median is the face.  Without one (sloped or unscanned face), the
    0.1 / 99.9 percentile.
    """
    z = np.asarray(z, dtype=np.float64)
    if side == "bottom":
        q = float(np.percentile(z, 0.2))
        sel = z[(z >= q - band) & (z <= q + band)]
    else:
        q = float(np.percentile(z, 99.8))
        sel = z[(z >= q - band) & (z <= q + band)]
    if len(sel) >= max(30, 0.02 * len(z)):
        med = float(np.median(sel))
        sig = 1.4826 * float(np.median(np.abs(sel - med)))
        if sig < 0.35 * band:
            return med, True
    return float(np.percentile(z, 0.1 if side == "bottom" else 99.9)), False


def _outline(points: np.ndarray, bottom: float, top: float, max_edge: float | None,
             what: str) -> tuple[Hull, str]:
    height = top - bottom
    margin = max(0.03, 0.1 * height)
    z = points[:, 2]
    side = (z > bottom + margin) & (z < top - margin)
    if side.sum() >= 100:
        try:
            ring = fit_hull(points[side, :2], max_edge=max_edge, what=what)
        except FitError:
            return fit_hull(points[:, :2], max_edge=max_edge, what=what), "all_points"
        # the side band must cover the plan outline (the full projection) to be trusted: (almost)
        # no point outside it, and (almost) the area of the full projection's outline.  That area
        # is bounded by the convex hull's and, failing that, estimated by a plain concave hull
        # (no de-biasing, 3 cm grid: ~5x cheaper than the full fit, which is only needed when the
        # ring is rejected)
        sub = points[stable_sample(points, (len(points) + 6) // 7)]
        outside = ~shapely.contains_xy(ring.polygon.buffer(0.02), sub[:, 0], sub[:, 1])
        if outside.mean() < 0.01:
            if ring.area >= 0.97 * float(shapely.multipoints(points[:, :2]).convex_hull.area):
                return ring, "side_faces"
            rough = fit_hull(points[:, :2], max_edge=max_edge, what=what, grid=0.03, debias=False,
                             simplify=0.0)
            if ring.area >= 0.97 * rough.area:
                return ring, "side_faces"
    return fit_hull(points[:, :2], max_edge=max_edge, what=what), "all_points"


def side_top(z: np.ndarray) -> float:
    """Where the scanned side faces of a cap end (its top edge when the top face is hidden).

    The girders or the deck shadow the top of the sides, so the points thin out towards the top
    edge and a percentile lies centimetres below it: the robust maximum (the k-th highest height,
    k = 0.03 % of the points, at least 3) is used; stray points were removed before (twin()).
    """
    z = np.asarray(z, dtype=np.float64)
    k = int(min(len(z), max(3, round(3e-4 * len(z)))))
    return float(np.partition(z, len(z) - k)[len(z) - k])


def _frame(hull: Hull) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Plan frame of an outline: (centre, long axis ``ax``, ``nrm`` = ax x Z, local (u, w) ring)."""
    ring = hull.ring
    centre = np.asarray(hull.polygon.centroid.coords[0])
    box = np.asarray(shapely.oriented_envelope(hull.polygon).exterior.coords)[:4]
    edges = np.diff(np.vstack([box, box[:1]]), axis=0)
    ax = edges[int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))]
    ax = ax / np.hypot(*ax)
    if ax[0] < 0 or (ax[0] == 0 and ax[1] < 0):
        ax = -ax
    nrm = np.array([ax[1], -ax[0]])          # ax x Z: (ax, Z, nrm) is a right-handed placement
    rel = ring - centre
    return centre, ax, nrm, np.column_stack([rel @ ax, rel @ nrm])


@dataclass
class _Candidate:
    """One way to model the cap: its ``solid`` and what Pset_PierCapProperties records of it
    (areas m2, lengths and levels m, slopes m/m; ``top_source`` where the top comes from).
    ``frame`` (plan candidate): the outline's plan frame (:func:`_frame`)."""

    solid: Extrusion
    plan_area: float
    profile_area: float
    length: float
    width: float
    bottom: float
    top: float
    top_source: str = ""
    top_slope: float = 0.0
    grade: float = 0.0
    skew: float = 0.0
    rectangular: bool = False
    frame: tuple | None = None
    bearing_gap: float = float("nan")


def _plan_candidate(cluster: Cluster, hull: Hull, bottom: float, top: float) -> _Candidate:
    centre, ax, nrm, local = _frame(hull)
    # profile y = Z x ax = -nrm: the plan ring in (ax, -nrm) keeps its counter-clockwise order
    prof_pts = np.column_stack([local[:, 0], -local[:, 1]])
    profile = Profile("polygon", points=prof_pts, name=f"{cluster.name} outline")
    solid = Extrusion(profile=profile, origin=np.array([centre[0], centre[1], bottom]),
                      x_axis=np.array([ax[0], ax[1], 0.0]), z_axis=np.array([0.0, 0.0, 1.0]),
                      depth=top - bottom)
    return _Candidate(solid=solid, plan_area=float(profile.area), profile_area=float(profile.area),
                      length=float(np.ptp(local[:, 0])), width=float(np.ptp(local[:, 1])),
                      bottom=bottom, top=top, frame=(centre, ax, nrm, local))


def _line_fit(x: np.ndarray, y: np.ndarray, keep_below: float, keep_above: float = 0.02,
              iters: int = 8) -> np.ndarray:
    """Line y = c0 + c1 x through the *upper* samples (an envelope): started from the Theil-Sen
    slope through the upper quartile of the samples (robust to a few strays above and to many
    shadowed samples below, which a least-squares start is not), then refitted by least squares
    to the samples less than ``keep_below`` below it (shadowed, thinned-out bins) and less than
    ``keep_above`` above it (mixed pixels, mislabelled points)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    i, j = np.triu_indices(len(x), 1)
    dx = x[j] - x[i]
    ok = np.abs(dx) > 1e-9
    slope = float(np.median((y[j] - y[i])[ok] / dx[ok])) if ok.any() else 0.0
    coef = np.array([float(np.percentile(y - slope * x, 75)), slope])
    sel = np.ones(len(x), dtype=bool)
    for _ in range(iters):
        r = y - (coef[0] + coef[1] * x)
        new = (r > -keep_below) & (r < keep_above)
        if new.sum() < 2 or np.ptp(x[new]) <= 0 or (np.array_equal(new, sel) and _ > 0):
            break
        sel = new
        A = np.column_stack([np.ones(sel.sum()), x[sel]])
        coef = np.linalg.lstsq(A, y[sel], rcond=None)[0]
    return coef


def _face_position(w: np.ndarray, side: str) -> float:
    """Position of the outermost dense plane face of coordinates ``w`` on the ``side`` ("low" or
    "high"): the median of the points near the 2nd percentile (a few stray points beyond the
    face do not move it, unlike the extreme or the 0.1 percentile)."""
    q = float(np.percentile(w, 2.0 if side == "low" else 98.0))
    for band in (0.015, 0.01):
        sel = w[np.abs(w - q) < band]
        if len(sel) < 10:
            break
        q = float(np.median(sel))
    return q


def _soffit_picks(u: np.ndarray, w: np.ndarray, z: np.ndarray, length: float, w0: float,
                  width: float) -> np.ndarray | None:
    """Indices of the lowest point of every 0.2 m cell of the flat soffit's stretch
    (:func:`_flat_stretch`; the central half of the cap without one: the chamfers, drops and
    tapers are at the ends), None with too few.  A hammerhead's tapers reach into the central
    half, and their points would tilt the soffit's plane."""
    cell = max(0.05, min(0.2, width / 6))
    mid = float(np.median(u))
    flat = _flat_stretch(u, z, (mid - 0.5 * length, mid + 0.5 * length))
    if flat is not None:
        eu, _, _, half, lo, hi, _ = flat
        c = (u >= eu[lo] - half) & (u <= eu[hi] + half)
    else:
        c = np.abs(u - mid) < 0.25 * length
    if c.sum() < 50:
        return None
    iu = np.floor(u[c] / cell).astype(np.int64)
    iw = np.floor((w[c] - w0) / cell).astype(np.int64)
    key = (iu - iu.min()) * (int(iw.max() - iw.min()) + 1) + (iw - iw.min())
    order = np.lexsort((z[c], key))
    first = np.ones(len(order), dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    pick = np.flatnonzero(c)[order[first]]
    return pick if len(pick) >= 8 else None


def _soffit_plane(u: np.ndarray, w: np.ndarray, z: np.ndarray, grade: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The plane z = c0 + c1 u + c2 w through the soffit picks (u, w, z), fitted with the picks
    far above it (where a pier hides the soffit) removed; with ``grade`` c2 is that.  Returns
    (c0, c1, c2), the inliers and the median absolute residual of all picks; None with too few."""
    A = np.column_stack([np.ones(len(u)), u] + ([w] if grade is None else []))
    zz = z - (0.0 if grade is None else grade * w)
    sel = np.ones(len(u), dtype=bool)
    coef = np.zeros(A.shape[1])
    for _ in range(6):
        if sel.sum() < 6:
            return None
        coef = np.linalg.lstsq(A[sel], zz[sel], rcond=None)[0]
        r = zz - A @ coef
        mad = 1.4826 * float(np.median(np.abs(r[sel] - np.median(r[sel]))))
        new = np.abs(r) < max(0.01, 3.0 * mad)
        if np.array_equal(new, sel):
            break
        sel = new
    if grade is not None:
        coef = np.r_[coef, grade]
    return coef, sel, float(np.median(np.abs(r)))


def _bottom_grade(u: np.ndarray, w: np.ndarray, z: np.ndarray, pick: np.ndarray | None,
                  width: float) -> tuple[float, float]:
    """dz/dw of the cap's soffit across its width (the sweep's grade) from the soffit ``pick``
    (:func:`_soffit_picks`) and the plane's median residual (m); (0, inf) without evidence."""
    fit = None if pick is None else _soffit_plane(u[pick], w[pick], z[pick])
    if fit is None:
        return 0.0, float("inf")
    coef, sel, res = fit
    if np.ptp(w[pick][sel]) < 0.5 * width or abs(coef[2]) > 0.15:
        return 0.0, float("inf")
    return float(coef[2]), res


def _row_percentiles(a: np.ndarray, q: tuple[float, ...]) -> list[np.ndarray]:
    """np.percentile(a, q, axis=1) (linear interpolation) for a C-ordered 2D array, partitioning
    each row once at only the needed ranks (~3x faster than np.percentile along columns)."""
    n = a.shape[1]
    pos = [p / 100.0 * (n - 1) for p in q]
    ranks = sorted({min(int(np.floor(v)) + j, n - 1) for v in pos for j in (0, 1)})
    part = np.partition(a, ranks, axis=1)
    out = []
    for v in pos:
        i = int(np.floor(v))
        f = v - i
        lo, hi = part[:, i], part[:, min(i + 1, n - 1)]
        out.append(lo + (hi - lo) * f)
    return out


def _outside_fraction(poly, x: np.ndarray, y: np.ndarray, tol: float, n: int = 4000) -> float:
    """Fraction of (a subsample of ~``n`` of) the points (x, y) farther than ``tol`` outside
    ``poly``."""
    sel = stable_sample(np.column_stack([x, y]), n)
    xs, ys = x[sel], y[sel]
    out = ~shapely.contains_xy(poly, xs, ys)
    if not out.any():
        return 0.0
    far = shapely.distance(poly, shapely.points(xs[out], ys[out])) > tol
    return float(far.sum()) / len(xs)


@dataclass
class _Above:
    """What lies over a cap whose top face was not scanned (m, local frame): the deck soffit's
    low level over the footprint (``ceiling``), the soffit as a function of plan points (N, 2)
    (``soffit``, NaN off the deck) and the points of the girders bearing on the cap (``seat``,
    (N, 3); None when no girder sits on it: its top may then be the soffit)."""

    ceiling: float | None = None
    soffit: Callable[[np.ndarray], np.ndarray] | None = None
    seat: np.ndarray | None = None
    deck: np.ndarray | None = None
    framed: bool = False


@dataclass
class _ElevationFrame:
    """The elevation candidate's frame: plan ``centre``, along-cap ``ax``, across ``nrm``, the low
    side face at ``w0``, the ends' shear ``su`` (du/dw) and the sweep's grade ``sz`` (dz/dw)."""

    centre: np.ndarray
    ax: np.ndarray
    nrm: np.ndarray
    w0: float
    su: float
    sz: float

    def coords(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) -> their (sheared along-cap, height above the sweep) coordinates."""
        rel = pts[:, :2] - self.centre
        w = rel @ self.nrm
        return rel @ self.ax - self.su * (w - self.w0), pts[:, 2] - self.sz * (w - self.w0)

    def plan(self, up: np.ndarray, w: float) -> np.ndarray:
        """The plan points (N, 2) at sheared along-cap positions ``up`` on the across line ``w``."""
        return self.centre + np.outer(up + self.su * (w - self.w0), self.ax) + w * self.nrm


def _seat(girders: np.ndarray | None, pts: np.ndarray) -> np.ndarray | None:
    """The girder points (N, 3) lying on the cap (points ``pts``): over its footprint (inset by
    SEAT_INSET) and above the cap's own points in their 0.5 m plan cell (5 cm tolerance); None
    with fewer than SEAT_MIN_POINTS or when a tenth of those in cells with cap points are lower
    (girders beside the cap, not on it)."""
    if girders is None or len(girders) < SEAT_MIN_POINTS:
        return None
    foot = shapely.multipoints(pts[:, :2]).convex_hull.buffer(-SEAT_INSET)
    if foot.is_empty:
        return None
    over = girders[shapely.contains_xy(foot, girders[:, 0], girders[:, 1])]
    if len(over) < SEAT_MIN_POINTS:
        return None
    lo = pts[:, :2].min(axis=0)
    ij = np.floor((pts[:, :2] - lo) / 0.5).astype(np.int64)
    gij = np.maximum(np.floor((over[:, :2] - lo) / 0.5).astype(np.int64), 0)
    ny = int(max(ij[:, 1].max(), gij[:, 1].max())) + 1
    cells, inv = np.unique(ij[:, 0] * ny + ij[:, 1], return_inverse=True)
    cell_top = np.full(len(cells), -np.inf)
    np.maximum.at(cell_top, inv.ravel(), pts[:, 2])
    gkey = gij[:, 0] * ny + gij[:, 1]
    pos = np.minimum(np.searchsorted(cells, gkey), len(cells) - 1)
    known = cells[pos] == gkey
    on = known & (over[:, 2] > cell_top[pos] - 0.05)
    # a girder bearing on the cap is above it wherever both were scanned; one ending against a
    # diaphragm's face reaches below its top there
    if on.sum() < SEAT_MIN_POINTS or on.sum() < 0.9 * known.sum():
        return None
    return over[on]


def _seat_floor(seat: np.ndarray) -> float:
    """The lowest girder bottom (m) over a cap among the girder points ``seat`` (N, 3) bearing on
    it: the least over SEAT_CELL plan cells (of SEAT_CELL_POINTS points at least) of each cell's
    2nd percentile.  One percentile over all the points is the level of the girders with the most
    points over the cap (their webs and flanges): under a cross-fall the girders sit at different
    levels, and a level top must clear the lowest of them."""
    ij = np.floor((seat[:, :2] - seat[:, :2].min(axis=0)) / SEAT_CELL).astype(np.int64)
    _, inv, count = np.unique(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1], return_inverse=True,
                              return_counts=True)
    inv = inv.ravel()
    keep = count[inv] >= SEAT_CELL_POINTS
    if not keep.any():
        return float(np.percentile(seat[:, 2], 2))
    order = np.lexsort((seat[keep, 2], inv[keep]))
    cell, z = inv[keep][order], seat[keep, 2][order]
    start = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    n = np.diff(np.r_[start, len(cell)])
    return float(np.min(z[start + np.floor(0.02 * (n - 1)).astype(np.int64)]))


def _framed(girders: np.ndarray | None, pts: np.ndarray) -> bool:
    """Whether girders frame into the cap (points ``pts``) rather than bear on it: at least
    SEAT_MIN_POINTS and a tenth of the girder points near it (``girders``, from twin()) lie
    under its mid-height.  A girder on bearings is above the cap's top; one ending against the
    faces of a diaphragm reaches down beside it, and the diaphragm, cast with the deck, has the
    deck soffit for its top even where its sides were not scanned up to it."""
    if girders is None or len(girders) < SEAT_MIN_POINTS:
        return False
    low = int(np.sum(girders[:, 2] < float(np.median(pts[:, 2]))))
    return low >= SEAT_MIN_POINTS and low >= 0.1 * len(girders)


def _soffit_line(above: _Above, frame: _ElevationFrame, u_range: tuple[float, float],
                 w_range: tuple[float, float]) -> np.ndarray | None:
    """The deck soffit over the cap as a line in the elevation frame (its lower side across the
    cap's width), or None off the deck."""
    if above.soffit is None:
        return None
    uu = np.linspace(u_range[0], u_range[1], 41)
    zs = []
    for w in w_range:
        zs.append(above.soffit(frame.plan(uu, w)) - frame.sz * (w - frame.w0))
    z = np.min(zs, axis=0)
    ok = np.isfinite(z)
    if ok.sum() < 4:
        return None
    return np.polyfit(uu[ok], z[ok], 1)[::-1]


def _edge_gap(env: tuple[np.ndarray, np.ndarray, np.ndarray], coef: np.ndarray) -> float:
    """How far (m) the true edge lies above the envelope line ``coef`` of a hidden top: where the
    side faces are sampled sparsely near the top (shadowed by the girders and the deck), a bin's
    highest point lies under the edge by, on average, the gap between its two highest points
    (for locally even sampling, the gap to the edge and the last gap between points have one
    distribution).  The mean over the bins on the line, each clipped at 5 cm (strays)."""
    eu, ez, gap = env
    r = ez - (coef[0] + coef[1] * eu)
    on = (r > -0.03) & (r < 0.02)
    if on.sum() < 4:
        return 0.0
    return float(np.mean(np.minimum(gap[on], 0.05)))


def _hidden_top(env: tuple[np.ndarray, np.ndarray, np.ndarray], above: _Above, frame: _ElevationFrame,
                u_range: tuple[float, float], w_range: tuple[float, float], top_face: bool
                ) -> tuple[np.ndarray, str, float]:
    """The top line (c0, c1) of the elevation, where it comes from and the bearing gap (m, the
    least height between it and the girders on the cap; NaN without).

    A scanned top face is the envelope.  Under girders on bearings the top is where the side
    faces end, at least MIN_BEARING under the girders' bottoms (the soffit is not the top there).
    Without girders on it, a cap whose side faces reach the soffit (an integral crosshead, a
    diaphragm between girder ends) has the soffit for its top."""
    coef = _line_fit(env[0], env[1], keep_below=0.03)
    if top_face:
        return coef, "top_face", float("nan")
    coef = coef + np.array([_edge_gap(env, coef), 0.0])
    if above.seat is not None:
        su, sz = frame.coords(above.seat)
        gap = float(np.percentile(sz - (coef[0] + coef[1] * su), 2))
        if gap < MIN_BEARING:
            coef = coef - np.array([MIN_BEARING - gap, 0.0])
            return coef, "girder_seat", MIN_BEARING
        return coef, "side_envelope", gap
    soffit = _soffit_line(above, frame, u_range, w_range)
    if soffit is not None:
        eu, ez = env[0], env[1]
        reach = np.sort(ez - (soffit[0] + soffit[1] * eu))
        if above.framed or reach[-min(INTEGRAL_BINS, len(reach))] > -INTEGRAL_REACH:
            return soffit, "deck_soffit", float("nan")
    elif above.ceiling is not None and np.isfinite(above.ceiling):
        # the deck soffit over the footprint (its low end) when the cap meets the deck
        lo = min(coef[0] + coef[1] * u_range[0], coef[0] + coef[1] * u_range[1])
        if lo - 0.05 <= above.ceiling <= lo + 0.15:
            return coef + np.array([above.ceiling - lo, 0.0]), "deck_soffit", float("nan")
    return coef, "side_envelope", float("nan")


def _elevation_candidate(cluster: Cluster, pts: np.ndarray, plan: _Candidate, max_edge: float | None,
                         above: "_Above", top_face: bool) -> _Candidate | None:
    """The cap as its side elevation (outline in the (along-cap, z) plane) swept across its width.

    Returns None when the points do not give an elevation outline."""
    centre, ax0, _, _ = plan.frame
    sub = pts[stable_sample(pts, 20000)]
    rel_s = sub[:, :2] - centre
    th = _thinnest_direction(rel_s, float(np.arctan2(ax0[1], ax0[0])))
    ax = np.array([np.cos(th), np.sin(th)])
    nrm = np.array([ax[1], -ax[0]])
    rel = pts[:, :2] - centre
    u = rel @ ax
    w = rel @ nrm
    z = pts[:, 2]
    w0 = _face_position(w, "low")
    w1 = _face_position(w, "high")
    width = w1 - w0
    if width <= 0.05:
        return None
    umin, umax = float(np.percentile(u, 0.5)), float(np.percentile(u, 99.5))
    length = umax - umin
    su, sz = _sweep(above.deck, ax, nrm, rel_s, pts, centre, w0, width, length)
    up = u - su * (w - w0)
    zp = z - sz * (w - w0)
    # the ends in the sheared coordinate: with a skew, the unsheared extremes are the acute
    # corners, and a top line closed out to them would grow a spur past the obtuse ones
    umin, umax = float(np.percentile(up, 0.5)), float(np.percentile(up, 99.5))
    env = _envelope(up, zp, length)
    if env is None:
        return None
    frame = _ElevationFrame(centre, ax, nrm, w0, su, sz)
    coef, top_source, gap = _hidden_top(env, above, frame, (umin, umax), (w0, w1), top_face)
    t_mid = coef[0] + coef[1] * 0.5 * (umin + umax)
    margin = max(0.03, 0.08 * width)
    inner = (w > w0 + margin) & (w < w1 - margin)       # soffit, ends, chamfers (and top if seen)
    fill, stretch = _soffit_fill(up, zp, inner, (umin, umax))
    poly = _cut_under_soffit(_elevation_hull(up, zp, inner, coef, (umin, umax), top_face, max_edge,
                                             f"pier cap {cluster.name} elevation", fill), stretch)
    if poly is not None:
        lo, hi = _supported_ends(up, zp)
        poly = poly.intersection(shapely.box(lo, poly.bounds[1] - 1.0, hi, poly.bounds[3] + 1.0))
        if not top_face:
            poly = _square_upper_ends(poly, coef)
        poly = _under_top_line(poly, coef, t_mid)
    if poly is None:
        return None
    ring = np.asarray(poly.exterior.coords)[:-1]
    zref = float(np.floor(ring[:, 1].min() * 100) / 100)
    prof_pts = ring - np.array([0.0, zref])
    profile = Profile("polygon", points=prof_pts, name=f"{cluster.name} elevation")
    origin2 = centre + w0 * nrm
    d = np.array([su, sz, 1.0])
    norm = float(np.linalg.norm(d))
    solid = Extrusion(profile=profile, origin=np.array([origin2[0], origin2[1], zref]),
                      x_axis=np.array([ax[0], ax[1], 0.0]), z_axis=np.array([nrm[0], nrm[1], 0.0]),
                      depth=width * norm, direction=d / norm)
    zs = np.array([ring[:, 1].min(), ring[:, 1].max()])
    return _Candidate(solid=solid, plan_area=float(np.ptp(ring[:, 0]) * width),
                      profile_area=float(profile.area), length=float(np.ptp(ring[:, 0])), width=width,
                      bottom=float(zs[0] + min(0.0, sz * width)),
                      top=float(zs[1] + max(0.0, sz * width)),
                      top_slope=float(coef[1]), grade=sz, skew=su, top_source=top_source, bearing_gap=gap,
                      rectangular=bool(profile.area >= 0.995 * shapely.oriented_envelope(poly).area
                                       and abs(coef[1]) < 0.003 and abs(sz) < 0.003))


def _sweep(deck: np.ndarray | None, ax: np.ndarray, nrm: np.ndarray, rel_s: np.ndarray, pts: np.ndarray,
           centre: np.ndarray, w0: float, width: float, length: float) -> tuple[float, float]:
    """The sweep across the cap: the ends' shear du/dw and the soffit's grade dz/dw.

    A cap's ends commonly run with the girders and its soffit with the deck's grade: with the
    deck's direction ``deck`` (3D), each is taken from it unless the points contradict it (the
    sheared ends lengthen by more than END_RANGE_TOL over the points' own shear, the soffit
    plane's median residual grows by more than SOFFIT_TOL); sparse or hidden end faces and
    soffits do not contradict it, where the points' own estimate is noise.  ``rel_s``: a
    subsample of the plan points less ``centre`` (for the shear), ``pts``: all points (N, 3)."""
    us, ws = rel_s @ ax, rel_s @ nrm
    su = _end_shear(us, ws, w0, width)
    rel = pts[:, :2] - centre
    u, w, z = rel @ ax, rel @ nrm, pts[:, 2]
    pick = _soffit_picks(u, w, z, length, w0, width)
    sz, res = _bottom_grade(u, w, z, pick, width)
    t = 0.0 if deck is None else float(deck[0] * nrm[0] + deck[1] * nrm[1])
    if abs(t) < 0.3:                      # no deck, or one running along the cap
        return su, sz
    su_d, sz_d = float((deck[0] * ax[0] + deck[1] * ax[1]) / t), float(deck[2] / t)
    spans = [np.ptp(np.percentile(us - c * (ws - w0), [0.5, 99.5])) for c in (su, su_d)]
    k = _agreement(spans[1] - spans[0], END_RANGE_TOL)
    su = k * su_d + (1.0 - k) * su
    fixed = None if pick is None else _soffit_plane(u[pick], w[pick], z[pick], grade=sz_d)
    k = 1.0 if fixed is None else _agreement(fixed[2] - res, SOFFIT_TOL + SOFFIT_REL * res)
    return su, k * sz_d + (1.0 - k) * sz


def _agreement(excess: float, tol: float) -> float:
    """How far the deck's sweep is taken over the points' own (1: fully, 0: not at all) when it
    fits them ``excess`` worse than theirs: fully within ``tol``, not beyond twice that, linearly
    between - a continuous choice, so that a point more or less near the threshold does not
    flip the sweep (a cap moved 34 mm under a 1 % drop)."""
    if not np.isfinite(excess):
        return 1.0 if excess < 0 else 0.0
    return float(np.clip(2.0 - excess / max(tol, 1e-12), 0.0, 1.0))


def _thinnest_direction(rel: np.ndarray, th0: float) -> float:
    """The cap's long axis (radians): the direction across which the plan points ``rel`` (N, 2)
    are thinnest (the side faces are planes), searched around ``th0`` (the plan outline's axis)."""
    th = th0
    for span, n_steps in ((np.radians(4.0), 81), (np.radians(0.1), 21)):
        cand = th + np.linspace(-span, span, n_steps)
        wv = np.vstack([np.sin(cand), -np.cos(cand)]).T @ rel.T       # (candidate, point)
        lo, hi = _row_percentiles(wv, (1.0, 99.0))
        th = plateau_argmin(cand, hi - lo, PLATEAU_TOL)
    return th


def _end_shear(us: np.ndarray, ws: np.ndarray, w0: float, width: float) -> float:
    """The skew of the ends: the shear du/dw that makes them thinnest (the end faces are planes),
    0 when it is not a real skew.  ``us``, ``ws``: along / across coordinates (m) of the points.

    With one end face scanned, the sheared length is flat beyond the true shear (both extremes
    are then the ends of one side face): among the shears of (nearly) the least length, the one
    that gathers the most points into the end bands (where the scanned end face collapses onto
    its plane) is taken."""
    su, best = 0.0, np.inf
    for span, n_steps in ((0.7, 57), (0.025, 21)):
        cand = su + np.linspace(-span, span, n_steps)
        uv = us[None, :] - cand[:, None] * (ws[None, :] - w0)            # (candidate, point)
        lo, hi = _row_percentiles(uv, (0.5, 99.5))
        near = (hi - lo) <= np.min(hi - lo) + END_RANGE_TOL
        band = ((uv < lo[:, None] + END_BAND) | (uv > hi[:, None] - END_BAND)).sum(axis=1)
        su = plateau_argmin(cand[near], -band[near].astype(np.float64),
                            END_COUNT_TOL * float(band[near].max()))
        best = float(np.min(hi - lo))
    lo, hi = np.percentile(us, [0.5, 99.5])
    # a real skew shortens the sheared ends by |su| * width; sparse or partly hidden ends give
    # a spurious small shear
    if abs(su) * width < 0.01 or (hi - lo) - best < 0.5 * abs(su) * width:
        su = 0.0
    return su


def _envelope(up: np.ndarray, zp: np.ndarray, length: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The upper envelope of the elevation points: per bin along the cap (about length / 40) with
    at least 5 points, its middle, its highest point and the height from its second highest point
    to its highest (the local sampling gap at the edge); None with fewer than 4 such bins."""
    bin_w = max(0.1, length / 40)
    ib = np.floor((up - up.min()) / bin_w).astype(np.int64)
    order = np.lexsort((-zp, ib))
    sb, sz_sorted = ib[order], zp[order]
    starts = np.flatnonzero(np.r_[True, sb[1:] != sb[:-1]])
    counts = np.diff(np.r_[starts, len(sb)])
    ok = counts >= 5
    # the highest point of a bin: a lower rank sits centimetres under the edge where the faces
    # are sparsely sampled near the top, and the strays above are left out by the line fit
    env_z = sz_sorted[starts][ok]
    env_u = up.min() + (sb[starts][ok] + 0.5) * bin_w
    if len(env_u) < 4:
        return None
    return env_u, env_z, env_z - sz_sorted[starts[ok] + 1]


def _supported_ends(up: np.ndarray, zp: np.ndarray) -> tuple[float, float]:
    """The least and greatest along-cap positions of the elevation points (up, zp) that have at
    least 2 neighbours within 5 median neighbour spacings: a few stray points beyond an end
    (mixed pixels behind its edge, a mislabelled neighbour) would otherwise stretch the hull."""
    from scipy.spatial import cKDTree
    xy = np.column_stack([up, zp])
    # one k=3 query: the nearest neighbour's distance sets the radius, and a point has 2
    # neighbours within it when its second neighbour is (as a ball count of 3, ~10x faster)
    d = cKDTree(xy).query(xy, k=3)[0]
    r = 5.0 * max(float(np.median(d[:, 1])), 1e-3)
    ok = d[:, 2] <= r
    if ok.sum() < 2:
        return float(up.min()), float(up.max())
    return float(up[ok].min()) - 0.005, float(up[ok].max()) + 0.005


def _flat_stretch(up: np.ndarray, zp: np.ndarray, u_range: tuple[float, float]):
    """The flat soffit's stretch in the elevation (up, zp): the lower envelope's bins (middles
    ``eu``, lowest points ``ez``), its line (c0, c1: -z = c0 + c1 u), the bin half-width, the
    first and last bins of the stretch through the middle where the envelope keeps within
    SOFFIT_REACH of the line (ends, chamfers, drops and hammerhead tapers rise away from it) and
    the line's sampling gap (:func:`_edge_gap`); None without one."""
    length = u_range[1] - u_range[0]
    env = _envelope(up, -zp, length)
    if env is None:
        return None
    eu, ez = env[0], -env[1]                                  # per-bin lowest points
    mid = 0.5 * (u_range[0] + u_range[1])
    central = np.abs(eu - mid) < 0.25 * length
    if central.sum() < 4:
        return None
    c = _line_fit(eu[central], -ez[central], keep_below=0.03)  # the lower envelope's line
    on = ez + (c[0] + c[1] * eu) < SOFFIT_REACH
    gap = _edge_gap(env, c)
    k = int(np.argmin(np.abs(eu - mid)))
    if not on[k]:
        return None
    # the stretch runs on over notches of up to SOFFIT_GAP bins (a sparsely sampled lower edge
    # of the side faces), not into an end's chamfer or drop, which rises for good
    lo = hi = k
    while lo > 0 and on[max(0, lo - SOFFIT_GAP):lo].any():
        lo -= 1
    while hi < len(eu) - 1 and on[hi + 1:hi + 1 + SOFFIT_GAP].any():
        hi += 1
    return eu, ez, c, 0.5 * max(0.1, length / 40), lo, hi, gap


def _soffit_fill(up: np.ndarray, zp: np.ndarray, inner: np.ndarray, u_range: tuple[float, float]
                 ) -> tuple[np.ndarray | None, tuple[float, float, float, float] | None]:
    """Samples (N, 2) of the cap's flat soffit in the elevation (up, zp) where the soffit itself
    was not scanned (fewer than 3 ``inner`` points near it in an envelope bin), along its flat
    stretch (:func:`_flat_stretch`; None without any), and that stretch (u0, u1) with its line
    (z = a0 + a1 u) for :func:`_cut_under_soffit` (None without one).

    Without soffit points its edge is only the sparse lower edge of the side faces, into whose
    gaps the concave hull cuts notches centimetres deep."""
    flat = _flat_stretch(up, zp, u_range)
    if flat is None:
        return None, None
    eu, ez, c, half, lo, hi, gap = flat
    near = inner & (np.abs(zp + (c[0] + c[1] * up) - 0.01) < 0.02)
    # the bins' lowest points lie under a scanned soffit by the noise (and a few strays): the
    # fill is at the median of the soffit's own points over the line where they were scanned;
    # over the sparse lower edges of the side faces of an unscanned one, they lie above it by
    # the sampling gap
    lift = float(np.median(zp[near] + (c[0] + c[1] * up[near]))) if near.sum() >= 20 else -gap
    line = lambda uu: lift - (c[0] + c[1] * uu)                # noqa: E731
    seen = np.histogram(up[near], bins=np.r_[eu - half, eu[-1] + half])[0] if len(eu) > 1 else np.zeros(1)
    parts = []
    for i in range(lo, hi + 1):
        if seen[i] < 3:
            uu = np.linspace(max(eu[i] - half, u_range[0]), min(eu[i] + half, u_range[1]), 6)
            parts.append(np.column_stack([uu, line(uu)]))
    stretch = (float(eu[lo] - half), float(eu[hi] + half), lift - float(c[0]), -float(c[1]))
    return (np.vstack(parts) if parts else None), stretch


def _cut_under_soffit(poly, stretch: tuple[float, float, float, float] | None):
    """The outline less what lies under the flat soffit's line (z = a0 + a1 u over [u0, u1]):
    a few stray points under a soffit (mixed pixels, mislabelled points) would otherwise hang
    a shallow V of hull edges under it."""
    if stretch is None or poly is None:
        return poly
    u0, u1, a0, a1 = stretch
    y0 = poly.bounds[1] - 1.0
    below = shapely.Polygon([(u0, a0 + a1 * u0), (u1, a0 + a1 * u1), (u1, y0), (u0, y0)])
    return shapely.make_valid(poly.difference(below))


def _elevation_hull(up: np.ndarray, zp: np.ndarray, inner: np.ndarray, coef: np.ndarray,
                    u_range: tuple[float, float], top_face: bool, max_edge: float | None, what: str,
                    fill: np.ndarray | None = None):
    """The outline (shapely polygon) of the elevation points (up, zp), or None; ``fill``
    (samples of the soffit line, :func:`_soffit_fill`) closes a sparsely scanned soffit."""
    umin, umax = u_range
    length = umax - umin
    closed = np.column_stack([up, zp])
    if fill is not None:
        closed = np.vstack([closed, fill])
    if not top_face:
        # the hidden top closed by samples of the top line: the hull of the open band (soffit
        # and ends) would otherwise collapse into it until its length is of the cap's order,
        # where the result jumps with every small change of the points
        uu = np.linspace(umin, umax, max(3, int(np.ceil(length / 0.02))))
        closed = np.vstack([closed, np.column_stack([uu, coef[0] + coef[1] * uu])])
    try:
        full = fit_hull(closed, max_edge=max_edge, what=what)
        poly = full.polygon
        if inner.sum() >= 100 and _outside_fraction(poly, up[inner], zp[inner], 0.01) > 0.002:
            # without a scanned top face the inner points form an open band (soffit, ends), whose
            # hull only stops collapsing into the band at a length of the order of the cap's
            # (a dozen tries from the default): start at half the cap's length
            start = max_edge if top_face else max(max_edge or 0.0, 0.5 * length)
            try:
                ring = fit_hull(np.column_stack([up[inner], zp[inner]]), max_edge=start, what=what)
                poly = poly.union(ring.polygon)
            except FitError:
                pass
    except FitError:
        return None
    return poly


def _square_upper_ends(poly, coef: np.ndarray):
    """The outline with its upper end corners filled out to the end faces' planes: over each
    end's last END_REACH the outline is filled from the lowest point of its end (the top of a
    drop or chamfer, or the soffit) up to the top line.  Under a hidden top the end faces thin
    out towards it, and the hull tapers the corners there (centimetres, and differently with
    every small change of the points)."""
    poly = shapely.make_valid(poly)
    if poly.is_empty:
        return poly
    x0, y0, x1, y1 = poly.bounds
    reach = min(END_REACH, 0.1 * (x1 - x0))
    big = y1 + 1.0 + abs(coef[1]) * (x1 - x0)
    for a, b in ((x0, x0 + 0.02), (x1 - 0.02, x1)):
        strip = poly.intersection(shapely.box(a, y0 - 1.0, b, big))
        if strip.is_empty:
            continue
        z_lo = strip.bounds[1]
        u0, u1 = (x0, x0 + reach) if a == x0 else (x1 - reach, x1)
        poly = poly.union(shapely.box(u0, z_lo, u1, big))
    return poly


def _under_top_line(poly, coef: np.ndarray, t_mid: float):
    """The outline cut at the top line (filled up to it where the outline is near it), simplified
    and oriented counter-clockwise; None when it is not one valid polygon of some depth."""
    poly = shapely.make_valid(poly)
    x0, y0, x1, y1 = poly.bounds
    depth = t_mid - y0
    if depth <= 0.05:
        return None
    big = 10.0 * (y1 - y0 + 1.0)
    lo_u, hi_u = x0 - 1.0, x1 + 1.0
    tline = lambda uu: coef[0] + coef[1] * uu                    # noqa: E731
    under = shapely.Polygon([(lo_u, tline(lo_u)), (hi_u, tline(hi_u)),
                             (hi_u, tline(hi_u) - big), (lo_u, tline(lo_u) - big)])
    # the band under the top line, as long as the outline is near the top
    near = poly.intersection(shapely.Polygon([(lo_u, tline(lo_u)), (hi_u, tline(hi_u)),
                                              (hi_u, tline(hi_u) - 0.25 * depth),
                                              (lo_u, tline(lo_u) - 0.25 * depth)]))
    if not near.is_empty:
        a0, _, a1, _ = near.bounds
        band = shapely.Polygon([(a0, tline(a0) + 0.01), (a1, tline(a1) + 0.01),
                                (a1, tline(a1) - 0.25 * depth), (a0, tline(a0) - 0.25 * depth)])
        poly = poly.union(band)
    poly = shapely.make_valid(poly.intersection(under))
    parts = [g for g in getattr(poly, "geoms", [poly]) if g.geom_type == "Polygon" and g.area > 0]
    if not parts:
        return None
    poly = max(parts, key=lambda g: g.area)
    poly = shapely.Polygon(poly.exterior).simplify(0.005, preserve_topology=True)
    if poly.is_empty or poly.geom_type != "Polygon" or not poly.is_valid:
        return None
    return shapely.geometry.polygon.orient(poly, 1.0)


def _score(solid: Extrusion, pts: np.ndarray, n: int = 3000) -> float:
    """Mean distance of (a subsample of ~``n``) points to the solid's surface (m, clipped at 1 m)."""
    V, F = extrusion_mesh(solid)
    return float(np.mean(point_to_mesh_distance(pts[stable_sample(pts, n)], V, F, max_distance=1.0)))


def _prism_score(polygon: shapely.Polygon, bottom: float, top: float, pts: np.ndarray,
                 n: int = 6000) -> float:
    """Mean distance of (a subsample of ~``n``) points to the surface of the vertical prism
    ``polygon`` x [bottom, top] (m, clipped at 1 m): exact, without a mesh.

    Inside the prism a point's distance is the least of its plan distance to the outline and its
    heights above the bottom / below the top; outside, the hypotenuse of its plan distance to the
    polygon (0 when over it) and its height beyond the range (0 when within)."""
    p = pts[stable_sample(pts, n)]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    over = shapely.contains_xy(polygon, x, y)
    d_edge = shapely.distance(polygon.exterior, shapely.points(x, y))
    dz_in = np.minimum(z - bottom, top - z)
    within = dz_in >= 0
    d = np.where(over & within, np.minimum(d_edge, dz_in),
                 np.hypot(np.where(over, 0.0, d_edge), np.where(within, 0.0, -dz_in)))
    return float(np.mean(np.minimum(d, 1.0)))


def fit_piercap(cluster: Cluster, *, max_edge: float | None = None, ceiling: float | None = None,
                soffit: Callable[[np.ndarray], np.ndarray] | None = None,
                girders: np.ndarray | None = None, deck_direction: np.ndarray | None = None) -> Element:
    """Fit a pier cap cluster as one extrusion (kind "piercap").

    Two candidates are built:

    * **plan** (the paper, 3.4.2): the concave hull of the plan projection extruded vertically from
      the bottom to the top face;
    * **elevation**: the concave hull of the points projected onto the cap's long vertical plane
      (along-cap axis, z), swept horizontally across the cap's width (with the soffit's grade
      across the width and the plan's skew), so that chamfered or dropped ends, a sloped top and a
      sloped soffit (an upstand diaphragm under a cross-fall) are represented.

    The plan extrusion is kept when the elevation is a rectangle with level top and soffit;
    otherwise the candidate whose surface lies closer to the points (mean point distance) wins.
    ``max_edge`` is the concave hull's maximum boundary edge length in metres (``None`` = adaptive,
    a few cm on dense scans; see :mod:`.hull`).  When the top face was not scanned the top is where
    the side faces end (:func:`side_top`, or in elevation mode a line through the upper envelope
    of the points), and the deck soffit is the top only where no girder sits on the cap:

    * ``girders`` (points of the girder clusters near the cap, (N, 3), from twin()): girders
      whose points lie over the cap's footprint, above its own points, bear on it; its top is
      then where its side faces end, at least MIN_BEARING under their bottoms (the gap is recorded);
    * otherwise the cap may be an integral crosshead: in elevation mode its top is the deck
      ``soffit`` (a function of plan points, from twin()) when its side faces reach it; in plan
      mode, or without ``soffit``, ``ceiling`` (the soffit's low level over the cap) replaces the
      top when it lies within 0.15 m above; girders framing into the cap (reaching down beside
      it) make the soffit its top (a diaphragm cast with the deck).

    ``deck_direction`` (the deck's 3D direction at the cap, from twin()): the elevation's sweep
    (the ends' shear, the soffit's grade) follows it unless the points contradict it.

    Pset_PierCapProperties: ExtrusionMode ("plan" | "elevation"), Area (plan area, m2),
    ProfileArea (the extruded profile's area, m2), Volume (m3), Height (m, top - bottom),
    BottomElevation, TopElevation (m, local frame, extremes), Length and Width (m, along and across
    the cap), TopSlope (dz per m along the cap), SweepGrade (dz per m across), PointCount,
    OutlineSource, TopSource, BottomFaceScanned, TopFaceScanned, HullLength, PlanScore and
    ElevationScore (mean point-to-surface distances, m; NaN when not computed), GirdersOnCap,
    BearingGap (m, the least height from the top to the girders on it; NaN without).
    Raises FitError for too few or degenerate points.
    """
    where = cluster.where
    pts = cluster.points
    seat = _seat(girders, pts)
    above = _Above(ceiling=ceiling, soffit=soffit, seat=seat, framed=seat is None and _framed(girders, pts),
                   deck=None if deck_direction is None else np.asarray(deck_direction, dtype=np.float64))
    bottom, bottom_face, top, top_face, top_source, gap = _levels(cluster, above)
    try:
        hull, source = _outline(pts, bottom, top, max_edge, f"pier cap {cluster.name}")
    except FitError as exc:
        raise FitError(f"pier cap {cluster.name}: {exc.message}", where=where, hint=exc.hint) from None
    plan = _plan_candidate(cluster, hull, bottom, top)
    plan.top_source, plan.bearing_gap = top_source, gap
    elev = None
    if len(pts) >= 200:
        elev = _elevation_candidate(cluster, pts, plan, max_edge, above, top_face)
    plan_score = elev_score = float("nan")
    chosen, mode = plan, "plan"
    if elev is not None and not elev.rectangular:
        plan_score = _prism_score(hull.polygon, bottom, top, pts)
        elev_score = _score(elev.solid, pts)
        if elev_score < _elevation_odds(elev, top_face) * plan_score:
            chosen, mode = elev, "elevation"
    solid = chosen.solid
    flags = list(hull.flags)
    if not top_face:
        flags.append("piercap_top_not_scanned")
    pset = {
        "ExtrusionMode": mode,
        "Area": float(chosen.plan_area), "ProfileArea": float(chosen.profile_area),
        "Volume": float(abs(chosen.profile_area) * float(np.dot(solid.sweep, solid.z_axis))),
        "Height": float(chosen.top - chosen.bottom), "PointCount": int(len(pts)),
        "BottomElevation": float(chosen.bottom), "TopElevation": float(chosen.top),
        "Length": float(chosen.length), "Width": float(chosen.width),
        "TopSlope": float(chosen.top_slope), "SweepGrade": float(chosen.grade),
        "OutlineSource": source if mode == "plan" else "elevation_hull",
        "TopSource": chosen.top_source, "BottomFaceScanned": bool(bottom_face),
        "TopFaceScanned": bool(top_face), "HullLength": float(hull.length),
        "PlanScore": plan_score, "ElevationScore": elev_score,
        "GirdersOnCap": above.seat is not None, "BearingGap": float(chosen.bearing_gap),
    }
    return Element(kind="piercap", name=cluster.name, cluster=cluster.name, solids=[solid],
                   psets={KINDS["piercap"].element_pset: pset}, flags=flags)


def _elevation_odds(elev: _Candidate, top_face: bool) -> float:
    """How much worse (a factor on the plan candidate's point score) the elevation candidate's
    may be and still be kept.  Both fit the side faces' points alike, so the scores, which only
    measure the points' distances, cannot see a hidden top: a plan prism's level top over a top
    line that rises more than LEVEL_TOP_RISE over the cap (a cap under a cross-fall) stands its
    side faces above where they were scanned at the low end, which no point contradicts.  There
    the elevation is kept unless its outline is grossly worse (SLOPED_TOP_ODDS); otherwise it must
    be clearly better (LEVEL_TOP_ODDS), and between one and two LEVEL_TOP_RISE the factor moves
    linearly from one to the other (a continuous threshold, not a switch on the rise)."""
    if top_face:
        return LEVEL_TOP_ODDS
    k = float(np.clip(abs(elev.top_slope) * elev.length / LEVEL_TOP_RISE - 1.0, 0.0, 1.0))
    return LEVEL_TOP_ODDS + k * (SLOPED_TOP_ODDS - LEVEL_TOP_ODDS)


def _levels(cluster: Cluster, above: _Above) -> tuple[float, bool, float, bool, str, float]:
    """The checked cap's bottom level, whether its bottom face was scanned, its top level,
    whether its top face was scanned, where the top comes from and the bearing gap under the
    girders on it (m, local frame; NaN without girders)."""
    where, pts = cluster.where, cluster.points
    if len(pts) < 10:
        raise FitError(f"pier cap {cluster.name}: only {len(pts)} points, too few to fit",
                       where=where, hint="check the cluster")
    if not np.all(np.isfinite(pts)):
        raise FitError(f"pier cap {cluster.name}: the points contain NaN or infinite coordinates",
                       where=where)
    bottom, bottom_face = face_level(pts[:, 2], "bottom")
    top, top_face = face_level(pts[:, 2], "top")
    top_source, gap = "top_face" if top_face else "percentile", float("nan")
    if not top_face:
        edge = side_top(pts[:, 2])
        if edge > bottom:
            top, top_source = edge, "side_faces"
        ceiling = above.ceiling
        if above.seat is not None:
            # on bearings: the soffit is no bound, the girders' bottoms are
            gap = _seat_floor(above.seat) - top
            if gap < MIN_BEARING:
                top, top_source, gap = top - (MIN_BEARING - gap), "girder_seat", MIN_BEARING
        elif ceiling is not None and np.isfinite(ceiling) and (
                top - 0.05 <= ceiling <= top + 0.15 or (above.framed and ceiling > top)):
            top, top_source = float(ceiling), "deck_soffit"
    height = top - bottom
    if height <= 0.01:
        raise FitError(f"pier cap {cluster.name}: the points have no height ({height:.3f} m)",
                       where=where, hint="a pier cap needs points on its sides")
    return bottom, bottom_face, top, top_face, top_source, gap

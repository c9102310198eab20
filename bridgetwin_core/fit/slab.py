"""Deck slab: J straight slices along the fitted horizontal and vertical alignment (paper 3.4.1).

1. Horizontal alignment: the direction of the deck's side edges in its plan outline (the
   principal direction of the XY projection runs along a skewed deck's diagonal), then a
   2nd-degree polynomial v = a u^2 + b u + c fitted by least squares on a random ``sample_fraction``
   of the points in that (u, v) frame (the paper's Eq. 1-3), refined on the two side edges where
   no end face truncates them (outer envelopes; the curvature kept only where significant).
2. Every point is projected onto the parabola (vectorised Newton steps on the foot point): its
   *station* s (arc length) and its signed *offset* w (left of the direction of travel).
3. Vertical alignment: the deck's height profile z(s), a cubic in station fitted robustly to the
   highest point of station x offset cells with a quadratic crossfall term, as their *upper
   envelope* (cells a soffit's depth below the fit, where the top was not scanned, are dropped):
   the datum must be parallel to the deck, or the end slices' sections smear.
4. J slices cut along the *normals* of the alignment (equal station intervals) or, when both deck
   ends are skewed alike (end faces as lines s = s0 + w tan(skew), robust fits per offset bin),
   parallel to the skewed ends.  Each slice's cross-section is the concave hull (:mod:`.hull`)
   of (offset, height above the profile) of its points - along the cut line and corrected for the
   grade on a skewed cut - so neither the curvature nor the grade smears the section.
5. Each slice becomes one straight extrusion along the chord of the alignment between its cut
   stations: the placement frame has z = horizontal chord direction, x = horizontal left normal,
   y = up; the sweep is *oblique* (direction (0, grade, 1)) so the solid follows the vertical
   alignment and consecutive slices meet on the alignment at the cut planes (no staircase).  On a
   skewed deck x runs along the cut line and the sweep is also oblique in plan
   (direction (sin skew, grade, cos skew)): the end slices end on the skewed end faces.  The
   profile is shifted by half the chord's mid-ordinate (horizontal and vertical) so the straight
   solid straddles the curved deck.
6. A section scanned from one side only (a deck seen from beside on one side: one cantilever's
   soffit and edge are in the shadow) is completed by the deck's symmetry about the middle of its
   width (:func:`mirror_complete_section`): in offset columns where only one surface was scanned,
   the mirror image of the other side (sheared by the top's crossfall) is added before the hull;
   such slices carry flag ``slab_slice_mirrored:<k>`` and ``MirroredWidth`` (m).  A completed
   section whose area is still off the median by more than -20 % / +25 % (a top hidden too, stray
   points mirrored into spikes: typically the end slices) borrows a neighbour's section (7.).
7. Slices with too few points (or a section much smaller than the others: an occluded slice)
   borrow the nearest good slice's profile and are flagged, never dropped.
8. Where a slice's top was not scanned (beyond the deck scanner's grazing reach) it is completed
   from the deck's fitted top surface (:func:`complete_top`, ``TopCompletedWidth`` per slice).
9. Before the hulls, points of a slice that hang far below its neighbours' soffit (another
   component's surface labelled slab where it meets the deck: dense, so the stray filter keeps
   them) are clipped (:func:`clip_soffit_spikes`, flag ``slab_slice_clipped:<k>``).

Per-slice properties (the paper's Pset_SlabSliceProperties) are in ``Element.slice_properties``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from ..clusters import Cluster
from ..errors import FitError
from ..geometry.axes import principal_axes
from ..kinds import KINDS
from ..model import Element, Extrusion, Profile
from ..params import TWIN_DEFAULTS
from ..progress import ProgressCallback, report
from .hull import DEFAULT_GRID, Hull, fit_hull, grid_reduce
from .stable import stable_sample

__all__ = ["fit_slab", "SlabAlignment", "fit_slab_with_alignment", "DeckHints", "deck_hints", "data_slices", "SliceChoice", "mirror_complete_section", "complete_top",
           "clip_soffit_spikes"]

UP = np.array([0.0, 0.0, 1.0])
#: Minimum points of a slice for its own section.
MIN_SLICE_POINTS = 30


@dataclass
class SlabAlignment:
    """The fitted deck alignment: parabola v = a u^2 + b u + c in a PCA frame plus z(s).

    ``origin``/``axis`` define the (u, v) frame in the local XY plane (v = left of ``axis``);
    ``profile`` holds the polynomial coefficients of z(s) (numpy.polyval order) in the normalised
    station t = (s - s_mid) / s_half.
    """

    origin: np.ndarray              # (2,)
    axis: np.ndarray                # (2,) unit, +u
    coeffs: np.ndarray              # (a, b, c)
    x_range: tuple[float, float]    # u range of the station table
    table_x: np.ndarray
    table_s: np.ndarray
    s_start: float
    s_end: float
    profile: np.ndarray             # z(s) polynomial in normalised station
    s_mid: float
    s_half: float
    #: the top surface's height above z(s) at offset w (m): a polynomial in w (numpy.polyval
    #: order), 0 at w = 0 (the crossfall or superelevation of the upper-envelope fit)
    top: np.ndarray = field(default_factory=lambda: np.zeros(1))
    #: which evidence decided the direction of travel (:class:`DeckDirection`), and how
    direction_source: str = ""
    direction_reason: str = ""

    @property
    def normal(self) -> np.ndarray:
        return np.array([-self.axis[1], self.axis[0]])

    # --- horizontal -----------------------------------------------------------------------
    def _f(self, x):
        a, b, c = self.coeffs
        return (a * x + b) * x + c

    def _fp(self, x):
        a, b, _ = self.coeffs
        return 2.0 * a * x + b

    def to_uv(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # per column (no (N, 2) copy and matrix product: a fifth of a deck's station time)
        xy = np.asarray(xy, dtype=np.float64)
        x, y = xy[..., 0] - self.origin[0], xy[..., 1] - self.origin[1]
        ax, ay = float(self.axis[0]), float(self.axis[1])
        return x * ax + y * ay, y * ax - x * ay

    def foot(self, u: np.ndarray, v: np.ndarray, iterations: int = 6) -> np.ndarray:
        """The parameter x of the foot point on the parabola of each (u, v) (Newton steps; on a
        straight alignment the foot in closed form, which the first step is)."""
        a, b, c = (float(t) for t in self.coeffs)
        if a == 0.0:
            return (np.asarray(u, dtype=np.float64) + b * (np.asarray(v, dtype=np.float64) - c)) \
                / (1.0 + b * b)
        x = np.array(u, dtype=np.float64, copy=True)
        for _ in range(iterations):
            f = self._f(x)
            fp = self._fp(x)
            r = f - v
            g = (x - u) + r * fp
            gp = 1.0 + fp * fp + r * 2.0 * a
            gp = np.where(gp > 0.1, gp, 1.0 + fp * fp)   # stay a descent step far from the curve
            step = g / gp
            x -= step
            if float(np.max(np.abs(step), initial=0.0)) < 1e-9:
                break
        return x

    def station_offset(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Station s (arc length, m) and signed left offset w (m) of plan points (N, 2)."""
        u, v = self.to_uv(xy)
        x = self.foot(u, v)
        fp = self._fp(x)
        norm = np.sqrt(1.0 + fp * fp)
        w = (-(u - x) * fp + (v - self._f(x))) / norm
        s = np.interp(x, self.table_x, self.table_s, left=np.nan, right=np.nan)
        lo = x < self.table_x[0]
        hi = x > self.table_x[-1]
        if np.any(lo | hi):   # linear extrapolation outside the table
            s = np.where(lo, self.table_s[0] - (self.table_x[0] - x) * norm, s)
            s = np.where(hi, self.table_s[-1] + (x - self.table_x[-1]) * norm, s)
        return s, w

    def x_at(self, s) -> np.ndarray:
        return np.interp(s, self.table_s, self.table_x)

    def point_xy(self, s) -> np.ndarray:
        """Plan position (N, 2) of the alignment at stations ``s``."""
        x = self.x_at(np.atleast_1d(s))
        return self.origin + x[:, None] * self.axis + self._f(x)[:, None] * self.normal

    def tangent_xy(self, s) -> np.ndarray:
        x = self.x_at(np.atleast_1d(s))
        t = self.axis[None, :] + self._fp(x)[:, None] * self.normal[None, :]
        return t / np.linalg.norm(t, axis=1, keepdims=True)

    def curvature(self, s) -> np.ndarray:
        """Signed plan curvature (1/m), positive turning left."""
        x = self.x_at(np.atleast_1d(s))
        fp = self._fp(x)
        return 2.0 * self.coeffs[0] / (1.0 + fp * fp) ** 1.5

    # --- vertical ---------------------------------------------------------------------------
    def z(self, s) -> np.ndarray:
        return np.polyval(self.profile, (np.asarray(s, dtype=np.float64) - self.s_mid) / self.s_half)

    def grade(self, s) -> np.ndarray:
        d = np.polyder(self.profile)
        return np.polyval(d, (np.asarray(s, dtype=np.float64) - self.s_mid) / self.s_half) / self.s_half

    def z_curvature(self, s) -> np.ndarray:
        d = np.polyder(self.profile, 2)
        return np.polyval(d, (np.asarray(s, dtype=np.float64) - self.s_mid) / self.s_half) / self.s_half ** 2


def _pca_axis(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pa = principal_axes(xy)
    return pa.centre, pa.major


#: The plan outline of the deck for its side edges' direction: grid cell and hull edge length (m),
#: the half window (degrees) of the edge-direction histogram, and how far (degrees) from the
#: principal axis the side edges may run.
OUTLINE_CELL = 0.1
OUTLINE_EDGE = 1.0
SIDE_WINDOW_DEG = 5.0
SIDE_REACH_DEG = 35.0
#: The other outline direction (the ends, or the sides of a deck wider than long) is looked for
#: within this many degrees of the perpendicular to the first, with at least this share of the
#: outline's length.
OTHER_REACH_DEG = 55.0
OTHER_SUPPORT = 0.1


@dataclass(frozen=True)
class DeckHints:
    """What the other components say about a deck's direction: the plan directions (K, 2) of
    the girders under it (``along``: a girder runs along the deck) and of its pier caps
    (``across``: a cap runs along its support line, across the deck)."""

    along: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    across: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    #: the plan centres (K, 2) of the caps of ``across``
    across_at: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class DeckDirection:
    """The deck's plan centre and direction of travel, and which evidence decided it:
    ``source`` "girders", "cross-section", "pier caps" or "outline"; ``reason`` in words."""

    centre: np.ndarray
    axis: np.ndarray
    source: str
    reason: str


def _turned(v: np.ndarray, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _axial_deg(v: np.ndarray) -> np.ndarray:
    """Direction(s) (..., 2) as axial angles in [0, 180) degrees (a line runs both ways)."""
    v = np.asarray(v, dtype=np.float64)
    return np.degrees(np.arctan2(v[..., 1], v[..., 0])) % 180.0


def _axial_diff(a, b) -> np.ndarray:
    """|a - b| of axial angles (degrees), in [0, 90]."""
    return np.abs((np.asarray(a) - b + 90.0) % 180.0 - 90.0)


def _outline_peak(ang: np.ndarray, length: np.ndarray, ref: float, reach: float,
                  min_share: float) -> float | None:
    """The turn (degrees) from the axial direction ``ref`` to the length-weighted mean direction
    of the outline edges (axial angles ``ang``, lengths ``length``) within SIDE_WINDOW_DEG of the
    strongest direction within ``reach`` of ``ref``; None when that direction holds no more than
    ``min_share`` of the outline's length."""
    dev = (ang - ref + 90.0) % 180.0 - 90.0
    grid = np.arange(-reach, reach + 0.25, 0.5)
    support = np.array([length[np.abs(dev - g) <= SIDE_WINDOW_DEG].sum() for g in grid])
    if support.max() <= min_share * length.sum():
        return None
    peak = float(grid[int(np.argmax(support))])
    near = np.abs(dev - peak) <= SIDE_WINDOW_DEG
    return float(np.average(dev[near], weights=length[near]))


def _outline_directions(xy: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The plan centre and the candidate directions of travel of a deck from its plan points
    (N, 2): first its sides, then (if the outline has one) the other straight direction.

    The principal axis of a skewed deck runs towards the long diagonal of its parallelogram (19
    degrees off on a short 38 degree skewed slab), and no later refinement recovers that: the
    slices are then cut across the wrong direction.  The deck's sides are the straightest and
    longest edges of its plan outline, parallel to the alignment: the first candidate is the
    length-weighted mean direction of the outline edges within SIDE_WINDOW_DEG of the
    strongest direction that lies within SIDE_REACH_DEG of the principal axis (the principal
    axis itself when the outline has no such direction).  A deck wider than long has its *ends*
    there: the second candidate is the strongest outline direction within OTHER_REACH_DEG of
    the perpendicular (:func:`_choose_direction` decides between them)."""
    centre, major = _pca_axis(xy)
    try:
        ring = fit_hull(xy, max_edge=OUTLINE_EDGE, grid=OUTLINE_CELL, debias=False,
                        simplify=0.5 * OUTLINE_CELL, what="slab plan outline").ring
    except FitError:
        return centre, [major]
    e = np.roll(ring, -1, axis=0) - ring
    length = np.hypot(e[:, 0], e[:, 1])
    ang = _axial_deg(e)
    ref = float(_axial_deg(major))
    turn = _outline_peak(ang, length, ref, SIDE_REACH_DEG, 0.25)
    first = major if turn is None else _turned(major, turn)
    other = _outline_peak(ang, length, (float(_axial_deg(first)) + 90.0) % 180.0, OTHER_REACH_DEG,
                          OTHER_SUPPORT)
    if other is None:
        return centre, [first]
    second = _turned(np.array([-first[1], first[0]]), other)
    return centre, [first, second]


#: Cross-section evidence (:func:`_section_scatter`): plan cells (m) whose points span more than
#: SECTION_MIN_DEPTH (m: top and soffit both scanned) give the deck's depth there; offset bins
#: (m) of at least SECTION_BIN_CELLS cells; the depth must vary by SECTION_MIN_SPREAD (m, mean
#: absolute deviation) to tell anything, and the chosen direction leaves at most SECTION_RATIO of
#: the other's scatter.  Every point counts (a cell's extremes do not depend on the order).
SECTION_CELL = 0.3
SECTION_BIN = 0.25
SECTION_BIN_CELLS = 5
SECTION_MIN_DEPTH = 0.1
SECTION_MIN_SPREAD = 0.02
SECTION_RATIO = 0.5
#: Girders or caps decide when their mean direction is within HINT_NEAR_DEG of one candidate and
#: more than HINT_FAR_DEG from the other, and they agree (mean resultant of the doubled angles
#: at least HINT_AGREEMENT).
HINT_NEAR_DEG = 15.0
HINT_FAR_DEG = 25.0
HINT_AGREEMENT = 0.9


def _depth_cells(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plan centres (K, 2) and depths (K,: highest minus lowest point) of the SECTION_CELL plan
    cells (world-anchored) that hold at least 5 points spanning both the top and the soffit."""
    ij = np.floor(points[:, :2] / SECTION_CELL).astype(np.int64)
    lo = ij.min(axis=0)
    rel = ij - lo
    ny = int(rel[:, 1].max()) + 1
    key = rel[:, 0] * ny + rel[:, 1]
    size = int(key.max()) + 1
    if size > 8 * len(key) + 1_000_000:        # a sparse plan box: one sort of the keys
        key = np.unique(key, return_inverse=True)[1]
        cells = np.unique(rel[:, 0] * ny + rel[:, 1])
        size = len(cells)
    else:
        cells = np.arange(size)
    # per cell its count and extremes (unbuffered ufunc.at: no sort of every point)
    count = np.bincount(key, minlength=size)
    z_hi = np.full(size, -np.inf)
    z_lo = np.full(size, np.inf)
    np.maximum.at(z_hi, key, points[:, 2])
    np.minimum.at(z_lo, key, points[:, 2])
    ok = (count >= 5) & (z_hi - z_lo > SECTION_MIN_DEPTH)
    c = cells[ok]
    centre = (np.column_stack([c // ny, c % ny]) + lo + 0.5) * SECTION_CELL
    return centre, (z_hi - z_lo)[ok]


def _section_scatter(xy: np.ndarray, depth: np.ndarray, direction: np.ndarray) -> float:
    """How far the deck's depth strays from one cross-section were the deck to run along
    ``direction``: the mean absolute difference of every cell's depth from the median depth
    of its SECTION_BIN offset bin (bins of at least SECTION_BIN_CELLS cells).  Along the deck the
    depth (the wings, the chamfers, the core) stays the same; across it, it does not.  (The mean:
    the core is most of the cells and has one depth either way, so a median tells nothing.)"""
    v = xy @ np.array([-direction[1], direction[0]])
    b = np.floor((v - v.min()) / SECTION_BIN).astype(np.int64)
    order = np.lexsort((depth, b))
    bs, d = b[order], depth[order]
    first = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]])
    count = np.diff(np.r_[first, len(bs)])
    resid = np.abs(d - np.repeat(d[first + count // 2], count))
    big = np.repeat(count >= SECTION_BIN_CELLS, count)
    return float(np.mean(resid[big])) if big.any() else float("inf")


def _hint_pick(cands: list[np.ndarray], dirs: np.ndarray) -> tuple[int, float] | None:
    """The candidate the directions ``dirs`` (K, 2) run along (index, degrees off), or None when
    they do not agree or do not single one out (HINT_*)."""
    if len(dirs) == 0:
        return None
    th = np.radians(2.0 * _axial_deg(dirs))
    c, s = float(np.mean(np.cos(th))), float(np.mean(np.sin(th)))
    if np.hypot(c, s) < HINT_AGREEMENT:
        return None
    mean = float(np.degrees(np.arctan2(s, c)) / 2.0) % 180.0
    off = [float(_axial_diff(_axial_deg(d), mean)) for d in cands]
    i = int(np.argmin(off))
    if off[i] <= HINT_NEAR_DEG and off[1 - i] > HINT_FAR_DEG:
        return i, off[i]
    return None


def _choose_direction(centre: np.ndarray, cands: list[np.ndarray], points: np.ndarray,
                      hints: DeckHints) -> DeckDirection:
    """The deck's direction among the outline's candidates (:func:`_outline_directions`), as an
    expert reads it: along the girders; else along the direction in which the cross-section
    stays the same (:func:`_section_scatter`); else across the pier caps; else the outline's
    sides nearest the principal axis (the long way of a deck longer than wide)."""
    if len(cands) == 1:
        return DeckDirection(centre, cands[0], "outline", "the plan outline's sides (no other "
                             "straight outline direction)")
    other = float(_axial_diff(_axial_deg(cands[0]), _axial_deg(cands[1])))
    pick = _hint_pick(cands, hints.along)
    if pick is not None:
        return DeckDirection(centre, cands[pick[0]], "girders", (
            f"{len(hints.along)} girders run within {pick[1]:.1f} deg of it (the outline's other "
            f"direction is {other:.0f} deg off)"))
    xy, depth = _depth_cells(points)
    if len(depth) >= 20:
        spread = float(np.mean(np.abs(depth - np.median(depth))))
        r = [_section_scatter(xy, depth, d) for d in cands]
        i = int(np.argmin(r))
        if spread >= SECTION_MIN_SPREAD and r[i] <= SECTION_RATIO * r[1 - i]:
            return DeckDirection(centre, cands[i], "cross-section", (
                f"the deck's depth keeps one cross-section along it (scatter {r[i] * 1e3:.0f} mm; "
                f"{r[1 - i] * 1e3:.0f} mm along the outline's other direction, {other:.0f} deg off)"))
    pick = _hint_pick(cands, hints.across)
    if pick is not None:
        return DeckDirection(centre, cands[1 - pick[0]], "pier caps", (
            f"{len(hints.across)} pier caps run across it (within {pick[1]:.1f} deg of the "
            f"outline's other direction, {other:.0f} deg off)"))
    return DeckDirection(centre, cands[0], "outline", (
        f"the plan outline's sides nearest its principal axis (no girders, pier caps or "
        f"cross-section tell; the outline's other direction is {other:.0f} deg off)"))


def deck_hints(slab: np.ndarray, girders: list[np.ndarray], caps: list[np.ndarray]) -> DeckHints:
    """The :class:`DeckHints` of a deck with points ``slab`` (N, 3) from the point sets of the
    girder and pier cap clusters: the plan principal axis of each that lies under the deck's plan
    box and is clearly elongated (girders 3:1, caps 1.5:1 in plan spread)."""
    lo, hi = slab[:, :2].min(axis=0) - 1.0, slab[:, :2].max(axis=0) + 1.0

    def axes(sets, ratio):
        out, at = [], []
        for p in sets:
            if len(p) < 20 or not np.all((p[:, :2].mean(axis=0) >= lo) & (p[:, :2].mean(axis=0) <= hi)):
                continue
            pa = principal_axes(p[:, :2])
            if pa.variances[0] >= ratio * ratio * max(pa.variances[1], 1e-12):
                out.append(pa.major)
                at.append(pa.centre)
        return (np.asarray(out, dtype=np.float64).reshape(-1, 2),
                np.asarray(at, dtype=np.float64).reshape(-1, 2))

    across, across_at = axes(caps, 1.5)
    return DeckHints(along=axes(girders, 3.0)[0], across=across, across_at=across_at)


#: The robust fits' weights: full up to max(3 sigma, floor), tapering linearly to none at
#: ROBUST_TAPER times that; ROBUST_STEPS reweighting steps.
ROBUST_TAPER = 2.0
ROBUST_STEPS = 6


def _robust_lstsq(A: np.ndarray, y: np.ndarray, iterations: int = ROBUST_STEPS, floor: float = 0.02):
    """A least-squares fit ``A @ coef ~ y`` that ignores outliers, with weights that change
    continuously with the residuals: full weight within max(3 sigma, ``floor``) of the fit
    (sigma: the residuals' MAD), none beyond ROBUST_TAPER times that, linear between.  A hard
    keep/drop cut-off let one dropped point flip others across it, which turned a deck's fitted
    heading by 0.09 degrees (16 mm at its ends) when 1 % of its points were left out."""
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    wt = np.ones(len(y))
    for _ in range(iterations):
        res = y - A @ coef
        on = res[wt > 0]
        sig = 1.4826 * float(np.median(np.abs(on - np.median(on))))
        cut = max(3.0 * sig, floor)
        wt = np.clip((ROBUST_TAPER * cut - np.abs(res)) / ((ROBUST_TAPER - 1.0) * cut), 0.0, 1.0)
        if np.count_nonzero(wt) < A.shape[1] + 1:
            break
        sw = np.sqrt(wt)
        new, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        done = bool(np.allclose(new, coef, rtol=0.0, atol=1e-12))
        coef = new
        if done:
            break
    return coef


#: Highest degree of the vertical profile polynomial z(s) (normalised station).
PROFILE_MAX_DEGREE = 8
#: Cells more than this below the fitted top surface (m) are taken for the soffit / hidden top.
ENVELOPE_TOLERANCE = 0.03


def _upper_envelope_fit(A: np.ndarray, y: np.ndarray, coef: np.ndarray,
                        iterations: int = 12) -> np.ndarray:
    """Refine a least-squares fit ``A @ coef ~ y`` into the *upper envelope* of ``y``.

    ``y`` is the highest point of every station x offset cell: the top surface where the top was
    scanned, but the soffit (a deck thickness lower) where it was not - typically near the deck
    ends, far from the deck scanner.  A symmetric robust fit then follows the top in the middle and
    the soffit at the ends: a datum that is not parallel to the deck, which smears every end
    slice's section.  Cells more than ``ENVELOPE_TOLERANCE`` below the fit are dropped and the fit
    repeated until the kept cells do not change: the fit ratchets up onto the top surface.
    """
    keep = None
    for _ in range(iterations):
        r = y - A @ coef
        new = r > -ENVELOPE_TOLERANCE
        if new.sum() < A.shape[1] + 1 or (keep is not None and np.array_equal(new, keep)):
            break
        keep = new
        coef, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
    if keep is not None and keep.sum() > A.shape[1] + 1:
        coef = _robust_lstsq(A[keep], y[keep], floor=ENVELOPE_TOLERANCE)
    return coef


def _fit_alignment(points: np.ndarray, sample: np.ndarray, where: str,
                   hints: DeckHints | None = None) -> SlabAlignment:
    xy = points[sample, :2]
    centre, cands = _outline_directions(xy)
    direction = _choose_direction(centre, cands, points, hints or DeckHints())
    origin, axis = direction.centre, direction.axis
    normal = np.array([-axis[1], axis[0]])
    rel = xy - origin
    u, v = rel @ axis, rel @ normal
    if np.ptp(u) <= 1e-6:
        raise FitError("slab: the points have no horizontal extent", where=where)
    # paper Eq. 1-3: least squares 2nd-degree polynomial (scaled for conditioning)
    scale = max(np.abs(u).max(), 1e-9)
    coef = np.polyfit(u / scale, v, 2)
    a, b, c = coef[0] / scale ** 2, coef[1] / scale, coef[2]
    all_u = (points[:, :2] - origin) @ axis
    u_range = (float(all_u.min()), float(all_u.max()))
    al = _alignment_from(origin, axis, np.array([a, b, c]), u_range)
    # The least-squares fit to the points is biased on a wide curved deck: near its ends the
    # (radial) end faces truncate the point band asymmetrically, with the largest leverage on the
    # quadratic term (R = 200 m came out as ~260 m).  Refine: fit the parabola to the deck's two
    # side edges, where no end face truncates them, a few times.
    # Every point: a bin's extreme offsets from a sample scatter by the sample's spacing (a first
    # step on the sample left the next one 0.3 m off instead of 10 mm).  The edge points are
    # scanned points (a bin's extremes), fixed in plan: the steps converge fast, and stop once
    # one moves the centreline by less than SIDE_CONVERGED.
    xy_all = points[:, :2]
    for step in range(SIDE_STEPS):
        s, w = al.station_offset(xy_all)
        sides = _side_edges(s, w)
        if sides is None:
            break
        rel = xy_all[sides[0]] - origin
        new = _alignment_from(origin, axis, _side_parabola(rel @ axis, rel @ normal, sides[1], scale),
                              u_range)
        moved = _centreline_move(al, new)
        al = new
        if step and moved < SIDE_CONVERGED:
            break
    al.direction_source, al.direction_reason = direction.source, direction.reason
    return al


#: The curvature of the side-edge fit is kept only when it is this many standard errors from 0
#: (:func:`_side_parabola`: fading in over one standard error either side).
CURVATURE_SIGNIFICANCE = 3.0
#: At most SIDE_STEPS side-edge refinements; they stop once one moves the centreline by less
#: than SIDE_CONVERGED (m) anywhere along the deck.
SIDE_STEPS = 4
SIDE_CONVERGED = 1e-4


def _centreline_move(a: SlabAlignment, b: SlabAlignment) -> float:
    """How far (m) the centreline of ``b`` lies from that of ``a`` (same frame) over the deck."""
    x = np.linspace(*a.x_range, 17)
    return float(np.max(np.abs(b._f(x) - a._f(x))))


def _side_parabola(cu: np.ndarray, cv: np.ndarray, side: np.ndarray, scale: float) -> np.ndarray:
    """The centreline v = a u^2 + b u + c (a, b, c) through deck side edge points (u, v) in the
    alignment frame (``side`` -0.5 right, +0.5 left): both sides share the curve's shape and
    centreline, the side term is the width.  The curvature is dropped (a straight deck) unless
    it is CURVATURE_SIGNIFICANCE standard errors from zero: occluded or sparse stretches of an
    edge (a parapet on it, a shadow) scatter it by decimetres, and a free quadratic term gave
    straight decks radii of 400 m.  When the two sides' own curvatures contradict each other
    (:func:`_edge_side`), the curve's shape comes from the cleaner side alone."""
    x = cu / scale
    A = np.column_stack([x * x, x, np.ones_like(x), side])
    use = _edge_side(x, cv, side)
    # one edge alone has no width term
    shape, cols = (slice(None), A) if use is None else (side == use, A[:, :3])
    coef, _, se = _fit_scatter(cols[shape], cv[shape])
    # kept in full from CURVATURE_SIGNIFICANCE + 1 standard errors, none below
    # CURVATURE_SIGNIFICANCE - 1, scaled in between: a keep-or-drop switch at one threshold
    # flipped between refinement steps (and when 1 % of the points went), 25 mm at a deck's end
    keep = float(np.clip((abs(coef[0]) / se - CURVATURE_SIGNIFICANCE + 1.0) / 2.0, 0.0, 1.0)) \
        if se > 0 else 1.0
    a = keep * coef[0]
    if use is None:
        if keep < 1.0:
            coef = np.concatenate([[a], _robust_lstsq(A[:, 1:], cv - a * x * x, floor=0.02)])
    else:
        # the cleaner side fixes the shape; both sides still give the centre and the width
        b = coef[1] if keep >= 1.0 else _robust_lstsq(A[shape][:, 1:3], cv[shape] - a * x[shape] ** 2,
                                                      floor=0.02)[0]
        rest = cv - a * x * x - b * x
        coef = np.concatenate([[a, b], _robust_lstsq(A[:, 2:], rest, floor=0.02)])
    return np.array([coef[0] / scale ** 2, coef[1] / scale, coef[2]])


def _fit_scatter(A: np.ndarray, y: np.ndarray, sig_floor: float = 0.0) -> tuple[np.ndarray, float, float]:
    """The robust fit ``A @ coef ~ y`` (:func:`_robust_lstsq`), its residuals' scatter (MAD
    sigma, m) and the standard error of ``coef[0]`` from that scatter (at least ``sig_floor``;
    inf when ``A`` is singular)."""
    coef = _robust_lstsq(A, y, floor=0.02)
    r = y - A @ coef
    sig = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    try:
        se = max(sig, sig_floor) * float(np.sqrt(np.linalg.inv(A.T @ A)[0, 0]))
    except np.linalg.LinAlgError:
        se = np.inf
    return coef, sig, se


#: The share of the larger curvature by which a deck's two edges may differ (offset curves).
EDGE_CURVATURE_SPREAD = 0.5
#: An edge whose scatter about its own curve is this many times the other's is not trusted
#: for the deck's shape when the two disagree.
EDGE_SCATTER_RATIO = 3.0


def _edge_side(x: np.ndarray, v: np.ndarray, side: np.ndarray) -> float | None:
    """The side (-0.5 / +0.5) whose edge alone should set the deck's plan shape, or None to use
    both.  Each side is fitted alone; when their curvatures differ by more than
    CURVATURE_SIGNIFICANCE combined standard errors, one side is not the deck's edge over its
    length (the far side of a deck scanned from one side, where the 'edge' is wherever the scan
    gave out: a straight 21 m skewed deck read a 17 m radius), and the side whose scatter about
    its own curve is under 1 / EDGE_SCATTER_RATIO of the other's is kept."""
    fits = []
    for sd in (-0.5, 0.5):
        m = side == sd
        if np.count_nonzero(m) < 6:
            return None
        A = np.column_stack([x[m] ** 2, x[m], np.ones(np.count_nonzero(m))])
        c, sig, se = _fit_scatter(A, v[m], sig_floor=1e-3)
        if not np.isfinite(se):
            return None
        fits.append((c[0], se, sig, sd))
    (a0, se0, sig0, s0), (a1, se1, sig1, s1) = fits
    # a curved deck's two edges are offset curves: their curvatures differ by about width / R
    # (the preset 'curved': radii 231 and 241 m), so only a larger gap is a contradiction
    allowed = CURVATURE_SIGNIFICANCE * float(np.hypot(se0, se1)) + EDGE_CURVATURE_SPREAD * max(abs(a0), abs(a1))
    if abs(a0 - a1) <= allowed:
        return None
    # two edges alike in scatter that disagree say nothing about the curve (a barrel-shaped
    # outline: the joint fit finds no significant curvature); only a clearly cleaner edge wins
    clean, dirty = sorted(((sig0, s0), (sig1, s1)))
    if dirty[0] < EDGE_SCATTER_RATIO * max(clean[0], 0.002):
        return None
    return clean[1]


#: Station bins of the side-edge refinement (m), and the margin (m) kept from the end faces.
SIDE_BIN = 1.0
SIDE_END_MARGIN = 0.5
#: A side edge is a bin's SIDE_EXTREME-th most extreme offset, not a percentile: the fascia is a
#: thin face, often under 0.5 % of a bin's points near a scanner (the deck's top and soffit are
#: most of them), and a percentile then lies inside the deck by decimetres, more where the scan
#: is denser: a straight 15 m skewed slab read a 540 m radius.
SIDE_EXTREME = 5


def _side_edges(s: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The deck's side edges: per SIDE_BIN station bin the point of the right (lowest) and the
    left (highest) offset but SIDE_EXTREME points (0.5 % of a small bin's), kept where the bin
    lies inside both end faces at that offset (the end faces as fitted lines s = s0 + w
    tan(skew), SIDE_END_MARGIN inside).  A skewed or radial end face truncates the bins it
    crosses on one side only: their middle pulled the centreline (a 38 degree skewed slab got a
    radius of 400 m).  The edge is that point itself, not its offset at the bin's mean station:
    on an alignment turned by an angle from the edge, a bin's extreme lies at one of its ends,
    half a bin from its mean, and the refinement crept towards the edge by a fraction of the
    error per step (11 mm off after three).  Returns (index into ``s``, side +-0.5) of every
    kept edge point, or None when fewer than 6 are kept."""
    length = float(s.max() - s.min())
    n_bins = int(np.clip(length / SIDE_BIN, 5, 400))
    i = np.clip(((s - s.min()) / (length / n_bins)).astype(np.int64), 0, n_bins - 1)
    lines = _end_lines(s, w, envelope=False)
    count = np.bincount(i, minlength=n_bins)
    k = np.flatnonzero(count >= 10)
    if not len(k):
        return None
    kth = np.minimum(SIDE_EXTREME, (0.005 * (count[k] - 1)).astype(np.int64))
    edge = _kth_extremes(i, w, n_bins, k, kth)                                         # (K, 2)
    edge_w = w[edge]
    a = s.min() + k * length / n_bins
    b = a + length / n_bins
    if lines is None:
        inside = np.repeat(((k > 0) & (k < n_bins - 1))[:, None], 2, axis=1)
    else:
        (t0, s0, _), (t1, s1, _) = lines
        inside = ((a[:, None] > s0 + t0 * edge_w + SIDE_END_MARGIN)
                  & (b[:, None] < s1 + t1 * edge_w - SIDE_END_MARGIN))
    side = np.broadcast_to(np.array([-0.5, 0.5]), edge_w.shape).ravel()[inside.ravel()]
    if len(side) < 6 or len(np.unique(side)) < 2:
        return None
    return edge.ravel()[inside.ravel()], side


#: Offset cells per station bin of the extremes' preselection (:func:`_kth_extremes`).
EXTREME_CELLS = 256


def _kth_extremes(i: np.ndarray, w: np.ndarray, n_bins: int, k: np.ndarray, kth: np.ndarray
                  ) -> np.ndarray:
    """Per station bin ``k`` (of bins ``i`` (N,) in [0, n_bins)) the point (index, (K, 2)) of
    its ``kth``-lowest and ``kth``-highest offset ``w`` (kth 0: the extreme), as a sort of every
    point by bin and offset gives them.  Only the points that can be among a bin's SIDE_EXTREME + 1 lowest or
    highest are sorted: those in the bin's offset cells (EXTREME_CELLS over the width) up to
    the first cell that holds that many from either side.  A deck of 0.3 M points keeps a few
    thousand, and the sort of all of them was most of the side edges' time."""
    need = SIDE_EXTREME + 1
    w0 = float(w.min())
    span = float(np.ptp(w)) * (1.0 + 1e-9) + 1e-300
    cell = np.minimum((w - w0) / span * EXTREME_CELLS, EXTREME_CELLS - 1).astype(np.int64)
    hist = np.bincount(i * EXTREME_CELLS + cell, minlength=n_bins * EXTREME_CELLS
                       ).reshape(n_bins, EXTREME_CELLS)
    up = np.cumsum(hist, axis=1)
    down = np.cumsum(hist[:, ::-1], axis=1)[:, ::-1]
    # the last cell of the low side / first of the high side (every cell of a sparse bin)
    lo_cell = np.where(up[:, -1] >= need, np.argmax(up >= need, axis=1), EXTREME_CELLS - 1)
    hi_cell = np.where(down[:, 0] >= need,
                       EXTREME_CELLS - 1 - np.argmax(down[:, ::-1] >= need, axis=1), 0)
    pick = np.flatnonzero((cell <= lo_cell[i]) | (cell >= hi_cell[i]))
    ip, wp = i[pick], w[pick]
    # by bin, then offset: one sort of a single key (bin + offset's share of the width in [0, 1))
    order = np.argsort(ip + (wp - w0) / span)
    bounds = np.searchsorted(ip[order], np.arange(n_bins + 1))
    at = pick[order]
    return np.column_stack([at[bounds[k] + kth], at[bounds[k + 1] - 1 - kth]])


def _alignment_from(origin: np.ndarray, axis: np.ndarray, coeffs: np.ndarray,
                    u_range: tuple[float, float]) -> SlabAlignment:
    """The alignment with a station table over the u extent ``u_range`` (plus a margin)."""
    a, b, _ = coeffs
    lo, hi = u_range
    margin = 0.05 * (hi - lo) + 1.0
    tx = np.linspace(lo - margin, hi + margin, 4097)
    ds = np.sqrt(1.0 + (2 * a * tx + b) ** 2)
    ts = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(tx))])
    return SlabAlignment(origin=origin, axis=axis, coeffs=np.asarray(coeffs, dtype=np.float64),
                         x_range=(lo, hi), table_x=tx, table_s=ts, s_start=0.0, s_end=0.0,
                         profile=np.zeros(1), s_mid=0.0, s_half=1.0)


def _fit_profile(al: SlabAlignment, s: np.ndarray, w: np.ndarray, z: np.ndarray, n_slices: int) -> None:
    """Fit z(s) (cubic, robust) to the highest point of station x offset cells; sets al.profile."""
    length = al.s_end - al.s_start
    al.s_mid = 0.5 * (al.s_start + al.s_end)
    al.s_half = max(0.5 * length, 1e-6)
    n_sb = int(np.clip(round(length / 0.5), 1, max(4 * n_slices, 8)))
    ds = length / n_sb if length > 0 else 1.0
    i_s = np.clip(((s - al.s_start) / ds).astype(np.int64), 0, n_sb - 1)
    # NB the cells start at the sample's outermost offset, which a 1e-9 m move can swap (random-s2:
    # the profile 0.15 mm off); anchoring them at the alignment removed that, but the slice hulls
    # then amplified the changed profile elsewhere (see the commit that reverted it)
    w_lo = float(np.min(w))
    i_w = ((w - w_lo) / 0.5).astype(np.int64)
    key = i_s * (int(i_w.max()) + 1) + i_w
    order = np.lexsort((z, key))
    ks = key[order]
    last = np.flatnonzero(np.r_[ks[1:] != ks[:-1], True])
    top = order[last]            # index of the highest point per cell
    cs, cw, cz = s[top], w[top], z[top]
    n_bins = len(np.unique(i_s[top]))
    t = (cs - al.s_mid) / al.s_half
    w_sd = float(np.std(cw))
    cross = len(np.unique(i_w[top])) >= 3 and w_sd > 0
    wn = (cw - cw.mean()) / w_sd if cross else None

    def fit(deg):
        cols = [t ** k for k in range(deg, -1, -1)]
        if cross:
            cols += [wn, wn * wn]
        A = np.column_stack(cols)
        coef = _upper_envelope_fit(A, cz, _robust_lstsq(A, cz))
        r = cz - A @ coef
        kept = r > -ENVELOPE_TOLERANCE
        sig = float(np.sqrt(np.mean(r[kept] ** 2))) if kept.any() else np.inf
        return coef, sig

    # A cubic cannot follow a long deck's vertical curve (tangent - parabola - tangent: a 135 m
    # deck was off by +-5 cm, smearing the sections): raise the degree while the fit to the top
    # improves clearly (up to PROFILE_MAX_DEGREE, never more than the station bins allow).
    deg = int(min(3, max(0, n_bins - 1)))
    coef, sig = fit(deg)
    max_deg = int(min(PROFILE_MAX_DEGREE, max(0, n_bins // 4 - 1)))
    for d in range(deg + 1, max_deg + 1):
        c2, s2 = fit(d)
        if s2 < 0.8 * sig - 0.0005:
            deg, coef, sig = d, c2, s2
    al.profile = np.asarray(coef[:deg + 1], dtype=np.float64)
    if cross:  # put the crossfall's value at the centreline into the constant
        wn0 = (0.0 - cw.mean()) / w_sd
        al.profile[-1] += coef[deg + 1] * wn0 + coef[deg + 2] * wn0 * wn0
        c1, c2, mu = float(coef[deg + 1]), float(coef[deg + 2]), float(cw.mean())
        al.top = np.array([c2 / w_sd ** 2, c1 / w_sd - 2.0 * c2 * mu / w_sd ** 2, 0.0])


#: End skews below this (degrees) are taken as square ends.
MIN_SKEW_DEG = 1.0
#: The two ends' skews must agree within this (degrees) to cut the slices parallel to them.  Well
#: scanned skewed ends agree within 0.3 degrees; square ends whose corners were partly hidden
#: gave 2.3 and 5.2 (large, loaded from one classified cloud, which keeps a few more end points).
SKEW_AGREEMENT_DEG = 1.5
#: Ends that disagree but are both clearly skewed the same way (each at least SKEW_ALIKE_MIN_DEG,
#: the smaller at least SKEW_ALIKE_RATIO of the larger) are cut at their weighted mean skew: a far,
#: sparse end of a 38 degree skewed curved deck read 29 degrees, and square cuts then left 4 m
#: triangles at both ends (a 15 cm mean error), where the mean errs by 4.5 degrees at each.
SKEW_ALIKE_MIN_DEG = 5.0
SKEW_ALIKE_RATIO = 2.0 / 3.0


def _end_lines(s: np.ndarray, w: np.ndarray, envelope: bool = True
               ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """The deck's two end faces as lines s = s0 + w tan(skew) in (w, s): ((tan, s0, standard
    error of tan) of the start, the same of the end), or None when the deck is too narrow or too
    sparse to tell.

    Per 0.25 m offset bin the lowest and highest station (the two ends), a robust line through
    each (``envelope``: their outer envelope, :func:`_outer_envelope_fit`, for a well fitted
    alignment; a rough one's stations are too bent for it); the bins at the deck edges are left
    out."""
    lo_w, hi_w = np.percentile(w, [1.0, 99.0])
    width = hi_w - lo_w
    if width <= 0.5:
        return None
    keep = (w > lo_w + 0.05 * width) & (w < hi_w - 0.05 * width)
    ww, ss = w[keep], s[keep]
    b = np.floor((ww - lo_w) / 0.25).astype(np.int64)
    # per bin its lowest and highest station (unbuffered ufunc.at: no sort of every point)
    count = np.bincount(b)
    s_lo = np.full(len(count), np.inf)
    s_hi = np.full(len(count), -np.inf)
    np.minimum.at(s_lo, b, ss)
    np.maximum.at(s_hi, b, ss)
    big = count > 20
    if big.sum() < 4:
        return None
    wc = (np.flatnonzero(big) + 0.5) * 0.25 + lo_w
    s_lo, s_hi = s_lo[big], s_hi[big]
    A = np.column_stack([wc, np.ones_like(wc)])
    spread = float(np.sqrt(np.sum((wc - wc.mean()) ** 2)))
    out = []
    for ends, outward in ((s_lo, -1.0), (s_hi, 1.0)):
        coef = _robust_lstsq(A, ends, floor=0.1)
        r = ends - A @ coef
        # the scatter of the bins about the robust line: a sparsely scanned end's is decimetres
        se = 1.4826 * float(np.median(np.abs(r - np.median(r)))) / max(spread, 1e-9)
        if envelope:
            coef = _outer_envelope_fit(A, ends, outward)
        out.append((float(coef[0]), float(coef[1]), se))
    return out[0], out[1]


#: A deck edge point (an offset bin's end station, a station bin's extreme offset) this far (m)
#: inside the fitted edge is taken for a sparse or occluded edge (its outermost point is not on
#: the face) and left out of the fit.
EDGE_ENVELOPE_TOLERANCE = 0.05


def _outer_envelope_fit(A: np.ndarray, y: np.ndarray, outward) -> np.ndarray:
    """A least-squares fit ``A @ coef ~ y`` to the *outer* envelope of deck edge points ``y``
    (``outward``: +-1, scalar or per row, the sign of the direction out of the deck).  Where a
    deck edge is sparsely scanned (far from every scanner) or occluded, its outermost points lie
    inside the face, by more where the scan is sparser, which tilted a square end by 5 degrees
    and bent a straight deck's sides.  After a robust fit, points more than
    EDGE_ENVELOPE_TOLERANCE inside the fit are dropped and the fit repeated until the kept
    points do not change; points more than three times the robust spread outside the first fit
    (stray points) stay dropped."""
    coef = _robust_lstsq(A, y, floor=0.1)
    r = (y - A @ coef) * outward
    sig = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 0.1)
    face = r < 3.0 * sig
    keep = None
    for _ in range(12):
        r = (y - A @ coef) * outward
        new = face & (r > -EDGE_ENVELOPE_TOLERANCE)
        if new.sum() < A.shape[1] + 2 or (keep is not None and np.array_equal(new, keep)):
            break
        keep = new
        coef, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
    return coef


def _skews_alike(a: float, b: float) -> bool:
    """Whether two end skews (degrees) are both clearly skewed the same way (SKEW_ALIKE_*)."""
    small, large = sorted((abs(a), abs(b)))
    return a * b > 0 and small >= SKEW_ALIKE_MIN_DEG and small >= SKEW_ALIKE_RATIO * large


def _support_skews(al: SlabAlignment, hints: DeckHints | None) -> np.ndarray:
    """The skews (degrees, as the end skews: the turn from the alignment's left normal towards
    its direction of travel) of the pier caps of ``hints``, each against the alignment where
    it stands."""
    if hints is None or not len(hints.across) or len(hints.across_at) != len(hints.across):
        return np.zeros(0)
    st, _ = al.station_offset(hints.across_at)
    t = al.tangent_xy(st)
    dn = hints.across[:, 1] * t[:, 0] - hints.across[:, 0] * t[:, 1]     # along the left normal
    dt = np.einsum("ij,ij->i", hints.across, t)
    dt = np.where(dn < 0, -dt, dt)
    return np.degrees(np.arctan2(dt, np.abs(dn)))


#: When the two ends' skews disagree, the pier caps (all within SUPPORT_SPREAD_DEG of their
#: mean) decide for the end whose skew they share within SUPPORT_AGREEMENT_DEG.
SUPPORT_SPREAD_DEG = 3.0
SUPPORT_AGREEMENT_DEG = 3.0


def _end_skew(s: np.ndarray, w: np.ndarray, supports: np.ndarray = np.zeros(0)
              ) -> tuple[float, list[float]]:
    """tan of the deck ends' skew from their end lines (:func:`_end_lines`): (tan skew, [skew
    start, skew end] in degrees); tan skew is 0 for square ends or ends that disagree.

    The ends agree when their skews differ by at most SKEW_AGREEMENT_DEG or three standard
    errors of the difference (a long deck's ends are scanned from far: sparse, a 22 degree skew
    read as 19 and 22); the skew is then their mean weighted by the inverse variances.  Ends
    that disagree but are alike (:data:`SKEW_ALIKE_RATIO`) take that mean too.
    """
    lines = _end_lines(s, w)
    if lines is None:
        return 0.0, [0.0, 0.0]
    angles = [float(np.degrees(np.arctan(t))) for t, _, _ in lines]
    # standard errors in degrees (d atan / d tan = cos^2), at least a tenth of a degree
    se = [max(float(np.degrees(e)) / (1.0 + t * t), 0.1) for t, _, e in lines]
    if abs(angles[0] - angles[1]) > max(SKEW_AGREEMENT_DEG, 3.0 * float(np.hypot(*se))) \
            and not _skews_alike(*angles):
        # one end misread (sparse, far, occluded: a 13 degree skewed deck's far end read 2.2
        # and both ends were cut square, 1 m triangles short or over): the supports in between
        # are set out on the same skew as the ends they carry
        if len(supports) and np.ptp(supports) <= SUPPORT_SPREAD_DEG:
            ref = float(np.mean(supports))
            off = [abs(a - ref) for a in angles]
            i = int(np.argmin(off))
            if off[i] <= SUPPORT_AGREEMENT_DEG and abs(angles[i]) >= SKEW_ALIKE_MIN_DEG:
                return float(np.tan(np.radians(angles[i]))), angles
        return 0.0, angles
    wts = 1.0 / np.square(se)
    skew = float(np.sum(wts * np.asarray(angles)) / np.sum(wts))
    if abs(skew) < max(MIN_SKEW_DEG, 3.0 / float(np.sqrt(np.sum(wts)))):
        return 0.0, angles
    return float(np.tan(np.radians(skew))), angles


#: Offset columns of the one-side test (m).
MIRROR_COLUMN = 0.1
#: A column whose points span less than this height (m) shows one surface only (soffit unseen).
MIRROR_ONE_SURFACE = 0.06
#: Mirrored points are added only this far (m) below the column's scanned points.
MIRROR_TOLERANCE = 0.03


#: Section points this far below the soffit of the neighbouring slices are clipped: at least
#: CLIP_MIN (m) and CLIP_DEPTHS times the deck's depth, at most CLIP_SHARE of a slice's points.
CLIP_MIN = 0.25
CLIP_DEPTHS = 0.5
CLIP_SHARE = 0.2
#: Width (m) of the offset bins of the soffit envelope, and the slices on each side it comes from.
ENVELOPE_BIN = 0.25
ENVELOPE_REACH = 2


def clip_soffit_spikes(sections: list) -> np.ndarray:
    """Drop, in place, the section points of a slice that hang far below its neighbours' soffit.

    Points of other components labelled slab where they meet the deck (a pier cap, a girder's
    web) pass the stray filter, being dense, and pull one slice's section down into a spike.  The
    deck's soffit changes slowly from slice to slice, so each slice is compared with the lowest
    points, per :data:`ENVELOPE_BIN` of offset, of the :data:`ENVELOPE_REACH` slices on each side
    (their median, so that a neighbour with a spike of its own does not count): its points more
    than max(:data:`CLIP_MIN`, :data:`CLIP_DEPTHS` x the deck's depth) below it go, when they are
    at most :data:`CLIP_SHARE` of the slice.  ``sections``: (M, 2) (offset, height) arrays or None.
    Returns the number of points clipped per slice.
    """
    n = len(sections)
    clipped = np.zeros(n, dtype=np.int64)
    have = [k for k in range(n) if sections[k] is not None and len(sections[k])]
    if len(have) < 3:
        return clipped
    lo = min(float(sections[k][:, 0].min()) for k in have)
    hi = max(float(sections[k][:, 0].max()) for k in have)
    bins = max(1, int(np.ceil((hi - lo) / ENVELOPE_BIN)) + 1)
    env = np.full((n, bins), np.nan)
    which = [None] * n
    for k in have:
        which[k] = np.minimum(((sections[k][:, 0] - lo) / ENVELOPE_BIN).astype(np.int64), bins - 1)
        env[k] = np.inf
        np.minimum.at(env[k], which[k], sections[k][:, 1])
        env[k][np.isinf(env[k])] = np.nan
    depth = float(np.median([np.ptp(sections[k][:, 1]) for k in have]))
    tol = max(CLIP_MIN, CLIP_DEPTHS * depth)
    for k in have:
        near = [j for j in range(max(0, k - ENVELOPE_REACH), min(n, k + ENVELOPE_REACH + 1))
                if j != k and j in have]
        if len(near) < 2:
            continue
        stack = env[near]
        enough = np.sum(np.isfinite(stack), axis=0) >= 2
        floor = np.full(bins, -np.inf)
        floor[enough] = np.nanmedian(stack[:, enough], axis=0)
        low = sections[k][:, 1] < floor[which[k]] - tol
        if 0 < low.sum() <= CLIP_SHARE * len(low):
            sections[k] = sections[k][~low]
            clipped[k] = int(low.sum())
    return clipped


def mirror_complete_section(section: np.ndarray) -> tuple[np.ndarray, float]:
    """Complete a deck cross-section scanned from one side only by its symmetry.

    ``section`` (N, 2) holds (offset, height).  The symmetry axis is the middle of the section's
    offset extent (the top is scanned over the full width from the deck); the crossfall is the
    odd (linear) part of a robust line through the highest point of every ``MIRROR_COLUMN``
    column.  Every point is mirrored about the axis and sheared by twice the crossfall, so a
    one-way crossfall deck maps onto itself.  A mirrored point is kept only in a column where the
    scan shows a single surface (its points span less than ``MIRROR_ONE_SURFACE``, or the column
    is empty) and only where it lies ``MIRROR_TOLERANCE`` below the column's scanned points: a
    scanned face is never overridden, an asymmetric deck scanned on both sides is unchanged.
    Returns (the points plus the kept mirrored points, the offset width that was completed).
    """
    sec = np.asarray(section, dtype=np.float64)
    if len(sec) < 10:
        return sec, 0.0
    w, h = sec[:, 0], sec[:, 1]
    w_lo, w_hi = float(w.min()), float(w.max())
    if w_hi - w_lo < 4 * MIRROR_COLUMN:
        return sec, 0.0
    wc = 0.5 * (w_lo + w_hi)
    n_col = int(np.ceil((w_hi - w_lo) / MIRROR_COLUMN)) + 1
    col = np.clip(((w - w_lo) / MIRROR_COLUMN).astype(np.int64), 0, n_col - 1)
    lo = np.full(n_col, np.inf)
    hi = np.full(n_col, -np.inf)
    np.minimum.at(lo, col, h)
    np.maximum.at(hi, col, h)
    seen = np.isfinite(hi)
    if seen.sum() < 4:
        return sec, 0.0
    centres = w_lo + (np.flatnonzero(seen) + 0.5) * MIRROR_COLUMN - wc
    A = np.column_stack([centres, np.ones_like(centres)])
    slope = float(_robust_lstsq(A, hi[seen], floor=MIRROR_TOLERANCE)[0])
    one_side = ~seen | (hi - lo < MIRROR_ONE_SURFACE)
    if not one_side.any():
        return sec, 0.0
    u = w - wc
    mw = wc - u
    mh = h - 2.0 * slope * u
    mcol = np.clip(((mw - w_lo) / MIRROR_COLUMN).astype(np.int64), 0, n_col - 1)
    keep = one_side[mcol] & (mh < lo[mcol] - MIRROR_TOLERANCE)
    if not keep.any():
        return sec, 0.0
    width = float(np.unique(mcol[keep]).size * MIRROR_COLUMN)
    return np.vstack([sec, np.column_stack([mw[keep], mh[keep]])]), width


#: Offset columns (m) of the soffit bridging (:func:`bridge_soffit`), the widest run of columns
#: (m) bridged, and the points that make a column's soffit scanned.
BRIDGE_COLUMN = 0.05
BRIDGE_MAX_GAP = 10.0
BRIDGE_MIN_POINTS = 3


def bridge_soffit(section: np.ndarray) -> tuple[np.ndarray, float]:
    """A deck cross-section with its soffit bridged where it was not scanned.

    ``section`` (N, 2) holds (offset, height), after :func:`mirror_complete_section`.  Where a
    girder's top flange or a bearing shelf sits under the slab, or a wing's underside is seen
    only at grazing angles, a run of offset columns shows the top alone: the concave hull then
    cuts a notch there (up to the top, at times), and a different notch each time a few points
    go (random s0: notches 0.2 m deep at both deck edges came and went when 1 % of the points
    were dropped, moving the deck by 165 mm).  A deck's section is a slab between its top and
    its soffit (every vertical line meets it in one stretch), and the soffit runs on between
    what was seen of it: per ``BRIDGE_COLUMN`` column, the soffit is scanned where
    BRIDGE_MIN_POINTS points lie MIRROR_ONE_SURFACE below the column's highest point; in every
    run of at most BRIDGE_MAX_GAP of columns between two scanned ones, points are added every
    TOP_STEP on the straight line between those columns' lowest points, where they lie
    MIRROR_TOLERANCE below the column's own points; towards the deck's edges it is extended
    (:func:`_extend_soffit`).  A scanned column is never changed.  Returns (the points plus the
    added ones, the width bridged or extended in m)."""
    sec = np.asarray(section, dtype=np.float64)
    if len(sec) < 10:
        return sec, 0.0
    w, h = sec[:, 0], sec[:, 1]
    w_lo = float(w.min())
    n_col = int(np.ceil((float(w.max()) - w_lo) / BRIDGE_COLUMN)) + 1
    if n_col < 3:
        return sec, 0.0
    col = np.clip(((w - w_lo) / BRIDGE_COLUMN).astype(np.int64), 0, n_col - 1)
    lo = np.full(n_col, np.inf)
    hi = np.full(n_col, -np.inf)
    np.minimum.at(lo, col, h)
    np.maximum.at(hi, col, h)
    # a surface is BRIDGE_MIN_POINTS points: a lone stray point (a mixed pixel, a girder
    # flange's point) is none
    soffit_seen = np.bincount(col[h < hi[col] - MIRROR_ONE_SURFACE],
                              minlength=n_col) >= BRIDGE_MIN_POINTS
    _drop_implausible_edges(soffit_seen, lo, hi)
    bridged, width = _bridge_runs(soffit_seen, lo, -1.0, w_lo)
    extended, wd = _extend_soffit(soffit_seen, lo, hi, w_lo)
    add = np.concatenate([bridged, extended])
    return (np.vstack([sec, add]) if len(add) else sec), width + wd


#: A soffit column within EDGE_COLUMNS of the section's end is its fascia; it anchors the soffit
#: only when its depth is within EDGE_DEPTH_RANGE times the slab's depth beside it.
EDGE_COLUMNS = 3
EDGE_DEPTH_RANGE = (0.5, 1.5)


def _drop_implausible_edges(seen: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Unmark (in place) the outermost soffit columns of a section that are its fascia and
    reach implausibly deep.  A fascia's lowest point is the soffit's corner only when its depth
    is the slab's: mixed pixels trail off a scanned edge along the scanner's rays (random s25:
    a 0.2 m slab's fascia reached 0.38 m down, and mirrored to the far edge it pulled the
    bridged soffit 13 cm down over 1.7 m).  The soffit is then extended from the slab beside it
    (:func:`_extend_soffit`)."""
    filled = np.flatnonzero(np.isfinite(hi))
    anchors = np.flatnonzero(seen)
    if len(filled) == 0 or len(anchors) < 4:
        return
    fit_n = int(round(EXTEND_FIT / BRIDGE_COLUMN))
    for end, edge in ((anchors[0], filled[0]), (anchors[-1], filled[-1])):
        if abs(end - edge) > EDGE_COLUMNS:
            continue
        inner = anchors[(np.abs(anchors - end) > EDGE_COLUMNS) & (np.abs(anchors - end) <= fit_n)]
        if len(inner) < 3:
            continue
        depth = float(np.median(hi[inner] - lo[inner]))
        own = hi[end] - lo[end]
        if not EDGE_DEPTH_RANGE[0] * depth <= own <= EDGE_DEPTH_RANGE[1] * depth:
            near_edge = np.abs(anchors - end) <= EDGE_COLUMNS
            seen[anchors[near_edge]] = False


#: The soffit is extended towards a deck edge (:func:`_extend_soffit`) by at most EXTEND_MAX (m;
#: 3 m filled random s1319's wings, unseen from 3 m inside the edge, but moved its girders' soffit
#: bound enough to flip one girder's type),
#: from the line through its last EXTEND_FIT (m) of scanned columns, where the deck there is at
#: most EXTEND_MAX_DEPTH (m) deep (a slab or a wing, not a core).
EXTEND_MAX = 2.0
EXTEND_FIT = 1.0
EXTEND_MAX_DEPTH = 0.5


def _extend_soffit(seen: np.ndarray, lo: np.ndarray, hi: np.ndarray, w_lo: float
                   ) -> tuple[np.ndarray, float]:
    """Points (M, 2) continuing the soffit from its outermost scanned columns out under the
    top, towards each deck edge, and the width (m) they cover.

    Under a slab's edge the soffit is often unseen: the outer girder's top flange hides it from
    below, the parapet the top, and no scanner beside the deck saw the fascia (random s40: the
    soffit stopped 1.1 m before the edge, the top 0.35 m, and the hull cut the corner along a
    diagonal, 17 mm mean error all along the deck).  A slab or a wing runs on to its edge: in
    the columns beyond the outermost scanned soffit that show the top (up to EXTEND_MAX), the
    soffit is the straight line through its last EXTEND_FIT of scanned columns, kept between
    the depth there and half of it below the column's top; the hull's edge then stands at the
    farthest scanned point.  Not under a core (deeper than EXTEND_MAX_DEPTH), and a column whose
    soffit was scanned is never changed."""
    none = (np.zeros((0, 2)), 0.0)
    anchors = np.flatnonzero(seen)
    if len(anchors) < 3:
        return none
    n_col, fit_n, max_n = len(seen), int(round(EXTEND_FIT / BRIDGE_COLUMN)), int(round(EXTEND_MAX / BRIDGE_COLUMN))
    per = int(round(BRIDGE_COLUMN / TOP_STEP)) or 1
    out_w, out_h, cols_done = [], [], 0
    for end, step in ((anchors[0], -1), (anchors[-1], 1)):
        near = anchors[np.abs(anchors - end) <= fit_n]
        line = len(near) >= 3 and int(near.max() - near.min()) >= fit_n // 2
        if not line:
            # a soffit seen in narrow stripes only (between closely spaced girders, at grazing
            # angles): too few columns near the last one, or too narrow a stretch, for a line
            # (three columns of one 0.1 m stripe tilted it by their noise); the outermost
            # three, within EXTEND_MAX, give the depth, and the soffit runs on parallel to the
            # top (random s1319: its wings were cut on a diagonal from 3 m inside the edge)
            near = (anchors[:3] if step < 0 else anchors[-3:])
            if len(near) < 3 or np.abs(near - end).max() > max_n:
                continue
        depth = float(np.median(hi[near] - lo[near]))
        if depth > EXTEND_MAX_DEPTH:
            continue
        cw = w_lo + (near + 0.5) * BRIDGE_COLUMN
        slope, icpt = np.polyfit(cw, lo[near], 1) if line else (0.0, -np.inf)
        run = []
        for c in range(end + step, end + step * (max_n + 1), step):
            if not 0 <= c < n_col or not np.isfinite(hi[c]):
                break
            run.append(c)
        if not run:
            continue
        cols = np.repeat(np.asarray(run), per)
        add_w = w_lo + (cols + (np.tile(np.arange(per), len(run)) + 0.5) / per) * BRIDGE_COLUMN
        add_h = np.clip(slope * add_w + icpt, hi[cols] - depth, hi[cols] - 0.5 * depth)
        keep = add_h < lo[cols] - MIRROR_TOLERANCE
        out_w.append(add_w[keep])
        out_h.append(add_h[keep])
        cols_done += int(np.unique(cols[keep]).size)
    if not out_w:
        return none
    return np.column_stack([np.concatenate(out_w), np.concatenate(out_h)]), cols_done * BRIDGE_COLUMN


def _bridge_runs(seen: np.ndarray, extreme: np.ndarray, outward: float, w_lo: float
                 ) -> tuple[np.ndarray, float]:
    """The points (M, 2) bridging one surface (:func:`bridge_soffit`) across the runs of
    unseen columns between ``seen`` ones, from the seen columns' ``extreme`` heights (highest
    points for the top, ``outward`` +1; lowest for the soffit, -1), and the bridged width (m)."""
    none = (np.zeros((0, 2)), 0.0)
    anchors = np.flatnonzero(seen)
    if len(anchors) < 2:
        return none
    n_col = len(seen)
    right = np.searchsorted(anchors, np.arange(n_col), side="left")
    inside = (right > 0) & (right < len(anchors)) & ~seen
    a = anchors[np.clip(right - 1, 0, None)]
    b = anchors[np.clip(right, None, len(anchors) - 1)]
    inside &= (b - a - 1) * BRIDGE_COLUMN <= BRIDGE_MAX_GAP
    gap = np.flatnonzero(inside)
    if not len(gap):
        return none
    per = int(round(BRIDGE_COLUMN / TOP_STEP)) or 1
    cols = np.repeat(gap, per)
    add_w = w_lo + (cols + (np.tile(np.arange(per), len(gap)) + 0.5) / per) * BRIDGE_COLUMN
    ca, cb = a[cols], b[cols]
    wa, wb = w_lo + (ca + 0.5) * BRIDGE_COLUMN, w_lo + (cb + 0.5) * BRIDGE_COLUMN
    add_h = extreme[ca] + (extreme[cb] - extreme[ca]) * (add_w - wa) / (wb - wa)
    own = extreme[cols]
    keep = ~np.isfinite(own) | ((add_h - own) * outward > MIRROR_TOLERANCE)
    if not keep.any():
        return none
    return (np.column_stack([add_w[keep], add_h[keep]]),
            float(np.unique(cols[keep]).size * BRIDGE_COLUMN))


def _fmt(values) -> str:
    return ",".join(f"{float(x):.10g}" for x in np.ravel(values))


@dataclass
class _Cuts:
    """Where a deck's J slices are cut: ``edges`` (J + 1,) stations of the cuts (m) along the
    alignment, ``A`` (J + 1, 2) / ``Z`` (J + 1,) the alignment's plan point and height there,
    ``chords`` (J, 2) / ``chord_len`` (J,) / ``grades`` (J,) of the straight slices between them,
    and the skew of the cuts (``tan_skew`` 0 = square; ``end_skews`` the two ends' skews, degrees);
    ``bend`` (N,): per point, how far (m) the vertical profile between its cut line's station
    and its own departs from its slice's chord grade (0 on square cuts)."""

    edges: np.ndarray
    A: np.ndarray
    Z: np.ndarray
    chords: np.ndarray
    chord_len: np.ndarray
    grades: np.ndarray
    tan_skew: float
    end_skews: list[float]
    bend: np.ndarray | None = None

    @property
    def cos_skew(self) -> float:
        return 1.0 / np.sqrt(1.0 + self.tan_skew * self.tan_skew)

    @property
    def sin_skew(self) -> float:
        return self.tan_skew * self.cos_skew


def _check_slab(cluster: Cluster, slices, sample_fraction: float) -> None:
    where, n = cluster.where, len(cluster.points)
    if slices is None:                    # from the data: at least FEWEST_SLICES
        slices = FEWEST_SLICES
    elif not isinstance(slices, (int, np.integer)) or slices < 1:
        raise FitError(f"slab {cluster.name}: the number of slices must be a positive integer, "
                       f"got {slices!r}", where=where)
    if n < max(50, 3 * slices):
        raise FitError(f"slab {cluster.name}: only {n} points, too few for {slices} slices",
                       where=where, hint="use fewer slices or check the cluster")
    if not np.all(np.isfinite(cluster.points)):
        raise FitError(f"slab {cluster.name}: the points contain NaN or infinite coordinates",
                       where=where)
    if not 0 < sample_fraction <= 1:
        raise FitError(f"slab: sample_fraction must be in (0, 1], got {sample_fraction!r}")


#: The deck's slice count from its data (``slices=None``, :func:`data_slices`): a straight slice
#: stays within CHORD_TOLERANCE (m) of the curved deck (plan and vertical curvature; the solid is
#: shifted by half the chord's mid-ordinate, so a chord L on radius R strays by L^2 / (16 R)); no
#: slice is longer than MAX_SLICE_LENGTH (m; the section's changes along a span are followed from
#: section to section) nor shorter than MIN_SLICE_LENGTH; a deck has at least MIN_SLICES (the
#: paper's count) unless that leaves a slice fewer than SECTION_POINTS points for its section (a
#: sparse deck), and never fewer than FEWEST_SLICES (the neighbours a slice with an incomplete
#: section borrows from).
CHORD_TOLERANCE = 0.002
MAX_SLICE_LENGTH = 4.0
MIN_SLICE_LENGTH = 1.0
SECTION_POINTS = 5000
MIN_SLICES = 20
FEWEST_SLICES = 8
#: The counts a data-driven choice takes (about 19 % apart): a small change of the points (a 1 %
#: drop, a length or radius a hair different) almost never changes the count, and so the cuts.
SLICE_LADDER = np.unique(np.round(2.0 ** (np.arange(0, 48) / 4.0)).astype(np.int64))


@dataclass(frozen=True)
class SliceChoice:
    """The deck's slice count and why: ``source`` "user" (the ``slices`` given) or "data";
    ``reason``: which bound decided, with the deck's length (m), its smallest radius (m, plan or
    vertical; inf when straight), the slice length that radius allows (m) and its point count."""

    count: int
    source: str
    reason: str
    length: float
    radius: float
    chord_length: float
    points: int


def data_slices(length: float, curvature: float, points: int) -> SliceChoice:
    """The slice count of a deck ``length`` m long whose largest curvature (plan or vertical) is
    ``curvature`` (1/m) and which has ``points`` points (see CHORD_TOLERANCE and the bounds after it).

    The wanted slice length is the chord that keeps a straight slice within CHORD_TOLERANCE of the
    curve, within MIN_SLICE_LENGTH..MAX_SLICE_LENGTH; the count that needs, at least MIN_SLICES, is
    capped so that every slice keeps SECTION_POINTS points (a sparse deck's short slices give holed,
    flagged sections), at least FEWEST_SLICES; counts are taken onto SLICE_LADDER (the nearest for
    the length, down for the points)."""
    radius = 1.0 / curvature if curvature > 0 else float("inf")
    chord = float(np.sqrt(16.0 * radius * CHORD_TOLERANCE)) if np.isfinite(radius) else float("inf")
    target = float(np.clip(chord, MIN_SLICE_LENGTH, MAX_SLICE_LENGTH))
    want = _nearest_ladder(length / target)
    reason = (f"chord {CHORD_TOLERANCE * 1e3:.0f} mm on R {radius:.0f} m" if chord < MAX_SLICE_LENGTH
              else f"at most {MAX_SLICE_LENGTH:g} m slices")
    if want < MIN_SLICES:
        want, reason = MIN_SLICES, f"at least {MIN_SLICES} slices"
    cap = max(_ladder(points / SECTION_POINTS, up=False), FEWEST_SLICES)
    if cap < want:
        want, reason = cap, f"{SECTION_POINTS} points a slice"
    bend = f"radius {radius:.0f} m" if np.isfinite(radius) else "straight"     # not "radius inf m"
    text = (f"{want} slices of {length / want:.2f} m from the data ({reason}; deck {length:.1f} m, "
            f"{bend}, {points} points)")
    return SliceChoice(count=int(want), source="data", reason=text, length=float(length),
                       radius=float(radius), chord_length=chord, points=int(points))


def _nearest_ladder(x: float) -> int:
    """The SLICE_LADDER count nearest ``x`` (by ratio): the chord tolerance is met within about
    10 % of the slice length (20 % of the tolerance)."""
    up, down = _ladder(x, up=True), _ladder(x, up=False)
    return up if up * down < x * x else down


def _ladder(x: float, *, up: bool) -> int:
    """The SLICE_LADDER count at or above (``up``) or at or below ``x`` (at least 1)."""
    if up:
        i = int(np.searchsorted(SLICE_LADDER, x - 1e-9, side="left"))
        return int(SLICE_LADDER[min(i, len(SLICE_LADDER) - 1)])
    i = int(np.searchsorted(SLICE_LADDER, x + 1e-9, side="right")) - 1
    return int(SLICE_LADDER[max(i, 0)])


def _deck_curvature(al: SlabAlignment, vertical: bool) -> float:
    """The largest plan curvature (1/m) of the fitted alignment over the deck, and with
    ``vertical`` the largest of it and the vertical profile's (the 5th-95th percentile of the
    profile's, whose polynomial can whip at its ends)."""
    st = np.linspace(al.s_start, al.s_end, 65)
    k = float(np.max(np.abs(al.curvature(st))))
    if vertical:
        k = max(k, float(np.percentile(np.abs(al.z_curvature(st)), 95)))
    return k


def _slice_choice(slices: int | None, length: float, al: SlabAlignment, n: int, vertical: bool
                  ) -> SliceChoice:
    """The user's ``slices``, or the count from the data (:func:`data_slices`)."""
    if slices is not None:
        return SliceChoice(count=int(slices), source="user", reason=f"{slices} slices as given",
                           length=float(length), radius=float("nan"), chord_length=float("nan"),
                           points=int(n))
    return data_slices(length, _deck_curvature(al, vertical), n)


def _alignment_and_cuts(cluster: Cluster, sample: np.ndarray, slices: int | None,
                        hints: DeckHints | None = None
                        ) -> tuple[SlabAlignment, _Cuts, np.ndarray, np.ndarray, np.ndarray, SliceChoice]:
    """The fitted alignment, the slice cuts, per point (N,): its offset w (m), height h above
    the profile (m) and slice index j, and the slice count chosen (``slices`` None: from the
    data)."""
    pts = cluster.points
    al = _fit_alignment(pts, sample, cluster.where, hints)
    s, w = al.station_offset(pts[:, :2])
    al.s_start, al.s_end = float(s.min()), float(s.max())
    length = al.s_end - al.s_start
    if length <= 0.01:
        raise FitError(f"slab {cluster.name}: the deck has no length along its alignment",
                       where=cluster.where)
    # the plan's curvature only: the second derivative of the fitted vertical profile (a
    # polynomial up to degree 8) whips far beyond a real vertical curve's (random-s16: a 3.6 km
    # crest read as ~250 m, 23 slices instead of 20)
    choice = _slice_choice(slices, length, al, len(pts), vertical=False)
    slices = choice.count
    _fit_profile(al, s[sample], w[sample], pts[sample, 2], slices)
    h = pts[:, 2] - al.z(s)
    # Skewed ends: cut every slice parallel to them.  sigma is the station where the point's cut
    # line meets the alignment; the slices are equal intervals of sigma.
    tan_skew, end_skews = _end_skew(s, w, _support_skews(al, hints))
    sigma = s - w * tan_skew if tan_skew else s
    if tan_skew:
        al.s_start, al.s_end = float(sigma.min()), float(sigma.max())
        length = al.s_end - al.s_start
    edges = np.linspace(al.s_start, al.s_end, slices + 1)
    A = al.point_xy(edges)
    Z = al.z(edges)
    chords = np.diff(A, axis=0)
    chord_len = np.hypot(chords[:, 0], chords[:, 1])
    grades = np.diff(Z) / np.maximum(chord_len, 1e-12)
    j = np.clip(((sigma - al.s_start) / (length / slices)).astype(np.int64), 0, slices - 1)
    # On a skewed cut a point at offset w lies w tan(skew) along the alignment from where its cut
    # line meets it, and the solid carries it there on the chord's grade: on a vertical curve the
    # profile bends away from that line by (w tan)^2 / 2R, 2.5 cm at the edges of a 16 m wide 39
    # degree skewed deck on an 810 m crest (random s36: error stripes along every cut).
    bend = al.z(s) - al.z(sigma) - grades[j] * w * tan_skew if tan_skew else None
    if tan_skew:
        w = _skewed_offsets(al, A, chords / chord_len[:, None], pts[:, :2], sigma, j)
    cuts = _Cuts(edges=edges, A=A, Z=Z, chords=chords, chord_len=chord_len, grades=grades,
                 tan_skew=tan_skew, end_skews=end_skews, bend=bend)
    return al, cuts, w, h, j, choice


def _skewed_offsets(al: SlabAlignment, A: np.ndarray, t: np.ndarray, xy: np.ndarray,
                    sigma: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The offsets (N,) that place the plan points ``xy`` where they are on a skewed deck's
    straight slices: their distance left of their slice's chord (cut stations ``A``, unit chord
    directions ``t``), less that of their cut line's foot on the alignment (station ``sigma``).

    A point at offset w from a curved alignment lies w tan(skew) along it from its cut line's
    foot, where the alignment has turned away from the straight slice by (w tan)^2 / 2R: 9 cm
    at the edges of a 14.5 m wide 38 degree skewed deck on R 183 m (random s25), all along its
    edges.  On a straight deck these are the offsets themselves."""
    tj, aj = t[j], A[j]

    def left(p):
        d = p - aj
        return tj[:, 0] * d[:, 1] - tj[:, 1] * d[:, 0]

    return left(xy) - left(al.point_xy(sigma))


def _slice_sections(cuts: _Cuts, w: np.ndarray, h: np.ndarray, j: np.ndarray, slices: int,
                    top: np.ndarray) -> tuple[list, np.ndarray, list[str], np.ndarray]:
    """Each slice's section points (M, 2) (None when sparse), completed where its top was not
    scanned (:func:`complete_top`, the top surface ``top``: its height above the profile as a
    polynomial in w), the point count per slice, the notes ("sparse") and the completed top
    width per slice (m)."""
    order = np.argsort(j, kind="stable")
    bounds = np.searchsorted(j[order], np.arange(slices + 1))
    counts = np.diff(bounds)
    median_count = float(np.median(counts))
    notes: list[str] = [""] * slices
    sections: list = [None] * slices
    completed = np.zeros(slices)
    tan_skew, cos_skew = cuts.tan_skew, cuts.cos_skew
    for k in range(slices):
        idx = order[bounds[k]:bounds[k + 1]]
        if len(idx) < max(MIN_SLICE_POINTS, 0.05 * median_count):
            notes[k] = "sparse"
            continue
        wk, hk, completed[k] = complete_top(w[idx], h[idx], top)
        # section coordinates in the (skewed) cut plane: along the cut, and the height above
        # the profile at the cut (the solid follows the chord's grade from there)
        if tan_skew:
            hk = hk + cuts.grades[k] * wk * tan_skew + _bend_of(cuts.bend[idx], wk)
            sections[k] = np.column_stack([wk / cos_skew, hk])
        else:
            sections[k] = np.column_stack([wk, hk])
    return sections, counts, notes, completed


def _bend_of(bend: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The profile's bend (:class:`_Cuts`) of a slice's section points ``w`` (M,): the first
    ``len(bend)`` are its scanned points, with their own; the points completed after them take
    it at their offset from the scanned ones'."""
    n = len(bend)
    if len(w) == n:
        return bend
    order = np.argsort(w[:n])
    extra = np.interp(w[n:], w[:n][order], bend[order])
    return np.concatenate([bend, extra])


#: Offset columns (m) of the top completion, a column's top counts as unscanned when its highest
#: point is this far (m) below the fitted top surface, and the spacing (m) of the points added.
TOP_COLUMN = 0.1
TOP_MISSING = 0.1
TOP_STEP = 0.02
#: A column's top is also completed when fewer than TOP_MIN_POINTS of its points lie within
#: TOP_BAND (m) of the fitted top surface (seen too sparsely to outline it).
TOP_BAND = 0.03
TOP_MIN_POINTS = 3


def complete_top(w: np.ndarray, h: np.ndarray, top: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """A slice's (offset, height) points with the deck's top added where it was not scanned.

    Far from every deck scanner the top is seen at grazing angles beyond the scanner's reach
    while the soffit below is seen from under the deck: a 4 m stretch of a skewed slab's end
    sections had no top, and the hull ran down into the section.  The deck's top is known from
    the whole deck (the vertical profile is its upper envelope, with the crossfall ``top``, a
    polynomial in w): across the slice's offset extent, in every TOP_COLUMN column that is
    empty or whose highest point is more than TOP_MISSING below that top, points of the top are
    added every TOP_STEP; also where fewer than TOP_MIN_POINTS points lie within TOP_BAND of it
    (a top seen at grazing angles, 5-10 cm between points: the hull eroded V notches 8 cm deep
    through its gaps, others each time 1 % of the points were dropped).  A column showing its
    top densely is never changed.  Returns (w, h, the
    completed width in m)."""
    if len(w) < 10 or len(top) < 1:
        return w, h, 0.0
    w_lo, w_hi = float(w.min()), float(w.max())
    n_col = int(np.ceil((w_hi - w_lo) / TOP_COLUMN))
    if n_col < 2:
        return w, h, 0.0
    col = np.clip(((w - w_lo) / TOP_COLUMN).astype(np.int64), 0, n_col - 1)
    hi = np.full(n_col, -np.inf)
    np.maximum.at(hi, col, h)
    centres = w_lo + (np.arange(n_col) + 0.5) * TOP_COLUMN
    missing = hi < np.polyval(top, centres) - TOP_MISSING
    # a top seen only sparsely (grazing angles, far from the deck scanner) is no outline either:
    # the hull erodes through the gaps between its points into the section's empty interior
    near = np.abs(h - np.polyval(top, w)) <= TOP_BAND
    missing |= np.bincount(col[near], minlength=n_col) < TOP_MIN_POINTS
    if not missing.any():
        return w, h, 0.0
    per = int(round(TOP_COLUMN / TOP_STEP))
    cols = np.repeat(np.flatnonzero(missing), per)
    add_w = w_lo + (cols * per + np.tile(np.arange(per), int(missing.sum())) + 0.5) * TOP_STEP
    add_w = add_w[add_w <= w_hi]
    return (np.concatenate([w, add_w]), np.concatenate([h, np.polyval(top, add_w)]),
            float(missing.sum() * TOP_COLUMN))


def _slice_hulls(sections: list, notes: list[str], name: str, max_edge: float | None,
                 progress: ProgressCallback | None) -> tuple[list, np.ndarray]:
    """The hull of every slice's section, completed by symmetry where it was scanned from one
    side (None where sparse or degenerate, noted in ``notes``), and the mirrored width per slice."""
    slices = len(sections)
    hulls: list = [None] * slices
    mirrored = np.zeros(slices)
    for k in range(slices):
        if sections[k] is not None:
            sec, mirrored[k] = mirror_complete_section(sections[k])
            sec, _ = bridge_soffit(sec)
            # reduced here as fit_hull reduces sections above GRID_MIN_POINTS points: its point
            # spacing, and so its hull length, then do not switch when a slice's count crosses
            # that threshold (1503 points -> 5.5 cm, 1485 -> 2.5 cm and a hull collapsed into a
            # band: one slice 10 % small after 1 % of the points were dropped)
            sec = grid_reduce(sec, DEFAULT_GRID)
            try:
                hulls[k] = close_section(fit_hull(sec, max_edge=max_edge,
                                                  what=f"slab {name} slice {k}"))
            except FitError:
                notes[k] = "degenerate"
        report(progress, "slab", 0.1 + 0.85 * (k + 1) / slices)
    return hulls, mirrored


#: A deck's cross-section has no concave notch narrower than twice this (m): the section hulls are
#: closed (dilated, then eroded, with mitred corners) by it.
SECTION_CLOSING = 0.15
#: Mitre limit of the closing: corners sharper than about 60 degrees are bevelled.
CLOSING_MITRE = 2.0
#: Grid (m) of the closing's snap-rounded union with the section: far below any feature.
OVERLAY_GRID = 1e-9


def close_section(hull: Hull) -> Hull:
    """``hull`` with the narrow notches of its outline filled (a morphological closing by
    SECTION_CLOSING with mitred corners, which leaves every straight edge and every corner of
    the section where it was).

    A concave hull of a few cm erodes into every small gap of the scanned top or soffit (a
    grazing stretch, a shadow): notches of 5-7 cm depth that came and went when 1 % of the
    points were dropped, moving the deck by up to 7 cm at equal area.  No deck section has a
    re-entrant notch a few cm wide; its real recesses (between downstands, under cantilevers)
    are far wider and stay."""
    poly = hull.polygon
    grown = poly.buffer(SECTION_CLOSING, join_style="mitre", mitre_limit=CLOSING_MITRE)
    closed = grown.buffer(-SECTION_CLOSING, join_style="mitre", mitre_limit=CLOSING_MITRE)
    # with the section itself: a closing only adds, but the mitred erosion cuts the section's thin
    # slivers (a hull run into a gap up to the far face) off as separate parts, and the whole
    # closing was then thrown away, notches and all
    # snap-rounded (OVERLAY_GRID): the closing shares most edges with the section to float noise,
    # and GEOS's plain overlay then at times returned the section alone (its filled notches
    # gone: random-s2's end slice 86 mm off when only the points' order changed)
    closed = shapely.union(closed, poly, grid_size=OVERLAY_GRID)
    parts = [g for g in getattr(closed, "geoms", [closed]) if g.geom_type == "Polygon" and not g.is_empty]
    if not parts:
        return hull
    best = Polygon(max(parts, key=lambda g: g.area).exterior)
    # simplifying the union's outline (vertices repeated where the two met) at times put a
    # filled notch back: then it stays unsimplified
    floor = poly.area * (1.0 - 1e-9)
    simple = shapely.remove_repeated_points(best, 1e-7).simplify(1e-3, preserve_topology=True)
    for cand, least in ((simple, max(floor, best.area * (1.0 - 1e-3))), (best, floor)):
        if cand.geom_type == "Polygon" and cand.is_valid and cand.area >= least:
            return replace(hull, polygon=orient(cand, 1.0))
    return hull


def _profile_sources(hulls: list, notes: list[str], mirrored: np.ndarray) -> np.ndarray:
    """The slice each slice takes its section from: itself, or the nearest good slice when its
    own section is missing or much smaller than the median (noted "incomplete").  ``hulls`` is
    updated in place.  The caller has checked that some slice has a hull."""
    slices = len(hulls)
    areas = np.array([hh.area if hh is not None else np.nan for hh in hulls])
    med_area = float(np.nanmedian(areas))
    for k in range(slices):
        if hulls[k] is not None and areas[k] < 0.5 * med_area:
            hulls[k] = None
            notes[k] = "incomplete"
        elif hulls[k] is not None and (mirrored[k] > 0 or "hull_filled_area" in hulls[k].flags) \
                and not 0.8 < areas[k] / med_area < 1.25:
            # a one-side section completed by symmetry that still differs much from the others
            # (stray points mirrored into spikes, a top hidden too), or one whose points fill an
            # area instead of outlining it (an end face seen head-on: a skewed deck's end slices
            # came out 40 % small): a neighbour's section is safer
            hulls[k] = None
            notes[k] = "incomplete"
    good = np.array([hh is not None for hh in hulls])
    good_idx = np.flatnonzero(good)
    return np.array([good_idx[np.argmin(np.abs(good_idx - k))] for k in range(slices)])


def _slice_solid(cluster: Cluster, al: SlabAlignment, cuts: _Cuts, k: int, hull
                 ) -> tuple[Extrusion, np.ndarray, float]:
    """Slice ``k``'s extrusion of ``hull``, its profile in (offset, height above the profile) and
    its azimuth (degrees)."""
    chord = cuts.chords[k]
    L = float(cuts.chord_len[k])
    if L <= 0:
        raise FitError(f"slab {cluster.name}: slice {k} has zero length", where=cluster.where)
    cos_skew, sin_skew = cuts.cos_skew, cuts.sin_skew
    t = np.array([chord[0] / L, chord[1] / L, 0.0])
    normal = np.cross(UP, t)
    grade = float(cuts.grades[k])
    s_mid = 0.5 * (cuts.edges[k] + cuts.edges[k + 1])
    shift = np.array([-float(al.curvature(s_mid)[0]) * L * L / 16.0,
                      -float(al.z_curvature(s_mid)) * L * L / 16.0])
    ring = hull.ring
    if cuts.tan_skew:   # back to (offset, height above the profile) for the returned profiles
        wh = np.column_stack([ring[:, 0] * cos_skew, ring[:, 1] - grade * ring[:, 0] * sin_skew])
        section = wh + shift
        ring = ring + shift * np.array([1.0 / cos_skew, 1.0])
    else:
        ring = ring + shift
        section = ring
    profile = Profile("polygon", points=ring, name=f"{cluster.name} slice {k}")
    origin = np.array([cuts.A[k, 0], cuts.A[k, 1], cuts.Z[k]])
    # the profile plane contains the cut line (x, along normal*cos + tangent*sin) and up (y);
    # the sweep runs along the chord with its grade: oblique in the plane of a skewed cut
    x_axis = normal * cos_skew + t * sin_skew
    z_axis = np.cross(x_axis, UP)
    direction = np.array([sin_skew, grade, cos_skew])
    depth = L * float(np.sqrt(1.0 + grade * grade))
    solid = Extrusion(profile=profile, origin=origin, x_axis=x_axis, z_axis=z_axis,
                      depth=depth, direction=direction)
    return solid, section, float(np.degrees(np.arctan2(t[1], t[0])) % 360.0)


def _slice_flags(k: int, src: int, notes: list[str], mirrored: np.ndarray, clipped: np.ndarray,
                 hull) -> list[str]:
    if src != k:
        return [f"slab_slice_borrowed:{k}:{notes[k]}:from:{src}"]
    out = []
    if mirrored[k] > 0:
        out.append(f"slab_slice_mirrored:{k}")
    if clipped[k]:
        out.append(f"slab_slice_clipped:{k}")
    out += [f"slab_slice_{f}:{k}" for f in hull.flags if f != "hull_gaps_sealed"]
    return out


def _slab_pset(al: SlabAlignment, cuts: _Cuts, props: list[dict], volume: float, n: int,
               source: np.ndarray, sample_fraction: float, seed: int, choice: SliceChoice) -> dict:
    slices = len(props)
    grades = np.array([p["Slope"] for p in props])
    curv = np.abs(al.curvature(cuts.edges))
    return {
        "Slices": int(slices), "PointCount": int(n),
        "Length": float(sum(p["Length"] for p in props)),
        "StationStart": al.s_start, "StationEnd": al.s_end,
        "MeanArea": float(np.mean([p["Area"] for p in props])), "Volume": volume,
        "MeanSlope": float(np.mean(grades)), "MaxSlope": float(np.max(np.abs(grades))),
        "MinRadius": float(1.0 / curv.max()) if curv.max() > 0 else float("inf"),
        "AlignmentOrigin": _fmt(al.origin), "AlignmentAxis": _fmt(al.axis),
        "AlignmentCoefficients": _fmt(al.coeffs),
        "VerticalProfileCoefficients": _fmt(al.profile),
        "VerticalProfileStationScale": _fmt([al.s_mid, al.s_half]),
        "BorrowedSlices": int(np.sum(source != np.arange(slices))),
        "Skew": float(np.degrees(np.arctan(cuts.tan_skew))),
        "EndSkews": _fmt(cuts.end_skews),
        "SampleFraction": float(sample_fraction), "Seed": int(seed),
        # what chose the slice count (the user, or the deck's length, curvature and points)
        "SliceCountSource": choice.source, "SliceCountReason": choice.reason,
        "SliceLength": float(choice.length / slices),
        # which evidence decided the direction of travel (girders, cross-section, caps, outline)
        "DirectionSource": al.direction_source, "DirectionReason": al.direction_reason,
    }


def fit_slab_with_alignment(cluster: Cluster, *, slices: int | None = TWIN_DEFAULTS.slices,
                            max_edge: float | None = None,
                            sample_fraction: float = TWIN_DEFAULTS.sample_fraction,
                            seed: int = TWIN_DEFAULTS.seed,
                            progress: ProgressCallback | None = None,
                            hints: DeckHints | None = None
                            ) -> tuple[Element, SlabAlignment, list]:
    """:func:`fit_slab` plus the fitted :class:`SlabAlignment` and the slice profiles (for
    twin()); ``hints``: the girders' and pier caps' directions (:func:`deck_hints`), evidence
    of the deck's direction."""
    _check_slab(cluster, slices, sample_fraction)
    pts = cluster.points
    n = len(pts)
    report(progress, "slab", 0.0)
    m = int(min(n, max(2000, round(n * sample_fraction))))
    # an order-free subset (fixed by ``seed``): permuting or dropping points does not redraw it
    sample = np.sort(stable_sample(pts, m, salt=seed)) if m < n else np.arange(n)
    al, cuts, w, h, j, choice = _alignment_and_cuts(cluster, sample, slices, hints)
    slices = choice.count
    report(progress, "slab", 0.1)

    sections, counts, notes, top_width = _slice_sections(cuts, w, h, j, slices, al.top)
    clipped = clip_soffit_spikes(sections)
    hulls, mirrored = _slice_hulls(sections, notes, cluster.name, max_edge, progress)
    if all(hh is None for hh in hulls):
        raise FitError(f"slab {cluster.name}: no slice has enough points for a cross-section "
                       f"({n} points in {slices} slices)", where=cluster.where,
                       hint="use fewer slices or check the cluster")
    source = _profile_sources(hulls, notes, mirrored)

    solids, props, profiles, flags, volumes = [], [], [], [], []
    for k in range(slices):
        src = int(source[k])
        hull = hulls[src]
        solid, section, azimuth = _slice_solid(cluster, al, cuts, k, hull)
        solids.append(solid)
        profiles.append(section)
        flags += _slice_flags(k, src, notes, mirrored, clipped, hull)
        area = float(solid.profile.area)
        props.append({
            "Area": area, "Length": solid.depth, "Orientation": azimuth,
            "Slope": float(cuts.grades[k]), "PointCount": int(counts[k]),
            "Station": float(cuts.edges[k]), "StationEnd": float(cuts.edges[k + 1]),
            "Borrowed": bool(src != k), "ProfileSource": src, "HullLength": float(hull.length),
            "MirroredWidth": float(mirrored[src]), "ClippedPoints": int(clipped[src]),
            "TopCompletedWidth": float(top_width[src]), "HullSpacing": float(hull.spacing),
        })
        volumes.append(area * float(cuts.chord_len[k]) * cuts.cos_skew)
    psets = {KINDS["slab"].element_pset: _slab_pset(al, cuts, props, float(sum(volumes)), n, source,
                                               sample_fraction, seed, choice)}
    element = Element(kind="slab", name=cluster.name, cluster=cluster.name, solids=solids,
                      slice_properties=props, psets=psets, flags=flags)
    report(progress, "slab", 1.0)
    return element, al, profiles


def fit_slab(cluster: Cluster, *, slices: int | None = TWIN_DEFAULTS.slices, max_edge: float | None = None,
             sample_fraction: float = TWIN_DEFAULTS.sample_fraction, seed: int = TWIN_DEFAULTS.seed,
             progress: ProgressCallback | None = None) -> Element:
    """Fit a deck slab cluster as ``slices`` straight extrusions along its alignment (kind "slab");
    ``slices=None``: as many as its length, curvature and point count call for (:func:`data_slices`;
    the pset's ``SliceCountSource`` / ``SliceCountReason`` say which).

    ``max_edge`` is the concave hull's maximum boundary edge length in metres (``None`` = adaptive, a
    few cm on dense scans; see :mod:`.hull`).  ``sample_fraction`` of the points (at least 2,000),
    drawn with ``seed``, fit the horizontal parabola.  ``progress("slab", fraction)`` is called per
    slice.  See the module docstring for the method; raises FitError for too few / degenerate points.
    """
    return fit_slab_with_alignment(cluster, slices=slices, max_edge=max_edge,
                                   sample_fraction=sample_fraction, seed=seed, progress=progress)[0]

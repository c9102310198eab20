"""Girder fitter (Lu & Brilakis, section 3.4.4): catalogue template matching, or stacked slices.

The paper picks the precast section from three scalars (span length, bottom flange width, web
depth).  Here the measured cross-section itself is matched:

1. **Axis**: the horizontal direction starts as the principal direction of the XY projection and
   is turned onto the centre line of the soffit band (per station the middle of the lowest
   points' extent across: unlike the principal direction it is not pulled by uneven coverage of
   the two sides); the slope is a robust line through the soffit (lowest points per station), so a
   one-sided scan does not tilt the axis.  The frame is ``t`` along the girder, ``h`` horizontal
   across, ``v = t x h`` up.
2. **Measures**: the soffit level (a robust mode of the lowest band), the bottom flange width
   (extent of the points in the lowest 10 cm), the visible depth (soffit to the 90th percentile of
   the per-station tops; the girder top is hidden under the slab) and the length.
3. **Matching**: the points, projected into the cross-section plane relative to the soffit centre,
   are compared with every catalogue outline (exact point-to-edge distances, vectorised over the
   outline's 8-20 edges): a translation-only ICP (a few steps) and then the trimmed mean
   point-to-outline distance (the lowest 90 %, robust to clutter) is the match residual.  Coarse
   to fine: every candidate on COARSE_POINTS points, the best FINE_CANDIDATES on MATCH_POINTS
   (their ICP continued from the coarse shift).  Hidden parts cost nothing, so a
   scan of one side only, or of the soffit and one web, still matches.  Among the sections that
   explain the points about equally well (residual within 1.5 x the best + 2 mm, inliers within 3
   points of the best) ties are broken by a depth term - the web of a candidate should be visible
   up to its top: a web top more than 5 cm above the highest visible point costs 0.05 m per m;
   when the context gives the depth (slab soffit above the girder soffit) that replaces it: deeper
   than it + 2 cm costs 0.5 m per m, shallower (a haunch) 0.05 m per m; a context depth the girder
   is visibly deeper than is ignored - and a weak span-to-depth plausibility term (outside 10-30:
   2 mm per unit).  With a context depth, a section whose top the points do not reach and that
   leaves more than a haunch (7 cm) of that room empty costs 0.2 m per m (:func:`room_cost`): a
   girder fills the room under the slab, and a strip of web fits a Y beam's bulb as well as an
   AASHTO flange; the candidates reach the room, not only the visible depth + 0.6 m.
   ``context.preferred_sections`` (e.g. what the neighbours matched) wins when it explains the
   points nearly as well.
4. **Variants** (:func:`fit_variant`): a manufacturer's variant of a section is its outline
   scaled across and up about the soffit centre.  The scales of the best candidates, and of the
   best's family neighbours a scale takes to the girder's depth, and of any family the sections
   whose bottom part (the lower half of the visible depth, which a depth scale hardly moves)
   explains the points' as well and that a scale takes to that depth, are fitted too; a scaled outline
   that explains the points clearly better than the catalogue one (or no worse, when the
   catalogue section is deeper than the room under the slab) is placed instead.  It is named
   after the section it is a variant OF - the base whose scaled outline has the points' shape
   (capped RMS distance: the flange heights scale with the depth), the least scaled among alike
   ones - not after the section nearest its depth (a 9 % deeper WF66G is as deep as a 4 %
   shallower WF74G); flagged ``girder_approximate_section`` with ``SectionMatch``
   "approximate" (else "exact"), its scales, depth, residuals and runner-up base as numbers.
   **Within a family** (:func:`_family_check`): the members of SY, WF and BT families share
   their bulb or bottom flange and differ in web height, and a variant's flanges scale with its
   depth.  So where the points fix the lower part's height (its scale fit is sensitive to it),
   the member whose depth times that flange scale is the girder's depth is the one it is (a
   variant of); the girder is refitted as that member when it explains the points nearly as
   well.  Evidence: ``FamilyFlangeScale``, ``FamilyDepthMisfit``, ``FamilyRunnerUp`` and
   ``FamilyMargin`` (flag ``girder_family_margin_small``); a span pools its girders' margins
   (:func:`span_family_margin`, ``SpanFamilyMargin``, flag ``girder_span_margin_small``).
5. **Placement**: the best section (or variant) within ``tolerance`` is placed exactly by
   :func:`refine_placement` (a point-to-outline ICP whose offset varies linearly along the girder:
   soffit centre, plan direction and slope); its ends are the first and last points on the placed
   outline (strays beyond the ends are ignored).  It is extruded from the start bottom-middle point
   to the end point.  Otherwise stacked slices of the measured section along the axis
   (``girder_catalogue_fallback``).
6. **The span's section** (:func:`fit_girder_to_span`, called by the twin's span vote): girders
   of one span are normally one type.  A girder seen over less than :data:`WHOLE_SHARE` of its
   depth (or unmatched) takes the span's :class:`SpanSection` - the type and the scales of the
   girders seen whole (:func:`span_geometry`) - when it explains its points nearly as well as
   its own fit and fits the room under the slab (flag ``girder_span_section``).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterable, Mapping

import numpy as np

from ..catalogue import GirderSection, load_catalogue
from ..clusters import Cluster
from ..errors import FitError
from ..kinds import KINDS
from ..geometry.axes import principal_axis
from ..geometry.polygon import polygon_area
from ..geometry.segments import nearest_on_segments
from ..model import Element, Extrusion, Profile
from ..params import TWIN_DEFAULTS
from .shape_features import section_polygon
from .stable import stable_sample

#: Fewest points a girder cluster may have.
MIN_POINTS = 200
#: Points used for matching (a random, reproducible subsample).
MATCH_POINTS = 2000
#: Points every candidate is first scored on (ICP of at most COARSE_ITERATIONS steps); the best
#: FINE_CANDIDATES are scored on MATCH_POINTS, their ICP continued for FINE_ITERATIONS steps.
COARSE_POINTS = 500
COARSE_ITERATIONS = 4
FINE_CANDIDATES = 3
FINE_ITERATIONS = 3
#: Most points the placement refinement (:func:`refine_placement`) uses.
PLACEMENT_POINTS = 8000
#: Plausible span / depth ratios of precast girders (AASHTO LRFD 2.5.2.6.3 gives ~0.045 L minimum depth).
SPAN_DEPTH_RANGE = (10.0, 30.0)
DEPTH_WEIGHT = 0.05
SPAN_WEIGHT = 0.002
MIN_SLICE_POINTS = 20
#: A point is on a candidate outline within this distance (m): noise, surface finish and the
#: reconstruction error of the catalogue polygons (Y beams: LOW confidence, ~5 % in width).
INLIER_DISTANCE = 0.03
#: Weights of the depth given by the context (girder soffit to slab soffit), per m: a section deeper
#: than that (+2 cm) would reach into the slab; a shallower one needs a haunch (usually 2-5 cm).
CONTEXT_DEEPER_WEIGHT = 0.5
CONTEXT_SHALLOWER_WEIGHT = 0.05
#: Sections explain the points equally well (and the depth / span terms choose) when their
#: residual is within EQUIVALENT_RATIO x the best + EQUIVALENT_ABS (m) and their inlier share
#: within EQUIVALENT_INLIERS of the best.
EQUIVALENT_RATIO = 1.5
EQUIVALENT_ABS = 0.002
EQUIVALENT_INLIERS = 0.03
#: Smallest share of the points on the outline when the section is the preferred one (the span's).
PREFERRED_MIN_INLIERS = 0.6
#: A girder seen deeper than the context's depth by more than this (m) contradicts the context:
#: the context depth is ignored (flag ``girder_context_depth_ignored``).
CONTEXT_DEPTH_SLACK = 0.03
#: The room under the slab (the context depth) bounds a hidden girder's depth from below too: a
#: girder fills it but for a haunch of at most ROOM_HAUNCH (m; 25-50 mm by design, plus the
#: soffit estimate).  A section whose top the points do not reach (visible depth more than
#: ROOM_UNSEEN below it) and that is shallower than that costs ROOM_WEIGHT per m: only the bottom
#: flange and a strip of web of closely spaced girders scanned from one side are seen, and a Y
#: beam's bottom bulb explains them as well as an AASHTO section's bottom flange.
ROOM_HAUNCH = 0.07
ROOM_UNSEEN = 0.10
ROOM_WEIGHT = 0.2



@lru_cache(maxsize=256)
def _outline_segments(key: bytes) -> tuple[np.ndarray, ...]:
    """:func:`_ring_segments` of a profile given as ``_section_key`` bytes (cached per section;
    the scale fits' outlines, each used once, are not cached: they would evict the catalogue's)."""
    ring = np.frombuffer(key, dtype=np.float64).reshape(-1, 2)
    return _ring_segments(ring, ccw=polygon_area(ring) >= 0)


def _ring_segments(ring: np.ndarray, *, ccw: bool) -> tuple[np.ndarray, ...]:
    """Start points, edge vectors, 1 / squared lengths and outward unit normals of the edges of a
    profile outline, counter-clockwise (the exact outline the matcher measures distances to);
    ``ccw``: whether ``ring`` already is."""
    if not ccw:
        ring = ring[::-1]
    seg = np.roll(ring, -1, axis=0) - ring
    lens = np.linalg.norm(seg, axis=1)
    keep = lens > 1e-12
    a, seg, lens = ring[keep], seg[keep], lens[keep]
    normals = np.column_stack([seg[:, 1], -seg[:, 0]]) / lens[:, None]
    return (np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
            np.ascontiguousarray(seg[:, 0]), np.ascontiguousarray(seg[:, 1]), 1.0 / lens ** 2, normals)


def _scaled_segments(unit: tuple[np.ndarray, ...], width_scale: float, depth_scale: float
                     ) -> tuple[np.ndarray, ...]:
    """:func:`_ring_segments` of an outline scaled by ``width_scale`` across and ``depth_scale`` up
    about the origin, from the unscaled outline's ``unit`` (built once per fit: a scale fit
    steps 12 times per base, and positive scales keep the edges and their orientation)."""
    ax, ay, sx, sy, _, _ = unit
    sxs, sys_ = sx * width_scale, sy * depth_scale
    lens2 = sxs * sxs + sys_ * sys_
    lens = np.sqrt(lens2)
    normals = np.column_stack([sys_ / lens, -sxs / lens])
    return ax * width_scale, ay * depth_scale, sxs, sys_, 1.0 / lens2, normals


def outline_distance(points2d: np.ndarray, key: bytes | tuple[np.ndarray, ...], *, closest: bool = True
                     ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Exact distance of every point to a profile outline (``_section_key`` bytes, or its
    :func:`_ring_segments`): ``(distance, closest point on the outline (N, 2) or None, index of
    the nearest edge)``, by :func:`geometry.segments.nearest_on_segments` (catalogue outlines have 8-20 edges, so
    this beats a tree of outline samples and has no sampling error)."""
    ax, ay, sx, sy, inv2, _ = _outline_segments(key) if isinstance(key, bytes) else key
    d2, i, ti = nearest_on_segments(points2d, ax, ay, sx, sy, inv2, divide=False)
    dist = np.sqrt(d2)
    if not closest:
        return dist, None, i
    q = np.empty((len(points2d), 2))
    q[:, 0] = ax[i] + ti * sx[i]
    q[:, 1] = ay[i] + ti * sy[i]
    return dist, q, i


def _trimmed_mean(d: np.ndarray, keep: float = 0.9) -> float:
    """Mean of the lowest ``keep`` share of ``d`` (np.partition, no full sort)."""
    k = max(1, int(keep * len(d)))
    if k >= len(d):
        return float(d.mean())
    return float(np.partition(d, k - 1)[:k].mean())


def _median(d: np.ndarray) -> float:
    """``float(np.median(d))`` of a finite 1-D array (the same partition and mean of the middle
    pair, without np.median's wrappers: it is called once per ICP step)."""
    n = len(d)
    h = n // 2
    if n % 2:
        return float(np.partition(d, h)[h])
    part = np.partition(d, [h - 1, h])
    return float((part[h - 1] + part[h]) / 2.0)


def _section_key(section: GirderSection) -> bytes:
    return np.ascontiguousarray(section.profile, dtype=np.float64).tobytes()


def web_top_height(profile: np.ndarray) -> float:
    """Height above the soffit where the narrow part (web) of a profile ends.

    The half-width of the outline is sampled every 1 cm; the web top is the highest level whose
    half-width is within 2 cm of the narrowest half-width in the middle 60 % of the depth.  For a
    section without a top flange (Y beams) it is the full depth.
    """
    ring = np.asarray(profile, dtype=np.float64)
    depth = float(ring[:, 1].max())
    ys = np.arange(0.005, depth, 0.01)
    nxt = np.roll(ring, -1, axis=0)
    y0, y1 = ring[:, 1][None, :], nxt[:, 1][None, :]
    lo, hi = np.minimum(y0, y1), np.maximum(y0, y1)
    yy = ys[:, None]
    cross = (yy >= lo) & (yy < hi) & (hi > lo)
    f = np.where(cross, (yy - y0) / np.where(y1 != y0, y1 - y0, 1.0), np.nan)
    x = ring[:, 0][None, :] + f * (nxt[:, 0] - ring[:, 0])[None, :]
    half = np.nanmax(np.abs(x), axis=1)
    mid = (ys >= 0.2 * depth) & (ys <= 0.8 * depth)
    wmin = float(np.nanmin(half[mid])) if mid.any() else float(np.nanmin(half))
    narrow = ys[half <= wmin + 0.02]
    return float(narrow.max()) if len(narrow) else depth


@lru_cache(maxsize=256)
def _web_top_of_key(key: bytes) -> float:
    """:func:`web_top_height` of a profile given as ``_section_key`` bytes (cached per section)."""
    return web_top_height(np.frombuffer(key, dtype=np.float64).reshape(-1, 2))


def match_section(points2d: np.ndarray, section: GirderSection, *, iterations: int = 5,
                  max_shift: float = 0.15, shift: np.ndarray | None = None
                  ) -> tuple[float, np.ndarray, float]:
    """Match cross-section points (soffit-centre frame) to ``section``'s outline.

    A translation-only ICP (starting from ``shift``, default zero), then the trimmed mean (lowest
    90 %) point-to-outline distance (exact distances to the profile's edges).  Returns
    ``(residual m, shift, inlier_fraction)``: ``points + shift`` sit on the outline, and
    ``inlier_fraction`` is the share of points within :data:`INLIER_DISTANCE` of it.
    """
    key = _section_key(section)
    shift = np.zeros(2) if shift is None else np.array(shift, dtype=np.float64)
    d = None
    for _ in range(iterations):
        d, q, _ = outline_distance(points2d + shift, key)
        inl = d <= max(0.03, 3.0 * _median(d))
        if inl.sum() < 10:
            break
        step = (q[inl] - (points2d[inl] + shift)).mean(axis=0)
        shift = np.clip(shift + step, -max_shift, max_shift)
        if np.linalg.norm(step) < 1e-4:
            break
        d = None
    if d is None or iterations == 0:
        d, _, _ = outline_distance(points2d + shift, key, closest=False)
    inliers = float(np.mean(d <= INLIER_DISTANCE))
    return _trimmed_mean(d), shift, inliers


def refine_placement(section: GirderSection, s: np.ndarray, points2d: np.ndarray, *,
                     iterations: int = 12, max_points: int = PLACEMENT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Exact placement of ``section`` along a girder: a point-to-outline ICP whose offset varies
    linearly along the girder.

    ``s``: station of every point along the provisional axis relative to a reference station
    (the middle, m); ``points2d``: the points in the provisional section plane, already shifted
    so the section's soffit centre is about at the origin.  The model is ``points2d - (a + b * s)``
    on the outline; ``a`` corrects the
    soffit centre, ``b`` the axis direction (across: plan angle, up: slope).  Point-to-line
    residuals (the outline normal at the nearest outline sample), trimmed to the points within
    max(2 cm, 3 x median) of the outline, so clutter and the hidden faces do not pull; a small
    ridge term keeps an unobserved direction (a soffit-only scan cannot see the across offset)
    at zero.  Returns ``(a (2,), b (2,))``.
    """
    key = _section_key(section)
    normals = _outline_segments(key)[5]
    if len(s) > max_points:
        sel = stable_sample(np.column_stack([s, points2d]), max_points, salt=54321)
        s, points2d = s[sel], points2d[sel]
    scale = max(float(np.abs(s).max()), 1e-6)
    u = s / scale                                         # stations scaled to [-1, 1]
    params = np.zeros(4)                                  # a_h, b_h, a_v, b_v (b per unit u)
    for _ in range(iterations):
        off = np.column_stack([params[0] + params[1] * u, params[2] + params[3] * u])
        p = points2d - off
        d, q, i = outline_distance(p, key)
        inl = d <= max(0.02, 3.0 * _median(d))
        if inl.sum() < 20:
            break
        n = normals[i[inl]]
        r = ((p[inl] - q[inl]) * n).sum(axis=1)           # signed point-to-line distance
        uu = u[inl]
        jac = np.column_stack([n[:, 0], n[:, 0] * uu, n[:, 1], n[:, 1] * uu])
        ata = jac.T @ jac + 1e-3 * len(jac) * 1e-3 * np.eye(4)
        step = np.linalg.solve(ata, jac.T @ r)
        step = np.clip(step, -0.1, 0.1)
        params = params + step
        if np.abs(step).max() < 2e-5:
            break
    a = np.array([params[0], params[2]])
    b = np.array([params[1], params[3]]) / scale
    return a, b


def _girder_ends(section: GirderSection, s: np.ndarray, points2d: np.ndarray, a: np.ndarray,
                 b: np.ndarray, s_mid: float, *, margin: float = 1.0, gap: float = 0.5
                 ) -> tuple[float, float]:
    """First and last station of the points on the placed outline (within 3 cm): strays beyond
    the ends (mixed pixels, a pier cap's points) do not lengthen the girder.  A run of points
    separated from the rest by more than ``gap`` m at an end is dropped too.  The end windows
    reach ``margin`` m past the 0.5 % station quantiles, not past the extreme points: a lone
    mislabelled slab point 1.5 m beyond a girder's end, on its top flange's level, would be
    the only point in a window anchored at it (and so taken as the end)."""
    key = _section_key(section)
    lo, hi = float(s.min()), float(s.max())
    q_lo, q_hi = np.quantile(s, [0.005, 0.995])
    ends = []
    for sel in (np.flatnonzero(s <= q_lo + margin), np.flatnonzero(s >= q_hi - margin)):
        off = a + np.outer(s[sel] - s_mid, b)
        d, _, _ = outline_distance(points2d[sel] - off, key, closest=False)
        ends.append(np.sort(s[sel][d <= 0.03]))
    first, last = ends
    if len(first) == 0 or len(last) == 0:
        return lo, hi
    gaps = np.flatnonzero(np.diff(first) > gap)
    s0 = float(first[gaps[-1] + 1]) if len(gaps) else float(first[0])
    gaps = np.flatnonzero(np.diff(last) > gap)
    s1 = float(last[gaps[0]]) if len(gaps) else float(last[-1])
    return (s0, s1) if s1 - s0 > 0.5 * (hi - lo) else (lo, hi)


def _robust_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """y = a + b x, least squares with two rounds of 3-MAD trimming."""
    keep = np.ones(len(x), dtype=bool)
    a = b = 0.0
    for _ in range(3):
        if keep.sum() < 2:
            break
        b, a = np.polyfit(x[keep], y[keep], 1)
        res = y - (a + b * x)
        mad = 1.4826 * np.median(np.abs(res[keep])) + 1e-4
        keep = np.abs(res) <= 3.0 * mad
    return float(a), float(b)


def _group_quantile(values: np.ndarray, starts: np.ndarray, counts: np.ndarray, q: float) -> np.ndarray:
    """np.quantile (linear) of every group of ``values`` sorted within contiguous groups."""
    pos = q * (counts - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, counts - 1)
    frac = pos - lo
    a, b = values[starts + lo], values[starts + hi]
    return a + frac * (b - a)


def _small_keys(idx: np.ndarray, n: int) -> np.ndarray:
    """``idx`` (values in [0, n)) as the smallest integer type: numpy's stable sort of 8/16-bit
    integers is a radix sort (linear), of int64 a merge sort."""
    return idx.astype(np.uint8 if n <= 256 else np.uint16 if n <= 65536 else np.int64)


def _lexsort_by_bin(idx: np.ndarray, n_bins: int, value_order: np.ndarray) -> np.ndarray:
    """``np.lexsort((value, idx))`` given ``value_order = np.argsort(value, kind="stable")``: a stable
    sort by bin of the points in value order (the same permutation, ties included)."""
    return value_order[np.argsort(_small_keys(idx[value_order], n_bins), kind="stable")]


def _station_soffit(idx: np.ndarray, n_bins: int, sh: np.ndarray, z: np.ndarray, cross: np.ndarray,
                    z_order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per station bin with at least 10 points: mean station, the median height of the lowest band
    (within 3 cm of the bin's 2 % height quantile) and the middle of that band's extent across
    (2-98 % quantiles; NaN when it has fewer than 10 points).  Vectorised over the bins.
    ``z_order``: ``np.argsort(z, kind="stable")`` when the caller has it (reused across calls)."""
    counts = np.bincount(idx, minlength=n_bins)
    if z_order is None:
        z_order = np.argsort(z, kind="stable")
    order = _lexsort_by_bin(idx, n_bins, z_order)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    good = np.flatnonzero(counts >= 10)
    if len(good) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    zs_sorted = z[order]
    q02 = np.full(n_bins, -np.inf)
    q02[good] = _group_quantile(zs_sorted, starts[good], counts[good], 0.02)
    low_sorted = zs_sorted <= q02[idx[order]] + 0.03           # a prefix of every bin's block
    n_low = np.bincount(idx[order][low_sorted], minlength=n_bins)
    z_med = _group_quantile(zs_sorted, starts[good], n_low[good], 0.5)
    st = np.bincount(idx, weights=sh, minlength=n_bins)[good] / counts[good]
    low_pts = order[low_sorted]
    o2 = low_pts[_lexsort_by_bin(idx[low_pts], n_bins, np.argsort(cross[low_pts], kind="stable"))]
    c_sorted = cross[o2]
    low_starts = np.r_[0, np.cumsum(n_low)[:-1]]
    cs = np.full(len(good), np.nan)
    enough = n_low[good] >= 10
    g = good[enough]
    cl = _group_quantile(c_sorted, low_starts[g], n_low[g], 0.02)
    ch = _group_quantile(c_sorted, low_starts[g], n_low[g], 0.98)
    cs[enough] = 0.5 * (cl + ch)
    return st, z_med, cs


@dataclass(frozen=True)
class GirderFrame:
    """Axis frame of a girder cluster: centre ``c`` (3,), unit ``t`` (3,) along (with slope),
    ``h`` (3,) horizontal across, ``v`` (3,) up, perpendicular to ``t``; ``slope`` rise / run."""

    c: np.ndarray
    t: np.ndarray
    h: np.ndarray
    v: np.ndarray
    slope: float


#: Points per station bin of the soffit line, at least (bins are 0.5 m long at most): the lowest
#: band of a bin (the soffit) needs 10 points, and a sparse far scan (760 points over 15.6 m, 25
#: a bin) had none, so the PCA axis of a one-side scan stood, 1 degree off (27 cm at the ends).
FRAME_BIN_POINTS = 150


#: Frames of the last few point sets: the room under the slab (fit/twin), the fit and the span
#: vote's refits all frame the same cluster (a third of the girders' time went to framing).
_FRAMES: "OrderedDict[bytes, GirderFrame]" = OrderedDict()
FRAME_CACHE = 64


def girder_frame(points: np.ndarray) -> GirderFrame:
    """The :class:`GirderFrame` of a girder cluster's points (N, 3); the same points (by value)
    give the same frame object, computed once (:data:`FRAME_CACHE` kept)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    key = hashlib.blake2b(points.tobytes(), digest_size=16).digest() + str(points.shape).encode()
    frame = _FRAMES.get(key)
    if frame is None:
        frame = _girder_frame(points)
        _FRAMES[key] = frame
        while len(_FRAMES) > FRAME_CACHE:
            _FRAMES.popitem(last=False)
    return frame


def _girder_frame(points: np.ndarray) -> GirderFrame:
    """:func:`girder_frame` computed."""
    c = points.mean(axis=0)
    xy = points[:, :2] - c[:2]
    d = principal_axis(xy)
    # the girder runs along its larger plan component's positive direction, whatever PCA's sign
    d = d if d[int(np.argmax(np.abs(d)))] > 0 else -d
    sh = xy @ d
    cross = xy @ np.array([-d[1], d[0]])
    run = float(np.ptp(sh))
    lo, hi = np.quantile(sh, [0.005, 0.995])
    clo, chi = np.quantile(cross, [0.005, 0.995])       # strays do not make a girder wide
    if run < 1.0 or hi - lo < 2.0 * (chi - clo):
        raise FitError(f"the cluster is not elongated ({hi - lo:.2f} m long, {chi - clo:.2f} m wide); "
                       "a girder runs along the span")
    # soffit line: per station the lowest band's median height and the middle of its extent
    # across (the bottom flange is seen whole from below: unlike the principal direction of all
    # the points, its centre line is not pulled by uneven coverage of the two sides)
    z = points[:, 2]
    z_order = np.argsort(z, kind="stable")              # one sort of the heights for every pass
    slope = 0.0
    for _ in range(2):
        sh = xy @ d
        perp = np.array([-d[1], d[0]])
        cross = xy @ perp
        n_bins = int(np.clip(min(run / 0.5, len(points) / FRAME_BIN_POINTS), 4, 40))
        edges = np.linspace(sh.min(), sh.max(), n_bins + 1)
        idx = np.clip(np.searchsorted(edges, sh, side="right") - 1, 0, n_bins - 1)
        st, zs, cs = _station_soffit(idx, n_bins, sh, z, cross, z_order)
        slope = _robust_line(st, zs)[1] if len(st) >= 2 else 0.0
        good = np.isfinite(cs)
        if good.sum() < 4:
            break
        turn = _robust_line(st[good], cs[good])[1]
        if abs(turn) > 0.05:                       # implausible (> 3 degrees): keep the PCA axis
            break
        d = d + turn * perp
        d /= np.linalg.norm(d)
        if abs(turn) < 1e-5:
            break
    t = np.array([d[0], d[1], slope])
    t /= np.linalg.norm(t)
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    v = np.cross(t, h)
    for a in (c, t, h, v):
        a.flags.writeable = False         # shared by every caller of the cached frame
    return GirderFrame(c=c, t=t, h=h, v=v, slope=float(slope))


def _visible_top(s: np.ndarray, sy: np.ndarray, *, station: float = 0.5, rank: int = 3) -> float:
    """Highest visible level of a girder's section: per 0.5 m station the ``rank``-th highest
    point (a stray above is not the top), and of those the 90th percentile: the top of a web is
    often seen along a few stations only (the slab overhang and diaphragms hide the rest)."""
    k = np.floor((s - s.min()) / station).astype(np.int64)
    order = _lexsort_by_bin(k, int(k.max()) + 1, np.argsort(-sy, kind="stable"))  # = lexsort((-sy, k))
    ks = k[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[first, len(order)])
    ok = counts >= 2 * rank
    if not ok.any():
        return float(np.quantile(sy, 0.998))
    tops = sy[order[first[ok] + rank - 1]]
    return float(np.quantile(tops, 0.9))


@dataclass(frozen=True)
class _Measures:
    """A girder's section measured in its frame (m): soffit level ``y0``, soffit centre ``x0``
    across, bottom flange width and visible depth (soffit to the visible top)."""

    y0: float
    x0: float
    bottom_flange_width: float
    depth: float


def _measure(sx: np.ndarray, sy: np.ndarray, s: np.ndarray | None = None) -> _Measures:
    """Soffit level, soffit centre, bottom flange width and visible depth in the section plane."""
    y_low = float(np.quantile(sy, 0.01))
    y0 = float(np.median(sy[sy <= y_low + 0.05]))
    for _ in range(3):
        band = np.abs(sy - y0) <= 0.02
        if band.sum() < 5:
            break
        y0 = float(np.median(sy[band]))
    flange = (sy >= y0 - 0.02) & (sy <= y0 + 0.10)
    if flange.sum() < 5:
        flange = sy <= y0 + 0.10
    xl, xr = np.quantile(sx[flange], [0.005, 0.995])
    return _Measures(y0=y0, x0=float(0.5 * (xl + xr)), bottom_flange_width=float(xr - xl),
                     depth=(_visible_top(s, sy) if s is not None else float(np.quantile(sy, 0.998))) - y0)


def room_cost(section_depth: float, visible_depth: float, known_depth: float | None) -> float:
    """The :data:`ROOM_WEIGHT` cost of a section ``section_depth`` deep that leaves more than a
    haunch of the room ``known_depth`` under the slab empty although the points do not reach
    its top (``visible_depth``): 0 without a context depth or when its top is seen."""
    if not known_depth or visible_depth >= section_depth - ROOM_UNSEEN:
        return 0.0
    return ROOM_WEIGHT * max(0.0, known_depth - ROOM_HAUNCH - section_depth)


def rank_sections(points2d: np.ndarray, *, depth: float, bottom_flange_width: float,
                  span_length: float | None, catalogue: Iterable[GirderSection],
                  known_depth: float | None = None, shifts: Mapping[str, np.ndarray] | None = None,
                  iterations: int = 5, depth_tolerance: float = 0.0) -> list[dict]:
    """Score every catalogue section with a profile against cross-section points (soffit-centre frame).

    ``depth`` is the visible depth, ``known_depth`` the true one when another fitter knows it (the
    slab soffit above the girder).  Returns dicts (section, residual, shift, inliers, score) sorted
    by score (lower is better).  The depth and span terms only order sections that explain the
    points about equally well (see EQUIVALENT_RATIO); the others rank after them.  ``shifts``
    (section name -> shift, e.g. from a coarser ranking) start the ICP of those sections;
    ``iterations``: ICP steps at most; ``depth_tolerance``: how far the room's estimate scatters
    (m): a section up to that much deeper than ``known_depth`` (+ 2 cm) still fits.
    """
    cands = [s for s in catalogue if s.has_profile]
    # the visible depth bounds the section from below; from above the visible depth + 0.6 m,
    # or the room under the slab when the context gives it (a strip of web says little)
    deepest = depth + 0.6 if not known_depth else max(depth + 0.6, _room_limit(known_depth, depth_tolerance))
    near = [s for s in cands
            if s.depth >= depth - 0.15 and s.depth <= deepest
            and (s.bottom_flange_width is None or abs(s.bottom_flange_width - bottom_flange_width) <= 0.25)]
    out = []
    for s in (near or cands):
        residual, shift, inliers = match_section(points2d, s, iterations=iterations,
                                                 shift=(shifts or {}).get(s.name))
        score = residual
        if not known_depth:
            hidden_web = _web_top_of_key(_section_key(s)) - depth
            score += DEPTH_WEIGHT * max(0.0, hidden_web - 0.05)
        else:
            # the girder cannot reach into the slab; it may sit on a haunch a few cm below it
            score += CONTEXT_DEEPER_WEIGHT * max(0.0, s.depth - known_depth - 0.02 - depth_tolerance)
            score += CONTEXT_SHALLOWER_WEIGHT * max(0.0, known_depth - s.depth)
            score += room_cost(s.depth, depth, known_depth)
        if span_length:
            ratio = span_length / s.depth
            lo, hi = SPAN_DEPTH_RANGE
            score += SPAN_WEIGHT * max(0.0, lo - ratio, ratio - hi)
        out.append({"section": s, "residual": residual, "shift": shift, "inliers": inliers,
                    "score": score})
    if out:
        # the depth and span terms only choose among sections that explain the points about
        # equally well: a wrong context depth must not overturn a clearly better match
        ok = [r for r in out if r["inliers"] >= 0.5] or out
        best_res = min(r["residual"] for r in ok)
        best_inl = max(r["inliers"] for r in ok)
        for r in out:
            if r["residual"] > EQUIVALENT_RATIO * best_res + EQUIVALENT_ABS or \
                    r["inliers"] < best_inl - EQUIVALENT_INLIERS:
                r["score"] += 1.0
    out.sort(key=lambda r: r["score"])
    return out


#: A manufacturer's variant of a catalogue section: its outline scaled about the soffit centre,
#: across and up, by at most this much (the family's next size is usually 10-20 % deeper).
VARIANT_SCALE_RANGE = (0.85, 1.15)
#: A scaled outline is a variant (not the catalogue section itself) when a scale is off 1 by more
#: than this and it explains the points clearly better: residual below VARIANT_GAIN x the
#: catalogue section's.  Exact sections scanned with noise scale by well under 1 %.
VARIANT_MIN_SCALE = 0.015
VARIANT_GAIN = 0.8
#: Besides the best, the sections whose catalogue residual is within VARIANT_BALLPARK x the best's
#: + EQUIVALENT_ABS get a scale fit (a variant's catalogue residual is 2-5 x an exact match's).
VARIANT_BALLPARK = 2.0
#: Ridge (per point, per unit scale) that keeps an unobserved scale at 1: a soffit-only scan
#: cannot see the depth.
VARIANT_RIDGE = 1e-3
#: The context depth (slab soffit above the girder soffit) bounds a section's depth: it may be
#: deeper by VARIANT_DEPTH_SLACK (the soffit estimate, crossfall over the flange)
#: (a catalogue section deeper than that does not fit the room; a shallower one may sit on a haunch).
VARIANT_DEPTH_SLACK = 0.02


def _room_limit(known_depth: float | None, depth_tolerance: float = 0.0) -> float | None:
    """The deepest section (m) the room under the slab ``known_depth`` admits: the room plus
    VARIANT_DEPTH_SLACK plus how far the room's estimate scatters; None without a room."""
    return None if known_depth is None else known_depth + VARIANT_DEPTH_SLACK + depth_tolerance


@dataclass(frozen=True)
class VariantFit:
    """A catalogue outline scaled to the points: ``base`` scaled by ``width_scale`` across and
    ``depth_scale`` up about its soffit centre; ``section`` is that scaled outline as a section
    named after its base ("<base> (variant)").  ``shape``: its :func:`_shape_score`;
    ``runner_up``: the other base fitted best by shape and its score (or None)."""

    base: GirderSection
    section: GirderSection
    width_scale: float
    depth_scale: float
    residual: float
    inliers: float
    shift: np.ndarray
    shape: float = float("nan")
    runner_up: tuple[str, float] | None = None


def scaled_section(base: GirderSection, width_scale: float, depth_scale: float,
                   name: str | None = None) -> GirderSection:
    """``base`` with its outline scaled about the soffit centre (and its dimensions with it)."""
    def sc(v: float | None, k: float) -> float | None:
        return None if v is None else float(v) * k
    prof = np.asarray(base.profile, dtype=np.float64) * np.array([width_scale, depth_scale])
    return dataclasses.replace(
        base, name=name or base.name, depth=base.depth * depth_scale, profile=prof,
        bottom_flange_width=sc(base.bottom_flange_width, width_scale),
        top_flange_width=sc(base.top_flange_width, width_scale), web_width=sc(base.web_width, width_scale))


def fit_scale(points2d: np.ndarray, base: GirderSection, shift: np.ndarray, *, start_depth_scale: float = 1.0,
              max_depth: float | None = None, iterations: int = 12) -> tuple[float, float, np.ndarray]:
    """Width and depth scale of ``base``'s outline (and the translation) that put the points on
    it: Gauss-Newton on point-to-line residuals (the nearest edge's normal), trimmed like
    :func:`refine_placement`, a ridge keeping an unobserved scale at its start (width 1, depth
    ``start_depth_scale``: a soffit-only scan cannot see the depth).  ``max_depth``: the scaled
    section may not be deeper (the slab soffit above).  Returns ``(width_scale, depth_scale, shift)``."""
    lo, hi = VARIANT_SCALE_RANGE
    hi_d = hi if not max_depth else float(np.clip(max_depth / base.depth, lo, hi))
    prior = np.array([0.0, 0.0, 1.0, float(np.clip(start_depth_scale, lo, hi_d))])
    params = np.array([float(shift[0]), float(shift[1]), prior[2], prior[3]])    # tx, ty, sw, sd
    unit = _outline_segments(_section_key(base))          # positive scales keep the orientation
    for _ in range(iterations):
        segments = _scaled_segments(unit, params[2], params[3])
        normals = segments[5]
        p = points2d + params[:2]
        d, q, i = outline_distance(p, segments)
        inl = d <= max(0.02, 3.0 * _median(d))
        if inl.sum() < 20:
            break
        n = normals[i[inl]]
        q0 = q[inl] / params[2:]                          # the nearest points on the unscaled outline
        r = ((p[inl] - q[inl]) * n).sum(axis=1)
        jac = np.column_stack([n[:, 0], n[:, 1], -n[:, 0] * q0[:, 0], -n[:, 1] * q0[:, 1]])
        ridge = VARIANT_RIDGE * len(jac) * np.diag([0.0, 0.0, 1.0, 1.0])
        rhs = -(jac.T @ r) - ridge @ (params - prior)
        step = np.linalg.solve(jac.T @ jac + ridge + 1e-9 * np.eye(4), rhs)
        new = params + np.clip(step, -0.05, 0.05)
        new[2] = np.clip(new[2], lo, hi)
        new[3] = np.clip(new[3], lo, hi_d)
        step, params = new - params, new
        if np.abs(step).max() < 1e-5:
            break
    return float(params[2]), float(params[3]), params[:2].copy()


#: Step of the depth scales the best catalogue section is scored at before its scale fit (the
#: fit starts at the best): the points under a hidden top flange are beyond the fit's trimming
#: distance of the catalogue outline, so a fit started at 1 stops short of a 6 % deeper variant,
#: and the basin of the right scale is about 1 cm of depth wide.
VARIANT_DEPTH_STEP = 0.005


def _depth_scale_start(points2d: np.ndarray, base: GirderSection, shift: np.ndarray,
                       max_depth: float | None) -> float:
    """The depth scale (grid of :data:`VARIANT_DEPTH_STEP`, width scale 1) whose outline is
    nearest the points (trimmed mean distance)."""
    lo, hi = VARIANT_SCALE_RANGE
    hi_d = hi if not max_depth else float(np.clip(max_depth / base.depth, lo, hi))
    grid = np.arange(lo, hi_d + 1e-9, VARIANT_DEPTH_STEP)
    p = points2d + shift
    if not len(grid):
        return 1.0
    unit = _outline_segments(_section_key(base))
    res = _grid_trimmed_means(p, [_scaled_segments(unit, 1.0, sd) for sd in grid])
    return float(grid[int(np.argmin(res))])


def _grid_trimmed_means(points2d: np.ndarray, outlines: list[tuple[np.ndarray, ...]]) -> np.ndarray:
    """``_trimmed_mean(outline_distance(points2d, o)[0])`` of every outline ``o`` (each a
    :func:`_ring_segments` with the same number of edges), in one pass over points x all the
    outlines' edges (the same operations per point and edge, so the same values)."""
    k, e = len(outlines), len(outlines[0][0])
    if any(len(o[0]) != e for o in outlines):
        return np.array([_trimmed_mean(outline_distance(points2d, o, closest=False)[0]) for o in outlines])
    ax, ay, sx, sy, inv2 = (np.concatenate([o[j] for o in outlines]) for j in range(5))
    rx = points2d[:, 0:1] - ax
    ry = points2d[:, 1:2] - ay
    t = rx * sx
    tmp = ry * sy
    t += tmp
    t *= inv2
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    np.multiply(t, sx, out=tmp)
    rx -= tmp
    np.multiply(t, sy, out=tmp)
    ry -= tmp
    rx *= rx
    ry *= ry
    rx += ry
    d = np.sqrt(rx.reshape(len(points2d), k, e).min(axis=2).T)      # (outlines, points)
    return np.array([_trimmed_mean(np.ascontiguousarray(row)) for row in d])


#: A variant is named after the section it is a variant OF (a manufacturer keeps a section's
#: shape and changes its depth or width a little), not after the family's section nearest its
#: depth: a 9 % deeper WF66G is about as deep as a 4 % shallower WF74G, but its flanges are 9 %
#: thicker.  The bases compared are chosen by the shape of their scaled fits: the RMS of the point
#: distances capped at VARIANT_SHAPE_CAP (m) - unlike the trimmed mean it keeps the points on the
#: flange tapers, where the two differ by 1-3 cm, and a stray point costs every base alike.
VARIANT_SHAPE_CAP = 0.03
#: Bases whose shape scores are within this ratio of the best are alike: the least scaled wins.
VARIANT_SHAPE_TIE = 1.05
#: A variant may sit on a haunch: shallower than the context depth by up to this (m) costs nothing.
VARIANT_HAUNCH = 0.03


def _shape_score(points2d: np.ndarray, section: GirderSection, shift: np.ndarray) -> float:
    """RMS point-to-outline distance, each capped at :data:`VARIANT_SHAPE_CAP` (m)."""
    d, _, _ = outline_distance(points2d + shift, _section_key(section), closest=False)
    return float(np.sqrt(np.mean(np.minimum(d, VARIANT_SHAPE_CAP) ** 2)))


def _variant_bases(ranked: list[dict], cat: tuple[GirderSection, ...], preferred: set[str],
                   candidates: int, depths: tuple[float, ...], points2d: np.ndarray
                   ) -> list[tuple[GirderSection, np.ndarray]]:
    """The sections whose variants are fitted: the ``candidates`` best-ranked (within
    :data:`VARIANT_BALLPARK` of the best), the preferred ones, and the sections of the best's family
    that a scale within :data:`VARIANT_SCALE_RANGE` takes to one of ``depths`` (the neighbours in
    depth a variant of the best match may really be a variant of), each with a start shift."""
    best = ranked[0]
    # a scale changes a residual by a few mm: sections far worse than the best are not its variant
    bases = [(r["section"], r["shift"]) for r in ranked[:candidates]
             if r is best or r["residual"] <= VARIANT_BALLPARK * best["residual"] + EQUIVALENT_ABS]
    lo, hi = VARIANT_SCALE_RANGE
    family = best["section"].family
    for s in cat:
        reach = s.family == family and any(lo <= t / s.depth <= hi for t in depths)
        if s.has_profile and (s.name in preferred or reach) and s.name not in {b.name for b, _ in bases}:
            bases.append((s, best["shift"]))
    # of any family, the sections whose bottom part explains the points' (whatever their depth:
    # a variant of a section deeper than the room under the slab ranks low as itself, and the
    # further up, the more a depth scale moves the outline) when a scale takes them to ``depths``
    reach = [r for r in ranked[candidates:] if any(lo <= t / r["section"].depth <= hi for t in depths)]
    low = points2d[:COARSE_POINTS]
    low = low[low[:, 1] <= 0.5 * float(np.quantile(low[:, 1], 0.98))]
    if len(low) < 20 or not reach:
        return bases

    def bottom_fit(r: dict) -> float:
        return _trimmed_mean(outline_distance(low + r["shift"], _section_key(r["section"]), closest=False)[0])

    cut = VARIANT_BALLPARK * bottom_fit(best) + EQUIVALENT_ABS
    near = sorted((bottom_fit(r), k) for k, r in enumerate(reach))
    for _, k in [x for x in near if x[0] <= cut][:candidates]:
        r = reach[k]
        if r["section"].name not in {b.name for b, _ in bases}:
            bases.append((r["section"], r["shift"]))
    return bases


#: Bases whose best coarse start explains the points worse than VARIANT_PRUNE_RATIO x the best
#: base's + VARIANT_PRUNE_ABS (m) get no fine fit: a scale fit on four times the points moves a
#: residual by a fraction of a mm, and the bases the choice is between are within 10-30 %.
VARIANT_PRUNE_RATIO = 1.5
VARIANT_PRUNE_ABS = 0.0005


def _coarse_start(coarse: np.ndarray, base: GirderSection, shift0: np.ndarray, starts: set[float],
                  max_depth: float | None) -> tuple[float, float]:
    """``(residual, depth scale)`` of the best of the scale fits of ``base`` on the ``coarse``
    points started at each depth scale of ``starts``."""
    tries = []
    for sd0 in sorted(starts):
        sw, sd, shift = fit_scale(coarse, base, shift0, start_depth_scale=sd0, max_depth=max_depth,
                                  iterations=12)
        res, _, _ = match_section(coarse, scaled_section(base, sw, sd), iterations=0, shift=shift)
        tries.append((res, sd0))
    return min(tries)


def _fine_fit(points2d: np.ndarray, base: GirderSection, shift0: np.ndarray, sd0: float,
              max_depth: float | None) -> dict:
    """The scale fit of ``base`` on all the points from depth scale ``sd0``, scored like
    :func:`match_section` (``residual``, ``inliers``) and by :func:`_shape_score` (``shape``)."""
    sw, sd, shift = fit_scale(points2d, base, shift0, start_depth_scale=sd0, max_depth=max_depth)
    scaled = scaled_section(base, sw, sd)
    residual, shift, inliers = match_section(points2d, scaled, iterations=2, shift=shift)
    return dict(base=base, sw=sw, sd=sd, shift=shift, residual=residual, inliers=inliers,
                depth=scaled.depth, shape=_shape_score(points2d, scaled, shift))


def _variant_candidates(points2d: np.ndarray, bases: list[tuple[GirderSection, np.ndarray]],
                        known_depth: float | None, depths: tuple[float, ...] = (), *,
                        grid_first: bool = True, floor: float = np.inf, depth_tolerance: float = 0.0) -> list[dict]:
    """The scaled fit of every base section (with its catalogue shift), started at scale 1, at the
    depth the context gives (the points often do not see the top), at ``depths`` and, for the
    first base (``grid_first``), at the best of a grid of depth scales
    (:func:`_depth_scale_start`): every start on COARSE_POINTS points (:func:`_coarse_start`),
    the best one continued on all (:func:`_fine_fit`) for the bases whose coarse residual is
    within :data:`VARIANT_PRUNE_RATIO` of the best (and of ``floor``, another base's)."""
    max_depth = _room_limit(known_depth, depth_tolerance)
    coarse = points2d[:COARSE_POINTS]
    targets = tuple(depths) + ((known_depth,) if known_depth else ())
    starts = []
    for k, (base, shift0) in enumerate(bases):
        tried = {1.0} | {t / base.depth for t in targets}
        if k == 0 and grid_first:
            tried.add(_depth_scale_start(coarse[:COARSE_POINTS // 2], base, shift0, max_depth))
        starts.append(_coarse_start(coarse, base, shift0, tried, max_depth))
    cut = VARIANT_PRUNE_RATIO * min([floor] + [r for r, _ in starts]) + VARIANT_PRUNE_ABS
    return [dict(_fine_fit(points2d, base, shift0, sd0, max_depth), coarse=res)
            for (base, shift0), (res, sd0) in zip(bases, starts) if res <= cut]


def _variant_choice(fits: list[dict], known_depth: float | None, visible_depth: float = np.inf) -> dict:
    """The fit whose base the points are a variant of: the best shape score plus the room it
    leaves under the slab (shallower than the context depth less a haunch costs
    CONTEXT_SHALLOWER_WEIGHT per m, and :func:`room_cost` when its top is not seen, as in
    :func:`rank_sections`); among fits scored alike (:data:`VARIANT_SHAPE_TIE`) the least scaled
    (a variant changes its section a little)."""
    def score(f: dict) -> float:
        room = 0.0 if known_depth is None else max(0.0, known_depth - VARIANT_HAUNCH - f["depth"])
        return f["shape"] + CONTEXT_SHALLOWER_WEIGHT * room + room_cost(f["depth"], visible_depth, known_depth)

    top = min(score(f) for f in fits)
    alike = [f for f in fits if score(f) <= VARIANT_SHAPE_TIE * top]
    return min(alike, key=lambda f: (max(abs(np.log(f["sw"])), abs(np.log(f["sd"]))), score(f)))


def fit_variant(points2d: np.ndarray, ranked: list[dict], catalogue: Iterable[GirderSection], *,
                known_depth: float | None = None, preferred: Iterable[str] = (),
                candidates: int = FINE_CANDIDATES, visible_depth: float = np.inf,
                depth_tolerance: float = 0.0) -> VariantFit | None:
    """The best scaled outline of the ``candidates`` best-ranked sections (the preferred ones and
    the best's family neighbours that reach its depth, :func:`_variant_bases`), or None when the
    best catalogue section ``ranked[0]`` is as good: a variant must be scaled by more than
    :data:`VARIANT_MIN_SCALE` and explain the points clearly better (:data:`VARIANT_GAIN`), or no
    worse when the catalogue section is deeper than the room the context gives (slab soffit above
    the girder soffit + :data:`VARIANT_DEPTH_SLACK`).  Family-aware: the base is chosen by shape
    (:func:`_variant_choice`), a preferred section's family wins when it explains the points about
    as well, and the variant is named after its base."""
    if not ranked:
        return None
    cat = tuple(catalogue)
    preferred = set(preferred)
    best = ranked[0]
    # the best section's scaled fit gives the girder's depth; the other bases start there (the
    # context depth may include a haunch, and a fit started far off stops in a local minimum)
    first = _variant_candidates(points2d, [(best["section"], best["shift"])], known_depth,
                                depth_tolerance=depth_tolerance)
    # the points seldom see a girder's top: a catalogue section deeper than the room under the
    # slab is no match, and a variant that explains the points no worse (and fits) is taken
    misfit = known_depth is not None and best["section"].depth > _room_limit(known_depth, depth_tolerance)
    if not misfit and max(abs(first[0]["sw"] - 1.0), abs(first[0]["sd"] - 1.0)) <= VARIANT_MIN_SCALE:
        return None        # the best section, free to scale, keeps its size: the points are it
    depths = (first[0]["depth"],) + ((known_depth,) if known_depth else ())
    bases = _variant_bases(ranked, cat, preferred, candidates, depths, points2d)[1:]
    fits = first + _variant_candidates(points2d, bases, known_depth, (first[0]["depth"],), grid_first=False,
                                       floor=first[0]["coarse"], depth_tolerance=depth_tolerance)
    fits = [f for f in fits if max(abs(f["sw"] - 1.0), abs(f["sd"] - 1.0)) > VARIANT_MIN_SCALE]
    if not fits:
        return None
    top = _variant_choice(fits, known_depth, visible_depth)
    # the span's section (or else its family) wins when it explains the points about as well
    alike = [f for f in fits if f["residual"] <= EQUIVALENT_RATIO * top["residual"] + EQUIVALENT_ABS]
    liked = ([f for f in alike if f["base"].name in preferred]
             or [f for f in alike if f["base"].family in {s.family for s in cat if s.name in preferred}])
    f = _variant_choice(liked, known_depth, visible_depth) if liked else top
    if not (f["residual"] < VARIANT_GAIN * best["residual"] or (misfit and f["residual"] <= best["residual"])):
        return None
    return VariantFit(base=f["base"],
                      section=scaled_section(f["base"], f["sw"], f["sd"], f"{f['base'].name} (variant)"),
                      width_scale=f["sw"], depth_scale=f["sd"], residual=f["residual"],
                      inliers=f["inliers"], shift=f["shift"], shape=f["shape"],
                      runner_up=_runner_up(fits, f))


def _runner_up(fits: list[dict], chosen: dict) -> tuple[str, float] | None:
    """The other base with the best shape score and that score (the evidence of the choice)."""
    others = [f for f in fits if f["base"].name != chosen["base"].name]
    if not others:
        return None
    r = min(others, key=lambda f: f["shape"])
    return r["base"].name, r["shape"]


#: A variant scales its section's outline up as a whole, so its flanges' heights scale with its
#: depth; the members of a family (SY, WF, BT) share their bottom bulb or flange and differ in the
#: web height.  So the vertical scale of the girder's lower part (the flange, seen whole even from
#: one side) and its depth tell which member it is (a variant) of: the one whose depth times that
#: scale is the girder's (:func:`_family_member`).  It decides when the girder's points reach
#: FAMILY_SEEN x its depth (a strip of web or the bulb alone do not) and the depth is bounded (the
#: room under the slab, or its top seen); FAMILY_LOW_POINTS of the points below half the visible
#: depth are fitted.
FAMILY_SEEN = 0.6
FAMILY_LOW_POINTS = 600
#: The flange scale is observed only when scaling the fitted lower part by FAMILY_PROBE up or down
#: raises its residual by FAMILY_SENSITIVITY (m) at least: scanned from below, a bulb's upward
#: faces are hidden and its soffit and vertical sides do not fix its height (flat to 0.2 mm).
FAMILY_PROBE = 0.05
FAMILY_SENSITIVITY = 0.0005
#: A member's consistency is |log(girder depth / (its depth x the flange scale))|; when the runner-up's
#: is within this of the best's the choice is weak (flag ``girder_family_margin_small``): the
#: neighbours of a family are 6-14 % apart in depth, so the evidence is half of that at most.
FAMILY_MARGIN_SMALL = 0.015


def _family_member(points2d: np.ndarray, section: GirderSection, depth: float, shift: np.ndarray,
                   cat: tuple[GirderSection, ...]) -> tuple[GirderSection, float, dict] | None:
    """The member of ``section``'s family that points of a girder ``depth`` deep are (a variant
    of): every member a scale within :data:`VARIANT_SCALE_RANGE` takes to ``depth`` is fitted
    to the points of the lower part (its scales free); of those that explain them about as well
    as the best (EQUIVALENT_RATIO), the one whose flange scale times its depth is nearest
    ``depth``.  Returns ``(member, its flange scale, evidence properties)`` or None (too few
    low points, the family has one member here, or the points do not fix the flange's height:
    :data:`FAMILY_SENSITIVITY`)."""
    lo, hi = VARIANT_SCALE_RANGE
    members = [c for c in cat if c.family == section.family and c.has_profile and lo <= depth / c.depth <= hi]
    low = points2d[points2d[:, 1] <= 0.5 * float(np.quantile(points2d[:, 1], 0.98))][:FAMILY_LOW_POINTS]
    if len(members) < 2 or len(low) < 50:
        return None
    fits = []
    for c in members:
        sw, sd, sh = fit_scale(low, c, shift)
        unit = _outline_segments(_section_key(c))
        res = [_trimmed_mean(outline_distance(low + sh, _scaled_segments(unit, sw, sd * f), closest=False)[0])
               for f in (1.0, 1.0 - FAMILY_PROBE, 1.0 + FAMILY_PROBE)]
        if min(res[1:]) - res[0] < FAMILY_SENSITIVITY:
            continue                          # this outline's lower part does not fix the scale
        fits.append((abs(float(np.log(depth / (c.depth * sd)))), res[0], sd, c))
    if not fits:
        return None
    cut = EQUIVALENT_RATIO * min(f[1] for f in fits) + EQUIVALENT_ABS
    ok = sorted((f for f in fits if f[1] <= cut), key=lambda f: (f[0], f[3].depth))
    misfit, _, sd, member = ok[0]
    margin = ok[1][0] - misfit if len(ok) > 1 else float("inf")
    evidence = dict(FamilyFlangeScale=sd, FamilyDepthMisfit=misfit, FamilyMargin=margin,
                    FamilyRunnerUp=ok[1][3].name if len(ok) > 1 else "")
    return member, sd, evidence


def _family_check(points2d: np.ndarray, variant: VariantFit | None, best: dict, m: "_Measures",
                  known_depth: float | None, cat: tuple[GirderSection, ...], flags: list[str],
                  depth_tolerance: float = 0.0) -> tuple[VariantFit | None, dict, dict]:
    """The girder's choice (``variant`` when not None, else the catalogue ``best``) checked
    against its family (:func:`_family_member`): when another member explains the flange and the
    depth, the girder is refitted as that member (exact when its scales stay within
    :data:`VARIANT_MIN_SCALE`, else a variant of it) if that explains the points nearly as well.
    Returns ``(variant, best, evidence properties)``; ``flags`` gets ``girder_family_margin_small``."""
    sec = variant.base if variant is not None else best["section"]
    depth = variant.section.depth if variant is not None else sec.depth
    shift = variant.shift if variant is not None else best["shift"]
    residual = variant.residual if variant is not None else best["residual"]
    if m.depth < FAMILY_SEEN * depth or (known_depth is None and m.depth < depth - ROOM_UNSEEN):
        return variant, best, {}
    found = _family_member(points2d, sec, depth, shift, cat)
    if found is None:
        return variant, best, {}
    member, flange_scale, evidence = found
    if evidence["FamilyMargin"] < FAMILY_MARGIN_SMALL:
        flags.append("girder_family_margin_small")
    if member.name == sec.name:
        return variant, best, evidence
    max_depth = _room_limit(known_depth, depth_tolerance)
    f = _fine_fit(points2d, member, shift, depth / member.depth, max_depth)
    if f["residual"] > EQUIVALENT_RATIO * residual + EQUIVALENT_ABS:
        return variant, best, evidence
    evidence["FamilyReplaced"] = sec.name
    if max(abs(f["sw"] - 1.0), abs(f["sd"] - 1.0)) <= VARIANT_MIN_SCALE:
        r, sh, inl = match_section(points2d, member, shift=f["shift"])
        return None, {"section": member, "residual": r, "shift": sh, "inliers": inl, "score": r}, evidence
    v = VariantFit(base=member, section=scaled_section(member, f["sw"], f["sd"], f"{member.name} (variant)"),
                   width_scale=f["sw"], depth_scale=f["sd"], residual=f["residual"], inliers=f["inliers"],
                   shift=f["shift"], shape=f["shape"], runner_up=(sec.name, float("nan")))
    return v, best, evidence


@dataclass(frozen=True)
class GirderContext:
    """Facts other fitters know about one girder, all optional.

    ``span_length``: its span between the supports (m); ``depth``: slab soffit above the girder's
    bottom face (m; settles sections that differ only in their hidden top); ``preferred_sections``:
    section names to prefer (e.g. the section most girders of the span matched); ``slab`` /
    ``span_index``: the deck slab and the span the girder is under (the span vote groups by them).
    """

    span_length: float | None = None
    depth: float | None = None
    depth_tolerance: float = 0.0
    preferred_sections: tuple[str, ...] = ()
    slab: str | None = None
    span_index: int | None = None


def _positive(val: float | None) -> float | None:
    return float(val) if val is not None and val > 0 else None


def fit_girder(cluster: Cluster, *, max_edge: float | None = None,
               slices: int = TWIN_DEFAULTS.girder_slices,
               context: GirderContext | None = None,
               catalogue: Iterable[GirderSection] | None = None, tolerance: float = 0.08,
               min_inliers: float = 0.8) -> Element:
    """Fit one girder cluster (one girder of one span); see the module docstring.

    ``max_edge``: hull boundary length (m) for the fallback slices; ``slices``: fallback slice count;
    ``context``: optional facts from other fitters (:class:`GirderContext`): ``span_length``,
    ``depth`` (ignored when the girder is seen deeper than that) and ``preferred_sections`` (taken
    when one explains the points within 1.5 x the best residual + 2 mm, flag
    ``girder_preferred_section``);
    ``catalogue``: sections to match (default: the shipped catalogue; those without profiles are
    skipped); ``tolerance``: largest mean match residual (m) accepted; ``min_inliers``: smallest
    share of the points that must lie within 3 cm of the section outline.  Both must hold: the mean
    alone is weak (a 1 x 1 m box beam sits 6.0 cm from WF36G on average, yet only 53 % of its
    points are on the WF outline; true matches have 95-100 %).
    Returns an Element of kind ``"girder"``: one Extrusion of the matched section, or per-slice
    Extrusions with flag ``girder_catalogue_fallback``.  Raises FitError for too few or degenerate points.
    """
    g = _prepare(cluster, slices, tolerance, context)
    fr, m, s, sx, sy, sec_pts, match_pts = g.frame, g.m, g.s, g.sx, g.sy, g.sec_pts, g.match_pts
    span, known_depth, flags, length = g.span, g.known_depth, g.flags, g.length
    context = context or GirderContext()
    cat = tuple(load_catalogue() if catalogue is None else catalogue)
    common = dict(depth=m.depth, bottom_flange_width=m.bottom_flange_width,
                  span_length=span, known_depth=known_depth, depth_tolerance=g.depth_tolerance)
    ranked = _rank_coarse_to_fine(match_pts, cat, common)
    preferred = {str(n) for n in context.preferred_sections}
    if preferred and ranked and ranked[0]["section"].name not in preferred:
        ranked, taken = _prefer(ranked, match_pts, cat, common, preferred)
        if taken:
            flags.append("girder_preferred_section")
    best = ranked[0] if ranked else None
    pset = {"Length": length, "Slope": fr.slope, "BottomFlangeWidth": m.bottom_flange_width,
            "Depth": m.depth, "SpanLength": span}
    variant = fit_variant(match_pts, ranked, cat, known_depth=known_depth, preferred=preferred,
                          visible_depth=m.depth, depth_tolerance=g.depth_tolerance)
    if best is not None and best["section"].name in preferred:
        # the span's section explains the points: a girder seen poorly (clutter, a strip of its
        # bottom flange) takes it rather than falling back to slices of what little was seen
        min_inliers = min(min_inliers, PREFERRED_MIN_INLIERS)
    if variant is not None and not (variant.residual <= tolerance and variant.inliers >= min_inliers):
        variant = None
    evidence: dict = {}
    if variant is not None or (best is not None and best["residual"] <= tolerance and best["inliers"] >= min_inliers):
        variant, best, evidence = _family_check(match_pts, variant, best, m, known_depth, cat, flags,
                                                 g.depth_tolerance)
        pset.update(evidence)
    if variant is not None and variant.residual <= tolerance and variant.inliers >= min_inliers:
        solid = _placed_section(variant.section, fr, m, variant.shift, s, sx, sy, pset)
        pset.update(_variant_properties(variant, best))
        flags.append("girder_approximate_section")
        return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=[solid],
                       psets={KINDS["girder"].element_pset: pset}, flags=flags)
    if best is not None and best["residual"] <= tolerance and best["inliers"] >= min_inliers:
        solid = _placed_section(best["section"], fr, m, best["shift"], s, sx, sy, pset)
        pset.update(_match_properties(best, ranked))
        return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=[solid],
                       psets={KINDS["girder"].element_pset: pset}, flags=flags)
    solids, props = _fallback_slices(cluster, fr, m, s, sec_pts, slices, max_edge, flags)
    pset.update(GirderType="unmatched", Family="",
                MatchResidual=best["residual"] if best else float("nan"),
                MatchInlierFraction=best["inliers"] if best else 0.0,
                Source="stacked hull slices (no catalogue section within tolerance)",
                NearestSection=best["section"].name if best else "")
    return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=solids,
                   slice_properties=props, psets={KINDS["girder"].element_pset: pset}, flags=flags)


@dataclass
class _Prepared:
    """A girder cluster's points in its frame and what is measured before any matching."""

    frame: GirderFrame
    m: _Measures
    s: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    sec_pts: np.ndarray            # (N, 2) relative to the soffit centre
    match_pts: np.ndarray          # the order-free subset matched
    length: float
    span: float
    known_depth: float | None      # None when the girder is seen deeper than the context allows
    flags: list[str]
    depth_tolerance: float = 0.0   # how far the context depth's estimate scatters (m)


def _prepare(cluster: Cluster, slices, tolerance: float, context: GirderContext | None) -> _Prepared:
    """The frame, the measures and the matched points of a girder cluster (FitError when it is
    too small, not elongated or flat)."""
    pts = _girder_points(cluster, slices, tolerance)
    try:
        fr = girder_frame(pts)
    except FitError as exc:
        raise FitError(f"girder {cluster.name!r}: {exc.message}", where=cluster.where,
                       hint="is this cluster really one girder of one span?") from None
    rel = pts - fr.c
    s = rel @ fr.t
    sx, sy = rel @ fr.h, rel @ fr.v
    if np.ptp(sy) < 0.05:
        raise FitError(f"girder {cluster.name!r} has no depth ({np.ptp(sy):.3f} m): only a flat "
                       "surface was scanned", where=cluster.where, hint="the cluster is degenerate")
    m = _measure(sx, sy, s)
    length = float(s.max()) - float(s.min())
    context = context or GirderContext()
    known_depth = _positive(context.depth)
    flags: list[str] = []
    tol = max(0.0, float(context.depth_tolerance))
    if known_depth is not None and m.depth > known_depth + CONTEXT_DEPTH_SLACK + tol:
        # the girder is seen deeper than the context allows: the slab soffit estimate is off
        known_depth = None
        flags.append("girder_context_depth_ignored")
    sec_pts = np.column_stack([sx - m.x0, sy - m.y0])
    match_pts = sec_pts[stable_sample(sec_pts, MATCH_POINTS, salt=12345)]   # order-free subset
    return _Prepared(frame=fr, m=m, s=s, sx=sx, sy=sy, sec_pts=sec_pts, match_pts=match_pts,
                     length=length, span=_positive(context.span_length) or length,
                     known_depth=known_depth, flags=flags, depth_tolerance=tol if known_depth is not None else 0.0)


#: A girder seen over at least this share of its section's depth is seen whole: its own fit
#: (type and scales) stands; a girder seen less takes its span's section when that explains it.
WHOLE_SHARE = 0.9
#: A partly seen girder whose scales are off its span's by more than this takes the span's
#: (half a percent: 1 cm of a 2 m section's depth, the goal's size).
SPAN_SCALE_TOLERANCE = 0.005


@dataclass(frozen=True)
class SpanSection:
    """The section the girders of one span share (girders of a span are normally one type): the
    catalogue section ``name``, scaled by ``width_scale`` across and ``depth_scale`` up about its
    soffit centre when they are a manufacturer's variant of it."""

    name: str
    width_scale: float = 1.0
    depth_scale: float = 1.0

    @property
    def exact(self) -> bool:
        return self.width_scale == 1.0 and self.depth_scale == 1.0

    def base(self, catalogue: Iterable[GirderSection] | None = None) -> GirderSection:
        """The catalogue section ``name``."""
        return next(s for s in (load_catalogue() if catalogue is None else catalogue) if s.name == self.name)

    def section(self, catalogue: Iterable[GirderSection] | None = None) -> GirderSection:
        """The section placed: the catalogue one, or its outline scaled ("<name> (variant)")."""
        base = self.base(catalogue)
        if self.exact:
            return base
        return scaled_section(base, self.width_scale, self.depth_scale, f"{base.name} (variant)")

    def differs(self, other: "SpanSection") -> bool:
        """Another type, or scales off by more than :data:`SPAN_SCALE_TOLERANCE`."""
        return (self.name != other.name or abs(self.width_scale - other.width_scale) > SPAN_SCALE_TOLERANCE
                or abs(self.depth_scale - other.depth_scale) > SPAN_SCALE_TOLERANCE)


def girder_section_of(el: Element) -> SpanSection | None:
    """The :class:`SpanSection` a fitted girder element was placed with (None when unmatched)."""
    p = el.psets.get(KINDS["girder"].element_pset, {})
    name = p.get("GirderType")
    if not name or name == "unmatched":
        return None
    return SpanSection(str(name), float(p.get("WidthScale", 1.0)), float(p.get("DepthScale", 1.0)))


def visible_share(el: Element) -> float:
    """How much of its section's depth a matched girder's points show (visible depth over the
    section's depth, 0.05-1): a girder seen whole tells its type, one seen only by its bottom
    flange (closely spaced girders scanned from one side) hardly does."""
    props = el.psets.get(KINDS["girder"].element_pset, {})
    depth = props.get("VariantDepth", props.get("CatalogueDepth"))
    seen = props.get("Depth")
    if not depth or seen is None:
        return 1.0
    return float(np.clip(seen / depth, 0.05, 1.0))


def span_geometry(name: str, elements: list[Element]) -> SpanSection:
    """The geometry of the span's section ``name``: the scales of the girders placed as ``name``
    (``elements``), each weighted by its :func:`visible_share`, the ones seen whole alone when
    there are such (a strip of web scales freely), as weighted medians."""
    secs = [(girder_section_of(e), visible_share(e)) for e in elements]
    secs = [(sec, w) for sec, w in secs if sec is not None and sec.name == name]
    whole = [(sec, w) for sec, w in secs if w >= WHOLE_SHARE]
    secs = whole or secs
    if not secs:
        return SpanSection(name)
    w = np.array([x for _, x in secs])

    def wmedian(v: np.ndarray) -> float:
        o = np.argsort(v, kind="stable")
        c = np.cumsum(w[o])
        return float(v[o][int(np.searchsorted(c, 0.5 * c[-1]))])

    sw = wmedian(np.array([sec.width_scale for sec, _ in secs]))
    sd = wmedian(np.array([sec.depth_scale for sec, _ in secs]))
    return SpanSection(name, sw, sd)


def span_family_margin(elements: list[Element]) -> float | None:
    """The evidence of a span's choice within its family: the mean (weighted by
    :func:`visible_share`) of its girders' ``FamilyMargin`` (the runner-up member's depth misfit
    less the chosen one's, :func:`_family_member`), None when no girder has one.  The girders of
    a span share one type, so their evidence adds up: one girder's small margin is a weak vote,
    a span's is a weak type."""
    pset = KINDS["girder"].element_pset
    pairs = [(float(e.psets[pset]["FamilyMargin"]), visible_share(e)) for e in elements
             if np.isfinite(e.psets.get(pset, {}).get("FamilyMargin", np.nan))]
    if not pairs:
        return None
    m, w = np.array(pairs).T
    return float((m * w).sum() / w.sum())


def fit_girder_to_span(cluster: Cluster, span: SpanSection, own: Element, *,
                       context: GirderContext | None = None, max_edge: float | None = None,
                       slices: int = TWIN_DEFAULTS.girder_slices, tolerance: float = 0.08,
                       catalogue: Iterable[GirderSection] | None = None) -> Element | None:
    """``cluster`` placed with its span's section ``span`` (type and scales), or None when that
    does not explain its points nearly as well as its own fit ``own`` (residual within
    EQUIVALENT_RATIO x own + EQUIVALENT_ABS, inliers within EQUIVALENT_INLIERS; for an unmatched
    girder within ``tolerance`` and PREFERRED_MIN_INLIERS) or is deeper than the room under the
    slab allows (the context depth + CONTEXT_DEPTH_SLACK).  A girder seen by its bottom flange and
    a strip of web fits many sections alike: the span's, which the girders seen whole support,
    gives it their type and geometry.  Flag ``girder_span_section``."""
    g = _prepare(cluster, slices, tolerance, context)
    sec = span.section(catalogue)
    if g.known_depth is not None and sec.depth > g.known_depth + CONTEXT_DEPTH_SLACK + g.depth_tolerance:
        return None
    residual, shift, inliers = match_section(g.match_pts, sec)
    p = own.psets.get(KINDS["girder"].element_pset, {})
    if girder_section_of(own) is None:
        ok = residual <= tolerance and inliers >= PREFERRED_MIN_INLIERS
    else:
        own_res, own_inl = float(p.get("MatchResidual", 0.0)), float(p.get("MatchInlierFraction", 1.0))
        ok = (residual <= min(tolerance, EQUIVALENT_RATIO * own_res + EQUIVALENT_ABS)
              and inliers >= min(own_inl - EQUIVALENT_INLIERS, 0.95))
    if not ok:
        return None
    pset = {"Length": g.length, "Slope": g.frame.slope, "BottomFlangeWidth": g.m.bottom_flange_width,
            "Depth": g.m.depth, "SpanLength": g.span}
    solid = _placed_section(sec, g.frame, g.m, shift, g.s, g.sx, g.sy, pset)
    match = {"section": sec, "residual": residual, "inliers": inliers, "shift": shift}
    flags = g.flags + ["girder_span_section"]
    if span.exact:
        pset.update(_match_properties(match, [match]))
    else:
        base = span.base(catalogue)
        v = VariantFit(base=base, section=sec, width_scale=span.width_scale, depth_scale=span.depth_scale,
                       residual=residual, inliers=inliers, shift=shift)
        base_residual = match_section(g.match_pts, base, iterations=3, shift=shift)[0]
        pset.update(_variant_properties(v, {"section": base, "residual": base_residual}))
        flags.append("girder_approximate_section")
    pset.update(FormerGirderType=str(p.get("GirderType", "")), FormerMatchResidual=float(p.get("MatchResidual", np.nan)))
    return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=[solid],
                   psets={KINDS["girder"].element_pset: pset}, flags=flags)


def _girder_points(cluster: Cluster, slices, tolerance: float) -> np.ndarray:
    """The cluster's finite points (N, 3) after the checks of fit_girder's arguments."""
    where = cluster.where
    pts = np.asarray(cluster.points, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < MIN_POINTS:
        raise FitError(f"girder {cluster.name!r} has only {len(pts)} points; at least {MIN_POINTS} are "
                       "needed to fit a girder", where=where, hint="check the label or the scan")
    if not isinstance(slices, (int, np.integer)) or slices < 1:
        raise FitError(f"girder {cluster.name!r}: slices must be a positive integer, got {slices!r}",
                       where=where)
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise FitError(f"girder tolerance must be a positive number of metres, got {tolerance!r}",
                       where=where)
    return pts


def _rank_coarse_to_fine(match_pts: np.ndarray, cat: tuple[GirderSection, ...], common: dict
                         ) -> list[dict]:
    """:func:`rank_sections` of every candidate on a small subsample, the best few on all of
    ``match_pts``."""
    ranked = rank_sections(match_pts[:COARSE_POINTS], catalogue=cat, iterations=COARSE_ITERATIONS,
                           **common)
    if len(match_pts) > COARSE_POINTS and len(ranked) > 1:
        # the best few again on more points, their ICP started where the coarse one ended
        fine = rank_sections(match_pts, catalogue=[r["section"] for r in ranked[:FINE_CANDIDATES]],
                             shifts={r["section"].name: r["shift"] for r in ranked},
                             iterations=FINE_ITERATIONS, **common)
        # the rest keep their coarse scores, after the fine ones: the variant fit looks among
        # them for sections the depth terms ranked low but a scale takes to the girder's depth
        ranked = fine + ranked[FINE_CANDIDATES:]
    return ranked


def _prefer(ranked: list[dict], match_pts: np.ndarray, cat: tuple[GirderSection, ...], common: dict,
            preferred: set[str]) -> tuple[list[dict], bool]:
    """``ranked`` with a preferred section first when it explains the points nearly as well as
    the best (the visible part of sections of one family is often identical), and whether one was."""
    fits = rank_sections(match_pts, catalogue=[sec for sec in cat if sec.name in preferred],
                         shifts={ranked[0]["section"].name: ranked[0]["shift"]}, **common)
    for r in fits:
        if (r["residual"] <= 1.5 * ranked[0]["residual"] + 0.002
                and r["inliers"] >= min(ranked[0]["inliers"] - 0.02, 0.95)):
            return [r] + [q for q in ranked if q["section"].name != r["section"].name], True
    return ranked, False


def _placed_section(sec: GirderSection, fr: GirderFrame, m: _Measures, shift: np.ndarray, s: np.ndarray,
                    sx: np.ndarray, sy: np.ndarray, pset: dict) -> Extrusion:
    """The matched section's extrusion, placed exactly (:func:`refine_placement`) between the
    girder's ends; ``pset`` gets its Length and Slope."""
    off = np.array([m.x0, m.y0]) - shift       # soffit centre in the section plane
    s_mid = 0.5 * (float(s.min()) + float(s.max()))
    a, b = refine_placement(sec, s - s_mid, np.column_stack([sx, sy]) - off)

    def soffit_centre(st: float) -> np.ndarray:
        o = off + a + b * (st - s_mid)
        return fr.c + st * fr.t + o[0] * fr.h + o[1] * fr.v

    s0, s1 = _girder_ends(sec, s, np.column_stack([sx, sy]) - off, a, b, s_mid)
    start, end = soffit_centre(s0), soffit_centre(s1)
    axis = end - start
    length = float(np.linalg.norm(axis))
    t_axis = axis / length
    h_axis = np.cross([0.0, 0.0, 1.0], t_axis)
    h_axis /= np.linalg.norm(h_axis)
    pset.update(Length=length, Slope=float(t_axis[2] / np.hypot(t_axis[0], t_axis[1])))
    ring = np.asarray(sec.profile, dtype=np.float64)
    if polygon_area(ring) < 0:
        ring = ring[::-1]
    prof = Profile(kind="polygon", points=ring, name=sec.name)
    return Extrusion(profile=prof, origin=start, x_axis=h_axis, z_axis=t_axis, depth=length)


def _match_properties(best: dict, ranked: list[dict]) -> dict:
    sec: GirderSection = best["section"]
    return dict(GirderType=sec.name, Family=sec.family, SectionMatch="exact", MatchResidual=best["residual"],
                MatchInlierFraction=best["inliers"],
                Source=sec.source, CatalogueDepth=sec.depth,
                RunnerUp=ranked[1]["section"].name if len(ranked) > 1 else "",
                RunnerUpResidual=ranked[1]["residual"] if len(ranked) > 1 else float("nan"))


def _variant_properties(v: VariantFit, best: dict) -> dict:
    """The properties of a girder placed as a variant: named after its base section, flagged
    approximate, with the scales, the residuals and the runner-up base as numbers."""
    props = dict(GirderType=v.base.name, Family=v.base.family, SectionMatch="approximate",
                 MatchResidual=v.residual, MatchInlierFraction=v.inliers, Source=v.base.source,
                 CatalogueDepth=v.base.depth, VariantOf=v.base.name, WidthScale=v.width_scale,
                 DepthScale=v.depth_scale, VariantDepth=v.section.depth,
                 DepthResidual=v.section.depth - v.base.depth, VariantShapeResidual=v.shape,
                 CatalogueResidual=best["residual"], CatalogueSection=best["section"].name)
    if v.runner_up is not None:
        props.update(VariantRunnerUp=v.runner_up[0], VariantRunnerUpShapeResidual=v.runner_up[1])
    return props


def _fallback_slices(cluster: Cluster, fr: GirderFrame, m: _Measures, s: np.ndarray, sec_pts: np.ndarray,
                     slices: int, max_edge: float | None, flags: list[str]
                     ) -> tuple[list[Extrusion], list[dict]]:
    """Stacked slices of the measured section along the axis (no section matched) and their
    properties; ``flags`` gets ``girder_catalogue_fallback`` first (and ``girder_slice_borrowed``)."""
    s0, s1 = float(s.min()), float(s.max())
    n = int(max(1, min(slices, len(s) // MIN_SLICE_POINTS)))
    edges = np.linspace(s0, s1, n + 1)
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, n - 1)
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(n + 1))
    rings: list[np.ndarray | None] = []
    counts = []
    for i in range(n):
        sel = order[bounds[i]:bounds[i + 1]]
        counts.append(len(sel))
        ring = None
        if len(sel) >= MIN_SLICE_POINTS:
            try:
                ring = section_polygon(sec_pts[sel], max_edge=max_edge, what=f"girder slice {i}").ring
            except FitError:
                ring = None
        rings.append(ring)
    valid = [i for i, r in enumerate(rings) if r is not None]
    if not valid:
        raise FitError(f"girder {cluster.name!r}: no catalogue section fits and no slice has an "
                       "outline", where=cluster.where, hint="use fewer slices")
    flags.insert(0, "girder_catalogue_fallback")
    solids, props = [], []
    origin0 = fr.c + m.x0 * fr.h + m.y0 * fr.v
    for i in range(n):
        src = i if rings[i] is not None else min(valid, key=lambda j: (abs(j - i), j))
        if src != i and "girder_slice_borrowed" not in flags:
            flags.append("girder_slice_borrowed")
        prof = Profile(kind="polygon", points=rings[src], name=f"{cluster.name} slice {i}")
        solids.append(Extrusion(profile=prof, origin=origin0 + edges[i] * fr.t, x_axis=fr.h,
                                z_axis=fr.t, depth=float(edges[i + 1] - edges[i])))
        props.append({"Area": float(prof.area), "Length": float(edges[i + 1] - edges[i]),
                      "PointCount": int(counts[i]), "Station": float(edges[i] - s0)})
    return solids, props

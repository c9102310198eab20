"""Girder fitter (Lu & Brilakis, section 3.4.4): catalogue template matching, or stacked slices.

The paper picks the precast section from three scalars (span length, bottom flange width, web
depth).  Here the measured cross-section itself is matched:

1. **Axis**: the horizontal direction is the principal direction of the XY projection; the slope is
   a robust line through the soffit (lowest points per station), so a one-sided scan does not tilt
   the axis.  The frame is ``t`` along the girder, ``h`` horizontal across, ``v = t x h`` up.
2. **Measures**: the soffit level (a robust mode of the lowest band), the bottom flange width (extent
   of the points in the lowest 10 cm), the visible depth (soffit to the highest points; the girder
   top is hidden under the slab) and the length along the axis (or ``context["span_length"]``).
3. **Matching**: all points, projected into the cross-section plane relative to the soffit centre,
   are compared with every catalogue outline (densely sampled, a cKDTree each): a translation-only
   ICP (a few steps) and then the trimmed mean point-to-outline distance (the lowest 90 %, robust
   to clutter) is the match residual.  Hidden parts cost nothing, so a scan of one side only, or of
   the soffit and one web, still matches.  Ties between sections that agree on the visible part
   (BT-54/63/72 share their lower 1.2 m) are broken by a depth term - the web of a candidate should
   be visible up to its top (the top flange may hide under the slab): a web top more than 5 cm above
   the highest visible point costs 0.05 m per m; when the context gives the depth (slab soffit
   above the girder soffit) that replaces it: deeper than it + 2 cm costs 0.5 m per m, shallower
   (a haunch) 0.05 m per m - and a weak span-to-depth plausibility term (outside 10-30: 2 mm per
   unit).
4. The best section within ``tolerance`` (mean residual, m) is placed at the start bottom-middle point
   and extruded to the end point along the axis.  Otherwise stacked slices of the measured section
   along the axis (``girder_catalogue_fallback``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Iterable, Mapping

import numpy as np
from scipy.spatial import cKDTree

from ..catalogue import GirderSection, load_catalogue
from ..clusters import Cluster
from ..errors import FitError
from ..model import Element, Extrusion, Profile
from .shape_features import ring_area, section_polygon

#: Fewest points a girder cluster may have.
MIN_POINTS = 200
#: Points used for matching (a random, reproducible subsample).
MATCH_POINTS = 4000
#: Spacing of the sampled catalogue outlines (m).
OUTLINE_SPACING = 0.005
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


def _where(cluster: Cluster) -> str:
    return cluster.source or cluster.name


@lru_cache(maxsize=256)
def _outline_tree(name: str, key: bytes) -> tuple[cKDTree, np.ndarray]:
    ring = np.frombuffer(key, dtype=np.float64).reshape(-1, 2)
    nxt = np.roll(ring, -1, axis=0)
    parts = []
    for a, b in zip(ring, nxt):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / OUTLINE_SPACING)))
        parts.append(a + np.outer(np.arange(n) / n, b - a))
    samples = np.vstack(parts)
    return cKDTree(samples), samples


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


def outline_samples(section: GirderSection) -> np.ndarray:
    """Points every 5 mm along the section's profile outline (soffit-centre frame)."""
    return _outline_tree(section.name, np.ascontiguousarray(section.profile, dtype=np.float64).tobytes())[1]


def match_section(points2d: np.ndarray, section: GirderSection, *, iterations: int = 5,
                  max_shift: float = 0.15) -> tuple[float, np.ndarray, float]:
    """Match cross-section points (soffit-centre frame) to ``section``'s outline.

    A translation-only ICP, then the trimmed mean (lowest 90 %) point-to-outline distance.  Returns
    ``(residual m, shift, inlier_fraction)``: ``points + shift`` sit on the outline, and
    ``inlier_fraction`` is the share of points within :data:`INLIER_DISTANCE` of it.
    """
    tree, samples = _outline_tree(section.name,
                                  np.ascontiguousarray(section.profile, dtype=np.float64).tobytes())
    shift = np.zeros(2)
    for _ in range(iterations):
        d, i = tree.query(points2d + shift)
        inl = d <= max(0.03, 3.0 * float(np.median(d)))
        if inl.sum() < 10:
            break
        step = (samples[i[inl]] - (points2d[inl] + shift)).mean(axis=0)
        shift = np.clip(shift + step, -max_shift, max_shift)
        if np.linalg.norm(step) < 1e-4:
            break
    d, _ = tree.query(points2d + shift)
    inliers = float(np.mean(d <= INLIER_DISTANCE))
    d = np.sort(d)
    residual = float(d[: max(1, int(0.9 * len(d)))].mean())
    return residual, shift, inliers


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


def girder_frame(points: np.ndarray) -> dict:
    """Axis frame of a girder cluster: centre ``c``, unit ``t`` (along, with slope), ``h``
    (horizontal across), ``v`` (up, perpendicular to ``t``), and the slope (rise / run)."""
    c = points.mean(axis=0)
    xy = points[:, :2] - c[:2]
    cov = xy.T @ xy / len(xy)
    w, vec = np.linalg.eigh(cov)
    d = vec[:, 1]
    if abs(d[0]) >= abs(d[1]):
        d = d if d[0] > 0 else -d
    else:
        d = d if d[1] > 0 else -d
    sh = xy @ d
    cross = xy @ np.array([-d[1], d[0]])
    run = float(np.ptp(sh))
    if run < 1.0 or run < 2.0 * float(np.ptp(cross)):
        raise FitError(f"the cluster is not elongated ({run:.2f} m long, {np.ptp(cross):.2f} m wide); "
                       "a girder runs along the span")
    # soffit line: per station the lowest band's median height
    n_bins = int(np.clip(run / 0.5, 4, 40))
    edges = np.linspace(sh.min(), sh.max(), n_bins + 1)
    idx = np.clip(np.searchsorted(edges, sh, side="right") - 1, 0, n_bins - 1)
    z = points[:, 2]
    st, zs = [], []
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(n_bins + 1))
    for b in range(n_bins):
        sel = order[bounds[b]:bounds[b + 1]]
        if len(sel) < 10:
            continue
        zb = z[sel]
        low = zb <= np.quantile(zb, 0.02) + 0.03
        st.append(float(sh[sel].mean()))
        zs.append(float(np.median(zb[low])))
    slope = _robust_line(np.array(st), np.array(zs))[1] if len(st) >= 2 else 0.0
    t = np.array([d[0], d[1], slope])
    t /= np.linalg.norm(t)
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    v = np.cross(t, h)
    return {"c": c, "t": t, "h": h, "v": v, "slope": float(slope)}


def _measure(sx: np.ndarray, sy: np.ndarray) -> dict:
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
    return {"y0": y0, "x0": float(0.5 * (xl + xr)), "bottom_flange_width": float(xr - xl),
            "depth": float(np.quantile(sy, 0.998) - y0)}


def rank_sections(points2d: np.ndarray, *, depth: float, bottom_flange_width: float,
                  span_length: float | None, catalogue: Iterable[GirderSection],
                  known_depth: float | None = None) -> list[dict]:
    """Score every catalogue section with a profile against cross-section points (soffit-centre frame).

    ``depth`` is the visible depth, ``known_depth`` the true one when another fitter knows it (the
    slab soffit above the girder).  Returns dicts (section, residual, shift, inliers, score) sorted
    by score (lower is better).
    """
    cands = [s for s in catalogue if s.has_profile]
    near = [s for s in cands
            if s.depth >= depth - 0.15 and s.depth <= depth + 0.6
            and (s.bottom_flange_width is None or abs(s.bottom_flange_width - bottom_flange_width) <= 0.25)]
    out = []
    for s in (near or cands):
        residual, shift, inliers = match_section(points2d, s)
        score = residual
        if not known_depth:
            hidden_web = web_top_height(s.profile) - depth
            score += DEPTH_WEIGHT * max(0.0, hidden_web - 0.05)
        else:
            # the girder cannot reach into the slab; it may sit on a haunch a few cm below it
            score += CONTEXT_DEEPER_WEIGHT * max(0.0, s.depth - known_depth - 0.02)
            score += CONTEXT_SHALLOWER_WEIGHT * max(0.0, known_depth - s.depth)
        if span_length:
            ratio = span_length / s.depth
            lo, hi = SPAN_DEPTH_RANGE
            score += SPAN_WEIGHT * max(0.0, lo - ratio, ratio - hi)
        out.append({"section": s, "residual": residual, "shift": shift, "inliers": inliers,
                    "score": score})
    out.sort(key=lambda r: r["score"])
    return out


def _from_context(context: Mapping[str, Any] | None, key: str) -> float | None:
    if not context:
        return None
    val = context.get(key)
    try:
        val = float(val) if val is not None else None
    except (TypeError, ValueError):
        return None
    return val if val and val > 0 else None


def fit_girder(cluster: Cluster, *, alpha: float | None = None, slices: int = 20,
               context: Mapping[str, Any] | None = None,
               catalogue: Iterable[GirderSection] | None = None, tolerance: float = 0.08,
               min_inliers: float = 0.8) -> Element:
    """Fit one girder cluster (one girder of one span); see the module docstring.

    ``alpha``: hull boundary length (m) for the fallback slices; ``slices``: fallback slice count;
    ``context``: optional facts from other fitters, read keys: ``span_length`` (m) and ``depth``
    (m, girder soffit to slab soffit: settles sections that differ only in their hidden top);
    ``catalogue``: sections to match (default: the shipped catalogue; those without profiles are
    skipped); ``tolerance``: largest mean match residual (m) accepted; ``min_inliers``: smallest
    share of the points that must lie within 3 cm of the section outline.  Both must hold: the mean
    alone is weak (a 1 x 1 m box beam sits 6.0 cm from WF36G on average, yet only 53 % of its
    points are on the WF outline; true matches have 95-100 %).
    Returns an Element of kind ``"girder"``: one Extrusion of the matched section, or per-slice
    Extrusions with flag ``girder_catalogue_fallback``.  Raises FitError for too few or degenerate points.
    """
    where = _where(cluster)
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
    try:
        fr = girder_frame(pts)
    except FitError as exc:
        raise FitError(f"girder {cluster.name!r}: {exc.message}", where=where,
                       hint="is this cluster really one girder of one span?") from None
    rel = pts - fr["c"]
    s = rel @ fr["t"]
    sx, sy = rel @ fr["h"], rel @ fr["v"]
    if np.ptp(sy) < 0.05:
        raise FitError(f"girder {cluster.name!r} has no depth ({np.ptp(sy):.3f} m): only a flat "
                       "surface was scanned", where=where, hint="the cluster is degenerate")
    m = _measure(sx, sy)
    s0, s1 = float(s.min()), float(s.max())
    length = s1 - s0
    span = _from_context(context, "span_length") or length
    known_depth = _from_context(context, "depth")
    sec_pts = np.column_stack([sx - m["x0"], sy - m["y0"]])
    if len(sec_pts) > MATCH_POINTS:
        sel = np.random.default_rng(12345).choice(len(sec_pts), MATCH_POINTS, replace=False)
        match_pts = sec_pts[sel]
    else:
        match_pts = sec_pts
    cat = tuple(load_catalogue() if catalogue is None else catalogue)
    ranked = rank_sections(match_pts, depth=m["depth"], bottom_flange_width=m["bottom_flange_width"],
                           span_length=span, catalogue=cat, known_depth=known_depth)
    best = ranked[0] if ranked else None
    pset = {"Length": length, "Slope": fr["slope"], "BottomFlangeWidth": m["bottom_flange_width"],
            "Depth": m["depth"], "SpanLength": span}

    if best is not None and best["residual"] <= tolerance and best["inliers"] >= min_inliers:
        sec: GirderSection = best["section"]
        off = np.array([m["x0"], m["y0"]]) - best["shift"]       # soffit centre in the section plane
        start = fr["c"] + s0 * fr["t"] + off[0] * fr["h"] + off[1] * fr["v"]
        ring = np.asarray(sec.profile, dtype=np.float64)
        if ring_area(ring) < 0:
            ring = ring[::-1]
        prof = Profile(kind="polygon", points=ring, name=sec.name)
        solid = Extrusion(profile=prof, origin=start, x_axis=fr["h"], z_axis=fr["t"], depth=length)
        pset.update(GirderType=sec.name, Family=sec.family, MatchResidual=best["residual"],
                    MatchInlierFraction=best["inliers"],
                    Source=sec.source, CatalogueDepth=sec.depth,
                    RunnerUp=ranked[1]["section"].name if len(ranked) > 1 else "",
                    RunnerUpResidual=ranked[1]["residual"] if len(ranked) > 1 else float("nan"))
        return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=[solid],
                       psets={"Pset_GirderProperties": pset})

    # fallback: stacked slices of the measured section along the axis
    n = int(max(1, min(slices, len(pts) // MIN_SLICE_POINTS)))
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
                ring = section_polygon(sec_pts[sel], length=alpha, what=f"girder slice {i}").ring
            except FitError:
                ring = None
        rings.append(ring)
    valid = [i for i, r in enumerate(rings) if r is not None]
    if not valid:
        raise FitError(f"girder {cluster.name!r}: no catalogue section fits and no slice has an "
                       "outline", where=where, hint="use fewer slices")
    flags = ["girder_catalogue_fallback"]
    solids, props = [], []
    origin0 = fr["c"] + m["x0"] * fr["h"] + m["y0"] * fr["v"]
    for i in range(n):
        src = i if rings[i] is not None else min(valid, key=lambda j: (abs(j - i), j))
        if src != i and "girder_slice_borrowed" not in flags:
            flags.append("girder_slice_borrowed")
        prof = Profile(kind="polygon", points=rings[src], name=f"{cluster.name} slice {i}")
        solids.append(Extrusion(profile=prof, origin=origin0 + edges[i] * fr["t"], x_axis=fr["h"],
                                z_axis=fr["t"], depth=float(edges[i + 1] - edges[i])))
        props.append({"Area": float(prof.area), "Length": float(edges[i + 1] - edges[i]),
                      "PointCount": int(counts[i]), "Station": float(edges[i] - s0)})
    pset.update(GirderType="unmatched", Family="",
                MatchResidual=best["residual"] if best else float("nan"),
                MatchInlierFraction=best["inliers"] if best else 0.0,
                Source="stacked hull slices (no catalogue section within tolerance)",
                NearestSection=best["section"].name if best else "")
    return Element(kind="girder", name=cluster.name, cluster=cluster.name, solids=solids,
                   slice_properties=props, psets={"Pset_GirderProperties": pset}, flags=flags)

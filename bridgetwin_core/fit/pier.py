"""Pier fitter (Lu & Brilakis, section 3.4.3): shape class, then a cylinder or stacked slices.

0. Strays are dropped first (:func:`~bridgetwin_core.fit.shape_features.stray_mask`: mixed pixels
   metres away, loose clouds and lone points next to the surface), so they are never hulled in.
1. The points are cut into at most MAX_OUTLINES horizontal *outline slices* of at least
   MIN_OUTLINE_POINTS points each (a sparse two-sided scan pools its slices); every outline slice
   gets a closed section outline (:func:`~bridgetwin_core.fit.shape_features.section_polygon`:
   de-biased concave hull, or a fitted circle / rectangle where only part of the surface was
   scanned), the paper's three features and a class.  A prism needs no hull per slice: the
   middle slice and the one farthest from it are hulled, and when they agree on the class every
   other slice whose points lie on the middle one's outline takes it (:class:`SharedOutline`).  The paper's features of the whole XY
   projection (of at most PROJECTION_POINTS points) are computed too and recorded.
2. The pier's class is the class of at least 60 % of its outline slices, confirmed by the geometry
   along the height: a *circular* pier must have consistent slice circles (radius spread <= 5 %,
   noise-level residuals); a *quadrilateral* pier must have slice widths and depths varying
   linearly with height (a prism or a tapered prism, within max(3 cm, 5 %)), and the points of a
   slice that voted otherwise must lie inside that prism.  The class is the section's shape: a
   quadrilateral pier whose section does not vary linearly (a flared column, a one-sided scan's
   noisy faces) stays quadrilateral and is modelled slice by slice, unless its widest outline is
   more than HEAD_GROWTH x its narrowest (a head on a column, a hammerhead: *other*).  A pier
   whose slices read *other* but lean (their centroids move with height) is re-sliced sheared
   upright; if its sections then read circular, the cylinder (or cone) is tried.  Anything else
   is *other*.  Voting on slices instead of the projection alone keeps an inclined cylinder
   circular (its projection is smeared into a stadium) and makes a hammerhead "other".  The
   evidence is recorded as numbers: the projection's ratios, ``SliceVoteShare`` (the share of
   the deciding outline slices that read the pier's class) and ``SectionGrowth``.
3. Circular: a robust circle per horizontal slice (Kasa + Gauss-Newton, visible arc only) gives the
   centres, a line through them the axis A->B; the points are re-sliced perpendicular to the axis
   (twice, refining the axis) and the slice radii averaged.  One Extrusion with a circle profile at
   the bottom centre along the axis; ``Pset_CylinderProperties`` (Position, Direction, Diameter,
   Length).  The ends are those of the points on the surface, without a few beyond a gap (a
   cap's mislabelled points at the junction).  Radii that fall along the axis beyond their
   scatter (TAPER_T standard errors) make a cone even when their spread would pass a cylinder.
4. Quadrilateral: the four sides of every outline slice are lines fitted through the points of
   each face (not the noisy hull's outer band); the corners are then fitted linearly in z, and
   every output slice (``slices`` of them) takes the quadrilateral at its height.  Other: when the
   outline slices form one (tapered / inclined) prism, the nearest outline scaled and moved to the
   slice's height; otherwise (a hammerhead) an outline of its own for every output slice.
5. A pier top that is a sloped plane (a wall under a deck with grade or cross-fall) is found from
   the highest points of 20 cm cells; above its lowest point the top section is cut by the plane in
   2 cm slices (flag ``pier_sloped_top``) instead of ending flat at the highest point.
6. The top of a pier right under the deck is often not scanned: given the deck soffit over it
   (``ceiling``), a top less than MAX_TOP_GAP below it is raised to it (flag ``pier_top_extended``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..clusters import Cluster
from ..errors import FitError
from ..geometry.axes import principal_axis
from ..geometry.polygon import polygon_area
from ..kinds import KINDS
from ..model import Element, Extrusion, Profile
from ..params import TWIN_DEFAULTS
from .shape_features import (
    classify_section, densify_ring, fit_circle, polygon_features, polygon_ring,
    refine_quadrilateral, section_polygon, shape_features, stray_mask,
)
from .stable import stable_sample

#: Fewest points a pier cluster is sliced from; a sparser one (a short pier far from the scanner)
#: is one vertical prism of its plan outline (:func:`_sparse_pier`, flag ``pier_sparse_fit``).
MIN_POINTS = 100
#: Fewest points a pier cluster may have at all: under it no outline can be told (FitError; the
#: twin leaves the pier out with a warning).
MIN_SPARSE_POINTS = 20
#: Fewest points a slice needs to get its own outline (sparser slices borrow a neighbour's).
MIN_SLICE_POINTS = 30
#: Fewest points a section outline is computed from: on a sparse scan several slices share one
#: outline (an outline of 30-50 points of a two-sided scan is too noisy to classify).
MIN_OUTLINE_POINTS = 120
#: Fewest points of each of the three outline slices a sparse pier is still cut into.
MIN_VOTE_POINTS = 60
#: Most outline slices computed first; a pier classed "other" whose outlines are not a prism (a
#: hammerhead) gets one outline per output slice.
MAX_OUTLINES = 6
#: Most points the XY projection's (recorded) features are computed from.
PROJECTION_POINTS = 4000
#: A pier top rising more than this over the pier (m) is sloped: it is cut by thin slices.
TOP_SLOPE_MIN = 0.05
#: Cell size (m) of the top plane fit, and the height of the thin slices under a sloped top.
TOP_CELL = 0.2
TOP_STEP = 0.02
#: Fewest top cells (of 3 points or more) a sloped top plane is fitted to: four per parameter of
#: the plane, so that trimming the hidden cells leaves evidence (a sparse short pier's 8 cells
#: gave a false 5 cm slope, and its cut top slices a 14 mm model).
TOP_MIN_CELLS = 12
#: Share of the slices that must agree on a class.
VOTE_SHARE = 0.6
#: A pier whose slices vote circular at least this often (or that has too few slices to vote) is
#: tried as a cylinder / cone even without a majority; the fit's residuals decide.
CIRCULAR_EVIDENCE = 0.3
#: A pier top at most this far (m) below the ``ceiling`` (the deck soffit) is extended up to it.
MAX_TOP_GAP = 0.3



def _check(cluster: Cluster, slices: int) -> np.ndarray:
    pts = np.asarray(cluster.points, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not isinstance(slices, (int, np.integer)) or slices < 1:
        raise FitError(f"pier {cluster.name!r}: slices must be a positive integer, got {slices!r}",
                       where=cluster.where)
    if len(pts) < MIN_SPARSE_POINTS:
        raise FitError(f"pier {cluster.name!r} has only {len(pts)} points; at least "
                       f"{MIN_SPARSE_POINTS} are needed to fit a pier", where=cluster.where,
                       hint="check the label, or merge it with the rest of the pier")
    ext = np.ptp(pts, axis=0)
    if ext[2] < 0.05:
        raise FitError(f"pier {cluster.name!r} is flat (height {ext[2]:.3f} m); a pier needs a height",
                       where=cluster.where, hint="is this cluster really a pier?")
    if max(ext[0], ext[1]) < 0.02:
        raise FitError(f"pier {cluster.name!r} has no horizontal extent ({max(ext[:2]):.3f} m)",
                       where=cluster.where, hint="the cluster is degenerate")
    return pts


# --------------------------------------------------------------------------------------------
# cylinder
# --------------------------------------------------------------------------------------------

def _robust_keep(values: np.ndarray, k: float = 3.0) -> np.ndarray:
    med = np.median(values)
    mad = 1.4826 * np.median(np.abs(values - med)) + 1e-9
    return np.abs(values - med) <= k * mad + 1e-6


def _perp_frame(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - np.dot(ref, t) * t
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(t, e1)


def _slice_circles(s: np.ndarray, uv: np.ndarray, n_slices: int) -> list[tuple]:
    """(s_mid, centre(2), radius, rms, n) of a circle per slice along s."""
    edges = np.linspace(s.min(), s.max(), n_slices + 1)
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, n_slices - 1)
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(n_slices + 1))
    out = []
    for i in range(n_slices):
        sel = order[bounds[i]:bounds[i + 1]]
        if len(sel) < MIN_SLICE_POINTS:
            continue
        try:
            c = fit_circle(uv[sel])
        except FitError:
            continue
        out.append((float(s[sel].mean()), c.center, c.radius, c.rms, len(sel)))
    return out


def fit_cylinder(points: np.ndarray, *, slices: int = TWIN_DEFAULTS.pier_slices) -> dict:
    """Axis, radius and extent of a (possibly inclined, partly scanned) cylinder.

    Returns dict(bottom, direction, radius, length, radii, rms, x_axis).  Raises FitError when fewer
    than two slices can be fitted.
    """
    n_slices = max(2, min(int(slices), len(points) // MIN_SLICE_POINTS))
    # pass 0: horizontal slices, axis as a line through the slice centres
    t = np.array([0.0, 0.0, 1.0])
    a = np.array([*points[:, :2].mean(axis=0), points[:, 2].mean()])
    for _ in range(3):
        e1, e2 = _perp_frame(t)
        rel = points - a
        s = rel @ t
        uv = np.column_stack([rel @ e1, rel @ e2])
        circles = _slice_circles(s, uv, n_slices)
        if len(circles) < 2:
            raise FitError("fewer than two slices of the cylinder could be fitted with a circle")
        sm = np.array([c[0] for c in circles])
        cen = np.array([c[1] for c in circles])
        rad = np.array([c[2] for c in circles])
        keep = _robust_keep(rad) & _robust_keep(np.array([c[3] for c in circles]), k=4.0)
        if keep.sum() < 2:
            keep[:] = True
        w = np.array([c[4] for c in circles], dtype=np.float64)[keep]
        design = np.column_stack([np.ones(keep.sum()), sm[keep]]) * np.sqrt(w)[:, None]
        coef, *_ = np.linalg.lstsq(design, cen[keep] * np.sqrt(w)[:, None], rcond=None)
        (u0, v0), (du, dv) = coef[0], coef[1]
        a = a + u0 * e1 + v0 * e2
        t_new = t + du * e1 + dv * e2
        t_new /= np.linalg.norm(t_new)
        if t_new[2] < 0:
            t_new = -t_new
        converged = np.degrees(np.arccos(np.clip(np.dot(t, t_new), -1, 1))) < 0.01
        t = t_new
        if converged:
            break
    e1, e2 = _perp_frame(t)
    rel = points - a
    s = rel @ t
    uv = np.column_stack([rel @ e1, rel @ e2])
    circles = _slice_circles(s, uv, n_slices)
    rad = np.array([c[2] for c in circles])
    rms = np.array([c[3] for c in circles])
    keep = _robust_keep(rad)
    radius = float(rad[keep].mean())
    sm = np.array([c[0] for c in circles])
    w = np.array([c[4] for c in circles], dtype=np.float64)
    # the radius as a line along the axis (a tapered column: a cone), by weighted least squares
    taper = np.polyfit(sm, rad, 1, w=np.sqrt(w)) if len(circles) >= 3 else np.array([0.0, radius])
    off = np.linalg.norm(uv, axis=1) - np.polyval(taper, s)        # radial, off the surface
    s0, s1 = _axial_extent(s, off, float(np.median(rms)))
    sm = sm - s0
    taper = np.array([taper[0], taper[1] + taper[0] * s0])       # measured from the bottom
    return {"bottom": a + s0 * t, "direction": t, "radius": radius, "length": s1 - s0,
            "radii": rad, "rms": rms, "x_axis": e1, "n_slices": len(circles),
            "stations": sm, "taper": taper}


def _axial_extent(s: np.ndarray, off: np.ndarray, noise: float) -> tuple[float, float]:
    """The bottom and top of a column along its axis: the extent of the points on its surface
    (radial offset ``off`` within max(1 cm, 4 x the circles' residual ``noise``)), without a
    sparse tail beyond a gap of over 5 cm along the axis: one with under a tenth of the points
    the column's density puts over the gap and the tail.  Mislabelled points of a cap or of the
    ground at the junction lie near the surface too, and the end must not jump to them; a sparse
    scan's last row at the end is as dense as the rest and stays."""
    on = np.sort(s[np.abs(off) <= max(0.01, 4.0 * noise)])
    if len(on) < 10:
        return float(s.min()), float(s.max())
    density = len(on) / max(float(on[-1] - on[0]), 1e-9)          # points per metre of axis
    cuts = np.flatnonzero(np.diff(on) > 0.05)
    lo = [k + 1 for k in cuts if k + 1 < 0.1 * density * (on[k + 1] - on[0])]
    hi = [k for k in cuts if len(on) - 1 - k < 0.1 * density * (on[-1] - on[k])]
    return float(on[max(lo)] if lo else on[0]), float(on[min(hi)] if hi else on[-1])


def _cylinder_ok(cyl: dict) -> bool:
    rad = cyl["radii"]
    r = cyl["radius"]
    spread = float(np.std(rad) / r) if len(rad) > 1 else 0.0
    return spread <= 0.05 and float(np.median(cyl["rms"])) <= 0.01 + 0.02 * r


#: A cone (tapered circular column): the slice radii within this share of the radius (or 5 mm)
#: of a line along the axis, and a taper of at least TAPER_MIN in radius over the length.
CONE_RESIDUAL = 0.03
TAPER_MIN = 0.02


def _cone_ok(cyl: dict) -> bool:
    """Whether the slice circles are those of a tapered circular column: radii linear along the
    axis (the evidence: their residual), circles as good as a cylinder's."""
    rad, st = cyl["radii"], cyl["stations"]
    if len(rad) < 4:
        return False
    r = cyl["radius"]
    res = np.abs(rad - np.polyval(cyl["taper"], st))
    change = abs(float(cyl["taper"][0])) * cyl["length"]
    return (float(np.percentile(res, 90)) <= max(0.005, CONE_RESIDUAL * r) and change >= TAPER_MIN * r
            and float(np.median(cyl["rms"])) <= 0.01 + 0.02 * r)


#: A taper is told from a cylinder's noise when its change over the length is this many
#: standard errors of the fitted change.
TAPER_T = 4.0


def _taper_significant(cyl: dict) -> bool:
    """Whether the slice radii change along the axis beyond their scatter (a slope of at least
    TAPER_T standard errors): a slight taper (10 % over the length) keeps the radius spread
    within a cylinder's 5 %, yet a cylinder of the mean radius is off by 5 % at both ends."""
    rad, st = cyl["radii"], cyl["stations"]
    if len(rad) < 4:
        return False
    res = rad - np.polyval(cyl["taper"], st)
    spread = float(np.sum((st - st.mean()) ** 2))
    se = float(np.sqrt(np.sum(res ** 2) / (len(rad) - 2) / max(spread, 1e-12)))
    return abs(float(cyl["taper"][0])) > TAPER_T * se


def _cone_solids(cyl: dict, top_gap: float, slices: int) -> list[Extrusion]:
    """A tapered circular column as ``slices`` stacked circular extrusions along its axis, each of
    the radius of the taper line at its mid-length (a step of at most half a slice's taper)."""
    b, d = cyl["bottom"], cyl["direction"]
    length = cyl["length"] + (top_gap / max(float(d[2]), 1e-6) if top_gap else 0.0)
    edges = np.linspace(0.0, length, slices + 1)
    out = []
    for a0, a1 in zip(edges[:-1], edges[1:]):
        r = float(max(np.polyval(cyl["taper"], 0.5 * (a0 + a1)), 1e-3))
        prof = Profile(kind="circle", radius=r, name=f"Circle D={2 * r:.3f} m")
        out.append(Extrusion(profile=prof, origin=b + a0 * d, x_axis=cyl["x_axis"], z_axis=d,
                             depth=float(a1 - a0)))
    return out


# --------------------------------------------------------------------------------------------
# slices
# --------------------------------------------------------------------------------------------

def _z_bins(z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges (n + 1) of n equal bins over z, and the point order / bounds grouping the points."""
    edges = np.linspace(z.min(), z.max(), n + 1)
    idx = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, n - 1)
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(n + 1))
    return edges, order, bounds


class SharedOutline:
    """One outline slice's section, and a test whether another slice's points lie on it as well.

    A prism's slices all have the same outline: a slice whose points lie on the reference slice's
    outline as closely as the reference's own points do, and see as much of it, takes it (its
    features and class too) instead of a concave hull of its own (:meth:`fits`).  A slice of a
    different section (a hammerhead's head, a tapered pier's far end, a top cut by a sloped plane)
    does not fit and gets its own hull."""

    #: Sample spacing of the outline (m), the dilation of a point's nearest sample (samples) and
    #: the farthest distance looked at (m).
    SPACING = 0.01
    DILATE = 3
    REACH = 0.1

    def __init__(self, section, features: dict, shape_class: str | None, ref_points: np.ndarray):
        from scipy.spatial import cKDTree

        self.section, self.features, self.shape_class = section, features, shape_class
        n = max(16, int(np.ceil(section.polygon.length / self.SPACING)))
        samples = densify_ring(section.ring, n)
        self.n_samples = len(samples)
        self.tree = cKDTree(samples)
        d, near = self._query(ref_points)
        self.median = float(np.median(d))
        self.q95 = float(np.quantile(d, 0.95))
        self.coverage = self._coverage(d, near)

    def _query(self, pts2d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, near = self.tree.query(pts2d, distance_upper_bound=self.REACH)
        return np.minimum(d, self.REACH), near

    def _coverage(self, d: np.ndarray, near: np.ndarray) -> float:
        hit = np.zeros(self.n_samples, dtype=bool)
        hit[near[d <= 0.03]] = True
        k = np.arange(-self.DILATE, self.DILATE + 1)
        hit[(np.flatnonzero(hit)[:, None] + k[None, :]).ravel() % self.n_samples] = True
        return float(hit.mean())

    def fits(self, pts2d: np.ndarray) -> bool:
        """Whether the points lie on the shared outline about as closely as the reference slice's
        (median + 3 mm, 95th percentile + 1 cm) and cover nearly as much of it (- 10 %)."""
        if len(pts2d) < MIN_SLICE_POINTS:
            return False
        d, near = self._query(pts2d)
        if float(np.median(d)) > self.median + 0.003 or float(np.quantile(d, 0.95)) > self.q95 + 0.01:
            return False
        return self._coverage(d, near) >= self.coverage - 0.1


def _slice_section(pts2d: np.ndarray, max_edge: float | None, i: int) -> dict | None:
    try:
        sec = section_polygon(pts2d, max_edge=max_edge, what=f"pier slice {i}")
        feats = polygon_features(sec.polygon)
    except FitError:
        return None
    return {"section": sec, "features": feats, "class": classify_section(feats)}


def _slice_sections(pts: np.ndarray, slices: int, max_edge: float | None,
                    share: bool = True) -> list[dict]:
    """One record per outline slice: z range, its points and (when it has enough) its section.

    With ``share`` the middle slice (or the fullest) and the slice farthest from it are hulled
    first; when they agree on the class, every other slice whose points fit the middle one's
    outline (:class:`SharedOutline`) takes it (``"shared"`` True) instead of a hull of its own:
    a prismatic pier needs two hulls, not one per slice."""
    edges, order, bounds = _z_bins(pts[:, 2], slices)
    out = []
    for i in range(slices):
        sel = order[bounds[i]:bounds[i + 1]]
        out.append({"z0": float(edges[i]), "z1": float(edges[i + 1]), "n": int(len(sel)),
                    "points": pts[sel, :2], "section": None, "features": None, "class": None,
                    "shared": False})
    shared = None
    if share and slices >= 3:
        counts = np.array([r["n"] for r in out])
        ref = slices // 2 if counts[slices // 2] >= 0.5 * counts.max() else int(np.argmax(counts))
        # a second slice, hulled on its own, must agree with the reference's class: one odd
        # slice's outline must not be handed to all the others
        check = min((j for j in range(slices) if j != ref and counts[j] >= MIN_SLICE_POINTS),
                    key=lambda j: (-abs(j - ref), j), default=None)
        if counts[ref] >= MIN_SLICE_POINTS and check is not None:
            got = _slice_section(out[ref]["points"], max_edge, ref)
            other = _slice_section(out[check]["points"], max_edge, check)
            if got is not None:
                out[ref].update(got)
            if other is not None:
                out[check].update(other)
            if got is not None and other is not None and got["class"] == other["class"]:
                shared = SharedOutline(got["section"], got["features"], got["class"],
                                       out[ref]["points"])
    for i, rec in enumerate(out):
        if rec["section"] is not None or rec["n"] < MIN_SLICE_POINTS:
            continue
        if shared is not None and shared.fits(rec["points"]):
            rec.update(section=shared.section, features=shared.features, shared=True,
                       **{"class": shared.shape_class})
            continue
        got = _slice_section(rec["points"], max_edge, i)
        if got is not None:
            rec.update(got)
    return out


def _vote(recs: list[dict]) -> tuple[str, float]:
    classes = [r["class"] for r in recs if r["class"] is not None]
    if not classes:
        return "other", 0.0
    names, counts = np.unique(classes, return_counts=True)
    k = int(np.argmax(counts))
    share = float(counts[k] / len(classes))
    return (str(names[k]) if share >= VOTE_SHARE else "other"), share


def _quad_dims(quad: np.ndarray) -> tuple[float, float]:
    a = 0.5 * (np.linalg.norm(quad[1] - quad[0]) + np.linalg.norm(quad[3] - quad[2]))
    b = 0.5 * (np.linalg.norm(quad[2] - quad[1]) + np.linalg.norm(quad[0] - quad[3]))
    return max(a, b), min(a, b)


def _linear_in_z(zs: np.ndarray, values: np.ndarray, tol_abs: float, tol_rel: float) -> bool:
    if len(zs) < 3:
        return True
    design = np.column_stack([np.ones_like(zs), zs])
    coef, *_ = np.linalg.lstsq(design, values, rcond=None)
    res = np.abs(values - design @ coef)
    return bool(res.max() <= max(tol_abs, tol_rel * np.abs(values).mean()))


def _slice_quads(recs: list[dict]) -> list[np.ndarray | None]:
    quads = []
    for r in recs:
        if r["section"] is None or r["class"] != "quadrilateral":      # a slice that disagrees
            quads.append(None)
            continue
        q0 = r["features"]["largest_quadrilateral"]
        quads.append(refine_quadrilateral(r["points"], q0))
    return quads


def _quads_consistent(recs: list[dict], quads: list) -> bool:
    ok = [i for i, q in enumerate(quads) if q is not None]
    if len(ok) < 2:
        return True
    zs = np.array([0.5 * (recs[i]["z0"] + recs[i]["z1"]) for i in ok])
    dims = np.array([_quad_dims(quads[i]) for i in ok])
    cen = np.array([quads[i].mean(axis=0) for i in ok])
    return all(_linear_in_z(zs, dims[:, j], 0.03, 0.05) for j in range(2)) and \
        all(_linear_in_z(zs, cen[:, j], 0.03, 0.0) for j in range(2))


def _outlines_prismatic(recs: list[dict], valid: list[int]) -> bool:
    """Whether the outline slices are one prism (tapered or not): every slice's outline covers
    nearly all of its neighbours' (centred, scaled to equal area), and the areas vary linearly."""
    if len(valid) < 3 or len(valid) < len(recs):
        return False
    polys = [recs[i]["section"].polygon for i in valid]
    areas = np.array([p.area for p in polys])
    zs = np.array([0.5 * (recs[i]["z0"] + recs[i]["z1"]) for i in valid])
    if not _linear_in_z(zs, areas, 0.0, 0.05):
        return False
    import shapely.affinity as aff
    norm = []
    for p, a in zip(polys, areas):
        c = p.centroid
        f = float(np.sqrt(areas.mean() / a))
        norm.append(aff.scale(aff.translate(p, -c.x, -c.y), f, f, origin=(0, 0)))
    for p, q in zip(norm[:-1], norm[1:]):
        if p.symmetric_difference(q).area > 0.08 * p.area:
            return False
    return True


def _prism_model(recs: list[dict], valid: list[int]) -> dict:
    """Area and centroid of the outline slices as functions of z (callables): the square root of
    the area (the scale of a tapered prism) and the centroid linear in z.

    The outline of a thick slice of a tapered prism is that of its wider end (the hull of all its
    points), so the scale is fitted at the slice's wider end, the centroid at its middle."""
    z0 = np.array([recs[i]["z0"] for i in valid])
    z1 = np.array([recs[i]["z1"] for i in valid])
    polys = [recs[i]["section"].polygon for i in valid]
    w = np.sqrt(np.array([recs[i]["n"] for i in valid], dtype=np.float64))
    scale = np.sqrt([p.area for p in polys])
    cen = np.array([np.asarray(p.centroid.coords[0]) for p in polys])

    def line(zs, vals):
        design = np.column_stack([np.ones_like(zs), zs])
        coef, *_ = np.linalg.lstsq(design * w[:, None], vals * w[:, None], rcond=None)
        return coef

    zm = 0.5 * (z0 + z1)
    c_scale = line(zm, scale[:, None])
    z_wide = np.where(c_scale[1, 0] < 0, z0, z1)
    c_scale = line(z_wide, scale[:, None])
    c_cen = line(zm, cen)
    return {"area": lambda z: float((np.array([1.0, z]) @ c_scale)[0]) ** 2,
            "centre": lambda z: np.array([1.0, z]) @ c_cen}


def _top_plane(pts: np.ndarray, cell: float = TOP_CELL) -> np.ndarray | None:
    """Plane ``z = c0 + c1 x + c2 y`` of a sloped pier top (a wall under a deck with cross-fall or
    grade), or None when the top is level (it rises less than TOP_SLOPE_MIN or 6 x the noise of
    the cell tops over the pier) or not a plane.

    The highest point of every XY cell near the top, fitted robustly (cells whose top is hidden
    lie below the plane and are trimmed); at least 70 % of the cells must be within 2 cm of the
    plane and at most 10 % above it by 3 cm (a hammerhead's stem cells, whose highest points are
    under the head, are not)."""
    z = pts[:, 2]
    top = pts[z >= z.max() - max(0.5, 0.1 * np.ptp(z))]
    if len(top) < 50:
        return None
    ij = np.floor((top[:, :2] - top[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.lexsort((-top[:, 2], key))
    first = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1]])
    counts = np.diff(np.r_[first, len(order)])
    ok = counts >= 3
    best = top[order[first[ok] + 1]]              # the second highest point of every cell (a
    highest = top[order[first[ok]]][:, 2]         # stray above the top is not the top)
    if len(best) < TOP_MIN_CELLS:
        return None
    a = np.column_stack([np.ones(len(best)), best[:, :2] - best[:, :2].mean(axis=0)])
    keep = np.ones(len(best), dtype=bool)
    for tol in (0.2, 0.08, 0.04, 0.02, 0.02):
        if keep.sum() < 6:
            return None
        coef, *_ = np.linalg.lstsq(a[keep], best[keep, 2], rcond=None)
        res = best[:, 2] - a @ coef
        keep = res >= -tol                    # an upper envelope: cells whose top is hidden lie below
    if np.mean(np.abs(res) <= 0.02) < 0.7 or np.mean(res > 0.03) > 0.1:
        return None
    coef[0] += max(0.0, float(np.median((highest - a @ coef)[keep])))   # back up to the top edge
    rise = a[:, 1:] @ coef[1:]
    noise = 1.4826 * float(np.median(np.abs(res[keep])))
    if float(np.ptp(rise)) < max(TOP_SLOPE_MIN, 6.0 * noise):
        return None
    m = best[:, :2].mean(axis=0)
    return np.array([coef[0] - coef[1:] @ m, coef[1], coef[2]])


def _clip_below_plane(ring: np.ndarray, plane: np.ndarray, z: float) -> np.ndarray | None:
    """The part of the outline ``ring`` where the top plane is above height ``z`` (a ring or None)."""
    poly = Polygon(ring)
    c0, cx, cy = plane
    g = np.hypot(cx, cy)
    n = np.array([cx, cy]) / g                              # plane rises along n
    d = (z - c0) / g                                        # plane(x) >= z  <=>  n . x >= d
    p0 = n * d
    t = np.array([-n[1], n[0]])
    big = 1e3 + float(np.abs(ring).max())
    half = Polygon([p0 - big * t, p0 + big * t, p0 + big * t + big * n, p0 - big * t + big * n])
    part = poly.intersection(half)
    if part.is_empty or part.area < 1e-4:
        return None
    if part.geom_type != "Polygon":
        part = max(getattr(part, "geoms", [part]), key=lambda g_: g_.area)
        if part.geom_type != "Polygon":
            return None
    return polygon_ring(part)


def _cylinder_top(cyl: dict) -> float:
    return float(cyl["bottom"][2] + cyl["length"] * cyl["direction"][2])


def _top_gap(ceiling: float | None, top: float, max_gap: float) -> float:
    """How far (m) the pier top ``top`` is to be extended up to ``ceiling``: the gap when it is
    positive and under ``max_gap``, else 0 (no ceiling, a top above it, or a gap too large to be
    an unscanned strip: something else, a pier cap, sits in between)."""
    if ceiling is None or not np.isfinite(ceiling):
        return 0.0
    gap = float(ceiling) - top
    return gap if 0.0 < gap < max_gap else 0.0


def _dissenters_inside(recs: list[dict], quads: list) -> bool:
    """Whether the points of every outline slice that did not vote quadrilateral lie within the
    prism fitted to the others (such a slice is noise: strays, a sloped top); a slice whose
    points stick out (a hammerhead's head) is a different section."""
    odd = [i for i, r in enumerate(recs) if quads[i] is None and r["n"] > 0]
    if not odd:
        return True
    zs = np.array([0.5 * (recs[i]["z0"] + recs[i]["z1"]) for i in odd])
    pred = _linear_quads(recs, quads, zs)
    if pred is None:
        return False
    for i, q in zip(odd, pred):
        dims = _quad_dims(q)
        tol = max(0.03, 0.03 * dims[0])
        poly = Polygon(q).buffer(tol)
        inside = shapely.contains_xy(poly, recs[i]["points"][:, 0], recs[i]["points"][:, 1])
        if np.mean(inside) < 0.95:
            return False
    return True


def _nearest_valid(i: int, valid: list[int]) -> int:
    return min(valid, key=lambda j: (abs(j - i), j))


def _aligned_corners(quads: list[np.ndarray]) -> np.ndarray:
    """(K, 4, 2) corners of CCW quadrilaterals, each cyclically rotated to match the first one."""
    ref = quads[0]
    out = []
    for q in quads:
        q = q if polygon_area(q) > 0 else q[::-1]
        shifts = [np.roll(q, -r, axis=0) for r in range(4)]
        out.append(min(shifts, key=lambda c: float(((c - c.mean(axis=0) - ref + ref.mean(axis=0)) ** 2).sum())))
    return np.array(out)


def _linear_quads(recs: list[dict], quads: list, z_mid: np.ndarray) -> list[np.ndarray] | None:
    """Quadrilaterals at heights ``z_mid`` from corners fitted linearly in z over the outline
    slices (a prism or a tapered / inclined prism: averages the noise of the single slices)."""
    ok = [i for i, q in enumerate(quads) if q is not None]
    if not ok:
        return None
    corners = _aligned_corners([quads[i] for i in ok])                  # (K, 4, 2)
    zs = np.array([0.5 * (recs[i]["z0"] + recs[i]["z1"]) for i in ok])
    w = np.sqrt(np.array([recs[i]["n"] for i in ok], dtype=np.float64))
    flat = corners.reshape(len(ok), 8)
    if len(ok) == 1:
        return [corners[0].copy() for _ in z_mid]
    design = np.column_stack([np.ones_like(zs), zs])
    coef, *_ = np.linalg.lstsq(design * w[:, None], flat * w[:, None], rcond=None)
    pred = np.column_stack([np.ones_like(z_mid), z_mid]) @ coef
    out = [p.reshape(4, 2) for p in pred]
    if any(polygon_area(q) <= 0 or not Polygon(q).is_valid for q in out):
        return None
    return out


#: Output slices whose section area differs from a neighbour's by more than this share are in a
#: flare (a hammerhead's head): they are cut into slices of about FLARE_STEP m.
FLARE_AREA_CHANGE = 0.05
FLARE_STEP = 0.06


def _flare_slices(pts: np.ndarray, edges: np.ndarray, areas: np.ndarray, max_edge: float | None,
                  ) -> list[tuple[float, float, np.ndarray, int]] | None:
    """Thin slices (z0, z1, ring, n) through the output slices whose section changes (a flare),
    or None when no slice changes.  A hull of a slice's points is the section at its wider end;
    each thin slice's outline is shrunk along its long axis to the area interpolated at its
    mid-height (the areas fitted at the wider ends), so the stepped model crosses the flare's
    surface instead of enclosing it."""
    n = len(areas)
    rel = np.abs(np.diff(areas)) / np.maximum(np.minimum(areas[:-1], areas[1:]), 1e-9)
    change = np.zeros(n, dtype=bool)
    change[:-1] |= rel > FLARE_AREA_CHANGE
    change[1:] |= rel > FLARE_AREA_CHANGE
    if not change.any():
        return None
    z = pts[:, 2]
    sub = []                                   # (z0, z1, section, n)
    for i in np.flatnonzero(change):
        # as thin as FLARE_STEP where the scan is dense enough, else as thin as its points allow
        n_i = int(np.count_nonzero((z >= edges[i]) & (z <= edges[i + 1])))
        k = int(max(1, min(np.ceil((edges[i + 1] - edges[i]) / FLARE_STEP),
                           n_i // (2 * MIN_SLICE_POINTS))))
        for a, b in zip(np.linspace(edges[i], edges[i + 1], k + 1)[:-1],
                        np.linspace(edges[i], edges[i + 1], k + 1)[1:]):
            sel = (z >= a) & (z < b) if b < edges[-1] else (z >= a) & (z <= b)
            if sel.sum() < MIN_SLICE_POINTS:
                return None
            got = _slice_section(pts[sel, :2], max_edge, i)
            if got is None:
                return None
            sub.append((float(a), float(b), got["section"], int(sel.sum())))
    area = np.array([sec.polygon.area for _, _, sec, _ in sub])
    zm = np.array([0.5 * (a + b) for a, b, _, _ in sub])
    grad = np.gradient(area, zm) if len(sub) > 1 else np.zeros(1)
    z_wide = np.array([b if g > 0 else a for (a, b, _, _), g in zip(sub, grad)])
    order = np.argsort(z_wide)
    out = []
    for (a, b, sec, cnt), z_m, a_own in zip(sub, zm, area):
        ring = sec.ring if polygon_area(sec.ring) > 0 else sec.ring[::-1]
        target = float(np.interp(z_m, z_wide[order], area[order]))
        f = min(1.0, target / max(a_own, 1e-9))
        c = ring.mean(axis=0)
        ax = principal_axis(ring)
        along = (ring - c) @ ax
        ring = ring + np.outer(along * (f - 1.0), ax)
        out.append((a, b, ring, cnt))
    return out


# --------------------------------------------------------------------------------------------
# quadrilateral piers whose faces curve along the height (flared columns)
# --------------------------------------------------------------------------------------------

#: Knot spacing (m, at least) of a face's offset profile along the height, the face points per
#: knot that make it rest on them alone, and the weight of the profile's curvature penalty.
FACE_KNOT, FACE_KNOT_POINTS, FACE_SMOOTH = 0.15, 8, 0.3
#: Face points farther than this (m) + 3 robust sigma off a face's profile are not on it.
FACE_TRIM = 0.01
#: The most a flared section's faces may move (m) within one thin output slice.
FACE_STEP = 0.01


def _reference_quad(recs: list[dict], quads: list) -> np.ndarray | None:
    """The CCW quadrilateral of the outline slice with the most points among those read as one."""
    ok = [i for i, q in enumerate(quads) if q is not None]
    if not ok:
        return None
    q = quads[max(ok, key=lambda i: (recs[i]["n"], -i))]
    return q if polygon_area(q) > 0 else q[::-1]


def _hat_weights(z: np.ndarray, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each height's knot interval ``i`` and its share ``f`` of the way to knot i + 1 (over sorted,
    evenly spaced ``knots``, clamped to the ends): the two non-zero hat weights are 1 - f and f."""
    t = np.clip((z - knots[0]) / (knots[1] - knots[0]), 0.0, len(knots) - 1 - 1e-12)
    i = np.floor(t).astype(np.int64)
    return i, t - i


def _hat_basis(z: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(N, K) linear-interpolation (hat) basis of heights ``z`` over sorted ``knots``."""
    i, f = _hat_weights(z, knots)
    b = np.zeros((len(z), len(knots)))
    rows = np.arange(len(z))
    b[rows, i] = 1.0 - f
    b[rows, i + 1] = f
    return b


def _hat_normal(z: np.ndarray, y: np.ndarray, k: int, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """B'B (K, K, tridiagonal) and B'y of the hat basis B of ``z`` without forming B: each point
    adds to the two knots of its interval only (the dense basis made the solve most of a flared
    pier's fit)."""
    i, f = _hat_weights(z, knots)
    g = 1.0 - f
    diag = np.bincount(i, g * g, minlength=k + 1)[:k] + np.r_[0.0, np.bincount(i, f * f, minlength=k)[:k - 1]]
    off = np.bincount(i, g * f, minlength=k)[:k - 1]
    btb = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
    bty = np.bincount(i, g * y, minlength=k + 1)[:k] + np.r_[0.0, np.bincount(i, f * y, minlength=k)[:k - 1]]
    return btb, bty


def _profile_fit(z: np.ndarray, off: np.ndarray, knots: np.ndarray, prior: float) -> np.ndarray | None:
    """Offsets at ``knots`` of a smooth profile through (z, off): least squares with a
    curvature penalty (a straight face costs nothing; knots without points follow the line of
    their neighbours), trimmed of points off the face twice.  None with too few points.

    Solved by its normal equations (K x K, K <= 41 knots; the penalty and a small ridge towards
    ``prior`` keep them well conditioned)."""
    k = len(knots)
    d2 = np.diff(np.eye(k), 2, axis=0) * FACE_SMOOTH * np.sqrt(len(z) / k)
    penalty = d2.T @ d2 + 1e-6 * np.eye(k)
    keep = np.ones(len(z), dtype=bool)
    coef = np.full(k, prior)
    for _ in range(3):
        if keep.sum() < FACE_KNOT_POINTS:
            return None
        btb, bty = _hat_normal(z[keep], off[keep], k, knots)
        coef = np.linalg.solve(btb + penalty, bty + 1e-6 * prior)
        res = off - np.interp(z, knots, coef)
        sig = 1.4826 * float(np.median(np.abs(res[keep])))
        keep = np.abs(res) <= FACE_TRIM + 3.0 * sig
    return coef


def _face_points(e: np.ndarray, side: np.ndarray, s: int, reach: float) -> np.ndarray:
    """The points (mask) on side ``s`` away from its corners: off its current plane by less than
    ``reach`` and between a tenth and nine tenths of the way from one neighbouring side to the
    other (a neighbouring face's points near the corner are not on it)."""
    a, b = -e[:, s - 1], -e[:, (s + 1) % 4]
    t = a / np.maximum(a + b, 1e-9)
    return (side == s) & (np.abs(e[:, s]) < reach) & (t > 0.1) & (t < 0.9)


def _knot_weight(z: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(K,) how far each knot's profile rests on a face's own points: the points' hat weights at
    the knot over FACE_KNOT_POINTS, at most 1 (a continuous share: one point more or less
    moves it by a little, where a count threshold would flip the whole knot)."""
    return np.minimum(_hat_basis(z, knots).sum(axis=0) / FACE_KNOT_POINTS, 1.0) if len(z) else \
        np.zeros(len(knots))


def _face_profiles(pts: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The outward normals (4, 2) of the reference quadrilateral's sides, the knots and the
    side offsets at the knots (4, K): each side's plane moved along the height to follow its
    points.  Where a side has no points (scanned from one side) it grows as its opposite side
    does (a column flares symmetrically).  None when no side has points to follow."""
    d = np.roll(quad, -1, axis=0) - quad
    n = np.column_stack([d[:, 1], -d[:, 0]]) / np.linalg.norm(d, axis=1)[:, None]
    o_ref = np.einsum("ij,ij->i", n, quad)
    z = pts[:, 2]
    off = pts[:, :2] @ n.T                                          # (N, 4)
    # the knots follow the height only: a count from the points too flips with a point dropped
    # (sparse knots rest on the curvature penalty and their opposite side, see _knot_weight)
    n_knots = int(np.clip(np.ptp(z) / FACE_KNOT, 1, 40)) + 1
    knots = np.linspace(float(z.min()), float(z.max()), n_knots)
    prof = np.tile(o_ref[:, None], (1, len(knots)))
    weight = np.zeros((4, len(knots)))
    reach = 0.5 * min(_quad_dims(quad))
    for _ in range(2):
        e = off - (_hat_basis(z, knots) @ prof.T)                  # offsets off the current planes
        side = np.argmax(e, axis=1)
        new = prof.copy()
        for s in range(4):
            sel = _face_points(e, side, s, reach)
            got = _profile_fit(z[sel], off[sel, s], knots, float(o_ref[s])) if sel.any() else None
            weight[s] = 0.0 if got is None else _knot_weight(z[sel], knots)
            if got is not None:
                new[s] = got
        prof = new
    if not weight.any():
        return None
    return n, knots, _mirror_unsupported(prof, weight, o_ref)


def _mirror_unsupported(prof: np.ndarray, weight: np.ndarray, o_ref: np.ndarray) -> np.ndarray:
    """The side profiles, each knot blended by its points' ``weight`` with the profile its
    opposite side's growth there gives it (from the reference quadrilateral): a side without
    points there grows as its opposite side does, one with enough keeps its own."""
    out = prof.copy()
    for s in range(4):
        opp = (s + 2) % 4
        mirrored = o_ref[s] + (prof[opp] - o_ref[opp])
        w = np.where(weight[opp] > 0, weight[s], 1.0)
        out[s] = w * prof[s] + (1.0 - w) * mirrored
    return out


def _quad_at(n: np.ndarray, offsets: np.ndarray) -> np.ndarray | None:
    """The quadrilateral of side lines n_s . x = offsets_s (corner s between sides s - 1 and s)."""
    out = []
    for s in range(4):
        a = np.array([n[s - 1], n[s]])
        if abs(np.linalg.det(a)) < 1e-9:
            return None
        out.append(np.linalg.solve(a, np.array([offsets[s - 1], offsets[s]])))
    q = np.array(out)
    return q if polygon_area(q) > 0 and Polygon(q).is_valid else None


def _profiled_slices(name: str, pts: np.ndarray, quad: np.ndarray, edges: np.ndarray,
                     flags: list[str]) -> tuple[list[Extrusion], list[dict], np.ndarray] | None:
    """A quadrilateral pier whose sides move non-linearly along the height (a flare) as slices
    of the quadrilateral of its side profiles (:func:`_face_profiles`), each output slice cut
    thinner where its sides move more than FACE_STEP over it; None without profiles."""
    got = _face_profiles(pts, quad)
    if got is None:
        return None
    n, knots, prof = got
    z = pts[:, 2]
    solids, props, ring, thin = [], [], None, False
    for i in range(len(edges) - 1):
        z0, z1 = float(edges[i]), float(edges[i + 1])
        ends = np.array([[np.interp(zz, knots, prof[s]) for s in range(4)] for zz in (z0, z1)])
        k = int(np.clip(np.ceil(np.abs(ends[1] - ends[0]).max() / FACE_STEP), 1, 8))
        thin |= k > 1
        cuts = np.linspace(z0, z1, k + 1)
        for a, b in zip(cuts[:-1], cuts[1:]):
            q = _quad_at(n, np.array([np.interp(0.5 * (a + b), knots, prof[s]) for s in range(4)]))
            if q is None:
                return None
            ring = q
            solid = _level_slice(q, float(a), float(b), f"{name} slice {len(solids)}")
            solids.append(solid)
            props.append({"Area": float(solid.profile.area), "Height": float(b - a),
                          "PointCount": int(np.count_nonzero((z >= a) & (z < b))),
                          "Elevation": float(a), "ShapeClass": "quadrilateral",
                          "Outline": "face profiles"})
    if thin:
        flags.append("pier_flare_sliced")
    return solids, props, ring


def _slices_score(solids: list[Extrusion], pts: np.ndarray, n: int = 3000) -> float:
    """Mean plan distance (m, each clipped at 0.1 m) of (a subsample of ~``n`` of) the points
    to the outline of the vertical slice at their height (points beyond every slice: 0.1 m)."""
    p = pts[stable_sample(pts, n)]
    d = np.full(len(p), 0.1)
    for sl in solids:
        z0 = float(sl.origin[2])
        sel = (p[:, 2] >= z0) & (p[:, 2] <= z0 + float(sl.depth))
        if sel.any():
            ring = Polygon(np.asarray(sl.profile.points) + np.asarray(sl.origin)[:2]).exterior
            d[sel] = np.minimum(shapely.distance(ring, shapely.points(p[sel, :2])), 0.1)
    return float(d.mean())


# --------------------------------------------------------------------------------------------
# the fitter
# --------------------------------------------------------------------------------------------

def fit_pier(cluster: Cluster, *, slices: int = TWIN_DEFAULTS.pier_slices,
             max_edge: float | None = None,
             ceiling: float | None = None, max_top_gap: float = MAX_TOP_GAP,
             share_outline: bool = True) -> Element:
    """Fit one pier cluster; see the module docstring.

    ``slices``: number of horizontal slices (the paper used 20).  ``max_edge``: concave hull boundary
    length in metres (``None`` = adaptive).  ``ceiling``: height of what the pier carries right
    above it (the deck soffit, m), when known: a top less than ``max_top_gap`` below it is
    extended up to it (the top of a pier under a deck is often not scanned; flag
    ``pier_top_extended``, ``Pset_PierShape`` TopExtension / Ceiling).  ``share_outline``: slices
    whose points lie on the outline of the whole projection take it instead of hulls of their own
    (:class:`SharedOutline`; off = the reference behaviour, a hull for every slice).  Returns an Element of kind ``"pier"`` with one circular
    Extrusion (circular piers) or one Extrusion per slice, ``Pset_PierShape`` (ShapeClass and the
    paper's features of the XY projection), ``Pset_CylinderProperties`` for cylinders and per-slice
    Area / Height / PointCount / Elevation.  A cluster of fewer than MIN_POINTS points is one
    vertical solid of its plan outline (:func:`_sparse_pier`).  Raises FitError for fewer than
    MIN_SPARSE_POINTS or degenerate points.
    """
    pts, n_strays, flags = _pier_points(cluster, slices)
    if len(pts) < MIN_POINTS:
        return _sparse_pier(cluster, pts, n_strays, ceiling, max_top_gap, flags)
    proj, proj_class = _projection(cluster, pts, max_edge)
    n_slices = int(max(1, min(slices, len(pts) // MIN_SLICE_POINTS)))
    # three outlines at least where the points allow (MIN_VOTE_POINTS each): a sparse short pier
    # with one outline of all its points is one prism of its widest part, and has no vote
    n_full = int(max(1, min(n_slices, max(len(pts) // MIN_OUTLINE_POINTS,
                                          min(3, len(pts) // MIN_VOTE_POINTS)))))
    out = _Outlines.sliced(pts, min(n_full, MAX_OUTLINES), max_edge, share_outline)
    if not out.valid:
        raise FitError(f"pier {cluster.name!r}: no slice has enough points for an outline "
                       f"({len(pts)} points in {out.n} slices)", where=cluster.where,
                       hint="use fewer slices")
    shape_class, voted, tried = _voted_class(out, proj_class)
    voters = out
    if shape_class == "other" and not tried:
        shape_class, tried, voters = _reread_other(pts, out, max_edge, share_outline)
    cyl, cone = None, False
    if shape_class == "circular":
        shape_class, cyl, cone = _circular(pts, slices, voted, tried, flags)

    # the output slices, each with the outline slice it takes its section from
    z = pts[:, 2]
    plane, z_lo, z_hi, top_gap = _top(pts, cyl, ceiling, max_top_gap)
    edges = np.linspace(float(z.min()), z_lo, n_slices + 1)
    counts = np.bincount(np.clip(np.searchsorted(edges, np.minimum(z, z_lo), side="right") - 1,
                                 0, n_slices - 1), minlength=n_slices)
    z_mid = 0.5 * (edges[:-1] + edges[1:])
    quads = prismatic = profiled = None
    growth = _section_growth(out)
    if shape_class == "quadrilateral":
        quads = _straight_quads(out.recs, z_mid)
        if quads is None and growth > HEAD_GROWTH:
            shape_class = "other"              # a head on a column (a hammerhead), not a flare
        elif quads is None:
            # a flared column: its faces, followed along the height, not thick slices' hulls
            ref = _reference_quad(out.recs, _slice_quads(out.recs))
            profiled_flags: list[str] = []
            profiled = None if ref is None else _profiled_slices(cluster.name, pts, ref, edges,
                                                                 profiled_flags)
    if cyl is None and quads is None:
        # the section changes along the height other than linearly (a flare, a head, a
        # one-sided scan's noisy faces): the outlines as they are, slice by slice
        prismatic = _outlines_prismatic(out.recs, out.valid)
        if n_full > out.n and not prismatic:
            # not one prism (a hammerhead): an outline of its own for every output slice
            out = _Outlines.sliced(pts, n_full, max_edge, share_outline)
            prismatic = False

    share = _class_share(voters, shape_class)     # of the outline slices that decided the class
    pset_shape = _shape_pset(proj, proj_class, shape_class, share, n_strays, ceiling, top_gap)
    pset_shape["SectionGrowth"] = growth
    if top_gap:
        flags.append("pier_top_extended")
    n_open = sum(out.recs[i]["section"].open for i in out.valid)
    if proj.get("open") or n_open > len(out.valid) // 2:
        flags.append("pier_partial_scan_completed")
    if cyl is not None:
        return _cylinder_element(cluster, cyl, cone, top_gap, slices, pset_shape, flags)

    prism = _prism_model(out.recs, out.valid) if quads is None and prismatic else None
    slice_flags: list[str] = []
    solids, props, ring = _stacked_slices(cluster.name, out, out.owner(z_mid), quads, prism,
                                          edges, counts, z_mid, slice_flags)
    hammerhead_like = prismatic is False and quads is None
    if hammerhead_like and plane is None and len(solids) >= 3:
        solids, props = _with_flare(cluster.name, pts, edges, solids, props, max_edge, slice_flags)
    if profiled is not None and _slices_score(profiled[0], pts) <= _slices_score(solids, pts):
        # the faces followed along the height explain the points at least as well as the
        # slices' outlines (a one-sided face's scatter can bias a profile: then the outlines)
        (solids, props, ring), slice_flags = profiled, profiled_flags
    flags.extend(slice_flags)
    if plane is not None:
        _add_sloped_top(cluster.name, ring, plane, z, z_lo, z_hi, solids, props)
        flags.append("pier_sloped_top")
        pset_shape["TopSlope"] = float(np.hypot(plane[1], plane[2]))
    return Element(kind="pier", name=cluster.name, cluster=cluster.name, solids=solids,
                   slice_properties=props, psets={KINDS["pier"].element_pset: pset_shape}, flags=flags)


def _sparse_pier(cluster: Cluster, pts: np.ndarray, n_strays: int, ceiling: float | None,
                 max_top_gap: float, flags: list[str]) -> Element:
    """A pier of fewer than MIN_POINTS points: too few to slice (a few points per slice), enough
    for its plan outline.  One vertical solid from the lowest to the highest point (raised to a
    close ceiling): a circle, the quadrilateral fitted to the faces or the outline, by the class
    of the outline of all the points (flag ``pier_sparse_fit``).  A missing pier would leave the
    deck floating; a prism of the right footprint and height is what a modeller draws from a
    sparse scan, flagged for checking."""
    try:
        sec = section_polygon(pts[:, :2], what=f"pier {cluster.name!r}")
        feats = polygon_features(sec.polygon)
    except FitError as exc:
        raise FitError(f"pier {cluster.name!r}: {len(pts)} points give no usable outline "
                       f"({exc.message})", where=cluster.where,
                       hint="check the label, or merge it with the rest of the pier") from None
    shape_class = classify_section(feats)
    z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
    top_gap = _top_gap(ceiling, z1, max_top_gap)
    flags = flags + ["pier_sparse_fit"] + (["pier_top_extended"] if top_gap else [])
    pset = _shape_pset(feats, shape_class, shape_class, None, n_strays, ceiling, top_gap)
    if shape_class == "circular":
        circle = sec.circle if sec.circle is not None else fit_circle(pts[:, :2])
        cyl = {"bottom": np.array([*circle.center, z0]), "direction": np.array([0.0, 0.0, 1.0]),
               "radius": float(circle.radius), "length": z1 - z0,
               "radii": np.array([circle.radius]), "x_axis": np.array([1.0, 0.0, 0.0])}
        return _cylinder_element(cluster, cyl, False, top_gap, 1, pset, flags)
    ring = sec.ring
    if shape_class == "quadrilateral":
        ring = refine_quadrilateral(pts[:, :2], feats["largest_quadrilateral"])
    if polygon_area(ring) < 0:
        ring = ring[::-1]
    solid = _level_slice(ring, z0, z1 + top_gap, f"{cluster.name} slice 0")
    props = [{"Area": float(solid.profile.area), "Height": z1 + top_gap - z0,
              "PointCount": int(len(pts)), "Elevation": z0, "ShapeClass": shape_class,
              "Outline": "closed" if sec.completion is None else sec.completion}]
    return Element(kind="pier", name=cluster.name, cluster=cluster.name, solids=[solid],
                   slice_properties=props, psets={KINDS["pier"].element_pset: pset}, flags=flags)


def _pier_points(cluster: Cluster, slices: int) -> tuple[np.ndarray, int, list[str]]:
    """The checked points (N, 3) without the strays (:func:`stray_mask`), their count and the
    flags so far."""
    pts = _check(cluster, slices)
    keep = stray_mask(pts)
    n_strays = int(np.count_nonzero(~keep))
    flags: list[str] = []
    if n_strays:
        pts = _check(Cluster(cluster.label, cluster.name, pts[keep], source=cluster.source), slices)
        flags.append("pier_strays_dropped")
    return pts, n_strays, flags


def _projection(cluster: Cluster, pts: np.ndarray, max_edge: float | None) -> tuple[dict, str]:
    """The paper's shape features of the XY projection (at most PROJECTION_POINTS) and its class."""
    proj_pts = pts[:, :2]
    if len(proj_pts) > PROJECTION_POINTS:
        proj_pts = proj_pts[stable_sample(pts, PROJECTION_POINTS)]
    try:
        proj = shape_features(proj_pts, max_edge=max_edge)
    except FitError as exc:
        raise FitError(f"pier {cluster.name!r}: its XY projection has no usable outline "
                       f"({exc.message})", where=cluster.where, hint="the cluster is degenerate") from None
    return proj, classify_section(proj)


#: Share of a pier's height within which an output slice's middle counts as on an outline edge.
TIE_SHARE = 1e-6


@dataclass
class _Outlines:
    """The outline slices of a pier: one record per slice (:func:`_slice_sections`), the ones
    with a section (``valid``) and the count ``n``."""

    recs: list[dict]
    valid: list[int]
    n: int

    @classmethod
    def sliced(cls, pts: np.ndarray, n: int, max_edge: float | None, share_outline: bool) -> "_Outlines":
        recs = _slice_sections(pts, n, max_edge, share_outline)
        valid = [i for i, r in enumerate(recs) if r["section"] is not None]
        return cls(recs=recs, valid=valid, n=n)

    def owner(self, z_mid: np.ndarray) -> np.ndarray:
        """The outline slice each output slice (mid heights ``z_mid``) lies in.

        Both are equal divisions of (about) one height, so a middle can sit exactly on an
        outline edge (20 output slices over 16 outlines: the 3rd, 8th, 13th and 18th), where
        the rounding of a 1e-9 m move of the points would pick either side: a middle within
        TIE_SHARE of the height of an edge takes the outline above it."""
        o_edges = np.array([self.recs[0]["z0"]] + [r["z1"] for r in self.recs])
        lift = TIE_SHARE * max(float(o_edges[-1] - o_edges[0]), 1e-9)
        return np.clip(np.searchsorted(o_edges, np.asarray(z_mid) + lift, side="right") - 1, 0, self.n - 1)


#: A pier leaning so that an outline slice's section moves more than this (m) over its height is
#: re-sliced sheared upright to read its section's shape.
LEAN_SMEAR = 0.01


def _class_share(out: _Outlines, shape_class: str) -> float:
    """The share of the outline slices whose section reads ``shape_class``."""
    votes = [r["class"] for r in out.recs if r["class"] is not None]
    return votes.count(shape_class) / len(votes) if votes else 0.0


def _upright_outlines(pts: np.ndarray, out: _Outlines, max_edge: float | None,
                      share_outline: bool) -> "_Outlines | None":
    """The outline slices of the points sheared upright by the lean of the outline centroids
    (a line in z), or None when the pier does not lean (or has too few outlines to tell)."""
    if len(out.valid) < 3:
        return None
    zs = np.array([0.5 * (out.recs[i]["z0"] + out.recs[i]["z1"]) for i in out.valid])
    cen = np.array([np.asarray(out.recs[i]["section"].polygon.centroid.coords[0]) for i in out.valid])
    w = np.sqrt(np.array([out.recs[i]["n"] for i in out.valid], dtype=np.float64))
    z_ref = float(np.average(zs, weights=w))
    design = np.column_stack([np.ones_like(zs), zs - z_ref]) * w[:, None]
    lean = np.linalg.lstsq(design, cen * w[:, None], rcond=None)[0][1]
    height = float(np.ptp(pts[:, 2])) / out.n
    if float(np.linalg.norm(lean)) * height < LEAN_SMEAR:
        return None
    upright = pts.copy()
    upright[:, :2] -= (pts[:, 2] - z_ref)[:, None] * lean[None, :]
    return _Outlines.sliced(upright, out.n, max_edge, share_outline)


#: A pier whose length along its long axis changes by more than this share over its height (a
#: flare) is re-sliced with that length normalised to read its section's shape.
FLARE_SPREAD = 0.05
#: Fewest points of each height bin the length along the long axis is measured in.
FLARE_BIN_POINTS = 30


def _unflared_outlines(pts: np.ndarray, out: _Outlines, max_edge: float | None,
                       share_outline: bool) -> "_Outlines | None":
    """The outline slices of the points with their length along the plan's long axis
    normalised to its median over the height, or None when that length does not change (by
    FLARE_SPREAD).  A flared column's thick horizontal slices smear its sloped end faces into
    bands along the axis, so their outlines read 'other' although every horizontal section is
    a rectangle; normalised, a flare reads quadrilateral, a rounded-end wall still does not
    (its ends are round at every height)."""
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)
    ax = principal_axis(xy)
    u = xy @ ax
    n_bins = int(min(20, len(pts) // FLARE_BIN_POINTS))
    if n_bins < 3:
        return None
    edges, order, bounds = _z_bins(pts[:, 2], n_bins)
    lo, hi = np.empty(n_bins), np.empty(n_bins)
    for i in range(n_bins):
        ui = u[order[bounds[i]:bounds[i + 1]]]
        if len(ui) < 10:
            return None
        lo[i], hi[i] = np.percentile(ui, [2.0, 98.0])
    length = hi - lo
    ref = float(np.median(length))
    if ref <= 0 or float(np.ptp(length)) < FLARE_SPREAD * ref:
        return None
    zm = 0.5 * (edges[:-1] + edges[1:])
    mid, ln = np.interp(pts[:, 2], zm, 0.5 * (lo + hi)), np.interp(pts[:, 2], zm, length)
    flat = pts.copy()
    flat[:, :2] += np.outer((u - mid) * (ref / np.maximum(ln, 1e-6) - 1.0), ax)
    return _Outlines.sliced(flat, out.n, max_edge, share_outline)


def _reread_other(pts: np.ndarray, out: _Outlines, max_edge: float | None, share_outline: bool
                  ) -> tuple[str, bool, _Outlines]:
    """The class of a pier whose outline slices voted 'other', re-read from its points with a
    lean or a flare taken out: (class, whether 'circular' is only a try, the deciding slices)."""
    upright = _upright_outlines(pts, out, max_edge, share_outline)
    if upright is not None and _class_share(upright, "circular") >= CIRCULAR_EVIDENCE:
        # a leaning column's thick horizontal slices are smeared along the lean (a round
        # column's into stadiums); sheared upright, they show the section: try the cylinder
        return "circular", True, upright
    if _class_share(out, "quadrilateral") > 0:
        unflared = _unflared_outlines(pts, out, max_edge, share_outline)
        if unflared is not None and _vote(unflared.recs)[0] == "quadrilateral":
            # a flared column: every section is a quadrilateral (modelled slice by slice)
            return "quadrilateral", False, unflared
    return "other", False, out


def _voted_class(out: _Outlines, proj_class: str) -> tuple[str, str, bool]:
    """The class to try (the slices' vote, the projection's with fewer than 3 slices, or
    "circular" to be tried), the class voted, and whether "circular" is only a try."""
    shape_class = _vote(out.recs)[0]
    if out.n < 3:                              # too few slices to vote: the paper's projection rule
        shape_class = proj_class
    circular_share = _class_share(out, "circular")
    if shape_class != "circular" and (out.n < 3 or (
            shape_class == "other" and circular_share >= CIRCULAR_EVIDENCE)):
        # partly scanned or tilted round columns split the vote (an arc's outline, a smeared
        # projection): the cylinder (or cone) fitted to all the points settles it when it
        # explains them to the noise - the class is the section's shape
        return "circular", shape_class, True
    return shape_class, shape_class, False


def _circular(pts: np.ndarray, slices: int, voted: str, tried: bool, flags: list[str]
              ) -> tuple[str, dict | None, bool]:
    """The class after fitting the cylinder (or cone), the cylinder (None when rejected) and
    whether it is a cone."""
    try:
        cyl = fit_cylinder(pts, slices=slices)
    except FitError:
        cyl = None
    if cyl is not None and _cone_ok(cyl) and (not _cylinder_ok(cyl) or _taper_significant(cyl)):
        flags.append("pier_tapered")           # still circular: the class is the section's shape
        return "circular", cyl, True
    if cyl is None or not _cylinder_ok(cyl):
        if tried:                              # only a try: the vote (or the projection) stands
            return voted, None, False
        flags.append("pier_cylinder_rejected")
        return "other", None, False
    return "circular", cyl, False


def _top(pts: np.ndarray, cyl: dict | None, ceiling: float | None, max_top_gap: float
         ) -> tuple[np.ndarray | None, float, float, float]:
    """The sloped top's plane (or None), the low and high heights of the top (m) and the gap
    (m) by which the top is raised to the ceiling."""
    z = pts[:, 2]
    plane = _top_plane(pts) if cyl is None else None
    z_lo = z_hi = float(z.max())
    if plane is not None:
        zp = plane[0] + pts[:, :2] @ plane[1:]
        z_lo, z_hi = float(zp.min()), float(zp.max())
        if not (z.min() + 0.5 * np.ptp(z) < z_lo < z_hi):
            plane, z_lo, z_hi = None, float(z.max()), float(z.max())
    top_gap = _top_gap(ceiling, z_lo if cyl is None else _cylinder_top(cyl), max_top_gap)
    if top_gap and cyl is None:
        # the unscanned top under the deck: the level top (or the sloped top's plane) moves up
        z_lo, z_hi = z_lo + top_gap, z_hi + top_gap
        if plane is not None:
            plane = plane + np.array([top_gap, 0.0, 0.0])
    return plane, z_lo, z_hi, top_gap


#: A pier whose widest outline slice is longer than this many times its narrowest carries a head
#: (a hammerhead: cantilevers that carry the bearings, class "other"); a column whose
#: quadrilateral section widens less towards its top is a flared column (class "quadrilateral").
HEAD_GROWTH = 2.0


def _section_growth(out: _Outlines) -> float:
    """The long side of the widest outline slice's enclosing rectangle over the narrowest's."""
    sides = []
    for i in out.valid:
        rect = out.recs[i]["features"]["enclosing_rectangle"]
        sides.append(float(np.linalg.norm(np.roll(rect, -1, axis=0) - rect, axis=1).max()))
    return float(max(sides) / max(min(sides), 1e-9)) if sides else 1.0


def _straight_quads(recs: list[dict], z_mid: np.ndarray) -> list[np.ndarray] | None:
    """The output slices' quadrilaterals, linear in height, when the slices' quadrilaterals agree
    and no dissenting slice sticks out (a hammerhead); else None."""
    q_out = _slice_quads(recs)
    quads = _linear_quads(recs, q_out, z_mid) if _quads_consistent(recs, q_out) else None
    if quads is not None and not _dissenters_inside(recs, q_out):
        return None
    return quads


def _shape_pset(proj: dict, proj_class: str, shape_class: str, share: float | None, n_strays: int,
                ceiling: float | None, top_gap: float) -> dict:
    """The pier's one class and its evidence as numbers (``share`` None: not sliced, no vote)."""
    pset = {
        "ShapeClass": shape_class,
        "ThinnessRatio": float(proj["thinness"]),
        "AchOverAer": float(proj["ch_over_er"]),
        "AlqOverAer": float(proj["lq_over_er"]),
        # one class per pier: the projection's class is evidence, recorded as its numbers above
        # and whether it agrees, not as a second class that may contradict ShapeClass
        "ProjectionAgrees": bool(proj_class == shape_class),
        "StrayPointsDropped": n_strays,
    }
    if share is not None:
        pset["SliceVoteShare"] = share
    if ceiling is not None and np.isfinite(ceiling):
        pset["Ceiling"] = float(ceiling)
        pset["TopExtension"] = float(top_gap)
    return pset


def _cylinder_element(cluster: Cluster, cyl: dict, cone: bool, top_gap: float, slices: int,
                      pset_shape: dict, flags: list[str]) -> Element:
    r, length = cyl["radius"], cyl["length"]
    b, d = cyl["bottom"], cyl["direction"]
    if top_gap:
        length += top_gap / max(float(d[2]), 1e-6)
    prof = Profile(kind="circle", radius=r, name=f"Circle D={2 * r:.3f} m")
    solids = ([Extrusion(profile=prof, origin=b, x_axis=cyl["x_axis"], z_axis=d, depth=length)]
              if not cone else _cone_solids(cyl, top_gap, slices))
    pset_shape["SliceRadiusStd"] = float(np.std(cyl["radii"]))
    props = {"Position": f"{b[0]:.4f},{b[1]:.4f},{b[2]:.4f}",
             "Direction": f"{d[0]:.6f},{d[1]:.6f},{d[2]:.6f}",
             "Diameter": 2.0 * r, "Length": length}
    if cone:
        props.update(BottomDiameter=2.0 * float(np.polyval(cyl["taper"], 0.0)),
                     TopDiameter=2.0 * float(np.polyval(cyl["taper"], cyl["length"])),
                     TaperResidual=float(np.percentile(np.abs(
                         cyl["radii"] - np.polyval(cyl["taper"], cyl["stations"])), 90)))
    return Element(
        kind="pier", name=cluster.name, cluster=cluster.name, solids=solids,
        psets={KINDS["pier"].element_pset: pset_shape, "Pset_CylinderProperties": props},
        flags=flags)


def _level_slice(ring: np.ndarray, z0: float, z1: float, name: str) -> Extrusion:
    """A vertical extrusion of plan ring ``ring`` (M, 2) from z0 to z1, placed at its centroid."""
    centre = np.asarray(Polygon(ring).centroid.coords[0])
    prof = Profile(kind="polygon", points=ring - centre, name=name)
    return Extrusion(profile=prof, origin=[centre[0], centre[1], z0],
                     x_axis=[1.0, 0.0, 0.0], z_axis=[0.0, 0.0, 1.0], depth=z1 - z0)


def _stacked_slices(name: str, out: _Outlines, owner: np.ndarray, quads: list | None,
                    prism: dict | None, edges: np.ndarray, counts: np.ndarray, z_mid: np.ndarray,
                    flags: list[str]) -> tuple[list[Extrusion], list[dict], np.ndarray]:
    """One extrusion per output slice with its properties, and the top slice's ring (plan)."""
    solids, props = [], []
    ring = None
    for i in range(len(z_mid)):
        src = int(owner[i])
        if src not in out.valid:
            src = _nearest_valid(src, out.valid)
            if "pier_slice_borrowed" not in flags:
                flags.append("pier_slice_borrowed")
        sec = out.recs[src]["section"]
        ring = quads[i] if quads is not None else sec.ring
        if polygon_area(ring) < 0:
            ring = ring[::-1]
        if quads is None and prism is not None:
            # a prism (tapered / inclined): the outline scaled and moved to this slice's height
            c_src = np.asarray(sec.polygon.centroid.coords[0])
            f = float(np.sqrt(max(prism["area"](z_mid[i]), 1e-9) / sec.polygon.area))
            ring = (ring - c_src) * f + prism["centre"](z_mid[i])
        z0, z1 = float(edges[i]), float(edges[i + 1])
        solid = _level_slice(ring, z0, z1, f"{name} slice {i}")
        solids.append(solid)
        props.append({"Area": float(solid.profile.area), "Height": z1 - z0,
                      "PointCount": int(counts[i]), "Elevation": z0,
                      "ShapeClass": out.recs[src]["class"] or "",
                      "Outline": "closed" if sec.completion is None else sec.completion})
    return solids, props, ring


def _with_flare(name: str, pts: np.ndarray, edges: np.ndarray, solids: list, props: list,
                max_edge: float | None, flags: list[str]) -> tuple[list, list]:
    """The slices with the flare's thin slices (:func:`_flare_slices`) in place of the output
    slices they cover, when the pier flares."""
    flare = _flare_slices(pts, edges, np.array([pr["Area"] for pr in props]), max_edge)
    if flare is None:
        return solids, props
    keep_s = [(i, sl, pr) for i, (sl, pr) in enumerate(zip(solids, props))
              if not any(edges[i] - 1e-9 <= a and b <= edges[i + 1] + 1e-9
                         for a, b, _, _ in flare)]
    items = [(float(edges[i]), sl, pr) for i, sl, pr in keep_s]
    for j, (a, b, ring, cnt) in enumerate(flare):
        solid = _level_slice(ring, a, b, f"{name} flare {j}")
        items.append((a, solid, {"Area": float(solid.profile.area), "Height": b - a,
                                 "PointCount": cnt, "Elevation": a, "ShapeClass": "other",
                                 "Outline": "flare, mid-height section"}))
    items.sort(key=lambda it: it[0])
    flags.append("pier_flare_sliced")
    return [it[1] for it in items], [it[2] for it in items]


def _add_sloped_top(name: str, top_ring: np.ndarray, plane: np.ndarray, z: np.ndarray, z_lo: float,
                    z_hi: float, solids: list, props: list) -> None:
    """Append thin slices of the top section ``top_ring``, each cut where the top plane is below
    it (a sloped top)."""
    n_top = int(np.clip(np.ceil((z_hi - z_lo) / TOP_STEP), 1, 40))
    t_edges = np.linspace(z_lo, z_hi, n_top + 1)
    t_counts = np.histogram(z[z > z_lo], bins=t_edges)[0]
    for j in range(n_top):
        cut = _clip_below_plane(top_ring, plane, 0.5 * (t_edges[j] + t_edges[j + 1]))
        if cut is None:
            continue
        solid = _level_slice(cut, float(t_edges[j]), float(t_edges[j + 1]), f"{name} top {j}")
        h = float(t_edges[j + 1] - t_edges[j])
        solids.append(solid)
        props.append({"Area": float(solid.profile.area), "Height": h, "PointCount": int(t_counts[j]),
                      "Elevation": float(t_edges[j]), "ShapeClass": props[-1]["ShapeClass"],
                      "Outline": "cut by the sloped top"})

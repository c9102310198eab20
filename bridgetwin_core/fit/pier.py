"""Pier fitter (Lu & Brilakis, section 3.4.3): shape class, then a cylinder or stacked slices.

1. The points are cut into ``slices`` horizontal slices; every slice gets a closed section outline
   (:func:`~bridgetwin_core.fit.shape_features.section_polygon`: de-biased concave hull, or a fitted
   circle / rectangle where only part of the surface was scanned), the paper's three features and a
   class.  The paper's features of the whole XY projection are computed too and recorded.
2. The pier's class is the class of at least 60 % of its slices, confirmed by the geometry along the
   height: a *circular* pier must have consistent slice circles (radius spread <= 5 %, noise-level
   residuals); a *quadrilateral* pier must have slice widths and depths varying linearly with
   height (a prism or a tapered prism, within max(3 cm, 5 %)).  Anything else is *other*.  Voting on
   slices instead of the projection alone keeps an inclined cylinder circular (its projection is
   smeared into a stadium) and makes a hammerhead "other" (its projection is just the head's
   rectangle).
3. Circular: a robust circle per horizontal slice (Kasa + Gauss-Newton, visible arc only) gives the
   centres, a line through them the axis A->B; the points are re-sliced perpendicular to the axis
   (twice, refining the axis) and the slice radii averaged.  One Extrusion with a circle profile at
   the bottom centre along the axis; ``Pset_CylinderProperties`` (Position, Direction, Diameter,
   Length).
4. Quadrilateral: per slice a quadrilateral whose four sides are lines fitted through the points of
   each face (not the noisy hull's outer band), extruded over the slice height.  Other: per slice the
   section outline itself.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon

from ..clusters import Cluster
from ..errors import FitError
from ..model import Element, Extrusion, Profile
from .shape_features import (
    classify_section, fit_circle, polygon_features, refine_quadrilateral, ring_area,
    section_polygon, shape_features,
)

#: Fewest points a pier cluster may have.
MIN_POINTS = 100
#: Fewest points a slice needs to get its own outline (sparser slices borrow a neighbour's).
MIN_SLICE_POINTS = 30
#: Share of the slices that must agree on a class.
VOTE_SHARE = 0.6


def _where(cluster: Cluster) -> str:
    return cluster.source or cluster.name


def _check(cluster: Cluster, slices: int) -> np.ndarray:
    pts = np.asarray(cluster.points, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not isinstance(slices, (int, np.integer)) or slices < 1:
        raise FitError(f"pier {cluster.name!r}: slices must be a positive integer, got {slices!r}",
                       where=_where(cluster))
    if len(pts) < MIN_POINTS:
        raise FitError(f"pier {cluster.name!r} has only {len(pts)} points; at least {MIN_POINTS} are "
                       "needed to fit a pier", where=_where(cluster),
                       hint="check the label, or merge it with the rest of the pier")
    ext = np.ptp(pts, axis=0)
    if ext[2] < 0.05:
        raise FitError(f"pier {cluster.name!r} is flat (height {ext[2]:.3f} m); a pier needs a height",
                       where=_where(cluster), hint="is this cluster really a pier?")
    if max(ext[0], ext[1]) < 0.02:
        raise FitError(f"pier {cluster.name!r} has no horizontal extent ({max(ext[:2]):.3f} m)",
                       where=_where(cluster), hint="the cluster is degenerate")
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


def fit_cylinder(points: np.ndarray, *, slices: int = 20) -> dict:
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
    s0, s1 = float(s.min()), float(s.max())
    return {"bottom": a + s0 * t, "direction": t, "radius": radius, "length": s1 - s0,
            "radii": rad, "rms": rms, "x_axis": e1, "n_slices": len(circles)}


def _cylinder_ok(cyl: dict) -> bool:
    rad = cyl["radii"]
    r = cyl["radius"]
    spread = float(np.std(rad) / r) if len(rad) > 1 else 0.0
    return spread <= 0.05 and float(np.median(cyl["rms"])) <= 0.01 + 0.02 * r


# --------------------------------------------------------------------------------------------
# slices
# --------------------------------------------------------------------------------------------

def _slice_sections(pts: np.ndarray, slices: int, alpha: float | None) -> list[dict]:
    z = pts[:, 2]
    edges = np.linspace(z.min(), z.max(), slices + 1)
    idx = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, slices - 1)
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(slices + 1))
    out = []
    for i in range(slices):
        sel = order[bounds[i]:bounds[i + 1]]
        rec = {"z0": float(edges[i]), "z1": float(edges[i + 1]), "n": int(len(sel)),
               "points": pts[sel, :2], "section": None, "features": None, "class": None}
        if len(sel) >= MIN_SLICE_POINTS:
            try:
                sec = section_polygon(pts[sel, :2], length=alpha, what=f"pier slice {i}")
                feats = polygon_features(sec.polygon)
                rec.update(section=sec, features=feats, **{"class": classify_section(feats)})
            except FitError:
                pass
        out.append(rec)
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
        if r["section"] is None:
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


def _nearest_valid(i: int, valid: list[int]) -> int:
    return min(valid, key=lambda j: (abs(j - i), j))


# --------------------------------------------------------------------------------------------
# the fitter
# --------------------------------------------------------------------------------------------

def fit_pier(cluster: Cluster, *, slices: int = 20, alpha: float | None = None) -> Element:
    """Fit one pier cluster; see the module docstring.

    ``slices``: number of horizontal slices (the paper used 20).  ``alpha``: concave hull boundary
    length in metres (``None`` = adaptive).  Returns an Element of kind ``"pier"`` with one circular
    Extrusion (circular piers) or one Extrusion per slice, ``Pset_PierShape`` (ShapeClass and the
    paper's features of the XY projection), ``Pset_CylinderProperties`` for cylinders and per-slice
    Area / Height / PointCount / Elevation.  Raises FitError for too few or degenerate points.
    """
    pts = _check(cluster, slices)
    where = _where(cluster)
    flags: list[str] = []

    try:
        proj = shape_features(pts[:, :2], length=alpha)
    except FitError as exc:
        raise FitError(f"pier {cluster.name!r}: its XY projection has no usable outline "
                       f"({exc.message})", where=where, hint="the cluster is degenerate") from None
    proj_class = classify_section(proj)

    n_slices = int(max(1, min(slices, len(pts) // MIN_SLICE_POINTS)))
    recs = _slice_sections(pts, n_slices, alpha)
    valid = [i for i, r in enumerate(recs) if r["section"] is not None]
    if not valid:
        raise FitError(f"pier {cluster.name!r}: no slice has enough points for an outline "
                       f"({len(pts)} points in {n_slices} slices)", where=where,
                       hint="use fewer slices")
    shape_class, share = _vote(recs)
    if n_slices < 3:                            # too few slices to vote: the paper's projection rule
        shape_class = proj_class

    cyl = None
    if shape_class == "circular":
        try:
            cyl = fit_cylinder(pts, slices=slices)
        except FitError:
            cyl = None
        if cyl is None or not _cylinder_ok(cyl):
            shape_class, cyl = "other", None
            flags.append("pier_cylinder_rejected")

    quads = None
    if shape_class == "quadrilateral":
        quads = _slice_quads(recs)
        if not _quads_consistent(recs, quads):
            shape_class, quads = "other", None

    pset_shape = {
        "ShapeClass": shape_class,
        "ThinnessRatio": float(proj["thinness"]),
        "AchOverAer": float(proj["ch_over_er"]),
        "AlqOverAer": float(proj["lq_over_er"]),
        "ProjectionShapeClass": proj_class,
        "SliceVoteShare": share,
    }
    n_open = sum(recs[i]["section"].open for i in valid)
    if proj.get("open") or n_open > len(valid) // 2:
        flags.append("pier_partial_scan_completed")

    if cyl is not None:
        r, length = cyl["radius"], cyl["length"]
        b, d = cyl["bottom"], cyl["direction"]
        prof = Profile(kind="circle", radius=r, name=f"Circle D={2 * r:.3f} m")
        solid = Extrusion(profile=prof, origin=b, x_axis=cyl["x_axis"], z_axis=d, depth=length)
        pset_shape["SliceRadiusStd"] = float(np.std(cyl["radii"]))
        return Element(
            kind="pier", name=cluster.name, cluster=cluster.name, solids=[solid],
            psets={"Pset_PierShape": pset_shape,
                   "Pset_CylinderProperties": {
                       "Position": f"{b[0]:.4f},{b[1]:.4f},{b[2]:.4f}",
                       "Direction": f"{d[0]:.6f},{d[1]:.6f},{d[2]:.6f}",
                       "Diameter": 2.0 * r, "Length": length}},
            flags=flags)

    solids, props = [], []
    for i, r in enumerate(recs):
        src = i if i in valid else _nearest_valid(i, valid)
        if src != i and "pier_slice_borrowed" not in flags:
            flags.append("pier_slice_borrowed")
        if quads is not None and quads[src] is not None:
            ring = quads[src]
        else:
            ring = recs[src]["section"].ring
        if ring_area(ring) < 0:
            ring = ring[::-1]
        centre = np.asarray(Polygon(ring).centroid.coords[0])
        prof = Profile(kind="polygon", points=ring - centre, name=f"{cluster.name} slice {i}")
        h = r["z1"] - r["z0"]
        solids.append(Extrusion(profile=prof, origin=[centre[0], centre[1], r["z0"]],
                                x_axis=[1.0, 0.0, 0.0], z_axis=[0.0, 0.0, 1.0], depth=h))
        sec = recs[src]["section"]
        props.append({"Area": float(prof.area), "Height": float(h), "PointCount": int(r["n"]),
                      "Elevation": float(r["z0"]),
                      "ShapeClass": recs[src]["class"] or "",
                      "Outline": "closed" if sec.completion is None else sec.completion})
    return Element(kind="pier", name=cluster.name, cluster=cluster.name, solids=solids,
                   slice_properties=props, psets={"Pset_PierShape": pset_shape}, flags=flags)

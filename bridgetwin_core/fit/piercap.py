"""Pier cap: the concave hull of the plan projection extruded vertically (paper 3.4.2).

Accuracy measures beyond the paper's literal recipe:

* the outline comes from the *side faces* where they were scanned: the points between the bottom
  and top faces project onto a ring around the plan outline, which the de-biased hull (:mod:`.hull`)
  follows to ~1-2 mm; the bottom (and top) faces fill the interior and would bias the outline, so
  they are only used when the side band is missing part of the outline;
* the bottom and top elevations are the robust levels of the horizontal faces (the median of the
  lowest / highest few cm) when such a face was scanned, not the extreme noisy point; otherwise the
  0.1 / 99.9 percentile.  In real scans the top of a cap is hidden by the deck, so the top is where
  the scan of the sides ends (the cap's contact with the bearings/deck).
"""

from __future__ import annotations

import numpy as np
import shapely

from ..clusters import Cluster
from ..errors import FitError
from ..model import Element, Extrusion, Profile
from .hull import Hull, fit_hull

__all__ = ["fit_piercap", "face_level"]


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


def _outline(points: np.ndarray, bottom: float, top: float, alpha: float | None,
             what: str) -> tuple[Hull, str]:
    height = top - bottom
    margin = max(0.03, 0.1 * height)
    z = points[:, 2]
    side = (z > bottom + margin) & (z < top - margin)
    full = fit_hull(points[:, :2], length=alpha, what=what)
    if side.sum() >= 100:
        try:
            ring = fit_hull(points[side, :2], length=alpha, what=what)
        except FitError:
            return full, "all_points"
        # the side band must cover the plan outline (the full projection) to be trusted
        outside = ~shapely.contains_xy(ring.polygon.buffer(0.02), points[::7, 0], points[::7, 1])
        if ring.area >= 0.97 * full.area and outside.mean() < 0.01:
            return ring, "side_faces"
    return full, "all_points"


def side_top(z: np.ndarray) -> float:
    """Where the scanned side faces of a cap end (its top edge when the top face is hidden).

    The girders or the deck shadow the top of the sides, so the points thin out towards the top
    edge and a percentile lies centimetres below it: the robust maximum (the k-th highest height,
    k = 0.03 % of the points, at least 3) is used; stray points were removed before (twin()).
    """
    z = np.asarray(z, dtype=np.float64)
    k = int(min(len(z), max(3, round(3e-4 * len(z)))))
    return float(np.partition(z, len(z) - k)[len(z) - k])


def fit_piercap(cluster: Cluster, *, alpha: float | None = None,
                ceiling: float | None = None) -> Element:
    """Fit a pier cap cluster as one vertical extrusion of its plan outline (kind "piercap").

    ``alpha`` is the concave hull's maximum boundary edge length in metres (``None`` = adaptive,
    a few cm on dense scans; see :mod:`.hull`).  Pset_PierCapProperties: Area (m2), Height (m),
    PointCount, BottomElevation, TopElevation (m, local frame), Length and Width (m, along and
    across the principal axis of the outline), OutlineSource, TopSource.  When the top face was not
    scanned the top is where the side faces end (:func:`side_top`); ``ceiling`` (the deck soffit
    above the cap, m, from twin()) replaces it when it lies within 0.15 m above: the cap meets the
    deck there.  Raises FitError for too few or degenerate points.
    """
    where = cluster.source or cluster.name
    pts = cluster.points
    if len(pts) < 10:
        raise FitError(f"pier cap {cluster.name}: only {len(pts)} points, too few to fit",
                       where=where, hint="check the cluster")
    if not np.all(np.isfinite(pts)):
        raise FitError(f"pier cap {cluster.name}: the points contain NaN or infinite coordinates",
                       where=where)
    bottom, bottom_face = face_level(pts[:, 2], "bottom")
    top, top_face = face_level(pts[:, 2], "top")
    top_source = "top_face" if top_face else "percentile"
    if not top_face:
        edge = side_top(pts[:, 2])
        if edge > bottom:
            top, top_source = edge, "side_faces"
        if ceiling is not None and np.isfinite(ceiling) and top - 0.05 <= ceiling <= top + 0.15:
            top, top_source = float(ceiling), "deck_soffit"
    height = top - bottom
    if height <= 0.01:
        raise FitError(f"pier cap {cluster.name}: the points have no height ({height:.3f} m)",
                       where=where, hint="a pier cap needs points on its sides")
    try:
        hull, source = _outline(pts, bottom, top, alpha, f"pier cap {cluster.name}")
    except FitError as exc:
        raise FitError(f"pier cap {cluster.name}: {exc.message}", where=where, hint=exc.hint) from None
    ring = hull.ring
    centre = np.asarray(hull.polygon.centroid.coords[0])
    rel = ring - centre
    box = np.asarray(shapely.oriented_envelope(hull.polygon).exterior.coords)[:4]
    edges = np.diff(np.vstack([box, box[:1]]), axis=0)
    ax = edges[int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))]
    ax = ax / np.hypot(*ax)
    if ax[0] < 0 or (ax[0] == 0 and ax[1] < 0):
        ax = -ax
    nrm = np.array([-ax[1], ax[0]])
    local = np.column_stack([rel @ ax, rel @ nrm])
    profile = Profile("polygon", points=local, name=f"{cluster.name} outline")
    solid = Extrusion(profile=profile, origin=np.array([centre[0], centre[1], bottom]),
                      x_axis=np.array([ax[0], ax[1], 0.0]), z_axis=np.array([0.0, 0.0, 1.0]),
                      depth=height)
    flags = list(hull.flags)
    if not top_face:
        flags.append("piercap_top_not_scanned")
    pset = {
        "Area": float(profile.area), "Height": float(height), "PointCount": int(len(pts)),
        "BottomElevation": float(bottom), "TopElevation": float(top),
        "Length": float(np.ptp(local[:, 0])), "Width": float(np.ptp(local[:, 1])),
        "OutlineSource": source, "TopSource": top_source, "BottomFaceScanned": bool(bottom_face),
        "TopFaceScanned": bool(top_face), "HullLength": float(hull.length),
    }
    return Element(kind="piercap", name=cluster.name, cluster=cluster.name, solids=[solid],
                   psets={"Pset_PierCapProperties": pset}, flags=flags)

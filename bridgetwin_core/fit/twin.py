"""Twinning: fit every labelled cluster with its label's fitter (paper 3.3-3.4).

Order: deck slabs first (their alignment is the context the girder matcher needs), then pier caps,
piers and girders.  ``BridgeModel.timings`` holds seconds per label and ``total``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..clusters import LABELS, Cluster, ClusterSet
from ..errors import Cancelled, FitError
from ..geometry.axes import principal_axis
from ..kinds import KINDS
from ..model import BridgeModel, ChosenParameter, Element, Extrusion
from ..params import TWIN_DEFAULTS, TwinParameters
from ..progress import ProgressCallback, report
from .alignment import add_bodies
from .outliers import OutlierResult, find_outliers
from .girder import (WHOLE_SHARE, GirderContext, SpanSection, fit_girder, fit_girder_to_span, girder_frame,
                     girder_section_of, span_family_margin, span_geometry, visible_share, FAMILY_MARGIN_SMALL)
from .girder_span import place_from_span
from .pier import fit_pier
from .piercap import face_level, fit_piercap
from .slab import SlabAlignment, deck_hints, fit_slab_with_alignment
from .stable import stable_sample

__all__ = ["twin", "chosen_parameters", "SlabContext", "slab_context", "girder_context", "SlabSoffit", "filter_clusters", "span_section_vote",
           "extend_girder_ends"]

#: Supports (pier caps / piers) closer than this along the alignment are one support (m).
SUPPORT_MERGE = 3.0


class SlabSoffit:
    """``soffit(xy) -> z``: the underside of a fitted slab at plan points (N, 2); NaN off the deck."""

    def __init__(self, alignment: SlabAlignment, edges: np.ndarray, profiles: list[np.ndarray]):
        self.alignment = alignment
        self.edges = np.asarray(edges, dtype=np.float64)
        self.profiles = profiles

    def __call__(self, xy) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2]
        s, w = self.alignment.station_offset(xy)
        out = np.full(len(xy), np.nan)
        n = len(self.profiles)
        k = np.floor((s - self.edges[0]) / (self.edges[-1] - self.edges[0]) * n).astype(np.int64)
        inside = (s >= self.edges[0]) & (s <= self.edges[-1])
        k = np.clip(k, 0, n - 1)
        for j in np.unique(k[inside]):
            sel = np.flatnonzero(inside & (k == j))
            ring = self.profiles[j]
            a, b = ring, np.roll(ring, -1, axis=0)
            ww = w[sel][:, None]
            lo = np.minimum(a[:, 0], b[:, 0])[None, :]
            hi = np.maximum(a[:, 0], b[:, 0])[None, :]
            span = (b[:, 0] - a[:, 0])[None, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (ww - a[None, :, 0]) / span
                y = a[None, :, 1] + t * (b[:, 1] - a[:, 1])[None, :]
            y = np.where((ww >= lo) & (ww <= hi) & (span != 0), y, np.inf)
            low = y.min(axis=1)
            out[sel] = np.where(np.isfinite(low), low + self.alignment.z(s[sel]), np.nan)
        return out


def _support_stations(al: SlabAlignment, clusters: list[Cluster], half_width: float) -> list[float]:
    stations = []
    for c in clusters:
        s, w = al.station_offset(c.centroid[None, :2])
        if abs(float(w[0])) <= half_width + 5.0 and al.s_start - 5.0 <= s[0] <= al.s_end + 5.0:
            stations.append(float(s[0]))
    stations.sort()
    merged: list[list[float]] = []
    for s in stations:
        if merged and s - merged[-1][-1] <= SUPPORT_MERGE:
            merged[-1].append(s)
        else:
            merged.append([s])
    return [float(np.mean(g)) for g in merged]


@dataclass(frozen=True)
class SlabContext:
    """What the other fitters and the alignment bodies take from one fitted deck slab.

    ``span_lengths``: distances between consecutive supports (deck ends, then pier caps / piers
    projected onto the alignment, merged within SUPPORT_MERGE), m; ``support_stations``: their
    stations (m); ``slab_slope``: mean grade (m/m); ``soffit``: the slab underside
    (:class:`SlabSoffit`); ``slab``: the slab element's name.
    """

    slab: str
    alignment: SlabAlignment
    soffit: SlabSoffit
    span_lengths: list[float]
    support_stations: list[float]
    slab_slope: float


def slab_context(element: Element, alignment: SlabAlignment, profiles: list[np.ndarray],
                 supports: list[Cluster]) -> SlabContext:
    """The :class:`SlabContext` of a fitted deck slab with the support clusters ``supports``."""
    props = element.slice_properties
    edges = np.array([p["Station"] for p in props] + [props[-1]["StationEnd"]])
    half_width = max(float(np.max(np.abs(r[:, 0]))) for r in profiles)
    inner = _support_stations(alignment, supports, half_width)
    inner = [s for s in inner if alignment.s_start + SUPPORT_MERGE < s < alignment.s_end - SUPPORT_MERGE]
    stations = [alignment.s_start] + inner + [alignment.s_end]
    return SlabContext(
        slab=element.name, alignment=alignment, soffit=SlabSoffit(alignment, edges, profiles),
        span_lengths=[float(b - a) for a, b in zip(stations[:-1], stations[1:])],
        support_stations=[float(s) for s in stations],
        slab_slope=float(element.psets[KINDS["slab"].element_pset]["MeanSlope"]))


def _nearest_context(cluster: Cluster, contexts: list[SlabContext]) -> SlabContext | None:
    if not contexts:
        return None
    if len(contexts) == 1:
        return contexts[0]
    best, best_d = None, np.inf
    for ctx in contexts:
        al = ctx.alignment
        s, w = al.station_offset(cluster.centroid[None, :2])
        ds = max(al.s_start - s[0], 0.0, s[0] - al.s_end)
        d = float(np.hypot(ds, w[0]))
        if d < best_d:
            best, best_d = ctx, d
    return best


def _ceiling(cluster: Cluster, ctx: SlabContext | None) -> float | None:
    """The lowest deck soffit above the plan footprint of ``cluster`` (None off the deck)."""
    if ctx is None or cluster.n_points < 10:
        return None
    sub = cluster.points[stable_sample(cluster.points, 400)]
    z = ctx.soffit(sub[:, :2])
    z = z[np.isfinite(z)]
    if len(z) < 0.5 * len(sub):
        return None
    return float(np.percentile(z, 5))


def _deck_direction(cluster: Cluster, ctx: SlabContext | None) -> np.ndarray | None:
    """The deck's 3D direction (unit, along the alignment, with its grade) at the plan centre of
    ``cluster``, None off a deck: a cap's sides and soffit are swept along it (fit_piercap)."""
    if ctx is None or cluster.n_points < 10:
        return None
    al = ctx.alignment
    s = np.atleast_1d(al.station_offset(cluster.centroid[None, :2])[0])
    t = np.asarray(al.tangent_xy(s), dtype=np.float64).reshape(-1)[:2]
    g = float(np.ravel(al.grade(s))[0])
    d = np.array([t[0], t[1], g])
    return d / np.linalg.norm(d) if np.all(np.isfinite(d)) else None


def _girders_over(cap: Cluster, clusters: ClusterSet) -> np.ndarray | None:
    """The girder points over the plan box of a pier cap (N, 3), None without any: the bottoms
    of girders bearing on the cap bound its hidden top (fit_piercap)."""
    lo, hi = cap.points[:, :2].min(axis=0) - 0.2, cap.points[:, :2].max(axis=0) + 0.2
    near = [g.points[np.all((g.points[:, :2] >= lo) & (g.points[:, :2] <= hi), axis=1)]
            for g in clusters.by_label("girder")]
    near = [p for p in near if len(p)]
    return np.concatenate(near) if near else None


def girder_context(cluster: Cluster, ctx: SlabContext | None) -> GirderContext | None:
    """The :class:`GirderContext` of a girder under the deck slab of ``ctx``: its span (index
    and length between the supports around the girder's middle station) and ``depth`` (slab
    the least room under the slab soffit above the girder's bottom line, m: :func:`_girder_depth`)."""
    if ctx is None:
        return None
    pts = cluster.points
    if len(pts) < 10:
        return GirderContext(slab=ctx.slab)
    centre = cluster.centroid
    s_g = float(ctx.alignment.station_offset(centre[None, :2])[0][0])
    st = ctx.support_stations
    i = int(np.clip(np.searchsorted(st, s_g) - 1, 0, len(st) - 2))
    room = _girder_room(pts, centre, ctx.soffit)
    return GirderContext(slab=ctx.slab, span_index=i, span_length=float(st[i + 1] - st[i]),
                         depth=None if room is None else room.depth,
                         depth_tolerance=0.0 if room is None else room.tolerance)


#: Stations along a girder at which the room under the slab is measured, and the share of its
#: length left out at either end (the slab's end faces, a support's points).
ROOM_STATIONS = 15
ROOM_END_SHARE = 0.03


@dataclasses.dataclass(frozen=True)
class Room:
    """The room under the slab above a girder's bottom line (m): ``depth`` its robust least
    height, ``tolerance`` how far the soffit estimate scatters about it (half the inter-quartile
    range of the stations' heights less the alignment's bow)."""

    depth: float
    tolerance: float


def _bow(a: np.ndarray, z: np.ndarray, plan: np.ndarray, soffit: Callable) -> np.ndarray:
    """How far the soffit ``z`` at the girder's stations ``a`` (plan points ``plan``) bows above
    their chord (a straight girder under a vertical curve): from the deck's alignment when
    ``soffit`` has one (:class:`SlabSoffit`: the rest is its profile, nominally one section),
    else from a quadratic fit of ``z``."""
    al = getattr(soffit, "alignment", None)
    if al is not None:
        zs = np.asarray(al.z(al.station_offset(plan)[0]), dtype=np.float64)
    elif len(a) >= 3:
        zs = np.polyval(np.polyfit(a, z, 2), a)
    else:
        return np.zeros_like(a)
    return zs - np.polyval(np.polyfit(a, zs, 1), a) if len(a) >= 2 else np.zeros_like(a)


def _girder_room(pts: np.ndarray, centre: np.ndarray, soffit: Callable) -> Room | None:
    """The :class:`Room` under the slab above the girder points ``pts`` (N, 3), or None when too
    few points are near its middle or the soffit is nowhere above it.  A girder is straight and
    its top touches the slab where the room is least: on a vertical curve the soffit bows away
    from the chord (9 cm over 35 m of a crest), so that bow is taken out, and its least value
    added to the median of the rest.  The rest is the soffit estimate per deck slice, whose slices
    scatter by a few cm (a hidden soffit bridged low): their least value would cap a span at the
    family's next shallower section, their median and spread (a tolerance) bound it."""
    try:
        frame = girder_frame(pts)
    except FitError:
        return None                       # not elongated: fit_girder says why
    xy = pts[:, :2] - centre[:2]
    th = frame.t[:2] / np.linalg.norm(frame.t[:2])
    along = xy @ th
    mid = np.abs(along) <= max(1.5, 0.05 * np.ptp(along))
    if mid.sum() < 20:
        return None
    # the girder's bottom at its centre: the heights less the slope along it (a 4 % grade over
    # the middle 3 m would put the face's level 6 cm low at one end)
    bottom, _ = face_level(pts[mid, 2] - frame.slope * along[mid], "bottom")
    lo, hi = np.quantile(along, [0.005, 0.995])
    inset = ROOM_END_SHARE * (hi - lo)
    a = np.linspace(lo + inset, hi - inset, ROOM_STATIONS)
    plan = centre[None, :2] + a[:, None] * th[None, :]
    z = soffit(plan)
    ok = np.isfinite(z) & (z - (bottom + frame.slope * a) > 0)
    if not ok.any():
        return None
    a, z, plan = a[ok], z[ok], plan[ok]
    room = z - (bottom + frame.slope * a)
    bow = _bow(a, z, plan, soffit)
    rest = room - bow
    q1, q2, q3 = np.quantile(rest, [0.25, 0.5, 0.75])
    return Room(depth=float(q2 + bow.min()), tolerance=float(0.5 * (q3 - q1)))


def _girder_depth(pts: np.ndarray, centre: np.ndarray, soffit: Callable) -> float | None:
    """The robust least room under the slab above a girder (:func:`_girder_room`), m, or None."""
    room = _girder_room(pts, centre, soffit)
    return None if room is None else room.depth


def span_section_vote(types: list[str], weights: list[float] | None = None, *, min_share: float = 0.5,
                      min_count: int = 2) -> str | None:
    """The section most girders of one span matched, when more than ``min_share`` of the matched
    girders' weight (not ``"unmatched"``; ``weights`` default 1 each) and at least ``min_count``
    of them agree; else None."""
    w = np.ones(len(types)) if weights is None else np.asarray(weights, dtype=np.float64)
    keep = [i for i, t in enumerate(types) if t and t != "unmatched"]
    if not keep:
        return None
    matched = [types[i] for i in keep]
    names, inv, counts = np.unique(matched, return_inverse=True, return_counts=True)
    votes = np.bincount(inv, weights=w[keep], minlength=len(names))
    k = int(np.argmax(votes))
    if counts[k] >= min_count and votes[k] > min_share * votes.sum():
        return str(names[k])
    return None


def _girder_type(el: Element) -> str:
    return str(el.psets.get(KINDS["girder"].element_pset, {}).get("GirderType", ""))


#: Property set recording the stray-point filter of every element.
FILTER_PSET = "BridgeTwin_PointFilter"


def filter_clusters(clusters: ClusterSet) -> tuple[ClusterSet, dict[str, OutlierResult]]:
    """The clusters without their stray points (:func:`.outliers.find_outliers` on each), and the
    filter result per cluster name.  Clusters that lose nothing are passed through unchanged."""
    out, results = [], {}
    for c in clusters:
        if c.label not in LABELS:
            out.append(c)
            continue
        res = find_outliers(c.points)
        results[c.name] = res
        if res.removed and res.keep.sum() >= 10:
            out.append(Cluster(label=c.label, name=c.name, points=c.points[res.keep], source=c.source))
        else:
            out.append(c)
    filtered = dataclasses.replace(clusters, clusters=out)
    return filtered, results


def _girder_spans(girders: list[tuple[Cluster, GirderContext | None, int]]
                  ) -> dict[tuple, list[tuple[Cluster, GirderContext, int]]]:
    """The girders (cluster, context, element index) grouped by (slab, span index); girders
    without a span are left out."""
    spans: dict[tuple, list[tuple[Cluster, GirderContext, int]]] = {}
    for c, ctx, k in girders:
        if ctx is not None and ctx.span_index is not None:
            spans.setdefault((ctx.slab, ctx.span_index), []).append((c, ctx, k))
    return spans


def _vote_girder_sections(girders: list[tuple[Cluster, GirderContext | None, int]],
                          elements: list[Element], *, max_edge: float | None, slices: int) -> None:
    """Girders of one span are normally one type: the section most of a span's girders matched
    (:func:`span_section_vote`, each weighted by how much of its depth is seen) is offered to the others as ``preferred_sections``;
    :func:`fit_girder` takes it only when it explains their points nearly as well as their own
    best match, so a girder that really differs keeps its section.  Every girder of a voted span
    records ``SpanSectionVote`` ("<section> <agreeing before the refits>/<girders>"); a refitted
    girder that changed type gets flag ``girder_span_vote`` and ``SpanVoteReplaced`` (its former
    type).  A girder seen partly (or unmatched) first takes the span's section with the scales of
    the girders seen whole (:func:`.girder.fit_girder_to_span`, flag ``girder_span_section``)."""
    for members in _girder_spans(girders).values():
        types = [_girder_type(elements[k]) for _, _, k in members]
        # the girders seen whole weigh most: the hidden ones take the type the visible ones support
        major = span_section_vote(types, [visible_share(elements[k]) for _, _, k in members])
        if major is None:
            _record_span_margin([elements[k] for _, _, k in members])
            continue
        agree = sum(t == major for t in types)
        # the geometry (scales) the girders seen whole give the span's section
        geom = span_geometry(major, [elements[k] for _, _, k in members])
        for (c, ctx, k), t in zip(members, types):
            own = girder_section_of(elements[k])
            # a girder seen partly takes the span's type and geometry when they explain it
            taken = ((own is None or (visible_share(elements[k]) < WHOLE_SHARE and own.differs(geom)))
                     and _take_span_section(c, ctx, k, t, geom, elements, max_edge=max_edge, slices=slices))
            if not taken and t != major:
                _refit_to_section(c, ctx, k, t, major, elements, max_edge=max_edge, slices=slices)
            props = elements[k].psets.get(KINDS["girder"].element_pset)
            if props is not None:
                props["SpanSectionVote"] = f"{major} {agree}/{len(members)}"
        _record_span_margin([elements[k] for _, _, k in members])


def _record_span_margin(span: list[Element]) -> None:
    """Every girder of a span records its span's family evidence ``SpanFamilyMargin``
    (:func:`.girder.span_family_margin`); a small one flags them ``girder_span_margin_small``."""
    margin = span_family_margin(span)
    if margin is None:
        return
    for el in span:
        props = el.psets.get(KINDS["girder"].element_pset)
        if props is None:
            continue
        props["SpanFamilyMargin"] = margin
        if margin < FAMILY_MARGIN_SMALL and "girder_span_margin_small" not in el.flags:
            el.flags.append("girder_span_margin_small")


def _take_span_section(c: Cluster, ctx: GirderContext, k: int, former: str, geom: SpanSection,
                       elements: list[Element], *, max_edge: float | None, slices: int) -> bool:
    """Place the partly seen girder ``c`` with its span's section and geometry ``geom`` when that
    explains its points (:func:`fit_girder_to_span`); whether ``elements[k]`` was replaced."""
    try:
        el = fit_girder_to_span(c, geom, elements[k], context=ctx, max_edge=max_edge, slices=slices)
    except FitError:
        el = None
    if el is None:
        return False
    if former != geom.name:
        el.flags.append("girder_span_vote")
        el.psets[KINDS["girder"].element_pset]["SpanVoteReplaced"] = former
    elements[k] = el
    return True


def _refit_to_section(c: Cluster, ctx: GirderContext, k: int, former: str, major: str,
                      elements: list[Element], *, max_edge: float | None, slices: int) -> None:
    """Refit girder ``c`` offering it its span's section ``major``; ``elements[k]`` is replaced
    when the refit takes it."""
    try:
        el = fit_girder(c, max_edge=max_edge, slices=slices,
                        context=dataclasses.replace(ctx, preferred_sections=(major,)))
    except FitError:
        el = None
    if el is not None and _girder_type(el) == major:
        el.flags.append("girder_span_vote")
        el.psets[KINDS["girder"].element_pset]["SpanVoteReplaced"] = former
        elements[k] = el


#: A girder end is extended to its span's end line over gaps up to this (m); shorter than
#: END_EXTENSION_MIN (the few cm by which fitted ends of fully seen girders scatter) it is left
#: as scanned.
END_EXTENSION_MAX = 0.6
END_EXTENSION_MIN = 0.08
#: The other girders' ends define a (possibly skewed) end line when they lie on one within this (m).
END_LINE_TOLERANCE = 0.03
#: A pier cap is at a span end when its centre line passes within this (m) of the girders' ends.
END_CAP_DISTANCE = 1.5


def _cap_lines(caps: list[Element]) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Plan centre, unit long axis and half length of every fitted pier cap (from its mesh)."""
    from ..mesh import extrusion_mesh

    out = []
    for cap in caps:
        verts = [extrusion_mesh(s)[0][:, :2] for s in cap.solids]
        if not verts:
            continue
        xy = np.vstack(verts)
        c = xy.mean(axis=0)
        u = principal_axis(xy)
        along = (xy - c) @ u
        c = c + 0.5 * (along.max() + along.min()) * u
        out.append((c, u, 0.5 * float(np.ptp(along))))
    return out


def _end_line(ends: np.ndarray, others: np.ndarray, axis: np.ndarray,
              caps: list[tuple[np.ndarray, np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray | None]:
    """Unit direction of a span's end line in plan and the pier cap centre point under it (or None).

    A fitted pier cap whose centre line passes near the ends gives the direction; else the other
    girders' ends when at least two of them lie on one line; else square to ``axis``."""
    mid = ends.mean(axis=0)
    for c, u, half in caps:
        d = mid - c
        across = abs(d[0] * u[1] - d[1] * u[0])
        if across <= END_CAP_DISTANCE and abs(d @ u) <= half + 1.0:
            return u, c
    if len(others) >= 2:
        c = others.mean(axis=0)
        u = principal_axis(others)
        resid = np.abs((others - c) @ np.array([-u[1], u[0]]))
        if resid.max() <= END_LINE_TOLERANCE:
            return u, None
    return np.array([-axis[1], axis[0]]), None


def extend_girder_ends(elements: list[Element], members: list[int], caps: list[Element]) -> None:
    """Extend the ends of the matched girders ``elements[k]`` (k in ``members``, the girders of
    one span) that stop short of the span's end line, in place.

    Girders of a span end on one line (square or skewed; its direction from a fitted pier cap
    there, or from the other girders' ends).  A girder end whose scan stops short of where the
    furthest of the *other* girders reaches (the ends of girders sitting on a support are
    occluded) by END_EXTENSION_MIN..END_EXTENSION_MAX is moved out to that line (the upper median
    of the others' reaches) - never past a
    pier cap's centre line (the next span's girders start there), never shortened, a lone girder
    never extended.  The extrusion keeps its axis (slope); ``Pset_GirderProperties`` gets the new
    ``Length`` and ``EndExtension`` ("start 0.00 m, end 0.41 m", start = the extrusion origin),
    and the element flag ``girder_end_extended``."""
    matched = [k for k in members if len(elements[k].solids) == 1
               and "girder_catalogue_fallback" not in elements[k].flags
               and _girder_type(elements[k]) not in ("", "unmatched")]
    if len(matched) < 2:
        return
    sol = [elements[k].solids[0] for k in matched]
    ext = _end_gaps(sol, _cap_lines(caps))
    for i, k in enumerate(matched):
        if ext[i].any():
            _extend(elements[k], sol[i], ext[i])


def _end_gaps(sol: list[Extrusion], caps: list[tuple[np.ndarray, np.ndarray, float]]) -> np.ndarray:
    """Per girder extrusion of one span: the lengths (m) by which its start and its end are to be
    extended to the span's end lines (0 where they are not), (G, 2)."""
    t3 = np.array([s.z_axis for s in sol])
    t2 = t3[:, :2] / np.linalg.norm(t3[:, :2], axis=1, keepdims=True)
    ref = t2[0]
    sign = np.where(t2 @ ref < 0, -1.0, 1.0)
    axis = (t2 * sign[:, None]).mean(axis=0)
    axis /= np.linalg.norm(axis)
    starts = np.array([s.origin[:2] for s in sol])
    stops = np.array([(s.origin + s.z_axis * s.depth)[:2] for s in sol])
    ext = np.zeros((len(sol), 2))                     # per girder: (start, end) of its extrusion
    for side in (-1.0, 1.0):                          # the low and the high end along ``axis``
        # which extrusion end of each girder is on this side
        at_start = (sign * side) < 0
        ends = np.where(at_start[:, None], starts, stops)
        for i in range(len(sol)):
            others = np.delete(ends, i, axis=0)
            u, cap_c = _end_line(ends, others, axis, caps)
            n = np.array([u[1], -u[0]])
            if n @ axis * side < 0:
                n = -n                                # outward normal of the end line
            # the upper median of the other girders' reaches: the furthest of two, robust to
            # one end fitted a few cm long among three or more
            reach = float(np.sort(others @ n)[len(others) // 2])
            if cap_c is not None:
                reach = min(reach, float(cap_c @ n))
            cos = abs(float(t2[i] @ n))
            if cos < 0.5:
                continue
            gap = (reach - float(ends[i] @ n)) / cos
            if END_EXTENSION_MIN < gap < END_EXTENSION_MAX:
                ext[i, 0 if at_start[i] else 1] = gap
    return ext


def _extend(el: Element, s: Extrusion, ext: np.ndarray) -> None:
    """Replace girder ``el``'s extrusion ``s`` by one ``ext`` (start, end) m longer, keeping its
    axis, and record it."""
    el.solids[0] = Extrusion(profile=s.profile, origin=s.origin - s.z_axis * ext[0],
                             x_axis=s.x_axis, z_axis=s.z_axis, depth=s.depth + ext.sum(),
                             direction=s.direction)
    props = el.psets.setdefault(KINDS["girder"].element_pset, {})
    props["Length"] = float(el.solids[0].depth)
    props["EndExtension"] = f"start {ext[0]:.2f} m, end {ext[1]:.2f} m"
    if "girder_end_extended" not in el.flags:
        el.flags.append("girder_end_extended")


class _Runner:
    """Runs the fitters cluster by cluster: seconds per label (``timings``), ``progress("twin",
    fraction by points)`` after every cluster, and a FitError that names the cluster."""

    def __init__(self, clusters: ClusterSet, progress: ProgressCallback | None):
        self.clusters = clusters
        self.progress = progress
        self.total = max(clusters.n_points, 1)
        self.done = 0
        self.timings = {label: 0.0 for label in LABELS}
        self.skipped: list[str] = []

    def sub_progress(self, c: Cluster) -> ProgressCallback | None:
        """A fitter's own progress as a share of this cluster's points (None without progress)."""
        if not self.progress:
            return None
        base, n = self.done, c.n_points
        return lambda stage, fraction: report(self.progress, "twin", (base + fraction * n) / self.total)

    def __call__(self, c: Cluster, fn: Callable[..., Any], *args, **kwargs) -> Any:
        t0 = time.perf_counter()
        try:
            out = fn(*args, **kwargs)
        except Cancelled:
            raise
        except FitError as exc:
            raise self._fail(c, exc) from None
        self.timings[c.label] += time.perf_counter() - t0
        self.done += c.n_points
        report(self.progress, "twin", self.done / self.total)
        return out

    def attempt(self, c: Cluster, fn: Callable[..., Any], *args, **kwargs) -> tuple[Any, FitError | None]:
        """As a call, but a cluster that cannot be fitted gives (None, the FitError naming it)
        instead of failing the bridge; its points count as done."""
        try:
            return self(c, fn, *args, **kwargs), None
        except FitError as exc:
            self.done += c.n_points
            return None, exc

    def optional(self, c: Cluster, fn: Callable[..., Any], *args, **kwargs) -> Any:
        """As a call, but a cluster that cannot be fitted is left out (None) with a warning in
        ``skipped`` instead of failing the bridge: for an element the others do not build on (a
        pier: a few dozen points of a short pier far from the scanner must not lose the deck)."""
        out, exc = self.attempt(c, fn, *args, **kwargs)
        if exc is not None:
            msg = exc.message if c.name in exc.message else f"{c.label} cluster {c.name!r}: {exc.message}"
            self.skipped.append(f"{msg}: left out of the model")
        return out

    def _fail(self, c: Cluster, exc: FitError) -> FitError:
        msg = exc.message
        if c.name not in msg:
            msg = f"{c.label} cluster {c.name!r}: {msg}"
        return FitError(f"cannot fit {msg} ({c.n_points} points)",
                        where=c.source or exc.where or self.clusters.source or None, hint=exc.hint)


def _fit_slabs(clusters: ClusterSet, run: _Runner, params: TwinParameters
               ) -> tuple[list[Element], list[SlabContext]]:
    """The deck slab elements and their contexts (the supports are the pier caps and piers)."""
    supports = clusters.by_label("piercap") + clusters.by_label("pier")
    girders = [g.points for g in clusters.by_label("girder")]
    caps = [p.points for p in clusters.by_label("piercap")]
    elements, contexts = [], []
    for c in clusters.by_label("slab"):
        # the girders run along the deck, its caps across it: evidence of its direction
        el, al, profiles = run(c, fit_slab_with_alignment, c, slices=params.slices,
                               max_edge=params.max_edge, seed=params.seed,
                               sample_fraction=params.sample_fraction, progress=run.sub_progress(c),
                               hints=deck_hints(c.points, girders, caps))
        elements.append(el)
        contexts.append(slab_context(el, al, profiles, supports))
    return elements, contexts


def _fit_supports(clusters: ClusterSet, run: _Runner, contexts: list[SlabContext],
                  params: TwinParameters) -> list[Element]:
    """The pier cap and pier elements, each under the deck soffit above it (its ceiling: an
    unscanned strip at a pier's top is filled up to it)."""
    out = []
    for c in clusters.by_label("piercap"):
        ctx = _nearest_context(c, contexts)
        out.append(run(c, fit_piercap, c, max_edge=params.max_edge, ceiling=_ceiling(c, ctx),
                       soffit=ctx.soffit if ctx is not None else None,
                       girders=_girders_over(c, clusters), deck_direction=_deck_direction(c, ctx)))
    for c in clusters.by_label("pier"):
        ceiling = _ceiling(c, _nearest_context(c, contexts))
        el = run.optional(c, fit_pier, c, slices=params.pier_slices, max_edge=params.max_edge,
                          ceiling=ceiling)
        if el is not None:
            out.append(el)
    return out


def _fit_girders(clusters: ClusterSet, run: _Runner, contexts: list[SlabContext],
                 elements: list[Element], params: TwinParameters) -> None:
    """Append the girder elements to ``elements``, then vote each span's section and extend the
    girder ends to the span's end line (that time counts as the girders')."""
    girders: list[tuple[Cluster, GirderContext | None, int]] = []
    sparse: list[tuple[Cluster, GirderContext | None, FitError]] = []
    for c in clusters.by_label("girder"):
        ctx = girder_context(c, _nearest_context(c, contexts))
        el, exc = run.attempt(c, fit_girder, c, max_edge=params.max_edge,
                              slices=params.girder_slices, context=ctx)
        if exc is not None:
            sparse.append((c, ctx, exc))
            continue
        elements.append(el)
        girders.append((c, ctx, len(elements) - 1))
    if not girders and not sparse:
        return
    t0 = time.perf_counter()
    _vote_girder_sections(girders, elements, max_edge=params.max_edge, slices=params.girder_slices)
    caps = [e for e in elements if e.kind == "piercap"]
    for members in _girder_spans(girders).values():
        extend_girder_ends(elements, [k for _, _, k in members], caps)
    # after the ends: a sparse girder's ends come from its mates' end lines
    _place_sparse_girders(sparse, girders, elements, run)
    run.timings["girder"] += time.perf_counter() - t0


def _place_sparse_girders(sparse: list[tuple[Cluster, GirderContext | None, FitError]],
                          girders: list[tuple[Cluster, GirderContext | None, int]],
                          elements: list[Element], run: _Runner) -> None:
    """Each girder that could not be fitted alone, placed from the fitted girders of its span
    (:func:`.girder_span.place_from_span`) and appended to ``elements``; one with no fitted span
    mate is left out with a warning in ``run.skipped`` (a few dozen points of one far girder
    must not lose the bridge)."""
    spans = _girder_spans(girders)
    for c, ctx, exc in sparse:
        key = (ctx.slab, ctx.span_index) if ctx is not None else None
        mates = [elements[k] for _, _, k in spans.get(key, [])]
        why = f"not fitted alone: {exc.message}"
        el = place_from_span(c.points, c.name, mates, why)
        if el is None:
            run.skipped.append(f"{exc.message}: left out of the model (no fitted girder in its "
                               f"span to place it from)")
            continue
        elements.append(el)


def _record_filter(elements: list[Element], filtered: dict[str, OutlierResult]) -> str | None:
    """Put each element's stray-point counts into its FILTER_PSET; the one warning line naming
    the elements that lost points (None when none did)."""
    removed = []
    for el in elements:
        res = filtered.get(el.cluster)
        if res is not None:
            el.psets[FILTER_PSET] = {"StrayPointsRemoved": res.removed, "IsolatedPoints": res.isolated,
                                     "DetachedPoints": res.detached}
            if res.removed:
                removed.append(f"{el.name} {res.removed}")
    if not removed:
        return None
    return "stray points removed before fitting (mixed pixels / detached): " + ", ".join(removed)


def _model_warnings(clusters: ClusterSet, elements: list[Element], filter_note: str | None) -> list[str]:
    """The loader's warnings, the clusters not fitted, the stray-point note and every element flag."""
    warnings = list(clusters.warnings)
    for c in clusters:
        if c.label not in LABELS:
            warnings.append(f"cluster {c.name!r} has label {c.label!r}, which is not fitted")
    if filter_note:
        warnings.append(filter_note)
    for el in elements:
        for f in el.flags:
            warnings.append(f"{el.name}: {f}")
    return warnings


def chosen_parameters(elements: list[Element], params: TwinParameters) -> list[ChosenParameter]:
    """What every deck slab took for ``slices`` and the hull's edge length, and why: the slab's
    own record of its slice count (``SliceCountSource`` / ``SliceCountReason``), and its sections'
    hull lengths (``max_edge`` None: a few times each section's measured point spacing)."""
    out = []
    for el in elements:
        props = el.psets.get(KINDS["slab"].element_pset, {}) if el.kind == "slab" else {}
        if "SliceCountSource" not in props:
            continue
        out.append(ChosenParameter(el.name, "slices", int(props["Slices"]), props["SliceCountSource"],
                                   props["SliceCountReason"]))
        if props.get("DirectionSource"):      # no parameter: which evidence set the deck's direction
            out.append(ChosenParameter(el.name, "direction", props["DirectionSource"], "data",
                                       props["DirectionReason"]))
        lengths = np.array([p["HullLength"] for p in el.slice_properties], dtype=np.float64)
        spacing = np.array([p.get("HullSpacing", np.nan) for p in el.slice_properties], dtype=np.float64)
        ok = np.isfinite(lengths)
        if params.max_edge is not None:
            out.append(ChosenParameter(el.name, "max_edge", float(params.max_edge), "user",
                                       f"{params.max_edge:g} m as given"))
        elif ok.any():
            med = float(np.median(lengths[ok]))
            out.append(ChosenParameter(el.name, "max_edge", med, "data", (
                f"section hulls of median edge length {med * 100:.1f} cm (range "
                f"{lengths[ok].min() * 100:.1f}-{lengths[ok].max() * 100:.1f} cm) from the sections' "
                f"measured point spacing (median {np.nanmedian(spacing) * 100:.1f} cm), "
                f"lengthened over occlusion gaps")))
    return out


def twin(clusters: ClusterSet, params: TwinParameters = TWIN_DEFAULTS, *,
         progress: ProgressCallback | None = None, name: str | None = None) -> BridgeModel:
    """Fit every cluster of ``clusters`` with ``params`` and return the bridge model (paper 3.3-3.4).

    ``params`` (:class:`~bridgetwin_core.params.TwinParameters`) are recorded in
    ``model.parameters``.  ``progress("twin", fraction)`` is called after every element (fraction
    by points); it may raise Cancelled.  A cluster that cannot be fitted raises FitError naming the
    cluster and its source file.  With ``params.remove_outliers`` every cluster's stray points
    (mixed pixels, detached pieces; :mod:`.outliers`) are dropped before fitting; the counts are in
    each element's ``BridgeTwin_PointFilter`` pset and one warning line.
    """
    t_start = time.perf_counter()
    if len(clusters) == 0:
        raise FitError("there are no clusters to fit", where=clusters.source or None,
                       hint=f"the input needs labelled {' / '.join(LABELS)} clusters")
    filtered: dict[str, OutlierResult] = {}
    if params.remove_outliers:
        clusters, filtered = filter_clusters(clusters)
    t_filter = time.perf_counter() - t_start
    run = _Runner(clusters, progress)
    report(progress, "twin", 0.0)
    elements, contexts = _fit_slabs(clusters, run, params)
    elements += _fit_supports(clusters, run, contexts, params)
    _fit_girders(clusters, run, contexts, elements, params)
    warnings = _model_warnings(clusters, elements, _record_filter(elements, filtered)) + run.skipped
    timings = {k: v for k, v in run.timings.items() if clusters.by_label(k)}
    if params.remove_outliers:
        timings["outliers"] = t_filter
    timings["total"] = time.perf_counter() - t_start
    alignments = add_bodies(elements, contexts)      # IFC 4.3: one solid per component, the deck's alignment
    report(progress, "twin", 1.0)
    src = clusters.source or ""
    model_name = name or clusters.name or (Path(src).stem if src else "Bridge") or "Bridge"
    return BridgeModel(
        elements=elements, origin=clusters.origin.copy(), name=model_name, source=src,
        identity=clusters.identity,
        parameters=params.to_dict(),
        timings=timings, warnings=warnings, alignments=alignments,
        chosen=chosen_parameters(elements, params))

"""Twinning: fit every labelled cluster with its label's fitter (paper 3.3-3.4).

Order: deck slabs first (their alignment is the context the girder matcher needs), then pier caps,
piers and girders.  ``BridgeModel.timings`` holds seconds per label and ``total``.
"""

from __future__ import annotations

import dataclasses

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..clusters import LABELS, Cluster, ClusterSet
from ..errors import Cancelled, FitError
from ..kinds import KINDS
from ..model import BridgeModel, Element, Extrusion
from ..progress import ProgressCallback, report
from .alignment import add_bodies
from .outliers import OutlierResult, find_outliers
from .girder import fit_girder
from .pier import fit_pier
from .piercap import face_level, fit_piercap
from .slab import SlabAlignment, fit_slab_with_alignment
from .stable import stable_sample

__all__ = ["twin", "slab_context", "girder_context", "SlabSoffit", "filter_clusters", "span_section_vote",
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


def slab_context(element: Element, alignment: SlabAlignment, profiles: list[np.ndarray],
                 supports: list[Cluster]) -> dict[str, Any]:
    """What the girder matcher may want from a fitted deck slab.

    ``span_lengths``: distances between consecutive supports (deck ends, then pier caps / piers
    projected onto the alignment, merged within 3 m), m.  ``support_stations``: their stations.
    ``slab_slope``: mean grade (m/m).  ``slab_soffit``: callable xy (N, 2) -> z of the slab
    underside (NaN off the deck).  ``station_offset``: callable xy -> (station, left offset).
    ``alignment``: the :class:`SlabAlignment`.  ``slab``: the slab element's name.
    """
    props = element.slice_properties
    edges = np.array([p["Station"] for p in props] + [props[-1]["StationEnd"]])
    half_width = max(float(np.max(np.abs(r[:, 0]))) for r in profiles)
    inner = _support_stations(alignment, supports, half_width)
    inner = [s for s in inner if alignment.s_start + SUPPORT_MERGE < s < alignment.s_end - SUPPORT_MERGE]
    stations = [alignment.s_start] + inner + [alignment.s_end]
    return {
        "span_lengths": [float(b - a) for a, b in zip(stations[:-1], stations[1:])],
        "support_stations": [float(s) for s in stations],
        "slab_slope": float(element.psets[KINDS["slab"].element_pset]["MeanSlope"]),
        "slab_soffit": SlabSoffit(alignment, edges, profiles),
        "station_offset": alignment.station_offset,
        "alignment": alignment,
        "slab": element.name,
    }


def _nearest_context(cluster: Cluster, contexts: list[dict]) -> dict | None:
    if not contexts:
        return None
    if len(contexts) == 1:
        return contexts[0]
    best, best_d = None, np.inf
    for ctx in contexts:
        s, w = ctx["alignment"].station_offset(cluster.centroid[None, :2])
        al = ctx["alignment"]
        ds = max(al.s_start - s[0], 0.0, s[0] - al.s_end)
        d = float(np.hypot(ds, w[0]))
        if d < best_d:
            best, best_d = ctx, d
    return best


def _ceiling(cluster: Cluster, ctx: dict | None) -> float | None:
    """The lowest deck soffit above the plan footprint of ``cluster`` (None off the deck)."""
    if ctx is None or cluster.n_points < 10:
        return None
    sub = cluster.points[stable_sample(cluster.points, 400)]
    z = ctx["slab_soffit"](sub[:, :2])
    z = z[np.isfinite(z)]
    if len(z) < 0.5 * len(sub):
        return None
    return float(np.percentile(z, 5))


def girder_context(cluster: Cluster, ctx: dict | None) -> dict | None:
    """The slab context plus this girder's ``span_length`` and ``depth`` (slab soffit above the
    girder's bottom face at its middle, m), the keys :func:`fit_girder` reads."""
    if ctx is None:
        return None
    out = dict(ctx)
    pts = cluster.points
    if len(pts) < 10:
        return out
    al: SlabAlignment = ctx["alignment"]
    centre = cluster.centroid
    s_g = float(al.station_offset(centre[None, :2])[0][0])
    st = ctx["support_stations"]
    i = int(np.clip(np.searchsorted(st, s_g) - 1, 0, len(st) - 2))
    out["span_length"] = float(st[i + 1] - st[i])
    out["span_index"] = i
    out["girder_station"] = s_g
    xy = pts[:, :2] - centre[:2]
    _, vec = np.linalg.eigh(np.cov(xy.T))
    along = xy @ vec[:, 1]
    mid = np.abs(along) <= max(1.5, 0.05 * np.ptp(along))
    if mid.sum() >= 20:
        bottom, _ = face_level(pts[mid, 2], "bottom")
        soffit = float(ctx["slab_soffit"](centre[None, :2])[0])
        if np.isfinite(soffit) and soffit > bottom:
            out["depth"] = soffit - bottom
    return out


def span_section_vote(types: list[str], *, min_share: float = 0.5, min_count: int = 2) -> str | None:
    """The section most girders of one span matched, when more than ``min_share`` of the matched
    girders (not ``"unmatched"``) and at least ``min_count`` of them agree; else None."""
    matched = [t for t in types if t and t != "unmatched"]
    if not matched:
        return None
    names, counts = np.unique(matched, return_counts=True)
    k = int(np.argmax(counts))
    if counts[k] >= min_count and counts[k] > min_share * len(matched):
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


def _vote_girder_sections(girders: list[tuple[Cluster, dict | None, int]], elements: list[Element],
                          *, alpha: float | None, slices: int) -> None:
    """Girders of one span are normally one type: the section most of a span's girders matched
    (:func:`span_section_vote`) is offered to the others as ``context["preferred_sections"]``;
    :func:`fit_girder` takes it only when it explains their points nearly as well as their own
    best match, so a girder that really differs keeps its section.  Every girder of a voted span
    records ``SpanSectionVote`` ("<section> <agreeing before the refits>/<girders>"); a refitted
    girder that changed type gets flag ``girder_span_vote`` and ``SpanVoteReplaced`` (its former
    type)."""
    spans: dict[tuple, list[tuple[Cluster, dict, int]]] = {}
    for c, ctx, k in girders:
        if ctx is None or "span_index" not in ctx:
            continue
        spans.setdefault((ctx.get("slab"), ctx["span_index"]), []).append((c, ctx, k))
    for members in spans.values():
        types = [_girder_type(elements[k]) for _, _, k in members]
        major = span_section_vote(types)
        if major is None:
            continue
        agree = sum(t == major for t in types)
        for (c, ctx, k), t in zip(members, types):
            if t != major:
                try:
                    el = fit_girder(c, alpha=alpha, slices=slices,
                                    context=dict(ctx, preferred_sections=[major]))
                except FitError:
                    el = None
                if el is not None and _girder_type(el) == major:
                    el.flags.append("girder_span_vote")
                    el.psets[KINDS["girder"].element_pset]["SpanVoteReplaced"] = t
                    elements[k] = el
            props = elements[k].psets.get(KINDS["girder"].element_pset)
            if props is not None:
                props["SpanSectionVote"] = f"{major} {agree}/{len(members)}"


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
        _, vec = np.linalg.eigh(np.cov((xy - c).T))
        u = vec[:, 1]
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
        _, vec = np.linalg.eigh(np.cov((others - c).T))
        u = vec[:, 1]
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
    caps = _cap_lines(caps)
    sol = [elements[k].solids[0] for k in matched]
    t3 = np.array([s.z_axis for s in sol])
    t2 = t3[:, :2] / np.linalg.norm(t3[:, :2], axis=1, keepdims=True)
    ref = t2[0]
    sign = np.where(t2 @ ref < 0, -1.0, 1.0)
    axis = (t2 * sign[:, None]).mean(axis=0)
    axis /= np.linalg.norm(axis)
    starts = np.array([s.origin[:2] for s in sol])
    stops = np.array([(s.origin + s.z_axis * s.depth)[:2] for s in sol])
    ext = np.zeros((len(matched), 2))                 # per girder: (start, end) of its extrusion
    for side in (-1.0, 1.0):                          # the low and the high end along ``axis``
        # which extrusion end of each girder is on this side
        at_start = (sign * side) < 0
        ends = np.where(at_start[:, None], starts, stops)
        for i in range(len(matched)):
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
    for i, k in enumerate(matched):
        if not ext[i].any():
            continue
        el, s = elements[k], sol[i]
        el.solids[0] = Extrusion(profile=s.profile, origin=s.origin - s.z_axis * ext[i, 0],
                                 x_axis=s.x_axis, z_axis=s.z_axis, depth=s.depth + ext[i].sum(),
                                 direction=s.direction)
        props = el.psets.setdefault(KINDS["girder"].element_pset, {})
        props["Length"] = float(el.solids[0].depth)
        props["EndExtension"] = f"start {ext[i, 0]:.2f} m, end {ext[i, 1]:.2f} m"
        if "girder_end_extended" not in el.flags:
            el.flags.append("girder_end_extended")


def twin(clusters: ClusterSet, *, slices: int = 20, pier_slices: int = 20,
         alpha: float | None = None, seed: int = 0, progress: ProgressCallback | None = None,
         name: str | None = None, remove_outliers: bool = True) -> BridgeModel:
    """Fit every cluster of ``clusters`` and return the bridge model (paper 3.3-3.4).

    ``slices``: deck slab slices; ``pier_slices``: slices of sliced piers; ``alpha``: the concave
    hull's maximum boundary edge length in metres for every outline (``None`` = adaptive, a few cm
    on dense scans); ``seed``: the slab's random 10 % sample.  ``progress("twin", fraction)`` is
    called after every element (fraction by points); it may raise Cancelled.  A cluster that cannot
    be fitted raises FitError naming the cluster and its source file.  ``remove_outliers``: drop
    every cluster's stray points (mixed pixels, detached pieces; :mod:`.outliers`) before fitting;
    the counts are in each element's ``BridgeTwin_PointFilter`` pset and one warning line.
    """
    t_start = time.perf_counter()
    if len(clusters) == 0:
        raise FitError("there are no clusters to fit", where=clusters.source or None,
                       hint=f"the input needs labelled {' / '.join(LABELS)} clusters")
    filtered: dict[str, OutlierResult] = {}
    if remove_outliers:
        clusters, filtered = filter_clusters(clusters)
    t_filter = time.perf_counter() - t_start
    total_points = max(clusters.n_points, 1)
    done = 0
    timings = {label: 0.0 for label in LABELS}
    warnings = list(clusters.warnings)
    elements: list[Element] = []
    contexts: list[dict] = []
    supports = clusters.by_label("piercap") + clusters.by_label("pier")
    report(progress, "twin", 0.0)

    def fail(c: Cluster, exc: FitError) -> FitError:
        msg = exc.message
        if c.name not in msg:
            msg = f"{c.label} cluster {c.name!r}: {msg}"
        return FitError(f"cannot fit {msg} ({c.n_points} points)",
                        where=c.source or exc.where or clusters.source or None, hint=exc.hint)

    def run(c: Cluster, fn: Callable[[], Element]) -> Element:
        nonlocal done
        t0 = time.perf_counter()
        try:
            el = fn()
        except Cancelled:
            raise
        except FitError as exc:
            raise fail(c, exc) from None
        timings[c.label] += time.perf_counter() - t0
        done += c.n_points
        report(progress, "twin", done / total_points)
        return el

    for c in clusters.by_label("slab"):
        base = done

        def sub(stage, fraction, base=base, n=c.n_points):
            report(progress, "twin", (base + fraction * n) / total_points)

        holder: dict = {}

        def fit(c=c, holder=holder, sub=sub):
            el, al, profiles = fit_slab_with_alignment(c, slices=slices, alpha=alpha, seed=seed,
                                                       progress=sub if progress else None)
            holder["ctx"] = (el, al, profiles)
            return el

        elements.append(run(c, fit))
        el, al, profiles = holder["ctx"]
        contexts.append(slab_context(el, al, profiles, supports))
    for c in clusters.by_label("piercap"):
        ceiling = _ceiling(c, _nearest_context(c, contexts))
        elements.append(run(c, lambda c=c, ceiling=ceiling: fit_piercap(c, alpha=alpha,
                                                                         ceiling=ceiling)))
    for c in clusters.by_label("pier"):
        # the deck soffit over the pier: an unscanned strip at the top is filled up to it
        ceiling = _ceiling(c, _nearest_context(c, contexts))
        elements.append(run(c, lambda c=c, ceiling=ceiling: fit_pier(c, slices=pier_slices,
                                                                      alpha=alpha, ceiling=ceiling)))
    girders: list[tuple[Cluster, dict | None, int]] = []
    for c in clusters.by_label("girder"):
        ctx = girder_context(c, _nearest_context(c, contexts))
        elements.append(run(c, lambda c=c, ctx=ctx: fit_girder(c, alpha=alpha, slices=slices,
                                                                context=ctx)))
        girders.append((c, ctx, len(elements) - 1))
    if girders:
        t0 = time.perf_counter()
        _vote_girder_sections(girders, elements, alpha=alpha, slices=slices)
        spans: dict[tuple, list[int]] = {}
        for c, ctx, k in girders:
            if ctx is not None and "span_index" in ctx:
                spans.setdefault((ctx.get("slab"), ctx["span_index"]), []).append(k)
        caps = [e for e in elements if e.kind == "piercap"]
        for members in spans.values():
            extend_girder_ends(elements, members, caps)
        timings["girder"] += time.perf_counter() - t0
    for c in clusters:
        if c.label not in LABELS:
            warnings.append(f"cluster {c.name!r} has label {c.label!r}, which is not fitted")
    removed = []
    for el in elements:
        res = filtered.get(el.cluster)
        if res is not None:
            el.psets[FILTER_PSET] = {"StrayPointsRemoved": res.removed, "IsolatedPoints": res.isolated,
                                     "DetachedPoints": res.detached}
            if res.removed:
                removed.append(f"{el.name} {res.removed}")
    if removed:
        warnings.append("stray points removed before fitting (mixed pixels / detached): "
                        + ", ".join(removed))
    for el in elements:
        for f in el.flags:
            warnings.append(f"{el.name}: {f}")
    timings = {k: v for k, v in timings.items() if clusters.by_label(k)}
    if remove_outliers:
        timings["outliers"] = t_filter
    timings["total"] = time.perf_counter() - t_start
    alignments = add_bodies(elements, contexts)      # IFC 4.3: one solid per component, the deck's alignment
    report(progress, "twin", 1.0)
    src = clusters.source or ""
    model_name = name or clusters.name or (Path(src).stem if src else "Bridge") or "Bridge"
    return BridgeModel(
        elements=elements, origin=clusters.origin.copy(), name=model_name, source=src,
        identity=clusters.identity,
        parameters={"slices": int(slices), "pier_slices": int(pier_slices),
                    "alpha": float(alpha) if alpha is not None else "adaptive",
                    "seed": int(seed), "sample_fraction": 0.1,
                    "remove_outliers": bool(remove_outliers)},
        timings=timings, warnings=warnings, alignments=alignments)

"""Reading labelled point clusters: folders of cluster files, or one labelled cloud.

Two ways to hand a bridge over:

* **A folder (or a list of files), one file per cluster**, named ``<label>_<anything>.<ext>``:
  ``slab_1.ply``, ``Column-3.las``, ``pier_cap_2.xyz``.  Labels are case-insensitive and have
  aliases (see :data:`bridgetwin_core.clusters.LABEL_ALIASES`); the cluster is named
  ``<canonical label>_<anything>`` in lower case (``column_3.ply`` -> ``pier_3``).  Files of other
  kinds are ignored; point files whose label we do not fit (``abutment_1.ply``) are listed as skipped.
* **One labelled cloud**: a PLY/LAS/LAZ/text/NPZ file with a per-point label field (LAS
  ``classification`` or a named scalar field) plus a mapping such as ``"1=slab,2=pier"``.  The
  instances of one label are separated into clusters by spatial connected components (``gap``).

Every cluster comes out in float64 metres in a local frame (``global = local + origin``), validated:
anything wrong raises :class:`~bridgetwin_core.errors.InputError` (or
:class:`~bridgetwin_core.errors.FitError` for a cluster that cannot be fitted) naming the file.

This module holds the folder convention and the loader; the readers are in
:mod:`bridgetwin_core.formats`, the checks in :mod:`bridgetwin_core.checks` and the segmentation
of a labelled cloud in :mod:`bridgetwin_core.labelled`.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checks import (CONVENTION, MIN_THICKNESS, PLAUSIBLE_SPAN, check_entries, check_extremes,
                     check_float32, check_span, drop_invalid, to_metres, validate_cluster)
from .clusters import LABEL_ALIASES, LABELS, Cluster, ClusterSet, SkippedCluster, canonical_label
from .errors import InputError
from .units import UNITS, parse_units
from .formats import POINT_EXTENSIONS, cheap_point_count, read_points
from .geometry.points import col_max, col_min
from .params import LOAD_DEFAULTS
from .labelled import (LABEL_FIELDS, LabelledCloud, connected_components, join_clouds,
                       parse_label_mapping, principal_horizontal_direction, shared_labels_warning,
                       split_girder_groups, split_labelled)
from .progress import ProgressCallback, report

#: Coordinates farther than this from 0 (metres) are georeferenced and shifted to a local origin.
ORIGIN_SHIFT_THRESHOLD = 10_000.0

_STAGE = "reading point clouds"


# --------------------------------------------------------------------------------------------------
# the folder convention
# --------------------------------------------------------------------------------------------------

def parse_cluster_name(stem: str) -> tuple[str | None, str, str]:
    """``(canonical label or None, label text, cluster name)`` of a file name without extension.

    ``"Column_3"`` -> ``("pier", "column", "pier_3")``; ``"pier_cap_2"`` -> ``("piercap", "pier_cap",
    "piercap_2")``; ``"Pier3"`` -> ``("pier", "pier", "pier_3")``; ``"abutment_1"`` ->
    ``(None, "abutment", "abutment_1")``.
    """
    s = stem.strip().lower()
    parts = [p for p in re.split(r"[_\-\s.]+", s) if p]
    if not parts:
        return None, s, s
    for k in range(len(parts), 0, -1):
        lab = canonical_label("_".join(parts[:k]))
        if lab is not None:
            rest = "_".join(parts[k:])
            return lab, "_".join(parts[:k]), f"{lab}_{rest}" if rest else lab
    m = re.fullmatch(r"([a-z]+)(\d\w*)", parts[0])
    if m and canonical_label(m.group(1)) is not None:
        lab = canonical_label(m.group(1))
        rest = "_".join([m.group(2), *parts[1:]])
        return lab, m.group(1), f"{lab}_{rest}"
    m = re.match(r"[a-z]+", parts[0])
    return None, (m.group(0) if m else parts[0]), "_".join(parts)


@dataclass
class _Inputs:
    """The point files a load reads and where they came from."""

    files: list[Path]
    source: str              # the folder, file or files given, for messages and ClusterSet.source
    from_folder: bool


def _collect_inputs(path) -> _Inputs:
    """The point files of ``path`` (a folder, a file or a list of files), checked to exist."""
    if isinstance(path, (list, tuple)):
        if not path:
            raise InputError("no input given", hint="give a cluster folder, cluster files or one "
                                                    "labelled cloud")
        files = []
        for p in path:
            p = Path(p)
            if not p.exists():
                raise InputError("file not found", where=str(p), hint="check the path")
            if p.is_dir():
                raise InputError("a folder in a list of files", where=str(p),
                                 hint="give either one folder or a list of files")
            files.append(p)
        return _Inputs(files, "; ".join(str(p) for p in path), False)
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", where=str(p), hint="check the path")
    if p.is_file():
        return _Inputs([p], str(p), False)
    entries = sorted(e for e in p.iterdir() if not e.name.startswith("."))
    if not entries:
        raise InputError("the folder is empty", where=str(p), hint=CONVENTION)
    check_entries(entries)
    files = [e for e in entries if e.is_file() and e.suffix.lower() in POINT_EXTENSIONS]
    if not files:
        found = ", ".join(e.name + ("/" if e.is_dir() else "") for e in entries[:15])
        more = f" and {len(entries) - 15} more" if len(entries) > 15 else ""
        raise InputError(f"the folder holds no point files (found: {found}{more})", where=str(p),
                         hint="supported: " + ", ".join(POINT_EXTENSIONS) + "; " + CONVENTION)
    return _Inputs(files, str(p), True)


@dataclass
class _Planned:
    """One input file and what it is: a cluster file (its cluster's label and name) or (a part
    of) a labelled cloud (label and name None)."""

    path: Path
    label: str | None = None
    name: str | None = None


@dataclass
class _Plan:
    """What every input file is, the files skipped (named after labels we do not fit) and the
    cluster names taken (name -> file)."""

    files: list[_Planned]
    skipped: list[SkippedCluster]
    names: dict[str, Path]


def _plan_files(inputs: _Inputs, mapping: dict) -> _Plan:
    """Decide what every input file is (see :class:`_Plan`)."""
    files = inputs.files
    plan = _Plan(files=[], skipped=[], names={})
    single = not inputs.from_folder and len(files) == 1
    for f in files:
        lab, text, name = parse_cluster_name(f.stem)
        if (mapping and (lab is None or single)) or (lab is None and single):
            plan.files.append(_Planned(f))
        elif lab is not None:
            if name in plan.names:
                raise InputError(f"two files give the same cluster name {name!r}: "
                                 f"{plan.names[name].name} and {f.name}", where=str(f),
                                 hint="rename one of them (e.g. pier_1 / pier_2)")
            plan.names[name] = f
            plan.files.append(_Planned(f, lab, name))
        elif f.suffix.lower() not in POINT_EXTENSIONS:
            raise InputError(f"unknown point-file kind {f.suffix!r}", where=str(f),
                             hint="supported: " + ", ".join(POINT_EXTENSIONS))
        else:
            plan.skipped.append(SkippedCluster(label=text, name=name, source=str(f),
                                               n_points=cheap_point_count(f)))
    if not plan.files:
        found = ", ".join(f.name for f in files[:15]) + (f" and {len(files) - 15} more"
                                                          if len(files) > 15 else "")
        raise InputError(f"no recognisable cluster: none of the point files is named after a label "
                         f"we fit (found: {found})", where=inputs.source, hint=CONVENTION)
    return plan


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


# --------------------------------------------------------------------------------------------------
# the loader
# --------------------------------------------------------------------------------------------------

def load_clusters(path, *, units: str = LOAD_DEFAULTS.units, labels=None,
                  label_field: str | None = None, gap: float = LOAD_DEFAULTS.gap, min_points: int = 30, max_invalid_fraction: float = 0.01,
                  progress: ProgressCallback | None = None) -> ClusterSet:
    """Read the labelled clusters of one bridge.

    ``path`` is a folder of cluster files, one file, or a list of files (see the module docstring).
    ``units`` (mm, cm, m, ft, usft) are those of the files; points come out in metres, shifted to a
    local origin when georeferenced (``ClusterSet.origin``, whole metres).  ``labels`` (a
    ``"1=slab,2=pier"`` string, a dict or a JSON file) maps the values of the per-point label field
    (``label_field``, default the first of :data:`LABEL_FIELDS`) of a single labelled cloud; its
    instances are split by connected components with ``gap`` metres.  Points with NaN/inf coordinates
    are dropped (an error above ``max_invalid_fraction``).  ``progress(stage, fraction)`` is called per
    file.  Raises :class:`InputError` / :class:`FitError` with a message naming the file.
    """
    units = parse_units(units)
    mapping = parse_label_mapping(labels)
    min_points = max(int(min_points), 4)
    inputs = _collect_inputs(path)
    warnings_out: list[str] = []
    shared = shared_labels_warning(mapping)
    if shared:
        warnings_out.append(shared)
    plan = _plan_files(inputs, mapping)
    clusters, clouds = _read_planned(plan.files, units, label_field, max_invalid_fraction,
                                     warnings_out, progress)
    skipped = plan.skipped
    if clouds:
        cloud = join_clouds(clouds)
        seg = split_labelled(cloud, mapping, gap=gap, min_points=min_points, progress=progress)
        skipped += seg.skipped
        warnings_out += seg.warnings
        _check_new_names(seg.clusters, plan.names, cloud.where)
        clusters += seg.clusters
    if not clusters:
        raise InputError("no recognisable cluster: no points carry a label we fit",
                         where=inputs.source, hint=CONVENTION)
    origin = _checked_origin(clusters, units, inputs.source, min_points, warnings_out)
    clusters.sort(key=lambda c: (LABELS.index(c.label), _natural_key(c.name)))
    return ClusterSet(clusters=clusters, origin=origin, units=units, source=inputs.source,
                      skipped=skipped, warnings=warnings_out, name=bridge_name(path),
                      identity=content_identity(clusters, origin))


def _read_planned(plan: list[_Planned], units: str, label_field: str | None,
                  max_invalid_fraction: float, warnings_out: list[str],
                  progress) -> tuple[list[Cluster], list[LabelledCloud]]:
    """Every planned file read and checked, in metres: (the cluster files' clusters, the
    labelled clouds)."""
    clusters: list[Cluster] = []
    clouds: list[LabelledCloud] = []
    for i, p in enumerate(plan):
        report(progress, _STAGE, i / len(plan))
        where = str(p.path)
        xyz, fields = read_points(p.path)
        xyz, fields = drop_invalid(xyz, fields, where, max_invalid_fraction, warnings_out)
        check_float32(xyz, where, units)
        xyz = to_metres(xyz, units)
        check_extremes(xyz, where)
        if p.name is not None:
            clusters.append(Cluster(label=p.label, name=p.name, points=xyz, source=where))
        else:
            clouds.append(LabelledCloud(xyz=xyz, fields=fields, where=where, label_field=label_field))
    report(progress, _STAGE, 1.0)
    return clusters, clouds


def _check_new_names(new: list[Cluster], names: dict[str, Path], where: str) -> None:
    """The clusters of a labelled cloud must not take the name of a cluster file."""
    for c in new:
        if c.name in names:
            raise InputError(f"two inputs give the same cluster name {c.name!r}: "
                             f"{names[c.name].name} and {where}", where=where,
                             hint="rename the cluster file or leave it out")


def _checked_origin(clusters: list[Cluster], units: str, source: str, min_points: int,
                    warnings_out: list[str]) -> np.ndarray:
    """Check the clusters (enough points, plausible units, then a volume each, in the local
    frame, whose shift they are given in place): the local origin (3,) float64, metres."""
    for c in clusters:
        if c.n_points < min_points:
            validate_cluster(c, min_points)
    check_span(clusters, units, source)
    origin = _local_origin(clusters)
    if np.any(origin != 0):
        for c in clusters:
            c.points = c.points - origin
        warnings_out.append(
            f"coordinates are georeferenced: shifted to a local origin ({origin[0]:.0f}, "
            f"{origin[1]:.0f}, {origin[2]:.0f}) m; global = local + origin")
    for c in clusters:
        validate_cluster(c, min_points)
    return origin

def _local_origin(clusters: list[Cluster]) -> np.ndarray:
    """The local origin (3,) of the clusters: their box centre rounded to whole metres, on the
    axes (x and y together, z) where they lie beyond :data:`ORIGIN_SHIFT_THRESHOLD`; else 0."""
    lo = np.min([col_min(c.points) for c in clusters], axis=0)
    hi = np.max([col_max(c.points) for c in clusters], axis=0)
    big = np.maximum(np.abs(lo), np.abs(hi)) > ORIGIN_SHIFT_THRESHOLD
    origin = np.zeros(3)
    centre = np.round(0.5 * lo + 0.5 * hi)      # lo + hi may overflow near 1.7e308
    if big[0] or big[1]:
        origin[:2] = centre[:2]
    if big[2]:
        origin[2] = centre[2]
    return origin


def bridge_name(path) -> str:
    """The bridge's name from its input: the folder's own name (resolved, so ``.`` names the
    folder it is), a single file's stem, or the folder a list of files shares; else "Bridge"."""
    paths = [Path(p) for p in path] if isinstance(path, (list, tuple)) else [Path(path)]
    resolved = [p.resolve() for p in paths]
    if len(resolved) == 1:
        r = resolved[0]
        return (r.name if r.is_dir() else r.stem) or "Bridge"
    parents = {r.parent for r in resolved}
    return (parents.pop().name if len(parents) == 1 else "") or "Bridge"


def content_identity(clusters, origin) -> str:
    """A digest of the clusters' content: every cluster's name and points (float64, local frame,
    in file order) and the origin.  The same bridge read from any spelling of its path (``mini``,
    ``/abs/mini``, ``.``) or renamed folder gets the same identity, hence the same IFC GlobalIds;
    a changed point or a renamed cluster gives a new one."""
    h = hashlib.sha256()          # hardware-accelerated: 2-3x faster than blake2b on x86-64
    h.update(np.ascontiguousarray(origin, dtype="<f8").tobytes())
    for c in sorted(clusters, key=lambda c: c.name):
        h.update(c.name.encode("utf-8") + b"\0")
        h.update(memoryview(np.ascontiguousarray(c.points, dtype="<f8")).cast("B"))
    return h.hexdigest()[:32]


# --------------------------------------------------------------------------------------------------
# inspect
# --------------------------------------------------------------------------------------------------

def format_cluster_table(cs: ClusterSet) -> str:
    """The text of ``bridgetwin inspect``: the clusters, the origin shift, skipped clusters, warnings."""
    lines = [f"Clusters read from {cs.source or '(memory)'} (units: {cs.units}, {len(cs)} clusters, "
             f"{cs.n_points} points; coordinates in metres, local frame)"]
    head = ("label", "name", "points", "extent x", "extent y", "extent z",
            "centroid x", "centroid y", "centroid z")
    rows = []
    for c in cs.clusters:
        ext, cen = c.extent, c.centroid
        rows.append((c.label, c.name, str(c.n_points), *(f"{v:.3f}" for v in ext),
                     *(f"{v:.3f}" for v in cen)))
    widths = [max(len(h), *(len(r[j]) for r in rows)) if rows else len(h) for j, h in enumerate(head)]

    def fmt(row):
        return "  ".join(v.ljust(w) if j < 2 else v.rjust(w) for j, (v, w) in enumerate(zip(row, widths)))

    lines.append(fmt(head))
    lines.append("  ".join("-" * w for w in widths))
    lines += [fmt(r) for r in rows]
    counts = {lab: len(cs.by_label(lab)) for lab in LABELS}
    lines.append("by label: " + ", ".join(f"{lab} {n}" for lab, n in counts.items()))
    if np.any(cs.origin != 0):
        o = cs.origin
        lines.append(f"origin shift: ({o[0]:.3f}, {o[1]:.3f}, {o[2]:.3f}) m  (global = local + origin)")
    else:
        lines.append("origin shift: none (coordinates as in the files)")
    lines += format_skipped(cs.skipped)
    if cs.warnings:
        lines.append(f"warnings: {len(cs.warnings)}")
        lines += [f"  - {w}" for w in cs.warnings]
    else:
        lines.append("warnings: none")
    return "\n".join(lines)


def format_skipped(skipped) -> list[str]:
    """Lines listing the skipped clusters (SkippedCluster) with their point counts, for inspect
    and twin's summary."""
    if not skipped:
        return ["skipped (not fitted): none"]
    lines = [f"skipped (not fitted): {len(skipped)}"]
    for s in skipped:
        pts = f", {s.n_points} points" if s.n_points else ""
        lines.append(f"  {s.name} (label {s.label}{pts}) from {s.source}")
    return lines
__all__ = ["UNITS", "POINT_EXTENSIONS", "LABEL_FIELDS", "read_points", "load_clusters",
           "format_cluster_table", "format_skipped", "content_identity", "parse_cluster_name",
           "parse_label_mapping", "parse_units", "bridge_name",
           "connected_components", "principal_horizontal_direction", "split_girder_groups",
           "validate_cluster", "MIN_THICKNESS", "PLAUSIBLE_SPAN", "LABEL_ALIASES"]

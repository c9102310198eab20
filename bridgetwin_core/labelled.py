"""Labelled-cloud segmentation: one cloud with a per-point label field -> one cluster per instance.

The label field (LAS ``classification`` or a named scalar field) is mapped to our labels by a
label mapping (``"1=slab,2=pier"``, a dict or a JSON file; :func:`parse_label_mapping`).  The
points of one label are separated into instances by spatial connected components (``gap``,
:func:`connected_components`); small fragments join their nearest instance
(:func:`merge_fragments`); girders that touch over a cap or side by side are cut apart
(:func:`split_girder_groups`); the instances of a label are numbered along the cloud's principal
horizontal direction.
"""

from __future__ import annotations

import difflib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from .checks import CONVENTION, validate_cluster
from .clusters import LABEL_ALIASES, LABELS, NOT_FITTED, Cluster, SkippedCluster, canonical_label
from .kinds import example_mapping
from .errors import FitError, InputError
from .geometry.axes import principal_axis
from .progress import report
from .voxels import occupied_components

#: Field names searched, in this order (case-insensitive), for the per-point label of a labelled cloud.
LABEL_FIELDS = ("classification", "label", "class", "scalar_label", "scalar_classification")

# --------------------------------------------------------------------------------------------------
# the label mapping
# --------------------------------------------------------------------------------------------------

def parse_label_mapping(labels) -> dict:
    """A label mapping {field value: label text} from ``"1=slab,2=pier"``, a dict or a JSON file.

    Keys become floats when they are numbers (so ``"2"`` matches a float scalar field holding 2.0)
    and lower-case strings otherwise.  Values are kept as given (canonicalised later; a value that is
    not one of our labels, e.g. ``abutment``, makes those points skipped).
    """
    if labels is None:
        return {}
    where = "--labels"
    if isinstance(labels, (str, Path)):
        text = str(labels).strip()
        p = Path(text)
        if text.lower().endswith(".json") or (p.suffix and p.is_file()):
            where = text
            labels = _read_mapping_file(p, where)
        else:
            labels = _parse_mapping_text(text, where)
    if isinstance(labels, Mapping):
        labels = list(labels.items())
    if not isinstance(labels, list) or not labels:
        raise InputError("the label mapping is empty", where=where,
                         hint=f"write it as {example_mapping()}")
    out = {}
    for k, v in labels:
        key = _mapping_key(k)
        if key in out:
            raise InputError(f"code {_fmt_value(key)} is given twice in the label mapping "
                             f"({_fmt_value(key)}={out[key]} and {_fmt_value(key)}={str(v).strip()})",
                             where=where, hint="give every code once")
        out[key] = _known_class(str(v).strip(), key, where)
    return out


def _read_mapping_file(p: Path, where: str) -> dict:
    """The JSON object of a label-mapping file (a code given twice is an error)."""
    try:
        labels = json.loads(p.read_text(encoding="utf-8"), object_pairs_hook=_unique_pairs)
    except FileNotFoundError:
        raise InputError("label-mapping file not found", where=where,
                         hint="check the path, or give the mapping as 1=slab,2=pier") from None
    except _RepeatedCode as err:
        raise InputError(f"code {err.args[0]!r} is given twice in the label mapping",
                         where=where, hint="give every code once") from None
    except (OSError, ValueError) as err:
        raise InputError(f"the label-mapping file is not valid JSON ({err})", where=where,
                         hint='write it as {"1": "slab", "2": "pier"}') from None
    if not isinstance(labels, dict):
        raise InputError("the label-mapping file must hold one JSON object", where=where,
                         hint='write it as {"1": "slab", "2": "pier"}')
    return labels


def _parse_mapping_text(text: str, where: str) -> list[tuple[str, str]]:
    """The (code, class name) pairs of ``"1=slab,2=pier"`` (``:`` for ``=`` and ``;`` for ``,``
    also do)."""
    pairs = []
    for item in re.split(r"[,;]", text):
        item = item.strip()
        if not item:
            continue
        m = re.fullmatch(r"([^=:]+)[=:](.+)", item)
        if not m:
            raise InputError(f"cannot read {item!r} in the label mapping {text!r}", where=where,
                             hint=f"write it as {example_mapping()}")
        pairs.append((m.group(1).strip(), m.group(2).strip()))
    return pairs


class _RepeatedCode(ValueError):
    pass


def _unique_pairs(pairs):
    """json object hook: a JSON label mapping with a key given twice is an error, not last-wins."""
    seen = {}
    for k, v in pairs:
        if k in seen:
            raise _RepeatedCode(k)
        seen[k] = v
    return seen


def _known_class(text: str, key, where: str) -> str:
    """``text`` when it is a label alias or a class we know we do not fit (:data:`NOT_FITTED`);
    anything else is most likely a typo that would silently drop those points: an error naming
    the closest known name."""
    low = text.lower()
    if canonical_label(text) is not None or low in NOT_FITTED:
        return text
    known = sorted(LABEL_ALIASES)
    close = difflib.get_close_matches(low, known + list(NOT_FITTED), n=1, cutoff=0.0)
    guess = f"; did you mean {close[0]!r}?" if close else ""
    raise InputError(f"unknown class name {text!r} for code {_fmt_value(key)} in the label "
                     f"mapping{guess} (known: {', '.join(known)}; not fitted: "
                     f"{', '.join(NOT_FITTED)})", where=where,
                     hint="fix the name, or leave the code out of the mapping to skip its points")


def shared_labels_warning(mapping: dict) -> str | None:
    """A warning when several codes of ``mapping`` map to one fitted label (``1=slab,2=slab``):
    allowed (two classes of one element), but it is also what a slip of the keyboard looks like."""
    codes: dict[str, list] = {}
    for k, v in mapping.items():
        lab = canonical_label(v)
        if lab is not None:
            codes.setdefault(lab, []).append(_fmt_value(k))
    shared = [f"codes {', '.join(c)} all map to {lab}" for lab, c in codes.items() if len(c) > 1]
    if not shared:
        return None
    return ("--labels: " + "; ".join(shared) + ": their points are fitted together as that label's "
            "instances; check the mapping if this is not meant")


def _mapping_key(k):
    if isinstance(k, (int, float, np.integer, np.floating)):
        return float(k)
    s = str(k).strip()
    try:
        return float(s)
    except ValueError:
        return s.lower()


def _fmt_value(v) -> str:
    if isinstance(v, (float, np.floating)) and float(v).is_integer():
        return str(int(v))
    return str(v)


# --------------------------------------------------------------------------------------------------
# instance separation
# --------------------------------------------------------------------------------------------------

def connected_components(points: np.ndarray, gap: float) -> tuple[int, np.ndarray]:
    """Spatial connected components of ``points`` (N, 3): ``(n_components, component index per point)``.

    Points are binned in cubic voxels of edge ``gap``; occupied voxels touching by a face, an edge or
    a corner are connected.  Two points closer than ``gap`` are therefore always in one component, and
    groups of points more than ``2*sqrt(3)*gap`` apart always in different ones.  Components are
    numbered by their first voxel in lexicographic order.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    if not gap > 0:
        raise InputError(f"the instance gap must be positive (got {gap})", where="--gap",
                         hint="use a gap of a few tenths of a metre, e.g. --gap 0.3")
    ijk = np.floor((pts - pts.min(axis=0)) / gap).astype(np.int64) + 1
    dims = ijk.max(axis=0) + 2
    if float(dims[0]) * float(dims[1]) * float(dims[2]) > 4e18:
        raise InputError(f"the gap {gap} m is too small for a cloud this large", where="--gap",
                         hint="use a larger --gap")
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    lab = occupied_components(uniq, dims)
    n = int(lab.max()) + 1 if len(lab) else 0
    return n, lab[inv.reshape(-1)].astype(np.int64)


def principal_horizontal_direction(points: np.ndarray) -> np.ndarray:
    """The unit (x, y, 0) direction of largest horizontal spread, signed so x > 0 (or y > 0)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    step = max(1, len(pts) // 200_000)
    xy = pts[::step, :2] - pts[::step, :2].mean(axis=0)
    if len(xy) < 2:
        return np.array([1.0, 0.0, 0.0])
    d = principal_axis(xy)
    return np.array([d[0], d[1], 0.0])


# --------------------------------------------------------------------------------------------------
# one labelled cloud
# --------------------------------------------------------------------------------------------------

def _find_label_field(fields: dict, label_field: str | None, where: str) -> str | None:
    lower = {k.lower(): k for k in fields}
    if label_field:
        if label_field in fields:
            return label_field
        if label_field.lower() in lower:
            return lower[label_field.lower()]
        raise InputError(f"no per-point field {label_field!r} (fields: "
                         f"{', '.join(fields) or 'none'})", where=where,
                         hint="choose the label field with --label-field NAME")
    for name in LABEL_FIELDS:
        if name in lower:
            return lower[name]
    return None


@dataclass
class LabelledCloud:
    """One labelled cloud (or the files of one, joined): its points and per-point fields."""

    xyz: np.ndarray                  # (N, 3) float64, metres, invalid points dropped
    fields: dict[str, np.ndarray]    # name -> (N,) per-point field, the label field among them
    where: str                       # the file(s), for messages
    label_field: str | None = None   # the field holding the labels; None: the first of LABEL_FIELDS


@dataclass
class Segmentation:
    """What segmenting a labelled cloud gives: the clusters, and what was left out and why."""

    clusters: list[Cluster] = field(default_factory=list)
    skipped: list[SkippedCluster] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


@dataclass
class _LabelValues:
    """The distinct values of a cloud's label field and which points hold each."""

    name: str                # the label field's name
    keys: np.ndarray         # (K,) distinct values, sorted: lower-case text or float64
    inverse: np.ndarray      # (N,) index into ``keys`` of every point
    is_text: bool
    counts: np.ndarray       # (K,) points per value

    def key(self, j: int):
        """Value ``j`` as a label-mapping key (see :func:`parse_label_mapping`)."""
        return str(self.keys[j]) if self.is_text else float(self.keys[j])

    def text(self, j: int) -> str:
        """Value ``j`` as written in messages and cluster sources (``2``, not ``2.0``)."""
        return _fmt_value(self.keys[j])


def join_clouds(clouds: list[LabelledCloud]) -> LabelledCloud:
    """Several files of one labelled cloud as one: their label fields (found in each file) joined
    under the first file's field name, the other fields left out."""
    if len(clouds) == 1:
        return clouds[0]
    fname, per_file = None, []
    for c in clouds:
        n = _find_label_field(c.fields, c.label_field, c.where)
        if n is None:
            raise InputError("no per-point label field (looked for "
                             f"{', '.join(LABEL_FIELDS)}; fields: {', '.join(c.fields) or 'none'})",
                             where=c.where, hint="name its label field with --label-field")
        per_file.append(np.asarray(c.fields[n]).reshape(-1))
        fname = fname or n
    return LabelledCloud(xyz=np.concatenate([c.xyz for c in clouds]),
                         fields={fname: np.concatenate(per_file)},
                         where="; ".join(c.where for c in clouds), label_field=fname)


def split_labelled(cloud: LabelledCloud, mapping: dict, *, gap: float, min_points: int,
                   progress=None) -> Segmentation:
    """The clusters of one labelled cloud: its label values mapped to our labels, each label's
    points separated into instances (connected components within ``gap`` m, fragments merged,
    girders cut apart), numbered along the cloud's principal horizontal direction."""
    seg = Segmentation()
    values = _label_values(cloud, mapping)
    mapping = _mapping_or_default(values, mapping, cloud.where)
    by_label = _assign_labels(values, mapping, cloud.where, seg.skipped)
    unused = [k for k in mapping if not any(values.key(j) == k for j in range(len(values.keys)))]
    if unused:
        seg.warnings.append(f"{cloud.where}: label value(s) {', '.join(_fmt_value(k) for k in unused)} "
                            f"of the mapping do not occur in field {values.name!r}")
    instances = _separate_instances(cloud, values.inverse, by_label, gap, min_points, seg.warnings,
                                    progress)
    for lab, groups in instances.items():
        instances[lab] = merge_fragments(lab, groups, min_points, cloud.where, seg.warnings)
    _cut_girders(instances, min_points, cloud.where, seg.warnings)
    seg.clusters = _numbered_clusters(instances, by_label, values, cloud)
    report(progress, "separating instances", 1.0)
    return seg


def _label_values(cloud: LabelledCloud, mapping: dict) -> _LabelValues:
    """The values of the cloud's label field; a cloud without one, or never classified (all class
    0, unmapped), is an error."""
    name = _find_label_field(cloud.fields, cloud.label_field, cloud.where)
    if name is None:
        raise InputError(
            "this file is not named after a cluster label and has no per-point label field "
            f"(looked for {', '.join(LABEL_FIELDS)}; fields: {', '.join(cloud.fields) or 'none'})",
            where=cloud.where, hint=CONVENTION + "; or name its label field with --label-field")
    raw = np.asarray(cloud.fields[name]).reshape(-1)
    is_text = raw.dtype.kind in "USO"
    if is_text:
        keys, inv = np.unique(np.char.lower(np.char.strip(raw.astype(str))), return_inverse=True)
    else:
        keys, inv = np.unique(raw.astype(np.float64), return_inverse=True)
    values = _LabelValues(name=name, keys=keys, inverse=inv, is_text=is_text,
                          counts=np.bincount(inv, minlength=len(keys)))
    if not is_text and len(keys) == 1 and float(keys[0]) == 0.0 and 0.0 not in mapping:
        raise InputError(f"its {name} field is empty: all {len(raw)} points have class 0 "
                         "(never classified)", where=cloud.where,
                         hint="classify the points first, or give one file per cluster named "
                              "<label>_<anything>.<ext>")
    return values


def _mapping_or_default(values: _LabelValues, mapping: dict, where: str) -> dict:
    """``mapping``, or for a text label field without one each value as its own class name; a
    numeric field without a mapping is an error that lists its values."""
    if mapping:
        return mapping
    if values.is_text:
        return {str(v): str(v) for v in values.keys}
    u, counts = values.keys, values.counts
    shown = ", ".join(f"{_fmt_value(v)} ({c} points)" for v, c in list(zip(u, counts))[:20])
    more = f" and {len(u) - 20} more" if len(u) > 20 else ""
    example = ",".join(f"{_fmt_value(v)}={LABELS[i % len(LABELS)]}" for i, v in enumerate(u[:4]))
    raise InputError(
        f"a single labelled cloud needs a label mapping; field {values.name!r} holds the values "
        f"{shown}{more}", where=where,
        hint=f"say what each value is, e.g. --labels {example} (values not mapped are skipped)")


def _assign_labels(values: _LabelValues, mapping: dict, where: str,
                   skipped: list[SkippedCluster]) -> dict[str, list[int]]:
    """{label: indices into ``values.keys``} of the values mapped to a label we fit; the values
    not mapped, or mapped to a class we do not fit, are appended to ``skipped``."""
    by_label: dict[str, list[int]] = {}
    for j in range(len(values.keys)):
        text = mapping.get(values.key(j))
        if text is None and not values.is_text:
            text = mapping.get(values.text(j).lower())
        src = f"{where} [{values.name}={values.text(j)}]"
        n = int(values.counts[j])
        if text is None:
            skipped.append(SkippedCluster(label=f"{values.name}={values.text(j)}",
                                          name=f"{values.name}_{values.text(j)}", source=src,
                                          n_points=n))
            continue
        lab = canonical_label(text)
        if lab is None:
            skipped.append(SkippedCluster(label=text.lower(), name=text.lower(), source=src,
                                          n_points=n))
            continue
        by_label.setdefault(lab, []).append(j)
    return by_label


def _separate_instances(cloud: LabelledCloud, inverse: np.ndarray, by_label: dict[str, list[int]],
                        gap: float, min_points: int, warnings: list[str],
                        progress) -> dict[str, list[np.ndarray]]:
    """{label: its instances' points}, in :data:`LABELS` order; a label without an instance of
    ``min_points`` points is left out with a warning."""
    instances: dict[str, list[np.ndarray]] = {}
    for i, lab in enumerate(sorted(by_label, key=LABELS.index)):
        report(progress, "separating instances", i / max(1, len(by_label)))
        pts = cloud.xyz[np.flatnonzero(np.isin(inverse, by_label[lab]))]
        groups = _components(pts, lab, gap, min_points, cloud.where, warnings)
        if groups:
            instances[lab] = groups
    return instances


def _components(pts: np.ndarray, lab: str, gap: float, min_points: int, where: str,
                warnings: list[str]) -> list[np.ndarray]:
    """The connected components of one label's points with at least ``min_points`` points (the
    smaller ones are dropped, said in ``warnings``), in component order."""
    n, comp = connected_components(pts, gap)
    sizes = np.bincount(comp, minlength=n)
    keep = np.flatnonzero(sizes >= min_points)
    small = n - len(keep)
    if small:
        dropped = int(sizes[sizes < min_points].sum())
        what = ("isolated points, most likely strays" if dropped <= 3 * small else
                "if they belong to an instance, raise --gap to join them")
        warnings.append(
            f"{where}: {lab}: dropped {small} group(s) of fewer than {min_points} points "
            f"({dropped} points in all; {what})")
    if len(keep) == 0:
        warnings.append(f"{where}: no {lab} instance has {min_points} points or more")
        return []
    order = np.argsort(comp, kind="stable")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    return [pts[order[starts[k]:starts[k + 1]]] for k in keep]


def _cut_girders(instances: dict[str, list[np.ndarray]], min_points: int, where: str,
                 warnings: list[str]) -> None:
    """Cut the girder instances that touch over a cap or side by side (:func:`split_girder_groups`),
    in place."""
    if "girder" not in instances:
        return
    before = len(instances["girder"])
    instances["girder"] = split_girder_groups(instances["girder"], instances.get("piercap", []),
                                              min_points=min_points)
    if len(instances["girder"]) > before:
        warnings.append(
            f"{where}: girder: {before} connected group(s) held girders side by side or of "
            f"consecutive spans and were cut into {len(instances['girder'])} girders")


def _numbered_clusters(instances: dict[str, list[np.ndarray]], by_label: dict[str, list[int]],
                       values: _LabelValues, cloud: LabelledCloud) -> list[Cluster]:
    """The instances as clusters ``<label>_<k>``, k counting along the cloud's principal
    horizontal direction (ties: by x, y, z of the centroid)."""
    direction = principal_horizontal_direction(cloud.xyz)
    clusters = []
    for lab, groups in instances.items():
        cents = np.array([g.mean(axis=0) for g in groups])
        s = cents @ direction
        rank = np.lexsort((cents[:, 2], cents[:, 1], cents[:, 0], np.round(s, 6)))
        values_text = ",".join(values.text(j) for j in by_label[lab])
        for k, r in enumerate(rank, start=1):
            clusters.append(Cluster(label=lab, name=f"{lab}_{k}", points=groups[r],
                                    source=f"{cloud.where} [{values.name}={values_text}]"))
    return clusters


# --------------------------------------------------------------------------------------------------
# fragments
# --------------------------------------------------------------------------------------------------

#: In a labelled cloud, an instance of at most this share of its label's largest instance is a
#: fragment (a piece cut off by an occlusion or a sparse patch): it joins the nearest larger
#: instance of its label within FRAGMENT_REACH (m); a fragment farther away that cannot be fitted
#: (a flat patch) is dropped with a warning instead of stopping the load.
FRAGMENT_SHARE = 0.05
FRAGMENT_REACH = 1.0


def merge_fragments(label: str, groups: list[np.ndarray], min_points: int, where: str,
                    warnings_out: list[str]) -> list[np.ndarray]:
    """The instances of one label with their fragments joined or dropped (see
    :data:`FRAGMENT_SHARE`); instances that are not fragments are left as they are."""
    if len(groups) < 2:
        return groups
    largest = max(len(g) for g in groups)
    small = [i for i, g in enumerate(groups) if len(g) <= FRAGMENT_SHARE * largest]
    if not small:
        return groups
    big = [i for i in range(len(groups)) if i not in set(small)]
    nearest = _NearestInstance([groups[i] for i in big])
    parts: dict[int, list[np.ndarray]] = {i: [groups[i]] for i in big}
    kept, joined, dropped = [], [], []
    for i in small:
        g = groups[i]
        j, d = nearest(g)
        if d <= FRAGMENT_REACH:
            parts[big[j]].append(g)
            joined.append(len(g))
            continue
        try:
            validate_cluster(Cluster(label=label, name=label, points=g), min_points)
        except FitError as exc:
            dropped.append((len(g), str(exc).split(": ", 1)[-1].split(" (", 1)[0]))
            continue
        kept.append(g)
    if joined:
        warnings_out.append(f"{where}: {label}: joined {len(joined)} fragment(s) ({sum(joined)} "
                            f"points) to the nearest {label} within {FRAGMENT_REACH:g} m")
    for n, reason in dropped:
        warnings_out.append(
            f"{where}: {label}: dropped a fragment of {n} points ({100.0 * n / largest:.1f} % of "
            f"the largest {label}) that cannot be fitted ({reason}); raise --gap if it belongs "
            f"to a neighbouring instance")
    return [np.concatenate(parts[i]) if len(parts[i]) > 1 else parts[i][0] for i in big] + kept


class _NearestInstance:
    """The instance nearest to a fragment, among those whose boxes come within
    :data:`FRAGMENT_REACH` of it (a k-d tree is built only for an instance a fragment is near)."""

    def __init__(self, instances: list[np.ndarray]):
        self.instances = instances
        self.boxes = np.array([[g.min(axis=0), g.max(axis=0)] for g in instances])
        self.trees: dict = {}

    def __call__(self, g: np.ndarray) -> tuple[int, float]:
        """(index of the nearest instance, distance in m; inf beyond FRAGMENT_REACH) of ``g``."""
        from scipy.spatial import cKDTree
        near = np.flatnonzero(np.all(self.boxes[:, 0] <= g.max(axis=0) + FRAGMENT_REACH, axis=1)
                              & np.all(self.boxes[:, 1] >= g.min(axis=0) - FRAGMENT_REACH, axis=1))
        d = np.full(len(self.instances), np.inf)
        for j in near:
            if j not in self.trees:
                self.trees[j] = cKDTree(self.instances[j])
            d[j] = float(self.trees[j].query(g, k=1, distance_upper_bound=FRAGMENT_REACH)[0].min())
        j = int(np.argmin(d))
        return j, float(d[j])


# --------------------------------------------------------------------------------------------------
# girder groups
# --------------------------------------------------------------------------------------------------

#: A girder group is cut at a pier cap only when it runs on at least this far (m) beyond the cap
#: on both sides (a girder that ends on the cap reaches into it by its bearing length).
CAP_OVERHANG = 1.0

#: The joint between two girder ends is a run without points along the girder axis at least this
#: long (m), and at least :data:`JOINT_SPACINGS` times the mean point spacing there (so that a
#: sparse scan's random holes are not taken for one).
JOINT_MIN = 0.02
JOINT_SPACINGS = 10

#: Girders side by side are cut apart along a band at least this wide (m), along their axis,
#: where the points projected across the axis are at most :data:`SIDE_SPARSE` of the usual
#: density (stray and mislabelled points) over the whole length: one girder's cross-section
#: (webs, flanges, soffit) projects without such a hole.
SIDE_GAP = 0.2
SIDE_SPARSE = 0.02

#: Bin (m) of the across-axis histograms, and the search for the girders' axis around the
#: group's principal direction (degrees): the principal direction of several girders whose ends
#: are staggered (a skewed or curved support line) is a few degrees off their axis.
SIDE_BIN = 0.02
AXIS_SEARCH = 8.0
AXIS_STEP = 0.25

#: A group must be at least this many times longer than wide to be cut side by side (else its own
#: principal direction need not be the girders' axis).
SIDE_ELONGATION = 1.3


def split_girder_groups(girders: list[np.ndarray], caps: list[np.ndarray], *,
                        min_points: int = 30) -> list[np.ndarray]:
    """Cut the girder point groups that connected components joined into one group per girder.

    In a labelled cloud the girders of consecutive spans meet over the caps a few centimetres
    apart, closer than any sensible ``--gap``, and closely spaced girders of one span come within
    the gap of each other at their flanges.  Two cuts, repeated until none applies:

    * side by side: a group at least :data:`SIDE_ELONGATION` times longer than wide is cut along
      the widest band across its axis, at least :data:`SIDE_GAP` wide, that holds no point;
    * over a cap: a precast girder spans from support to support, so a group whose extent along
      its axis covers a cap's with at least :data:`CAP_OVERHANG` to spare on both sides, and
      sits on the cap (overlapping it across the girder, its underside within 1.5 m of the cap
      top), is cut at the joint between the girder ends (the widest run without points along the
      axis within the cap, see :func:`_joint`), or at the cap's middle when there is none.

    Pieces of fewer than ``min_points`` points are dropped.
    """
    out: list[np.ndarray] = []
    todo = [np.asarray(g) for g in girders]
    while todo:
        g = todo.pop()
        axis = _girder_axis(g)
        perp = np.array([-axis[1], axis[0], 0.0])
        s, t = g @ axis, g @ perp
        cut = _side_cut(s, t)
        if cut is not None:
            pieces = (g[t < cut], g[t >= cut])
        else:
            cut = _cap_cut(g, s, t, axis, perp, caps)
            pieces = None if cut is None else (g[s < cut], g[s >= cut])
        if pieces is None:
            out.append(g)
            continue
        todo.extend(p for p in pieces if len(p) >= min_points)
    return out


def _girder_axis(g: np.ndarray) -> np.ndarray:
    """The horizontal axis of the girders in a group: of the directions within
    :data:`AXIS_SEARCH` degrees of its principal one, the one across which its points project
    most sharply (the largest sum of squared histogram counts)."""
    axis = principal_horizontal_direction(g)
    step = max(1, len(g) // 30000)
    xy = g[::step, :2]

    def sharpness(a):
        t = xy @ [-np.sin(a), np.cos(a)]
        h = np.bincount(((t - t.min()) / SIDE_BIN).astype(np.int64)).astype(np.float64)
        return float(h @ h)

    # every degree, then every AXIS_STEP around the best
    base = np.arctan2(axis[1], axis[0])
    coarse = base + np.radians(np.arange(-AXIS_SEARCH, AXIS_SEARCH + 1e-9, 1.0))
    a0 = coarse[int(np.argmax([sharpness(a) for a in coarse]))]
    fine = a0 + np.radians(np.arange(-1.0, 1.0 + 1e-9, AXIS_STEP))
    a = fine[int(np.argmax([sharpness(a) for a in fine]))]
    return np.array([np.cos(a), np.sin(a), 0.0])


def _side_cut(s: np.ndarray, t: np.ndarray) -> float | None:
    """Where across the axis to cut girders lying side by side (see :func:`split_girder_groups`)."""
    if len(t) < 2 or np.ptp(s) < SIDE_ELONGATION * np.ptp(t):
        return None
    h = np.bincount(((t - t.min()) / SIDE_BIN).astype(np.int64))
    sparse = h <= SIDE_SPARSE * np.percentile(h[h > 0], 90)
    # runs of sparse bins with dense bins on both sides
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sparse.astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2]
    inner = (starts > 0) & (ends < len(h))
    if not inner.any():
        return None
    starts, ends = starts[inner], ends[inner]
    k = int(np.argmax(ends - starts))
    if (ends[k] - starts[k]) * SIDE_BIN < SIDE_GAP:
        return None
    return float(t.min() + (starts[k] + ends[k]) / 2.0 * SIDE_BIN)


def _cap_cut(g, s, t, axis, perp, caps) -> float | None:
    """Where along the axis to cut a girder group that runs over a cap, if it does."""
    for c in caps:
        sc, tc = c @ axis, c @ perp
        if not (sc.min() > s.min() + CAP_OVERHANG and sc.max() < s.max() - CAP_OVERHANG):
            continue
        if tc.max() < t.min() or tc.min() > t.max():
            continue                                      # beside the girder, not under it
        on = (s >= sc.min()) & (s <= sc.max())
        if not on.any() or abs(float(g[on, 2].min()) - float(c[:, 2].max())) > 1.5:
            continue                                      # not resting on this cap
        return _joint(s, float(sc.min()), float(sc.max()))
    return None


def _joint(s: np.ndarray, lo: float, hi: float) -> float:
    """Where along [lo, hi] the points at positions ``s`` have their joint: the middle of the
    widest run without points, if it is long enough to be one (:data:`JOINT_MIN`,
    :data:`JOINT_SPACINGS`), else the middle of [lo, hi]."""
    x = np.sort(s[(s >= lo) & (s <= hi)])
    if len(x) >= 2:
        run = np.diff(x)
        k = int(np.argmax(run))
        if run[k] >= max(JOINT_MIN, JOINT_SPACINGS * (hi - lo) / len(x)):
            return float(x[k] + run[k] / 2.0)
    return (lo + hi) / 2.0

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
"""

from __future__ import annotations

import difflib
import hashlib
import json
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from .clusters import (LABEL_ALIASES, LABELS, NOT_FITTED, Cluster, ClusterSet, SkippedCluster,
                       canonical_label)
from .errors import FitError, InputError
from .progress import ProgressCallback, report
from .voxels import occupied_components

#: Length units accepted for ``units`` and their size in metres (usft: the US survey foot).
UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "ft": 0.3048, "usft": 1200.0 / 3937.0}

#: Point-file extensions we read (lower case).
POINT_EXTENSIONS = (".ply", ".las", ".laz", ".xyz", ".txt", ".csv", ".asc", ".pts", ".npy", ".npz",
                    ".e57")

#: Field names searched, in this order (case-insensitive), for the per-point label of a labelled cloud.
LABEL_FIELDS = ("classification", "label", "class", "scalar_label", "scalar_classification")

#: Coordinates farther than this from 0 (metres) are georeferenced and shifted to a local origin.
ORIGIN_SHIFT_THRESHOLD = 10_000.0

#: A cluster whose smallest principal extent is below this (metres) is flat: it has no volume.
MIN_THICKNESS = 0.005

#: Plausible extent of a whole bridge along its largest direction, metres.
PLAUSIBLE_SPAN = (0.5, 5000.0)

_UNIT_ALIASES = {
    "mm": "mm", "millimetre": "mm", "millimetres": "mm", "millimeter": "mm", "millimeters": "mm",
    "cm": "cm", "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm",
    "m": "m", "metre": "m", "metres": "m", "meter": "m", "meters": "m",
    "ft": "ft", "foot": "ft", "feet": "ft",
    "usft": "usft", "us_ft": "usft", "us-ft": "usft", "ftus": "usft", "survey_ft": "usft",
    "us_survey_foot": "usft", "us_survey_feet": "usft",
}

_CONVENTION = ("name each cluster file <label>_<anything>.<ext>, label one of slab (deck, deck_slab), "
               "pier (column, pierstem), piercap (pier_cap, cap, crosshead) or girder (beam), "
               "e.g. pier_1.ply; or give one labelled cloud with --labels 1=slab,2=pier,3=piercap,4=girder")

_STAGE = "reading point clouds"
_EXAMPLE_LABELS = ("slab", "pier", "piercap", "girder")


# --------------------------------------------------------------------------------------------------
# single files
# --------------------------------------------------------------------------------------------------

def read_points(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read any supported point file: ``(xyz (N, 3) float64 in the file's units, fields)``.

    Dispatches on the extension: .ply, .las/.laz, .xyz/.txt/.csv/.asc/.pts, .npy/.npz, .e57.
    Raises :class:`InputError` naming the file when it is missing, of an unknown kind or unreadable.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise InputError("file not found", where=where, hint="check the path")
    if path.is_dir():
        raise InputError("is a folder, not a point file", where=where)
    ext = path.suffix.lower()
    if ext == ".ply":
        from .formats.ply import read_ply
        return read_ply(path)
    if ext in (".las", ".laz"):
        from .formats.las import read_las
        return read_las(path)
    if ext in (".xyz", ".txt", ".csv", ".asc", ".pts"):
        from .formats.text import read_text
        return read_text(path)
    if ext == ".npy":
        from .formats.arrays import read_npy
        return read_npy(path)
    if ext == ".npz":
        from .formats.arrays import read_npz
        return read_npz(path)
    if ext == ".e57":
        from .formats.e57 import read_e57
        return read_e57(path)
    raise InputError(f"unknown point-file kind {ext or '(no extension)'!r}", where=where,
                     hint="supported: " + ", ".join(POINT_EXTENSIONS))


def _cheap_point_count(path: Path) -> int:
    """The point count from a file header when that is cheap (PLY, LAS, NPY), else 0."""
    ext = path.suffix.lower()
    try:
        if ext == ".ply":
            from .formats.ply import ply_vertex_count
            return ply_vertex_count(path) or 0
        if ext in (".las", ".laz"):
            from .formats.las import las_point_count
            return las_point_count(path) or 0
        if ext == ".npy":
            return int(np.load(path, mmap_mode="r", allow_pickle=False).shape[0])
    except Exception:  # noqa: BLE001 - only a count for the skipped list
        return 0
    return 0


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


def parse_units(units: str) -> str:
    """The canonical unit name (``mm``, ``cm``, ``m``, ``ft``, ``usft``) of ``units``."""
    key = str(units).strip().lower().replace(" ", "_")
    if key not in _UNIT_ALIASES:
        raise InputError(f"unknown units {units!r}", where="--units",
                         hint="use one of " + ", ".join(UNITS))
    return _UNIT_ALIASES[key]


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
        else:
            pairs = []
            for item in re.split(r"[,;]", text):
                item = item.strip()
                if not item:
                    continue
                m = re.fullmatch(r"([^=:]+)[=:](.+)", item)
                if not m:
                    raise InputError(f"cannot read {item!r} in the label mapping {text!r}", where=where,
                                     hint="write it as 1=slab,2=pier,3=piercap,4=girder")
                pairs.append((m.group(1).strip(), m.group(2).strip()))
            labels = pairs
    if isinstance(labels, Mapping):
        labels = list(labels.items())
    if not isinstance(labels, list) or not labels:
        raise InputError("the label mapping is empty", where=where,
                         hint="write it as 1=slab,2=pier,3=piercap,4=girder")
    out = {}
    for k, v in labels:
        key = _mapping_key(k)
        if key in out:
            raise InputError(f"code {_fmt_value(key)} is given twice in the label mapping "
                             f"({_fmt_value(key)}={out[key]} and {_fmt_value(key)}={str(v).strip()})",
                             where=where, hint="give every code once")
        out[key] = _known_class(str(v).strip(), key, where)
    return out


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
    w, v = np.linalg.eigh(xy.T @ xy)
    d = v[:, int(np.argmax(w))]
    if d[0] < -1e-12 or (abs(d[0]) <= 1e-12 and d[1] < 0):
        d = -d
    return np.array([d[0], d[1], 0.0])


# --------------------------------------------------------------------------------------------------
# the loader
# --------------------------------------------------------------------------------------------------

def _collect_inputs(path) -> tuple[list[Path], str, bool]:
    """(point files, description of the source, was it a folder)."""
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
        return files, "; ".join(str(p) for p in path), False
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", where=str(p), hint="check the path")
    if p.is_file():
        return [p], str(p), False
    entries = sorted(e for e in p.iterdir() if not e.name.startswith("."))
    if not entries:
        raise InputError("the folder is empty", where=str(p), hint=_CONVENTION)
    _check_entries(entries)
    files = [e for e in entries if e.is_file() and e.suffix.lower() in POINT_EXTENSIONS]
    if not files:
        found = ", ".join(e.name + ("/" if e.is_dir() else "") for e in entries[:15])
        more = f" and {len(entries) - 15} more" if len(entries) > 15 else ""
        raise InputError(f"the folder holds no point files (found: {found}{more})", where=str(p),
                         hint="supported: " + ", ".join(POINT_EXTENSIONS) + "; " + _CONVENTION)
    return files, str(p), True


def _check_entries(entries: list[Path]) -> None:
    """An entry of a cluster folder named like a point file that cannot be read as one (a
    dangling or looping symlink, a folder ``pier_1.ply``) is an error: skipping it would give a
    model with one element fewer and a run that looks clean."""
    for e in entries:
        if e.suffix.lower() not in POINT_EXTENSIONS or e.is_file():
            continue
        if e.is_symlink():
            try:
                e.resolve(strict=True)
                what = "is a symlink to something that is not a file"
            except RuntimeError:
                what = "is a symlink that loops back on itself"
            except OSError as err:
                what = ("is a symlink that loops back on itself" if err.errno == 40 else
                        f"is a dangling symlink (its target {str(e.readlink())!r} does not exist)")
        elif e.is_dir():
            what = "is a folder, not a point file"
        else:
            what = "is not a regular file"
        raise InputError(what, where=str(e),
                         hint="fix or remove it: a cluster that cannot be read is not skipped in silence")


def _drop_invalid(xyz: np.ndarray, fields: dict, where: str, max_invalid_fraction: float,
                  warnings_out: list[str]) -> tuple[np.ndarray, dict]:
    ok = np.isfinite(xyz).all(axis=1)
    n_bad = int(len(ok) - ok.sum())
    if n_bad == 0:
        return xyz, fields
    frac = n_bad / len(ok)
    if frac > max_invalid_fraction:
        raise InputError(
            f"{n_bad} of {len(ok)} points ({100 * frac:.3g} %) have NaN or infinite coordinates, "
            f"more than the {100 * max_invalid_fraction:.3g} % allowed", where=where,
            hint="remove the points with NaN or infinite coordinates from the file")
    warnings_out.append(f"{where}: dropped {n_bad} of {len(ok)} points with NaN or infinite "
                        "coordinates")
    return xyz[ok], {k: v[ok] for k, v in fields.items()
                     if isinstance(v, np.ndarray) and v.shape[:1] == ok.shape}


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


def _label_values(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """(unique keys, inverse index, are they strings) of a label field."""
    if values.dtype.kind in "USO":
        keys = np.char.lower(np.char.strip(values.astype(str)))
        u, inv = np.unique(keys, return_inverse=True)
        return u, inv, True
    u, inv = np.unique(values.astype(np.float64), return_inverse=True)
    return u, inv, False


def _missing_mapping_error(where: str, field_name: str, u: np.ndarray, counts: np.ndarray):
    shown = ", ".join(f"{_fmt_value(v)} ({c} points)" for v, c in list(zip(u, counts))[:20])
    more = f" and {len(u) - 20} more" if len(u) > 20 else ""
    example = ",".join(f"{_fmt_value(v)}={_EXAMPLE_LABELS[i % 4]}" for i, v in enumerate(u[:4]))
    return InputError(
        f"a single labelled cloud needs a label mapping; field {field_name!r} holds the values "
        f"{shown}{more}", where=where,
        hint=f"say what each value is, e.g. --labels {example} (values not mapped are skipped)")


def _split_labelled(xyz: np.ndarray, fields: dict, where: str, mapping: dict, label_field: str | None,
                    gap: float, min_points: int, warnings_out: list[str],
                    skipped: list[SkippedCluster], progress) -> list[Cluster]:
    """Clusters of one labelled cloud (xyz already in metres, invalid points dropped)."""
    name = _find_label_field(fields, label_field, where)
    if name is None:
        raise InputError(
            "this file is not named after a cluster label and has no per-point label field "
            f"(looked for {', '.join(LABEL_FIELDS)}; fields: {', '.join(fields) or 'none'})",
            where=where, hint=_CONVENTION + "; or name its label field with --label-field")
    values = np.asarray(fields[name]).reshape(-1)
    u, inv, is_text = _label_values(values)
    counts = np.bincount(inv, minlength=len(u))
    if not is_text and len(u) == 1 and float(u[0]) == 0.0 and 0.0 not in mapping:
        raise InputError(f"its {name} field is empty: all {len(values)} points have class 0 "
                         "(never classified)", where=where,
                         hint="classify the points first, or give one file per cluster named "
                              "<label>_<anything>.<ext>")
    if not mapping:
        if not is_text:
            raise _missing_mapping_error(where, name, u, counts)
        mapping = {str(v): str(v) for v in u}
    # which label does each unique value get?
    by_label: dict[str, list[int]] = {}
    for j, v in enumerate(u):
        key = str(v) if is_text else float(v)
        text = mapping.get(key)
        if text is None and not is_text:
            text = mapping.get(_fmt_value(v).lower())
        src = f"{where} [{name}={_fmt_value(v)}]"
        if text is None:
            skipped.append(SkippedCluster(label=f"{name}={_fmt_value(v)}", name=f"{name}_{_fmt_value(v)}",
                                          source=src, n_points=int(counts[j])))
            continue
        lab = canonical_label(text)
        if lab is None:
            skipped.append(SkippedCluster(label=text.lower(), name=text.lower(), source=src,
                                          n_points=int(counts[j])))
            continue
        by_label.setdefault(lab, []).append(j)
    unknown_keys = [k for k in mapping if not any(
        (str(v) if is_text else float(v)) == k for v in u)]
    if unknown_keys:
        warnings_out.append(f"{where}: label value(s) {', '.join(_fmt_value(k) for k in unknown_keys)} "
                            f"of the mapping do not occur in field {name!r}")

    direction = principal_horizontal_direction(xyz)
    instances: dict[str, list[np.ndarray]] = {}
    for i, lab in enumerate(sorted(by_label, key=LABELS.index)):
        report(progress, "separating instances", i / max(1, len(by_label)))
        sel = np.flatnonzero(np.isin(inv, by_label[lab]))
        pts = xyz[sel]
        n, comp = connected_components(pts, gap)
        sizes = np.bincount(comp, minlength=n)
        keep = np.flatnonzero(sizes >= min_points)
        small = n - len(keep)
        if small:
            dropped = int(sizes[sizes < min_points].sum())
            what = ("isolated points, most likely strays" if dropped <= 3 * small else
                    "if they belong to an instance, raise --gap to join them")
            warnings_out.append(
                f"{where}: {lab}: dropped {small} group(s) of fewer than {min_points} points "
                f"({dropped} points in all; {what})")
        if len(keep) == 0:
            warnings_out.append(f"{where}: no {lab} instance has {min_points} points or more")
            continue
        order = np.argsort(comp, kind="stable")
        starts = np.concatenate([[0], np.cumsum(sizes)])
        instances[lab] = [pts[order[starts[k]:starts[k + 1]]] for k in keep]
    for lab, groups in instances.items():
        instances[lab] = _merge_fragments(lab, groups, min_points, where, warnings_out)
    if "girder" in instances:
        before = len(instances["girder"])
        instances["girder"] = split_girder_groups(instances["girder"], instances.get("piercap", []),
                                                  min_points=min_points)
        if len(instances["girder"]) > before:
            warnings_out.append(
                f"{where}: girder: {before} connected group(s) held girders side by side or of "
                f"consecutive spans and were cut into {len(instances['girder'])} girders")
    clusters = []
    for lab, groups in instances.items():
        # order the instances along the cloud's principal horizontal direction (ties: by x, y, z)
        cents = np.array([g.mean(axis=0) for g in groups])
        s = cents @ direction
        rank = np.lexsort((cents[:, 2], cents[:, 1], cents[:, 0], np.round(s, 6)))
        values_text = ",".join(_fmt_value(u[j]) for j in by_label[lab])
        for k, r in enumerate(rank, start=1):
            clusters.append(Cluster(label=lab, name=f"{lab}_{k}", points=groups[r],
                                    source=f"{where} [{name}={values_text}]"))
    report(progress, "separating instances", 1.0)
    return clusters


#: In a labelled cloud, an instance of at most this share of its label's largest instance is a
#: fragment (a piece cut off by an occlusion or a sparse patch): it joins the nearest larger
#: instance of its label within FRAGMENT_REACH (m); a fragment farther away that cannot be fitted
#: (a flat patch) is dropped with a warning instead of stopping the load.
FRAGMENT_SHARE = 0.05
FRAGMENT_REACH = 1.0


def _merge_fragments(label: str, groups: list[np.ndarray], min_points: int, where: str,
                     warnings_out: list[str]) -> list[np.ndarray]:
    """The instances of one label with their fragments joined or dropped (see
    :data:`FRAGMENT_SHARE`); instances that are not fragments are left as they are."""
    if len(groups) < 2:
        return groups
    from scipy.spatial import cKDTree
    largest = max(len(g) for g in groups)
    small = [i for i, g in enumerate(groups) if len(g) <= FRAGMENT_SHARE * largest]
    if not small:
        return groups
    big = [i for i in range(len(groups)) if i not in set(small)]
    boxes = np.array([[groups[i].min(axis=0), groups[i].max(axis=0)] for i in big])
    trees: dict[int, cKDTree] = {}                # built only for groups a fragment is near
    parts: dict[int, list[np.ndarray]] = {i: [groups[i]] for i in big}
    kept, joined, dropped = [], [0, 0], []
    for i in small:
        g = groups[i]
        near = np.flatnonzero(np.all(boxes[:, 0] <= g.max(axis=0) + FRAGMENT_REACH, axis=1)
                              & np.all(boxes[:, 1] >= g.min(axis=0) - FRAGMENT_REACH, axis=1))
        d = np.full(len(big), np.inf)
        for j in near:
            if j not in trees:
                trees[j] = cKDTree(groups[big[j]])
            d[j] = float(trees[j].query(g, k=1, distance_upper_bound=FRAGMENT_REACH)[0].min())
        j = int(np.argmin(d))
        if d[j] <= FRAGMENT_REACH:
            parts[big[j]].append(g)
            joined[0] += 1
            joined[1] += len(g)
            continue
        try:
            validate_cluster(Cluster(label=label, name=label, points=g), min_points)
        except FitError as exc:
            dropped.append((len(g), str(exc).split(": ", 1)[-1].split(" (", 1)[0]))
            continue
        kept.append(g)
    if joined[0]:
        warnings_out.append(f"{where}: {label}: joined {joined[0]} fragment(s) ({joined[1]} points) "
                            f"to the nearest {label} within {FRAGMENT_REACH:g} m")
    for n, reason in dropped:
        warnings_out.append(
            f"{where}: {label}: dropped a fragment of {n} points ({100.0 * n / largest:.1f} % of "
            f"the largest {label}) that cannot be fitted ({reason}); raise --gap if it belongs "
            f"to a neighbouring instance")
    return [np.concatenate(parts[i]) if len(parts[i]) > 1 else parts[i][0] for i in big] + kept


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


def _to_metres(xyz: np.ndarray, units: str) -> np.ndarray:
    f = UNITS[units]
    return xyz if f == 1.0 else xyz * f


def _check_span(clusters: list[Cluster], units: str, source: str) -> None:
    lo = np.min([c.points.min(axis=0) for c in clusters], axis=0)
    hi = np.max([c.points.max(axis=0) for c in clusters], axis=0)
    with np.errstate(over="ignore"):             # +-1.7e308 apart: an infinite span, said as such
        span = float(np.max(hi - lo))
    if PLAUSIBLE_SPAN[0] <= span <= PLAUSIBLE_SPAN[1]:
        return
    raw = span / UNITS[units]
    best, best_score = None, None
    for cand in ("mm", "cm", "m", "ft"):
        s = raw * UNITS[cand]
        if cand != units and PLAUSIBLE_SPAN[0] <= s <= PLAUSIBLE_SPAN[1]:
            score = abs(np.log(s / 50.0))
            if best_score is None or score < best_score:
                best, best_score = cand, score
    what = "small" if span < PLAUSIBLE_SPAN[0] else "large"
    hint = (f"with --units {best} it would span {raw * UNITS[best]:.4g} m" if best
            else "check the coordinates")
    raise InputError(
        f"read in {units}, the bridge spans {span:.4g} m along its largest extent: too {what} for a "
        f"bridge (expected {PLAUSIBLE_SPAN[0]:g} m to {PLAUSIBLE_SPAN[1] / 1000:g} km); are the units "
        "right?", where=(what == "large" and _too_large_files(clusters)) or source, hint=hint)


def _too_large_files(clusters: list[Cluster]) -> str | None:
    """The files of the (at most three) clusters that alone span more than a bridge can, so the
    message names them rather than the folder; else None (the folder is named)."""
    with np.errstate(over="ignore"):
        big = [c for c in clusters if float(np.ptp(c.points, axis=0).max()) > PLAUSIBLE_SPAN[1]]
    return "; ".join(dict.fromkeys(c.where for c in big)) if 0 < len(big) <= 3 else None


#: float32 coordinates whose step at their largest magnitude exceeds this (metres) cannot hold
#: the bridge: at 1e7 (a UTM northing) float32 steps are 1 m.
FLOAT32_MAX_STEP = 0.01


def _check_float32(xyz: np.ndarray, where: str, units: str) -> None:
    """Georeferenced coordinates that were stored as float32 are rounded to whole metres or
    worse: every later message (a flat cluster, a line) would blame the wrong thing."""
    if len(xyz) == 0:
        return
    big = float(np.abs(xyz).max())
    if big > float(np.finfo(np.float32).max):
        return                                  # beyond float32: not stored as one
    step = float(np.spacing(np.float32(big))) * UNITS[units]
    if step <= FLOAT32_MAX_STEP or not np.array_equal(xyz, xyz.astype(np.float32)):
        return
    raise InputError(
        f"the coordinates reach {big:.4g} {units} and are stored as float32 (single precision), "
        f"which cannot hold coordinates this large: there its steps are {step:.3g} m", where=where,
        hint="export the points as float64 (double), or shift them to a local origin first")


#: "A few" corrupt points: at most this share of a file's points (and at least one point).
EXTREME_SHARE = 0.01


def _check_extremes(xyz: np.ndarray, where: str) -> None:
    """A few corrupt points far from the rest of a file (6e38 m away, say) are named with the
    file, not blamed on the units of the whole bridge.  Far: beyond the plausible span of a
    bridge and ten times the distance (from the median, along any axis) within which 90 % of the
    file's points lie."""
    if len(xyz) < 10:
        return
    with np.errstate(over="ignore", invalid="ignore"):   # points near +-1.7e308 are what we seek
        if float(np.ptp(xyz, axis=0).max()) <= PLAUSIBLE_SPAN[1]:
            return
        d = np.abs(xyz - np.median(xyz, axis=0)).max(axis=1)
        reach = max(PLAUSIBLE_SPAN[1], 10.0 * float(np.nanpercentile(d, 90)))
        far = np.flatnonzero(~(d <= reach))            # NaN (inf - inf) counts as far
    if len(far) == 0 or len(far) > max(1, EXTREME_SHARE * len(xyz)):
        return                                  # the whole file is large: the units check says so
    rest = np.delete(xyz, far, axis=0)
    with np.errstate(over="ignore"):
        span = float(np.ptp(rest, axis=0).max())
    shown = "; ".join(f"point {i} at ({xyz[i, 0]:.4g}, {xyz[i, 1]:.4g}, {xyz[i, 2]:.4g})"
                      for i in far[:3])
    more = f" and {len(far) - 3} more" if len(far) > 3 else ""
    raise InputError(f"{len(far)} of {len(xyz)} points lie far from all the others (which span "
                     f"{span:.4g} m): {shown}{more} (m; counting from 0 among the valid points)",
                     where=where, hint="these look corrupt: remove them from the file")


def _local_origin(clusters: list[Cluster]) -> np.ndarray:
    lo = np.min([c.points.min(axis=0) for c in clusters], axis=0)
    hi = np.max([c.points.max(axis=0) for c in clusters], axis=0)
    big = np.maximum(np.abs(lo), np.abs(hi)) > ORIGIN_SHIFT_THRESHOLD
    origin = np.zeros(3)
    centre = np.round(0.5 * lo + 0.5 * hi)      # lo + hi may overflow near 1.7e308
    if big[0] or big[1]:
        origin[:2] = centre[:2]
    if big[2]:
        origin[2] = centre[2]
    return origin


def _principal_extents(points: np.ndarray) -> np.ndarray:
    step = max(1, len(points) // 200_000)
    p = points[::step]
    c = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    proj = c @ vt.T
    return proj.max(axis=0) - proj.min(axis=0)


def validate_cluster(cluster: Cluster, min_points: int = 30) -> None:
    """Raise :class:`FitError` if ``cluster`` has too few points or no volume (flat or a line)."""
    where = cluster.where
    if cluster.n_points < max(min_points, 4):
        raise FitError(f"cluster {cluster.name!r} has {cluster.n_points} points; at least "
                       f"{max(min_points, 4)} "
                       "are needed to fit it", where=where,
                       hint="check the file holds the whole element, or remove it from the input")
    ext = _principal_extents(cluster.points)
    if ext[2] < MIN_THICKNESS:
        shape = "lie on a line" if ext[1] < MIN_THICKNESS else "lie in a plane"
        raise FitError(
            f"the points of cluster {cluster.name!r} {shape} (thickness {1000 * ext[2]:.2g} mm across "
            f"{ext[0]:.4g} m): a {cluster.label} needs a volume", where=where,
            hint="the file should hold the whole scanned element (all its faces), not one face; "
                 "check also the units")


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _plan_files(files: list[Path], mapping: dict, from_folder: bool, source: str):
    """Decide what every input file is: ``(plan, skipped, names)`` with ``plan`` a list of
    (file, "cluster" or "labelled", cluster name or None), the SkippedClusters of files named
    after labels we do not fit, and the cluster names taken so far (name -> file)."""
    plan: list[tuple[Path, str, str | None]] = []        # (file, kind, cluster name)
    skipped: list[SkippedCluster] = []
    names: dict[str, Path] = {}
    for f in files:
        lab, text, name = parse_cluster_name(f.stem)
        single = not from_folder and len(files) == 1
        if (mapping and (lab is None or single)) or (lab is None and single):
            plan.append((f, "labelled", None))
        elif lab is not None:
            if name in names:
                raise InputError(f"two files give the same cluster name {name!r}: {names[name].name} "
                                 f"and {f.name}", where=str(f),
                                 hint="rename one of them (e.g. pier_1 / pier_2)")
            names[name] = f
            plan.append((f, "cluster", name))
        elif f.suffix.lower() not in POINT_EXTENSIONS:
            raise InputError(f"unknown point-file kind {f.suffix!r}", where=str(f),
                             hint="supported: " + ", ".join(POINT_EXTENSIONS))
        else:
            skipped.append(SkippedCluster(label=text, name=name, source=str(f),
                                          n_points=_cheap_point_count(f)))
    if not plan:
        found = ", ".join(f.name for f in files[:15]) + (f" and {len(files) - 15} more"
                                                          if len(files) > 15 else "")
        raise InputError(f"no recognisable cluster: none of the point files is named after a label "
                         f"we fit (found: {found})", where=source, hint=_CONVENTION)
    return plan, skipped, names


def load_clusters(path, *, units: str = "m", labels=None, label_field: str | None = None,
                  gap: float = 0.3, min_points: int = 30, max_invalid_fraction: float = 0.01,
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
    files, source, from_folder = _collect_inputs(path)
    warnings_out: list[str] = []
    shared = shared_labels_warning(mapping)
    if shared:
        warnings_out.append(shared)

    plan, skipped, names = _plan_files(files, mapping, from_folder, source)

    clusters: list[Cluster] = []
    labelled_xyz, labelled_fields, labelled_where = [], [], []
    n_files = len(plan)
    for i, (f, kind, name) in enumerate(plan):
        report(progress, _STAGE, i / n_files)
        xyz, fields = read_points(f)
        xyz, fields = _drop_invalid(xyz, fields, str(f), max_invalid_fraction, warnings_out)
        _check_float32(xyz, str(f), units)
        xyz = _to_metres(xyz, units)
        _check_extremes(xyz, str(f))
        if kind == "cluster":
            lab = parse_cluster_name(f.stem)[0]
            clusters.append(Cluster(label=lab, name=name, points=xyz, source=str(f)))
        else:
            labelled_xyz.append(xyz)
            labelled_fields.append(fields)
            labelled_where.append(str(f))
    report(progress, _STAGE, 1.0)

    if labelled_xyz:
        if len(labelled_xyz) == 1:
            xyz, fields, where = labelled_xyz[0], labelled_fields[0], labelled_where[0]
        else:
            where = "; ".join(labelled_where)
            fname = None
            per_file = []
            for fl, w in zip(labelled_fields, labelled_where):
                n = _find_label_field(fl, label_field, w)
                if n is None:
                    raise InputError("no per-point label field (looked for "
                                     f"{', '.join(LABEL_FIELDS)}; fields: {', '.join(fl) or 'none'})",
                                     where=w, hint="name its label field with --label-field")
                per_file.append(np.asarray(fl[n]).reshape(-1))
                fname = fname or n
            xyz = np.concatenate(labelled_xyz)
            fields = {fname: np.concatenate(per_file)}
            label_field = fname
        new = _split_labelled(xyz, fields, where, mapping, label_field, gap, min_points,
                              warnings_out, skipped, progress)
        for c in new:
            if c.name in names:
                raise InputError(f"two inputs give the same cluster name {c.name!r}: "
                                 f"{names[c.name].name} and {where}", where=where,
                                 hint="rename the cluster file or leave it out")
        clusters += new

    if not clusters:
        raise InputError("no recognisable cluster: no points carry a label we fit", where=source,
                         hint=_CONVENTION)

    # enough points, plausible units, the local origin, then a volume for every cluster
    for c in clusters:
        if c.n_points < min_points:
            validate_cluster(c, min_points)
    _check_span(clusters, units, source)
    origin = _local_origin(clusters)
    if np.any(origin != 0):
        for c in clusters:
            c.points = c.points - origin
        warnings_out.append(
            f"coordinates are georeferenced: shifted to a local origin ({origin[0]:.0f}, "
            f"{origin[1]:.0f}, {origin[2]:.0f}) m; global = local + origin")
    for c in clusters:
        validate_cluster(c, min_points)

    clusters.sort(key=lambda c: (LABELS.index(c.label), _natural_key(c.name)))
    return ClusterSet(clusters=clusters, origin=origin, units=units, source=source, skipped=skipped,
                      warnings=warnings_out, name=bridge_name(path),
                      identity=content_identity(clusters, origin))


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
           "parse_label_mapping", "parse_units",
           "connected_components", "principal_horizontal_direction", "validate_cluster",
           "LABEL_ALIASES"]

"""Input checks: everything wrong with the points of a bridge, said before any fitting.

Units (the names accepted, a bridge's plausible span), entries of a cluster folder that are named
like point files but cannot be read, NaN/inf coordinates, georeferenced coordinates stored as
float32, a few corrupt points far from the rest, and clusters too small or without a volume.
Every check raises :class:`~bridgetwin_core.errors.InputError` (or
:class:`~bridgetwin_core.errors.FitError` for a cluster that cannot be fitted) naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .clusters import Cluster
from .errors import FitError, InputError
from .formats import POINT_EXTENSIONS
from .geometry.axes import principal_axes
from .geometry.points import col_max, col_mean, col_min, col_ptp
from .kinds import KINDS, example_mapping
from .units import UNITS

#: A cluster whose smallest principal extent is below this (metres) is flat: it has no volume.
MIN_THICKNESS = 0.005

#: Plausible extent of a whole bridge along its largest direction, metres.
PLAUSIBLE_SPAN = (0.5, 5000.0)


def _convention() -> str:
    spelled = [f"{k.label} ({', '.join(k.aliases)})" if k.aliases else k.label for k in KINDS.values()]
    labels = ", ".join(spelled[:-1]) + " or " + spelled[-1] if len(spelled) > 1 else spelled[0]
    return (f"name each cluster file <label>_<anything>.<ext>, label one of {labels}, e.g. pier_1.ply; "
            f"or give one labelled cloud with --labels {example_mapping()}")


#: What a user is told when the input does not follow the naming convention.
CONVENTION = _convention()


def to_metres(xyz: np.ndarray, units: str) -> np.ndarray:
    """``xyz`` (N, 3) in ``units`` (a canonical name, see :func:`parse_units`) in metres; the
    array itself when it already is."""
    f = UNITS[units]
    return xyz if f == 1.0 else xyz * f


def check_entries(entries: list[Path]) -> None:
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


def drop_invalid(xyz: np.ndarray, fields: dict, where: str, max_invalid_fraction: float,
                 warnings_out: list[str]) -> tuple[np.ndarray, dict]:
    """``(xyz, fields)`` without the points whose coordinates are NaN or infinite (said in
    ``warnings_out``); more than ``max_invalid_fraction`` of them is an error naming the file."""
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


#: float32 coordinates whose step at their largest magnitude exceeds this (metres) cannot hold
#: the bridge: at 1e7 (a UTM northing) float32 steps are 1 m.
FLOAT32_MAX_STEP = 0.01


def check_float32(xyz: np.ndarray, where: str, units: str) -> None:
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


def check_extremes(xyz: np.ndarray, where: str) -> None:
    """A few corrupt points far from the rest of a file (6e38 m away, say) are named with the
    file, not blamed on the units of the whole bridge.  Far: beyond the plausible span of a
    bridge and ten times the distance (from the median, along any axis) within which 90 % of the
    file's points lie."""
    if len(xyz) < 10:
        return
    with np.errstate(over="ignore", invalid="ignore"):   # points near +-1.7e308 are what we seek
        if float(col_ptp(xyz).max()) <= PLAUSIBLE_SPAN[1]:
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


def check_span(clusters: list[Cluster], units: str, source: str) -> None:
    lo = np.min([col_min(c.points) for c in clusters], axis=0)
    hi = np.max([col_max(c.points) for c in clusters], axis=0)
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
        big = [c for c in clusters if float(col_ptp(c.points).max()) > PLAUSIBLE_SPAN[1]]
    return "; ".join(dict.fromkeys(c.where for c in big)) if 0 < len(big) <= 3 else None


def _principal_extents(points: np.ndarray) -> np.ndarray:
    step = max(1, len(points) // 200_000)
    p = points[::step]
    c = p - col_mean(p)
    proj = c @ principal_axes(c).axes.T
    return col_ptp(proj)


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

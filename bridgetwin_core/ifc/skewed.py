"""A skewed deck loft as sections square to its alignment plus two end wedges.

IfcSectionedSolidHorizontal places every cross-section square to its directrix; a skewed deck's
fitted sections lie in its skewed cut planes (``Loft.tan_skew``).  So the loft is re-cut:

* In alignment coordinates (d distance along, w offset left, y height above the alignment) point i
  of the loft's sections runs along a polyline (one vertex per section) whose d increases, so a
  plane square to the alignment at d = D crosses it once: the square section at D is point i of
  every polyline there, the loft's M points in the same order (:func:`square_sections`).
* Between two square sections a consumer interpolates each point linearly in (w, y) along d; the
  loft's polylines are straight in those coordinates except where they pass a fitted (key) section.
  So the square sections stand at those passes, as few as keep every polyline within
  :data:`SQUARE_TOLERANCE` (a Douglas-Peucker simplification over all polylines at once).
* The two ends between the skewed end section and the first / last square section are closed
  triangle meshes (:func:`wedge_mesh`): the loft's own triangles where both polylines of a side
  strip are whole, a fan where one of them is already cut, and the two sections as caps.

Nothing of the fitted model changes: the square sections and the wedges lie on the loft's surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

# section_points is how fit.alignment places a section point along the alignment (the loft's rings
# are made with it): the square sections and wedges use the same one, not a second copy
from ..fit.alignment import CLEARANCE, min_clearance, section_points
from ..geometry import mesh_volume, triangulate_ring
from ..model import Alignment, Loft

__all__ = ["SquareDeck", "square_deck", "square_sections", "loft_coordinates", "wedge_mesh",
           "SQUARE_TOLERANCE"]

#: Largest distance (m) between a loft polyline and its linear interpolation between square sections.
SQUARE_TOLERANCE = 0.0005
#: Distance (m) of the first / last square section inside the deck from the end section's nearest
#: point along the alignment: no wedge face degenerates to a point.
WEDGE_MARGIN = 0.05


@dataclass
class SquareDeck:
    """A skewed deck loft as square sections (``stations`` (n,), ``sections`` (n, M, 2): offset
    left, height above the alignment) and the two end wedges ((V, F) closed, outward meshes in the
    bridge frame)."""

    stations: np.ndarray
    sections: np.ndarray
    wedges: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def loft_coordinates(loft: Loft) -> np.ndarray:
    """(K, M, 3) alignment coordinates (d, w, y) of the loft's points: section x runs along the skewed
    cut line, so point (x, y) of the section at station s sits at w = x cos, d = s + w tan (the
    skew)."""
    t = float(loft.tan_skew)
    w = loft.sections[..., 0] / np.sqrt(1.0 + t * t)
    d = np.asarray(loft.stations, dtype=np.float64)[:, None] + w * t
    return np.stack([d, w, loft.sections[..., 1]], axis=-1)


def _at(dwy: np.ndarray, stations: np.ndarray) -> np.ndarray:
    """(n, M, 2): (w, y) of every polyline i of ``dwy`` (K, M, 3) at distances ``stations`` (n,)."""
    out = np.empty((len(stations), dwy.shape[1], 2))
    for i in range(dwy.shape[1]):
        for c in (0, 1):
            out[:, i, c] = np.interp(stations, dwy[:, i, 0], dwy[:, i, c + 1])
    return out


def _simplified(candidates: np.ndarray, values: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the fewest ``candidates`` (C,) (both ends kept) between which every polyline's
    ``values`` (C, M, 2) are linear within ``tol`` (Douglas-Peucker on all polylines at once)."""
    keep = {0, len(candidates) - 1}
    stack = [(0, len(candidates) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        f = (candidates[a + 1:b] - candidates[a]) / (candidates[b] - candidates[a])
        approx = values[a] + f[:, None, None] * (values[b] - values[a])
        err = np.linalg.norm(values[a + 1:b] - approx, axis=2).max(axis=1)
        k = int(np.argmax(err))
        if err[k] > tol:
            m = a + 1 + k
            keep.add(m)
            stack += [(a, m), (m, b)]
    return np.array(sorted(keep))


def square_sections(loft: Loft, tol: float = SQUARE_TOLERANCE) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) square to the alignment inside the deck, or None when a
    polyline runs backwards (a plane would cut it twice) or the deck has no interior."""
    dwy = loft_coordinates(loft)
    d = dwy[..., 0]
    if not np.all(np.diff(d, axis=0) > 0):
        return None
    lo, hi = float(d[0].max()) + WEDGE_MARGIN, float(d[-1].min()) - WEDGE_MARGIN
    if hi - lo < 2 * WEDGE_MARGIN:
        return None
    # the polylines bend only where they pass a fitted section: there are the candidate sections
    passes = d[loft.key_indices].ravel()
    candidates = np.unique(np.concatenate([[lo, hi], passes[(passes > lo) & (passes < hi)]]))
    values = _at(dwy, candidates)
    keep = _simplified(candidates, values, tol)
    return candidates[keep], values[keep]


def _clean(sections: np.ndarray) -> bool:
    """Whether every section is a simple polygon that keeps the fitted sections' clearance, also
    between consecutive points (rule GEM111)."""
    gaps = np.linalg.norm(np.roll(sections, -1, axis=1) - sections, axis=2)
    return bool(gaps.min() > CLEARANCE) and all(
        shapely.is_valid(shapely.Polygon(s)) and min_clearance(s) >= CLEARANCE for s in sections)


def _world(al: Alignment, d: float, section: np.ndarray) -> np.ndarray:
    """Bridge-frame points of ``section`` (M, 2: offset left, height) square to ``al`` at ``d``."""
    return section_points(al, np.full(len(section), d), section[:, 0], section[:, 1], 0.0)


def _strip(a: list[int], b: list[int], ka: list[float], kb: list[float]) -> list[tuple[int, int, int]]:
    """Triangles of the side strip between vertex chains ``a`` and ``b`` (vertex ids) whose vertices
    sit at ring positions ``ka``, ``kb`` (the cut point last, at infinity): where both chains have a
    vertex on the same ring the loft's own two triangles, else a fan to the chain that is ahead."""
    tris, i, j = [], 0, 0
    while i < len(a) - 1 or j < len(b) - 1:
        na = ka[i + 1] if i < len(a) - 1 else np.inf
        nb = kb[j + 1] if j < len(b) - 1 else np.inf
        if na == nb:                    # the loft's quad split (geometry.mesh._side_quads)
            tris += [(a[i], b[j], b[j + 1]), (a[i], b[j + 1], a[i + 1])]
            i, j = i + 1, j + 1
        elif na < nb:
            tris.append((a[i], b[j], a[i + 1]))
            i += 1
        else:
            tris.append((a[i], b[j], b[j + 1]))
            j += 1
    return tris


def wedge_mesh(rings: np.ndarray, d: np.ndarray, end: np.ndarray, cut: np.ndarray,
               cut_world: np.ndarray, at: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed, outward mesh of the loft ``rings`` (K, M, 3; their distances along ``d`` (K, M),
    increasing) from its first ring (plane section ``end`` (M, 2)) up to the square cut at distance
    ``at`` (its section ``cut`` (M, 2), in the bridge frame ``cut_world`` (M, 3))."""
    k, m, _ = rings.shape
    verts, chains, pos = [], [], []
    for i in range(m):
        inside = [r for r in range(k) if r == 0 or d[r, i] < at - 1e-9]
        ids = list(range(len(verts), len(verts) + len(inside) + 1))
        verts += [rings[r, i] for r in inside] + [cut_world[i]]
        chains.append(ids)
        pos.append([float(r) for r in inside] + [np.inf])
    faces = []
    for i in range(m):
        j = (i + 1) % m
        faces += _strip(chains[i], chains[j], pos[i], pos[j])
    first = np.array([c[0] for c in chains])
    last = np.array([c[-1] for c in chains])
    faces += [tuple(first[t]) for t in triangulate_ring(end)[:, ::-1]]
    faces += [tuple(last[t]) for t in triangulate_ring(cut)]
    v, f = np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    if mesh_volume(v, f) < 0:
        f = f[:, ::-1]
    return v, np.ascontiguousarray(f)


def square_deck(loft: Loft, al: Alignment) -> SquareDeck | None:
    """``loft`` (a skewed deck along ``al``) as square sections and end wedges, or None when its
    square sections cannot keep the fitted sections' clearance (it is then written tessellated)."""
    cut = square_sections(loft)
    if cut is None or not _clean(cut[1]):
        return None
    stations, sections = cut
    d = loft_coordinates(loft)[..., 0]
    # the end wedge is the start wedge of the loft run backwards (distances negated)
    start = wedge_mesh(loft.rings, d, loft.sections[0], sections[0],
                       _world(al, stations[0], sections[0]), stations[0])
    end = wedge_mesh(loft.rings[::-1], -d[::-1], loft.sections[-1], sections[-1],
                     _world(al, stations[-1], sections[-1]), -stations[-1])
    return SquareDeck(stations=stations, sections=sections, wedges=(start, end))

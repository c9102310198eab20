"""A skewed deck loft as sections square to its alignment: one solid, or square sections plus two
end wedges.

IfcSectionedSolidHorizontal places every cross-section square to its directrix; a skewed deck's
fitted sections lie in its skewed cut planes (``Loft.tan_skew``).  So the loft is re-cut.  First
choice (:func:`whole_sections`, on ``fit.alignment.skewed_cut``): square sections through the whole
deck, from acute corner to acute corner; where a square plane cuts an end face, the points the deck
does not reach yet lie on that face, so the one solid sweeps the skewed ends as its own faces (no
item meets another inside the deck).  Clipping square sections instead is not in the standard for
this file: IfcBooleanClippingResult's FirstOperandType admits only swept area/disc solids and other
clippings, and the Alignment-based View excludes IfcBooleanResult, IfcHalfSpaceSolid and IfcPlane
(IFC431).  When an end's sections cannot all be clean outlines, the second choice:

* In alignment coordinates (d distance along, w offset left, y height above the alignment) point i
  of the loft's sections runs along a polyline (one vertex per section) whose d increases, so a
  plane square to the alignment at d = D crosses it once: the square section at D is point i of
  every polyline there, the loft's M points in the same order (:func:`square_sections`, on
  ``fit.alignment.square_cut``: the deck fitter drops the points at which this cut would not be a
  clean outline, so the cut it writes is the one it checked).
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

# section_points is how fit.alignment places a section point along the alignment (the loft's rings
# are made with it), and square_cut how it checks a skewed deck's cut when it fits the loft (the
# points at which that cut would fold are dropped there): the square sections and wedges use the
# same ones, not second copies
from ..fit.alignment import (SQUARE_TOLERANCE, section_points, skew_coordinates, skewed_cut, square_cut,
                             square_flaw)
from ..geometry import mesh_volume, triangulate_ring
from ..model import Alignment, Loft

__all__ = ["SquareDeck", "square_deck", "square_sections", "whole_sections", "loft_coordinates", "wedge_mesh",
           "SQUARE_TOLERANCE"]


@dataclass
class SquareDeck:
    """A skewed deck loft as square sections (``stations`` (n,), ``sections`` (n, M, 2): offset
    left, height above the alignment) and the two end wedges ((V, F) closed, outward meshes in the
    bridge frame)."""

    stations: np.ndarray
    sections: np.ndarray
    wedges: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def loft_coordinates(loft: Loft) -> np.ndarray:
    """(K, M, 3) alignment coordinates (d, w, y) of the loft's points (:func:`skew_coordinates`)."""
    return skew_coordinates(loft.stations, loft.sections, loft.tan_skew)


def square_sections(loft: Loft, tol: float = SQUARE_TOLERANCE) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) square to the alignment inside the deck
    (:func:`square_cut`), or None."""
    return square_cut(loft.stations, loft.sections, loft.tan_skew, loft.key_indices, tol)


def whole_sections(loft: Loft, al: Alignment, tol: float = SQUARE_TOLERANCE
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) of the whole skewed deck ``loft`` along ``al`` as one
    IfcSectionedSolidHorizontal, its skewed ends swept as its own faces (:func:`skewed_cut`), or
    None when a section would not be a clean outline or a station lies off the alignment's curve
    (the directrix must carry every section)."""
    cut = skewed_cut(loft.stations, loft.sections, loft.tan_skew, loft.key_indices, tol)
    if cut is None or square_flaw(cut[1]) is not None:
        return None
    if cut[0][0] < 0.0 or cut[0][-1] > al.length:
        return None
    return cut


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
    if cut is None or square_flaw(cut[1]) is not None:
        return None
    stations, sections = cut
    d = loft_coordinates(loft)[..., 0]
    # the end wedge is the start wedge of the loft run backwards (distances negated)
    start = wedge_mesh(loft.rings, d, loft.sections[0], sections[0],
                       _world(al, stations[0], sections[0]), stations[0])
    end = wedge_mesh(loft.rings[::-1], -d[::-1], loft.sections[-1], sections[-1],
                     _world(al, stations[-1], sections[-1]), -stations[-1])
    return SquareDeck(stations=stations, sections=sections, wedges=(start, end))

"""Closed triangle meshes from arrays: polygon caps, prisms, lofts, volumes, concatenation.

A mesh is ``(V (n, 3) float64, F (m, 3) int64)``, faces counter-clockwise seen from outside.  The
fitted model's solids are turned into these by :mod:`bridgetwin_core.mesh`; this module knows
nothing of the model.
"""

from __future__ import annotations

import numpy as np
import shapely

from ..errors import InputError


def triangulate_ring(ring: np.ndarray) -> np.ndarray:
    """(T, 3) int64 indices into ``ring`` (M, 2), counter-clockwise, of triangles covering the
    polygon (a constrained Delaunay triangulation: non-convex rings are fine, no points added).
    InputError for a ring that crosses itself or has duplicate vertices."""
    m = len(ring)
    if m == 3:
        return np.array([[0, 1, 2]], dtype=np.int64)
    poly = shapely.Polygon(ring)
    if not poly.is_valid:
        raise InputError(f"polygon profile is not a simple polygon ({shapely.is_valid_reason(poly)})",
                         hint="the outline crosses itself; simplify or refit it")
    tri = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    coords = shapely.get_coordinates(tri).reshape(len(tri), 4, 2)[:, :3, :]     # (T, 3, 2)
    # map triangle corners back to ring indices (the triangulation adds no Steiner points)
    order = np.lexsort((ring[:, 1], ring[:, 0]))
    sorted_ring = ring[order]
    flat = coords.reshape(-1, 2)
    key_r = sorted_ring[:, 0] + 0j + 1j * sorted_ring[:, 1]
    key_f = flat[:, 0] + 1j * flat[:, 1]
    # searchsorted on lexicographic (x, y): numpy sorts complex numbers lexicographically
    pos = np.searchsorted(key_r, key_f)
    pos = np.clip(pos, 0, m - 1)
    if not np.array_equal(sorted_ring[pos], flat):
        raise InputError("polygon profile could not be triangulated (duplicate or degenerate vertices)",
                         hint="simplify the outline")
    idx = order[pos].reshape(-1, 3).astype(np.int64)
    a, b, c = ring[idx[:, 0]], ring[idx[:, 1]], ring[idx[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    idx[cross < 0] = idx[cross < 0][:, [0, 2, 1]]
    return idx[cross != 0]


def _side_quads(m: int) -> np.ndarray:
    """(2m, 3) triangles joining ring ``0..m-1`` to the next ring ``m..2m-1``."""
    i = np.arange(m, dtype=np.int64)
    j = (i + 1) % m
    return np.concatenate([np.column_stack([i, j, j + m]), np.column_stack([i, j + m, i + m])])


def prism_mesh(base: np.ndarray, sweep: np.ndarray, cap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed mesh of the ring ``base`` (M, 3) swept by ``sweep`` (3,) (which may be oblique):
    vertices ``0..M-1`` are ``base``, ``M..2M-1`` the moved ring; ``cap`` (T, 3) triangulates the
    ring (:func:`triangulate_ring`).  Outward when the ring turns counter-clockwise seen from
    ``+sweep``'s side of the base plane; the caller reverses the faces otherwise."""
    m = len(base)
    verts = np.concatenate([base, base + sweep])
    faces = np.concatenate([cap[:, ::-1], cap + m, _side_quads(m)])
    return verts, faces


def loft_mesh(rings: np.ndarray, first: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed, outward mesh through ``rings`` (K, M, 3) of corresponding points: quads between
    consecutive rings (two triangles each) and the end rings capped with the triangulations of
    their plane sections ``first`` and ``last`` (M, 2)."""
    k, m, _ = rings.shape
    verts = rings.reshape(-1, 3)
    sides = (_side_quads(m)[None, :, :] + (np.arange(k - 1, dtype=np.int64) * m)[:, None, None]).reshape(-1, 3)
    faces = np.concatenate([triangulate_ring(first)[:, ::-1], triangulate_ring(last) + (k - 1) * m, sides])
    if mesh_volume(verts, faces) < 0:        # rings stacked against their sections' normal
        faces = faces[:, ::-1]
    return verts, np.ascontiguousarray(faces)


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume (units cubed) of a closed triangle mesh (positive when the faces point out)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if len(f) == 0:
        return 0.0
    c = v.mean(axis=0)                 # shift for precision
    a, b, d = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def concat_meshes(parts: list[tuple[np.ndarray, np.ndarray]]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, index (m,) of the part of each face) of the (V, F) ``parts`` as one mesh."""
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    verts = np.concatenate([v for v, _ in parts])
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets)])
    solid = np.repeat(np.arange(len(parts), dtype=np.int64), [len(f) for _, f in parts])
    return verts, faces, solid

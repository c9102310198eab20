"""Exact closed triangle meshes for the synthetic bridges.

Every component is built as a *tube*: ``K`` rings of ``M`` vertices each (the same polygon swept,
lofted or extruded), closed at both ends by the triangulated polygon.  Sides and caps share vertices,
so the result is watertight by construction (every edge in exactly two faces) and consistently
oriented; :class:`Mesh` flips it outward when its signed volume is negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import concat_meshes
from ..geometry.polygon import polygon_area
from ..geometry.sampling import triangle_areas

#: Chord tolerance of curved outlines and swept alignments (metres): meshes are exact to this.
MESH_TOLERANCE = 0.0005


@dataclass
class Mesh:
    """A closed triangle mesh: ``vertices`` (N, 3) float64 metres, ``faces`` (M, 3) int64, outward."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        if self.signed_volume < 0:
            self.faces = np.ascontiguousarray(self.faces[:, ::-1])

    @property
    def triangles(self) -> np.ndarray:
        """(M, 3, 3) corner coordinates of every face."""
        return self.vertices[self.faces]

    @property
    def signed_volume(self) -> float:
        t = self.triangles
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    @property
    def volume(self) -> float:
        return abs(self.signed_volume)

    def face_normals(self) -> np.ndarray:
        """Unit outward normals (M, 3)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def face_areas(self) -> np.ndarray:
        return triangle_areas(self.vertices, self.faces)

    @property
    def area(self) -> float:
        return float(self.face_areas().sum())

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def is_closed(self) -> bool:
        """Watertight and consistently oriented: every directed edge once, its reverse once."""
        f = self.faces
        d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        n = len(self.vertices)
        key = d[:, 0] * n + d[:, 1]
        rev = d[:, 1] * n + d[:, 0]
        if len(np.unique(key)) != len(key):
            return False
        return bool(np.isin(rev, key).all())

    def translated(self, offset) -> "Mesh":
        return Mesh(self.vertices + np.asarray(offset, dtype=np.float64).reshape(1, 3), self.faces.copy())

    def sample(self, spacing: float, rng: np.random.Generator | None = None) -> np.ndarray:
        """Random surface points, area-weighted, about one per ``spacing``**2 of surface."""
        rng = rng if rng is not None else np.random.default_rng(0)
        areas = self.face_areas()
        counts = np.floor(areas / spacing ** 2 + rng.random(len(areas))).astype(np.int64)
        return sample_triangles(self.triangles, counts, rng)


def sample_triangles(tris: np.ndarray, counts: np.ndarray, rng: np.random.Generator,
                     return_index: bool = False, stratified: bool = False):
    """``counts[i]`` uniform random points on triangle ``tris[i]`` ((T, 3, 3)); vectorised.

    ``stratified`` spreads each triangle's points evenly (a jittered rank-1 lattice warped onto the
    triangle) instead of independently, which leaves far fewer uncovered gaps for the same count.
    """
    counts = np.asarray(counts, dtype=np.int64)
    idx = np.repeat(np.arange(len(tris)), counts)
    if stratified:
        start = np.cumsum(counts) - counts
        k = np.arange(len(idx)) - start[idx]
        n = counts[idx]
        u1 = (k + rng.random(len(idx))) / n
        u2 = np.mod(k * 0.6180339887498949 + rng.random(len(tris))[idx], 1.0)
    else:
        u1 = rng.random(len(idx))
        u2 = rng.random(len(idx))
    r1 = np.sqrt(u1)
    t = tris[idx]
    pts = (t[:, 0] * (1.0 - r1)[:, None] + t[:, 1] * (r1 * (1.0 - u2))[:, None]
           + t[:, 2] * (r1 * u2)[:, None])
    return (pts, idx) if return_index else pts


def merge_meshes(meshes: list[Mesh]) -> Mesh:
    verts, faces, _ = concat_meshes([(m.vertices, m.faces) for m in meshes])
    return Mesh(verts, faces)


# --------------------------------------------------------------------------- polygons

def segments_for_arc(radius: float, angle: float = 2 * np.pi, tol: float = MESH_TOLERANCE) -> int:
    """Number of chords so that an arc of ``radius`` over ``angle`` deviates less than ``tol``."""
    half = np.arccos(max(-1.0, 1.0 - tol / max(radius, tol)))
    return max(2, int(np.ceil(angle / (2.0 * half))))


def circle_polygon(radius: float, rx: float | None = None, tol: float = MESH_TOLERANCE) -> np.ndarray:
    """CCW polygon of a circle (or an ellipse with x semi-axis ``rx``) exact to ``tol``."""
    n = max(16, segments_for_arc(max(radius, rx or radius), tol=tol))
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([(rx or radius) * np.cos(a), radius * np.sin(a)])


def rectangle_polygon(wx: float, wy: float) -> np.ndarray:
    hx, hy = wx / 2, wy / 2
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]], dtype=np.float64)


def octagon_polygon(wx: float, wy: float, chamfer: float) -> np.ndarray:
    """A ``wx`` x ``wy`` rectangle with its four corners cut at 45 degrees by ``chamfer``."""
    hx, hy, c = wx / 2, wy / 2, chamfer
    return np.array([[-hx + c, -hy], [hx - c, -hy], [hx, -hy + c], [hx, hy - c],
                     [hx - c, hy], [-hx + c, hy], [-hx, hy - c], [-hx, -hy + c]], dtype=np.float64)


def stadium_polygon(length: float, width: float, tol: float = MESH_TOLERANCE) -> np.ndarray:
    """Rounded-end (stadium) outline: ``length`` overall along x, semicircular ends of diameter ``width``."""
    r = width / 2
    n = max(8, segments_for_arc(r, np.pi, tol))
    a = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    right = np.column_stack([length / 2 - r + r * np.cos(a), r * np.sin(a)])
    left = np.column_stack([-(length / 2 - r) - r * np.cos(a), -r * np.sin(a)])
    return np.concatenate([right, left])


def triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple 2D polygon; triangles follow the ring's index order.

    Returns (M-2, 3) indices.  Convex rings are fanned; collinear vertices are allowed.
    """
    poly = np.asarray(poly, dtype=np.float64)
    n = len(poly)
    sign = 1.0 if polygon_area(poly) > 0 else -1.0
    p = poly * np.array([1.0, sign])           # work on a CCW copy; index order is unchanged
    if n == 3:
        return np.array([[0, 1, 2]])
    cross = _turns(p)
    if (cross > -1e-12).all():
        return np.array([[0, i, i + 1] for i in range(1, n - 1)], dtype=np.int64)
    idx = list(range(n))
    out = []
    scale = max(np.ptp(p[:, 0]), np.ptp(p[:, 1])) ** 2
    while len(idx) > 3:
        m = len(idx)
        q = p[idx]
        prev, nxt = np.roll(q, 1, axis=0), np.roll(q, -1, axis=0)
        turn = (q[:, 0] - prev[:, 0]) * (nxt[:, 1] - q[:, 1]) - (q[:, 1] - prev[:, 1]) * (nxt[:, 0] - q[:, 0])
        best = None
        for k in np.argsort(-turn):
            if turn[k] <= 1e-12 * scale:
                break
            a, b, c = prev[k], q[k], nxt[k]
            others = np.delete(q, [(k - 1) % m, k, (k + 1) % m], axis=0)
            if not _any_inside(others, a, b, c):
                best = k
                break
        if best is None:            # degenerate: clip the most convex vertex anyway
            best = int(np.argmax(turn))
        out.append([idx[(best - 1) % m], idx[best], idx[(best + 1) % m]])
        idx.pop(best)
    out.append(idx)
    return np.asarray(out, dtype=np.int64)


def _turns(p: np.ndarray) -> np.ndarray:
    prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
    return (p[:, 0] - prev[:, 0]) * (nxt[:, 1] - p[:, 1]) - (p[:, 1] - prev[:, 1]) * (nxt[:, 0] - p[:, 0])


def _any_inside(pts: np.ndarray, a, b, c, eps: float = 1e-12) -> bool:
    if len(pts) == 0:
        return False

    def side(p0, p1):
        return (p1[0] - p0[0]) * (pts[:, 1] - p0[1]) - (p1[1] - p0[1]) * (pts[:, 0] - p0[0])
    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    inside = (s1 > eps) & (s2 > eps) & (s3 > eps)
    # points that coincide with the ear's corners do not block it
    same = (np.abs(pts - a).sum(1) < 1e-12) | (np.abs(pts - b).sum(1) < 1e-12) | (np.abs(pts - c).sum(1) < 1e-12)
    on_edge = ((np.abs(s1) <= eps) | (np.abs(s2) <= eps) | (np.abs(s3) <= eps)) & (s1 >= -eps) & (s2 >= -eps) & (s3 >= -eps)
    return bool((inside | (on_edge & ~same)).any())


# --------------------------------------------------------------------------- tubes

def tube(rings: np.ndarray, cap_polygon: np.ndarray) -> Mesh:
    """Closed mesh from ``rings`` (K, M, 3) whose vertex order follows ``cap_polygon`` (M, 2).

    Consecutive rings are joined by quads; the first and last rings are closed with the
    triangulated ``cap_polygon`` (any 2D view of the ring with the same vertex order).
    """
    rings = np.asarray(rings, dtype=np.float64)
    k, m, _ = rings.shape
    caps = triangulate_polygon(cap_polygon)
    i = np.arange(k - 1)[:, None] * m
    j = np.arange(m)[None, :]
    a = (i + j).ravel()
    b = (i + (j + 1) % m).ravel()
    c = a + m
    d = b + m
    side = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    start = caps[:, ::-1]
    end = caps + (k - 1) * m
    return Mesh(rings.reshape(-1, 3), np.concatenate([side, start, end]))


def prism(polygon: np.ndarray, origin, x_axis, y_axis, sweep) -> Mesh:
    """A 2D ``polygon`` placed at ``origin`` with axes (``x_axis``, ``y_axis``), swept by ``sweep``."""
    o = np.asarray(origin, dtype=np.float64)
    ring = o + polygon[:, :1] * np.asarray(x_axis) + polygon[:, 1:2] * np.asarray(y_axis)
    return tube(np.stack([ring, ring + np.asarray(sweep, dtype=np.float64)]), polygon)


def subdivide_triangles(tris: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles (T, 3, 3) along their longest edge until every edge is <= ``max_edge``.

    Returns the new triangles and, for each, the index of the triangle it came from.  The result is
    a triangle soup (T-junctions allowed): it is for sampling, not for output.
    """
    todo = np.asarray(tris, dtype=np.float64)
    src = np.arange(len(todo))
    done, done_src = [], []
    while len(todo):
        e = np.stack([np.linalg.norm(todo[:, 1] - todo[:, 2], axis=1),
                      np.linalg.norm(todo[:, 2] - todo[:, 0], axis=1),
                      np.linalg.norm(todo[:, 0] - todo[:, 1], axis=1)], axis=1)
        longest = e.argmax(axis=1)
        ok = e.max(axis=1) <= max_edge
        done.append(todo[ok])
        done_src.append(src[ok])
        todo, src, longest = todo[~ok], src[~ok], longest[~ok]
        if not len(todo):
            break
        order = (longest[:, None] + np.arange(3)[None, :]) % 3      # longest edge opposite vertex 0
        t = np.take_along_axis(todo, order[:, :, None], axis=1)
        mid = 0.5 * (t[:, 1] + t[:, 2])
        t1 = np.stack([t[:, 0], t[:, 1], mid], axis=1)
        t2 = np.stack([t[:, 0], mid, t[:, 2]], axis=1)
        todo = np.concatenate([t1, t2])
        src = np.concatenate([src, src])
    return np.concatenate(done), np.concatenate(done_src)

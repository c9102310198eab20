"""Triangle meshes of a fitted :class:`~bridgetwin_core.model.BridgeModel` (no IFC, no Blender).

Every :class:`~bridgetwin_core.model.Extrusion` becomes a closed, outward-oriented triangle mesh of
exactly the solid the IFC writer encodes (an IfcExtrudedAreaSolid): the profile ring at the placement
origin, the same ring moved by ``Extrusion.sweep`` (which may be oblique), the side quads between them
and the two caps (the profile triangulated with a constrained Delaunay triangulation, so non-convex
hull polygons are fine).  Circles are approximated by ``circle_segments`` vertices on the circle.

Coordinates stay in the model's local frame (``global = local + model.origin``); the exports write the
origin as a comment (OBJ) or in ``asset.extras`` (glTF) rather than adding it, so that float32
consumers keep millimetre precision.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from .errors import InputError
from .files import atomic_target
from .model import BridgeModel, Element, Extrusion, Loft, Profile

__all__ = [
    "ElementMesh", "extrusion_mesh", "element_mesh", "model_meshes", "profile_ring",
    "mesh_volume", "write_obj", "write_glb", "concat_meshes", "loft_mesh",
]


@dataclass
class ElementMesh:
    """The triangle mesh of one element; ``solid_index[k]`` is the solid (slice) face ``k`` belongs to."""

    name: str
    kind: str
    ifc_class: str
    vertices: np.ndarray        # (n, 3) float64, local frame, metres
    faces: np.ndarray           # (m, 3) int64, counter-clockwise seen from outside
    solid_index: np.ndarray     # (m,) int64

    @property
    def n_solids(self) -> int:
        return int(self.solid_index.max()) + 1 if len(self.solid_index) else 0


# --------------------------------------------------------------------------------------------------
# one solid

def profile_ring(profile: Profile, *, circle_segments: int = 64) -> np.ndarray:
    """The profile outline as a counter-clockwise (M, 2) ring without repeated or duplicate vertices."""
    if profile.kind == "circle":
        if profile.radius is None or not np.isfinite(profile.radius) or profile.radius <= 0:
            raise InputError(f"circle profile {profile.name!r} has radius {profile.radius!r}",
                             hint="a circle profile needs a positive, finite radius")
        n = max(int(circle_segments), 3)
        t = np.arange(n) * (2.0 * np.pi / n)
        return np.column_stack([np.cos(t), np.sin(t)]) * float(profile.radius)
    pts = np.asarray(profile.points, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        raise InputError(f"polygon profile {profile.name!r} has non-finite coordinates",
                         hint="the fitted outline contains NaN or infinity; refit the cluster")
    # drop consecutive duplicates (including last == first)
    keep = np.any(pts != np.roll(pts, 1, axis=0), axis=1)
    pts = pts[keep]
    if len(pts) < 3:
        raise InputError(f"polygon profile {profile.name!r} has fewer than 3 distinct vertices")
    x, y = pts[:, 0], pts[:, 1]
    area2 = np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))
    if area2 < 0:
        pts = pts[::-1].copy()
    elif area2 == 0:
        raise InputError(f"polygon profile {profile.name!r} has zero area")
    return pts


def _triangulate_ring(ring: np.ndarray) -> np.ndarray:
    """(T, 3) indices into ``ring`` of counter-clockwise triangles covering the polygon."""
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


def extrusion_mesh(ext: Extrusion, *, circle_segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-oriented triangle mesh ``(V (n, 3) float64, F (m, 3) int64)`` of ``ext``.

    Vertices ``0..M-1`` are the profile ring at the placement origin, ``M..2M-1`` the same ring moved
    by ``ext.sweep``; the caps are a constrained Delaunay triangulation of the profile.
    """
    ring = profile_ring(ext.profile, circle_segments=circle_segments)
    m = len(ring)
    base = ext.to_world(np.column_stack([ring, np.zeros(m)]))
    verts = np.concatenate([base, base + ext.sweep])
    cap = _triangulate_ring(ring)
    i = np.arange(m, dtype=np.int64)
    j = (i + 1) % m
    sides = np.concatenate([np.column_stack([i, j, j + m]), np.column_stack([i, j + m, i + m])])
    faces = np.concatenate([cap[:, ::-1], cap + m, sides])
    if ext.direction[2] < 0:          # swept "downwards" in its own frame: everything turns inside out
        faces = faces[:, ::-1]
    return verts, np.ascontiguousarray(faces)


def loft_mesh(loft: Loft) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-oriented triangle mesh ``(V, F)`` of ``loft``: quads between corresponding
    points of consecutive sections (split into two triangles) and the two end sections as caps."""
    k, m, _ = loft.rings.shape
    verts = loft.rings.reshape(-1, 3)
    i = np.arange(m, dtype=np.int64)
    j = (i + 1) % m
    quads = np.concatenate([np.column_stack([i, j, j + m]), np.column_stack([i, j + m, i + m])])
    sides = (quads[None, :, :] + (np.arange(k - 1, dtype=np.int64) * m)[:, None, None]).reshape(-1, 3)
    first, last = _triangulate_ring(loft.sections[0]), _triangulate_ring(loft.sections[-1])
    faces = np.concatenate([first[:, ::-1], last + (k - 1) * m, sides])
    if mesh_volume(verts, faces) < 0:        # sections stacked against their own normal
        faces = faces[:, ::-1]
    return verts, np.ascontiguousarray(faces)


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh (positive when the faces point outwards)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if len(f) == 0:
        return 0.0
    c = v.mean(axis=0)                 # shift for precision
    a, b, d = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


# --------------------------------------------------------------------------------------------------
# elements and models

def concat_meshes(parts: list[tuple[np.ndarray, np.ndarray]]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, index of the part of each face) of the (V, F) ``parts`` as one mesh."""
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    verts = np.concatenate([v for v, _ in parts])
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets)])
    solid = np.repeat(np.arange(len(parts), dtype=np.int64), [len(f) for _, f in parts])
    return verts, faces, solid


def _element_parts(element: Element, circle_segments: int) -> list[tuple[np.ndarray, np.ndarray]]:
    if element.body is not None:             # the one gap-free solid of a sliced element
        return [loft_mesh(element.body)]
    parts = []
    for k, ext in enumerate(element.solids):
        try:
            parts.append(extrusion_mesh(ext, circle_segments=circle_segments))
        except InputError as err:
            raise InputError(err.message, where=f"element {element.name!r}, solid {k}",
                             hint=err.hint) from None
    return parts


def element_mesh(element: Element, *, circle_segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """All solids of ``element`` as one triangle mesh ``(V, F)`` (solids are not merged)."""
    v, f, _ = concat_meshes(_element_parts(element, circle_segments))
    return v, f


def model_meshes(model: BridgeModel, *, circle_segments: int = 64) -> list[ElementMesh]:
    """One :class:`ElementMesh` per element of ``model``, in model order."""
    out = []
    for el in model.elements:
        v, f, s = concat_meshes(_element_parts(el, circle_segments))
        out.append(ElementMesh(name=el.name, kind=el.kind, ifc_class=el.ifc_class,
                               vertices=v, faces=f, solid_index=s))
    return out


# --------------------------------------------------------------------------------------------------
# files

def _obj_name(name: str) -> str:
    return "_".join(str(name).split()) or "element"


def write_obj(model: BridgeModel, path, *, circle_segments: int = 64) -> Path:
    """Write every element as one OBJ object (``o``/``g`` line per element), atomically.

    Vertices are in the local frame (metres); the origin shift is written as a ``# origin`` comment.
    """
    path = Path(path)
    meshes = model_meshes(model, circle_segments=circle_segments)
    with atomic_target(path, what="OBJ file") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(f"# bridgetwin OBJ: {model.name}\n")
            fh.write("# local frame, metres; global = local + origin\n")
            fh.write("# origin {:.6f} {:.6f} {:.6f}\n".format(*model.origin))
            offset = 1
            for m in meshes:
                name = _obj_name(m.name)
                fh.write(f"o {name}\ng {name}\n")
                if len(m.vertices):
                    np.savetxt(fh, m.vertices, fmt="v %.6f %.6f %.6f")
                if len(m.faces):
                    np.savetxt(fh, m.faces + offset, fmt="f %d %d %d")
                offset += len(m.vertices)
    return path


def _pad4(data: bytes, fill: bytes) -> bytes:
    return data + fill * ((-len(data)) % 4)


def write_glb(model: BridgeModel, path, *, circle_segments: int = 64) -> Path:
    """Write a binary glTF 2.0 file: one node + mesh per element, atomically.

    glTF is Y-up, so local (x, y, z) is written as (x, z, -y); importers (Blender) turn it back.  No
    normals are written: glTF viewers then shade flat, which is right for these prisms.  The origin
    shift and each element's kind/IFC class are in ``extras``.
    """
    path = Path(path)
    meshes = model_meshes(model, circle_segments=circle_segments)
    blobs: list[bytes] = []
    buffer_views, accessors, gl_meshes, nodes = [], [], [], []
    offset = 0
    for m in meshes:
        if not len(m.faces):
            continue
        pos = np.ascontiguousarray(m.vertices[:, [0, 2, 1]] * [1.0, 1.0, -1.0], dtype="<f4")
        idx = np.ascontiguousarray(m.faces.reshape(-1), dtype="<u4")
        for arr, target in ((pos, 34962), (idx, 34963)):
            raw = arr.tobytes()
            buffer_views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(raw),
                                 "target": target})
            blobs.append(_pad4(raw, b"\0"))
            offset += len(blobs[-1])
        accessors.append({"bufferView": len(buffer_views) - 2, "componentType": 5126,
                          "count": int(len(pos)), "type": "VEC3",
                          "min": pos.min(axis=0).astype(float).tolist(),
                          "max": pos.max(axis=0).astype(float).tolist()})
        accessors.append({"bufferView": len(buffer_views) - 1, "componentType": 5125,
                          "count": int(len(idx)), "type": "SCALAR"})
        gl_meshes.append({"name": m.name, "primitives": [
            {"attributes": {"POSITION": len(accessors) - 2}, "indices": len(accessors) - 1, "mode": 4}]})
        nodes.append({"name": m.name, "mesh": len(gl_meshes) - 1,
                      "extras": {"kind": m.kind, "ifc_class": m.ifc_class,
                                 "solids": m.n_solids}})
    binary = b"".join(blobs)
    doc = {
        "asset": {"version": "2.0", "generator": "bridgetwin",
                  "extras": {"origin": [float(x) for x in model.origin],
                             "note": "local frame in metres, Y-up; global (x, y, z) = "
                                     "(X, -Z, Y) + origin"}},
        "scene": 0,
        "scenes": [{"name": model.name, "nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": gl_meshes,
        "accessors": accessors,
        "bufferViews": buffer_views,
    }
    if binary:
        doc["buffers"] = [{"byteLength": len(binary)}]
    doc = {k: v for k, v in doc.items() if not (isinstance(v, list) and not v)}   # glTF: no empty arrays
    if not nodes:
        doc["scenes"] = [{"name": model.name}]
    json_chunk = _pad4(json.dumps(doc, separators=(",", ":")).encode("utf-8"), b" ")
    chunks = struct.pack("<II", len(json_chunk), 0x4E4F534A) + json_chunk
    if binary:
        chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    header = struct.pack("<III", 0x46546C67, 2, 12 + len(chunks))
    with atomic_target(path, what="glTF file") as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header + chunks)
    return path

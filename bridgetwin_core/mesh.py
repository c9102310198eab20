"""Triangle meshes of a fitted :class:`~bridgetwin_core.model.BridgeModel`, and their OBJ / glTF
writers (no IFC, no Blender).  The array geometry (caps, prisms, lofts, volumes) is
:mod:`bridgetwin_core.geometry.mesh`; this module turns the model's solids into it.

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

from .errors import InputError
from .files import atomic_target
from .geometry.mesh import concat_meshes, prism_mesh, triangulate_ring
from .geometry.mesh import loft_mesh as geometry_loft_mesh
from .geometry.polygon import polygon_area
from .model import BridgeModel, Element, Extrusion, Loft, Profile

__all__ = [
    "ElementMesh", "extrusion_mesh", "element_mesh", "model_meshes", "profile_ring",
    "write_obj", "write_glb", "loft_mesh",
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
    area = polygon_area(pts)
    if area < 0:
        pts = pts[::-1].copy()
    elif area == 0:
        raise InputError(f"polygon profile {profile.name!r} has zero area")
    return pts


def extrusion_mesh(ext: Extrusion, *, circle_segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-oriented triangle mesh ``(V (n, 3) float64, F (m, 3) int64)`` of ``ext``.

    Vertices ``0..M-1`` are the profile ring at the placement origin, ``M..2M-1`` the same ring moved
    by ``ext.sweep``; the caps are a constrained Delaunay triangulation of the profile.
    """
    ring = profile_ring(ext.profile, circle_segments=circle_segments)
    base = ext.to_world(np.column_stack([ring, np.zeros(len(ring))]))
    verts, faces = prism_mesh(base, ext.sweep, triangulate_ring(ring))
    if ext.direction[2] < 0:          # swept "downwards" in its own frame: everything turns inside out
        faces = faces[:, ::-1]
    return verts, np.ascontiguousarray(faces)


def loft_mesh(loft: Loft) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-oriented triangle mesh ``(V, F)`` of ``loft``: quads between corresponding
    points of consecutive sections (split into two triangles) and the two end sections as caps."""
    return geometry_loft_mesh(loft.rings, loft.sections[0], loft.sections[-1])


# --------------------------------------------------------------------------------------------------
# elements and models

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

"""Fitted elements as Blender mesh objects, and the slice outlines (hull profiles in 3D)."""

from __future__ import annotations

import colorsys

import bpy
import numpy as np

from . import scene as sc

MODEL_COLLECTION_SUFFIX = " model"
OUTLINE_COLLECTION = "BridgeTwin slice outlines"


def _material(label: str):
    name = f"BridgeTwin {label}"
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        mat.diffuse_color = sc.label_color(label)
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = sc.label_color(label)
    return mat


def tri_mesh(name: str, vertices: np.ndarray, faces: np.ndarray):
    """A triangle mesh from (V, 3) float and (F, 3) int arrays."""
    v = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(v))
    mesh.attributes["position"].data.foreach_set("vector", v.reshape(-1))
    mesh.loops.add(3 * len(f))
    mesh.loops.foreach_set("vertex_index", f.reshape(-1))
    mesh.polygons.add(len(f))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(f), 3, dtype=np.int32))
    mesh.update()
    mesh.validate()
    return mesh


def _child_collection(parent, name: str):
    coll = bpy.data.collections.new(name)
    parent.children.link(coll)
    return coll


def remove_collection(coll) -> None:
    """Delete a collection with its objects, their meshes/curves and its child collections."""
    for child in list(coll.children):
        remove_collection(child)
    for obj in list(coll.objects):
        data = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        if data is not None and data.users == 0:
            if isinstance(data, bpy.types.Mesh):
                bpy.data.meshes.remove(data)
            elif isinstance(data, bpy.types.Curve):
                bpy.data.curves.remove(data)
    bpy.data.collections.remove(coll)


def _tag_element_object(obj, element, e_index: int, s_index: int, psets: dict) -> None:
    """The element's identity, IFC class and properties as the object's custom properties."""
    obj[sc.P_ROLE] = "element"
    obj[sc.P_ELEMENT] = element.name
    obj[sc.P_CLUSTER] = element.cluster
    obj[sc.P_LABEL] = element.kind
    obj[sc.P_SLICE] = s_index
    obj[sc.P_INDEX] = e_index
    obj["bt_n_slices"] = len(element.solids)
    obj["ifc_class"] = element.ifc_class
    obj["ifc_predefined_type"] = element.predefined_type
    if element.object_type:
        obj["ifc_object_type"] = element.object_type
    if psets:
        obj["ifc_psets"] = psets
    if element.body is None and s_index < len(element.slice_properties) \
            and element.slice_properties[s_index]:
        obj["bt_slice_properties"] = sc.id_props(element.slice_properties[s_index])
    if element.flags:
        obj["bt_flags"] = ", ".join(element.flags)


def build_model_objects(model, scene, bridge_name: str):
    """One collection per element holding its mesh object (one per solid for an element without a
    loft).

    Each object keeps the element name, cluster, kind, IFC class / predefined type, the element's
    property sets and its slice's properties as custom properties.
    """
    from bridgetwin_core.mesh import extrusion_mesh, loft_mesh

    name = f"{bridge_name}{MODEL_COLLECTION_SUFFIX}"
    old = bpy.data.collections.get(name)
    if old is not None:
        remove_collection(old)
    root = bpy.data.collections.new(name)
    root["bt_role"] = "model"
    scene.collection.children.link(root)
    objects = []
    for e_index, element in enumerate(model.elements):
        coll = _child_collection(root, element.name)
        psets = sc.id_props(element.psets)
        # a sliced component is one gap-free solid (its loft, as in the IFC); Show Slices draws the slices
        parts = ([loft_mesh(element.body)] if element.body is not None
                 else [extrusion_mesh(ext) for ext in element.solids])
        for s_index, (V, F) in enumerate(parts):
            oname = element.name if len(parts) == 1 else f"{element.name}.{s_index:03d}"
            obj = bpy.data.objects.new(oname, tri_mesh(oname, V, F))
            _tag_element_object(obj, element, e_index, s_index, psets)
            obj.data.materials.append(_material(element.kind))
            obj.color = sc.label_color(element.kind, e_index)
            coll.objects.link(obj)
            objects.append(obj)
    return root, objects


def world_triangles(objs) -> tuple[np.ndarray, np.ndarray]:
    """All triangles of mesh objects ``objs`` in bridge coordinates, as (V, 3) float64, (F, 3)."""
    verts, faces, offset = [], [], 0
    for obj in objs:
        mesh = obj.data
        mesh.calc_loop_triangles()
        n, m = len(mesh.vertices), len(mesh.loop_triangles)
        if n == 0 or m == 0:
            continue
        v = np.empty(3 * n, dtype=np.float32)
        mesh.attributes["position"].data.foreach_get("vector", v)
        v = v.reshape(n, 3).astype(np.float64)
        mw = np.array(obj.matrix_world, dtype=np.float64)
        if not np.allclose(mw, np.eye(4)):
            v = v @ mw[:3, :3].T + mw[:3, 3]
        t = np.empty(3 * m, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", t)
        verts.append(v)
        faces.append(t.reshape(m, 3) + offset)
        offset += n
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64)


def slice_palette(n: int) -> list[tuple[float, float, float, float]]:
    """``n`` well-separated colours (golden-ratio hues)."""
    out = []
    for i in range(n):
        r, g, b = colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.75, 0.95)
        out.append((r, g, b, 1.0))
    return out


def build_slice_outlines(model, scene):
    """Closed poly curves of every solid's profile at both ends of its sweep, per-slice coloured."""
    from bridgetwin_core.mesh import profile_ring

    old = bpy.data.collections.get(OUTLINE_COLLECTION)
    if old is not None:
        remove_collection(old)
    coll = bpy.data.collections.new(OUTLINE_COLLECTION)
    scene.collection.children.link(coll)
    objects = []
    for element in model.elements:
        palette = slice_palette(len(element.solids))
        for s_index, ext in enumerate(element.solids):
            ring2 = np.asarray(profile_ring(ext.profile), dtype=np.float64).reshape(-1, 2)
            ring = ext.to_world(np.column_stack([ring2, np.zeros(len(ring2))]))
            name = f"{element.name}.{s_index:03d} outline"
            curve = bpy.data.curves.new(name, 'CURVE')
            curve.dimensions = '3D'
            for pts in (ring, ring + ext.sweep):
                spline = curve.splines.new('POLY')
                spline.points.add(len(pts) - 1)
                co = np.column_stack([pts, np.ones(len(pts))]).astype(np.float32)
                spline.points.foreach_set("co", co.reshape(-1))
                spline.use_cyclic_u = True
            obj = bpy.data.objects.new(name, curve)
            obj[sc.P_ROLE] = "slice_outline"
            obj[sc.P_ELEMENT] = element.name
            obj[sc.P_SLICE] = s_index
            obj.color = palette[s_index]
            coll.objects.link(obj)
            objects.append(obj)
    return coll, objects

"""Point clusters as Blender objects: fast vertex-only meshes drawn as points.

Positions go in through ``attributes["position"].data.foreach_set("vector", float32)`` (about
2 ms per million points); a Geometry Nodes "Mesh to Points" modifier draws them, and a material
reads the ``bt_display`` colour attribute (label colours after import, the C2C ramp after the
colour map) in Material Preview / Rendered.  In Solid mode the object colour (the label colour)
shows.  For Workbench renders :func:`splat_object` builds a tiny triangle per point, because
Workbench shows attribute colours only on faces.
"""

from __future__ import annotations

import bpy
import numpy as np

from . import scene as sc

POINTS_GROUP = "BridgeTwin Points"
POINTS_MATERIAL = "BridgeTwin Points"
POINT_RADIUS = 0.02


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32).reshape(-1)


def set_color_attribute(mesh, name: str, rgb) -> None:
    """Write an (N, 3) or (N, 4) float colour per point as a FLOAT_COLOR attribute."""
    n = len(mesh.vertices)
    rgb = np.asarray(rgb, dtype=np.float32).reshape(n, -1)
    rgba = np.ones((n, 4), dtype=np.float32)
    rgba[:, :rgb.shape[1]] = rgb[:, :4]
    _point_attribute(mesh.color_attributes, name, 'FLOAT_COLOR').data.foreach_set("color", _f32(rgba))


def _point_attribute(attributes, name: str, data_type: str):
    """The per-point attribute ``name`` of ``data_type`` in ``attributes`` (a mesh's attributes or
    color_attributes), replacing one of the same name with another type or domain."""
    attr = attributes.get(name)
    if attr is not None and (attr.data_type != data_type or attr.domain != 'POINT'):
        attributes.remove(attr)
        attr = None
    return attr if attr is not None else attributes.new(name, data_type, 'POINT')


def get_color_attribute(mesh, name: str) -> np.ndarray | None:
    attr = mesh.color_attributes.get(name)
    if attr is None:
        return None
    out = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", out)
    return out.reshape(-1, 4)


def set_float_attribute(mesh, name: str, values) -> None:
    _point_attribute(mesh.attributes, name, 'FLOAT').data.foreach_set("value", _f32(values))


def get_float_attribute(mesh, name: str) -> np.ndarray | None:
    attr = mesh.attributes.get(name)
    if attr is None:
        return None
    out = np.empty(len(attr.data), dtype=np.float32)
    attr.data.foreach_get("value", out)
    return out


def show_colors(mesh, name: str) -> None:
    """Copy colour attribute ``name`` into the displayed one and make it active."""
    rgba = get_color_attribute(mesh, name)
    if rgba is not None:
        set_color_attribute(mesh, sc.DISPLAY_ATTR, rgba)
    disp = mesh.color_attributes.get(sc.DISPLAY_ATTR)
    if disp is not None:
        mesh.color_attributes.active_color = disp
        mesh.attributes.default_color_name = sc.DISPLAY_ATTR


def points_material():
    """A material that shows the ``bt_display`` attribute as flat colour."""
    mat = bpy.data.materials.get(POINTS_MATERIAL)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(POINTS_MATERIAL)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = 'GEOMETRY'
    attr.attribute_name = sc.DISPLAY_ATTR
    emit = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    attr.location, emit.location, out.location = (-400, 0), (-150, 0), (100, 0)
    nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def points_node_group():
    """Geometry Nodes: Mesh to Points (radius input) + Set Material."""
    ng = bpy.data.node_groups.get(POINTS_GROUP)
    if ng is not None:
        return ng
    ng = bpy.data.node_groups.new(POINTS_GROUP, 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    radius = ng.interface.new_socket("Radius", in_out='INPUT', socket_type='NodeSocketFloat')
    radius.default_value = POINT_RADIUS
    radius.min_value = 0.0
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    gin = ng.nodes.new("NodeGroupInput")
    m2p = ng.nodes.new("GeometryNodeMeshToPoints")
    setm = ng.nodes.new("GeometryNodeSetMaterial")
    setm.inputs["Material"].default_value = points_material()
    gout = ng.nodes.new("NodeGroupOutput")
    gin.location, m2p.location, setm.location, gout.location = (-500, 0), (-250, 0), (0, 0), (250, 0)
    ng.links.new(gin.outputs["Geometry"], m2p.inputs["Mesh"])
    ng.links.new(gin.outputs["Radius"], m2p.inputs["Radius"])
    ng.links.new(m2p.outputs["Points"], setm.inputs["Geometry"])
    ng.links.new(setm.outputs["Geometry"], gout.inputs["Geometry"])
    return ng


def set_exact_points(mesh, points: np.ndarray) -> None:
    """Store (N, 3) float64 ``points`` bit for bit beside the mesh's float32 positions: their
    int32 halves in one INT32_2D attribute per axis (read back by scene.object_points)."""
    bits = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3).view(np.int32)  # (N, 6)
    for axis, name in enumerate(sc.EXACT_ATTRS):
        attr = _point_attribute(mesh.attributes, name, 'INT32_2D')
        attr.data.foreach_set("value", np.ascontiguousarray(bits[:, 2 * axis:2 * axis + 2]).ravel())


def points_mesh(name: str, points: np.ndarray):
    """A vertex-only mesh with ``points`` (float64, local) as float32 positions (what Blender
    draws) and their exact float64 values (what the fitters read back, see scene.object_points)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(pts))
    mesh.attributes["position"].data.foreach_set("vector", _f32(pts))
    set_exact_points(mesh, pts)
    mesh.update()
    return mesh


def cluster_object(cluster, index: int, collection):
    """One point object per cluster, coloured by label, label and name as custom properties."""
    mesh = points_mesh(f"{cluster.name} points", cluster.points)
    color = sc.label_color(cluster.label, index)
    set_color_attribute(mesh, sc.LABEL_COLOR_ATTR, np.broadcast_to(color, (len(cluster.points), 4)))
    show_colors(mesh, sc.LABEL_COLOR_ATTR)
    obj = bpy.data.objects.new(f"{cluster.name} points", mesh)
    obj[sc.P_ROLE] = "cluster"
    obj[sc.P_LABEL] = cluster.label
    obj[sc.P_NAME] = cluster.name
    obj[sc.P_SOURCE] = str(cluster.source)
    obj[sc.P_INDEX] = index
    obj.color = color
    mod = obj.modifiers.new("BridgeTwin points", 'NODES')
    mod.node_group = points_node_group()
    mesh.materials.append(points_material())
    collection.objects.link(obj)
    return obj


def splat_object(name: str, points: np.ndarray, rgba: np.ndarray, size: float,
                 right, up, collection):
    """A mesh of one small triangle per point facing the camera (``right``/``up`` unit vectors),
    the point's colour on its corners: what Workbench can render in attribute colours."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    r = np.asarray(right, dtype=np.float64) * size
    u = np.asarray(up, dtype=np.float64) * size
    corners = np.stack([pts + u, pts - 0.866 * r - 0.5 * u, pts + 0.866 * r - 0.5 * u], axis=1)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(3 * n)
    mesh.attributes["position"].data.foreach_set("vector", _f32(corners))
    mesh.loops.add(3 * n)
    mesh.loops.foreach_set("vertex_index", np.arange(3 * n, dtype=np.int32))
    mesh.polygons.add(n)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * n, 3, dtype=np.int32))
    mesh.update()
    colors = np.repeat(np.asarray(rgba, dtype=np.float32).reshape(n, -1), 3, axis=0)
    set_color_attribute(mesh, sc.DISPLAY_ATTR, colors)
    mesh.color_attributes.active_color = mesh.color_attributes[sc.DISPLAY_ATTR]
    obj = bpy.data.objects.new(name, mesh)
    obj[sc.P_ROLE] = "c2c_render"
    collection.objects.link(obj)
    return obj

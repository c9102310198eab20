"""A Workbench render of coloured points (works headless): the C2C colour map as a PNG.

Workbench shows attribute colours only on faces, so every point becomes a small triangle facing
the camera (:func:`points.splat_object`).  The framing (:class:`core.RenderView`) is computed in
the core; here it becomes a camera, a legend and the scene's render settings, all of which are
put back (and the temporary objects removed) after the render, also when it fails.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from . import colour_scale, meshes, points
from . import scene as sc

#: The scene's render settings a render changes (attribute paths below the scene).
_RENDER_STATE = ("camera", "render.engine", "render.filepath", "render.resolution_x",
                 "render.resolution_y", "render.resolution_percentage",
                 "render.image_settings.file_format", "display.shading.light",
                 "display.shading.color_type")


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _set(obj, path: str, value) -> None:
    head, _, last = path.rpartition(".")
    setattr(_get(obj, head) if head else obj, last, value)


@contextlib.contextmanager
def _scene_kept(scene):
    """A collection for the render's objects; afterwards the render settings, the objects'
    render visibility and the scene are as before."""
    saved = {path: _get(scene, path) for path in _RENDER_STATE}
    saved_hide = {o.name: o.hide_render for o in scene.objects}
    coll = bpy.data.collections.new("BridgeTwin render")
    scene.collection.children.link(coll)
    cam_data = bpy.data.cameras.new("BridgeTwin render camera")
    try:
        yield coll, cam_data
    finally:
        for path, value in saved.items():
            _set(scene, path, value)
        for o in scene.objects:
            if o.name in saved_hide:
                o.hide_render = saved_hide[o.name]
        meshes.remove_collection(coll)
        if cam_data.users == 0:
            bpy.data.cameras.remove(cam_data)


def _camera(scene, cam_data, view, coll) -> None:
    cam_data.type = 'ORTHO'
    cam_data.ortho_scale = view.scale
    cam_data.clip_start, cam_data.clip_end = 0.01, 4 * view.depth
    cam = bpy.data.objects.new("BridgeTwin render camera", cam_data)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([view.right, view.up, -view.view])
    m[:3, 3] = view.centre - view.view * view.depth
    cam.matrix_world = Matrix(m.tolist())
    coll.objects.link(cam)
    scene.camera = cam


def _legend_bar(coll, centre, right, up, x0, y0, bar_w, bar_h, vmin, vmax, n: int = 64) -> None:
    corners, rgba, _ = colour_scale.bar(x0, y0, bar_w, bar_h, vmin, vmax, n)  # the viewport's bar
    corners = corners.astype(np.float64)
    world = centre + corners[:, :1] * right + corners[:, 1:] * up
    mesh = bpy.data.meshes.new("BridgeTwin C2C legend")
    mesh.vertices.add(4 * n)
    mesh.attributes["position"].data.foreach_set("vector", world.reshape(-1, 3).astype(np.float32).ravel())
    mesh.loops.add(4 * n)
    mesh.loops.foreach_set("vertex_index", np.arange(4 * n, dtype=np.int32))
    mesh.polygons.add(n)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 4 * n, 4, dtype=np.int32))
    mesh.update()
    points.set_color_attribute(mesh, sc.DISPLAY_ATTR, rgba)
    mesh.color_attributes.active_color = mesh.color_attributes[sc.DISPLAY_ATTR]
    coll.objects.link(bpy.data.objects.new("BridgeTwin C2C legend", mesh))


def _legend(coll, view, vmin: float, vmax: float) -> None:
    """A colour bar with its range in the lower left of the picture (in front of the points)."""
    centre, right, up = view.centre - view.view * (view.depth * 0.5), view.right, view.up
    width, height = view.scale, view.scale / view.aspect
    x0, y0 = -0.46 * width, -0.44 * height
    bar_w, bar_h = 0.3 * width, 0.035 * height
    _legend_bar(coll, centre, right, up, x0, y0, bar_w, bar_h, vmin, vmax)
    rot = Matrix(np.column_stack([right, up, np.cross(right, up)]).tolist()).to_4x4()
    lo, hi = colour_scale.range_texts(vmin, vmax)
    for text, x, y in ((lo, x0, y0 - 0.05 * height), (hi, x0 + bar_w, y0 - 0.05 * height),
                       (colour_scale.TITLE, x0, y0 + bar_h + 0.015 * height)):
        curve = bpy.data.curves.new(f"BridgeTwin legend {text}", 'FONT')
        curve.body = text
        curve.size = 0.035 * height
        curve.align_x = 'RIGHT' if x > x0 else 'LEFT'
        label = bpy.data.objects.new(curve.name, curve)
        label.matrix_world = Matrix.Translation(tuple(centre + x * right + y * up)) @ rot
        coll.objects.link(label)


def _workbench(scene, path: str, resolution: tuple[int, int]) -> None:
    r = scene.render
    r.engine = 'BLENDER_WORKBENCH'
    r.resolution_x, r.resolution_y = resolution
    r.resolution_percentage = 100
    r.image_settings.file_format = 'PNG'
    r.filepath = path
    shading = scene.display.shading
    shading.light = 'FLAT'
    shading.color_type = 'VERTEX'
    if scene.world is None:
        scene.world = bpy.data.worlds.new("BridgeTwin world")
    scene.world.color = (0.05, 0.05, 0.06)


def render_points(scene, path: str, P: np.ndarray, C: np.ndarray, view, resolution, *,
                  show_model: bool, legend: tuple[float, float] | None) -> None:
    """Render (N, 3) float64 points ``P`` in their (N, 4) float32 colours ``C`` seen as ``view``
    at ``resolution`` (px), with the fitted model behind them when ``show_model`` and the colour
    bar of range ``legend`` (m) when given, to the PNG ``path``."""
    with _scene_kept(scene) as (coll, cam_data):
        for o in scene.objects:
            o.hide_render = not (show_model and o.get(sc.P_ROLE) == "element")
        points.splat_object("BridgeTwin C2C splats", P, C, view.splat, view.right, view.up, coll)
        _camera(scene, cam_data, view, coll)
        if legend is not None:
            _legend(coll, view, *legend)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        _workbench(scene, path, resolution)
        bpy.ops.render.render(write_still=True)

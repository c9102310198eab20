"""The scene tool: everything the add-on's use cases (``core.py``) do to a Blender scene.

:class:`SceneTool` wraps one scene (and the context its preferences come from).  It reads and
writes the BridgeTwin settings, the cluster and element objects, the in-memory
:class:`~.core.SceneMemory` and the model saved with the .blend; it holds no logic of its own
beyond finding and changing Blender data, so that the use cases can be tested against a fake.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from . import meshes, points, render
from . import scene as sc


class SceneTool:
    """One scene as the use cases see it."""

    def __init__(self, scene, context=None):
        self.scene = scene
        self.context = context if context is not None else bpy.context

    @classmethod
    def of(cls, context) -> "SceneTool":
        return cls(context.scene, context)

    # -- settings and parameters -----------------------------------------------------------------

    @property
    def settings(self):
        return sc.settings(self.scene)

    def init_settings(self) -> None:
        self.settings.init_from_prefs(self.context)

    def twin_parameters(self):
        """The settings' parameters of ``fit.twin`` (passed on unopened)."""
        self.init_settings()
        return self.settings.twin_parameters()

    def set_c2c_range(self, vmin: float, vmax: float) -> None:
        sc.set_c2c_range(self.settings, vmin, vmax)

    def bridge_name(self) -> str:
        src = str(self.scene.get(sc.S_SOURCE, "")).rstrip("/\\")
        if src:
            return Path(src.split(";")[0]).stem or Path(src).name or "Bridge"
        return "Bridge"

    # -- clusters ----------------------------------------------------------------------------------

    def clusters(self):
        """The scene's ClusterSet, rebuilt from its cluster objects (the remembered one when they
        did not change)."""
        return sc.clusters_from_scene(self.scene)

    def _cluster_objects(self) -> dict:
        return {str(o.get(sc.P_NAME, o.name)): o for o in sc.cluster_objects(self.scene)}

    def cluster_names(self) -> list[str]:
        return list(self._cluster_objects())

    def cluster_points(self, name: str) -> np.ndarray:
        """(N, 3) float64 local metres."""
        return sc.object_points(self._cluster_objects()[name])

    def cluster_display(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The cluster's (N, 3) float64 points and the (N, 4) float32 colours they show."""
        obj = self._cluster_objects()[name]
        p = sc.object_points(obj)
        c = points.get_color_attribute(obj.data, sc.DISPLAY_ATTR)
        if c is None:
            c = np.broadcast_to(np.array(obj.color, dtype=np.float32), (len(p), 4))
        return p, c

    def input_sources(self) -> list[str]:
        """The files and folders the scene's clusters were read from."""
        return str(self.scene.get(sc.S_SOURCE, "")).split("; ") + [
            str(o.get(sc.P_SOURCE, "")).split(" [", 1)[0] for o in self.scene.objects
            if o.get(sc.P_ROLE) == "cluster"]

    def set_input(self, cs, source: str, units: str) -> None:
        scene = self.scene
        scene[sc.S_ORIGIN] = [float(v) for v in cs.origin]
        scene[sc.S_SOURCE] = source
        scene[sc.S_UNITS] = units
        scene[sc.S_IDENTITY], scene[sc.S_NAME] = cs.identity, cs.name   # GlobalIds after reload
        self.settings.units = units

    def add_cluster_objects(self, cs) -> None:
        coll = bpy.data.collections.new(f"{self.bridge_name()} clusters")
        coll["bt_role"] = "clusters"
        self.scene.collection.children.link(coll)
        for i, cluster in enumerate(cs.clusters):
            points.cluster_object(cluster, i, coll)

    def remove_bridgetwin_objects(self) -> None:
        scene = self.scene
        for coll in list(scene.collection.children):
            if coll.get("bt_role") or coll.name == meshes.OUTLINE_COLLECTION:
                meshes.remove_collection(coll)
        for obj in list(scene.objects):                 # anything left over (moved by the user)
            if obj.get(sc.P_ROLE):
                bpy.data.objects.remove(obj, do_unlink=True)

    # -- the model: in memory and saved with the .blend --------------------------------------------

    def memory(self):
        return sc.cache(self.scene)

    def forget_memory(self) -> None:
        sc.clear_cache(self.scene)

    def stored_model(self) -> tuple[str, str] | None:
        """(the encoded model, its key) saved in the scene, or None."""
        text = self.scene.get(sc.S_MODEL)
        return (str(text), str(self.scene.get(sc.S_MODEL_KEY, ""))) if text else None

    def store_model(self, text: str, key: str) -> None:
        self.scene[sc.S_MODEL] = text
        self.scene[sc.S_MODEL_KEY] = key

    def forget_stored_model(self) -> None:
        for key in (sc.S_MODEL, sc.S_MODEL_KEY):
            if key in self.scene:
                del self.scene[key]

    # -- element objects and slices ----------------------------------------------------------------

    def has_elements(self) -> bool:
        return bool(sc.element_objects(self.scene))

    def add_model_objects(self, model) -> list:
        _, objs = meshes.build_model_objects(model, self.scene, self.bridge_name())
        return objs

    def element_triangles(self, cluster: str | None = None):
        """(V, 3) float64, (F, 3) int64 triangles of the elements fitted to ``cluster`` (None when
        it has none), or of the whole model."""
        objs = sc.element_objects(self.scene)
        if cluster is not None:
            objs = [o for o in objs if str(o.get(sc.P_CLUSTER, "")) == cluster]
            if not objs:
                return None
        return meshes.world_triangles(objs)

    def remove_slice_outlines(self) -> None:
        old = bpy.data.collections.get(meshes.OUTLINE_COLLECTION)
        if old is not None:
            meshes.remove_collection(old)

    def add_slice_outlines(self, model) -> list:
        return meshes.build_slice_outlines(model, self.scene)[1]

    def colour_elements_by_label(self) -> None:
        for obj in sc.element_objects(self.scene):
            obj.color = sc.label_color(str(obj.get(sc.P_LABEL, "")), int(obj.get(sc.P_INDEX, 0)))

    def colour_elements_by_slice(self) -> None:
        """Per-slice object colours, shown in every 3D Viewport."""
        by_element: dict[str, list] = {}
        for obj in sc.element_objects(self.scene):
            by_element.setdefault(str(obj[sc.P_ELEMENT]), []).append(obj)
        for objs in by_element.values():
            objs.sort(key=lambda o: int(o.get(sc.P_SLICE, 0)))
            for obj, color in zip(objs, meshes.slice_palette(len(objs))):
                obj.color = color
        for screen in bpy.data.screens:
            for area in screen.areas:
                for space in area.spaces if area.type == 'VIEW_3D' else ():
                    if space.type == 'VIEW_3D':
                        space.shading.color_type = 'OBJECT'

    # -- the colour map --------------------------------------------------------------------------

    def stored_distances(self, name: str) -> np.ndarray | None:
        return points.get_float_attribute(self._cluster_objects()[name].data, sc.C2C_ATTR)

    def store_distances(self, name: str, d: np.ndarray) -> None:
        points.set_float_attribute(self._cluster_objects()[name].data, sc.C2C_ATTR, d)

    def show_colours(self, name: str, rgb: np.ndarray) -> None:
        mesh = self._cluster_objects()[name].data
        points.set_color_attribute(mesh, sc.C2C_COLOR_ATTR, rgb)
        points.show_colors(mesh, sc.C2C_COLOR_ATTR)
        mesh.update()

    def show_label_colours(self, name: str) -> None:
        mesh = self._cluster_objects()[name].data
        points.show_colors(mesh, sc.LABEL_COLOR_ATTR)
        mesh.update()

    def has_c2c_stats(self) -> bool:
        return bool(self.scene.get(sc.S_C2C))

    def store_c2c_stats(self, stats: dict) -> None:
        self.scene[sc.S_C2C] = sc.id_props(stats)

    def forget_c2c_stats(self) -> None:
        if sc.S_C2C in self.scene:
            del self.scene[sc.S_C2C]

    def shown_c2c_range(self) -> tuple[float, float] | None:
        from .legend import shown
        return shown(self.scene)

    # -- files and rendering ---------------------------------------------------------------------

    @staticmethod
    def abspath(path: str) -> str:
        return bpy.path.abspath(path)

    @staticmethod
    def file_exists(path: str) -> bool:
        return Path(path).is_file()

    def render_points(self, path: str, P, C, view, resolution, *, show_model: bool,
                      legend) -> None:
        render.render_points(self.scene, path, P, C, view, resolution, show_model=show_model,
                             legend=legend)

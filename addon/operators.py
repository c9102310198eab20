"""The ``bridgetwin.*`` operators.

Every operator has a complete synchronous ``execute()`` (what scripts, the batch and the tests
run, and what ``blender -b`` runs even for INVOKE_DEFAULT).  In the UI, Run Twinning fits in a
worker thread under a modal operator with a timer: progress in the status bar and the window
manager's progress indicator, Esc cancels (the progress callback raises ``Cancelled`` in the
worker).  Blender data is only touched in the main thread.

User errors (``BridgeTwinError``) and unexpected exceptions reach the user through
``self.report({'ERROR'}, ...)`` and ``{'CANCELLED'}``, never as a traceback.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import traceback
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper
from bridgetwin_core.params import LOAD_DEFAULTS

from . import legend, meshes, model_store, points
from . import scene as sc


def _input_glob() -> str:
    """File patterns the core's readers accept (cluster files, or one labelled cloud)."""
    try:
        from bridgetwin_core.loading import POINT_EXTENSIONS
    except ImportError:  # pragma: no cover - an incomplete install; the import reports it
        POINT_EXTENSIONS = (".ply", ".las", ".laz", ".e57", ".xyz", ".txt", ".csv", ".pts")
    return ";".join(f"*{ext}" for ext in POINT_EXTENSIONS)


INPUT_GLOB = _input_glob()


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------

def _error_text(exc: BaseException) -> str:
    from bridgetwin_core.errors import BridgeTwinError
    if isinstance(exc, BridgeTwinError):
        return str(exc)
    if isinstance(exc, MemoryError):
        return "out of memory (try fewer points or a coarser input)"
    if bpy.app.debug:
        traceback.print_exception(exc)
    return f"internal error: {type(exc).__name__}: {exc} (please report it)"


def _fail(op, exc: BaseException) -> set:
    op.report({'ERROR'}, _error_text(exc))
    return {'CANCELLED'}


def _bridge_name(scene) -> str:
    src = str(scene.get(sc.S_SOURCE, "")).rstrip("/\\")
    if src:
        name = Path(src.split(";")[0]).stem or Path(src).name
        return name or "Bridge"
    return "Bridge"


def _params_key(params) -> tuple:
    """``params`` (TwinParameters) as a cache key."""
    return tuple(sorted(params.to_dict().items()))


def _stored_key(cs, params) -> str:
    return json.dumps({"params": _params_key(params), "clusters": model_store.fingerprint(cs)})


def cached_model(scene, params: dict):
    """The scene's fitted model if it was fitted with ``params`` from the current clusters: the
    one in memory, else the one saved in the .blend."""
    entry = sc.cache(scene)
    cs = sc.clusters_from_scene(scene)          # drops the model when the clusters changed
    model = entry.get("model")
    if model is not None and entry.get("params") == _params_key(params) and entry.get("clusters") is cs:
        return cs, model
    stored = scene.get(sc.S_MODEL)
    if stored and scene.get(sc.S_MODEL_KEY) == _stored_key(cs, params):
        model = model_store.decode(str(stored))
        entry.update(clusters=cs, model=model, params=_params_key(params))
        return cs, model
    return cs, None


def fit_model(scene, params: dict, progress=None):
    """The cached model, or fit one from the scene's clusters (and cache it)."""
    cs, model = cached_model(scene, params)
    if model is None:
        from bridgetwin_core.fit import twin
        model = twin(cs, params, progress=progress)
        store_model(scene, cs, model, params)
    return model


def store_model(scene, cs, model, params) -> None:
    """Keep the model in memory and in the scene (saved with the .blend)."""
    entry = sc.cache(scene)
    entry["clusters"] = cs
    entry["model"] = model
    entry["params"] = _params_key(params)
    scene[sc.S_MODEL] = model_store.encode(model)
    scene[sc.S_MODEL_KEY] = _stored_key(cs, params)


def build_model(context, model) -> list:
    """Replace the scene's element objects by the model's; hides the outlines, drops C2C stats."""
    scene = context.scene
    old = bpy.data.collections.get(meshes.OUTLINE_COLLECTION)
    if old is not None:
        meshes.remove_collection(old)
    sc.settings(scene).show_slices = False
    sc.settings(scene).c2c_shown = False
    if sc.S_C2C in scene:
        del scene[sc.S_C2C]
    _, objs = meshes.build_model_objects(model, scene, _bridge_name(scene))
    return objs


def _remove_bridgetwin_collections(scene) -> None:
    for coll in list(scene.collection.children):
        if coll.get("bt_role") or coll.name == meshes.OUTLINE_COLLECTION:
            meshes.remove_collection(coll)
    for obj in list(scene.objects):                 # anything left over (moved by the user)
        if obj.get(sc.P_ROLE):
            bpy.data.objects.remove(obj, do_unlink=True)


# ------------------------------------------------------------------------------------------------
# Import Clusters
# ------------------------------------------------------------------------------------------------

class BRIDGETWIN_OT_import_clusters(bpy.types.Operator, ImportHelper):
    """Import the labelled point clusters of one bridge (a folder or cluster files)"""

    bl_idname = "bridgetwin.import_clusters"
    bl_label = "Import BridgeTwin Clusters"
    bl_options = {'REGISTER', 'UNDO'}

    filter_glob: StringProperty(default=INPUT_GLOB, options={'HIDDEN'})
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement,
                              options={'HIDDEN', 'SKIP_SAVE'})
    units: EnumProperty(name="Units", items=sc.UNIT_ITEMS, default=LOAD_DEFAULTS.units,
                        description="Units of the input coordinates")
    labels: StringProperty(name="Label mapping", default="",
                           description="Single labelled cloud only: which label each value of "
                                       "its label field is, e.g. 1=slab,2=pier,3=piercap,"
                                       "4=girder (clouds with text labels need none)")
    label_field: StringProperty(name="Label field", default="",
                                description="Single labelled cloud only: the per-point field "
                                            "holding the labels (empty: classification, label, "
                                            "class, ...)")
    gap: FloatProperty(name="Instance gap", default=LOAD_DEFAULTS.gap, min=0.0, unit='LENGTH',
                       description="Gap that separates instances of one label in a single "
                                   "labelled cloud")

    def _inputs(self):
        names = [f.name for f in self.files if f.name]
        if names:
            paths = [os.path.join(self.directory, n) for n in names]
            return paths[0] if len(paths) == 1 else paths
        if self.filepath:
            return self.filepath
        if self.directory:
            return self.directory
        from bridgetwin_core.errors import InputError
        raise InputError("no input given", hint="choose a cluster folder or cluster files")

    def execute(self, context):
        try:
            from bridgetwin_core.loading import load_clusters
            inputs = self._inputs()
            t0 = time.perf_counter()
            cs = load_clusters(inputs, units=self.units, gap=self.gap,
                               labels=self.labels.strip() or None,
                               label_field=self.label_field.strip() or None)
            t_load = time.perf_counter() - t0
            if not cs.clusters:
                from bridgetwin_core.errors import InputError
                raise InputError("no clusters to fit were found", where=str(inputs),
                                 hint="name cluster files after their label (slab, pier, "
                                      "piercap, girder)")
            scene = context.scene
            sc.settings(scene).init_from_prefs(context)
            _remove_bridgetwin_collections(scene)
            sc.clear_cache(scene)
            scene[sc.S_ORIGIN] = [float(v) for v in cs.origin]
            scene[sc.S_SOURCE] = str(cs.source) or (
                ";".join(inputs) if isinstance(inputs, list) else str(inputs))
            scene[sc.S_UNITS] = self.units
            scene[sc.S_IDENTITY], scene[sc.S_NAME] = cs.identity, cs.name   # GlobalIds after reload
            sc.settings(scene).units = self.units
            coll = bpy.data.collections.new(f"{_bridge_name(scene)} clusters")
            coll["bt_role"] = "clusters"
            scene.collection.children.link(coll)
            for i, cluster in enumerate(cs.clusters):
                points.cluster_object(cluster, i, coll)
            for key in (sc.S_MODEL, sc.S_MODEL_KEY):
                if key in scene:
                    del scene[key]
            # fit from what the scene holds (and a reopened file gives back), not the loader's
            # arrays: the two paths cannot differ
            sc.clusters_from_scene(scene)
            dt = time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 - reported to the user
            return _fail(self, exc)
        for w in cs.warnings:
            self.report({'WARNING'}, w)
        if cs.skipped:
            self.report({'INFO'}, "skipped (not fitted): " + ", ".join(s.name for s in cs.skipped))
        self.report({'INFO'}, f"{len(cs.clusters)} clusters, {cs.n_points:,} points "
                              f"(read {t_load:.2f} s, total {dt:.2f} s)")
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# Run Twinning (threaded in the UI)
# ------------------------------------------------------------------------------------------------

class TwinJob:
    """Runs ``fit.twin`` in a worker thread; ``cancel()`` stops it at the next progress call."""

    def __init__(self, clusters, params: dict):
        self.clusters = clusters
        self.params = params
        self.stage = "starting"
        self.fraction = 0.0
        self.model = None
        self.error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bridgetwin-twin", daemon=True)

    def progress(self, stage: str, fraction: float) -> None:
        self.stage, self.fraction = stage, float(fraction)
        if self._cancel.is_set():
            from bridgetwin_core.errors import Cancelled
            raise Cancelled()

    def _run(self) -> None:
        try:
            from bridgetwin_core.fit import twin
            self.model = twin(self.clusters, self.params, progress=self.progress)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            self.error = exc

    def start(self) -> "TwinJob":
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return self.done


class BRIDGETWIN_OT_run_twinning(bpy.types.Operator):
    """Fit the IFC bridge model to the imported clusters (Esc cancels)"""

    bl_idname = "bridgetwin.run_twinning"
    bl_label = "Run Twinning"
    bl_options = {'REGISTER', 'UNDO'}

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def _finish(self, context, model, params, cs, dt) -> set:
        store_model(context.scene, cs, model, params)
        objs = build_model(context, model)
        if model.warnings:
            shown = "; ".join(model.warnings[:3])
            more = f" (and {len(model.warnings) - 3} more)" if len(model.warnings) > 3 else ""
            self.report({'WARNING'}, f"{len(model.warnings)} fit warnings: {shown}{more}")
        self.report({'INFO'}, f"{len(model.elements)} elements, {len(objs)} solids "
                              f"fitted in {dt:.1f} s")
        return {'FINISHED'}

    def execute(self, context):
        try:
            scene = context.scene
            s = sc.settings(scene)
            s.init_from_prefs(context)
            params = s.twin_parameters()
            t0 = time.perf_counter()
            cs, model = cached_model(scene, params)
            if model is None:
                from bridgetwin_core.fit import twin
                from bridgetwin_core.progress import StderrProgress
                # headless (blender -b, the batch): the progress goes to stderr
                model = twin(cs, params,
                             progress=StderrProgress() if bpy.app.background else None)
            return self._finish(context, model, params, cs, time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            scene = context.scene
            s = sc.settings(scene)
            s.init_from_prefs(context)
            params = s.twin_parameters()
            cs, model = cached_model(scene, params)
            if model is not None:
                return self._finish(context, model, params, cs, 0.0)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self._params, self._cs, self._t0 = params, cs, time.perf_counter()
        self._job = TwinJob(cs, params).start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _cleanup(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            job.cancel()
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'} if event.type in {'ESC', 'TIMER'} else {'PASS_THROUGH'}
        if not job.done:
            context.window_manager.progress_update(int(100 * job.fraction))
            if context.workspace is not None:
                context.workspace.status_text_set(
                    f"BridgeTwin: {job.stage} {100 * job.fraction:.0f}%   (Esc to cancel)")
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        if job.error is not None:
            from bridgetwin_core.errors import Cancelled
            if isinstance(job.error, Cancelled):
                self.report({'WARNING'}, "Run Twinning cancelled")
                return {'CANCELLED'}
            return _fail(self, job.error)
        try:
            return self._finish(context, job.model, self._params, self._cs,
                                time.perf_counter() - self._t0)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._cleanup(context)


# ------------------------------------------------------------------------------------------------
# Show Slices
# ------------------------------------------------------------------------------------------------

class BRIDGETWIN_OT_show_slices(bpy.types.Operator):
    """Show or hide the slice outlines (hull profiles in 3D) and per-slice colours"""

    bl_idname = "bridgetwin.show_slices"
    bl_label = "Show Slices"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        try:
            scene = context.scene
            s = sc.settings(scene)
            elements = sc.element_objects(scene)
            if not elements:
                from bridgetwin_core.errors import InputError
                raise InputError("there is no fitted model in this scene", hint="run Run Twinning first")
            if s.show_slices:
                old = bpy.data.collections.get(meshes.OUTLINE_COLLECTION)
                if old is not None:
                    meshes.remove_collection(old)
                for obj in elements:
                    obj.color = sc.label_color(str(obj.get(sc.P_LABEL, "")), int(obj.get(sc.P_INDEX, 0)))
                s.show_slices = False
                self.report({'INFO'}, "slices hidden")
                return {'FINISHED'}
            model = fit_model(scene, s.twin_parameters())
            _, outlines = meshes.build_slice_outlines(model, scene)
            by_element: dict[str, list] = {}
            for obj in elements:
                by_element.setdefault(str(obj[sc.P_ELEMENT]), []).append(obj)
            for objs in by_element.values():
                objs.sort(key=lambda o: int(o.get(sc.P_SLICE, 0)))
                for obj, color in zip(objs, meshes.slice_palette(len(objs))):
                    obj.color = color
            for screen in bpy.data.screens:          # per-slice colours show as object colours
                for area in screen.areas:
                    if area.type == 'VIEW_3D':
                        for space in area.spaces:
                            if space.type == 'VIEW_3D':
                                space.shading.color_type = 'OBJECT'
            s.show_slices = True
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self.report({'INFO'}, f"{len(outlines)} slice outlines shown")
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# C2C colour map
# ------------------------------------------------------------------------------------------------

def c2c_statistics(distances: dict[str, np.ndarray], model_to_real: np.ndarray) -> dict:
    """The figures the panel shows, each named for what it is: real->model exact point-to-mesh
    distances and model->real nearest-neighbour distances (``distance_stats`` of each: mean,
    median, p95, p99, points beyond 1 m, the paper's matched percentages), and the mean per
    cluster.  (``c2c``/``hausdorff`` of ``c2c_pair`` stay in the dict for scripts; the paper's
    quadric C2C is what ``bridgetwin evaluate`` reports.)"""
    from bridgetwin_core.evaluation import c2c_pair
    real_to_model = np.concatenate(list(distances.values())) if distances else np.zeros(0)
    stats = c2c_pair(model_to_real, real_to_model)
    stats["clusters"] = {k: float(v.mean()) for k, v in distances.items() if v.size}
    return stats


def model_to_real_distances(elements, cluster_points: list[np.ndarray], seed: int = 0,
                            triangles=None) -> np.ndarray:
    """Nearest-neighbour distances from points sampled on the model (as many as real points) to
    the real points: the model -> real half of the paper's C2C.  ``triangles``: the elements'
    (V, F) when already built."""
    from bridgetwin_core.evaluation import nn_distance, sample_surface
    V, F = triangles if triangles is not None else meshes.world_triangles(elements)
    real = np.concatenate(cluster_points)
    samples = sample_surface(V, F, len(real), seed)
    return np.asarray(nn_distance(samples, real), dtype=np.float64)


class BRIDGETWIN_OT_c2c_colour_map(bpy.types.Operator):
    """Colour every real point by its distance to the fitted model (cloud-to-model)"""

    bl_idname = "bridgetwin.c2c_colour_map"
    bl_label = "C2C Colour Map"
    bl_options = {'REGISTER', 'UNDO'}

    recompute: BoolProperty(name="Recompute distances", default=True,
                            description="Measure the distances again (off: only recolour with "
                                        "the current range)")

    @staticmethod
    def _check_range(vmin: float, vmax: float) -> None:
        if vmax <= vmin:
            from bridgetwin_core.errors import InputError
            raise InputError(f"the C2C range is empty ({vmin:g} to {vmax:g} m)",
                             hint="set Red at above Blue at, or tick Fit to data")

    def _distances(self, s, clusters, elements):
        """{cluster name: (N,) real->model distances (m)}, the clusters' points, and the whole
        model's (V, F) when it was built."""
        from bridgetwin_core.evaluation import MeshDistance, point_to_mesh_distance
        by_cluster: dict[str, list] = {}
        for obj in elements:
            by_cluster.setdefault(str(obj.get(sc.P_CLUSTER, "")), []).append(obj)
        whole = None                # (V, F) of the whole model and its MeshDistance, once
        distances: dict[str, np.ndarray] = {}
        real_points: list[np.ndarray] = []
        for obj in clusters:
            name = str(obj.get(sc.P_NAME, obj.name))
            d = None if self.recompute else points.get_float_attribute(obj.data, sc.C2C_ATTR)
            pts = sc.object_points(obj)
            real_points.append(pts)
            if d is None:
                own = by_cluster.get(name)
                if own and not s.c2c_whole_model:
                    d = point_to_mesh_distance(pts, *meshes.world_triangles(own))
                else:
                    if whole is None:
                        V, F = meshes.world_triangles(elements)
                        whole = (V, F), MeshDistance(V, F)
                    d = whole[1].distance(pts)
                points.set_float_attribute(obj.data, sc.C2C_ATTR, np.asarray(d, dtype=np.float64))
            distances[name] = np.asarray(d, dtype=np.float64)
        return distances, real_points, (whole[0] if whole else None)

    def execute(self, context):
        try:
            from bridgetwin_core.errors import InputError
            from bridgetwin_core.evaluation import colour_ramp
            scene = context.scene
            s = sc.settings(scene)
            if not s.c2c_auto_range:
                self._check_range(float(s.c2c_min), float(s.c2c_max))
            clusters = sc.cluster_objects(scene)
            elements = sc.element_objects(scene)
            if not clusters:
                raise InputError("the scene has no imported clusters", hint="import clusters first")
            if not elements:
                raise InputError("there is no fitted model in this scene", hint="run Run Twinning first")
            distances, real_points, triangles = self._distances(s, clusters, elements)
            if s.c2c_auto_range:
                sc.set_c2c_range(s, *legend.fitted_range(np.concatenate(list(distances.values()))))
            vmin, vmax = float(s.c2c_min), float(s.c2c_max)
            self._check_range(vmin, vmax)
            for obj, d in zip(clusters, distances.values()):
                rgb = np.asarray(colour_ramp(d, vmin, vmax), dtype=np.float32)
                points.set_color_attribute(obj.data, sc.C2C_COLOR_ATTR, rgb)
                points.show_colors(obj.data, sc.C2C_COLOR_ATTR)
                obj.data.update()
            entry = sc.cache(scene)
            if self.recompute or not scene.get(sc.S_C2C) or "model_to_real_distances" not in entry:
                entry["model_to_real_distances"] = model_to_real_distances(
                    elements, real_points, triangles=triangles)
            stats = c2c_statistics(distances, entry["model_to_real_distances"])
            stats["range"] = [vmin, vmax]
            scene[sc.S_C2C] = sc.id_props(stats)
            s.c2c_shown = True
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        r2m, m2r = stats["real_to_model"], stats["model_to_real"]
        self.report({'INFO'}, f"real->model (exact): mean {r2m['mean'] * 100:.2f} cm, p99 "
                              f"{r2m['p99'] * 100:.2f} cm over {r2m['n']:,} points; model->real "
                              f"(nearest): mean {m2r['mean'] * 100:.2f} cm; colours 0 to "
                              f"{vmax * 100:.1f} cm")
        return {'FINISHED'}


class BRIDGETWIN_OT_label_colours(bpy.types.Operator):
    """Show the points in their label colours again"""

    bl_idname = "bridgetwin.label_colours"
    bl_label = "Label Colours"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        for obj in sc.cluster_objects(context.scene):
            points.show_colors(obj.data, sc.LABEL_COLOR_ATTR)
            obj.data.update()
        sc.settings(context.scene).c2c_shown = False
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# Export IFC
# ------------------------------------------------------------------------------------------------

def _check_export(path: str, scene) -> None:
    """The IFC path against the files and folder the scene's clusters came from
    (:func:`bridgetwin_core.files.check_outputs`): an export never overwrites a scan."""
    from bridgetwin_core.files import check_outputs
    from bridgetwin_core.loading import POINT_EXTENSIONS
    sources = str(scene.get(sc.S_SOURCE, "")).split("; ") + [
        str(o.get(sc.P_SOURCE, "")).split(" [", 1)[0] for o in scene.objects
        if o.get(sc.P_ROLE) == "cluster"]
    check_outputs({"IFC file": path}, [x for x in dict.fromkeys(sources) if x],
                  readable_suffixes=POINT_EXTENSIONS, kinds={"IFC file": (".ifc",)})


class BRIDGETWIN_OT_export_ifc(bpy.types.Operator, ExportHelper):
    """Write the fitted bridge model as IFC (the same file the command line writes)"""

    bl_idname = "bridgetwin.export_ifc"
    bl_label = "Export BridgeTwin IFC"
    bl_options = {'REGISTER'}

    filename_ext = ".ifc"
    filter_glob: StringProperty(default="*.ifc", options={'HIDDEN'})
    schema: EnumProperty(name="Schema", items=[("SCENE", "Scene setting", "The schema of the "
                                                "BridgeTwin panel")] + sc.SCHEMA_ITEMS,
                         default="SCENE")

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = _bridge_name(context.scene) + ".ifc"
        return ExportHelper.invoke(self, context, event)

    def execute(self, context):
        try:
            from bridgetwin_core.ifc import write_ifc
            scene = context.scene
            s = sc.settings(scene)
            s.init_from_prefs(context)
            schema = s.schema if self.schema == "SCENE" else self.schema
            path = bpy.path.abspath(self.filepath)
            _check_export(path, scene)                   # before the fit, as the command line does
            model = fit_model(scene, s.twin_parameters())
            path = write_ifc(model, path, schema=schema)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self.report({'INFO'}, f"IFC ({schema}) written: {path}")
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# Render the C2C colour map (Workbench, works headless)
# ------------------------------------------------------------------------------------------------

class BRIDGETWIN_OT_render_c2c(bpy.types.Operator):
    """Render the points in their current colours (C2C map) to a PNG with Workbench"""

    bl_idname = "bridgetwin.render_c2c"
    bl_label = "Render C2C Colour Map"
    bl_options = {'REGISTER'}

    filepath: StringProperty(name="File", subtype='FILE_PATH', default="//c2c.png")
    resolution_x: IntProperty(name="Width", default=960, min=16, max=8192)
    resolution_y: IntProperty(name="Height", default=540, min=16, max=8192)
    max_points: IntProperty(name="Max points", default=300_000, min=1000,
                            description="Points drawn at most (an even subsample beyond)")
    show_model: BoolProperty(name="Show model", default=False,
                             description="Draw the fitted model in light grey behind the points")

    def execute(self, context):
        try:
            path = self._render(context)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self.report({'INFO'}, f"rendered {path}")
        return {'FINISHED'}

    @staticmethod
    def _legend(coll, centre, right, up, width, height, vmin, vmax) -> None:
        """A colour bar with its range in the lower left of the picture (in front of the points)."""
        n = 64
        x0, y0 = -0.46 * width, -0.44 * height
        bar_w, bar_h = 0.3 * width, 0.035 * height
        corners, rgba, _ = legend.bar(x0, y0, bar_w, bar_h, vmin, vmax, n)   # the viewport's bar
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
        bar = bpy.data.objects.new("BridgeTwin C2C legend", mesh)
        coll.objects.link(bar)
        from mathutils import Matrix
        rot = Matrix(np.column_stack([right, up, np.cross(right, up)]).tolist()).to_4x4()
        lo, hi = legend.range_texts(vmin, vmax)
        for text, x, y in ((lo, x0, y0 - 0.05 * height), (hi, x0 + bar_w, y0 - 0.05 * height),
                           (legend.TITLE, x0, y0 + bar_h + 0.015 * height)):
            curve = bpy.data.curves.new(f"BridgeTwin legend {text}", 'FONT')
            curve.body = text
            curve.size = 0.035 * height
            curve.align_x = 'RIGHT' if x > x0 else 'LEFT'
            label = bpy.data.objects.new(curve.name, curve)
            label.matrix_world = Matrix.Translation(tuple(centre + x * right + y * up)) @ rot
            coll.objects.link(label)

    def _render(self, context) -> str:
        from bridgetwin_core.errors import InputError
        scene = context.scene
        clusters = sc.cluster_objects(scene)
        if not clusters:
            raise InputError("the scene has no imported clusters", hint="import clusters first")
        pts, cols = [], []
        for obj in clusters:
            p = sc.object_points(obj)
            c = points.get_color_attribute(obj.data, sc.DISPLAY_ATTR)
            if c is None:
                c = np.broadcast_to(np.array(obj.color, dtype=np.float32), (len(p), 4))
            pts.append(p)
            cols.append(c)
        P, C = np.concatenate(pts), np.concatenate(cols)
        step = max(1, int(np.ceil(len(P) / self.max_points)))
        P, C = P[::step], C[::step]

        lo, hi = P.min(axis=0), P.max(axis=0)
        centre, ext = (lo + hi) / 2, hi - lo
        along = np.array([1.0, 0.0, 0.0]) if ext[0] >= ext[1] else np.array([0.0, 1.0, 0.0])
        side = np.cross([0.0, 0.0, 1.0], along)
        view = -(side * np.cos(np.radians(18)) + np.array([0, 0, 1.0]) * np.sin(np.radians(18)))
        view -= along * 0.35
        view /= np.linalg.norm(view)                     # camera looks along `view`
        right = np.cross(view, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, view)
        rel = P - centre
        w = np.ptp(rel @ right) if len(P) > 1 else 1.0
        h = np.ptp(rel @ up) if len(P) > 1 else 1.0
        aspect = self.resolution_x / self.resolution_y
        scale = max(w, h * aspect, 1e-3) * 1.08
        size = scale / self.resolution_x * 1.2

        coll = bpy.data.collections.new("BridgeTwin render")
        scene.collection.children.link(coll)
        saved_hide = {o.name: o.hide_render for o in scene.objects}
        saved = (scene.camera, scene.render.engine, scene.render.filepath,
                 scene.render.resolution_x, scene.render.resolution_y,
                 scene.render.resolution_percentage, scene.render.image_settings.file_format,
                 scene.display.shading.light, scene.display.shading.color_type)
        cam_data = bpy.data.cameras.new("BridgeTwin render camera")
        try:
            for o in scene.objects:
                keep = self.show_model and o.get(sc.P_ROLE) == "element"
                o.hide_render = not keep
            splats = points.splat_object("BridgeTwin C2C splats", P, C, size, right, up, coll)
            cam_data.type = 'ORTHO'
            cam_data.ortho_scale = float(scale)
            depth = float(np.linalg.norm(ext)) + 10.0
            cam_data.clip_start, cam_data.clip_end = 0.01, 4 * depth
            cam = bpy.data.objects.new("BridgeTwin render camera", cam_data)
            rot = np.column_stack([right, up, -view])
            m = np.eye(4)
            m[:3, :3] = rot
            m[:3, 3] = centre - view * depth
            from mathutils import Matrix
            cam.matrix_world = Matrix(m.tolist())
            coll.objects.link(cam)
            scene.camera = cam
            span = legend.shown(scene)                   # a C2C map is shown: say what the colours mean
            if span is not None:
                self._legend(coll, centre - view * (depth * 0.5), right, up, scale,
                             scale / aspect, *span)
            r = scene.render
            r.engine = 'BLENDER_WORKBENCH'
            r.resolution_x, r.resolution_y, r.resolution_percentage = (
                self.resolution_x, self.resolution_y, 100)
            r.image_settings.file_format = 'PNG'
            path = bpy.path.abspath(self.filepath)
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            r.filepath = path
            shading = scene.display.shading
            shading.light = 'FLAT'
            shading.color_type = 'VERTEX'
            if scene.world is None:
                scene.world = bpy.data.worlds.new("BridgeTwin world")
            scene.world.color = (0.05, 0.05, 0.06)
            bpy.ops.render.render(write_still=True)
            if not Path(path).is_file():
                raise InputError("the render wrote no image", where=path)
            return path
        finally:
            (scene.camera, scene.render.engine, scene.render.filepath,
             scene.render.resolution_x, scene.render.resolution_y,
             scene.render.resolution_percentage, scene.render.image_settings.file_format,
             scene.display.shading.light, scene.display.shading.color_type) = saved
            for o in scene.objects:
                if o.name in saved_hide:
                    o.hide_render = saved_hide[o.name]
            meshes.remove_collection(coll)
            if cam_data.users == 0:
                bpy.data.cameras.remove(cam_data)


# ------------------------------------------------------------------------------------------------
# menus and registration
# ------------------------------------------------------------------------------------------------

def menu_import(self, context):
    self.layout.operator(BRIDGETWIN_OT_import_clusters.bl_idname, text="BridgeTwin Clusters")


def menu_export(self, context):
    self.layout.operator(BRIDGETWIN_OT_export_ifc.bl_idname, text="BridgeTwin IFC (.ifc)")


classes = (
    BRIDGETWIN_OT_import_clusters,
    BRIDGETWIN_OT_run_twinning,
    BRIDGETWIN_OT_show_slices,
    BRIDGETWIN_OT_c2c_colour_map,
    BRIDGETWIN_OT_label_colours,
    BRIDGETWIN_OT_export_ifc,
    BRIDGETWIN_OT_render_c2c,
)


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister_classes()

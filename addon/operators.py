"""The ``bridgetwin.*`` operators.

Every operator has a complete synchronous ``execute()`` (what scripts, the batch and the tests
run, and what ``blender -b`` runs even for INVOKE_DEFAULT).  In the UI, Run Twinning fits in a
worker thread under a modal operator with a timer: progress in the status bar and the window
manager's progress indicator, Esc cancels (the progress callback raises ``Cancelled`` in the
worker).  Blender data is only touched in the main thread.

Each operator reads its arguments, calls one use case of ``core.py`` over the scene's
:class:`~.tool.SceneTool` and reports; the logic lives there.  User errors (``BridgeTwinError``)
and unexpected exceptions reach the user through ``self.report({'ERROR'}, ...)`` and
``{'CANCELLED'}``, never as a traceback.
"""

from __future__ import annotations

import os
import time
import traceback

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper
from bridgetwin_core.params import LOAD_DEFAULTS

from . import core
from . import scene as sc
from .core import TwinJob
from .tool import SceneTool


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
            rep = core.import_clusters(SceneTool.of(context), self._inputs(), units=self.units,
                                       gap=self.gap, labels=self.labels.strip() or None,
                                       label_field=self.label_field.strip() or None)
        except Exception as exc:  # noqa: BLE001 - reported to the user
            return _fail(self, exc)
        for w in rep.warnings:
            self.report({'WARNING'}, w)
        if rep.skipped:
            self.report({'INFO'}, "skipped (not fitted): " + ", ".join(rep.skipped))
        self.report({'INFO'}, f"{rep.n_clusters} clusters, {rep.n_points:,} points "
                              f"(read {rep.read_seconds:.2f} s, total {rep.total_seconds:.2f} s)")
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# Run Twinning (threaded in the UI)
# ------------------------------------------------------------------------------------------------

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
        objs = core.show_model(SceneTool.of(context), cs, model, params)
        if model.warnings:
            shown = "; ".join(model.warnings[:3])
            more = f" (and {len(model.warnings) - 3} more)" if len(model.warnings) > 3 else ""
            self.report({'WARNING'}, f"{len(model.warnings)} fit warnings: {shown}{more}")
        self.report({'INFO'}, f"{len(model.elements)} elements, {len(objs)} solids "
                              f"fitted in {dt:.1f} s")
        return {'FINISHED'}

    def execute(self, context):
        try:
            from bridgetwin_core.progress import StderrProgress
            tool = SceneTool.of(context)
            params = tool.twin_parameters()
            t0 = time.perf_counter()
            # headless (blender -b, the batch): the progress goes to stderr
            cs, model = core.model_for(tool, params,
                                       progress=StderrProgress() if bpy.app.background else None)
            return self._finish(context, model, params, cs, time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            tool = SceneTool.of(context)
            params = tool.twin_parameters()
            cs, model = core.cached_model(tool, params)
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

    def _show_progress(self, context, job) -> None:
        context.window_manager.progress_update(int(100 * job.fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"BridgeTwin: {job.stage} {100 * job.fraction:.0f}%   (Esc to cancel)")

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            job.cancel()
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'} if event.type in {'ESC', 'TIMER'} else {'PASS_THROUGH'}
        if not job.done:
            self._show_progress(context, job)
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        if job.error is not None:
            from bridgetwin_core.errors import Cancelled
            if isinstance(job.error, Cancelled):
                self.report({'WARNING'}, "Run Twinning cancelled")
                return {'CANCELLED'}
            return _fail(self, job.error)
        try:
            # the model fitted in the worker is remembered (nothing fits twice)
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
            tool = SceneTool.of(context)
            n = core.toggle_slices(tool, tool.twin_parameters())
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self.report({'INFO'}, "slices hidden" if n is None else f"{n} slice outlines shown")
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# C2C colour map
# ------------------------------------------------------------------------------------------------

class BRIDGETWIN_OT_c2c_colour_map(bpy.types.Operator):
    """Colour every real point by its distance to the fitted model (cloud-to-model)"""

    bl_idname = "bridgetwin.c2c_colour_map"
    bl_label = "C2C Colour Map"
    bl_options = {'REGISTER', 'UNDO'}

    recompute: BoolProperty(name="Recompute distances", default=True,
                            description="Measure the distances again (off: only recolour with "
                                        "the current range)")

    def execute(self, context):
        try:
            stats = core.c2c_colour_map(SceneTool.of(context), recompute=self.recompute)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        r2m, m2r = stats["real_to_model"], stats["model_to_real"]
        self.report({'INFO'}, f"real->model (exact): mean {r2m['mean'] * 100:.2f} cm, p99 "
                              f"{r2m['p99'] * 100:.2f} cm over {r2m['n']:,} points; model->real "
                              f"(nearest): mean {m2r['mean'] * 100:.2f} cm; colours 0 to "
                              f"{stats['range'][1] * 100:.1f} cm")
        return {'FINISHED'}


class BRIDGETWIN_OT_label_colours(bpy.types.Operator):
    """Show the points in their label colours again"""

    bl_idname = "bridgetwin.label_colours"
    bl_label = "Label Colours"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        core.show_label_colours(SceneTool.of(context))
        return {'FINISHED'}


# ------------------------------------------------------------------------------------------------
# Export IFC
# ------------------------------------------------------------------------------------------------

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
            self.filepath = SceneTool.of(context).bridge_name() + ".ifc"
        return ExportHelper.invoke(self, context, event)

    def execute(self, context):
        try:
            tool = SceneTool.of(context)
            params = tool.twin_parameters()
            schema = tool.settings.schema if self.schema == "SCENE" else self.schema
            path = core.export_ifc(tool, tool.abspath(self.filepath), schema, params)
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
            tool = SceneTool.of(context)
            path = core.render_c2c(tool, tool.abspath(self.filepath), self.resolution_x,
                                   self.resolution_y, self.max_points, self.show_model)
        except Exception as exc:  # noqa: BLE001
            return _fail(self, exc)
        self.report({'INFO'}, f"rendered {path}")
        return {'FINISHED'}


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

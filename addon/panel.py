"""The "BridgeTwin" tab of the 3D Viewport sidebar."""

from __future__ import annotations

import bpy

from . import legend
from . import scene as sc


def _cm(metres: float) -> str:
    return f"{metres * 100:.2f} cm"


def stats_lines(stats: dict, shown_range) -> list[str]:
    """The C2C figures as short lines (the sidebar is narrow), each named for what it measures:
    real->model exact point-to-mesh distances, model->real nearest-neighbour distances."""
    r2m, m2r = stats["real_to_model"], stats["model_to_real"]
    nan = float("nan")              # figures a scene saved by an older version lacks
    lines = []
    if shown_range is not None:
        lo, hi = legend.range_texts(*shown_range)
        lines.append(f"Colours: {lo[:-3]} to {hi}")
    lines += ["Real->model (exact):",
              f"  mean {_cm(r2m['mean'])}",
              f"  median {_cm(r2m['median'])}",
              f"  p95 {_cm(r2m['p95'])}",
              f"  p99 {_cm(r2m.get('p99', nan))}",
              f"  beyond 1 m: {r2m.get('n_beyond_1m', 0):,} points",
              "Model->real (nearest):",
              f"  mean {_cm(m2r['mean'])}",
              f"  p99 {_cm(m2r.get('p99', nan))}",
              "Within: real / model"]
    within, matched = r2m.get("pct_within", {}), m2r.get("pct_within", {})
    lines += [f"  {key}: {within[key]:.1f} / {matched.get(key, 0.0):.1f} %" for key in within.keys()]
    return lines


class BRIDGETWIN_PT_main(bpy.types.Panel):
    bl_label = "BridgeTwin"
    bl_idname = "BRIDGETWIN_PT_main"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "BridgeTwin"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        s = sc.settings(scene)
        n_clusters = len(sc.cluster_objects(scene))
        n_elements = len(sc.element_objects(scene))

        box = layout.box()
        box.label(text="1. Clusters", icon='POINTCLOUD_DATA')
        box.prop(s, "units")
        box.operator("bridgetwin.import_clusters", text="Import Clusters", icon='IMPORT')
        if n_clusters:
            box.label(text=f"{n_clusters} clusters in the scene")

        box = layout.box()
        box.label(text="2. Twinning", icon='MOD_BUILD')
        col = box.column(align=True)
        col.prop(s, "slices")
        col.prop(s, "pier_slices")
        col.prop(s, "girder_slices")
        col.prop(s, "alpha_auto")
        if s.alpha_auto:
            col.label(text="Hull max edge: adaptive")
        else:
            col.prop(s, "alpha")
        row = box.row()
        row.enabled = n_clusters > 0
        row.operator("bridgetwin.run_twinning", icon='PLAY')
        row = box.row()
        row.enabled = n_elements > 0
        row.operator("bridgetwin.show_slices",
                     text="Hide Slices" if s.show_slices else "Show Slices",
                     icon='HIDE_OFF' if s.show_slices else 'MESH_GRID', depress=s.show_slices)

        box = layout.box()
        box.label(text="3. Evaluation", icon='COLOR')
        col = box.column(align=True)
        col.prop(s, "c2c_auto_range")
        sub = col.column(align=True)
        sub.enabled = not s.c2c_auto_range
        sub.prop(s, "c2c_min")
        sub.prop(s, "c2c_max")
        box.prop(s, "c2c_whole_model")
        row = box.row(align=True)
        row.enabled = n_elements > 0
        row.operator("bridgetwin.c2c_colour_map", text="C2C Colour Map").recompute = True
        op = row.operator("bridgetwin.c2c_colour_map", text="", icon='FILE_REFRESH')
        op.recompute = False
        row.operator("bridgetwin.label_colours", text="", icon='GROUP_VCOL')
        stats = scene.get(sc.S_C2C)
        if stats and "real_to_model" in stats:
            col = box.column(align=True)
            for line in stats_lines(stats, legend.shown(scene)):
                col.label(text=line)
        box = layout.box()
        box.label(text="4. IFC", icon='EXPORT')
        box.prop(s, "schema")
        row = box.row()
        row.enabled = n_clusters > 0
        row.operator("bridgetwin.export_ifc", text="Export IFC")


classes = (BRIDGETWIN_PT_main,)


register, unregister = bpy.utils.register_classes_factory(classes)

"""The "BridgeTwin" tab of the 3D Viewport sidebar."""

from __future__ import annotations

import bpy

from . import scene as sc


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
        row = box.row(align=True)
        row.prop(s, "c2c_min")
        row.prop(s, "c2c_max")
        box.prop(s, "c2c_whole_model")
        row = box.row(align=True)
        row.enabled = n_elements > 0
        row.operator("bridgetwin.c2c_colour_map", text="C2C Colour Map").recompute = True
        op = row.operator("bridgetwin.c2c_colour_map", text="", icon='FILE_REFRESH')
        op.recompute = False
        row.operator("bridgetwin.label_colours", text="", icon='GROUP_VCOL')
        stats = scene.get(sc.S_C2C)
        if stats and "real_to_model" in stats:
            r2m = stats["real_to_model"]
            col = box.column(align=True)
            col.label(text=f"Mean real->model {r2m['mean'] * 100:.2f} cm")
            col.label(text=f"C2C {stats['c2c'] * 100:.2f} cm   Hausdorff {stats['hausdorff'] * 100:.1f} cm")
            col.label(text=f"Median {r2m['median'] * 100:.2f} cm   95% {r2m['p95'] * 100:.2f} cm")
            m2r = stats["model_to_real"]
            col.label(text="Matched points (< threshold): real / model")
            within, matched = r2m.get("pct_within", {}), m2r.get("pct_within", {})
            for key in within.keys():
                col.label(text=f"  {key}: {within[key]:.1f} % / {matched.get(key, 0.0):.1f} %")

        box = layout.box()
        box.label(text="4. IFC", icon='EXPORT')
        box.prop(s, "schema")
        row = box.row()
        row.enabled = n_clusters > 0
        row.operator("bridgetwin.export_ifc", text="Export IFC")


classes = (BRIDGETWIN_PT_main,)


register, unregister = bpy.utils.register_classes_factory(classes)

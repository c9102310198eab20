"""Add-on preferences: the defaults every new scene starts from."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

from .scene import SCHEMA_ITEMS


class BridgeTwinPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    slices: IntProperty(name="Slices", default=20, min=1, max=500,
                        description="Default number of deck slab slices (paper: 20)")
    pier_slices: IntProperty(name="Pier slices", default=20, min=1, max=500,
                             description="Default number of slices of stacked piers")
    alpha_auto: BoolProperty(name="Adaptive hull", default=True,
                             description="Adapt the concave hull's maximum edge length to the "
                                         "point spacing")
    alpha: FloatProperty(name="Hull alpha", default=0.0, min=0.0, soft_max=5.0, unit='LENGTH',
                         description="Concave hull maximum edge length (m) when not adaptive")
    schema: EnumProperty(name="IFC schema", items=SCHEMA_ITEMS, default="IFC4X3_ADD2")
    c2c_auto_range: BoolProperty(name="C2C range fits the data", default=True,
                                 description="0 to the 95th percentile of the distances, rounded up")
    c2c_min: FloatProperty(name="C2C blue at", default=0.0, min=0.0, unit='LENGTH')
    c2c_max: FloatProperty(name="C2C red at", default=0.05, min=0.0001, unit='LENGTH')

    def draw(self, context):
        layout = self.layout
        col = layout.column()
        col.use_property_split = True
        col.prop(self, "slices")
        col.prop(self, "pier_slices")
        col.prop(self, "alpha_auto")
        if not self.alpha_auto:
            col.prop(self, "alpha")
        col.prop(self, "schema")
        col.prop(self, "c2c_auto_range")
        if not self.c2c_auto_range:
            col.prop(self, "c2c_min")
            col.prop(self, "c2c_max")


classes = (BridgeTwinPreferences,)


register, unregister = bpy.utils.register_classes_factory(classes)

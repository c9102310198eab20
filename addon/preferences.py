"""Add-on preferences: the defaults every new scene starts from."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from bridgetwin_core.params import SCHEMA

from .colour_scale import MANUAL_RANGE
from .scene import SCHEMA_ITEMS, count_property, max_edge_properties

_MAX_EDGE = max_edge_properties()


class BridgeTwinPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    slices: count_property("slices")
    pier_slices: count_property("pier_slices")
    girder_slices: count_property("girder_slices")
    alpha_auto: _MAX_EDGE[0]
    alpha: _MAX_EDGE[1]
    schema: EnumProperty(name="IFC schema", items=SCHEMA_ITEMS, default=SCHEMA)
    c2c_auto_range: BoolProperty(name="C2C range fits the data", default=True,
                                 description="0 to the 95th percentile of the distances, rounded up")
    c2c_min: FloatProperty(name="C2C blue at", default=MANUAL_RANGE[0], min=0.0, unit='LENGTH')
    c2c_max: FloatProperty(name="C2C red at", default=MANUAL_RANGE[1], min=0.0001, unit='LENGTH')

    def draw(self, context):
        layout = self.layout
        col = layout.column()
        col.use_property_split = True
        col.prop(self, "slices")
        col.prop(self, "pier_slices")
        col.prop(self, "girder_slices")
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

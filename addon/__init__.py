"""BridgeTwin for Blender: labelled point clusters of a bridge -> fitted IFC model, in Blender.

The fitting, IFC writing and evaluation live in the ``bridgetwin_core`` package (shipped as its
own wheel in the extension); this package only holds the Blender side: operators
(``bridgetwin.*``), the "BridgeTwin" sidebar tab, File > Import/Export entries and preferences.
"""

from __future__ import annotations

from . import legend, operators, panel, preferences, scene

_modules = (scene, preferences, operators, panel, legend)


def register():
    for mod in _modules:
        mod.register()


def unregister():
    for mod in reversed(_modules):
        mod.unregister()

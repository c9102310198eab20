"""Scene-level state of the add-on: settings, the origin shift, the in-memory model cache.

The cluster objects carry everything needed to rebuild the :class:`ClusterSet` (label, name, source
and index as custom properties; positions as float32 vertices for display plus the exact float64
bits in three INT32_2D point attributes, so that a saved and reopened scene gives back the loader's
values bit for bit: the fitters are not continuous at 1e-14 m); the scene carries the origin shift
(``global = local + origin``) and the input path.  The fitted :class:`BridgeModel` of a scene stays
in memory (:data:`_CACHE`, keyed by the scene's session id) and is saved with the scene
(:data:`S_MODEL`, with the fingerprint of the clusters and the parameters it was fitted from), so
that Export IFC writes exactly what Run Twinning fitted, also after reopening the file, and nothing
is fitted twice.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bridgetwin_core.files import plain
from bridgetwin_core.params import (
    LOAD_DEFAULTS, SCHEMA, TWIN_DEFAULTS, TwinParameters, count_from_ui, count_to_ui, max_edge_from_ui,
    max_edge_to_ui, spec)
from bridgetwin_core.kinds import display_colour, srgb, srgb_to_linear

from .colour_scale import MANUAL_RANGE
from .core import SceneMemory

# Custom-property keys (on objects and scenes).
P_ROLE = "bt_role"              # "cluster", "element", "slice_outline", "c2c_render"
P_LABEL = "bt_label"
P_NAME = "bt_name"
P_SOURCE = "bt_source"
P_INDEX = "bt_index"
P_ELEMENT = "bt_element"
P_CLUSTER = "bt_cluster"
P_SLICE = "bt_slice"
S_ORIGIN = "bt_origin"          # on the scene: [x, y, z] float64
S_SOURCE = "bt_input"           # on the scene: the input that was imported
S_UNITS = "bt_units"
S_IDENTITY = "bt_identity"      # on the scene: the imported clusters' content identity (GlobalIds)
S_NAME = "bt_bridge_name"       # on the scene: the bridge's name from its input
S_C2C = "bt_c2c_stats"          # on the scene: C2C statistics for the panel
# (a leading "_" keeps these long texts out of the Custom Properties panel)
S_MODEL = "_bt_model"           # on the scene: the fitted model (model_store.encode)
S_MODEL_KEY = "_bt_model_key"   # on the scene: {"params": ..., "clusters": fingerprint} of it

#: The float64 bits of x, y and z (local metres) as int32 pairs, one attribute per axis.
EXACT_ATTRS = ("bt_x64", "bt_y64", "bt_z64")
DISPLAY_ATTR = "bt_display"     # the colour the points are shown in (label or C2C)
LABEL_COLOR_ATTR = "bt_label_color"
C2C_ATTR = "bt_c2c"             # real -> model distance per point (m)
C2C_COLOR_ATTR = "bt_c2c_color"

SCHEMA_ITEMS = [
    (SCHEMA, "IFC4X3 ADD2", "IFC 4.3 (bridge entities, the default)"),
    ("IFC4", "IFC4", "IFC 4 ADD2 TC1 (wider viewer support, no bridge entities)"),
]
UNIT_ITEMS = [
    ("m", "Metres", ""), ("cm", "Centimetres", ""), ("mm", "Millimetres", ""),
    ("ft", "Feet", "International feet"), ("usft", "US survey feet", ""),
]


def label_color(label: str, index: int = 0) -> tuple[float, float, float, float]:
    """The display colour of a label (linear RGBA; the kind's colour of :mod:`bridgetwin_core.kinds`,
    as in the QA sheets); instances get slightly different shades."""
    base = np.array(srgb_to_linear(srgb(display_colour(label))))
    shade = 1.0 + 0.12 * (((index * 7) % 5) - 2) / 2
    r, g, b = np.clip(base * shade, 0, 1)
    return (float(r), float(g), float(b), 1.0)


def _description(help_text: str) -> str:
    return help_text[:1].upper() + help_text[1:]


def count_property(name: str):
    """The Blender property of the whole-number twinning parameter ``name`` (slices, ...), with
    the default, limits and description of :class:`TwinParameters` (a parameter whose default is
    "from the data", None, is 0 here: :func:`count_from_ui`)."""
    s = spec(TwinParameters, name)
    text = _description(s.help) + (f"; 0: {s.unset}" if s.unset else "")
    return IntProperty(name=s.label, default=count_to_ui(getattr(TWIN_DEFAULTS, name)),
                       min=int(s.ui_min), soft_max=int(s.ui_soft_max), description=text)


def max_edge_properties(update=None) -> tuple:
    """The "Adaptive hull" switch and the length (m) that stand for ``max_edge`` in Blender,
    which cannot store None (:func:`max_edge_from_ui` converts)."""
    s = spec(TwinParameters, "max_edge")
    adaptive, length = max_edge_to_ui(TWIN_DEFAULTS.max_edge)
    return (BoolProperty(name="Adaptive hull", default=adaptive,
                         description=_description(f"hull maximum edge length {s.unset}")),
            FloatProperty(name=s.label, default=length, min=s.ui_min, soft_max=s.ui_soft_max,
                          unit='LENGTH', update=update,
                          description=_description(s.help) + ", when not adaptive"))


def _prefs(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


_writing_range = False          # True while the add-on itself sets the C2C range


def _alpha_edited(self, context) -> None:
    if self.alpha > 0:              # a chosen alpha (also from a script or the batch) is used
        self.alpha_auto = False


def _range_edited(self, context) -> None:
    if not _writing_range:          # a range the user (or a script) chose is kept
        self.c2c_auto_range = False


def set_c2c_range(s, vmin: float, vmax: float) -> None:
    """Set the colour map range without turning "Fit to data" off."""
    global _writing_range
    _writing_range = True
    try:
        s.c2c_min, s.c2c_max = vmin, vmax
    finally:
        _writing_range = False


_MAX_EDGE = max_edge_properties(update=_alpha_edited)


class BridgeTwinSettings(bpy.types.PropertyGroup):
    """The BridgeTwin parameters of one scene (initialised from the add-on preferences)."""

    initialised: BoolProperty(default=False, options={'HIDDEN'})
    slices: count_property("slices")
    pier_slices: count_property("pier_slices")
    girder_slices: count_property("girder_slices")
    # max_edge, under the identifiers saved scenes have
    alpha_auto: _MAX_EDGE[0]
    alpha: _MAX_EDGE[1]
    schema: EnumProperty(name="Schema", items=SCHEMA_ITEMS, default=SCHEMA)
    c2c_auto_range: BoolProperty(name="Fit to data", default=True,
                                 description="Colour from 0 (blue) to the 95th percentile of the "
                                             "distances, rounded up (red)")
    c2c_min: FloatProperty(name="Blue at", default=MANUAL_RANGE[0], min=0.0, unit='LENGTH',
                           update=_range_edited, description="Distance shown in blue")
    c2c_max: FloatProperty(name="Red at", default=MANUAL_RANGE[1], min=0.0001, unit='LENGTH',
                           update=_range_edited, description="Distance shown in red")
    c2c_shown: BoolProperty(default=False, options={'HIDDEN'},
                            description="The points show the C2C map (the legend is drawn)")
    c2c_whole_model: BoolProperty(name="Against whole model", default=False,
                                  description="Measure each point against the whole model instead "
                                              "of its own cluster's element")
    show_slices: BoolProperty(name="Slices shown", default=False)
    units: EnumProperty(name="Units", items=UNIT_ITEMS, default=LOAD_DEFAULTS.units,
                        description="Units of the input coordinates")

    def init_from_prefs(self, context) -> None:
        """Copy the add-on preference defaults once per scene."""
        if self.initialised:
            return
        prefs = _prefs(context)
        if prefs is not None:
            # the switches after the values their update callbacks would turn off
            for key in ("slices", "pier_slices", "girder_slices", "alpha", "alpha_auto", "schema",
                        "c2c_min", "c2c_max", "c2c_auto_range"):
                setattr(self, key, getattr(prefs, key))
        self.initialised = True

    def twin_parameters(self) -> TwinParameters:
        """The scene's twinning parameters (those it does not hold at their defaults)."""
        return TwinParameters(slices=count_from_ui(int(self.slices)), pier_slices=int(self.pier_slices),
                              girder_slices=int(self.girder_slices),
                              max_edge=max_edge_from_ui(self.alpha_auto, self.alpha))

    def set_twin_parameters(self, params: TwinParameters) -> None:
        """Show ``params`` in the scene (the fields it holds; see :meth:`twin_parameters`)."""
        self.slices, self.pier_slices = count_to_ui(params.slices), params.pier_slices
        self.girder_slices = params.girder_slices
        adaptive, self.alpha = max_edge_to_ui(params.max_edge)
        self.alpha_auto = adaptive          # after the length, whose update turns it off


def settings(context_or_scene) -> BridgeTwinSettings:
    scene = getattr(context_or_scene, "scene", context_or_scene)
    return scene.bridgetwin


# ------------------------------------------------------------------------------------------------
# the model cache
# ------------------------------------------------------------------------------------------------

_CACHE: dict[int, SceneMemory] = {}


def _key(scene) -> int:
    return int(scene.session_uid)


def cache(scene) -> SceneMemory:
    """The in-memory state of ``scene`` (its ClusterSet, the model fitted from it, ...)."""
    return _CACHE.setdefault(_key(scene), SceneMemory())


def clear_cache(scene=None) -> None:
    if scene is None:
        _CACHE.clear()
    else:
        _CACHE.pop(_key(scene), None)


# ------------------------------------------------------------------------------------------------
# clusters <-> objects
# ------------------------------------------------------------------------------------------------

def objects_with_role(scene, role: str) -> list:
    return [o for o in scene.objects if o.get(P_ROLE) == role]


def cluster_objects(scene) -> list:
    """The cluster point objects of ``scene`` in import order."""
    objs = [o for o in objects_with_role(scene, "cluster") if o.type == 'MESH']
    return sorted(objs, key=lambda o: (int(o.get(P_INDEX, 0)), o.name))


def element_objects(scene) -> list:
    return [o for o in objects_with_role(scene, "element") if o.type == 'MESH']


def scene_origin(scene) -> np.ndarray:
    return np.asarray(scene.get(S_ORIGIN, (0.0, 0.0, 0.0)), dtype=np.float64).reshape(3)


def _exact_points(mesh, n: int) -> np.ndarray | None:
    """The stored float64 points (N, 3), or None when the mesh has none."""
    bits = np.empty((n, 6), dtype=np.int32)
    for axis, name in enumerate(EXACT_ATTRS):
        attr = mesh.attributes.get(name)
        if attr is None or attr.data_type != 'INT32_2D' or attr.domain != 'POINT':
            return None
        pair = np.empty(2 * n, dtype=np.int32)
        attr.data.foreach_get("value", pair)
        bits[:, 2 * axis:2 * axis + 2] = pair.reshape(n, 2)
    return bits.view(np.float64)


def object_points(obj) -> np.ndarray:
    """The object's points as float64 local bridge coordinates (N, 3): the exact stored values,
    except for points the user moved in Edit Mode (their float32 position then)."""
    mesh = obj.data
    n = len(mesh.vertices)
    pos = np.empty(n * 3, dtype=np.float32)
    mesh.attributes["position"].data.foreach_get("vector", pos)
    pos = pos.reshape(n, 3)
    pts = _exact_points(mesh, n)
    if pts is None:
        pts = pos.astype(np.float64)
    else:
        moved = np.any(pts.astype(np.float32) != pos, axis=1)
        pts[moved] = pos[moved]
    m = np.array(obj.matrix_world, dtype=np.float64)
    if not np.allclose(m, np.eye(4)):
        pts = pts @ m[:3, :3].T + m[:3, 3]
    return pts


def clusters_from_scene(scene):
    """Rebuild the scene's ClusterSet from its cluster objects (the cached one when unchanged)."""
    from bridgetwin_core.clusters import Cluster, ClusterSet
    from bridgetwin_core.errors import InputError

    objs = cluster_objects(scene)
    if not objs:
        raise InputError("the scene has no imported clusters",
                         hint="use File > Import > BridgeTwin Clusters first")
    memo = cache(scene)
    cached = memo.clusters
    clusters = [Cluster(label=str(o[P_LABEL]), name=str(o.get(P_NAME, o.name)),
                        points=object_points(o), source=str(o.get(P_SOURCE, ""))) for o in objs]
    if cached is not None and _same_clusters(cached, clusters):
        return cached
    cs = ClusterSet(clusters=clusters, origin=scene_origin(scene),
                    units=str(scene.get(S_UNITS, "m")), source=str(scene.get(S_SOURCE, "")),
                    name=str(scene.get(S_NAME, "")), identity=str(scene.get(S_IDENTITY, "")))
    memo.clusters, memo.model = cs, None
    return cs


def _same_clusters(cached, clusters) -> bool:
    if len(cached.clusters) != len(clusters):
        return False
    for a, b in zip(cached.clusters, clusters):
        if a.name != b.name or a.label != b.label or a.n_points != b.n_points:
            return False
        if not np.array_equal(a.points, b.points):
            return False
    return True


def json_safe(value):
    """numpy scalars/arrays and tuples -> plain Python for ID properties and JSON (None -> "")."""
    value = plain(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    return "" if value is None else value


def id_props(value):
    """Like :func:`json_safe` but only what ID properties hold (bools become ints, lists of
    mixed types become strings)."""
    value = json_safe(value)
    if isinstance(value, dict):
        return {k: id_props(v) for k, v in value.items()}
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, list):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return value
        if all(isinstance(v, str) for v in value):
            return ", ".join(value)
        return str(value)
    if isinstance(value, (int, float, str)):
        return value
    return str(value)


@bpy.app.handlers.persistent
def _on_load(*_args) -> None:
    """A new file: the cached models belong to scenes that no longer exist."""
    clear_cache()


classes = (BridgeTwinSettings,)


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.bridgetwin = bpy.props.PointerProperty(type=BridgeTwinSettings)
    bpy.app.handlers.load_post.append(_on_load)


def unregister():
    if _on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_on_load)
    del bpy.types.Scene.bridgetwin
    _unregister_classes()
    clear_cache()

"""bridgetwin core: labelled point clusters of a bridge -> fitted model -> IFC, meshes, evaluation.

Headless: numpy, scipy, shapely and ifcopenshell only; never Blender.  The data flows one way::

    load_clusters(path) -> ClusterSet -> twin(clusters, TwinParameters()) -> BridgeModel -> write_ifc / ...
    evaluate(ifc_path, clusters) -> the paper's C2C figures and more

The heavier entry points are imported on first use, so ``import bridgetwin_core`` stays cheap.
"""

from importlib import import_module

from .clusters import LABELS, Cluster, ClusterSet, canonical_label
from .errors import BridgeTwinError, Cancelled, FitError, InputError
from .model import BridgeModel, Element, Extrusion, Profile
from .params import LoadParameters, TwinParameters

__version__ = "0.1.0"

_LAZY = {
    "load_clusters": "loading", "read_points": "loading", "format_cluster_table": "loading",
    "twin": "fit",
    "write_ifc": "ifc",
    "model_meshes": "mesh", "element_mesh": "mesh", "extrusion_mesh": "mesh",
    "write_obj": "mesh", "write_glb": "mesh",
    "evaluate": "evaluation", "run_evaluation": "evaluation",
    "point_to_mesh_distance": "geometry", "sample_surface": "geometry",
    "list_presets": "synth", "generate": "synth",
    "load_catalogue": "catalogue",
}

__all__ = [
    "LABELS", "Cluster", "ClusterSet", "canonical_label",
    "BridgeTwinError", "Cancelled", "FitError", "InputError",
    "BridgeModel", "Element", "Extrusion", "Profile", "LoadParameters", "TwinParameters", *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

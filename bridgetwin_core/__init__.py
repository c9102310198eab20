"""bridgetwin core: labelled point clusters of a bridge -> fitted model -> IFC, meshes, evaluation.

Headless: numpy, scipy, shapely and ifcopenshell only; never Blender.
"""

from .clusters import LABELS, Cluster, ClusterSet, canonical_label
from .errors import BridgeTwinError, Cancelled, FitError, InputError
from .model import BridgeModel, Element, Extrusion, Profile

__version__ = "0.1.0"

__all__ = [
    "LABELS", "Cluster", "ClusterSet", "canonical_label",
    "BridgeTwinError", "Cancelled", "FitError", "InputError",
    "BridgeModel", "Element", "Extrusion", "Profile",
]

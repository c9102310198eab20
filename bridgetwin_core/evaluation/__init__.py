"""Evaluation of an IFC model against the real point cloud (paper section 4.3 and beyond).

``evaluate`` / ``run_evaluation`` do the whole job; the building blocks (distances, sampling, IFC
triangulation, the colour ramp) are public because the benchmark and the Blender add-on reuse them.
The point-to-mesh distance and the surface sampling live in :mod:`bridgetwin_core.geometry` (the
fitters use them too) and are re-exported here for the add-on.
"""

from ..geometry.distance import MeshDistance, point_to_mesh_distance
from ..geometry.sampling import sample_surface, triangle_areas
from .ifc_geometry import ElementMesh, IfcGeometry, MapConversion, element_label, triangulate_ifc
from .metrics import c2c_pair, distance_stats, pct_within
from .neighbours import PointIndex, nn_distance
from .pipeline import evaluate, run_evaluation
from .quadric import quadric_distance
from .report import (colour_ramp, format_summary, write_colored_ply, write_histogram_png,
                     write_json, write_report_md)

__all__ = [
    "MeshDistance", "PointIndex", "nn_distance", "point_to_mesh_distance", "quadric_distance",
    "ElementMesh", "IfcGeometry", "MapConversion", "element_label", "triangulate_ifc",
    "c2c_pair", "distance_stats", "pct_within", "evaluate", "run_evaluation",
    "colour_ramp", "format_summary", "write_colored_ply", "write_histogram_png", "write_json",
    "write_report_md", "sample_surface", "triangle_areas",
]

"""Geometry on plain arrays, below both the fitters (``fit/``) and the evaluation.

* :mod:`.axes` -- principal axes of a point set (one sign convention, documented there);
* :mod:`.polygon` -- signed shoelace area of rings;
* :mod:`.mesh` -- closed triangle meshes: polygon caps, prisms, lofts, volume, concatenation;
* :mod:`.sampling` -- triangle areas and area-weighted surface samples;
* :mod:`.distance` -- exact point-to-mesh distance (:class:`MeshDistance`);
* :mod:`.points` -- the checked (N, 3) point array, column-wise reductions;
* :mod:`.segments` -- points against line segments (nearest segment, ring clearance), compiled
  with numba where it is installed.

Nothing here knows the fitted model (:mod:`bridgetwin_core.model` imports this package for its
areas; :mod:`bridgetwin_core.mesh` turns the model's solids into these meshes).
"""

from .axes import PrincipalAxes, principal_axes, principal_axis
from .distance import MeshDistance, point_to_mesh_distance
from .mesh import concat_meshes, loft_mesh, mesh_volume, prism_mesh, triangulate_ring
from .points import as_points
from .polygon import polygon_area
from .sampling import sample_surface, triangle_areas

__all__ = [
    "PrincipalAxes", "principal_axes", "principal_axis", "MeshDistance", "point_to_mesh_distance",
    "concat_meshes", "loft_mesh", "mesh_volume", "prism_mesh", "triangulate_ring", "as_points",
    "polygon_area", "sample_surface", "triangle_areas",
]

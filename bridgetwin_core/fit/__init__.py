"""Fitters: labelled point clusters -> model elements (paper 3.4).

``twin(clusters)`` fits a whole bridge; ``fit_slab``, ``fit_piercap``, ``fit_pier`` and
``fit_girder`` fit one cluster; ``concave_hull`` is the shared outline fitter.  Every ``max_edge`` is
the concave hull's maximum boundary edge length in metres (``None`` = adaptive).
"""

from .girder import GirderContext, fit_girder
from .hull import concave_hull, fit_hull, hull_polygon
from .pier import fit_pier
from .piercap import fit_piercap
from .slab import fit_slab
from .twin import SlabContext, twin

__all__ = ["twin", "fit_slab", "fit_piercap", "fit_pier", "fit_girder", "concave_hull", "fit_hull",
           "hull_polygon", "GirderContext", "SlabContext"]

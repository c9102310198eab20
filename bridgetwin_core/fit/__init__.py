"""Fitters: labelled point clusters -> model elements (paper 3.4).

``twin(clusters)`` fits a whole bridge; ``fit_slab``, ``fit_piercap``, ``fit_pier`` and
``fit_girder`` fit one cluster; ``concave_hull`` is the shared outline fitter.  Every ``alpha`` is
the concave hull's maximum boundary edge length in metres (``None`` = adaptive).
"""

from .hull import concave_hull, fit_hull, hull_polygon
from .piercap import fit_piercap
from .slab import fit_slab
from .twin import twin

__all__ = ["twin", "fit_slab", "fit_piercap", "concave_hull", "fit_hull", "hull_polygon"]

try:  # written in parallel by another helper: optional until it exists
    from .pier import fit_pier  # noqa: F401
    __all__.append("fit_pier")
except ImportError:  # pragma: no cover
    pass
try:
    from .girder import fit_girder  # noqa: F401
    __all__.append("fit_girder")
except ImportError:  # pragma: no cover
    pass

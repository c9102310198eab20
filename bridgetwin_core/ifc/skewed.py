"""A skewed deck loft as one solid of sections square to its alignment.

IfcSectionedSolidHorizontal places every cross-section square to its directrix; a skewed deck's
fitted sections lie in its skewed cut planes (``Loft.tan_skew``).  So the loft is re-cut
(:func:`whole_sections`, on ``fit.alignment.skewed_cut``): square sections through the whole
deck, from acute corner to acute corner; where a square plane cuts an end face, the points the deck
does not reach yet lie on that face, so the one solid sweeps the skewed ends as its own faces (no
item meets another inside the deck).  Clipping square sections instead is not in the standard for
this file: IfcBooleanClippingResult's FirstOperandType admits only swept area/disc solids and other
clippings, and the Alignment-based View excludes IfcBooleanResult, IfcHalfSpaceSolid and IfcPlane
(IFC431).  When a section cannot be a clean outline the deck is written as its tessellated loft,
one closed face set (square sections inside the deck plus two end wedges would be three items
meeting on joint faces).  The deck fitter drops the points at which the cut would not be clean
(``fit.alignment._untwist_square``), so the cut written is the one it checked.

Nothing of the fitted model changes: the square sections lie on the loft's surface and end faces.
"""

from __future__ import annotations

import numpy as np

# skewed_cut is how fit.alignment checks a skewed deck's cut when it fits the loft (the points at
# which that cut would fold are dropped there): the writer uses the same one, not a second copy
from ..fit.alignment import SQUARE_TOLERANCE, skew_coordinates, skewed_cut, square_cut, square_flaw
from ..model import Alignment, Loft

__all__ = ["square_sections", "whole_sections", "loft_coordinates", "SQUARE_TOLERANCE"]


def loft_coordinates(loft: Loft) -> np.ndarray:
    """(K, M, 3) alignment coordinates (d, w, y) of the loft's points (:func:`skew_coordinates`)."""
    return skew_coordinates(loft.stations, loft.sections, loft.tan_skew)


def square_sections(loft: Loft, tol: float = SQUARE_TOLERANCE) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) square to the alignment inside the deck
    (:func:`square_cut`), or None."""
    return square_cut(loft.stations, loft.sections, loft.tan_skew, loft.key_indices, tol)


def whole_sections(loft: Loft, al: Alignment, tol: float = SQUARE_TOLERANCE
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """(stations (n,), sections (n, M, 2)) of the whole skewed deck ``loft`` along ``al`` as one
    IfcSectionedSolidHorizontal, its skewed ends swept as its own faces (:func:`skewed_cut`), or
    None when a section would not be a clean outline or a station lies off the alignment's curve
    (the directrix must carry every section)."""
    cut = skewed_cut(loft.stations, loft.sections, loft.tan_skew, loft.key_indices, tol)
    if cut is None or square_flaw(cut[1]) is not None:
        return None
    if cut[0][0] < 0.0 or cut[0][-1] > al.length:
        return None
    return cut

"""The fitted model: what the fitters produce and every writer consumes.

Plain data only (numpy arrays, floats, strings, dicts): no IFC and no Blender.  The IFC writer, the
mesh export and the Blender add-on all read a :class:`BridgeModel`; nothing is fitted twice.

Geometry convention (it maps one-to-one onto IfcExtrudedAreaSolid):

* a :class:`Profile` is a closed 2D area in its own XY plane: a polygon (counter-clockwise outer ring,
  not repeated at the end) or a circle centred on the profile origin;
* an :class:`Extrusion` places the profile with a right-handed frame (``origin``, ``x_axis``,
  ``z_axis`` in local bridge coordinates, metres) and sweeps it along ``direction`` (a unit vector
  given *in that frame*, with a positive z component; (0, 0, 1) is a right extrusion) over ``depth``
  (the length of the sweep along ``direction``).

Since IFC 4.3 a sliced component is one solid without joint faces: a :class:`Loft` through its
sections (``Element.body``; the slices stay in ``Element.solids`` for ``--deck slices`` and the
slice properties), and the deck's loft runs along an :class:`Alignment` (``BridgeModel.alignments``)
of line / arc / clothoid and constant-gradient / parabolic segments, the IfcAlignment it is written
along.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry.polygon import polygon_area
from .kinds import KINDS, IfcType


@dataclass
class Profile:
    """A closed 2D cross-section in its own XY plane (metres)."""

    kind: str                                  # "polygon" or "circle"
    points: np.ndarray | None = None           # (M, 2) CCW outer ring for polygons
    radius: float | None = None                # for circles
    name: str = ""                             # e.g. "AASHTO Type IV" for catalogue sections

    def __post_init__(self) -> None:
        if self.kind == "polygon":
            pts = np.asarray(self.points, dtype=np.float64).reshape(-1, 2)
            if len(pts) >= 2 and np.allclose(pts[0], pts[-1]):
                pts = pts[:-1]
            self.points = pts
        elif self.kind != "circle":
            raise ValueError(f"unknown profile kind {self.kind!r}")

    @property
    def area(self) -> float:
        if self.kind == "circle":
            return float(np.pi * self.radius ** 2)
        return polygon_area(self.points)


@dataclass
class Extrusion:
    """A profile swept along a straight direction: one IfcExtrudedAreaSolid."""

    profile: Profile
    origin: np.ndarray                          # (3,) placement location, local bridge frame
    x_axis: np.ndarray                          # (3,) profile X in the bridge frame (unit)
    z_axis: np.ndarray                          # (3,) placement Z in the bridge frame (unit)
    depth: float                                # sweep length along `direction`
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # in placement frame

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)
        z = np.asarray(self.z_axis, dtype=np.float64).reshape(3)
        z = z / np.linalg.norm(z)
        x = np.asarray(self.x_axis, dtype=np.float64).reshape(3)
        x = x - np.dot(x, z) * z                 # make x exactly orthogonal to z
        self.z_axis = z
        self.x_axis = x / np.linalg.norm(x)
        d = np.asarray(self.direction, dtype=np.float64).reshape(3)
        self.direction = d / np.linalg.norm(d)
        self.depth = float(self.depth)

    @property
    def y_axis(self) -> np.ndarray:
        return np.cross(self.z_axis, self.x_axis)

    @property
    def rotation(self) -> np.ndarray:
        """3x3 matrix whose columns are the placement axes in the bridge frame."""
        return np.column_stack([self.x_axis, self.y_axis, self.z_axis])

    def to_world(self, local_xyz: np.ndarray) -> np.ndarray:
        """Placement-frame coordinates -> bridge frame."""
        return np.asarray(local_xyz) @ self.rotation.T + self.origin

    @property
    def sweep(self) -> np.ndarray:
        """The sweep vector (direction * depth) in the bridge frame."""
        return self.rotation @ (self.direction * self.depth)


@dataclass
class Element:
    """One bridge component: the deck slab, a pier, a pier cap or a girder.

    ``solids`` holds one extrusion per slice (a single one for pier caps, cylinders and matched
    girders); ``slice_properties`` one dict per solid (empty when the element is not sliced).
    ``psets`` are element-level property sets: {"Pset_CylinderProperties": {"Diameter": 1.2, ...}}.
    """

    kind: str                                   # a label of kinds.KINDS
    name: str                                   # e.g. "pier_2"
    cluster: str                                # name of the cluster it was fitted to
    solids: list[Extrusion]
    slice_properties: list[dict[str, Any]] = field(default_factory=list)
    psets: dict[str, dict[str, Any]] = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)   # e.g. "girder_catalogue_fallback"
    body: "Loft | None" = None                  # the one gap-free solid of a sliced element

    @property
    def ifc_type(self) -> IfcType:
        """The element's IFC4X3 class and type (:mod:`.kinds`; the writer picks per schema)."""
        return KINDS[self.kind].ifc_type()

    @property
    def ifc_class(self) -> str:
        return self.ifc_type.ifc_class

    @property
    def predefined_type(self) -> str:
        return self.ifc_type.predefined_type

    @property
    def object_type(self) -> str | None:
        return self.ifc_type.object_type


@dataclass(frozen=True)
class ChosenParameter:
    """What one element's fit took for a run parameter: the user's value (``source`` "user") or
    the one its data called for ("data", the parameter was None), and why (``reason``)."""

    element: str
    parameter: str                              # a TwinParameters field name
    value: Any
    source: str                                 # "user" or "data"
    reason: str


@dataclass
class BridgeModel:
    """A fitted bridge: elements in the local frame, the origin shift, and how it was made."""

    elements: list[Element]
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))   # global = local + origin
    name: str = "Bridge"
    source: str = ""                            # the input it was fitted from
    identity: str = ""                          # digest of the input's content (GlobalId key)
    parameters: dict[str, Any] = field(default_factory=dict)          # TwinParameters.to_dict()
    timings: dict[str, float] = field(default_factory=dict)           # seconds per stage
    warnings: list[str] = field(default_factory=list)
    alignments: list["Alignment"] = field(default_factory=list)       # one per deck slab
    chosen: list[ChosenParameter] = field(default_factory=list)       # what the fits took, and why

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)

    def by_kind(self, kind: str) -> list[Element]:
        return [e for e in self.elements if e.kind == kind]


# --------------------------------------------------------------------------------------------------
# one solid through sections, and the alignment a deck is swept along

@dataclass
class Loft:
    """A solid lofted through K cross-sections of M corresponding points each (no joint faces).

    ``rings[k, i]`` is point i of section k in the bridge frame (metres); point i of consecutive
    sections are joined by straight lines (ruled faces), so every section needs the same count.
    ``sections[k]`` is the same outline in its own section plane (x, y), counter-clockwise; it
    triangulates the end caps.  A deck loft along an :class:`Alignment` also has ``stations`` (K,),
    the distance along the alignment of each section (x = offset left, y = height above the
    alignment), and ``keys``, the indices of the fitted sections (the others only follow the
    alignment's curvature between them).  ``tan_skew`` is tan(skew) of skewed end faces (each
    section then lies in a cut plane along s = station + x tan_skew / sqrt(1 + tan_skew^2)).
    """

    rings: np.ndarray                            # (K, M, 3) float64
    sections: np.ndarray                         # (K, M, 2) float64
    stations: np.ndarray | None = None           # (K,) distance along the alignment
    alignment: str = ""                          # name of the BridgeModel alignment
    keys: np.ndarray | None = None               # (J,) int indices of the fitted sections
    tan_skew: float = 0.0

    @property
    def key_indices(self) -> np.ndarray:
        return np.arange(len(self.rings)) if self.keys is None else np.asarray(self.keys)


@dataclass
class HorizontalSegment:
    """One IfcAlignmentHorizontalSegment: LINE, CIRCULARARC or CLOTHOID (curvature linear in length).

    Curvatures are 1/m, positive turning left (counter-clockwise), 0 on a line.
    """

    kind: str                                    # "LINE", "CIRCULARARC", "CLOTHOID"
    start: np.ndarray                            # (2,) plan start point, local frame
    direction: float                             # start heading, radians CCW from +x
    start_curvature: float
    end_curvature: float
    length: float

    def heading(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        k0, k1 = self.start_curvature, self.end_curvature
        return self.direction + k0 * t + 0.5 * (k1 - k0) / self.length * t * t

    def point(self, t) -> np.ndarray:
        """Plan points (N, 2) at distances ``t`` (N,) from the segment start (Gauss-Legendre)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        x, w = np.polynomial.legendre.leggauss(12)
        u = 0.5 * (x + 1.0)[None, :] * t[:, None]               # (N, 12) nodes on [0, t]
        th = self.heading(u)
        half = 0.5 * t[:, None]
        return self.start + np.column_stack([(np.cos(th) * w * half).sum(axis=1),
                                             (np.sin(th) * w * half).sum(axis=1)])


@dataclass
class VerticalSegment:
    """One IfcAlignmentVerticalSegment: CONSTANTGRADIENT or PARABOLICARC (gradient linear in
    horizontal length); distances are horizontal lengths along the alignment (m)."""

    kind: str                                    # "CONSTANTGRADIENT", "PARABOLICARC"
    start: float                                 # StartDistAlong
    length: float                                # HorizontalLength
    start_height: float
    start_gradient: float
    end_gradient: float

    def height(self, d) -> np.ndarray:
        t = np.asarray(d, dtype=np.float64) - self.start
        g0, g1 = self.start_gradient, self.end_gradient
        return self.start_height + g0 * t + 0.5 * (g1 - g0) / self.length * t * t


@dataclass
class Alignment:
    """A deck alignment as IFC 4.3 layouts (fitted to the slab fitter's alignment).

    Distances ``d`` run from 0 at the start; ``start_station`` is the station there (the
    IfcReferent).  Residuals are the layouts' distance to the curve they were fitted to (m).
    Cant is kept in the cross-sections (their crossfall), so there is no cant layout.
    """

    name: str
    horizontal: list[HorizontalSegment]
    vertical: list[VerticalSegment]
    start_station: float = 0.0
    residuals: dict[str, float] = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(sum(s.length for s in self.horizontal))

    def _which(self, d: np.ndarray, segs) -> tuple[np.ndarray, np.ndarray]:
        starts = np.cumsum([0.0] + [s.length for s in segs[:-1]]) if segs is self.horizontal \
            else np.array([s.start for s in segs])
        k = np.clip(np.searchsorted(starts, d, side="right") - 1, 0, len(segs) - 1)
        return k, d - starts[k]

    def point_xy(self, d) -> np.ndarray:
        """Plan points (N, 2) at distances ``d`` (N,) (extrapolated along the end segments)."""
        d = np.atleast_1d(np.asarray(d, dtype=np.float64))
        k, t = self._which(d, self.horizontal)
        out = np.empty((len(d), 2))
        for j in np.unique(k):
            out[k == j] = self.horizontal[j].point(t[k == j])
        return out

    def heading(self, d) -> np.ndarray:
        d = np.atleast_1d(np.asarray(d, dtype=np.float64))
        k, t = self._which(d, self.horizontal)
        return np.array([self.horizontal[j].heading(tt) for j, tt in zip(k, t)], dtype=np.float64)

    def z(self, d) -> np.ndarray:
        d = np.atleast_1d(np.asarray(d, dtype=np.float64))
        k, _ = self._which(d, self.vertical)
        return np.array([self.vertical[j].height(dd) for j, dd in zip(k, d)], dtype=np.float64)

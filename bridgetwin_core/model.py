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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Element kinds and the IFC entity / predefined type each becomes.
ELEMENT_KINDS = {
    "slab": ("IfcSlab", "USERDEFINED", "DECK"),
    "piercap": ("IfcBeam", "PIERCAP", None),
    "pier": ("IfcColumn", "PIERSTEM", None),
    "girder": ("IfcBeam", "GIRDER_SEGMENT", None),
}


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
        x, y = self.points[:, 0], self.points[:, 1]
        return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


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

    kind: str                                   # key of ELEMENT_KINDS
    name: str                                   # e.g. "pier_2"
    cluster: str                                # name of the cluster it was fitted to
    solids: list[Extrusion]
    slice_properties: list[dict[str, Any]] = field(default_factory=list)
    psets: dict[str, dict[str, Any]] = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)   # e.g. "girder_catalogue_fallback"

    @property
    def ifc_class(self) -> str:
        return ELEMENT_KINDS[self.kind][0]

    @property
    def predefined_type(self) -> str:
        return ELEMENT_KINDS[self.kind][1]

    @property
    def object_type(self) -> str | None:
        return ELEMENT_KINDS[self.kind][2]


@dataclass
class BridgeModel:
    """A fitted bridge: elements in the local frame, the origin shift, and how it was made."""

    elements: list[Element]
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))   # global = local + origin
    name: str = "Bridge"
    source: str = ""                            # the input it was fitted from
    identity: str = ""                          # digest of the input's content (GlobalId key)
    parameters: dict[str, Any] = field(default_factory=dict)          # slices, alpha, ...
    timings: dict[str, float] = field(default_factory=dict)           # seconds per stage
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)

    def by_kind(self, kind: str) -> list[Element]:
        return [e for e in self.elements if e.kind == kind]

"""The component kinds the method fits: one table of everything that is declared per kind.

Each :class:`ComponentKind` says how the kind is spelled in inputs (its label and the aliases the
loaders accept), what it becomes in IFC for each schema (class, predefined type, object type; of the
whole element and of one of its slices), which IfcBridgePart holds it, the names of its property
sets, its display colour (QA sheets, Blender) and the LAS class a labelled cloud written by this
project gives it.  The loaders and their hints, the fitters' property sets, the IFC writer, the IFC
reader of the evaluation, the QA sheets, the add-on and the benchmark read this table instead of
keeping lists of their own.

:data:`KINDS` is in fitting order (slab, piercap, pier, girder): later fitters use what earlier ones
found (the deck soffit caps the piers, the caps seat the girders), and clusters, elements and the
IFC are written in this order too.

How to add a kind (an abutment, say):

1. add one entry to the table (``_TABLE`` below, read as :data:`KINDS`), at its place in the
   fitting order::

       ComponentKind(
           label="abutment", aliases=("abut", "end_support"), part=SUBSTRUCTURE,
           ifc={IFC4X3: IfcTypes(element=IfcType("IfcWall", "USERDEFINED", "ABUTMENT"),
                                 slice=IfcType("IfcWall", "USERDEFINED", "ABUTMENT_SLICE")),
                IFC4: IfcTypes(element=IfcType("IfcWall", "USERDEFINED", "ABUTMENT"),
                               slice=IfcType("IfcWall", "USERDEFINED", "ABUTMENT_SLICE"))},
           element_pset="Pset_AbutmentProperties", slice_pset="BridgeTwin_AbutmentSlice",
           colour="#b5894a", las_class=68),

   and remove its name from :data:`NOT_FITTED` (``tests/test_kinds.py`` checks the entry against
   ifcopenshell's schemas and the rest of the table);
2. write its fitter (``fit/abutment.py``: a :class:`~bridgetwin_core.model.Element` of kind
   ``"abutment"`` from a :class:`~bridgetwin_core.clusters.Cluster`) and call it from
   :func:`bridgetwin_core.fit.twin` in the table's order.

Plain data only: this module imports nothing of the project, so every layer may read it.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

__all__ = ["IFC4X3", "IFC4", "IfcType", "IfcTypes", "BridgePart", "ComponentKind", "KINDS", "LABELS",
           "BRIDGE_PARTS", "SUPERSTRUCTURE", "SUBSTRUCTURE", "NOT_FITTED", "OTHER_COLOUR", "display_colour",
           "label_aliases", "canonical_label", "label_of_ifc", "example_mapping", "srgb", "srgb_to_linear"]

IFC4X3 = "IFC4X3_ADD2"
IFC4 = "IFC4"


@dataclass(frozen=True)
class IfcType:
    """What one element becomes in one schema: ``IfcBeam`` with PredefinedType ``PIERCAP``; a
    USERDEFINED type names itself in ``object_type`` (IfcSlab USERDEFINED "DECK")."""

    ifc_class: str
    predefined_type: str
    object_type: str | None = None

    @property
    def type_name(self) -> str:
        """The type a reader sees: the ObjectType of a USERDEFINED type, else the predefined type
        (as ``ifcopenshell.util.element.get_predefined_type`` reports it)."""
        return self.object_type if self.predefined_type == "USERDEFINED" else self.predefined_type


@dataclass(frozen=True)
class IfcTypes:
    """The IFC type of a whole element and of one slice of a sliced element, in one schema."""

    element: IfcType
    slice: IfcType


@dataclass(frozen=True)
class BridgePart:
    """One IfcBridgePart of the spatial structure (IFC4X3; IFC4 has no bridge parts and records the
    part in ``BridgeTwin_Element.BridgePart``)."""

    predefined_type: str            # IfcBridgePartTypeEnum, also the BridgePart property value
    name: str                       # the part's Name
    usage: str                      # IfcBridgePart.UsageType (IfcFacilityUsageEnum)


SUPERSTRUCTURE = BridgePart("SUPERSTRUCTURE", "Superstructure", "LONGITUDINAL")
SUBSTRUCTURE = BridgePart("SUBSTRUCTURE", "Substructure", "VERTICAL")
#: The bridge parts, in the order they are written under the IfcBridge.
BRIDGE_PARTS = (SUPERSTRUCTURE, SUBSTRUCTURE)


@dataclass(frozen=True)
class ComponentKind:
    """One kind of bridge component (see the module docstring for how to add one)."""

    label: str                      # canonical label: cluster label and Element.kind
    aliases: tuple[str, ...]        # further spellings of the label in file names and label maps
    part: BridgePart                # the IfcBridgePart that contains its elements
    ifc: Mapping[str, IfcTypes]     # schema (IFC4X3, IFC4) -> its IFC types there
    element_pset: str               # the fitter's main property set on every element of the kind
    slice_pset: str                 # the IFC property set of each slice (BridgeTwin_ prefix, PSE001)
    colour: str                     # display colour, sRGB hex (QA sheets; Blender gets it linear)
    las_class: int                  # LAS 1.4 user class (64..255) of a labelled cloud we write

    def __post_init__(self) -> None:
        object.__setattr__(self, "ifc", MappingProxyType(dict(self.ifc)))

    def ifc_type(self, schema: str = IFC4X3, *, is_slice: bool = False) -> IfcType:
        """The IFC type of an element (or of one slice) of this kind in ``schema``."""
        types = self.ifc[schema]
        return types.slice if is_slice else types.element

    @property
    def spellings(self) -> tuple[str, ...]:
        """The label and its aliases: every spelling a loader accepts (any case; ``-``, `` `` and
        ``_`` alike, and ``_`` may be left out)."""
        return (self.label, *self.aliases)


def _both_schemas(element: IfcType, slice_: IfcType) -> dict[str, IfcTypes]:
    """The types of a kind in both schemas, IFC4 encoding them the one way IFC4 can: IFC4 lacks the
    bridge predefined types (PIERCAP, PIERSTEM, DECK, ...), so there they are USERDEFINED with the
    IFC4X3 name in ObjectType."""
    def ifc4(t: IfcType) -> IfcType:
        return IfcType(t.ifc_class, "USERDEFINED", t.type_name)
    return {IFC4X3: IfcTypes(element, slice_), IFC4: IfcTypes(ifc4(element), ifc4(slice_))}


_TABLE = {k.label: k for k in (
    ComponentKind(
        label="slab", aliases=("deck", "deck_slab"), part=SUPERSTRUCTURE,
        ifc=_both_schemas(IfcType("IfcSlab", "USERDEFINED", "DECK"),
                          IfcType("IfcSlab", "USERDEFINED", "DECK_SLICE")),
        element_pset="Pset_SlabProperties", slice_pset="BridgeTwin_SlabSlice",
        colour="#4a6fb5", las_class=64),
    ComponentKind(
        label="piercap", aliases=("pier_cap", "cap", "crosshead"), part=SUBSTRUCTURE,
        ifc=_both_schemas(IfcType("IfcBeam", "PIERCAP"), IfcType("IfcBeam", "PIERCAP")),
        element_pset="Pset_PierCapProperties", slice_pset="BridgeTwin_PierCapSlice",
        colour="#e07b1a", las_class=65),
    ComponentKind(
        label="pier", aliases=("column", "pierstem"), part=SUBSTRUCTURE,
        ifc=_both_schemas(IfcType("IfcColumn", "PIERSTEM"), IfcType("IfcColumn", "PIERSTEM_SEGMENT")),
        element_pset="Pset_PierShape", slice_pset="BridgeTwin_PierSlice",
        colour="#2f9e4f", las_class=66),
    ComponentKind(
        label="girder", aliases=("beam",), part=SUPERSTRUCTURE,
        ifc=_both_schemas(IfcType("IfcBeam", "GIRDER_SEGMENT"), IfcType("IfcBeam", "GIRDER_SEGMENT")),
        element_pset="Pset_GirderProperties", slice_pset="BridgeTwin_GirderSlice",
        colour="#9b4db3", las_class=67),
)}
#: label -> kind, in fitting order (slab, piercap, pier, girder); read-only.
KINDS: Mapping[str, ComponentKind] = MappingProxyType(_TABLE)

#: The labels the method fits, in fitting order.
LABELS = tuple(KINDS)

#: Class names a label mapping may use for points that are not fitted (listed as skipped).  A name
#: that is neither one of these nor a label alias is a typo until proven otherwise: an error.
NOT_FITTED = ("abutment", "parapet", "barrier", "railing", "bearing", "wingwall",
              "ground", "terrain", "vegetation", "noise", "other", "unclassified", "ignore")

#: Display colour of points and elements of no fitted kind.
OTHER_COLOUR = "#888888"


def display_colour(label: str) -> str:
    """The sRGB hex display colour of ``label``: its kind's, :data:`OTHER_COLOUR` for the rest."""
    return KINDS[label].colour if label in KINDS else OTHER_COLOUR


def label_aliases() -> dict[str, str]:
    """Every accepted spelling (lower case, ``_`` kept and left out) -> canonical label."""
    out: dict[str, str] = {}
    for k in KINDS.values():
        for s in k.spellings:
            out[s] = k.label
            out[s.replace("_", "")] = k.label
    return out


_ALIASES = label_aliases()


def canonical_label(text: str) -> str | None:
    """The canonical label for ``text`` (a label or alias, any case), or None when it is not one we
    fit."""
    key = text.strip().lower().replace("-", "_").replace(" ", "_")
    if key in _ALIASES:
        return _ALIASES[key]
    return _ALIASES.get(key.replace("_", ""))


def example_mapping() -> str:
    """A label mapping naming every kind, for hints: ``1=slab,2=piercap,3=pier,4=girder``."""
    return ",".join(f"{i}={label}" for i, label in enumerate(LABELS, start=1))


def label_of_ifc(is_a: Callable[[str], bool], type_name: str) -> str | None:
    """The kind label of an IFC element from its class test (``element.is_a``, so subclasses such as
    IFC4's IfcBeamStandardCase count) and its type name (the predefined type, or the ObjectType of
    a USERDEFINED one); None when no kind matches.

    A class and type of the table (element or slice, either schema) names its kind; failing that, a
    class that only one kind uses names that kind (an IfcSlab of any type is the deck slab); failing
    that, a class of the table whose type is a label alias names that label (an IfcBeam "BEAM" is a
    girder).
    """
    type_name = (type_name or "").upper()
    by_class: dict[str, set[str]] = {}
    for k in KINDS.values():
        for types in k.ifc.values():
            for t in (types.element, types.slice):
                if is_a(t.ifc_class) and t.type_name == type_name:
                    return k.label
                by_class.setdefault(t.ifc_class, set()).add(k.label)
    classes = [cls for cls in by_class if is_a(cls)]
    for cls in classes:
        if len(by_class[cls]) == 1:
            return next(iter(by_class[cls]))
    return canonical_label(type_name) if classes and type_name else None


def srgb(colour: str) -> tuple[float, float, float]:
    """``"#rrggbb"`` as sRGB floats in [0, 1]."""
    h = colour.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


def srgb_to_linear(rgb: tuple[float, float, float]) -> tuple[float, float, float]:
    """sRGB floats -> linear RGB (the IEC 61966-2-1 curve), what Blender's colour attributes hold."""
    return tuple(c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb)

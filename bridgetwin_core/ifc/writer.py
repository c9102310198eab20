"""Write a fitted :class:`~bridgetwin_core.model.BridgeModel` as IFC (IFC4X3_ADD2 or IFC4).

Structure (IFC4X3_ADD2)::

    IfcProject  (SI units: metre, m2, m3, radian; IfcMapConversion + IfcProjectedCRS on its context;
     |           psets BridgeTwin_Model and BridgeTwin_Parameters)
     +- IfcSite
         +- IfcBridge                       PredefinedType GIRDER when there are girders, else NOTDEFINED
             +- IfcBridgePart SUPERSTRUCTURE   UsageType LONGITUDINAL  contains: deck slab, girders
             +- IfcBridgePart SUBSTRUCTURE     UsageType VERTICAL      contains: pier caps, piers

Every element is one IFC element of its class (IfcSlab USERDEFINED "DECK", IfcBeam PIERCAP,
IfcBeam GIRDER_SEGMENT, IfcColumn PIERSTEM) with the element property sets from ``Element.psets`` and
a ``BridgeTwin_Element`` set (cluster, kind, bridge part, solid count, flags).  A single-solid element
carries its IfcExtrudedAreaSolid itself.  A sliced element (two or more solids) carries no geometry:
each slice is its own element of the same class (IfcSlab USERDEFINED "DECK_SLICE", IfcColumn
PIERSTEM_SEGMENT, IfcBeam PIERCAP / GIRDER_SEGMENT) with its own solid and slice property set
(``Pset_SlabSliceProperties``, ``Pset_PierSliceProperties``, ...; the paper's Figure 6), aggregated
under the element with one IfcRelAggregates.  So every slice is selectable and queryable on its own.

IFC4 has no IfcBridge/IfcBridgePart and fewer predefined types.  The closest valid IFC4 encoding used
here: IfcProject > IfcSite (ObjectType "BRIDGE", the bridge itself), every element contained directly in
the site, the bridge part recorded in ``BridgeTwin_Element.BridgePart``, and every predefined type
written as USERDEFINED with the IFC4X3 name in ObjectType ("DECK", "PIERCAP", "GIRDER_SEGMENT",
"PIERSTEM", and for slices "DECK_SLICE", "PIERSTEM_SEGMENT").

Geometry: IfcExtrudedAreaSolid over IfcArbitraryClosedProfileDef (an IfcIndexedPolyCurve on an
IfcCartesianPointList2D, closed by its IfcLineIndex) or IfcCircleProfileDef; Position is an
IfcAxis2Placement3D from ``Extrusion.origin/z_axis/x_axis``, ExtrudedDirection ``Extrusion.direction``,
Depth ``Extrusion.depth``.  All placements are identities, so IFC world coordinates are the model's
local frame; the origin shift is the IfcMapConversion (Eastings/Northings/OrthogonalHeight).

Relationships are written one per parent with all children at once (containment, aggregation,
material), directly with ``file.create_entity`` in model order: the ifcopenshell API re-appends to
relationships per call (superlinear) and collects children in sets (nondeterministic order).  The
project, units, contexts, spatial elements, material and georeferencing use ``ifcopenshell.api``.
GlobalIds are uuid5s of (the input's content identity, element name, slice index, role); see
:mod:`.guids`.  The file is built in memory, then written to a temporary file beside
the target and moved into place: a failed run leaves no file behind.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import shapely

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.alignment
import ifcopenshell.api.context
import ifcopenshell.api.georeference
import ifcopenshell.api.material
import ifcopenshell.api.root
import ifcopenshell.api.unit

from .. import __version__
from ..errors import InputError
from ..files import atomic_target
from ..mesh import element_mesh, loft_mesh, profile_ring
from ..kinds import BRIDGE_PARTS, KINDS
from ..model import Alignment, BridgeModel, Element, Extrusion
from ..params import DECK, SCHEMA
from ..progress import ProgressCallback, report
from .guids import GuidMaker
from .skewed import whole_sections

__all__ = ["SCHEMAS", "write_ifc", "build_ifc"]

#: Schemas :func:`write_ifc` writes.
SCHEMAS = ("IFC4X3_ADD2", "IFC4")
_SCHEMA_ALIASES = {"IFC4X3_ADD2": "IFC4X3_ADD2", "IFC4X3": "IFC4X3_ADD2", "IFC4": "IFC4"}

STAGE = "writing IFC"

ALIGNMENT_PSET = "BridgeTwin_AlignmentFit"
#: How the deck is written: one IfcSectionedSolidHorizontal along its IfcAlignment, or the paper's
#: stacked extrusions (one element per slice).
DECK_MODES = ("sectioned", "slices")
#: Header view definitions (buildingSMART rule IFC432 accepts these two for IFC4X3).
VIEW_ALIGNMENT = "Alignment-basedView"
VIEW_REFERENCE = "ReferenceView"
ELEMENT_PSET = "BridgeTwin_Element"
MODEL_PSET = "BridgeTwin_Model"
PARAMETERS_PSET = "BridgeTwin_Parameters"

_LENGTH_WORDS = ("length", "depth", "width", "height", "diameter", "radius", "thickness", "elevation",
                 "span", "position", "origin", "centre", "center", "offset", "distance")


# --------------------------------------------------------------------------------------------------
# checking the model

def _check_schema(schema: str) -> str:
    key = str(schema).strip().upper()
    if key not in _SCHEMA_ALIASES:
        raise InputError(f"unsupported IFC schema {schema!r}",
                         hint=f"use one of {', '.join(SCHEMAS)}")
    return _SCHEMA_ALIASES[key]


def _finite(a) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, dtype=np.float64))))


def _check_solid(el: Element, k: int, ext: Extrusion) -> np.ndarray | None:
    """Check one solid; the CCW polygon ring to write (None for circles)."""
    where = f"element {el.name!r}, solid {k}"
    if not isinstance(ext, Extrusion):
        raise InputError(f"solid is a {type(ext).__name__}, not an Extrusion", where=where)
    for field in ("origin", "x_axis", "z_axis", "direction"):
        if not _finite(getattr(ext, field)):
            raise InputError(f"Extrusion.{field} is not finite", where=where,
                             hint="the fit produced NaN or infinity; refit this cluster")
    if not (math.isfinite(ext.depth) and ext.depth > 0):
        raise InputError(f"Extrusion.depth is {ext.depth!r}", where=where,
                         hint="a solid needs a positive, finite depth")
    if abs(ext.direction[2]) < 1e-9:
        raise InputError("Extrusion.direction lies in the profile plane", where=where,
                         hint="the sweep direction needs a non-zero z component")
    try:
        ring = profile_ring(ext.profile)
    except InputError as err:
        raise InputError(err.message, where=where, hint=err.hint) from None
    if ext.profile.kind == "circle":
        return None
    if len(ring) > 3 and not shapely.is_valid(shapely.Polygon(ring)):
        reason = shapely.is_valid_reason(shapely.Polygon(ring))
        raise InputError(f"the polygon profile is not a simple polygon ({reason})", where=where,
                         hint="the outline crosses itself; simplify or refit it")
    return ring


def _check_model(model: BridgeModel) -> list[list[np.ndarray | None]]:
    if not isinstance(model, BridgeModel):
        raise InputError(f"write_ifc needs a BridgeModel, got {type(model).__name__}")
    if not _finite(model.origin):
        raise InputError(f"the model origin {model.origin.tolist()} is not finite",
                         where=f"model {model.name!r}")
    rings = []
    for el in model.elements:
        if el.kind not in KINDS:
            raise InputError(f"unknown element kind {el.kind!r}", where=f"element {el.name!r}",
                             hint=f"use one of {', '.join(KINDS)}")
        if el.slice_properties and len(el.slice_properties) != len(el.solids):
            raise InputError(f"{len(el.slice_properties)} slice property sets for {len(el.solids)} "
                             "solids", where=f"element {el.name!r}",
                             hint="give one dict per solid, or none")
        rings.append([_check_solid(el, k, ext) for k, ext in enumerate(el.solids)])
        body = el.body
        if body is not None and (not _finite(body.rings) or body.rings.ndim != 3 or len(body.rings) < 2
                                 or body.sections.shape[:2] != body.rings.shape[:2]):
            raise InputError("the element's loft is degenerate or not finite", where=f"element {el.name!r}",
                             hint="the fit produced NaN or infinity; refit this cluster")
    return rings


# --------------------------------------------------------------------------------------------------
# property values

def pset_name(name: str) -> str:
    """The IFC name of a model property set: ``Pset_`` is reserved for buildingSMART's standard sets
    (rule PSE001) and none of the fitters' sets is one, so ``Pset_SlabProperties`` is written as
    ``BridgeTwin_Slab`` and ``Pset_PierShape`` as ``BridgeTwin_PierShape``."""
    name = str(name)
    if not name.startswith("Pset_"):
        return name
    core = name[5:]
    if core.endswith("Properties") and len(core) > len("Properties"):
        core = core[: -len("Properties")]
    return "BridgeTwin_" + core


def _measure(name: str, value: float) -> str:
    low = name.lower()
    if low.endswith("area"):
        return "IfcAreaMeasure"
    if low.endswith("volume"):
        return "IfcVolumeMeasure"
    if any(low.endswith(w) for w in _LENGTH_WORDS):
        return "IfcLengthMeasure"
    return "IfcReal"


def _scalar(f: ifcopenshell.file, name: str, v: Any, text_type: str | None = None):
    """An IFC value for a scalar, or None when it cannot be stored (NaN, None); strings are
    ``text_type`` when given (one type for a whole list: IfcPropertyListValue.WR31)."""
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return f.create_entity("IfcBoolean", bool(v))
    if isinstance(v, (int, np.integer)):
        return f.create_entity("IfcInteger", int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return f.create_entity(_measure(name, v), v) if math.isfinite(v) else None
    text = str(v)
    return f.create_entity(text_type or ("IfcLabel" if len(text) <= 255 else "IfcText"), text)


def _property(f: ifcopenshell.file, name: str, v: Any):
    name = str(name)
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, dict):
        text = json.dumps(v, sort_keys=True, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
        return f.create_entity("IfcPropertySingleValue", Name=name, NominalValue=f.create_entity("IfcText", text))
    if isinstance(v, (list, tuple)):
        flat = [x for x in (np.asarray(v, dtype=object).reshape(-1).tolist() if v else []) if x is not None]
        # IfcPropertyListValue.WR31: every value of one type
        if all(isinstance(x, (bool, np.bool_)) for x in flat):
            pass
        elif all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                 for x in flat):
            if not all(isinstance(x, (int, np.integer)) for x in flat):
                flat = [float(x) for x in flat]
        else:
            flat = [str(x) for x in flat]
        text_type = "IfcText" if any(isinstance(x, str) and len(x) > 255 for x in flat) else None
        values = [x for x in (_scalar(f, name, x, text_type) for x in flat) if x is not None]
        return f.create_entity("IfcPropertyListValue", Name=name, ListValues=values or None)
    return f.create_entity("IfcPropertySingleValue", Name=name, NominalValue=_scalar(f, name, v))


# --------------------------------------------------------------------------------------------------
# the builder

class _Builder:
    def __init__(self, model: BridgeModel, schema: str, crs_name: str | None, deck: str = DECK):
        self.model = model
        self.schema = schema
        self.ifc4x3 = schema != "IFC4"
        # IFC4 has no alignment: the paper's slices there
        self.sectioned = self.ifc4x3 and deck == "sectioned"
        self.curves: dict[str, Any] = {}
        self.fallback = None
        self.crs_name = crs_name
        self.f = ifcopenshell.file(schema=schema)
        self.guid = GuidMaker.for_model(model)
        self._directions: dict[tuple, Any] = {}
        self._profiles: dict[tuple, Any] = {}
        self.material_products: list = []

    # small geometry helpers ---------------------------------------------------------------------
    def direction(self, v) -> Any:
        key = tuple(float(x) for x in v)
        d = self._directions.get(key)
        if d is None:
            d = self._directions[key] = self.f.create_entity("IfcDirection", DirectionRatios=key)
        return d

    def point(self, v) -> Any:
        return self.f.create_entity("IfcCartesianPoint", Coordinates=tuple(float(x) for x in v))

    def profile(self, ext: Extrusion, ring: np.ndarray | None, default_name: str):
        prof = ext.profile
        name = prof.name or default_name
        if ring is None:
            key = ("circle", prof.name, float(prof.radius))
        else:
            key = ("polygon", prof.name, ring.tobytes()) if prof.name else None
        if key is not None and key in self._profiles:
            return self._profiles[key]
        f = self.f
        if ring is None:
            p = f.create_entity("IfcCircleProfileDef", ProfileType="AREA", ProfileName=name,
                                Radius=float(prof.radius))
        else:
            pts = f.create_entity("IfcCartesianPointList2D", CoordList=[tuple(r) for r in ring.tolist()])
            seg = f.create_entity("IfcLineIndex", tuple(range(1, len(ring) + 1)) + (1,))
            curve = f.create_entity("IfcIndexedPolyCurve", Points=pts, Segments=[seg], SelfIntersect=False)
            p = f.create_entity("IfcArbitraryClosedProfileDef", ProfileType="AREA", ProfileName=name,
                                OuterCurve=curve)
        if key is not None:
            self._profiles[key] = p
        return p

    def shape(self, ext: Extrusion, ring, default_name: str):
        f = self.f
        position = f.create_entity("IfcAxis2Placement3D", Location=self.point(ext.origin),
                                   Axis=self.direction(ext.z_axis), RefDirection=self.direction(ext.x_axis))
        solid = f.create_entity("IfcExtrudedAreaSolid", SweptArea=self.profile(ext, ring, default_name),
                                Position=position, ExtrudedDirection=self.direction(ext.direction),
                                Depth=float(ext.depth))
        rep = f.create_entity("IfcShapeRepresentation", ContextOfItems=self.body,
                              RepresentationIdentifier="Body", RepresentationType="SweptSolid",
                              Items=[solid])
        return f.create_entity("IfcProductDefinitionShape", Representations=[rep])

    def tessellation(self, verts: np.ndarray, faces: np.ndarray):
        """An IfcTriangulatedFaceSet of a closed mesh (vertices (n, 3) m, faces (m, 3) 0-based)."""
        f = self.f
        pts = f.create_entity("IfcCartesianPointList3D", CoordList=[tuple(v) for v in verts.tolist()])
        return f.create_entity("IfcTriangulatedFaceSet", Coordinates=pts, Closed=True,
                               CoordIndex=[tuple(t) for t in (faces + 1).tolist()])

    def representation(self, identifier: str, kind: str, *items):
        context = self.body
        if identifier == "Body-FallBack":
            # its own subcontext, so a consumer that builds the Body (context "Body") gets one shape
            if self.fallback is None:
                self.fallback = ifcopenshell.api.context.add_context(
                    self.f, context_type="Model", context_identifier="Body-FallBack",
                    target_view="MODEL_VIEW", parent=self.context)
            context = self.fallback
        return self.f.create_entity("IfcShapeRepresentation", ContextOfItems=context,
                                    RepresentationIdentifier=identifier, RepresentationType=kind,
                                    Items=list(items))

    def sectioned_solid(self, el: Element, curve, stations: np.ndarray, sections: np.ndarray):
        """An IfcSectionedSolidHorizontal along ``curve`` through ``sections`` (n, M, 2: offset left,
        height above the alignment) standing square to it at distances ``stations`` (n,)."""
        f = self.f
        profiles, positions = [], []
        for j, (station, ring) in enumerate(zip(stations, sections)):
            pts = f.create_entity("IfcCartesianPointList2D", CoordList=[tuple(r) for r in ring.tolist()])
            seg = f.create_entity("IfcLineIndex", tuple(range(1, len(ring) + 1)) + (1,))
            outline = f.create_entity("IfcIndexedPolyCurve", Points=pts, Segments=[seg], SelfIntersect=False)
            profiles.append(f.create_entity("IfcArbitraryClosedProfileDef", ProfileType="AREA",
                                            ProfileName=f"{el.name} section {j}", OuterCurve=outline))
            where = f.create_entity("IfcPointByDistanceExpression", BasisCurve=curve,
                                    DistanceAlong=f.create_entity("IfcLengthMeasure", float(station)))
            positions.append(f.create_entity("IfcAxis2PlacementLinear", Location=where))
        return f.create_entity("IfcSectionedSolidHorizontal", Directrix=curve, CrossSections=profiles,
                               CrossSectionPositions=positions)

    def deck_body(self, el: Element, curve) -> tuple[str, list] | None:
        """(RepresentationType, items) of the deck loft along ``curve``: its fitted sections as one
        IfcSectionedSolidHorizontal; a skewed deck's fitted sections lie in its skewed cut planes,
        which that solid cannot place (its sections stand square to the directrix), so it is the
        loft re-cut square to the alignment through the whole deck, its skewed ends swept as its
        faces (:func:`.skewed.whole_sections`), or None when those sections would not be clean
        outlines.  The deck is then its tessellated loft, one closed IfcTriangulatedFaceSet: a
        square-cut solid plus two end wedges would be three items meeting on two joint faces
        inside the deck (counted by every surface sample), and a Body's items are not one solid."""
        body = el.body
        if not body.tan_skew:
            keys = body.key_indices
            return "AdvancedSweptSolid", [self.sectioned_solid(el, curve, body.stations[keys],
                                                               body.sections[keys])]
        al = next(a for a in self.model.alignments if a.name == body.alignment)
        whole = whole_sections(body, al)
        if whole is None:
            return None
        return "AdvancedSweptSolid", [self.sectioned_solid(el, curve, *whole)]

    def body_shape(self, el: Element, ring) -> Any:
        """The one solid of ``el`` for the Alignment-based View: the deck along its alignment as an
        IfcSectionedSolidHorizontal (:meth:`deck_body`) with a tessellated Body-FallBack, everything
        else tessellated (the view admits no extruded solids or circle profiles)."""
        body = el.body
        if body is None:
            if not el.solids:
                return None
            mesh = element_mesh(el)        # a hand-made model's slices, without a loft
        else:
            mesh = loft_mesh(body)
        curve = self.curves.get(body.alignment) if body is not None and body.stations is not None else None
        solid = self.deck_body(el, curve) if curve is not None else None
        if solid is not None:
            reps = [self.representation("Body", solid[0], *solid[1]),
                    self.representation("Body-FallBack", "Tessellation", self.tessellation(*mesh))]
        else:
            reps = [self.representation("Body", "Tessellation", self.tessellation(*mesh))]
        return self.f.create_entity("IfcProductDefinitionShape", Representations=reps)

    def alignment(self, index: int, al: Alignment) -> None:
        """One IfcAlignment (horizontal + vertical layouts, their IfcCompositeCurve and
        IfcGradientCurve, a stationing referent at its start) aggregated to the project."""
        f, api = self.f, ifcopenshell.api.alignment
        first_new = max((e.id() for e in f), default=0)
        entity = api.create(f, al.name, include_vertical=True)
        horizontal, vertical = api.get_horizontal_layout(entity), api.get_vertical_layout(entity)
        radius = (lambda k: 1.0 / k if k else 0.0)
        for seg in al.horizontal:
            api.create_layout_segment(f, horizontal, f.create_entity(
                "IfcAlignmentHorizontalSegment", StartPoint=self.point(seg.start),
                StartDirection=float(seg.direction), StartRadiusOfCurvature=radius(seg.start_curvature),
                EndRadiusOfCurvature=radius(seg.end_curvature), SegmentLength=float(seg.length),
                PredefinedType=seg.kind))
        for seg in al.vertical:
            bend = seg.end_gradient - seg.start_gradient
            api.create_layout_segment(f, vertical, f.create_entity(
                "IfcAlignmentVerticalSegment", StartDistAlong=float(seg.start),
                HorizontalLength=float(seg.length), StartHeight=float(seg.start_height),
                StartGradient=float(seg.start_gradient), EndGradient=float(seg.end_gradient),
                RadiusOfCurvature=float(seg.length / bend) if seg.kind == "PARABOLICARC" and bend else None,
                PredefinedType=seg.kind))
        referent = api.add_stationing_referent(f, name=f"{al.start_station:.3f}", alignment=entity,
                                               distance_along=0.0, station=float(al.start_station))
        if referent.ObjectPlacement.is_a("IfcLinearPlacement"):
            referent.ObjectPlacement.PlacementRelTo = entity.ObjectPlacement
        # the API makes random GlobalIds: the same model must always get the same ones
        roots = sorted((e for e in f.by_type("IfcRoot") if e.id() > first_new), key=lambda e: e.id())
        for n, e in enumerate(roots):
            e.GlobalId = self.guid("alignment", index, al.name, n)
        self.pset(entity, ALIGNMENT_PSET, dict(al.residuals, StartStation=al.start_station,
                                               Cant="kept in the deck cross-sections (crossfall)"),
                  "alignment", index)
        self.curves[al.name] = api.get_curve(entity)

    def placement(self, relative_to) -> Any:
        return self.f.create_entity("IfcLocalPlacement", PlacementRelTo=relative_to,
                                    RelativePlacement=self.identity)

    # relationships ------------------------------------------------------------------------------
    def pset(self, obj, name: str, props: dict[str, Any], *key) -> None:
        props = {k: v for k, v in props.items() if v is not None}
        if not props:
            return
        f = self.f
        values = [_property(f, k, v) for k, v in props.items()]
        ps = f.create_entity("IfcPropertySet", GlobalId=self.guid(*key, "pset", name), Name=name,
                             HasProperties=values)
        f.create_entity("IfcRelDefinesByProperties", GlobalId=self.guid(*key, "defines", name),
                        RelatedObjects=[obj], RelatingPropertyDefinition=ps)

    def aggregate(self, parent, children: list, *key) -> None:
        if children:
            self.f.create_entity("IfcRelAggregates", GlobalId=self.guid(*key, "aggregates"),
                                 RelatingObject=parent, RelatedObjects=children)

    def contain(self, structure, elements: list, *key) -> None:
        if elements:
            self.f.create_entity("IfcRelContainedInSpatialStructure", GlobalId=self.guid(*key, "contains"),
                                 RelatedElements=elements, RelatingStructure=structure)

    def spatial(self, ifc_class: str, name: str, *key, predefined_type: str | None = None, **attrs):
        e = ifcopenshell.api.root.create_entity(self.f, ifc_class=ifc_class, name=name,
                                                predefined_type=predefined_type)
        e.GlobalId = self.guid(*key)
        for k, v in attrs.items():
            setattr(e, k, v)
        return e

    # the file -----------------------------------------------------------------------------------
    def header(self, path: Path) -> None:
        h = self.f.header
        view = (VIEW_ALIGNMENT if self.sectioned else VIEW_REFERENCE) if self.ifc4x3 else "DesignTransferView"
        h.file_description.description = (f"ViewDefinition [{view}]",)
        h.file_name.name = path.name
        epoch = os.environ.get("SOURCE_DATE_EPOCH")
        when = (_dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch and epoch.isdigit()
                else _dt.datetime.now(_dt.timezone.utc))
        h.file_name.time_stamp = when.replace(microsecond=0).isoformat()
        h.file_name.author = ("",)
        h.file_name.organization = ("",)
        h.file_name.preprocessor_version = f"IfcOpenShell {ifcopenshell.version}"
        h.file_name.originating_system = f"bridgetwin {__version__}"
        h.file_name.authorization = ""

    def project(self) -> None:
        f, model = self.f, self.model
        self.project_entity = project = self.spatial("IfcProject", model.name or "Bridge", "project")
        units = [ifcopenshell.api.unit.add_si_unit(f, unit_type=t)
                 for t in ("LENGTHUNIT", "AREAUNIT", "VOLUMEUNIT", "PLANEANGLEUNIT")]
        assignment = ifcopenshell.api.unit.assign_unit(f, units=units)
        assignment.Units = units          # the API collects them in a set: keep our order (same bytes)
        self.metre = units[0]
        self.context = ifcopenshell.api.context.add_context(f, context_type="Model")
        self.body = ifcopenshell.api.context.add_context(
            f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW",
            parent=self.context)
        if self.sectioned:         # the alignment API's curves go here, not into a second context
            ifcopenshell.api.context.add_context(f, context_type="Model", context_identifier="Axis",
                                                 target_view="MODEL_VIEW", parent=self.context)
        self.identity = f.create_entity("IfcAxis2Placement3D", Location=self.point((0.0, 0.0, 0.0)))
        self.georeference()
        info = {
            "Name": model.name, "Source": model.source or None,
            "Origin": [float(x) for x in model.origin],
            "ElementCount": len(model.elements),
            "SolidCount": sum(len(e.solids) for e in model.elements),
            "Software": f"bridgetwin {__version__}",
            "Warnings": list(model.warnings) or None,
        }
        self.pset(project, MODEL_PSET, info, "project")
        self.pset(project, PARAMETERS_PSET, dict(model.parameters), "project")
        if self.sectioned:
            for i, al in enumerate(model.alignments):
                self.alignment(i, al)

    def georeference(self) -> None:
        f, model = self.f, self.model
        name = self.crs_name or str(model.parameters.get("crs") or "") or "unknown"
        ifcopenshell.api.georeference.add_georeferencing(f, ifc_class="IfcMapConversion", name=name)
        e, n, h = (float(x) for x in model.origin)
        ifcopenshell.api.georeference.edit_georeferencing(
            f,
            projected_crs={"Name": name, "MapUnit": self.metre,
                           "Description": "coordinate system of the input point clouds"
                           + ("" if name != "unknown" else " (not given)")},
            coordinate_operation={"Eastings": e, "Northings": n, "OrthogonalHeight": h,
                                  "XAxisAbscissa": 1.0, "XAxisOrdinate": 0.0, "Scale": 1.0})

    def structure(self) -> dict[str, Any]:
        """The spatial structure; returns bridge part (or "SITE") -> its spatial element."""
        model = self.model
        site = self.spatial("IfcSite", "Site", "site", CompositionType="ELEMENT")
        site.ObjectPlacement = self.placement(None)
        self.aggregate(self.project_entity, [site], "project")
        if not self.ifc4x3:
            site.Name = model.name or "Bridge"
            site.ObjectType = "BRIDGE"
            site.Description = "bridge (IFC4 has no IfcBridge; elements are contained in the site)"
            return {"SITE": site}
        kinds = {e.kind for e in model.elements}
        bridge = self.spatial("IfcBridge", model.name or "Bridge", "bridge",
                              predefined_type="GIRDER" if "girder" in kinds else "NOTDEFINED",
                              CompositionType="ELEMENT")
        bridge.ObjectPlacement = self.placement(site.ObjectPlacement)
        self.aggregate(site, [bridge], "site")
        parts = {}
        for part in BRIDGE_PARTS:
            if not any(KINDS[k].part == part for k in kinds):
                continue
            p = self.spatial("IfcBridgePart", part.name, "bridgepart", part.predefined_type,
                             predefined_type=part.predefined_type, UsageType=part.usage)
            p.ObjectPlacement = self.placement(bridge.ObjectPlacement)
            parts[part.predefined_type] = p
        self.aggregate(bridge, list(parts.values()), "bridge")
        return parts

    def element_entity(self, el: Element, key: tuple, name: str, placement, *, is_slice: bool,
                       shape=None, description: str | None = None):
        t = KINDS[el.kind].ifc_type(self.schema, is_slice=is_slice)
        e = self.f.create_entity(t.ifc_class, GlobalId=self.guid(*key), Name=name,
                                 Description=description, ObjectType=t.object_type,
                                 ObjectPlacement=placement, Representation=shape,
                                 PredefinedType=t.predefined_type)
        self.material_products.append(e)
        return e

    def whole_element(self, el: Element, rings: list, container, unique: str) -> Any:
        """``el`` as one element with one solid; a sliced element keeps one slice property set per
        slice (``BridgeTwin_SlabSlice_003``: slice 3, station ``Station`` .. ``StationEnd``)."""
        key = ("element", unique)
        kind = KINDS[el.kind]
        placement = self.placement(container.ObjectPlacement)
        n = len(el.solids)
        entity = self.element_entity(el, key, el.name, placement, is_slice=False,
                                     shape=self.body_shape(el, rings[0] if rings else None))
        for pset_name_, props in el.psets.items():
            self.pset(entity, pset_name(pset_name_), dict(props), *key)
        self.pset(entity, ELEMENT_PSET, {
            "Cluster": el.cluster, "Kind": el.kind, "BridgePart": kind.part.predefined_type,
            "SolidCount": 1 if n else 0, "Sliced": n >= 2, "SliceCount": n if n >= 2 else None,
            "Flags": list(el.flags) or None}, *key)
        if n == 1 and el.slice_properties:
            self.pset(entity, kind.slice_pset, self.slice_props(el, 0, rings[0]), *key)
        elif n >= 2 and el.slice_properties:
            for k in range(n):
                self.pset(entity, f"{kind.slice_pset}_{k:03d}", self.slice_props(el, k, rings[k]), *key)
        return entity

    def element(self, el: Element, rings: list, container, unique: str) -> Any:
        if self.sectioned:
            return self.whole_element(el, rings, container, unique)
        key = ("element", unique)
        placement = self.placement(container.ObjectPlacement)
        n = len(el.solids)
        sliced = n >= 2
        shape = None if sliced or n == 0 else self.shape(el.solids[0], rings[0], el.name)
        entity = self.element_entity(el, key, el.name, placement, is_slice=False, shape=shape)
        for name, props in el.psets.items():
            self.pset(entity, pset_name(name), dict(props), *key)
        kind = KINDS[el.kind]
        part = kind.part.predefined_type
        self.pset(entity, ELEMENT_PSET, {
            "Cluster": el.cluster, "Kind": el.kind, "BridgePart": part, "SolidCount": n,
            "Sliced": sliced, "Flags": list(el.flags) or None}, *key)
        if n == 1 and el.slice_properties:
            self.pset(entity, kind.slice_pset, self.slice_props(el, 0, rings[0]), *key)
        if sliced:
            slices = []
            for k, (ext, ring) in enumerate(zip(el.solids, rings)):
                skey = key + ("slice", k)
                sname = f"{el.name}/slice_{k:03d}"
                s = self.element_entity(el, skey, sname, self.placement(placement), is_slice=True,
                                        shape=self.shape(ext, ring, sname),
                                        description=f"slice {k + 1} of {n} of {el.name}")
                self.pset(s, kind.slice_pset, self.slice_props(el, k, ring), *skey)
                slices.append(s)
            self.aggregate(entity, slices, *key)
        return entity

    @staticmethod
    def slice_props(el: Element, k: int, ring) -> dict[str, Any]:
        ext = el.solids[k]
        props: dict[str, Any] = {"SliceIndex": k}
        props.update(el.slice_properties[k] if el.slice_properties else {})
        if "CrossSectionArea" not in props:
            props["CrossSectionArea"] = float(ext.profile.area) if ring is None else \
                float(shapely.area(shapely.Polygon(ring)))
        props.setdefault("SweepLength", float(ext.depth))
        return props

    def build(self, rings: list, progress: ProgressCallback | None) -> ifcopenshell.file:
        self.project()
        containers = self.structure()
        members: dict[str, list] = {k: [] for k in containers}
        total = max(1, sum(max(1, len(e.solids)) for e in self.model.elements))
        done = 0
        names = Counter()
        next_report = 0.0
        for el, el_rings in zip(self.model.elements, rings):
            names[el.name] += 1
            unique = el.name if names[el.name] == 1 else f"{el.name}#{names[el.name]}"
            part = KINDS[el.kind].part.predefined_type if self.ifc4x3 else "SITE"
            members[part].append(self.element(el, el_rings, containers[part], unique))
            done += max(1, len(el.solids))
            if done / total >= next_report:
                report(progress, STAGE, 0.9 * done / total)
                next_report = done / total + 0.02
        for part, elements in members.items():
            self.contain(containers[part], elements, "container", part)
        if self.material_products:
            mat = ifcopenshell.api.material.add_material(self.f, name="Concrete", category="concrete")
            self.f.create_entity("IfcRelAssociatesMaterial", GlobalId=self.guid("material"),
                                 RelatedObjects=self.material_products, RelatingMaterial=mat)
        return self.f


def check_crs(crs_name: str | None) -> str | None:
    if crs_name is None:
        return None
    text = str(crs_name).strip()
    auth, _, code = text.partition(":")
    if not (auth.isalpha() and code.isdigit()):
        raise InputError(f"CRS {crs_name!r} is not of the form AUTHORITY:CODE",
                         hint="name the projected CRS of the input coordinates, e.g. EPSG:25832")
    return f"{auth.upper()}:{code}"


def build_ifc(model: BridgeModel, *, schema: str = SCHEMA, progress: ProgressCallback | None = None,
              crs_name: str | None = None, file_name: str = "bridge.ifc",
              deck: str = DECK) -> ifcopenshell.file:
    """The IFC file of ``model`` in memory (see :func:`write_ifc`)."""
    schema = _check_schema(schema)
    if deck not in DECK_MODES:
        raise InputError(f"unknown deck representation {deck!r}", hint=f"use one of {', '.join(DECK_MODES)}")
    crs_name = check_crs(crs_name)
    rings = _check_model(model)
    report(progress, STAGE, 0.0)
    b = _Builder(model, schema, crs_name, deck)
    b.header(Path(file_name))
    return b.build(rings, progress)


def write_ifc(model: BridgeModel, path, *, schema: str = SCHEMA,
              progress: ProgressCallback | None = None, crs_name: str | None = None,
              deck: str = DECK) -> Path:
    """Write ``model`` as an IFC file at ``path`` (atomically) and return the path.

    ``schema`` is "IFC4X3_ADD2" (IfcBridge > IfcBridgePart) or "IFC4" (closest IFC4 encoding, see the
    module docstring); anything else raises :class:`InputError`, as does a model with non-finite or
    degenerate geometry (naming the element and solid).  ``crs_name`` names the IfcProjectedCRS (default
    ``model.parameters["crs"]`` or "unknown"); the IfcMapConversion always carries ``model.origin``.
    ``progress(stage, fraction)`` is called with stage "writing IFC"; it may raise Cancelled.
    ``deck`` is "sectioned" (IFC4X3: every component one solid, the deck an
    IfcSectionedSolidHorizontal along its IfcAlignment; Alignment-based View) or "slices" (the
    paper's stacked extrusions, one element per slice; Reference View, no alignment).
    """
    path = Path(path)
    f = build_ifc(model, schema=schema, progress=progress, crs_name=crs_name, file_name=path.name,
                  deck=deck)
    report(progress, STAGE, 0.95)
    with atomic_target(path, what="IFC file") as tmp:
        try:
            f.write(str(tmp))
        except OSError as err:
            raise InputError(f"cannot write the IFC file: {err.strerror or err}", where=str(path),
                             hint="check the folder is writable and the disk is not full") from None
    report(progress, STAGE, 1.0)
    return path

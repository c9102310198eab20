"""The component-kind registry: complete and consistent against ifcopenshell's own schemas, and the
one table the loaders, the IFC writer and the IFC reader of the evaluation follow (real files
written with every kind, validated and read back)."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

import ifcopenshell
import ifcopenshell.ifcopenshell_wrapper as wrapper
import ifcopenshell.util.element
import ifcopenshell.validate

from bridgetwin_core import kinds
from bridgetwin_core.checks import CONVENTION
from bridgetwin_core.clusters import LABEL_ALIASES, canonical_label
from bridgetwin_core.evaluation.ifc_geometry import element_label
from bridgetwin_core.ifc import SCHEMAS, write_ifc
from bridgetwin_core.kinds import KINDS, LABELS, NOT_FITTED, IfcType, IfcTypes, label_of_ifc
from bridgetwin_core.model import BridgeModel, Element, Extrusion, Profile


def _entity(schema: str, name: str):
    return wrapper.schema_by_name(schema).declaration_by_name(name)


def _is_subtype(entity, ancestor: str) -> bool:
    while entity is not None:
        if entity.name() == ancestor:
            return True
        entity = entity.supertype()
    return False


def _enum(schema: str, entity: str, attribute: str) -> tuple[str, ...]:
    """The items of the enumeration an entity's attribute takes (per ifcopenshell's schema)."""
    attr = next(a for a in _entity(schema, entity).all_attributes() if a.name() == attribute)
    t = attr.type_of_attribute()
    while not hasattr(t, "enumeration_items"):
        t = t.declared_type()
    return tuple(t.enumeration_items())


def _all_types():
    for k in KINDS.values():
        for schema in SCHEMAS:
            for is_slice in (False, True):
                yield k, schema, is_slice, k.ifc_type(schema, is_slice=is_slice)


def test_every_kind_has_a_valid_ifc_type_in_every_schema_written():
    for k, schema, is_slice, t in _all_types():
        where = f"{k.label} {schema} {'slice' if is_slice else 'element'}"
        entity = _entity(schema, t.ifc_class)
        assert not entity.is_abstract() and _is_subtype(entity, "IfcElement"), where
        assert t.predefined_type in _enum(schema, t.ifc_class, "PredefinedType"), where
        # a USERDEFINED type names itself in ObjectType (IFC's rule CorrectPredefinedType), and a
        # listed type needs none
        assert bool(t.object_type) == (t.predefined_type == "USERDEFINED"), where
        assert re.fullmatch(r"[A-Z][A-Z0-9_]*", t.type_name), where


def test_bridge_parts_are_valid_ifc4x3():
    parts = _enum(kinds.IFC4X3, "IfcBridgePart", "PredefinedType")
    usages = _enum(kinds.IFC4X3, "IfcBridgePart", "UsageType")
    assert len({p.predefined_type for p in kinds.BRIDGE_PARTS}) == len(kinds.BRIDGE_PARTS)
    for p in kinds.BRIDGE_PARTS:
        assert p.predefined_type in parts and p.usage in usages and p.name
    assert {k.part for k in KINDS.values()} <= set(kinds.BRIDGE_PARTS)


def test_names_codes_and_colours_are_unique_and_well_formed():
    table = list(KINDS.values())
    assert list(KINDS) == [k.label for k in table] == list(LABELS)
    for field in ("element_pset", "slice_pset", "colour", "las_class"):
        values = [getattr(k, field) for k in table]
        assert len(set(values)) == len(values), field
    for k in table:
        assert re.fullmatch(r"#[0-9a-f]{6}", k.colour), k.label
        assert k.colour != kinds.OTHER_COLOUR
        assert 64 <= k.las_class <= 255, k.label          # LAS 1.4 user-definable classes
        assert k.slice_pset.startswith("BridgeTwin_")        # PSE001 reserves Pset_ for buildingSMART
        assert k.element_pset.startswith(("Pset_", "BridgeTwin_"))
    # one display colour per kind, readably far apart (sRGB distance)
    rgb = np.array([kinds.srgb(k.colour) for k in table] + [kinds.srgb(kinds.OTHER_COLOUR)])
    d = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1)
    assert d[np.triu_indices(len(rgb), 1)].min() > 0.2


def test_spellings_name_one_kind_each_and_none_is_not_fitted():
    owners: dict[str, set[str]] = {}
    for k in KINDS.values():
        for s in k.spellings:
            owners.setdefault(s.replace("_", ""), set()).add(k.label)
    assert all(len(v) == 1 for v in owners.values()), owners
    assert not set(owners) & {n.replace("_", "") for n in NOT_FITTED}
    for k in KINDS.values():
        for s in k.spellings:
            for text in (s, s.upper(), s.replace("_", "-"), s.replace("_", " "), s.replace("_", "")):
                assert canonical_label(text) == k.label, text
    assert set(LABEL_ALIASES.values()) == set(LABELS)
    assert canonical_label("abutment") is None
    for k in KINDS.values():                 # what a user is told lists every kind and spelling
        assert all(s in CONVENTION for s in k.spellings)


def test_the_reverse_map_inverts_the_forward_one():
    for k, schema, is_slice, t in _all_types():
        f = ifcopenshell.file(schema=schema)
        e = f.create_entity(t.ifc_class, GlobalId=ifcopenshell.guid.new(), PredefinedType=t.predefined_type,
                            ObjectType=t.object_type)
        assert label_of_ifc(e.is_a, ifcopenshell.util.element.get_predefined_type(e)) == k.label
        assert element_label(e) == k.label
    # other files' elements: a class one kind owns names it; a shared class needs a type
    new = ifcopenshell.file(schema="IFC4").create_entity
    assert element_label(new("IfcSlabStandardCase", PredefinedType="FLOOR")) == "slab"
    assert element_label(new("IfcBeam", PredefinedType="USERDEFINED", ObjectType="Beam")) == "girder"
    assert element_label(new("IfcBeam", PredefinedType="LINTEL")) == "IfcBeam"
    assert element_label(new("IfcWall", PredefinedType="USERDEFINED", ObjectType="PIER")) == "IfcWall"


# --------------------------------------------------------------------------------------------------
# real files: one element per kind, written and read back


def _box(x: float, z: float, depth: float) -> Extrusion:
    ring = np.array([[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]])
    return Extrusion(Profile("polygon", ring), origin=[x, 0.0, z], x_axis=[1, 0, 0], z_axis=[0, 0, 1],
                     depth=depth)


def _model(labels) -> BridgeModel:
    """One sliced (three-solid) and one single-solid element of each label, in the given order."""
    elements = []
    for i, label in enumerate(labels):
        stack = [_box(3.0 * i, 1.0 * k, 1.0) for k in range(3)]
        props = [{"CrossSectionArea": 0.8, "Elevation": 1.0 * k} for k in range(3)]
        elements.append(Element(label, f"{label}_sliced", f"{label}_sliced", stack, props,
                                {"Pset_TestProperties": {"Height": 3.0}}))
        elements.append(Element(label, f"{label}_one", f"{label}_one", [_box(3.0 * i, 5.0, 2.0)],
                                [{"CrossSectionArea": 0.8}], {}))
    return BridgeModel(elements, origin=[500000.0, 4000000.0, 100.0], name="kinds", identity="kinds-test")


def _check_file(path, schema: str, deck: str, labels=LABELS) -> None:
    f = ifcopenshell.open(str(path))
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(f, logger)        # schema: classes, enums, attributes
    assert not logger.statements, logger.statements[:3]
    sliced_deck = schema == "IFC4" or deck == "slices"
    seen = []
    for e in sorted(f.by_type("IfcElement"), key=lambda e: e.id()):
        parent = ifcopenshell.util.element.get_aggregate(e)
        is_slice = parent is not None and parent.is_a("IfcElement")
        top = parent if is_slice else e
        psets = ifcopenshell.util.element.get_psets(top)
        k = KINDS[psets["BridgeTwin_Element"]["Kind"]]
        t = k.ifc_type(schema, is_slice=is_slice)
        assert (e.is_a(), e.PredefinedType, e.ObjectType) == (t.ifc_class, t.predefined_type, t.object_type)
        assert element_label(e) == k.label
        assert psets["BridgeTwin_Element"]["BridgePart"] == k.part.predefined_type
        own = ifcopenshell.util.element.get_psets(e)
        if is_slice:
            assert k.slice_pset in own
            continue
        seen.append(k.label)
        container = ifcopenshell.util.element.get_container(e)
        if schema == kinds.IFC4X3:
            assert container.is_a("IfcBridgePart") and container.PredefinedType == k.part.predefined_type
            assert container.UsageType == k.part.usage and container.Name == k.part.name
        else:
            assert container.is_a("IfcSite")
        if e.Name.endswith("_sliced"):
            assert len(ifcopenshell.util.element.get_parts(e) or []) == (3 if sliced_deck else 0)
            # one numbered set per slice on the whole element, or one set on each slice element
            assert k.slice_pset not in own and (f"{k.slice_pset}_002" in own) == (not sliced_deck)
        else:
            assert k.slice_pset in own
    # elements come out in model order
    assert seen == [lab for lab in labels for _ in (0, 1)]
    if schema == kinds.IFC4X3:
        bridge = f.by_type("IfcBridge")[0]
        order = [p.PredefinedType for rel in bridge.IsDecomposedBy for p in rel.RelatedObjects]
        assert order == [p.predefined_type for p in kinds.BRIDGE_PARTS]


@pytest.mark.parametrize("schema,deck", [("IFC4X3_ADD2", "sectioned"), ("IFC4X3_ADD2", "slices"),
                                         ("IFC4", "slices")])
def test_written_ifc_classes_types_parts_and_psets_follow_the_registry(tmp_path, schema, deck):
    path = write_ifc(_model(LABELS), tmp_path / f"kinds_{schema}_{deck}.ifc", schema=schema, deck=deck)
    _check_file(path, schema, deck)


def test_a_new_table_entry_is_written_and_read_back_without_other_edits(tmp_path, monkeypatch):
    """An abutment added to the table alone: the writer places and types it, the evaluation's IFC
    reader names it, from the table."""
    pier = KINDS["pier"]
    wall = IfcType("IfcWall", "USERDEFINED", "ABUTMENT")
    slice_ = IfcType("IfcWall", "USERDEFINED", "ABUTMENT_SLICE")
    abutment = replace(pier, label="abutment", aliases=("abut",),
                       ifc={kinds.IFC4X3: IfcTypes(wall, slice_), kinds.IFC4: IfcTypes(wall, slice_)},
                       element_pset="Pset_AbutmentProperties", slice_pset="BridgeTwin_AbutmentSlice",
                       colour="#b5894a", las_class=68)
    monkeypatch.setitem(kinds._TABLE, "abutment", abutment)
    labels = (*LABELS, "abutment")
    for schema, deck in (("IFC4X3_ADD2", "sectioned"), ("IFC4", "slices")):
        path = write_ifc(_model(labels), tmp_path / f"abutment_{schema}.ifc", schema=schema, deck=deck)
        _check_file(path, schema, deck, labels)
        walls = ifcopenshell.open(str(path)).by_type("IfcWall")
        assert walls and {element_label(w) for w in walls} == {"abutment"}

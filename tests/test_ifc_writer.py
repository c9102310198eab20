"""The IFC writer: real files written, validated with ifcopenshell (EXPRESS rules), re-read and
triangulated with ifcopenshell.geom, compared with the model's own meshes."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

import ifcopenshell
import ifcopenshell.geom
import ifcopenshell.util.element
import ifcopenshell.validate

from bridgetwin_core.catalogue import get_section
from bridgetwin_core.errors import Cancelled, InputError
from bridgetwin_core.ifc import SCHEMAS, read_ifc_summary, write_ifc
from bridgetwin_core.geometry import mesh_volume
from bridgetwin_core.mesh import extrusion_mesh
from bridgetwin_core.model import BridgeModel, Element, Extrusion, Profile

ORIGIN = [512345.0, 4312678.0, 120.0]
# deck section with cantilevers and two downstands (non-convex), counter-clockwise, y up
DECK = np.array([[-6, 0], [-6, -0.25], [-4, -0.35], [-3.5, -1.2], [-2.5, -1.2], [-2.2, -0.4], [2.2, -0.4],
                 [2.5, -1.2], [3.5, -1.2], [4, -0.35], [6, -0.25], [6, 0]], dtype=float)


def deck_element(n: int, length: float = 2.0) -> Element:
    """A curved deck of ``n`` oblique slices, each with its own (scaled) section and properties."""
    solids, props = [], []
    for k in range(n):
        ang = 0.02 * k
        t = np.array([np.cos(ang), np.sin(ang), 0.0])             # along the deck: placement z
        left = np.array([-np.sin(ang), np.cos(ang), 0.0])          # profile x; profile y = z x x = up
        scale = 1.0 + 0.01 * (k % 7)
        solids.append(Extrusion(Profile("polygon", DECK * scale), origin=[k * length, 0.002 * k * k, 8 + 0.01 * k],
                                x_axis=left, z_axis=t, depth=length, direction=[0.0, 0.05, 1.0]))
        props.append({"CrossSectionArea": float(Profile("polygon", DECK * scale).area), "Length": length,
                      "Orientation": [float(t[0]), float(t[1]), 0.0], "Vertices": len(DECK)})
    return Element("slab", "deck_slab", "slab_0", solids, props, {}, ["slab_gap_filled"])


def make_model(source: str = "scans/bridge.las") -> BridgeModel:
    cylinder = Element("pier", "pier_1", "pier_1",
                       [Extrusion(Profile("circle", radius=0.6), [10, 0, 0], [1, 0, 0], [0, 0, 1], 6.8,
                                  direction=[0.02, 0.0, 1.0])], [],
                       {"BridgeTwin_Cylinder": {"Position": [10.0, 0.0, 0.0], "Direction": [0.02, 0, 1],
                                                    "Diameter": 1.2, "Length": 6.8}})
    box = [Extrusion(Profile("polygon", np.array([[-1.5, -0.6], [1.5, -0.6], [1.5, 0.6], [-1.5, 0.6]])
                             * (1 - 0.05 * k)), [20, 0, 1.36 * k], [1, 0, 0], [0, 0, 1], 1.36) for k in range(5)]
    stacked = Element("pier", "pier_2", "pier_2", box,
                      [{"CrossSectionArea": float(s.profile.area), "Elevation": 1.36 * k} for k, s in enumerate(box)],
                      {"BridgeTwin_PierShape": {"ShapeGroup": "quadrilateral", "ThinnessRatio": 16.2}})
    cap = Element("piercap", "piercap_2", "piercap_2",
                  [Extrusion(Profile("polygon", [[-5, -0.8], [5, -0.8], [5.5, 0.8], [-5.5, 0.8], [-5, 0.4]]),
                             [20, 0, 6.8], [1, 0, 0], [0, 0, 1], 1.2)], [],
                  {"BridgeTwin_PierCap": {"Height": 1.2, "Width": 11.0}})
    sec = get_section("AASHTO Type IV")
    girder = Element("girder", "girder_1", "girder_1",
                     [Extrusion(Profile("polygon", sec.profile, name=sec.name), [0, 2, 7.0], [0, 1, 0], [1, 0, 0],
                                20.0, direction=[0, 0.1, 1])], [],
                     {"BridgeTwin_Girder": {"GirderType": sec.name, "Length": 20.0, "Slope": 0.0}},
                     ["girder_catalogue_fallback"])
    return BridgeModel([deck_element(20), cylinder, stacked, cap, girder], origin=ORIGIN, name="Test bridge",
                       source=source, parameters={"slices": 20, "alpha": 0.05, "crs": "EPSG:25830"},
                       timings={"fit": 1.2345}, warnings=["pier_3 skipped: too few points"])


@pytest.fixture(scope="module")
def model():
    return make_model()


@pytest.fixture(scope="module")
def written(model, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ifc")
    return {s: write_ifc(model, folder / f"bridge_{s}.ifc", schema=s, deck="slices") for s in SCHEMAS}


@pytest.fixture(scope="module")
def opened(written):
    return {s: ifcopenshell.open(str(p)) for s, p in written.items()}


@pytest.fixture(scope="module")
def validation(written):
    """ifcopenshell's validator with EXPRESS rules, once per schema for the whole module."""
    out = {}
    for s, p in written.items():
        log = ifcopenshell.validate.json_logger()
        ifcopenshell.validate.validate(str(p), log, express_rules=True)
        out[s] = log.statements
    return out


def solid_name(el: Element, k: int) -> str:
    return el.name if len(el.solids) == 1 else f"{el.name}/slice_{k:03d}"


# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("schema", SCHEMAS)
def test_validates_with_zero_errors(validation, opened, schema):
    assert validation[schema] == []
    assert opened[schema].schema_identifier == schema


def test_ifc4x3_spatial_structure_classes_and_types(opened, written, model):
    f = opened["IFC4X3_ADD2"]
    (project,) = f.by_type("IfcProject")
    (site,) = f.by_type("IfcSite")
    (bridge,) = f.by_type("IfcBridge")
    assert ifcopenshell.util.element.get_aggregate(site) == project
    assert ifcopenshell.util.element.get_aggregate(bridge) == site
    assert bridge.PredefinedType == "GIRDER"
    parts = {p.PredefinedType: p for p in f.by_type("IfcBridgePart")}
    assert set(parts) == {"SUPERSTRUCTURE", "SUBSTRUCTURE"}
    assert parts["SUPERSTRUCTURE"].UsageType == "LONGITUDINAL" and parts["SUBSTRUCTURE"].UsageType == "VERTICAL"
    assert all(ifcopenshell.util.element.get_aggregate(p) == bridge for p in parts.values())
    contained = {k: sorted(e.Name for e in ifcopenshell.util.element.get_decomposition(p, is_recursive=False))
                 for k, p in parts.items()}
    assert contained == {"SUPERSTRUCTURE": ["deck_slab", "girder_1"],
                         "SUBSTRUCTURE": ["pier_1", "pier_2", "piercap_2"]}
    # one containment relationship per part, all children at once
    assert len(f.by_type("IfcRelContainedInSpatialStructure")) == 2
    summary = read_ifc_summary(written["IFC4X3_ADD2"])
    assert summary["classes"] == {"IfcSlab": 21, "IfcColumn": 7, "IfcBeam": 2}
    assert summary["predefined_types"] == {
        "IfcSlab": {"DECK": 1, "DECK_SLICE": 20}, "IfcColumn": {"PIERSTEM": 2, "PIERSTEM_SEGMENT": 5},
        "IfcBeam": {"PIERCAP": 1, "GIRDER_SEGMENT": 1}}
    deck = next(e for e in f.by_type("IfcSlab") if e.Name == "deck_slab")
    assert deck.PredefinedType == "USERDEFINED" and deck.ObjectType == "DECK"
    assert summary["length_unit"] == "metre"
    assert summary["n_solids"] == sum(len(e.solids) for e in model.elements)


def test_ifc4_closest_encoding(opened, written):
    f = opened["IFC4"]
    (site,) = f.by_type("IfcSite")
    assert site.ObjectType == "BRIDGE" and site.Name == "Test bridge"
    top = sorted(e.Name for e in ifcopenshell.util.element.get_decomposition(site, is_recursive=False))
    assert top == ["deck_slab", "girder_1", "pier_1", "pier_2", "piercap_2"]
    types = read_ifc_summary(written["IFC4"])["predefined_types"]
    assert types == {"IfcSlab": {"DECK": 1, "DECK_SLICE": 20}, "IfcColumn": {"PIERSTEM": 2, "PIERSTEM_SEGMENT": 5},
                     "IfcBeam": {"PIERCAP": 1, "GIRDER_SEGMENT": 1}}
    assert all(e.PredefinedType == "USERDEFINED" for e in f.by_type("IfcElement"))
    parts = {e.Name: ifcopenshell.util.element.get_psets(e)["BridgeTwin_Element"]["BridgePart"]
             for e in f.by_type("IfcElement") if "BridgeTwin_Element" in ifcopenshell.util.element.get_psets(e)}
    assert parts == {"deck_slab": "SUPERSTRUCTURE", "girder_1": "SUPERSTRUCTURE", "pier_1": "SUBSTRUCTURE",
                     "pier_2": "SUBSTRUCTURE", "piercap_2": "SUBSTRUCTURE"}


@pytest.mark.parametrize("schema", SCHEMAS)
def test_slices_are_aggregated_elements_with_queryable_psets(opened, model, schema):
    f = opened[schema]
    by_name = {e.Name: e for e in f.by_type("IfcElement")}
    for el in model.elements:
        entity = by_name[el.name]
        assert entity.is_a(el.ifc_class)
        psets = ifcopenshell.util.element.get_psets(entity)
        for pset_name, props in el.psets.items():
            got = {k: v for k, v in psets[pset_name].items() if k != "id"}
            assert got.keys() == props.keys()
            for k, v in props.items():
                assert np.allclose(got[k], v) if not isinstance(v, str) else got[k] == v
        info = psets["BridgeTwin_Element"]
        assert info["Cluster"] == el.cluster and info["SolidCount"] == len(el.solids)
        assert info.get("Flags", []) == el.flags
        parts = ifcopenshell.util.element.get_parts(entity) or []
        if len(el.solids) > 1:
            assert entity.Representation is None
            assert [p.Name for p in parts] == [solid_name(el, k) for k in range(len(el.solids))]
            for k, (part, props) in enumerate(zip(parts, el.slice_properties)):
                assert part.is_a(el.ifc_class) and part.Representation is not None
                sp = ifcopenshell.util.element.get_psets(part)
                (name,) = [n for n in sp if n.endswith("Slice")]
                assert sp[name]["SliceIndex"] == k
                for key, v in props.items():
                    assert np.allclose(sp[name][key], v)
        else:
            assert parts == [] and entity.Representation is not None
    slab_slice = ifcopenshell.util.element.get_psets(by_name["deck_slab/slice_003"])["BridgeTwin_SlabSlice"]
    assert slab_slice["CrossSectionArea"] == pytest.approx(model.elements[0].slice_properties[3]["CrossSectionArea"])
    # every slice aggregation is one relationship per parent
    assert len(f.by_type("IfcRelAggregates")) == (3 if schema == "IFC4X3_ADD2" else 1) + 2


@pytest.mark.parametrize("schema", SCHEMAS)
def test_project_units_parameters_material_and_map_conversion(opened, written, schema):
    f = opened[schema]
    (project,) = f.by_type("IfcProject")
    lengths = [u for u in project.UnitsInContext.Units if u.UnitType == "LENGTHUNIT"]
    assert len(lengths) == 1 and lengths[0].Name == "METRE" and lengths[0].Prefix is None
    psets = ifcopenshell.util.element.get_psets(project)
    params = psets["BridgeTwin_Parameters"]
    assert params["slices"] == 20 and params["alpha"] == pytest.approx(0.05)
    assert "fit" not in params and "1.2345" not in written[schema].read_text()   # no timings
    assert psets["BridgeTwin_Model"]["Warnings"] == ["pier_3 skipped: too few points"]
    (conv,) = f.by_type("IfcMapConversion")
    assert (conv.Eastings, conv.Northings, conv.OrthogonalHeight) == tuple(ORIGIN)
    assert conv.TargetCRS.is_a("IfcProjectedCRS") and conv.TargetCRS.Name == "EPSG:25830"
    assert conv.SourceCRS.is_a("IfcGeometricRepresentationContext")
    (rel,) = f.by_type("IfcRelAssociatesMaterial")
    assert rel.RelatingMaterial.Name == "Concrete" and rel.RelatingMaterial.Category == "concrete"
    assert set(rel.RelatedObjects) == set(f.by_type("IfcElement"))
    summary = read_ifc_summary(written[schema])
    assert summary["map_conversion"] == {"Eastings": ORIGIN[0], "Northings": ORIGIN[1],
                                         "OrthogonalHeight": ORIGIN[2], "crs": "EPSG:25830"}


def _triangulated(f):
    s = ifcopenshell.geom.settings()
    s.set("use-world-coords", True)
    it = ifcopenshell.geom.iterator(s, f, 1, geometry_library="hybrid-cgal-simple-opencascade")
    out = {}
    assert it.initialize()
    while True:
        sh = it.get()
        out[f.by_id(sh.id).Name] = (np.asarray(sh.geometry.verts, dtype=float).reshape(-1, 3),
                                    np.asarray(sh.geometry.faces, dtype=np.int64).reshape(-1, 3))
        if not it.next():
            break
    return out


@pytest.mark.parametrize("schema", SCHEMAS)
def test_triangulated_ifc_geometry_lies_on_the_model(opened, model, schema):
    shapes = _triangulated(opened[schema])
    assert len(shapes) == sum(len(e.solids) for e in model.elements)
    for el in model.elements:
        for k, ext in enumerate(el.solids):
            v, fa = shapes[solid_name(el, k)]
            expected = ext.profile.area * ext.depth * ext.direction[2]
            if ext.profile.kind == "polygon":
                V, F = extrusion_mesh(ext)
                # the same prism: every IFC vertex is a mesh vertex and vice versa (< 1 mm)
                assert cKDTree(V).query(v)[0].max() < 1e-3
                assert cKDTree(v).query(V)[0].max() < 1e-3
                assert mesh_volume(v, fa) == pytest.approx(expected, rel=1e-6)
            else:
                # on the oblique cylinder: radial distance from the sweep axis is the radius
                loc = (v - ext.origin) @ ext.rotation
                s = loc[:, 2] / ext.direction[2]
                xy = loc[:, :2] - s[:, None] * ext.direction[:2]
                assert np.abs(np.hypot(xy[:, 0], xy[:, 1]) - ext.profile.radius).max() < 1e-3
                assert s.min() > -1e-3 and s.max() < ext.depth + 1e-3
                assert mesh_volume(v, fa) == pytest.approx(expected, rel=0.02)


def test_same_input_gives_same_globalids_and_bytes(model, tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = write_ifc(model, tmp_path / "a" / "bridge.ifc")
    b = write_ifc(make_model(), tmp_path / "b" / "bridge.ifc")
    assert a.read_bytes() == b.read_bytes()
    fa, fb = ifcopenshell.open(str(a)), ifcopenshell.open(str(b))
    ga = {(e.is_a(), e.Name): e.GlobalId for e in fa.by_type("IfcRoot")}
    gb = {(e.is_a(), e.Name): e.GlobalId for e in fb.by_type("IfcRoot")}
    assert ga == gb
    ids = [e.GlobalId for e in fa.by_type("IfcRoot")]
    assert len(ids) == len(set(ids))
    other = write_ifc(make_model(source="scans/other.las"), tmp_path / "other.ifc")
    go = {e.GlobalId for e in ifcopenshell.open(str(other)).by_type("IfcRoot")}
    assert not go & set(ids)


def test_duplicate_element_names_still_get_unique_globalids(tmp_path):
    m = make_model()
    m.elements.append(Element("girder", "girder_1", "girder_1b", [m.elements[-1].solids[0]]))
    f = ifcopenshell.open(str(write_ifc(m, tmp_path / "dup.ifc")))
    ids = [e.GlobalId for e in f.by_type("IfcRoot")]
    assert len(ids) == len(set(ids))


def test_bad_model_leaves_no_file(tmp_path):
    m = make_model()
    m.elements[2].solids[3].profile.points[1, 0] = np.nan
    target = tmp_path / "bad.ifc"
    with pytest.raises(InputError, match="pier_2.*solid 3"):
        write_ifc(m, target)
    m2 = make_model()
    m2.elements[0].solids[0].depth = 0.0
    with pytest.raises(InputError, match="depth"):
        write_ifc(m2, target)
    with pytest.raises(InputError, match="IFC2X3"):
        write_ifc(make_model(), target, schema="IFC2X3")
    assert list(tmp_path.iterdir()) == []


def test_failure_while_writing_keeps_the_old_file_and_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "bridge.ifc"
    target.write_text("old content")

    def broken_write(self, path, *args, **kwargs):
        with open(path, "w") as fh:
            fh.write("ISO-10303-21;\nHEADER;")                  # half a file, then the disk fills up
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ifcopenshell.file, "write", broken_write)
    with pytest.raises(InputError, match="No space left"):
        write_ifc(make_model(), target)
    assert target.read_text() == "old content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bridge.ifc"]


def test_progress_reaches_one_and_cancel_leaves_nothing(tmp_path):
    seen = []
    write_ifc(make_model(), tmp_path / "ok.ifc", progress=lambda stage, fr: seen.append((stage, fr)))
    fractions = [fr for _, fr in seen]
    assert {s for s, _ in seen} == {"writing IFC"} and fractions[-1] == 1.0
    assert fractions == sorted(fractions)

    def cancel(stage, fraction):
        if fraction > 0.3:
            raise Cancelled()

    with pytest.raises(Cancelled):
        write_ifc(make_model(), tmp_path / "cancelled.ifc", progress=cancel)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.ifc"]


def test_2000_slices_are_written(tmp_path):
    m = BridgeModel([deck_element(2000)], origin=ORIGIN, name="Long deck", source="long.las")
    path = write_ifc(m, tmp_path / "long.ifc", deck="slices")
    f = ifcopenshell.open(str(path))
    assert len(f.by_type("IfcExtrudedAreaSolid")) == 2000
    assert len(f.by_type("IfcSlab")) == 2001


@pytest.mark.perf
def test_2000_slices_are_written_quickly(tmp_path):
    m = BridgeModel([deck_element(2000)], origin=ORIGIN, name="Long deck", source="long.las")
    t = time.perf_counter()
    write_ifc(m, tmp_path / "long.ifc", deck="slices")
    elapsed = time.perf_counter() - t
    assert elapsed < 30.0                      # measured ~1.5-2.5 s on the shared 2-core machine

"""evaluate() end to end on IFC files written here with ifcopenshell, and its outputs."""

import json

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.georeference
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.unit
import numpy as np
import pytest

from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.errors import InputError
from bridgetwin_core.evaluation import (colour_ramp, evaluate, format_summary, run_evaluation,
                                        sample_surface, triangulate_ifc, write_colored_ply)
from bridgetwin_core.formats.ply import read_ply, write_ply

E0, N0, H0 = 512300.0, 184700.0, 20.0          # the IfcMapConversion offset (metres)
ANGLE = np.deg2rad(30.0)                       # its rotation

# (class, predefined type, name, corner, size, aggregated under) in the model's engineering frame
BOXES = [("IfcColumn", None, "pier_1", (1.0, 0.5, 0.0), (1.0, 1.0, 4.0), None),
         ("IfcBeam", "PIERCAP", "piercap_1", (0.0, 0.0, 4.0), (3.0, 2.0, 0.8), None),
         ("IfcSlab", "USERDEFINED", "slab", (-2.0, -1.0, 4.8), (7.0, 4.0, 0.3), None),
         ("IfcBuildingElementPart", None, "slab_slice_2", (5.0, -1.0, 4.8), (3.0, 4.0, 0.3), "slab")]


def build_ifc(path, boxes=BOXES, *, mm=False, georef=True, geometry=True):
    f = ifcopenshell.file(schema="IFC4X3_ADD2")
    proj = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject", name="P")
    unit = ifcopenshell.api.unit.add_si_unit(f, unit_type="LENGTHUNIT", prefix="MILLI" if mm else None)
    ifcopenshell.api.unit.assign_unit(f, units=[unit])
    ctx = ifcopenshell.api.context.add_context(f, context_type="Model")
    body = ifcopenshell.api.context.add_context(f, context_type="Model", context_identifier="Body",
                                                target_view="MODEL_VIEW", parent=ctx)
    site = ifcopenshell.api.root.create_entity(f, ifc_class="IfcSite", name="S")
    ifcopenshell.api.aggregate.assign_object(f, products=[site], relating_object=proj)
    s = 1000.0 if mm else 1.0
    if georef:
        ifcopenshell.api.georeference.add_georeferencing(f)
        ifcopenshell.api.georeference.edit_georeferencing(
            f, projected_crs={"Name": "EPSG:27700"},
            coordinate_operation={"Eastings": E0 * s, "Northings": N0 * s, "OrthogonalHeight": H0 * s,
                                  "XAxisAbscissa": float(np.cos(ANGLE)),
                                  "XAxisOrdinate": float(np.sin(ANGLE))})
    made = {}
    for cls, pdt, name, org, size, parent in boxes:
        el = ifcopenshell.api.root.create_entity(f, ifc_class=cls, name=name, predefined_type=pdt)
        if pdt == "USERDEFINED":
            el.ObjectType = "DECK"
        if geometry:
            pl = f.createIfcLocalPlacement(None, f.createIfcAxis2Placement3D(
                f.createIfcCartesianPoint([c * s for c in org]), None, None))
            prof = f.createIfcRectangleProfileDef(
                "AREA", None, f.createIfcAxis2Placement2D(
                    f.createIfcCartesianPoint([size[0] * s / 2, size[1] * s / 2]), None),
                size[0] * s, size[1] * s)
            solid = f.createIfcExtrudedAreaSolid(prof, None, f.createIfcDirection([0.0, 0.0, 1.0]),
                                                 size[2] * s)
            el.ObjectPlacement = pl
            el.Representation = f.createIfcProductDefinitionShape(
                None, None, [f.createIfcShapeRepresentation(body, "Body", "SweptSolid", [solid])])
        made[name] = el
        if parent:
            ifcopenshell.api.aggregate.assign_object(f, products=[el], relating_object=made[parent])
        else:
            ifcopenshell.api.spatial.assign_container(f, products=[el], relating_structure=site)
    f.write(str(path))
    return path


def box_faces(org, size):
    lo = np.asarray(org, float)
    hi = lo + size
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


def to_global(p):
    c, s = np.cos(ANGLE), np.sin(ANGLE)
    return np.column_stack([c * p[:, 0] - s * p[:, 1] + E0, s * p[:, 0] + c * p[:, 1] + N0,
                            p[:, 2] + H0])


ORIGIN = np.array([512000.0, 184000.0, 0.0])


def scan(boxes=BOXES, *, n=40000, sigma=0.002, seed=0, skip_top_of=None, shift=(0, 0, 0)):
    """A 'real' cloud: noisy samples of the boxes' surfaces (in global coordinates, shifted to a
    local origin), one cluster per box; faces facing up of ``skip_top_of`` are not scanned."""
    rng = np.random.default_rng(seed)
    total = sum(2 * (s[0] * s[1] + s[0] * s[2] + s[1] * s[2]) for *_, s, _ in boxes)
    clusters = []
    for cls, _, name, org, size, _ in boxes:
        V, F = box_faces(org, size)
        area = 2 * (size[0] * size[1] + size[0] * size[2] + size[1] * size[2])
        if name == skip_top_of:                                # the top face is not scanned
            F = F[~np.all(np.isclose(V[F][:, :, 2], org[2] + size[2]), axis=1)]
        p = sample_surface(V, F, int(n * area / total), seed=seed) + np.asarray(shift)
        p = p + rng.normal(0, sigma, p.shape)
        label = {"IfcColumn": "pier", "IfcBeam": "piercap"}.get(cls, "slab")
        clusters.append(Cluster(label, name, to_global(p) - ORIGIN))
    return ClusterSet(clusters, origin=ORIGIN, source="test scan")


@pytest.fixture(scope="module")
def ifc_m(tmp_path_factory):
    return build_ifc(tmp_path_factory.mktemp("ifc") / "model.ifc")


@pytest.fixture(scope="module")
def result(ifc_m):
    return evaluate(ifc_m, scan(), radius=0.3, seed=1)


def test_triangulation_labels_components_and_units(ifc_m, tmp_path):
    g = triangulate_ifc(ifc_m)
    by = {e.name: e for e in g.elements}
    assert {n: by[n].label for n in by} == {"pier_1": "pier", "piercap_1": "piercap", "slab": "slab",
                                            "slab_slice_2": "slab"}
    assert by["slab_slice_2"].component == "slab"             # aggregated under its component
    assert by["pier_1"].component == "pier_1"
    np.testing.assert_allclose(by["pier_1"].vertices.max(0), [2.0, 1.5, 4.0])
    assert g.map_conversion.present and g.unit_scale == 1.0
    gmm = triangulate_ifc(build_ifc(tmp_path / "mm.ifc", mm=True))
    assert gmm.unit_scale == pytest.approx(0.001)
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(gmm.map_conversion.apply(p / gmm.unit_scale),
                               g.map_conversion.apply(p), atol=1e-6)
    np.testing.assert_allclose(g.map_conversion.apply(p), to_global(p), atol=1e-6)


def test_perfect_model_scores_the_noise_floor(result):
    q, nn = result["c2c_quadric"], result["c2c_nn"]
    # real->model exact: mean |N(0, 2 mm)| along the normal is 0.8 sigma = 1.6 mm
    assert 0.0012 < result["exact"]["real_to_model_mesh"]["mean"] < 0.0022
    assert q["c2c"] == max(q["model_to_real"]["mean"], q["real_to_model"]["mean"])
    assert q["c2c"] < nn["c2c"] < 0.03
    # a full 0.3 m sphere within 0.3 m of a box edge holds two faces, so the quadric fails there
    # and the distance falls back to NN (the sampling spacing, ~2.5 cm here), as in CloudCompare
    assert result["pct_within"]["2.5cm"] > 80
    assert result["pct_within"]["5cm"] > 99
    assert set(result["labels"]) == {"pier", "piercap", "slab"}
    assert set(result["components"]) == {"pier_1", "piercap_1", "slab"}
    assert result["components"]["slab"]["n_elements"] == 2
    assert result["input"]["n_model_points"] == result["input"]["n_real_points"]


def test_offset_model_is_measured(ifc_m):
    r = evaluate(ifc_m, scan(shift=(0.0, 0.0, 0.05)), seed=1)
    # every face moved 5 cm up: the horizontal faces (most of the area) are 5 cm off
    assert 0.02 < r["exact"]["real_to_model_mesh"]["mean"] < 0.05
    assert r["pct_within"]["2.5cm"] < 80


def test_hidden_faces_are_reported_apart(ifc_m):
    r = evaluate(ifc_m, scan(skip_top_of="slab"), seed=1)
    ex = r["exact"]
    assert ex["covered_share"] < 0.8                           # the slab top was not scanned
    assert ex["model_to_real_covered"]["mean"] < 0.5 * r["c2c_quadric"]["model_to_real"]["mean"]
    assert ex["real_to_model_mesh"]["mean"] < 0.003


def test_truth_meshes(ifc_m, tmp_path):
    truth = tmp_path / "truth"
    truth.mkdir()
    for _, _, name, org, size, _ in BOXES:
        V, F = box_faces(org, size)
        write_ply(truth / f"{name}.ply", to_global(V), faces=F)
    write_ply(truth / "abutment_1.ply", to_global(box_faces((30, 0, 0), (1, 1, 1))[0]),
              faces=box_faces((30, 0, 0), (1, 1, 1))[1])      # not a cluster: left out
    r = evaluate(ifc_m, scan(), truth_dir=truth, seed=1)
    t = r["truth"]
    assert t["skipped_meshes"] == ["abutment_1"]
    assert 0.0012 < t["real_to_truth"]["mean"] < 0.0022
    assert t["model_to_truth"]["max"] < 1e-6 and t["truth_to_model"]["max"] < 1e-6


def test_outputs(result, ifc_m, tmp_path):
    out = run_evaluation(ifc_m, scan(n=8000), json_path=tmp_path / "e.json",
                         report_path=tmp_path / "e.md", histogram_path=tmp_path / "h.png",
                         ply_path=tmp_path / "c.ply")
    data = json.loads((tmp_path / "e.json").read_text())
    for key in ("c2c_nn", "c2c_quadric"):
        for d in ("model_to_real", "real_to_model"):
            assert {"mean", "rms", "p95", "max"} <= set(data[key][d])
        assert data[key]["c2c"] == pytest.approx(out[key]["c2c"])
    assert set(data["pct_within"]) == {"10cm", "7.5cm", "5cm", "2.5cm"}
    assert "components" in data and "labels" in data and not any(k.startswith("_") for k in data)
    md = (tmp_path / "e.md").read_text()
    assert "Auto/Real" in md and "Real/Auto" in md and "| C2C |" in md and "< 2.5 cm" in md
    assert f"{out['c2c_quadric']['c2c']:.3f}" in md
    png = (tmp_path / "h.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    xyz, fields = read_ply(tmp_path / "c.ply")
    assert {"C2C", "red", "green", "blue"} <= set(fields)
    np.testing.assert_allclose(xyz, out["_real_points"] + ORIGIN, atol=1e-6)   # global coordinates
    np.testing.assert_allclose(fields["C2C"], out["_real_distances"], rtol=1e-6, atol=1e-9)
    text = format_summary(out)
    assert "C2C (quadric" in text and "cm" in text


def test_colour_ramp_and_ply(tmp_path):
    c = colour_ramp([0.0, 1 / 3, 2 / 3, 1.0, 2.0, -1.0, np.nan], 0.0, 1.0)
    np.testing.assert_allclose(c[:4], [[0, 0, 1], [0, 1, 0], [1, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(c[4], [1, 0, 0])
    np.testing.assert_allclose(c[5], [0, 0, 1])
    np.testing.assert_allclose(c[6], [0.5, 0.5, 0.5])
    p = np.random.default_rng(0).random((100, 3))
    write_colored_ply(p, p[:, 0], tmp_path / "x.ply", vmin=0, vmax=1)
    _, f = read_ply(tmp_path / "x.ply")
    assert f["blue"][np.argmin(p[:, 0])] > 200 and f["red"][np.argmax(p[:, 0])] > 200


def test_bad_inputs(tmp_path, ifc_m):
    with pytest.raises(InputError, match="no element with triangulable geometry"):
        evaluate(build_ifc(tmp_path / "empty.ifc", geometry=False), scan(n=2000))
    bad = tmp_path / "bad.ifc"
    bad.write_text("this is not a STEP file\n")
    with pytest.raises(InputError, match="cannot read the file as IFC") as e:
        evaluate(bad, scan(n=2000))
    assert "bad.ifc" in str(e.value)
    with pytest.raises(InputError, match="not found"):
        evaluate(tmp_path / "missing.ifc", scan(n=2000))
    far = scan(n=2000)
    far.origin = far.origin + [5000.0, 0, 0]                  # a different origin
    with pytest.raises(InputError, match="do not overlap") as e:
        evaluate(ifc_m, far)
    assert "origin" in str(e.value)
    mm = scan(n=2000)
    for c in mm.clusters:                                      # cloud read in mm as if metres
        c.points = (c.points + mm.origin) * 1000.0 - mm.origin
    with pytest.raises(InputError, match="unit"):
        evaluate(ifc_m, mm)
    with pytest.raises(InputError, match="ground-truth folder not found"):
        evaluate(ifc_m, scan(n=2000), truth_dir=tmp_path / "nope")


def test_a_truncated_or_partly_unreadable_ifc_is_an_error(tmp_path, ifc_m):
    text = ifc_m.read_bytes()
    half = tmp_path / "half.ifc"
    half.write_bytes(text[:len(text) // 2])                  # an interrupted copy
    with pytest.raises(InputError, match="truncated") as e:
        evaluate(half, scan(n=2000))
    assert "half.ifc" in str(e.value)
    lines = text.decode().splitlines()
    i = next(k for k, ln in enumerate(lines) if "IFCEXTRUDEDAREASOLID" in ln)
    lines[i] = lines[i][:len(lines[i]) // 2] + "((;"          # one malformed line, the end intact
    broken = tmp_path / "broken.ifc"
    broken.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"only \d+ of the \d+ entity instances"):
        evaluate(broken, scan(n=2000))


def test_an_element_without_triangles_is_named_in_a_warning(tmp_path, ifc_m):
    text = ifc_m.read_text()
    solid = next(ln for ln in text.splitlines() if "IFCEXTRUDEDAREASOLID" in ln)
    flat = tmp_path / "flat.ifc"                              # the first box extruded by 0 m
    flat.write_text(text.replace(solid, solid.rsplit(",", 1)[0] + ",0.);"))
    r = evaluate(flat, scan(n=2000))
    assert any("pier_1 (IfcColumn)" in w and "missing from the evaluation" in w
               for w in r["warnings"])
    assert "warning: 1 of the 4 IFC elements" in format_summary(r)


def test_one_stray_point_does_not_make_the_extremes(ifc_m, tmp_path):
    real = scan(n=8000)
    stray = real.clusters[0]
    top = np.concatenate([c.points for c in real.clusters])[:, 2].max()
    stray.points = np.concatenate([stray.points, stray.points[:1] * [1, 1, 0] + [0, 0, top + 3]])
    r = run_evaluation(ifc_m, real, seed=1, report_path=tmp_path / "e.md")
    q = r["c2c_quadric"]
    assert q["hausdorff"] > 2.5                               # set by the one stray point
    assert q["real_to_model"]["n_beyond_1m"] == 1
    assert q["real_to_model"]["p99"] < 0.2 and q["model_to_real"]["n_beyond_1m"] == 0
    text = format_summary(r)
    assert f"99 % of the points are within {q['model_to_real']['p99'] * 100:.2f} cm" in text
    assert "beyond 1 m: 0 model / 1 real points" in text
    md = (tmp_path / "e.md").read_text()
    assert "| 99th percentile |" in md and "| points beyond 1 m | 0 | 1 |" in md
    assert "beyond 1 m: 0 model / 1 real points" in md

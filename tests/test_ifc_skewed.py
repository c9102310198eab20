"""A skewed deck in the IFC 4.3 file: its loft re-cut square to the alignment as one
IfcSectionedSolidHorizontal through its whole length, the skewed ends swept as its own faces
(bridgetwin_core.fit.alignment.skewed_cut; else the tessellated loft, one closed face set),
checked on a skewed loft built
directly (validated with EXPRESS rules, built by web-ifc and OpenCASCADE) and on the twinned
'skewed' preset."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

import ifcopenshell
import ifcopenshell.geom

from bridgetwin_core.evaluation.ifc_geometry import quiet_stdout
from bridgetwin_core.fit.alignment import CLEARANCE, min_clearance, section_points
from bridgetwin_core.geometry import mesh_volume, point_to_mesh_distance
from bridgetwin_core.ifc import write_ifc
from bridgetwin_core.ifc.skewed import loft_coordinates, square_sections, whole_sections
from bridgetwin_core.mesh import loft_mesh
from bridgetwin_core.model import (Alignment, BridgeModel, Element, HorizontalSegment, Loft,
                                   VerticalSegment)

ROOT = Path(__file__).resolve().parent.parent
TAN = float(np.tan(np.radians(30.0)))


def _outline(k: float) -> np.ndarray:
    """A slab deck outline (offset along the cut line, height), counter-clockwise; ``k`` in [0, 1]
    moves its soffit and cantilevers a little so the fitted sections differ along the deck."""
    half, core = 5.0 * np.sqrt(1 + TAN * TAN), 3.2 * np.sqrt(1 + TAN * TAN)
    depth = 0.85 + 0.05 * np.sin(3 * k)
    return np.array([[-core + 0.3, -depth], [core - 0.3 + 0.02 * k, -depth], [core, -depth + 0.3],
                     [core, -0.4], [half, -0.22 - 0.01 * k], [half, 0.0], [0.0, 0.12],
                     [-half, 0.0], [-half, -0.22], [-core, -0.4], [-core, -depth + 0.3]])


def _skewed_model() -> BridgeModel:
    """A 40 m skewed slab deck along a straight, 1 % graded alignment: fitted sections every 5 m,
    interpolated ones every metre (as fit.alignment.deck_loft builds a loft)."""
    al = Alignment("deck alignment", [HorizontalSegment("LINE", np.array([0.0, 0.0]), 0.1, 0.0, 0.0, 60.0)],
                   [VerticalSegment("CONSTANTGRADIENT", 0.0, 60.0, 6.5, 0.01, 0.01)], start_station=0.0,
                   residuals={})
    keys_st = np.linspace(8.0, 48.0, 9)
    key_sec = [_outline(k) for k in np.linspace(0.0, 1.0, len(keys_st))]
    stations, sections, keys = [], [], []
    for j in range(len(keys_st) - 1):
        keys.append(len(stations))
        for f in np.arange(5) / 5:
            stations.append((1 - f) * keys_st[j] + f * keys_st[j + 1])
            sections.append((1 - f) * key_sec[j] + f * key_sec[j + 1])
    keys.append(len(stations))
    stations.append(keys_st[-1])
    sections.append(key_sec[-1])
    sections = np.stack(sections)
    rings = np.stack([section_points(al, np.full(len(s), st), s[:, 0], s[:, 1], TAN) for st, s in zip(stations, sections)])
    loft = Loft(rings=rings, sections=sections, stations=np.asarray(stations), alignment=al.name,
                keys=np.asarray(keys), tan_skew=TAN)
    deck = Element("slab", "slab_deck", "slab_deck", [], body=loft)
    return BridgeModel([deck], name="Skewed deck", alignments=[al])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    model = _skewed_model()
    return model, write_ifc(model, tmp_path_factory.mktemp("skewed-ifc") / "skewed.ifc")


def _reps(path):
    f = ifcopenshell.open(str(path))
    (slab,) = f.by_type("IfcSlab")
    return f, slab, {r.RepresentationIdentifier: r for r in slab.Representation.Representations}


def _body_mesh(slab, rep):
    with quiet_stdout():
        shape = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), slab, rep)
    return (np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3),
            np.asarray(shape.geometry.faces).reshape(-1, 3))


def _webifc(path) -> dict[int, dict]:
    r = subprocess.run(["node", str(ROOT / "tests" / "webifc_meshes.js"), str(path)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return {d["id"]: d for d in map(json.loads, (ln for ln in r.stdout.splitlines() if ln.startswith("{")))}


def test_square_sections_lie_inside_the_deck_with_the_lofts_points():
    model = _skewed_model()
    loft, al = model.elements[0].body, model.alignments[0]
    stations, sections = square_sections(loft)
    d = loft_coordinates(loft)[..., 0]
    assert d[0].max() < stations[0] and stations[-1] < d[-1].min()    # inside the deck
    assert sections.shape[1] == loft.sections.shape[1]                 # the loft's M points
    for s in sections:
        assert shapely.is_valid(shapely.Polygon(s)) and min_clearance(s) >= CLEARANCE
    lv, lf = loft_mesh(loft)
    world = np.stack([section_points(al, np.full(len(s), st), s[:, 0], s[:, 1], 0.0)
                      for st, s in zip(stations, sections)])
    assert point_to_mesh_distance(world.reshape(-1, 3), lv, lf).max() < 0.001


def _end_face_distance(loft, al, stations, sections) -> float:
    """Largest distance of the whole-deck sections' points from the loft's surface."""
    lv, lf = loft_mesh(loft)
    world = np.stack([section_points(al, np.full(len(s), st), s[:, 0], s[:, 1], 0.0)
                      for st, s in zip(stations, sections)]).reshape(-1, 3)
    return float(point_to_mesh_distance(world, lv, lf).max())


def _assert_clean_sections(loft, al, stations, sections):
    """Every section valid, 1 mm clear of itself, no GEM111 repeats, on the end faces, and the
    sections' solid has the loft's volume (the area of each integrated along the alignment)."""
    for s in sections:
        assert shapely.is_valid(shapely.Polygon(s)) and min_clearance(s) >= CLEARANCE
        assert np.linalg.norm(np.roll(s, -1, axis=0) - s, axis=1).min() > CLEARANCE      # GEM111
    assert _end_face_distance(loft, al, stations, sections) < 0.001
    area = shapely.area(shapely.polygons(sections))
    lv, lf = loft_mesh(loft)
    assert np.trapz(area, stations) == pytest.approx(mesh_volume(lv, lf), rel=0.01)


def test_whole_deck_sections_sweep_the_skewed_ends_on_the_loft():
    """Past an end's nearest point along the alignment, the points the deck does not reach yet lie
    on its end face: every section is a clean outline with the loft's point count, covers the deck
    from acute corner to acute corner, and every point lies on the loft (side faces or end face)."""
    model = _skewed_model()
    loft, al = model.elements[0].body, model.alignments[0]
    whole = whole_sections(loft, al)
    assert whole is not None
    stations, sections = whole
    d = loft_coordinates(loft)[..., 0]
    assert stations[0] == pytest.approx(d[0].min(), abs=0.02)
    assert stations[-1] == pytest.approx(d[-1].max(), abs=0.02)
    assert np.all(np.diff(stations) > 0) and sections.shape[1] == loft.sections.shape[1]
    _assert_clean_sections(loft, al, stations, sections)


def test_skewed_deck_is_one_sectioned_solid(synthetic):
    model, path = synthetic
    r = subprocess.run([sys.executable, "-m", "ifcopenshell.validate", "--rules", str(path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    _, slab, reps = _reps(path)
    body = reps["Body"]
    assert body.RepresentationType == "AdvancedSweptSolid"
    assert [i.is_a() for i in body.Items] == ["IfcSectionedSolidHorizontal"]
    assert reps["Body-FallBack"].Items[0].is_a("IfcTriangulatedFaceSet")
    # OpenCASCADE builds the fallback, the whole loft
    loft = model.elements[0].body
    lv, lf = loft_mesh(loft)
    assert mesh_volume(*_body_mesh(slab, reps["Body-FallBack"])) == pytest.approx(mesh_volume(lv, lf), rel=0.01)


def _webifc_body(path: Path) -> list[dict]:
    """web-ifc's mesh of each item of the deck's Body (it meshes every representation of the element,
    each item a part); an item it made nothing of has no triangles and no volume."""
    assert (ROOT / "node_modules" / "web-ifc").is_dir(), "run 'make install' (npm ci) first"
    _, slab, reps = _reps(path)
    parts = {p["item"]: p for p in _webifc(path)[slab.id()]["parts"]}
    return [parts.get(i.id(), {"triangles": 0, "volume": 0.0}) for i in reps["Body"].Items]


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_web_ifc_builds_the_skewed_body_with_the_lofts_volume(synthetic):
    model, path = synthetic
    body = _webifc_body(path)
    assert len(body) == 1 and body[0]["triangles"] > 0     # the one solid, its ends included
    lv, lf = loft_mesh(model.elements[0].body)
    assert sum(p["volume"] for p in body) == pytest.approx(mesh_volume(lv, lf), rel=0.01)


# --------------------------------------------------------------------------------------------------
# the twinned 'skewed' preset

@pytest.fixture(scope="module")
def twinned(skewed_synth, tmp_path_factory):
    from bridgetwin_core.fit import twin
    from bridgetwin_core.loading import load_clusters
    model = twin(load_clusters(skewed_synth.folder))
    return model, write_ifc(model, tmp_path_factory.mktemp("skewed-twin") / "skewed.ifc")


def test_twinned_skewed_deck_is_a_sectioned_solid_on_its_loft_written_valid(twinned):
    model, path = twinned
    deck = next(e for e in model.elements if e.kind == "slab")
    loft = deck.body
    al = next(a for a in model.alignments if a.name == loft.alignment)
    assert loft.tan_skew > 0.3
    # the deck is straight: the fitter's ~10 km radius is not significant against the measured
    # section centres, so the layout is one LINE (web-ifc stalled on sections along that arc)
    assert [s.kind for s in al.horizontal] == ["LINE"]
    # the fitter dropped the points at which the square cut folded (fit.alignment._untwist_square):
    # every square section is a clean outline, so the deck is written as the sectioned solid
    stations, sections = square_sections(loft)
    assert sections.shape[1] == loft.sections.shape[1] and np.all(np.diff(stations) > 0)
    for s in sections:
        assert shapely.is_valid(shapely.Polygon(s)) and min_clearance(s) >= CLEARANCE
        assert np.linalg.norm(np.roll(s, -1, axis=0) - s, axis=1).min() > CLEARANCE      # GEM111
    lv, lf = loft_mesh(loft)
    world = np.stack([section_points(al, np.full(len(s), st), s[:, 0], s[:, 1], 0.0)
                      for st, s in zip(stations, sections)]).reshape(-1, 3)
    assert np.quantile(point_to_mesh_distance(world, lv, lf), 0.99) < 0.001
    r = subprocess.run([sys.executable, "-m", "ifcopenshell.validate", "--rules", str(path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    _, slab, reps = _reps(path)
    assert reps["Body"].RepresentationType == "AdvancedSweptSolid"
    assert [i.is_a() for i in reps["Body"].Items] == ["IfcSectionedSolidHorizontal"]
    whole = whole_sections(loft, al)
    assert _end_face_distance(loft, al, *whole) < 0.001
    fallback = mesh_volume(*_body_mesh(slab, reps["Body-FallBack"]))
    assert fallback == pytest.approx(mesh_volume(lv, lf), rel=0.01)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_web_ifc_builds_the_twinned_skewed_deck_with_the_lofts_volume(twinned):
    model, path = twinned
    body = _webifc_body(path)
    assert len(body) == 1 and body[0]["triangles"] > 0     # the one sectioned solid
    loft = next(e for e in model.elements if e.kind == "slab").body
    assert sum(p["volume"] for p in body) == pytest.approx(mesh_volume(*loft_mesh(loft)), rel=0.01)


def _item_volume(item, lib: str) -> float | None:
    """Volume of one representation item as an ifcopenshell kernel builds it, None if it fails."""
    try:
        with quiet_stdout():
            shape = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), item,
                                                   geometry_library=lib)
    except RuntimeError:
        return None
    v = np.asarray(shape.verts, dtype=float).reshape(-1, 3)
    return mesh_volume(v, np.asarray(shape.faces).reshape(-1, 3))


def test_kernels_on_the_twinned_skewed_deck(twinned):
    """What the pinned ifcopenshell (0.9.0.post1, the only release on PyPI) makes of the skewed
    deck's one sectioned solid (measured on this deck: loft 344.98 m3, web-ifc 344.80).  CGAL has no
    conversion for a loft (IfcOpenShell's abstract_kernel convert_impl(taxonomy::loft) throws
    not_implemented; the CGAL kernel overrides only shell, extrusion, boolean and solid), so it
    fails.  OpenCASCADE builds it within 1 % (342.67 m3: its wrong end caps, IfcOpenShell#7674, cost
    little now that the first and last sections are the small ones at the acute corners) with every
    vertex on the deck's surface.  The two kernels are compared on the Body-FallBack, which both
    build alike; if a later wheel's CGAL builds the solid, it must come out with the loft's volume."""
    model, path = twinned
    _, slab, reps = _reps(path)
    (solid,) = reps["Body"].Items
    loft = next(e for e in model.elements if e.kind == "slab").body
    lv, lf = loft_mesh(loft)
    cgal = _item_volume(solid, "cgal")
    assert cgal is None or cgal == pytest.approx(mesh_volume(lv, lf), rel=0.01)
    v, f = _body_mesh_with(slab, reps["Body"], "opencascade")
    assert mesh_volume(v, f) == pytest.approx(mesh_volume(lv, lf), rel=0.015)
    assert point_to_mesh_distance(v, lv, lf).max() < 0.02            # every vertex on the deck's surface
    fallback = [mesh_volume(*_body_mesh_with(slab, reps["Body-FallBack"], lib))
                for lib in ("opencascade", "cgal")]
    assert fallback[1] == pytest.approx(fallback[0], rel=0.01)
    assert fallback[0] == pytest.approx(mesh_volume(lv, lf), rel=0.01)


def _body_mesh_with(slab, rep, lib: str):
    with quiet_stdout():
        shape = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), slab, rep,
                                               geometry_library=lib)
    return (np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3),
            np.asarray(shape.geometry.faces).reshape(-1, 3))


def test_evaluation_measures_the_skewed_deck_on_its_fallback(twinned):
    """The evaluation triangulates the IFC with ifcopenshell, whose OpenCASCADE kernel builds the
    sectioned solid's end caps wrong (#7674: about a third of the deck's volume): an element that
    carries a Body-FallBack is measured on it, so the C2C sees the deck that was fitted."""
    from bridgetwin_core.evaluation.ifc_geometry import triangulate_ifc
    model, path = twinned
    loft = next(e for e in model.elements if e.kind == "slab").body
    decks = [e for e in triangulate_ifc(path).elements if e.ifc_class == "IfcSlab"]
    assert len(decks) == 1
    assert mesh_volume(decks[0].vertices, decks[0].faces) == pytest.approx(
        mesh_volume(*loft_mesh(loft)), rel=0.01)


# --------------------------------------------------------------------------------------------------
# joint faces inside one element (scripts/bench.py joint_share)

def _bench():
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_for_joints", ROOT / "scripts" / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_a_deck_with_no_clean_sectioned_solid_is_one_closed_tessellated_solid(tmp_path, monkeypatch):
    """Where the whole-deck cut is not clean the deck's Body is its loft as ONE closed
    IfcTriangulatedFaceSet (no square-cut solid plus end wedges meeting on joint faces):
    bench.joint_share finds no joint faces, validated with EXPRESS rules, the loft's volume."""
    import bridgetwin_core.ifc.writer as writer
    bench = _bench()
    model = _skewed_model()
    one = write_ifc(model, tmp_path / "one.ifc")
    assert bench.joint_share(one) == 0.0
    monkeypatch.setattr(writer, "whole_sections", lambda loft, al: None)
    path = write_ifc(model, tmp_path / "tessellated.ifc")
    _, slab, reps = _reps(path)
    assert set(reps) == {"Body"} and reps["Body"].RepresentationType == "Tessellation"
    (item,) = reps["Body"].Items
    assert item.is_a("IfcTriangulatedFaceSet") and item.Closed
    f = np.asarray(item.CoordIndex) - 1
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    assert np.all(np.unique(e, axis=0, return_counts=True)[1] == 2)      # closed, manifold
    assert bench.joint_share(path) == 0.0
    lv, lf = loft_mesh(model.elements[0].body)
    assert mesh_volume(*_body_mesh(slab, reps["Body"])) == pytest.approx(mesh_volume(lv, lf), rel=0.01)
    r = subprocess.run([sys.executable, "-m", "ifcopenshell.validate", "--rules", str(path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]


def _thin_edged_model(tan: float, n_top: int = 60, tip: float = 0.06) -> BridgeModel:
    """A 40 m prismatic skewed deck whose cantilever tips are ``tip`` thick and whose top carries
    2 ``n_top`` points (a scanned top keeps many): near an acute corner the end face is the tip's
    depth, too short for the ~120 points waiting on it 1 mm apart."""
    s = np.sqrt(1 + tan * tan)
    half, core = 5.0 * s, 3.2 * s
    u = np.linspace(0.0, 1.0, n_top, endpoint=False)[:, None]
    top = np.concatenate([(1 - u) * [half, 0.0] + u * [0.0, 0.12], (1 - u[::-1]) * [-half, 0.0] + u[::-1] * [0.0, 0.12]])
    ring = np.concatenate([[[-core + 0.3, -0.85], [core - 0.3, -0.85], [core, -0.55], [core, -0.4],
                            [half, -tip]], top, [[-half, -tip], [-core, -0.4], [-core, -0.55]]])
    al = Alignment("deck alignment", [HorizontalSegment("LINE", np.array([0.0, 0.0]), 0.1, 0.0, 0.0, 60.0)],
                   [VerticalSegment("CONSTANTGRADIENT", 0.0, 60.0, 6.5, 0.01, 0.01)], start_station=0.0,
                   residuals={})
    stations = np.linspace(8.0, 48.0, 41)
    sections = np.stack([ring] * len(stations))
    rings = np.stack([section_points(al, np.full(len(ring), st), ring[:, 0], ring[:, 1], tan) for st in stations])
    loft = Loft(rings=rings, sections=sections, stations=stations, alignment=al.name,
                keys=np.arange(0, 41, 5), tan_skew=tan)
    return BridgeModel([Element("slab", "slab_deck", "slab_deck", [], body=loft)], name="Thin-edged deck",
                       alignments=[al])


@pytest.mark.parametrize("skew", [20.0, 35.0])
def test_a_thin_edged_acute_corner_is_swept_into_the_one_solid(skew):
    """Points waiting on an end face too short for them spread over the whole cut outline beyond
    the reached points (its corners kept): every whole-deck section is clean, the solid starts
    within CORNER_REACH of each acute corner, and every point lies on the loft."""
    from bridgetwin_core.fit.alignment import CORNER, CORNER_REACH
    model = _thin_edged_model(float(np.tan(np.radians(skew))))
    loft, al = model.elements[0].body, model.alignments[0]
    ring = loft.sections[0]
    assert shapely.is_valid(shapely.Polygon(ring)) and min_clearance(ring) > 0.05
    whole = whole_sections(loft, al)
    assert whole is not None
    stations, sections = whole
    d = loft_coordinates(loft)[..., 0]
    assert stations[0] - d[0].min() <= CORNER + CORNER_REACH + 1e-9
    assert d[-1].max() - stations[-1] <= CORNER + CORNER_REACH + 1e-9
    _assert_clean_sections(loft, al, stations, sections)

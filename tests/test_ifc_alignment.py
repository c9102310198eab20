"""IFC 4.3 alignment-based bridge: the fitted layouts, the corresponding sections, and the written
file (validated with EXPRESS rules, built by OpenCASCADE, CGAL and web-ifc) of a twinned scan."""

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
import ifcopenshell.api.alignment
import ifcopenshell.geom
import ifcopenshell.util.element
import ifcopenshell.util.pset

from bridgetwin_core.cli import main as cli_main
from bridgetwin_core.geometry.distance import point_to_mesh_distance
from bridgetwin_core.evaluation.ifc_geometry import quiet_stdout
from bridgetwin_core.fit.alignment import (CLEARANCE, TOLERANCE, corresponding_rings,
                                           curvature_significant, fit_horizontal, fit_vertical,
                                           min_clearance, open_narrow)
from bridgetwin_core.ifc import write_ifc
from bridgetwin_core.ifc.writer import pset_name
from bridgetwin_core.geometry import mesh_volume
from bridgetwin_core.mesh import loft_mesh
from bridgetwin_core.model import Alignment, HorizontalSegment, VerticalSegment

ROOT = Path(__file__).resolve().parent.parent


# --------------------------------------------------------------------------------------------------
# layouts and sections

def test_horizontal_layout_recovers_a_line_clothoid_arc_curve():
    truth = Alignment("t", [HorizontalSegment("LINE", np.array([3.0, -2.0]), 0.4, 0.0, 0.0, 25.0)], [])
    end = truth.horizontal[0]
    truth.horizontal.append(HorizontalSegment("CLOTHOID", end.point([25.0])[0], 0.4, 0.0, 1 / 180, 30.0))
    c = truth.horizontal[1]
    truth.horizontal.append(HorizontalSegment("CIRCULARARC", c.point([30.0])[0], float(c.heading(30.0)),
                                              1 / 180, 1 / 180, 40.0))

    def tangent(s):
        th = truth.heading(s)
        return np.column_stack([np.cos(th), np.sin(th)])

    segs, worst, rms = fit_horizontal(truth.point_xy, tangent, 0.0, truth.length)
    assert worst <= TOLERANCE and rms <= worst
    fitted = Alignment("f", segs, [])
    d = np.linspace(0, truth.length, 500)
    assert np.abs(fitted.point_xy(d) - truth.point_xy(d)).max() <= TOLERANCE
    assert {s.kind for s in segs} <= {"LINE", "CIRCULARARC", "CLOTHOID"} and "CLOTHOID" in {s.kind for s in segs}
    # consecutive segments join: each starts where the previous one ends, with its heading
    for a, b in zip(segs[:-1], segs[1:]):
        assert np.allclose(a.point([a.length])[0], b.start, atol=1e-9)


def test_straight_curve_is_one_line_and_a_vertical_curve_parabolic():
    segs, worst, _ = fit_horizontal(lambda s: np.column_stack([2 * s, s]) / np.sqrt(5),
                                    lambda s: np.tile([2 / np.sqrt(5), 1 / np.sqrt(5)], (len(s), 1)),
                                    0.0, 40.0)
    assert [s.kind for s in segs] == ["LINE"] and worst < 1e-9

    def z(s):        # grade 3 % into a 40 m crest curve to -2 %, then straight on
        s = np.asarray(s, dtype=float)
        t = np.clip(s - 20.0, 0.0, 40.0)
        return 5.0 + 0.03 * s - 0.05 / 80.0 * (t * t + 80.0 * np.maximum(s - 60.0, 0.0))
    vsegs, vworst, _ = fit_vertical(z, 0.0, 80.0)
    assert vworst <= TOLERANCE
    assert "PARABOLICARC" in {s.kind for s in vsegs}
    v = Alignment("v", [], vsegs)
    assert np.abs(v.z(np.linspace(0, 80, 200)) - z(np.linspace(0, 80, 200))).max() <= TOLERANCE
    for a, b in zip(vsegs[:-1], vsegs[1:]):        # C1: heights and gradients continue
        assert a.height(b.start) == pytest.approx(b.start_height, abs=1e-9)
        assert a.end_gradient == pytest.approx(b.start_gradient, abs=1e-12)


def _has_vertex(sampled: np.ndarray, ring: np.ndarray, tol: float) -> bool:
    d = np.linalg.norm(ring[:, None, :] - sampled[None, :, :], axis=2).min(axis=1)
    return bool(d.max() <= tol)


class _Arc:
    """A plan arc of radius ``radius`` (left turn) from the origin along +x: the slab fitter's
    alignment interface (``point_xy``, ``tangent_xy``) at stations s."""

    def __init__(self, radius: float):
        self.r = radius

    def point_xy(self, s):
        a = np.asarray(s, dtype=float) / self.r
        return np.column_stack([self.r * np.sin(a), self.r * (1 - np.cos(a))])

    def tangent_xy(self, s):
        a = np.asarray(s, dtype=float) / self.r
        return np.column_stack([np.cos(a), np.sin(a)])


def test_curvature_is_significant_only_against_the_decks_measured_centres():
    rng = np.random.default_rng(7)
    st = np.linspace(1.0, 56.0, 20)
    # a straight deck (centres on y = 0, 3 mm noise) with a 10 km arc fitted to it: its sagitta
    # (4 cm) shows in the centres' offsets from the arc, a line explains them: a line
    arc = _Arc(10_000.0)
    offsets = -arc.point_xy(st)[:, 1] + rng.normal(0, 0.003, len(st))
    assert not curvature_significant(arc, st, offsets)
    # a real R = 800 m curve over a 20 m deck (6 cm sagitta) measured within 2 mm: an arc
    short = np.linspace(0.5, 19.5, 12)
    assert curvature_significant(_Arc(800.0), short, rng.normal(0, 0.002, len(short)))
    # and R = 150 m, the family's tightest
    assert curvature_significant(_Arc(150.0), st, rng.normal(0, 0.003, len(st)))


def test_corresponding_rings_keep_every_outline_with_one_point_count():
    rng = np.random.default_rng(4)
    base = np.array([[-3, -0.3], [-2.5, -1.0], [2.5, -1.0], [3, -0.3], [3, 0], [-3, 0]], dtype=float)
    rings = []
    for k in range(6):
        r = base + rng.normal(0, 0.01, base.shape)
        # extra vertices on some edges, and a different start vertex for each ring
        extra = (r[1] + r[2]) / 2 + [0.3 * k, -0.03]
        r = np.insert(r, 2, extra, axis=0)
        rings.append(np.roll(r, k, axis=0))
    out = corresponding_rings(rings)
    assert out.shape[0] == 6 and out.shape[2] == 2 and out.shape[1] >= len(rings[0])
    for r, o in zip(rings, out):
        assert shapely.Polygon(o).area == pytest.approx(shapely.Polygon(r).area, rel=2e-3)
        assert _has_vertex(o, r, 0.005)                            # its own corners are kept
        gaps = np.linalg.norm(np.roll(o, -1, axis=0) - o, axis=1)
        assert gaps.min() > CLEARANCE                               # no (near) duplicates: GEM111
        assert shapely.Polygon(o).is_valid and shapely.Polygon(o).exterior.is_ccw
    # corresponding corners: point i of every ring is the same corner (within the noise)
    corner = np.argmin(np.linalg.norm(out[0] - base[1], axis=1))
    assert np.linalg.norm(out[:, corner] - base[1], axis=1).max() < 0.05


def test_open_narrow_keeps_a_millimetre_of_clearance():
    # a notch whose tip comes 0.03 mm from the opposite edge (near self-touching)
    ring = np.array([[0, 0], [4, 0], [4, 1], [2.05, 1], [2.0, 0.00003], [1.95, 1], [0, 1]], dtype=float)
    assert min_clearance(ring) < 1e-4
    fixed = open_narrow(ring)
    assert min_clearance(fixed) >= CLEARANCE
    assert shapely.Polygon(fixed).area == pytest.approx(shapely.Polygon(ring).area, rel=0.01)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert open_narrow(square) is square


def test_pset_names_leave_the_standard_prefix_alone():
    assert pset_name("Pset_SlabSliceProperties") == "BridgeTwin_SlabSlice"
    assert pset_name("Pset_PierShape") == "BridgeTwin_PierShape"
    assert pset_name("BridgeTwin_Element") == "BridgeTwin_Element"


# --------------------------------------------------------------------------------------------------
# the written file

@pytest.fixture(scope="module")
def mini(mini_seed3, mini_seed3_model, tmp_path_factory):
    """(model, {deck: IFC path}, cluster folder) of the seed-3 mini bridge."""
    out = tmp_path_factory.mktemp("mini-ifc43")
    model = mini_seed3_model
    paths = {deck: write_ifc(model, out / f"mini_{deck}.ifc", deck=deck, crs_name="epsg:25832")
             for deck in ("sectioned", "slices")}
    return model, paths, mini_seed3.folder


@pytest.mark.parametrize("deck", ["sectioned", "slices"])
def test_every_file_passes_the_express_rules(mini, deck):
    _, paths, _ = mini
    r = subprocess.run([sys.executable, "-m", "ifcopenshell.validate", "--rules", str(paths[deck])],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    f = ifcopenshell.open(str(paths[deck]))
    view = "Alignment-basedView" if deck == "sectioned" else "ReferenceView"
    assert f.header.file_description.description == (f"ViewDefinition [{view}]",)
    crs = f.by_type("IfcProjectedCRS")
    assert len(crs) == 1 and crs[0].Name == "EPSG:25832"
    for ps in f.by_type("IfcPropertySet"):               # PSE001: Pset_ only for standard sets
        if ps.Name.startswith("Pset_"):
            template = ifcopenshell.util.pset.get_template("IFC4X3").get_by_name(ps.Name)
            assert template is not None, ps.Name
    for lv in f.by_type("IfcPropertyListValue"):         # WR31: one value type per list
        assert len({v.is_a() for v in lv.ListValues or ()}) <= 1, lv


def test_the_alignment_is_aggregated_placed_and_stationed(mini):
    model, paths, _ = mini
    f = ifcopenshell.open(str(paths["sectioned"]))
    (al,) = f.by_type("IfcAlignment")
    project = f.by_type("IfcProject")[0]
    assert ifcopenshell.util.element.get_aggregate(al) == project                       # ALB004
    assert al.ObjectPlacement.is_a("IfcLocalPlacement")                                 # ALB030
    nested = [o for rel in al.IsNestedBy for o in rel.RelatedObjects]
    assert {o.is_a() for o in nested} >= {"IfcAlignmentHorizontal", "IfcAlignmentVertical", "IfcReferent"}
    (ref,) = [o for o in nested if o.is_a("IfcReferent")]                               # ALB010
    assert ref.ObjectPlacement.PlacementRelTo == al.ObjectPlacement
    reps = {r.RepresentationIdentifier: r.Items[0].is_a() for r in al.Representation.Representations}
    assert reps == {"FootPrint": "IfcCompositeCurve", "Axis": "IfcGradientCurve"}
    fit = ifcopenshell.util.element.get_psets(al)["BridgeTwin_AlignmentFit"]
    h_kinds = [s.DesignParameters.PredefinedType for rel in
               ifcopenshell.api.alignment.get_horizontal_layout(al).IsNestedBy for s in rel.RelatedObjects]
    assert h_kinds[:-1] == [s.kind for s in model.alignments[0].horizontal]   # + the zero-length end
    # within tolerance of the fitted curve, or a straight deck's one LINE (its noise radius dropped)
    assert fit["VerticalMax"] <= TOLERANCE
    assert fit["HorizontalMax"] <= TOLERANCE or (h_kinds[:-1] == ["LINE"] and fit["HorizontalMax"] < 0.05)


def test_the_deck_is_one_sectioned_solid_with_consistent_sections(mini):
    model, paths, _ = mini
    f = ifcopenshell.open(str(paths["sectioned"]))
    (solid,) = f.by_type("IfcSectionedSolidHorizontal")
    assert solid.Directrix.is_a("IfcGradientCurve")
    counts = set()
    for prof in solid.CrossSections:
        assert prof.is_a("IfcArbitraryClosedProfileDef")
        pts = np.array(prof.OuterCurve.Points.CoordList)
        counts.add(len(pts))
        assert np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1).min() > CLEARANCE   # GEM111
        assert min_clearance(pts) >= CLEARANCE
    assert len(counts) == 1                                                   # IfcOpenShell#4501
    stations = [p.Location.DistanceAlong.wrappedValue for p in solid.CrossSectionPositions]
    assert np.all(np.diff(stations) > 0)
    deck = next(e for e in model.elements if e.kind == "slab")
    (slab,) = f.by_type("IfcSlab")
    assert not ifcopenshell.util.element.get_parts(slab)                      # no slices: no joints
    psets = ifcopenshell.util.element.get_psets(slab)
    slices = sorted(n for n in psets if n.startswith("BridgeTwin_SlabSlice_"))
    assert len(slices) == len(deck.solids)
    assert psets[slices[3]]["Station"] == pytest.approx(deck.slice_properties[3]["Station"])
    ids = {r.RepresentationIdentifier for r in slab.Representation.Representations}
    assert ids == {"Body", "Body-FallBack"}
    # every element is one solid: nothing is aggregated into slices
    assert all(not ifcopenshell.util.element.get_parts(e) for e in f.by_type("IfcElement"))


def _volume(shape) -> float:
    v = np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)
    return mesh_volume(v, np.asarray(shape.geometry.faces).reshape(-1, 3))


def test_opencascade_and_cgal_agree_on_every_element(mini):
    model, paths, _ = mini
    f = ifcopenshell.open(str(paths["sectioned"]))
    settings = ifcopenshell.geom.settings()
    by_name = {e.name: e for e in model.elements}
    with quiet_stdout():
        for el in f.by_type("IfcElement"):
            reps = {r.RepresentationIdentifier: r for r in el.Representation.Representations}
            # the deck's IfcSectionedSolidHorizontal has no volume both kernels build (see the
            # next test): they are compared on its Body-FallBack, the tessellation every consumer builds
            rep = reps.get("Body-FallBack", reps["Body"])
            vols = [_volume(ifcopenshell.geom.create_shape(settings, el, rep, geometry_library=lib))
                    for lib in ("opencascade", "cgal")]
            assert vols[0] > 0 and vols[1] == pytest.approx(vols[0], rel=0.01), el.Name
            m = by_name[el.Name]
            if m.body is not None:
                assert vols[0] == pytest.approx(mesh_volume(*loft_mesh(m.body)), rel=0.01)


def test_the_sectioned_deck_itself_lies_on_the_loft(mini):
    """The real IfcSectionedSolidHorizontal, as each kernel of the pinned ifcopenshell builds it.

    Measured with 0.9.0.post1 (the only release on PyPI; IfcOpenShell#7674 is closed upstream, the
    fix is not in this wheel): OpenCASCADE builds the side faces where the sections say, but its caps
    are wrong (a 4-point rectangle along a LINE gets the start section again and the first sampled
    step's section as extra forward-facing faces: 54.3 m3 for 80; on a twinned deck faces are also
    missing), whatever the settings (reorient-shells, function-step-type/-param, weld-vertices; the
    hybrid kernel is the same).  CGAL fails on every IfcSectionedSolidHorizontal.  So the side surface
    is checked here against the loft, and a volume only where a kernel builds one that closes."""
    model, paths, _ = mini
    f = ifcopenshell.open(str(paths["sectioned"]))
    deck = next(e for e in model.elements if e.kind == "slab")
    (slab,) = f.by_type("IfcSlab")
    body = next(r for r in slab.Representation.Representations if r.RepresentationIdentifier == "Body")
    assert body.Items[0].is_a("IfcSectionedSolidHorizontal")
    lv, lf = loft_mesh(deck.body)
    with quiet_stdout():
        occ = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), slab, body)
        try:
            cgal = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), slab, body,
                                                  geometry_library="cgal")
        except RuntimeError:
            cgal = None
    v = np.asarray(occ.geometry.verts, dtype=float).reshape(-1, 3)
    assert len(v) > 0
    assert point_to_mesh_distance(v, lv, lf).max() < 0.02           # every vertex on the deck's surface
    # it runs the whole deck: its extent along the deck is the loft's
    axis = deck.body.rings[-1].mean(axis=0) - deck.body.rings[0].mean(axis=0)
    axis /= np.linalg.norm(axis)
    assert np.ptp(v @ axis) == pytest.approx(np.ptp(lv @ axis), rel=0.01)
    if cgal is not None:        # a kernel that builds it must build its volume
        assert _volume(cgal) == pytest.approx(mesh_volume(lv, lf), rel=0.01)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_web_ifc_makes_a_mesh_for_every_element(mini):
    _, paths, _ = mini
    assert (ROOT / "node_modules" / "web-ifc").is_dir(), "run 'make install' (npm ci) first"
    for deck, path in paths.items():
        r = subprocess.run(["node", str(ROOT / "tests" / "webifc_meshes.js"), str(path)],
                           capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert r.returncode == 0, r.stderr[-2000:]
        # web-ifc logs what it cannot read ("Unsupported curve type") on stdout too
        meshes = {d["id"]: d for d in map(json.loads, (ln for ln in r.stdout.splitlines()
                                                          if ln.startswith("{")))}
        f = ifcopenshell.open(str(path))
        for el in f.by_type("IfcElement"):
            if el.Representation is not None:
                assert meshes.get(el.id(), {}).get("triangles", 0) > 0, (deck, el.Name)


def test_cli_twin_takes_the_deck_and_crs_options(mini, tmp_path, capsys):
    _, _, clusters = mini
    target = tmp_path / "paper.ifc"
    assert cli_main(["--quiet", "twin", str(clusters), "-o", str(target), "--deck", "slices",
                     "--crs", "EPSG:2157"]) == 0
    f = ifcopenshell.open(str(target))
    assert f.by_type("IfcProjectedCRS")[0].Name == "EPSG:2157" and not f.by_type("IfcAlignment")
    assert any(ifcopenshell.util.element.get_parts(e) for e in f.by_type("IfcSlab"))
    assert cli_main(["twin", str(clusters), "-o", str(tmp_path / "x.ifc"), "--crs", "25832"]) == 2
    assert "AUTHORITY:CODE" in capsys.readouterr().err

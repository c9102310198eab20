"""A deck's direction of travel read from evidence, not from its plan outline's long axis alone:
short decks wider than long (issue 12: a 12 m long, 13 m wide slab was modelled across)."""

import numpy as np
import pytest

from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.fit import twin
from bridgetwin_core.fit.slab import DeckHints, deck_hints, fit_slab_with_alignment
from bridgetwin_core.geometry import concat_meshes, point_to_mesh_distance, sample_surface
from bridgetwin_core.mesh import extrusion_mesh, loft_mesh
from bridgetwin_core.synth.bridge import BridgeSpec, ScanSpec, build
from bridgetwin_core.synth.scanner import scan
from clouds import BOX_SECTION, Deck
from shapely.geometry import Polygon as _Polygon
from shapely.geometry.polygon import orient as _orient

# a cantilevered deck section (offset, height above the profile), m: the one test_fit_slab uses
CANTILEVER = _orient(_Polygon([(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1),
                               (3.0, -0.3), (5.0, -0.2), (5.0, 0.0), (0.0, 0.12)]), 1.0)


def _axial_off(axis, heading) -> float:
    """Degrees between a fitted axis and a heading (radians), as lines (either way)."""
    a = np.degrees(np.arctan2(axis[1], axis[0])) - np.degrees(heading)
    return float(abs((a + 90.0) % 180.0 - 90.0))


def _short_wide_bridge(skew: float):
    """A single-span solid slab 12 m long and 13 m wide, built and scanned by synth directly
    (thin cantilever wings, crossfall and grade; one side and under the deck scanned)."""
    spec = BridgeSpec(kind="slab", spans=[12.0], width=13.0,
                      alignment=dict(bearing=0.7, z0=8.0, grade=0.02, cross_slope=0.02),
                      skew_deg=skew, clearance=6.0, slab_thickness=0.8, core_width=8.0,
                      cantilever_root=0.45, cantilever_tip=0.25, chamfer=0.4,
                      scan=ScanSpec(angular_step_deg=0.5, under_offsets=(1.0,), beside_sides=("left",),
                                    beside_distance=5.0, beside_per_side=1, deck_stations=1))
    bridge = build(spec, preset="test", seed=3)
    return bridge, scan(bridge).points


@pytest.mark.parametrize("skew", [0.0, 30.0])
def test_short_wide_slab_runs_along_its_constant_cross_section(skew, tmp_path):
    bridge, points = _short_wide_bridge(skew)
    deck = next(c for c in bridge.components if c.label == "slab")
    model = twin(ClusterSet([Cluster("slab", deck.name, points[deck.name])]))
    el = next(e for e in model.elements if e.kind == "slab")
    pset = el.psets["Pset_SlabProperties"]
    axis = np.array([float(v) for v in pset["AlignmentAxis"].split(",")])
    assert _axial_off(axis, 0.7) < 1.5                    # along the deck, not across it
    assert pset["DirectionSource"] == "cross-section"
    assert pset["Skew"] == pytest.approx(skew, abs=1.5)
    assert pset["MinRadius"] > 5000.0                     # straight
    chosen = next(c for c in model.chosen if c.parameter == "direction")
    assert chosen.value == "cross-section" and "cross-section" in chosen.reason
    # the model lies on the true deck: generous floor (measured 3-5 mm mean)
    v, f = loft_mesh(el.body) if el.body is not None else concat_meshes([extrusion_mesh(s) for s in el.solids])[:2]
    d = point_to_mesh_distance(sample_surface(v, f, 8000, seed=1), deck.mesh.vertices, deck.mesh.faces)
    assert float(d.mean()) < 0.012
    # the reason reaches the IFC's slab property set
    import ifcopenshell
    import ifcopenshell.util.element
    from bridgetwin_core.ifc import write_ifc
    f_ifc = ifcopenshell.open(str(write_ifc(model, tmp_path / "short.ifc")))
    slab = next(e for e in f_ifc.by_type("IfcSlab") if e.Name == el.name)
    props = ifcopenshell.util.element.get_psets(slab)
    assert any(p.get("DirectionSource") == "cross-section" for p in props.values())


def test_long_deck_keeps_its_length_direction():
    """A deck longer than wide whose outline also has ends: the evidence agrees with the sides."""
    deck = Deck(CANTILEVER, radius=None, length=30.0, heading=np.radians(20.0))
    el, al, _ = fit_slab_with_alignment(Cluster("slab", "deck", deck.scan(150000, np.random.default_rng(4))),
                                        slices=10)
    assert _axial_off(al.axis, np.radians(20.0)) < 0.5
    assert el.psets["Pset_SlabProperties"]["DirectionSource"] in ("cross-section", "outline")


def test_a_uniform_plate_wider_than_long_takes_its_girders_or_caps_direction():
    """A plate of one depth (a beam-and-slab deck's slab) 6 m long and 8 m wide: its own points
    cannot tell; the girders under it run along it, its pier caps across it."""
    heading = np.radians(35.0)
    deck = Deck(BOX_SECTION, radius=None, length=6.0, heading=heading)
    pts = deck.scan(80000, np.random.default_rng(5), sigma=0.002)
    along = np.array([np.cos(heading), np.sin(heading)])
    across = np.array([-along[1], along[0]])
    el, al, _ = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8)
    assert el.psets["Pset_SlabProperties"]["DirectionSource"] == "outline"
    assert _axial_off(al.axis, heading + np.pi / 2) < 1.0      # the long way: across, as before
    el, al, _ = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8,
                                        hints=DeckHints(along=np.tile(along, (4, 1))))
    assert el.psets["Pset_SlabProperties"]["DirectionSource"] == "girders"
    assert _axial_off(al.axis, heading) < 1.0
    el, al, _ = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8,
                                        hints=DeckHints(across=np.tile(across, (2, 1))))
    assert el.psets["Pset_SlabProperties"]["DirectionSource"] == "pier caps"
    assert _axial_off(al.axis, heading) < 1.0
    # girders that disagree among themselves decide nothing
    mixed = np.array([along, across, along, across])
    el, _, _ = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8, hints=DeckHints(along=mixed))
    assert el.psets["Pset_SlabProperties"]["DirectionSource"] == "outline"


def test_deck_hints_take_elongated_components_under_the_deck():
    rng = np.random.default_rng(6)
    slab = np.column_stack([rng.uniform(0, 6, 5000), rng.uniform(0, 8, 5000), rng.uniform(9, 9.5, 5000)])
    girder = np.column_stack([rng.uniform(0.2, 5.8, 2000), rng.normal(2.0, 0.2, 2000), rng.uniform(8, 9, 2000)])
    cap = np.column_stack([rng.normal(3.0, 0.3, 2000), rng.uniform(0.5, 7.5, 2000), rng.uniform(7, 8, 2000)])
    far = girder + np.array([100.0, 0.0, 0.0])           # another deck's girder
    column = np.column_stack([rng.normal(3, 0.3, 500), rng.normal(4, 0.3, 500), rng.uniform(0, 7, 500)])
    h = deck_hints(slab, [girder, far], [cap, column])
    assert h.along.shape == (1, 2) and abs(h.along[0, 0]) > 0.99
    assert h.across.shape == (1, 2) and abs(h.across[0, 1]) > 0.99

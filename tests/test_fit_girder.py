"""Girder fitter: catalogue matching on synthetic scans of catalogue sections, and the fallback."""

import numpy as np
import pytest

from bridgetwin_core.catalogue import get_section, load_catalogue
from bridgetwin_core.clusters import Cluster
from bridgetwin_core.errors import FitError
from bridgetwin_core.fit.girder import GirderContext, fit_girder
from clouds import GIRDER_START as START, scan_girder

CASES = [("AASHTO Type IV", "AASHTO I-beam"), ("AASHTO Type II", "AASHTO I-beam"),
         ("BT-63", "AASHTO-PCI bulb-tee"), ("WF50G", "WSDOT wide-flange girder"),
         ("Y4", "Y beam (IE/UK)"), ("SY2", "SY beam (IE/UK)")]


@pytest.mark.parametrize("mode", ["full", "one_side"])
@pytest.mark.parametrize("name,family", CASES)
def test_catalogue_section_is_recognised(name, family, mode):
    rng = np.random.default_rng(len(name) * 7 + len(mode))
    sec = get_section(name)
    length = 24.0
    pts, t = scan_girder(sec.profile, length, 8000, rng, mode=mode)
    el = fit_girder(Cluster("girder", "girder_1", pts))
    p = el.psets["Pset_GirderProperties"]
    assert el.kind == "girder" and not el.flags
    assert p["GirderType"] == name and p["Family"] == family
    assert p["MatchResidual"] < 0.006                  # ~ the 2.5 mm noise
    assert p["Length"] == pytest.approx(length, abs=0.03)
    assert p["Slope"] == pytest.approx(0.02, abs=0.002)
    assert p["Source"] == sec.source
    assert set(p) >= {"GirderType", "Family", "Length", "Slope", "MatchResidual",
                      "BottomFlangeWidth", "Depth", "Source"}
    solid, = el.solids
    assert np.degrees(np.arccos(min(1.0, float(solid.z_axis @ t)))) < 0.1
    assert np.linalg.norm(solid.origin - START) < 0.02        # start bottom-middle point
    assert abs(solid.x_axis[2]) < 1e-9                        # x horizontal, across
    assert solid.y_axis[2] > 0.99                             # y up
    assert solid.depth == pytest.approx(length, abs=0.03)
    np.testing.assert_allclose(solid.profile.points, sec.profile)
    # the placed profile reproduces the scanned surface: the end soffit centre
    end = solid.to_world([0.0, 0.0, solid.depth])
    assert np.linalg.norm(end - (START + length * t)) < 0.03


@pytest.mark.parametrize("name", ["AASHTO Type IV", "WF50G", "BT-63"])
def test_soffit_and_one_web_only(name):
    rng = np.random.default_rng(5)
    pts, _ = scan_girder(get_section(name).profile, 20.0, 6000, rng, mode="soffit_web")
    el = fit_girder(Cluster("girder", "g", pts))
    assert el.psets["Pset_GirderProperties"]["GirderType"] == name


def test_soffit_and_web_of_sy_beam_needs_the_depth_to_tell_sizes_apart():
    rng = np.random.default_rng(6)
    pts, _ = scan_girder(get_section("SY2").profile, 28.0, 6000, rng, mode="soffit_web")
    p = fit_girder(Cluster("girder", "g", pts)).psets["Pset_GirderProperties"]
    assert p["Family"] == "SY beam (IE/UK)"           # SY1..SY6 share everything below the top
    p = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=1.6, span_length=28.0)
                   ).psets["Pset_GirderProperties"]
    assert p["GirderType"] == "SY2" and p["SpanLength"] == 28.0


def test_box_beam_falls_back_to_stacked_slices():
    rng = np.random.default_rng(9)
    ring = np.array([[0.5, 0.0], [0.5, 1.0], [-0.5, 1.0], [-0.5, 0.0]])
    pts, t = scan_girder(ring, 18.0, 8000, rng, mode="full")
    el = fit_girder(Cluster("girder", "box", pts), slices=8)
    p = el.psets["Pset_GirderProperties"]
    assert "girder_catalogue_fallback" in el.flags
    assert p["GirderType"] == "unmatched"
    assert len(el.solids) == 8 == len(el.slice_properties)
    for sp in el.slice_properties:
        assert sp["Area"] == pytest.approx(1.0, rel=0.05)
    assert sum(sp["Length"] for sp in el.slice_properties) == pytest.approx(18.0, abs=0.03)
    assert np.linalg.norm(el.solids[0].origin - START) < 0.03


def test_catalogue_without_the_section_falls_back_or_picks_another():
    rng = np.random.default_rng(10)
    pts, _ = scan_girder(get_section("WF50G").profile, 22.0, 6000, rng, mode="full")
    only_aashto = [s for s in load_catalogue() if s.family == "AASHTO I-beam"]
    el = fit_girder(Cluster("girder", "g", pts), catalogue=only_aashto)
    assert "girder_catalogue_fallback" in el.flags
    el = fit_girder(Cluster("girder", "g", pts), tolerance=0.001)   # nothing is that close
    assert "girder_catalogue_fallback" in el.flags


def test_too_few_or_degenerate_points_raise_fit_error():
    rng = np.random.default_rng(11)
    with pytest.raises(FitError, match="only 50 points"):
        fit_girder(Cluster("girder", "g", rng.normal(size=(50, 3))))
    blob = rng.normal(size=(2000, 3))
    with pytest.raises(FitError, match="not elongated"):
        fit_girder(Cluster("girder", "g", blob))
    flat = np.column_stack([rng.uniform(0, 20, 2000), rng.uniform(0, 1, 2000), np.zeros(2000)])
    with pytest.raises(FitError, match="no depth"):
        fit_girder(Cluster("girder", "g", flat))


def test_context_depth_with_a_haunch_still_picks_the_section():
    rng = np.random.default_rng(12)
    pts, _ = scan_girder(get_section("SY3").profile, 30.0, 6000, rng, mode="soffit_web")
    p = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=1.75)).psets["Pset_GirderProperties"]
    assert p["GirderType"] == "SY3"                    # 5 cm haunch: not SY4 (1.8 m), not SY2


def _axis_angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


@pytest.mark.parametrize("mode", ["full", "one_side"])
def test_placement_is_exact_despite_skewed_coverage_and_strays(mode):
    """The scan covers the two sides unevenly along the girder (so the principal direction of
    the points is off the axis) and carries strays: far mixed pixels, a clump of points past the
    end.  The soffit centre line must still be on the true one within a few mm."""
    rng = np.random.default_rng(41 + len(mode))
    sec = get_section("WF50G")
    length = 22.0
    pts, t = scan_girder(sec.profile, length, 20000, rng, mode=mode, slope=0.015)
    rel = pts - START
    s = rel @ t
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    across = rel @ h
    frac = s / length
    keep_p = np.where(across > 0, 0.15 + 0.85 * frac, 1.0 - 0.85 * frac)
    pts = pts[rng.uniform(0, 1, len(pts)) < keep_p]
    far = START + rng.uniform([-3, -3, -2], [25, 6, 3], (15, 3))
    past_end = START + (length + 0.8) * t + rng.normal(0, 0.05, (12, 3))
    el = fit_girder(Cluster("girder", "g", np.vstack([pts, far, past_end])))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "WF50G"
    solid, = el.solids
    assert np.linalg.norm(solid.origin - START) < 0.006
    end = solid.to_world([0.0, 0.0, solid.depth])
    assert np.linalg.norm(end - (START + length * t)) < 0.006
    assert _axis_angle_deg(solid.z_axis, t) < 0.02
    assert p["Slope"] == pytest.approx(0.015, abs=2e-4)
    assert p["Length"] == pytest.approx(length, abs=0.02)


def test_a_lone_point_past_the_end_on_the_top_flange_does_not_lengthen_the_girder():
    """A mislabelled slab point 1.4 m beyond the girder's start, at its top flange's level (on
    the outline's extension): the end window must reach past it to the girder's first points,
    so the gap drops it (it made a skewed span's girder 1.2-1.5 m long, 27-51 mm model->truth)."""
    rng = np.random.default_rng(17)
    sec = get_section("BT-72")
    length = 22.0
    pts, t = scan_girder(sec.profile, length, 12000, rng, mode="one_side", slope=0.015)
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    v = np.cross(t, h)
    top = sec.profile[np.argmax(sec.profile[:, 1])]
    stray = START - 1.4 * t + top[0] * h + (top[1] - 0.01) * v
    el = fit_girder(Cluster("girder", "g", np.vstack([pts, stray[None, :]])))
    solid, = el.solids
    assert el.psets["Pset_GirderProperties"]["GirderType"] == "BT-72"
    assert np.linalg.norm(solid.origin - START) < 0.05
    assert solid.depth == pytest.approx(length, abs=0.05)


def test_context_depth_shallower_than_the_visible_girder_is_ignored():
    rng = np.random.default_rng(43)
    pts, _ = scan_girder(get_section("WF42G").profile, 25.0, 8000, rng, mode="one_side")
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=0.95, span_length=25.5))
    assert el.psets["Pset_GirderProperties"]["GirderType"] == "WF42G"
    assert "girder_context_depth_ignored" in el.flags


def test_a_wrong_context_depth_cannot_overturn_a_clearly_better_match():
    rng = np.random.default_rng(44)
    pts, _ = scan_girder(get_section("AASHTO Type IV").profile, 26.0, 8000, rng, mode="full")
    # 19 cm deeper than the section: a poor slab soffit estimate
    p = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=1.565)).psets["Pset_GirderProperties"]
    assert p["GirderType"] == "AASHTO Type IV"


def test_preferred_section_settles_a_girder_whose_top_is_hidden():
    """A Y6 whose web is seen only up to 0.9 m looks like any Y beam of 0.9 m or more; the
    section its neighbours matched is taken when it explains the points."""
    rng = np.random.default_rng(45)
    pts, t = scan_girder(get_section("Y6").profile, 18.0, 8000, rng, mode="full")
    rel = pts - START
    v = np.cross(t, np.cross([0.0, 0.0, 1.0], t) / np.linalg.norm(np.cross([0.0, 0.0, 1.0], t)))
    pts = pts[rel @ v < 0.9]
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(preferred_sections=("Y6",)))
    assert el.psets["Pset_GirderProperties"]["GirderType"] == "Y6"
    # a preferred section that does not fit is not taken
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(preferred_sections=("AASHTO Type IV",)))
    assert el.psets["Pset_GirderProperties"]["GirderType"].startswith("Y")
    assert "girder_preferred_section" not in el.flags


def _variant_ring(name, width_scale, depth_scale):
    """A manufacturer's variant of catalogue section ``name``: its outline scaled about the
    soffit centre (as the random family draws them)."""
    return np.asarray(get_section(name).profile, dtype=np.float64) * np.array([width_scale, depth_scale])


@pytest.mark.parametrize("name,scales", [
    ("WF83G", (0.995, 1.065)),            # 2.235 m: nearer WF83G (2.099) than WF95G (2.400)
    ("BT-54", (1.058, 1.078)),            # 1.479 m: nearer BT-54 (1.372) than BT-63 (1.600)
    ("WF50G", (1.0, 1.12)),               # 1.422 m: nearer WF58G (1.473)
    ("AASHTO Type V", (1.02, 1.08)),      # 1.728 m: nearer Type VI (1.829)
    ("SY5", (0.97, 0.93)),                # 1.767 m: nearer SY4 (1.800)
    ("WF66G", (0.97, 1.09)),              # 1.827 m: nearer WF74G (1.880), as deep as WF74G x 0.97
])
def test_variant_is_named_after_its_base_section_and_flagged_approximate(name, scales):
    """A manufacturer's variant keeps its section's shape (the flange heights scale with the
    depth): it is named after that section, not after the family's section nearest its depth."""
    rng = np.random.default_rng(61)
    ring = _variant_ring(name, *scales)
    pts, t = scan_girder(ring, 24.0, 10000, rng, mode="full")
    el = fit_girder(Cluster("girder", "g", pts))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == name and p["VariantOf"] == name
    assert "girder_approximate_section" in el.flags and p["SectionMatch"] == "approximate"
    assert p["DepthScale"] == pytest.approx(scales[1], abs=0.01)
    assert p["WidthScale"] == pytest.approx(scales[0], abs=0.01)
    depth = float(ring[:, 1].max())
    assert p["VariantDepth"] == pytest.approx(depth, abs=0.015)
    assert p["DepthResidual"] == pytest.approx(depth - get_section(name).depth, abs=0.015)
    # the scaled outline explains it clearly better than any catalogue section
    assert p["MatchResidual"] < min(0.006, 0.8 * p["CatalogueResidual"])
    if "VariantRunnerUp" in p:                   # the evidence of the choice, as numbers
        assert p["VariantRunnerUp"] != name and p["VariantRunnerUpShapeResidual"] > p["VariantShapeResidual"]
    solid, = el.solids
    assert np.ptp(solid.profile.points[:, 1]) == pytest.approx(depth, abs=0.015)
    assert solid.profile.name == f"{name} (variant)"
    assert np.linalg.norm(solid.origin - START) < 0.02


@pytest.mark.parametrize("name,scales,neighbour", [
    ("WF83G", (1.045, 0.933), "WF74G"),      # 1.958 m: as deep as WF74G x 1.04
    ("WF66G", (0.97, 1.09), "WF74G"),        # 1.827 m: as deep as WF74G x 0.97
])
def test_variant_seen_from_one_side_under_a_slab_is_named_after_its_base(name, scales, neighbour):
    """Closely spaced girders scanned from one side: the top is hidden, the slab above gives the
    depth, and the depth-nearest family section scaled to it explains the points almost as well:
    the flange heights still tell the base (the least-scaling rule alone would pick the other)."""
    rng = np.random.default_rng(66)
    ring = _variant_ring(name, *scales)
    depth = float(ring[:, 1].max())
    pts, _ = scan_girder(ring, 24.0, 10000, rng, mode="one_side")
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=depth + 0.01))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == name and "girder_approximate_section" in el.flags
    assert p["VariantDepth"] == pytest.approx(depth, abs=0.015)
    # the span's vote for its base (what the girders seen whole matched) keeps it
    voted = fit_girder(Cluster("girder", "g", pts),
                       context=GirderContext(depth=depth + 0.01, preferred_sections=(name,)))
    assert voted.psets["Pset_GirderProperties"]["GirderType"] == name


@pytest.mark.parametrize("name, scales", [("SY4", (0.963, 0.95)), ("SY3", (1.0, 1.0)), ("WF50G", (1.0, 1.0))])
def test_far_noisy_scan_tells_a_variant_from_an_exact_section(name, scales):
    """A far scan (6 mm more noise): an exact section's residual is then several mm.  A 5 %
    variant still explains its points better than noise can (the paired test), and an exact
    section stays exact: the noise's bias toward a narrower outline does not make it a variant."""
    rng = np.random.default_rng(63)
    ring = _variant_ring(name, *scales)
    depth = float(ring[:, 1].max())
    pts, _ = scan_girder(ring, 24.0, 10000, rng, mode="full")
    pts = pts + rng.normal(0.0, 0.006, pts.shape)
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=depth + 0.01))
    p = el.psets["Pset_GirderProperties"]
    exact = scales == (1.0, 1.0)
    assert p["GirderType"] == name
    assert p["SectionMatch"] == ("exact" if exact else "approximate")


def test_exact_section_is_not_a_variant():
    rng = np.random.default_rng(62)
    pts, _ = scan_girder(get_section("WF58G").profile, 24.0, 10000, rng, mode="one_side")
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=1.49))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "WF58G" and p["SectionMatch"] == "exact"
    assert "girder_approximate_section" not in el.flags and "DepthScale" not in p


def test_shallow_variant_with_a_hidden_top_takes_the_depth_from_the_slab_above():
    """An 8 % shallower Y1 seen from below: its visible part fits Y1 as well, but Y1 does not fit
    under the slab (the context depth); the variant takes the room's depth."""
    rng = np.random.default_rng(63)
    ring = _variant_ring("Y1", 1.0, 0.92)
    pts, t = scan_girder(ring, 18.0, 8000, rng, mode="full")
    h = np.cross([0.0, 0.0, 1.0], t)
    v = np.cross(t, h / np.linalg.norm(h))
    pts = pts[(pts - START) @ v < 0.3]                    # the bottom bulb only: the web is hidden
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(depth=0.65))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "Y1" and "girder_approximate_section" in el.flags
    assert p["VariantDepth"] == pytest.approx(0.644, abs=0.02)


def test_a_cluttered_girder_takes_the_spans_section_rather_than_slices():
    """A third of the points are clutter (mislabelled neighbours): too few on any outline for a
    match of its own, but the span's section explains the rest."""
    rng = np.random.default_rng(64)
    sec = get_section("Y6")
    pts, t = scan_girder(sec.profile, 18.0, 6000, rng, mode="full")
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    v = np.cross(t, h)
    n = 3200
    clutter = (START + rng.uniform(0, 18.0, n)[:, None] * t + rng.uniform(-0.7, 0.7, n)[:, None] * h
               + rng.uniform(0.1, 1.15, n)[:, None] * v)
    pts = np.vstack([pts, clutter])
    alone = fit_girder(Cluster("girder", "g", pts))
    assert "girder_catalogue_fallback" in alone.flags
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(preferred_sections=("Y6",)))
    assert el.psets["Pset_GirderProperties"]["GirderType"] == "Y6"
    assert "girder_catalogue_fallback" not in el.flags


def test_variant_match_is_carried_by_the_ifc(tmp_path):
    """The approximate match, its scales and residuals and the flag reach the IFC file."""
    import ifcopenshell
    import ifcopenshell.util.element
    from bridgetwin_core.ifc import write_ifc
    from bridgetwin_core.model import BridgeModel

    rng = np.random.default_rng(65)
    pts, _ = scan_girder(_variant_ring("WF50G", 1.0, 1.07), 20.0, 8000, rng, mode="full")
    el = fit_girder(Cluster("girder", "girder_1", pts))
    path = write_ifc(BridgeModel([el], origin=[0.0, 0.0, 0.0], name="variant"), tmp_path / "v.ifc")
    f = ifcopenshell.open(str(path))                      # kept: its entities live in it
    beam, = f.by_type("IfcBeam")
    psets = ifcopenshell.util.element.get_psets(beam)
    p = psets["BridgeTwin_Girder"]
    assert p["GirderType"] == "WF50G" and p["SectionMatch"] == "approximate"
    assert p["DepthScale"] == pytest.approx(1.07, abs=0.01)
    assert isinstance(p["MatchResidual"], float) and isinstance(p["CatalogueResidual"], float)
    assert "girder_approximate_section" in str(psets["BridgeTwin_Element"]["Flags"])


@pytest.mark.parametrize("name,scales", [("WF66G", (0.97, 1.09)), ("AASHTO Type IV", (1.03, 1.07)),
                                         ("BT-63", (1.0, 0.93)), ("SY4", (0.98, 0.94))])
def test_partly_seen_girders_take_their_spans_type_and_geometry(name, scales):
    """Closely spaced girders of one span scanned from one side: two are seen whole, three only by
    their bottom flange and a strip of web (30-50 cm).  Alone, the hidden ones fit many sections
    alike; the span's vote gives them the type and the scales of the girders seen whole, and the
    slab above bounds their depth."""
    from bridgetwin_core.fit.twin import _vote_girder_sections

    ring = _variant_ring(name, *scales)
    depth = float(ring[:, 1].max())
    rng = np.random.default_rng(67)
    girders, elements = [], []
    for i, cut in enumerate([None, None, 0.3, 0.4, 0.5]):
        pts, t = scan_girder(ring, 24.0, 8000, rng, mode="one_side")
        if cut:
            h = np.cross([0.0, 0.0, 1.0], t)
            v = np.cross(t, h / np.linalg.norm(h))
            pts = pts[(pts - START) @ v < cut]
        c = Cluster("girder", f"g{i}", pts)
        ctx = GirderContext(slab="deck", span_index=0, span_length=24.0, depth=depth + 0.03)
        elements.append(fit_girder(c, context=ctx))
        girders.append((c, ctx, i))
    _vote_girder_sections(girders, elements, max_edge=None, slices=20)
    for el in elements:
        p = el.psets["Pset_GirderProperties"]
        assert p["GirderType"] == name and "girder_approximate_section" in el.flags
        assert p["VariantDepth"] == pytest.approx(depth, abs=0.015)
        assert p["WidthScale"] == pytest.approx(scales[0], abs=0.015)
    for el in elements[2:]:
        if "girder_span_section" in el.flags:         # placed with the span's geometry
            assert el.psets["Pset_GirderProperties"]["DepthScale"] == pytest.approx(
                elements[0].psets["Pset_GirderProperties"]["DepthScale"], abs=0.011)


def test_a_girder_seen_whole_that_differs_keeps_its_own_section():
    """A span's section is not forced on a girder it does not explain: a whole AASHTO Type IV
    among WF50G variants keeps its type; a hidden one whose room under the slab is too shallow for
    the span's section keeps its own fit."""
    from bridgetwin_core.fit.girder import SpanSection, fit_girder_to_span

    rng = np.random.default_rng(68)
    pts, _ = scan_girder(get_section("AASHTO Type IV").profile, 24.0, 8000, rng, mode="one_side")
    c = Cluster("girder", "g", pts)
    own = fit_girder(c, context=GirderContext(depth=1.4))
    assert fit_girder_to_span(c, SpanSection("WF50G", 1.0, 1.07), own, context=GirderContext(depth=1.4)) is None
    h_pts = pts[pts[:, 2] < START[2] + 0.35]
    c = Cluster("girder", "h", h_pts)
    own = fit_girder(c, context=GirderContext(depth=1.4))
    assert fit_girder_to_span(c, SpanSection("AASHTO Type VI"), own, context=GirderContext(depth=1.4)) is None


@pytest.mark.parametrize("name,scales,neighbour", [("SY2", (1.0, 1.06), "SY3"), ("Y5", (0.96, 1.07), "Y6"),
                                                   ("SY4", (0.956, 0.95), "SY3")])
def test_variant_is_told_from_its_family_neighbour_by_its_flange(name, scales, neighbour):
    # ``neighbour``: the family member as deep as the variant, which it was named after before
    """A variant's outline is scaled as a whole, so its flange's height scales with its depth: a
    6 % deeper SY2 is as deep as SY3 (which shares its bulb), but its bulb is 6 % taller.  The
    flange's scale and the depth name the member it is a variant of; the evidence is recorded."""
    ring = _variant_ring(name, *scales)
    depth = float(ring[:, 1].max())
    pts, _ = scan_girder(ring, 24.0, 8000, np.random.default_rng(71), mode="one_side")
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(span_length=24.0, depth=depth + 0.01))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == name and p["SectionMatch"] == "approximate"
    assert p["VariantDepth"] == pytest.approx(depth, abs=0.015)
    assert p["FamilyFlangeScale"] == pytest.approx(scales[1], abs=0.015)
    assert p["FamilyMargin"] > 0.015 and p["FamilyRunnerUp"] != name
    assert "girder_family_margin_small" not in el.flags


def test_exact_section_keeps_its_name_and_an_unseen_flange_height_decides_nothing():
    """An exact SY3 stays SY3 (flange scale 1); seen by its soffit and the vertical sides of its
    bulb only (its upward faces hidden from below), the flange's height is not observed and the
    family check records no evidence."""
    from bridgetwin_core.fit.girder import _family_member

    sec = get_section("SY3")
    pts, t = scan_girder(sec.profile, 24.0, 8000, np.random.default_rng(72), mode="one_side")
    el = fit_girder(Cluster("girder", "g", pts), context=GirderContext(span_length=24.0, depth=1.71))
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "SY3" and p["SectionMatch"] == "exact"
    assert p["FamilyFlangeScale"] == pytest.approx(1.0, abs=0.01) and "FamilyReplaced" not in p
    # soffit and the bulb's vertical side only: nothing fixes the bulb's height
    rng = np.random.default_rng(73)
    n = 3000
    side = np.column_stack([np.full(n, 0.375), rng.uniform(0.03, 0.24, n)])
    soffit = np.column_stack([rng.uniform(-0.34, 0.34, n), np.zeros(n)])
    pts2d = np.concatenate([side, soffit]) + rng.normal(0, 0.002, (2 * n, 2))
    assert _family_member(pts2d, sec, 1.7, np.zeros(2), load_catalogue()) is None

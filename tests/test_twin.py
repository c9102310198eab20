"""twin(): a small synthetic bridge (curved deck on two pier caps, piers, girders) end to end."""

import dataclasses
import time

import numpy as np
import pytest

from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.errors import Cancelled, FitError
from bridgetwin_core.fit import twin
from bridgetwin_core.fit.twin import girder_context
from bridgetwin_core.model import BridgeModel
from bridgetwin_core.params import TwinParameters
from clouds import BOX_SECTION, GIRDER_START as START, Deck, box_cap, scan_girder, scan_prism


def cylinder(n, rng, centre, radius, z0, z1, sigma=0.003):
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(z0, z1, n)
    p = np.column_stack([centre[0] + radius * np.cos(th), centre[1] + radius * np.sin(th), z])
    return p + rng.normal(0, sigma, p.shape)


@pytest.fixture(scope="module")
def bridge():
    """A 40 m straight deck (grade 2 %) on pier caps at stations 13 and 27 with round piers."""
    rng = np.random.default_rng(21)
    heading = np.radians(20.0)
    deck = Deck(BOX_SECTION, radius=None, length=40.0, grade=0.02, heading=heading,
                start=(0.0, 0.0), z0=10.0)
    d = np.array([np.cos(heading), np.sin(heading)])
    clusters = [Cluster("slab", "slab_deck", deck.scan(150000, rng), "bridge/slab_deck.ply")]
    for i, st in enumerate((13.0, 27.0), start=1):
        c = st * d
        top = 10.0 + 0.02 * st - 0.5
        cap, _ = box_cap(15000, rng, length=7.0, width=1.6, height=1.2, centre=c, bottom=top - 1.2,
                         angle=heading + np.pi / 2)
        clusters.append(Cluster("piercap", f"piercap_{i}", cap, f"bridge/piercap_{i}.ply"))
        clusters.append(Cluster("pier", f"pier_{i}", cylinder(8000, rng, c, 0.6, 0.0, top - 1.2),
                                f"bridge/pier_{i}.ply"))
    return ClusterSet(clusters, origin=np.array([500000.0, 4000000.0, 50.0]), source="bridge")


def test_twin_small_bridge(bridge):
    t0 = time.perf_counter()
    seen = []
    model = twin(bridge, TwinParameters(slices=10), progress=lambda st, f: seen.append((st, f)))
    assert isinstance(model, BridgeModel)
    assert np.allclose(model.origin, bridge.origin)
    assert model.name == "bridge" and model.source == "bridge"
    kinds = sorted(e.kind for e in model.elements)
    assert kinds == ["pier", "pier", "piercap", "piercap", "slab"]
    slab = model.by_kind("slab")[0]
    assert len(slab.solids) == 10 and slab.cluster == "slab_deck"
    caps = model.by_kind("piercap")
    for cap in caps:
        assert cap.psets["Pset_PierCapProperties"]["Area"] == pytest.approx(7.0 * 1.6, rel=0.03)
        assert cap.psets["Pset_PierCapProperties"]["Height"] == pytest.approx(1.2, abs=0.03)
    assert model.parameters["slices"] == 10 and model.parameters["max_edge"] is None
    assert set(model.timings) >= {"slab", "piercap", "total"}
    assert model.timings["total"] >= model.timings["slab"] > 0
    assert model.timings["total"] <= time.perf_counter() - t0     # the stages' times, not more
    assert seen[-1] == ("twin", 1.0) and all(st == "twin" for st, _ in seen)
    assert all(b[1] >= a[1] - 1e-12 for a, b in zip(seen, seen[1:]))


def test_girder_context(bridge):
    """The context for the girder matcher: spans between the supports, soffit height, slope."""
    from bridgetwin_core.fit.slab import fit_slab_with_alignment
    from bridgetwin_core.fit.twin import slab_context

    slab = bridge.get("slab_deck")
    el, al, profiles = fit_slab_with_alignment(slab, slices=10)
    ctx = slab_context(el, al, profiles, bridge.by_label("piercap") + bridge.by_label("pier"))
    assert ctx.span_lengths == pytest.approx([13.0, 14.0, 13.0], abs=0.1)
    assert ctx.slab_slope == pytest.approx(0.02, abs=0.002)
    heading = np.radians(20.0)
    xy = np.array([[20 * np.cos(heading), 20 * np.sin(heading)], [1000.0, 1000.0]])
    z = ctx.soffit(xy)
    assert z[0] == pytest.approx(10.0 + 0.02 * 20 - 0.5, abs=0.01)
    assert np.isnan(z[1])
    # a girder under the deck in the middle span, 1.0 m deep below the soffit
    rng = np.random.default_rng(3)
    s = rng.uniform(14, 26, 4000)
    d = np.array([np.cos(heading), np.sin(heading)])
    pts = np.column_stack([s[:, None] * d + rng.uniform(-0.3, 0.3, (4000, 1)) * [-d[1], d[0]],
                           10.0 + 0.02 * s - 1.5 + rng.normal(0, 0.002, 4000)])
    g = girder_context(Cluster("girder", "girder_s2_g1", pts), ctx)
    assert g.span_length == pytest.approx(14.0, abs=0.1)
    assert g.depth == pytest.approx(1.0, abs=0.02)


def test_twin_errors_name_the_cluster(bridge):
    bad = ClusterSet(list(bridge.clusters[:1]) + [
        Cluster("piercap", "piercap_9", np.random.default_rng(0).uniform(size=(4, 3)), "bridge/piercap_9.ply")],
        source="bridge")
    with pytest.raises(FitError) as info:
        twin(bad, TwinParameters(slices=5))
    text = str(info.value)
    assert "piercap_9" in text and "bridge/piercap_9.ply" in text
    with pytest.raises(FitError, match="no clusters"):
        twin(ClusterSet([], source="empty"))

    def cancel(stage, fraction):
        if fraction > 0.2:
            raise Cancelled()

    with pytest.raises(Cancelled):
        twin(bridge, TwinParameters(slices=5), progress=cancel)


@pytest.mark.perf
def test_twin_speed_floor(bridge):
    """Generous guard for a noisy shared machine (measured ~3-5 s per million points with small
    presets dominated by per-element costs); the benchmark measures the real figure."""
    t = time.perf_counter()
    model = twin(bridge)
    elapsed = time.perf_counter() - t
    assert elapsed < 60.0 * max(bridge.n_points / 1e6, 0.25)
    assert model.timings["total"] <= elapsed + 1e-6


def test_span_section_vote():
    from bridgetwin_core.fit.twin import span_section_vote

    assert span_section_vote(["Y6", "Y6", "Y8", "Y6"]) == "Y6"
    assert span_section_vote(["Y6", "Y8"]) is None                   # no majority
    assert span_section_vote(["Y6", "unmatched", "unmatched"]) is None  # one girder is no vote
    assert span_section_vote(["Y6", "Y6", "unmatched", "unmatched", "Y8"]) == "Y6"
    assert span_section_vote([]) is None
    # one girder alone does not carry a span, however much of it is seen
    assert span_section_vote(["SY4", "SY3", "unmatched"], [1.0, 0.1, 1.0]) is None


def test_room_under_the_slab_is_its_least_height_along_the_girder():
    """A straight girder under a deck on a crest curve touches the slab at its ends; the soffit
    bows 9 cm above it at the middle.  The room is the least height over the girder (its depth),
    not the height at its middle (which would name an SY3 span after SY4)."""
    from bridgetwin_core.catalogue import get_section
    from bridgetwin_core.fit.twin import _girder_depth

    sec = get_section("SY3")
    length = 30.0
    pts, t = scan_girder(sec.profile, length, 8000, np.random.default_rng(5), mode="one_side")
    th = t[:2] / np.linalg.norm(t[:2])
    slope = t[2] / np.linalg.norm(t[:2])

    def soffit(xy):                       # top of the girder plus a bow of 9 cm at its middle
        a = (np.atleast_2d(xy)[:, :2] - START[:2]) @ th
        u = np.clip(a / length, 0.0, 1.0)
        return START[2] + slope * a + sec.depth + 0.09 * 4.0 * u * (1.0 - u)

    centre = pts.mean(axis=0)
    room = _girder_depth(pts, centre, soffit)
    assert room == pytest.approx(sec.depth, abs=0.02)
    assert _girder_depth(pts, centre, lambda xy: np.full(len(np.atleast_2d(xy)), np.nan)) is None


def test_room_is_robust_to_slices_of_the_soffit_estimated_low():
    """The soffit estimate is per deck slice; a third of them bridged 4 cm low (a hidden soffit)
    must not cap the girder's depth at their height (it named exact Y8 spans after Y7): the room
    is the median height less the alignment's bow, plus its least bow, and their scatter is the
    room's tolerance.  On a crest the least room is still where the girder touches."""
    from bridgetwin_core.catalogue import get_section
    from bridgetwin_core.fit.twin import _girder_room

    sec = get_section("Y8")
    length = 30.0
    pts, t = scan_girder(sec.profile, length, 8000, np.random.default_rng(7), mode="one_side")
    th = t[:2] / np.linalg.norm(t[:2])
    slope = t[2] / np.linalg.norm(t[:2])

    class Alignment:                      # stations along the girder, a 9 cm crest over it
        def station_offset(self, xy):
            a = (np.atleast_2d(xy)[:, :2] - START[:2]) @ th
            return a, np.zeros(len(a))

        def z(self, a):
            u = np.clip(np.asarray(a) / length, 0.0, 1.0)
            return START[2] + slope * np.asarray(a) + sec.depth + 0.09 * 4.0 * u * (1.0 - u)

    class Soffit:
        alignment = Alignment()

        def __call__(self, xy):
            a, _ = self.alignment.station_offset(xy)
            return self.alignment.z(a) - np.where(a < length / 3.0, 0.04, 0.0)

    room = _girder_room(pts, pts.mean(axis=0), Soffit())
    assert room is not None
    assert room.depth == pytest.approx(sec.depth, abs=0.02)       # the stations skip 3 % at either end
    assert 0.0 < room.tolerance < 0.03


def test_girders_of_a_span_are_voted_and_odd_ones_refitted():
    """Three Y6 girders seen whole and one whose web top is hidden and whose context depth is
    20 cm off (it matches Y8 alone): the span's vote refits it as Y6.  A girder of another span
    and a genuinely different girder (AASHTO Type IV) keep their own types."""
    from bridgetwin_core.catalogue import get_section
    from bridgetwin_core.fit.girder import GirderContext, fit_girder
    from bridgetwin_core.fit.twin import _vote_girder_sections

    rng = np.random.default_rng(61)
    girders, elements = [], []

    def add(pts, name, ctx):
        c = Cluster("girder", name, pts)
        elements.append(fit_girder(c, context=ctx))
        girders.append((c, ctx, len(elements) - 1))

    for i in range(3):
        pts, _ = scan_girder(get_section("Y6").profile, 18.0, 6000, rng, mode="full")
        add(pts, f"g{i}", GirderContext(slab="deck", span_index=0, span_length=18.0))
    pts, t = scan_girder(get_section("Y6").profile, 18.0, 6000, rng, mode="full")
    h = np.cross([0.0, 0.0, 1.0], t)
    v = np.cross(t, h / np.linalg.norm(h))
    pts = pts[(pts - START) @ v < 0.9]
    odd_ctx = GirderContext(slab="deck", span_index=0, span_length=18.0, depth=1.4)
    add(pts, "g_odd", odd_ctx)
    assert elements[-1].psets["Pset_GirderProperties"]["GirderType"] == "Y8"   # wrong on its own
    pts, _ = scan_girder(get_section("AASHTO Type IV").profile, 18.0, 6000, rng, mode="full")
    add(pts, "g_aashto", GirderContext(slab="deck", span_index=0, span_length=18.0))
    pts2 = pts[(pts - START) @ v < 0.9]
    add(pts2, "g_other_span", dataclasses.replace(odd_ctx, span_index=1))
    before = elements[-1].psets["Pset_GirderProperties"]["GirderType"]

    _vote_girder_sections(girders, elements, max_edge=None, slices=20)
    types = [e.psets["Pset_GirderProperties"]["GirderType"] for e in elements]
    assert types[:4] == ["Y6"] * 4
    assert "girder_span_vote" in elements[3].flags
    assert elements[3].psets["Pset_GirderProperties"]["SpanVoteReplaced"] == "Y8"
    assert elements[0].psets["Pset_GirderProperties"]["SpanSectionVote"] == "Y6 3/5"   # the vote, before the refit
    assert types[4] == "AASHTO Type IV" and "girder_span_vote" not in elements[4].flags
    assert types[5] == before                                         # a span of its own


def test_pier_top_is_extended_to_the_deck_soffit():
    """A box pier whose top 15 cm under the deck was not scanned reaches the soffit."""
    import shapely

    rng = np.random.default_rng(62)
    deck = Deck(BOX_SECTION, radius=None, length=30.0, grade=0.0, heading=0.0, start=(0.0, 0.0),
                z0=10.0)
    slab = Cluster("slab", "slab_deck", deck.scan(80000, rng))
    soffit_z = 10.0 - 0.5                         # BOX_SECTION: the soffit 0.5 m under the top
    pier_poly = shapely.geometry.box(14.4, -0.5, 15.6, 0.5)
    pts = scan_prism(pier_poly, 0.0, soffit_z - 0.15, 8000, rng)
    model = twin(ClusterSet([slab, Cluster("pier", "pier_1", pts)], source="t"), TwinParameters(slices=6))
    pier = model.by_kind("pier")[0]
    top = max(s.origin[2] + s.depth for s in pier.solids)
    ps = pier.psets["Pset_PierShape"]
    assert "pier_top_extended" in pier.flags
    assert top == pytest.approx(ps["Ceiling"], abs=1e-6)
    assert ps["TopExtension"] == pytest.approx(0.15, abs=0.04)


def test_short_girder_ends_are_extended_to_the_span_end_line():
    """Three parallel girders of one span; the middle one's scan stops 0.4 m short of both ends
    (they sit on the supports): it is extended to the line where the other two end.  Alone, it is
    not extended; a pier cap whose centre line is nearer than the neighbours' ends limits it."""
    from bridgetwin_core.catalogue import get_section
    from bridgetwin_core.fit.girder import GirderContext, fit_girder
    from bridgetwin_core.fit.twin import extend_girder_ends
    from bridgetwin_core.model import Element, Extrusion, Profile

    rng = np.random.default_rng(63)
    ring = get_section("AASHTO Type I").profile
    length = 12.0
    clusters = []
    for i, off in enumerate((-2.0, 0.0, 2.0)):
        pts, t = scan_girder(ring, length, 5000, rng, mode="full")
        h = np.cross([0.0, 0.0, 1.0], t)
        h /= np.linalg.norm(h)
        pts = pts + off * h
        if off == 0.0:
            along = (pts - START) @ t
            pts = pts[(along > 0.4) & (along < length - 0.4)]
        clusters.append(Cluster("girder", f"g{i}", pts))

    def fitted():
        return [fit_girder(c, context=GirderContext(span_length=length)) for c in clusters]

    elements = fitted()
    before = [(e.solids[0].origin.copy(), e.solids[0].depth, e.solids[0].z_axis.copy())
              for e in elements]
    assert before[1][1] == pytest.approx(length - 0.8, abs=0.05)
    extend_girder_ends(elements, [0, 1, 2], [])
    mid = elements[1]
    props = mid.psets["Pset_GirderProperties"]
    assert "girder_end_extended" in mid.flags
    assert mid.solids[0].depth == pytest.approx(length, abs=0.05)
    assert props["Length"] == pytest.approx(mid.solids[0].depth)
    start, end = (float(x.split()[0]) for x in props["EndExtension"].replace("start ", "")
                  .replace("end ", "").split(", "))
    assert start == pytest.approx(0.4, abs=0.05) and end == pytest.approx(0.4, abs=0.05)
    s = mid.solids[0]
    for other in (elements[0], elements[2]):           # the ends now lie on the others' end lines
        o = other.solids[0]
        for a, b in ((s.origin, o.origin), (s.origin + s.sweep, o.origin + o.sweep)):
            assert abs((a - b) @ s.z_axis) < 0.05
    assert np.allclose(s.z_axis, before[1][2])               # same axis (and slope)
    assert np.allclose(s.origin, before[1][0] - 0.4 * s.z_axis, atol=0.05)
    for k in (0, 2):                                   # fully seen girders are left alone
        assert "girder_end_extended" not in elements[k].flags
        assert np.allclose(elements[k].solids[0].origin, before[k][0])
        assert elements[k].solids[0].depth == before[k][1]

    lone = fitted()[1:2]                               # no neighbour: no evidence, no extension
    extend_girder_ends(lone, [0], [])
    assert lone[0].solids[0].depth == pytest.approx(before[1][1])
    assert "girder_end_extended" not in lone[0].flags

    # a pier cap across the far end whose centre line is 0.2 m inside the neighbours' ends
    elements = fitted()
    t = elements[1].solids[0].z_axis
    t2 = t[:2] / np.linalg.norm(t[:2])
    across = np.array([-t2[1], t2[0]])
    centre = START[:2] + (length - 0.2) * t2
    corners = np.array([centre + a * 0.5 * t2 + b * 4.0 * across
                        for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    cap = Element(kind="piercap", name="cap", cluster="cap",
                  solids=[Extrusion(profile=Profile(kind="polygon", points=corners),
                                    origin=np.zeros(3), x_axis=[1.0, 0, 0], z_axis=[0, 0, 1.0],
                                    depth=1.0)])
    extend_girder_ends(elements, [0, 1, 2], [cap])
    props = elements[1].psets["Pset_GirderProperties"]
    end = float(props["EndExtension"].split("end ")[1].split()[0])
    assert end == pytest.approx(0.2, abs=0.05)


def test_a_pier_too_sparse_to_fit_is_left_out_with_a_warning(bridge):
    """A pier cluster of a dozen points (a stray label, a pier all but hidden) does not fail the
    bridge: the other elements are fitted and the warning names the pier left out."""
    stray = Cluster("pier", "pier_9", np.random.default_rng(3).uniform(0, 1, (12, 3)) + [30.0, 0, 0],
                    "bridge/pier_9.ply")
    clusters = ClusterSet(list(bridge.clusters) + [stray], origin=bridge.origin, source="bridge")
    model = twin(clusters, TwinParameters(slices=5))
    assert sorted(e.name for e in model.by_kind("pier")) == ["pier_1", "pier_2"]
    left_out = [w for w in model.warnings if "left out" in w]
    assert len(left_out) == 1 and "pier_9" in left_out[0] and "12 points" in left_out[0]


def test_span_section_vote_weighs_the_girders_seen_whole():
    from bridgetwin_core.fit.twin import span_section_vote
    # two girders seen whole say WF42G; three seen by their bottom flange only scatter
    types = ["WF42G", "WF42G", "Y4", "Y5", "WF36G"]
    assert span_section_vote(types) is None
    assert span_section_vote(types, [1.0, 1.0, 0.3, 0.25, 0.3]) == "WF42G"
    assert span_section_vote(["Y4", "WF42G"], [0.3, 1.0]) is None            # one girder is no vote


def test_a_span_records_its_family_evidence_and_a_weak_one_is_flagged():
    """The girders of a span share one type, so their family evidence (FamilyMargin) is pooled
    over the span, weighted by how much of each is seen; a small pooled margin flags the span."""
    from bridgetwin_core.fit.twin import _record_span_margin
    from bridgetwin_core.model import Element

    def girder(margin, seen):
        props = {"GirderType": "SY3", "CatalogueDepth": 1.7, "Depth": seen}
        if margin is not None:
            props["FamilyMargin"] = margin
        return Element(kind="girder", name="g", cluster="g", solids=[], psets={"Pset_GirderProperties": props})

    strong = [girder(0.05, 1.6), girder(0.04, 1.6), girder(None, 0.2)]
    _record_span_margin(strong)
    assert all(e.psets["Pset_GirderProperties"]["SpanFamilyMargin"] == pytest.approx(0.045) for e in strong)
    assert not any("girder_span_margin_small" in e.flags for e in strong)
    weak = [girder(0.005, 1.6), girder(0.01, 1.6), girder(0.2, 0.1)]   # the bulb-only one weighs little
    _record_span_margin(weak)
    assert all("girder_span_margin_small" in e.flags for e in weak)
    none = [girder(None, 1.6)]
    _record_span_margin(none)
    assert "SpanFamilyMargin" not in none[0].psets["Pset_GirderProperties"]


def _girder_ends(el):
    s = el.solids[0]
    return np.array([s.origin, s.origin + s.sweep])


def test_a_girder_too_sparse_to_fit_takes_its_span_mates_type_and_slot(mini_seed3_clusters,
                                                                       mini_seed3_model):
    """An outer girder of the mini bridge cut down to 60 scattered points (far from a deck-top
    scanner) cannot be fitted alone; the bridge still twins, and that girder is its span mates'
    type at its own slot: its ends within 5 cm of where the full scan put them."""
    name = "girder_s1_g1"
    rng = np.random.default_rng(5)
    clusters = []
    for c in mini_seed3_clusters.clusters:
        if c.name == name:
            c = dataclasses.replace(c, points=c.points[rng.choice(len(c.points), 60, replace=False)])
        clusters.append(c)
    sparse = ClusterSet(clusters, origin=mini_seed3_clusters.origin, source=mini_seed3_clusters.source)
    with pytest.raises(FitError):          # alone, it cannot be fitted
        from bridgetwin_core.fit.girder import fit_girder
        fit_girder([c for c in clusters if c.name == name][0])
    model = twin(sparse)
    full = {e.name: e for e in mini_seed3_model.by_kind("girder")}
    got = {e.name: e for e in model.by_kind("girder")}
    assert sorted(got) == sorted(full)
    placed = got[name]
    assert "girder_from_span" in placed.flags
    pset = placed.psets["Pset_GirderProperties"]
    assert pset["GirderType"] == full["girder_s1_g2"].psets["Pset_GirderProperties"]["GirderType"]
    assert "not fitted alone" in pset["PlacedFromSpan"]
    assert np.abs(_girder_ends(placed) - _girder_ends(full[name])).max() < 0.05
    assert any(f"{name}: girder_from_span" in w for w in model.warnings)


def test_a_sparse_girder_with_no_span_mate_is_left_out_with_a_warning(bridge):
    stray = Cluster("girder", "girder_s9_g1", np.random.default_rng(4).uniform(0, 1, (40, 3)) + [20.0, 0, 9.0],
                    "bridge/girder_s9_g1.ply")
    clusters = ClusterSet(list(bridge.clusters) + [stray], origin=bridge.origin, source="bridge")
    model = twin(clusters, TwinParameters(slices=5))
    assert not model.by_kind("girder")
    left_out = [w for w in model.warnings if "left out" in w]
    assert len(left_out) == 1 and "girder_s9_g1" in left_out[0]

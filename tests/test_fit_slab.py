"""Deck slab fitting on synthetic scans of known decks: alignment, slices, slope, accuracy."""

import numpy as np
import pytest
import shapely
import shapely.affinity
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.errors import FitError
from bridgetwin_core.fit import fit_slab
from bridgetwin_core.fit.slab import fit_slab_with_alignment
from clouds import BOX_SECTION, Deck

# cantilevered deck section in (offset left of the centreline, height above the profile), m
CANTILEVER = orient(Polygon([(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1),
                             (3.0, -0.3), (5.0, -0.2), (5.0, 0.0), (0.0, 0.12)]), 1.0)


def occluded(s, w, h):
    """Left fascia never scanned; a soffit patch under the right cantilever hidden."""
    fascia = np.abs(w + 5.0) < 1e-9
    patch = (h < -1.0) & (w > 0) & (s > 15) & (s < 22)
    return ~(fascia | patch)


def profile_distance(element, pts):
    """Distance (m) of world points to the model surface, measured in each solid's profile plane.

    Each point goes to the solid whose sweep range contains it (the nearest by sweep parameter);
    it is moved back along the (oblique) sweep to the profile plane and its distance to the
    profile outline is taken.  Exact for the side faces of a right/oblique prism up to the tiny
    obliquity (grade) factor.
    """
    best = np.full(len(pts), np.inf)
    best_gap = np.full(len(pts), np.inf)
    for sol in element.solids:
        loc = (pts - sol.origin) @ sol.rotation
        d = sol.direction
        tau = loc[:, 2] / d[2]                      # sweep parameter: position = tau * direction
        gap = np.maximum(0.0, np.maximum(-tau, tau - sol.depth)) * d[2]   # beyond the caps (m)
        q = loc[:, :2] - tau[:, None] * d[None, :2]
        ring = Polygon(sol.profile.points).exterior
        dist = shapely.distance(shapely.points(q), ring)
        better = (gap < best_gap - 1e-9) | ((np.abs(gap - best_gap) <= 1e-9) & (dist < best))
        best = np.where(better, dist, best)
        best_gap = np.where(better, gap, best_gap)
    return best, best_gap


def check_frames(element):
    for sol in element.solids:
        R = sol.rotation
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert sol.direction[2] > 0 and np.linalg.norm(sol.direction) == pytest.approx(1.0)
        assert sol.y_axis[2] == pytest.approx(1.0)          # profile y is up: vertical cut planes
        assert abs(sol.z_axis[2]) < 1e-12                    # horizontal chord


@pytest.fixture(scope="module")
def curved():
    deck = Deck(CANTILEVER, radius=200.0, length=40.0, grade=0.03, vertical_radius=1500.0)
    rng = np.random.default_rng(11)
    pts = deck.scan(300000, rng, sigma=0.003, keep=occluded)
    el, al, profiles = fit_slab_with_alignment(Cluster("slab", "deck", pts, "deck.ply"), slices=20)
    return deck, el, al, profiles


def test_straight_box_deck():
    deck = Deck(BOX_SECTION, radius=None, length=30.0, heading=np.radians(35.0))
    rng = np.random.default_rng(1)
    el = fit_slab(Cluster("slab", "deck", deck.scan(120000, rng, sigma=0.002)), slices=10)
    assert el.kind == "slab" and el.name == "deck" and len(el.solids) == 10
    assert len(el.slice_properties) == 10
    for p in el.slice_properties:
        assert set(p) >= {"Area", "Length", "Orientation", "Slope", "PointCount", "Station"}
        assert all(isinstance(v, (str, float, int, bool)) for v in p.values())
        assert p["Area"] == pytest.approx(BOX_SECTION.area, rel=0.02)
        assert p["Orientation"] == pytest.approx(35.0, abs=0.2)
        assert abs(p["Slope"]) < 0.002
        assert p["Borrowed"] is False
    total = sum(p["Length"] for p in el.slice_properties)
    assert total == pytest.approx(30.0, abs=0.05)
    assert sum(p["PointCount"] for p in el.slice_properties) == 120000
    pset = el.psets["Pset_SlabProperties"]
    assert pset["Slices"] == 10 and pset["PointCount"] == 120000
    assert all(isinstance(v, (str, float, int, bool)) for v in pset.values())
    check_frames(el)
    truth = deck.surface(20000, np.random.default_rng(2))[0]
    dist, gap = profile_distance(el, truth)
    assert np.mean(dist[gap < 0.01]) < 0.005


def test_curved_sloped_alignment(curved):
    deck, el, al, _ = curved
    pset = el.psets["Pset_SlabProperties"]
    assert pset["MinRadius"] == pytest.approx(200.0, rel=0.05)
    assert pset["Length"] == pytest.approx(40.0, abs=0.1)
    # the slices follow the grade 3 % + s / 1500 (vertical curve)
    for p in el.slice_properties:
        s_mid = 0.5 * (p["Station"] + p["StationEnd"]) - pset["StationStart"]
        assert p["Slope"] == pytest.approx(0.03 + s_mid / 1500.0, abs=0.002)
    orient_deg = [p["Orientation"] for p in el.slice_properties]
    turn = np.radians(orient_deg[-1] - orient_deg[0])
    assert turn == pytest.approx(38.0 / 200.0, abs=0.01)     # 19 slices of 2 m apart on R = 200 m
    check_frames(el)


def test_curved_sections_and_surface_accuracy(curved):
    deck, el, _, _ = curved
    for p in el.slice_properties:
        assert p["Area"] == pytest.approx(CANTILEVER.area, rel=0.02)
        assert p["Borrowed"] is False
    truth = deck.surface(30000, np.random.default_rng(3))[0]
    dist, gap = profile_distance(el, truth)
    inside = gap < 0.01
    assert inside.mean() > 0.98
    # generous floor; measured ~1-3 mm mean with 3 mm noise and occlusions
    assert float(np.mean(dist[inside])) < 0.01


def test_no_staircase(curved):
    """Consecutive slices meet: the end face of one matches the start face of the next."""
    _, el, _, _ = curved
    for a, b in zip(el.solids[:-1], el.solids[1:]):
        end = a.origin + a.sweep
        assert np.linalg.norm(end - b.origin) < 0.01
        top_a = end[2] + a.profile.points[:, 1].max()
        top_b = b.origin[2] + b.profile.points[:, 1].max()
        bot_a = end[2] + a.profile.points[:, 1].min()
        bot_b = b.origin[2] + b.profile.points[:, 1].min()
        assert abs(top_a - top_b) < 0.01 and abs(bot_a - bot_b) < 0.01
        assert a.direction[1] > 0.02                           # oblique sweep up the grade


def test_sparse_region_borrows_profile():
    """Slices 5-6 unscanned, slice 12 only seen from above: they borrow a neighbour's profile."""
    deck = Deck(BOX_SECTION, radius=300.0, length=40.0, grade=0.02)
    rng = np.random.default_rng(4)

    def keep(s, w, h):
        hole = (s > 9.9) & (s < 14.1)
        top_only = (s > 23.9) & (s < 26.1) & (h < -0.01)
        return ~(hole | top_only)

    el = fit_slab(Cluster("slab", "deck", deck.scan(100000, rng, keep=keep)), slices=20)
    assert len(el.solids) == 20
    borrowed = [i for i, p in enumerate(el.slice_properties) if p["Borrowed"]]
    assert borrowed == [5, 6, 12]
    assert any(f.startswith("slab_slice_borrowed:5:sparse") for f in el.flags)
    assert any(f.startswith("slab_slice_borrowed:12:incomplete") for f in el.flags)
    assert el.psets["Pset_SlabProperties"]["BorrowedSlices"] == 3
    for i in borrowed:
        assert el.slice_properties[i]["Area"] == pytest.approx(BOX_SECTION.area, rel=0.02)
        assert el.slice_properties[i]["ProfileSource"] not in borrowed
    # the borrowed solids still sit on the alignment: no hole in the deck
    for a, b in zip(el.solids[:-1], el.solids[1:]):
        assert np.linalg.norm(a.origin + a.sweep - b.origin) < 0.01


def test_progress_and_errors():
    deck = Deck(BOX_SECTION, radius=None, length=20.0)
    pts = deck.scan(20000, np.random.default_rng(5))
    seen = []
    fit_slab(Cluster("slab", "deck", pts), slices=5, progress=lambda st, f: seen.append((st, f)))
    assert seen[0] == ("slab", 0.0) and seen[-1] == ("slab", 1.0)
    assert all(b[1] >= a[1] for a, b in zip(seen, seen[1:]))
    with pytest.raises(FitError, match="too few"):
        fit_slab(Cluster("slab", "deck", pts[:20], "deck.ply"))
    with pytest.raises(FitError, match="deck.ply"):
        fit_slab(Cluster("slab", "deck", pts[:20], "deck.ply"))
    line = np.column_stack([np.linspace(0, 10, 500), np.zeros(500), np.zeros(500)])
    with pytest.raises(FitError):
        fit_slab(Cluster("slab", "deck", line), slices=5)
    with pytest.raises(FitError, match="slices"):
        fit_slab(Cluster("slab", "deck", pts), slices=0)


def test_skewed_ends_cut_the_slices_parallel_to_them():
    """A straight deck whose end faces are skewed 30 degrees: the slices are cut parallel to the
    ends (oblique sweeps), so the end slices neither overhang the ends nor lose the corners."""
    skew = np.radians(30.0)
    length = 30.0
    deck = Deck(BOX_SECTION, radius=None, length=length + 10.0, grade=0.02, heading=np.radians(-20.0))
    rng = np.random.default_rng(7)
    ends = lambda s, w, h: (s - 5.0 - w * np.tan(skew) >= 0) & (s - 5.0 - w * np.tan(skew) <= length)
    pts = deck.scan(150000, rng, keep=ends)
    el = fit_slab(Cluster("slab", "deck", pts), slices=10)
    pset = el.psets["Pset_SlabProperties"]
    assert pset["Skew"] == pytest.approx(30.0, abs=1.0)
    assert pset["Volume"] == pytest.approx(BOX_SECTION.area * length, rel=0.02)
    check_frames(el)
    truth = deck.surface(20000, np.random.default_rng(8), keep=ends)[0]
    dist, gap = profile_distance(el, truth)
    assert np.mean(gap < 0.01) > 0.99          # every true surface point lies within a solid's sweep
    assert float(np.mean(dist[gap < 0.01])) < 0.005
    # the first solid starts on the skewed end line: its start cap corners are on the deck end
    first = el.solids[0]
    corners = first.to_world(np.column_stack([first.profile.points, np.zeros(len(first.profile.points))]))
    d = np.array([np.cos(deck.heading), np.sin(deck.heading)])
    n = np.array([-d[1], d[0]])
    rel = corners[:, :2] - deck.start
    s, w = rel @ d, rel @ n
    assert np.max(np.abs(s - 5.0 - w * np.tan(skew))) < 0.05


def test_square_ends_are_not_skewed():
    deck = Deck(BOX_SECTION, radius=None, length=30.0)
    el = fit_slab(Cluster("slab", "deck", deck.scan(60000, np.random.default_rng(9))), slices=6)
    assert el.psets["Pset_SlabProperties"]["Skew"] == 0.0


def test_profile_follows_the_top_where_the_top_is_hidden_at_the_ends():
    """Top surface densely scanned only in the middle third (the deck scanner's reach), a few
    stripes of it beyond: the vertical profile must still be parallel to the deck, not drop to
    the soffit at the ends (which smears the end slices' sections)."""
    deck = Deck(BOX_SECTION, radius=None, length=36.0, grade=0.015)

    def keep(s, w, h):
        stripes = (w * 2.0) % 1.0 < 0.06
        return ~((h > -0.25) & (np.abs(s - 18.0) > 6.0) & ~stripes)

    pts = deck.scan(150000, np.random.default_rng(10), keep=keep)
    el, al, profiles = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=12)
    for p in el.slice_properties:
        assert p["Slope"] == pytest.approx(0.015, abs=0.002)
    tops = [float(r[:, 1].max()) for r in profiles]
    assert np.ptp(tops) < 0.02           # one datum along the whole deck


# the cantilevered section with a one-way 2.5 % crossfall (sheared)
CROSSFALL = shapely.affinity.affine_transform(CANTILEVER, [1.0, 0.0, 0.025, 1.0, 0.0, 0.0])


def seen_from_one_side(s, w, h):
    """The top over the full width (deck scanner), everything else only right of w = 0.5."""
    top = h - 0.025 * w >= -1e-9
    return top | (w < 0.5)


def test_section_scanned_from_one_side_is_completed_by_symmetry():
    deck = Deck(CROSSFALL, radius=None, length=30.0, heading=np.radians(20.0), grade=0.02)
    rng = np.random.default_rng(5)
    pts = deck.scan(150000, rng, sigma=0.002, keep=seen_from_one_side)
    el = fit_slab(Cluster("slab", "deck", pts, "deck.ply"), slices=6)
    mirrored = [f for f in el.flags if f.startswith("slab_slice_mirrored:")]
    assert len(mirrored) == 6
    for p in el.slice_properties:
        assert 3.0 < p["MirroredWidth"] < 5.5           # the unseen left half, not the seen right
        assert p["Area"] == pytest.approx(CROSSFALL.area, rel=0.03)
    truth = deck.surface(20000, np.random.default_rng(6))[0]
    dist, gap = profile_distance(el, truth)
    inside = gap < 0.01
    assert np.mean(dist[inside]) < 0.01
    # the unseen left cantilever's soffit is where its mirror image says
    _, _, w, h = deck.surface(20000, np.random.default_rng(6))
    left_soffit = inside & (w > 3.2) & (h - 0.025 * w < -0.05)
    assert left_soffit.sum() > 100 and np.mean(dist[left_soffit]) < 0.01


def test_mirror_completion_leaves_a_section_scanned_all_round_alone():
    from bridgetwin_core.fit.slab import mirror_complete_section
    # asymmetric (deeper on the right) and scanned on every face: nothing is added
    poly = Polygon([(-5, 0.1), (5, -0.1), (5, -0.3), (1, -0.4), (-3, -1.2), (-5, -0.3)])
    ring = poly.exterior
    rng = np.random.default_rng(3)
    sec = shapely.get_coordinates(shapely.line_interpolate_point(ring, rng.uniform(0, ring.length, 20000)))
    out, width = mirror_complete_section(sec + rng.normal(0, 0.002, sec.shape))
    assert width == 0.0 and len(out) == len(sec)
    # the same section with its right soffit unseen: completed there only
    top = sec[:, 1] >= 0.1 - 0.02 * (sec[:, 0] + 5) - 1e-9
    part = sec[top | (sec[:, 0] < 0.0)]
    out, width = mirror_complete_section(part)
    added = out[len(part):]
    assert 3.0 < width < 5.5 and len(added) > 100
    assert added[:, 0].min() > -0.2


class VerticalCurveDeck(Deck):
    """A long straight deck: tangent grade, an 80 m parabolic vertical curve, tangent grade."""

    g1, g2, s_vc, l_vc = 0.024, -0.015, 68.0, 80.0

    def z(self, s):
        s = np.asarray(s, dtype=np.float64)
        a, b = self.s_vc - self.l_vc / 2, self.s_vc + self.l_vc / 2
        r = (self.g2 - self.g1) / self.l_vc
        zb = self.g1 * self.l_vc + 0.5 * r * self.l_vc ** 2
        z = np.where(s < a, self.g1 * (s - a),
                     np.where(s < b, self.g1 * (s - a) + 0.5 * r * (s - a) ** 2,
                              zb + self.g2 * (s - b)))
        return self.z0 + z


def test_profile_follows_a_long_vertical_curve():
    """A 136 m deck with tangent - vertical curve - tangent: a cubic z(s) was off by +-5 cm at the
    ends and in the middle, smearing the sections; the profile must follow within ~1 cm."""
    deck = VerticalCurveDeck(BOX_SECTION, radius=None, length=136.0)
    pts = deck.scan(200000, np.random.default_rng(11))
    el, al, profiles = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=20)
    ss = np.linspace(1.0, 135.0, 200)
    xy, _ = deck.plan(ss)
    s_fit, _ = al.station_offset(xy)
    err = np.abs(al.z(s_fit) - deck.z(ss))
    assert err.max() < 0.012 and err.mean() < 0.004
    tops = [float(r[:, 1].max()) for r in profiles]
    lows = [float(r[:, 1].min()) for r in profiles]
    assert np.ptp(tops) < 0.02 and np.ptp(lows) < 0.02



def _deck_sections(n=9, depth=lambda k: 0.5, points=3000, seed=0):
    """Boundary points of a 10 m wide rectangular deck section per slice, 2 mm noise."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        d = depth(k)
        t = rng.uniform(0, 1, points)
        side = rng.integers(0, 2, points)
        w = np.where(side == 0, -5 + 10 * t, rng.choice([-5.0, 5.0], points))
        hh = np.where(side == 0, rng.choice([0.0, -d], points), -d * t)
        out.append(np.column_stack([w, hh]) + rng.normal(0, 0.002, (points, 2)))
    return out


def test_a_slice_hanging_below_its_neighbours_soffit_is_clipped():
    from bridgetwin_core.fit.slab import clip_soffit_spikes
    secs = _deck_sections()
    rng = np.random.default_rng(1)
    spike = np.column_stack([rng.uniform(0, 0.5, 150), rng.uniform(-1.6, -0.55, 150)])
    secs[4] = np.concatenate([secs[4], spike])
    clipped = clip_soffit_spikes(secs)
    # the spike below the tolerance (0.25 m under the 0.5 m deep soffit), nothing else
    assert np.sum(spike[:, 1] < -0.77) <= clipped[4] <= np.sum(spike[:, 1] < -0.73)
    assert clipped.sum() == clipped[4]
    assert secs[4][:, 1].min() > -0.76 and len(secs[4]) >= 3000
    # a soffit that deepens slice by slice (a haunch) is the deck's own shape: kept
    secs = _deck_sections(depth=lambda k: 0.5 + 0.2 * k)
    assert clip_soffit_spikes(secs).sum() == 0
    # a low part most of a slice is made of is not a spike either
    secs = _deck_sections()
    low = np.column_stack([rng.uniform(-5, 5, 2000), rng.uniform(-2, -1, 2000)])
    secs[4] = np.concatenate([secs[4], low])
    assert clip_soffit_spikes(secs).sum() == 0
    # sparse slices (None) are skipped
    secs = _deck_sections(n=4)
    secs[1] = None
    assert clip_soffit_spikes(secs).tolist() == [0, 0, 0, 0]


def test_short_wide_skewed_slab_follows_its_sides_not_its_diagonal():
    """A 15 m long, 10 m wide slab with 38 degree skewed ends: its principal axis runs ~20
    degrees off towards the long diagonal.  The alignment must follow the side edges (so both
    end skews agree and the slices are cut parallel to the ends) and be straight."""
    skew = np.radians(38.0)
    length = 15.0
    s0 = 5.0 * np.tan(skew) + 0.5
    deck = Deck(CANTILEVER, radius=None, length=length + 2 * s0, grade=0.03, heading=np.radians(35.0))
    ends = lambda s, w, h: (s - s0 - w * np.tan(skew) >= 0) & (s - s0 - w * np.tan(skew) <= length)
    pts = deck.scan(200000, np.random.default_rng(21), keep=ends)
    el, al, _ = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=12)
    pset = el.psets["Pset_SlabProperties"]
    assert pset["Skew"] == pytest.approx(38.0, abs=1.0)
    t = al.tangent_xy(np.array([0.5 * (al.s_start + al.s_end)]))[0]
    assert abs(np.degrees(np.arctan2(t[1], t[0])) - 35.0) < 0.5
    assert pset["MinRadius"] > 5000.0                   # straight, no spurious curvature
    assert pset["Volume"] == pytest.approx(CANTILEVER.area * length, rel=0.03)
    truth = deck.surface(20000, np.random.default_rng(22), keep=ends)[0]
    dist, gap = profile_distance(el, truth)
    assert np.mean(gap < 0.01) > 0.98
    assert float(np.mean(dist[gap < 0.01])) < 0.01


def test_unscanned_top_is_completed_from_the_fitted_top_surface():
    """Only the soffit and the edges of a section seen (its top beyond the deck scanner's
    reach): the top is added along the fitted top surface where it is missing, and a section
    whose top was scanned is left alone."""
    from bridgetwin_core.fit.slab import complete_top
    rng = np.random.default_rng(3)
    top = np.array([0.02, 0.0])                            # 2 % crossfall, 0 at the centreline
    w_soffit = rng.uniform(-4.0, 4.0, 4000)
    w_top = np.concatenate([rng.uniform(-4.0, -2.5, 800), rng.uniform(2.0, 4.0, 800)])
    w = np.concatenate([w_soffit, w_top])
    h = np.concatenate([np.full(len(w_soffit), -0.5), 0.02 * w_top])
    w2, h2, width = complete_top(w, h, top)
    added_w, added_h = w2[len(w):], h2[len(w):]
    assert width == pytest.approx(4.5, abs=0.25)
    assert np.all((added_w > -2.6) & (added_w < 2.1))
    np.testing.assert_allclose(added_h, 0.02 * added_w, atol=1e-12)
    full_w = np.concatenate([w_soffit, rng.uniform(-4.0, 4.0, 4000)])
    full_h = np.concatenate([np.full(4000, -0.5), 0.02 * full_w[4000:]])
    w3, h3, width3 = complete_top(full_w, full_h, top)
    assert width3 == 0.0 and len(w3) == len(full_w)


def test_slice_count_from_the_data_follows_length_curvature_and_points():
    from bridgetwin_core.fit.slab import (CHORD_TOLERANCE, FEWEST_SLICES, MAX_SLICE_LENGTH, MIN_SLICES,
                                          SECTION_POINTS, SLICE_LADDER, data_slices)
    # a long straight dense deck: slices of at most MAX_SLICE_LENGTH
    c = data_slices(100.0, 0.0, 2_000_000)
    assert c.source == "data" and c.count in SLICE_LADDER
    assert 0.8 * MAX_SLICE_LENGTH < 100.0 / c.count <= 1.1 * MAX_SLICE_LENGTH
    assert "at most" in c.reason and f"{c.count} slices" in c.reason
    # curved on R = 150 m: a straight slice strays by L^2 / (16 R) <= the chord tolerance
    c = data_slices(100.0, 1.0 / 150.0, 2_000_000)
    L = 100.0 / c.count
    assert L * L / (16 * 150.0) <= 1.25 * CHORD_TOLERANCE and "chord" in c.reason and "R 150 m" in c.reason
    # a sparse deck keeps SECTION_POINTS points a slice, but never has fewer than FEWEST_SLICES;
    # a short dense one has the paper's MIN_SLICES
    c = data_slices(100.0, 1.0 / 150.0, 15 * SECTION_POINTS)
    assert c.count <= 15 and "points a slice" in c.reason
    assert data_slices(100.0, 0.0, 1000).count == FEWEST_SLICES
    assert data_slices(10.0, 0.0, 2_000_000).count == MIN_SLICES
    # the count moves in ladder steps: a hair's change of the length, radius or points keeps it
    base = data_slices(63.0, 1.0 / 420.0, 150_000).count
    assert all(data_slices(63.0 * (1 + e), 1.0 / (420.0 * (1 - e)), int(150_000 * (1 - e))).count == base
               for e in (1e-9, 1e-6, 1e-3))


def test_slab_records_whether_its_slice_count_was_chosen_or_given():
    deck = Deck(BOX_SECTION, radius=None, length=30.0)
    pts = deck.scan(80000, np.random.default_rng(4), sigma=0.002)
    own = fit_slab(Cluster("slab", "deck", pts))
    pset = own.psets["Pset_SlabProperties"]
    assert pset["SliceCountSource"] == "data" and pset["Slices"] == len(own.solids) >= 8
    assert "from the data" in pset["SliceCountReason"] and "30.0 m" in pset["SliceCountReason"]
    assert pset["SliceLength"] == pytest.approx(30.0 / len(own.solids), rel=0.01)
    assert all(p["HullSpacing"] > 0 for p in own.slice_properties)
    given = fit_slab(Cluster("slab", "deck", pts), slices=7)
    assert len(given.solids) == 7 and given.psets["Pset_SlabProperties"]["SliceCountSource"] == "user"


def test_ends_skewed_alike_but_read_apart_are_cut_at_their_mean_skew():
    from bridgetwin_core.fit.slab import _end_skew
    rng = np.random.default_rng(5)
    w = rng.uniform(-5.0, 5.0, 200000)
    t = rng.uniform(0.0, 1.0, len(w))

    def ends(a, b):          # a deck 60 m long whose start end is skewed a, its far end b degrees
        s0, s1 = w * np.tan(np.radians(a)), 60.0 + w * np.tan(np.radians(b))
        return _end_skew(s0 + t * (s1 - s0), w)

    tan, angles = ends(38.0, 30.0)          # a far sparse end read 8 degrees off: both skewed alike
    assert angles == pytest.approx([38.0, 30.0], abs=0.5)
    assert 30.0 < np.degrees(np.arctan(tan)) < 38.0
    tan, _ = ends(30.0, 2.0)                # one end square, the other skewed: no common skew
    assert tan == 0.0
    tan, _ = ends(20.0, -20.0)              # skewed opposite ways (a trapezoid): square cuts
    assert tan == 0.0

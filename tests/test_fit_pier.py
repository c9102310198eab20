"""Pier fitter on synthetic scans of known solids (surface points, 2.5 mm noise, occluded sides)."""

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.errors import FitError
from bridgetwin_core.fit.pier import fit_pier
from clouds import SCAN_SIGMA as SIGMA, scan_prism, visible


def scan_face(poly, hole, z, n, rng):
    lo, hi = np.asarray(poly.bounds[:2]), np.asarray(poly.bounds[2:])
    xy = rng.uniform(lo, hi, (4 * n, 2))
    ok = shapely.contains_xy(poly, xy[:, 0], xy[:, 1]) & ~shapely.contains_xy(hole, xy[:, 0], xy[:, 1])
    xy = xy[ok][:n]
    pts = np.column_stack([xy, np.full(len(xy), z)])
    return pts + rng.normal(0, SIGMA, pts.shape)


def scan_cylinder(r, h, n, rng, *, views=None, incl_deg=0.0, azim_deg=0.0, base=(10.0, -4.0, 2.0)):
    th = rng.uniform(0, 2 * np.pi, n)
    s = rng.uniform(0, h, n)
    keep = visible(np.column_stack([np.cos(th), np.sin(th)]), views)
    i, a = np.radians(incl_deg), np.radians(azim_deg)
    t = np.array([np.sin(i) * np.cos(a), np.sin(i) * np.sin(a), np.cos(i)])
    e1 = np.array([1.0, 0, 0]) - t[0] * t
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t, e1)
    pts = np.asarray(base) + s[:, None] * t + r * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    pts = pts[keep]
    return pts + rng.normal(0, SIGMA, pts.shape), t


@pytest.mark.parametrize("incl_deg", [0.0, 2.0])
def test_cylinder_partly_scanned(incl_deg):
    rng = np.random.default_rng(11)
    r, h = 0.6, 7.0
    pts, axis = scan_cylinder(r, h, 12000, rng, views=(-90, -20), incl_deg=incl_deg, azim_deg=35)
    el = fit_pier(Cluster("pier", "pier_1", pts), slices=12)
    assert el.kind == "pier" and el.psets["Pset_PierShape"]["ShapeClass"] == "circular"
    assert len(el.solids) == 1
    solid = el.solids[0]
    assert solid.profile.kind == "circle"
    assert abs(solid.profile.radius - r) < 0.01
    angle = np.degrees(np.arccos(min(1.0, abs(float(solid.z_axis @ axis)))))
    assert angle < 0.5
    assert solid.depth == pytest.approx(h, abs=0.05)
    base = np.array([10.0, -4.0, 2.0])
    assert np.linalg.norm(solid.origin - base) < 0.03
    cp = el.psets["Pset_CylinderProperties"]
    assert cp["Diameter"] == pytest.approx(2 * solid.profile.radius)
    assert cp["Length"] == pytest.approx(solid.depth)
    assert np.allclose([float(v) for v in cp["Position"].split(",")], solid.origin, atol=1e-3)
    assert np.allclose([float(v) for v in cp["Direction"].split(",")], solid.z_axis, atol=1e-5)
    for key in ("ThinnessRatio", "AchOverAer", "AlqOverAer"):
        assert np.isfinite(el.psets["Pset_PierShape"][key])


def test_box_pier_two_faces_visible():
    rng = np.random.default_rng(12)
    poly = shapely.affinity.rotate(box(0, 0, 1.6, 1.0), 25)
    pts = scan_prism(poly, 0.0, 6.0, 12000, rng, views=(-60,))
    el = fit_pier(Cluster("pier", "pier_2", pts), slices=10)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral"
    assert len(el.solids) == 10 == len(el.slice_properties)
    for sp, solid in zip(el.slice_properties, el.solids):
        assert set(sp) >= {"Area", "Height", "PointCount", "Elevation"}
        assert sp["Area"] == pytest.approx(1.6, rel=0.03)
        assert len(solid.profile.points) == 4
        assert sp["Height"] == pytest.approx(0.6, abs=0.01)
    assert sum(sp["Height"] for sp in el.slice_properties) == pytest.approx(6.0, abs=0.02)
    assert el.solids[0].origin[2] == pytest.approx(0.0, abs=0.01)


def test_tapered_octagon_follows_the_taper():
    rng = np.random.default_rng(13)
    poly = Point(2, 3).buffer(0.8, quad_segs=2)
    pts = scan_prism(poly, 0.0, 6.0, 15000, rng, views=(-90, 0, 120), taper=0.25)
    el = fit_pier(Cluster("pier", "pier_3", pts), slices=10)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "other"
    for sp in el.slice_properties:
        frac = (sp["Elevation"] + 0.5 * sp["Height"]) / 6.0
        assert sp["Area"] == pytest.approx(poly.area * (1 - 0.25 * frac) ** 2, rel=0.05)


def test_hammerhead_is_other_and_keeps_its_head():
    rng = np.random.default_rng(14)
    stem, head = box(-0.75, -0.6, 0.75, 0.6), box(-4.0, -0.8, 4.0, 0.8)
    pts = np.vstack([scan_prism(stem, 0.0, 6.0, 8000, rng, views=(-90, -30)),
                     scan_prism(head, 6.0, 8.0, 6000, rng, views=(-90, -30)),
                     scan_face(head, stem, 6.0, 3000, rng)])
    el = fit_pier(Cluster("pier", "pier_4", pts), slices=8)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "other"
    areas = [sp["Area"] for sp in el.slice_properties]
    assert areas[0] == pytest.approx(stem.area, rel=0.1)
    assert areas[-1] == pytest.approx(head.area, rel=0.1)


def test_rounded_end_wall_is_other():
    rng = np.random.default_rng(15)
    wall = LineString([(-3, 0), (3, 0)]).buffer(0.5, quad_segs=16)
    pts = scan_prism(wall, 0.0, 5.0, 15000, rng, views=(-90, -10, 190))
    el = fit_pier(Cluster("pier", "pier_5", pts), slices=6)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "other"
    for sp in el.slice_properties:
        assert sp["Area"] == pytest.approx(wall.area, rel=0.05)


def test_default_twenty_slices_on_a_full_box():
    rng = np.random.default_rng(16)
    pts = scan_prism(box(5, 5, 6.2, 6.0), 1.0, 9.0, 12000, rng)
    el = fit_pier(Cluster("pier", "pier_6", pts))
    assert len(el.solids) == 20
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral"
    assert np.median([sp["Area"] for sp in el.slice_properties]) == pytest.approx(1.2, rel=0.02)


def test_too_few_or_degenerate_points_raise_fit_error():
    rng = np.random.default_rng(17)
    with pytest.raises(FitError, match="only 12 points"):
        fit_pier(Cluster("pier", "p", rng.normal(size=(12, 3))))
    flat = np.column_stack([rng.uniform(0, 2, 500), rng.uniform(0, 1, 500), np.zeros(500)])
    with pytest.raises(FitError, match="flat"):
        fit_pier(Cluster("pier", "p", flat))
    line = np.column_stack([np.zeros(500), np.zeros(500), np.linspace(0, 5, 500)])
    with pytest.raises(FitError):
        fit_pier(Cluster("pier", "p", line))
    with pytest.raises(FitError, match="slices"):
        fit_pier(Cluster("pier", "p", rng.normal(size=(500, 3))), slices=0)


def _far_strays(rng, centre, n):
    """Mixed pixels: single points 2-7 m away from the pier, at random heights."""
    ang = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(2.0, 7.0, n)
    return np.column_stack([centre[0] + dist * np.cos(ang), centre[1] + dist * np.sin(ang),
                            rng.uniform(1.0, 4.5, n)])


@pytest.mark.parametrize("seed", [31, 32, 33])
def test_sparse_two_sided_rectangular_pier_with_far_strays(seed):
    """~1.5k points of a 0.68 x 0.51 m pier seen from two sides (as on the 'mini' preset), plus
    strays metres away: quadrilateral, and its faces where the scan put them."""
    rng = np.random.default_rng(seed)
    rect = shapely.affinity.rotate(box(10.0, 4.6, 10.68, 5.11), 72, origin="centroid")
    pts = scan_prism(rect, 1.0, 4.33, 2200, rng, views=(-100, -10))
    pts = np.vstack([pts, _far_strays(rng, np.asarray(rect.centroid.coords[0]), 9)])
    assert 1300 < len(pts) < 1800
    el = fit_pier(Cluster("pier", "pier_2", pts))
    ps = el.psets["Pset_PierShape"]
    assert ps["ShapeClass"] == "quadrilateral"
    assert ps["StrayPointsDropped"] >= 9
    assert "pier_strays_dropped" in el.flags
    for sp, solid in zip(el.slice_properties, el.solids):
        assert sp["Area"] == pytest.approx(rect.area, rel=0.04)
        ring = solid.profile.points + solid.origin[:2]
        # every corner within 2 cm of the true rectangle's boundary, the whole ring inside 3 cm
        d = shapely.distance(shapely.points(ring), rect.exterior)
        assert d.max() < 0.03
    top = max(s.origin[2] + s.depth for s in el.solids)
    assert el.solids[0].origin[2] == pytest.approx(1.0, abs=0.02)
    assert top == pytest.approx(4.33, abs=0.03)


def test_sparse_two_sided_circular_pier_with_far_strays_stays_circular():
    rng = np.random.default_rng(34)
    pts, _ = scan_cylinder(0.29, 3.3, 2400, rng, views=(-90, -20), base=(11.26, 2.02, 1.0))
    pts = np.vstack([pts, _far_strays(rng, (11.26, 2.02), 6)])
    el = fit_pier(Cluster("pier", "pier_1", pts))
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "circular"
    assert el.solids[0].profile.radius == pytest.approx(0.29, abs=0.01)
    assert el.solids[0].depth == pytest.approx(3.3, abs=0.05)


def test_wall_under_a_sloped_deck_is_cut_by_the_top_plane():
    """A wall pier whose top follows a deck with a 4 % grade along the wall: the model's top is a
    staircase of thin slices that follows the plane instead of a flat top at the highest point."""
    rng = np.random.default_rng(35)
    wall = box(0.0, 0.0, 7.0, 0.8)
    pts = scan_prism(wall, 0.0, 6.5, 40000, rng, views=(-90, 180))
    grade = 0.04                                   # top z = 6.0 + 0.04 x (6.0 .. 6.28)
    pts = pts[pts[:, 2] <= 6.0 + grade * pts[:, 0]]
    el = fit_pier(Cluster("pier", "wall", pts))
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral"
    assert "pier_sloped_top" in el.flags
    assert el.psets["Pset_PierShape"]["TopSlope"] == pytest.approx(grade, abs=0.01)
    # the model's height over the low and the high end of the wall
    def model_top(x):
        tops = [s.origin[2] + s.depth for s in el.solids
                if shapely.contains_xy(Polygon(s.profile.points + s.origin[:2]), x, 0.4)]
        return max(tops)
    assert model_top(0.3) == pytest.approx(6.0 + grade * 0.3, abs=0.03)
    assert model_top(6.7) == pytest.approx(6.0 + grade * 6.7, abs=0.03)


def test_top_is_extended_to_a_close_ceiling_only():
    rng = np.random.default_rng(17)
    pts = scan_prism(box(0, 0, 1.2, 1.0), 0.0, 6.0, 8000, rng)
    el = fit_pier(Cluster("pier", "p", pts), slices=6, ceiling=6.2)
    top = max(s.origin[2] + s.depth for s in el.solids)
    assert top == pytest.approx(6.2, abs=1e-6)
    assert el.psets["Pset_PierShape"]["TopExtension"] == pytest.approx(0.2, abs=0.02)
    assert "pier_top_extended" in el.flags
    # a gap too large for an unscanned strip (a pier cap in between): the top stays
    el = fit_pier(Cluster("pier", "p", pts), slices=6, ceiling=7.0)
    assert max(s.origin[2] + s.depth for s in el.solids) == pytest.approx(6.0, abs=0.02)
    assert el.psets["Pset_PierShape"]["TopExtension"] == 0.0
    assert "pier_top_extended" not in el.flags
    # a cylinder's length grows along its axis
    cyl, _ = scan_cylinder(0.6, 5.0, 8000, rng)
    el = fit_pier(Cluster("pier", "c", cyl), ceiling=2.0 + 5.0 + 0.1)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "circular"
    assert el.psets["Pset_CylinderProperties"]["Length"] == pytest.approx(5.1, abs=0.02)


@pytest.mark.parametrize("views", [None, (-60,), (-90, 0, 120)])
def test_shared_outline_gives_what_a_hull_per_slice_gives(views):
    """Slices that fit the reference slice's outline take it: the same class as hulling every
    slice, and areas as close to the truth (within 2 % of it)."""
    rng = np.random.default_rng(18)
    poly = shapely.affinity.rotate(box(0, 0, 1.6, 1.0), 25)
    wall = LineString([(-3, 0), (3, 0)]).buffer(0.5, quad_segs=16)
    for shape in (poly, wall):
        pts = scan_prism(shape, 0.0, 6.0, 12000, rng, views=views)
        a = fit_pier(Cluster("pier", "p", pts), slices=10)
        b = fit_pier(Cluster("pier", "p", pts), slices=10, share_outline=False)
        assert a.psets["Pset_PierShape"]["ShapeClass"] == b.psets["Pset_PierShape"]["ShapeClass"]
        err_a = np.mean([abs(sp["Area"] - shape.area) for sp in a.slice_properties])
        err_b = np.mean([abs(sp["Area"] - shape.area) for sp in b.slice_properties])
        assert err_a <= err_b + 0.02 * shape.area


def test_hammerhead_flare_is_cut_thin_with_mid_height_sections():
    """A flare (the section widens 4x over 1.3 m) gets thin slices whose areas are the section at
    their mid-height, not the hull of their wider end (which a thick slice takes)."""
    rng = np.random.default_rng(5)
    depth, w0, w1, zf0, zf1 = 1.2, 1.5, 6.0, 5.0, 6.3

    def width(z):
        return w0 + (w1 - w0) * np.clip((z - zf0) / (zf1 - zf0), 0.0, 1.0)

    parts = [scan_prism(box(-w0 / 2, -depth / 2, w0 / 2, depth / 2), 0.0, zf0, 12000, rng)]
    bands = np.linspace(zf0, zf1, 40)
    for a, b in zip(bands[:-1], bands[1:]):
        w = width(0.5 * (a + b))
        parts.append(scan_prism(box(-w / 2, -depth / 2, w / 2, depth / 2), a, b, 250, rng))
    parts.append(scan_prism(box(-w1 / 2, -depth / 2, w1 / 2, depth / 2), zf1, 6.8, 3000, rng))
    el = fit_pier(Cluster("pier", "pier_h", np.vstack(parts)), slices=20)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "other"
    assert "pier_flare_sliced" in el.flags
    flare = [sp for sp in el.slice_properties
             if zf0 + 0.1 < sp["Elevation"] and sp["Elevation"] + sp["Height"] < zf1 - 0.1]
    assert len(flare) >= 10 and max(sp["Height"] for sp in flare) < 0.1
    for sp in flare:
        truth = width(sp["Elevation"] + 0.5 * sp["Height"]) * depth
        assert sp["Area"] == pytest.approx(truth, rel=0.08)
    # the stem and the head keep their sections, and the slices stack without gaps or overlaps
    props = el.slice_properties
    assert props[0]["Area"] == pytest.approx(w0 * depth, rel=0.05)
    assert props[-1]["Area"] == pytest.approx(w1 * depth, rel=0.05)
    tops = [sp["Elevation"] + sp["Height"] for sp in props[:-1]]
    assert np.allclose(tops, [sp["Elevation"] for sp in props[1:]], atol=1e-6)


@pytest.mark.parametrize("shape", ["box", "round"])
def test_sparse_pier_is_one_prism_of_its_outline(shape):
    """A short pier far from the scanner (60 points, two sides seen) is too sparse to slice: one
    vertical solid of its plan outline and height, flagged, with its class from the outline."""
    rng = np.random.default_rng(31)
    poly = (shapely.affinity.rotate(box(3.0, 1.0, 3.8, 1.5), 20) if shape == "box"
            else Point(3.0, 1.0).buffer(0.4, quad_segs=32))
    pts = scan_prism(poly, 22.0, 22.7, 160, rng, views=(-70, 10))[:60]
    el = fit_pier(Cluster("pier", "pier_s", pts), slices=20, ceiling=22.8)
    ps = el.psets["Pset_PierShape"]
    assert "pier_sparse_fit" in el.flags and "pier_top_extended" in el.flags
    assert ps["ShapeClass"] == ("quadrilateral" if shape == "box" else "circular")
    assert "SliceVoteShare" not in ps                     # no slices voted
    assert len(el.solids) == 1
    solid = el.solids[0]
    assert solid.origin[2] == pytest.approx(22.0, abs=0.02)
    assert solid.origin[2] + solid.depth == pytest.approx(22.8, abs=1e-6)
    area = solid.profile.area if shape == "box" else np.pi * solid.profile.radius ** 2
    assert area == pytest.approx(poly.area, rel=0.15)


def _scan_leaning_cylinder(r, h, lean_deg, n, rng, views=None):
    """Surface points of a round column leaning ``lean_deg`` (its section across the axis a
    circle of radius ``r``)."""
    th = rng.uniform(0, 2 * np.pi, n)
    s = rng.uniform(0, h, n)
    keep = visible(np.column_stack([np.cos(th), np.sin(th)]), views)
    i = np.radians(lean_deg)
    t = np.array([np.sin(i), 0.0, np.cos(i)])
    e1 = np.array([np.cos(i), 0.0, -np.sin(i)])
    e2 = np.array([0.0, 1.0, 0.0])
    pts = (s[:, None] * t + r * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2))[keep]
    return pts + rng.normal(0, SIGMA, pts.shape), t


def test_leaning_round_column_is_circular_though_its_thick_slices_smear():
    """A round column leaning 5 degrees, scanned from two sides: a 2 m outline slice moves 17 cm
    over its height, more than half its radius, so every horizontal slice's arc reads "other";
    sheared upright they read circles, and the column is one tilted cylinder."""
    rng = np.random.default_rng(32)
    pts, axis = _scan_leaning_cylinder(0.3, 12.0, 5.0, 15000, rng, views=(-90, 0))
    el = fit_pier(Cluster("pier", "pier_l", pts), slices=20)
    ps = el.psets["Pset_PierShape"]
    assert ps["ShapeClass"] == "circular"
    assert ps["SliceVoteShare"] >= 0.6
    assert len(el.solids) == 1 and el.solids[0].profile.radius == pytest.approx(0.3, abs=0.01)
    angle = np.degrees(np.arccos(min(1.0, abs(float(el.solids[0].z_axis @ axis)))))
    assert angle < 0.5


def test_flared_column_is_quadrilateral_a_head_is_not():
    """A rectangular column whose width grows by half over its top 1.5 m is a flared column of
    quadrilateral section; grown to three times its width it carries a head (other)."""
    def flared(grow, seed):
        rng = np.random.default_rng(seed)
        parts = [scan_prism(box(-0.5, -0.35, 0.5, 0.35), 0.0, 4.5, 8000, rng, views=(-90, -20, 160))]
        bands = np.linspace(4.5, 6.0, 16)
        for a, b in zip(bands[:-1], bands[1:]):
            w = 1.0 + (grow - 1.0) * ((0.5 * (a + b) - 4.5) / 1.5) ** 2
            parts.append(scan_prism(box(-w / 2, -0.35, w / 2, 0.35), a, b, 200, rng,
                                    views=(-90, -20, 160)))
        return fit_pier(Cluster("pier", "pier_f", np.vstack(parts)), slices=20)

    el = flared(1.5, 33)
    ps = el.psets["Pset_PierShape"]
    assert ps["ShapeClass"] == "quadrilateral"
    assert 1.3 < ps["SectionGrowth"] < 1.7
    assert el.slice_properties[0]["Area"] == pytest.approx(0.7, rel=0.08)
    assert el.slice_properties[-1]["Area"] > 0.85
    head = flared(3.0, 34).psets["Pset_PierShape"]
    assert head["ShapeClass"] == "other" and head["SectionGrowth"] > 2.5


def test_slightly_tapered_round_column_is_a_cone():
    """A round column whose radius falls 10 % over its height keeps the slice radii within a
    cylinder's spread, but the taper is far beyond their scatter: it is modelled as a cone."""
    rng = np.random.default_rng(35)
    pts = scan_prism(Point(0.0, 0.0).buffer(0.55, quad_segs=32), 0.0, 6.0, 12000, rng,
                     views=(-90, 30), taper=0.1)
    el = fit_pier(Cluster("pier", "pier_c", pts), slices=20)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "circular"
    assert "pier_tapered" in el.flags and len(el.solids) == 20
    cp = el.psets["Pset_CylinderProperties"]
    assert cp["BottomDiameter"] == pytest.approx(1.1, abs=0.02)
    assert cp["TopDiameter"] == pytest.approx(0.99, abs=0.02)


def test_cylinder_end_ignores_a_few_junction_points_beyond_a_gap():
    """A handful of mislabelled points 15-25 cm above the column's top, on its surface line (the
    cap's), do not lengthen the column."""
    rng = np.random.default_rng(36)
    pts, _ = scan_cylinder(0.5, 8.0, 15000, rng, views=(-90, 0), base=(0.0, 0.0, 0.0))
    th = rng.uniform(-np.pi / 2, 0.0, 6)
    junction = np.column_stack([0.5 * np.cos(th), 0.5 * np.sin(th), rng.uniform(8.15, 8.25, 6)])
    el = fit_pier(Cluster("pier", "pier_j", np.vstack([pts, junction])), slices=20)
    assert len(el.solids) == 1
    assert el.solids[0].depth == pytest.approx(8.0, abs=0.02)


def test_sparse_flare_is_still_cut_at_mid_height_sections():
    """A flared column scanned sparsely (a few dozen points per output slice): the flare's slices
    are as thin as their points allow, each at its mid-height section, not the wider end's hull."""
    rng = np.random.default_rng(37)

    def width(z):
        return 1.0 + 0.7 * np.clip((z - 6.0) / 1.5, 0.0, 1.0) ** 2

    parts = [scan_prism(box(-0.5, -0.3, 0.5, 0.3), 0.0, 6.0, 1100, rng, views=(-90, -20, 160))]
    bands = np.linspace(6.0, 7.5, 16)
    for a, b in zip(bands[:-1], bands[1:]):
        w = width(0.5 * (a + b))
        parts.append(scan_prism(box(-w / 2, -0.3, w / 2, 0.3), a, b, 40, rng, views=(-90, -20, 160)))
    el = fit_pier(Cluster("pier", "pier_sf", np.vstack(parts)), slices=20)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral"
    assert "pier_flare_sliced" in el.flags
    flare = [sp for sp in el.slice_properties if sp["Elevation"] > 6.2]
    err = [abs(sp["Area"] - 0.6 * width(sp["Elevation"] + 0.5 * sp["Height"])) / (0.6 * width(
        sp["Elevation"] + 0.5 * sp["Height"])) for sp in flare]
    assert len(flare) >= 3 and np.mean(err) < 0.08


@pytest.mark.parametrize("seed", [15, 16, 17])
def test_sparse_short_pier_with_a_level_top_is_not_cut_by_a_slope(seed):
    """112 points of a 0.7 m pier seen from two sides: its top has too few cells (of 20 cm) to
    fit a plane to, and the level top stays level (no thin slices cut by a false slope)."""
    rng = np.random.default_rng(seed)
    pts = scan_prism(box(0, 0, 0.65, 0.45), 0.0, 0.7, 230, rng, views=(-90, -20))[:112]
    el = fit_pier(Cluster("pier", "pier_t", pts), slices=20)
    assert "pier_sloped_top" not in el.flags
    top = max(s.origin[2] + s.depth for s in el.solids)
    assert top == pytest.approx(pts[:, 2].max(), abs=1e-9)


def _flared_over_height(n, seed, grow=1.5, height=1.3):
    """A sparse rectangular column 1.0 x 0.65 m whose long side grows by ``grow`` (quadratically)
    over its whole height, scanned from one side: ~n points."""
    rng = np.random.default_rng(seed)
    bands = np.linspace(0.0, height, 14)
    parts = []
    for a, b in zip(bands[:-1], bands[1:]):
        w = 1.0 + (grow - 1.0) * (0.5 * (a + b) / height) ** 2
        parts.append(scan_prism(box(-w / 2, -0.325, w / 2, 0.325), a, b, int(n / 13 * 1.6), rng,
                                views=(-90, -20, 200)))
    return np.vstack(parts)


def test_sparse_column_flared_over_its_height_is_quadrilateral():
    """Thick slices of a sparse flared column smear its sloped end faces into bands (their
    outlines read 'other'); with the length along the axis normalised, every section is a
    rectangle: quadrilateral.  A sparse rounded-end wall of the same size stays 'other'."""
    for seed in (40, 41, 42):
        el = fit_pier(Cluster("pier", "pier_f", _flared_over_height(260, seed)), slices=20)
        assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral", seed
        areas = [sp["Area"] for sp in el.slice_properties]
        assert areas[0] < areas[-1]
    rng = np.random.default_rng(43)
    wall = LineString([(-0.3, 0), (0.3, 0)]).buffer(0.33, quad_segs=16)
    pts = scan_prism(wall, 0.0, 1.3, 420, rng, views=(-90, -20, 200))
    assert fit_pier(Cluster("pier", "pier_w", pts), slices=20).psets["Pset_PierShape"]["ShapeClass"] == "other"


def test_output_slice_on_an_outline_edge_keeps_its_outline_under_a_tiny_move():
    """20 output slices over 16 outline slices of one height put the middles of the 3rd, 8th,
    13th and 18th output slices exactly on outline edges: moved by +-1e-12 m they keep their
    outline (random-s0 pier_5 moved 22 mm under a 1e-9 m move of the points)."""
    from bridgetwin_core.fit.pier import _Outlines
    for z0, z1 in ((-4.578, 4.88), (0.0, 1.0), (6.8, 13.1)):
        e = np.linspace(z0, z1, 17)
        out = _Outlines(recs=[{"z0": a, "z1": b} for a, b in zip(e[:-1], e[1:])], valid=list(range(16)), n=16)
        zo = np.linspace(z0, z1, 21)
        z_mid = 0.5 * (zo[:-1] + zo[1:])
        ref = out.owner(z_mid)
        for d in (-1e-12, 1e-12, -1e-9, 1e-9):
            assert np.array_equal(out.owner(z_mid + d), ref)
        assert np.all(np.diff(ref) >= 0) and ref[0] == 0 and ref[-1] == 15


def _one_sided_flare(rng, n=6000, drop=0.0):
    """A 1.0 x 0.65 m column 6 m high whose long side grows to 1.5 m (quadratically) over its
    top 1.5 m, scanned from one side: the -x end face (which flares too) is hidden."""
    bands = np.r_[0.0, np.linspace(4.5, 6.0, 16)]
    parts = []
    for a, b in zip(bands[:-1], bands[1:]):
        w = 1.0 + 0.5 * ((0.5 * (a + b) - 4.5) / 1.5) ** 2 if a >= 4.5 else 1.0
        k = int(n * (b - a) / 6.0)
        parts.append(scan_prism(box(-w / 2, -0.325, w / 2, 0.325), a, b, k, rng, views=(-90, -20)))
    pts = np.vstack(parts)
    return pts[rng.random(len(pts)) >= drop]


def test_flared_column_follows_its_faces_and_mirrors_the_hidden_one():
    """A flared column's faces are followed along the height (thin slices where they move), and
    the hidden end face grows as the seen one does (a column flares symmetrically): the top
    section is the full flared width, not the seen half of the flare."""
    rng = np.random.default_rng(44)
    pts = _one_sided_flare(rng)
    el = fit_pier(Cluster("pier", "pier_f1", pts), slices=20)
    assert el.psets["Pset_PierShape"]["ShapeClass"] == "quadrilateral"
    assert "pier_flare_sliced" in el.flags
    props = el.slice_properties
    assert props[0]["Area"] == pytest.approx(0.65, rel=0.05)
    top = props[-1]
    w_top = 1.0 + 0.5 * ((top["Elevation"] + 0.5 * top["Height"] - 4.5) / 1.5) ** 2
    assert top["Area"] == pytest.approx(w_top * 0.65, rel=0.06)
    # dropping 1 % of the points hardly moves the flare (thin slices, smooth face profiles)
    other = fit_pier(Cluster("pier", "pier_f1", pts[np.random.default_rng(45).random(len(pts)) >= 0.01]),
                     slices=20)
    for z in (1.0, 4.8, 5.5, 5.95):
        def area(e):
            return next(sp["Area"] for sp in e.slice_properties
                        if sp["Elevation"] <= z <= sp["Elevation"] + sp["Height"])
        assert abs(area(el) - area(other)) < 0.01 * area(el)


def test_face_profile_normal_equations_match_the_dense_least_squares():
    """The face profile's penalised fit, solved by its K x K normal equations, gives the
    offsets of the dense (points + penalty + ridge) least squares it replaces, outliers and
    empty knots included."""
    from bridgetwin_core.fit.pier import FACE_SMOOTH, _hat_basis, _profile_fit
    rng = np.random.default_rng(41)
    for n, height in ((40, 0.6), (900, 3.0), (2500, 6.0)):
        z = rng.uniform(0.0, height, n)
        z = z[(z < 0.3 * height) | (z > 0.5 * height)]              # knots without points
        knots = np.linspace(z.min(), z.max(), int(np.clip(np.ptp(z) / 0.15, 1, 40)) + 1)
        off = 0.4 + 0.02 * z + rng.normal(0, 0.003, len(z)) + 0.1 * (rng.random(len(z)) < 0.05)
        got = _profile_fit(z, off, knots, 0.4)
        k = len(knots)
        d2 = np.diff(np.eye(k), 2, axis=0) * FACE_SMOOTH * np.sqrt(len(z) / k)
        keep = np.ones(len(z), dtype=bool)
        for _ in range(3):
            a = np.vstack([_hat_basis(z[keep], knots), d2, 1e-3 * np.eye(k)])
            rhs = np.r_[off[keep], np.zeros(len(d2)), 1e-3 * np.full(k, 0.4)]
            ref = np.linalg.lstsq(a, rhs, rcond=None)[0]
            res = off - _hat_basis(z, knots) @ ref
            keep = np.abs(res) <= 0.01 + 3.0 * 1.4826 * np.median(np.abs(res[keep]))
        assert np.allclose(got, ref, atol=1e-9)
        assert np.allclose(got, 0.4 + 0.02 * knots, atol=0.01)      # the face's true offsets

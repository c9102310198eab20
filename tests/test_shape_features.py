"""Shape descriptors and the pier section classifier (paper 3.4.3) on synthetic scanned outlines."""

import zlib

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from bridgetwin_core.errors import FitError
from clouds import ccw_exterior, ring_points
from bridgetwin_core.geometry import polygon_area
from bridgetwin_core.fit.shape_features import (
    FOUR_PI, bretschneider_area, classify_section, fit_circle, largest_quadrilateral,
    oriented_bounding_rectangle, polygon_features, section_polygon, shape_features,
)


def scan_outline(poly, rng, *, spacing=0.004, sigma=0.0025, views=None):
    """Points on the boundary of ``poly`` with Gaussian noise; with ``views`` (degrees) only the faces
    whose outward normal points towards one of those directions (a scanner far away) are kept."""
    ring = ccw_exterior(poly)
    p, normal = ring_points(ring, np.arange(0.0, ring.length, spacing))
    if views is not None:
        v = np.array([[np.cos(np.radians(a)), np.sin(np.radians(a))] for a in views])
        p = p[(normal @ v.T > 0.05).any(axis=1)]
    return p + rng.normal(0.0, sigma, p.shape)


SHAPES = {
    "circle_r0.5": Point(3, -2).buffer(0.5, quad_segs=64),
    "circle_r0.3": Point(0, 0).buffer(0.3, quad_segs=64),
    "square_1m": box(0, 0, 1, 1),
    "rect_1x3_rot30": shapely.affinity.rotate(box(0, 0, 3, 1), 30),
    "rect_0.5x0.6": box(0, 0, 0.5, 0.6),
    "rect_1x6": box(0, 0, 6, 1),
    "chamfered_rect": box(0, 0, 1.2, 1).buffer(-0.05, join_style=2).buffer(0.05, join_style=3),
    "octagon": Point(0, 0).buffer(0.6, quad_segs=2),
    "hammerhead_T": Polygon([(-2, 0), (2, 0), (2, .8), (.5, .8), (.5, 3), (-.5, 3), (-.5, .8), (-2, .8)]),
    "rounded_wall_2to1": LineString([(-.5, 0), (.5, 0)]).buffer(.5, quad_segs=32),
    "rounded_wall_8to1": LineString([(-3.5, 0), (3.5, 0)]).buffer(.5, quad_segs=32),
}

EXPECTED = {
    "circle_r0.5": "circular", "circle_r0.3": "circular", "square_1m": "quadrilateral",
    "rect_1x3_rot30": "quadrilateral", "rect_0.5x0.6": "quadrilateral", "rect_1x6": "quadrilateral",
    "chamfered_rect": "quadrilateral", "octagon": "other", "hammerhead_T": "other",
    "rounded_wall_2to1": "other", "rounded_wall_8to1": "other",
}

# full scan; two scanner positions; one scanner position (two faces of a box, half a cylinder)
VIEWS = {"full": None, "two_sides": (20, 110), "one_side": (-60,)}


@pytest.mark.parametrize("view", list(VIEWS))
@pytest.mark.parametrize("name", list(SHAPES))
def test_classifier_on_scanned_sections(name, view):
    rng = np.random.default_rng(zlib.crc32(f"{name}/{view}".encode()))
    if name == "rect_1x3_rot30" and view == "one_side":
        pytest.skip("one face only is visible from -60 degrees: no depth to recover")
    pts = scan_outline(SHAPES[name], rng, views=VIEWS[view])
    feats = shape_features(pts)
    got = classify_section(feats)
    expected = EXPECTED[name]
    assert got == expected, (name, view, {k: feats[k] for k in ("thinness", "ch_over_er", "lq_over_er")})


@pytest.mark.parametrize("name", list(SHAPES))
def test_classifier_on_exact_polygons(name):
    assert classify_section(shape_features(SHAPES[name])) == EXPECTED[name]


def test_feature_values_match_geometry():
    f = shape_features(Point(0, 0).buffer(1.0, quad_segs=256))
    assert f["thinness"] == pytest.approx(FOUR_PI, rel=1e-3)
    assert f["ch_over_er"] == pytest.approx(np.pi / 4, rel=1e-3)
    assert f["lq_over_er"] == pytest.approx(0.5, rel=2e-3)       # inscribed square / enclosing square
    f = shape_features(SHAPES["octagon"])
    assert f["thinness"] == pytest.approx(32 * np.tan(np.pi / 8), rel=1e-6)   # 13.25
    assert f["A_lq"] == pytest.approx(2 * 0.6 ** 2, rel=1e-6)     # square on alternate vertices
    f = shape_features(box(0, 0, 2, 1))
    assert f["thinness"] == pytest.approx(36 / 2)
    assert f["ch_over_er"] == pytest.approx(1.0) and f["lq_over_er"] == pytest.approx(1.0)


def test_partial_circle_is_completed_with_a_fitted_circle():
    rng = np.random.default_rng(7)
    pts = scan_outline(Point(1, 2).buffer(0.45, quad_segs=64), rng, views=(-90,))   # half the pier
    sec = section_polygon(pts)
    assert sec.open and sec.completion == "circle"
    assert sec.circle.radius == pytest.approx(0.45, abs=0.005)
    assert sec.polygon.area == pytest.approx(np.pi * 0.45 ** 2, rel=0.03)


def test_two_faces_of_a_box_are_completed_with_a_rectangle():
    rng = np.random.default_rng(8)
    poly = shapely.affinity.rotate(box(0, 0, 1.5, 0.8), 17)
    pts = scan_outline(poly, rng, views=(-70,))
    sec = section_polygon(pts)
    assert sec.open and sec.completion == "rectangle"
    assert sec.polygon.area == pytest.approx(poly.area, rel=0.03)
    assert sec.polygon.symmetric_difference(poly).area / poly.area < 0.04


def test_bretschneider_equals_shoelace():
    rng = np.random.default_rng(1)
    for _ in range(50):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        rad = rng.uniform(0.5, 2.0, 4)
        quad = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        if not Polygon(quad).convex_hull.equals(Polygon(quad)):
            continue                                    # Bretschneider as used here: convex quads
        assert bretschneider_area(quad) == pytest.approx(abs(polygon_area(quad)), rel=1e-9, abs=1e-12)


def test_largest_quadrilateral_is_the_largest():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(300, 2)) * [2.0, 1.0]
    quad, area = largest_quadrilateral(pts)
    assert area == pytest.approx(abs(polygon_area(quad)), rel=1e-9)
    # brute force over the convex hull vertices
    from itertools import combinations
    from scipy.spatial import ConvexHull
    hv = pts[ConvexHull(pts).vertices]
    best = max(abs(polygon_area(hv[list(c)])) for c in combinations(range(len(hv)), 4))
    assert area >= best - 1e-9
    assert Polygon(hv).buffer(1e-9).contains(Polygon(quad))


def test_oriented_bounding_rectangle_of_a_rotated_rectangle():
    poly = shapely.affinity.rotate(box(0, 0, 3, 1), 33)
    corners, area = oriented_bounding_rectangle(np.asarray(poly.exterior.coords))
    assert area == pytest.approx(3.0, rel=1e-9)
    assert polygon_area(corners) == pytest.approx(3.0, rel=1e-9)


def test_circle_fit_on_a_short_noisy_arc():
    rng = np.random.default_rng(3)
    th = rng.uniform(0, np.pi / 2, 400)
    pts = np.column_stack([5 + 0.8 * np.cos(th), -1 + 0.8 * np.sin(th)]) + rng.normal(0, 0.0025, (400, 2))
    fit = fit_circle(pts)
    assert fit.radius == pytest.approx(0.8, abs=0.01)
    assert np.allclose(fit.center, [5, -1], atol=0.01)
    assert 80 <= fit.coverage_deg <= 100


def test_degenerate_input_raises_fit_error():
    with pytest.raises(FitError, match="at least"):
        shape_features(np.zeros((5, 2)))
    with pytest.raises(FitError):
        shape_features(np.column_stack([np.linspace(0, 1, 50), np.linspace(0, 2, 50)]))
    with pytest.raises(FitError):
        classify_section({"thinness": 13.0})


def test_stray_mask_drops_strays_and_keeps_two_separate_faces():
    from bridgetwin_core.fit.shape_features import stray_mask
    rng = np.random.default_rng(21)
    # two opposite faces of a 1.2 m deep pier, 3 m high, with no corner seen: two components
    face_a = np.column_stack([rng.uniform(0, 2, 1500), np.zeros(1500), rng.uniform(0, 3, 1500)])
    face_b = np.column_stack([rng.uniform(0, 2, 1500), np.full(1500, 1.2), rng.uniform(0, 3, 1500)])
    body = np.vstack([face_a, face_b]) + rng.normal(0, 0.0025, (3000, 3))
    lone = rng.uniform([5, 5, 0], [9, 9, 3], (12, 3))                  # mixed pixels metres away
    clump = np.array([0.0, 8.0, 1.0]) + rng.normal(0, 0.02, (6, 3))     # a small detached group
    near = np.array([[1.0, -0.6, 1.5], [1.5, 1.9, 2.0]])                # single points just off
    mask = stray_mask(np.vstack([body, lone, clump, near]))
    assert mask[:3000].mean() > 0.995
    assert not mask[3000:].any()
    assert stray_mask(body[:15]).all()                                  # too few to judge: keep all


@pytest.mark.parametrize("angle", [0.0, 27.0])
def test_rounded_end_wall_scanned_from_one_side_is_closed_with_its_semicircle(angle):
    # one end and parts of both long faces seen (a scanner off one end, the far end hidden):
    # the hidden end is the seen end's semicircle, not a chord across the faces' ends
    rng = np.random.default_rng(11)
    wall = shapely.affinity.rotate(LineString([(-0.6, 0), (0.6, 0)]).buffer(0.45, quad_segs=64), angle,
                                   origin=(0, 0))
    pts = scan_outline(wall, rng, views=(angle - 150.0, angle + 150.0, angle + 180.0))
    a = np.radians(angle)
    along = pts @ np.array([np.cos(a), np.sin(a)])
    pts = pts[along < 0.5]                       # the far end and the faces next to it hidden
    sec = section_polygon(pts)
    assert sec.open and sec.completion == "stadium"
    assert classify_section(polygon_features(sec.polygon)) == "other"
    assert sec.polygon.symmetric_difference(wall).area < 0.12 * wall.area


@pytest.mark.parametrize("name", ["octagon", "square_1m", "chamfered_rect", "circle_r0.5"])
def test_other_open_sections_are_not_closed_as_rounded_ends(name):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    pts = scan_outline(SHAPES[name], rng, views=(200.0, 160.0))
    assert section_polygon(pts).completion != "stadium"

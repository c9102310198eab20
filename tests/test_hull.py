"""Concave hull of noisy scanned outlines: accuracy, robustness to occlusion/sparsity, errors."""

import time

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from bridgetwin_core.errors import FitError
from bridgetwin_core.fit import concave_hull, fit_hull, hull_polygon

# a deck cross-section with two downstand beams (m): recesses a large length scale would fill
DECK = Polygon([(-6, 0), (6, 0), (6, -0.25), (3.3, -0.25), (3.3, -1.25), (2.7, -1.25), (2.7, -0.25),
                (-2.7, -0.25), (-2.7, -1.25), (-3.3, -1.25), (-3.3, -0.25), (-6, -0.25)])
BOX = Polygon([(0, 0), (2, 0), (2, 1.2), (0, 1.2)])


def ring_samples(poly, n, sigma, rng, drop=None):
    """``n`` points uniformly on the outline of ``poly`` + Gaussian noise; ``drop`` = (from, to) arc."""
    ring = poly.exterior
    d = rng.uniform(0, ring.length, n)
    if drop is not None:
        d = d[~((d > drop[0]) & (d < drop[1]))]
    p = shapely.get_coordinates(shapely.line_interpolate_point(ring, d))
    return p + rng.normal(0, sigma, p.shape)


def boundary_error(ring, truth):
    """Mean distance (m) of points along the fitted outline to the true outline, both ways."""
    fitted = Polygon(ring).exterior
    a = shapely.line_interpolate_point(fitted, np.linspace(0, fitted.length, 3000))
    b = shapely.line_interpolate_point(truth.exterior, np.linspace(0, truth.exterior.length, 3000))
    return float(0.5 * (shapely.distance(a, truth.exterior).mean() + shapely.distance(b, fitted).mean()))


def area_error(ring, truth):
    return abs(Polygon(ring).area / truth.area - 1.0)


def check_ring(ring):
    assert ring.ndim == 2 and ring.shape[1] == 2 and len(ring) >= 3
    assert not np.allclose(ring[0], ring[-1]), "the ring must not be closed"
    poly = Polygon(ring)
    assert poly.is_valid and poly.exterior.is_simple
    assert poly.exterior.is_ccw


@pytest.mark.parametrize("n,sigma", [(3000, 0.002), (30000, 0.003), (200000, 0.003)])
def test_deck_section_accuracy(n, sigma):
    rng = np.random.default_rng(n)
    ring = concave_hull(ring_samples(DECK, n, sigma, rng))
    check_ring(ring)
    assert area_error(ring, DECK) < 0.02
    assert boundary_error(ring, DECK) < 0.01
    # simplified to a sane vertex count (the true outline has 12 corners)
    assert 12 <= len(ring) <= 80


def test_mls_debiasing_beats_raw_hull():
    """The de-biased hull is closer to the true outline than a hull of the raw noisy points."""
    rng = np.random.default_rng(5)
    pts = ring_samples(BOX, 100000, 0.003, rng)
    debiased = fit_hull(pts).ring
    raw = fit_hull(pts, debias=False).ring
    assert boundary_error(debiased, BOX) < boundary_error(raw, BOX)
    assert boundary_error(debiased, BOX) < 0.004
    assert area_error(debiased, BOX) < 0.005


@pytest.mark.parametrize("drop", [(3.0, 3.6), (20.0, 20.8), (24.0, 24.3)])
def test_occlusion_gap_does_not_collapse(drop):
    """A missing 0.3-0.8 m stretch of the outline is bridged, not eroded into the interior."""
    rng = np.random.default_rng(1)
    hull = fit_hull(ring_samples(DECK, 30000, 0.003, rng, drop=drop))
    assert area_error(hull.ring, DECK) < 0.02
    assert boundary_error(hull.ring, DECK) < 0.01
    assert any(f in hull.flags for f in ("hull_gaps_sealed", "hull_length_increased"))


def test_missing_face_of_box():
    """One whole side of a rectangle unscanned (a pier face turned away from the scanner)."""
    rng = np.random.default_rng(2)
    pts = ring_samples(BOX, 20000, 0.003, rng, drop=(2.0, 3.2))   # the right face x = 2
    ring = concave_hull(pts)
    check_ring(ring)
    assert area_error(ring, BOX) < 0.02
    assert boundary_error(ring, BOX) < 0.01


def test_sparse_points_give_a_valid_polygon():
    rng = np.random.default_rng(3)
    hull = fit_hull(ring_samples(BOX, 150, 0.003, rng))
    check_ring(hull.ring)
    assert area_error(hull.ring, BOX) < 0.1


def test_very_sparse_falls_back_to_convex_hull():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    hull = fit_hull(pts)
    assert "hull_convex_fallback" in hull.flags
    assert hull.area == pytest.approx(1.0)
    check_ring(hull.ring)


def test_filled_area():
    """Points covering the whole area (a visible top face) plus the outline."""
    rng = np.random.default_rng(4)
    inner = rng.uniform([0, 0], [2, 1.2], (20000, 2))
    pts = np.vstack([inner, ring_samples(BOX, 5000, 0.002, rng)])
    ring = concave_hull(pts)
    check_ring(ring)
    assert area_error(ring, BOX) < 0.02


def test_length_is_metres():
    """A long maximum edge (alpha) fills the recesses of the deck; the adaptive one does not."""
    rng = np.random.default_rng(6)
    pts = ring_samples(DECK, 20000, 0.003, rng)
    fine = hull_polygon(pts)
    coarse = hull_polygon(pts, max_edge=3.0)
    assert coarse.area > fine.area * 1.1
    assert abs(fine.area / DECK.area - 1) < 0.02


def test_errors():
    with pytest.raises(FitError, match="at least 3"):
        concave_hull(np.array([[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(FitError, match="collinear"):
        concave_hull(np.column_stack([np.linspace(0, 5, 100), 2 * np.linspace(0, 5, 100)]))
    with pytest.raises(FitError, match="coincide"):
        concave_hull(np.ones((50, 2)))
    with pytest.raises(FitError):
        concave_hull(np.zeros((10, 3, 2)))
    with pytest.raises(FitError, match="positive"):
        concave_hull(np.random.default_rng(0).uniform(size=(100, 2)), max_edge=-1.0)


@pytest.mark.perf
def test_speed_floor():
    """Generous guard: a 200k-point dense slice takes well under 6 s (measured ~0.2-0.4 s; CI machines are noisy)."""
    rng = np.random.default_rng(7)
    pts = ring_samples(DECK, 200000, 0.003, rng)
    t = time.perf_counter()
    concave_hull(pts)
    assert time.perf_counter() - t < 6.0


def test_length_hull_through_geos_matches_the_ratio_path(monkeypatch):
    """GEOS' concave hull by length (ctypes, one triangulation per try) and shapely's ratio API
    (edge range from a second triangulation) give the same outline, length and flags."""
    from bridgetwin_core.fit import hull as hull_mod

    if hull_mod._by_length() is None:
        pytest.skip("GEOSConcaveHullByLength not reachable in this shapely build")
    rng = np.random.default_rng(7)
    cases = [ring_samples(DECK, 20000, 0.003, rng),
             ring_samples(BOX, 4000, 0.002, rng, drop=(0.5, 1.6))]    # an occlusion gap
    fast = [fit_hull(p) for p in cases]
    monkeypatch.setattr(hull_mod, "_by_length", lambda: None)
    slow = [fit_hull(p) for p in cases]
    for a, b in zip(fast, slow):
        assert a.flags == b.flags and a.length == pytest.approx(b.length)
        assert a.polygon.symmetric_difference(b.polygon).area <= 1e-9 * b.polygon.area


def test_thin_section_with_soffit_gaps_keeps_its_soffit():
    """A thin deck slab (6.4 x 0.2 m) whose soffit is unscanned where three girders touch it and
    in their shadows (0.3-1.0 m gaps), its top with small gaps (sparse far from the scanner):
    every soffit gap is sealed along the soffit (an in-line partner), not joined diagonally to a
    top-surface gap end, so no chord cuts into the section."""
    slab = Polygon([(-3.2, -0.2), (3.2, -0.2), (3.2, 0.0), (-3.2, 0.0)])
    rng = np.random.default_rng(12)
    pts = ring_samples(slab, 6000, 0.0025, rng)
    x, y = pts[:, 0], pts[:, 1]
    soffit_gaps = [(-3.05, -2.05), (-0.25, 0.3), (1.65, 2.1)]
    top_gaps = [(-2.9, -2.83), (-2.55, -2.5), (-0.2, -0.14), (1.78, 1.84), (2.4, 2.45)]
    drop = np.zeros(len(pts), dtype=bool)
    for a, b in soffit_gaps:
        drop |= (y < -0.1) & (x > a) & (x < b)
    for a, b in top_gaps:
        drop |= (y > -0.1) & (x > a) & (x < b)
    hull = fit_hull(pts[~drop])
    check_ring(hull.ring)
    assert "hull_gaps_sealed" in hull.flags
    assert area_error(hull.ring, slab) < 0.01
    assert boundary_error(hull.ring, slab) < 0.004


def _gapped_deck(seed=21):
    """A noisy deck section with an occlusion gap in its soffit and a few stray points (mixed
    pixels) 5-15 cm below it."""
    rng = np.random.default_rng(seed)
    pts = ring_samples(DECK, 8000, 0.003, rng, drop=(20.0, 20.8))
    strays = np.column_stack([rng.uniform(-2.2, 2.2, 6), rng.uniform(-0.4, -0.3, 6)])
    return np.vstack([pts, strays])          # the strays last


def test_same_hull_for_permuted_or_nanometre_moved_points():
    """The hull depends on the set of points, not on their order or last bits: GEOS triangulates
    rounded, sorted points."""
    pts = _gapped_deck()
    rng = np.random.default_rng(0)
    d = rng.normal(size=pts.shape)
    base = fit_hull(pts)
    for other in (pts[rng.permutation(len(pts))], pts + 1e-9 * d / np.linalg.norm(d, axis=1)[:, None]):
        h = fit_hull(other)
        assert h.flags == base.flags
        assert h.polygon.hausdorff_distance(base.polygon) < 1e-5


def test_stray_points_are_not_hull_vertices():
    """Isolated points below the soffit are not followed by the outline (the hull used to zigzag
    down to them), and dropping 1 % of the points moves the outline by little."""
    pts = _gapped_deck()
    hull = fit_hull(pts)
    assert boundary_error(hull.ring, DECK) < 0.01
    strays = shapely.points(pts[-6:])                # between the beams, 5-15 cm below the soffit
    assert shapely.distance(hull.polygon, strays).min() > 0.03
    rng = np.random.default_rng(3)
    moved = [fit_hull(pts[rng.random(len(pts)) >= 0.01]).polygon.hausdorff_distance(hull.polygon)
             for _ in range(3)]
    assert max(moved) < 0.02


def test_filled_area_interior_filter_keeps_the_hull(monkeypatch):
    """Dropping the deep interior of a filled face before the triangulation does not change the
    outline (it only makes the triangulation smaller)."""
    from bridgetwin_core.fit import hull as hull_mod

    rng = np.random.default_rng(8)
    inner = rng.uniform([0, 0], [2, 1.2], (30000, 2))
    pts = np.vstack([inner, ring_samples(BOX, 4000, 0.002, rng)])
    filtered = fit_hull(pts, max_edge=0.3, debias=False)
    kept = hull_mod._drop_interior(hull_mod.grid_reduce(pts, 0.01), 0.04, np.zeros(2))
    assert len(kept) < 0.5 * len(hull_mod.grid_reduce(pts, 0.01))
    monkeypatch.setattr(hull_mod, "_drop_interior", lambda p, c, o: p)
    full = fit_hull(pts, max_edge=0.3, debias=False)
    assert filtered.polygon.symmetric_difference(full.polygon).area <= 1e-6 * full.polygon.area


def test_grid_reduce_is_anchored_in_the_world():
    """Cell means with an offset equal cell means of shifted points, shifted back."""
    from bridgetwin_core.fit.hull import grid_reduce

    rng = np.random.default_rng(9)
    pts = rng.uniform(0, 1, (5000, 2))
    a = grid_reduce(pts, 0.04, offset=(0.03, 0.01))
    b = grid_reduce(pts + [0.03, 0.01], 0.04) - [0.03, 0.01]
    assert np.allclose(np.sort(a, axis=0), np.sort(b, axis=0), atol=1e-12)


def test_multipoint_from_wkb_is_shapelys_multipoint():
    """The hull's WKB-built MultiPoint holds the same points in the same order as shapely's."""
    from bridgetwin_core.fit.hull import _multipoint
    pts = np.random.default_rng(3).normal(size=(777, 2)) * 10.0
    got = _multipoint(pts)
    assert got.geom_type == "MultiPoint"
    assert np.array_equal(shapely.get_coordinates(got), pts)
    assert got.equals_exact(shapely.multipoints(pts), 0.0)

"""Slab fits that do not jump when the input changes by a hair (issue 12, stable fits): robust
weights that change continuously, closed sections, and the same deck after 1 % of it is dropped."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.fit.hull import fit_hull
from bridgetwin_core.fit.slab import SECTION_CLOSING, close_section, fit_slab_with_alignment
from bridgetwin_core.fit.slab import _robust_lstsq
from clouds import Deck
from shapely.geometry import Polygon as _Polygon
from shapely.geometry.polygon import orient as _orient

# a cantilevered deck section (offset, height above the profile), m: the one test_fit_slab uses
CANTILEVER = _orient(_Polygon([(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1),
                               (3.0, -0.3), (5.0, -0.2), (5.0, 0.0), (0.0, 0.12)]), 1.0)


def test_robust_fit_changes_continuously_as_a_point_crosses_the_outlier_cut():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 10, 200)
    y = 0.3 * x + 1.0 + rng.normal(0, 0.002, len(x))
    A = np.column_stack([x, np.ones_like(x)])
    fits = []
    for r in np.linspace(0.015, 0.045, 61):       # one point walking out through the cut-offs
        yy = y.copy()
        yy[100] += r
        fits.append(_robust_lstsq(A, yy, floor=0.02))
    steps = np.abs(np.diff(np.asarray(fits)[:, 1]))
    assert steps.max() < 2e-5                     # no jump (a hard cut moved the intercept ~1e-4)
    far = y.copy()
    far[100] += 1.0                               # a real outlier has no say at all
    assert _robust_lstsq(A, far, floor=0.02)[1] == pytest.approx(1.0, abs=1e-3)


def test_closing_fills_narrow_notches_and_keeps_corners_and_real_recesses():
    # a cantilevered section whose top has a 10 cm wide, 6 cm deep notch (a hull run into a gap)
    notch = [(-0.9, 0.0), (-0.85, -0.06), (-0.8, 0.0)]
    ring = [(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1), (3.0, -0.3),
            (5.0, -0.2), (5.0, 0.0)] + notch[::-1]
    poly = Polygon(ring).buffer(0)
    from bridgetwin_core.fit.hull import Hull
    closed = close_section(Hull(polygon=poly, length=0.04, spacing=0.01, n_points=0, n_used=0))
    want = Polygon(ring[:8])
    assert closed.polygon.symmetric_difference(want).area < 1e-6
    assert closed.polygon.hausdorff_distance(want) < 1e-6          # every corner where it was
    # a recess wider than 2 x SECTION_CLOSING (between two downstands) stays
    wide = Polygon([(0, 0), (3, 0), (3, -1), (2, -1), (2, -0.3), (1, -0.3), (1, -1), (0, -1)])
    kept = close_section(Hull(polygon=wide, length=0.04, spacing=0.01, n_points=0, n_used=0))
    assert kept.polygon.area == pytest.approx(wide.area, abs=1e-9)
    assert 2 * SECTION_CLOSING < 1.0


def test_dropping_one_percent_of_a_skewed_slab_moves_it_by_millimetres():
    """A short skewed slab (its side edges, end skews and sections), refitted without a random
    1 % of its points: the alignment and every section move by a few mm at most."""
    skew = np.radians(35.0)
    length = 14.0
    s0 = 5.0 * np.tan(skew) + 0.5
    deck = Deck(CANTILEVER, radius=None, length=length + 2 * s0, grade=0.02, heading=np.radians(10.0))
    ends = lambda s, w, h: (s - s0 - w * np.tan(skew) >= 0) & (s - s0 - w * np.tan(skew) <= length)
    pts = deck.scan(150000, np.random.default_rng(31), keep=ends)
    keep = np.random.default_rng(32).random(len(pts)) >= 0.01
    a, al_a, prof_a = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=10)
    b, al_b, prof_b = fit_slab_with_alignment(Cluster("slab", "deck", pts[keep]), slices=10)
    pa, pb = a.psets["Pset_SlabProperties"], b.psets["Pset_SlabProperties"]
    assert pa["MinRadius"] > 5000 and pb["MinRadius"] > 5000          # straight both times
    assert abs(pa["Skew"] - pb["Skew"]) < 0.1
    mid = np.array([0.5 * (al_a.s_start + al_a.s_end)])
    assert float(np.linalg.norm(al_a.point_xy(mid) - al_b.point_xy(mid))) < 0.005
    moved = [Polygon(p).hausdorff_distance(Polygon(q)) for p, q in zip(prof_a, prof_b)]
    assert np.median(moved) < 0.015 and max(moved) < 0.04      # measured 7 mm median, 14 max (hull noise)


def _with_collinear_points(ring: np.ndarray, rng, start: int) -> np.ndarray:
    """``ring`` with points inserted on some of its edges (a repeated one too), each off its line by
    at most 1e-10 m, started at vertex ``start``: the same outline with other vertices."""
    out = []
    for i, p in enumerate(ring):
        out.append(p)
        q = ring[(i + 1) % len(ring)]
        for f in rng.choice([0.25, 0.5, 0.8], size=int(rng.integers(0, 3)), replace=False):
            out.append(p + f * (q - p) + rng.normal(0, 1e-10 / 2 ** 0.5, 2))
        if i == 2:
            out.append(p.copy())
    return np.roll(np.asarray(out), -start, axis=0)


def test_loft_sections_follow_the_outline_not_its_collinear_points_or_start():
    """The slab fitter adds bridged-soffit and completed-top points on straight lines; a 1e-9 m
    move of the input kept or dropped some of them and started a hull elsewhere, and the deck loft
    moved 36 mm (random-s0) though every slice's outline was the same."""
    from bridgetwin_core.fit.alignment import canonical_ring, corresponding_rings
    base = np.asarray(CANTILEVER.exterior.coords)[:-1]
    rings = [base * np.array([1.0 + 0.01 * k, 1.0 - 0.02 * k]) for k in range(5)]
    rng = np.random.default_rng(4)
    other = [_with_collinear_points(r, rng, start=k + 1) for k, r in enumerate(rings)]
    for r, o in zip(rings, other):
        assert len(o) > len(r)
        assert np.allclose(canonical_ring(o), canonical_ring(r), atol=1e-8)
    a, b = corresponding_rings(rings), corresponding_rings(other)
    assert a.shape == b.shape
    assert np.abs(a - b).max() < 1e-6


def test_a_1e9_m_move_or_permutation_leaves_the_slab_where_it_was():
    deck = Deck(CANTILEVER, radius=300.0, length=30.0, grade=0.03, heading=np.radians(20.0))
    pts = deck.scan(120000, np.random.default_rng(41))
    d = np.random.default_rng(42).normal(size=pts.shape)
    moved = pts + 1e-9 * d / np.linalg.norm(d, axis=1, keepdims=True)
    permuted = pts[np.random.default_rng(43).permutation(len(pts))]
    a, al_a, prof_a = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8)
    for other in (moved, permuted):
        b, al_b, prof_b = fit_slab_with_alignment(Cluster("slab", "deck", other), slices=8)
        assert np.abs(al_a.profile - al_b.profile).max() < 1e-6
        hd = [Polygon(p).hausdorff_distance(Polygon(q)) for p, q in zip(prof_a, prof_b)]
        assert max(hd) < 1e-4                    # measured 1e-9 m: the same outlines


def test_closing_is_the_same_for_every_start_of_the_section():
    from bridgetwin_core.fit.hull import Hull
    notch = [(-0.9, 0.0), (-0.85, -0.06), (-0.8, 0.0)]
    ring = np.array([(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1), (3.0, -0.3),
                     (5.0, -0.2), (5.0, 0.0)] + notch[::-1])
    areas = [close_section(Hull(polygon=Polygon(np.roll(ring, -k, axis=0)), length=0.04, spacing=0.01,
                                n_points=0, n_used=0)).polygon.area for k in range(len(ring))]
    assert max(areas) - min(areas) < 1e-9
    assert min(areas) > Polygon(ring).area + 0.002           # the notch filled every time

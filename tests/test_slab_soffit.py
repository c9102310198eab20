"""Deck sections whose soffit or top was not fully scanned (issue 12, deck accuracy and stable fits):
the soffit bridged under girder flanges and extended to the deck's edges, a sparsely seen top
completed, the closing kept when it cuts slivers off, and a beam-and-slab deck with hidden soffit
strips that stays put when 1 % of its points are dropped."""

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.fit.hull import Hull, fit_hull, grid_reduce, DEFAULT_GRID
from bridgetwin_core.fit.slab import (bridge_soffit, close_section, complete_top,
                                      fit_slab_with_alignment)
from clouds import Deck

# a 0.2 m slab 8 m wide with a 3 % crossfall (offset, height above the profile), m
HALF, DEPTH, FALL = 4.0, 0.2, 0.03
SLAB = orient(Polygon([(-HALF, -DEPTH - FALL * HALF), (HALF, -DEPTH + FALL * HALF),
                       (HALF, FALL * HALF), (-HALF, -FALL * HALF)]), 1.0)


def _ring_points(hidden, n=6000, seed=0, sigma=0.002):
    """Points on SLAB's outline, without the soffit where ``hidden(w)`` (flange shadows)."""
    rng = np.random.default_rng(seed)
    ring = SLAB.exterior
    import shapely
    pts = shapely.get_coordinates(shapely.line_interpolate_point(ring, rng.uniform(0, ring.length, n)))
    soffit = pts[:, 1] < FALL * pts[:, 0] - 0.5 * DEPTH
    pts = pts[~(soffit & hidden(pts[:, 0]))]
    return pts + rng.normal(0, sigma, pts.shape)


def _hull_area(pts):
    return close_section(fit_hull(grid_reduce(pts, DEFAULT_GRID), what="test")).area


def test_soffit_is_bridged_under_girder_flanges_and_extended_to_the_edges():
    # two 1.2 m flange shadows inside, and the last 0.8 m at the right edge (outer girder and no
    # fascia seen beside it): the soffit is unseen there
    hidden = lambda w: (np.abs(w - 1.3) < 0.6) | (np.abs(w + 1.3) < 0.6) | (w > HALF - 0.8)
    pts = _ring_points(hidden)
    pts = pts[~((pts[:, 0] > HALF - 0.02) & (pts[:, 1] < FALL * HALF - 0.05))]   # no fascia either
    out, width = bridge_soffit(pts)
    added = out[len(pts):]
    assert width > 2.0 and len(added) > 50
    # every added point is on the soffit line (within the noise of the columns' lowest points)
    soffit = FALL * added[:, 0] - DEPTH
    assert np.max(np.abs(added[:, 1] - soffit)) < 0.015
    assert np.all(hidden(added[:, 0]) | (added[:, 0] > HALF - 0.85))   # only where it was unseen
    # the hull of the completed section is the slab's; without, notches and a cut corner
    assert abs(_hull_area(out) / SLAB.area - 1.0) < 0.02
    assert _hull_area(pts) < _hull_area(out)


def test_a_soffit_seen_in_narrow_stripes_only_is_extended_to_the_edge_at_its_depth():
    # closely spaced girders: the soffit is seen only in 0.1 m stripes between them, and not at
    # all over the last 1.8 m before the right edge (nor the fascia): too few columns near the
    # last stripe for a line through them
    stripes = np.array([-3.0, -1.0, 0.9, 2.2])
    hidden = lambda w: np.min(np.abs(w[:, None] - stripes[None, :]), axis=1) > 0.05
    pts = _ring_points(hidden, n=20000, seed=4)
    pts = pts[~((pts[:, 0] > HALF - 0.02) & (pts[:, 1] < FALL * HALF - 0.05))]
    out, width = bridge_soffit(pts)
    added = out[len(pts):]
    right = added[added[:, 0] > 2.3]
    assert len(right) and right[:, 0].max() > HALF - 0.1           # out to the edge
    # at the slab's depth below the top, not up on a diagonal to the top's edge
    assert np.max(np.abs(right[:, 1] - (FALL * right[:, 0] - DEPTH))) < 0.02
    assert abs(_hull_area(out) / SLAB.area - 1.0) < 0.03


def test_a_stray_point_does_not_anchor_the_bridged_soffit():
    hidden = lambda w: np.abs(w) < 0.8
    pts = _ring_points(hidden, seed=1)
    stray = np.array([[0.0, FALL * 0.0 - 0.08]])            # a lone point 8 cm under the top
    out, _ = bridge_soffit(np.vstack([pts, stray]))
    added = out[len(pts) + 1:]
    near = np.abs(added[:, 0]) < 0.1
    assert near.any()                                        # bridged across it, on the soffit
    assert np.max(np.abs(added[near, 1] - (FALL * added[near, 0] - DEPTH))) < 0.015


def test_a_scanned_soffit_is_left_alone():
    pts = _ring_points(lambda w: np.zeros(len(w), dtype=bool), seed=2)
    out, width = bridge_soffit(pts)
    assert width == 0.0 and len(out) == len(pts)


def test_a_sparsely_seen_top_is_completed_and_a_dense_one_is_not():
    rng = np.random.default_rng(3)
    top = np.array([FALL, 0.0])
    w = np.concatenate([rng.uniform(-HALF, -1.0, 3000), np.arange(-1.0, 1.0, 0.09),
                        rng.uniform(1.0, HALF, 3000)])
    h = np.polyval(top, w) + rng.normal(0, 0.002, len(w))
    w2, h2, width = complete_top(w, h, top)
    new = w2[len(w):]
    assert 1.5 <= width <= 2.2                               # the sparse metre or two
    assert np.all((new > -1.1) & (new < 1.1))
    assert np.allclose(h2[len(w):], np.polyval(top, new))


def test_closing_keeps_filling_when_its_erosion_cuts_a_sliver_off():
    # a slice hull of random-s0 that ran into a gap up to the top near its right edge (a thin
    # sliver beside the notch), with a 10 cm wide 6 cm deep notch added in its top at w = -1.95
    ring = [(-4.1545, -0.2033), (-4.1544, -0.3131), (-4.1378, -0.3344), (-4.0602, -0.3381),
            (3.2555, -0.1016), (3.7172, 0.1204), (3.8016, 0.0873), (3.9523, -0.0844),
            (4.0328, -0.0571), (4.0458, 0.0426), (4.0058, 0.1075), (3.9528, 0.1265),
            (3.6435, 0.1187), (1.1248, 0.0376)]
    slope = (0.0376 + 0.1312) / (1.1248 + 4.0768)
    top = lambda x: 0.0376 + slope * (x - 1.1248)
    ring += [(-1.9, top(-1.9)), (-1.95, top(-1.95) - 0.06), (-2.0, top(-2.0)),
             (-4.0768, -0.1312), (-4.1219, -0.133)]
    poly = orient(Polygon(ring), 1.0)
    assert poly.is_valid
    eroded = poly.buffer(0.15, join_style="mitre", mitre_limit=2.0).buffer(
        -0.15, join_style="mitre", mitre_limit=2.0)
    assert eroded.geom_type == "MultiPolygon"                # the sliver comes off
    closed = close_section(Hull(polygon=poly, length=0.05, spacing=0.01, n_points=0, n_used=0))
    notch = 0.5 * 0.1 * 0.06
    assert closed.polygon.area - poly.area > 0.9 * notch     # the notch is filled all the same
    assert closed.polygon.covers(poly.buffer(-1e-6))         # and nothing of the section lost


def test_a_beam_slab_deck_with_hidden_soffit_strips_barely_moves_when_points_drop():
    """A slab over four girders: their top flanges hide 1.2 m strips of its soffit, the outer
    ones reaching the deck's edges.  Refitted without 1 % of its points, every slice's section
    moves by millimetres (hull notches at the hidden strips came and went by decimetres)."""
    deck = Deck(SLAB, radius=None, length=30.0, grade=0.02, heading=np.radians(20.0))
    flange = lambda w: np.any(np.abs(w[:, None] - np.array([-3.4, -1.15, 1.15, 3.4])) < 0.6, axis=1)
    keep = lambda s, w, h: ~((h < FALL * w - 0.5 * DEPTH) & flange(w))
    pts = deck.scan(120000, np.random.default_rng(41), sigma=0.002, keep=keep)
    drop = np.random.default_rng(42).random(len(pts)) >= 0.01
    a, _, prof_a = fit_slab_with_alignment(Cluster("slab", "deck", pts), slices=8)
    b, _, prof_b = fit_slab_with_alignment(Cluster("slab", "deck", pts[drop]), slices=8)
    moved = [Polygon(p).hausdorff_distance(Polygon(q)) for p, q in zip(prof_a, prof_b)]
    assert max(moved) < 0.02                                   # measured: a few mm
    areas = np.array([Polygon(p).area for p in prof_a])
    assert np.all(np.abs(areas / SLAB.area - 1.0) < 0.04)     # no notches up to the top


def test_pier_caps_decide_the_skew_when_the_two_ends_disagree():
    from bridgetwin_core.fit.slab import _end_skew
    rng = np.random.default_rng(5)
    w = rng.uniform(-4.5, 4.5, 60000)
    tan13 = np.tan(np.radians(13.0))
    # the far end skewed 13 degrees, the near one read square (as a misread far end does)
    s = rng.uniform(0.0, 1.0, len(w)) * (60.0 + w * tan13)
    plain, angles = _end_skew(s, w)
    assert plain == 0.0 and abs(angles[0]) < 1.0 and abs(angles[1] - 13.0) < 1.0
    tan, _ = _end_skew(s, w, np.array([12.2, 13.1]))        # two caps set out on the skew
    assert abs(np.degrees(np.arctan(tan)) - 13.0) < 1.0
    tan, _ = _end_skew(s, w, np.array([4.0, 12.0]))         # caps that disagree tell nothing
    assert tan == 0.0

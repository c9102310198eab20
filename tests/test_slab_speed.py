"""The deck's fast steps give what the plain ones gave (issue 12, speed), and the side-edge
refinement converges (issue 12, stable fits)."""

import numpy as np
import pytest

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.fit import slab as S
from bridgetwin_core.fit.slab import _depth_cells
from bridgetwin_core.fit.stable import stable_sample
from clouds import Deck
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

# a cantilevered deck section (offset, height above the profile), m
CANTILEVER = orient(Polygon([(-5.0, 0.0), (-5.0, -0.2), (-3.0, -0.3), (-2.2, -1.1), (2.2, -1.1),
                             (3.0, -0.3), (5.0, -0.2), (5.0, 0.0), (0.0, 0.12)]), 1.0)


def _kth_by_sort(i, w, n_bins, k, kth):
    """The reference: every point sorted by bin, then offset."""
    order = np.lexsort((w, i))
    bounds = np.searchsorted(i[order], np.arange(n_bins + 1))
    ws = w[order]
    return np.column_stack([ws[bounds[k] + kth], ws[bounds[k + 1] - 1 - kth]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kth_extremes_are_those_of_a_full_sort(seed):
    rng = np.random.default_rng(seed)
    n_bins = 37
    i = rng.integers(0, n_bins, 20000)
    i[i == 5] = 6                                     # an empty bin
    i[:3] = 7                                         # (bin 7 keeps its other points)
    w = np.concatenate([rng.normal(0, 3, 19000), rng.uniform(-9, 9, 1000)])
    w[i == 11] = 2.5                                  # a bin of one offset (ties)
    sparse = np.flatnonzero(i == 12)[5:]
    i[sparse] = 13                                    # a bin of five points
    count = np.bincount(i, minlength=n_bins)
    k = np.flatnonzero(count >= 1)
    kth = np.minimum(S.SIDE_EXTREME, count[k] - 1)
    got = S._kth_extremes(i, w, n_bins, k, kth)
    assert np.array_equal(w[got], _kth_by_sort(i, w, n_bins, k, kth))
    assert np.all(i[got] == k[:, None])                # each point is of its own bin


def _depth_cells_by_sort(points):
    ij = np.floor(points[:, :2] / S.SECTION_CELL).astype(np.int64)
    cells, inv = np.unique(ij, axis=0, return_inverse=True)
    inv = inv.ravel()
    hi = np.full(len(cells), -np.inf)
    lo = np.full(len(cells), np.inf)
    np.maximum.at(hi, inv, points[:, 2])
    np.minimum.at(lo, inv, points[:, 2])
    ok = (np.bincount(inv) >= 5) & (hi - lo > S.SECTION_MIN_DEPTH)
    return (cells[ok] + 0.5) * S.SECTION_CELL, (hi - lo)[ok]


@pytest.mark.parametrize("far", [False, True])
def test_depth_cells_are_per_cell_extremes(far):
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(0, 12, 30000), rng.uniform(-3, 3, 30000), rng.normal(0, 0.3, 30000)])
    if far:                                            # a sparse plan box (the sorted branch)
        p[:100, :2] += 5000.0
    got, want = _depth_cells(p), _depth_cells_by_sort(p)
    order_g, order_w = np.lexsort(got[0].T[::-1]), np.lexsort(want[0].T[::-1])
    assert np.allclose(got[0][order_g], want[0][order_w], atol=1e-9)
    assert np.array_equal(got[1][order_g], want[1][order_w])


def _refinement_moves(pts):
    """The centreline's move (m) at every side-edge refinement step of a deck's alignment fit."""
    moves, orig = [], S._centreline_move

    def record(a, b):
        moves.append(orig(a, b))
        return moves[-1]

    S._centreline_move = record
    try:
        sample = np.sort(stable_sample(pts, len(pts) // 10, salt=0))
        al = S._fit_alignment(pts, sample, "test")
    finally:
        S._centreline_move = orig
    return al, moves


@pytest.mark.parametrize("radius, heading", [(None, 0.4), (250.0, -1.1)])
def test_side_edge_refinement_converges_and_lands_on_the_centreline(radius, heading):
    deck = Deck(CANTILEVER, radius=radius, length=40.0, grade=0.02, heading=heading)
    pts = deck.scan(120000, np.random.default_rng(5), sigma=0.003)
    al, moves = _refinement_moves(pts)
    assert len(moves) <= S.SIDE_STEPS
    assert moves[-1] < S.SIDE_CONVERGED                 # stopped because it converged
    # the fitted centreline lies on the deck's own (the section is symmetric about offset 0)
    s, _ = al.station_offset(pts[:, :2])
    xy = al.point_xy(np.linspace(s.min() + 3.0, s.max() - 3.0, 9))
    truth = deck.plan(np.linspace(0.0, deck.length, 8001))[0]
    off = np.min(np.hypot(*(xy[:, None, :] - truth[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert np.max(off) < 0.01


def test_a_straight_deck_keeps_no_curvature_and_the_fade_is_continuous():
    deck = Deck(CANTILEVER, radius=None, length=30.0, grade=0.0, heading=0.2)
    pts = deck.scan(80000, np.random.default_rng(6), sigma=0.003)
    el = S.fit_slab(Cluster("slab", "deck", pts), slices=6)
    assert el.psets["Pset_SlabProperties"]["MinRadius"] > 5000
    # _side_parabola's curvature fades in between 2 and 4 standard errors: one edge point walking
    # outwards changes the curvature by small steps, never a jump
    rng = np.random.default_rng(7)
    u = np.tile(np.linspace(-20, 20, 60), 2)
    side = np.repeat([-0.5, 0.5], 60)
    v = 8.0 * side + rng.normal(0, 0.01, 120)
    a = [S._side_parabola(u, v + k * u * u, side, 20.0)[0] for k in np.linspace(0.0, 3e-5, 31)]
    assert a[0] == 0.0 and a[-1] > 2e-5                 # none, then all of it
    # a keep/drop switch at 3 standard errors (about 1.3e-5 here) jumped by that much at once
    assert np.max(np.abs(np.diff(a))) < 4e-6

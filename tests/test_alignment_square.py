"""The square cut of a skewed deck as the fitter checks it (fit.alignment.square_cut,
square_flaw, _untwist_square): the points at which the cut folds are dropped from every fitted
section, and nothing is dropped when that cannot make the cut clean."""

from __future__ import annotations

import numpy as np
import shapely

from bridgetwin_core.fit.alignment import (CLEARANCE, _backwards, _untwist_square, min_clearance,
                                           skewed_cut, square_cut, square_flaw)

TAN = float(np.tan(np.radians(60.0)))


def _outline(notch: float) -> np.ndarray:
    """A slab deck outline (counter-clockwise, a crowned top of 21 points) with a small notch in its
    soffit at x = ``notch``."""
    x = np.linspace(6.0, -6.0, 21)
    top = np.column_stack([x, 0.1 - 0.1 * (x / 6.0) ** 2])
    return np.vstack([[[-4.0, -0.8], [notch - 0.06, -0.8], [notch, -0.74], [notch + 0.06, -0.8],
                       [4.0, -0.8], [4.0, -0.3], [6.0, -0.2]], top, [[-6.0, -0.2], [-4.0, -0.3]]])


def _deck(notches) -> tuple[np.ndarray, np.ndarray]:
    stations = 10.0 + 2.5 * np.arange(len(notches))
    return stations, np.stack([_outline(n) for n in notches])


def test_a_clean_skewed_deck_keeps_every_point():
    stations, sec = _deck([0.0] * 8)
    cut = square_cut(stations, sec, TAN)
    assert cut is not None and square_flaw(cut[1]) is None
    assert np.array_equal(_untwist_square(stations, sec, TAN), sec)


def test_square_flaw_finds_near_points_and_crossings():
    ring = _outline(0.0)
    assert square_flaw(ring[None]) is None
    close = ring.copy()
    close[2] = close[1] + [0.0005, 0.0]                # two points 0.5 mm apart (rule GEM111)
    assert square_flaw(close[None]) in (1, 2)
    crossed = ring.copy()
    crossed[[1, 3]] = crossed[[3, 1]]                  # the notch's sides swapped: a crossing
    at = square_flaw(np.stack([ring, crossed]))
    assert at is not None and abs(at - 2) <= 1


def test_a_notch_moving_across_the_deck_folds_the_cut_and_is_dropped():
    # the soffit notch jumps 3 m across between fitted sections 2.5 m apart: at this skew its
    # points' polylines then run backwards (a square plane cuts them twice); dropping the notch's
    # points from every section (a 0.04 % area change) fixes it
    stations, sec = _deck([0.0, 0.0, 1.5, -1.5, 1.5, 0.0, 0.0, 0.0])
    assert _backwards(stations, sec, TAN) is not None
    out = _untwist_square(stations, sec, TAN)
    assert sec.shape[1] - 3 <= out.shape[1] < sec.shape[1]
    cut = square_cut(stations, out, TAN)
    assert cut is not None and square_flaw(cut[1]) is None
    whole = skewed_cut(stations, out, TAN)           # the cut the IFC writer makes
    assert whole is not None and square_flaw(whole[1]) is None
    for s in out:                                      # the fitted sections stay clean
        assert shapely.is_valid(shapely.Polygon(s)) and min_clearance(s) >= CLEARANCE


def test_nothing_is_dropped_when_the_cut_cannot_be_made_clean():
    # whole outlines sliding (every point moves 3 m sideways between sections): no point drop can
    # make the polylines run forwards, so the sections stay as they were (the deck is tessellated)
    stations, sec = _deck([0.0] * 6)
    sec = sec + np.array([[[3.0 * (k % 2), 0.0]] for k in range(len(sec))])
    assert _backwards(stations, sec, 2.5) is not None
    assert np.array_equal(_untwist_square(stations, sec, 2.5), sec)

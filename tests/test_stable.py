"""Order-free, drop-robust subsets and the robust grid-search minimum (fit/stable.py)."""

from __future__ import annotations

import numpy as np

from bridgetwin_core.fit.hull import fit_hull
from bridgetwin_core.fit.stable import plateau_argmin, stable_sample


def test_sample_ignores_order_and_loses_only_dropped_points():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-50, 50, (20000, 3))
    m = 2000
    a = stable_sample(pts, m, salt=3)
    perm = rng.permutation(len(pts))
    b = perm[stable_sample(pts[perm], m, salt=3)]
    assert np.array_equal(a, b)                           # same points, same order
    keep = np.flatnonzero(rng.random(len(pts)) >= 0.01)
    c = keep[stable_sample(pts[keep], m, salt=3)]
    # the subset after dropping 1 %: the old one less its dropped points, plus as many new ones
    assert len(np.intersect1d(a, c)) >= 0.97 * m
    assert len(np.intersect1d(a, stable_sample(pts, m, salt=4))) < 0.3 * m   # the salt matters


def test_plateau_argmin_is_the_middle_of_the_flat_minimum():
    cand = np.linspace(-1, 1, 21)
    k = np.arange(21) - 10
    vals = np.where(np.abs(k) <= 3, 0.0, 1.0)
    vals[k == 3] = -1e-9                                # a hair's lower value at one end
    assert abs(plateau_argmin(cand, vals, 1e-3)) < 1e-12
    assert abs(plateau_argmin(cand, (cand - 0.5) ** 2, 1e-6) - 0.5) < 1e-12


def test_hull_of_a_ring_with_a_gap_moves_continuously():
    """A ring scanned with a gap: the hull length grows to bridge it; tiny changes of the points
    (1e-9 m, permuted, 1 % dropped) must not move the outline by more than noise."""
    rng = np.random.default_rng(5)
    t = rng.uniform(0, 2 * np.pi, 6000)
    t = t[(t < 2.5) | (t > 3.1)]                          # a 0.6 rad (0.45 m) gap in a 1.5 m circle
    pts = np.column_stack([0.75 * np.cos(t), 0.75 * np.sin(t)]) + rng.normal(0, 0.002, (len(t), 2))
    base = fit_hull(pts).polygon
    d = rng.normal(size=pts.shape)
    variants = [pts + 1e-9 * d / np.linalg.norm(d, axis=1, keepdims=True),
                pts[rng.permutation(len(pts))], pts[rng.random(len(pts)) >= 0.01]]
    for v in variants:
        poly = fit_hull(v).polygon
        assert poly.hausdorff_distance(base) < 0.01
        assert abs(poly.area - base.area) < 0.005 * base.area

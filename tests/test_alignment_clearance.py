"""The pruned vertex-edge search the loft uses (geometry.segments.close_vertex_edges, and
fit.alignment's functions on it) finds exactly what the full O(M^2) distance matrix finds below a
radius, so the loft is unchanged."""

from __future__ import annotations

import numpy as np

from bridgetwin_core.fit.alignment import (CLEARANCE, _closest_vertex,
                                           _nearest_close_edges, _push_apart,
                                           _vertex_edge_distances, min_clearance)
from bridgetwin_core.geometry.segments import close_vertex_edges


def _rings():
    """Concave hull-like outlines: a deck section with a slit that nearly closes, noisy, plus
    exact repeats of one coordinate (ties) and a zero-length edge."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(12):
        t = np.linspace(0, 2 * np.pi, 120 + 10 * k, endpoint=False)
        r = 1.0 + 0.3 * np.sin(5 * t) + rng.normal(0, 0.002, len(t))
        ring = np.column_stack([4 * r * np.cos(t), r * np.sin(t)])
        # a slit: two runs of vertices pulled to within fractions of a millimetre of each other
        ring[10:15, 1] = ring[30:35, 1][::-1] + (k + 1) * 1e-4
        ring[10:15, 0] = ring[30:35, 0][::-1]
        if k % 3 == 0:
            ring[50] = ring[49]                       # a zero-length edge
        out.append(np.round(ring, 3 if k % 2 else 6))  # rounded: equal distances happen
    return out


def test_close_pairs_are_the_full_matrix_below_the_radius():
    for ring in _rings():
        full, near = _vertex_edge_distances(ring)
        for radius in (CLEARANCE, 0.01, 0.2):
            i, j, dist, q = close_vertex_edges(ring, radius)
            fi, fj = np.nonzero(full < radius)
            assert sorted(zip(i.tolist(), j.tolist())) == sorted(zip(fi.tolist(), fj.tolist()))
            assert np.array_equal(dist, full[i, j]) and np.array_equal(q, near[i, j])


def test_nearest_edge_closest_vertex_and_clearance_match_the_full_matrix():
    for ring in _rings():
        full, near = _vertex_edge_distances(ring)
        per_vertex = full.min(axis=1)
        for radius in (CLEARANCE, 0.05):
            i, j, dist, q = _nearest_close_edges(ring, radius)
            expect = np.flatnonzero(per_vertex < radius)
            assert np.array_equal(i, expect)
            assert np.array_equal(j, np.argmin(full[expect], axis=1))
            assert np.array_equal(dist, per_vertex[expect]) and np.array_equal(q, near[expect, j])
            at = _closest_vertex(ring, radius)
            assert at == (int(np.argmin(per_vertex)) if per_vertex.min() < radius else None)
        assert min_clearance(ring) == float(full.min())
        pushed = _push_apart(ring, CLEARANCE)
        assert pushed.shape == ring.shape


def test_min_clearance_of_a_ring_with_nothing_close():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.5]])
    assert min_clearance(square) == float(_vertex_edge_distances(square)[0].min()) == 0.5


def test_keeps_clearance_and_the_nearest_close_edges_agree_with_the_full_answers():
    """keeps_clearance is min_clearance >= clearance without the O(M^2) pass, and the linear
    per-vertex pick of _nearest_close_edges is the lexsort's (least distance, first edge of
    equals), on random rings with ties (rounded coordinates) and without."""
    from bridgetwin_core.fit.alignment import _nearest_close_edges, keeps_clearance
    from bridgetwin_core.geometry.segments import close_vertex_edges
    rng = np.random.default_rng(7)
    for t in range(200):
        p = rng.normal(size=(int(rng.integers(4, 200)), 2)) * rng.choice([0.001, 0.01, 0.1])
        if t % 3 == 0:
            p = np.round(p, 3)
        for c in (0.0005, 0.001, 0.002):
            assert keeps_clearance(p, c) == (min_clearance(p) >= c)
        i, j, d, q = close_vertex_edges(p, 0.002)
        o = np.lexsort((j, d, i))
        i, j, d, q = i[o], j[o], d[o], q[o]
        first = np.concatenate([[True], i[1:] != i[:-1]]) if len(i) else np.zeros(0, dtype=bool)
        for got, want in zip(_nearest_close_edges(p, 0.002), (i[first], j[first], d[first], q[first])):
            assert np.array_equal(got, want)

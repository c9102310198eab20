"""The geometry layer's primitives: principal axes (and their sign convention), shoelace areas,
array meshes."""

import numpy as np
import pytest

from bridgetwin_core.geometry import (mesh_volume, polygon_area, principal_axes, principal_axis,
                                      prism_mesh, triangulate_ring)


def _line_cloud(direction, rng, n=500, spread=0.05):
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    t = rng.uniform(-10, 10, n)
    return t[:, None] * d + rng.normal(0, spread, (n, len(d))) + 3.0


@pytest.mark.parametrize("direction", [(1, 2), (-1, 2), (1, -0.2), (0, -1), (-3, -1)])
def test_principal_axis_finds_the_direction_with_first_component_positive(direction):
    rng = np.random.default_rng(1)
    axis = principal_axis(_line_cloud(direction, rng))
    want = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    assert abs(abs(axis @ want) - 1.0) < 1e-3
    first = axis[np.abs(axis) > 1e-12][0]
    assert first > 0


def test_principal_axes_orders_spreads_and_orients_towards():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(4000, 3)) * [5.0, 2.0, 0.5]
    pa = principal_axes(p)
    assert pa.variances[0] > pa.variances[1] > pa.variances[2] > 0
    np.testing.assert_allclose(np.sqrt(pa.variances), [5.0, 2.0, 0.5], rtol=0.1)
    np.testing.assert_allclose(pa.axes @ pa.axes.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(pa.centre, p.mean(axis=0))
    back = principal_axis(p, towards=[-1.0, 0.0, 0.0])
    np.testing.assert_allclose(back, -pa.major)


def test_polygon_area_signed_and_batched():
    square = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], dtype=float)
    assert polygon_area(square) == pytest.approx(2.0)
    assert polygon_area(square[::-1]) == pytest.approx(-2.0)
    stack = np.stack([square, square[::-1] * 3.0])
    np.testing.assert_allclose(polygon_area(stack), [2.0, -18.0])


def test_prism_of_a_non_convex_ring_is_closed_with_its_volume():
    ring = np.array([[0, 0], [4, 0], [4, 3], [2, 1], [0, 3]], dtype=float)   # a notched outline
    base = np.column_stack([ring, np.zeros(len(ring))])
    sweep = np.array([0.5, 0.0, 2.0])                                       # oblique
    V, F = prism_mesh(base, sweep, triangulate_ring(ring))
    assert mesh_volume(V, F) == pytest.approx(polygon_area(ring) * 2.0, rel=1e-12)
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = {tuple(e) for e in edges}
    assert all((b, a) in key for a, b in key)                 # every edge has its twin: closed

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


# -- points against segments (geometry.segments): the compiled loops and the numpy ones ----------

from bridgetwin_core.geometry import segments  # noqa: E402
from bridgetwin_core.geometry.points import col_max, col_mean, col_min, col_ptp  # noqa: E402


def _wavy_ring(m, rng):
    """A star-shaped ring of m vertices with a pinch (two vertices close to other edges)."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    r = 2.0 + 0.5 * np.sin(5 * ang) + rng.normal(0, 0.01, m)
    ring = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    ring[m // 3] *= 0.2                                  # a spike towards the centre
    return ring


def _brute_nearest(pts, A, E):
    """Distance of each point to its nearest segment, one segment at a time (reference)."""
    best = np.full(len(pts), np.inf)
    for a, e in zip(A, E):
        t = np.clip(((pts - a) @ e) / (e @ e), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * e), axis=1))
    return best


def _brute_close(p, radius):
    m = len(p)
    out = []
    for i in range(m):
        for j in range(m):
            if j in (i, (i - 1) % m):
                continue
            a, e = p[j], p[(j + 1) % m] - p[j]
            t = np.clip((p[i] - a) @ e / (e @ e), 0.0, 1.0)
            d = np.linalg.norm(p[i] - (a + t * e))
            if d < radius:
                out.append((i, j, d))
    return out


@pytest.mark.parametrize("divide", [True, False])
def test_nearest_on_segments_is_exact_and_the_same_compiled_or_not(monkeypatch, divide):
    rng = np.random.default_rng(5)
    ring = _wavy_ring(40, rng)
    A, E = ring, np.roll(ring, -1, axis=0) - ring
    L2 = np.einsum("ij,ij->i", E, E)
    pts = rng.uniform(-3, 3, (5000, 2))
    scale = L2 if divide else 1.0 / L2
    d2, i, t = segments.nearest_on_segments(pts, A[:, 0], A[:, 1], E[:, 0], E[:, 1], scale,
                                            divide=divide)
    assert np.allclose(np.sqrt(d2), _brute_nearest(pts, A, E), atol=1e-12)
    foot = A[i] + t[:, None] * E[i]
    assert np.allclose(np.linalg.norm(pts - foot, axis=1) ** 2, d2, atol=1e-12)
    assert np.all((t >= 0) & (t <= 1))
    monkeypatch.setattr(segments, "ENABLED", False)
    d2n, i_n, tn = segments.nearest_on_segments(pts, A[:, 0], A[:, 1], E[:, 0], E[:, 1], scale,
                                                divide=divide)
    assert np.array_equal(i, i_n) and np.allclose(d2, d2n, rtol=0, atol=1e-15)
    assert np.allclose(t, tn, rtol=0, atol=1e-15)


def test_close_vertex_edges_finds_every_pair_compiled_or_not(monkeypatch):
    rng = np.random.default_rng(6)
    ring = _wavy_ring(90, rng)
    for radius in (0.05, 0.3, 1.0):
        want = _brute_close(ring, radius)
        i, j, d, q = segments.close_vertex_edges(ring, radius)
        assert [(a, b) for a, b, _ in want] == list(zip(i.tolist(), j.tolist()))
        assert np.allclose(d, [x for _, _, x in want], atol=1e-12)
        assert np.allclose(np.linalg.norm(ring[i] - q, axis=1), d, atol=1e-12)
        with monkeypatch.context() as mp:
            mp.setattr(segments, "ENABLED", False)
            i2, j2, d2, q2 = segments.close_vertex_edges(ring, radius)
        assert np.array_equal(i, i2) and np.array_equal(j, j2)
        assert np.allclose(d, d2, rtol=0, atol=1e-15) and np.allclose(q, q2, rtol=0, atol=1e-15)


def test_close_vertex_edges_more_pairs_than_the_first_guess_of_room(monkeypatch):
    """The compiled loop writes into room for 4 pairs per vertex and is called again with the
    count when more are close (here every pair of a small ring): the same pairs, in (i, j) order,
    and the same bits as the numpy loop."""
    rng = np.random.default_rng(8)
    ring = _wavy_ring(30, rng)
    i, j, d, q = segments.close_vertex_edges(ring, 50.0)
    assert len(i) == 30 * 28 > 4 * 30
    assert [(a, b) for a, b, _ in _brute_close(ring, 50.0)] == list(zip(i.tolist(), j.tolist()))
    monkeypatch.setattr(segments, "ENABLED", False)
    i2, j2, d2, q2 = segments.close_vertex_edges(ring, 50.0)
    assert np.array_equal(i, i2) and np.array_equal(j, j2)
    assert np.allclose(d, d2, rtol=0, atol=1e-15) and np.allclose(q, q2, rtol=0, atol=1e-15)


@pytest.mark.perf
def test_compiled_segment_loops_compile_quickly_in_a_fresh_install(tmp_path):
    """A fresh install (empty numba cache) compiles geometry/_jit.py's loops on the first twin:
    that took 11.5 s CPU when a loop grew its outputs by slice assignment; scalar loops into
    caller-allocated arrays take ~1.5 s.  Measured in a child process with an empty cache."""
    pytest.importorskip("numba")
    import os
    import subprocess
    import sys
    code = (
        "import time, numpy as np\n"
        "from bridgetwin_core.geometry import segments as s\n"
        "assert s.compiled()\n"
        "c = time.process_time()\n"
        "p = np.random.default_rng(0).random((50, 2))\n"
        "s.close_vertex_edges(p, 0.3)\n"
        "s.nearest_on_segments(p, *p.T, *p.T, np.ones(50), divide=True)\n"
        "print(time.process_time() - c)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), BRIDGETWIN_NO_JIT="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert float(out.stdout.split()[-1]) < 6.0


def test_column_reductions_equal_numpy_axis0():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(10001, 3)) * [100.0, 1.0, 1e-3] + [5e5, -2.0, 0.0]
    assert np.array_equal(col_min(a), a.min(axis=0))
    assert np.array_equal(col_max(a), a.max(axis=0))
    assert np.array_equal(col_ptp(a), np.ptp(a, axis=0))
    assert np.allclose(col_mean(a), a.mean(axis=0), rtol=1e-14, atol=0)

"""PointIndex (pykdtree in spatial order) and the compiled loops against their plain equivalents."""

import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bridgetwin_core.evaluation import PointIndex, compiled, quadric_distance
from bridgetwin_core.evaluation.neighbours import SORT_MIN, spatial_order


@pytest.fixture
def numpy_loops(monkeypatch):
    """Run with the numpy versions of the compiled loops (as in the Blender extension)."""
    monkeypatch.setattr(compiled, "ENABLED", False)


def surface_cloud(n, seed):
    """A wavy surface, a wall and a tilted face: all three height axes occur."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    z = 0.3 * np.sin(x) * np.cos(y) + 0.002 * rng.standard_normal(n)
    a = np.column_stack([x, y, z])
    return np.concatenate([a, a[:, [2, 0, 1]] + [5, 0, 0], a[:, [1, 2, 0]] + [0, 5, 0]])


def test_nearest_is_exact_and_maps_back_to_the_given_points():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0, 10, (40000, 3))
    q = rng.uniform(-1, 11, (SORT_MIN + 5000, 3))
    index = PointIndex(ref)
    d, i = index.nearest(q)
    d0, i0 = cKDTree(ref).query(q)
    np.testing.assert_array_equal(i, i0)
    np.testing.assert_allclose(d, d0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q - ref[i], axis=1), d, atol=1e-12)
    # indices into the spatially sorted copy name the same points
    _, j = index.nearest(q, sorted_indices=True)
    np.testing.assert_array_equal(index.order[j], i)
    np.testing.assert_array_equal(index.sorted[j], ref[i])
    # beyond max_distance: inf and -1
    dm, im = index.nearest(q, max_distance=0.3)
    far = d0 >= 0.3
    assert far.any() and (~far).any()
    assert np.all(np.isinf(dm[far])) and np.all(im[far] == -1)
    np.testing.assert_array_equal(im[~far], i0[~far])


def test_neighbourhoods_are_the_k_nearest_and_the_sphere_is_inclusive():
    ref = surface_cloud(3000, 1)
    index = PointIndex(ref)
    centres = np.arange(0, len(ref), 7)
    dist, nbr = index.neighbourhoods(centres, 12)
    d0, _ = cKDTree(index.sorted).query(index.sorted[centres], k=12)
    np.testing.assert_allclose(dist, d0, atol=1e-5)            # single precision
    got = np.linalg.norm(index.sorted[nbr.astype(np.int64)] - index.sorted[centres][:, None], axis=2)
    np.testing.assert_allclose(got, d0, atol=1e-5)
    # a sphere: every point within the radius, the one exactly on it too, nothing beyond
    grid = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), [0.0]), -1).reshape(-1, 3) * 0.25
    index = PointIndex(grid)
    c = int(np.flatnonzero(np.all(index.sorted == [0.5, 0.5, 0.0], axis=1))[0])
    dist, nbr = index.neighbourhoods([c], 25, radius=0.25)
    inside = np.isfinite(dist[0])
    assert inside.sum() == 5                                   # itself and its 4 edge neighbours
    assert np.all(nbr[0][~inside] == len(grid))
    assert np.all(np.diff(dist[0][inside]) >= 0)


def test_spatial_order_is_a_voxel_by_voxel_permutation_in_both_implementations(monkeypatch):
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 10, (20000, 3))
    p[:5] = p.max(axis=0)                                      # points on the upper bound
    order = spatial_order(p, cells=8)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(p)))
    key = np.minimum(np.floor((p - p.min(0)) / (np.ptp(p, axis=0).max() / 8)), 8) @ [81, 9, 1]
    assert np.all(np.diff(key[order]) >= 0)
    monkeypatch.setattr(compiled, "ENABLED", False)
    np.testing.assert_array_equal(spatial_order(p, cells=8), order)


def test_point_index_input_checks():
    with pytest.raises(ValueError, match="at least one point"):
        PointIndex(np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        PointIndex(np.zeros((4, 2)))
    d, i = PointIndex(np.zeros((1, 3))).nearest(np.zeros((0, 3)))
    assert d.shape == (0,) and i.shape == (0,)


@pytest.mark.parametrize("mode", [dict(k=12), dict(radius=0.3), dict(radius=0.3, max_neighbours=200)])
def test_compiled_quadric_equals_the_numpy_loops(mode, monkeypatch):
    ref = surface_cloud(20000, 3)
    rng = np.random.default_rng(4)
    q = ref[rng.choice(len(ref), 20000, replace=False)] + rng.normal(0, 0.01, (20000, 3))
    for single in (False, True):
        r = ref.astype(np.float32).astype(np.float64) if single else ref
        got = quadric_distance(q, r, **mode)
        monkeypatch.setattr(compiled, "ENABLED", False)
        want = quadric_distance(q, r, **mode)
        monkeypatch.setattr(compiled, "ENABLED", True)
        # the same model; the order of the sums moves where the early-stopped conjugate gradient
        # stops by a few nanometres, at most a few micrometres at rare points
        diff = np.abs(got - want)
        assert np.mean(diff < 1e-6) > 0.99
        assert diff.max() < 1e-5 and abs(got.mean() - want.mean()) < 1e-8


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
def test_without_numba_the_numpy_loops_run(tmp_path):
    code = ("import numpy as np\n"
            "from bridgetwin_core.evaluation import compiled, quadric_distance\n"
            "assert not compiled.available()\n"
            "g = np.stack(np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60), [0.0]), -1)\n"
            "ref = g.reshape(-1, 3)\n"
            "d = quadric_distance(ref[::7] + [0, 0, 0.004], ref, k=12, exact_fit=False)\n"
            "print(round(float(d.mean()), 6))\n")
    env = dict(os.environ, BRIDGETWIN_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert abs(float(out.stdout) - 0.004) < 2e-4


def test_quadric_reuses_a_nearest_neighbour_search():
    from bridgetwin_core.evaluation import nn_distance
    ref = surface_cloud(5000, 5)
    q = ref[::3] + 0.003
    index = PointIndex(ref)
    d, i = nn_distance(q, None, index=index, return_index=True)
    got, nn = quadric_distance(q, None, k=12, index=index, nearest=(d, i), return_nn=True)
    np.testing.assert_array_equal(got, quadric_distance(q, ref, k=12))
    np.testing.assert_array_equal(nn, d)
    with pytest.raises(ValueError, match="one distance and one index per query point"):
        quadric_distance(q, None, k=12, index=index, nearest=(d[1:], i[1:]))


@pytest.mark.parametrize("jit", [True, False])
def test_degenerate_neighbourhoods_give_finite_distances(jit, monkeypatch):
    monkeypatch.setattr(compiled, "ENABLED", jit and compiled.ENABLED)
    rng = np.random.default_rng(6)
    spots = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), [0.0, 1.0]), -1).reshape(-1, 3)
    dup = np.repeat(spots * 0.2, 20, axis=0)                 # 20 copies of each point, 0.2 m apart
    line = np.column_stack([np.linspace(0, 1, 500), np.zeros(500), np.zeros(500)]) + [3, 0, 0]
    plane = np.stack(np.meshgrid(np.linspace(0, 1, 30), np.linspace(0, 1, 30), [0.0]), -1)
    ref = np.concatenate([dup, line, plane.reshape(-1, 3) + [6, 0, 0]])
    q = ref + rng.normal(0, 0.01, ref.shape)
    for mode in (dict(k=12), dict(radius=0.05), dict(k=12, exact_fit=True)):
        d, nn = quadric_distance(q, ref, return_nn=True, **mode)
        assert np.all(np.isfinite(d)) and np.all(d <= nn + 1e-12)
        # a neighbourhood of copies of one point has no surface: the plain NN distance
        np.testing.assert_array_equal(d[:len(dup)], nn[:len(dup)])
        # the plane is measured along its normal
        on_plane = slice(len(dup) + len(line), None)
        inner = np.all((ref[on_plane] > [6.1, 0.1, -1]) & (ref[on_plane] < [6.9, 0.9, 1]), axis=1)
        err = np.abs(d[on_plane][inner] - np.abs(q[on_plane][inner, 2]))
        assert np.median(err) < 1e-3


def test_sphere_grid_of_a_sparse_cloud_in_a_big_box(monkeypatch):
    # two small patches 800 m apart: the grid takes larger cells (a bounded cell count) and the
    # spheres are still exact
    a = surface_cloud(1500, 9)
    ref = np.concatenate([a, a + [800.0, 300.0, 200.0]])
    q = ref[::5] + np.random.default_rng(9).normal(0, 0.01, ref[::5].shape)
    index = PointIndex(ref)
    grid = index.grid(0.3)
    assert np.prod(grid.dims) <= 8 * len(ref) + 4096 and grid.cell > 0.15
    np.testing.assert_array_equal(grid.points[grid.rank], index.sorted)     # every point once
    got = quadric_distance(q, ref, radius=0.3)
    monkeypatch.setattr(compiled, "ENABLED", False)
    want = quadric_distance(q, ref, radius=0.3)
    assert np.mean(np.abs(got - want) < 1e-6) > 0.99

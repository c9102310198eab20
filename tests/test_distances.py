"""Distances: nearest neighbour, CloudCompare's local quadric, exact point-to-mesh, sampling."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bridgetwin_core.evaluation import nn_distance, quadric_distance
from bridgetwin_core.geometry import MeshDistance, point_to_mesh_distance, sample_surface, triangle_areas
from bridgetwin_core.geometry.distance import _closest_on_triangles
from bridgetwin_core.evaluation.quadric import _smallest_eigenvector, _solve_spd6


def box_mesh(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, F


def brute_mesh_distance(points, V, F):
    T = V[F]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        d2 = _closest_on_triangles(np.repeat(p[None], len(F), 0), T[:, 0], T[:, 1], T[:, 2])
        out[i] = np.sqrt(d2.min())
    return out


def box_distance(p, lo, hi):
    """Exact distance from points to the surface of an axis-aligned box."""
    c, h = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(p - c) - h
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = -np.max(q, axis=1)
    return np.where(np.all(q <= 0, axis=1), inside, outside)


# -- nearest neighbour ------------------------------------------------------------------------

def test_nn_matches_direct_ckdtree():
    rng = np.random.default_rng(1)
    ref = rng.uniform(0, 10, (60000, 3))
    q = rng.uniform(0, 10, (70000, 3))             # > 50k: exercises the spatially sorted path
    d, i = nn_distance(q, ref, return_index=True)
    d0, i0 = cKDTree(ref).query(q)
    np.testing.assert_allclose(d, d0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(i, i0)


# -- quadric ----------------------------------------------------------------------------------

def reference_quadric(query, ref, k, cloudcompare_cg=False, radius=None):
    """A plain per-point reimplementation of CCCoreLib's HF model (eigh; the exact lstsq fit, or
    CloudCompare's conjugate gradient from the LS plane, stopped at 1e-8 of the largest squared
    centred coordinate), on the k nearest or on every point within ``radius``."""
    tree = cKDTree(ref)
    dnn, iq = tree.query(query)
    out = dnn.copy()
    for j, (p, qi) in enumerate(zip(query, iq)):
        nb = tree.query_ball_point(ref[qi], radius) if radius else tree.query(ref[qi], k=k)[1]
        if len(nb) < 6:
            continue
        pts = ref[nb]
        g = pts.mean(0)
        x = pts - g
        w, v = np.linalg.eigh(x.T @ x)
        n = v[:, 0] ** 2
        ax = (0 if n[0] > n[2] else 2) if n[0] > n[1] else (1 if n[1] > n[2] else 2)
        u_i, v_i = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[ax]
        u, vv, h = x[:, u_i], x[:, v_i], x[:, ax]
        A = np.column_stack([np.ones_like(u), u, vv, u * u, u * vv, vv * vv])
        if cloudcompare_cg:
            M, b = A.T @ A, A.T @ h
            nrm = v[:, 0]
            c = np.array([0.0, -nrm[u_i] / nrm[ax], -nrm[v_i] / nrm[ax], 0, 0, 0])
            if c[1] == 0 and c[2] == 0:
                c[0] = 1.0
            thr = 1e-8 * max((u ** 2).max(), (vv ** 2).max(), (h ** 2).max())
            grad = M @ c - b
            hd = grad.copy()
            for _ in range(1500):
                step = (hd @ grad) / (hd @ M @ hd)
                ff = grad @ grad
                c = c - step * hd
                grad = M @ c - b
                ee = grad @ grad
                hd = grad + hd * (ee / ff)
                if ee / 6 < thr:
                    break
        else:
            c = np.linalg.lstsq(A, h, rcond=None)[0]
        y = p - g
        z = c @ [1, y[u_i], y[v_i], y[u_i] ** 2, y[u_i] * y[v_i], y[v_i] ** 2]
        out[j] = min(dnn[j], abs(y[ax] - z))
    return out


def test_quadric_matches_plain_reimplementation():
    rng = np.random.default_rng(2)
    n = 20000
    x, y = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    ref = np.column_stack([x, y, 0.3 * np.sin(x) * np.cos(y) + 0.002 * rng.standard_normal(n)])
    # a tilted surface too, so that all three height axes are used
    ref = np.concatenate([ref, ref[:, [2, 0, 1]] + [5, 0, 0], ref[:, [1, 2, 0]] + [0, 5, 0]])
    q = ref[rng.choice(len(ref), 400, replace=False)] + rng.normal(0, 0.01, (400, 3))
    got = quadric_distance(q, ref, k=12, exact_fit=True)
    want = reference_quadric(q, ref, 12)
    np.testing.assert_allclose(got, want, atol=1e-7)
    # the default: CloudCompare's early-stopped conjugate gradient (rounding may change where it
    # stops at a rare point)
    got = quadric_distance(q, ref, k=12)
    want_cg = reference_quadric(q, ref, 12, cloudcompare_cg=True)
    close = np.abs(got - want_cg) < 1e-8
    assert close.mean() > 0.97
    np.testing.assert_allclose(got, want_cg, atol=2e-4)
    assert np.abs(got - want).max() > 1e-6                # and it is not the exact fit


def test_the_sphere_uses_every_neighbour():
    rng = np.random.default_rng(8)
    n = 60000                                   # a 0.3 m sphere holds ~450 points of this scan
    x, y = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    ref = np.column_stack([x, y, 0.3 * np.sin(x) * np.cos(y) + 0.002 * rng.standard_normal(n)])
    q = ref[rng.choice(n, 300, replace=False)] + rng.normal(0, 0.01, (300, 3))
    want = reference_quadric(q, ref, None, radius=0.3)
    np.testing.assert_allclose(quadric_distance(q, ref, radius=0.3, exact_fit=True), want,
                               atol=1e-7)
    # CloudCompare's early-stopped fit over the whole sphere is another model than over its 32
    # nearest points
    full = quadric_distance(q, ref, radius=0.3)
    capped = quadric_distance(q, ref, radius=0.3, max_neighbours=32)
    assert np.median(np.abs(full - capped)) > 1e-5
    assert np.median(np.abs(full - want)) < 1e-5


def test_quadric_plane_known_answer():
    rng = np.random.default_rng(3)
    g = np.linspace(0, 10, 201)
    X, Y = np.meshgrid(g, g)
    ref = np.column_stack([X.ravel(), Y.ravel(), np.ones(X.size)])
    q = np.column_stack([rng.uniform(1, 9, 500), rng.uniform(1, 9, 500), np.full(500, 1.0)])
    d = rng.uniform(0.001, 0.02, 500)
    q[:, 2] += d
    got = quadric_distance(q, ref, radius=0.3, exact_fit=True)
    np.testing.assert_allclose(got, d, atol=1e-9)
    assert np.all(nn_distance(q, ref) > got - 1e-12)
    # CloudCompare's conjugate gradient starts a level plane 1 m off and stops within ~0.1 mm
    # (CloudCompare 2.11.3 itself: 13 um with KNN 12 on this grid)
    np.testing.assert_allclose(quadric_distance(q, ref, radius=0.3), d, atol=2e-4)
    np.testing.assert_allclose(quadric_distance(q, ref, radius=0.3, max_neighbours=512), d,
                               atol=1e-6)


def test_quadric_tilted_plane_measures_along_the_height_axis():
    rng = np.random.default_rng(4)
    n = 40000
    u, v = rng.uniform(0, 10, n), rng.uniform(0, 10, n)
    normal = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    ref = np.column_stack([u, v, -0.3 * u])                 # plane z = -0.3 x
    q0 = np.column_stack([rng.uniform(2, 8, 300), rng.uniform(2, 8, 300), np.zeros(300)])
    q0[:, 2] = -0.3 * q0[:, 0]
    d = 0.01
    q = q0 + d * normal
    got, nn = quadric_distance(q, ref, k=16, return_nn=True)
    expected = np.minimum(nn, d / normal[2])               # vertical distance, or |PQ| if smaller
    np.testing.assert_allclose(got, expected, atol=1e-9)


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_quadric_curved_surfaces(shape):
    rng = np.random.default_rng(5)
    n, R, d = 200000, 2.0, 0.01
    if shape == "sphere":
        dirs = rng.standard_normal((n, 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        ref = R * dirs
        qd = rng.standard_normal((2000, 3))
        qd /= np.linalg.norm(qd, axis=1)[:, None]
        q = (R + d) * qd
    else:
        t = rng.uniform(0, 2 * np.pi, n)
        ref = np.column_stack([R * np.cos(t), R * np.sin(t), rng.uniform(0, 6, n)])
        tq = rng.uniform(0, 2 * np.pi, 2000)
        q = np.column_stack([(R + d) * np.cos(tq), (R + d) * np.sin(tq), rng.uniform(1, 5, 2000)])
    got, nn = quadric_distance(q, ref, radius=0.3, return_nn=True)
    # CloudCompare's model measures along the global axis closest to the normal: on a curved face
    # that is d / max|n_i| (it overestimates on tilted parts), never more than the NN distance
    normal = q / np.linalg.norm(q, axis=1)[:, None] if shape == "sphere" else \
        np.column_stack([np.cos(tq), np.sin(tq), np.zeros(len(tq))])
    expected = np.minimum(nn, d / np.abs(normal).max(axis=1))
    np.testing.assert_allclose(got, expected, rtol=0.05, atol=2e-4)
    assert np.mean(got) < np.mean(nn)
    assert np.all(got <= nn + 1e-12)


def test_vectorised_linear_algebra_matches_numpy():
    rng = np.random.default_rng(6)
    A = rng.standard_normal((500, 3, 3))
    C = A @ A.transpose(0, 2, 1)
    v = _smallest_eigenvector(C[:, 0, 0], C[:, 1, 1], C[:, 2, 2], C[:, 0, 1], C[:, 0, 2], C[:, 1, 2])
    ref = np.linalg.eigh(C)[1][:, :, 0]
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", v, ref)), 1.0, atol=1e-6)
    B = rng.standard_normal((300, 10, 6))
    M = B.transpose(0, 2, 1) @ B
    b = rng.standard_normal((300, 6))
    x = _solve_spd6([[M[:, i, j] for j in range(i + 1)] for i in range(6)], [b[:, i] for i in range(6)])
    np.testing.assert_allclose(x, np.linalg.solve(M, b[..., None])[..., 0], rtol=1e-6, atol=1e-8)


def test_quadric_input_checks():
    with pytest.raises(ValueError):
        quadric_distance(np.zeros((3, 2)), np.zeros((10, 3)))
    with pytest.raises(ValueError):
        quadric_distance(np.zeros((3, 3)), np.zeros((10, 3)), radius=None, k=None)


# -- point to mesh ----------------------------------------------------------------------------

def test_point_to_mesh_box_known_answer():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([30.0, 2.0, 1.0])    # 30 m slivers
    V, F = box_mesh(lo, hi)
    rng = np.random.default_rng(7)
    p = rng.uniform([-2, -2, -2], [32, 4, 3], (20000, 3))
    d, tri = point_to_mesh_distance(p, V, F, return_triangle=True)
    np.testing.assert_allclose(d, box_distance(p, lo, hi), atol=1e-9)
    T = V[F[tri]]
    np.testing.assert_allclose(np.sqrt(_closest_on_triangles(p, T[:, 0], T[:, 1], T[:, 2])), d, atol=1e-9)


def test_point_to_mesh_matches_brute_force_on_random_meshes():
    rng = np.random.default_rng(8)
    V = rng.uniform(0, 5, (60, 3))
    F = np.array([rng.choice(60, 3, replace=False) for _ in range(150)])
    F[0] = [0, 0, 1]                                      # a degenerate triangle too
    p = rng.uniform(-1, 6, (400, 3))
    np.testing.assert_allclose(point_to_mesh_distance(p, V, F), brute_mesh_distance(p, V, F),
                               atol=1e-9)


def test_crowded_cells_are_searched_in_bounded_batches(monkeypatch):
    """A fan of 4000 slivers meeting in one small region puts thousands of pieces in the cells
    near its centre; with the pair bound far below that, the search halves its batches and gives
    the same distances and triangles as brute force."""
    from bridgetwin_core.geometry import distance
    k = 4000
    a = np.linspace(0, 2 * np.pi, k + 1)
    rim = np.c_[10 * np.cos(a), 10 * np.sin(a), np.zeros(k + 1)]
    V = np.vstack([[0.0, 0.0, 0.0], rim])
    F = np.c_[np.zeros(k, dtype=int), 1 + np.arange(k), 2 + np.arange(k)]
    F[-1, 2] = 1
    rng = np.random.default_rng(10)
    p = np.c_[rng.normal(0, 0.05, (3000, 2)), rng.uniform(-0.2, 0.2, 3000)]
    monkeypatch.setattr(distance, "PAIR_BATCH", 5000)
    d, tri = point_to_mesh_distance(p, V, F, return_triangle=True)
    np.testing.assert_allclose(d, np.abs(p[:, 2]), atol=1e-9)          # the fan is the plane z = 0
    T = V[F[tri]]
    np.testing.assert_allclose(np.sqrt(_closest_on_triangles(p, T[:, 0], T[:, 1], T[:, 2])), d,
                               atol=1e-9)


def test_point_to_mesh_max_distance_clips_and_closest_points_lie_on_mesh():
    V, F = box_mesh([0, 0, 0], [1, 1, 1])
    rng = np.random.default_rng(9)
    p = rng.uniform(-3, 4, (5000, 3))
    md = MeshDistance(V, F)
    full = md.distance(p)
    np.testing.assert_allclose(md.distance(p, max_distance=0.5), np.minimum(full, 0.5), atol=1e-12)
    d, tri, foot = md.closest(p)
    np.testing.assert_allclose(np.linalg.norm(p - foot, axis=1), d, atol=1e-9)
    np.testing.assert_allclose(box_distance(foot, np.zeros(3), np.ones(3)), 0, atol=1e-9)


def test_point_to_mesh_input_errors():
    with pytest.raises(ValueError):
        point_to_mesh_distance(np.zeros((1, 3)), np.zeros((3, 3)), np.zeros((0, 3), int))
    with pytest.raises(ValueError):
        point_to_mesh_distance(np.zeros((1, 3)), np.zeros((3, 3)), [[0, 1, 5]])


# -- sampling ---------------------------------------------------------------------------------

def test_sampling_is_area_weighted_on_the_surface_and_seeded():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [8, 0, 0], [5, 2, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])                # areas 0.5 and 3
    n = 70000
    p, face = sample_surface(V, F, n, seed=3, return_faces=True)
    counts = np.bincount(face, minlength=2)
    expected = n * triangle_areas(V, F) / triangle_areas(V, F).sum()
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))
    np.testing.assert_allclose(point_to_mesh_distance(p, V, F), 0, atol=1e-12)
    # uniform inside the triangle: the centroid of the samples is the centroid of the triangle
    np.testing.assert_allclose(p[face == 1].mean(0), V[3:6].mean(0), atol=0.02)
    np.testing.assert_array_equal(sample_surface(V, F, 100, seed=3), sample_surface(V, F, 100, seed=3))
    assert not np.array_equal(sample_surface(V, F, 100, seed=3), sample_surface(V, F, 100, seed=4))


def sliver_mesh(rng, n_tri=300):
    """Random triangles with long slivers (30 m x 1 mm), fans and degenerate ones."""
    V = rng.uniform(0, 5, (3 * n_tri, 3))
    F = np.arange(3 * n_tri).reshape(-1, 3)
    k = n_tri // 3
    # slivers: a long edge and a third corner 1 mm off it
    a = rng.uniform(0, 5, (k, 3))
    d = rng.standard_normal((k, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    V[F[:k, 0]] = a
    V[F[:k, 1]] = a + 30 * d
    V[F[:k, 2]] = a + rng.uniform(0, 30, (k, 1)) * d + rng.normal(0, 1e-3, (k, 3))
    V[F[k, 1]] = V[F[k, 0]]                               # two coincident corners
    V[F[k + 1, 2]] = 0.5 * (V[F[k + 1, 0]] + V[F[k + 1, 1]])   # collinear corners
    V[F[k + 2]] = V[F[k + 2, 0]]                          # a point
    return V, F


@pytest.mark.parametrize("seed", [11, 12])
def test_point_to_mesh_exact_on_slivers_and_degenerate_triangles(seed):
    rng = np.random.default_rng(seed)
    V, F = sliver_mesh(rng)
    # near the surface (every grid level's first answer) and far from it (coarser levels)
    T = V[F[rng.integers(0, len(F), 600)]]
    w = rng.dirichlet([1, 1, 1], 600)
    near = np.einsum("ij,ijk->ik", w, T) + rng.normal(0, 0.01, (600, 3))
    far = rng.uniform(-40, 45, (300, 3))
    p = np.concatenate([near, far])
    md = MeshDistance(V, F)
    d, tri = md.distance(p, return_triangle=True)
    np.testing.assert_allclose(d, brute_mesh_distance(p, V, F), atol=1e-9)
    T = V[F[tri]]
    np.testing.assert_allclose(np.sqrt(_closest_on_triangles(p, T[:, 0], T[:, 1], T[:, 2])), d,
                               atol=1e-9)
    assert len(md._levels) >= 2                           # the far points used coarser levels


def test_point_to_mesh_far_point_fallbacks_are_exact(monkeypatch):
    import bridgetwin_core.geometry.distance as D
    rng = np.random.default_rng(13)
    V, F = sliver_mesh(rng, 120)
    p = np.concatenate([rng.uniform(-300, 300, (200, 3)), rng.uniform(0, 5, (100, 3))])
    want = brute_mesh_distance(p, V, F)
    got = MeshDistance(V, F).distance(p)                  # few far points: every triangle
    np.testing.assert_allclose(got, want, atol=1e-9)
    monkeypatch.setattr(D, "BRUTE_PAIRS", 0)              # many far points: bounding spheres
    md = MeshDistance(V, F)
    np.testing.assert_allclose(md.distance(p), want, atol=1e-9)
    assert md._sphere is not None
    clipped = md.distance(p, max_distance=2.0)
    np.testing.assert_allclose(clipped, np.minimum(want, 2.0), atol=1e-9)


def _long_box_scan():
    """200k points within ~5 mm of the faces of a 60 x 1 x 0.3 m box: (points, V, F, lo, hi)."""
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([60.0, 1.0, 0.3])
    V, F = box_mesh(lo, hi)
    rng = np.random.default_rng(14)
    u = rng.uniform(0, 1, (200000, 3)) * (hi - lo)
    face = rng.integers(0, 3, 200000)
    u[np.arange(200000), face] = np.where(rng.random(200000) < 0.5, lo[face], hi[face])
    return u + rng.normal(0, 0.005, u.shape), V, F, lo, hi


def test_point_to_mesh_large_cloud_on_a_long_box_is_exact():
    p, V, F, lo, hi = _long_box_scan()
    d = point_to_mesh_distance(p, V, F)
    np.testing.assert_allclose(d, box_distance(p, lo, hi), atol=1e-9)


@pytest.mark.perf
def test_point_to_mesh_large_cloud_on_a_long_box_is_fast():
    import time
    p, V, F, _, _ = _long_box_scan()
    t = time.perf_counter()
    point_to_mesh_distance(p, V, F)
    took = time.perf_counter() - t
    assert took < 20                                      # generous floor (about 0.5 s here)


def test_small_problems_take_the_every_pair_path_and_agree_with_the_grid():
    from bridgetwin_core.geometry import distance as D
    rng = np.random.default_rng(7)
    V = rng.normal(size=(40, 3))
    F = rng.integers(0, 40, (60, 3))
    F[0] = [3, 3, 4]                                   # a degenerate triangle
    P = rng.normal(size=(3000, 3)) * 3
    assert len(P) * len(F) <= D.BRUTE_FORCE_PAIRS
    d, tri = D.point_to_mesh_distance(P, V, F, return_triangle=True)
    ref, ref_tri = D.MeshDistance(V, F).distance(P, return_triangle=True)
    np.testing.assert_allclose(d, ref, atol=1e-12)
    a, b, c = V[F[tri, 0]], V[F[tri, 1]], V[F[tri, 2]]
    np.testing.assert_allclose(np.sqrt(D._closest_on_triangles(P, a, b, c)), d, atol=1e-12)
    np.testing.assert_allclose(D.point_to_mesh_distance(P, V, F, max_distance=0.5), np.minimum(d, 0.5))

"""The stray-point filter: mixed pixels and detached groups go, sparse regions and thin parts stay."""

import numpy as np

from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.fit import twin
from bridgetwin_core.fit.outliers import find_outliers, outlier_summary, remove_outliers
from bridgetwin_core.params import TwinParameters


def _box_surface(rng, lo, hi, spacing):
    """Points on the six faces of an axis-aligned box, about ``spacing`` apart, 2 mm noise."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi - lo
    out = []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        n = int(ext[a] * ext[b] / spacing ** 2)
        for side in (lo[axis], hi[axis]):
            p = np.empty((n, 3))
            p[:, a] = rng.uniform(lo[a], hi[a], n)
            p[:, b] = rng.uniform(lo[b], hi[b], n)
            p[:, axis] = side
            out.append(p)
    pts = np.concatenate(out)
    return pts + rng.normal(0, 0.002, pts.shape)


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    box = _box_surface(rng, (0, 0, 0), (4.0, 1.0, 1.0), 0.02)
    # a sparsely scanned region: the top face of a plate beside the box, 5x sparser (as the
    # sparse-slab preset: 4 % of the points kept)
    n_sparse = int(3.0 * 1.0 / 0.1 ** 2)
    sparse = np.column_stack([rng.uniform(4.0, 7.0, n_sparse), rng.uniform(0, 1.0, n_sparse),
                              np.full(n_sparse, 1.0) + rng.normal(0, 0.002, n_sparse)])
    # a thin fin (a 1 cm plate) standing on the box
    n_fin = 3000
    fin = np.column_stack([rng.uniform(1.0, 3.0, n_fin), rng.choice([0.495, 0.505], n_fin),
                           rng.uniform(1.0, 1.4, n_fin)])
    # mixed pixels: single points hanging 0.2-6 m off the faces, and a small far group
    n_mix = 40
    anchor = box[rng.choice(len(box), n_mix)]
    dirs = rng.normal(size=(n_mix, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    mixed = anchor + dirs * rng.uniform(0.2, 6.0, n_mix)[:, None]
    group = np.array([10.0, 5.0, 3.0]) + rng.normal(0, 0.05, (12, 3))
    pts = np.concatenate([box, sparse, fin, mixed, group])
    kind = np.concatenate([np.zeros(len(box)), np.ones(n_sparse), np.full(n_fin, 2),
                           np.full(n_mix, 3), np.full(len(group), 4)]).astype(int)
    # mixed pixels that happen to land right on the box surface are not strays
    inside = np.all((mixed > -0.05) & (mixed < np.array([4.05, 1.05, 1.05])), axis=1)
    # within a block (~0.7 m) of the sparse plate a stray point is as dense as the plate: not
    # decidable at that scale, so not counted either way
    near_sparse = (mixed[:, 0] > 3.3) & (np.abs(mixed[:, 2] - 1.0) < 0.7) & (mixed[:, 1] > -0.7) & (mixed[:, 1] < 1.7)
    sl = slice(len(box) + n_sparse + n_fin, len(box) + n_sparse + n_fin + n_mix)
    kind[sl][inside] = 0
    kind[sl][near_sparse & ~inside] = 5
    return pts, kind


def test_far_points_removed_sparse_and_thin_kept():
    pts, kind = _scene()
    res = find_outliers(pts)
    stray = (kind == 3) | (kind == 4)
    assert np.all(~res.keep[stray]), f"{np.sum(res.keep[stray])} stray points kept"
    assert res.keep[kind == 1].mean() > 0.9, "the sparse region was eaten"
    assert res.keep[kind == 2].mean() > 0.99, "the thin fin was eaten"
    assert res.keep[kind == 0].mean() > 0.999
    assert res.removed == np.sum(~res.keep) == res.isolated + res.detached
    kept, res2 = remove_outliers(pts)
    assert len(kept) == res2.keep.sum()
    assert "stray points removed" in outlier_summary("box", res)


def test_clean_and_tiny_clusters_untouched():
    rng = np.random.default_rng(1)
    box = _box_surface(rng, (0, 0, 0), (2.0, 1.0, 0.5), 0.03)
    assert find_outliers(box).removed <= 0.001 * len(box)
    few = rng.normal(size=(20, 3))
    assert find_outliers(few).keep.all()


def test_twin_records_removed_points():
    pts, kind = _scene()
    rng = np.random.default_rng(2)
    # a pier cap: a box 4 x 1 x 1 with the stray points (its top face hidden)
    cap = pts[((kind == 0) & (pts[:, 2] < 0.99)) | (kind == 3) | (kind == 4)]
    model = twin(ClusterSet([Cluster("piercap", "piercap_1", cap)], source="test"))
    el = model.elements[0]
    rec = el.psets["BridgeTwin_PointFilter"]
    assert rec["StrayPointsRemoved"] >= np.sum((kind == 3) | (kind == 4)) - 2
    assert any("stray points removed" in w and "piercap_1" in w for w in model.warnings)
    p = el.psets["Pset_PierCapProperties"]
    assert abs(p["Length"] - 4.0) < 0.03 and abs(p["Width"] - 1.0) < 0.03
    assert abs(p["TopElevation"] - 1.0) < 0.03 and abs(p["BottomElevation"]) < 0.01
    raw = twin(ClusterSet([Cluster("piercap", "piercap_1", cap)], source="test"),
               TwinParameters(remove_outliers=False))
    assert "BridgeTwin_PointFilter" not in raw.elements[0].psets
    del rng

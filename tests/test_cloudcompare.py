"""Our C2C against CloudCompare's (skipped when the Debian package cloudcompare is not installed)."""

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(shutil.which("CloudCompare") is None,
                                reason="CloudCompare is not installed (apt-get install -y cloudcompare)")


def _script():
    path = Path(__file__).resolve().parents[1] / "scripts" / "compare_cloudcompare.py"
    spec = importlib.util.spec_from_file_location("compare_cloudcompare", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def clouds():
    return _script().synthetic_pair(30000, seed=3)


@pytest.fixture(scope="module")
def bridge(tmp_path_factory):
    """Part of the mini preset's scan and its twin sampled as evaluate samples it."""
    real, model = _script().preset_pair("mini", tmp_path_factory.mktemp("cc"))
    keep = lambda p: p[p[:, 0] < np.percentile(real[:, 0], 40)]          # noqa: E731
    return keep(real), keep(model)


@pytest.mark.parametrize("mode", [{}, {"knn": 12}, {"sphere": 0.3}])
def test_matches_cloudcompare(clouds, mode):
    cc = _script()
    a, b = clouds
    r = cc.compare(a, b, octree_level=8, **mode)
    assert r["mean_diff"] < 1e-3, r                        # the means agree within 1 mm
    if not mode:
        assert r["max_abs_diff"] < 1e-6, r                 # plain C2C is the same nearest neighbour
    else:
        assert r["median_abs_diff"] < 1e-6, r


@pytest.mark.parametrize("direction", ["model->real", "real->model"])
def test_the_paper_sphere_on_a_bridge_matches_cloudcompare(bridge, direction):
    real, model = bridge
    a, b = (model, real) if direction == "model->real" else (real, model)
    r = _script().compare(a, b, sphere=0.3)
    # every neighbour in the 0.3 m sphere, as CloudCompare's HF SPHERE 0.3
    assert r["mean_diff"] < 5e-5, r
    assert r["share_within_0.1mm"] > 0.995, r

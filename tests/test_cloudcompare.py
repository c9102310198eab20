"""Our C2C against CloudCompare's on one small case (skipped when CloudCompare is not installed)."""

import importlib.util
import shutil
from pathlib import Path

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


@pytest.mark.parametrize("mode", [{}, {"knn": 12}, {"sphere": 0.1}])
def test_matches_cloudcompare(clouds, mode):
    cc = _script()
    a, b = clouds
    r = cc.compare(a, b, octree_level=8, **mode)
    assert r["mean_diff"] < 1e-3, r                        # the means agree within 1 mm
    if not mode:
        assert r["max_abs_diff"] < 1e-6, r                 # plain C2C is the same nearest neighbour
    else:
        # per point the quadric differs by a few tenths of a millimetre (see the report)
        assert r["median_abs_diff"] < 1e-3, r

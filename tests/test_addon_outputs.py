"""The add-on's IFC export checks its path as the command line does (issue 14): never over a scan."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_env  # noqa: E402  (must come before bpy)

bpy = pytest.importorskip("bpy")


@pytest.fixture(scope="module")
def addon():
    return blender_env.enable_source_addon()


def test_export_over_a_cluster_file_is_refused_before_the_fit(addon, mini, tmp_path):
    blender_env.reset_scene()
    bpy.ops.bridgetwin.import_clusters(directory=str(mini))
    scan = mini / "pier_1.ply"
    before = hashlib.sha1(scan.read_bytes()).hexdigest()
    for target, words in ((scan, "destroy"), (mini / "new.ply", "input folder"),
                          (tmp_path, "existing folder")):
        with pytest.raises(RuntimeError, match=words):
            bpy.ops.bridgetwin.export_ifc(filepath=str(target), check_existing=False)
    assert hashlib.sha1(scan.read_bytes()).hexdigest() == before
    assert not any(o.get("bt_role") == "element" for o in bpy.context.scene.objects)

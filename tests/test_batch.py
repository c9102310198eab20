"""scripts/twin_batch.py end to end on the "mini" synthetic bridge (bpy module, subprocesses)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clouds import thinned_copy

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "twin_batch.py"

pytest.importorskip("bpy")


def _env(tmp_path):
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "blender-user")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_bad_arguments_exit_2(tmp_path):
    res = subprocess.run([sys.executable, str(SCRIPT), "--", "-o"], capture_output=True, text=True,
                         env=_env(tmp_path), cwd=str(tmp_path), timeout=120)
    assert res.returncode == 2
    assert "usage" in res.stderr.lower()


CHECK_BLEND = r"""
import json, sys
import bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
objs = bpy.context.scene.objects
clusters = [o for o in objs if o.get("bt_role") == "cluster"]
print(json.dumps({
    "clusters": len(clusters),
    "elements": len({o["bt_element"] for o in objs if o.get("bt_role") == "element"}),
    "solids": len([o for o in objs if o.get("bt_role") == "element"]),
    "c2c": all("bt_c2c" in o.data.attributes for o in clusters),
    "origin": list(bpy.context.scene["bt_origin"]),
}))
"""


def test_batch_twins_mini_and_goes_on_after_a_failure(mini_synth, tmp_path):
    meta = mini_synth.meta
    # every 3rd point only: the same bridge, a third of the distance computations
    mini = thinned_copy(mini_synth.folder, tmp_path / "mini", every=3)
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, str(SCRIPT), str(empty), str(mini), "-o", str(out),
                          "--resolution", "480x270"], capture_output=True, text=True,
                         env=_env(tmp_path), cwd=str(tmp_path), timeout=900)
    log = res.stdout + res.stderr
    assert res.returncode == 1, log[-3000:]                     # one bridge failed
    assert "1 of 2 bridges twinned" in res.stdout
    lines = res.stdout.splitlines()
    row_empty = next(line for line in lines if line.startswith("empty "))
    row_mini = next(line for line in lines if line.startswith("mini "))
    assert "failed" in row_empty and " ok " in row_mini
    assert "folder is empty" in res.stdout and "Traceback" not in log
    assert (out / "summary.txt").read_text().strip().endswith("1 of 2 bridges twinned")

    b = out / "mini"
    for name in ("mini.blend", "mini.ifc", "mini_evaluation.json", "mini_evaluation.md", "mini_c2c.png",
                 "mini_twin.json", "mini_qa.png", "bridge.json"):
        assert (b / name).is_file() and (b / name).stat().st_size > 0, name
    # the per-bridge step of bridgetwin batch: its record and the fleet summary
    assert not (out / "empty").exists() and not [p for p in out.iterdir() if p.name.startswith(".")]
    record = json.loads((b / "bridge.json").read_text())
    assert record["status"] == "ok" and record["outputs"]["blend"] == "mini.blend"
    import csv
    with open(out / "summary.csv", newline="") as fh:
        rows = {r["name"]: r for r in csv.DictReader(fh)}
    assert rows["mini"]["status"] == "ok" and rows["empty"]["status"] == "failed"
    assert "folder is empty" in rows["empty"]["error"] and (out / "index.html").is_file()

    import ifcopenshell
    f = ifcopenshell.open(str(b / "mini.ifc"))
    n_ifc = len([e for e in f.by_type("IfcElement") if not e.Decomposes])    # slices are parts
    # one scene object per IFC element with geometry; an element whose loft failed keeps its slices
    # (one object each in the scene, one tessellated solid in the IFC)
    import ifcopenshell.util.element
    n_solids = 0
    for e in f.by_type("IfcElement"):
        if e.Representation:
            props = ifcopenshell.util.element.get_psets(e).get("BridgeTwin_Element", {})
            sliced = "loft_fallback_slices" in (props.get("Flags") or [])
            n_solids += props["SliceCount"] if sliced else 1
    assert n_ifc > 0

    evaluation = json.loads((b / "mini_evaluation.json").read_text())
    assert "c2c_nn" in json.dumps(evaluation)

    from PIL import Image
    img = np.asarray(Image.open(b / "mini_c2c.png").convert("RGB"), dtype=np.int32)
    assert img.shape == (270, 480, 3)
    background = img[0, 0]
    fg = img[np.abs(img - background).sum(axis=2) > 30]
    assert len(fg) > 0.02 * img.shape[0] * img.shape[1]         # the bridge is in the picture
    hues = {tuple(c // 64) for c in fg}
    assert len(hues) >= 3                                       # a colour ramp, not one colour

    res = subprocess.run([sys.executable, "-c", CHECK_BLEND, str(b / "mini.blend")],
                         capture_output=True, text=True, env=_env(tmp_path), cwd=str(tmp_path),
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["clusters"] == len(meta["components"]) - len(
        [c for c in meta["components"] if c.get("label") not in ("slab", "piercap", "pier", "girder")])
    assert info["elements"] == n_ifc and info["solids"] == n_solids and info["c2c"]

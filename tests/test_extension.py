"""The extension build (scripts/build_extension.py) and the built zip installing in Blender.

The full build downloads the dependency wheels of both Pythons from PyPI into build/wheels/ (a
cache: later runs need no network); without network the test is skipped with the reason.
Installing runs in a subprocess so that it gets a clean Blender of its own: the bpy of the Python
running the suite (bpy 5.0.1 under 3.11, bpy 5.2 under 3.13), so `make test` installs the same
zip in both.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _load_build_script():
    spec = importlib.util.spec_from_file_location("build_extension", REPO / "scripts" / "build_extension.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


build_extension = _load_build_script()


def test_manifest_has_the_required_fields():
    m = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert m["schema_version"] == "1.0.0"
    assert m["id"] == "bridgetwin" and m["type"] == "add-on"
    assert m["blender_version_min"] == "4.2.0"
    assert "blender_version_max" not in m         # 4.2 LTS to 5.3 (and the Pythons of the wheels)
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(m["platforms"]) == {"linux-x64", "windows-x64", "macos-arm64", "macos-x64"}
    assert m["permissions"]["files"]
    assert len(m["tagline"]) <= 64 and not m["tagline"].endswith(".")


def test_runtime_requirements_are_the_installed_versions_without_numpy():
    from importlib.metadata import version
    reqs = build_extension.runtime_requirements()
    for name in ("scipy", "shapely", "ifcopenshell", "laspy", "lazrs", "pye57"):
        assert reqs[name] == version(name)
    assert "numpy" not in reqs and "bpy" not in reqs and "matplotlib" not in reqs
    assert "lark" in reqs                         # a dependency of ifcopenshell, found transitively
    assert build_extension.PYTHON_VERSIONS == ("3.11", "3.13")
    for py in build_extension.PYTHON_VERSIONS:    # the same pins under both (numpy aside)
        assert build_extension.runtime_requirements(python_version=py) == reqs


def test_core_wheel_is_importable_with_its_data(tmp_path):
    wheel = build_extension.build_core_wheel(tmp_path)
    assert wheel.name == "bridgetwin-0.1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        record = zf.read("bridgetwin-0.1.0.dist-info/RECORD").decode()
    assert "bridgetwin_core/__init__.py" in names
    assert "bridgetwin_core/data/girder_catalogue.json" in names
    assert all(n in record for n in names)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import bridgetwin_core, json; "
            "from bridgetwin_core.catalogue import load_catalogue; "
            "print(json.dumps([bridgetwin_core.__file__, len(load_catalogue())]))")
    site = tmp_path / "site"                      # installed the way Blender does: unpacked
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(site)
    res = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True,
                         cwd=str(tmp_path))
    assert res.returncode == 0, res.stderr
    where, n = json.loads(res.stdout)
    assert where.startswith(str(site)) and n > 0


def test_staged_manifest_lists_the_wheels_and_validates(tmp_path):
    fake = tmp_path / "w" / "tinydep-1.0-py3-none-any.whl"
    fake.parent.mkdir()
    with zipfile.ZipFile(fake, "w") as zf:
        zf.writestr("tinydep.py", "")
    staged = build_extension.stage(["linux-x64"], [fake, fake], tmp_path / "stage")
    m = tomllib.loads((staged / "blender_manifest.toml").read_text())
    assert m["wheels"] == ["./wheels/tinydep-1.0-py3-none-any.whl"]
    assert m["platforms"] == ["linux-x64"]
    assert (staged / "__init__.py").is_file() and (staged / "wheels" / fake.name).is_file()
    assert not list(staged.rglob("__pycache__"))
    res = subprocess.run([sys.executable, str(build_extension.blender_ext_cli()), "validate",
                          str(staged)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


INSTALL_CHECK = r"""
import json, os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = sys.argv[2]
import bpy
print("bpy", bpy.app.version_string, sys.version_info[:2], file=sys.stderr)
bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                         enable_on_install=True)
import bridgetwin_core
from bridgetwin_core.catalogue import load_catalogue
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.bridgetwin.import_clusters(directory=sys.argv[3])
print(json.dumps({
    "bpy": list(bpy.app.version[:2]),
    "python": list(sys.version_info[:2]),
    "addons": [a for a in bpy.context.preferences.addons.keys() if "bridgetwin" in a],
    "core": bridgetwin_core.__file__,
    "ext_dir": bpy.utils.user_resource('EXTENSIONS'),
    "catalogue": len(load_catalogue()),
    "clusters": sorted(o["bt_name"] for o in bpy.context.scene.objects if o.get("bt_role") == "cluster"),
}))
"""


def test_built_extension_installs_and_enables(tmp_path):
    try:
        zips = build_extension.build(["linux-x64"], dist=tmp_path / "dist",
                                     log=lambda *a: None)
    except build_extension.BuildError as exc:
        if "cannot download" in str(exc):
            pytest.skip(f"no network for the dependency wheels: {exc}")
        raise
    assert [z.name for z in zips] == ["bridgetwin-0.1.0-linux_x64.zip"]
    with zipfile.ZipFile(zips[0]) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
    assert manifest["platforms"] == ["linux-x64"]
    for w in manifest["wheels"]:
        assert w[2:] in names, w
    wheel_names = " ".join(manifest["wheels"])
    for dep in ("bridgetwin-0.1.0-py3-none-any", "laspy-", "lark-"):
        assert dep in wheel_names
    # one zip for Blender 4.2 LTS to 5.3: the compiled wheels for Python 3.11 and 3.13 ...
    for dep in ("scipy-", "shapely-", "ifcopenshell-", "pykdtree-", "lazrs-", "pye57-"):
        tags = sorted(w.split("-")[-3] for w in manifest["wheels"] if f"/{dep}" in w)
        assert tags == (["py311", "py313"] if dep == "ifcopenshell-" else ["cp311", "cp313"]), dep
    # ... and every pure-Python wheel once
    pure = [w for w in manifest["wheels"] if w.endswith("-none-any.whl")]
    projects = [w.split("/")[-1].split("-")[0] for w in pure]
    assert len(projects) == len(set(projects)) and len(pure) >= 8
    # Blender bundles numpy; numba (60 MB) is left out on purpose: the core has numpy loops
    assert "numpy-" not in wheel_names and "numba-" not in wheel_names

    from bridgetwin_core.formats.ply import write_ply
    import numpy as np
    clusters = tmp_path / "clusters"
    clusters.mkdir()
    rng = np.random.default_rng(0)
    write_ply(clusters / "pier_1.ply", rng.uniform(0, 1, (200, 3)))
    write_ply(clusters / "slab_1.ply", rng.uniform(0, 1, (200, 3)) + [0, 0, 2])
    res = subprocess.run([sys.executable, "-c", INSTALL_CHECK, str(zips[0]), str(tmp_path / "user"),
                          str(clusters)], capture_output=True, text=True, cwd=str(tmp_path),
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(res.stdout.strip().splitlines()[-1])
    # the bpy of this Python: 5.0 under 3.11 (Blender 4.2-5.0), 5.2+ under 3.13 (Blender 5.1-5.3)
    assert info["python"] == list(sys.version_info[:2])
    if sys.version_info[:2] == (3, 11):
        assert [4, 2] <= info["bpy"] <= [5, 0]
    else:
        assert info["bpy"] >= [5, 1]
    assert info["addons"] == ["bl_ext.user_default.bridgetwin"]
    # the core comes from the extension's own wheel, not from this checkout
    assert info["core"].startswith(info["ext_dir"]) 
    assert not info["core"].startswith(str(REPO / "bridgetwin_core"))
    assert info["catalogue"] > 0
    assert info["clusters"] == ["pier_1", "slab_1"]

"""The bpy set-up shared by the add-on tests (import this module before ``bpy``).

* ``BLENDER_USER_RESOURCES`` points at a temporary folder before ``bpy`` is imported, so no test
  reads or writes a user's Blender configuration;
* :func:`enable_source_addon` enables the add-on straight from the source tree: a temporary
  extensions repository holding a link ``bridgetwin -> <repo>/addon`` (the module becomes
  ``bl_ext.bt_source.bridgetwin``).

bpy can be imported once per process; tests that need a second, clean Blender (installing the
built extension, the batch script) run it in a subprocess.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
REPO_MODULE = "bt_source"
ADDON_MODULE = f"bl_ext.{REPO_MODULE}.bridgetwin"

_TMP = Path(tempfile.mkdtemp(prefix="bridgetwin-blender-"))
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)

if "bpy" in sys.modules:
    if not os.environ.get("BLENDER_USER_RESOURCES"):
        raise RuntimeError("bpy was imported before tests/blender_env.py: the tests would use the "
                           "user's Blender configuration")
else:
    os.environ["BLENDER_USER_RESOURCES"] = str(_TMP / "user")


def bpy_available() -> bool:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return False
    return True


def enable_source_addon():
    """Enable the add-on from ``<repo>/addon`` (idempotent); returns its module."""
    import addon_utils
    import bpy

    addons = bpy.context.preferences.addons
    if ADDON_MODULE in addons:
        return sys.modules[ADDON_MODULE]
    src = _TMP / "extensions"
    src.mkdir(exist_ok=True)
    link = src / "bridgetwin"
    if not link.exists():
        link.symlink_to(REPO / "addon", target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    if not any(r.module == REPO_MODULE for r in repos):
        repos.new(name=REPO_MODULE, module=REPO_MODULE, custom_directory=str(src), source='USER')
    errors: list[BaseException] = []
    mod = addon_utils.enable(ADDON_MODULE, default_set=True, handle_error=errors.append)
    if mod is None or errors:
        raise RuntimeError(f"cannot enable {ADDON_MODULE}: {errors}")
    return mod


def reset_scene() -> None:
    """An empty scene with the add-on still enabled."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)


def temp_dir() -> Path:
    return _TMP

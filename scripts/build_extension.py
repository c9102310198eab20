#!/usr/bin/env python3
"""Build the BridgeTwin Blender extension zip(s) in dist/.

    python scripts/build_extension.py                      # every platform in the manifest
    python scripts/build_extension.py --platform linux-x64 # only one (what the tests build)

Steps:

1. stage ``addon/`` as the extension's package root and copy ``blender_manifest.toml`` in;
2. build the core (``bridgetwin_core``) as its own pure-Python wheel, so that ``import
   bridgetwin_core`` works the same way in the installed extension, in ``blender -b`` scripts and in
   pytest;
3. download (``pip download --only-binary=:all: --python-version X.Y --platform ... --no-deps``)
   the wheels of the run-time dependencies Blender does not bundle, for every Python in
   :data:`PYTHON_VERSIONS` (3.11: Blender 4.2 LTS to 5.0; 3.13: Blender 5.1 to 5.3), at the
   versions installed in this environment (which are the pinned ones), into a cache folder
   (``build/wheels/<platform>/cp<XY>/``, pure-Python wheels once in ``build/wheels/any/``: a
   second build needs no network);
4. write the wheel list and the platforms into the staged manifest and run Blender's extension
   CLI (``blender_ext.py build --split-platforms`` then ``validate`` on every zip).

One zip per platform carries the wheels of both Pythons (a pure-Python wheel only once); Blender
reads the Python versions from the wheel tags and unpacks only the wheels of its own Python.

numpy is not shipped: Blender bundles it.  matplotlib is not shipped either: the add-on and the
batch script do not need it (the evaluation report falls back to text without its histogram).
Nor is numba (with llvmlite, 60 MB per platform): the add-on does not compute quadric C2C, and
the core falls back to its numpy loops without it.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import importlib.metadata as md
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: The Pythons of the supported Blenders: 3.11 (Blender 4.2 LTS to 5.0), 3.13 (5.1 to 5.3).
PYTHON_VERSIONS = ("3.11", "3.13")

#: Run-time dependencies of the core that the add-on needs inside Blender (their own
#: dependencies are added from the installed metadata).
RUNTIME_ROOTS = ("scipy", "shapely", "ifcopenshell", "laspy", "lazrs", "pye57", "pykdtree")
#: Bundled with Blender: never shipped.
BUNDLED = {"numpy", "requests", "certifi", "idna", "urllib3", "charset-normalizer", "zstandard"}

#: Blender platform -> pip --platform tags (pip does not expand them: list every acceptable one).
#: ifcopenshell ships manylinux_2_31 wheels, lazrs manylinux_2_17 ones.
PLATFORM_TAGS = {
    "linux-x64": [f"manylinux_2_{v}_x86_64" for v in range(31, 16, -1)] + ["manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in range(15, 10, -1)]
    + [f"macosx_{v}_0_universal2" for v in range(15, 10, -1)] + ["macosx_10_9_universal2"],
    "macos-x64": [f"macosx_{v}_0_x86_64" for v in range(15, 10, -1)]
    + [f"macosx_10_{v}_x86_64" for v in range(15, 8, -1)]
    + [f"macosx_{v}_0_universal2" for v in range(15, 10, -1)] + ["macosx_10_9_universal2"],
}


class BuildError(Exception):
    """A build step failed; the message says which and why."""


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _marker_holds(marker: str, python_version: str) -> bool:
    """Whether a requirement's environment marker holds under ``python_version`` (extras off)."""
    try:
        from packaging.markers import Marker
    except ImportError:  # pragma: no cover - pip always vendors it
        from pip._vendor.packaging.markers import Marker
    env = {"python_version": python_version, "python_full_version": f"{python_version}.0",
           "extra": ""}
    return Marker(marker).evaluate(env)


def runtime_requirements(roots=RUNTIME_ROOTS, python_version: str = PYTHON_VERSIONS[0]) -> dict[str, str]:
    """{distribution name: installed version} for ``roots`` and the dependencies they have under
    ``python_version``, minus what Blender bundles (numpy)."""
    found: dict[str, str] = {}
    todo = list(roots)
    while todo:
        name = _norm(todo.pop())
        if name in found or name in BUNDLED:
            continue
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError as exc:
            raise BuildError(f"dependency {name!r} is not installed in this environment "
                             f"(run `make install` first)") from exc
        found[name] = dist.version
        for req in dist.requires or []:
            if ";" in req and not _marker_holds(req.split(";", 1)[1], python_version):
                continue                      # optional extras, other Pythons
            todo.append(re.split(r"[\s;<>=!~\[(]", req.strip(), maxsplit=1)[0])
    return dict(sorted(found.items()))


def _wheel_matches(path: Path, name: str, version: str) -> bool:
    parts = path.name[:-4].split("-")
    return len(parts) >= 5 and _norm(parts[0]) == name and parts[1] == version


def is_pure(wheel: Path) -> bool:
    """A wheel for every Python and platform (``py3-none-any``)."""
    parts = wheel.name[:-4].split("-")
    return parts[-2:] == ["none", "any"]


def _cached(folders: list[Path], name: str, version: str) -> list[Path]:
    return [p for f in folders for p in sorted(f.glob("*.whl")) if _wheel_matches(p, name, version)]


def download_wheels(platform: str, python_version: str, reqs: dict[str, str], cache: Path, *,
                    log=print) -> list[Path]:
    """The wheels of ``reqs`` for one Blender platform and Python, from ``cache`` or PyPI.

    The cache is keyed by platform and Python (``<cache>/<platform>/cp<XY>/``); a pure-Python wheel
    moves to ``<cache>/any/`` so that every platform and Python share one copy."""
    folder = cache / platform / f"cp{python_version.replace('.', '')}"
    shared = cache / "any"
    for f in (folder, shared):
        f.mkdir(parents=True, exist_ok=True)
    wheels: list[Path] = []
    for name, version in reqs.items():
        have = _cached([shared, folder], name, version)
        if not have:
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                   "--only-binary=:all:", "--no-deps", "--python-version", python_version,
                   "--implementation", "cp", "--dest", str(folder)]
            for tag in PLATFORM_TAGS[platform]:
                cmd += ["--platform", tag]
            cmd.append(f"{name}=={version}")
            log(f"  downloading {name}=={version} for {platform}, Python {python_version}")
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                tail = (res.stderr or res.stdout).strip().splitlines()[-3:]
                raise BuildError(f"cannot download {name}=={version} for {platform}, Python "
                                 f"{python_version}: " + " / ".join(tail))
            for p in _cached([folder], name, version):
                if is_pure(p):
                    p.replace(shared / p.name)
            have = _cached([shared, folder], name, version)
            if not have:
                raise BuildError(f"pip downloaded no wheel of {name}=={version} for {platform}, "
                                 f"Python {python_version}")
        wheels.append(have[-1])
    return wheels


def build_core_wheel(outdir: Path) -> Path:
    """Write the core as a pure-Python wheel (bridgetwin_core + its data files), offline."""
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    name, version = meta["name"], meta["version"]
    dist = f"{name}-{version}"
    info = f"{name}-{version}.dist-info"
    files: list[tuple[str, bytes]] = []
    pkg = REPO / "bridgetwin_core"
    for path in sorted(pkg.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix in (".py", ".json"):
            files.append((path.relative_to(REPO).as_posix(), path.read_bytes()))
    metadata = [f"Metadata-Version: 2.1", f"Name: {name}", f"Version: {version}",
                f"Summary: {meta.get('description', '')}",
                f"Requires-Python: {meta.get('requires-python', '')}"]
    metadata += [f"Requires-Dist: {d.split('#')[0].strip()}" for d in meta.get("dependencies", [])]
    files.append((f"{info}/METADATA", ("\n".join(metadata) + "\n").encode()))
    files.append((f"{info}/WHEEL", b"Wheel-Version: 1.0\nGenerator: bridgetwin build_extension\n"
                  b"Root-Is-Purelib: true\nTag: py3-none-any\n"))
    files.append((f"{info}/top_level.txt", b"bridgetwin_core\n"))
    record = []
    for arc, data in files:
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{arc},sha256={digest},{len(data)}")
    record.append(f"{info}/RECORD,,")
    files.append((f"{info}/RECORD", ("\n".join(record) + "\n").encode()))
    outdir.mkdir(parents=True, exist_ok=True)
    wheel = outdir / f"{dist}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_DEFLATED) as zf:
        for arc, data in files:
            zi = zipfile.ZipInfo(arc, date_time=(2024, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = 0o644 << 16
            zf.writestr(zi, data)
    return wheel


def blender_ext_cli() -> Path:
    """Blender's extension CLI shipped inside the bpy module."""
    try:
        import importlib.util
        spec = importlib.util.find_spec("bpy")
    except Exception:  # noqa: BLE001 - importing bpy is not needed, only its location
        spec = None
    roots = []
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p) for p in spec.submodule_search_locations]
    for root in roots:
        for cli in sorted(root.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py")):
            return cli
    raise BuildError("Blender's extension CLI (bpy/<version>/scripts/addons_core/bl_pkg/cli/"
                     "blender_ext.py) was not found: install the bpy module (`make install`)")


def _toml_list(values) -> str:
    return "[" + ", ".join(f'"{v}"' for v in values) + "]"


def stage(platforms: list[str], wheels: list[Path], staging: Path) -> Path:
    """Copy addon/ + manifest + wheels into ``staging`` and fill in the manifest's lists."""
    if staging.exists():
        shutil.rmtree(staging)
    shutil.copytree(REPO / "addon", staging,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".*"))
    (staging / "wheels").mkdir()
    names = []
    for w in wheels:
        if w.name not in names:
            shutil.copy2(w, staging / "wheels" / w.name)
            names.append(w.name)
    text = (REPO / "blender_manifest.toml").read_text()
    text, n1 = re.subn(r"(?m)^wheels\s*=.*$",
                       "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]", text)
    text, n2 = re.subn(r"(?m)^platforms\s*=.*$", f"platforms = {_toml_list(platforms)}", text)
    if n1 != 1 or n2 != 1:
        raise BuildError("blender_manifest.toml needs one `wheels = ...` and one `platforms = ...` line")
    (staging / "blender_manifest.toml").write_text(text)
    return staging


def _run_cli(args: list[str], *, log=print) -> str:
    res = subprocess.run([sys.executable, str(blender_ext_cli()), *args],
                         capture_output=True, text=True)
    out = (res.stdout + res.stderr).strip()
    if res.returncode != 0 or "error:" in out.lower() and "FATAL" in out:
        raise BuildError(f"blender_ext {args[0]} failed:\n{out}")
    return out


def build(platforms: list[str] | None = None, *, dist: Path | None = None,
          cache: Path | None = None, python_versions=PYTHON_VERSIONS, log=print) -> list[Path]:
    """Build the extension zip(s); returns their paths (one per platform, each with the wheels of
    every Python in ``python_versions``)."""
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    platforms = list(platforms or manifest["platforms"])
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        raise BuildError(f"unknown platform(s) {unknown}: choose from {sorted(PLATFORM_TAGS)}")
    dist = Path(dist or REPO / "dist")
    cache = Path(cache or REPO / "build" / "wheels")
    staging = REPO / "build" / "extension" / manifest["id"]

    wheels = [build_core_wheel(REPO / "build" / "core-wheel")]
    for py in python_versions:
        reqs = runtime_requirements(python_version=py)
        log(f"run-time dependencies (Python {py}): "
            + ", ".join(f"{k}=={v}" for k, v in reqs.items()))
        for platform in platforms:
            wheels += download_wheels(platform, py, reqs, cache, log=log)
    stage(platforms, wheels, staging)
    _run_cli(["validate", str(staging)], log=log)

    dist.mkdir(parents=True, exist_ok=True)
    stem = f"{manifest['id']}-{manifest['version']}"
    for old in dist.glob(f"{stem}*.zip"):
        old.unlink()
    args = ["build", "--source-dir", str(staging), "--output-dir", str(dist)]
    if len(platforms) > 1 or platforms != list(manifest["platforms"]):
        args.append("--split-platforms")
    out = _run_cli(args, log=log)
    zips = sorted(dist.glob(f"{stem}*.zip"))
    if not zips:
        raise BuildError(f"blender_ext build wrote no zip in {dist}:\n{out}")
    for z in zips:
        _run_cli(["validate", str(z)], log=log)
        log(f"built {z} ({z.stat().st_size / 1e6:.1f} MB)")
    return zips


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORM_TAGS),
                    help="build only this platform (repeatable; default: every platform in the "
                         "manifest)")
    ap.add_argument("--python", action="append", dest="pythons", metavar="X.Y",
                    help=f"ship wheels for this Python only (repeatable; default: "
                         f"{' '.join(PYTHON_VERSIONS)})")
    ap.add_argument("--dist", type=Path, default=REPO / "dist", help="output folder (dist/)")
    ap.add_argument("--cache", type=Path, default=REPO / "build" / "wheels",
                    help="wheel download cache (build/wheels/)")
    args = ap.parse_args(argv)
    try:
        build(args.platform, dist=args.dist, cache=args.cache,
              python_versions=tuple(args.pythons or PYTHON_VERSIONS))
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

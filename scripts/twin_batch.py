"""Twin many bridges with Blender, headless.

    blender -b --python scripts/twin_batch.py -- INPUT... -o OUTDIR [options]
    python scripts/twin_batch.py INPUT... -o OUTDIR [options]        # with the bpy module

For every INPUT (a bridge's cluster folder, or one labelled cloud) it imports the clusters, fits
the model, colours the points by their distance to it and writes, in ``OUTDIR/<bridge>/``:

* ``<bridge>.blend``     the scene (clusters coloured by C2C distance, the fitted elements)
* ``<bridge>.ifc``       the IFC model (the same file ``bridgetwin twin`` writes)
* ``<bridge>_evaluation.json`` / ``.md``   the evaluation report
* ``<bridge>_c2c.png``   a Workbench render of the C2C colour map

A bridge that fails is reported and the batch goes on; a summary table closes the run and the
exit status is 1 when any bridge failed (2 for bad arguments).

The add-on is used from an installed BridgeTwin extension when there is one, else straight from
this source tree (``addon/``).  Inside a Blender binary without the installed extension, the
core's dependencies (scipy, shapely, ifcopenshell, ...) must be importable by Blender's Python:
install the extension (``make extension``) for that.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SOURCE_REPO_MODULE = "bt_batch_source"


def script_args(argv: list[str]) -> list[str]:
    """The script's own arguments: those after ``--`` when present (Blender's convention)."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def _resolution(text: str) -> tuple[int, int]:
    """``WxH`` -> (W, H), checked when the arguments are read (not after the first bridge)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WxH, e.g. 960x540") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"{text!r}: at least 16x16 pixels")
    return w, h


def parse_args(args: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="twin_batch.py", description="Twin bridges with Blender, "
                                 "headless: import, twin, evaluate, colour map, save.")
    ap.add_argument("inputs", nargs="+", metavar="INPUT",
                    help="bridge cluster folder(s) (or labelled cloud files)")
    ap.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    ap.add_argument("--units", default="m", choices=["m", "cm", "mm", "ft", "usft"])
    ap.add_argument("--labels", default="", metavar="MAP",
                    help="label mapping of single labelled clouds, e.g. 1=slab,2=pier,3=piercap,4=girder")
    ap.add_argument("--label-field", default="", metavar="NAME",
                    help="per-point label field of single labelled clouds (default: found)")
    ap.add_argument("--gap", type=float, default=0.3, metavar="M",
                    help="gap (m) that separates instances of one label in a labelled cloud")
    ap.add_argument("--slices", type=int, default=20)
    ap.add_argument("--pier-slices", type=int, default=20)
    ap.add_argument("--alpha", type=float, default=0.0, help="hull alpha in m (0: adaptive)")
    ap.add_argument("--schema", default="IFC4X3_ADD2", choices=["IFC4X3_ADD2", "IFC4"])
    ap.add_argument("--c2c-max", type=float, default=0.05, help="distance shown in red (m)")
    ap.add_argument("--resolution", default="960x540", type=_resolution,
                    help="PNG size WxH (default 960x540)")
    ap.add_argument("--no-render", action="store_true", help="skip the PNG")
    return ap.parse_args(args)


# ------------------------------------------------------------------------------------------------
# Blender set-up
# ------------------------------------------------------------------------------------------------

def import_bpy():
    """bpy, from the running Blender or the bpy module (True when inside a Blender binary)."""
    import bpy
    return bpy, bool(bpy.app.binary_path)


def ensure_core_importable(in_binary: bool) -> None:
    try:
        import bridgetwin_core  # noqa: F401
    except ImportError:
        if not in_binary:
            raise
        # A plain Blender without the installed extension: use the source tree's core.
        sys.path.append(str(REPO))
        import bridgetwin_core  # noqa: F401


def enable_addon(bpy) -> str:
    """Enable BridgeTwin: the installed extension when present, else the source tree's addon/."""
    import addon_utils
    for mod in addon_utils.modules(refresh=True):
        name = mod.__name__
        if name.startswith("bl_ext.") and name.endswith(".bridgetwin") \
                and not name.startswith(f"bl_ext.{SOURCE_REPO_MODULE}."):
            addon_utils.enable(name, default_set=True)
            if name in bpy.context.preferences.addons:
                return name
    name = f"bl_ext.{SOURCE_REPO_MODULE}.bridgetwin"
    if name in bpy.context.preferences.addons:
        return name
    src = Path(tempfile.mkdtemp(prefix="bridgetwin-batch-"))
    (src / "bridgetwin").symlink_to(REPO / "addon", target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(
        name=SOURCE_REPO_MODULE, module=SOURCE_REPO_MODULE, custom_directory=str(src), source='USER')
    errors: list[BaseException] = []
    addon_utils.enable(name, default_set=True, handle_error=errors.append)
    if errors or name not in bpy.context.preferences.addons:
        raise RuntimeError(f"cannot enable the BridgeTwin add-on from {REPO / 'addon'}: {errors}")
    return name


# ------------------------------------------------------------------------------------------------
# one bridge
# ------------------------------------------------------------------------------------------------

def bridge_name(path: str) -> str:
    p = Path(path)
    return (p.name if p.is_dir() else p.stem) or "bridge"


def _op_error(exc: RuntimeError) -> str:
    text = str(exc).strip()
    return text[len("Error: "):] if text.startswith("Error: ") else text


def twin_one(bpy, module: str, input_path: str, outdir: Path, args) -> dict:
    """Import, twin, colour, export, evaluate, render, save; returns a summary row."""
    from bridgetwin_core.evaluation import run_evaluation
    from bridgetwin_core.progress import StderrProgress

    name = bridge_name(input_path)
    out = outdir / name
    out.mkdir(parents=True, exist_ok=True)
    row = {"bridge": name, "status": "failed", "points": 0, "elements": 0, "c2c_mean": None,
           "c2c": None,
           "seconds": 0.0, "error": "", "outputs": {}}
    t0 = time.perf_counter()
    stage = "import"
    try:
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        s = scene.bridgetwin
        path = str(Path(input_path))
        load = dict(units=args.units, labels=args.labels, label_field=args.label_field,
                    gap=args.gap)
        if Path(path).is_dir():
            bpy.ops.bridgetwin.import_clusters(directory=path, **load)
        else:
            bpy.ops.bridgetwin.import_clusters(filepath=path, **load)
        s.slices, s.pier_slices, s.alpha = args.slices, args.pier_slices, args.alpha
        s.schema, s.c2c_min, s.c2c_max = args.schema, 0.0, args.c2c_max
        row["points"] = sum(len(o.data.vertices) for o in scene.objects
                            if o.get("bt_role") == "cluster")
        stage = "twin"
        bpy.ops.bridgetwin.run_twinning()
        row["elements"] = len({o["bt_element"] for o in scene.objects if o.get("bt_role") == "element"})
        stage = "colour map"
        bpy.ops.bridgetwin.c2c_colour_map()
        stats = scene.get("bt_c2c_stats")
        if stats:
            row["c2c_mean"] = float(stats["real_to_model"]["mean"])
            row["c2c"] = float(stats["c2c"])
        stage = "IFC"
        ifc_path = out / f"{name}.ifc"
        bpy.ops.bridgetwin.export_ifc(filepath=str(ifc_path))
        row["outputs"]["ifc"] = str(ifc_path)
        stage = "evaluation"
        json_path, md_path = out / f"{name}_evaluation.json", out / f"{name}_evaluation.md"
        truth = Path(path) / "truth" if Path(path).is_dir() else None
        kwargs = {"truth_dir": str(truth)} if truth is not None and truth.is_dir() else {}
        # the clusters the import operator already read (not the files again)
        clusters = importlib.import_module(f"{module}.scene").clusters_from_scene(scene)
        result = run_evaluation(str(ifc_path), clusters, json_path=str(json_path),
                                report_path=str(md_path), progress=StderrProgress(), **kwargs)
        row["outputs"]["evaluation"] = str(json_path)
        row["evaluation"] = {k: result.get(k) for k in ("c2c_nn", "c2c_quadric", "pct_within")
                             if isinstance(result, dict) and k in result}
        if not args.no_render:
            stage = "render"
            w, h = args.resolution
            png = out / f"{name}_c2c.png"
            bpy.ops.bridgetwin.render_c2c(filepath=str(png), resolution_x=w, resolution_y=h)
            row["outputs"]["png"] = str(png)
        stage = "save"
        blend = out / f"{name}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False)
        row["outputs"]["blend"] = str(blend)
        row["status"] = "ok"
    except RuntimeError as exc:             # an operator reported an error
        row["error"] = f"{stage}: {_op_error(exc)}"
    except Exception as exc:  # noqa: BLE001 - the batch goes on with the next bridge
        from bridgetwin_core.errors import BridgeTwinError
        if isinstance(exc, BridgeTwinError):
            row["error"] = f"{stage}: {exc}"
        else:
            row["error"] = f"{stage}: internal error: {type(exc).__name__}: {exc}"
            if os.environ.get("BRIDGETWIN_DEBUG"):
                traceback.print_exc()
    row["seconds"] = time.perf_counter() - t0
    return row


def summary_table(rows: list[dict]) -> str:
    head = (f"{'bridge':<24} {'status':<7} {'points':>10} {'elements':>8} {'real->model':>11} "
            f"{'C2C':>9} {'time':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        mean = f"{r['c2c_mean'] * 100:.2f} cm" if r.get("c2c_mean") is not None else "-"
        c2c = f"{r['c2c'] * 100:.2f} cm" if r.get("c2c") is not None else "-"
        lines.append(f"{r['bridge'][:24]:<24} {r['status']:<7} {r['points']:>10,} "
                     f"{r['elements']:>8} {mean:>11} {c2c:>9} {r['seconds']:>6.1f}s")
        if r["error"]:
            lines.append(f"    error: {r['error']}")
    ok = sum(r["status"] == "ok" for r in rows)
    lines.append(f"{ok} of {len(rows)} bridges twinned")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    try:
        args = parse_args(script_args(argv))
    except SystemExit as exc:
        return int(exc.code or 0) and 2
    bpy, in_binary = import_bpy()
    ensure_core_importable(in_binary)
    module = enable_addon(bpy)
    print(f"twin_batch: BridgeTwin add-on {module} ({'Blender' if in_binary else 'bpy module'} "
          f"{bpy.app.version_string})", flush=True)
    outdir = Path(args.output)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, inp in enumerate(args.inputs, 1):
        print(f"[{i}/{len(args.inputs)}] {inp}", flush=True)
        row = twin_one(bpy, module, inp, outdir, args)
        msg = "ok" if row["status"] == "ok" else f"FAILED: {row['error']}"
        print(f"    {msg} ({row['seconds']:.1f} s)", flush=True)
        rows.append(row)
    table = summary_table(rows)
    print(table, flush=True)
    (outdir / "summary.txt").write_text(table + "\n", encoding="utf-8")
    return 0 if all(r["status"] == "ok" for r in rows) else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.exit(code)

"""Twin many bridges with Blender, headless.

    blender -b --python scripts/twin_batch.py -- INPUT... -o OUTDIR [options]
    python scripts/twin_batch.py INPUT... -o OUTDIR [options]        # with the bpy module

For every INPUT (a bridge's cluster folder, or one labelled cloud) it imports the clusters, fits
the model, colours the points by their distance to it and writes, in ``OUTDIR/<bridge>/``:

* ``<bridge>.blend``     the scene (clusters coloured by C2C distance, the fitted elements)
* ``<bridge>.ifc``       the IFC model (the same file ``bridgetwin twin`` writes)
* ``<bridge>_evaluation.json`` / ``.md``   the evaluation report
* ``<bridge>_c2c.png``   a Workbench render of the C2C colour map
* ``<bridge>_twin.json``, ``<bridge>_qa.png``, ``bridge.json``   as ``bridgetwin batch`` writes

Everything but the import runs through the per-bridge step ``bridgetwin batch`` uses
(``bridgetwin_core.fleet.step.run_bridge``), so a bridge folder is complete or absent, and OUTDIR
also gets the fleet summary (``summary.csv``, ``summary.json``, ``index.html``).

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
    from bridgetwin_core.params import SCHEMA, LoadParameters, TwinParameters
    ap = argparse.ArgumentParser(prog="twin_batch.py", description="Twin bridges with Blender, "
                                 "headless: import, twin, evaluate, colour map, save.")
    ap.add_argument("inputs", nargs="+", metavar="INPUT",
                    help="bridge cluster folder(s) (or labelled cloud files)")
    ap.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    LoadParameters.add_arguments(ap.add_argument_group("reading clusters"))
    # the fitting options the add-on's scene holds: Run Twinning then finds the step's model
    TwinParameters.add_arguments(ap.add_argument_group("fitting"), only_ui=True)
    ap.add_argument("--schema", default=SCHEMA, choices=["IFC4X3_ADD2", "IFC4"])
    ap.add_argument("--c2c-max", type=float, default=None,
                    help="distance shown in red (m; default: fitted to the data, 0 to the p95)")
    ap.add_argument("--resolution", default=None, type=_resolution,
                    help="PNG size WxH (default: the Render C2C operator's)")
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


def _params(args):
    """The batch's parameters as the shared step's (the fitting ones as the scene holds them)."""
    from bridgetwin_core.fleet.step import BridgeParams
    from bridgetwin_core.params import LoadParameters, TwinParameters
    return BridgeParams(load=LoadParameters.from_args(args), twin=TwinParameters.from_args(args),
                        schema=args.schema, evaluate=True)


def import_bridge(bpy, input_path: str, args) -> None:
    """A fresh scene with the bridge's clusters imported and the batch's settings."""
    bpy.ops.wm.read_homefile(use_empty=True)
    s = bpy.context.scene.bridgetwin
    # the operator's text properties take "" for "not given"
    load = {k: "" if v is None else v for k, v in _params(args).load.to_dict().items()}
    if Path(input_path).is_dir():
        bpy.ops.bridgetwin.import_clusters(directory=input_path, **load)
    else:
        bpy.ops.bridgetwin.import_clusters(filepath=input_path, **load)
    s.set_twin_parameters(_params(args).twin)
    s.schema = args.schema
    if args.c2c_max is not None:            # a range set by hand turns "Fit to data" off
        s.c2c_min, s.c2c_max = 0.0, args.c2c_max


def blender_outputs(bpy, module: str, name: str, args):
    """The shared step's extra outputs in Blender: the fitted model into the scene (the model the
    step fitted and wrote, not a second fit), the C2C colours, the render and the .blend."""
    from bridgetwin_core.errors import BridgeTwinError
    core = importlib.import_module(f"{module}.core")
    scene_tool = importlib.import_module(f"{module}.tool").SceneTool

    def extra(folder: Path, result) -> dict:
        tool = scene_tool.of(bpy.context)
        stage = "twin"
        try:
            # cached under the scene's parameters, Run Twinning builds it without fitting again
            core.remember(tool, result.clusters, result.model, tool.twin_parameters())
            bpy.ops.bridgetwin.run_twinning()
            stage = "colour map"
            bpy.ops.bridgetwin.c2c_colour_map()
            out = {}
            if not args.no_render:
                stage = "render"
                size = {} if args.resolution is None else dict(zip(("resolution_x", "resolution_y"),
                                                                   args.resolution))
                bpy.ops.bridgetwin.render_c2c(filepath=str(folder / f"{name}_c2c.png"), **size)
                out["c2c_render"] = f"{name}_c2c.png"
            stage = "save"
            bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"{name}.blend"), check_existing=False)
            out["blend"] = f"{name}.blend"
            return out
        except RuntimeError as exc:             # an operator reported an error
            raise BridgeTwinError(f"{stage}: {_op_error(exc)}") from None
    return extra


def twin_one(bpy, module: str, input_path: str, outdir: Path, args):
    """Import into Blender, then the shared per-bridge step (twin, IFC, twin report, evaluation,
    QA picture) with the Blender outputs added; returns (summary row, step record)."""
    from bridgetwin_core.fleet.inputs import resume_key
    from bridgetwin_core.fleet.step import BridgeJob, BridgeRecord, error_text, run_bridge
    from bridgetwin_core.progress import StderrProgress

    name = bridge_name(input_path)
    path = str(Path(input_path).resolve())
    row = {"bridge": name, "status": "failed", "points": 0, "elements": 0, "c2c_mean": None,
           "c2c": None, "seconds": 0.0, "error": "", "outputs": {}}
    t0 = time.perf_counter()
    params = _params(args)
    job = BridgeJob(name, path, str(outdir), params, resume_key(path, params))
    try:
        import_bridge(bpy, path, args)
        clusters = importlib.import_module(f"{module}.tool").SceneTool.of(bpy.context).clusters()
        rec = run_bridge(job, clusters=clusters, extra=blender_outputs(bpy, module, name, args),
                         progress=StderrProgress())
    except RuntimeError as exc:             # the import operator reported an error
        rec = BridgeRecord(name=name, input=path, error=f"import: {_op_error(exc)}")
    except Exception as exc:  # noqa: BLE001 - the batch goes on with the next bridge
        rec = BridgeRecord(name=name, input=path, error=error_text("import", exc))
        if os.environ.get("BRIDGETWIN_DEBUG"):
            traceback.print_exc()
    if rec.status == "ok":                  # the figures `bridgetwin evaluate` reports
        row["c2c_mean"], row["c2c"] = rec.exact_real_to_model, rec.c2c
    row.update(status=rec.status, points=rec.points, elements=rec.elements, error=rec.error,
               seconds=time.perf_counter() - t0,
               outputs={k: str(job.folder / f) for k, f in rec.outputs.items()})
    return row, rec


def summary_table(rows: list[dict]) -> str:
    head = (f"{'bridge':<24} {'status':<7} {'points':>10} {'elements':>8} {'exact r->m':>11} "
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
    rows, records = [], []
    for i, inp in enumerate(args.inputs, 1):
        print(f"[{i}/{len(args.inputs)}] {inp}", flush=True)
        row, rec = twin_one(bpy, module, inp, outdir, args)
        msg = "ok" if row["status"] == "ok" else f"FAILED: {row['error']}"
        print(f"    {msg} ({row['seconds']:.1f} s)", flush=True)
        rows.append(row)
        records.append(rec)
    table = summary_table(rows)
    print(table, flush=True)
    (outdir / "summary.txt").write_text(table + "\n", encoding="utf-8")
    from bridgetwin_core.fleet.inputs import code_version
    from bridgetwin_core.fleet.summary import write_summary
    write_summary(records, outdir, {"code_version": code_version(), "engine": "Blender batch"})
    return 0 if all(r["status"] == "ok" for r in rows) else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.exit(code)

"""The ``bridgetwin`` command line: inspect, synth, twin, evaluate, demo.

Every user error ends in one clear line on stderr and a non-zero exit status; progress goes to
stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

from .errors import BridgeTwinError, InputError
from .files import plain, write_json_atomic
from .progress import StderrProgress

SCHEMAS = {"IFC4X3": "IFC4X3_ADD2", "IFC4X3_ADD2": "IFC4X3_ADD2", "IFC4": "IFC4"}


# ----------------------------------------------------------------------------------------------
# argument parsing
# ----------------------------------------------------------------------------------------------

def _add_input_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("reading clusters")
    g.add_argument("--units", default="m", metavar="UNIT",
                   help="units of the input coordinates: mm, cm, m, ft or usft, or their names "
                        "(feet, metres, us_survey_foot, ...; default: m)")
    g.add_argument("--labels", metavar="MAP",
                   help="label mapping for a single labelled cloud: '1=slab,2=pier,...' or a JSON file")
    g.add_argument("--label-field", metavar="NAME",
                   help="per-point label field of a single labelled cloud (default: classification/label)")
    g.add_argument("--gap", type=float, default=0.3, metavar="M",
                   help="gap (m) that separates instances of one label in a labelled cloud (default: 0.3)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bridgetwin",
        description="Geometric digital twins (IFC) of reinforced-concrete bridges from labelled point clusters.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("inspect", help="list the clusters of an input folder or labelled cloud")
    p.add_argument("input", help="cluster folder, cluster file(s) or a single labelled cloud")
    p.add_argument("more", nargs="*", help=argparse.SUPPRESS)
    _add_input_options(p)
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("synth", help="generate a synthetic scanned bridge with exact ground truth")
    p.add_argument("preset", nargs="?", help="preset name (see --list)")
    p.add_argument("-o", "--output", metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--list", action="store_true", help="list the presets")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("twin", help="fit an IFC bridge model to labelled clusters")
    p.add_argument("input", help="cluster folder, cluster file(s) or a single labelled cloud")
    p.add_argument("more", nargs="*", help=argparse.SUPPRESS)
    p.add_argument("-o", "--output", required=True, metavar="MODEL.ifc", help="IFC file to write")
    p.add_argument("--report", metavar="REPORT.json", help="write a JSON report of the fit")
    p.add_argument("--slices", type=int, default=20, help="deck slab slices (paper: 20)")
    p.add_argument("--pier-slices", type=int, default=20, help="slices of stacked piers (paper: 20)")
    p.add_argument("--alpha", type=float, default=None, metavar="M",
                   help="concave hull maximum edge length in metres (default: adaptive to point spacing)")
    p.add_argument("--schema", default="IFC4X3", type=str.upper, choices=sorted(SCHEMAS),
                   help="IFC schema (default: IFC4X3, i.e. IFC4X3_ADD2)")
    p.add_argument("--mesh", metavar="MODEL.obj", help="also write a mesh (.obj or .glb)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random alignment sample")
    p.add_argument("--deck", default="sectioned", choices=("sectioned", "slices"),
                   help="deck as one IfcSectionedSolidHorizontal along an IfcAlignment (default) or the "
                        "paper's stacked slices")
    p.add_argument("--crs", metavar="EPSG:NNNN", help="projected CRS of the input coordinates")
    _add_input_options(p)
    p.set_defaults(func=cmd_twin)

    p = sub.add_parser("evaluate", help="cloud-to-cloud evaluation of any IFC model against the scan")
    p.add_argument("model", help="IFC file")
    p.add_argument("--real", required=True, metavar="INPUT", help="the scanned clusters (as for twin)")
    p.add_argument("--truth", metavar="DIR", help="ground-truth meshes (synth's truth/ folder)")
    p.add_argument("--json", metavar="OUT.json", help="write every figure as JSON")
    p.add_argument("--report", metavar="OUT.md", help="write a Markdown report (paper's Tables 7/8)")
    p.add_argument("--histogram", metavar="OUT.png", help="write a histogram of C2C distances")
    p.add_argument("--ply", metavar="OUT.ply", help="write the real cloud with C2C scalar field and colours")
    p.add_argument("--radius", type=float, default=0.3, help="quadric neighbourhood radius (paper: 0.3 m)")
    _add_input_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("demo", help="generate a built-in example bridge, twin it and evaluate it")
    p.add_argument("--preset", default="beam-slab", help="synth preset (default: beam-slab)")
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR", help="output folder (default: out/demo)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)
    return parser


def _progress(args):
    return None if args.quiet else StderrProgress()


def _inputs(args) -> str | list[str]:
    return [args.input, *args.more] if getattr(args, "more", None) else args.input


def _load(args, progress=None):
    from .loading import load_clusters
    return load_clusters(_inputs(args), units=args.units, labels=args.labels,
                         label_field=args.label_field, gap=args.gap, progress=progress)


def _require_parent(path: str, what: str) -> Path:
    p = Path(path)
    parent = p.resolve().parent
    if not parent.is_dir():
        raise InputError(f"the folder for the {what} does not exist", where=str(p),
                         hint="create it first or choose another path")
    return p


# ----------------------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------------------

def cmd_inspect(args) -> int:
    from .loading import format_cluster_table
    cs = _load(args, _progress(args))
    print(format_cluster_table(cs))
    return 0


def cmd_synth(args) -> int:
    from . import synth
    if args.list or not args.preset:
        if not args.list:
            raise InputError("no preset given", hint="run 'bridgetwin synth --list' to see them")
        rows = [(p.name, f"{p.points / 1e6:.2f} M" if p.points else "", p.description)
                for p in synth.list_presets()]
        w = max(len(r[0]) for r in rows)
        for name, pts, desc in rows:
            print(f"{name:<{w}}  {pts:>8}  {desc}")
        return 0
    if not args.output:
        raise InputError("no output folder given", hint="add -o DIR")
    t0 = time.perf_counter()
    meta = synth.generate(args.preset, args.output, seed=args.seed, progress=_progress(args))
    dt = time.perf_counter() - t0
    n = sum(c.get("n_points", 0) for c in meta.get("components", []))
    print(f"{args.preset}: {len(meta.get('components', []))} clusters, {n:,} points in {dt:.1f} s "
          f"({dt / max(n, 1) * 1e6:.1f} s per million points)")
    print(f"clusters:     {Path(args.output)}")
    print(f"ground truth: {Path(args.output) / 'truth'}")
    print(f"metadata:     {Path(args.output) / 'metadata.json'}")
    return 0


def twin_summary(model) -> str:
    """Elements per IFC class, pier classes, girder types, flags and timings, as text."""
    lines = []
    per_class = Counter(f"{e.ifc_class}.{e.predefined_type}" for e in model.elements)
    n_solids = sum(len(e.solids) for e in model.elements)
    lines.append(f"{len(model.elements)} elements, {n_solids} solids")
    for k, v in sorted(per_class.items()):
        lines.append(f"  {k:<28} {v}")
    piers = [(e.name, _pset_value(e, "ShapeClass")) for e in model.by_kind("pier")]
    if piers:
        lines.append("pier classes: " + ", ".join(f"{n}={c}" for n, c in piers))
    girders = Counter(str(_pset_value(e, "GirderType")) for e in model.by_kind("girder"))
    if girders:
        lines.append("girder types: " + ", ".join(f"{k} x{v}" for k, v in sorted(girders.items())))
    flags = _flag_counts(model)
    if flags:
        lines.append("flags: " + "; ".join(
            f"{name}: " + ", ".join(f if n == 1 else f"{f} x{n}" for f, n in counts.items())
            for name, counts in flags.items()))
    if model.timings:
        lines.append("timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in model.timings.items()))
    flag_texts = {f"{e.name}: {f}" for e in model.elements for f in e.flags}
    for w in model.warnings:
        if w not in flag_texts:          # flags are already summarised above
            lines.append(f"warning: {w}")
    return "\n".join(lines)


def _flag_counts(model) -> dict[str, Counter]:
    """Element flags with their slice indices stripped, counted per element."""
    out: dict[str, Counter] = {}
    for e in model.elements:
        for f in e.flags:
            head = f.split(":", 1)[0]
            out.setdefault(e.name, Counter())[head] += 1
    return out


def _pset_value(element, key):
    for props in element.psets.values():
        if key in props:
            return props[key]
    return None


def twin_report(model, ifc_path) -> dict:
    """The JSON report of one twinning run."""
    return plain({
        "ifc": str(ifc_path), "source": model.source, "origin": model.origin,
        "parameters": model.parameters, "timings_s": model.timings, "warnings": model.warnings,
        "alignments": [{"name": a.name, "residuals_m": a.residuals,          # fit residual per layout
                        "horizontal": [s.kind for s in a.horizontal], "vertical": [s.kind for s in a.vertical]}
                       for a in model.alignments],
        "elements": [{
            "name": e.name, "kind": e.kind, "cluster": e.cluster, "ifc_class": e.ifc_class,
            "predefined_type": e.predefined_type, "solids": len(e.solids), "psets": e.psets,
            "slices": e.slice_properties, "flags": e.flags,
        } for e in model.elements],
    })


def run_twin(input_path, output, *, report=None, mesh=None, slices=20, pier_slices=20, alpha=None,
             schema="IFC4X3_ADD2", seed=0, load_options=None, progress=None, deck="sectioned", crs=None):
    """Load, fit and write: the whole ``bridgetwin twin`` job. Returns (model, timings, clusters)."""
    from .fit import twin
    from .ifc import write_ifc
    from .loading import load_clusters

    # every output folder checked before the work, not after the fit
    out = _require_parent(output, "IFC file")
    mpath = _require_parent(mesh, "mesh") if mesh else None
    rpath = _require_parent(report, "report") if report else None
    t0 = time.perf_counter()
    clusters = load_clusters(input_path, progress=progress, **(load_options or {}))
    t_load = time.perf_counter() - t0
    model = twin(clusters, slices=slices, pier_slices=pier_slices, alpha=alpha, seed=seed,
                 progress=progress)
    t1 = time.perf_counter()
    write_ifc(model, out, schema=schema, progress=progress, deck=deck, crs_name=crs)
    t_ifc = time.perf_counter() - t1
    timings = {"load": t_load, **model.timings, "write_ifc": t_ifc}
    timings["wall"] = time.perf_counter() - t0
    if mpath is not None:
        from . import mesh as meshio
        if mpath.suffix.lower() == ".glb":
            meshio.write_glb(model, mpath)
        else:
            meshio.write_obj(model, mpath)
    if rpath is not None:
        rep = twin_report(model, out)
        rep["timings_s"] = timings
        rep["points"] = clusters.n_points
        write_json_atomic(rep, rpath)
    return model, timings, clusters


def cmd_twin(args) -> int:
    if args.slices < 1 or args.pier_slices < 1:
        raise InputError("--slices and --pier-slices must be at least 1")
    if args.alpha is not None and args.alpha <= 0:
        raise InputError("--alpha must be a positive length in metres")
    if args.crs:
        from .ifc.writer import check_crs
        check_crs(args.crs)                           # before the fit, not after it
    t0 = time.perf_counter()
    load_options = dict(units=args.units, labels=args.labels, label_field=args.label_field, gap=args.gap)
    model, timings, clusters = run_twin(_inputs(args), args.output, report=args.report, mesh=args.mesh,
                                        slices=args.slices, pier_slices=args.pier_slices,
                                        alpha=args.alpha, schema=SCHEMAS[args.schema], seed=args.seed,
                                        load_options=load_options, progress=_progress(args),
                                        deck=args.deck, crs=args.crs)
    dt = time.perf_counter() - t0
    n = clusters.n_points
    model.timings = timings
    print(twin_summary(model))
    print(f"{n:,} points twinned in {dt:.2f} s ({dt / max(n, 1) * 1e6:.2f} s per million points)")
    print(f"IFC: {args.output}")
    if args.report:
        print(f"report: {args.report}")
    if args.mesh:
        print(f"mesh: {args.mesh}")
    return 0


def cmd_evaluate(args) -> int:
    from .evaluation import format_summary, run_evaluation
    if not Path(args.model).is_file():
        raise InputError("IFC file not found", where=args.model)
    for opt in ("json", "report", "histogram", "ply"):
        if getattr(args, opt):
            _require_parent(getattr(args, opt), opt)
    load_options = dict(units=args.units, labels=args.labels, label_field=args.label_field, gap=args.gap)
    result = run_evaluation(args.model, args.real, truth_dir=args.truth, json_path=args.json,
                            report_path=args.report, histogram_path=args.histogram,
                            ply_path=args.ply, radius=args.radius, load_options=load_options,
                            progress=_progress(args))
    print(format_summary(result))
    for opt in ("json", "report", "histogram", "ply"):
        if getattr(args, opt):
            print(f"{opt}: {getattr(args, opt)}")
    return 0


def cmd_demo(args) -> int:
    from . import synth
    from .evaluation import format_summary, run_evaluation
    progress = _progress(args)
    out = Path(args.output)
    clusters_dir = out / "clusters"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    synth.generate(args.preset, clusters_dir, seed=args.seed, progress=progress)
    t_synth = time.perf_counter() - t0
    ifc_path = out / f"{args.preset}.ifc"
    model, timings, clusters = run_twin(str(clusters_dir), ifc_path, report=out / "twin_report.json",
                                        mesh=out / f"{args.preset}.obj", progress=progress)
    n = clusters.n_points
    model.timings = timings
    t_twin = timings["wall"]
    result = run_evaluation(ifc_path, clusters, truth_dir=clusters_dir / "truth",
                            json_path=out / "evaluation.json", report_path=out / "evaluation.md",
                            histogram_path=out / "c2c_histogram.png", ply_path=out / "c2c_real.ply",
                            progress=progress)
    print(f"demo bridge '{args.preset}': {n:,} points (generated in {t_synth:.1f} s)")
    print(twin_summary(model))
    print(f"twinned in {t_twin:.2f} s ({t_twin / max(n, 1) * 1e6:.2f} s per million points)")
    print(format_summary(result))
    print("outputs:")
    for label, p in [("clusters", clusters_dir), ("ground truth", clusters_dir / "truth"),
                     ("IFC model", ifc_path), ("mesh", out / f"{args.preset}.obj"),
                     ("twin report", out / "twin_report.json"), ("evaluation", out / "evaluation.json"),
                     ("report", out / "evaluation.md"), ("histogram", out / "c2c_histogram.png"),
                     ("C2C cloud", out / "c2c_real.ply")]:
        print(f"  {label:<13} {p}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BridgeTwinError as err:
        print(f"bridgetwin: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("bridgetwin: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("bridgetwin: error: out of memory (try fewer points or a coarser input)", file=sys.stderr)
        return 1
    except Exception as err:  # a bug, not a user error: one line unless --debug
        if args.debug:
            raise
        print(f"bridgetwin: internal error: {type(err).__name__}: {err} "
              "(please report it; rerun with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

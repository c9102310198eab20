"""The ``bridgetwin`` command line: inspect, synth, twin, evaluate, demo.

Every user error ends in one clear line on stderr and a non-zero exit status; progress goes to
stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

from . import options
from .errors import BridgeTwinError, InputError, Terminated
from .files import OutputSet, check_output_folder, check_outputs, plain, write_json_atomic
from .params import DECK, EVALUATION_RADIUS, SCHEMA, LoadParameters, TwinParameters
from .progress import StderrProgress

SCHEMAS = {"IFC4X3": SCHEMA, SCHEMA: SCHEMA, "IFC4": "IFC4"}

#: Suffixes the file outputs of twin and evaluate may have: a file is never written under a
#: name that says it is of another kind (an OBJ named .stl, JSON named .ifc).
TWIN_KINDS = {"-o": (".ifc",), "--mesh": (".obj", ".glb"), "--report": (".json",)}
EVALUATE_KINDS = {"--json": (".json",), "--report": (".md",), "--histogram": (".png",),
                  "--ply": (".ply",)}



# ----------------------------------------------------------------------------------------------
# option values: checked by the parser, before any work
# ----------------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error promise: no usage block, just what is wrong."""

    def error(self, message):
        self.exit(2, f"bridgetwin: error: {message} (see '{self.prog} --help')\n")


# ----------------------------------------------------------------------------------------------
# argument parsing
# ----------------------------------------------------------------------------------------------

def _add_input_options(p: argparse.ArgumentParser) -> None:
    LoadParameters.add_arguments(p.add_argument_group("reading clusters"))


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
    p.add_argument("--seed", type=options.seed, default=0, help="random seed (default: 0)")
    p.add_argument("--list", action="store_true", help="list the presets")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("twin", help="fit an IFC bridge model to labelled clusters")
    p.add_argument("input", help="cluster folder, cluster file(s) or a single labelled cloud")
    p.add_argument("more", nargs="*", help=argparse.SUPPRESS)
    p.add_argument("-o", "--output", required=True, metavar="MODEL.ifc", help="IFC file to write")
    p.add_argument("--report", metavar="REPORT.json", help="write a JSON report of the fit")
    TwinParameters.add_arguments(p.add_argument_group("fitting"))
    p.add_argument("--schema", default=SCHEMA, type=str.upper, choices=sorted(SCHEMAS),
                   help=f"IFC schema (default: {SCHEMA}; IFC4X3 is the same)")
    p.add_argument("--mesh", metavar="MODEL.obj", help="also write a mesh (.obj or .glb)")
    p.add_argument("--deck", default=DECK, choices=("sectioned", "slices"),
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
    p.add_argument("--radius", type=options.length, default=EVALUATION_RADIUS,
                   help=f"quadric neighbourhood radius in metres (default: the paper's "
                        f"{EVALUATION_RADIUS})")
    _add_input_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("demo", help="generate a built-in example bridge, twin it and evaluate it")
    p.add_argument("--preset", default="beam-slab", help="synth preset (default: beam-slab)")
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR", help="output folder (default: out/demo)")
    p.add_argument("--seed", type=options.seed, default=0, help="random seed (default: 0)")
    p.set_defaults(func=cmd_demo)

    # the fleet: bridgetwin batch (its options and command live in bridgetwin_core.fleet)
    from .fleet.command import add_batch_parser
    add_batch_parser(sub, _add_input_options)
    return parser


def _progress(args):
    return None if args.quiet else StderrProgress()


def _inputs(args) -> str | list[str]:
    return [args.input, *args.more] if getattr(args, "more", None) else args.input


def _load_options(args) -> dict:
    """The keyword arguments of :func:`~bridgetwin_core.loading.load_clusters` given on the
    command line (units, label mapping and field, instance gap)."""
    return LoadParameters.from_args(args).to_dict()


def _load(args, progress=None):
    from .loading import load_clusters
    return load_clusters(_inputs(args), progress=progress, **_load_options(args))


def _input_paths(inputs, labels=None) -> list[str]:
    """The files and folders a run reads (for :func:`check_outputs`): the inputs and a
    label-mapping JSON file."""
    paths = list(inputs) if isinstance(inputs, (list, tuple)) else [inputs]
    if labels and isinstance(labels, (str, Path)) and Path(str(labels)).is_file():
        paths.append(str(labels))
    return [str(p) for p in paths]


def _check_preset(name: str, where: str | None = None) -> None:
    """A known synth preset, checked before any folder is made."""
    from .synth import RANDOM, preset_names
    known = (*preset_names(), RANDOM)
    if name not in known:
        raise InputError(f"unknown synthetic bridge preset {name!r}", where=where,
                         hint="choose one of: " + ", ".join(known))


def _check_run_outputs(outputs: dict, inputs, kinds: dict) -> dict:
    from .loading import POINT_EXTENSIONS
    return check_outputs(outputs, inputs, readable_suffixes=POINT_EXTENSIONS, kinds=kinds)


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
        rows.append((synth.RANDOM, "0.3-0.7 M", "the randomised family: every --seed a different bridge "
                     "(spans, alignment, deck, girders, caps, piers, scanning, defects all drawn)"))
        w = max(len(r[0]) for r in rows)
        for name, pts, desc in rows:
            print(f"{name:<{w}}  {pts:>8}  {desc}")
        return 0
    if args.output is None:
        raise InputError("no output folder given", hint="add -o DIR")
    _check_preset(args.preset)
    check_output_folder("-o", args.output)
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


def twin_summary(model, skipped=()) -> str:
    """Elements per IFC class, pier classes, girder types, flags, timings, the skipped clusters
    of the input (``skipped``: SkippedClusters, listed with their point counts as inspect does)
    and the warnings, as text."""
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
    from .loading import format_skipped
    lines += format_skipped(skipped)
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


def twin_report(model, ifc_path, skipped=()) -> dict:
    """The JSON report of one twinning run; ``skipped``: the SkippedClusters of its input."""
    return plain({
        "ifc": str(ifc_path), "source": model.source, "origin": model.origin,
        "parameters": model.parameters, "timings_s": model.timings, "warnings": model.warnings,
        # what the data chose where a parameter was left unset (or the user's value), and why
        "chosen": [dataclasses.asdict(c) for c in model.chosen],
        "skipped": [{"name": s.name, "label": s.label, "points": s.n_points, "source": s.source}
                    for s in skipped],
        "alignments": [{"name": a.name, "residuals_m": a.residuals,          # fit residual per layout
                        "horizontal": [s.kind for s in a.horizontal], "vertical": [s.kind for s in a.vertical]}
                       for a in model.alignments],
        "elements": [{
            "name": e.name, "kind": e.kind, "cluster": e.cluster, "ifc_class": e.ifc_class,
            "predefined_type": e.predefined_type, "solids": len(e.solids), "psets": e.psets,
            "slices": e.slice_properties, "flags": e.flags,
        } for e in model.elements],
    })


def run_twin(input_path, output, params: TwinParameters, *, report=None, mesh=None, schema=SCHEMA,
             load_options=None, progress=None, deck=DECK, crs=None):
    """Load, fit with ``params`` and write: the whole ``bridgetwin twin`` job. Returns
    (model, timings, clusters).

    Every output is checked before the work starts (:func:`check_outputs`); the IFC, the mesh and
    the report are written as a set (all or none, :class:`OutputSet`)."""
    load_options = load_options or {}
    targets = _check_run_outputs({"-o": output, "--mesh": mesh, "--report": report},
                                 _input_paths(input_path, load_options.get("labels")), TWIN_KINDS)
    model, timings, clusters = fit_twin(input_path, params, load_options=load_options,
                                        progress=progress)
    with OutputSet(targets) as tmp:
        write_twin_outputs(model, timings, clusters, tmp["-o"], ifc_name=output, schema=schema,
                           mesh=tmp.get("--mesh"), report=tmp.get("--report"), progress=progress,
                           deck=deck, crs=crs)
    return model, timings, clusters


def fit_twin(input_path, params: TwinParameters, *, load_options=None, progress=None):
    """Load the clusters and fit them with ``params``: ``(model, timings, clusters)``; nothing
    written."""
    from .fit import twin
    from .loading import load_clusters
    t0 = time.perf_counter()
    clusters = load_clusters(input_path, progress=progress, **(load_options or {}))
    t_load = time.perf_counter() - t0
    model = twin(clusters, params, progress=progress)
    timings = {"load": t_load, **model.timings}
    timings["wall"] = time.perf_counter() - t0
    return model, timings, clusters


def write_twin_outputs(model, timings, clusters, ifc_path, *, ifc_name=None, schema=SCHEMA,
                       mesh=None, report=None, progress=None, deck=DECK, crs=None) -> None:
    """Write the IFC, and the mesh (.obj/.glb) and JSON report when asked; ``ifc_name`` is the
    IFC's final name, recorded in the report (``ifc_path`` may be a temporary)."""
    from .ifc import write_ifc
    t1 = time.perf_counter()
    write_ifc(model, ifc_path, schema=schema, progress=progress, deck=deck, crs_name=crs)
    timings["write_ifc"] = time.perf_counter() - t1
    timings["wall"] += timings["write_ifc"]
    if mesh is not None:
        from . import mesh as meshio
        (meshio.write_glb if Path(mesh).suffix.lower() == ".glb" else meshio.write_obj)(model, mesh)
    if report is not None:
        rep = twin_report(model, ifc_name or ifc_path, skipped=clusters.skipped)
        rep["timings_s"] = timings
        rep["points"] = clusters.n_points
        write_json_atomic(rep, report)


def cmd_twin(args) -> int:
    if args.crs:
        from .ifc.writer import check_crs
        check_crs(args.crs)                           # before the fit, not after it
    t0 = time.perf_counter()
    load_options = _load_options(args)
    model, timings, clusters = run_twin(_inputs(args), args.output, TwinParameters.from_args(args),
                                        report=args.report, mesh=args.mesh,
                                        schema=SCHEMAS[args.schema],
                                        load_options=load_options, progress=_progress(args),
                                        deck=args.deck, crs=args.crs)
    dt = time.perf_counter() - t0
    n = clusters.n_points
    model.timings = timings
    print(twin_summary(model, clusters.skipped))
    print(f"{n:,} points twinned in {dt:.2f} s ({dt / max(n, 1) * 1e6:.2f} s per million points)")
    print(f"IFC: {args.output}")
    if args.report:
        print(f"report: {args.report}")
    if args.mesh:
        print(f"mesh: {args.mesh}")
    return 0


_EVALUATE_OUTPUTS = ("json", "report", "histogram", "ply")


def cmd_evaluate(args) -> int:
    from .evaluation import format_summary, run_evaluation
    if not Path(args.model).is_file():
        raise InputError("IFC file not found", where=args.model)
    inputs = [args.model, *_input_paths(args.real, args.labels)] + ([args.truth] if args.truth else [])
    targets = _check_run_outputs({f"--{o}": getattr(args, o) for o in _EVALUATE_OUTPUTS}, inputs,
                                 EVALUATE_KINDS)
    load_options = _load_options(args)
    with OutputSet(targets) as tmp:
        result = run_evaluation(args.model, args.real, truth_dir=args.truth, json_path=tmp.get("--json"),
                                report_path=tmp.get("--report"), histogram_path=tmp.get("--histogram"),
                                ply_path=tmp.get("--ply"), radius=args.radius,
                                load_options=load_options, progress=_progress(args))
    print(format_summary(result))
    for opt in _EVALUATE_OUTPUTS:
        if getattr(args, opt):
            print(f"{opt}: {getattr(args, opt)}")
    return 0


def _demo_outputs(out: Path, preset: str) -> dict[str, Path]:
    """The files ``bridgetwin demo`` writes into its folder, by what they are."""
    return {"IFC model": out / f"{preset}.ifc", "mesh": out / f"{preset}.obj",
            "twin report": out / "twin_report.json", "evaluation": out / "evaluation.json",
            "report": out / "evaluation.md", "histogram": out / "c2c_histogram.png",
            "C2C cloud": out / "c2c_real.ply"}


def cmd_demo(args) -> int:
    from . import synth
    from .evaluation import format_summary, run_evaluation
    _check_preset(args.preset, where="--preset")
    out = check_output_folder("-o", args.output)
    files = _demo_outputs(out, args.preset)
    if out.is_dir():
        check_outputs(files)
    progress = _progress(args)
    clusters_dir = out / "clusters"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    synth.generate(args.preset, clusters_dir, seed=args.seed, progress=progress)
    t_synth = time.perf_counter() - t0
    model, timings, clusters = fit_twin(str(clusters_dir), TwinParameters(), progress=progress)
    # two sets: the twin's, then the evaluation's, which reads (and names) the IFC in its place
    twin_files = {k: files[k] for k in ("IFC model", "mesh", "twin report")}
    with OutputSet(twin_files) as tmp:
        write_twin_outputs(model, timings, clusters, tmp["IFC model"], ifc_name=files["IFC model"],
                           mesh=tmp["mesh"], report=tmp["twin report"], progress=progress)
    with OutputSet({k: v for k, v in files.items() if k not in twin_files}) as tmp:
        result = run_evaluation(files["IFC model"], clusters, truth_dir=clusters_dir / "truth",
                                json_path=tmp["evaluation"], report_path=tmp["report"],
                                histogram_path=tmp["histogram"], ply_path=tmp["C2C cloud"],
                                progress=progress)
    n = clusters.n_points
    model.timings = timings
    t_twin = timings["wall"]
    print(f"demo bridge '{args.preset}': {n:,} points (generated in {t_synth:.1f} s)")
    print(twin_summary(model, clusters.skipped))
    print(f"twinned in {t_twin:.2f} s ({t_twin / max(n, 1) * 1e6:.2f} s per million points)")
    print(format_summary(result))
    print("outputs:")
    shown = {"clusters": clusters_dir, "ground truth": clusters_dir / "truth", **files}
    for label, p in shown.items():
        print(f"  {label:<13} {Path(args.output) / p.relative_to(out)}")
    return 0


def _on_sigterm(signum, frame):
    # once: a second SIGTERM during the clean-up must not cut the clean-up short
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Terminated()


def _quiet_stdout() -> None:
    """After a broken pipe (``| head``): point stdout at /dev/null so the interpreter's final
    flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (0 done, 2 user error, 1 bug, 130 Ctrl-C,
    141 output pipe closed, 143 SIGTERM)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:            # --help, or an option refused (one line, status 2)
        return int(done.code or 0)
    previous = signal.getsignal(signal.SIGTERM)
    in_main_thread = _is_main_thread()
    if in_main_thread:
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _run(args)
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def _is_main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def _run(args) -> int:
    try:
        with warnings.catch_warnings():
            if not args.debug:
                # the one-line promise: numpy's RuntimeWarnings (overflow in a cast, ...) are
                # handled where they arise; any left over is noise to a user, shown with --debug
                warnings.simplefilter("ignore", RuntimeWarning)
            code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except BridgeTwinError as err:
        print(f"bridgetwin: error: {err}", file=sys.stderr)
        return err.exit_code
    except Terminated:
        print("bridgetwin: terminated (SIGTERM); unfinished outputs removed",
              file=sys.stderr)
        return Terminated.exit_code
    except KeyboardInterrupt:
        print("bridgetwin: interrupted; unfinished outputs removed", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _quiet_stdout()
        return 141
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

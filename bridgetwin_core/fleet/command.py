"""``bridgetwin batch INPUT... -o OUTDIR``: the command-line face of the fleet.

Kept apart from :mod:`bridgetwin_core.cli` so that the CLI module only registers the sub-command
(:func:`add_batch_parser`); Dask is imported when a batch runs, not when the CLI starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
from pathlib import Path

from .. import options
from ..errors import InputError
from ..params import LoadParameters, TwinParameters
from .step import BridgeParams

DEFAULTS = BridgeParams()

EPILOG = """\
Each bridge gets OUTDIR/<name>/ with <name>.ifc, <name>_twin.json, <name>_evaluation.json/.md,
<name>_qa.png and bridge.json; OUTDIR gets summary.csv, summary.json and index.html.
A rerun skips bridges whose input files (size and time), parameters and code are unchanged.
With --scheduler every Dask worker must have bridgetwin installed and see INPUT and OUTDIR
under the same paths (a shared file system)."""


def add_batch_parser(sub, add_input_options) -> None:
    """Register ``batch`` on the CLI's sub-parsers (``add_input_options``: the CLI's reading
    options: --units, --labels, --label-field, --gap)."""
    p = sub.add_parser("batch", help="twin and evaluate a stock of bridges (here or on Dask)",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="cluster folders, classified clouds, or text files listing them one per line")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="the stock's folder")
    p.add_argument("--evaluate", action=argparse.BooleanOptionalAction, default=DEFAULTS.evaluate,
                   help="evaluate every twin against its scan (default: on)")
    p.add_argument("--workers", type=options.count, metavar="N",
                   help="bridges at a time on this machine (default: the number of cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing Dask distributed cluster instead")
    p.add_argument("--force", action="store_true", help="redo bridges that are unchanged")
    p.add_argument("--timeout", type=options.positive("number of seconds"), metavar="S", help="seconds per bridge (default: none)")
    p.add_argument("--memory-limit", type=options.positive("number of GB"), metavar="GB",
                   help="memory per bridge on top of the libraries (address space; default: none)")
    TwinParameters.add_arguments(p.add_argument_group("fitting"))
    p.add_argument("--schema", default=DEFAULTS.schema, choices=["IFC4X3_ADD2", "IFC4"],
                   help=f"IFC schema (default: {DEFAULTS.schema})")
    add_input_options(p)
    p.set_defaults(func=cmd_batch)


def _labels(value):
    """A label mapping file as an absolute path (the bridges run elsewhere), else the text."""
    if value and Path(value).is_file():
        return str(Path(value).resolve())
    return value


def _check_paths(bridges, outdir: Path) -> None:
    from ..files import check_outputs
    from ..loading import POINT_EXTENSIONS
    inputs = [b.path for b in bridges]
    check_outputs({f"-o {n}": outdir / n for n in ("summary.csv", "summary.json", "index.html")},
                  inputs, readable_suffixes=POINT_EXTENSIONS)
    for b in bridges:
        if Path(b.path).is_relative_to(outdir / b.name):
            raise InputError("the input lies in its own output folder and would be replaced",
                             where=b.path, hint="choose another -o OUTDIR")


def _raise_interrupt(signum, frame):  # noqa: ARG001 - the signal handler signature
    raise KeyboardInterrupt


def cmd_batch(args) -> int:
    from .engine import EngineOptions, run_stock, sweep_partials
    from .inputs import bridge_inputs, code_version, resume_key
    from .step import BridgeJob
    from .summary import write_summary
    bridges = bridge_inputs(args.inputs)
    outdir = Path(args.output).expanduser().resolve()
    outdir.mkdir(parents=True, exist_ok=True)
    _check_paths(bridges, outdir)
    load = LoadParameters.from_args(args)
    params = BridgeParams(load=dataclasses.replace(load, labels=_labels(load.labels)),
                          twin=TwinParameters.from_args(args), schema=args.schema,
                          evaluate=args.evaluate)
    jobs = [BridgeJob(b.name, b.path, str(outdir), params, resume_key(b.path, params))
            for b in bridges]
    opts = EngineOptions(workers=args.workers, scheduler=args.scheduler, timeout=args.timeout,
                         memory_limit_gb=args.memory_limit, force=args.force)
    sweep_partials(outdir)
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        records, interrupted = run_stock(jobs, opts, stream=None if args.quiet else sys.stderr)
    finally:
        signal.signal(signal.SIGTERM, old)
    meta = {"code_version": code_version(), "parameters": params.to_dict(),
            "engine": args.scheduler or f"local, {args.workers or 'all'} workers"}
    paths = write_summary(records, outdir, meta)
    return _report(records, paths, interrupted)


def _report(records, paths, interrupted: bool) -> int:
    ok = [r for r in records if r.status == "ok"]
    failed = [r for r in records if r.status != "ok"]
    skipped = sum(r.reused for r in ok)
    for r in failed:
        print(f"FAILED {r.name}: {r.error}")
    print(f"{len(records)} bridges: {len(ok)} ok ({skipped} unchanged, skipped), "
          f"{len(failed)} failed")
    print(f"summary: {paths['html']}")
    if interrupted:
        print("bridgetwin: interrupted", file=sys.stderr)
        return 130
    return 1 if failed else 0

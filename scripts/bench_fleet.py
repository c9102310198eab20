#!/usr/bin/env python
"""A stock of bridges through ``bridgetwin batch``: one local worker, two local workers, and a
local Dask cluster of two worker processes reached with ``--scheduler``.

Prints, per engine: wall time, speed-up over one worker, the sum and mean of the per-bridge
times, peak memory per bridge process (the unit a worker slot must hold), failures; the rerun
time when everything is unchanged (all skipped); and an estimate for 10,000 bridges on N workers.

    python scripts/bench_fleet.py                       # 20 bridges: 16 mini seeds + 4 presets
    python scripts/bench_fleet.py --mini 4 --presets    # 4 mini bridges only (a quick look)

Bridges are generated once into build/bench_fleet/inputs/.  Timings on a shared machine are
noisy: compare the engines of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PRESETS = ["slab-2span", "skewed", "georef", "one-side-girders"]


def generate(work: Path, n_mini: int, presets: list[str]) -> list[Path]:
    from bridgetwin_core import synth
    wanted = [("mini", s) for s in range(n_mini)] + [(p, 0) for p in presets]
    out = []
    for preset, seed in wanted:
        d = work / "inputs" / f"{preset}-s{seed}"
        if not (d / "metadata.json").is_file():
            synth.generate(preset, d, seed=seed)
        out.append(d)
    return out


def batch(inputs: list[Path], outdir: Path, *options: str, log: Path) -> float:
    """Wall seconds of one ``bridgetwin batch`` run (its stderr goes to ``log``)."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        subprocess.run([sys.executable, "-m", "bridgetwin_core", "batch", *map(str, inputs),
                        "-o", str(outdir), *options], stdout=fh, stderr=subprocess.STDOUT,
                       cwd=str(ROOT), check=False)
    return time.perf_counter() - t0


def figures(outdir: Path, wall: float) -> dict:
    s = json.loads((outdir / "summary.json").read_text())
    ran = [r for r in s["records"] if not r["reused"]]
    secs = [r["seconds"] for r in ran if r["status"] == "ok"]
    peaks = [r["peak_mb"] for r in ran if r.get("peak_mb")]
    return {"wall_s": wall, "bridges": s["bridges"], "failed": s["failed"], "skipped": s["skipped"],
            "points": sum(r["points"] for r in s["records"]),
            "bridge_s_sum": sum(secs), "bridge_s_mean": statistics.mean(secs) if secs else None,
            "peak_mb_max": max(peaks) if peaks else None,
            "peak_mb_median": statistics.median(peaks) if peaks else None}


def run_dask(inputs: list[Path], outdir: Path, log: Path) -> float:
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        return batch(inputs, outdir, "--scheduler", cluster.scheduler_address, log=log)


def resume_check_seconds(inputs: list[Path], outdir: Path) -> float:
    """Seconds per bridge to decide "unchanged" (fingerprint, key, stored record), in-process:
    the part of a rerun that grows with the stock (the rest is one interpreter start)."""
    from bridgetwin_core.fleet.inputs import bridge_inputs, code_version, resume_key
    from bridgetwin_core.fleet.step import BridgeJob, BridgeParams, stored_record
    code_version()
    params = BridgeParams()
    t0 = time.perf_counter()
    bridges = bridge_inputs([str(p) for p in inputs])
    hits = sum(stored_record(BridgeJob(b.name, b.path, str(outdir), params,
                                       resume_key(b.path, params))) is not None for b in bridges)
    dt = (time.perf_counter() - t0) / len(bridges)
    assert hits == len(bridges), "the rerun should find every bridge unchanged"
    return dt


def estimate(one: dict, two: dict, skip: float, n: int = 10_000) -> list[str]:
    """10,000 bridges on N workers, from the measured per-bridge wall time of one worker and the
    two-worker efficiency; a cluster of separate machines scales no worse than two processes
    sharing one machine's memory bus."""
    per = one["wall_s"] / one["bridges"]
    eff = min(1.0, one["wall_s"] / two["wall_s"] / 2)
    lines = [f"per bridge: {per:.1f} s wall on one worker; two-worker efficiency {eff:.0%}; "
             f"the resume check {skip * 1000:.0f} ms per bridge",
             "| workers | 10,000 bridges | rerun, all unchanged |", "|---:|---:|---:|"]
    for w in (1, 2, 8, 32, 128):
        t = n * per / (w * (eff if w > 1 else 1.0))
        lines.append(f"| {w} | {t / 3600:.1f} h | {n * skip / 60:.1f} min |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mini", type=int, default=16, help="mini bridges (seeds 0..N-1)")
    ap.add_argument("--presets", nargs="*", default=DEFAULT_PRESETS, help="other presets, seed 0")
    ap.add_argument("--work", default=str(ROOT / "build" / "bench_fleet"))
    ap.add_argument("--json", help="write the figures here as JSON")
    args = ap.parse_args(argv)
    work = Path(args.work)
    t0 = time.perf_counter()
    inputs = generate(work, args.mini, args.presets)
    print(f"{len(inputs)} bridges generated in {time.perf_counter() - t0:.0f} s", flush=True)
    res = {}
    for key, opts in (("workers=1", ["--workers", "1"]), ("workers=2", ["--workers", "2"])):
        out = work / key
        wall = batch(inputs, out, *opts, "--force", log=work / f"{key}.log")
        res[key] = figures(out, wall)
        print(key, json.dumps(res[key]), flush=True)
    out = work / "dask-2"
    res["dask 2 workers"] = figures(out, run_dask(inputs, out, work / "dask.log"))
    print("dask", json.dumps(res["dask 2 workers"]), flush=True)
    rerun = batch(inputs, work / "workers=1", "--workers", "1", log=work / "rerun.log")
    res["rerun"] = figures(work / "workers=1", rerun)
    one = res["workers=1"]
    print("\n| engine | wall | speed-up | mean per bridge | peak MB per bridge (max / median) | failed |")
    print("|---|---:|---:|---:|---:|---:|")
    for key in ("workers=1", "workers=2", "dask 2 workers"):
        r = res[key]
        print(f"| {key} | {r['wall_s']:.0f} s | {one['wall_s'] / r['wall_s']:.2f}x | "
              f"{r['bridge_s_mean']:.1f} s | {r['peak_mb_max']:.0f} / {r['peak_mb_median']:.0f} | "
              f"{r['failed']} |")
    print(f"| rerun (all {res['rerun']['skipped']} skipped) | {rerun:.1f} s | | | | |")
    print()
    skip = resume_check_seconds(inputs, work / "workers=1")
    res["resume_check_s_per_bridge"] = skip
    print("\n".join(estimate(one, res["workers=2"], skip)))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Our C2C distances side by side with CloudCompare's (the peer the paper used).

    python scripts/compare_cloudcompare.py --preset beam-slab --preset curved   # bridge data
    python scripts/compare_cloudcompare.py --preset beam-slab --whole --repeat 3
    python scripts/compare_cloudcompare.py --synthetic 1000000          # 1M x 1M noisy surfaces
    python scripts/compare_cloudcompare.py --compared a.ply --reference b.ply

A preset is generated (``bridgetwin synth``), twinned (``bridgetwin twin``) and its IFC sampled as
``bridgetwin evaluate`` samples it (seed 0); both directions are compared, model->real and
real->model.  For every case: plain nearest neighbour (CC ``-C2C_DIST``), the quadric local model
with the k nearest neighbours (``-MODEL HF KNN k``) and with the paper's 0.3 m sphere (``-MODEL HF
SPHERE r``; ours uses every point in the sphere, as CloudCompare).  Prints the means, the per-point
agreement (share within 0.1 mm, 99.9th percentile and largest difference) and the compute times
(CloudCompare's own "[ComputeDistances] Time" from its log, without file I/O; ours without I/O
too) and their ratio.

``--whole`` times the whole process instead: ``bridgetwin evaluate`` (reading the clusters and the
IFC, sampling it, NN and quadric both ways, the exact point-to-mesh figures, writing nothing)
against the four CloudCompare runs that give the same four C2C distances (NN and quadric, both
ways, each reading the two clouds and saving the result), as wall time of the processes.

With ``--repeat N`` ours and CloudCompare run alternately N times and the fastest time of each is
kept (the machine's load varies from minute to minute).  Exit 1 when a mean differs by more than
``--tolerance``.  Needs the Debian package ``cloudcompare`` (run headless with
QT_QPA_PLATFORM=offscreen).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridgetwin_core.evaluation import PointIndex, nn_distance, quadric_distance  # noqa: E402
from bridgetwin_core.formats.ply import read_ply, write_ply  # noqa: E402
from bridgetwin_core.params import EVALUATION_RADIUS  # noqa: E402


def cloudcompare_available() -> bool:
    return shutil.which("CloudCompare") is not None


def cloudcompare_c2c(compared, reference, *, knn: int | None = None, sphere: float | None = None,
                     octree_level: int = 9, workdir=None, timeout: float = 900):
    """CloudCompare's C2C distances (compared -> reference); returns (distances, CC compute s).

    No local model when neither ``knn`` nor ``sphere`` is given; else ``-MODEL HF`` (quadric).
    """
    own = workdir is None
    wd = Path(tempfile.mkdtemp(prefix="cc_")) if own else Path(workdir)
    try:
        wd.mkdir(parents=True, exist_ok=True)
        os.chmod(wd, 0o700)
        a, b = wd / "compared.ply", wd / "reference.ply"
        write_ply(a, compared)
        write_ply(b, reference)
        cmd = ["CloudCompare", "-SILENT", "-LOG_FILE", str(wd / "log.txt"), "-AUTO_SAVE", "OFF",
               "-C_EXPORT_FMT", "PLY", "-PLY_EXPORT_FMT", "BINARY_LE", "-O", str(a), "-O", str(b),
               "-C2C_DIST", "-OCTREE_LEVEL", str(octree_level)]
        if knn:
            cmd += ["-MODEL", "HF", "KNN", str(int(knn))]
        elif sphere:
            cmd += ["-MODEL", "HF", "SPHERE", repr(float(sphere))]
        cmd += ["-SAVE_CLOUDS", "FILE", f"{wd / 'out_a.ply'} {wd / 'out_b.ply'}"]
        env = dict(os.environ, QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=str(wd))
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
        log = (wd / "log.txt").read_text(errors="replace") if (wd / "log.txt").exists() else ""
        if proc.returncode != 0 or not (wd / "out_a.ply").exists():
            raise RuntimeError(f"CloudCompare failed ({proc.returncode}): {log[-2000:]}{proc.stderr[-2000:]}")
        _, fields = read_ply(wd / "out_a.ply")
        name = next(k for k in fields if k.startswith("scalar_C2C"))
        times = [float(x) for x in re.findall(r"\[ComputeDistances\] Time: ([0-9.]+) s", log)]
        return np.asarray(fields[name], dtype=np.float64), (times[-1] if times else float("nan"))
    finally:
        if own:
            shutil.rmtree(wd, ignore_errors=True)


def ours_c2c(compared, reference, *, knn=None, sphere=None):
    """Our distances and compute time (index build included)."""
    t = time.perf_counter()
    index = PointIndex(reference)
    if knn:
        d = quadric_distance(compared, reference, k=knn, index=index)
    elif sphere:
        d = quadric_distance(compared, reference, radius=sphere, index=index)
    else:
        d = nn_distance(compared, reference, index=index)
    return d, time.perf_counter() - t


def compare(compared, reference, *, knn=None, sphere=None, octree_level=9, repeat: int = 1):
    """One case: a dict with both means, the differences and the times (with ``repeat`` > 1 the
    two run alternately that many times and the fastest time of each is kept: the machine's
    load varies by 3x from minute to minute)."""
    # CloudCompare keeps float32 coordinates: give both sides the same rounded input
    compared = np.asarray(compared, dtype=np.float32).astype(np.float64)
    reference = np.asarray(reference, dtype=np.float32).astype(np.float64)
    t_cc = t_us = np.inf
    for _ in range(max(1, repeat)):
        d_cc, t = cloudcompare_c2c(compared, reference, knn=knn, sphere=sphere,
                                   octree_level=octree_level)
        t_cc = min(t_cc, t)
        d_us, t = ours_c2c(compared, reference, knn=knn, sphere=sphere)
        t_us = min(t_us, t)
    diff = np.abs(d_us - d_cc)
    return {"mode": "NN" if not (knn or sphere) else (f"HF k={knn}" if knn else f"HF r={sphere}"),
            "n": len(compared), "ours_mean": float(d_us.mean()), "cc_mean": float(d_cc.mean()),
            "mean_diff": float(abs(d_us.mean() - d_cc.mean())), "max_abs_diff": float(diff.max()),
            "median_abs_diff": float(np.median(diff)),
            "p99_abs_diff": float(np.percentile(diff, 99)),
            "p999_abs_diff": float(np.percentile(diff, 99.9)),
            "share_within_0.1mm": float(np.mean(diff <= 1e-4)),
            "n_over_1mm": int(np.count_nonzero(diff > 1e-3)), "ours_s": t_us, "cc_s": t_cc,
            "ratio": t_us / t_cc if t_cc > 0 else float("nan"), "ours": d_us, "cc": d_cc}


def synthetic_pair(n: int, seed: int = 0):
    """Two independent noisy scans (sigma 2 mm) of a 40 x 25 m wavy surface: n points each."""
    rng = np.random.default_rng(seed)

    def scan(m):
        x = rng.uniform(0, 40, m)
        y = rng.uniform(0, 25, m)
        z = 0.3 * np.sin(x / 4.0) * np.cos(y / 5.0) + 0.002 * rng.standard_normal(m)
        return np.column_stack([x, y, z])
    return scan(n), scan(n)


def preset_files(preset: str, folder: Path, seed: int = 0) -> tuple[Path, Path]:
    """(cluster folder, IFC) of a synth preset, generated and twinned into ``folder`` once."""
    clusters, ifc = folder / preset, folder / f"{preset}.ifc"
    if not ifc.is_file():
        cli = [sys.executable, "-m", "bridgetwin_core.cli", "-q"]
        subprocess.run(cli + ["synth", preset, "-o", str(clusters), "--seed", str(seed)], check=True)
        subprocess.run(cli + ["twin", str(clusters), "-o", str(ifc)], check=True,
                       stdout=subprocess.DEVNULL)
    return clusters, ifc


def preset_pair(preset: str, folder: Path, seed: int = 0):
    """(real cloud, model points) of a preset: its scan and its twin's IFC sampled with as many
    points, area-weighted, exactly as ``bridgetwin evaluate`` does (local coordinates)."""
    from bridgetwin_core.evaluation.ifc_geometry import triangulate_ifc
    from bridgetwin_core.evaluation.pipeline import model_in_frame
    from bridgetwin_core.geometry import concat_meshes, sample_surface
    from bridgetwin_core.loading import load_clusters
    clusters, ifc = preset_files(preset, folder, seed)
    real = load_clusters(clusters)
    V, F, _ = concat_meshes(model_in_frame(triangulate_ifc(ifc), real.origin))
    pts = real.all_points()
    return pts, sample_surface(V, F, len(pts), seed)


def whole_process(preset: str, folder: Path, *, radius: float = EVALUATION_RADIUS, octree_level: int = 9,
                  repeat: int = 1) -> dict:
    """Wall time of ``bridgetwin evaluate`` on a preset against the four CloudCompare runs that
    compute the same four C2C distances (NN and quadric sphere, both ways) on the same clouds,
    alternately ``repeat`` times, the fastest of each."""
    clusters, ifc = preset_files(preset, folder)
    real, model = preset_pair(preset, folder)
    # CloudCompare keeps float32 coordinates: give it the same rounded input
    real, model = (np.asarray(a, dtype=np.float32).astype(np.float64) for a in (real, model))
    cmd = [sys.executable, "-m", "bridgetwin_core.cli", "-q", "evaluate", str(ifc), "--real",
           str(clusters), "--radius", repr(float(radius))]
    t_us = t_cc = np.inf
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=Path(__file__).resolve().parents[1])
        t_us = min(t_us, time.perf_counter() - t)
        t = time.perf_counter()
        for a, b in ((model, real), (real, model)):
            for kw in ({}, {"sphere": radius}):
                cloudcompare_c2c(a, b, octree_level=octree_level, **kw)
        t_cc = min(t_cc, time.perf_counter() - t)
    return {"preset": preset, "n": len(real), "ours_s": t_us, "cc_s": t_cc, "ratio": t_us / t_cc}


def _row(case, r) -> str:
    """One line of the table: means, per-point |ours - CC| (share within 0.1 mm, 99.9th
    percentile, max), times."""
    return (f"{case:<24} {r['mode']:<10} {r['n']:>8} {r['ours_mean'] * 1000:>9.4f}mm "
            f"{r['cc_mean'] * 1000:>9.4f}mm {r['mean_diff'] * 1000:>7.4f}mm "
            f"{r['share_within_0.1mm'] * 100:>8.3f}% {r['p999_abs_diff'] * 1000:>7.4f}mm "
            f"{r['max_abs_diff'] * 1000:>8.3f}mm {r['ours_s']:>7.2f} {r['cc_s']:>7.2f} "
            f"{r['ratio']:>6.2f}")


def _head() -> str:
    head = (f"{'case':<24} {'mode':<10} {'n':>8} {'ours mean':>11} {'CC mean':>11} {'|diff|':>9} "
            f"{'<=0.1mm':>9} {'p99.9':>9} {'max diff':>10} {'ours s':>7} {'CC s':>7} {'ratio':>6}")
    return head + "\n" + "-" * len(head)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compared", help="PLY cloud compared (receives the distances)")
    ap.add_argument("--reference", help="PLY reference cloud")
    ap.add_argument("--preset", action="append", default=[], help="synth preset (repeatable)")
    ap.add_argument("--synthetic", type=int, metavar="N", help="N x N synthetic noisy surfaces")
    ap.add_argument("--knn", type=int, default=12, help="k of the quadric (default 12; 0 to skip)")
    ap.add_argument("--sphere", type=float, default=EVALUATION_RADIUS,
                    help=f"sphere radius of the quadric, m (default: the paper's {EVALUATION_RADIUS}; "
                         "0 to skip)")
    ap.add_argument("--no-nn", action="store_true", help="skip the plain nearest neighbour")
    ap.add_argument("--whole", action="store_true",
                    help="time the whole process: bridgetwin evaluate against CloudCompare")
    ap.add_argument("--folder", type=Path, default=Path(tempfile.gettempdir()) / "bt_compare_cc",
                    help="where the presets are generated and twinned (reused)")
    ap.add_argument("--octree-level", type=int, default=9)
    ap.add_argument("--tolerance", type=float, default=0.001, help="allowed mean difference, m")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run both this many times, alternately, and keep the fastest times")
    args = ap.parse_args(argv)
    if not cloudcompare_available():
        print("CloudCompare not found: apt-get install -y cloudcompare", file=sys.stderr)
        return 2
    if args.whole:
        if not args.preset:
            ap.error("--whole needs --preset")
        for p in args.preset:
            r = whole_process(p, args.folder, radius=args.sphere or EVALUATION_RADIUS,
                              octree_level=args.octree_level, repeat=args.repeat)
            print(f"{p:<16} {r['n']:>9,} points: bridgetwin evaluate {r['ours_s']:.1f} s, "
                  f"CloudCompare (NN + quadric, both ways) {r['cc_s']:.1f} s, ratio "
                  f"{r['ratio']:.2f}", flush=True)
        return 0
    cases = []
    if args.compared and args.reference:
        a, _ = read_ply(args.compared)
        b, _ = read_ply(args.reference)
        cases.append(("given", a, b))
    for p in args.preset:
        real, model = preset_pair(p, args.folder)
        cases += [(f"{p} model->real", model, real), (f"{p} real->model", real, model)]
    if args.synthetic:
        a, b = synthetic_pair(args.synthetic)
        cases.append((f"synthetic {args.synthetic}", a, b))
    if not cases:
        ap.error("give --compared/--reference, --preset or --synthetic")
    modes = ([] if args.no_nn else [{}]) + ([dict(knn=args.knn)] if args.knn else []) \
        + ([dict(sphere=args.sphere)] if args.sphere else [])
    rows = []
    print(_head())
    for name, a, b in cases:
        for m in modes:
            r = compare(a, b, octree_level=args.octree_level, repeat=args.repeat, **m)
            rows.append((name, r))
            print(_row(name, r), flush=True)
    bad = [(n, r) for n, r in rows if r["mean_diff"] > args.tolerance]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} cases agree within {args.tolerance * 1000:.1f} mm "
          "(mean); time ratio ours/CC: " + ", ".join(f"{r['mode']} {r['ratio']:.2f}" for _, r in rows))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

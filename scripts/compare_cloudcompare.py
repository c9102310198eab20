#!/usr/bin/env python
"""Our C2C distances side by side with CloudCompare's (the peer the paper used).

    python scripts/compare_cloudcompare.py --synthetic 1000000          # 1M x 1M noisy surfaces
    python scripts/compare_cloudcompare.py --compared a.ply --reference b.ply
    python scripts/compare_cloudcompare.py --preset mini                 # real cloud vs truth samples

For every case: plain nearest neighbour (CC ``-C2C_DIST``), the quadric local model with the k
nearest neighbours (``-MODEL HF KNN k``) and with a sphere (``-MODEL HF SPHERE r``; ours then uses
every point in the sphere up to ``--sphere-cap``), both ways where a model cloud exists.  Prints the
means, the largest per-point difference and the compute times (CloudCompare's own "[ComputeDistances]
Time" from its log, without file I/O; ours without I/O too) and their ratio.  The means must agree
within 1 mm.  Needs the Debian package ``cloudcompare`` (runs headless with QT_QPA_PLATFORM=offscreen).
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


def ours_c2c(compared, reference, *, knn=None, sphere=None, sphere_cap=512):
    """Our distances and compute time (index build included)."""
    t = time.perf_counter()
    index = PointIndex(reference)
    if knn:
        d = quadric_distance(compared, reference, k=knn, index=index)
    elif sphere:
        d = quadric_distance(compared, reference, radius=sphere, max_neighbours=sphere_cap,
                             index=index)
    else:
        d = nn_distance(compared, reference, index=index)
    return d, time.perf_counter() - t


def compare(compared, reference, *, knn=None, sphere=None, sphere_cap=512, octree_level=9,
            repeat: int = 1):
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
        d_us, t = ours_c2c(compared, reference, knn=knn, sphere=sphere, sphere_cap=sphere_cap)
        t_us = min(t_us, t)
    diff = np.abs(d_us - d_cc)
    return {"mode": "NN" if not (knn or sphere) else (f"HF k={knn}" if knn else f"HF r={sphere}"),
            "n": len(compared), "ours_mean": float(d_us.mean()), "cc_mean": float(d_cc.mean()),
            "mean_diff": float(abs(d_us.mean() - d_cc.mean())), "max_abs_diff": float(diff.max()),
            "median_abs_diff": float(np.median(diff)), "p99_abs_diff": float(np.percentile(diff, 99)), "ours_s": t_us, "cc_s": t_cc,
            "ratio": t_us / t_cc if t_cc > 0 else float("nan")}


def synthetic_pair(n: int, seed: int = 0):
    """Two independent noisy scans (sigma 2 mm) of a 40 x 25 m wavy surface: n points each."""
    rng = np.random.default_rng(seed)

    def scan(m):
        x = rng.uniform(0, 40, m)
        y = rng.uniform(0, 25, m)
        z = 0.3 * np.sin(x / 4.0) * np.cos(y / 5.0) + 0.002 * rng.standard_normal(m)
        return np.column_stack([x, y, z])
    return scan(n), scan(n)


def preset_pair(preset: str, seed: int = 0):
    """(real cloud, samples of the truth meshes) of a synth preset, local coordinates."""
    from bridgetwin_core import synth
    from bridgetwin_core.evaluation.pipeline import read_truth
    from bridgetwin_core.mesh import concat_meshes
    from bridgetwin_core.evaluation.sampling import sample_surface
    from bridgetwin_core.loading import load_clusters
    out = Path(tempfile.mkdtemp(prefix=f"synth_{preset}_"))
    try:
        synth.generate(preset, out / "clusters", seed=seed)
        real = load_clusters(out / "clusters")
        truth = read_truth(out / "clusters" / "truth", real.origin)
        names = {c.name for c in real.clusters}
        V, F, _ = concat_meshes([(v, f) for nm, v, f in truth if nm in names] or [(v, f) for _, v, f in truth])
        pts = real.all_points()
        return pts, sample_surface(V, F, len(pts), seed)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _row(case, r) -> str:
    """One line of the table: means, per-point |ours - CC| (median, 99th percentile, max), times."""
    return (f"{case:<22} {r['mode']:<10} {r['n']:>8} {r['ours_mean'] * 1000:>9.4f}mm "
            f"{r['cc_mean'] * 1000:>9.4f}mm {r['mean_diff'] * 1000:>7.4f}mm "
            f"{r['median_abs_diff'] * 1000:>7.4f}mm {r['p99_abs_diff'] * 1000:>7.4f}mm "
            f"{r['max_abs_diff'] * 1000:>7.3f}mm {r['ours_s']:>7.2f} {r['cc_s']:>7.2f} "
            f"{r['ratio']:>6.2f}")


def _print(rows):
    head = (f"{'case':<22} {'mode':<10} {'n':>8} {'ours mean':>11} {'CC mean':>11} {'|diff|':>9} "
            f"{'median':>9} {'p99':>9} {'max diff':>9} {'ours s':>7} {'CC s':>7} {'ratio':>6}")
    print(head)
    print("-" * len(head))
    for case, r in rows:
        print(_row(case, r))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compared", help="PLY cloud compared (receives the distances)")
    ap.add_argument("--reference", help="PLY reference cloud")
    ap.add_argument("--preset", action="append", default=[], help="synth preset (repeatable)")
    ap.add_argument("--synthetic", type=int, metavar="N", help="N x N synthetic noisy surfaces")
    ap.add_argument("--knn", type=int, default=12, help="k of the quadric (default 12)")
    ap.add_argument("--sphere", type=float, default=0.05,
                    help="sphere radius of the quadric, m (default 0.05; 0 to skip)")
    ap.add_argument("--sphere-cap", type=int, default=512, help="our cap on sphere neighbours")
    ap.add_argument("--octree-level", type=int, default=9)
    ap.add_argument("--tolerance", type=float, default=0.001, help="allowed mean difference, m")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run both this many times, alternately, and keep the fastest times")
    args = ap.parse_args(argv)
    if not cloudcompare_available():
        print("CloudCompare not found: apt-get install -y cloudcompare", file=sys.stderr)
        return 2
    cases = []
    if args.compared and args.reference:
        a, _ = read_ply(args.compared)
        b, _ = read_ply(args.reference)
        cases.append(("given", a, b))
    for p in args.preset:
        real, model = preset_pair(p)
        cases += [(f"{p} model->real", model, real), (f"{p} real->model", real, model)]
    if args.synthetic:
        a, b = synthetic_pair(args.synthetic)
        cases.append((f"synthetic {args.synthetic}", a, b))
    if not cases:
        ap.error("give --compared/--reference, --preset or --synthetic")
    rows = []
    for name, a, b in cases:
        modes = [dict(), dict(knn=args.knn)]
        if args.sphere:
            modes.append(dict(sphere=args.sphere))
        for m in modes:
            r = compare(a, b, sphere_cap=args.sphere_cap, octree_level=args.octree_level,
                        repeat=args.repeat, **m)
            rows.append((name, r))
            _print([rows[-1]]) if len(rows) == 1 else print(_row(name, r), flush=True)
    bad = [(n, r) for n, r in rows if r["mean_diff"] > args.tolerance]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} cases agree within {args.tolerance * 1000:.1f} mm (mean); "
          f"time ratio ours/CC: " + ", ".join(f"{r['mode']} {r['ratio']:.2f}" for _, r in rows))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""What a person gets from an evaluation: JSON, a Markdown report laid out like the paper's
Tables 7 and 8, a histogram, a coloured PLY CloudCompare opens, and a terminal summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..files import atomic_target, plain, write_bytes_atomic
from ..formats.ply import write_ply
from .metrics import GROSS_DISTANCE, THRESHOLDS

#: CloudCompare's default "Blue > Green > Yellow > Red" scale: positions and RGB in [0, 1].
RAMP_STOPS = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
RAMP_COLOURS = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def colour_ramp(values, vmin: float, vmax: float) -> np.ndarray:
    """Blue-green-yellow-red colours (N, 3), floats in [0, 1], for ``values`` between vmin and vmax
    (clamped; NaN -> grey).  The same ramp as CloudCompare's default scalar-field colour scale."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    span = float(vmax) - float(vmin)
    t = (v - vmin) / span if span > 0 else np.zeros_like(v)
    t = np.clip(t, 0.0, 1.0)
    out = np.column_stack([np.interp(t, RAMP_STOPS, RAMP_COLOURS[:, i]) for i in range(3)])
    out[~np.isfinite(v)] = 0.5
    return out




def write_json(result: dict, path) -> Path:
    """Every figure of ``result`` as indented JSON (NaN written as null), atomically."""
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    return write_bytes_atomic(path, (json.dumps(plain(public), indent=2) + "\n").encode("utf-8"))


def _m(x, digits=3) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _pct(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.1f}%"


def _table8(rows: list[tuple[str, dict]]) -> list[str]:
    """Paper Table 8 layout: columns Auto/Real, Real/Auto per model; rows mean distance and C2C."""
    head = "| (m) | " + " | ".join(f"{n} Auto/Real | {n} Real/Auto" for n, _ in rows) + " |"
    sep = "|---|" + "---|---|" * len(rows)
    mean = "| dist (mean) | " + " | ".join(
        f"{_m(p['model_to_real']['mean'])} | {_m(p['real_to_model']['mean'])}" for _, p in rows) + " |"
    rms = "| RMS | " + " | ".join(
        f"{_m(p['model_to_real']['rms'])} | {_m(p['real_to_model']['rms'])}" for _, p in rows) + " |"
    p95 = "| 95th percentile | " + " | ".join(
        f"{_m(p['model_to_real']['p95'])} | {_m(p['real_to_model']['p95'])}" for _, p in rows) + " |"
    p99 = "| 99th percentile | " + " | ".join(
        f"{_m(p['model_to_real']['p99'])} | {_m(p['real_to_model']['p99'])}" for _, p in rows) + " |"
    mx = "| max | " + " | ".join(
        f"{_m(p['model_to_real']['max'])} | {_m(p['real_to_model']['max'])}" for _, p in rows) + " |"
    far = f"| points beyond {GROSS_DISTANCE:g} m | " + " | ".join(
        f"{p['model_to_real']['n_beyond_1m']} | {p['real_to_model']['n_beyond_1m']}"
        for _, p in rows) + " |"
    c2c = "| C2C | " + " | ".join(f"{_m(p['c2c'])} (max of both) | " for _, p in rows) + " |"
    return [head, sep, mean, rms, p95, p99, mx, far, c2c]


def extremes_line(pair: dict) -> str:
    """The Hausdorff distance of a :func:`~.metrics.c2c_pair` with the robust extremes beside it
    (99th percentiles, points beyond 1 m), so that one stray point does not make the headline."""
    a, b = pair["model_to_real"], pair["real_to_model"]
    return (f"Hausdorff {_cm(pair['hausdorff'])} cm, but 99 % of the points are within "
            f"{_cm(a['p99'])} cm (model->real) / {_cm(b['p99'])} cm (real->model); beyond "
            f"{GROSS_DISTANCE:g} m: {a['n_beyond_1m']} model / {b['n_beyond_1m']} real points")


def _cm(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x * 100:.2f}"


_STATS_HEAD = (f"| (m) | mean | RMS | 95th percentile | 99th percentile | max | "
               f"points beyond {GROSS_DISTANCE:g} m |")
_STATS_SEP = "|---|---|---|---|---|---|---|"


def _stats_row(name: str, s: dict) -> str:
    return (f"| {name} | {_m(s['mean'])} | {_m(s['rms'])} | {_m(s['p95'])} | {_m(s['p99'])} | "
            f"{_m(s['max'])} | {s['n_beyond_1m']} |")


def _table7(rows: list[tuple[str, dict]]) -> list[str]:
    """Paper Table 7 layout: share of model points within 10 / 7.5 / 5 / 2.5 cm."""
    out = ["| | " + " | ".join(f"< {k[:-2]} cm" for k, _ in THRESHOLDS) + " |",
           "|---|" + "---|" * len(THRESHOLDS)]
    for name, pw in rows:
        out.append(f"| {name} | " + " | ".join(_pct(pw.get(k)) for k, _ in THRESHOLDS) + " |")
    return out


def write_report_md(result: dict, path) -> Path:
    """A Markdown report: the paper's Table 8 (C2C both ways, plain and quadric), Table 7 (matched
    percentages), the exact and coverage-aware figures, per label and per component."""
    L = [f"# Evaluation of {Path(result.get('ifc', 'model')).name}", ""]
    inp = result.get("input", {})
    L += [f"- model: `{result.get('ifc')}` ({inp.get('n_elements', '?')} elements, "
          f"{inp.get('n_components', '?')} components, {_m(inp.get('model_area_m2'), 1)} m² surface)",
          f"- real cloud: `{result.get('real')}` ({inp.get('n_real_points', '?')} points); "
          f"{inp.get('n_model_points', '?')} points sampled on the model (area-weighted, seed "
          f"{result.get('parameters', {}).get('seed')})",
          f"- local quadric: {result.get('parameters', {}).get('neighbourhood', '')}", ""]
    L += ["## C2C distances (paper Table 8 layout)", "",
          "Auto/Real = model points against the real cloud, Real/Auto = real points against the "
          "model points; C2C = the larger of the two means (paper Eq. 11-12).", ""]
    L += _table8([("NN", result["c2c_nn"]), ("Quadric", result["c2c_quadric"])])
    L += ["", f"Extremes (quadric): {extremes_line(result['c2c_quadric'])}.",
          f"Extremes (nearest neighbour): {extremes_line(result['c2c_nn'])}.", ""]
    L += ["## Matched points (paper Table 7 layout)", "",
          "Share of the model's points whose quadric C2C distance to the real cloud is below each "
          "threshold.", ""]
    rows = [("Overall", result["pct_within"])]
    rows += [(lab, s["c2c_quadric"]["model_to_real"]["pct_within"])
             for lab, s in result.get("labels", {}).items()]
    L += _table7(rows)
    ex = result.get("exact")
    if ex:
        L += ["", "## Figures that do not mislead", "",
              "- **Real -> model, exact**: every scanned point against the model's triangles "
              "(point-to-triangle distance, no sampling error).",
              f"- **Model -> real, covered surface only**: model points on the part of the surface "
              f"the scan actually sees ({_pct(100 * ex['covered_share'])} of the model area; "
              "hidden faces such as girder tops inside the slab or cap tops under girders "
              "have no scan points and would otherwise count as errors).", "",
              _STATS_HEAD, _STATS_SEP]
        for name, key in (("Real -> model (exact)", "real_to_model_mesh"),
                          ("Model -> real (covered, quadric)", "model_to_real_covered")):
            s = ex[key]
            L.append(_stats_row(name, s))
        L.append(f"| C2C (covered) | {_m(ex['c2c'])} | | | | | |")
    tr = result.get("truth")
    if tr:
        L += ["", "## Against the ground-truth surfaces", "",
              _STATS_HEAD, _STATS_SEP]
        for name, key in (("Real -> truth (scan noise floor)", "real_to_truth"),
                          ("Model -> truth (model accuracy)", "model_to_truth"),
                          ("Truth -> model (completeness)", "truth_to_model")):
            s = tr[key]
            L.append(_stats_row(name, s))
    for title, key in (("Per label", "labels"), ("Per component", "components")):
        groups = result.get(key, {})
        if not groups:
            continue
        L += ["", f"## {title}", "",
              "| | Auto/Real (quadric) | Real/Auto (quadric) | C2C | < 5 cm | real -> model exact | "
              "covered share |", "|---|---|---|---|---|---|---|"]
        for name, s in groups.items():
            q = s["c2c_quadric"]
            ex_s = s.get("real_to_model_mesh", {})
            L.append(f"| {name} | {_m(q['model_to_real']['mean'])} | {_m(q['real_to_model']['mean'])} | "
                     f"{_m(q['c2c'])} | {_pct(q['model_to_real']['pct_within']['5cm'])} | "
                     f"{_m(ex_s.get('mean'))} | {_pct(100 * s.get('covered_share', float('nan')))} |")
    if result.get("warnings"):
        L += ["", "## Warnings", ""] + [f"- {w}" for w in result["warnings"]]
    t = result.get("timings", {})
    if t:
        L += ["", "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items())]
    return write_bytes_atomic(path, ("\n".join(L) + "\n").encode("utf-8"))


def write_histogram_png(distances, path, *, bins: int = 50, vmax: float | None = None,
                        title: str = "C2C distances") -> Path:
    """A histogram of ``distances`` (metres) with bars coloured by the CloudCompare ramp."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.asarray(distances, dtype=np.float64)
    d = d[np.isfinite(d)]
    top = float(vmax) if vmax else (float(np.percentile(d, 99.5)) if d.size else 1.0)
    top = top if top > 0 else 1.0
    counts, edges = np.histogram(np.clip(d, 0, top), bins=bins, range=(0, top))
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.bar(centres, counts, width=np.diff(edges), color=colour_ramp(centres, 0, top),
           edgecolor="black", linewidth=0.3)
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("points")
    ax.set_title(f"{title}: n={d.size}, mean={d.mean() if d.size else float('nan'):.4f} m")
    fig.tight_layout()
    try:
        with atomic_target(path, what="histogram") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path


def write_colored_ply(points, distances, path, *, field: str = "C2C", vmin: float = 0.0,
                      vmax: float | None = None, origin=None) -> Path:
    """The cloud with its distances as a scalar field ``field`` and ramp colours, as binary PLY.

    CloudCompare shows the property as a scalar field; Blender and other viewers show the colours.
    ``origin`` (3,) is added to the points (write global coordinates from a local cloud).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if origin is not None:
        p = p + np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if len(d) != len(p):
        raise ValueError(f"{len(d)} distances for {len(p)} points")
    if vmax is None:
        vmax = float(np.percentile(d[np.isfinite(d)], 99)) if np.isfinite(d).any() else 1.0
    rgb = np.rint(colour_ramp(d, vmin, vmax) * 255).astype(np.uint8)
    return write_ply(path, p, fields={field: d.astype(np.float32)}, colors=rgb,
                     comments=(f"bridgetwin evaluation: {field} distances in metres",))


def format_summary(result: dict) -> str:
    """A few lines for the terminal."""
    q, nn = result["c2c_quadric"], result["c2c_nn"]
    pw = result["pct_within"]
    lines = [f"C2C (quadric, paper method): {q['c2c'] * 100:.2f} cm  "
             f"[model->real {q['model_to_real']['mean'] * 100:.2f} cm, "
             f"real->model {q['real_to_model']['mean'] * 100:.2f} cm]",
             f"C2C (nearest neighbour):     {nn['c2c'] * 100:.2f} cm  "
             f"[model->real {nn['model_to_real']['mean'] * 100:.2f} cm, "
             f"real->model {nn['real_to_model']['mean'] * 100:.2f} cm]",
             f"extremes (quadric): {extremes_line(q)}",
             "model points within 10/7.5/5/2.5 cm: " +
             " / ".join(_pct(pw[k]) for k, _ in THRESHOLDS)]
    ex = result.get("exact")
    if ex:
        lines.append(f"real->model exact: mean {ex['real_to_model_mesh']['mean'] * 100:.2f} cm, "
                     f"p95 {ex['real_to_model_mesh']['p95'] * 100:.2f} cm; model->real on the "
                     f"covered {ex['covered_share'] * 100:.0f}% of the surface: "
                     f"{ex['model_to_real_covered']['mean'] * 100:.2f} cm")
    tr = result.get("truth")
    if tr:
        lines.append(f"vs truth: real {tr['real_to_truth']['mean'] * 100:.2f} cm, model "
                     f"{tr['model_to_truth']['mean'] * 100:.2f} cm, truth->model "
                     f"{tr['truth_to_model']['mean'] * 100:.2f} cm")
    for lab, s in result.get("labels", {}).items():
        lines.append(f"  {lab:<10} C2C {s['c2c_quadric']['c2c'] * 100:6.2f} cm "
                     f"({s['n_model_points']} model / {s['n_real_points']} real points)")
    for w in result.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)

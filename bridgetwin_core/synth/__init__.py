"""Synthetic scanned bridges with exact ground truth.

``generate(preset, outdir, seed=...)`` (``preset`` a preset name or ``"random"``, the randomised
family of :mod:`.family`, whose seed fixes every draw) writes one binary PLY per labelled cluster
(``slab_deck.ply``, ``pier_1.ply``, ``piercap_1.ply``, ``girder_s1_g3.ply``, and other-labelled
``abutment_1.ply`` / ``parapet_n.ply`` the reader skips), the exact closed truth mesh of every
component in ``truth/<same name>.ply`` (same coordinates), and ``metadata.json`` with the preset,
seed, all parameters, the origin and per component the truths the fitters must find.  Everything
except ``metadata.json["timing"]`` is a pure function of (preset, seed).

In memory: :func:`build_bridge` gives the :class:`Bridge` (components with exact meshes),
:func:`scan` its simulated terrestrial-laser-scanner points per component.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import write_bytes_atomic
from ..formats.ply import write_ply
from ..progress import report
from .family import MAX_ATTEMPTS, family_rng, random_spec
from .bridge import (PIER_CLASSES, Bridge, BridgeSpec, Component, PierSpec, ScanSpec, Station,
                     SupportSpec, build)
from .geometry import Mesh
from .presets import Preset, list_presets, preset_names, preset_spec
from .scanner import ScanResult, scan

__all__ = ["Preset", "list_presets", "generate", "build_bridge", "scan", "Bridge", "Component",
           "Mesh", "ScanResult", "BridgeSpec", "PierSpec", "SupportSpec", "ScanSpec", "Station",
           "PIER_CLASSES", "METADATA_FORMAT", "RANDOM"]

METADATA_FORMAT = "bridgetwin-synth/1"
#: The name of the randomised family (not a preset: every seed is a different kind of bridge).
RANDOM = "random"


def _check_preset(preset: str) -> str:
    if not isinstance(preset, str) or preset not in (*preset_names(), RANDOM):
        raise InputError(f"unknown synthetic bridge preset {preset!r}",
                         hint="choose one of: " + ", ".join([*preset_names(), RANDOM]))
    return preset


def build_bridge(preset: str, seed: int = 0) -> Bridge:
    """The preset's bridge for ``seed``: every component as an exact closed mesh, plus stations."""
    _check_preset(preset)
    if preset == RANDOM:
        return _build_random(int(seed))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    spec = preset_spec(preset, rng)
    return build(spec, preset=preset, seed=int(seed), rng=rng)


def _build_random(seed: int) -> Bridge:
    """The family's bridge for ``seed``: the first draw the builder accepts (see :mod:`.family`)."""
    last = None
    for attempt in range(MAX_ATTEMPTS):
        rng = family_rng(seed, attempt)
        spec = random_spec(rng)
        spec.family["attempt"] = attempt
        try:
            return build(spec, preset=RANDOM, seed=seed, rng=rng)
        except ValueError as exc:          # a geometric conflict of this draw: draw again
            last = exc
    raise RuntimeError(f"random bridge {seed}: no valid draw in {MAX_ATTEMPTS} attempts ({last})")


def generate(preset: str, outdir, *, seed: int = 0, progress=None) -> dict:
    """Build, scan and write the preset to ``outdir``; returns the metadata written."""
    _check_preset(preset)
    out = Path(outdir)
    _prepare_outdir(out)
    t0 = time.perf_counter()
    report(progress, f"synth: building {preset}", 0.0)
    bridge = build_bridge(preset, seed)
    report(progress, f"synth: building {preset}", 1.0)
    t1 = time.perf_counter()
    result = scan(bridge, progress=progress)
    t2 = time.perf_counter()
    meta = _metadata(bridge, result)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    n = len(bridge.components)
    for i, c in enumerate(bridge.components):
        report(progress, "synth: writing files", i / n)
        pts = result.points[c.name]
        if len(pts):
            write_ply(out / f"{c.name}.ply", pts + bridge.origin,
                      comments=[f"bridgetwin synth {preset} seed {seed} {c.label} {c.name}"])
        write_ply(out / "truth" / f"{c.name}.ply", c.mesh.vertices + bridge.origin, c.mesh.faces,
                  comments=[f"bridgetwin synth truth {preset} seed {seed} {c.name}"])
    t3 = time.perf_counter()
    total = t3 - t0
    meta["timing"] = {
        "generation_s": round(total, 3), "build_s": round(t1 - t0, 3), "scan_s": round(t2 - t1, 3),
        "write_s": round(t3 - t2, 3),
        "points_per_second": round(meta["n_points"] / total, 1) if total > 0 else None,
        "seconds_per_million_points": round(total / max(meta["n_points"], 1) * 1e6, 2),
    }
    write_bytes_atomic(out / "metadata.json",
                       json.dumps(meta, indent=1, default=_json_default).encode("utf-8"), what="metadata")
    report(progress, "synth: writing files", 1.0)
    return json.loads(json.dumps(meta, default=_json_default))


def _prepare_outdir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError("is a file, not a folder", where=str(out), hint="give a folder for the synthetic bridge")
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "metadata.json"
    if meta.exists():                      # a previous synthetic bridge: remove only what it wrote
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("format") != METADATA_FORMAT:
            raise InputError("holds a metadata.json that is not from bridgetwin synth", where=str(out),
                             hint="choose an empty folder")
        for c in old.get("components", []):
            for key in ("file", "truth"):
                if c.get(key):
                    (out / c[key]).unlink(missing_ok=True)
        meta.unlink()
    elif any(out.glob("*.ply")):
        raise InputError("already holds .ply files", where=str(out),
                         hint="choose an empty folder so that old clusters do not mix with the new ones")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _metadata(bridge: Bridge, result: ScanResult) -> dict:
    spec = bridge.spec
    al = bridge.alignment
    comps = []
    for c in bridge.components:
        n = len(result.points[c.name])
        entry = {
            "name": c.name, "label": c.label, "n_points": n,
            "file": f"{c.name}.ply" if n else None, "truth": f"truth/{c.name}.ply",
            "n_mislabelled": int(result.mislabelled[c.name].sum()),
            "n_mixed_pixels": int(result.mixed[c.name].sum()),
            "truth_volume_m3": round(c.mesh.volume, 6), "truth_area_m2": round(c.mesh.area, 6),
            "truth_faces": int(len(c.mesh.faces)),
        }
        entry.update(c.truth)
        comps.append(entry)
    girders = sorted({c.truth["section"] for c in bridge.components if c.label == "girder"})
    return {
        "format": METADATA_FORMAT,
        "preset": bridge.preset,
        "seed": bridge.seed,
        "kind": spec.kind,
        "coordinates": "cluster and truth files hold global coordinates = local + origin (metres)",
        "origin": [float(v) for v in bridge.origin],
        "parameters": spec.to_dict(),
        "alignment": al.to_dict(),
        "span_lengths": [float(s) for s in spec.spans],
        "support_stations": bridge.supports,
        "skew_deg": spec.skew_deg,
        "ground_z": bridge.ground_z,
        "girder_sections": girders,
        "pier_classes": {c.name: c.truth["pier_class"] for c in bridge.components if c.label == "pier"},
        "n_points": result.n_points,
        "scanner": {
            "model": "spherical depth buffer per station (equal-area grid), range noise along the ray, "
                     "grazing dropout, mixed pixels at depth edges",
            "stations": result.stations,
            "n_samples": result.n_samples,
        },
        "components": comps,
    }

#!/usr/bin/env python
"""Speed and accuracy of twinning on every synth preset.

For each preset: points, twinning time (load + fit, and the IFC write), mean surface distance
model->truth and truth->model per component measured against the exact ground-truth meshes, and
whether every pier class and girder type came out right.  With ``--c2c`` it also runs the paper's
evaluation (C2C both ways, their max and the matched-point percentages, as the paper's Tables 5/7)
and prints that as one Markdown table.

    python scripts/bench.py                    # every preset but 'large'
    python scripts/bench.py --presets mini curved --c2c
    python scripts/bench.py --all --c2c        # 'large' too (about 4 M points)
    python scripts/bench.py --labelled         # from one classified LAS per preset instead
    python scripts/bench.py --validate         # also ifcopenshell.validate --rules on every IFC
    python scripts/bench.py --random 20        # the randomised family, seeds 0-19 (see below)
    python scripts/bench.py --random 20 --seeds 1000   # seeds 1000-1019 (held out while developing)

Generated bridges are cached in build/bench/<preset>-s<seed>/.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from bridgetwin_core import synth  # noqa: E402
from bridgetwin_core.geometry import concat_meshes, point_to_mesh_distance, sample_surface  # noqa: E402
from bridgetwin_core.fit import twin  # noqa: E402
from bridgetwin_core.formats.ply import read_ply_mesh  # noqa: E402
from bridgetwin_core.ifc import write_ifc  # noqa: E402
from bridgetwin_core.kinds import KINDS, LABELS  # noqa: E402
from bridgetwin_core.loading import load_clusters  # noqa: E402
from bridgetwin_core.mesh import extrusion_mesh, loft_mesh  # noqa: E402
from bridgetwin_core.params import DECK, TwinParameters  # noqa: E402

SAMPLES = 20_000          # surface samples per component and direction
DECK_MODE = DECK          # --deck: how write_ifc writes sliced components
JOINT_GAP = 0.005         # how near one Body item's face is to another's to count as a joint face
VALIDATE = False          # --validate: run ifcopenshell's validator with EXPRESS rules on every IFC


def _item_joint_area(element) -> float:
    """Area of the triangles of one item of ``element``'s Body lying on another item of it (the
    internal faces where, say, a wedge mesh meets a sectioned solid), each item triangulated on its
    own by ifcopenshell, in the representation's frame (every item of a Body shares it)."""
    import ifcopenshell.geom
    from bridgetwin_core.evaluation.ifc_geometry import GEOMETRY_LIBRARY, quiet_stdout
    from bridgetwin_core.geometry import triangle_areas
    bodies = [r for r in (element.Representation.Representations if element.Representation else ())
              if r.RepresentationIdentifier == "Body"]
    items = [i for r in bodies for i in r.Items]
    if len(items) < 2:
        return 0.0
    meshes = []
    for item in items:
        try:
            with quiet_stdout():
                shape = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), item,
                                                       geometry_library=GEOMETRY_LIBRARY)
        except RuntimeError:           # an item no kernel builds has no faces to count
            continue
        meshes.append((np.asarray(shape.verts, dtype=np.float64).reshape(-1, 3),
                       np.asarray(shape.faces, dtype=np.int64).reshape(-1, 3)))
    joint = 0.0
    for i, (v, f) in enumerate(meshes):
        others = [m for j, m in enumerate(meshes) if j != i and len(m[1])]
        if len(f) and others:
            ov, of, _ = concat_meshes(others)
            d, t = point_to_mesh_distance(v[f].mean(axis=1), ov, of, return_triangle=True)
            # a kernel approximates a swept item's faces to about a millimetre, so touching items
            # are told by a face against the other's, facing it (a side face that only continues
            # the other item's surface faces the same way)
            facing = np.einsum("ij,ij->i", _unit_normals(v, f), _unit_normals(ov, of[t])) < -0.99
            joint += float(triangle_areas(v, f)[(d < JOINT_GAP) & facing].sum())
    return joint


def _unit_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-300)


def joint_share(ifc_path) -> float:
    """Share (%) of the written model's surface that is joint faces, measured on the file as
    ifcopenshell triangulates it: triangles of one IFC element lying on another element of the same
    component (a slice's cut face on its neighbour's), and triangles of one item of an element's
    Body lying on another item of it (:func:`_item_joint_area`; an element the evaluation measures
    on its Body-FallBack gets those faces added to its surface, since the Body it shows has them)."""
    import ifcopenshell
    from bridgetwin_core.evaluation.ifc_geometry import triangulate_ifc
    from bridgetwin_core.geometry import triangle_areas
    geom = triangulate_ifc(ifc_path)
    ifc = ifcopenshell.open(str(ifc_path))
    total = joint = 0.0
    for e in geom.elements:
        areas = triangle_areas(e.vertices, e.faces)
        total += float(areas.sum())
        others = [(o.vertices, o.faces) for o in geom.elements
                  if o.component_guid == e.component_guid and o.guid != e.guid]
        if others:
            ov, of, _ = concat_meshes(others)
            d = point_to_mesh_distance(e.vertices[e.faces].mean(axis=1), ov, of)
            joint += float(areas[d < 1e-4].sum())
        el = ifc.by_guid(e.guid)
        inner = _item_joint_area(el)
        joint += inner
        if any(r.RepresentationIdentifier == "Body-FallBack" for r in el.Representation.Representations):
            total += inner
    return 100.0 * joint / max(total, 1e-12)


def validation_issues(ifc_path) -> list[str]:
    """What ``python -m ifcopenshell.validate --rules`` reports on the file (schema and EXPRESS
    WHERE rules; empty when it passes)."""
    import ifcopenshell.validate
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(ifc_path), log, express_rules=True)
    return [str(s.get("message", s)) if isinstance(s, dict) else str(s) for s in log.statements]


def bridge_dir(preset: str, seed: int, cache: Path) -> Path:
    d = cache / f"{preset}-s{seed}"
    meta = d / "metadata.json"
    if meta.exists():
        m = json.loads(meta.read_text())
        if m.get("preset") == preset and m.get("seed") == seed:
            return d
    t0 = time.perf_counter()
    m = synth.generate(preset, d, seed=seed)
    print(f"  generated {preset}: {m['n_points']:,} points in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    return d


def exterior_mesh(element) -> tuple[np.ndarray, np.ndarray]:
    """The element's mesh without the cut faces between consecutive slices (they lie inside the
    component, so they are no part of its surface): every slice's start cap but the first one's and
    every end cap but the last one's are dropped.  An element written as one solid (its loft) has
    no cut faces."""
    if element.body is not None and DECK_MODE == "sectioned":
        return loft_mesh(element.body)
    verts, faces, offset = [], [], 0
    n = len(element.solids)
    for i, ext in enumerate(element.solids):
        v, f = extrusion_mesh(ext)
        if n > 1:
            tri = v[f]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
            along = normal @ ext.z_axis
            height = (tri.mean(axis=1) - ext.origin) @ ext.z_axis
            cap = np.abs(along) > 0.999
            start = cap & (height < 0.5 * (ext.sweep @ ext.z_axis))
            drop = (start & (i > 0)) | (cap & ~start & (i < n - 1))
            f = f[~drop]
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def surface_distances(model_vf, truth_vf, seed: int = 0) -> tuple[float, float]:
    """Mean distance model surface -> truth surface and truth surface -> model surface (metres)."""
    (mv, mf), (tv, tf) = model_vf, truth_vf
    m_pts = sample_surface(mv, mf, SAMPLES, seed=seed)
    t_pts = sample_surface(tv, tf, SAMPLES, seed=seed + 1)
    return (float(point_to_mesh_distance(m_pts, tv, tf).mean()),
            float(point_to_mesh_distance(t_pts, mv, mf).mean()))


def truth_c2c(d: Path, meta: dict, clusters, seed: int) -> tuple[float, float]:
    """The paper's C2C of the exact ground truth itself against the scan ("GT/Real", "Real/GT"):
    what a perfect model scores by the paper's metric on this scan."""
    from bridgetwin_core.evaluation.quadric import quadric_distance
    names = {c.name for c in clusters}
    meshes = [read_ply_mesh(d / c["truth"]) for c in meta["components"] if c["name"] in names]
    V, F, _ = concat_meshes(meshes)
    V = V - clusters.origin
    real = clusters.all_points()
    samples = sample_surface(V, F, len(real), seed=seed)
    return (float(quadric_distance(samples, real).mean()), float(quadric_distance(real, samples).mean()))


def pset_value(element, key):
    for props in element.psets.values():
        if key in props:
            return props[key]
    return None


#: LAS classes of the one classified cloud that ``--labelled`` writes (the kinds' LAS 1.4 user classes).
LABEL_CODES = {k.label: k.las_class for k in KINDS.values()}


def classified_cloud(d: Path, folder) -> Path:
    """The preset's clusters ``folder`` (loaded from ``d``) as one classified LAS file, cached
    next to them: the way a segmented scan arrives, every labelled point, classes
    :data:`LABEL_CODES`."""
    path = d / "classified.las"
    if path.exists():
        return path
    import laspy
    xyz = np.concatenate([c.points for c in folder.clusters]) + folder.origin
    header = laspy.LasHeader(point_format=6, version="1.4")    # 8-bit classes (64-255: user)
    header.scales, header.offsets = [0.0001] * 3, np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.classification = np.concatenate([np.full(c.n_points, LABEL_CODES[c.label], dtype=np.uint8)
                                         for c in folder.clusters])
    las.write(path)
    return path


def _folder_names(clusters, folder) -> dict[str, str]:
    """For clusters loaded from the classified cloud: the cluster of ``folder`` (and so the
    truth) most of each one's points come from."""
    from scipy.spatial import cKDTree
    owner = np.concatenate([np.full(c.n_points, i) for i, c in enumerate(folder.clusters)])
    tree = cKDTree(np.concatenate([c.points for c in folder.clusters]) + folder.origin)
    names = {}
    for c in clusters.clusters:
        _, j = tree.query(c.points[::max(1, c.n_points // 2000)] + clusters.origin)
        names[c.name] = folder.clusters[int(np.bincount(owner[j]).argmax())].name
    return names


def bench_preset(preset: str, seed: int, cache: Path, c2c: bool, labelled: bool = False) -> dict:
    d = bridge_dir(preset, seed, cache)
    meta = json.loads((d / "metadata.json").read_text())
    truth_by_name = {c["name"]: c for c in meta["components"]}

    folder = load_clusters(d) if labelled else None
    source = classified_cloud(d, folder) if labelled else d
    t0 = time.perf_counter()
    clusters = (load_clusters(source, labels={str(v): k for k, v in LABEL_CODES.items()})
                if labelled else load_clusters(d))
    t_load = time.perf_counter() - t0
    folder_name = _folder_names(clusters, folder) if labelled else {}
    model = twin(clusters, TwinParameters(seed=seed))
    t_fit = time.perf_counter() - t0 - t_load
    with tempfile.TemporaryDirectory() as tmp:
        ifc_path = Path(tmp) / f"{preset}.ifc"
        t1 = time.perf_counter()
        write_ifc(model, ifc_path, deck=DECK_MODE)
        t_ifc = time.perf_counter() - t1
        joints = joint_share(ifc_path)
        issues = validation_issues(ifc_path) if VALIDATE else None
        evaluation = None
        if c2c:
            from bridgetwin_core.evaluation import evaluate
            t2 = time.perf_counter()
            evaluation = evaluate(ifc_path, clusters, seed=seed)
            evaluation["_time_s"] = time.perf_counter() - t2
            evaluation["_truth_c2c"] = truth_c2c(d, meta, clusters, seed)

    rows, wrong = [], []
    for e in model.elements:
        truth = truth_by_name.get(folder_name.get(e.cluster, e.cluster))
        if truth is None:
            continue
        tv, tf = read_ply_mesh(d / truth["truth"])
        tv = tv - clusters.origin
        m2t, t2m = surface_distances(exterior_mesh(e), (tv, tf), seed=seed)
        expect = got = None
        if e.kind == "pier":
            expect, got = truth.get("pier_class"), pset_value(e, "ShapeClass")
        elif e.kind == "girder":
            # a variant is named after the section it is a variant of (caches written before
            # the truth said so name it after the family's section nearest its depth)
            expect, got = truth.get("variant_of") or truth.get("section"), pset_value(e, "GirderType")
        if expect is not None and str(expect).lower() != str(got).lower():
            wrong.append(f"{e.name}: {got} (truth {expect})")
        rows.append(dict(name=e.name, kind=e.kind, m2t=m2t, t2m=t2m, expect=expect, got=got))

    n = clusters.n_points
    m2t_all = np.array([r["m2t"] for r in rows])
    t2m_all = np.array([r["t2m"] for r in rows])
    return dict(preset=preset, points=n, t_load=t_load, t_fit=t_fit, t_ifc=t_ifc, joints=joints, issues=issues,
                s_per_mpt=(t_load + t_fit) / n * 1e6, rows=rows, wrong=wrong,
                m2t_mean=float(m2t_all.mean()), m2t_max=float(m2t_all.max()),
                t2m_mean=float(t2m_all.mean()), t2m_max=float(t2m_all.max()),
                n_piers=sum(r["kind"] == "pier" for r in rows),
                n_girders=sum(r["kind"] == "girder" for r in rows), evaluation=evaluation)


def print_components(res: dict) -> None:
    print(f"\n### {res['preset']}  ({res['points']:,} points)\n")
    print("| component | kind | model->truth mean (mm) | truth->model mean (mm) | class/type | right |")
    print("|---|---|---:|---:|---|---|")
    for r in res["rows"]:
        ok = "" if r["expect"] is None else ("yes" if str(r["expect"]).lower() == str(r["got"]).lower() else "NO")
        ct = "" if r["expect"] is None else f"{r['got']} (truth {r['expect']})"
        print(f"| {r['name']} | {r['kind']} | {r['m2t'] * 1e3:.1f} | {r['t2m'] * 1e3:.1f} | {ct} | {ok} |")


def print_summary(results: list[dict]) -> None:
    print("\n## Twinning: speed and accuracy against the exact truth\n")
    print("| preset | points | load+fit (s) | s per M points | IFC write (s) | model->truth mean / worst component (mm) "
          "| truth->model mean / worst (mm) | piers right | girders right | joint faces (% of surface) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        wp = sum(1 for w in r["wrong"] if "pier" in w)
        wg = len(r["wrong"]) - wp
        print(f"| {r['preset']} | {r['points']:,} | {r['t_load'] + r['t_fit']:.2f} | {r['s_per_mpt']:.2f} "
              f"| {r['t_ifc']:.2f} | {r['m2t_mean'] * 1e3:.1f} / {r['m2t_max'] * 1e3:.1f} "
              f"| {r['t2m_mean'] * 1e3:.1f} / {r['t2m_max'] * 1e3:.1f} "
              f"| {r['n_piers'] - wp}/{r['n_piers']} | {r['n_girders'] - wg}/{r['n_girders']} "
              f"| {r['joints']:.1f} |")
    for r in results:
        for w in r["wrong"]:
            print(f"- {r['preset']}: wrong {w}")
    print_validation(results)


def print_validation(results: list[dict]) -> None:
    """With --validate: one line per bridge, whether its IFC passes ifcopenshell.validate --rules."""
    checked = [r for r in results if r.get("issues") is not None]
    if not checked:
        return
    print(f"\nifcopenshell.validate --rules: {sum(not r['issues'] for r in checked)}/{len(checked)} pass")
    for r in checked:
        name = f"seed {r['seed']}" if "seed" in r else r["preset"]
        print(f"- {name}: " + (f"{len(r['issues'])} issue(s), first: {r['issues'][0][:200]}"
                               if r["issues"] else "passes"))


def print_paper_table(results: list[dict]) -> None:
    rows = [r for r in results if r["evaluation"]]
    if not rows:
        return
    print("\n## The paper's Table 5/7 layout (C2C with the local quadric model, 0.3 m)\n")
    print("| preset | twinning (s) | Auto/Real (cm) | Real/Auto (cm) | C2C (cm) | NN C2C (cm) "
          "| < 10 cm | < 7.5 cm | < 5 cm | < 2.5 cm | real->model exact (cm) | model->real on covered surface (cm, share) "
          "| GT/Real, Real/GT (cm) | evaluation (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ev = r["evaluation"]
        q, nn, pct = ev["c2c_quadric"], ev["c2c_nn"], ev["pct_within"]
        exact = ev["exact"]["real_to_model_mesh"]["mean"]
        cov = ev["exact"]["model_to_real_covered"]["mean"]
        print(f"| {r['preset']} | {r['t_load'] + r['t_fit']:.2f} | {q['model_to_real']['mean'] * 100:.2f} "
              f"| {q['real_to_model']['mean'] * 100:.2f} | {q['c2c'] * 100:.2f} | {nn['c2c'] * 100:.2f} "
              f"| {pct['10cm']:.1f}% | {pct['7.5cm']:.1f}% | {pct['5cm']:.1f}% | {pct['2.5cm']:.1f}% "
              f"| {exact * 100:.2f} | {cov * 100:.2f} ({ev['exact']['covered_share'] * 100:.0f}%) "
              f"| {ev['_truth_c2c'][0] * 100:.2f}, {ev['_truth_c2c'][1] * 100:.2f} | {ev['_time_s']:.1f} |")
    print("\nAuto = the fitted model, Real = the scan, GT = the exact ground-truth meshes (what a perfect "
          "model scores by the paper's metric: its hidden faces are far from every scanned point).")


# =========================================================================== the random family
# ``--random N``: N bridges of the randomised family (synth.RANDOM), seeds from ``--seeds``.
# Seeds 0-49 are the development set; 1000 and up are held out (score them once, at the end).

WITHIN = 0.01             # the goal: components within 1 cm mean model->truth
WORST = 0.05              # and none over 5 cm
MOVE = 0.002              # stability: no element moves by more than 2 mm


def _perturbed(clusters, how: str, seed: int):
    """``clusters`` with every point moved by 1e-9 m, or each cluster's order permuted, or 1 % of
    each cluster's points dropped at random."""
    from bridgetwin_core.clusters import Cluster, ClusterSet
    rng = np.random.default_rng(seed)
    out = []
    for c in clusters.clusters:
        p = c.points
        if how == "move":
            d = rng.normal(size=p.shape)
            p = p + 1e-9 * d / np.linalg.norm(d, axis=1, keepdims=True)
        elif how == "permute":
            p = p[rng.permutation(len(p))]
        else:
            p = p[rng.random(len(p)) >= 0.01]
        out.append(Cluster(c.label, c.name, p, c.source))
    return ClusterSet(out, origin=clusters.origin, units=clusters.units, source=clusters.source,
                      skipped=clusters.skipped, warnings=list(clusters.warnings))


def _element_state(e) -> tuple:
    return (tuple(sorted(set(e.flags))), pset_value(e, "ShapeClass"), pset_value(e, "GirderType"))


def _movement(a, b, seed: int) -> float:
    """The largest distance between two fits of one element (metres), sampled both ways."""
    (av, af), (bv, bf) = exterior_mesh(a), exterior_mesh(b)
    pa = sample_surface(av, af, 4000, seed=seed)
    pb = sample_surface(bv, bf, 4000, seed=seed + 1)
    return float(max(point_to_mesh_distance(pa, bv, bf).max(), point_to_mesh_distance(pb, av, af).max()))


def stability(d: Path, seed: int) -> list[dict]:
    """Twin the bridge in ``d`` as read and three times slightly changed; per change and element,
    how far it moved and whether its flags, class or type changed."""
    clusters = load_clusters(d)
    base = {e.name: e for e in twin(clusters, TwinParameters(seed=seed)).elements}
    out = []
    for how in ("move", "permute", "drop"):
        other = {e.name: e for e in twin(_perturbed(clusters, how, seed), TwinParameters(seed=seed)).elements}
        for name, e in base.items():
            o = other.get(name)
            if o is None:
                out.append(dict(seed=seed, change=how, element=name, move=np.inf, changed="missing"))
                continue
            sa, sb = _element_state(e), _element_state(o)
            what = [k for k, x, y in zip(("flags", "class", "type"), sa, sb) if x != y]
            out.append(dict(seed=seed, change=how, element=name, move=_movement(e, o, seed),
                            changed=", ".join(what)))
    return out


def bench_random(seed: int, cache: Path) -> dict:
    """One random bridge: bench_preset's figures plus, per component with a truth, its label,
    whether its girder section is an exact catalogue one, and the components with no element."""
    d = bridge_dir(synth.RANDOM, seed, cache)
    meta = json.loads((d / "metadata.json").read_text())
    truth = {c["name"]: c for c in meta["components"]}
    try:
        res = bench_preset(synth.RANDOM, seed, cache, c2c=False)
    except Exception as exc:                        # a failed twin is a result, not a crash
        return dict(seed=seed, error=f"{type(exc).__name__}: {exc}", rows=[], points=meta["n_points"])
    for r in res["rows"]:
        r["exact"] = truth[r["name"]].get("exact", True)
    fitted = {r["name"] for r in res["rows"]}
    res["missing"] = [c["name"] for c in meta["components"]
                      if c["label"] in LABELS and c["name"] not in fitted]
    res["seed"] = seed
    return res


def _pcts(x: np.ndarray) -> str:
    if not len(x):
        return "| - | - | - | - |"
    q = np.percentile(x, [50, 90, 95]) * 1e3
    return f"| {q[0]:.1f} | {q[1]:.1f} | {q[2]:.1f} | {x.max() * 1e3:.1f} |"


def print_random(results: list[dict], stab: list[dict]) -> None:
    rows = [dict(r, seed=res["seed"]) for res in results for r in res["rows"]]
    print(f"\n## Random family: {len(results)} bridges, seeds {results[0]['seed']}-{results[-1]['seed']}\n")
    print("| label | components | median (mm) | p90 (mm) | p95 (mm) | max (mm) | within 1 cm | over 5 cm |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for label in (*LABELS, "all"):
        x = np.array([r["m2t"] for r in rows if label == "all" or r["kind"] == label])
        if not len(x):
            continue
        print(f"| {label} | {len(x)} {_pcts(x)} {np.mean(x <= WITHIN) * 100:.1f} % | {int(np.sum(x > WORST))} |")
    piers = [r for r in rows if r["kind"] == "pier" and r["expect"] is not None]
    girders = [r for r in rows if r["kind"] == "girder" and r["expect"] is not None]
    exact = [r for r in girders if r["exact"]]

    def acc(rs):
        ok = sum(str(r["expect"]).lower() == str(r["got"]).lower() for r in rs)
        return f"{ok}/{len(rs)} ({ok / len(rs) * 100:.1f} %)" if rs else "-"
    print(f"\npier classes right: {acc(piers)}; girder types right: {acc(girders)} "
          f"(exact catalogue sections {acc(exact)}, variants {acc([r for r in girders if not r['exact']])})")
    n = sum(res.get("points", 0) for res in results if "t_fit" in res)
    t = sum(res["t_load"] + res["t_fit"] for res in results if "t_fit" in res)
    per = [res["s_per_mpt"] for res in results if "s_per_mpt" in res]
    if per:
        print(f"time: {t:.1f} s for {n / 1e6:.2f} M points = {t / max(n, 1) * 1e6:.2f} s per million points "
              f"(per bridge median {np.median(per):.2f}, max {max(per):.2f}; shared machine, noisy)")
    print("\nfailures (seed, component, what):")
    for res in results:
        if res.get("error"):
            print(f"- seed {res['seed']}: twin failed: {res['error']}")
        for name in res.get("missing", []):
            print(f"- seed {res['seed']}, {name}: no element (unscanned or not fitted)")
    for r in rows:
        what = []
        if r["m2t"] > WITHIN:
            what.append(f"model->truth {r['m2t'] * 1e3:.1f} mm")
        if r["expect"] is not None and str(r["expect"]).lower() != str(r["got"]).lower():
            what.append(f"{r['got']} (truth {r['expect']}{'' if r['exact'] else ', a variant'})")
        if what:
            print(f"- seed {r['seed']}, {r['name']}: " + "; ".join(what))
    print_validation(results)
    if stab:
        moved = [s for s in stab if s["move"] > MOVE or s["changed"]]
        worst = max(s["move"] for s in stab)
        seeds = sorted({s["seed"] for s in stab})
        print(f"\nstability over seeds {seeds} (1e-9 m moves, permuted order, 1 % dropped): "
              f"{len(stab)} element fits, worst move {worst * 1e3:.2f} mm, "
              f"{len(moved)} moved > {MOVE * 1e3:.0f} mm or changed flags/class/type")
        for s in moved:
            print(f"- seed {s['seed']}, {s['change']}, {s['element']}: moved {s['move'] * 1e3:.2f} mm"
                  + (f", changed {s['changed']}" if s["changed"] else ""))


def run_random(args) -> int:
    seeds = list(args.seeds) if args.seeds and len(args.seeds) > 1 else \
        list(range(args.seeds[0] if args.seeds else 0, (args.seeds[0] if args.seeds else 0) + args.random))
    results, stab = [], []
    for i, seed in enumerate(seeds):
        print(f"bench: random seed {seed} ({i + 1}/{len(seeds)}) ...", file=sys.stderr, flush=True)
        results.append(bench_random(seed, args.cache))
        if i < args.stability and not results[-1].get("error"):
            stab.extend(stability(bridge_dir(synth.RANDOM, seed, args.cache), seed))
    print_random(results, stab)
    if args.json:
        args.json.write_text(json.dumps(dict(results=results, stability=stab), indent=1, default=float))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="*", help="presets to run (default: all but 'large')")
    ap.add_argument("--all", action="store_true", help="include the ~4 M point 'large' preset")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--c2c", action="store_true", help="also run the paper's C2C evaluation")
    ap.add_argument("--components", action="store_true", help="print the per-component tables")
    ap.add_argument("--labelled", action="store_true",
                    help="twin each preset from one classified LAS cloud instead of its cluster "
                         "folder (instances found by the loader)")
    ap.add_argument("--cache", type=Path, default=ROOT / "build" / "bench")
    ap.add_argument("--deck", default=DECK, choices=("sectioned", "slices"),
                    help="write sliced components as one solid (default) or as the paper's slices")
    ap.add_argument("--validate", action="store_true",
                    help="run ifcopenshell.validate with EXPRESS rules on every preset's IFC (slow)")
    ap.add_argument("--json", type=Path, help="write all figures as JSON")
    ap.add_argument("--random", type=int, metavar="N", help="bench N bridges of the random family")
    ap.add_argument("--seeds", type=int, nargs="*", help="with --random: the first seed (one value, "
                    "default 0) or the list of seeds")
    ap.add_argument("--stability", type=int, default=5, metavar="K",
                    help="with --random: test stability on the first K seeds (default 5)")
    args = ap.parse_args(argv)
    global DECK_MODE, VALIDATE
    DECK_MODE, VALIDATE = args.deck, args.validate
    if args.random:
        return run_random(args)
    names = args.presets or [p.name for p in synth.list_presets() if args.all or p.name != "large"]
    results = []
    for name in names:
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        res = bench_preset(name, args.seed, args.cache, args.c2c, args.labelled)
        results.append(res)
        if args.components:
            print_components(res)
    print_summary(results)
    print_paper_table(results)
    if args.json:
        for r in results:                          # the arrays behind the pictures stay out
            if r["evaluation"]:
                r["evaluation"] = {k: v for k, v in r["evaluation"].items() if not k.startswith("_") or k in ("_time_s", "_truth_c2c")}
        args.json.write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""evaluate(): an IFC model against the real cloud, the paper's way and the way that does not
mislead.

The paper (Lu & Brilakis, section 4.3) samples the model's surfaces with as many random points as
the real cloud has and compares the two clouds with CloudCompare's C2C and a local quadric model,
both ways; C2C is the larger of the two mean distances.  We compute exactly that (``c2c_quadric``,
and ``c2c_nn`` without the local model), and beside it two figures that do not mislead:

* **real -> model, exact**: every scanned point against the model's triangles.  It has no sampling
  error (NN to sampled model points adds about half the sample spacing) and is what a surveyor
  means by "how far is the scan from the model".
* **model -> real on the covered surface**: the paper's model->real direction punishes a complete
  model.  A twin has faces no scanner can see -- girder tops buried in the slab, pier-cap tops
  under the girders, the slab's underside between girders in shadow, pier bottoms in the ground --
  and every sample on them is "far from the scan" although the model is right there.  We keep only
  the model surface the scan covers: model samples within ``coverage_radius`` of the foot point
  (closest model point) of some scanned point.  Foot points lie on the model wherever the model is,
  so this does not favour a model that is off; the covered share of the model area is reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..clusters import ClusterSet
from ..errors import InputError
from ..progress import report
from ..geometry.distance import MeshDistance
from ..geometry.mesh import concat_meshes
from ..geometry.sampling import sample_surface, triangle_areas
from .neighbours import PointIndex, nn_distance
from ..params import EVALUATION_RADIUS
from .quadric import quadric_distance
from .ifc_geometry import IfcGeometry, triangulate_ifc
from .metrics import c2c_pair, distance_stats


def model_in_frame(geom: IfcGeometry, origin) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each element's (vertices, faces) in the cloud's local frame:
    ``map_conversion(model_local) - origin``."""
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    out = []
    mc = geom.map_conversion
    for e in geom.elements:
        v = e.vertices
        if mc.present:
            v = mc.apply(v / geom.unit_scale)
        out.append((v - origin, e.faces))
    return out


def _bbox(p):
    return p.min(axis=0), p.max(axis=0)


def _overlap(a, b, tol) -> bool:
    return bool(np.all(a[0] - tol <= b[1]) and np.all(b[0] - tol <= a[1]))


def check_overlap(model_v: np.ndarray, real_p: np.ndarray, *, ifc_path="", geom=None, origin=None):
    """Raise InputError when the model and the cloud do not overlap or differ wildly in size."""
    mb, rb = _bbox(model_v), _bbox(real_p)
    md = float(np.linalg.norm(mb[1] - mb[0]))
    rd = float(np.linalg.norm(rb[1] - rb[0]))
    tol = 0.1 * max(md, rd) + 1.0
    ratio = md / rd if rd > 0 else np.inf
    if _overlap(mb, rb, tol) and 0.2 < ratio < 5:
        return
    hints = []
    if not 0.2 < ratio < 5:
        hints.append(f"the model is {ratio:.3g} times the size of the cloud: probably a different "
                     "length unit (check the cloud's --units and the IFC's IfcSIUnit)")
    if geom is not None and origin is not None and np.any(origin != 0) and geom.map_conversion.present:
        raw = np.concatenate([e.vertices for e in geom.elements])
        if _overlap(_bbox(raw), rb, tol):
            hints.append("the model overlaps the cloud without its IfcMapConversion: probably a "
                         "different origin")
    if geom is not None and not geom.map_conversion.present and np.any(origin != 0):
        hints.append(f"the IFC has no IfcMapConversion but the cloud was shifted by "
                     f"{np.round(origin, 3).tolist()}: probably a different origin")
    if not hints:
        hints.append("probably a different origin or unit")
    raise InputError(
        f"the model (box {np.round(mb[0], 2).tolist()} - {np.round(mb[1], 2).tolist()}) and the "
        f"real cloud (box {np.round(rb[0], 2).tolist()} - {np.round(rb[1], 2).tolist()}, local "
        f"coordinates) do not overlap", where=str(ifc_path), hint="; ".join(hints))


def read_truth(truth_dir, origin) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Ground-truth meshes DIR/*.ply (global coordinates) -> [(name, V local, F)]."""
    from ..formats.ply import read_ply_mesh
    d = Path(truth_dir)
    if not d.is_dir():
        raise InputError("ground-truth folder not found", where=str(d),
                         hint="give the folder of *.ply truth meshes (synth writes DIR/truth)")
    out = []
    for p in sorted(d.glob("*.ply")):
        V, F = read_ply_mesh(p)
        if len(F):
            out.append((p.stem, V - np.asarray(origin, dtype=np.float64), F))
    if not out:
        raise InputError("no triangle mesh (*.ply with faces) in the ground-truth folder", where=str(d))
    return out


@dataclass
class ModelSurface:
    """The IFC model's triangles in the cloud's local frame, with their components.

    ``V`` (n, 3) float64 m, ``F`` (m, 3) int64; ``face_comp`` (m,) index into ``comps`` (the
    component names, sorted) of each face; ``el_comp`` (elements,) the same per element;
    ``comp_label`` component -> label; ``area`` (m,) triangle areas (m2)."""

    geom: IfcGeometry
    V: np.ndarray
    F: np.ndarray
    comps: list[str]
    comp_label: dict[str, str]
    el_comp: np.ndarray
    face_comp: np.ndarray
    area: np.ndarray


@dataclass
class CloudDistances:
    """Both ways between the real cloud (``n`` points) and as many model samples (float64 m).

    ``samples`` (n, 3) on the model and ``s_comp`` their components; ``m2r_nn`` / ``m2r_q``
    model->real nearest-neighbour / quadric; ``r2m_nn`` / ``r2m_q`` real->model and ``r_comp`` the
    component of each real point's nearest sample; ``r2m_mesh`` real->model exact and
    ``r_comp_mesh`` the component of its closest triangle; ``covered`` (n,) bool: samples on the
    surface the scan covers; ``mesh``: the model's :class:`MeshDistance`."""

    samples: np.ndarray
    s_comp: np.ndarray
    m2r_nn: np.ndarray
    r2m_nn: np.ndarray
    r_comp: np.ndarray
    m2r_q: np.ndarray
    r2m_q: np.ndarray
    r2m_mesh: np.ndarray
    r_comp_mesh: np.ndarray
    covered: np.ndarray
    mesh: MeshDistance


def _model_surface(ifc_path, real: ClusterSet, real_p: np.ndarray, progress) -> ModelSurface:
    """Triangulate the IFC, move it into the cloud's frame and check that the two overlap."""
    geom = triangulate_ifc(ifc_path, progress=progress)
    V, F, face_el = concat_meshes(model_in_frame(geom, real.origin))
    check_overlap(V, real_p, ifc_path=ifc_path, geom=geom, origin=real.origin)
    comps = sorted({e.component for e in geom.elements})
    comp_index = {c: i for i, c in enumerate(comps)}
    el_comp = np.array([comp_index[e.component] for e in geom.elements])
    comp_label = {}
    for e in geom.elements:
        comp_label.setdefault(e.component, e.label)
    return ModelSurface(geom=geom, V=V, F=F, comps=comps, comp_label=comp_label, el_comp=el_comp,
                        face_comp=el_comp[face_el], area=triangle_areas(V, F))


def _cloud_distances(model: ModelSurface, real_p: np.ndarray, *, radius: float, seed: int,
                     coverage_radius: float, progress, t: dict) -> CloudDistances:
    """Sample the model (as many points as the cloud) and measure every distance both ways;
    seconds per stage into ``t``."""
    t1 = time.perf_counter()
    samples, s_face = sample_surface(model.V, model.F, len(real_p), seed, return_faces=True)
    s_comp = model.face_comp[s_face]
    report(progress, "sampling the model", 1.0)
    index_real = PointIndex(real_p)
    index_model = PointIndex(samples)
    m2r_nn, m_nearest = nn_distance(samples, None, index=index_real, return_index=True)
    r2m_nn, r_nearest = nn_distance(real_p, None, index=index_model, return_index=True)
    t["nearest_neighbour"] = time.perf_counter() - t1

    t1 = time.perf_counter()
    m2r_q = quadric_distance(samples, real_p, radius=radius, index=index_real,
                             nearest=(m2r_nn, m_nearest), progress=progress,
                             stage="quadric model->real")
    r2m_q = quadric_distance(real_p, samples, radius=radius, index=index_model,
                             nearest=(r2m_nn, r_nearest), progress=progress,
                             stage="quadric real->model")
    t["quadric"] = time.perf_counter() - t1

    t1 = time.perf_counter()
    md = MeshDistance(model.V, model.F)
    r2m_mesh, r_tri, foot = md.closest(real_p, progress=progress, stage="real->model exact")
    covered = PointIndex(foot).nearest(samples, max_distance=coverage_radius)[0] < np.inf
    t["exact"] = time.perf_counter() - t1
    return CloudDistances(samples=samples, s_comp=s_comp, m2r_nn=m2r_nn, r2m_nn=r2m_nn,
                          r_comp=s_comp[r_nearest], m2r_q=m2r_q, r2m_q=r2m_q, r2m_mesh=r2m_mesh,
                          r_comp_mesh=model.face_comp[r_tri], covered=covered, mesh=md)


def _exact_figures(d: CloudDistances, area_m2: float) -> dict:
    """The figures that do not mislead (see the module text)."""
    cov_stats = distance_stats(d.m2r_q[d.covered])
    r2m_stats = distance_stats(d.r2m_mesh)
    return {
        "real_to_model_mesh": r2m_stats, "model_to_real_covered": cov_stats,
        "c2c": float(max(cov_stats["mean"], r2m_stats["mean"])) if d.covered.any() else r2m_stats["mean"],
        # the samples are area-weighted, so their covered fraction is the covered area share
        "covered_share": float(d.covered.mean()),
        "covered_area_m2": float(d.covered.mean() * area_m2),
        "note": "real->model: exact point-to-triangle; model->real: quadric C2C of the model "
                "points on the surface the scan covers (within coverage_radius of a scanned "
                "point's closest model point)",
    }


def _group_stats(d: CloudDistances, model: ModelSurface, ids: np.ndarray) -> dict:
    """The figures of the components ``ids`` (indices into ``model.comps``)."""
    model_mask, face_mask = np.isin(d.s_comp, ids), np.isin(model.face_comp, ids)
    real_mask, real_mask_mesh = np.isin(d.r_comp, ids), np.isin(d.r_comp_mesh, ids)
    g = {"n_model_points": int(model_mask.sum()), "n_real_points": int(real_mask.sum()),
         "area_m2": float(model.area[face_mask].sum()),
         "c2c_nn": c2c_pair(d.m2r_nn[model_mask], d.r2m_nn[real_mask]),
         "c2c_quadric": c2c_pair(d.m2r_q[model_mask], d.r2m_q[real_mask]),
         "real_to_model_mesh": distance_stats(d.r2m_mesh[real_mask_mesh]),
         "model_to_real_covered": distance_stats(d.m2r_q[model_mask & d.covered]),
         "covered_share": float(d.covered[model_mask].mean()) if model_mask.any() else 0.0}
    g["pct_within"] = g["c2c_quadric"]["model_to_real"]["pct_within"]
    return g


def _components(d: CloudDistances, model: ModelSurface) -> dict:
    """Figures per component (a slab, a pier, ...), with its label, GUID and element count."""
    out = {}
    for i, c in enumerate(model.comps):
        first = next(e for e in model.geom.elements if e.component == c)
        g = _group_stats(d, model, np.array([i]))
        g.update({"label": model.comp_label[c], "guid": first.component_guid,
                  "n_elements": int(np.sum(model.el_comp == i))})
        out[c] = g
    return out


def _labels(d: CloudDistances, model: ModelSurface) -> dict:
    """Figures per label (every slab together, every pier, ...)."""
    return {lab: _group_stats(d, model, np.array([i for i, c in enumerate(model.comps)
                                                  if model.comp_label[c] == lab]))
            for lab in sorted(set(model.comp_label.values()))}


def _truth_figures(truth_dir, real: ClusterSet, real_p: np.ndarray, d: CloudDistances, *,
                   seed: int, progress) -> dict:
    """Exact distances between the real cloud, the model and the ground-truth meshes."""
    truth = read_truth(truth_dir, real.origin)
    # keep the truth of the clusters evaluated (skipped ones -- abutments, parapets -- are
    # neither in the real cloud nor modelled) when the names match the cluster names
    names_real = {c.name for c in real.clusters}
    matched = [tr for tr in truth if tr[0] in names_real]
    skipped_truth = [tr[0] for tr in truth if tr[0] not in names_real]
    if matched:
        truth = matched
    else:
        skipped_truth = []
    TV, TF, t_owner = concat_meshes([(v, f) for _, v, f in truth])
    tmd = MeshDistance(TV, TF)
    r2t, r_ttri = tmd.distance(real_p, return_triangle=True, progress=progress,
                               stage="real->truth exact")
    m2t = tmd.distance(d.samples, progress=progress, stage="model->truth exact")
    t_samples, t_face = sample_surface(TV, TF, len(real_p), seed + 1, return_faces=True)
    t2m = d.mesh.distance(t_samples, progress=progress, stage="truth->model exact")
    per = {}
    for i, (nm, _, _) in enumerate(truth):
        per[nm] = {"real_to_truth": distance_stats(r2t[t_owner[r_ttri] == i]),
                   "truth_to_model": distance_stats(t2m[t_owner[t_face] == i])}
    return {"dir": str(truth_dir), "n_meshes": len(truth), "skipped_meshes": skipped_truth,
            "real_to_truth": distance_stats(r2t), "model_to_truth": distance_stats(m2t),
            "truth_to_model": distance_stats(t2m), "per_mesh": per}


def evaluate(ifc_path, real: ClusterSet, *, truth_dir=None, radius: float = EVALUATION_RADIUS,
             seed: int = 0, coverage_radius: float = 0.05, progress=None) -> dict:
    """Compare the IFC model at ``ifc_path`` with the real cloud ``real`` (see the module text).

    ``radius``: the local quadric's neighbourhood, every point in a sphere of ``radius`` metres
    (the paper's 0.3 m, CloudCompare's ``-MODEL HF SPHERE``): ``c2c_quadric`` is that metric
    only (a kNN or capped variant is :func:`.quadric_distance`'s, never this key's).
    ``seed`` fixes the model sampling.  ``truth_dir`` adds exact figures against ground-truth
    meshes.  Returns a dict of plain numbers (see :func:`~.report.write_json`); arrays needed for the
    pictures travel under keys starting with "_".
    """
    t = {}
    t0 = time.perf_counter()
    real_p = real.all_points()
    if len(real_p) == 0:
        raise InputError("the real cloud has no points", where=str(real.source or "real cloud"))
    model = _model_surface(ifc_path, real, real_p, progress)
    t["triangulate"] = time.perf_counter() - t0
    d = _cloud_distances(model, real_p, radius=radius, seed=seed, coverage_radius=coverage_radius,
                         progress=progress, t=t)
    area_m2 = float(model.area.sum())
    result = {
        "ifc": str(ifc_path), "real": str(real.source),
        "parameters": {"seed": seed, "radius": radius, "coverage_radius": coverage_radius,
                       "neighbourhood": f"every point in a sphere of {radius} m"},
        "input": {"n_real_points": int(len(real_p)), "n_model_points": int(len(d.samples)),
                  "n_elements": len(model.geom.elements), "n_components": len(model.comps),
                  "model_area_m2": area_m2, "origin": real.origin.tolist(),
                  "ifc_unit_scale": model.geom.unit_scale,
                  "map_conversion": model.geom.map_conversion.present},
        "c2c_nn": c2c_pair(d.m2r_nn, d.r2m_nn),
        "c2c_quadric": c2c_pair(d.m2r_q, d.r2m_q),
    }
    result["pct_within"] = result["c2c_quadric"]["model_to_real"]["pct_within"]
    result["exact"] = _exact_figures(d, area_m2)
    result["components"] = _components(d, model)
    result["labels"] = _labels(d, model)
    if truth_dir is not None:
        t1 = time.perf_counter()
        result["truth"] = _truth_figures(truth_dir, real, real_p, d, seed=seed, progress=progress)
        t["truth"] = time.perf_counter() - t1
    result["warnings"] = list(model.geom.warnings)
    t["total"] = time.perf_counter() - t0
    result["timings"] = t
    result.update({"_real_points": real_p, "_origin": real.origin, "_real_distances": d.r2m_q,
                   "_real_mesh_distances": d.r2m_mesh, "_model_distances": d.m2r_q})
    return result


def run_evaluation(ifc_path, real_input, *, truth_dir=None, json_path=None, report_path=None,
                   histogram_path=None, ply_path=None, radius: float = EVALUATION_RADIUS,
                   seed: int = 0, load_options: dict | None = None, progress=None) -> dict:
    """The whole job of ``bridgetwin evaluate``: load the real clusters (a path for
    :func:`bridgetwin_core.loading.load_clusters`, or a ClusterSet), evaluate, write the requested
    files (JSON, Markdown report, histogram PNG of the model->real quadric distances, the real cloud
    as a PLY coloured by its real->model quadric distance).  Returns the result dict."""
    from .report import write_colored_ply, write_histogram_png, write_json, write_report_md
    if isinstance(real_input, ClusterSet):
        real = real_input
    else:
        from ..loading import load_clusters
        real = load_clusters(real_input, progress=progress, **(load_options or {}))
    result = evaluate(ifc_path, real, truth_dir=truth_dir, radius=radius, seed=seed,
                      progress=progress)
    if json_path:
        write_json(result, json_path)
    if report_path:
        write_report_md(result, report_path)
    if histogram_path:
        write_histogram_png(result["_model_distances"], histogram_path,
                            title="C2C model->real (quadric)")
    if ply_path:
        write_colored_ply(result["_real_points"], result["_real_distances"], ply_path,
                          origin=result["_origin"])
    return result

"""The one per-bridge step: load, twin, write the IFC and the twin report, evaluate, draw the QA
picture -- into a hidden partial folder that is renamed into ``OUTDIR/<name>/`` only when complete.

``bridgetwin batch`` runs it in a child process per bridge (:mod:`.isolate`); the Blender batch
script runs it in Blender with its own extra outputs (``extra``).  Either way a bridge folder is
complete or absent: an interrupted or failed bridge leaves nothing behind.
"""

from __future__ import annotations

import shutil
import time
import uuid
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Callable, Optional

from ..errors import BridgeTwinError
from ..files import check_outputs, write_json_atomic
from ..params import SCHEMA, LoadParameters, TwinParameters

RECORD_FILE = "bridge.json"
PARTIAL_PREFIX = ".partial-"
OLD_PREFIX = ".old-"


@dataclass(frozen=True)
class BridgeParams:
    """Everything that shapes a bridge's outputs (and so its resume key): how its clusters are
    read, how they are fitted, the IFC schema and whether it is evaluated."""

    load: LoadParameters = field(default_factory=LoadParameters)
    twin: TwinParameters = field(default_factory=TwinParameters)
    schema: str = SCHEMA
    evaluate: bool = True

    def load_options(self) -> dict:
        return self.load.to_dict()

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BridgeParams":
        return cls(load=LoadParameters.from_dict(d.get("load", {})),
                   twin=TwinParameters.from_dict(d.get("twin", {})),
                   **{k: v for k, v in d.items() if k not in ("load", "twin")})


@dataclass(frozen=True)
class BridgeJob:
    """One bridge to run: input path, output folder name, the stock's folder, parameters, key."""

    name: str
    input: str
    outdir: str
    params: BridgeParams
    key: str = ""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BridgeJob":
        return cls(**{**d, "params": BridgeParams.from_dict(d["params"])})

    @property
    def folder(self) -> Path:
        return Path(self.outdir) / self.name


@dataclass
class BridgeRecord:
    """One row of the fleet summary.  Distances in metres, times in seconds, memory in MB;
    ``outputs`` maps a kind (ifc, twin_report, ...) to a file name inside the bridge folder."""

    name: str
    input: str
    status: str = "failed"               # "ok" or "failed"
    error: str = ""
    reused: bool = False                  # skipped by a rerun: inputs, parameters, code unchanged
    points: int = 0
    clusters: int = 0
    elements: int = 0
    solids: int = 0
    flags: list[str] = field(default_factory=list)
    warnings: int = 0
    c2c: Optional[float] = None           # the paper's C2C (quadric local model)
    c2c_nn: Optional[float] = None        # the same without the local model
    exact_c2c: Optional[float] = None     # exact real->model and covered model->real, larger mean
    exact_real_to_model: Optional[float] = None   # mean, exact point-to-triangle
    exact_real_to_model_p99: Optional[float] = None
    covered_share: Optional[float] = None
    model_to_truth: Optional[float] = None       # mean, when the input has a truth/ folder
    seconds: float = 0.0
    peak_mb: Optional[float] = None
    outputs: dict = field(default_factory=dict)
    key: str = ""
    code_version: str = ""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BridgeRecord":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def output_names(name: str, evaluate: bool) -> dict[str, str]:
    """The files of a bridge folder, by kind."""
    out = {"ifc": f"{name}.ifc", "twin_report": f"{name}_twin.json", "qa": f"{name}_qa.png"}
    if evaluate:
        out.update(evaluation_json=f"{name}_evaluation.json", evaluation_md=f"{name}_evaluation.md")
    return out


def stored_record(job: BridgeJob) -> Optional[BridgeRecord]:
    """The record of a complete earlier run of ``job`` with the same key, else None."""
    import json
    path = job.folder / RECORD_FILE
    try:
        rec = BridgeRecord.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError):
        return None
    if rec.status != "ok" or rec.key != job.key or not job.key:
        return None
    if not all((job.folder / f).is_file() for f in rec.outputs.values()):
        return None
    rec.reused = True
    return rec


def publish(partial: Path, final: Path) -> None:
    """Move a complete partial folder onto ``final``, replacing an older one."""
    old = None
    if final.exists():
        old = final.with_name(f"{OLD_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}")
        final.rename(old)
    partial.rename(final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def error_text(stage: str, exc: BaseException) -> str:
    """One line for the summary: the stage and what went wrong."""
    if isinstance(exc, BridgeTwinError):
        text = str(exc)
    elif isinstance(exc, MemoryError):
        text = "out of memory"
    else:
        text = f"internal error: {type(exc).__name__}: {exc}"
    return f"{stage}: " + " ".join(text.split())


ExtraOutputs = Callable[[Path, "StepResult"], dict]


@dataclass
class StepResult:
    """What the step computed, for callers that add outputs (the Blender batch)."""

    clusters: object                      # ClusterSet
    model: object                         # BridgeModel
    evaluation: Optional[dict]
    record: BridgeRecord


def run_bridge(job: BridgeJob, *, clusters=None, extra: Optional[ExtraOutputs] = None,
               progress=None) -> BridgeRecord:
    """Run one bridge (``clusters``: already loaded, else read from ``job.input``) and return its
    record; ``extra(partial_folder, result)`` may write more files and returns them by kind.
    Errors of the bridge end in the record, never in an exception (KeyboardInterrupt passes)."""
    from .inputs import code_version
    rec = BridgeRecord(name=job.name, input=job.input, key=job.key, code_version=code_version())
    t0 = time.perf_counter()
    partial = Path(job.outdir) / f"{PARTIAL_PREFIX}{job.name}-{uuid.uuid4().hex[:8]}"
    stage = "output"
    try:
        partial.mkdir()
        names = output_names(job.name, job.params.evaluate)
        check_outputs({k: partial / v for k, v in names.items()}, [job.input])
        stage = "load"
        if clusters is None:
            from ..loading import load_clusters
            clusters = load_clusters(job.input, progress=progress, **job.params.load_options())
        rec.points, rec.clusters = int(clusters.n_points), len(clusters.clusters)
        stage = "twin"
        model = _twin_and_write(job, clusters, partial / names["ifc"],
                                partial / names["twin_report"], progress)
        _count_model(rec, model)
        evaluation = None
        if job.params.evaluate:
            stage = "evaluation"
            evaluation = _evaluate(job, clusters, partial, names, progress)
            _copy_figures(rec, evaluation)
        stage = "QA picture"
        from .qa import write_qa_png
        write_qa_png(partial / names["qa"], job.name, clusters, model, evaluation, rec)
        rec.outputs = dict(names)
        if extra is not None:
            stage = "extra outputs"
            rec.outputs.update(extra(partial, StepResult(clusters, model, evaluation, rec)))
        rec.status, rec.seconds = "ok", time.perf_counter() - t0
        rec.peak_mb = _peak_mb()
        rec.outputs["record"] = RECORD_FILE
        write_json_atomic(rec.to_dict(), partial / RECORD_FILE)
        stage = "publish"
        publish(partial, job.folder)
    except Exception as exc:  # noqa: BLE001 - the bridge fails, the stock goes on
        rec.status, rec.error, rec.outputs = "failed", error_text(stage, exc), {}
    finally:
        rec.seconds = time.perf_counter() - t0
        if partial.exists():
            shutil.rmtree(partial, ignore_errors=True)
    return rec


def _peak_mb() -> float | None:
    """Peak resident memory of this process so far (MB), None where unknown."""
    try:
        import resource
    except ImportError:                                      # pragma: no cover (Windows)
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _twin_and_write(job: BridgeJob, clusters, ifc_path: Path, report_path: Path, progress):
    """Fit once, then the IFC and the twin report exactly as ``bridgetwin twin`` writes them."""
    from ..cli import write_twin_outputs
    from ..fit import twin
    t0 = time.perf_counter()
    model = twin(clusters, job.params.twin, progress=progress)
    timings = {**model.timings, "twin": time.perf_counter() - t0}
    timings["wall"] = timings["twin"]
    write_twin_outputs(model, timings, clusters, ifc_path, ifc_name=ifc_path.name,
                       schema=job.params.schema, report=report_path, progress=progress)
    return model


def _count_model(rec: BridgeRecord, model) -> None:
    rec.elements = len(model.elements)
    rec.solids = sum(len(e.solids) for e in model.elements)
    heads = sorted({f"{e.name}: {f.split(':', 1)[0]}" for e in model.elements for f in e.flags})
    rec.flags = heads
    rec.warnings = len(model.warnings)


def _evaluate(job: BridgeJob, clusters, partial: Path, names: dict, progress) -> dict:
    from ..evaluation import run_evaluation
    truth = Path(job.input) / "truth"
    return run_evaluation(partial / names["ifc"], clusters,
                          truth_dir=truth if truth.is_dir() else None,
                          json_path=partial / names["evaluation_json"],
                          report_path=partial / names["evaluation_md"], seed=job.params.twin.seed,
                          progress=progress)


def _copy_figures(rec: BridgeRecord, ev: dict) -> None:
    rec.c2c = ev["c2c_quadric"]["c2c"]
    rec.c2c_nn = ev["c2c_nn"]["c2c"]
    exact = ev["exact"]
    rec.exact_c2c = exact["c2c"]
    rec.exact_real_to_model = exact["real_to_model_mesh"]["mean"]
    rec.exact_real_to_model_p99 = exact["real_to_model_mesh"]["p99"]
    rec.covered_share = exact["covered_share"]
    if "truth" in ev:
        rec.model_to_truth = ev["truth"]["model_to_truth"]["mean"]

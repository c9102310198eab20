"""The bridges of a stock on a Dask cluster: a local one in this process by default, or an
existing one (``--scheduler tcp://HOST:PORT``).

Every task is :func:`~.isolate.run_isolated`: the Dask worker thread only waits for the bridge's
own child process, so a crash, a memory blow-up or a time-out ends one bridge, never a worker or
the stock.  Locally the cluster is ``LocalCluster(processes=False)`` with one thread per bridge
slot: the real work already runs in separate processes, so extra worker processes would add
nothing but start-up time.  Dask does the scheduling; we only submit and collect.
"""

from __future__ import annotations

import logging
import os
import shutil
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, TextIO

from ..errors import InputError
from .isolate import kill_all, run_isolated
from .step import OLD_PREFIX, PARTIAL_PREFIX, BridgeJob, BridgeRecord, stored_record


@dataclass(frozen=True)
class EngineOptions:
    """How the stock runs.  ``workers``: local bridge slots (None: the cores); ``scheduler``: an
    existing Dask scheduler's address (then ``workers`` is ignored); ``timeout``: seconds per
    bridge; ``memory_limit_gb``: address-space limit per bridge; ``force``: redo unchanged
    bridges."""

    workers: Optional[int] = None
    scheduler: Optional[str] = None
    timeout: Optional[float] = None
    memory_limit_gb: Optional[float] = None
    force: bool = False


def cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                                  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


class FleetProgress:
    """``[ 3/20] name: ok 12.3 s | 1 failed | 0:41 elapsed, about 2:10 left`` lines on stderr."""

    def __init__(self, total: int, reused: int, stream: Optional[TextIO] = None):
        self.total, self.done, self.failed = total, reused, 0
        self.to_run, self.ran = total - reused, 0
        self.stream = stream
        self.t0 = time.monotonic()

    def __call__(self, rec: BridgeRecord) -> None:
        self.done += 1
        self.ran += 1
        self.failed += rec.status != "ok"
        if self.stream is None:
            return
        elapsed = time.monotonic() - self.t0
        left = elapsed / self.ran * (self.to_run - self.ran)
        what = f"ok {rec.seconds:.1f} s" if rec.status == "ok" else f"FAILED: {rec.error}"
        w = len(str(self.total))
        print(f"[{self.done:>{w}}/{self.total}] {rec.name}: {what} | {self.failed} failed | "
              f"{_clock(elapsed)} elapsed, about {_clock(left)} left", file=self.stream, flush=True)


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def sweep_partials(outdir: Path) -> None:
    """Remove the partial and replaced folders an interrupted run left (one run per OUTDIR)."""
    for p in list(outdir.glob(f"{PARTIAL_PREFIX}*")) + list(outdir.glob(f"{OLD_PREFIX}*")):
        shutil.rmtree(p, ignore_errors=True)


def _client(opts: EngineOptions):
    from distributed import Client, LocalCluster
    if opts.scheduler:
        try:
            return Client(opts.scheduler, timeout="10s"), None
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"cannot reach the Dask scheduler ({' '.join(str(exc).split())})",
                             where=opts.scheduler,
                             hint="start it with 'dask scheduler' or check the address") from None
    cluster = LocalCluster(n_workers=1, threads_per_worker=opts.workers or cores(),
                           processes=False, dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _engine_failure(job: BridgeJob, exc: BaseException) -> BridgeRecord:
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return BridgeRecord(name=job.name, input=job.input, key=job.key, error=f"engine: {text}")


def _submit(client, jobs: list[BridgeJob], opts: EngineOptions) -> dict:
    # local slots share the cores; on a remote cluster each worker sets its own threads
    threads = None if opts.scheduler else max(1, cores() // (opts.workers or cores()))
    run = uuid.uuid4().hex[:8]
    return {client.submit(run_isolated, job.to_dict(), opts.timeout, threads, opts.memory_limit_gb,
                          key=f"bridge-{job.name}-{run}", pure=False, retries=0): job
            for job in jobs}


def run_stock(jobs: list[BridgeJob], opts: EngineOptions, *, stream: Optional[TextIO] = sys.stderr
              ) -> tuple[list[BridgeRecord], bool]:
    """Run (or reuse) every job; returns the records in job order and whether the run was
    interrupted (Ctrl-C / SIGTERM as KeyboardInterrupt), in which case the bridges not finished
    are recorded as failed ("interrupted") and left without a folder."""
    from distributed import as_completed
    records: dict[str, BridgeRecord] = {}
    todo = []
    for job in jobs:
        rec = None if opts.force else stored_record(job)
        if rec is not None:
            records[job.name] = rec
        else:
            todo.append(job)
    progress = FleetProgress(len(jobs), len(jobs) - len(todo), stream)
    if stream is not None:
        where = opts.scheduler or f"{opts.workers or cores()} local worker(s)"
        print(f"bridgetwin batch: {len(jobs)} bridges, {len(jobs) - len(todo)} unchanged "
              f"(skipped), {len(todo)} to run on {where}", file=stream, flush=True)
    interrupted = False
    if todo:
        interrupted = _run_todo(todo, opts, records, progress, as_completed)
    for job in jobs:
        records.setdefault(job.name, BridgeRecord(name=job.name, input=job.input, key=job.key,
                                                  error="not run: interrupted"))
    return [records[j.name] for j in jobs], interrupted


def _run_todo(todo, opts, records, progress, as_completed) -> bool:
    client, cluster = _client(opts)
    futures = {}
    try:
        futures = _submit(client, todo, opts)
        for fut in as_completed(list(futures)):
            job = futures[fut]
            try:
                rec = BridgeRecord.from_dict(fut.result())
            except Exception as exc:  # noqa: BLE001 - a lost worker, a broken connection, ...
                rec = _engine_failure(job, exc)
            records[job.name] = rec
            progress(rec)
        return False
    except KeyboardInterrupt:
        kill_all()                      # local children; remote ones finish or die with their worker
        client.cancel(list(futures), force=True)
        return True
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
            sweep_partials(Path(todo[0].outdir))

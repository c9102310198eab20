"""One bridge in its own child process: a crash, a memory blow-up or a time-out ends that bridge
and nothing else.

:func:`run_isolated` is the task every engine runs (a Dask worker thread, local or remote): it
starts ``python -m bridgetwin_core.fleet.isolate``, hands it the job on stdin, waits at most
``timeout`` seconds and reads the record back from stdout.  The child runs in its own session, so
a Ctrl-C in the terminal reaches only the batch command, which then kills the children it started
(:func:`kill_all`); a child whose parent dies exits by itself (a watchdog thread).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from .step import PARTIAL_PREFIX, BridgeJob, BridgeRecord, run_bridge

RECORD_MARK = "BRIDGETWIN-RECORD "
THREAD_VARIABLES = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                    "MKL_NUM_THREADS")

_live: set[subprocess.Popen] = set()
_live_lock = threading.Lock()


def _child_env(threads: int | None) -> dict:
    env = dict(os.environ)
    if threads:
        env.update({k: str(int(threads)) for k in THREAD_VARIABLES})
    return env


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def kill_all() -> int:
    """Kill every bridge child this process started and still runs; returns how many."""
    with _live_lock:
        procs = list(_live)
    for p in procs:
        _kill(p)
    return len(procs)


def _death_text(returncode: int, stderr: str) -> str:
    last = next((ln.strip() for ln in reversed(stderr.splitlines()) if ln.strip()), "")
    if returncode < 0:
        name = signal.Signals(-returncode).name
        why = " (out of memory, or killed from outside)" if returncode == -signal.SIGKILL else ""
        return f"worker process killed by {name}{why}"
    if returncode > 0:
        return f"worker process exited with status {returncode}" + (f": {last}" if last else "")
    return "worker process ended without a result" + (f": {last}" if last else "")


def _failed(job: BridgeJob, error: str, t0: float) -> dict:
    for stale in Path(job.outdir).glob(f"{PARTIAL_PREFIX}{job.name}-*"):
        shutil.rmtree(stale, ignore_errors=True)          # what a killed child left
    rec = BridgeRecord(name=job.name, input=job.input, key=job.key, error=error,
                       seconds=time.monotonic() - t0)
    return rec.to_dict()


def _parse_record(stdout: str) -> dict | None:
    for line in reversed(stdout.splitlines()):
        if line.startswith(RECORD_MARK):
            return json.loads(line[len(RECORD_MARK):])
    return None


def run_isolated(job_dict: dict, timeout: float | None = None, threads: int | None = None,
                 memory_limit_gb: float | None = None) -> dict:
    """Run the job (a :meth:`BridgeJob.to_dict`) in a child process; return its record as a dict.

    ``timeout``: seconds before the child is killed; ``threads``: the child's numeric threads;
    ``memory_limit_gb``: the child's address-space limit (None: the machine's)."""
    job = BridgeJob.from_dict(job_dict)
    payload = json.dumps({"job": job_dict, "memory_limit_gb": memory_limit_gb})
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "bridgetwin_core.fleet.isolate"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env=_child_env(threads))
    with _live_lock:
        _live.add(proc)
    try:
        out, err = proc.communicate(payload, timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill(proc)
        proc.communicate()
        return _failed(job, f"timed out after {timeout:g} s (--timeout)", t0)
    finally:
        with _live_lock:
            _live.discard(proc)
    rec = _parse_record(out)
    if rec is None:
        return _failed(job, _death_text(proc.returncode, err), t0)
    return rec


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(3)                 # the worker that waits for us is gone


def _preload() -> None:
    """Import the libraries before a memory limit applies: the limit bounds the bridge's data, and
    a bridge that exceeds it fails with "out of memory", not with a library that cannot load."""
    import importlib
    for name in ("bridgetwin_core.loading", "bridgetwin_core.fit", "bridgetwin_core.ifc",
                 "bridgetwin_core.evaluation", "bridgetwin_core.evaluation.compiled",
                 "bridgetwin_core.fleet.qa", "matplotlib.backends.backend_agg", "ifcopenshell.geom"):
        importlib.import_module(name)
    importlib.import_module("bridgetwin_core.evaluation.compiled").available()   # numba kernels


def _address_space() -> int:
    """This process's mapped address space (bytes), from /proc."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0                                                   # pragma: no cover


def _limit_memory(gb: float) -> None:
    """Allow ``gb`` of address space on top of the loaded libraries (and threads started)."""
    import resource
    _preload()
    nbytes = _address_space() + int(float(gb) * 2 ** 30)
    resource.setrlimit(resource.RLIMIT_AS, (nbytes, nbytes))


def _child_main() -> int:
    payload = json.loads(sys.stdin.read())
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    if payload.get("memory_limit_gb"):
        _limit_memory(payload["memory_limit_gb"])
    rec = run_bridge(BridgeJob.from_dict(payload["job"]))
    sys.stdout.write(RECORD_MARK + json.dumps(rec.to_dict()) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(_child_main())

"""Writing output files safely: nothing half-written is ever left behind.

Every writer of the core (IFC, meshes, PLY, JSON, Markdown, PNG) writes to a temporary file beside
the target and moves it into place only when it is complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from .errors import InputError


@contextlib.contextmanager
def atomic_target(path, *, what: str = "file"):
    """Yield a temporary path beside ``path`` (same suffix); move it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"cannot write the {what}: folder {str(path.parent)!r} does not exist",
                         where=str(path), hint="create the folder or choose another output path")
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path, data: bytes, *, what: str = "file") -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_target(path, what=what) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def plain(value):
    """A JSON-safe copy of ``value``: numpy arrays and scalars become Python lists and numbers,
    tuples lists, keys strings, and NaN/inf become None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def write_json_atomic(data, path, *, what: str = "JSON file") -> Path:
    """``plain(data)`` as indented JSON, written atomically."""
    text = json.dumps(plain(data), indent=2) + "\n"
    return write_bytes_atomic(path, text.encode("utf-8"), what=what)


def check_outputs(outputs, inputs=(), *, readable_suffixes=()) -> dict:
    """Check a run's output paths before any work starts; return them resolved.

    ``outputs`` maps a name the user knows (``"-o"``, ``"--report"``, ...) to a path, or to None
    for an output not asked for.  ``inputs`` are the files and folders the run reads; an output
    inside an input folder clashes when its suffix is one of ``readable_suffixes`` (the next run
    would read it as a cluster).  Each output must differ from every input and every other output
    (as resolved paths), must not be an existing folder, and its folder must exist and be
    writable.  A failed check raises :class:`InputError` naming the clash.
    """
    resolved_inputs = [Path(p).resolve() for p in inputs]
    suffixes = {s.lower() for s in readable_suffixes}
    seen: dict[Path, str] = {}
    out = {}
    for name, raw in outputs.items():
        if raw is None:
            continue
        if str(raw).strip() == "":
            raise InputError(f"{name} is an empty path", hint="give a file name")
        path = Path(raw).resolve()
        _check_one_output(name, path, resolved_inputs, suffixes)
        if path in seen:
            raise InputError(f"{name} and {seen[path]} name the same file {str(path)!r}",
                             hint="give each output its own path")
        seen[path] = name
        out[name] = path
    return out


def _check_one_output(name: str, path: Path, inputs: list, suffixes: set) -> None:
    for src in inputs:
        if path == src:
            raise InputError(f"{name} {str(path)!r} is also an input: writing it would destroy it",
                             hint="choose another output path")
        if src.is_dir() and path.parent == src and path.suffix.lower() in suffixes:
            raise InputError(f"{name} {str(path)!r} lies in the input folder and would be read "
                             "as a cluster next time", hint="write it outside the cluster folder")
    if path.is_dir():
        raise InputError(f"{name} {str(path)!r} is an existing folder", hint="give a file name")
    if not path.parent.is_dir():
        raise InputError(f"{name}: folder {str(path.parent)!r} does not exist",
                         hint="create the folder or choose another output path")
    if not os.access(path.parent, os.W_OK):
        raise InputError(f"{name}: folder {str(path.parent)!r} is not writable",
                         hint="choose another output path")

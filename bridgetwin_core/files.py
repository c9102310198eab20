"""Writing output files safely: nothing half-written is ever left behind.

Every writer of the core (IFC, meshes, PLY, JSON, Markdown, PNG) writes to a temporary file beside
the target and moves it into place only when it is complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import tempfile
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


def check_outputs(outputs, inputs=(), *, readable_suffixes=(), kinds=None) -> dict:
    """Check a run's output paths before any work starts; return them resolved.

    ``outputs`` maps a name the user knows (``"-o"``, ``"--report"``, ...) to a path, or to None
    for an output not asked for.  ``inputs`` are the files and folders the run reads; an output
    inside an input folder clashes when its suffix is one of ``readable_suffixes`` (the next run
    would read it as a cluster).  ``kinds`` optionally maps an output name to the suffixes it may
    have (``{"--mesh": (".obj", ".glb")}``): a file is never written under a name that says it is
    of another kind.  Each output must differ from every input and every other output (as resolved
    paths, and as files: a hard link is the same file), must not be an existing folder, and its
    folder must exist and accept a new file (tried, so that read-only mounts and /proc are caught
    too).  A failed check raises :class:`InputError` naming the clash.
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
        for other, other_name in seen.items():
            if _same_file(other, path):
                raise InputError(f"{name} and {other_name} name the same file {str(path)!r}",
                                 hint="give each output its own path")
        allowed = (kinds or {}).get(name)
        if allowed and path.suffix.lower() not in allowed:
            raise InputError(f"{name} {str(raw)!r} must end in " + " or ".join(allowed),
                             hint=f"this output is written as {' or '.join(allowed)} only")
        seen[path] = name
        out[name] = path
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a == b or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return a == b


def _check_one_output(name: str, path: Path, inputs: list, suffixes: set) -> None:
    for src in inputs:
        if _same_file(path, src):
            raise InputError(f"{name} {str(path)!r} is also an input: writing it would destroy it",
                             hint="choose another output path")
        if src.is_dir() and path.parent == src and path.suffix.lower() in suffixes:
            if path.exists():
                raise InputError(f"{name} {str(path)!r} is an input file of the folder "
                                 f"{str(src)!r}: writing it would destroy it",
                                 hint="choose another output path")
            raise InputError(f"{name} {str(path)!r} lies in the input folder and would be read "
                             "as a cluster next time", hint="write it outside the cluster folder")
    if path.is_dir():
        raise InputError(f"{name} {str(path)!r} is an existing folder", hint="give a file name")
    if not path.parent.is_dir():
        raise InputError(f"{name}: folder {str(path.parent)!r} does not exist",
                         hint="create the folder or choose another output path")
    _check_writable(name, path.parent)


def _check_writable(name: str, folder: Path) -> None:
    """Create and remove a hidden file in ``folder``: the only test that also catches read-only
    mounts, /proc and permissions (``os.access`` says yes to root for everything)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".bridgetwin-probe.")
    except OSError as err:
        raise InputError(f"{name}: cannot write in folder {str(folder)!r} "
                         f"({err.strerror or err})", hint="choose another output path") from None
    os.close(fd)
    os.unlink(probe)


def check_output_folder(name: str, folder, inputs=()) -> Path:
    """Check a folder a run writes into (created if missing) before any work starts; return it
    resolved.  It must not be an existing file nor one of ``inputs``, and its nearest existing
    ancestor must be a folder that accepts new files.  Creates nothing."""
    if str(folder).strip() == "":
        raise InputError(f"{name} is an empty path", hint="give a folder")
    path = Path(folder).resolve()
    if path.exists() and not path.is_dir():
        raise InputError(f"{name} {str(path)!r} is a file, not a folder", hint="give a folder")
    for src in inputs:
        if _same_file(path, Path(src).resolve()):
            raise InputError(f"{name} {str(path)!r} is also an input",
                             hint="choose another output folder")
    base = path
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise InputError(f"{name}: {str(base)!r} is a file, so {str(path)!r} cannot be made",
                         hint="choose another output folder")
    _check_writable(name, base)
    return path


@contextlib.contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM held back (delivered on leaving) where the platform can: a signal
    between two moves of an :class:`OutputSet` would leave half a set."""
    if not hasattr(signal, "pthread_sigmask"):          # Windows
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


class OutputSet:
    """The outputs of one run, written as a set: all of them or none.

    ``with OutputSet({"-o": "m.ifc", "--report": None}) as tmp:`` gives, per output, a temporary
    path (None for an output not asked for) with the target's own file name, in a hidden folder
    beside the target (``.bridgetwin-*.part/m.ifc``): writers that record their file's name (the
    IFC header's FILE_NAME, a report's title) record the right one.  When the block ends normally
    every temporary is moved onto its target; when it raises (an error, Ctrl-C, SIGTERM) the
    temporaries and their folders are removed and no target is touched.  An output the block did
    not write is a bug reported as such, not a silent gap.
    """

    def __init__(self, targets: dict):
        self.names = list(targets)
        self.targets = {k: Path(v) for k, v in targets.items() if v is not None}
        self.temps: dict[str, Path] = {}
        self.folders: list[Path] = []

    def __enter__(self) -> dict:
        try:
            made: dict[Path, Path] = {}
            for name, target in self.targets.items():
                if target.parent not in made:
                    made[target.parent] = Path(tempfile.mkdtemp(dir=target.parent,
                                                                 prefix=".bridgetwin-",
                                                                 suffix=".part"))
                    self.folders.append(made[target.parent])
                self.temps[name] = made[target.parent] / target.name
        except BaseException:
            self._discard()
            raise
        return {name: self.temps.get(name) for name in self.names}     # None: not asked for

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._discard()
            return
        try:
            missing = [n for n, t in self.temps.items() if not t.is_file() or t.stat().st_size == 0]
            if missing:
                raise RuntimeError("the run wrote no " + ", ".join(missing))
            with _signals_held():
                for name, tmp in self.temps.items():
                    os.replace(tmp, self.targets[name])
        finally:
            self._discard()

    def _discard(self) -> None:
        for folder in self.folders:
            shutil.rmtree(folder, ignore_errors=True)

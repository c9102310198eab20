"""The inputs of ``bridgetwin batch``: one :class:`BridgeInput` per bridge, and the resume key.

A bridge is a cluster folder or one classified cloud; a text file (``.lst``, ``.list``, or a
``.txt`` whose first line is not numbers -- a ``.txt`` of numbers is an XYZ cloud) lists such
inputs, one per line (blank lines and ``#`` comments skipped, relative paths relative to the list).

Resuming compares a key made of the input's fingerprint, the run's parameters and the code
version.  The fingerprint is every input file's relative path, size and modification time (ns),
not a content hash: reading every byte of ten thousand bridges to decide what to skip would cost
as much I/O as twinning them, and size+mtime is what make and rsync trust.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

from ..errors import InputError

LIST_SUFFIXES = (".lst", ".list")


@dataclass(frozen=True)
class BridgeInput:
    """One bridge of the stock: its input path (absolute) and its unique output name."""

    path: str
    name: str


def _list_file_entries(list_path: Path) -> list[Path]:
    out = []
    for lineno, raw in enumerate(list_path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        p = Path(line).expanduser()
        p = p if p.is_absolute() else list_path.parent / p
        if not p.exists():
            raise InputError("listed input not found", where=f"{list_path}:{lineno}",
                             hint=f"{line!r} is neither a cluster folder nor a cloud file")
        out.append(p)
    return out


def _is_list_file(p: Path) -> bool:
    if p.suffix.lower() in LIST_SUFFIXES:
        return True
    if p.suffix.lower() != ".txt":
        return False
    with open(p, encoding="utf-8", errors="replace") as fh:
        for raw in fh:
            line = raw.split("#", 1)[0].strip()
            if line:
                return re.fullmatch(r"[-+0-9.eE,;\s]+", line) is None
    return True


def expand_inputs(args: list[str]) -> list[Path]:
    """Command-line INPUTs -> bridge input paths (list files expanded), in the given order."""
    out: list[Path] = []
    for a in args:
        p = Path(a).expanduser()
        if not p.exists():
            raise InputError("input not found", where=a,
                             hint="give cluster folders, classified clouds or a list file")
        if p.is_file() and _is_list_file(p):
            out.extend(_list_file_entries(p))
        else:
            out.append(p)
    return [p.resolve() for p in out]


def _safe_name(path: Path) -> str:
    stem = path.name if path.is_dir() else path.stem
    return re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "bridge"


def bridge_inputs(args: list[str]) -> list[BridgeInput]:
    """The bridges of the command line, each with a unique folder name (``name``, ``name-2``, ...).

    The same path given twice is one bridge."""
    seen_paths: set[Path] = set()
    used: set[str] = set()
    out = []
    for p in expand_inputs(args):
        if p in seen_paths:
            continue
        seen_paths.add(p)
        base = name = _safe_name(p)
        k = 2
        while name.lower() in used:
            name, k = f"{base}-{k}", k + 1
        used.add(name.lower())
        out.append(BridgeInput(path=str(p), name=name))
    if not out:
        raise InputError("no bridges to twin", hint="the list files are empty")
    return out


def fingerprint(path) -> list[tuple[str, int, int]]:
    """(relative path, size in bytes, mtime in ns) of every file an input consists of, sorted."""
    p = Path(path)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    out = []
    for f in files:
        st = f.stat()
        out.append((str(f.relative_to(p)) if p.is_dir() else f.name, st.st_size, st.st_mtime_ns))
    return out


@lru_cache(maxsize=1)
def code_version() -> str:
    """The package version and a hash of its Python sources: a code change invalidates results
    even when nobody bumped the version."""
    from .. import __version__
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


def resume_key(path, parameters) -> str:
    """The key a finished bridge is stored with: input fingerprint, parameters (a
    :class:`~.step.BridgeParams`; a label mapping file counts by its fingerprint too) and code
    version.  A rerun skips a bridge
    whose stored key equals this."""
    labels = parameters.load.labels
    label_file = fingerprint(labels) if labels and Path(labels).is_file() else None
    blob = json.dumps({"input": fingerprint(path), "parameters": asdict(parameters),
                       "label_file": label_file, "code": code_version()}, sort_keys=True,
                      default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]

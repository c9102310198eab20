"""PLY point clouds and triangle meshes: :func:`write_ply`, :func:`read_ply`, :func:`read_ply_mesh`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import atomic_target
from . import read_file_bytes
from .tokens import leading_floats

_PLY_TYPES = {
    np.dtype("float64"): "double", np.dtype("float32"): "float",
    np.dtype("uint8"): "uchar", np.dtype("int8"): "char",
    np.dtype("uint16"): "ushort", np.dtype("int16"): "short",
    np.dtype("uint32"): "uint", np.dtype("int32"): "int",
}


def write_ply(path, vertices, faces=None, fields=None, colors=None, *, binary=True,
              comments=()) -> Path:
    """Write points (and optionally triangles) as PLY, atomically.

    ``vertices`` (N, 3) are written as double; ``fields`` maps extra per-vertex property names to
    (N,) arrays (kept in their dtype when PLY has it, else as double); ``colors`` is (N, 3) uint8
    (red, green, blue); ``faces`` is (M, 3) integer vertex indices.  Binary little-endian by default
    (what CloudCompare and Blender read fastest), ASCII with ``binary=False``.
    """
    path = Path(path)
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    n = len(v)
    cols: list[tuple[str, np.ndarray]] = [("x", v[:, 0]), ("y", v[:, 1]), ("z", v[:, 2])]
    for name, arr in (fields or {}).items():
        arr = np.asarray(arr).reshape(-1)
        if arr.shape[0] != n:
            raise ValueError(f"field {name!r} has {arr.shape[0]} values for {n} vertices")
        if arr.dtype not in _PLY_TYPES:
            arr = arr.astype(np.float64)
        cols.append((name, arr))
    if colors is not None:
        c = np.asarray(colors).reshape(-1, 3)
        if c.dtype != np.uint8:
            c = np.clip(np.rint(c), 0, 255).astype(np.uint8)
        cols += [("red", c[:, 0]), ("green", c[:, 1]), ("blue", c[:, 2])]

    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    header += [f"comment {c}" for c in comments]
    header.append(f"element vertex {n}")
    header += [f"property {_PLY_TYPES[a.dtype]} {name}" for name, a in cols]
    f = None if faces is None else np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if f is not None:
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii")

    with atomic_target(path, what="PLY file") as tmp, open(tmp, "wb") as fh:
        fh.write(head)
        if binary:
            rec = np.empty(n, dtype=[(name, a.dtype.newbyteorder("<")) for name, a in cols])
            for name, a in cols:
                rec[name] = a
            fh.write(rec.tobytes())
            if f is not None:
                frec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
                frec["n"] = 3
                frec["i"] = f
                fh.write(frec.tobytes())
        else:
            fmt = " ".join("%.17g" if a.dtype.kind == "f" else "%d" for _, a in cols)
            if n:
                table = np.empty((n, len(cols)), dtype=object)
                for j, (_, a) in enumerate(cols):
                    table[:, j] = a
                np.savetxt(fh, table, fmt=fmt)
            if f is not None and len(f):
                np.savetxt(fh, np.column_stack([np.full(len(f), 3), f]), fmt="%d")
    return path


# --------------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------------

#: PLY type names (both spellings) -> numpy type codes (without byte order).
_PLY_CODES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
    "long": "i8", "int64": "i8", "ulong": "u8", "uint64": "u8",
}

_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class _Prop:
    name: str
    code: str                       # numpy type code of the value (or of the list items)
    count_code: str | None = None   # numpy type code of the list length; None for scalars

    @property
    def is_list(self) -> bool:
        return self.count_code is not None


@dataclass
class _Element:
    name: str
    count: int
    props: list[_Prop] = field(default_factory=list)

    @property
    def has_lists(self) -> bool:
        return any(p.is_list for p in self.props)


@dataclass
class _Ragged:
    """A list property of variable length: ``counts`` (M,) and the concatenated ``values``."""

    counts: np.ndarray
    values: np.ndarray


def _parse_header(data: bytes, where: str) -> tuple[str, list[_Element], int]:
    """(format, elements, byte offset of the body) of the PLY in ``data``."""
    if not data.startswith(b"ply"):
        raise InputError("not a PLY file (it does not start with 'ply')", where=where,
                         hint="check the file extension or re-export the cloud as PLY")
    end = data.find(b"end_header")
    if end < 0:
        raise InputError("the PLY header has no 'end_header' line: the file is truncated or not PLY",
                         where=where, hint="re-export the file")
    try:
        text = data[:end].decode("ascii")
    except UnicodeDecodeError:
        text = data[:end].decode("latin-1")
    fmt = None
    elements: list[_Element] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        words = raw.split()
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in _FORMATS:
                raise InputError(f"unknown PLY format {' '.join(words[1:])!r} (line {lineno})",
                                 where=where,
                                 hint="expected ascii, binary_little_endian or binary_big_endian")
            fmt = words[1]
        elif words[0] == "element":
            elements.append(_header_element(words, raw, lineno, where))
        elif words[0] == "property":
            if not elements:
                raise InputError(f"PLY header line {lineno} declares a property before any element",
                                 where=where, hint="re-export the file")
            elements[-1].props.append(_header_property(words, raw, lineno, where))
        else:
            raise _bad_line(raw, lineno, where)
    if fmt is None:
        raise InputError("the PLY header has no 'format' line", where=where, hint="re-export the file")
    return fmt, elements, _body_start(data, end)


def _body_start(data: bytes, end: int) -> int:
    """The byte offset of the body after the ``end_header`` at ``end`` and its line end."""
    body = end + len(b"end_header")
    if data[body:body + 2] == b"\r\n":
        body += 2
    elif data[body:body + 1] in (b"\n", b"\r", b" "):
        body += 1
        if data[body - 1:body] == b" ":          # "end_header \n" written by some tools
            nl = data.find(b"\n", body)
            body = nl + 1 if nl >= 0 else len(data)
    return body


def _bad_line(raw: str, lineno: int, where: str) -> InputError:
    return InputError(f"line {lineno} of the PLY header is not valid: {raw.strip()!r}", where=where,
                      hint="re-export the file")


def _header_element(words: list[str], raw: str, lineno: int, where: str) -> _Element:
    """The element declared by a header line ``element <name> <count>``."""
    if len(words) != 3:
        raise _bad_line(raw, lineno, where)
    try:
        count = int(words[2])
    except ValueError:
        raise _bad_line(raw, lineno, where) from None
    if count < 0:
        raise _bad_line(raw, lineno, where)
    return _Element(words[1], count)


def _header_property(words: list[str], raw: str, lineno: int, where: str) -> _Prop:
    """The property declared by a header line ``property <type> <name>`` or
    ``property list <count type> <item type> <name>``."""
    if len(words) == 5 and words[1] == "list":
        cc, ic = _PLY_CODES.get(words[2]), _PLY_CODES.get(words[3])
        if cc is None or ic is None or cc[0] == "f":
            raise InputError(f"unknown PLY list type on header line {lineno}: {raw.strip()!r}",
                             where=where, hint="re-export the file")
        return _Prop(words[4], ic, cc)
    if len(words) == 3:
        code = _PLY_CODES.get(words[1])
        if code is None:
            raise InputError(f"unknown PLY property type {words[1]!r} on header line {lineno}",
                             where=where, hint="re-export the file")
        return _Prop(words[2], code)
    raise _bad_line(raw, lineno, where)


def _truncated(where: str, element: _Element, needed: int, left: int) -> InputError:
    return InputError(
        f"the file is shorter than its header says: element '{element.name}' ({element.count} "
        f"records) needs {needed} more bytes but only {left} are left (truncated copy?)",
        where=where, hint="copy or export the file again")


class _BinaryBody:
    """Element records in a binary PLY body."""

    def __init__(self, data: bytes, start: int, endian: str, where: str):
        self.data = data
        self.buf = np.frombuffer(data, dtype=np.uint8)
        self.pos = start
        self.endian = endian
        self.where = where

    def size(self, code: str) -> int:
        return int(code[1])

    def read_count(self, pos: int, code: str) -> int:
        n = self.size(code)
        if pos + n > len(self.data):
            raise EOFError
        return int.from_bytes(self.data[pos:pos + n], "little" if self.endian == "<" else "big",
                              signed=code[0] == "i")

    def fixed(self, el: _Element, counts: list[int], n_records: int, start: int):
        """Columns of ``n_records`` records whose lists have ``counts`` items, or None if short."""
        dt, names = [], []
        li = 0
        for j, p in enumerate(el.props):
            if p.is_list:
                dt.append((f"c{j}", self.endian + p.count_code))
                dt.append((f"p{j}", self.endian + p.code, (counts[li],)))
                li += 1
            else:
                dt.append((f"p{j}", self.endian + p.code))
            names.append(f"p{j}")
        dtype = np.dtype(dt)
        avail = (len(self.data) - start) // dtype.itemsize if dtype.itemsize else n_records
        n = min(n_records, avail)
        rec = np.frombuffer(self.data, dtype=dtype, count=n, offset=start)
        return {name: rec[name] for name in dtype.names}, dtype.itemsize, n

    def gather(self, offsets: np.ndarray, code: str, n: int) -> np.ndarray:
        """(len(offsets), n) values of type ``code`` starting at the byte ``offsets``."""
        size = self.size(code)
        idx = offsets[:, None] + np.arange(n * size)
        return self.buf[idx].view(self.endian + code).reshape(len(offsets), n)


class _AsciiBody:
    """Element records in an ASCII PLY body: every value is one token of a float64 array."""

    def __init__(self, data: bytes, start: int, where: str):
        self.where = where
        self.header_lines = data[:start].count(b"\n")
        self.text = data[start:].decode("latin-1")
        self.vals, _ = leading_floats(self.text)      # stops at a bad token: see _ascii_problem
        self.data = self.vals
        self.pos = 0

    def size(self, code: str) -> int:  # noqa: ARG002 - one token per value
        return 1

    def read_count(self, pos: int, code: str) -> int:  # noqa: ARG002
        if pos >= len(self.vals):
            raise EOFError
        v = self.vals[pos]
        if not np.isfinite(v) or v != int(v):
            raise ValueError(pos)
        return int(v)

    def fixed(self, el: _Element, counts: list[int], n_records: int, start: int):
        reclen = sum(1 if not p.is_list else 0 for p in el.props)
        reclen += sum(1 + c for c in counts)
        avail = (len(self.vals) - start) // reclen if reclen else n_records
        n = min(n_records, avail)
        block = self.vals[start:start + n * reclen].reshape(n, reclen)
        cols = {}
        k = 0
        li = 0
        for j, p in enumerate(el.props):
            if p.is_list:
                cols[f"c{j}"] = block[:, k]
                c = counts[li]
                cols[f"p{j}"] = block[:, k + 1:k + 1 + c]
                k += 1 + c
                li += 1
            else:
                cols[f"p{j}"] = block[:, k]
                k += 1
        return cols, reclen, n

    def gather(self, offsets: np.ndarray, code: str, n: int) -> np.ndarray:  # noqa: ARG002
        return self.vals[offsets[:, None] + np.arange(n)]

    def token_line(self, index: int) -> tuple[int, str]:
        """(1-based line number in the file, text) of the token at ``index`` (slow, errors only)."""
        seen = 0
        for lineno, line in enumerate(self.text.splitlines(), start=self.header_lines + 1):
            toks = line.split()
            if seen + len(toks) > index:
                return lineno, line.strip()
            seen += len(toks)
        return -1, ""


def _cast(values: np.ndarray, code: str) -> np.ndarray:
    """Values in native byte order and their declared type (ASCII tokens arrive as float64)."""
    return np.array(values, dtype=np.dtype(code))


def _read_element(body, el: _Element, where: str) -> dict[str, np.ndarray | _Ragged]:
    """Read one element from ``body.pos`` on; advance ``body.pos`` past it."""
    if el.count == 0:
        return {p.name: (_Ragged(np.zeros(0, np.int64), np.zeros(0, p.code)) if p.is_list
                         else np.zeros(0, p.code)) for p in el.props}
    counts = _first_list_counts(body, el, where)
    out = _read_uniform(body, el, counts, where)
    if out is not None:
        return out
    offs, lens, end = _walk_records(body, el, where)
    out = {}
    for j, p in enumerate(el.props):
        if p.is_list:
            out[p.name] = _Ragged(lens[j], _gather_lists(body, offs[j], lens[j], p.code))
        else:
            out[p.name] = _cast(body.gather(offs[j], p.code, 1)[:, 0], p.code)
    body.pos = end
    return out


def _first_list_counts(body, el: _Element, where: str) -> list[int]:
    """The lengths of the list properties in the element's first record."""
    start = pos = body.pos
    counts = []
    try:
        for p in el.props:
            if p.is_list:
                c = body.read_count(pos, p.count_code)
                if c < 0:
                    raise ValueError(pos)
                counts.append(c)
                pos += body.size(p.count_code) + c * body.size(p.code)
            else:
                pos += body.size(p.code)
    except EOFError:
        raise _truncated(where, el, pos - start, len(body.data) - start) from None
    except ValueError:
        raise InputError(f"element '{el.name}' has an invalid list length", where=where,
                         hint="re-export the file") from None
    return counts


def _read_uniform(body, el: _Element, counts: list[int], where: str):
    """The fast path: the element's properties when every record has the list lengths ``counts``
    of the first one (``body.pos`` advanced past it), else None (lists of varying length)."""
    start = body.pos
    rec, reclen, n_ok = body.fixed(el, counts, el.count, start)
    li = 0
    for j, p in enumerate(el.props):
        if p.is_list:
            bad = np.flatnonzero(rec[f"c{j}"] != counts[li])
            if len(bad):
                n_ok = min(n_ok, int(bad[0]))
            li += 1
    if n_ok == el.count:
        out = {p.name: _cast(rec[f"p{j}"], p.code) for j, p in enumerate(el.props)}
        body.pos = start + el.count * reclen
        return out
    if not el.has_lists:
        raise _truncated(where, el, el.count * reclen, len(body.data) - start)
    return None


def _walk_records(body, el: _Element, where: str) -> tuple[np.ndarray, np.ndarray, int]:
    """The general path: walk the records of lists of varying length to find where each value
    starts: ``(offsets (P, N), list lengths (P, N), position after the element)``, P properties."""
    start = body.pos
    n = el.count
    offs = np.empty((len(el.props), n), dtype=np.int64)
    lens = np.zeros((len(el.props), n), dtype=np.int64)
    sizes = [(body.size(p.count_code) if p.is_list else 0, body.size(p.code)) for p in el.props]
    pos = start
    try:
        for i in range(n):
            for j, p in enumerate(el.props):
                csize, isize = sizes[j]
                if p.is_list:
                    c = body.read_count(pos, p.count_code)
                    if c < 0:
                        raise ValueError(pos)
                    offs[j, i] = pos + csize
                    lens[j, i] = c
                    pos += csize + c * isize
                else:
                    offs[j, i] = pos
                    pos += isize
    except EOFError:
        raise _truncated(where, el, pos - start + 1, len(body.data) - start) from None
    except ValueError:
        raise InputError(f"element '{el.name}' record {i} has an invalid list length", where=where,
                         hint="re-export the file") from None
    if pos > len(body.data):
        raise _truncated(where, el, pos - start, len(body.data) - start)
    return offs, lens, pos


def _gather_lists(body, offs: np.ndarray, c: np.ndarray, code: str) -> np.ndarray:
    """The concatenated values of lists of lengths ``c`` (N,) starting at ``offs`` (N,), gathered
    for all lists of one length at a time."""
    values = np.empty(int(c.sum()), dtype=code)
    first = np.concatenate([[0], np.cumsum(c)[:-1]])
    for k in np.unique(c):
        sel = np.flatnonzero(c == k)
        if k == 0:
            continue
        got = _cast(body.gather(offs[sel], code, int(k)), code)
        values[(first[sel][:, None] + np.arange(k)).ravel()] = got.ravel()
    return values


def _read_ply_elements(path, wanted: set[str]) -> dict[str, dict[str, np.ndarray | _Ragged]]:
    """Elements named in ``wanted`` (and everything before them) as name -> property arrays."""
    where = str(path)
    data = read_file_bytes(path, "PLY file")
    fmt, elements, start = _parse_header(data, where)
    _check_claims(fmt, elements, wanted, len(data) - start, where)
    body = _AsciiBody(data, start, where) if fmt == "ascii" else _BinaryBody(
        data, start, _FORMATS[fmt], where)
    out = {}
    for el in elements:
        if not (wanted - set(out)):
            break
        try:
            out[el.name] = _read_element(body, el, where)
        except InputError as err:
            if fmt == "ascii" and "shorter than its header" in err.message:
                raise _ascii_problem(body, el, where) from None
            raise
    return out


def _check_claims(fmt: str, elements: list[_Element], wanted: set[str], left: int,
                  where: str) -> None:
    """The header's element counts against the body's size, before anything is allocated: a
    100 KB file claiming 2e8 vertices is an error naming the claim, not gigabytes of memory.
    Each record takes at least its scalars' and list lengths' bytes (binary), or two characters
    per value (ASCII: a digit and a separator)."""
    needed = 0
    todo = set(wanted)
    for el in elements:
        if not todo:
            break
        todo.discard(el.name)
        if fmt == "ascii":
            per_record = 2 * len(el.props)
        else:
            per_record = sum(np.dtype(p.count_code if p.is_list else p.code).itemsize
                             for p in el.props)
        needed += el.count * per_record
        if needed > left:
            raise _truncated(where, el, needed, left)


def _ascii_problem(body: _AsciiBody, el: _Element, where: str) -> InputError:
    """Why an ASCII PLY body ran out of values: a non-numeric token (with its line) or truncation."""
    n_tokens = len(body.text.split())
    if n_tokens > len(body.vals):
        lineno, line = body.token_line(len(body.vals))
        return InputError(f"line {lineno} is not numeric: {line[:80]!r}",
                          where=where, hint="fix or remove that line, or re-export the file")
    return InputError(f"the file is shorter than its header says: element '{el.name}' needs "
                      f"{el.count} records but the file ends early (truncated copy?)",
                      where=where, hint="copy or export the file again")


def read_ply(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read the vertices of a PLY file (ASCII or binary, any byte order).

    Returns ``(xyz, fields)``: (N, 3) float64 coordinates from the ``x``, ``y``, ``z`` properties and
    the other scalar vertex properties by name (in their own dtype).  List properties on vertices are
    ignored.  Raises :class:`InputError` naming the file for anything it cannot read.
    """
    where = str(path)
    return _vertices(_read_ply_elements(path, {"vertex"}), where)


def read_ply_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY mesh: ``(vertices (N, 3) float64, faces (M, 3) int64)``.

    Polygons are split into triangle fans (v0, vi, vi+1); faces with fewer than three corners are
    dropped.  A file without a face element gives an empty (0, 3) face array.  Indices outside the
    vertex range raise :class:`InputError`.
    """
    where = str(path)
    els = _read_ply_elements(path, {"vertex", "face"})
    xyz, _ = _vertices(els, where)
    faces = np.zeros((0, 3), dtype=np.int64)
    face = els.get("face")
    if face:
        key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
        if key is None:
            key = next((k for k, v in face.items() if isinstance(v, (_Ragged, np.ndarray))
                        and (isinstance(v, _Ragged) or v.ndim == 2)), None)
        if key is not None:
            faces = _triangulate(face[key])
    if len(faces):
        lo, hi = int(faces.min()), int(faces.max())
        if lo < 0 or hi >= len(xyz):
            bad = lo if lo < 0 else hi
            raise InputError(f"a face refers to vertex {bad} but the file has {len(xyz)} vertices",
                             where=where, hint="the mesh is corrupt; re-export it")
    return xyz, faces


def _vertices(els, where: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(xyz, scalar fields) of the vertex element read by :func:`_read_ply_elements`."""
    props = els.get("vertex")
    if props is None:
        raise InputError("the PLY file has no 'vertex' element", where=where,
                         hint="export the point cloud (vertices) as PLY")
    missing = [a for a in "xyz" if a not in props]
    if missing:
        raise InputError(f"the PLY vertices have no {'/'.join(missing)} property "
                         f"(found: {', '.join(props) or 'none'})", where=where,
                         hint="export the vertex coordinates as x, y, z")
    xyz = np.column_stack([np.asarray(props[a], dtype=np.float64) for a in "xyz"])
    fields = {k: v for k, v in props.items()
              if k not in ("x", "y", "z") and isinstance(v, np.ndarray) and v.ndim == 1}
    return xyz, fields


def _triangulate(lists) -> np.ndarray:
    """Triangle fans of polygons given as a (M, k) array or a :class:`_Ragged`."""
    if isinstance(lists, np.ndarray):
        a = lists.astype(np.int64).reshape(len(lists), -1)
        k = a.shape[1]
        if k < 3:
            return np.zeros((0, 3), dtype=np.int64)
        if k == 3:
            return a
        j = np.arange(1, k - 1)
        tri = np.stack([np.repeat(a[:, :1], k - 2, axis=1), a[:, j], a[:, j + 1]], axis=2)
        return tri.reshape(-1, 3)
    counts = lists.counts.astype(np.int64)
    values = lists.values.astype(np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    ntri = np.maximum(counts - 2, 0)
    poly = np.repeat(np.arange(len(counts)), ntri)
    if len(poly) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    tri_start = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    j = np.arange(len(poly)) - tri_start[poly] + 1       # 1 .. n-2 within each polygon
    base = first[poly]
    return np.column_stack([values[base], values[base + j], values[base + j + 1]])


def ply_vertex_count(path) -> int | None:
    """The vertex count declared in a PLY header (reads only the header), or None if unreadable."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
        _, elements, _ = _parse_header(head, str(path))
    except (OSError, InputError):
        return None
    return next((el.count for el in elements if el.name == "vertex"), None)

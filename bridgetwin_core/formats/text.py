"""Plain-text point clouds: XYZ, TXT, CSV, ASC and PTS.

One point per line, values separated by whitespace, commas or semicolons (a semicolon-separated file
may use decimal commas).  An optional header line names the columns (``x y z intensity``,
CloudCompare's ``//X,Y,Z,R,G,B``); the coordinates are the columns named x, y, z, else the first
three columns.  A PTS file may start with a point-count line (and Leica PTS files repeat one before
every scan).  Parsing is vectorised (:func:`.tokens.leading_floats` over the whole text, about 0.3 s per million
lines on this machine); a line that does not parse is reported with its line number.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import read_file_bytes
from .tokens import leading_floats

_NUM = re.compile(r"^[+-]?(?:\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|nan|inf|infinity)$",
                  re.IGNORECASE)
_PTS_NAMES = {1: ["intensity"], 3: ["red", "green", "blue"], 4: ["intensity", "red", "green", "blue"]}
_MAX_PREAMBLE = 50          # lines searched for the first data line


def _is_num(token: str) -> bool:
    return bool(_NUM.match(token))


def _split(line: str, sep: str | None) -> list[str]:
    if sep is None:
        return line.split()
    return [t.strip() for t in line.split(sep) if t.strip() != ""]


def _read_text_file(path: Path) -> str:
    where = str(path)
    raw = read_file_bytes(path, "point file")
    if b"\x00" in raw[:4096]:
        raise InputError("this is a binary file, not a text point cloud", where=where,
                         hint="check the file extension (binary PLY/LAS/E57 files have their own)")
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def read_text(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read an XYZ/TXT/CSV/ASC/PTS point file.

    Returns ``(xyz, fields)``: (N, 3) float64 and the other columns by name (the header's names, for
    PTS ``intensity``/``red``/``green``/``blue``, else ``column_4``, ``column_5``, ... counted from 1).
    Numeric columns are float64; a column with non-numeric values (a class name, say) is kept as
    strings.  Raises :class:`InputError` with the line number of the first line that does not parse.
    """
    path = Path(path)
    where = str(path)
    text = _read_text_file(path)
    lines_iter = text.split("\n", _MAX_PREAMBLE + 1)
    pre = _preamble(lines_iter, where)
    body = text[sum(len(l) + 1 for l in lines_iter[:pre.first]):]
    if pre.sep in (";", ","):
        if pre.decimal_comma:
            body = body.replace(",", ".")
        body = body.replace(pre.sep, " ")
    cols = _columns(body, pre.first + 1, where, path.suffix.lower() == ".pts")
    ncols = len(cols)
    names = _column_names(pre.header, ncols, path.suffix.lower())
    ix = _xyz_columns(cols, names, where)
    xyz = np.column_stack([cols[j] for j in ix]) if len(cols[0]) else np.zeros((0, 3))
    fields = {names[j]: cols[j] for j in range(ncols) if j not in ix}
    return np.ascontiguousarray(xyz, dtype=np.float64), fields


@dataclass
class _Preamble:
    """What precedes the data of a text point file."""

    first: int                  # 0-based line number of the first data line
    sep: str | None             # ";", "," or None (whitespace)
    decimal_comma: bool         # a ";"-separated file written with decimal commas
    header: list[str] | None    # the column names of the last header line, if any


def _preamble(lines: list[str], where: str) -> _Preamble:
    """Find the first data line (at least three numeric values) among the first
    :data:`_MAX_PREAMBLE` lines, its separator, and the header line before it."""
    header: list[str] | None = None
    for i, line in enumerate(lines[:_MAX_PREAMBLE + 1]):
        s = line.strip()
        if not s:
            continue
        if ";" in s:
            cand_sep = ";"
        elif "," in s:
            cand_sep = ","
        else:
            cand_sep = None
        toks = _split(s, cand_sep)
        dc = cand_sep == ";" and "," in s
        ntoks = [t.replace(",", ".") for t in toks] if dc else toks
        if len(ntoks) >= 3 and all(_is_num(t) for t in ntoks[:3]):
            return _Preamble(first=i, sep=cand_sep, decimal_comma=dc, header=header)
        if len(toks) == 1 and re.fullmatch(r"\d+", toks[0]):
            continue                       # a PTS point-count line
        # a header or comment line: keep the last one as the column names
        names = s.lstrip("#/").strip()
        header = _split(names, cand_sep) if names else None
    raise InputError("no line with three numeric values (x y z) in the first "
                     f"{_MAX_PREAMBLE} lines", where=where,
                     hint="a text point file needs one point per line: x y z [more columns]")


def _columns(body: str, first_lineno: int, where: str, pts: bool) -> list[np.ndarray]:
    """The columns of the data lines ``body`` (whitespace-separated; ``first_lineno`` 1-based):
    parsed in one vectorised pass when every line is numeric and as wide as the first, else line
    by line (:func:`_slow_parse`)."""
    first_line = body.split("\n", 1)[0]
    ncols = len(first_line.split())
    if not all(_is_num(t) for t in first_line.split()):
        return _slow_parse(body.split("\n"), ncols, first_lineno, where, False, allow_text=True)
    vals, complete = leading_floats(body)
    lines = body.split("\n")
    n_lines = len(lines) - lines.count("") - lines.count("\r")
    if complete and vals.size == n_lines * ncols:
        table = vals.reshape(n_lines, ncols)
        return [table[:, j] for j in range(ncols)]
    return _slow_parse(lines, ncols, first_lineno, where, pts)


def _xyz_columns(cols: list[np.ndarray], names: list[str], where: str) -> list[int]:
    """The indices of the x, y, z columns: those named so, else the first three numeric ones."""
    lower = [n.lower() for n in names]
    if all(a in lower for a in "xyz"):
        ix = [lower.index(a) for a in "xyz"]
    else:
        ix = [j for j, c in enumerate(cols) if c.dtype.kind == "f"][:3]
    if len(ix) < 3 or any(cols[j].dtype.kind != "f" for j in ix):
        raise InputError("the x, y, z columns are not all numeric", where=where,
                         hint="put x y z in the first three columns")
    return ix


def _column_names(header: list[str] | None, ncols: int, suffix: str) -> list[str]:
    if header is not None and len(header) == ncols:
        names, seen = [], set()
        for j, h in enumerate(header):
            h = h.strip().strip('"').strip("'") or f"column_{j + 1}"
            while h in seen:
                h += "_"
            seen.add(h)
            names.append(h)
        return names
    extra = _PTS_NAMES.get(ncols - 3) if suffix == ".pts" else None
    names = ["x", "y", "z"] + (extra or [f"column_{j + 1}" for j in range(3, ncols)])
    return names


def _slow_parse(lines: list[str], ncols: int, first_lineno: int, where: str, pts: bool,
                allow_text: bool = False) -> list[np.ndarray]:
    """Line-by-line parse (used only when the fast path failed): finds the bad line or, for PTS,
    drops the per-scan point-count lines; with ``allow_text`` keeps non-numeric columns as strings."""
    rows, linenos = [], []
    for k, line in enumerate(lines):
        toks = line.split()
        if not toks:
            continue
        if pts and len(toks) == 1 and toks[0].isdigit():
            continue
        lineno = first_lineno + k
        if len(toks) != ncols:
            raise InputError(f"line {lineno} has {len(toks)} values, expected {ncols} like the first "
                             f"data line: {line.strip()[:80]!r}", where=where,
                             hint="fix or remove that line")
        if not allow_text:
            bad = [t for t in toks if not _is_num(t)]
            if bad:
                raise InputError(f"line {lineno} is not numeric ({bad[0]!r}): {line.strip()[:80]!r}",
                                 where=where, hint="fix or remove that line")
        rows.append(toks)
        linenos.append(lineno)
    if not rows:
        return [np.zeros(0) for _ in range(ncols)]
    table = np.array(rows, dtype=object)
    cols = []
    for j in range(ncols):
        col = table[:, j].astype(str)
        try:
            cols.append(col.astype(np.float64))
        except ValueError:
            if not allow_text:
                bad = next(i for i, t in enumerate(col) if not _is_num(t))
                raise InputError(f"line {linenos[bad]} is not numeric ({col[bad]!r} in "
                                 f"column {j + 1})", where=where,
                                 hint="fix or remove that line") from None
            cols.append(col)
    return cols

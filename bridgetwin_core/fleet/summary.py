"""The fleet summary in OUTDIR: ``summary.csv``, ``summary.json`` and ``index.html``.

One row per bridge: points, elements, time, C2C and exact figures, flags, errors.  The HTML page
is one static file (no server, no downloads): a table that sorts by any column (click a heading;
``index.html#sort=-c2c`` opens it sorted, ``-`` for descending), the QA thumbnails, and links to
each bridge's files.
"""

from __future__ import annotations

import csv
import html
import io
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from ..files import plain, write_bytes_atomic
from .step import BridgeRecord


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    value: Callable[[BridgeRecord], object]       # the raw value (CSV, JSON, sorting)
    unit: str = ""                                 # "cm": metres shown as centimetres


def _attr(name):
    return lambda r: getattr(r, name)


COLUMNS = [
    Column("name", "bridge", lambda r: r.name),
    Column("status", "status", lambda r: "skipped" if r.reused else r.status),
    Column("points", "points", lambda r: r.points),
    Column("elements", "elements", lambda r: r.elements),
    Column("solids", "solids", lambda r: r.solids),
    Column("seconds", "time (s)", lambda r: round(r.seconds, 2)),
    Column("peak_mb", "peak MB", lambda r: None if r.peak_mb is None else round(r.peak_mb)),
    Column("c2c", "C2C (cm)", _attr("c2c"), "cm"),
    Column("c2c_nn", "C2C NN (cm)", _attr("c2c_nn"), "cm"),
    Column("exact_c2c", "exact C2C (cm)", _attr("exact_c2c"), "cm"),
    Column("exact_real_to_model", "real→model (cm)", _attr("exact_real_to_model"), "cm"),
    Column("exact_real_to_model_p99", "real→model p99 (cm)", _attr("exact_real_to_model_p99"), "cm"),
    Column("covered_share", "covered", lambda r: r.covered_share),
    Column("model_to_truth", "model→truth (cm)", _attr("model_to_truth"), "cm"),
    Column("flags", "flags", lambda r: len(r.flags)),
    Column("warnings", "warnings", lambda r: r.warnings),
    Column("error", "error", lambda r: r.error),
]


def write_csv(records: list[BridgeRecord], path) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c.key for c in COLUMNS] + ["input"])
    for r in records:
        w.writerow(["" if (v := c.value(r)) is None else v for c in COLUMNS] + [r.input])
    return write_bytes_atomic(path, buf.getvalue().encode("utf-8"), what="summary CSV")


def write_json(records: list[BridgeRecord], path, meta: dict) -> Path:
    ok = sum(r.status == "ok" for r in records)
    data = {**meta, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "bridges": len(records),
            "ok": ok, "failed": len(records) - ok, "skipped": sum(r.reused for r in records),
            "records": [r.to_dict() for r in records]}
    text = json.dumps(plain(data), indent=2) + "\n"
    return write_bytes_atomic(path, text.encode("utf-8"), what="summary JSON")


def _cell(c: Column, r: BridgeRecord) -> str:
    v = c.value(r)
    if v is None or v == "":
        return '<td data-v=""></td>'
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        shown = f"{v * 100:.2f}" if c.unit == "cm" else (f"{v:.0%}" if c.key == "covered_share"
                                                         else f"{v:,}")
        return f'<td class="n" data-v="{v!r}">{shown}</td>'
    if c.key == "name":
        return f'<td data-v="{html.escape(r.name)}"><a href="{html.escape(r.name)}/">{html.escape(r.name)}</a></td>'
    cls = f' class="{html.escape(str(v))}"' if c.key == "status" else ""
    return f'<td{cls} data-v="{html.escape(str(v))}">{html.escape(str(v))}</td>'


def _row(r: BridgeRecord) -> str:
    qa = r.outputs.get("qa")
    thumb = (f'<a href="{html.escape(r.name)}/{html.escape(qa)}"><img loading="lazy" alt="QA" '
             f'src="{html.escape(r.name)}/{html.escape(qa)}"></a>') if qa else ""
    files = " ".join(f'<a href="{html.escape(r.name)}/{html.escape(f)}">{html.escape(k)}</a>'
                     for k, f in r.outputs.items())
    flags = html.escape("; ".join(r.flags))
    cells = "".join(_cell(c, r) for c in COLUMNS)
    return (f'<tr title="{flags}"><td class="thumb">{thumb}</td>{cells}'
            f'<td class="files">{files}</td></tr>')


_STYLE = """
body{font:14px system-ui,sans-serif;margin:1em}table{border-collapse:collapse}
th,td{border-bottom:1px solid #ddd;padding:3px 6px;vertical-align:middle}
th[data-key]{cursor:pointer;background:#f3f3f3;position:sticky;top:0}
th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}
td.n{text-align:right;font-variant-numeric:tabular-nums}td.failed{color:#b00;font-weight:bold}
td.thumb img{width:220px;display:block}td.files a{margin-right:.4em}
"""

# Sorts rows by the data-v of a column: numbers numerically, text alphabetically, blanks last.
_SCRIPT = """
(function(){
const table=document.getElementById('fleet'),body=table.tBodies[0];
const heads=[...table.tHead.rows[0].cells];
function sortBy(key,desc){
  const i=heads.findIndex(h=>h.dataset.key===key);if(i<0)return;
  const val=r=>r.cells[i].dataset.v, num=v=>v!==''&&!isNaN(v);
  const rows=[...body.rows].sort((a,b)=>{
    const x=val(a),y=val(b);
    if(x===''||y==='')return (x==='')-(y==='');
    const c=num(x)&&num(y)?x-y:x.localeCompare(y,undefined,{numeric:true});
    return desc?-c:c;});
  rows.forEach(r=>body.appendChild(r));
  heads.forEach(h=>h.classList.remove('asc','desc'));heads[i].classList.add(desc?'desc':'asc');
  table.dataset.sorted=(desc?'-':'')+key;}
heads.forEach(h=>{if(!h.dataset.key)return;h.addEventListener('click',()=>{
  const desc=h.classList.contains('asc');sortBy(h.dataset.key,desc);
  history.replaceState(null,'','#sort='+(desc?'-':'')+h.dataset.key);});});
const m=/sort=(-?)([\\w]+)/.exec(location.hash);if(m)sortBy(m[2],m[1]==='-');
})();
"""


def write_html(records: list[BridgeRecord], path, meta: dict) -> Path:
    ok = sum(r.status == "ok" for r in records)
    heads = "".join(f'<th data-key="{c.key}">{html.escape(c.title)}</th>' for c in COLUMNS)
    rows = "\n".join(_row(r) for r in records)
    text = (f"<!doctype html><html><head><meta charset=\"utf-8\"><title>bridgetwin fleet</title>"
            f"<style>{_STYLE}</style></head><body>"
            f"<h1>Bridge stock: {len(records)} bridges, {ok} ok, {len(records) - ok} failed</h1>"
            f"<p>code {html.escape(str(meta.get('code_version', '')))}; click a heading to sort; "
            f"distances in cm; QA pictures coloured 0 (blue) to 5 cm (red).</p>"
            f'<table id="fleet"><thead><tr><th>QA</th>{heads}<th>files</th></tr></thead>'
            f"<tbody>\n{rows}\n</tbody></table><script>{_SCRIPT}</script></body></html>\n")
    return write_bytes_atomic(path, text.encode("utf-8"), what="fleet index")


def write_summary(records: list[BridgeRecord], outdir, meta: Optional[dict] = None) -> dict:
    """All three summary files; returns their paths by kind."""
    out = Path(outdir)
    meta = meta or {}
    return {"csv": write_csv(records, out / "summary.csv"),
            "json": write_json(records, out / "summary.json", meta),
            "html": write_html(records, out / "index.html", meta)}

// Meshes web-ifc (That Open engine) makes of an IFC file: one JSON line per element with geometry,
// {"id": STEP id, "triangles": n, "volume": signed volume of its triangles (m3), "parts": [{"item": STEP
// id of the representation item web-ifc meshed, "triangles", "volume"}, ...]}.
// Usage: node tests/webifc_meshes.js FILE.ifc
"use strict";
const fs = require("fs");
const WebIFC = require("web-ifc");

function apply(m, x, y, z) {            // column-major 4x4
  return [m[0] * x + m[4] * y + m[8] * z + m[12], m[1] * x + m[5] * y + m[9] * z + m[13],
          m[2] * x + m[6] * y + m[10] * z + m[14]];
}

async function main() {
  const api = new WebIFC.IfcAPI();
  await api.Init();
  const model = api.OpenModel(new Uint8Array(fs.readFileSync(process.argv[2])));
  const out = new Map();
  api.StreamAllMeshes(model, (mesh) => {
    let triangles = 0, volume = 0;
    const parts = [];
    for (let g = 0; g < mesh.geometries.size(); g++) {
      let t0 = triangles, v0 = volume;
      const pg = mesh.geometries.get(g);
      const geom = api.GetGeometry(model, pg.geometryExpressID);
      const v = api.GetVertexArray(geom.GetVertexData(), geom.GetVertexDataSize());
      const ix = api.GetIndexArray(geom.GetIndexData(), geom.GetIndexDataSize());
      const m = pg.flatTransformation;
      const p = (i) => apply(m, v[6 * i], v[6 * i + 1], v[6 * i + 2]);
      for (let t = 0; t + 2 < ix.length; t += 3) {
        const a = p(ix[t]), b = p(ix[t + 1]), c = p(ix[t + 2]);
        volume += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                   + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6;
        triangles++;
      }
      geom.delete();
      parts.push({item: pg.geometryExpressID, triangles: triangles - t0, volume: volume - v0});
    }
    const prev = out.get(mesh.expressID) || {triangles: 0, volume: 0, parts: []};
    out.set(mesh.expressID, {triangles: prev.triangles + triangles, volume: prev.volume + volume,
                             parts: prev.parts.concat(parts)});
  });
  for (const [id, r] of out) console.log(JSON.stringify({id, ...r}));
  api.CloseModel(model);
}

main().catch((e) => { console.error(String(e)); process.exit(1); });

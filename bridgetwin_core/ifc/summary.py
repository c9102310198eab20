"""Read back what an IFC file holds (for the command-line summary and the tests)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import ifcopenshell
import ifcopenshell.util.element

from ..errors import InputError

__all__ = ["read_ifc_summary"]


def _spatial_tree(entity) -> dict[str, Any]:
    node = {"class": entity.is_a(), "name": entity.Name,
            "predefined_type": ifcopenshell.util.element.get_predefined_type(entity),
            "elements": [], "children": []}
    if hasattr(entity, "UsageType"):
        node["usage_type"] = entity.UsageType
    for rel in getattr(entity, "ContainsElements", ()) or ():
        node["elements"] += [e.Name for e in rel.RelatedElements]
    for rel in entity.IsDecomposedBy or ():
        node["children"] += [_spatial_tree(c) for c in rel.RelatedObjects
                             if c.is_a("IfcSpatialElement") or c.is_a("IfcSpatialStructureElement")]
    return node


def read_ifc_summary(path) -> dict[str, Any]:
    """A plain-dict summary of an IFC file.

    Keys: ``schema``; ``project`` (name); ``length_unit``; ``spatial`` (the tree from the site down:
    class, name, predefined_type, usage_type, contained element names, children); ``classes``
    (IfcElement class -> count, slices included); ``predefined_types`` (class -> {type -> count}, the
    ObjectType when PredefinedType is USERDEFINED); ``elements`` (one dict per element that is not a
    slice: name, class, type, global_id, n_slices, psets); ``pset_counts`` (pset name -> count);
    ``n_solids`` (IfcExtrudedAreaSolid count); ``body_items`` (class of every Body item -> count);
    ``alignments`` (IfcAlignment names); ``map_conversion`` (Eastings, Northings,
    OrthogonalHeight, crs) or None; ``project_psets``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such IFC file", where=str(path))
    try:
        f = ifcopenshell.open(str(path))
    except Exception as err:  # ifcopenshell raises various errors for broken files
        raise InputError(f"cannot read the IFC file ({err})", where=str(path),
                         hint="is it an IFC (STEP) file?") from None
    projects = f.by_type("IfcProject")
    project = projects[0] if projects else None
    length_unit = None
    if project is not None and project.UnitsInContext:
        for u in project.UnitsInContext.Units:
            if u.is_a("IfcNamedUnit") and u.UnitType == "LENGTHUNIT":
                length_unit = ((getattr(u, "Prefix", None) or "") + (getattr(u, "Name", None) or "")).lower() \
                    or None
    sites = f.by_type("IfcSite")
    elements = sorted(f.by_type("IfcElement"), key=lambda e: e.id())
    classes = Counter(e.is_a() for e in elements)
    types: dict[str, Counter] = {}
    pset_counts: Counter = Counter()
    top = []
    for e in elements:
        t = ifcopenshell.util.element.get_predefined_type(e)
        types.setdefault(e.is_a(), Counter())[t] += 1
        psets = ifcopenshell.util.element.get_psets(e)
        pset_counts.update(psets.keys())
        if ifcopenshell.util.element.get_aggregate(e) is None:
            parts = ifcopenshell.util.element.get_parts(e) or []
            top.append({"name": e.Name, "class": e.is_a(), "type": t, "global_id": e.GlobalId,
                        "n_slices": len(parts), "psets": {k: {p: v for p, v in d.items() if p != "id"}
                                                         for k, d in psets.items()}})
    conv = None
    convs = f.by_type("IfcMapConversion")
    if convs:
        c = convs[0]
        conv = {"Eastings": c.Eastings, "Northings": c.Northings, "OrthogonalHeight": c.OrthogonalHeight,
                "crs": c.TargetCRS.Name if c.TargetCRS else None}
    return {
        "schema": f.schema_identifier,
        "project": project.Name if project else None,
        "length_unit": length_unit,
        "spatial": [_spatial_tree(s) for s in sites],
        "classes": dict(classes),
        "predefined_types": {k: dict(v) for k, v in types.items()},
        "elements": top,
        "pset_counts": dict(pset_counts),
        "n_solids": len(f.by_type("IfcExtrudedAreaSolid")),
        "body_items": dict(Counter(i.is_a() for e in elements if e.Representation
                                   for r in e.Representation.Representations
                                   if r.RepresentationIdentifier == "Body" for i in r.Items)),
        "alignments": ([a.Name for a in f.by_type("IfcAlignment")] if f.schema_identifier != "IFC4" else []),
        "map_conversion": conv,
        "project_psets": ({k: {p: v for p, v in d.items() if p != "id"}
                           for k, d in ifcopenshell.util.element.get_psets(project).items()}
                          if project else {}),
    }

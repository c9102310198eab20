"""Triangulate the elements of any IFC file and bring them into a point cloud's local frame."""

from __future__ import annotations

import contextlib
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..kinds import label_of_ifc
from ..progress import report

#: The fastest kernel for extruded solids on this kind of machine (~2 ms a shape, ~16 ms default).
GEOMETRY_LIBRARY = "hybrid-cgal-simple-opencascade"


@dataclass
class ElementMesh:
    """The triangles of one IFC element (metres, the file's engineering frame until moved)."""

    guid: str
    name: str
    ifc_class: str
    label: str                  # slab / pier / piercap / girder, or the IFC class for others
    component: str              # name of the top-level element it belongs to (itself if none)
    component_guid: str
    vertices: np.ndarray        # (n, 3) float64
    faces: np.ndarray           # (m, 3) int64


@dataclass
class MapConversion:
    """IfcMapConversion: model (project length units) -> map coordinates -> metres."""

    eastings: float = 0.0
    northings: float = 0.0
    height: float = 0.0
    x_abscissa: float = 1.0
    x_ordinate: float = 0.0
    scale: float = 1.0
    factors: tuple = (1.0, 1.0, 1.0)
    map_unit_scale: float = 1.0       # metres per map unit
    present: bool = False

    def apply(self, xyz_project_units: np.ndarray) -> np.ndarray:
        """Project-unit coordinates (N, 3) -> global coordinates in metres."""
        theta = np.arctan2(self.x_ordinate, self.x_abscissa)
        c, s = np.cos(theta), np.sin(theta)
        fx, fy, fz = self.factors
        x, y, z = xyz_project_units[:, 0], xyz_project_units[:, 1], xyz_project_units[:, 2]
        e = self.scale * (fx * c * x - fy * s * y) + self.eastings
        n = self.scale * (fx * s * x + fy * c * y) + self.northings
        h = self.scale * fz * z + self.height
        return np.column_stack([e, n, h]) * self.map_unit_scale


@dataclass
class IfcGeometry:
    """Everything :func:`triangulate_ifc` read from one file."""

    path: str
    elements: list[ElementMesh]
    unit_scale: float                  # metres per project length unit
    map_conversion: MapConversion
    schema: str = ""
    warnings: list[str] = field(default_factory=list)


def _open(path) -> "object":
    import ifcopenshell
    p = Path(path)
    if not p.is_file():
        raise InputError("IFC file not found", where=str(p), hint="check the path")
    try:
        return ifcopenshell.open(str(p))
    except Exception as exc:  # ifcopenshell raises several kinds for broken files
        raise InputError(f"cannot read the file as IFC ({type(exc).__name__}: {exc})", where=str(p),
                         hint="is it an IFC (STEP) file? try opening it in an IFC viewer") from None


#: An entity instance line of a STEP (ISO 10303-21) file: ``#123=IFCWALL(...)``.
_INSTANCE = re.compile(rb"(?m)^[ \t]*#[0-9]+[ \t]*=")


def check_complete(path, ifc) -> None:
    """Raise :class:`InputError` when the STEP file at ``path`` is cut short (no closing
    ``END-ISO-10303-21;``) or when ifcopenshell read fewer entity instances than the file has
    (lines it could not parse): either would be scored as if the part that is there were the
    whole model.  Files that are not plain STEP (ifcZIP, ifcXML) are left to ifcopenshell."""
    data = Path(path).read_bytes()
    if not data.lstrip().startswith(b"ISO-10303-21;"):
        return
    if not data.rstrip().endswith(b"END-ISO-10303-21;"):
        last = data.rstrip().rsplit(b"\n", 1)[-1][:60].decode("ascii", "replace")
        raise InputError(f"the IFC file is truncated: it ends in the middle (last line "
                         f"'{last}...') instead of with END-ISO-10303-21;", where=str(path),
                         hint="the file was cut short (an interrupted copy or export?): "
                              "export or copy it again")
    in_file = len(_INSTANCE.findall(data))
    read = len(getattr(ifc, "wrapped_data", ifc).entity_names())
    if read < in_file:
        raise InputError(f"only {read} of the {in_file} entity instances of the IFC file could be "
                         "read; the rest are malformed", where=str(path),
                         hint="repair or re-export the file (python -m ifcopenshell.validate "
                              "lists the broken lines)")


def element_label(element) -> str:
    """The kind label (slab / pier / piercap / girder; :func:`..kinds.label_of_ifc`) from the IFC
    class and (predefined or object) type; the IFC class name for anything else."""
    import ifcopenshell.util.element as ue
    try:
        ptype = ue.get_predefined_type(element) or ""
    except Exception:
        ptype = ""
    ptype = str(ptype).upper()
    return label_of_ifc(element.is_a, ptype) or element.is_a()


def _top_component(element):
    import ifcopenshell.util.element as ue
    top = element
    for _ in range(32):
        parent = ue.get_aggregate(top)
        if parent is None or not parent.is_a("IfcElement"):
            break
        top = parent
    return top


def read_map_conversion(ifc) -> MapConversion:
    """The file's IfcMapConversion (identity when it has none), units resolved from the file."""
    import ifcopenshell.util.geolocation as geo
    import ifcopenshell.util.unit as uu
    unit = float(uu.calculate_unit_scale(ifc))
    params = geo.get_helmert_transformation_parameters(ifc)
    if params is None:
        return MapConversion(map_unit_scale=unit, scale=1.0, present=False)
    map_scale = unit                       # no MapUnit: the map is in project length units
    ops = ifc.by_type("IfcCoordinateOperation")
    crs = getattr(ops[0], "TargetCRS", None) if ops else None
    mu = getattr(crs, "MapUnit", None) if crs is not None and crs.is_a("IfcProjectedCRS") else None
    if mu is not None:
        if mu.is_a("IfcSIUnit"):
            map_scale = float(uu.get_prefix_multiplier(mu.Prefix))
        elif mu.is_a("IfcConversionBasedUnit"):
            base = mu.ConversionFactor.UnitComponent
            map_scale = float(mu.ConversionFactor.ValueComponent.wrappedValue) * \
                float(uu.get_prefix_multiplier(getattr(base, "Prefix", None)))
    return MapConversion(float(params.e), float(params.n), float(params.h), float(params.xaa),
                         float(params.xao), float(params.scale),
                         (float(params.factor_x), float(params.factor_y), float(params.factor_z)),
                         map_scale, True)


def _untriangulated(products, elements: list[ElementMesh]) -> list[str]:
    """A warning naming the elements with a body that gave no triangles (their geometry could
    not be processed): the evaluation then scores the model without them."""
    done = {e.guid for e in elements}
    missing = [p for p in products if p.GlobalId not in done]
    if not missing:
        return []
    names = ", ".join(f"{p.Name or '#' + str(p.id())} ({p.is_a()})" for p in missing[:10])
    more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
    return [f"{len(missing)} of the {len(products)} IFC elements with a body gave no triangles and "
            f"are missing from the evaluation: {names}{more}"]


@contextlib.contextmanager
def quiet_stdout():
    """Silence file descriptor 1 for a while: ifcopenshell 0.9.0's IfcSectionedSolidHorizontal
    prints its cross-section loops there from C++, which would garble a command's output."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:                    # no real stdout (embedded interpreters): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def triangulate_ifc(path, *, progress=None) -> IfcGeometry:
    """Triangulate every element with a body in the IFC file at ``path``.

    Uses the ifcopenshell.geom iterator with world coordinates and the hybrid CGAL kernel (fastest
    for extrusions; threads do not help on small machines, so one is used).  Vertices come out in
    metres in the file's engineering frame.  Each element carries its label and the top-level
    element it is aggregated under (slices -> their component, via IfcRelAggregates).  Raises
    :class:`InputError` for a missing or unreadable file and for a file without geometry.
    """
    import ifcopenshell
    import ifcopenshell.geom
    import ifcopenshell.util.unit as uu

    ifc = _open(path)
    check_complete(path, ifc)
    unit = float(uu.calculate_unit_scale(ifc))
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    products = [e for e in ifc.by_type("IfcElement") if getattr(e, "Representation", None)]
    elements: list[ElementMesh] = []
    fallback: list[bool] = []          # from a Body-FallBack representation
    warnings: list[str] = []
    with quiet_stdout():
        if products:
            try:
                it = ifcopenshell.geom.iterator(settings, ifc, 1, include=products,
                                                geometry_library=GEOMETRY_LIBRARY)
                ok = it.initialize()
            except Exception as exc:
                raise InputError(f"the IFC geometry cannot be processed ({exc})", where=str(path)) from None
            done = 0
            while ok:
                shape = it.get()
                el = ifc.by_id(shape.id)
                geom = shape.geometry
                v = np.asarray(geom.verts, dtype=np.float64).reshape(-1, 3)
                f = np.asarray(geom.faces, dtype=np.int64).reshape(-1, 3)
                if len(f):
                    top = _top_component(el)
                    lab = element_label(top) if top is not el else element_label(el)
                    if lab == top.is_a() and top is not el:
                        lab = element_label(el)
                    elements.append(ElementMesh(el.GlobalId, el.Name or f"#{el.id()}", el.is_a(), lab,
                                                top.Name or f"#{top.id()}", top.GlobalId, v, f))
                    fallback.append(getattr(shape, "context", "") == "Body-FallBack")
                done += 1
                report(progress, "triangulating the IFC", done / len(products))
                if not it.next():
                    break
    # an element with a Body-FallBack is measured on it: the writer adds one where the Body is an
    # IfcSectionedSolidHorizontal, which ifcopenshell's kernels build wrongly (OpenCASCADE's end
    # caps, IfcOpenShell#7674: a skewed deck came out at 130 of 345 m3; CGAL builds none of it)
    fell_back = {e.guid for e, fb in zip(elements, fallback) if fb}
    elements = [e for e, fb in zip(elements, fallback) if fb or e.guid not in fell_back]
    if not elements:
        raise InputError("the IFC file has no element with triangulable geometry", where=str(path),
                         hint="export the model with body representations (IfcShapeRepresentation)")
    warnings += _untriangulated(products, elements)
    return IfcGeometry(str(path), elements, unit, read_map_conversion(ifc), ifc.schema, warnings)

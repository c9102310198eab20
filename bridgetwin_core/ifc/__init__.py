"""IFC export of a fitted :class:`~bridgetwin_core.model.BridgeModel` (IFC4X3_ADD2 or IFC4)."""

from .summary import read_ifc_summary
from .writer import SCHEMAS, write_ifc

__all__ = ["SCHEMAS", "write_ifc", "read_ifc_summary"]

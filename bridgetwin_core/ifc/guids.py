"""Deterministic IFC GlobalIds: the same bridge gets the same GlobalIds, however it is reached.

The rule: a GlobalId is the uuid5 of (the model key, the entity's role key), compressed to IFC's
22 characters.  The model key is the input's *content identity*
(:func:`bridgetwin_core.loading.content_identity`: a digest of every cluster's name and points
and of the origin), so ``mini``, ``/abs/mini``, ``.`` from inside it, a copy or a renamed folder
all give the same GlobalIds, and elements can be tracked across runs with other parameters
(slices, max_edge, schema).  A changed point or a renamed cluster makes a new bridge, with new
GlobalIds.  A model built without an identity (by hand, in memory) falls back to its source and
name.  The role key names the entity within the model: ``("element", "pier_2", "slice", 3)``.
"""

from __future__ import annotations

import uuid

import ifcopenshell.guid

#: Namespace of every bridgetwin GlobalId (a uuid5 of the project URL).
NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://bridgetwin.invalid/ifc-globalid")


class GuidMaker:
    """Makes GlobalIds from a model key and a per-entity role key.

    ``GuidMaker("3f2a...")("element", "pier_2", "slice", 3)`` is always the same 22-character IFC
    GlobalId; asking twice for the same key raises ValueError (it would collide).
    """

    def __init__(self, *model_key: str):
        self._prefix = "\x1f".join(str(k) for k in model_key)
        self._seen: set[str] = set()

    @classmethod
    def for_model(cls, model) -> "GuidMaker":
        """The GuidMaker of a BridgeModel: keyed by its content identity (see the module rule),
        or by (source, name) for a model that has none."""
        identity = getattr(model, "identity", "")
        return cls("content", identity) if identity else cls(model.source, model.name)

    def __call__(self, *key) -> str:
        text = self._prefix + "\x1e" + "\x1f".join(str(k) for k in key)
        if text in self._seen:
            raise ValueError(f"GlobalId key used twice: {key!r}")
        self._seen.add(text)
        return ifcopenshell.guid.compress(uuid.uuid5(NAMESPACE, text).hex)

"""Deterministic IFC GlobalIds: the same model written twice gets the same GlobalIds."""

from __future__ import annotations

import uuid

import ifcopenshell.guid

#: Namespace of every bridgetwin GlobalId (a uuid5 of the project URL).
NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://bridgetwin.invalid/ifc-globalid")


class GuidMaker:
    """Makes GlobalIds from a model key (its source and name) and a per-entity role key.

    ``GuidMaker("scan.las", "Bridge")("element", "pier_2", "slice", 3)`` is always the same 22-character
    IFC GlobalId; asking twice for the same key raises ValueError (it would collide).
    """

    def __init__(self, *model_key: str):
        self._prefix = "\x1f".join(str(k) for k in model_key)
        self._seen: set[str] = set()

    def __call__(self, *key) -> str:
        text = self._prefix + "\x1e" + "\x1f".join(str(k) for k in key)
        if text in self._seen:
            raise ValueError(f"GlobalId key used twice: {key!r}")
        self._seen.add(text)
        return ifcopenshell.guid.compress(uuid.uuid5(NAMESPACE, text).hex)

"""Length units of input coordinates: their names and their size in metres.

At the bottom of the layers, so that the option checks, the loader and the add-on read one table.
"""

from __future__ import annotations

from .errors import InputError

#: Length units accepted for ``units`` and their size in metres (usft: the US survey foot).
UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "ft": 0.3048, "usft": 1200.0 / 3937.0}

_UNIT_ALIASES = {
    "mm": "mm", "millimetre": "mm", "millimetres": "mm", "millimeter": "mm", "millimeters": "mm",
    "cm": "cm", "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm",
    "m": "m", "metre": "m", "metres": "m", "meter": "m", "meters": "m",
    "ft": "ft", "foot": "ft", "feet": "ft",
    "usft": "usft", "us_ft": "usft", "us-ft": "usft", "ftus": "usft", "survey_ft": "usft",
    "us_survey_foot": "usft", "us_survey_feet": "usft",
}


def parse_units(units: str) -> str:
    """The canonical unit name (``mm``, ``cm``, ``m``, ``ft``, ``usft``) of ``units``."""
    key = str(units).strip().lower().replace(" ", "_")
    if key not in _UNIT_ALIASES:
        raise InputError(f"unknown units {units!r}", where="--units",
                         hint="use one of " + ", ".join(UNITS))
    return _UNIT_ALIASES[key]

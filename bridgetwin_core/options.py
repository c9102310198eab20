"""Checked command-line values, shared by ``bridgetwin`` and ``bridgetwin batch``.

Each function is an argparse ``type=``: it returns the value or raises
``argparse.ArgumentTypeError`` with one line saying what was expected, before any work starts.
"""

from __future__ import annotations

import argparse
import math

#: Seeds are whole numbers from 0 to SEED_MAX.  numpy takes any non-negative seed, but the IFC
#: records it in the run's parameter set as an IfcInteger (64-bit signed), which 2**63 overflowed
#: after the whole fit; 32 bits is the range every seed-taking tool shares.
SEED_MAX = 2**32 - 1


def _parsed(text: str, convert, expected: str):
    try:
        return convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, not {text!r}") from None


def seed(text: str) -> int:
    """A random seed, 0 to :data:`SEED_MAX`."""
    value = _parsed(text, int, "a whole-number seed")
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"the seed must be from 0 to {SEED_MAX}, not {text}")
    return value


def positive(what: str):
    """A type for a positive, finite number of ``what`` ("length in metres", "seconds", ...)."""
    def check(text: str) -> float:
        value = _parsed(text, float, f"a {what}")
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be a positive finite {what}, not {text}")
        return value
    check.__name__ = what
    return check


#: A positive, finite length in metres.
length = positive("length in metres")


def count(text: str) -> int:
    """A whole number of at least 1."""
    value = _parsed(text, int, "a whole number")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {text}")
    return value


def fraction(text: str) -> float:
    """A share: a number above 0 and at most 1."""
    value = _parsed(text, float, "a fraction")
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be above 0 and at most 1, not {text}")
    return value


def units(text: str) -> str:
    """Units of input coordinates, by symbol or name: the canonical symbol (mm, cm, m, ft, usft)."""
    from .errors import InputError
    from .units import UNITS, parse_units
    try:
        return parse_units(text)
    except InputError:
        raise argparse.ArgumentTypeError(f"unknown units {text!r} (use one of "
                                         + ", ".join(UNITS) + " or their names)") from None

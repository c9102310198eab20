"""The user-facing parameters of a run, each declared once: default, check, help, flag, UI label.

:class:`TwinParameters` shapes the fit (what ``model.parameters`` and the IFC's run property set
record), :class:`LoadParameters` the reading of a labelled cloud.  The command lines
(``bridgetwin twin``, ``bridgetwin batch``, ``scripts/twin_batch.py``), the fleet's
``BridgeParams`` and the add-on's preferences and scene properties are all built from the
:class:`Spec` in each field's metadata, so a default or a limit is changed here and nowhere else.

A default of None means "from the data": ``max_edge=None`` is the adaptive hull (a few times the
section's measured point spacing, :mod:`.fit.hull`), ``slices=None`` the deck's slice count from its
length, plan and vertical curvature and point count (:func:`.fit.slab.data_slices`); a value the
user gives overrides it, and the fitted model records what was chosen and why.  Blender cannot
store None, so the add-on keeps a switch and a length for ``max_edge`` (:func:`max_edge_from_ui` /
:func:`max_edge_to_ui`) and a count of 0 for "from the data" (:func:`count_from_ui` /
:func:`count_to_ui`): the one conversion between the two.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import options
from .errors import InputError

#: The IFC schema and the deck encoding written unless asked otherwise.
SCHEMA = "IFC4X3_ADD2"
DECK = "sectioned"
#: The radius (m) of the evaluation's local quadric spheres (the paper's CloudCompare 0.3 m).
EVALUATION_RADIUS = 0.3


@dataclass(frozen=True)
class Spec:
    """How one parameter meets its users.

    ``check``: an argparse ``type=`` of :mod:`.options` (text -> value, one-line error), also used
    on values given in code; None for switches.  ``flags``: the CLI option and its aliases, first
    the name shown.  ``ui_min`` / ``ui_soft_max``: limits of the Blender property (the soft one
    bounds its slider); ``ui``: whether the add-on's scene holds it (the batch script offers
    exactly those).  ``unset``: what ``None`` means, for help texts."""

    help: str
    flags: tuple[str, ...]
    label: str
    check: Optional[Callable[[str], Any]] = None
    metavar: Optional[str] = None
    ui: bool = False
    ui_min: Optional[float] = None
    ui_soft_max: Optional[float] = None
    unset: str = ""


def _param(default, spec: Spec):
    return field(default=default, metadata={"spec": spec})


def spec(cls, name: str) -> Spec:
    """The :class:`Spec` of field ``name`` of the parameter class ``cls``."""
    return {f.name: f for f in dataclasses.fields(cls)}[name].metadata["spec"]


class _Parameters:
    """What every parameter class shares: checks on construction, plain dicts, argparse."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check(f, getattr(self, f.name))

    def to_dict(self) -> dict[str, Any]:
        """Plain values by field name (None where unset): ``model.parameters``, the run pset."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]):
        """The parameters in ``values`` (e.g. read back from an IFC run pset); keys that are not
        fields are ignored, missing ones take their defaults."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})

    @classmethod
    def add_arguments(cls, parser, *, only_ui: bool = False) -> None:
        """Add one option per field (``only_ui``: the fields the add-on's scene holds)."""
        for f in dataclasses.fields(cls):
            s = f.metadata["spec"]
            if only_ui and not s.ui:
                continue
            shown = s.unset if f.default is None else f.default
            if isinstance(shown, bool):
                shown = "on" if shown else "off"
            text = f"{s.help} (default: {shown})" if shown != "" else s.help
            if s.check is None:
                parser.add_argument(*s.flags, dest=f.name, default=f.default, help=text,
                                    action=argparse.BooleanOptionalAction)
            else:
                parser.add_argument(*s.flags, dest=f.name, default=f.default, type=s.check,
                                    metavar=s.metavar, help=text)

    @classmethod
    def from_args(cls, args: argparse.Namespace):
        """The parameters of parsed arguments (fields without an option take their defaults)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in vars(args).items() if k in names})


def _check(f: dataclasses.Field, value) -> None:
    """Raise InputError (where: the field's CLI flag) when ``value`` is not a valid ``f``."""
    s = f.metadata["spec"]
    if value is None and f.default is None:
        return
    if s.check is None:
        if not isinstance(value, bool):
            raise InputError(f"{f.name} must be true or false, not {value!r}", where=s.flags[0])
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{f.name} must be a number, not {value!r}", where=s.flags[0])
    if isinstance(f.default, int) and not isinstance(value, int):
        raise InputError(f"{f.name} must be a whole number, not {value!r}", where=s.flags[0])
    try:
        s.check(repr(value))
    except argparse.ArgumentTypeError as err:
        raise InputError(f"{f.name} {err}", where=s.flags[0]) from None


#: No hard maximum: the scene holds any count the command line takes (the batch script sets it).
_SLICE_LIMITS = dict(ui=True, check=options.count, metavar="N", ui_min=1, ui_soft_max=500)
#: A count that may come from the data: the add-on's 0 stands for None.
_DATA_SLICE_LIMITS = dict(_SLICE_LIMITS, ui_min=0)


@dataclass(frozen=True)
class TwinParameters(_Parameters):
    """Everything that shapes the fitted model.  Lengths in metres."""

    slices: Optional[int] = _param(None, Spec(
        "deck slab slices (the paper's 20)", ("--slices",), "Slices",
        unset="from the deck's length, curvature and point count", **_DATA_SLICE_LIMITS))
    pier_slices: int = _param(20, Spec("slices of stacked (non-prismatic) piers",
                                       ("--pier-slices",), "Pier slices", **_SLICE_LIMITS))
    girder_slices: int = _param(20, Spec("slices of a girder that matches no catalogue section",
                                         ("--girder-slices",), "Girder slices", **_SLICE_LIMITS))
    max_edge: Optional[float] = _param(None, Spec(
        "concave hull maximum edge length in metres (the paper's alpha)", ("--max-edge", "--alpha"),
        "Hull max edge", check=options.length, metavar="M", ui=True, ui_min=0.0, ui_soft_max=5.0,
        unset="adaptive to the point spacing"))
    seed: int = _param(0, Spec("seed of the deck's random alignment sample", ("--seed",), "Seed",
                               check=options.seed))
    sample_fraction: float = _param(0.1, Spec(
        "share of the deck's points in the random sample its alignment is fitted to, as in "
        "the paper", ("--sample-fraction",), "Sample fraction", check=options.fraction,
        metavar="F"))
    remove_outliers: bool = _param(True, Spec(
        "drop stray points (mixed pixels, detached pieces) of every cluster before fitting",
        ("--remove-outliers",), "Remove outliers"))


@dataclass(frozen=True)
class LoadParameters(_Parameters):
    """How clusters are read: the keyword arguments of :func:`~.loading.load_clusters`."""

    units: str = _param("m", Spec("units of the input coordinates: mm, cm, m, ft or usft, or "
                                  "their names (feet, metres, us_survey_foot, ...)", ("--units",),
                                  "Units", check=options.units, metavar="UNIT"))
    labels: Optional[str] = _param(None, Spec(
        "label mapping for a single labelled cloud: '1=slab,2=pier,...' or a JSON file",
        ("--labels",), "Labels", check=str, metavar="MAP"))
    label_field: Optional[str] = _param(None, Spec(
        "per-point label field of a single labelled cloud", ("--label-field",), "Label field",
        check=str, metavar="NAME", unset="classification/label"))
    gap: float = _param(0.3, Spec("gap (m) that separates instances of one label in a labelled "
                                  "cloud", ("--gap",), "Instance gap", check=options.length,
                                  metavar="M", ui_min=0.0))

    def __post_init__(self) -> None:      # the texts are checked where they are read (loading)
        _check(next(f for f in dataclasses.fields(self) if f.name == "gap"), self.gap)


#: The defaults, for signatures that take one parameter on its own (the fitters).
TWIN_DEFAULTS = TwinParameters()
LOAD_DEFAULTS = LoadParameters()


def max_edge_from_ui(adaptive: bool, length: float) -> Optional[float]:
    """The add-on's "Adaptive hull" switch and length (m) as ``max_edge`` (None = adaptive; a
    length of 0 is Blender's "not chosen").  Blender keeps the length as float32: it is read back
    as the shortest decimal that float32 holds (0.4, not 0.4000000059604645), the value typed."""
    if adaptive or not length > 0:
        return None
    return float(np.format_float_positional(np.float32(length), unique=True, trim="0"))


def count_from_ui(count: int) -> Optional[int]:
    """An add-on count (``slices``) as the parameter: 0 (or less) is "from the data" (None)."""
    return int(count) if count > 0 else None


def count_to_ui(count: Optional[int]) -> int:
    """A count parameter as the add-on's integer: the inverse of :func:`count_from_ui`."""
    return 0 if count is None else int(count)


def max_edge_to_ui(max_edge: Optional[float]) -> tuple[bool, float]:
    """``max_edge`` as the add-on's (adaptive, length) pair: the inverse of
    :func:`max_edge_from_ui`."""
    return (True, 0.0) if max_edge is None else (False, float(max_edge))

"""Labelled point clusters: the data every later stage starts from.

Points are float64 metres in a *local* frame: ``global = local + origin``.  Readers shift large
(georeferenced) coordinates to a local origin so that nothing downstream (the fitters, Blender's
float32 meshes) loses precision; the origin travels with the clusters and ends in the IFC as an
IfcMapConversion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .kinds import LABELS, NOT_FITTED, canonical_label, label_aliases

#: Case-insensitive aliases -> canonical label (from the kinds table, :mod:`.kinds`).
LABEL_ALIASES = label_aliases()

__all__ = ["LABELS", "LABEL_ALIASES", "NOT_FITTED", "canonical_label", "Cluster", "SkippedCluster",
           "ClusterSet"]


@dataclass
class Cluster:
    """One labelled point cluster (one pier, one girder, the deck slab, ...)."""

    label: str                 # canonical label, one of LABELS
    name: str                  # unique within a ClusterSet, e.g. "pier_2"
    points: np.ndarray         # (N, 3) float64, metres, local frame
    source: str = ""           # file (and field) it came from

    def __post_init__(self) -> None:
        self.points = np.ascontiguousarray(self.points, dtype=np.float64).reshape(-1, 3)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def where(self) -> str:
        """What to name in a message about this cluster: its source file, else its name."""
        return self.source or self.name

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.points.min(axis=0), self.points.max(axis=0)

    @property
    def extent(self) -> np.ndarray:
        lo, hi = self.bounds
        return hi - lo

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)


@dataclass
class SkippedCluster:
    """A cluster that was found but is not one of the labels we fit (abutment, parapet, ...)."""

    label: str
    name: str
    source: str
    n_points: int = 0


@dataclass
class ClusterSet:
    """All clusters of one bridge, plus where they came from."""

    clusters: list[Cluster]
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # global = local + origin
    units: str = "m"                                                 # units of the source files
    source: str = ""                                                 # folder or file read
    skipped: list[SkippedCluster] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    name: str = ""          # the bridge's name: the input folder's (resolved) name or file stem
    identity: str = ""      # digest of the cluster names and points (see loading.content_identity)

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)

    def __iter__(self):
        return iter(self.clusters)

    def __len__(self) -> int:
        return len(self.clusters)

    def by_label(self, label: str) -> list[Cluster]:
        return [c for c in self.clusters if c.label == label]

    def get(self, name: str) -> Cluster:
        for c in self.clusters:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def n_points(self) -> int:
        return sum(c.n_points for c in self.clusters)

    def all_points(self) -> np.ndarray:
        if not self.clusters:
            return np.zeros((0, 3))
        return np.concatenate([c.points for c in self.clusters])

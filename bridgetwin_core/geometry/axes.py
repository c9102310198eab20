"""Principal axes of a point set (PCA): the one implementation every fitter and check uses.

Sign convention (eigenvectors have none of their own): every axis is turned so that its first
component that is not ~0 (``abs > SIGN_TOLERANCE``) is positive -- x > 0, or y > 0 when the
axis is ~perpendicular to x, and so on.  With ``towards`` the major axis is instead turned to
point along ``towards`` (non-negative dot product), which is what a caller refining a known
direction (an edge, a segment) wants.  A caller that needs another sign flips the result itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A component of magnitude at most this does not decide an axis's sign.
SIGN_TOLERANCE = 1e-12


@dataclass(frozen=True)
class PrincipalAxes:
    """``centre`` (d,) mean point; ``axes`` (d, d) unit axes as rows, largest spread first;
    ``variances`` (d,) sample variance (n - 1) along each axis (units squared), descending."""

    centre: np.ndarray
    axes: np.ndarray
    variances: np.ndarray

    @property
    def major(self) -> np.ndarray:
        """(d,) the unit axis of largest spread."""
        return self.axes[0]


def _positive_first(v: np.ndarray) -> np.ndarray:
    big = np.flatnonzero(np.abs(v) > SIGN_TOLERANCE)
    return -v if len(big) and v[big[0]] < 0 else v


def principal_axes(points, *, towards=None) -> PrincipalAxes:
    """Principal axes of ``points`` (N, d) float (any d >= 1, N >= 1), from the eigenvectors of
    their covariance matrix (fewer than 2 points: the coordinate axes, no spread).  Signs as the
    module says; ``towards`` (d,) orients the major axis."""
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    if len(p) < 2:
        return PrincipalAxes(centre=c, axes=np.eye(p.shape[1]), variances=np.zeros(p.shape[1]))
    # np.cov of the centred points, exactly as most of the fitters computed it before this
    # function existed: their fits are sensitive to the last bit of the axis
    w, vec = np.linalg.eigh(np.atleast_2d(np.cov((p - c).T)))
    order = np.argsort(-w, kind="stable")      # equal spreads: eigh's order, as argmax picks
    axes = np.array([_positive_first(vec[:, k]) for k in order])
    if towards is not None and np.dot(axes[0], towards) < 0:
        axes[0] = -axes[0]
    return PrincipalAxes(centre=c, axes=axes, variances=np.maximum(w[order], 0.0))


def principal_axis(points, *, towards=None) -> np.ndarray:
    """(d,) the unit direction of largest spread of ``points`` (N, d); see :func:`principal_axes`."""
    return principal_axes(points, towards=towards).major

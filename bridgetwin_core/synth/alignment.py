"""Deck alignment: a straight line or circular arc in plan, a graded profile with one parabolic
vertical curve, and a constant cross slope (cross-fall on straights, superelevation on curves).

Stations ``s`` are horizontal lengths along the centreline; offsets ``n`` are horizontal distances
to the left of it (positive left of the direction of travel).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Alignment:
    """Horizontal + vertical alignment of a deck centreline (local metres, radians for bearings)."""

    length: float                       # horizontal length of the centreline
    x0: float = 0.0
    y0: float = 0.0
    bearing: float = 0.0                # direction of travel at s=0, CCW from +x, radians
    radius: float = 0.0                 # 0 = straight; >0 curves left, <0 curves right
    z0: float = 0.0                     # centreline top-of-deck elevation at s=0
    grade: float = 0.0                  # longitudinal grade before the vertical curve (rise/run)
    grade2: float | None = None         # grade after the vertical curve (None: no curve)
    vc_station: float = 0.0             # station of the vertical intersection point (PVI)
    vc_length: float = 0.0              # length of the parabolic vertical curve
    cross_slope: float = 0.0            # top surface rise per metre to the left (superelevation)

    # ---------------------------------------------------------------- plan
    @property
    def curvature(self) -> float:
        return 0.0 if self.radius == 0 else 1.0 / self.radius

    def heading(self, s) -> np.ndarray:
        return self.bearing + self.curvature * np.asarray(s, dtype=np.float64)

    def xy(self, s) -> np.ndarray:
        """Centreline plan position(s), shape (..., 2)."""
        s = np.asarray(s, dtype=np.float64)
        k = self.curvature
        if k == 0:
            x = self.x0 + s * np.cos(self.bearing)
            y = self.y0 + s * np.sin(self.bearing)
        else:
            th = self.bearing + k * s
            x = self.x0 + (np.sin(th) - np.sin(self.bearing)) / k
            y = self.y0 - (np.cos(th) - np.cos(self.bearing)) / k
        return np.stack([x, y], axis=-1)

    def tangent(self, s) -> np.ndarray:
        th = self.heading(s)
        return np.stack([np.cos(th), np.sin(th)], axis=-1)

    def normal(self, s) -> np.ndarray:
        """Unit horizontal normal to the left, shape (..., 2)."""
        th = self.heading(s)
        return np.stack([-np.sin(th), np.cos(th)], axis=-1)

    def point(self, s, n=0.0) -> np.ndarray:
        """Plan position at station ``s``, offset ``n`` (..., 2)."""
        return self.xy(s) + np.asarray(n, dtype=np.float64)[..., None] * self.normal(s)

    def station_offset(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`point`: (station, offset) of plan positions (..., 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        p0 = np.array([self.x0, self.y0])
        t0 = np.array([np.cos(self.bearing), np.sin(self.bearing)])
        n0 = np.array([-t0[1], t0[0]])
        if self.radius == 0:
            d = xy - p0
            return d @ t0, d @ n0
        r = self.radius
        c = p0 + r * n0
        v = xy - c
        dist = np.linalg.norm(v, axis=-1)
        if r > 0:
            nrm = -v / dist[..., None]
            off = r - dist
        else:
            nrm = v / dist[..., None]
            off = r + dist
        th = np.arctan2(-nrm[..., 0], nrm[..., 1])
        dth = np.angle(np.exp(1j * (th - self.bearing)))            # wrap to (-pi, pi]
        return dth * r, off

    # ---------------------------------------------------------------- profile
    @property
    def has_vertical_curve(self) -> bool:
        return self.grade2 is not None and self.vc_length > 0

    def z(self, s) -> np.ndarray:
        """Centreline top-of-deck elevation."""
        s = np.asarray(s, dtype=np.float64)
        if not self.has_vertical_curve:
            return self.z0 + self.grade * s
        g1, g2, L = self.grade, self.grade2, self.vc_length
        sb = self.vc_station - L / 2
        zb = self.z0 + g1 * sb
        u = np.clip(s - sb, 0.0, L)
        z = zb + g1 * u + (g2 - g1) / (2 * L) * u ** 2
        z = np.where(s < sb, self.z0 + g1 * s, z)
        ze = zb + (g1 + g2) / 2 * L
        return np.where(s > sb + L, ze + g2 * (s - sb - L), z)

    def grade_at(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=np.float64)
        if not self.has_vertical_curve:
            return np.full(s.shape, self.grade)
        sb = self.vc_station - self.vc_length / 2
        u = np.clip(s - sb, 0.0, self.vc_length)
        return self.grade + (self.grade2 - self.grade) * u / self.vc_length

    def top_z(self, s, n) -> np.ndarray:
        """Top-of-deck surface elevation at station ``s`` and offset ``n`` (before the section)."""
        return self.z(s) + self.cross_slope * np.asarray(n, dtype=np.float64)

    def tangent3(self, s: float) -> np.ndarray:
        """Unit 3D tangent (with the grade) at one station ``s``."""
        t = self.tangent(float(s))
        v = np.array([t[0], t[1], float(self.grade_at(float(s)))])
        return v / np.linalg.norm(v)

    def sweep_step(self, tol: float) -> float:
        """Largest station step whose chords stay within ``tol`` of the curved surfaces."""
        k = abs(self.curvature)
        if self.has_vertical_curve:
            k = max(k, abs(self.grade2 - self.grade) / self.vc_length)
        if k == 0:
            return 2.0
        return float(min(2.0, np.sqrt(8.0 * tol / k)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["type"] = "straight" if self.radius == 0 else "circular"
        d["bearing_deg"] = float(np.degrees(self.bearing))
        return d

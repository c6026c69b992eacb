"""The road surface: a plane with grade and cross-slope, and gravity in vehicle axes.

Earth axes follow SAE: X (north, or along the road), Y (east, to the right of X), Z down. The road is
the plane ``elevation = grade * X + cross_slope * Y``. The model moves in that plane, in orthonormal
in-plane axes (e1 = X projected onto the plane, e2 = n x e1 with n the plane's downward normal), and
the states ``x_m, y_m, psi_rad`` are measured in the plane. Gravity enters through three constants,
its components along e1, e2 and n; at heading psi its vehicle-axis components are::

    g_x =  g1 cos(psi) + g2 sin(psi)
    g_y = -g1 sin(psi) + g2 cos(psi)
    g_z =  g_n

Vehicle roll and pitch follow from the gravity direction in vehicle axes (no suspension roll: the
model has no roll degree of freedom).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .errors import InputError

G_MPS2 = 9.80665
"""Standard gravity, m/s^2."""


@dataclass(frozen=True)
class Surface:
    """A planar road surface.

    Parameters
    ----------
    grade : float
        Rise per run along +X (0.05 = 5 % uphill toward +X).
    cross_slope : float
        Rise per run along +Y (superelevation; 0.04 = the +Y side 4 % higher).
    friction_factor : float
        Multiplies every tire's mu_peak and mu_slide (wet road, parameter identification).
    """

    grade: float = 0.0
    cross_slope: float = 0.0
    friction_factor: float = 1.0

    def __post_init__(self) -> None:
        for k in ("grade", "cross_slope"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= 1.0):
                raise InputError(f"surface.{k} = {v!r}: expected a slope within +-100 % (+-45 deg)",
                                 field=f"surface.{k}")
        f = self.friction_factor
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0 < f <= 2):
            raise InputError(f"surface.friction_factor = {f!r}: expected a factor in (0, 2]",
                             field="surface.friction_factor")

    @property
    def sloped(self) -> bool:
        """A grade or a cross-slope: gravity has in-plane components."""
        return self.grade != 0 or self.cross_slope != 0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-plane unit vectors e1, e2 and the downward normal n, in earth axes (X, Y, Z down)."""
        # plain floats: a run calls this once, and numpy's norm would wake the BLAS threads
        k = math.sqrt(self.grade**2 + self.cross_slope**2 + 1.0)
        n = (self.grade / k, self.cross_slope / k, 1.0 / k)
        e1 = (1.0 - n[0] * n[0], -n[0] * n[1], -n[0] * n[2])
        k1 = math.sqrt(sum(c * c for c in e1))
        e1 = tuple(c / k1 for c in e1)
        e2 = (n[1] * e1[2] - n[2] * e1[1], n[2] * e1[0] - n[0] * e1[2], n[0] * e1[1] - n[1] * e1[0])  # n x e1
        return np.array(e1), np.array(e2), np.array(n)

    def gravity_components_mps2(self) -> tuple[float, float, float]:
        """Gravity along e1, e2 and n, m/s^2 (g_n = g cos of the plane's slope)."""
        e1, e2, n = self.basis()
        return G_MPS2 * e1[2], G_MPS2 * e2[2], G_MPS2 * n[2]

    def to_earth(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """In-plane coordinates to earth X, Y and elevation (m)."""
        e1, e2, _ = self.basis()
        p = np.outer(np.asarray(x, float), e1) + np.outer(np.asarray(y, float), e2)
        return p[:, 0], p[:, 1], -p[:, 2]


def gravity_vehicle_axes(g1: Any, g2: Any, gn: Any, psi: Any) -> tuple[Any, Any, Any]:
    """Gravity in vehicle axes (x forward, y right, z down) at heading ``psi``, m/s^2."""
    c, s = ca.cos(psi), ca.sin(psi)
    return g1 * c + g2 * s, -g1 * s + g2 * c, gn


def roll_pitch(gx: Any, gy: Any, gz: Any) -> tuple[Any, Any]:
    """Vehicle roll (right side down positive) and pitch (nose up positive) from gravity in vehicle axes, rad."""
    return ca.atan2(gy, gz), ca.atan2(-gx, ca.sqrt(gy * gy + gz * gz))

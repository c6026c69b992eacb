"""Which inputs and parameters a reconstruction solves for: control profiles, initial states, theta."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..layout import INPUTS, WHEELS
from ..surface import G_MPS2

GROUPS = {
    "all": {"": WHEELS},
    "axle": {"_front": ("lf", "rf"), "_rear": ("lr", "rr")},
    "wheel": {f"_{w}": (w,) for w in WHEELS},
}

INITIAL = {
    "initial_x": "x_m", "initial_y": "y_m", "initial_heading": "psi_rad", "initial_yaw_rate": "r_radps",
    "initial_speed": "speed", "initial_sideslip": "sideslip",
}


@dataclass(frozen=True)
class Profile:
    """One unknown input profile on the control grid.

    ``inputs`` are the :data:`INPUTS` fields it drives; ``unit`` is 'rad', '1' (lock-up fraction) or 'N'.
    """

    name: str
    inputs: tuple[str, ...]
    unit: str
    lower: float
    upper: float
    rate_scale: float  # per second, in the profile's unit

    @property
    def scale(self) -> float:
        """Typical magnitude, for the decision-variable scaling."""
        return max(abs(self.lower), abs(self.upper), 1e-6)


def _bounds(case: Any, name: str, default: tuple[float, float]) -> tuple[float, float]:
    lo, hi = case.settings.bounds.get(name, default)
    return float(lo), float(hi)


def profiles(case: Any) -> tuple[Profile, ...]:
    """The unknown control profiles of a reconstruction case, in a fixed order."""
    rec, veh, drv = case.settings, case.vehicle, case.driver
    weight = veh.mass_kg * G_MPS2
    rates = rec.rate_scales
    out: list[Profile] = []
    if "steer" in rec.unknowns:
        lo, hi = _bounds(case, "steer", (-veh.max_steer_rad, veh.max_steer_rad))
        out.append(Profile("steer", ("steer_rad",), "rad", lo, hi, float(rates.get("steer", math.radians(30)))))
    for kind in ("brake", "throttle"):
        if kind not in rec.unknowns:
            continue
        for suffix, wheels in GROUPS[rec.brake_groups].items():
            modes = {drv.mode(kind, w) for w in wheels}
            if len(modes) > 1:
                raise InputError(f"reconstruction.brake_groups = {rec.brake_groups!r}: wheels {wheels} of one {kind} "
                                 f"profile have different modes {sorted(modes)}; use 'wheel'",
                                 field="reconstruction.brake_groups")
            mode = modes.pop()
            if mode == "lockup":
                lo, hi = _bounds(case, kind, (0.0, 1.0))
                unit, rate = "1", float(rates.get(kind, 10.0))
            else:
                lo, hi = _bounds(case, kind, (0.0, weight if kind == "brake" else 0.5 * weight))
                unit, rate = "N", float(rates.get(kind, 2.0 * weight))
            out.append(Profile(f"{kind}{suffix}", tuple(f"{kind}_{w}" for w in wheels), unit, lo, hi, rate))
    return tuple(out)


def control_map(profs: tuple[Profile, ...]) -> np.ndarray:
    """Matrix A (len(INPUTS) x profiles): the inputs as A @ profile values."""
    A = np.zeros((len(INPUTS), len(profs)))
    for j, pr in enumerate(profs):
        for f in pr.inputs:
            A[INPUTS.index(f), j] = 1.0
    return A


def theta_fields(case: Any) -> tuple[str, ...]:
    """Parameter-vector fields that are unknowns."""
    return ("friction_factor",) if "friction_factor" in case.settings.unknowns else ()


def theta_bounds(case: Any) -> list[tuple[float, float]]:
    return [_bounds(case, "friction_factor", (0.3, 1.5))] if theta_fields(case) else []

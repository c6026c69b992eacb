"""Named layouts of the model's vectors: states, inputs, parameters and outputs.

Every vector that crosses a Function boundary is addressed by name through a :class:`Layout`,
never by a bare index. A layout works on CasADi symbols, DM and numpy arrays alike (rows are fields).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import casadi as ca
import numpy as np

from .errors import InputError

WHEELS: tuple[str, ...] = ("lf", "rf", "lr", "rr")
"""Wheel positions: left front, right front, left rear, right rear."""

WHEEL_NAMES: dict[str, str] = {"lf": "left front", "rf": "right front", "lr": "left rear", "rr": "right rear"}


@dataclass(frozen=True)
class Layout:
    """An ordered set of field names for one vector.

    Parameters
    ----------
    name : str
        What the vector is ("state", "input", ...), used in error messages.
    fields : tuple of str
        Field names, in vector order. Names carry their unit (``u_mps``, ``fz_lf_N``).
    """

    name: str
    fields: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(set(self.fields)) != len(self.fields):
            raise ValueError(f"duplicate field in {self.name} layout: {self.fields}")
        object.__setattr__(self, "_index", {f: i for i, f in enumerate(self.fields)})

    def __len__(self) -> int:
        return len(self.fields)

    def __contains__(self, field: object) -> bool:
        return field in self._index  # type: ignore[attr-defined]

    def index(self, field: str) -> int:
        """Position of ``field``; a clear error naming the valid choices otherwise."""
        try:
            return self._index[field]  # type: ignore[attr-defined]
        except KeyError:
            raise InputError(
                f"unknown {self.name} field {field!r}; expected one of: {', '.join(self.fields)}"
            ) from None

    def sym(self, kind: type = ca.SX) -> Any:
        """A symbolic column of this layout's size."""
        return kind.sym(self.name, len(self))

    def view(self, vec: Any) -> "View":
        """Name-addressed read access to ``vec`` (symbol, DM, or numpy array with fields as rows)."""
        return View(self, vec)

    def pack(self, values: Mapping[str, Any]) -> Any:
        """Build a vector from a complete mapping of field -> value (symbols or numbers)."""
        missing = [f for f in self.fields if f not in values]
        extra = [k for k in values if k not in self]
        if missing or extra:
            raise InputError(f"{self.name} vector: missing fields {missing}, unknown fields {extra}")
        items = [values[f] for f in self.fields]
        if any(isinstance(v, (ca.SX, ca.MX)) for v in items):
            return ca.vertcat(*items)
        return np.array([float(v) for v in items])

    def unpack(self, vec: Any) -> dict[str, Any]:
        """Mapping field -> row of ``vec``."""
        v = self.view(vec)
        return {f: v[f] for f in self.fields}


class View:
    """Read ``layout`` fields of ``vec`` by attribute or key: ``view.u_mps`` or ``view['u_mps']``."""

    __slots__ = ("_layout", "_vec")

    def __init__(self, layout: Layout, vec: Any) -> None:
        object.__setattr__(self, "_layout", layout)
        object.__setattr__(self, "_vec", vec)

    def __getitem__(self, field: str) -> Any:
        return self._vec[self._layout.index(field)]

    def __getattr__(self, field: str) -> Any:
        if field.startswith("__"):
            raise AttributeError(field)
        return self[field]

    def wheel(self, prefix: str, wheel: str, suffix: str = "") -> Any:
        """Field ``{prefix}_{wheel}{suffix}``, e.g. ``wheel('fz', 'lf', '_N')``."""
        return self[f"{prefix}_{wheel}{suffix}"]


def per_wheel(prefix: str, suffix: str = "") -> tuple[str, ...]:
    """Field names ``prefix_lf<suffix>`` ... for the four wheel positions."""
    return tuple(f"{prefix}_{w}{suffix}" for w in WHEELS)


def _flatten(groups: Iterable[Sequence[str]]) -> tuple[str, ...]:
    return tuple(f for g in groups for f in g)


STATES = Layout(
    "state",
    (
        "x_m",  # CG position along the road plane's first axis (north for a level road)
        "y_m",  # CG position along the road plane's second axis (east; SAE: right of x)
        "psi_rad",  # heading, from the x axis toward the y axis (SAE yaw: nose-right positive)
        "u_mps",  # forward velocity, vehicle axes
        "v_mps",  # lateral velocity, vehicle axes (positive to the right)
        "r_radps",  # yaw rate (positive nose-right)
        "s_m",  # distance travelled by the CG
    ),
)

INPUTS = Layout(
    "input",
    _flatten(
        [
            ("steer_rad",),  # front road-wheel angle (reference, before Ackermann), positive = steer right
            per_wheel("brake"),  # brake command: lock-up fraction (0..1) or force N, by the wheel's brake mode
            per_wheel("throttle"),  # throttle command: lock-up fraction or force N, by the wheel's throttle mode
        ]
    ),
)

OUTPUTS = Layout(
    "output",
    _flatten(
        [
            ("speed_mps", "beta_rad", "ax_mps2", "ay_mps2", "yaw_accel_radps2"),
            ("roll_rad", "pitch_rad", "fz_total_N", "load_residual_g", "fx_tires_N", "fy_tires_N"),
            ("load_fx_N", "load_fy_N"),  # the load loop's last iterate: the force sums the loads come from
            per_wheel("fz", "_N"),
            per_wheel("fx", "_N"),  # tire-axis longitudinal force
            per_wheel("fy", "_N"),  # tire-axis lateral force
            per_wheel("alpha", "_rad"),  # slip angle over the full circle, atan2
            per_wheel("delta", "_rad"),  # road-wheel angle
            per_wheel("skid_lat"),  # 1 while the lateral force is saturated (|alpha_bar| >= 3)
            per_wheel("skid_long"),  # 1 while the wheel is locked (braking) or spinning (throttle)
            per_wheel("mark"),  # 1 while the tire leaves a mark
        ]
    ),
)

STEP_OUTPUTS = Layout(
    "step output",
    _flatten([per_wheel("fz", "_N"), ("roll_rad", "pitch_rad", "ax_mps2", "ay_mps2", "load_residual_g"),
              per_wheel("mark"), ("load_fx_N", "load_fy_N")]),
)
"""The outputs the integrator step returns at every step (a subset of :data:`OUTPUTS`, same names):
what the run's termination events, its summary peaks, its tire marks and a reconstruction's path
constraints read, and the load loop's last iterate, from which the full :data:`OUTPUTS` are evaluated
at the output rows only (:func:`edsvs_opt.dynamics.outputs_at_iterate`)."""

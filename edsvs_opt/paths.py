"""Parameter paths: a problem's numbers named as in the problem and vehicle files.

A path such as ``surface.friction_factor``, ``vehicle.mass``, ``vehicle.tires.front.mu_peak`` or
``driver.brake.scale`` names one value of a :class:`~edsvs_opt.problem.Problem` (or, for a tire group
or a driver table's scale, several that move together). :func:`parameter_path` resolves a path to a
:class:`ParameterPath`, which reads the value (SI) and gives a copy of the problem with another value,
validated again by the problem's dataclasses, so an impossible value gets the loader's error. Sweeps
(:mod:`edsvs_opt.sweeps`) and sensitivities (:mod:`edsvs_opt.sensitivity`) use the same paths.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from .controls import DriverInputs, Table
from .errors import InputError
from .layout import WHEELS
from .problem import InitialState, Problem
from .surface import Surface
from .units import slope_to_si, to_si
from .vehicle import Tire, Vehicle, Wheels

SUFFIX: dict[str, str] = {"mass": "_kg", "length": "_m", "speed": "_mps", "angle": "_rad", "angular_rate": "_radps",
                          "inertia": "_kgm2", "stiffness": "_N_per_rad", "fraction": "", "number": "", "slope": ""}
"""SI unit suffix of a column per kind of value (a factor or fraction has none)."""

_VEHICLE = {"mass": ("mass_kg", "mass"), "yaw_inertia": ("yaw_inertia_kgm2", "inertia"),
            "cg_to_front_axle": ("cg_to_front_axle_m", "length"), "cg_to_rear_axle": ("cg_to_rear_axle_m", "length"),
            "cg_height": ("cg_height_m", "length"), "track_front": ("track_front_m", "length"),
            "track_rear": ("track_rear_m", "length"), "roll_couple_front": ("roll_couple_front", "number"),
            "ackermann": ("ackermann", "number")}
"""Vehicle-file keys that enter the model: field of :class:`Vehicle` and kind."""

_TIRE = {"cornering_stiffness": ("cornering_stiffness_N_per_rad", "stiffness"), "mu_peak": ("mu_peak", "number"),
         "mu_slide": ("mu_slide", "number"), "slip_at_peak": ("slip_at_peak", "fraction"),
         "antilock": ("antilock", "number")}
"""Tire keys: field of :class:`Tire` and kind."""

TIRE_GROUPS: dict[str, tuple[str, ...]] = {**{w: (w,) for w in WHEELS}, "front": ("lf", "rf"), "rear": ("lr", "rr"),
                                           "*": WHEELS}
"""Tire selectors: a wheel, an axle, or every wheel (``*``)."""

_INITIAL = {"x": ("x_m", "length"), "y": ("y_m", "length"), "heading": ("heading_rad", "angle"),
            "speed": ("speed_mps", "speed"), "sideslip": ("sideslip_rad", "angle"),
            "yaw_rate": ("yaw_rate_radps", "angular_rate")}

_SURFACE = {"friction_factor": "number", "grade": "slope", "cross_slope": "slope"}

_DRIVER_TABLES = ("steer", "brake", "throttle") + tuple(f"{k}.{w}" for k in ("brake", "throttle") for w in WHEELS)


@dataclass(frozen=True)
class ParameterPath:
    """One named value of a problem.

    Attributes
    ----------
    path : str
        The path as given (``vehicle.tires.front.mu_peak``).
    kind : str
        Kind of value: a :data:`~edsvs_opt.units.KINDS` name, ``'number'`` (a plain factor) or
        ``'slope'`` (rise per run, '5 %' or '3 deg').
    linear : bool
        The model's inputs (parameter vector, initial state, input table) are affine in the value,
        which :mod:`edsvs_opt.sensitivity` needs.
    evidence : bool
        A value the reconstruction's evidence assumes (a prior's path of
        :mod:`edsvs_opt.reconstruction.evidence_priors`), not the problem's: :meth:`set` only checks it.
    """

    path: str
    kind: str
    linear: bool
    _get: Callable[[Problem], float]
    _set: Callable[[Problem, float], Problem]
    _shift: Callable[[Problem, float], Problem] | None = None
    evidence: bool = False

    @property
    def column(self) -> str:
        """The DataFrame column: the path with its SI unit (``initial.speed_mps``)."""
        return self.path + SUFFIX[self.kind]

    @property
    def unit(self) -> str:
        """The SI unit, for tables ('' for a factor)."""
        return SUFFIX[self.kind].lstrip("_").replace("_per_", "/").replace("mps", "m/s").replace(
            "radps", "rad/s").replace("kgm2", "kg m^2")

    def get(self, problem: Problem) -> float:
        """The value in ``problem``, SI (a group's mean; a table scale is 1)."""
        return float(self._get(problem))

    def set(self, problem: Problem, value: float) -> Problem:
        """A copy of ``problem`` with the value (SI), validated as the loader validates it."""
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise InputError(f"{self.path} = {value!r}: expected a finite number", field=self.path)
        return self._set(problem, float(value))

    def shift(self, problem: Problem, delta: float) -> Problem:
        """A copy of ``problem`` with the value moved by ``delta`` (SI): every member of a tire group
        by the same amount, from its own value (:meth:`set` makes them equal)."""
        if self._shift is not None:
            return self._shift(problem, float(delta))
        return self.set(problem, self.get(problem) + float(delta))

    def parse(self, text: Any, field: str | None = None) -> float:
        """A user value with units ('45 mph', '3500 lb', 0.8) in SI; a plain number is SI."""
        field = field or self.path
        if self.kind == "slope":
            return slope_to_si(text, field)
        if self.kind == "number":
            if isinstance(text, bool) or not isinstance(text, (int, float)):
                try:
                    return float(str(text).strip())
                except ValueError:
                    raise InputError(f"{field} = {text!r}: expected a plain number (a factor, no unit)",
                                     field=field) from None
            return float(text)
        return to_si(text, self.kind, field)


def _vehicle_path(path: str, key: str) -> ParameterPath:
    name, kind = _VEHICLE[key]

    def set_(p: Problem, v: float) -> Problem:
        return replace(p, vehicle=replace(p.vehicle, **{name: v}))

    return ParameterPath(path, kind, True, lambda p: getattr(p.vehicle, name), set_)


def _tire_path(path: str, group: str, key: str) -> ParameterPath:
    name, kind = _TIRE[key]
    wheels = TIRE_GROUPS[group]

    def get(p: Problem) -> float:
        return sum(getattr(p.vehicle.tires[w], name) for w in wheels) / len(wheels)

    def moved(p: Problem, v: float, shift: bool) -> Problem:
        tires: dict[str, Tire] = {w: p.vehicle.tires[w] for w in WHEELS}
        for w in wheels:
            tires[w] = replace(tires[w], **{name: getattr(tires[w], name) + v if shift else v})
        vehicle: Vehicle = replace(p.vehicle, tires=Wheels(**tires))
        return replace(p, vehicle=vehicle)

    # antilock switches a model branch on or off at 0, so it is not differentiable there
    return ParameterPath(path, kind, key != "antilock", get, lambda p, v: moved(p, v, False),
                         lambda p, v: moved(p, v, True))


def _tire_scale_path(path: str, group: str, key: str) -> ParameterPath:
    """``vehicle.tires.<group>.<key>.scale``: each wheel's own value times a factor (nominal 1), so that
    a prior on the front and rear cornering stiffness together keeps their ratio."""
    name, _ = _TIRE[key]
    wheels = TIRE_GROUPS[group]

    def scaled(p: Problem, factor: float) -> Problem:
        if not factor > 0:
            raise InputError(f"{path} = {factor!r}: expected a scale factor > 0", field=path)
        tires: dict[str, Tire] = {w: p.vehicle.tires[w] for w in WHEELS}
        for w in wheels:
            tires[w] = replace(tires[w], **{name: getattr(tires[w], name) * factor})
        return replace(p, vehicle=replace(p.vehicle, tires=Wheels(**tires)))

    return ParameterPath(path, "number", True, lambda p: 1.0, scaled, lambda p, d: scaled(p, 1.0 + d))


def _initial_path(path: str, key: str) -> ParameterPath:
    name, kind = _INITIAL[key]

    def set_(p: Problem, v: float) -> Problem:
        initial: InitialState = replace(p.initial, **{name: v})
        return replace(p, initial=initial)

    # the initial velocity is speed * (cos, sin)(sideslip): affine in the speed, not in the sideslip
    return ParameterPath(path, kind, key != "sideslip", lambda p: getattr(p.initial, name), set_)


def _surface_path(path: str, key: str) -> ParameterPath:
    kind = _SURFACE[key]

    def set_(p: Problem, v: float) -> Problem:
        surface: Surface = replace(p.surface, **{key: v})
        return replace(p, surface=surface)

    return ParameterPath(path, kind, key == "friction_factor", lambda p: getattr(p.surface, key), set_)


def _scaled(t: Table, s: float) -> Table:
    return Table(t.at, tuple(v * s for v in t.values), where=t.where)


def _driver_path(path: str, table: str) -> ParameterPath:
    """``driver.<table>.scale``: every value of the table (or of each wheel's) times a factor (nominal 1)."""
    kind, _, wheel = table.partition(".")

    def set_(p: Problem, v: float) -> Problem:
        if v < 0:
            raise InputError(f"{path} = {v!r}: expected a scale factor >= 0", field=path)
        d = p.driver
        if kind == "steer":
            driver: DriverInputs = replace(d, steer=_scaled(d.steer, v))
        else:
            tables = dict(getattr(d, kind))
            for w in [wheel] if wheel else list(tables):
                if w not in tables:
                    raise InputError(f"{path}: the problem has no {kind} table for wheel {w!r} (tables for: "
                                     f"{', '.join(tables) or 'none'})", field=path)
                tables[w] = _scaled(tables[w], v)
            driver = replace(d, **{kind: tables})
        return replace(p, driver=driver)

    return ParameterPath(path, "number", True, lambda p: 1.0, set_)


def valid_paths() -> list[str]:
    """Every path :func:`parameter_path` accepts, for messages and documentation."""
    out = [f"surface.{k}" for k in _SURFACE] + [f"vehicle.{k}" for k in _VEHICLE]
    out += [f"vehicle.tires.{g}.{k}" for g in TIRE_GROUPS for k in _TIRE]
    out += [f"vehicle.tires.{g}.{k}.scale" for g in TIRE_GROUPS for k in _TIRE if k != "antilock"]
    out += [f"initial.{k}" for k in _INITIAL] + [f"driver.{t}.scale" for t in _DRIVER_TABLES]
    return out


def parameter_path(path: Any, field: str = "vary") -> ParameterPath:
    """Resolve a path such as ``'vehicle.tires.lf.cornering_stiffness'``.

    Raises
    ------
    InputError
        For an unknown path, naming the closest valid one and the valid choices.
    """
    if not isinstance(path, str):
        raise InputError(f"{field}: parameter path {path!r}: expected a string such as 'surface.friction_factor'",
                         field=field)
    parts = path.strip().split(".")
    top, rest = parts[0], parts[1:]
    if top == "surface" and len(rest) == 1 and rest[0] in _SURFACE:
        return _surface_path(path, rest[0])
    if top == "vehicle" and len(rest) == 1 and rest[0] in _VEHICLE:
        return _vehicle_path(path, rest[0])
    if top == "vehicle" and len(rest) == 3 and rest[0] == "tires" and rest[1] in TIRE_GROUPS and rest[2] in _TIRE:
        return _tire_path(path, rest[1], rest[2])
    if (top == "vehicle" and len(rest) == 4 and rest[0] == "tires" and rest[1] in TIRE_GROUPS
            and rest[2] in _TIRE and rest[2] != "antilock" and rest[3] == "scale"):
        return _tire_scale_path(path, rest[1], rest[2])
    if top == "initial" and len(rest) == 1 and rest[0] in _INITIAL:
        return _initial_path(path, rest[0])
    if top == "driver" and len(rest) >= 2 and rest[-1] == "scale" and ".".join(rest[:-1]) in _DRIVER_TABLES:
        return _driver_path(path, ".".join(rest[:-1]))
    valid = valid_paths()
    close = difflib.get_close_matches(path, valid, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    shown = [v for v in valid if ".tires." not in v or ".tires.*." in v]
    raise InputError(f"{field}: unknown parameter path {path!r}{hint} (valid: {', '.join(shown)}; a tire value "
                     f"by wheel lf, rf, lr, rr, axle front, rear or every wheel *)", field=field)

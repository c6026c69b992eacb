"""What was observed of a vehicle's motion, and what a reconstruction may change (SI, validated).

Evidence channels, each sample with its own standard deviation:

* :class:`Track` - time-stamped positions of a tracked point (the CG, or a point fixed in vehicle
  axes such as the front-bumper centre seen on video), with optional heading, speed and yaw-rate
  channels; a missing sample is NaN.
* :class:`EdrSpeed` - event-data-recorder speed samples, whose time offset to the track's clock may
  itself be unknown.
* :class:`RestPosition` - the known position and heading at the end of motion.

:class:`ReconstructionSettings` names the unknowns and sets the transcription.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InputError

UNKNOWNS = (
    "initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "initial_sideslip",
    "steer", "brake", "throttle", "friction_factor", "edr_time_offset",
)
"""Names a reconstruction may solve for; anything not named stays at its problem-file value."""

POSE_UNKNOWNS = ("initial_x", "initial_y", "initial_heading", "initial_yaw_rate")
"""Unknowns by default wherever the evidence holds positions (a track or a rest position), unless named
in ``known``: where the vehicle was, how it pointed and turned at t = 0 is rarely known to the
centimetre, and holding a wrong value fixed biases everything else."""

HESSIANS = ("exact", "gauss-newton")
"""IPOPT's Hessian of the Lagrangian: exact (the evidence's and the shooting intervals' curvature), or
Gauss-Newton ``J^T J`` of the evidence alone (cheaper per iteration; cycles where the multipliers'
curvature matters)."""

BRAKE_GROUPS = ("all", "axle", "wheel")
"""How brake (and throttle) unknowns are shared among wheels: one profile, one per axle, one per wheel."""


def _array(values: object, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise InputError(f"{name}: expected a column of numbers", field=name)
    return a


def _check_times(t: np.ndarray, name: str) -> None:
    if len(t) == 0:
        raise InputError(f"{name}: no samples", field=name)
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(f"{name}: time of sample {i} is {t[i]!r}; expected a finite time", field=name)
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        word = "duplicate" if d[i - 1] == 0 else "unsorted"
        raise InputError(f"{name}: {word} time {t[i]!r} s at sample {i} (previous {t[i - 1]!r} s); expected "
                         f"strictly increasing times", field=name)


def _check_sigma(sigma: float, name: str) -> None:
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0):
        raise InputError(f"{name} = {sigma!r}: expected a positive standard deviation", field=name)


@dataclass(frozen=True)
class Channel:
    """One observed channel: values (SI, NaN where missing) and their standard deviation."""

    values: np.ndarray
    sigma: float
    name: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", _array(self.values, self.name))
        _check_sigma(self.sigma, f"{self.name}.sigma")
        bad = ~np.isnan(self.values) & ~np.isfinite(self.values)
        if bad.any():
            raise InputError(f"{self.name}: sample {int(np.flatnonzero(bad)[0])} is not finite", field=self.name)


@dataclass(frozen=True)
class Track:
    """Positions (and optional heading, speed, yaw rate) of a point fixed on the vehicle.

    Parameters
    ----------
    time_s : array
        Sample times, s, strictly increasing (need not lie on the control grid).
    x, y : Channel
        Position of the tracked point in the road plane, m.
    point_m : (float, float)
        The tracked point in vehicle axes (x forward, y right) from the CG, m.
    heading, speed, yaw_rate : Channel or None
        rad, m/s, rad/s.
    """

    time_s: np.ndarray
    x: Channel
    y: Channel
    point_m: tuple[float, float] = (0.0, 0.0)
    heading: Channel | None = None
    speed: Channel | None = None
    yaw_rate: Channel | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", _array(self.time_s, "evidence.track.time"))
        _check_times(self.time_s, "evidence.track.time")
        for ch in self.channels().values():
            if len(ch.values) != len(self.time_s):
                raise InputError(f"{ch.name}: {len(ch.values)} values for {len(self.time_s)} times", field=ch.name)
        if np.all(np.isnan(self.x.values) | np.isnan(self.y.values)):
            raise InputError("evidence.track: no sample has both x and y", field="evidence.track")

    def channels(self) -> dict[str, Channel]:
        out = {"x": self.x, "y": self.y}
        for k in ("heading", "speed", "yaw_rate"):
            ch = getattr(self, k)
            if ch is not None:
                out[k] = ch
        return out


@dataclass(frozen=True)
class EdrSpeed:
    """Event-data-recorder speeds ``speed(time_s + offset)``.

    ``time_offset_s`` is the recorder's clock offset (s); with ``offset_unknown`` it is solved for
    within ``offset_bounds_s``.
    """

    time_s: np.ndarray
    speed: Channel
    time_offset_s: float = 0.0
    offset_unknown: bool = False
    offset_bounds_s: tuple[float, float] = (-1.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", _array(self.time_s, "evidence.edr.time"))
        _check_times(self.time_s, "evidence.edr.time")
        if len(self.speed.values) != len(self.time_s):
            raise InputError(f"evidence.edr.speed: {len(self.speed.values)} values for {len(self.time_s)} times",
                             field="evidence.edr.speed")
        lo, hi = self.offset_bounds_s
        if not (lo <= self.time_offset_s <= hi):
            raise InputError(f"evidence.edr.time_offset = {self.time_offset_s!r} s: outside its bounds [{lo}, {hi}] s",
                             field="evidence.edr.time_offset")


@dataclass(frozen=True)
class RestPosition:
    """Where the CG came to rest (m, in the road plane) and the heading there (rad)."""

    x_m: float
    y_m: float
    heading_rad: float | None = None
    sigma_position_m: float = 0.1
    sigma_heading_rad: float = math.radians(2.0)

    def __post_init__(self) -> None:
        _check_sigma(self.sigma_position_m, "evidence.rest.sigma_position")
        _check_sigma(self.sigma_heading_rad, "evidence.rest.sigma_heading")


@dataclass(frozen=True)
class Evidence:
    track: Track | None = None
    edr: EdrSpeed | None = None
    rest: RestPosition | None = None

    def __post_init__(self) -> None:
        if self.track is None and self.edr is None and self.rest is None:
            raise InputError("evidence: no evidence given; expected [evidence.track], [evidence.edr] or "
                             "[evidence.rest]", field="evidence")

    def times(self) -> np.ndarray:
        """Every observation time on the model's clock (EDR at its nominal offset)."""
        ts = [np.zeros(0)]
        if self.track is not None:
            ts.append(self.track.time_s)
        if self.edr is not None:
            ts.append(self.edr.time_s + self.edr.time_offset_s)
        return np.concatenate(ts)


@dataclass(frozen=True)
class ReconstructionSettings:
    """The unknowns and the transcription of a reconstruction.

    Parameters
    ----------
    unknowns : tuple of str
        From :data:`UNKNOWNS`.
    horizon_s : float
        Length of the reconstructed motion, s (from t = 0).
    intervals : int
        Control intervals (shooting nodes - 1).
    substeps : int
        Integrator steps per interval (the problem's step serves inside each interval).
    controls : {'linear', 'constant'}
        Input profiles piecewise linear or piecewise constant on the control grid.
    brake_groups : {'all', 'axle', 'wheel'}
        One brake (and throttle) profile for all wheels, one per axle or one per wheel.
    smoothing : tuple of float
        Homotopy of the smooth twin's width, solved in order, each from the last.
    rate_scales : dict
        Prior scale of input rates per profile: steer rad/s, brake 1/s (lock-up) or N/s, throttle N/s.
        The regularisation adds ``integral (dc/dt / scale)^2 dt / 0.05 s`` per profile (independent of
        the control grid).
    bounds : dict name -> (lo, hi)
        Tightened bounds (SI) of unknowns.
    max_iterations, stage_max_iterations : int
        IPOPT iteration limits of the last smoothing stage and of each stage before it (which only
        warm-starts the last; at most ``max_iterations``).
    hessian : {'exact', 'gauss-newton'}
        IPOPT's Hessian of the Lagrangian (see :data:`HESSIANS`).
    known : tuple of str
        Names held at their problem-file values although they would be unknowns by default
        (:data:`POSE_UNKNOWNS` with position evidence; see :meth:`with_pose_defaults`).
    priors : tuple of (str, Distribution)
        Fixed parameters' uncertainty (``[uncertainty]``): parameter paths with resolved (SI)
        distributions; a solved reconstruction then also reports the interval that includes them
        (:func:`~edsvs_opt.reconstruction.parametric.parameter_ranges`).
    """

    unknowns: tuple[str, ...]
    horizon_s: float
    intervals: int = 80
    substeps: int = 5
    controls: str = "linear"
    brake_groups: str = "axle"
    smoothing: tuple[float, ...] = (0.05, 0.01)
    rate_scales: dict = field(default_factory=dict)
    bounds: dict = field(default_factory=dict)
    max_iterations: int = 200
    stage_max_iterations: int = 200
    load_iterations: int = 2
    tolerance: float = 1e-7
    hessian: str = "exact"
    known: tuple[str, ...] = ()
    priors: tuple = ()

    def __post_init__(self) -> None:
        bad = [u for u in self.unknowns if u not in UNKNOWNS]
        if bad:
            raise InputError(f"reconstruction.unknowns: unknown name {bad[0]!r}; expected names from "
                             f"{', '.join(UNKNOWNS)}", field="reconstruction.unknowns")
        bad = [k for k in self.known if k not in UNKNOWNS]
        if bad:
            raise InputError(f"reconstruction.known: unknown name {bad[0]!r}; expected names from "
                             f"{', '.join(UNKNOWNS)}", field="reconstruction.known")
        both = [k for k in self.known if k in self.unknowns]
        if both:
            raise InputError(f"reconstruction.known: {both[0]!r} is also in reconstruction.unknowns; name it in "
                             f"one of them", field="reconstruction.known")
        if len(set(self.unknowns)) != len(self.unknowns):
            raise InputError(f"reconstruction.unknowns = {list(self.unknowns)}: a name appears twice",
                             field="reconstruction.unknowns")
        if not self.unknowns:
            raise InputError("reconstruction.unknowns: empty; expected at least one of " + ", ".join(UNKNOWNS),
                             field="reconstruction.unknowns")
        if not (math.isfinite(self.horizon_s) and 0 < self.horizon_s <= 120):
            raise InputError(f"reconstruction.horizon = {self.horizon_s!r} s: expected (0, 120] s",
                             field="reconstruction.horizon")
        if not (isinstance(self.intervals, int) and 2 <= self.intervals <= 5000):
            raise InputError(f"reconstruction.intervals = {self.intervals!r}: expected an integer 2..5000",
                             field="reconstruction.intervals")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            raise InputError(f"reconstruction.substeps = {self.substeps!r}: expected an integer 1..100",
                             field="reconstruction.substeps")
        if self.controls not in ("linear", "constant"):
            raise InputError(f"reconstruction.controls = {self.controls!r}: expected 'linear' or 'constant'",
                             field="reconstruction.controls")
        if self.hessian not in HESSIANS:
            raise InputError(f"reconstruction.hessian = {self.hessian!r}: expected one of {', '.join(HESSIANS)}",
                             field="reconstruction.hessian")
        if self.brake_groups not in BRAKE_GROUPS:
            raise InputError(f"reconstruction.brake_groups = {self.brake_groups!r}: expected one of "
                             f"{', '.join(BRAKE_GROUPS)}", field="reconstruction.brake_groups")
        if not self.smoothing or any(not (isinstance(e, (int, float)) and 0 < e <= 1) for e in self.smoothing):
            raise InputError(f"reconstruction.smoothing = {list(self.smoothing)!r}: expected a list of widths in "
                             f"(0, 1], largest first", field="reconstruction.smoothing")
        for k, (lo, hi) in self.bounds.items():
            if k not in UNKNOWNS:
                raise InputError(f"reconstruction.bounds.{k}: unknown name; expected one of {', '.join(UNKNOWNS)}",
                                 field=f"reconstruction.bounds.{k}")
            if not lo < hi:
                raise InputError(f"reconstruction.bounds.{k} = [{lo}, {hi}]: expected lower < upper",
                                 field=f"reconstruction.bounds.{k}")

    def with_pose_defaults(self, evidence: "Evidence") -> "ReconstructionSettings":
        """These settings with :data:`POSE_UNKNOWNS` added to the unknowns where ``evidence`` holds
        positions, except those named in ``known`` (or already unknown)."""
        if evidence.track is None and evidence.rest is None:
            return self
        extra = tuple(k for k in POSE_UNKNOWNS if k not in self.unknowns and k not in self.known)
        return replace(self, unknowns=self.unknowns + extra) if extra else self

    @property
    def interval_s(self) -> float:
        return self.horizon_s / self.intervals

    @property
    def timestep_s(self) -> float:
        return self.interval_s / self.substeps

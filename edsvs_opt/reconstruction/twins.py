"""Random twin cases: known inputs simulated by the exact model, evidence sampled from the motion.

A twin experiment asks whether a reconstruction recovers what made the evidence. :func:`twin_case`
draws one case of a *family* (a kind of manoeuvre with the evidence that usually comes with it) from a
seed: a vehicle of the library, a speed of 30 to 80 mph, the input shapes and onset times, the
evidence rates and noise. The truth is simulated by the exact model at a 1 ms step; the evidence is
sampled from it with Gaussian noise (EDR speeds also quantised, their sigma the noise and the
quantisation together). The reconstruction problem names the unknowns a reconstructionist would
name (not the truth): the initial speed, pose and yaw rate, the steer, and the brake or throttle per
axle where the family brakes or accelerates; its own initial speed is a wrong prior.

The families (:data:`FAMILIES`):

``lane_change``
    A one-period sine of steer (a lane change) or a ramp to a steady curve; a video track of the CG or
    the front bumper at 5 to 30 Hz, 3 to 20 cm, a few frames sometimes missing.
``straight_braking``
    All wheels braked to a lock-up of 20 to 100 %, antilock on or off; a track, sometimes EDR speeds
    and the rest position when the car stops within the horizon.
``braking_turn``
    A steady curve, then front and rear brakes to different lock-ups (not locked); a sparse CG track
    and EDR speeds at 1 or 2 Hz.
``spin_to_rest``
    A steer step, then all or only the rear wheels locked: the car yaws and slides to rest; CG
    survey points at 5 Hz and the rest position, with or without its heading.
``throttle``
    Driving force on the driven axle, straight or in a curve; a track, sometimes EDR speeds.
``skid_marks``
    Evidence found at a scene, no video: all wheels locked from t = 0 (the clock starts where the marks
    begin; brake and steer known) or from an unknown onset (then the brake is an unknown and EDR speeds
    time it), straight to rest; the skid marks of one to four wheels (the wheel named, named by axle
    or not recorded), the rest position with or without its heading. The scene has its own frame: the
    truth starts anywhere, and the prior pose is a user's reading of it (2 m, 10 deg off).
``yaw_marks``
    The ``spin_to_rest`` manoeuvre found at a scene, no video: the yaw marks of every wheel that marks
    (named, or named by axle), surveyed every 0.5-2 m with 2-10 cm noise, and the rest position with
    or without its heading; the brake known (its table times the clock), the steer unknown; in a
    scene's own frame as ``skid_marks``.
``impact_edr``
    Braking (lock-up 20 to 100 %, antilock on or off), straight or in a gentle curve, into an impact
    that ends the horizon (at 3 to 5 s, whole seconds: the record starts at t = 0); the recorder's pre-crash speeds at 1 or 2 Hz (whole km/h)
    and brake switch, its time zero the impact, and the point of impact of the front-bumper centre
    and the heading there (0.3 m, 5 deg); in a scene's own frame.
``edr_record``
    The ``braking_turn`` manoeuvre seen by its recorder alone: speed (whole km/h), yaw rate (0.5
    deg/s), longitudinal and lateral acceleration (0.03 g), steering-wheel angle (2 deg) and the brake
    switch at 2, 5 or 10 Hz from t = 0, time zero the horizon's end (3 or 4 s); no position evidence, so the pose is not an
    unknown.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from ..controls import DriverInputs, Table
from ..errors import InputError
from ..layout import WHEELS
from ..loader import LIBRARY, load_vehicle
from ..problem import InitialState, Problem, SimulationControls
from ..simulate import simulate
from ..surface import G_MPS2, Surface
from ..vehicle import Vehicle
from .case import Case
from .evidence import Channel, EdrRecord, Evidence, Impact, RestPosition, TireMark, Track
from .settings import ReconstructionSettings

MPH = 0.44704
KMH = 1 / 3.6
VEHICLES = ("bmw_320i", "ford_crown_victoria", "ford_escort", "pickup_dual_rear", "vw_vanagon")
DRIVEN_AXLE = {"bmw_320i": "rear", "ford_crown_victoria": "rear", "ford_escort": "front",
               "pickup_dual_rear": "rear", "vw_vanagon": "rear"}
INTERVAL_S = 0.05
SUBSTEPS = 5
TRUTH_STEP_S = 0.001
TABLE_STEP_S = 0.01
POSE_UNKNOWNS = ("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate")


@dataclass(frozen=True)
class TwinCase:
    """One twin case: the reconstruction problem and what made its evidence.

    Attributes
    ----------
    family, seed : str, int
    case : Case
        The reconstruction case (evidence, unknowns, a wrong prior speed).
    truth : Problem
        The simulation that made the evidence (exact model, 1 ms).
    initial_speed_mps : float
        The true initial speed, m/s.
    description : str
        What was drawn, in words.
    """

    family: str
    seed: int
    case: Case
    truth: Problem
    initial_speed_mps: float
    description: str


def _vehicle(name: str) -> Vehicle:
    return load_vehicle(LIBRARY / f"{name}.toml")


def _table(t: np.ndarray, f: Callable[[np.ndarray], np.ndarray]) -> Table:
    v = f(t)
    keep = np.ones(len(t), bool)  # drop rows that a linear table does not need
    keep[1:-1] = np.abs(v[2:] - 2 * v[1:-1] + v[:-2]) > 1e-12
    return Table(tuple(float(x) for x in t[keep]), tuple(float(x) for x in v[keep]))


def _ramp(t: np.ndarray, t0: float, width: float) -> np.ndarray:
    """0 before t0, 1 after t0 + width, a smooth (cosine) ramp between."""
    s = np.clip((t - t0) / width, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * s)


def _steer_for(vehicle: Vehicle, speed: float, a_y: float) -> float:
    """Road-wheel steer (rad) of a steady turn at lateral acceleration ``a_y`` (bicycle model)."""
    from .guess import understeer_gradient

    L = vehicle.wheelbase_m
    K = understeer_gradient(Problem("k", vehicle))
    return (L + K * speed**2 / G_MPS2) * a_y / speed**2


def _driver(steer: Table, brake: dict[str, Table] | None = None, throttle: dict[str, Table] | None = None
            ) -> DriverInputs:
    return DriverInputs(index="time", steer=steer, brake=brake or {}, throttle=throttle or {},
                        brake_modes={w: "lockup" for w in WHEELS}, throttle_modes={w: "force" for w in WHEELS})


def _known_driver(truth: DriverInputs, unknown: tuple[str, ...]) -> DriverInputs:
    """The driver tables a reconstruction keeps: the truth's where known, nothing where unknown."""
    return DriverInputs(index="time", steer=Table.constant() if "steer" in unknown else truth.steer,
                        brake={} if "brake" in unknown else dict(truth.brake),
                        throttle={} if "throttle" in unknown else dict(truth.throttle),
                        brake_modes=truth.brake_modes, throttle_modes=truth.throttle_modes)


def _sample(res: Any, t: np.ndarray, name: str) -> np.ndarray:
    return np.interp(t, res.time_s, res.state(name))


def _track(rng: np.random.Generator, res: Any, vehicle: Vehicle, horizon: float, rate_hz: float, sigma: float,
           point: str, until: float | None = None, missing: int = 0) -> Track:
    t = np.arange(0.0, (until or horizon) + 1e-9, 1.0 / rate_hz)
    t = t[t <= horizon + 1e-9]
    px = vehicle.cg_to_front_axle_m + vehicle.front_overhang_m if point == "front_bumper" else 0.0
    x, y, psi = (_sample(res, t, f) for f in ("x_m", "y_m", "psi_rad"))
    xs = x + px * np.cos(psi) + rng.normal(0, sigma, len(t))
    ys = y + px * np.sin(psi) + rng.normal(0, sigma, len(t))
    if missing:
        k0 = int(rng.integers(2, max(3, len(t) - missing - 2)))
        xs[k0:k0 + missing] = np.nan
        ys[k0:k0 + missing] = np.nan
    return Track(t, Channel(xs, sigma, "evidence.track.x"), Channel(ys, sigma, "evidence.track.y"), (px, 0.0))


def _speed_readings(rng: np.random.Generator, res: Any, t: np.ndarray, noise_kmh: float = 1.0,
                    resolution_kmh: float = 1.0) -> np.ndarray:
    """A recorder's speed readings at ``t``, km/h: the truth's speed plus Gaussian noise, rounded to the
    resolution."""
    speed = np.hypot(_sample(res, t, "u_mps"), _sample(res, t, "v_mps")) / KMH
    return np.round((speed + rng.normal(0, noise_kmh, len(t))) / resolution_kmh) * resolution_kmh


def _edr(rng: np.random.Generator, res: Any, horizon: float, rate_hz: float, noise_kmh: float = 1.0,
         resolution_kmh: float = 1.0) -> EdrRecord:
    t = np.arange(0.0, horizon + 1e-9, 1.0 / rate_hz)
    reading = _speed_readings(rng, res, t, noise_kmh, resolution_kmh)
    sigma = math.sqrt(noise_kmh**2 + resolution_kmh**2 / 12) * KMH
    return EdrRecord(t, Channel(reading * KMH, sigma, "evidence.edr.speed"))


def _record(rng: np.random.Generator, res: Any, veh: Vehicle, horizon: float, rate_hz: float, full: bool
            ) -> EdrRecord:
    """The recorder's pre-crash record, time zero at ``horizon`` and its first sample at t = 0 (where a
    reconstruction from it starts: nothing before the record pins the inputs there): speed (1 km/h
    noise, whole km/h) and the brake switch; with ``full`` also yaw rate, accelerations and
    steering-wheel angle."""
    t = np.maximum(horizon - np.arange(0.0, horizon + 1e-9, 1.0 / rate_hz)[::-1], 0.0)
    speed = _speed_readings(rng, res, t)
    kw: dict[str, Any] = {"speed": Channel(speed * KMH, KMH, "evidence.edr.speed", resolution=KMH),
                          "service_brake": (np.interp(t, res.time_s, res.input("brake_lf")) > 0).astype(float)}
    if full:
        kw |= {"yaw_rate": Channel(_sample(res, t, "r_radps") + rng.normal(0.0, math.radians(0.5), len(t)),
                                   math.radians(0.5), "evidence.edr.yaw_rate"),
               "accel_long": Channel(np.interp(t, res.time_s, res.output("ax_mps2"))
                                     + rng.normal(0.0, 0.03 * G_MPS2, len(t)), 0.03 * G_MPS2, "evidence.edr.accel_long"),
               "accel_lat": Channel(np.interp(t, res.time_s, res.output("ay_mps2"))
                                    + rng.normal(0.0, 0.03 * G_MPS2, len(t)), 0.03 * G_MPS2, "evidence.edr.accel_lat"),
               "steering_wheel": Channel(np.interp(t, res.time_s, res.input("steer_rad")) * veh.steer_ratio
                                         + rng.normal(0.0, math.radians(2.0), len(t)), math.radians(2.0),
                                         "evidence.edr.steering_wheel")}
    return EdrRecord(t - horizon, time_offset_s=horizon, offset_bounds_s=(horizon - 1.0, horizon + 1.0), **kw)


def _impact(rng: np.random.Generator, res: Any, veh: Vehicle, t: float) -> Impact:
    """The front-bumper centre where it was at ``t`` (0.3 m) and the heading (5 deg), at the EDR's zero."""
    px = veh.cg_to_front_axle_m + veh.front_overhang_m
    x, y, psi = (float(_sample(res, np.array([t]), f)[0]) for f in ("x_m", "y_m", "psi_rad"))
    sh = math.radians(5.0)
    return Impact(x + px * math.cos(psi) + rng.normal(0.0, 0.3), y + px * math.sin(psi) + rng.normal(0.0, 0.3),
                  (px, 0.0), psi + rng.normal(0.0, sh), 0.3, sh, time="edr", edr_offset_s=t)


def _rest(rng: np.random.Generator, res: Any, sigma: float, heading: bool, sigma_heading_deg: float = 3.0
          ) -> RestPosition:
    x, y, psi = (float(res.state(f)[-1]) for f in ("x_m", "y_m", "psi_rad"))
    sh = math.radians(sigma_heading_deg)
    return RestPosition(x + rng.normal(0, sigma), y + rng.normal(0, sigma),
                        psi + rng.normal(0, sh) if heading else None, sigma, sh)


MARK_MIN_LENGTH_M = 1.0
"""The shortest mark a survey records, m (a spinning car's wheels also mark for a few mm at rest)."""


def surveyed_marks(res: Any, wheel: str, min_length_m: float = MARK_MIN_LENGTH_M) -> list[np.ndarray]:
    """The marks of ``wheel`` in a run ``res`` that a survey records, in the order they were left: every
    polyline (rows ``t, x, y``) at least ``min_length_m`` long. A mark broken by a short gap is two
    marks, each with its own ends: surveying only the longer would leave the other's ground marked
    just past the surveyed end, against its ``ends`` evidence."""
    def length(m: np.ndarray) -> float:
        return float(np.sum(np.hypot(np.diff(m[:, 1]), np.diff(m[:, 2]))))

    return [m for m in res.tire_marks[wheel] if length(m) >= min_length_m]


def _marks(rng: np.random.Generator, res: Any, kind: str = "skid") -> list[TireMark]:
    """The marks (:func:`surveyed_marks`) of one to four wheels, surveyed every 0.5-2 m with 2-10 cm
    noise, each named by its wheel, by axle or not at all; yaw marks: every wheel's, every 1-2 m, named
    by wheel or by axle (a spin's marks cross, and an unnamed one is not told apart)."""
    n = 4 if kind == "yaw" else int(rng.integers(1, 5))
    wheels = [str(w) for w in rng.choice(WHEELS, size=n, replace=False)]
    spacing, sigma = rng.uniform(1.0 if kind == "yaw" else 0.5, 2.0), rng.uniform(0.02, 0.1)
    out = []
    polys = [(w, poly) for w in WHEELS if w in wheels for poly in surveyed_marks(res, w)]
    for i, (w, poly) in enumerate(polys):
        s_along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(poly[:, 1]), np.diff(poly[:, 2])))])
        at = np.append(np.arange(0.0, s_along[-1] - 0.25 * spacing, spacing), s_along[-1])
        x = np.interp(at, s_along, poly[:, 1]) + rng.normal(0.0, sigma, len(at))
        y = np.interp(at, s_along, poly[:, 2]) + rng.normal(0.0, sigma, len(at))
        axle = "any front" if w in ("lf", "rf") else "any rear"
        named = str(rng.choice([w, w, axle] if kind == "yaw" else [w, "unknown", axle]))
        out.append(TireMark(x, y, sigma, named, kind, f"mark{i + 1}"))
    return out


def _horizon(end: float) -> float:
    """A horizon of whole control intervals covering ``end``."""
    return round(INTERVAL_S * math.ceil(end / INTERVAL_S - 1e-9), 9)


# ------------------------------------------------------------------------------------------- families

def _lane_change(rng: np.random.Generator, veh: Vehicle, speed: float) -> tuple[DriverInputs, float, str]:
    a_y = rng.uniform(0.15, 0.5) * G_MPS2
    side = rng.choice([-1.0, 1.0])
    t0 = rng.uniform(0.3, 1.0)
    if rng.random() < 0.6:
        D = rng.uniform(1.5, 3.0)
        amp = side * _steer_for(veh, speed, a_y) * 1.3
        t = np.arange(0.0, t0 + D + TABLE_STEP_S, TABLE_STEP_S)
        steer = _table(t, lambda t: amp * np.sin(2 * math.pi * np.clip((t - t0) / D, 0, 1)))
        horizon = _horizon(min(t0 + D + rng.uniform(0.3, 1.0), 5.0))
        words = f"lane change, {math.degrees(amp):+.2f} deg over {D:.2f} s from {t0:.2f} s"
    else:
        amp = side * _steer_for(veh, speed, a_y)
        w = rng.uniform(0.4, 1.0)
        t = np.arange(0.0, t0 + w + TABLE_STEP_S, TABLE_STEP_S)
        steer = _table(t, lambda t: amp * _ramp(t, t0, w))
        horizon = _horizon(rng.uniform(3.0, 4.5))
        words = f"curve, steer to {math.degrees(amp):+.2f} deg in {w:.2f} s from {t0:.2f} s"
    return _driver(steer), horizon, words


def _brake_tables(levels: dict[str, float], t0: float, width: float) -> dict[str, Table]:
    t = np.arange(0.0, t0 + width + TABLE_STEP_S, TABLE_STEP_S)
    return {w: _table(t, lambda t, b=b: np.minimum(b * _ramp(t, t0, width), 1.0)) for w, b in levels.items()}


def _manoeuvre(family: str, rng: np.random.Generator, veh: Vehicle, vname: str, speed: float, road: Surface,
               heading: float = 0.0) -> tuple[DriverInputs, float, Vehicle, tuple[str, ...], str]:
    """Driver tables, horizon, vehicle (antilock may be set), extra unknowns and a description
    (``road`` and ``heading``, rad, are where the stopping time is simulated; the draws from ``rng``
    do not depend on them)."""
    sim = SimulationControls(timestep_s=TRUTH_STEP_S, output_interval_s=TRUTH_STEP_S, end_time_s=20.0)
    if family in SAME_MANOEUVRE:
        driver, horizon, veh, extra, words = _manoeuvre(SAME_MANOEUVRE[family], rng, veh, vname, speed, road, heading)
        if family == "edr_record":  # a whole second: the record's first sample at t = 0
            horizon = float(round(horizon))
        return driver, horizon, veh, () if family == "yaw_marks" else extra, words

    def stop_time(driver: DriverInputs, vehicle: Vehicle) -> float | None:
        res = simulate(Problem("stop", vehicle, road, InitialState(heading_rad=heading, speed_mps=speed), driver, sim))
        return float(res.time_s[-1]) if res.termination == "at_rest" else None

    if family == "lane_change":
        driver, horizon, words = _lane_change(rng, veh, speed)
        return driver, horizon, veh, (), words
    if family == "straight_braking":
        b = rng.uniform(0.2, 1.0)
        antilock = rng.random() < 0.5
        if antilock:
            veh = veh.with_overrides(tires=type(veh.tires)(**{w: replace(veh.tires[w], antilock=1.0) for w in WHEELS}))
        t0, width = rng.uniform(0.3, 1.0), rng.uniform(0.15, 0.3)
        driver = _driver(Table.constant(), _brake_tables({w: b for w in WHEELS}, t0, width))
        stop = stop_time(driver, veh)
        horizon = _horizon(min(stop + 0.1, 5.0) if stop is not None else 5.0)
        return driver, horizon, veh, ("brake",), (f"braking to {100 * b:.0f} % lock-up from {t0:.2f} s, antilock "
                                                  f"{'on' if antilock else 'off'}")
    if family == "braking_turn":
        a_y = rng.uniform(0.1, 0.3) * G_MPS2
        amp = rng.choice([-1.0, 1.0]) * _steer_for(veh, speed, a_y)
        ts, ws = rng.uniform(0.0, 0.3), rng.uniform(0.3, 0.6)
        t = np.arange(0.0, ts + ws + TABLE_STEP_S, TABLE_STEP_S)
        steer = _table(t, lambda t: amp * _ramp(t, ts, ws))
        bf, br = rng.uniform(0.3, 0.75), rng.uniform(0.2, 0.6)
        t0, width = rng.uniform(0.5, 1.2), rng.uniform(0.15, 0.3)
        driver = _driver(steer, _brake_tables({"lf": bf, "rf": bf, "lr": br, "rr": br}, t0, width))
        return driver, _horizon(rng.uniform(3.0, 4.0)), veh, ("brake",), (
            f"curve at {a_y / G_MPS2:.2f} g ({math.degrees(amp):+.2f} deg), brakes {100 * bf:.0f} % front / "
            f"{100 * br:.0f} % rear from {t0:.2f} s")
    if family == "spin_to_rest":
        amp = rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(4.0, 10.0))
        ts, ws = rng.uniform(0.2, 0.5), rng.uniform(0.15, 0.3)
        t = np.arange(0.0, ts + ws + TABLE_STEP_S, TABLE_STEP_S)
        steer = _table(t, lambda t: amp * _ramp(t, ts, ws))
        rear_only = rng.random() < 0.5
        t0 = ts + rng.uniform(0.1, 0.4)
        wheels = ("lr", "rr") if rear_only else WHEELS
        driver = _driver(steer, _brake_tables({w: 1.0 for w in wheels}, t0, 0.05))
        stop = stop_time(driver, veh)
        horizon = _horizon((stop if stop is not None else 8.0) + 0.05)
        return driver, horizon, veh, ("brake",), (f"steer step {math.degrees(amp):+.1f} deg at {ts:.2f} s, "
                                                  f"{'rear' if rear_only else 'all'} wheels locked from {t0:.2f} s")
    if family == "impact_edr":
        b = rng.uniform(0.2, 1.0)
        antilock = rng.random() < 0.5
        if antilock:
            veh = veh.with_overrides(tires=type(veh.tires)(**{w: replace(veh.tires[w], antilock=1.0) for w in WHEELS}))
        curve = rng.random() < 0.5
        amp = rng.choice([-1.0, 1.0]) * _steer_for(veh, speed, rng.uniform(0.05, 0.2) * G_MPS2) if curve else 0.0
        t0, width = rng.uniform(0.5, 2.0), rng.uniform(0.15, 0.3)
        t = np.arange(0.0, 0.6 + TABLE_STEP_S, TABLE_STEP_S)
        steer = _table(t, lambda t: amp * _ramp(t, 0.1, 0.5)) if curve else Table.constant()
        driver = _driver(steer, _brake_tables({w: b for w in WHEELS}, t0, width))
        stop = stop_time(driver, veh)
        # a whole second, so that the record's first sample is at t = 0; the car still moving at the impact
        horizon = float(round(rng.uniform(2.5, 5.0)))
        if stop is not None and horizon > stop - 0.5:
            horizon = max(1.0, float(math.floor(stop - 0.5)))
        return driver, horizon, veh, ("brake",), (
            f"braking to {100 * b:.0f} % lock-up from {t0:.2f} s, antilock {'on' if antilock else 'off'}"
            f"{f', in a curve ({math.degrees(amp):+.2f} deg)' if curve else ', straight'}, impact at {horizon:.2f} s")
    if family == "skid_marks":
        if rng.random() < 0.5:
            t0, width = rng.uniform(0.5, 1.5), rng.uniform(0.05, 0.2)
            brake, extra = _brake_tables({w: 1.0 for w in WHEELS}, t0, width), ("brake",)
            words = f"all wheels locked from {t0 + width:.2f} s (the onset {t0:.2f} s)"
        else:
            brake, extra = {w: Table.constant(1.0) for w in WHEELS}, ()
            words = "all wheels locked from t = 0 (the clock starts where the marks begin)"
        driver = _driver(Table.constant(), brake)
        stop = stop_time(driver, veh)
        return driver, _horizon((stop if stop is not None else 8.0) + 0.05), veh, extra, words
    # throttle
    axle = ("lf", "rf") if DRIVEN_AXLE[vname] == "front" else ("lr", "rr")
    force = veh.mass_kg * rng.uniform(0.08, 0.25) * G_MPS2 / 2
    t0, width = rng.uniform(0.3, 1.0), rng.uniform(0.3, 0.6)
    t = np.arange(0.0, t0 + width + TABLE_STEP_S, TABLE_STEP_S)
    throttle = {w: _table(t, lambda t: force * _ramp(t, t0, width)) for w in axle}
    curve = rng.random() < 0.5
    amp = rng.choice([-1.0, 1.0]) * _steer_for(veh, speed, rng.uniform(0.1, 0.3) * G_MPS2) if curve else 0.0
    steer = _table(t, lambda t: amp * _ramp(t, 0.1, 0.5)) if curve else Table.constant()
    return _driver(steer, throttle=throttle), _horizon(rng.uniform(3.0, 4.5)), veh, ("throttle",), (
        f"{DRIVEN_AXLE[vname]}-axle drive force {2 * force:.0f} N from {t0:.2f} s{', in a curve' if curve else ''}")


def _evidence(family: str, rng: np.random.Generator, res: Any, veh: Vehicle, horizon: float,
              extra: tuple[str, ...]) -> Evidence:
    track = edr = rest = impact = None
    marks: list[TireMark] = []
    if family == "lane_change":
        track = _track(rng, res, veh, horizon, float(rng.choice([5.0, 10.0, 15.0, 30.0])), rng.uniform(0.03, 0.2),
                       str(rng.choice(["cg", "front_bumper"])), missing=int(rng.choice([0, 0, 3])))
    elif family == "straight_braking":
        track = _track(rng, res, veh, horizon, float(rng.choice([5.0, 10.0, 30.0])), rng.uniform(0.03, 0.2), "cg")
        if rng.random() < 0.5:
            edr = _edr(rng, res, horizon, float(rng.choice([1.0, 2.0])))
        if res.termination == "at_rest":
            rest = _rest(rng, res, 0.1, heading=False)
    elif family == "braking_turn":
        track = _track(rng, res, veh, horizon, float(rng.choice([5.0, 10.0])), rng.uniform(0.05, 0.15), "cg")
        edr = _edr(rng, res, horizon, float(rng.choice([1.0, 2.0])))
    elif family == "spin_to_rest":
        track = _track(rng, res, veh, horizon, 5.0, rng.uniform(0.05, 0.2), "cg")
        rest = _rest(rng, res, rng.uniform(0.1, 0.3), heading=rng.random() < 0.5)
    elif family == "skid_marks":
        marks = _marks(rng, res)
        rest = _rest(rng, res, rng.uniform(0.05, 0.3), heading=rng.random() < 0.5)
        if "brake" in extra or rng.random() < 0.5:
            edr = _edr(rng, res, horizon, float(rng.choice([1.0, 2.0])))
    elif family == "yaw_marks":
        marks = _marks(rng, res, "yaw")
        rest = _rest(rng, res, rng.uniform(0.05, 0.3), heading=rng.random() < 0.5)
    elif family == "impact_edr":
        edr = _record(rng, res, veh, horizon, float(rng.choice([1.0, 2.0])), full=False)
        impact = _impact(rng, res, veh, horizon)
    elif family == "edr_record":
        edr = _record(rng, res, veh, horizon, float(rng.choice([2.0, 5.0, 10.0])), full=True)
    else:
        track = _track(rng, res, veh, horizon, float(rng.choice([10.0, 15.0, 30.0])), rng.uniform(0.03, 0.15), "cg")
        if rng.random() < 0.5:
            edr = _edr(rng, res, horizon, float(rng.choice([1.0, 2.0])))
    return Evidence(tuple(t for t in (track, edr, rest, impact) if t is not None) + tuple(marks))


def make_case(family: str, seed: int, surface: Surface | None = None) -> TwinCase:
    """The twin case number ``seed`` of ``family`` (deterministic: the same seed gives the same case).

    A draw whose truth lifts a wheel (outside the yaw-plane model) is drawn again from the same stream.
    ``surface`` (default level) is the road of the truth, of every draw's stopping test (at the
    truth's start heading) and of the reconstruction. A seed's vehicle, speed, manoeuvre and start
    are the same on every road; its evidence comes from the same random stream, so its noise is the
    level case's as far as the motion gives the same samples (a longer slide draws more).
    """
    if family not in FAMILIES:
        raise InputError(f"twin family {family!r}: expected one of {', '.join(FAMILIES)}", field="family")
    if surface is not None and not isinstance(surface, Surface):
        raise InputError(f"twin surface: expected a Surface, got {type(surface).__name__}", field="surface")
    road = surface if surface is not None else Surface()
    rng = np.random.default_rng([FAMILIES.index(family), int(seed)])
    for _ in range(50):
        vname = str(rng.choice(VEHICLES))
        speed = rng.uniform(30.0, 60.0 if family == "throttle" else 80.0) * MPH
        drawn = copy.deepcopy(rng)  # the manoeuvre's draws, to repeat them at the start's heading
        driver, horizon, veh, extra, words = _manoeuvre(family, rng, _vehicle(vname), vname, speed, road)
        start = InitialState(speed_mps=speed)
        if family in SCENE_FRAME:
            start = InitialState(*rng.uniform(-50.0, 50.0, 2), rng.uniform(-math.pi, math.pi), speed)
            if road.sloped:  # the stopping time at the start's heading: across or down the slope it is longer
                driver, horizon, veh, extra, words = _manoeuvre(family, drawn, _vehicle(vname), vname, speed, road,
                                                                start.heading_rad)
        truth = Problem(f"{family} {seed} (truth)", veh, road, start, driver,
                        SimulationControls(timestep_s=TRUTH_STEP_S, output_interval_s=TRUTH_STEP_S,
                                           end_time_s=horizon))
        res = simulate(truth)
        if res.termination in ("end_time", "at_rest"):
            break
    else:
        raise RuntimeError(f"twin {family} {seed}: no draw of 50 stayed on its wheels")
    evidence = _evidence(family, rng, res, veh, horizon, extra)
    unknowns = (("initial_speed",) if family in NO_POSITION else POSE_UNKNOWNS) + \
        (() if family in STEER_KNOWN else ("steer",)) + extra
    prior = InitialState(speed_mps=max(speed + rng.uniform(-10.0, 10.0) * MPH, 5.0))
    if family in SCENE_FRAME:  # a user's reading of where the car was
        prior = InitialState(start.x_m + rng.normal(0.0, 2.0), start.y_m + rng.normal(0.0, 2.0),
                             start.heading_rad + math.radians(rng.normal(0.0, 10.0)), prior.speed_mps)
    settings = ReconstructionSettings(unknowns=unknowns, horizon_s=horizon,
                                      intervals=int(round(horizon / INTERVAL_S)), substeps=SUBSTEPS)
    dt = INTERVAL_S / SUBSTEPS
    problem = Problem(f"twin {family} {seed}", veh, truth.surface, prior, _known_driver(truth.driver, unknowns),
                      SimulationControls(timestep_s=dt, output_interval_s=dt, end_time_s=horizon))
    case = Case(problem, evidence, settings)
    tr, edr, rest = (evidence.first(cls) for cls in (Track, EdrRecord, RestPosition))
    parts = [f"track {len(tr.time_s)} samples at {1 / np.median(np.diff(tr.time_s)):.0f} Hz, "
             f"{100 * tr.x.sigma:.0f} cm" if tr else "",
             f"EDR {len(edr.time_s)} samples ({', '.join(edr.channels())}, brake switch)" if edr else "",
             "point of impact and heading" if evidence.first(Impact) else "",
             ("rest position" + (" and heading" if rest.heading_rad is not None else "")) if rest else ""]
    parts += [f"{m.label} ({m.wheel}) {m.n} points, {100 * m.sigma_m:.0f} cm" for m in evidence.terms
              if isinstance(m, TireMark)]
    return TwinCase(family, int(seed), case, truth, speed,
                    f"{vname} at {speed / MPH:.1f} mph: {words}, {res.termination} at {res.time_s[-1]:.2f} s"
                    f"{_road_words(road)}; "
                    f"evidence: {', '.join(p for p in parts if p)}")


def _road_words(road: Surface) -> str:
    """The road of a case where it is not level and dry, for its description."""
    words = [f"grade {100 * road.grade:+.1f} %, cross-slope {100 * road.cross_slope:+.1f} %"] if road.sloped else []
    words += [f"friction factor {road.friction_factor:g}"] if road.friction_factor != 1.0 else []
    return "".join(f", {w}" for w in words)


FAMILIES = ("lane_change", "straight_braking", "braking_turn", "spin_to_rest", "throttle", "skid_marks", "yaw_marks",
            "impact_edr", "edr_record")
STEER_KNOWN = ("skid_marks",)
"""Families whose steer a reconstructionist would take as known (straight: locked wheels do not steer)."""
SCENE_FRAME = ("skid_marks", "yaw_marks", "impact_edr")
"""Families surveyed in a scene's own frame: the truth starts anywhere, the prior pose is read off it."""
SAME_MANOEUVRE = {"yaw_marks": "spin_to_rest", "edr_record": "braking_turn"}
"""Families that draw another family's manoeuvre (with evidence of their own; ``yaw_marks`` keeps the
brake known)."""
NO_POSITION = ("edr_record",)
"""Families without position evidence: the initial pose and yaw rate are not unknowns."""


def score(twin: TwinCase, rec: Any) -> dict[str, Any]:
    """How a reconstruction of ``twin`` did: solved, initial speed against the truth, its interval.

    ``z`` is ``(estimate - truth) / sd`` with ``sd`` the half-width of the 95 % interval over 1.96; an
    honest interval gives z of unit standard deviation and covers the truth 95 % of the time.
    ``stages`` lists every smoothing stage solved, in order, as ``[smoothing, start, iterations,
    converged, objective]`` (where a slow case spent its iterations, and what it reached).
    """
    from .uncertainty import Z95

    ci = rec.initial_speed_ci95_mps if rec.success else None
    est, truth = float(rec.initial_speed_mps), twin.initial_speed_mps
    sd = (ci[1] - ci[0]) / (2 * Z95) if ci else math.nan
    return {"family": twin.family, "seed": twin.seed, "solved": bool(rec.success), "truth_mps": truth,
            "estimate_mps": est, "sd_mps": sd, "z": (est - truth) / sd if ci and sd > 0 else math.nan,
            "covered": bool(ci and ci[0] <= truth <= ci[1]), "iterations": rec.iterations,
            "solve_s": rec.solve_time_s, "build_s": rec.build_time_s, "status": rec.stages[-1]["status"],
            "replay_m": rec.replay_max_deviation_m() if rec.replay is not None else math.nan,
            "stages": [[st["smoothing"], st["start"], st["iterations"], st["success"], st["objective"]]
                       for st in rec.stages]}

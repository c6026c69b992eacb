"""Generate the twin reconstruction problems of this folder from known driver inputs.

A *twin* problem is made from a simulation whose answer is known: for each case below the script

1. loads the truth, an ordinary simulation problem ``<case>_truth.toml`` (hand-written, next to
   this script), with :func:`edsvs_opt.load_problem`, and simulates it with :func:`edsvs_opt.simulate`
   (1 ms steps, output every 1 ms);
2. samples the observations of the case from the simulated motion (linear interpolation of the 1 ms
   output at the observation times) and adds Gaussian noise from a fixed seed;
3. writes the evidence, ``<case>_track.csv``, ``<case>_edr.csv``, ``<case>_mark_<wheel>.csv``;
4. writes the reconstruction problem ``<case>.toml``: the truth's vehicle and surface tables
   verbatim; a ``[driver]`` block holding only what is *not* reconstructed (the truth's own tables
   for a known input, explicit zero tables for an input known to be absent); an ``[initial]`` block
   equal to the truth's but with a deliberately wrong initial speed (the prior: the initial speed is
   an unknown); ``[simulation]`` with timestep = interval / substeps and end_time = the horizon;
   ``[reconstruction]`` and ``[evidence.*]``;
5. writes ``<case>_truth.json``: the true initial speed (m/s and mph), the prior, the true input
   profiles sampled every 0.05 s (every input field, and the reconstruction's profiles by name:
   ``steer``, ``brake_front``, ``brake_rear``), the true final state, the noise sigmas and seed, and
   the generator's command line;
6. loads the reconstruction case back with :func:`edsvs_opt.load_case` as a check (the
   reconstruction itself is *not* run here).

The script is deterministic: every case has its own fixed seed (``numpy.random.default_rng``) and
the noise is drawn in a fixed order (track x, track y, EDR speed, rest x, rest y, rest heading), so a
rerun writes byte-identical files (values are written rounded, 0.1 mm and 0.01 mph, so that the last
bits of the compiled model do not show).

Usage (from the repository root)::

    python problems/reconstruction/generate.py                  # every case, into this folder
    python problems/reconstruction/generate.py --case yaw_to_rest
    python problems/reconstruction/generate.py --out /tmp/twins # elsewhere (truth files still read here)

Conventions (SAE, as the model): x forward, y right, heading nose-right positive, steer positive to
the right; a left lane change starts with negative steer. Headings are written unwrapped, as the
model integrates them (the rest heading of yaw_to_rest is about 194 deg, not -166 deg).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import shlex
import sys
import textwrap
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere: import the repository's package
    sys.path.insert(0, str(ROOT))

import edsvs_opt  # noqa: E402
from edsvs_opt.layout import INPUTS, WHEELS  # noqa: E402
from edsvs_opt.reconstruction.twins import surveyed_marks  # noqa: E402

MPH = 0.44704
"""m/s per mph (exact)."""
PROFILE_STEP_S = 0.05
"""Spacing of the true input profiles in ``<case>_truth.json``."""


# ------------------------------------------------------------------------------------------- cases

@dataclass(frozen=True)
class TrackSpec:
    """A track of a point fixed on the vehicle: ``rate_hz`` samples from t = 0 to ``until_s``."""

    rate_hz: float
    until_s: float | None  # None: to the horizon
    sigma_m: float
    point: str  # "cg" or "front_bumper" (x = cg_to_front_axle + front_overhang, y = 0)
    missing: tuple[int, ...] = ()  # sample numbers (from 0) with empty x and y cells
    source: str = ""


@dataclass(frozen=True)
class EdrSpec:
    """EDR speeds at ``rate_hz`` from t = 0 to the horizon, on a clock offset by ``time_offset_s``."""

    rate_hz: float
    sigma_mph: float
    time_offset_s: float = 0.0
    start_s: float = 0.0  # the recorder's clock at its first sample (negative: a pre-crash record)
    until_s: float | None = None  # its clock at the last sample (default: the horizon)
    resolution_mph: float | None = None  # speeds written rounded to this step (and the file says so)
    offset_prior_s: float | None = None  # the offset written to the file, when solved for (default: the truth)
    offset_bounds_s: tuple[float, float] | None = None
    channels: tuple[str, ...] = ()  # more of the record: yaw_rate, accel_long, accel_lat, steering_wheel, service_brake


G0 = 9.80665
EDR_CHANNELS = {
    # name: (kind, CSV column, unit, sigma in that unit (0: a switch), values from the truth at model times)
    "yaw_rate": ("angular_rate", "yaw_rate_degps", "deg/s", 0.5,
                 lambda r, t, v: np.degrees(interp_state(r, "r_radps", t))),
    "accel_long": ("acceleration", "accel_long_g", "g", 0.03, lambda r, t, v: np.interp(t, r.time_s, r.output("ax_mps2")) / G0),
    "accel_lat": ("acceleration", "accel_lat_g", "g", 0.03, lambda r, t, v: np.interp(t, r.time_s, r.output("ay_mps2")) / G0),
    "steering_wheel": ("angle", "steering_wheel_deg", "deg", 2.0,
                       lambda r, t, v: np.degrees(np.interp(t, r.time_s, r.input("steer_rad")) * v.steer_ratio)),
    "service_brake": ("switch", "brake_switch", "", 0.0,
                      lambda r, t, v: (np.interp(t, r.time_s, r.input("brake_lf")) > 0).astype(int)),
}
"""The EDR record's further channels as the generator writes them."""


@dataclass(frozen=True)
class RestSpec:
    """The rest position and heading of the CG, measured at the scene."""

    sigma_m: float
    sigma_heading_deg: float


@dataclass(frozen=True)
class ImpactSpec:
    """The point of impact: the front-bumper centre (or CG) surveyed at the scene, at the EDR's time zero."""

    sigma_m: float
    sigma_heading_deg: float
    point: str = "front_bumper"
    time: str = "edr"


@dataclass(frozen=True)
class MarksSpec:
    """Tire marks of ``wheels`` surveyed every ``spacing_m`` along each (and at both ends), ``sigma_m``
    noise in x and y; the wheel named in the file as ``wheel_as`` (``"lf"`` or ``"unknown"``...)."""

    wheels: tuple[str, ...]
    spacing_m: float
    sigma_m: float
    wheel_as: tuple[str, ...] = ()  # per wheel; default: the wheel itself
    kind: str = "skid"


@dataclass(frozen=True)
class Case:
    name: str
    title: str
    description: str
    seed: int
    prior_offset_mph: float  # prior initial speed = truth + this
    unknowns: tuple[str, ...]
    substeps: int
    interval_s: float  # horizon / intervals
    horizon_s: float | None  # None: the rest time rounded up to 0.1 s (termination must be at_rest)
    brake_groups: str = "axle"
    track: TrackSpec | None = None
    edr: EdrSpec | None = None
    rest: RestSpec | None = None
    marks: MarksSpec | None = None
    impact: ImpactSpec | None = None
    expect_termination: str = "end_time"
    max_iterations: int | None = None  # IPOPT's limit at the last smoothing stage, where the default is short
    truth: str | None = None  # the truth problem's case name, when another case's (default: this one's)


CASES = (
    Case(
        name="lane_change_video",
        title="Lane change seen on video",
        description=("BMW 320i lane change to the left at 45 mph (problems/lane_change.toml), 4 s. The front-bumper "
                     "centre is tracked on video at 30 Hz, 5 cm noise in x and y; frames 59-61 (t = 1.97-2.03 s) "
                     "are occluded. Unknown: initial speed, pose and yaw rate, steer."),
        seed=20240101,
        prior_offset_mph=-10.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "steer"),
        substeps=5,
        interval_s=0.05,
        horizon_s=4.0,
        track=TrackSpec(rate_hz=30.0, until_s=None, sigma_m=0.05, point="front_bumper", missing=(59, 60, 61),
                        source="video, 30 Hz, front-bumper centre"),
    ),
    Case(
        name="braking_turn_edr",
        title="Braking in a turn, EDR speeds and a sparse track",
        description=("Ford Escort (1300 kg) at 50 mph in a gentle left curve (2 deg road-wheel steer), braking from "
                     "1.0 s to 40 % lock-up front / 30 % rear, 3 s. EDR speeds at 2 Hz from t = 0 (1 mph sigma, "
                     "known clock offset 0 s) and a CG track at 10 Hz (10 cm). Unknown: initial speed, pose and yaw rate, steer, "
                     "brake per axle."),
        seed=20240102,
        prior_offset_mph=+10.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "steer", "brake"),
        substeps=5,
        interval_s=0.05,
        horizon_s=3.0,
        brake_groups="axle",
        track=TrackSpec(rate_hz=10.0, until_s=None, sigma_m=0.10, point="cg", source="sparse CG track, 10 Hz"),
        edr=EdrSpec(rate_hz=2.0, sigma_mph=1.0, time_offset_s=0.0),
    ),
    Case(
        name="yaw_to_rest",
        title="Loss-of-control yaw to rest",
        description=("Ford Escort at 50 mph, sharp steer right (0 -> 8 deg road wheel in 0.3 s, held), rear wheels "
                     "locked from 0.5 s (handbrake), front unbraked; it spins to rest. Evidence: the rest position "
                     "and heading (0.3 m, 5 deg) and a dash-camera track of the CG over the first 1.0 s at 10 Hz "
                     "(10 cm). Unknown: initial speed, pose and yaw rate, steer; the brake is known."),
        seed=20240103,
        prior_offset_mph=-10.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "steer"),
        substeps=5,
        interval_s=0.05,
        horizon_s=None,
        track=TrackSpec(rate_hz=10.0, until_s=1.0, sigma_m=0.10, point="cg",
                        source="dash camera, 10 Hz, CG, until the car spun out of view"),
        rest=RestSpec(sigma_m=0.3, sigma_heading_deg=5.0),
        expect_termination="at_rest",
        # loss of control with sparse evidence converges slowly at the last stage (150-300 iterations,
        # by the starting path): the default 200 is too tight
        max_iterations=600,
    ),
    Case(
        name="yaw_marks",
        title="Yaw marks of a spin, no video",
        description=("The yaw_to_rest truth (Ford Escort at 50 mph, sharp steer right, rear wheels locked from "
                     "0.5 s; it spins to rest) surveyed at the scene: the yaw marks of the left front (broken: two marks) "
                     "and right rear wheels every 1 m (5 cm) and the rest position and heading (0.3 m, 5 deg); no video, no EDR. "
                     "Unknown: initial speed, pose and yaw rate, steer; the brake is known."),
        seed=20240109,
        prior_offset_mph=-10.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "steer"),
        substeps=5,
        interval_s=0.05,
        horizon_s=None,
        rest=RestSpec(sigma_m=0.3, sigma_heading_deg=5.0),
        marks=MarksSpec(wheels=("lf", "rr"), spacing_m=1.0, sigma_m=0.05, kind="yaw"),
        expect_termination="at_rest",
        max_iterations=600,
        truth="yaw_to_rest",
    ),
    Case(
        name="impact_edr",
        title="Braking into an impact, EDR record and point of impact",
        description=("Ford Escort at 45 mph braking from 1.2 s to 50 % lock-up on all wheels, straight; the impact is "
                     "at 3.0 s. Evidence: the EDR's pre-crash speeds at 2 Hz from -3 s to 0 s of its own clock "
                     "(time zero = the impact; 1 mph sigma, whole mph); the model's clock is the recorder's, 3 s "
                     "later (a known offset: with the pose free nothing else fixes the time); the point of impact "
                     "of the front-bumper centre and the heading there (0.3 m, 5 deg). Unknown: initial speed, "
                     "pose and yaw rate, brake; steer known (straight)."),
        seed=20240105,
        prior_offset_mph=+10.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "brake"),
        substeps=5,
        interval_s=0.05,
        horizon_s=3.2,
        brake_groups="all",
        edr=EdrSpec(rate_hz=2.0, sigma_mph=1.0, time_offset_s=3.0, start_s=-3.0, until_s=0.0, resolution_mph=1.0),
        impact=ImpactSpec(sigma_m=0.3, sigma_heading_deg=5.0),
    ),
    Case(
        name="edr_record",
        title="Braking in a turn, the EDR's pre-crash record alone",
        description=("The braking_turn_edr truth (Ford Escort at 50 mph in a gentle left curve, braking from 1.0 s "
                     "to 40 % front / 30 % rear lock-up) with no video and no scene survey: the event data "
                     "recorder's record at 2 Hz from -3 s to 0 s of its clock (the model's 0 to 3 s): speed "
                     "(1 mph, whole mph), yaw rate (0.5 deg/s), longitudinal and lateral acceleration (0.03 g), "
                     "steering-wheel angle (2 deg) and the brake switch. Unknown: initial speed, steer, brake per "
                     "axle."),
        seed=20240107,
        prior_offset_mph=+10.0,
        unknowns=("initial_speed", "steer", "brake"),
        substeps=5,
        interval_s=0.05,
        horizon_s=3.0,
        brake_groups="axle",
        edr=EdrSpec(rate_hz=2.0, sigma_mph=1.0, time_offset_s=3.0, start_s=-3.0, until_s=0.0, resolution_mph=1.0,
                    channels=("yaw_rate", "accel_long", "accel_lat", "steering_wheel", "service_brake")),
        truth="braking_turn_edr",
    ),
    Case(
        name="skid_to_rest",
        title="Skid marks to rest, no video",
        description=("Ford Crown Victoria at 40 mph, all four wheels locked at t = 0 (the "
                     "clock starts where the marks begin), straight, to rest. Evidence: the skid marks of the left "
                     "front and right rear wheels, surveyed every 1 m (3 cm), the second mark's wheel not recorded; "
                     "the rest position and heading (10 cm, 2 deg). Unknown: initial speed, pose and yaw rate; the "
                     "brake and steer are known (locked, straight)."),
        seed=20240104,
        prior_offset_mph=+8.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate"),
        substeps=5,
        interval_s=0.05,
        horizon_s=None,
        rest=RestSpec(sigma_m=0.1, sigma_heading_deg=2.0),
        marks=MarksSpec(wheels=("lf", "rr"), spacing_m=1.0, sigma_m=0.03, wheel_as=("lf", "unknown")),
        expect_termination="at_rest",
    ),
    Case(
        name="skid_onset",
        title="Skid marks with an unknown braking onset",
        description=("BMW 320i at 45 mph, straight; the driver brakes at 0.9 s, the lock-up demand rising to 100 % "
                     "on all four wheels by 1.1 s, and the car slides to rest. Evidence: a roadside camera's CG "
                     "track at 10 Hz over the first 0.8 s, before the braking (10 cm); the skid marks of the left "
                     "front and right rear wheels, surveyed every 1 m (3 cm); the rest position and heading (10 cm, 2 deg). Unknown: initial speed, "
                     "pose and yaw rate, the brake (all wheels, its onset and level); steer known (straight)."),
        seed=20240108,
        prior_offset_mph=-8.0,
        unknowns=("initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "brake"),
        substeps=5,
        interval_s=0.05,
        horizon_s=None,
        brake_groups="all",
        track=TrackSpec(rate_hz=10.0, until_s=0.8, sigma_m=0.10, point="cg",
                        source="roadside camera, 10 Hz, CG, before the braking"),
        rest=RestSpec(sigma_m=0.1, sigma_heading_deg=2.0),
        marks=MarksSpec(wheels=("lf", "rr"), spacing_m=1.0, sigma_m=0.03),
        expect_termination="at_rest",
    ),
)


# ------------------------------------------------------------------------------------------- TOML

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def _inline(v) -> bool:
    """Written as a value on one line (not a [table] or [[array of tables]])."""
    if isinstance(v, dict):
        return "column" in v  # CSV column specs: { column = ..., unit = ..., sigma = ... }
    if isinstance(v, list):
        return not (v and all(isinstance(x, dict) for x in v))
    return True


def toml_table(path: str, data: dict, header: str | None = None, array: bool = False) -> str:
    """``[path]`` (or ``[[path]]``) with ``data``'s plain keys, then its sub-tables, in order."""
    out = [f"[[{path}]]" if array else f"[{path}]"] if header is None else [header]
    subs = []
    for k, v in data.items():
        if k.startswith("#"):  # a comment line
            out.append(f"# {v}")
        elif _inline(v):
            out.append(f"{k} = {_toml_value(v)}")
        else:
            subs.append((k, v))
    text = "\n".join(out) + "\n"
    for k, v in subs:
        if isinstance(v, list):
            for entry in v:
                text += "\n" + toml_table(f"{path}.{k}", entry, array=True)
        else:
            text += "\n" + toml_table(f"{path}.{k}", v)
    return text


def _q(value: float, unit: str, digits: int = 6) -> str:
    """A quantity string, ``"45 mph"``, rounded to ``digits`` significant digits."""
    return f"{float(f'{value:.{digits}g}'):g} {unit}" if abs(value) >= 1e-12 else f"0 {unit}"


# ------------------------------------------------------------------------------------------- sampling

def interp_state(result, name: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, result.time_s, result.state(name))


def point_track(result, t: np.ndarray, point: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Road-plane position of a point (forward, right of the CG, m) at times ``t``."""
    x, y, psi = (interp_state(result, f, t) for f in ("x_m", "y_m", "psi_rad"))
    px, py = point
    return x + px * np.cos(psi) - py * np.sin(psi), y + px * np.sin(psi) + py * np.cos(psi)


def sample_times(rate_hz: float, until_s: float) -> np.ndarray:
    """``k / rate`` for k = 0 .. until * rate, rounded to the 1e-6 s written to the CSV."""
    n = int(math.floor(until_s * rate_hz + 1e-9))
    return np.round(np.arange(n + 1) / rate_hz, 6)


def _fmt(v: float, decimals: int) -> str:
    s = f"{v:.{decimals}f}"
    return "0." + "0" * decimals if s.lstrip("-") == "0." + "0" * decimals else s  # no "-0.0000"


def csv_text(header: list[str], rows: list[list[str]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


# ------------------------------------------------------------------------------------------- one case

def command_line(args: list[str]) -> str:
    """The generator's command line: the script named relative to the repository root, then ``args``."""
    return shlex.join(["python", "problems/reconstruction/generate.py", *args])


def _round(a, digits: int = 9):
    """Floats (or arrays) rounded to ``digits`` significant digits for the JSON file."""
    if isinstance(a, np.ndarray):
        return [_round(float(x), digits) for x in a]
    if isinstance(a, (list, tuple)):
        return [_round(x, digits) for x in a]
    if isinstance(a, dict):
        return {k: _round(v, digits) for k, v in a.items()}
    if isinstance(a, (float, np.floating)):
        x = float(a)
        return 0.0 if x == 0 else float(f"{x:.{digits}g}")
    return a


def generate(case: Case, out_dir: Path, command: str) -> Path:
    truth_path = HERE / f"{case.truth or case.name}_truth.toml"
    raw = tomllib.loads(truth_path.read_text(encoding="utf-8"))
    truth = edsvs_opt.load_problem(truth_path)
    if truth.driver.index != "time":
        raise SystemExit(f"{truth_path}: the truth's driver tables must be indexed by time")
    result = edsvs_opt.simulate(truth)
    if result.termination != case.expect_termination:
        raise SystemExit(f"{case.name}: the truth ended in {result.termination} ({'; '.join(result.messages)}), "
                         f"expected {case.expect_termination}")

    # horizon and transcription
    if case.horizon_s is None:
        horizon = math.ceil(result.termination_time_s / 0.1 - 1e-9) * 0.1
        horizon = round(horizon, 6)
    else:
        horizon = case.horizon_s
        if result.termination_time_s < horizon - 1e-9:
            raise SystemExit(f"{case.name}: the truth ended at {result.termination_time_s} s, before the horizon")
    intervals = int(round(horizon / case.interval_s))
    if abs(intervals * case.interval_s - horizon) > 1e-9:
        raise SystemExit(f"{case.name}: horizon {horizon} s is not a whole number of {case.interval_s} s intervals")
    timestep = case.interval_s / case.substeps

    veh = truth.vehicle
    v0 = truth.initial.speed_mps
    prior_mph = round(v0 / MPH + case.prior_offset_mph, 6)
    rng = np.random.default_rng(case.seed)
    files: dict[str, str] = {}
    evidence: dict = {}
    ev_meta: dict = {}
    noise: dict = {"seed": case.seed, "generator": "numpy.random.default_rng(seed).normal",
                   "order": "track x, track y, EDR speed, rest x, rest y, rest heading"}

    # --- track
    if case.track is not None:
        tr = case.track
        until = horizon if tr.until_s is None else tr.until_s
        t = sample_times(tr.rate_hz, until)
        point = (0.0, 0.0) if tr.point == "cg" else (veh.cg_to_front_axle_m + veh.front_overhang_m, 0.0)
        point = (round(point[0], 4), round(point[1], 4))  # as written to the problem file
        x, y = point_track(result, t, point)
        nx = rng.normal(0.0, tr.sigma_m, len(t))
        ny = rng.normal(0.0, tr.sigma_m, len(t))
        xo, yo = x + nx, y + ny
        rows = []
        for i, ti in enumerate(t):
            gone = i in tr.missing
            rows.append([_fmt(ti, 6), "" if gone else _fmt(xo[i], 4), "" if gone else _fmt(yo[i], 4)])
        fname = f"{case.name}_track.csv"
        files[fname] = csv_text(["time_s", "x_m", "y_m"], rows)
        sig = _q(tr.sigma_m * 100, "cm")
        evidence["track"] = {
            "#1": f"{tr.source}; sigma {sig} in x and y"
                  + (f"; samples {', '.join(str(i) for i in tr.missing)} missing (occluded)" if tr.missing else ""),
            "file": fname,
            "time": {"column": "time_s", "unit": "s"},
            "x": {"column": "x_m", "unit": "m", "sigma": sig},
            "y": {"column": "y_m", "unit": "m", "sigma": sig},
            "point": [_q(point[0], "m"), _q(point[1], "m")],
        }
        noise["track"] = {"sigma_x_m": tr.sigma_m, "sigma_y_m": tr.sigma_m}
        ev_meta["track"] = {"file": fname, "rate_hz": tr.rate_hz, "from_s": 0.0, "until_s": float(t[-1]),
                            "samples": len(t), "point_m": list(point), "point": tr.point,
                            "missing_samples": list(tr.missing),
                            "missing_times_s": [float(t[i]) for i in tr.missing], "source": tr.source}

    # --- EDR
    if case.edr is not None:
        ed = case.edr
        until = horizon - ed.time_offset_s if ed.until_s is None else ed.until_s
        t_clock = np.round(ed.start_s + sample_times(ed.rate_hz, until - ed.start_s), 6)
        speed = np.interp(t_clock + ed.time_offset_s, result.time_s, result.output("speed_mps"))
        s_mph = speed / MPH + rng.normal(0.0, ed.sigma_mph, len(t_clock))
        if ed.resolution_mph is not None:
            s_mph = np.round(s_mph / ed.resolution_mph) * ed.resolution_mph
        fname = f"{case.name}_edr.csv"
        header, cols = ["time_s", "speed_mph"], [[_fmt(a, 6) for a in t_clock], [_fmt(b, 2) for b in s_mph]]
        tm = t_clock + ed.time_offset_s
        extra_specs = {}
        for ch in ed.channels:  # noise drawn after the speed's, in this order
            kind, col, unit, sig, values = EDR_CHANNELS[ch]
            v = values(result, tm, veh)
            if sig:
                v = v + rng.normal(0.0, sig, len(tm))
            header.append(col)
            cols.append([_fmt(x, 4) for x in v] if sig else [f"{x:g}" for x in v])
            extra_specs[ch] = ({"column": col, "unit": unit, "sigma": _q(sig, unit)} if sig else {"column": col})
        files[fname] = csv_text(header, [list(r) for r in zip(*cols)])
        solved = ed.offset_prior_s is not None
        evidence["edr"] = {
            "#1": f"event data recorder, {ed.rate_hz:g} Hz, sigma {ed.sigma_mph:g} mph"
                  + (f", whole {ed.resolution_mph:g} mph" if ed.resolution_mph else "")
                  + (", clock offset solved for" if solved else ", clock offset known"),
            "file": fname,
            "time": {"column": "time_s", "unit": "s"},
            "speed": {"column": "speed_mph", "unit": "mph", "sigma": _q(ed.sigma_mph, "mph")},
            "time_offset": _q(ed.offset_prior_s if solved else ed.time_offset_s, "s"),
        }
        if ed.resolution_mph is not None:
            evidence["edr"]["speed"]["resolution"] = _q(ed.resolution_mph, "mph")
        evidence["edr"] |= extra_specs
        if ed.offset_bounds_s is not None:
            evidence["edr"]["time_offset_bounds"] = [_q(v, "s") for v in ed.offset_bounds_s]
        noise["edr"] = {"sigma_speed_mph": ed.sigma_mph, "sigma_speed_mps": ed.sigma_mph * MPH}
        ev_meta["edr"] = {"file": fname, "rate_hz": ed.rate_hz, "samples": len(t_clock),
                          "time_offset_s": ed.time_offset_s, "time_offset_unknown": solved,
                          "clock_from_s": float(t_clock[0]), "clock_until_s": float(t_clock[-1])}

    # --- rest
    if case.rest is not None:
        rs = case.rest
        fs = result.final_state
        rx = fs["x_m"] + rng.normal(0.0, rs.sigma_m)
        ry = fs["y_m"] + rng.normal(0.0, rs.sigma_m)
        rh = fs["heading_deg"] + rng.normal(0.0, rs.sigma_heading_deg)
        evidence["rest"] = {
            "#1": "measured at the scene: CG position and heading (unwrapped, as the model integrates it)",
            "x": f"{rx:.3f} m", "y": f"{ry:.3f} m", "heading": f"{rh:.2f} deg",
            "sigma_position": _q(rs.sigma_m, "m"), "sigma_heading": _q(rs.sigma_heading_deg, "deg"),
        }
        noise["rest"] = {"sigma_position_m": rs.sigma_m, "sigma_heading_deg": rs.sigma_heading_deg,
                         "sigma_heading_rad": math.radians(rs.sigma_heading_deg)}
        ev_meta["rest"] = {"x_m": round(rx, 3), "y_m": round(ry, 3), "heading_deg": round(rh, 2)}

    # --- point of impact
    if case.impact is not None:
        im = case.impact
        t_imp = case.edr.time_offset_s if im.time == "edr" else float(im.time)
        point = (0.0, 0.0) if im.point == "cg" else (round(veh.cg_to_front_axle_m + veh.front_overhang_m, 4), 0.0)
        x, y = point_track(result, np.array([t_imp]), point)
        ix, iy = x[0] + rng.normal(0.0, im.sigma_m), y[0] + rng.normal(0.0, im.sigma_m)
        ih = math.degrees(interp_state(result, "psi_rad", np.array([t_imp]))[0]) + rng.normal(0.0, im.sigma_heading_deg)
        evidence["impact"] = {
            "#1": "point of impact: where the front-bumper centre was at the EDR's time zero (scene survey)",
            "x": f"{ix:.3f} m", "y": f"{iy:.3f} m", "heading": f"{ih:.2f} deg",
            "point": [_q(point[0], "m"), _q(point[1], "m")], "time": im.time,
            "sigma_position": _q(im.sigma_m, "m"), "sigma_heading": _q(im.sigma_heading_deg, "deg")}
        noise["impact"] = {"sigma_position_m": im.sigma_m, "sigma_heading_deg": im.sigma_heading_deg}
        ev_meta["impact"] = {"time_s": t_imp, "x_m": round(ix, 3), "y_m": round(iy, 3), "heading_deg": round(ih, 2),
                             "speed_mps": float(np.interp(t_imp, result.time_s, result.output("speed_mps"))),
                             "heading_true_deg": math.degrees(interp_state(result, "psi_rad", np.array([t_imp]))[0])}

    # --- tire marks
    if case.marks is not None:
        mk = case.marks
        evidence["marks"], ev_meta["marks"] = [], []
        # every mark of each wheel a survey records (a broken mark is two; polylines of rows t, x, y)
        surveyed = [(w, k, poly) for w in mk.wheels for k, poly in enumerate(surveyed_marks(result, w))]
        for i, (w, k, poly) in enumerate(surveyed):
            seg = np.hypot(np.diff(poly[:, 1]), np.diff(poly[:, 2]))
            s_along = np.concatenate([[0.0], np.cumsum(seg)])
            at = np.append(np.arange(0.0, s_along[-1], mk.spacing_m), s_along[-1])
            px, py = np.interp(at, s_along, poly[:, 1]), np.interp(at, s_along, poly[:, 2])
            px = px + rng.normal(0.0, mk.sigma_m, len(at))
            py = py + rng.normal(0.0, mk.sigma_m, len(at))
            fname = f"{case.name}_mark_{w}{f'_{k + 1}' if k else ''}.csv"
            files[fname] = csv_text(["x_m", "y_m"], [[_fmt(a, 4), _fmt(b, 4)] for a, b in zip(px, py)])
            named = mk.wheel_as[i] if mk.wheel_as else w
            evidence["marks"].append({
                "#1": f"{mk.kind} mark surveyed every {mk.spacing_m:g} m, sigma {_q(mk.sigma_m * 100, 'cm')}"
                      + ("" if named == w else f" (left by {w}; the wheel was not recorded)"),
                "name": f"mark_{i + 1}", "file": fname, "x": {"column": "x_m", "unit": "m"},
                "y": {"column": "y_m", "unit": "m"}, "sigma": _q(mk.sigma_m * 100, "cm"), "wheel": named,
                "kind": mk.kind})
            ev_meta["marks"].append({"file": fname, "wheel": w, "wheel_in_file": named, "points": len(at),
                                     "length_m": float(s_along[-1]), "from_s": float(poly[0, 0]),
                                     "until_s": float(poly[-1, 0])})
        noise["marks"] = {"sigma_m": mk.sigma_m}

    # --- the reconstruction problem
    driver: dict = {"index": "time"}
    known = []
    if "steer" not in case.unknowns and "steer" in raw.get("driver", {}):
        driver["steer"] = raw["driver"]["steer"]
        known.append("steer")
    for kind in ("brake", "throttle"):
        if kind in case.unknowns:
            continue
        tables = raw.get("driver", {}).get(kind)
        if tables is None:  # known to be absent: an explicit zero table on every wheel
            tables = [{"wheels": list(WHEELS), "mode": "lockup" if kind == "brake" else "force",
                       "unit": "%" if kind == "brake" else "N", "points": [[0.0, 0.0]]}]
        elif isinstance(tables, dict):
            tables = [tables]
        driver[kind] = tables
        known.append(kind)
    initial = dict(raw["initial"])
    initial["speed"] = f"{prior_mph:g} mph"

    rec = {
        "unknowns": list(case.unknowns),
        "horizon": _q(horizon, "s"),
        "intervals": intervals,
        "substeps": case.substeps,
        "controls": "linear",
    }
    if "brake" in case.unknowns or "throttle" in case.unknowns:
        rec["brake_groups"] = case.brake_groups
    if case.max_iterations is not None:
        rec["max_iterations"] = case.max_iterations

    head = [
        f"# Reconstruction twin '{case.name}': {case.title}.",
        "# GENERATED by problems/reconstruction/generate.py -- do not edit; rerun the script instead.",
        f"# Truth: {case.truth or case.name}_truth.toml (simulated), true values in {case.name}_truth.json.",
        *(f"# {line}" for line in textwrap.wrap(case.description, 96)),
        f"# The initial speed below ({prior_mph:g} mph) is a deliberately wrong prior ({case.prior_offset_mph:+g} mph); "
        "it is an unknown.",
    ]
    parts = ["\n".join(head) + "\n",
             toml_table("problem", {"name": f"{case.title} (twin {case.name})",
                                    "description": case.description, "units": raw.get("problem", {}).get("units", "us")}),
             toml_table("vehicle", raw["vehicle"])]
    if "surface" in raw:
        parts.append(toml_table("surface", raw["surface"]))
    parts.append(toml_table("initial", initial))
    unknown_inputs = [k for k in ("steer", "brake", "throttle") if k in case.unknowns]
    dnote = (f"# Only what is NOT reconstructed: {', '.join(known) or 'nothing'} (known). "
             f"Reconstructed, so not given here: {', '.join(unknown_inputs) or 'none'}.")
    parts.append(toml_table("driver", {k: v for k, v in driver.items()}, header=dnote + "\n[driver]"))
    parts.append(toml_table("simulation", {"timestep": _q(timestep, "s"), "end_time": _q(horizon, "s")},
                            header="# timestep = interval / substeps; end_time = the reconstruction horizon\n"
                                   "[simulation]"))
    parts.append(toml_table("reconstruction", rec))
    for k in ("track", "edr", "rest", "impact"):
        if k in evidence:
            parts.append(toml_table(f"evidence.{k}", evidence[k]))
    for table in evidence.get("marks", []):
        parts.append(toml_table("evidence.marks", table, array=True))
    files[f"{case.name}.toml"] = "\n".join(parts)

    # --- the truth
    tp = np.round(np.arange(int(round(horizon / PROFILE_STEP_S)) + 1) * PROFILE_STEP_S, 6)
    U = truth.driver.values_at(tp)
    inputs = {"time_s": tp}
    for j, f in enumerate(INPUTS.fields):
        inputs[f] = U[:, j]
    inputs["steer_deg"] = np.degrees(U[:, INPUTS.index("steer_rad")])
    profiles: dict = {"time_s": tp}
    if "steer" in case.unknowns:
        profiles["steer"] = inputs["steer_rad"]
    from_groups = {"all": {"": WHEELS}, "axle": {"_front": ("lf", "rf"), "_rear": ("lr", "rr")},
                   "wheel": {f"_{w}": (w,) for w in WHEELS}}[case.brake_groups]
    for kind in ("brake", "throttle"):
        if kind in case.unknowns:
            for suffix, wheels in from_groups.items():
                vals = np.stack([inputs[f"{kind}_{w}"] for w in wheels])
                if np.ptp(vals, axis=0).max() > 0:
                    raise SystemExit(f"{case.name}: the wheels {wheels} of profile {kind}{suffix} differ in the truth")
                profiles[f"{kind}{suffix}"] = vals[0]
    fs = result.final_state
    truth_json = {
        "case": case.name,
        "title": case.title,
        "description": case.description,
        "truth_problem": truth_path.name,
        "reconstruction_problem": f"{case.name}.toml",
        "vehicle": veh.name,
        "initial_speed": {"mps": v0, "mph": v0 / MPH},
        "prior_initial_speed": {"mps": prior_mph * MPH, "mph": prior_mph},
        "initial_state": {"x_m": truth.initial.x_m, "y_m": truth.initial.y_m,
                          "heading_deg": math.degrees(truth.initial.heading_rad),
                          "sideslip_deg": math.degrees(truth.initial.sideslip_rad),
                          "yaw_rate_degps": math.degrees(truth.initial.yaw_rate_radps)},
        "unknowns": list(case.unknowns),
        "reconstruction": {"horizon_s": horizon, "intervals": intervals, "substeps": case.substeps,
                           "interval_s": case.interval_s, "timestep_s": timestep,
                           "brake_groups": case.brake_groups if "brake" in case.unknowns else None},
        "truth_simulation": {"timestep_s": truth.simulation.timestep_s,
                             "output_interval_s": truth.simulation.output_interval_s,
                             "termination": result.termination, "termination_time_s": result.termination_time_s,
                             "messages": result.messages, "final_state": fs,
                             "state_at_horizon": {f: float(interp_state(result, f, np.array([horizon]))[0])
                                                  for f in ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps")}},
        "noise": noise,
        "evidence": ev_meta,
        "profiles": {"note": "the reconstruction's unknown profiles by name (steer: road-wheel rad; brake_*: "
                             "lock-up fraction), every 0.05 s from 0 to the horizon",
                     **profiles},
        "inputs": {"note": "every model input (SI: steer_rad road-wheel rad, brake_* lock-up fraction, throttle_* N; "
                           "steer_deg for reading), every 0.05 s from 0 to the horizon",
                   **inputs},
        "generator": {"script": "problems/reconstruction/generate.py", "command": command,
                      "seed": case.seed, "deterministic": True},
    }
    files[f"{case.name}_truth.json"] = json.dumps(_round(truth_json), indent=1, allow_nan=False) + "\n"

    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out_dir / name).write_text(text, encoding="utf-8")
    return out_dir / f"{case.name}.toml"


def check(path: Path) -> str:
    """Load a reconstruction problem back (no solve) and describe it in one line."""
    from edsvs_opt.reconstruction.evidence import EdrRecord, RestPosition, TireMark, Track

    p = edsvs_opt.load_case(path)
    r, ev = p.settings, p.evidence
    parts = [f"unknowns {','.join(r.unknowns)}", f"horizon {r.horizon_s:g} s", f"{r.intervals} x {r.substeps}"]
    track, edr, rest = ev.first(Track), ev.first(EdrRecord), ev.first(RestPosition)
    if track is not None:
        nan = int(np.isnan(track.x.values).sum())
        parts.append(f"track {len(track.time_s)} samples ({nan} missing), point {track.point_m}")
    if edr is not None:
        parts.append(f"edr {len(edr.time_s)} samples")
    if rest is not None:
        parts.append(f"rest ({rest.x_m:.2f}, {rest.y_m:.2f}) m, {math.degrees(rest.heading_rad):.1f} deg")
    for m in (t for t in ev.terms if isinstance(t, TireMark)):
        parts.append(f"{m.mark_kind} mark {m.label} ({m.wheel}) {m.n} points")
    parts.append(f"prior speed {p.initial.speed_mps / MPH:g} mph")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", action="append", choices=[c.name for c in CASES],
                    help="generate only this case (repeatable; default: all)")
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: this script's folder)")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    for case in CASES:
        if args.case and case.name not in args.case:
            continue
        path = generate(case, args.out, command_line(argv))
        print(f"{path}: {check(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

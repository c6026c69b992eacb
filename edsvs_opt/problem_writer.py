"""A forward :class:`~edsvs_opt.problem.Problem` written back as an ordinary problem file (TOML).

Every number is written in SI with its unit and all the digits of its float (``repr``), so the file
loads back to the same problem: the vehicle inline (its tires per axle, a wheel that differs from its
axle's first wheel on its own), the surface, the initial state, the driver tables and the simulation
controls. A reconstruction writes its replay problem this way (``edsvs-opt reconstruct
--write-problem``), and ``edsvs-opt simulate`` of that file runs the reconstructed motion.
"""

from __future__ import annotations

import json
from typing import Any

from .controls import Table
from .layout import WHEELS
from .problem import Problem
from .vehicle import Tire


def _v(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, float)):
        return repr(float(x)) if isinstance(x, float) else str(x)
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, list):
        return "[" + ", ".join(_v(e) for e in x) + "]"
    raise TypeError(f"no TOML for {x!r}")


def _q(x: float, unit: str) -> str:
    return json.dumps(f"{float(x)!r} {unit}")


def _tire_lines(t: Tire) -> list[str]:
    return [f"cornering_stiffness = {_q(t.cornering_stiffness_N_per_rad, 'N/rad')}", f"mu_peak = {_v(t.mu_peak)}",
            f"mu_slide = {_v(t.mu_slide)}", f"slip_at_peak = {_v(float(t.slip_at_peak))}", f"dual = {_v(t.dual)}",
            f"antilock = {_v(float(t.antilock))}"]


def _points(t: Table, scale: float = 1.0) -> str:
    return _v([[float(a), float(v) * scale] for a, v in zip(t.at, t.values)])


def problem_toml(problem: Problem, comment: str = "") -> str:
    """The problem as the text of a problem file that :func:`~edsvs_opt.load_problem` reads back."""
    v, s, i, d, sim = problem.vehicle, problem.surface, problem.initial, problem.driver, problem.simulation
    out = [f"# {line}" for line in comment.splitlines()] + ([""] if comment else [])
    out += ["[problem]", f"name = {_v(problem.name)}", f"units = {_v(problem.units)}", "", "[vehicle]",
            f"name = {_v(v.name)}", f"source = {_v(v.source)}", f"mass = {_q(v.mass_kg, 'kg')}",
            f"yaw_inertia = {_q(v.yaw_inertia_kgm2, 'kg*m^2')}", f"cg_to_front_axle = {_q(v.cg_to_front_axle_m, 'm')}",
            f"cg_to_rear_axle = {_q(v.cg_to_rear_axle_m, 'm')}", f"cg_height = {_q(v.cg_height_m, 'm')}",
            f"track_front = {_q(v.track_front_m, 'm')}", f"track_rear = {_q(v.track_rear_m, 'm')}",
            f"roll_couple_front = {_v(float(v.roll_couple_front))}", f"length = {_q(v.length_m, 'm')}",
            f"width = {_q(v.width_m, 'm')}", f"front_overhang = {_q(v.front_overhang_m, 'm')}",
            f"steer_ratio = {_v(float(v.steer_ratio))}", f"max_steer = {_q(v.max_steer_rad, 'rad')}",
            f"ackermann = {_v(float(v.ackermann))}", ""]
    for axle, first in (("front", "lf"), ("rear", "lr")):
        out += [f"[vehicle.tires.{axle}]", *_tire_lines(v.tires[first]), ""]
    for w, first in (("rf", "lf"), ("rr", "lr")):
        if v.tires[w] != v.tires[first]:
            out += [f"[vehicle.tires.{w}]", *_tire_lines(v.tires[w]), ""]
    out += ["[vehicle.rolloff]", f"slip = {_v([float(x) for x in v.rolloff.slip])}",
            f"rolloff = {_v([float(x) for x in v.rolloff.rolloff])}", "",
            "[surface]", f"grade = {_v(float(s.grade))}", f"cross_slope = {_v(float(s.cross_slope))}",
            f"friction_factor = {_v(float(s.friction_factor))}", "",
            "[initial]", f"x = {_q(i.x_m, 'm')}", f"y = {_q(i.y_m, 'm')}", f"heading = {_q(i.heading_rad, 'rad')}",
            f"speed = {_q(i.speed_mps, 'm/s')}", f"sideslip = {_q(i.sideslip_rad, 'rad')}",
            f"yaw_rate = {_q(i.yaw_rate_radps, 'rad/s')}", "",
            "[driver]", f"index = {_v(d.index)}", "",
            "[driver.steer]", 'input = "road_wheel"', 'unit = "rad"', f"points = {_points(d.steer)}", ""]
    for kind in ("brake", "throttle"):
        for w in WHEELS:
            t = getattr(d, kind).get(w)
            if t is None:
                continue
            mode = d.mode(kind, w)
            out += [f"[[driver.{kind}]]", f"wheels = {_v([w])}", f"mode = {_v(mode)}",
                    f"unit = {_v('%' if mode == 'lockup' else 'N')}",
                    f"points = {_points(t, 100.0 if mode == 'lockup' else 1.0)}", ""]
    out += ["[simulation]", f"timestep = {_q(sim.timestep_s, 's')}", f"output_interval = {_q(sim.output_interval_s, 's')}",
            f"end_time = {_q(sim.end_time_s, 's')}", f"rest_speed = {_q(sim.rest_speed_mps, 'm/s')}",
            f"load_iterations = {sim.load_iterations}", ""]
    return "\n".join(out)

"""The 3-DOF yaw-plane equations of motion and the model's outputs.

Vehicle axes follow SAE J670: x forward, y right, z down, yaw positive nose-right. With the tire
forces summed in vehicle axes and gravity's in-plane components ``g_x, g_y`` (see ``surface.py``)::

    m (u' - v r) = sum F_x + m g_x
    m (v' + u r) = sum F_y + m g_y
    I_zz r'      = sum M_z          (M_z = x_w F_y,w - y_w F_x,w)

and in the road plane ``x' = u cos(psi) - v sin(psi)``, ``y' = u sin(psi) + v cos(psi)``,
``psi' = r``, ``s' = sqrt(u^2 + v^2)``.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from .layout import INPUTS, OUTPUTS, STATES, WHEELS, View
from .loads import Geometry, consistent_loads, newton_loads
from .model import ModelStructure
from .ops import EXACT, Exact, Smooth
from .steering import front_wheel_angles
from .surface import G_MPS2, gravity_vehicle_axes, roll_pitch
from .tire import TireParams, tire_forces


def model_ops(structure: ModelStructure, p: View) -> Exact:
    """The operator set of a structure: exact, or smooth with width ``p.smoothing``."""
    return Smooth(p.smoothing) if structure.smooth else EXACT


def tire_params(p: View, wheel: str) -> TireParams:
    ff = p.friction_factor
    return TireParams(
        c_alpha=p[f"c_alpha_{wheel}_N_per_rad"],
        mu_p=p[f"mu_p_{wheel}"] * ff,
        mu_s=p[f"mu_s_{wheel}"] * ff,
        mu_slip=p[f"mu_slip_{wheel}"],
        n_tires=p[f"n_tires_{wheel}"],
        eta_a=p[f"eta_a_{wheel}"],
        brake_mode=p[f"brake_mode_{wheel}"],
        throttle_mode=p[f"throttle_mode_{wheel}"],
    )


def rhs(structure: ModelStructure, x: Any, u: Any, p: Any, guess: tuple[Any, Any] | None = None,
        iterations: int | None = None) -> tuple[Any, Any]:
    """State derivative and output vector at ``(x, u, p)``.

    Parameters
    ----------
    structure : ModelStructure
        Exact or smooth, rolloff rows, load iterations.
    x, u, p : SX/MX column vectors
        In the layouts :data:`STATES`, :data:`INPUTS` and ``structure.params()``.
    guess : (fx, fy), optional
        Start of the load iteration (tire-force sums, N); default: gravity balanced, plus the
        lateral force ``m u r`` of a quasi-steady turn.
    iterations : int, optional
        Load iterations; default ``structure.load_iterations``.

    Returns
    -------
    xdot, y : column vectors in :data:`STATES` and :data:`OUTPUTS` layout (SI).
    """
    X, U, P = STATES.view(x), INPUTS.view(u), structure.params().view(p)
    ops = model_ops(structure, P)
    m, izz, a, b, h = P.mass_kg, P.izz_kgm2, P.a_m, P.b_m, P.h_m
    gx, gy, gz = gravity_vehicle_axes(P.g1_mps2, P.g2_mps2, P.gn_mps2, X.psi_rad)

    d_lf, d_rf = front_wheel_angles(U.steer_rad, a + b, P.track_f_m, P.ackermann)
    delta = {"lf": d_lf, "rf": d_rf, "lr": 0.0, "rr": 0.0}
    pos = {"lf": (a, -P.track_f_m / 2), "rf": (a, P.track_f_m / 2),
           "lr": (-b, -P.track_r_m / 2), "rr": (-b, P.track_r_m / 2)}

    # Slip angles do not depend on the loads: compute them once, outside the load loop.
    kin = {}
    for w in WHEELS:
        xw, yw = pos[w]
        vx, vy = X.u_mps - X.r_radps * yw, X.v_mps + X.r_radps * xw
        c, s = ca.cos(delta[w]), ca.sin(delta[w])
        vxt, vyt = vx * c + vy * s, -vx * s + vy * c
        cos_a, sin_a = ops.direction(vxt, vyt)
        g_tire = (gx * c + gy * s, -gx * s + gy * c, gz)
        kin[w] = (c, s, cos_a, sin_a, ca.atan2(vyt, vxt), g_tire)
    rows = structure.rolloff_rows
    r_s = [P[f"rolloff_s_{k}"] for k in range(rows)]
    r_r = [P[f"rolloff_r_{k}"] for k in range(rows)]
    tps = {w: tire_params(P, w) for w in WHEELS}

    def wheel(w: str, fz: Any) -> tuple[Any, Any, Any]:
        c, s, cos_a, sin_a, _, g_tire = kin[w]
        tf = tire_forces(ops, tps[w], fz, cos_a, sin_a, U[f"brake_{w}"], U[f"throttle_{w}"], r_s, r_r,
                         g_tire if structure.sloped else None, structure.antilock)
        return tf, tf.fx * c - tf.fy * s, tf.fx * s + tf.fy * c

    def forces_at(loads: tuple[Any, ...]) -> tuple[Any, Any, Any]:
        out = {w: wheel(w, fz) for w, fz in zip(WHEELS, loads)}
        return sum(o[1] for o in out.values()), sum(o[2] for o in out.values()), out

    geo = Geometry(m, gz, a, b, h, P.track_f_m, P.track_r_m, P.roll_couple_f)
    # cold start: gravity balanced, plus the lateral force of a quasi-steady turn (v' = 0 in the
    # equations below: sum F_y = m (u r - g_y)); it saves Newton about an iteration in a turn
    fx0, fy0 = guess if guess is not None else (-m * gx, m * (X.u_mps * X.r_radps - gy))
    k = iterations or structure.load_iterations
    if structure.load_solver == "newton":
        loads, per_tire, residual = newton_loads(geo, forces_at, fx0, fy0, k, lambda i, fz: wheel(WHEELS[i], fz)[1:])
    else:
        loads, per_tire, residual = consistent_loads(geo, forces_at, fx0, fy0, k)

    fx_sum = sum(per_tire[w][1] for w in WHEELS)
    fy_sum = sum(per_tire[w][2] for w in WHEELS)
    mz = sum(pos[w][0] * per_tire[w][2] - pos[w][1] * per_tire[w][1] for w in WHEELS)
    ax, ay = fx_sum / m + gx, fy_sum / m + gy
    r_dot = mz / izz

    cpsi, spsi = ca.cos(X.psi_rad), ca.sin(X.psi_rad)
    speed = ops.norm2(X.u_mps, X.v_mps)
    # EDSVS halts at rest; the smooth twin comes to rest smoothly instead (see model.rest_blend_speed)
    moving = 1.0
    if structure.smooth:
        s2 = X.u_mps**2 + X.v_mps**2 + (X.r_radps * (a + b) / 2) ** 2
        moving = s2 / (s2 + P.rest_blend_mps**2 + 1e-12)
    xdot = STATES.pack({
        "x_m": X.u_mps * cpsi - X.v_mps * spsi,
        "y_m": X.u_mps * spsi + X.v_mps * cpsi,
        "psi_rad": X.r_radps,
        "u_mps": (ax + X.v_mps * X.r_radps) * moving,
        "v_mps": (ay - X.u_mps * X.r_radps) * moving,
        "r_radps": r_dot * moving,
        "s_m": speed,
    })

    roll, pitch = roll_pitch(gx, gy, gz)
    y: dict[str, Any] = {
        "speed_mps": speed, "beta_rad": ca.atan2(X.v_mps, X.u_mps), "ax_mps2": ax, "ay_mps2": ay,
        "yaw_accel_radps2": r_dot, "roll_rad": roll, "pitch_rad": pitch,
        "fz_total_N": sum(loads), "load_residual_g": residual / (m * G_MPS2),
        "fx_tires_N": fx_sum, "fy_tires_N": fy_sum,
    }
    for w, fz in zip(WHEELS, loads):
        tf = per_tire[w][0]
        y |= {f"fz_{w}_N": fz, f"fx_{w}_N": tf.fx, f"fy_{w}_N": tf.fy, f"alpha_{w}_rad": kin[w][4],
              f"delta_{w}_rad": delta[w], f"skid_lat_{w}": tf.skid_lat, f"skid_long_{w}": tf.skid_long,
              f"mark_{w}": ops.max(tf.skid_lat, tf.skid_long * ops.indicator(1 - tps[w].eta_a - 1e-9))}
    return xdot, OUTPUTS.pack(y)

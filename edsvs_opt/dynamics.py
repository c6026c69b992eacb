"""The 3-DOF yaw-plane equations of motion and the model's outputs.

Vehicle axes follow SAE J670: x forward, y right, z down, yaw positive nose-right. With the tire
forces summed in vehicle axes and gravity's in-plane components ``g_x, g_y`` (see ``surface.py``)::

    m (u' - v r) = sum F_x + m g_x
    m (v' + u r) = sum F_y + m g_y
    I_zz r'      = sum M_z          (M_z = x_w F_y,w - y_w F_x,w)

and in the road plane ``x' = u cos(psi) - v sin(psi)``, ``y' = u sin(psi) + v cos(psi)``,
``psi' = r``, ``s' = sqrt(u^2 + v^2)``.

One evaluation runs in three parts: the load-independent :func:`kinematics` (slip angles, steer,
gravity), the load -> force loop (``loads.py``) over :func:`wheel_forces`, and :func:`motion` (the
equations above and the outputs). :func:`rhs` chains them as one expression with a fixed number of
load iterations; :func:`rhs_functions` makes each part a Function, so that the exact model's step can
end each load loop as soon as it has converged (``integrator.py``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import casadi as ca

from .layout import INPUTS, OUTPUTS, STATES, WHEELS, Layout, View
from .loads import (Geometry, chord_update, consistent_loads, converged_loads, newton_loads, newton_update,
                    wheel_loads)
from .model import ModelStructure
from .ops import EXACT, Exact, Smooth, sqrt0
from .steering import front_wheel_angles
from .surface import G_MPS2, gravity_vehicle_axes, roll_pitch
from .tire import TireForces, TireParams, acute_slip_angle, tire_forces

_WHEEL_KIN = ("cos_delta", "sin_delta", "cos_alpha", "sin_alpha", "alpha_acute_rad",
              "gx_tire", "gy_tire", "gz_tire")
KINEMATICS = Layout("kinematics", ("gx_mps2", "gy_mps2", "gz_mps2", "delta_lf_rad", "delta_rf_rad")
                    + tuple(f"{k}_{w}" for w in WHEELS for k in _WHEEL_KIN))
"""The load-independent quantities of one evaluation (gravity in vehicle axes, per wheel the steer
and slip-angle cosines and sines, the acute slip angles, gravity in tire axes)."""

_WHEEL_FORCES = ("fz_N", "fx_N", "fy_N", "skid_lat", "skid_long", "fx_vehicle_N", "fy_vehicle_N")
NEWTON_INVERSE = ("load_minv_xx", "load_minv_xy", "load_minv_yx", "load_minv_yy")
LOAD_SOLUTION = Layout("load solution", tuple(f"{k}_{w}" for w in WHEELS for k in _WHEEL_FORCES)
                       + ("load_residual_N", "load_fx_N", "load_fy_N", "load_gx_N", "load_gy_N") + NEWTON_INVERSE)
"""What the load loop hands on: per wheel the load, the tire-axis forces, the skid flags and the
vehicle-axis forces; the loop's residual ``|G(F) - F|`` (N), its iterate ``F`` (the force sums the
loads come from, N), ``G(F)`` (the sums of the forces at those loads, N) and the inverse of the
Newton matrix ``dG/dF - I`` at ``F`` (0 where no Newton iteration computed it)."""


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


def wheel_positions(P: View) -> dict[str, tuple[Any, Any]]:
    """Wheel centres (x forward, y right) relative to the CG, m."""
    a, b = P.a_m, P.b_m
    return {"lf": (a, -P.track_f_m / 2), "rf": (a, P.track_f_m / 2),
            "lr": (-b, -P.track_r_m / 2), "rr": (-b, P.track_r_m / 2)}


def kinematics(structure: ModelStructure, X: View, U: View, P: View) -> Any:
    """The load-independent part of an evaluation, a column in :data:`KINEMATICS` layout."""
    ops = model_ops(structure, P)
    if structure.sloped:
        gx, gy, gz = gravity_vehicle_axes(P.g1_mps2, P.g2_mps2, P.gn_mps2, X.psi_rad)
    else:  # a level structure's road has g1 = g2 = 0 (pack_params refuses anything else)
        gx, gy, gz = 0.0, 0.0, P.gn_mps2
    d_lf, d_rf = front_wheel_angles(U.steer_rad, P.a_m + P.b_m, P.track_f_m, P.ackermann)
    delta = {"lf": d_lf, "rf": d_rf, "lr": 0.0, "rr": 0.0}
    out: dict[str, Any] = {"gx_mps2": gx, "gy_mps2": gy, "gz_mps2": gz, "delta_lf_rad": d_lf, "delta_rf_rad": d_rf}
    for w, (xw, yw) in wheel_positions(P).items():
        vx, vy = X.u_mps - X.r_radps * yw, X.v_mps + X.r_radps * xw
        c, s = ca.cos(delta[w]), ca.sin(delta[w])
        vxt, vyt = vx * c + vy * s, -vx * s + vy * c
        cos_a, sin_a = ops.direction(vxt, vyt)
        values = (c, s, cos_a, sin_a, acute_slip_angle(ops, cos_a, sin_a),
                  gx * c + gy * s, -gx * s + gy * c, gz)
        out |= {f"{k}_{w}": v for k, v in zip(_WHEEL_KIN, values)}
    return KINEMATICS.pack(out)


def wheel_forces(structure: ModelStructure, U: View, P: View, K: View, w: str, fz: Any
                 ) -> tuple[TireForces, Any, Any]:
    """Wheel ``w``'s tire forces at load ``fz`` (N), and the force in vehicle axes (N)."""
    ops = model_ops(structure, P)
    rows = structure.rolloff_rows
    r_s = [P[f"rolloff_s_{k}"] for k in range(rows)]
    r_r = [P[f"rolloff_r_{k}"] for k in range(rows)]
    c, s = K[f"cos_delta_{w}"], K[f"sin_delta_{w}"]
    # the holding force of a braked wheel at rest (tire.holding_force), in the exact model only: the smooth
    # twin is frozen below its rest blend speed anyway, and the force's bump of width eps in the contact
    # speed would make the Hessian of a rest phase on a slope strongly indefinite
    holds = structure.sloped and not structure.smooth
    g_tire = (K[f"gx_tire_{w}"], K[f"gy_tire_{w}"], K[f"gz_tire_{w}"]) if holds else None
    tf = tire_forces(ops, tire_params(P, w), fz, K[f"cos_alpha_{w}"], K[f"sin_alpha_{w}"], U[f"brake_{w}"],
                     U[f"throttle_{w}"], r_s, r_r, g_tire, structure.antilock, K[f"alpha_acute_rad_{w}"])
    return tf, tf.fx * c - tf.fy * s, tf.fx * s + tf.fy * c


def geometry(P: View, K: View) -> Geometry:
    return Geometry(P.mass_kg, K.gz_mps2, P.a_m, P.b_m, P.h_m, P.track_f_m, P.track_r_m, P.roll_couple_f)


def cold_guess(X: View, P: View, K: View) -> tuple[Any, Any]:
    """Start of the load loop (tire-force sums, N): gravity balanced, plus the lateral force of a
    quasi-steady turn (``v' = 0`` in the equations of motion: ``sum F_y = m (u r - g_y)``)."""
    m = P.mass_kg
    return -m * K.gx_mps2, m * (X.u_mps * X.r_radps - K.gy_mps2)


def _solution(loads: tuple[Any, ...], per_tire: dict[str, tuple[TireForces, Any, Any]], iterate: tuple[Any, Any],
              inverse: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0)) -> Any:
    """The :data:`LOAD_SOLUTION` of loads computed from the force sums ``iterate`` and the tire forces
    ``per_tire`` at them; the residual is ``|G(F) - F|``."""
    gx, gy = sum(o[1] for o in per_tire.values()), sum(o[2] for o in per_tire.values())
    out: dict[str, Any] = {"load_residual_N": sqrt0((gx - iterate[0]) ** 2 + (gy - iterate[1]) ** 2),
                           "load_fx_N": iterate[0], "load_fy_N": iterate[1], "load_gx_N": gx, "load_gy_N": gy}
    out |= dict(zip(NEWTON_INVERSE, inverse))
    for w, fz in zip(WHEELS, loads):
        tf, fxv, fyv = per_tire[w]
        out |= {f"fz_N_{w}": fz, f"fx_N_{w}": tf.fx, f"fy_N_{w}": tf.fy, f"skid_lat_{w}": tf.skid_lat,
                f"skid_long_{w}": tf.skid_long, f"fx_vehicle_N_{w}": fxv, f"fy_vehicle_N_{w}": fyv}
    return LOAD_SOLUTION.pack(out)


def load_newton_iteration(structure: ModelStructure, U: View, P: View, K: View, fx: Any, fy: Any
                          ) -> tuple[Any, Any, Any]:
    """The loop's state at the force sums ``F = (fx, fy)`` (a :data:`LOAD_SOLUTION` column: the loads
    from ``F``, the forces at those loads, ``|G(F) - F|``, the Newton matrix's inverse) and the
    Newton iterate ``F_next``."""
    fx_next, fy_next, _, _, inv = newton_update(
        geometry(P, K), lambda i, fz: wheel_forces(structure, U, P, K, WHEELS[i], fz)[1:], fx, fy)
    return load_solution_at(structure, U, P, K, fx, fy, inv), fx_next, fy_next


def load_chord_iteration(structure: ModelStructure, U: View, P: View, K: View, fx: Any, fy: Any,
                         inverse: tuple[Any, ...]) -> tuple[Any, Any, Any]:
    """As :func:`load_newton_iteration`, but the update uses ``inverse``, the Newton matrix's inverse
    from a nearby point (:func:`~edsvs_opt.loads.chord_update`): the forces only, no derivatives."""
    sol = load_solution_at(structure, U, P, K, fx, fy, inverse)
    S = LOAD_SOLUTION.view(sol)
    return (sol, *chord_update(fx, fy, S.load_gx_N, S.load_gy_N, inverse))


def load_solution_at(structure: ModelStructure, U: View, P: View, K: View, fx: Any, fy: Any,
                     inverse: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0)) -> Any:
    """The :data:`LOAD_SOLUTION` at the iterate ``F = (fx, fy)``, without an update."""
    loads = wheel_loads(geometry(P, K), fx, fy)
    per_tire = {w: wheel_forces(structure, U, P, K, w, fz) for w, fz in zip(WHEELS, loads)}
    return _solution(loads, per_tire, (fx, fy), inverse)


def motion(structure: ModelStructure, X: View, P: View, K: View, S: View) -> tuple[Any, Any]:
    """State derivative and outputs (:data:`STATES`, :data:`OUTPUTS`) from the kinematics ``K`` and the
    load solution ``S``."""
    ops = model_ops(structure, P)
    m, izz, a, b = P.mass_kg, P.izz_kgm2, P.a_m, P.b_m
    pos = wheel_positions(P)
    fx_sum = sum(S[f"fx_vehicle_N_{w}"] for w in WHEELS)
    fy_sum = sum(S[f"fy_vehicle_N_{w}"] for w in WHEELS)
    mz = sum(pos[w][0] * S[f"fy_vehicle_N_{w}"] - pos[w][1] * S[f"fx_vehicle_N_{w}"] for w in WHEELS)
    gx, gy, gz = K.gx_mps2, K.gy_mps2, K.gz_mps2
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

    roll, pitch = roll_pitch(gx, gy, gz) if structure.sloped else (0.0, 0.0)
    y: dict[str, Any] = {
        "speed_mps": speed, "beta_rad": ca.atan2(X.v_mps, X.u_mps), "ax_mps2": ax, "ay_mps2": ay,
        "yaw_accel_radps2": r_dot, "roll_rad": roll, "pitch_rad": pitch,
        "fz_total_N": sum(S[f"fz_N_{w}"] for w in WHEELS), "load_residual_g": S.load_residual_N / (m * G_MPS2),
        "fx_tires_N": fx_sum, "fy_tires_N": fy_sum, "load_fx_N": S.load_fx_N, "load_fy_N": S.load_fy_N,
    }
    for w in WHEELS:
        eta_a = P[f"eta_a_{w}"]
        y |= {f"fz_{w}_N": S[f"fz_N_{w}"], f"fx_{w}_N": S[f"fx_N_{w}"], f"fy_{w}_N": S[f"fy_N_{w}"],
              f"alpha_{w}_rad": ops.full_angle(K[f"sin_alpha_{w}"], K[f"cos_alpha_{w}"], K[f"alpha_acute_rad_{w}"]),
              f"delta_{w}_rad": K[f"delta_{w}_rad"] if w in ("lf", "rf") else 0.0,
              f"skid_lat_{w}": S[f"skid_lat_{w}"], f"skid_long_{w}": S[f"skid_long_{w}"],
              f"mark_{w}": ops.max(S[f"skid_lat_{w}"], S[f"skid_long_{w}"] * ops.indicator(1 - eta_a - 1e-9))}
    return xdot, OUTPUTS.pack(y)


def rhs(structure: ModelStructure, x: Any, u: Any, p: Any, guess: tuple[Any, Any] | None = None,
        iterations: int | None = None, outputs: Layout = OUTPUTS) -> tuple[Any, Any]:
    """State derivative and output vector at ``(x, u, p)``, the load loop run a fixed number of times.

    Parameters
    ----------
    structure : ModelStructure
        Exact or smooth, rolloff rows, load iterations.
    x, u, p : SX/MX/DM column vectors
        In the layouts :data:`STATES`, :data:`INPUTS` and ``structure.params()``.
    guess : (fx, fy), optional
        Start of the load iteration (tire-force sums, N); default :func:`cold_guess`.
    iterations : int, optional
        Load iterations; default ``structure.load_iterations``.
    outputs : Layout
        The outputs to return: :data:`OUTPUTS` (default) or a layout of some of its fields.

    Returns
    -------
    xdot, y : column vectors in :data:`STATES` and ``outputs`` layout (SI).
    """
    X, U, P = STATES.view(x), INPUTS.view(u), structure.params().view(p)
    K = KINEMATICS.view(kinematics(structure, X, U, P))
    geo = geometry(P, K)

    def forces_at(loads: tuple[Any, ...]) -> tuple[Any, Any, Any]:
        out = {w: wheel_forces(structure, U, P, K, w, fz) for w, fz in zip(WHEELS, loads)}
        return sum(o[1] for o in out.values()), sum(o[2] for o in out.values()), out

    fx0, fy0 = guess if guess is not None else cold_guess(X, P, K)
    k = iterations or structure.load_iterations
    if structure.load_solver == "newton":
        loads, per_tire, _, iterate = newton_loads(
            geo, forces_at, fx0, fy0, k, lambda i, fz: wheel_forces(structure, U, P, K, WHEELS[i], fz)[1:])
    else:
        loads, per_tire, _, iterate = consistent_loads(geo, forces_at, fx0, fy0, k)
    S = LOAD_SOLUTION.view(_solution(loads, per_tire, iterate))
    xdot, y = motion(structure, X, P, K, S)
    return xdot, _select(y, outputs, S)


def _select(y: Any, outputs: Layout, S: View) -> Any:
    """The ``outputs`` fields of an :data:`OUTPUTS` column ``y``; a field that is no output is taken
    from the load solution ``S`` (what a corrector stage's loop starts from)."""
    if outputs is OUTPUTS:
        return y
    return ca.vertcat(*[y[OUTPUTS.index(f)] if f in OUTPUTS else S[f] for f in outputs.fields])


@lru_cache(maxsize=None)
def rhs_functions(structure: ModelStructure, outputs: Layout = OUTPUTS
                  ) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function]:
    """The parts of :func:`rhs` as SX Functions, for a load loop that stops when it has converged.

    ``kinematics(x, u, p) -> (k, F0)``: the :data:`KINEMATICS` column and the cold start;
    ``load_iteration(k, u, p, F) -> (solution, F_next)``: :func:`load_newton_iteration`;
    ``load_chord(k, u, p, F, inverse) -> (solution, F_next)``: :func:`load_chord_iteration`;
    ``motion(x, p, k, solution) -> (xdot, y)``: :func:`motion`, ``y`` in ``outputs`` layout (fields
    that are no output come from the solution).
    """
    x, u, p = STATES.sym(), INPUTS.sym(), structure.params().sym()
    k, sol, F, inv = KINEMATICS.sym(), LOAD_SOLUTION.sym(), ca.SX.sym("F", 2), ca.SX.sym("inverse", 4)
    X, U, P, K = STATES.view(x), INPUTS.view(u), structure.params().view(p), KINEMATICS.view(k)
    k_expr = kinematics(structure, X, U, P)
    kin = ca.Function("kinematics", [x, u, p], ca.cse([k_expr, ca.vertcat(*cold_guess(X, P, KINEMATICS.view(k_expr)))]),
                      ["x", "u", "p"], ["k", "F0"])
    s, fxn, fyn = load_newton_iteration(structure, U, P, K, F[0], F[1])
    it = ca.Function("load_iteration", [k, u, p, F], ca.cse([s, ca.vertcat(fxn, fyn)]),
                     ["k", "u", "p", "F"], ["solution", "F_next"])
    s, fxn, fyn = load_chord_iteration(structure, U, P, K, F[0], F[1], tuple(inv[i] for i in range(4)))
    chord = ca.Function("load_chord", [k, u, p, F, inv], ca.cse([s, ca.vertcat(fxn, fyn)]),
                        ["k", "u", "p", "F", "inverse"], ["solution", "F_next"])
    S = LOAD_SOLUTION.view(sol)
    xdot, y = motion(structure, X, P, K, S)
    mo = ca.Function("motion", [x, p, k, sol], ca.cse([xdot, _select(y, outputs, S)]), ["x", "p", "k", "solution"],
                     ["xdot", "y"])
    return kin, it, chord, mo


def rhs_converged(structure: ModelStructure, x: Any, u: Any, p: Any, guess: tuple[Any, Any] | None = None,
                  iterations: int | None = None, outputs: Layout = OUTPUTS, inverse: Any = None
                  ) -> tuple[Any, Any]:
    """:func:`rhs` with a load loop that stops at ``structure.load_tolerance_g`` (MX arguments).

    The first iteration is a Newton iteration, or with ``inverse`` (the Newton matrix's inverse from
    a nearby point: the corrector stage takes the predictor's) a chord iteration, which needs the
    forces but not their derivatives. Each further Newton iteration runs only while the residual is
    above the tolerance (a short-circuiting ``Function.if_else``, so a converged stage costs nothing
    more), at most ``iterations`` (default ``structure.load_iterations``) of them after a Newton
    start, one more after a chord start (where the forces jump, at a lock-up, the chord's Jacobian is
    off and its step gains little).
    """
    kin, it, chord, mo = rhs_functions(structure, outputs)
    P = structure.params().view(p)
    k, F0 = kin(x, u, p)
    F = ca.vertcat(*guess) if guess is not None else F0
    sol, F = it(k, u, p, F) if inverse is None else chord(k, u, p, F, inverse)
    tol = structure.load_tolerance_g * G_MPS2 * P.mass_kg
    sol = converged_loads(it, [k, u, p], sol, F, tol, LOAD_SOLUTION.index("load_residual_N"),
                          (iterations or structure.load_iterations) + (inverse is not None))
    return mo(x, p, k, sol)


def outputs_at_iterate(structure: ModelStructure) -> ca.Function:
    """``outputs_at(x, u, p, F) -> (xdot, y)``: :func:`rhs` at the load loop's final iterate ``F``
    (the ``load_fx_N``, ``load_fy_N`` outputs), so without the loop: the outputs a step found, at
    about a fifth of the cost of solving for them again."""
    x, u, p, F = STATES.sym(), INPUTS.sym(), structure.params().sym(), ca.SX.sym("F", 2)
    X, U, P = STATES.view(x), INPUTS.view(u), structure.params().view(p)
    K = KINEMATICS.view(kinematics(structure, X, U, P))
    xdot, y = motion(structure, X, P, K, LOAD_SOLUTION.view(load_solution_at(structure, U, P, K, F[0], F[1])))
    return ca.Function("outputs_at", [x, u, p, F], ca.cse([xdot, y]), ["x", "u", "p", "F"], ["xdot", "y"])

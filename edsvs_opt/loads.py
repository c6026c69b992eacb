"""Quasi-static wheel loads, driven by the tire forces, and the load -> force -> load loop.

The tire forces act at the ground, ``h`` below the CG; gravity and the d'Alembert force act at the CG.
Moments about the CG give (x forward, y right, tire-force sums ``F_x``, ``F_y`` in vehicle axes)::

    front axle  = (m g_z b - h F_x) / L        rear axle = (m g_z a + h F_x) / L
    left  wheel = axle / 2 + rho h F_y / t     right wheel = axle / 2 - rho h F_y / t

with ``rho`` the axle's share of the roll couple (front ``rho_f``, rear ``1 - rho_f``). Because the
transfer follows the *tire* forces (acceleration minus gravity's in-plane part), a car parked on a
grade loads its downhill axle and a car on a cross-slope its downhill side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca

from .ops import sqrt0


@dataclass(frozen=True)
class Geometry:
    """Symbols or numbers: mass (kg), g_z (m/s^2), a, b, h, tracks (m), front roll-couple share."""

    mass: Any
    g_z: Any
    a: Any
    b: Any
    h: Any
    track_f: Any
    track_r: Any
    roll_couple_f: Any


def wheel_loads(geo: Geometry, fx_sum: Any, fy_sum: Any) -> tuple[Any, Any, Any, Any]:
    """Loads on LF, RF, LR, RR (N) for tire-force sums ``fx_sum``, ``fy_sum`` (N, vehicle axes)."""
    L = geo.a + geo.b
    # coefficients first: they hold no force, so a load iteration costs multiplications only
    k_x = geo.h / L
    front = geo.mass * geo.g_z * (geo.b / L) - k_x * fx_sum
    rear = geo.mass * geo.g_z * (geo.a / L) + k_x * fx_sum
    d_f = (geo.roll_couple_f * geo.h / geo.track_f) * fy_sum
    d_r = ((1 - geo.roll_couple_f) * geo.h / geo.track_r) * fy_sum
    return front / 2 + d_f, front / 2 - d_f, rear / 2 + d_r, rear / 2 - d_r


def consistent_loads(
    geo: Geometry,
    forces_at: Callable[[tuple[Any, Any, Any, Any]], tuple[Any, Any, Any]],
    fx0: Any,
    fy0: Any,
    iterations: int,
) -> tuple[tuple[Any, Any, Any, Any], Any, Any, tuple[Any, Any]]:
    """Solve loads = wheel_loads(forces(loads)) by a fixed number of fixed-point sweeps.

    ``forces_at(loads)`` returns ``(fx_sum, fy_sum, payload)``. Starting from ``(fx0, fy0)`` each sweep
    computes loads from the current force sums and forces from those loads. Returns the last loads,
    the payload computed from them, the residual ``|F_k - F_{k-1}|`` (N) of the last sweep and the
    force sums ``F_{k-1}`` those loads were computed from.
    The map is a strong contraction (its gain is of order ``h/L`` times the spread of the tires'
    force-per-load slopes), so a few sweeps reach 1e-6 g; ``tests/test_loads.py`` measures it.
    """
    if iterations < 1:
        raise ValueError(f"load iterations must be >= 1, got {iterations}")
    fx, fy = fx0, fy0
    for _ in range(iterations):
        loads = wheel_loads(geo, fx, fy)
        fx_new, fy_new, payload = forces_at(loads)
        residual = sqrt0((fx_new - fx) ** 2 + (fy_new - fy) ** 2)
        iterate = (fx, fy)
        fx, fy = fx_new, fy_new
    return loads, payload, residual, iterate


def newton_update(
    geo: Geometry, wheel_forces: Callable[[int, Any], tuple[Any, Any]], fx: Any, fy: Any
) -> tuple[Any, Any, Any, Any, tuple[Any, Any, Any, Any]]:
    """One Newton iteration of the load loop at the force sums ``F = (fx, fy)`` (N).

    With ``G(F) = forces(wheel_loads(F))`` the loop is ``G(F) = F``; the iteration solves the 2x2
    system ``(dG/dF - I) dF = F - G(F)``. ``wheel_forces(i, fz_i)`` gives wheel ``i``'s force in vehicle
    axes from its own load only, so ``dG/dF = sum_i (dF_i/dFz_i) (dFz_i/dF)`` needs one derivative
    direction per wheel (the load map is linear), half the work of differentiating ``G`` directly.
    Returns ``(fx_next, fy_next, G_x(F), G_y(F), M)`` with ``M`` the inverse of ``dG/dF - I``
    (row-major), for :func:`chord_update`.
    """
    F = ca.SX.sym("F", 2)
    dload_dF = ca.jacobian(ca.vertcat(*wheel_loads(geo, F[0], F[1])), F)  # 4x2, constant in F
    z = ca.SX.sym("fz", 4)
    per_wheel = [wheel_forces(i, z[i]) for i in range(4)]
    fw = ca.vertcat(*[ca.vertcat(*f) for f in per_wheel])  # 8: (fx_i, fy_i) per wheel
    dfw = ca.vertcat(*[ca.jacobian(ca.vertcat(*per_wheel[i]), z[i]) for i in range(4)])  # 8x1
    loads = ca.vertcat(*wheel_loads(geo, fx, fy))
    g, dg = ca.substitute([fw, dfw], [z], [loads])
    gx = g[0] + g[2] + g[4] + g[6]
    gy = g[1] + g[3] + g[5] + g[7]
    dL = ca.substitute(dload_dF, F, ca.vertcat(fx, fy))
    j = [[sum(dg[2 * i + r] * dL[i, c] for i in range(4)) for c in range(2)] for r in range(2)]
    r0, r1 = gx - fx, gy - fy
    a, b, c, d = j[0][0] - 1, j[0][1], j[1][0], j[1][1] - 1
    det = a * d - b * c
    inv = (d / det, -b / det, -c / det, a / det)
    return fx - (d * r0 - b * r1) / det, fy - (-c * r0 + a * r1) / det, gx, gy, inv


def chord_update(fx: Any, fy: Any, gx: Any, gy: Any, inv: tuple[Any, Any, Any, Any]) -> tuple[Any, Any]:
    """A chord (simplified Newton) iteration: the Newton update from ``F`` with ``G(F) = (gx, gy)``,
    using ``inv``, the inverse of ``dG/dF - I`` from a nearby point (:func:`newton_update`)."""
    r0, r1 = gx - fx, gy - fy
    return fx - (inv[0] * r0 + inv[1] * r1), fy - (inv[2] * r0 + inv[3] * r1)


def newton_loads(
    geo: Geometry,
    forces_at: Callable[[tuple[Any, Any, Any, Any]], tuple[Any, Any, Any]],
    fx0: Any,
    fy0: Any,
    iterations: int,
    wheel_forces: Callable[[int, Any], tuple[Any, Any]] | None = None,
) -> tuple[tuple[Any, Any, Any, Any], Any, Any, tuple[Any, Any]]:
    """Solve the load -> force loop by ``iterations`` Newton iterations (:func:`newton_update`) on the
    two force sums (same returns as :func:`consistent_loads`: the loads, the payload, the residual
    ``|G(F) - F|`` and the last iterate ``F``).

    Newton converges quadratically: three iterations bring the examples' worst residual below 1e-6 g.
    """
    if iterations < 1:
        raise ValueError(f"load iterations must be >= 1, got {iterations}")
    fx, fy = fx0, fy0
    for _ in range(iterations):
        fx, fy, *_ = newton_update(geo, wheel_forces, fx, fy)
    loads = wheel_loads(geo, fx, fy)
    fx_new, fy_new, payload = forces_at(loads)
    return loads, payload, sqrt0((fx_new - fx) ** 2 + (fy_new - fy) ** 2), (fx, fy)


def converged_loads(iteration: ca.Function, data: list[Any], sol: Any, F: Any, tol: Any, residual_index: int,
                    max_more: int) -> Any:
    """Continue a load loop whose last solution is ``sol`` and next iterate ``F``:
    ``(solution, F_next) = iteration(*data, F)`` while the solution's residual (row
    ``residual_index``) is above ``tol``, at most ``max_more`` times (MX).

    Every iteration is a short-circuiting ``Function.if_else``: once converged the remaining ones
    only pass the solution on. Returns the last solution.
    """
    # both branches take (data..., F, solution): "again" iterates from F, "done" passes both on
    a = [ca.SX.sym(f"a{i}", iteration.sparsity_in(i)) for i in range(len(data))]
    a_F = ca.SX.sym("F", iteration.sparsity_in(len(data)))
    a_sol = ca.SX.sym("solution", iteration.sparsity_out(0))
    again = ca.Function("load_again", [*a, a_F, a_sol], iteration(*a, a_F))
    done = ca.Function("load_done", [*a, a_F, a_sol], [a_sol, a_F])
    step = ca.Function.if_else("load_iteration_if", again, done)
    for _ in range(max_more):
        sol, F = step(sol[residual_index] > tol, *data, F, sol)
    return sol

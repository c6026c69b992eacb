"""The predictor-corrector integrator: Heun's method, one step Function for every use.

EDSVS integrates with a predictor-corrector method. Here it is Heun's method (an explicit Euler
predictor and one trapezoidal corrector, PECE), second order, at the user's fixed timestep::

    k1 = f(x_n, u_n)
    x_p = x_n + dt k1                     (predict)
    k2 = f(x_p, u_{n+1})                  (evaluate at the prediction)
    x_{n+1} = x_n + dt/2 (k1 + k2)        (correct)

The inputs are linear over the step (``u_n`` at its start, ``u_{n+1}`` at its end), so the same step
serves a time-indexed driver table, a reconstruction's piecewise-linear controls and, with the inputs
read from a table at the state's travelled distance, a distance-indexed driver table.

:func:`step_function` builds ``F(x, u0, u1, p, dt) -> (x_next, y)``, ``y`` the outputs at the step's
start; ``F.mapaccum`` simulates and ``F.map`` gives shooting gaps.
"""

from __future__ import annotations

from typing import Any, Callable

import casadi as ca

from .dynamics import rhs
from .layout import INPUTS, OUTPUTS, STATES
from .model import ModelStructure
from .ops import EXACT
from .tables import lerp_table

ORDER = 2
"""Global order of accuracy of Heun's method."""


def heun(
    f: Callable[[Any, Any, Any], tuple[Any, Any]],
    x: Any,
    inputs_at: Callable[[Any, int], Any],
    dt: Any,
) -> tuple[Any, Any]:
    """One Heun step. ``inputs_at(state, stage)`` gives the inputs at a stage (0: start, 1: end);
    ``f(x, u, y_predictor)`` gets the predictor stage's outputs at the corrector (None before).

    Returns the next state and the outputs at the step's start, whose ``load_residual_g`` is the
    larger of the two stages' load-loop residuals (the step's loads are consistent to that)."""
    k1, y = f(x, inputs_at(x, 0), None)
    xp = x + dt * k1
    k2, y2 = f(xp, inputs_at(xp, 1), y)
    r = OUTPUTS.index("load_residual_g")
    y = ca.vertcat(y[:r], ca.fmax(y[r], y2[r]), y[r + 1:])
    return x + 0.5 * dt * (k1 + k2), y


def model_rhs(structure: ModelStructure, p: Any) -> Callable[[Any, Any, Any], tuple[Any, Any]]:
    """The right-hand side for :func:`heun`: the corrector's load loop starts from the predictor's
    converged tire-force sums and runs ``structure.corrector_iterations`` iterations."""

    def f(x: Any, u: Any, y_pred: Any) -> tuple[Any, Any]:
        if y_pred is None:
            return rhs(structure, x, u, p)
        Y = OUTPUTS.view(y_pred)
        return rhs(structure, x, u, p, (Y.fx_tires_N, Y.fy_tires_N), structure.corrector_iterations)

    return f


def step_function(structure: ModelStructure) -> ca.Function:
    """``step(x, u0, u1, p, dt) -> (x_next, y)``: one Heun step with inputs linear over it."""
    x = STATES.sym()
    u0 = ca.SX.sym("u0", len(INPUTS))
    u1 = ca.SX.sym("u1", len(INPUTS))
    p = structure.params().sym()
    dt = ca.SX.sym("dt")
    xn, y = heun(model_rhs(structure, p), x, lambda _x, k: (u0, u1)[k], dt)
    return ca.Function("step", [x, u0, u1, p, dt], [xn, y], ["x", "u0", "u1", "p", "dt"], ["x_next", "y"])


def distance_step_function(structure: ModelStructure, rows: int) -> ca.Function:
    """``step_s(x, table, p, dt) -> (x_next, y)``: inputs read at the travelled distance ``s_m``.

    ``table`` holds the distance breakpoints (``rows``) followed by one column of ``rows`` values per
    input (column-major, :data:`INPUTS` order), linearly interpolated with end values held.
    """
    x, p, dt = STATES.sym(), structure.params().sym(), ca.SX.sym("dt")
    table = ca.SX.sym("table", rows * (1 + len(INPUTS)))
    s_break = [table[k] for k in range(rows)]

    def inputs_at(xx: Any, _stage: int) -> Any:
        s = STATES.view(xx).s_m
        cols = [lerp_table(EXACT, s, s_break, [table[rows * (1 + j) + k] for k in range(rows)])
                for j in range(len(INPUTS))]
        return ca.vertcat(*cols)

    xn, y = heun(model_rhs(structure, p), x, inputs_at, dt)
    return ca.Function("step_s", [x, table, p, dt], [xn, y], ["x", "table", "p", "dt"], ["x_next", "y"])


def outputs_function(structure: ModelStructure) -> ca.Function:
    """``outputs(x, u, p) -> (xdot, y)``: the right-hand side and outputs at one point."""
    x, u, p = STATES.sym(), INPUTS.sym(), structure.params().sym()
    xdot, y = rhs(structure, x, u, p)
    return ca.Function("outputs", [x, u, p], [xdot, y], ["x", "u", "p"], ["xdot", "y"])


__all__ = ["ORDER", "heun", "step_function", "distance_step_function", "outputs_function", "OUTPUTS"]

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

from .dynamics import NEWTON_INVERSE, rhs, rhs_converged
from .layout import INPUTS, OUTPUTS, STATES, STEP_OUTPUTS, Layout
from .model import ModelStructure
from .ops import EXACT
from .tables import lerp_table

ORDER = 2
"""Global order of accuracy of Heun's method."""

STAGE_OUTPUTS = Layout("stage output", STEP_OUTPUTS.fields + ("fx_tires_N", "fy_tires_N") + NEWTON_INVERSE)
"""What one stage hands on: the step's outputs, and what the corrector's load loop starts from: the
predictor's tire-force sums and (with a load tolerance) its Newton matrix's inverse."""


def heun(
    f: Callable[[Any, Any, Any], tuple[Any, Any]],
    x: Any,
    inputs_at: Callable[[Any, int], Any],
    dt: Any,
) -> tuple[Any, Any]:
    """One Heun step. ``inputs_at(state, stage)`` gives the inputs at a stage (0: start, 1: end);
    ``f(x, u, y_predictor)`` returns the state derivative and :data:`STAGE_OUTPUTS`, and gets the
    predictor stage's outputs at the corrector (None before).

    Returns the next state and the :data:`STEP_OUTPUTS` at the step's start, whose
    ``load_residual_g`` is the larger of the two stages' load-loop residuals (the step's loads are
    consistent to that)."""
    k1, y = f(x, inputs_at(x, 0), None)
    xp = x + dt * k1
    k2, y2 = f(xp, inputs_at(xp, 1), y)
    Y, Y2 = STAGE_OUTPUTS.view(y), STAGE_OUTPUTS.view(y2)
    y_step = STEP_OUTPUTS.pack({n: ca.fmax(Y[n], Y2[n]) if n == "load_residual_g" else Y[n]
                               for n in STEP_OUTPUTS.fields})
    return x + 0.5 * dt * (k1 + k2), y_step


def model_rhs(structure: ModelStructure, p: Any) -> Callable[[Any, Any, Any], tuple[Any, Any]]:
    """The right-hand side for :func:`heun`: the corrector's load loop starts from the predictor's
    converged tire-force sums and runs ``structure.corrector_iterations`` Newton iterations. With a
    load tolerance (:func:`~edsvs_opt.dynamics.rhs_converged`, on MX arguments) each loop stops once
    converged, and the corrector's first iteration is a chord iteration with the predictor's Newton
    matrix."""
    converged = structure.load_tolerance_g > 0

    def f(x: Any, u: Any, y_pred: Any) -> tuple[Any, Any]:
        if y_pred is None:
            return (rhs_converged if converged else rhs)(structure, x, u, p, outputs=STAGE_OUTPUTS)
        Y = STAGE_OUTPUTS.view(y_pred)
        guess = (Y.fx_tires_N, Y.fy_tires_N)
        if converged:  # a chord iteration with the predictor's Newton matrix first
            return rhs_converged(structure, x, u, p, guess, structure.corrector_iterations, STAGE_OUTPUTS,
                                 ca.vertcat(*[Y[f] for f in NEWTON_INVERSE]))
        return rhs(structure, x, u, p, guess, structure.corrector_iterations, outputs=STAGE_OUTPUTS)

    return f


def _sym(structure: ModelStructure) -> type:
    """The symbol type of a structure's Functions: MX for an early-stopping load loop, else SX."""
    return ca.MX if structure.load_tolerance_g > 0 else ca.SX


def step_function(structure: ModelStructure) -> ca.Function:
    """``step(x, u0, u1, p, dt) -> (x_next, y)``: one Heun step with inputs linear over it, ``y`` the
    :data:`STEP_OUTPUTS` at its start."""
    kind = _sym(structure)
    x = STATES.sym(kind)
    u0 = kind.sym("u0", len(INPUTS))
    u1 = kind.sym("u1", len(INPUTS))
    p = structure.params().sym(kind)
    dt = kind.sym("dt")
    xn, y = heun(model_rhs(structure, p), x, lambda _x, k: (u0, u1)[k], dt)
    return ca.Function("step", [x, u0, u1, p, dt], [xn, y], ["x", "u0", "u1", "p", "dt"], ["x_next", "y"])


def distance_step_function(structure: ModelStructure, rows: int) -> ca.Function:
    """``step_s(x, table, p, dt) -> (x_next, y)``: inputs read at the travelled distance ``s_m``.

    ``table`` holds the distance breakpoints (``rows``) followed by one column of ``rows`` values per
    input (column-major, :data:`INPUTS` order), linearly interpolated with end values held.
    """
    kind = _sym(structure)
    x, p, dt = STATES.sym(kind), structure.params().sym(kind), kind.sym("dt")
    table = kind.sym("table", rows * (1 + len(INPUTS)))
    s_sym, t_sym = ca.SX.sym("s"), ca.SX.sym("table", rows * (1 + len(INPUTS)))
    lookup = ca.Function("inputs_at_distance", [s_sym, t_sym], [ca.vertcat(*[
        lerp_table(EXACT, s_sym, [t_sym[k] for k in range(rows)], [t_sym[rows * (1 + j) + k] for k in range(rows)])
        for j in range(len(INPUTS))])])

    def inputs_at(xx: Any, _stage: int) -> Any:
        return lookup(STATES.view(xx).s_m, table)

    xn, y = heun(model_rhs(structure, p), x, inputs_at, dt)
    return ca.Function("step_s", [x, table, p, dt], [xn, y], ["x", "table", "p", "dt"], ["x_next", "y"])


def outputs_function(structure: ModelStructure) -> ca.Function:
    """``outputs(x, u, p) -> (xdot, y)``: the right-hand side and outputs at one point."""
    kind = _sym(structure)
    x, u, p = STATES.sym(kind), INPUTS.sym(kind), structure.params().sym(kind)
    xdot, y = (rhs_converged if kind is ca.MX else rhs)(structure, x, u, p)
    return ca.Function("outputs", [x, u, p], [xdot, y], ["x", "u", "p"], ["xdot", "y"])


__all__ = ["ORDER", "STAGE_OUTPUTS", "STEP_OUTPUTS", "heun", "step_function", "distance_step_function", "outputs_function", "OUTPUTS"]

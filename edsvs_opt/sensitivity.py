"""Sensitivities of a forward run's outcomes to its parameters, by CasADi's AD through the step.

The nominal run (:func:`edsvs_opt.simulate`) fixes the number of steps ``N`` to its termination
event and the step of its peak lateral acceleration. The outcomes are then a Function of the
parameters ``theta`` (the :mod:`edsvs_opt.paths` named in ``wrt``): the step Function, accumulated
over ``N`` steps (``mapaccum``), from the initial state, inputs and parameter vector that the
problem with ``theta`` packs to. Those are affine in every accepted path (a path's
:attr:`~edsvs_opt.paths.ParameterPath.linear`), so their tangents are exact differences of packings
and the derivatives are those of the model, in forward or reverse mode.

For a run that ends at rest the outcomes are those where the velocity reaches zero (the last state
extrapolated under its deceleration); for a lift-off or the roll limit, those where the event's
margin (the wheel load, the angle's) crosses zero, interpolated over the last step; so the end's own
shift with the parameters is in the derivatives, and ``termination_time_s`` is an outcome too. The
peak lateral acceleration is differentiated at its step (the derivative of a maximum where it is
attained once).

The step is the exact model with every load loop at its full iteration count (an SX Function, the
same code as the early-stopping step that :func:`~edsvs_opt.simulate` runs; trajectories agree to
2e-10 m), so its derivatives are those of a smooth map of the parameters between branch switches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .errors import InputError
from .integrator import distance_step_function, step_function
from .layout import INPUTS, STATES, STEP_OUTPUTS
from .model import ModelStructure
from .ops import sqrt0
from .paths import ParameterPath, parameter_path
from .problem import Problem
from .simulate import model_structure, problem_params, simulate
from .surface import G_MPS2

OUTCOMES: dict[str, tuple[str, str]] = {
    "final_state.x_m": ("m", "final (rest) position x"),
    "final_state.y_m": ("m", "final (rest) position y"),
    "final_state.heading_deg": ("deg", "final (rest) heading"),
    "travel_distance_m": ("m", "distance travelled by the CG"),
    "max_lateral_accel_g": ("g", "peak lateral acceleration"),
    "termination_time_s": ("s", "time of the run's end (its stop, lift-off or roll limit)"),
}
"""Outcomes (named as in ``summary.json`` and a sweep's table) and their units."""

DEFAULT_OUTCOMES = tuple(OUTCOMES)
DEFAULT_WRT = ("surface.friction_factor", "vehicle.mass", "vehicle.cg_height", "vehicle.tires.*.mu_peak",
               "vehicle.tires.*.cornering_stiffness", "initial.speed")
MODES = ("reverse", "forward")


@dataclass(frozen=True)
class OutcomeFunction:
    """The outcomes as a CasADi Function of the parameters, about a nominal run.

    Attributes
    ----------
    f : casadi.Function
        ``theta (n) -> outcomes (m)``, SI values of :attr:`paths`, outcomes in :attr:`outcomes` order
        (units of :data:`OUTCOMES`).
    theta0 : ndarray
        The nominal parameter values (SI).
    steps : int
        The nominal run's step count ``N``.
    nominal_summary : dict
        The nominal run's ``summary.json``.
    """

    f: ca.Function
    paths: tuple[ParameterPath, ...]
    outcomes: tuple[str, ...]
    theta0: np.ndarray
    steps: int
    nominal_summary: dict

    def values(self, theta: np.ndarray | None = None) -> np.ndarray:
        """The outcomes at ``theta`` (default the nominal values), with ``N`` held."""
        return np.array(self.f(self.theta0 if theta is None else theta)).ravel()

    def jacobian(self, mode: str = "reverse", theta: np.ndarray | None = None) -> np.ndarray:
        """``d outcomes / d theta`` (outcomes x parameters) by forward or reverse AD."""
        if mode not in MODES:
            raise InputError(f"mode = {mode!r}: expected one of {', '.join(MODES)}", field="mode")
        th = self.theta0 if theta is None else np.asarray(theta, float)
        y = self.f(th)
        n, m = len(self.paths), len(self.outcomes)
        if mode == "forward":
            return np.array(self.f.forward(n)(th, y, np.eye(n)))
        return np.array(self.f.reverse(m)(th, y, np.eye(m))).T


def _tangent(path: ParameterPath, problem: Problem, pack: Any, theta0: float) -> list[np.ndarray]:
    """Derivatives of the packed arrays with respect to the path's value (a tire group's common
    shift): an exact difference, as the packing is affine in it (forward, or backward where a
    larger value is refused)."""
    step = 1e-3 * max(abs(theta0), 1.0)
    base = pack(problem)
    for h in (step, -step):
        try:
            moved = pack(path.shift(problem, h))
        except InputError:
            continue
        return [(a - b) / h for a, b in zip(moved, base)]
    raise InputError(f"{path.path}: no neighbouring value is valid for this problem, so no derivative",
                     field=path.path)


@lru_cache(maxsize=8)
def _accumulated(structure: ModelStructure, steps: int, distance_rows: int) -> ca.Function:
    step = distance_step_function(structure, distance_rows) if distance_rows else step_function(structure)
    return step.mapaccum("sens_acc", steps, [0], [0])


def outcome_function(problem: Problem, outcomes: Sequence[str] = DEFAULT_OUTCOMES,
                     wrt: Sequence[str] = DEFAULT_WRT) -> OutcomeFunction:
    """Build the outcomes of ``problem`` as a Function of the parameters ``wrt`` (see module doc)."""
    if not isinstance(problem, Problem):
        raise InputError(f"sensitivities expects a Problem (from edsvs_opt.load_problem), got {type(problem).__name__}")
    outcomes, wrt = _names(outcomes, "outcomes"), _names(wrt, "wrt")
    for o in outcomes:
        if o not in OUTCOMES:
            import difflib

            close = difflib.get_close_matches(o, list(OUTCOMES), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise InputError(f"outcomes: unknown outcome {o!r}{hint} (valid: {', '.join(OUTCOMES)})", field="outcomes")
    paths = tuple(parameter_path(w, "wrt") for w in wrt)
    for p in paths:
        if not p.linear:
            raise InputError(f"wrt: {p.path!r} enters the model non-linearly (or switches a branch), so it has no "
                             f"sensitivity here; vary it in a sweep instead", field="wrt")
    nominal = simulate(problem)
    sim, drv = problem.simulation, problem.driver
    dt = sim.timestep_s
    steps = round(nominal.termination_time_s / dt)
    if steps < 1:
        raise InputError("the nominal run ends at t = 0; there is nothing to differentiate", field="problem")
    if nominal.termination == "numerical_failure":
        raise InputError("the nominal run ends in a numerical failure; its outcomes have no derivatives",
                         field="problem")
    structure = replace(model_structure(problem), load_tolerance_g=0.0)  # fixed counts: an SX step
    distance = drv.index == "distance"
    rows = len(drv.merged()) // (1 + len(INPUTS)) if distance else 0
    # an event run (lift-off, roll or pitch) takes one more step: the outputs at its last state
    event = nominal.termination in ("wheel_lift_off", "excessive_roll_pitch")
    n_acc = steps + int(event)
    grid = np.arange(n_acc + 1) * dt

    def pack(pr: Problem) -> list[np.ndarray]:
        x0 = pr.initial.vector()
        p = problem_params(pr, structure)
        u = pr.driver.merged() if distance else pr.driver.values_at(grid).T  # inputs x (steps + 1)
        return [x0, p, u]

    theta0 = np.array([p.get(problem) for p in paths])
    base = pack(problem)
    tangents = [_tangent(p, problem, pack, t0) for p, t0 in zip(paths, theta0)]
    theta = ca.MX.sym("theta", len(paths))
    dth = theta - theta0

    def affine(k: int) -> Any:
        out = ca.MX(ca.DM(base[k]))
        for j, t in enumerate(tangents):
            if np.any(t[k]):  # only what the parameter moves enters the graph
                out = out + ca.DM(t[k]) * dth[j]
        return out

    x0, p, u = (affine(k) for k in range(3))
    acc = _accumulated(structure, n_acc, rows)
    P = ca.repmat(p, 1, n_acc)
    dts = ca.DM.ones(1, n_acc) * dt
    if distance:
        X, Y = acc(x0, ca.repmat(u, 1, n_acc), P, dts)
    else:
        X, Y = acc(x0, u[:, :n_acc], u[:, 1:n_acc + 1], P, dts)
    y_num = np.array(ca.Function("y", [theta], [Y])(theta0))
    # the step of the peak |a_y| (of the step outputs, as the run's summary takes it)
    ay_row = STEP_OUTPUTS.index("ay_mps2")
    k_peak = int(np.argmax(np.abs(y_num[ay_row])))
    sign = 1.0 if y_num[ay_row, k_peak] >= 0 else -1.0
    before = X[:, steps - 2] if steps > 1 else x0  # the state before the last step, X_{N-1}
    if nominal.termination == "at_rest":
        end = _to_zero_speed(before, Y[:, steps - 1])
        end["t_s"] = (steps - 1) * dt + end["t_s"]
    elif event:
        end = _at_event(before, X[:, steps - 1], Y[:, steps - 1], Y[:, steps], y_num[:, steps])
        end["t_s"] = (steps - 1 + end["t_s"]) * dt
    else:
        last = STATES.view(X[:, steps - 1])
        end = {"x_m": last.x_m, "y_m": last.y_m, "psi_rad": last.psi_rad, "s_m": last.s_m, "t_s": ca.MX(steps * dt)}
    expr = {
        "final_state.x_m": end["x_m"], "final_state.y_m": end["y_m"],
        "final_state.heading_deg": end["psi_rad"] * (180.0 / math.pi), "travel_distance_m": end["s_m"],
        "max_lateral_accel_g": sign * Y[ay_row, k_peak] / G_MPS2, "termination_time_s": end["t_s"],
    }
    f = ca.Function("outcomes", [theta], [ca.vertcat(*[expr[o] for o in outcomes])], ["theta"], ["outcomes"])
    return OutcomeFunction(f, paths, tuple(outcomes), theta0, steps, nominal.summary())


def _to_zero_speed(x: Any, y: Any) -> dict[str, Any]:
    """Position, heading and travel where the velocity of state ``x`` reaches zero under its
    acceleration (``y``, the step outputs at ``x``) held constant: the rest position itself, not the
    last step's (whose speed, below ``rest_speed``, still moves with the parameters: at 0.02 m/s a
    0.15 % error in the stopping distance's derivative on a locked stop).

    With ``V``, ``A`` the velocity and acceleration in the road plane, ``tau = -V.A / |A|^2``,
    ``Delta p = V tau + A tau^2 / 2``, ``Delta s = |V| tau / 2`` and ``Delta psi = r tau`` (exact for a
    constant deceleration along the velocity, as on a locked stop).
    """
    X, Y = STATES.view(x), STEP_OUTPUTS.view(y)
    c, s = ca.cos(X.psi_rad), ca.sin(X.psi_rad)
    vx, vy = X.u_mps * c - X.v_mps * s, X.u_mps * s + X.v_mps * c
    ax, ay = Y.ax_mps2 * c - Y.ay_mps2 * s, Y.ax_mps2 * s + Y.ay_mps2 * c
    aa = ax * ax + ay * ay
    braking = aa > 1e-12
    tau = ca.if_else(braking, -(vx * ax + vy * ay) / ca.if_else(braking, aa, 1.0), 0.0)
    return {"x_m": X.x_m + vx * tau + 0.5 * ax * tau**2, "y_m": X.y_m + vy * tau + 0.5 * ay * tau**2,
            "psi_rad": X.psi_rad + X.r_radps * tau, "s_m": X.s_m + 0.5 * sqrt0(vx * vx + vy * vy) * tau,
            "t_s": tau}


def _at_event(x0: Any, x1: Any, y0: Any, y1: Any, y1_num: np.ndarray) -> dict[str, Any]:
    """The state where the event's margin crosses zero between states ``x0`` (margin > 0) and ``x1``
    (margin <= 0), by linear interpolation over the step, and the crossing's fraction of the step.

    The margin is the lifted wheel's load (lift-off) or the 15 degree limit less the roll or pitch
    that passed it, from the step outputs ``y0``, ``y1`` at the two states (``y1_num``: ``y1``'s
    nominal values, which pick the wheel or the angle). Interpolated, the event moves continuously
    with the parameters: the event time's own shift is part of the derivatives.
    """
    from .layout import WHEELS
    from .simulate import ROLL_PITCH_LIMIT_RAD

    Y0, Y1 = STEP_OUTPUTS.view(y0), STEP_OUTPUTS.view(y1)
    fz = [y1_num[STEP_OUTPUTS.index(f"fz_{w}_N")] for w in WHEELS]
    if min(fz) < 0:
        name = f"fz_{WHEELS[int(np.argmin(fz))]}_N"
        g0, g1 = Y0[name], Y1[name]
    else:
        name = max(("roll_rad", "pitch_rad"), key=lambda n: abs(y1_num[STEP_OUTPUTS.index(n)]))
        side = 1.0 if y1_num[STEP_OUTPUTS.index(name)] >= 0 else -1.0
        g0, g1 = ROLL_PITCH_LIMIT_RAD - side * Y0[name], ROLL_PITCH_LIMIT_RAD - side * Y1[name]
    tau = g0 / (g0 - g1)
    A, B = STATES.view(x0), STATES.view(x1)
    out = {k: A[k] + tau * (B[k] - A[k]) for k in ("x_m", "y_m", "psi_rad", "s_m")}
    out["t_s"] = tau
    return out


def _names(v: Any, field: str) -> tuple[str, ...]:
    if isinstance(v, str):
        v = (v,)
    if not isinstance(v, (list, tuple)) or not v or not all(isinstance(x, str) for x in v):
        raise InputError(f"{field} = {v!r}: expected a non-empty list of names", field=field)
    if len(set(v)) != len(v):
        raise InputError(f"{field}: a name is given twice in {list(v)}", field=field)
    return tuple(v)


def sensitivities(problem: Problem, outcomes: Sequence[str] = DEFAULT_OUTCOMES, wrt: Sequence[str] = DEFAULT_WRT,
                  *, mode: str = "reverse") -> Any:
    """Derivatives of a forward run's outcomes with respect to its parameters, ranked.

    Parameters
    ----------
    problem : Problem
        The nominal problem.
    outcomes : sequence of str
        From :data:`OUTCOMES`: ``final_state.x_m``, ``final_state.y_m`` (the final or rest position),
        ``final_state.heading_deg``, ``travel_distance_m``, ``max_lateral_accel_g``,
        ``termination_time_s``.
    wrt : sequence of str
        Parameter paths (:mod:`edsvs_opt.paths`) that enter the model affinely: the friction factor,
        vehicle mass, CG position and height, tracks, tire values (by wheel, axle or ``*``),
        initial position, heading, speed and yaw rate, a driver table's scale.
    mode : {'reverse', 'forward'}, keyword-only
        CasADi's AD mode (both give the same numbers).

    Returns
    -------
    pandas.DataFrame
        One row per outcome and parameter, ranked within each outcome by ``|scaled|``: ``outcome``,
        ``outcome_unit``, ``outcome_value``, ``parameter``, ``parameter_unit``, ``parameter_value``
        (SI), ``derivative`` (outcome unit per parameter unit), ``scaled`` (``derivative *
        parameter_value``: the outcome's change per unit relative change of the parameter),
        ``elasticity`` (``scaled / outcome_value``: % per %; NaN where the outcome is 0) and ``rank``.
    """
    from .sweeps import require_pandas

    pd = require_pandas()
    of = outcome_function(problem, outcomes, wrt)
    jac = of.jacobian(mode)
    values = of.values()
    rows = []
    for i, o in enumerate(of.outcomes):
        for j, p in enumerate(of.paths):
            d = float(jac[i, j])
            scaled = d * of.theta0[j]
            rows.append({"outcome": o, "outcome_unit": OUTCOMES[o][0], "outcome_value": float(values[i]),
                         "parameter": p.path, "parameter_unit": p.unit, "parameter_value": float(of.theta0[j]),
                         "derivative": d, "scaled": scaled,
                         "elasticity": scaled / values[i] if values[i] != 0 else math.nan})
    table = pd.DataFrame(rows)
    table["abs_scaled"] = table["scaled"].abs()
    table = table.sort_values(["outcome", "abs_scaled"], ascending=[True, False], kind="stable")
    table["rank"] = table.groupby("outcome").cumcount() + 1
    order = {o: k for k, o in enumerate(of.outcomes)}
    table = table.sort_values(["outcome", "rank"], key=lambda s: s.map(order) if s.name == "outcome" else s,
                              kind="stable").drop(columns="abs_scaled").reset_index(drop=True)
    table.attrs.update({"steps": of.steps, "mode": mode, "termination": of.nominal_summary["termination"]})
    return table

"""An initial guess computed from the evidence itself, not zeros.

With a track: a local quadratic regression of the tracked point's path gives, at every node, its
position, velocity and acceleration; heading is the direction of travel, speed its magnitude, yaw
rate the turning rate, and the CG follows by removing the tracked point's offset. The steer comes
from the path's curvature through the linear bicycle model (``delta = (L + K u^2 / g) r / u``),
a brake lock-up from the deceleration. Without a track, the problem's own driver tables and initial
state are simulated (the user's prior), their speed matched to the first EDR sample if there is one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any
from dataclasses import dataclass, replace

import numpy as np

from ..controls import DriverInputs, Table
from ..layout import STATES
from .case import Case
from .context import IX, NUMPY, RunContext, rigid_motion
from .evidence import EdrRecord, Track, wrap
from ..surface import G_MPS2
from .unknowns import Profile

WINDOW_S = 0.6
"""Half-width of the regression window, s."""


def _local_quadratic(t: np.ndarray, y: np.ndarray, at: np.ndarray, half: float) -> tuple[np.ndarray, ...]:
    """Value, first and second derivative of a tricube-weighted local quadratic fit at ``at``."""
    out = np.zeros((3, len(at)))
    for i, t0 in enumerate(at):
        hw = half
        while True:
            sel = np.abs(t - t0) <= hw
            if sel.sum() >= 5 or hw > 10 * half:
                break
            hw *= 1.5
        d = t[sel] - t0
        w = (1 - (np.abs(d) / (hw * 1.0001)) ** 3) ** 3
        V = np.stack([np.ones_like(d), d, d * d], axis=1)
        coef = np.linalg.lstsq(V * np.sqrt(w)[:, None], y[sel] * np.sqrt(w), rcond=None)[0]
        out[:, i] = coef[0], coef[1], 2 * coef[2]
    return out[0], out[1], out[2]


def understeer_gradient(case: Case) -> float:
    """K = W_f / C_f - W_r / C_r (rad per g), static axle weights and axle cornering stiffness."""
    v = case.vehicle
    L = v.wheelbase_m
    wf, wr = v.mass_kg * G_MPS2 * v.cg_to_rear_axle_m / L, v.mass_kg * G_MPS2 * v.cg_to_front_axle_m / L
    cf = sum(v.tires[w].cornering_stiffness_N_per_rad * v.tires[w].per_position for w in ("lf", "rf"))
    cr = sum(v.tires[w].cornering_stiffness_N_per_rad * v.tires[w].per_position for w in ("lr", "rr"))
    return wf / cf - wr / cr


def track_guess(case: Case, times: np.ndarray) -> dict[str, np.ndarray] | None:
    """States (and driving quantities) at ``times`` from the track, or None without a usable track."""
    tr = case.evidence.first(Track)
    if tr is None:
        return None
    ok = ~np.isnan(tr.x.values) & ~np.isnan(tr.y.values)
    if ok.sum() < 5:
        return None
    t = tr.time_s[ok]
    half = max(WINDOW_S, 2.5 * float(np.median(np.diff(t))) if len(t) > 1 else WINDOW_S)
    px, vx, ax = _local_quadratic(t, tr.x.values[ok], times, half)
    py, vy, ay = _local_quadratic(t, tr.y.values[ok], times, half)
    speed = np.hypot(vx, vy)
    psi = np.unwrap(np.arctan2(vy, vx))
    if tr.heading is not None and np.isfinite(tr.heading.values).sum() >= 2:
        hs = ~np.isnan(tr.heading.values)
        psi = np.interp(times, tr.time_s[hs], np.unwrap(tr.heading.values[hs]))
    r = (vx * ay - vy * ax) / np.maximum(speed, 0.5) ** 2
    a_long = (vx * ax + vy * ay) / np.maximum(speed, 0.5)
    ox, oy = tr.point_m
    x = px - ox * np.cos(psi) + oy * np.sin(psi)
    y = py - ox * np.sin(psi) - oy * np.cos(psi)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return {"x_m": x, "y_m": y, "psi_rad": psi, "u_mps": speed, "v_mps": np.zeros_like(x), "r_radps": r, "s_m": s,
            "a_long": a_long}


def prior_guess(case: Case, times: np.ndarray) -> dict[str, np.ndarray]:
    """States at ``times`` from simulating the problem's own tables (exact model); without a track, from
    the initial state :func:`_fitted_start` finds."""
    from ..simulate import simulate  # a guess may run the forward model

    init = case.initial
    T = case.settings.horizon_s
    sim = replace(case.simulation, end_time_s=T, output_interval_s=case.simulation.timestep_s)
    if case.evidence.first(Track) is None:
        init = _fitted_start(case, init, sim)
    return run_states(simulate(replace(case.problem, initial=init, simulation=sim)), times)


SPEED_SEARCH = (0.5, 1.5, 24)
"""Without a track or EDR speeds, the prior initial speed is refined by a golden-section search of the
evidence misfit over this share of it (low, high) in this many exact runs: marks, rest and impact then
get path times near the solution's."""
START_SCALES = (1.0, 2.0, 2.0, math.radians(5.0))
"""Scales of the least-squares fit of a start without a track: initial speed (m/s), x and y (m),
heading (rad), each where it is an unknown."""
START_ITERATIONS = 20
"""Levenberg-Marquardt iterations of that fit, at most (each a few exact runs)."""


def _first_edr_speed(case: Case) -> float | None:
    """The EDR's first finite speed sample, m/s, or None without one."""
    edr = case.evidence.first(EdrRecord)
    if edr is None or edr.speed is None or not np.isfinite(edr.speed.values).any():
        return None
    return float(edr.speed.values[np.isfinite(edr.speed.values)][0])


def _fitted_start(case: Case, init: Any, sim: Any) -> Any:
    """The initial state whose exact run with the problem's own tables fits the evidence best, from the
    user's: the speed from the first EDR speed or else a golden-section search (:data:`SPEED_SEARCH`),
    then where the pose is unknown and the evidence places the car (marks, rest, impact), a
    least-squares fit of the speed and pose (:func:`_levenberg_marquardt`): a prior read off a scene
    sketch may be metres and degrees off the survey, and along a skid the start's place and speed
    trade against each other, a valley that a search along the coordinates crawls."""
    from ..simulate import simulate

    def residuals(state: Any) -> np.ndarray | None:
        res = simulate(replace(case.problem, initial=state, simulation=sim))
        return evidence_residuals(case, res) if res.termination in ("end_time", "at_rest") else None

    def misfit(state: Any) -> float:
        r = residuals(state)
        return math.inf if r is None else float(r @ r)

    unknown = case.settings.unknowns
    first_edr = _first_edr_speed(case)
    if first_edr is not None:
        init = replace(init, speed_mps=first_edr)
    elif "initial_speed" in unknown:
        lo_f, hi_f, runs = SPEED_SEARCH
        best, f_best = _golden(lambda v: misfit(replace(init, speed_mps=v)), lo_f * init.speed_mps,
                               hi_f * init.speed_mps, runs)
        init = replace(init, speed_mps=best) if math.isfinite(f_best) else init
    free = np.array([k in unknown for k in ("initial_speed", "initial_x", "initial_y", "initial_heading")])
    if not free[1:].any() or not case.evidence.has_positions:
        return init

    def at(v: np.ndarray) -> Any:
        return replace(init, speed_mps=float(max(v[0], 0.5)), x_m=float(v[1]), y_m=float(v[2]),
                       heading_rad=float(v[3]))

    v0 = np.array([init.speed_mps, init.x_m, init.y_m, init.heading_rad], dtype=float)
    v = _levenberg_marquardt(lambda v: residuals(at(v)), v0, np.array(START_SCALES) * free, START_ITERATIONS)
    return at(v)


def _levenberg_marquardt(residuals: Callable[[np.ndarray], np.ndarray | None], v: np.ndarray, scales: np.ndarray,
                         iterations: int, jacobian: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Levenberg-Marquardt on the coordinates of nonzero ``scales`` (in those units), the Jacobian
    ``jacobian(v)`` (rows of ``residuals``, a column per coordinate of ``v``) or by forward differences
    of a twentieth of a scale; ``residuals`` None where a point is out of reach. Stops when a step no
    longer lowers the sum of squares by a thousandth."""
    free = np.flatnonzero(scales > 0)
    r = residuals(v)
    if r is None or not np.all(np.isfinite(r)):
        return v
    f, lam = float(r @ r), 1e-3
    for _ in range(iterations):
        if jacobian is not None:
            J = jacobian(v)[:, free] * scales[free]
        else:
            cols = []
            for k in free:
                h = 0.05 * scales[k]
                vk = v.copy()
                vk[k] += h
                rk = residuals(vk)
                if rk is None or rk.shape != r.shape:
                    return v
                cols.append((rk - r) / (h / scales[k]))
            J = np.column_stack(cols)
        A, g = J.T @ J, J.T @ r
        while lam < 1e8:
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            cand = v.copy()
            cand[free] += step * scales[free]
            rc = residuals(cand)
            fc = float(rc @ rc) if rc is not None and rc.shape == r.shape else math.inf
            if fc < f:
                break
            lam *= 4
        else:
            return v
        done = f - fc < 1e-3 * f
        v, r, f, lam = cand, rc, fc, max(lam / 3, 1e-6)
        if done:
            break
    return v


def _golden(f: Callable[[float], float], a: float, b: float, runs: int) -> tuple[float, float]:
    """Golden-section search of ``f`` over the speeds ``[a, b]`` (m/s, kept within 0.5 to 90) in ``runs``
    evaluations: the best point and its value."""
    a, b = max(0.5, a), min(90.0, b)
    r = (math.sqrt(5) - 1) / 2
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(runs - 2):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - r * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + r * (b - a)
            fd = f(d)
    return (float(c), fc) if fc <= fd else (float(d), fd)


def control_guess(case: Case, prof: Profile, states: dict[str, np.ndarray], times: np.ndarray) -> np.ndarray:
    """A profile's values at the control nodes from the guessed motion."""
    veh = case.vehicle
    u = np.maximum(states["u_mps"], 1.0)
    if prof.unit == "rad":
        K = understeer_gradient(case)
        val = (veh.wheelbase_m + K * u**2 / G_MPS2) * states["r_radps"] / u
    elif prof.name.startswith("brake"):
        decel = np.maximum(-states["a_long"], 0.0)
        mu = min(veh.tires[w].mu_peak for w in ("lf", "rf", "lr", "rr")) * case.surface.friction_factor
        if prof.unit == "1":
            val = np.minimum(decel / (mu * G_MPS2), 0.95)
        else:
            val = decel * veh.mass_kg / 4.0 * len(prof.inputs)
    else:
        val = np.zeros_like(u)
    return np.clip(val, prof.lower, prof.upper)


TRACK_COVERAGE = 0.9
"""A track covering this share of the horizon gives the state guess; a shorter one gives the initial state."""


def initial_guess(case: Case, node_times: np.ndarray) -> dict[str, np.ndarray]:
    """States at the nodes: from the track where it covers the horizon; otherwise the prior
    simulation, started from the track's estimate of the initial state when there is a track."""
    tr = case.evidence.first(Track)
    g = track_guess(case, node_times)
    if g is not None and np.ptp(tr.time_s) >= TRACK_COVERAGE * case.settings.horizon_s:
        return g
    if g is not None:
        x0 = {k: float(v[0]) for k, v in g.items()}
        init = replace(case.initial, x_m=x0["x_m"], y_m=x0["y_m"], heading_rad=x0["psi_rad"],
                       speed_mps=max(x0["u_mps"], 0.5), yaw_rate_radps=x0["r_radps"], sideslip_rad=0.0)
        case = case.with_problem(initial=init)
    return prior_guess(case, node_times)


def fixed_inputs(case: Case, times: np.ndarray, driven: set[str]) -> np.ndarray:
    """The inputs not being reconstructed, from the problem's tables (zero where a profile drives)."""
    U = case.driver.values_at(times)
    from ..layout import INPUTS

    for f in driven:
        U[:, INPUTS.index(f)] = 0.0
    return U


def replay_driver(case: Case, profiles: tuple[Profile, ...], node_times: np.ndarray, C: np.ndarray,
                  linear: bool, dt: float) -> DriverInputs:
    """Driver tables that reproduce the reconstructed profiles exactly at every integration step."""
    tables = {}
    for j, prof in enumerate(profiles):
        if linear:
            tables[prof.name] = Table(tuple(node_times), tuple(C[j]))
        else:  # held, ramping to the next node's value over the last integration step
            at = np.append(np.ravel(np.column_stack([node_times[:-1], node_times[1:] - dt])), node_times[-1])
            tables[prof.name] = Table(tuple(at), tuple(np.append(np.repeat(C[j, :-1], 2), C[j, -1])))
    return driver_with(case.driver, profiles, tables)


def driver_with(d: DriverInputs, profiles: tuple[Profile, ...], tables: dict[str, Table]) -> DriverInputs:
    """``d`` with every input a profile drives replaced by that profile's table (``tables[name]``,
    zero where a profile has none)."""
    brake, throttle, steer = dict(d.brake), dict(d.throttle), d.steer
    for prof in profiles:
        table = tables.get(prof.name, Table.constant(0.0))
        for f in prof.inputs:
            kind, _, w = f.partition("_")
            if kind == "steer":
                steer = table
            elif kind == "brake":
                brake[w] = table
            else:
                throttle[w] = table
    return DriverInputs(index="time", steer=steer, brake=brake, throttle=throttle, brake_modes=d.brake_modes,
                        throttle_modes=d.throttle_modes)


def heading_unwrap_near(values: np.ndarray, reference: float) -> np.ndarray:
    """Unwrapped headings shifted by whole turns to start near ``reference``."""
    v = np.unwrap(values)
    return v - 2 * math.pi * round((v[0] - reference) / (2 * math.pi))


HYPOTHESIS_STEER_DEG = (0.0, 2.0, -2.0, 4.0, -4.0, 7.0, -7.0, 10.0, -10.0)
"""Road-wheel steer steps (deg) tried by :func:`hypothesis_starts`."""
HYPOTHESIS_ONSETS_S = (0.1, 0.3, 0.6)
"""Steer-step onsets (s) tried; the brakes are tried from 0.1 s and 0.3 s after the steer."""
HYPOTHESIS_MARGIN = 0.5
"""A hypothesis replaces the track's guess only when its misfit is below this share of the misfit of
the track guess's own inputs, simulated the same way..."""
HYPOTHESIS_RMS_SIGMA = 5.0
"""... and its residuals are within this many sigma, RMS (a plausible explanation, not just the least
bad of a few)."""
FRICTION_LIMIT_SHARE = 0.85
"""Hypotheses are tried only where the track's acceleration (the 90th percentile of its magnitude)
reaches this share of mu_peak g: tires at their limit, where a car may lock, yaw and slide. Below it
the motion is a rolling one that the track's guess follows."""


def run_context(case: Case, res: Any) -> RunContext:
    """A simulation result as a context without decisions (a context is returned as it is)."""
    return res if isinstance(res, RunContext) else RunContext.of_run(res, {}, case.settings.horizon_s)


def evidence_residuals(case: Case, res: Any) -> np.ndarray:
    """Residuals (sigma units) of a simulated motion (a result, or its :func:`run_context`) against the
    evidence: every term's measurements, not its conditions; states held after the run ends; the
    terms' decisions at their start values."""
    rec = case.settings
    ctx = run_context(case, res)
    nodes = np.linspace(0.0, rec.horizon_s, rec.intervals + 1)
    case = replace(case, evidence=case.evidence.resolved(case.vehicle, ctx, nodes))  # marks' wheels for this run
    ctx = ctx.with_decisions(case.evidence.decision_starts(rec, ctx))
    predicted = {}
    for term in case.evidence.terms:
        predicted |= term.predict(ctx)
    out = [np.zeros(0)]
    for ob in case.evidence.observations(rec):
        if ob.condition:
            continue
        d = np.asarray(predicted[ob.name], dtype=float) - ob.values
        out.append(np.ravel((wrap(NUMPY, d) if ob.angle else d) / ob.sigma))
    return np.concatenate(out)


def evidence_misfit(case: Case, res: object) -> float:
    """Sum of squared :func:`evidence_residuals`."""
    return float(np.sum(evidence_residuals(case, res) ** 2))


def guess_context(case: Case, states: dict[str, np.ndarray], times: np.ndarray) -> RunContext:
    """A guessed motion (states by name at ``times``, from :func:`initial_guess`) as a context."""
    return RunContext(times, {f: np.asarray(states[f], dtype=float) for f in IX}, {}, case.settings.horizon_s)


def _observation_count(case: Case) -> int:
    """How many terms :func:`evidence_misfit` sums."""
    return max(sum(ob.n for ob in case.evidence.observations(case.settings) if not ob.condition), 1)


def run_states(res: Any, times: np.ndarray) -> dict[str, np.ndarray]:
    """A simulated run's states (a result, or a :class:`RunContext`) at ``times``, with its longitudinal
    acceleration ``a_long``."""
    t, states = (res.t, res.states) if isinstance(res, RunContext) else \
        (res.time_s, {f: res.state(f) for f in STATES.fields})
    out = {f: np.interp(times, t, states[f]) for f in STATES.fields}
    out["a_long"] = np.gradient(out["u_mps"], times)
    return out


def _hypothesis_init(case: Case, states: dict[str, np.ndarray]) -> tuple[Any, float]:
    """The initial state hypotheses start from (the guess's, no yaw rate or sideslip), and the guess's
    own initial yaw rate."""
    x0 = {k: float(v[0]) for k, v in states.items()}
    init = replace(case.initial, x_m=x0["x_m"], y_m=x0["y_m"], heading_rad=x0["psi_rad"],
                   speed_mps=max(x0["u_mps"], 0.5), yaw_rate_radps=0.0, sideslip_rad=0.0)
    return init, x0["r_radps"]


def _guess_misfit(case: Case, profiles: tuple[Profile, ...], controls: np.ndarray, nodes: np.ndarray, init: Any,
                  yaw_rate: float) -> float:
    """The evidence misfit of the guess's own inputs, simulated from its initial state."""
    res = _run(case, profiles, {p.name: Table(tuple(nodes), tuple(controls[j])) for j, p in enumerate(profiles)},
               replace(init, yaw_rate_radps=yaw_rate))
    return evidence_misfit(case, res) if res is not None else math.inf


def _run(case: Case, profiles: tuple[Profile, ...], tables: dict[str, Table], init) -> object | None:
    """The exact model from ``init`` with the profiles' tables (``tables[profile.name]``), or None if the
    run leaves the model (lift-off, excessive roll)."""
    from ..simulate import simulate

    rec = case.settings
    sim = replace(case.simulation, timestep_s=rec.timestep_s, output_interval_s=rec.timestep_s,
                  end_time_s=rec.horizon_s)
    drv = driver_with(case.driver, profiles, tables)
    res = simulate(replace(case.problem, initial=init, driver=drv, simulation=sim))
    return res if res.termination in ("end_time", "at_rest") else None


SCENE_SPEED_FACTORS = (0.8, 1.0, 1.25, 1.5)
"""Without a track, the hypotheses also try these shares of the guess's initial speed (a guess that
slides straight along yaw marks is slow: its path is shorter than a spin's)."""
ALIGN_SCALES = (math.radians(5.0), 2.0, 2.0)
"""Scales of the rigid alignment of a scene hypothesis: its turn (rad) and shift (m)."""


def _alignment(case: Case, res: Any, init: Any) -> np.ndarray:
    """The rigid motion of the road plane (a turn about the start ``init``'s position, rad; a shift, m)
    that lays the run ``res`` over the surveyed marks and the rest position: a least-squares fit
    (:func:`_levenberg_marquardt`) of each survey point's distance to the moved wheel path, and of the
    moved run's end against the rest (:func:`_alignment_residuals`); zero where the scene has neither.
    On a level road the moved run (:meth:`RunContext.moved`) is the run from the moved start
    (:func:`_moved_start`)."""
    fit = _alignment_residuals(case, res, init)
    if fit is None:
        return np.zeros(3)
    return _levenberg_marquardt(fit[0], np.zeros(3), np.array(ALIGN_SCALES), START_ITERATIONS, fit[1])


def _moved_start(init: Any, v: np.ndarray) -> Any:
    """``init`` turned by ``v[0]`` (rad) about its own position and shifted by ``v[1:]`` (m)."""
    return replace(init, x_m=float(init.x_m + v[1]), y_m=float(init.y_m + v[2]),
                   heading_rad=float(init.heading_rad + v[0]))


def _alignment_residuals(case: Case, res: Any, init: Any
                         ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]] | None:
    """The residuals of :func:`_alignment` as a function of the motion ``v`` (turn about the start, rad;
    shift, m) and their Jacobian (a column per coordinate of ``v``); None where the scene has no marks
    and no rest position."""
    from .evidence import RestPosition, TireMark, body_point
    from .evidence.marks import nearest_on_polyline

    X, Y = res.state("x_m"), res.state("y_m")
    x0, y0 = init.x_m, init.y_m
    nodes = np.linspace(0.0, case.settings.horizon_s, case.settings.intervals + 1)
    run = run_context(case, res)
    ev = case.evidence.resolved(case.vehicle, run, nodes)
    marks = [m for m in ev.terms if isinstance(m, TireMark)]
    rest = ev.first(RestPosition)
    paths = [m._path(m.wheel_offset_m, run) for m in marks]  # each wheel's path, in the run's own place

    def moved(v: np.ndarray, x: np.ndarray, y: np.ndarray, back: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Points of the run's place moved by ``v`` (turned by v[0] about the start, shifted by v[1:]), or
        with ``back`` points of the moved place taken back."""
        return rigid_motion(x, y, (x0, y0), v[0], (v[1], v[2]), back)

    def along(v: np.ndarray, px: np.ndarray, py: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
        """``(ex, ey) . d(moved points px, py)/dv``: a row per point, a column per coordinate of v (a
        turn moves a point by ``(-(py - y0 - v2), px - x0 - v1)``, a shift by itself)."""
        return np.column_stack([ey * (px - x0 - v[1]) - ex * (py - y0 - v[2]), ex, ey])

    last: dict[str, np.ndarray] = {}

    def residuals(v: np.ndarray) -> np.ndarray:
        # per survey point its distance to the moved path, whose nearest point is the moved nearest point
        # to the survey point taken back; the distance's gradient is the unit vector to it times the
        # motion of that point (the nearest point's own move along the path is of second order)
        out, rows = [], []
        for m, path in zip(marks, paths):
            tj, _ = nearest_on_polyline(*path, *moved(v, m.x_m, m.y_m, back=True))
            px, py = moved(v, *body_point(NUMPY, *run.pose(tj), m.wheel_offset_m))
            dx, dy = px - m.x_m, py - m.y_m
            d = np.hypot(dx, dy)
            unit = np.maximum(d, 1e-12)
            out.append(d / m.sigma_m)
            rows.append(along(v, px, py, dx / unit, dy / unit) / m.sigma_m)
        if rest is not None:
            xe, ye = moved(v, X[-1:], Y[-1:])
            out += [(xe - rest.x_m) / rest.sigma_position_m, (ye - rest.y_m) / rest.sigma_position_m]
            one, zero = np.ones(1), np.zeros(1)
            rows += [along(v, xe, ye, one, zero) / rest.sigma_position_m,
                     along(v, xe, ye, zero, one) / rest.sigma_position_m]
        last["v"], last["J"] = v.copy(), np.concatenate(rows)
        return np.concatenate(out)

    def jacobian(v: np.ndarray) -> np.ndarray:
        if "v" not in last or not np.array_equal(last["v"], v):
            residuals(v)
        return last["J"]

    return (residuals, jacobian) if marks or rest is not None else None


HYPOTHESIS_REFINED = 3
"""With a track, the best grid hypothesis of each of this many lock patterns (which brake profiles
lock), the patterns ranked by their best, is refined by :func:`_refine` before the best of all is
chosen; without one, the best of each steer onset. One pattern's neighbours on the grid refine to one
explanation: a spin with every wheel locked, started a little slow from the track, fits worse on the
grid than a front lock-up, and better than any once its speed and onsets are refined."""
REFINE_STEPS = (math.radians(1.5), 0.08, 0.08, 1.0, math.radians(3.0))
"""First steps of the refinement: steer step (rad), steer onset (s), each locked axle's lag (s), initial
speed (m/s), initial heading (rad); halved when no step helps, down to an eighth."""
REFINE_EVALUATIONS = 120
"""Simulations per refined hypothesis, at most."""


@dataclass(frozen=True)
class _Hypothesis:
    """A steer step ``delta`` (rad) from ``onset`` (s) over 0.2 s, each brake profile locked (1) or off
    (0) from ``onset + lag``, from the guess's initial state changed by ``dv`` (m/s), ``dpsi`` (rad) and
    ``dx``, ``dy`` (m)."""

    delta: float
    onset: float
    levels: tuple[float, ...]
    lags: tuple[float, ...]
    dv: float = 0.0
    dpsi: float = 0.0
    dx: float = 0.0
    dy: float = 0.0

    def tables(self, steer: Profile | None, brakes: list[Profile]) -> dict[str, Table]:
        delta = float(np.clip(self.delta, steer.lower, steer.upper)) if steer is not None else 0.0
        out = {"steer": Table((self.onset, self.onset + 0.2), (0.0, delta))}
        for p, b, lag in zip(brakes, self.levels, self.lags):
            out[p.name] = Table((self.onset + lag, self.onset + lag + 0.05), (0.0, b))
        return out

    def vector(self) -> np.ndarray:
        return np.array([self.delta, self.onset, *self.lags, self.dv, self.dpsi, self.dx, self.dy])

    def with_vector(self, v: np.ndarray) -> _Hypothesis:
        n = len(self.lags)
        return replace(self, delta=float(v[0]), onset=float(max(v[1], 0.0)),
                       lags=tuple(float(max(x, 0.02)) for x in v[2:2 + n]), dv=float(v[2 + n]),
                       dpsi=float(v[3 + n]), dx=float(v[4 + n]), dy=float(v[5 + n]))

    def start(self, init: Any) -> Any:
        """The initial state it runs from, given the guess's ``init``."""
        return replace(init, speed_mps=max(init.speed_mps + self.dv, 0.5), heading_rad=init.heading_rad + self.dpsi,
                       x_m=init.x_m + self.dx, y_m=init.y_m + self.dy)


def _compass(score: Callable[[np.ndarray], float], v: np.ndarray, f: float, steps: np.ndarray, evaluations: int,
             project: Callable[[np.ndarray], np.ndarray] = lambda v: v) -> tuple[np.ndarray, float]:
    """A compass search of ``score`` from ``v`` (its value ``f``): each coordinate of a nonzero step
    stepped both ways (the first that helps is taken, ``project`` keeping a point in bounds), the steps
    halved when none helps, down to an eighth; at most ``evaluations`` calls. The best point and value."""
    steps = np.asarray(steps, dtype=float).copy()
    floor, evals = steps / 8, 0
    while evals < evaluations and np.any((steps >= floor) & (steps > 0)):
        improved = False
        for k in range(len(v)):
            if steps[k] <= 0 or steps[k] < floor[k]:
                continue
            for sgn in (1.0, -1.0):
                cand = v.copy()
                cand[k] += sgn * steps[k]
                cand = project(cand)
                m = score(cand)
                evals += 1
                if m < f:
                    v, f, improved = cand, m, True
                    break
        if not improved:
            steps = steps / 2
    return v, f


def _refine(score: Callable[[_Hypothesis], float], hyp: _Hypothesis, misfit: float) -> tuple[_Hypothesis, float]:
    """A compass search from ``hyp`` over its continuous parameters (a locked axle's lag only where it
    locks; not the position)."""
    steps = np.array([REFINE_STEPS[0], REFINE_STEPS[1], *[REFINE_STEPS[2] * (b > 0) for b in hyp.levels],
                      REFINE_STEPS[3], REFINE_STEPS[4], 0.0, 0.0])
    v, misfit = _compass(lambda v: score(hyp.with_vector(v)), hyp.vector(), misfit, steps, REFINE_EVALUATIONS,
                         lambda v: hyp.with_vector(v).vector())
    return hyp.with_vector(v), misfit


LOCK_SCAN_S = 0.1
"""Without a track, the skid-mark start tries lock times this far apart over the horizon, s."""


def _lock_start(case: Case, marks: list[Any], init: Any, t_lock: float) -> Any:
    """The initial state that runs straight at ``init``'s speed and reaches the marks' start at
    ``t_lock`` (s): heading along the line of the longest mark's points (a skid mark is straight), the CG
    where the earliest mark's wheel begins it, less the ground covered before the lock."""
    from .evidence import body_point

    longest = max(marks, key=lambda m: float(np.sum(np.hypot(np.diff(m.x_m), np.diff(m.y_m)))))
    pts = np.column_stack([longest.x_m, longest.y_m])
    c, sn = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]  # the points' line
    if (pts[-1] - pts[0]) @ (c, sn) < 0:
        c, sn = -c, -sn
    psi = math.atan2(sn, c)
    first = min(marks, key=lambda m: m.x_m[0] * c + m.y_m[0] * sn)
    wx, wy = body_point(NUMPY, 0.0, 0.0, psi, first.wheel_offset_m)
    back = init.speed_mps * t_lock
    psi = float(init.heading_rad + wrap(NUMPY, psi - init.heading_rad))  # the unwrapped heading nearest the prior
    return replace(init, x_m=float(first.x_m[0] - wx - back * c), y_m=float(first.y_m[0] - wy - back * sn),
                   heading_rad=psi, yaw_rate_radps=0.0, sideslip_rad=0.0)


SKID_START_SCALES = (0.1, 1.0, math.radians(5.0), 2.0, 2.0)
"""Scales of the skid-mark start's least-squares fit: the onset (s), initial speed (m/s), heading (rad),
x and y (m)."""


def _skid_mark_start(case: Case, profiles: tuple[Profile, ...], brakes: list[Profile], states: dict[str, np.ndarray],
                     controls: np.ndarray, nodes: np.ndarray) -> list[tuple[dict[str, np.ndarray], np.ndarray]] | None:
    """Where a brake (lock-up) profile is unknown and the evidence holds skid marks: the starts of the
    reading that the wheels which marked were locked from where their marks begin, and of the guess
    itself, the better fitting first (:func:`evidence_misfit`); None without a skid mark.

    The hypothesis locks the profiles that drive a marking wheel (the others stay off) when the
    guessed motion's wheel passes the earliest mark's first survey point, and is refined as the
    loss-of-control hypotheses are (:func:`_refine`: the onset, the initial speed and heading)."""
    from .evidence import TireMark

    marks = [t for t in case.evidence.terms if isinstance(t, TireMark) and t.mark_kind == "skid" and t.chosen_wheel]
    if not marks:
        return None
    ctx = guess_context(case, states, nodes)
    t_lock = min(m.span_s(m.starts(ctx))[0] for m in marks)
    wheels = {m.chosen_wheel for m in marks}
    levels = tuple(float(any(f.partition("_")[2] in wheels for f in p.inputs)) for p in brakes)
    steer = next((p for p in profiles if p.name == "steer"), None)
    init, yaw_rate = _hypothesis_init(case, states)

    def run(h: _Hypothesis) -> object | None:
        return _run(case, profiles, h.tables(steer, brakes), h.start(init))

    def score(h: _Hypothesis) -> float:
        res = run(h)
        return evidence_misfit(case, res) if res is not None else math.inf

    def residuals(v: np.ndarray) -> np.ndarray | None:
        res = run(hyp.with_vector(v))
        return evidence_residuals(case, res) if res is not None else None

    lag = 0.1
    onset = max(t_lock - lag, 0.0)
    if case.evidence.first(Track) is None:  # nothing but the marks places the car: scan the lock's time
        first_edr = _first_edr_speed(case)
        if first_edr is not None:
            init = replace(init, speed_mps=first_edr)
        scan = []
        for lv in dict.fromkeys((levels, (1.0,) * len(brakes))):  # the marking wheels' profiles locked, or all
            for t in np.arange(lag, case.settings.horizon_s - lag, LOCK_SCAN_S):
                start = _lock_start(case, marks, init, float(t))
                res = _run(case, profiles, _Hypothesis(0.0, float(t) - lag, lv, (lag,) * len(brakes)).tables(
                    steer, brakes), start)
                if res is not None:
                    scan.append((evidence_misfit(case, res), float(t), lv, start))
        if scan:
            _, t, levels, init = min(scan, key=lambda row: row[:2])
            onset = t - lag
    hyp = _Hypothesis(0.0, onset, levels, (lag,) * len(brakes))
    best, misfit = _refine(score, hyp, score(hyp))
    if math.isfinite(misfit):  # then the onset, speed and pose together (the start's place trades with the onset)
        unknown = case.settings.unknowns
        free = [k in unknown for k in ("initial_speed", "initial_heading", "initial_x", "initial_y")]
        scales = np.array([0.0, SKID_START_SCALES[0], *(0.0 for _ in brakes), *(np.array(SKID_START_SCALES[1:]) * free)])
        best = hyp.with_vector(_levenberg_marquardt(residuals, best.vector(), scales, START_ITERATIONS))
        misfit = score(best)
    res = run(best) if math.isfinite(misfit) else None
    if res is None:
        return None
    tables = best.tables(steer, brakes)
    C = np.stack([np.clip(tables[p.name](nodes), p.lower, p.upper) if p.name in tables else controls[j]
                  for j, p in enumerate(profiles)])
    out = run_states(res, nodes)
    if misfit < _guess_misfit(case, profiles, controls, nodes, init, yaw_rate):
        return [(out, C), (states, controls)]
    return [(states, controls), (out, C)]


def hypothesis_starts(case: Case, profiles: tuple[Profile, ...], states: dict[str, np.ndarray],
                      controls: np.ndarray, nodes: np.ndarray
                      ) -> list[tuple[dict[str, np.ndarray], np.ndarray]]:
    """Starts for loss of control: the best of a few simulated hypotheses and the track's guess, in order.

    The track's guess takes the heading from the direction of travel and no sideslip, which a car
    that yaws and slides under locked wheels does not follow. Where a brake (lock-up) profile is
    unknown and the track shows the tires at their limit (:data:`FRICTION_LIMIT_SHARE`), the exact
    model is run from the track's initial state with a steer step (size and onset
    from :data:`HYPOTHESIS_STEER_DEG`, :data:`HYPOTHESIS_ONSETS_S`) and each axle's brake off or locked
    soon after; the best few (:data:`HYPOTHESIS_REFINED`) are refined by a compass search over the
    step, the onsets and the initial speed and heading (:func:`_refine`). Without a track (yaw marks
    at a scene) nothing times the motion, so a steer's onset trades with the start's place along the
    path and each onset is an explanation of its own: the best of each is refined. The hypothesis whose motion
    best fits the evidence (:func:`evidence_misfit`) is the first start when it fits clearly better
    (:data:`HYPOTHESIS_MARGIN`) than the track guess's own inputs and fits at all
    (:data:`HYPOTHESIS_RMS_SIGMA`), the track's guess the second; when it fits better but not clearly,
    the order is the other way round; when it fits no better, the track's guess is the only start.
    A reconstruction whose first start does not converge is solved again from the second.
    """
    names = [p.name for p in profiles]
    brakes = [p for p in profiles if p.name.startswith("brake") and p.unit == "1"]
    steer = next((p for p in profiles if p.name == "steer"), None)
    skid = _skid_mark_start(case, profiles, brakes, states, controls, nodes) if brakes else None
    if skid is not None:
        return skid
    from .evidence import TireMark

    scene = case.evidence.first(Track) is None  # then only yaw marks show the tires at their limit
    if scene:
        if steer is None or not any(isinstance(t, TireMark) and t.mark_kind == "yaw" for t in case.evidence.terms):
            return [(states, controls)]
    else:
        if not brakes:
            return [(states, controls)]
        veh = case.vehicle
        mu = min(veh.tires[w].mu_peak for w in ("lf", "rf", "lr", "rr")) * case.surface.friction_factor
        accel = np.hypot(states["a_long"], states["u_mps"] * states["r_radps"])
        if np.percentile(accel, 90) < FRICTION_LIMIT_SHARE * mu * G_MPS2:
            return [(states, controls)]
    init, yaw_rate = _hypothesis_init(case, states)
    base_misfit = _guess_misfit(case, profiles, controls, nodes, init, yaw_rate)
    runs: dict[_Hypothesis, object | None] = {}

    def run(h: _Hypothesis) -> object | None:
        if h not in runs:
            start = h.start(init)
            runs[h] = _run(case, profiles, h.tables(steer, brakes), start)
            if scene and runs[h] is not None:  # nothing places the hypothesis: lay its run over the scene
                v = _alignment(case, runs[h], start)
                if case.surface.sloped:  # gravity turns with the car: the run from the moved start
                    runs[h] = _run(case, profiles, h.tables(steer, brakes), _moved_start(start, v))
                else:  # on a level road the moved run is that run
                    runs[h] = run_context(case, runs[h]).moved(float(v[0]), (float(v[1]), float(v[2])))
        return runs[h]

    def score(h: _Hypothesis) -> float:
        res = run(h)
        return evidence_misfit(case, res) if res is not None else math.inf

    levels = [(0.0,) * len(brakes)] + [tuple(float(b) for b in np.binary_repr(k, len(brakes))) for k in
                                       range(1, 2 ** len(brakes))]
    speeds = [init.speed_mps * (f - 1.0) for f in (SCENE_SPEED_FACTORS if scene else (1.0,))]
    grid = [(_Hypothesis(math.radians(deg), ts, lv, (lag,) * len(brakes), dv=dv), 0.0)
            for deg in (HYPOTHESIS_STEER_DEG if steer is not None else (0.0,))
            for ts in HYPOTHESIS_ONSETS_S for lag in ((0.1, 0.3) if brakes else (0.1,)) for lv in levels
            for dv in speeds]
    scored = sorted(((score(h), i, h) for i, (h, _) in enumerate(grid)), key=lambda t: (t[0], t[1]))
    finalists: dict[Any, tuple[_Hypothesis, float]] = {}  # best first
    for m, _, h in scored:
        if not math.isfinite(m):
            break
        if scene or len(finalists) < HYPOTHESIS_REFINED:  # each onset, or each of the best lock patterns
            finalists.setdefault(h.onset if scene else h.levels, (h, m))
    refined = [_refine(score, h, m) for h, m in finalists.values()]
    best, best_misfit = min(refined, key=lambda t: t[1], default=(None, math.inf))
    if best is None or not best_misfit < base_misfit:
        return [(states, controls)]
    res, tables = run(best), best.tables(steer, brakes)
    out = run_states(res, nodes)
    C = np.stack([np.clip(tables.get(n, Table.constant(0.0))(nodes), p.lower, p.upper)
                  for n, p in zip(names, profiles)])
    chosen = (best_misfit < base_misfit * HYPOTHESIS_MARGIN
              and best_misfit <= HYPOTHESIS_RMS_SIGMA**2 * _observation_count(case))
    return [(out, C), (states, controls)] if chosen else [(states, controls), (out, C)]

"""Solve a reconstruction: guess, homotopy on the smooth twin, IPOPT, exact replay, uncertainty."""

from __future__ import annotations

import math
import os
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any, Callable

import casadi as ca
import numpy as np

from ..errors import InputError
from ..layout import STATES
from ..model import pack_params, rest_blend_speed
from ..build import build
from ..simulate import model_structure, simulate
from .case import Case
from .context import IX
from .guess import control_guess, fixed_inputs, guess_context, hypothesis_starts, initial_guess, replay_driver
from .diagnostics import channel_report, failure_messages, fit_rms_sigma
from .result import Reconstruction
from .interval import compiled_interval
from .transcription import POLISH_BARRIERS, POLISH_LIMIT, Transcription, interval_layout, layout_key, marks_only_scene
from .unknowns import profiles
from .uncertainty import covariance

_CACHE: OrderedDict[tuple[str, bool], Transcription] = OrderedDict()
TRANSCRIPTIONS_KEPT = 8
"""Built NLPs kept in the process, the least recently used dropped first: one holds its CasADi graphs
and solvers, so a loop over many layouts would otherwise grow until the machine runs out of memory
(the compiled libraries stay cached on disk)."""
TRANSCRIPTION_MEMORY_BYTES = 4e9
"""Memory the kept NLPs may hold together (each measured as the process's resident-memory growth
while it was built), the least recently used dropped first; the newest is always kept. A large
scene's build takes about 5 GB (yaw-mark twin 10: seven marks, 286 survey points, 117 intervals), so
the count alone would let a loop over scenes outgrow the machine."""
WINDOW_MOVES = 2
"""Times a solve is repeated with its search windows (a mark's path times) moved to where the last
solution put them, when it ended at a window's edge."""
HOMOTOPY_REFINEMENTS = 1
"""Stages a start may insert (see :func:`_homotopy`) where a smoothing stage fails after a converged one."""
STATE_SCALE_FLOOR = {"x_m": 10.0, "y_m": 10.0, "psi_rad": 1.0, "u_mps": 5.0, "v_mps": 1.0, "r_radps": 0.5,
                     "s_m": 10.0}


def transcription(case: Case, compile: bool = True) -> Transcription:
    """The built NLP for the case's layout, from the in-process cache when it was built before."""
    key = (layout_key(case), compile)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    before = _resident_bytes()
    _CACHE[key] = tx = Transcription(case, compile)
    tx.memory_bytes = max(0, _resident_bytes() - before)
    while len(_CACHE) > 1 and (len(_CACHE) > TRANSCRIPTIONS_KEPT or
                               sum(t.memory_bytes for t in _CACHE.values()) > TRANSCRIPTION_MEMORY_BYTES):
        _CACHE.popitem(last=False)
    return tx


def _resident_bytes() -> int:
    """The process's resident memory (Linux ``/proc/self/statm``), 0 where it cannot be read."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _check(case: Case) -> None:
    if not isinstance(case, Case):
        hint = " (a forward problem: load the file with edsvs_opt.load_case)" if type(case).__name__ == "Problem" \
            else ""
        raise InputError(f"reconstruct expects a Case (from edsvs_opt.load_case), got {type(case).__name__}{hint}")
    if case.driver.index != "time":
        raise InputError("driver.index = 'distance': a reconstruction needs time-indexed driver tables",
                         field="driver.index")
    T = case.settings.horizon_s
    t = case.evidence.times()
    if len(t) and (t.min() < 0 or t.max() > T + 1e-9):
        bad = t[(t < 0) | (t > T + 1e-9)][0]
        raise InputError(f"evidence: observation at t = {bad:.3f} s lies outside the reconstruction horizon "
                         f"[0, {T:g}] s", field="evidence")


def _vectors(tx: Transcription, case: Case, eps: float, guess: dict[str, np.ndarray], C0: np.ndarray
             ) -> tuple[np.ndarray, ...]:
    """Scale, parameters, bounds and the unscaled initial point."""
    pr = case
    N = tx.N
    sx = np.array([max(STATE_SCALE_FLOOR[f], float(np.nanmax(np.abs(guess[f])))) for f in STATES.fields])
    sc = np.array([p.scale for p in tx.profiles])
    scale = np.concatenate([np.tile(sx, N + 1), np.repeat(sc, tx.nc_nodes) if len(sc) else [],
                            np.ones(len(tx.theta)), [d.scale for d in tx.decisions]])
    X0 = np.stack([guess[f] for f in STATES.fields])
    X0[IX["s_m"], 0] = 0.0
    w0 = np.concatenate([X0.T.ravel(), C0.ravel(order="F") if C0.size else [],
                         [pr.surface.friction_factor] * len(tx.theta),
                         _decision_starts(tx, case, guess)])
    lbw, ubw = decision_bounds(tx, case)
    w0 = np.clip(w0, lbw, ubw)
    params = parameter_vector(tx, case, eps, scale)
    if tx.n_lift:  # the lifted residuals start at their predictions
        w0[tx.lift_index] = np.asarray(tx.f_res(w0 / scale, params)[0]).ravel()[tx.lift_rows]
    return scale, params, lbw, ubw, w0


def _decision_starts(tx: Transcription, case: Case, guess: dict[str, np.ndarray]) -> list[float]:
    """The terms' decisions' starts (the lifted residuals' are set from the start's predictions)."""
    starts = case.evidence.decision_starts(case.settings, guess_context(case, guess, tx.node_times))
    return [starts[d.name] for d in tx.decisions[:len(tx.decisions) - tx.n_lift]] + [0.0] * tx.n_lift


def decision_bounds(tx: Transcription, case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the unscaled decision vector (profiles, friction factor, the evidence
    terms' decisions, initial speed and the initial pose where the settings bound them)."""
    pr, rec = case, case.settings
    lbw, ubw = np.full(tx.n_w, -np.inf), np.full(tx.n_w, np.inf)
    off = tx.n_x
    nodes = tx.node_times
    held: dict[str, list[tuple[float, float]]] = {}
    for term in case.evidence.terms:
        for kind, spans in term.held_inputs(rec).items():
            held.setdefault(kind, []).extend(spans)
    tol = 1e-9 * max(1.0, rec.horizon_s)
    for j, prof in enumerate(tx.profiles):
        idx = off + j + len(tx.profiles) * np.arange(tx.nc_nodes)
        lbw[idx], ubw[idx] = prof.lower, prof.upper
        for kind, spans in held.items():  # held at 0 over a span: every control node that shapes it
            if prof.name.startswith(kind):
                for t0, t1 in spans:
                    k0 = int(np.searchsorted(nodes, t0 + tol, side="right") - 1)  # the node at or before t0
                    k1 = int(np.searchsorted(nodes, t1 - tol, side="left"))  # the node at or after t1
                    near = np.arange(max(k0, 0), min(k1, len(nodes) - 1) + 1)
                    lbw[idx[near]], ubw[idx[near]] = 0.0, 0.0
    off += tx.n_c
    from .unknowns import theta_bounds

    for k, (lo, hi) in enumerate(theta_bounds(pr)):
        lbw[off + k], ubw[off + k] = lo, hi
    off += len(tx.theta)
    for k, d in enumerate(tx.decisions):
        lbw[off + k], ubw[off + k] = d.lower, d.upper
    if "initial_speed" in rec.unknowns:
        lo, hi = rec.bounds.get("initial_speed", (0.5, 90.0))
        c = math.cos(pr.initial.sideslip_rad) if "initial_sideslip" not in rec.unknowns else 1.0
        lbw[IX["u_mps"]], ubw[IX["u_mps"]] = lo * c, hi
    for name, f in (("initial_x", "x_m"), ("initial_y", "y_m"), ("initial_heading", "psi_rad"),
                    ("initial_yaw_rate", "r_radps"), ("initial_sideslip", None)):
        if name in rec.unknowns and name in rec.bounds and f is not None:
            lbw[IX[f]], ubw[IX[f]] = rec.bounds[name]
    return lbw, ubw


def parameter_vector(tx: Transcription, case: Case, eps: float, scale: np.ndarray) -> np.ndarray:
    """The NLP's parameter vector for ``case``: the scales, the model parameters at smoothing
    ``eps``, the inputs not reconstructed, the known initial state and the evidence."""
    pr, rec = case, case.settings
    pfix = pack_params(tx.structure, pr.vehicle, pr.surface, pr.driver.modes("brake"), pr.driver.modes("throttle"),
                       smoothing=eps, rest_blend_mps=rest_blend_speed(rec.timestep_s))
    driven = {f for p in tx.profiles for f in p.inputs}
    ufix = fixed_inputs(pr, tx.substep_times, driven).T  # INPUTS x (N M + 1)
    ini = pr.initial
    init = np.array([ini.x_m, ini.y_m, ini.heading_rad, ini.yaw_rate_radps, ini.speed_mps, ini.sideslip_rad])
    obs = np.concatenate([np.concatenate([o.values, o.sigma]) for o in pr.evidence.observations(rec)]
                         or [np.zeros(0)])
    return np.concatenate([scale, pfix, ufix.ravel(order="F"), init, obs])


def reconstruct(case: Case, *, compile: bool = True, verbose: bool = False,
                on_stage: Callable[[dict], None] | None = None) -> Reconstruction:
    """Find the inputs and initial state that make the EDSVS model reproduce the evidence.

    Direct multiple shooting over the same integrator step that :func:`edsvs_opt.simulate` runs,
    on the smooth twin of the model at the last smoothing width of ``case.settings.smoothing``,
    solved by IPOPT on the exact Hessian (or Gauss-Newton, by ``reconstruction.hessian``). Where the
    evidence shows loss of control, a second start (a simulated hypothesis or the track's guess, see
    :func:`~.guess.hypothesis_starts`) is solved when the first does not converge to a fit within
    :data:`~.result.FIT_WARNING_SIGMA` RMS of the evidence, or converges only on its second polish
    (:data:`~.transcription.POLISH_BARRIERS`: the first lost the approach's point, and the one from
    the approach's own barrier can settle in another local solution); where none does, every start again on
    the homotopy over all the widths, then on a finer one (:func:`schedules`); the converged attempt
    that fits best is kept. The solution is replayed through the exact model and the mismatch
    reported.

    Parameters
    ----------
    case : Case
        The forward problem, the evidence and the settings (:func:`~.case.load_case`; see
        ``docs/reconstruction.md``).
    compile : bool, keyword-only
        Compile the shooting interval and its Jacobian to C (cached on disk).
    verbose : bool, keyword-only
        Print IPOPT's iteration lines.
    on_stage : callable, keyword-only
        Called after each smoothing stage with its record (``smoothing``, ``status``, ``iterations``,
        ``success``, ``objective``, ``max_gap``: the largest shooting gap in units of the state scales;
        ``start``: 0 for the first start, 1 for the second).

    Returns
    -------
    Reconstruction
        Inputs and states, residuals per channel, solver status, 95 % intervals, replay mismatch.
        A failed solve still returns its last iterate, with messages saying what went wrong.
    """
    _check(case)
    t0 = time.perf_counter()  # the solve's time includes its initial guess
    nodes = np.linspace(0.0, case.settings.horizon_s, case.settings.intervals + 1)
    with ThreadPoolExecutor(2) as side:
        # the libraries not yet at hand meanwhile, on the core that the guesses' simulations leave idle:
        # the replay's (the arguments as simulate passes them, so that its build is the cached one; a
        # simulation asking for it meanwhile waits for it) and the interval's
        replay = (model_structure(case.problem), True, 0)
        early = [side.submit(build, *replay)] if compile and not build.done(*replay) else []
        track = initial_guess(case, nodes)
        case = replace(case, evidence=case.evidence.resolved(case.vehicle, guess_context(case, track, nodes), nodes))
        lay = interval_layout(case)
        if compile and not compiled_interval.done(lay, True):
            early.append(side.submit(compiled_interval, lay, True))
        profs = profiles(case)
        C_track = (np.stack([control_guess(case, p, track, nodes) for p in profs]) if profs else np.zeros((0, 0)))
        starts = hypothesis_starts(case, profs, track, C_track, nodes)
        t_wait = time.perf_counter()
        for job in early:
            job.result()
        build_s = time.perf_counter() - t_wait if early else 0.0
    t0 += build_s
    states, stages, moved = starts[0][0], [], 0
    while True:  # the first start's windows; moved where a solution reached their edge
        case = replace(case, evidence=case.evidence.resolved(case.vehicle, guess_context(case, states, nodes), nodes))
        t_build = time.perf_counter()
        cached = (layout_key(case), compile) in _CACHE
        tx = transcription(case, compile)
        build_s += 0.0 if cached else time.perf_counter() - t_build
        t0 += 0.0 if cached else time.perf_counter() - t_build
        attempts = []
        ok, memo = False, {}
        for schedule in schedules(case, moved > 0):
            for start, (guess, C0) in enumerate(starts):
                attempts.append(_homotopy(tx, case, guess, C0, verbose, on_stage, start, schedule, memo))
                fit = _fits(tx, attempts[-1])
                ok = ok or fit
                # a fit whose first polish failed may be a poorer local solution: the next start too
                if fit and attempts[-1][0][-1]["polish_barrier"] in (None, POLISH_BARRIERS[0]):
                    break
            if ok:
                break
        # the converged attempt that fits best, else the attempt that fits best; its stages are the last
        converged = [a for a in attempts if a[0][-1]["success"]]
        chosen = min(converged or attempts, key=lambda a: a[0][-1]["objective"])
        stages += [st for a in attempts if a is not chosen for st in a[0]] + chosen[0]
        _, w, params, scale, lbw, ubw, lam_g, lam_x = chosen
        X, C, _, D = (np.asarray(ca.evalf(v)) for v in tx.split(ca.DM(w)))
        values = {d.name: float(D[k, 0]) for k, d in enumerate(tx.decisions)}
        if moved >= WINDOW_MOVES or not np.all(np.isfinite(w)) or \
                not any(term.at_window_edge(values) for term in case.evidence.terms):
            break
        moved += 1
        states = {f: X[IX[f]] for f in STATES.fields}
        states["a_long"] = np.gradient(states["u_mps"], nodes)
        starts = [(states, C)]
    solve_s = time.perf_counter() - t0
    rec = _assemble(case, tx, w, params, scale, lbw / scale, ubw / scale, stages, build_s, solve_s,
                    np.asarray(lam_g).ravel(), np.asarray(lam_x).ravel())
    if rec.success and rec.covariance is not None and case.settings.priors:
        from .parametric import parameter_ranges

        rec.parameter_ranges = parameter_ranges(rec, dict(case.settings.priors))
    return rec


def _fits(tx: Transcription, attempt: tuple) -> bool:
    """Whether a homotopy attempt converged to a fit within :data:`~.result.FIT_WARNING_SIGMA` RMS of
    the evidence (a converged fit far from it is a local solution, or a sign to try the other starts)."""
    from .result import FIT_WARNING_SIGMA

    stages, w, params, scale = attempt[:4]
    if not stages[-1]["success"] or not np.all(np.isfinite(w)):
        return False
    r_ev = np.asarray(tx.f_res(w / scale, params)[0]).ravel()
    return not r_ev.size or fit_rms_sigma(channel_report(tx.observations, r_ev)) <= FIT_WARNING_SIGMA


def schedules(case: Case, moved: bool = False) -> list[tuple[float, ...]]:
    """The homotopies tried in turn, each from every start, until one converges to a fit within
    :data:`~.result.FIT_WARNING_SIGMA` RMS of the evidence: the last width of ``smoothing`` alone
    (unless ``reconstruction.homotopy`` says the homotopy first, :data:`~.settings.HOMOTOPIES`), then
    all of ``smoothing`` (each stage warm-started from the one before), then :func:`finer` (not after
    the windows ``moved``: the start is then a converged solution).

    Directly at the last width first where a track, survey points or an EDR time the motion: on the
    twin families with them it took half the iterations of the two-stage homotopy (spins 2,219
    against 4,072, straight braking 1,206 against 2,569) and found the same solutions, but for two
    straight brakings (one objective lower, one higher) and 11 of 20 spins, which moved between local
    solutions both ways (their z mean +0.54 -> +0.57, z sd 1.05 -> 0.96). A scene's start is a
    simulated hypothesis, farther off: there the direct solve failed on one yaw-mark scene of ten that
    the homotopy solves."""
    rec = case.settings
    sm = tuple(rec.smoothing)
    first = rec.homotopy == "always" or (rec.homotopy == "auto" and marks_only_scene(case))
    out: list[tuple[float, ...]] = []
    for sched in ([] if first else [sm[-1:]]) + [sm] + ([] if moved else [finer(sm)]):
        if sched not in out:
            out.append(sched)
    return out


def finer(smoothing: tuple[float, ...]) -> tuple[float, ...]:
    """The homotopy with a stage at the geometric mean between each two of ``smoothing``'s."""
    out = [smoothing[0]]
    for e in smoothing[1:]:
        out += [math.sqrt(out[-1] * e), e]
    return tuple(out)


def _homotopy(tx: Transcription, case: Case, guess: dict[str, np.ndarray], C0: np.ndarray, verbose: bool,
              on_stage: Callable[[dict], None] | None, start: int, schedule: tuple[float, ...] | None = None,
              memo: dict | None = None
              ) -> tuple[list[dict], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, Any, Any]:
    """The smoothing stages of ``schedule`` (default the settings') from one start (``start`` numbers it
    in the stage records). ``memo`` keeps each start's first stage: a finer homotopy that begins with
    the same width from the same start takes its result (recorded with 0 iterations) instead of
    solving it again.

    A stage that fails after a converged one is solved again from that one's solution, after a
    stage at the geometric mean of the two widths (a shorter continuation step), at most
    :data:`HOMOTOPY_REFINEMENTS` times per start.

    The last stage approaches its solution on the projected Hessian (``reconstruction.approach``); at
    a scene of marks alone (:func:`~.transcription.marks_only_scene`) every stage does, since there the
    start is a simulated hypothesis whose slides and lock-ups leave the exact Hessian strongly
    indefinite from the first iterate."""
    rec = case.settings
    lbg, ubg = tx.constraint_bounds()
    stages, w, lam_g, lam_x = [], None, None, None
    level = 5 if verbose else 0
    schedule, good, refined = list(schedule or rec.smoothing), None, 0
    warm_projected = marks_only_scene(case)  # the warm-up stages, too, on the projected Hessian first
    k = 0
    while k < len(schedule):
        eps = schedule[k]
        # the stages before the last only warm-start it: they get the (lower) stage limit
        last = k == len(schedule) - 1
        stage_limit = min(rec.stage_max_iterations, rec.max_iterations)
        scale, params, lbw, ubw, w0 = _vectors(tx, case, eps, guess, C0)
        key = (start, eps, last) if w is None else None  # a first stage from the start itself
        if memo is not None and key in memo:  # solved before, on another homotopy: the same result
            record, w, lam_g, lam_x = memo[key]
            stages.append(record | {"iterations": 0, "approach_iterations": 0, "retried_iterations": 0,
                                    "polish_barrier": None})
        else:
            start_w = (w0 if w is None else w) / scale
            kw: dict[str, Any] = {"x0": start_w, "p": params, "lbx": lbw / scale, "ubx": ubw / scale, "lbg": lbg,
                                  "ubg": ubg}
            if lam_g is not None:
                kw |= {"lam_g0": lam_g, "lam_x0": lam_x}
            projected = rec.approach == "projected" and tx.hess_projected is not None and (last or warm_projected)
            sol, st, before = _solve_stage(tx, kw, level, stage_limit, last, projected)
            w = np.asarray(sol["x"]).ravel() * scale
            lam_g, lam_x = sol["lam_g"], sol["lam_x"]
            g = np.asarray(sol["g"]).ravel()[:tx.n_gap]
            stages.append({"smoothing": eps, "status": st["return_status"],
                           "iterations": before["approach"] + before["retried"] + int(st["iter_count"]),
                           "approach_iterations": before["approach"], "retried_iterations": before["retried"],
                           "polish_barrier": before["barrier"],
                           "success": bool(st["success"]), "objective": float(sol["f"]),
                           "max_gap": float(np.max(np.abs(g))) if g.size else 0.0, "start": start})
            if memo is not None and key is not None:
                memo[key] = (stages[-1], w, lam_g, lam_x)
        if on_stage is not None:
            on_stage(stages[-1])
        finite = bool(np.all(np.isfinite(w)))
        if stages[-1]["success"] and finite:
            good = (eps, w, lam_g, lam_x)
        elif good is not None and refined < HOMOTOPY_REFINEMENTS:
            refined += 1
            schedule.insert(k, math.sqrt(good[0] * eps))  # then this stage again
            w, lam_g, lam_x = good[1:]
            continue
        if not finite:
            break
        k += 1
    return stages, w, params, scale, lbw, ubw, lam_g, lam_x


def _solve_stage(tx: Transcription, kw: dict[str, Any], level: int, limit: int, last: bool, projected: bool
                 ) -> tuple[dict, dict, dict]:
    """One homotopy stage from ``kw``: its solution, IPOPT's stats and what came before them: the
    iterations of a projected approach (``approach``) and of polishes that did not converge
    (``retried``), and the barrier the stats' polish started from (``barrier``, None without one).

    With ``projected`` (``reconstruction.approach = 'projected'``), IPOPT first runs on the projected
    Hessian to the warm-start tolerances. A warm-start stage that converges so is done; the last stage
    is then polished on the exact Hessian from that point and its multipliers, from each barrier of
    :data:`~.transcription.POLISH_BARRIERS` in turn until one converges (each but the last within
    :data:`~.transcription.POLISH_LIMIT` iterations). Where the projected run does
    not converge, its last iterate is polished from the approach's own barrier (the last of
    ``POLISH_BARRIERS``), and where that does not converge either, the stage is solved on the exact
    Hessian from ``kw``'s own start."""
    before: dict[str, Any] = {"approach": 0, "retried": 0, "barrier": None}
    if projected:
        pre = tx.solver(level, limit, warm_start=True, projected=True)
        sol = pre(**kw)
        st = pre.stats()
        finite = bool(np.all(np.isfinite(np.asarray(sol["x"]))))
        ok = bool(st["success"]) and finite
        if ok and not last:
            return sol, st, before
        before["approach"] = int(st["iter_count"])
        if last and finite:
            at = kw | {"x0": sol["x"], "lam_g0": sol["lam_g"], "lam_x0": sol["lam_x"]}
            # from an approach that did not settle (cycling near its solution), at its own barrier only
            barriers = POLISH_BARRIERS if ok else POLISH_BARRIERS[-1:]
            for k, barrier in enumerate(barriers):
                solver = tx.solver(level, min(POLISH_LIMIT, limit) if k < len(barriers) - 1 else None, polish=barrier)
                polished, pst = solver(**at), solver.stats()
                before["barrier"] = barrier
                if pst["success"] or (ok and k == len(barriers) - 1):
                    return polished, pst, before
                before["retried"] += int(pst["iter_count"])
            before["barrier"] = None
    solver = tx.solver(level, None if last else limit, warm_start=not last)
    return solver(**kw), solver.stats(), before


def _assemble(case: Case, tx: Transcription, w: np.ndarray, params: np.ndarray, scale: np.ndarray,
              lbw: np.ndarray, ubw: np.ndarray, stages: list[dict], build_s: float, solve_s: float,
              multipliers: np.ndarray, bound_multipliers: np.ndarray) -> Reconstruction:
    rec = case.settings
    ws = w / scale
    X, C, th, D = (np.asarray(ca.evalf(v)) for v in tx.split(ca.DM(w)))
    for j, prof in enumerate(tx.profiles):  # IPOPT may sit a hair outside a bound (bound_relax_factor)
        C[j] = np.clip(C[j], prof.lower, prof.upper)
    S, gaps, _ = (np.asarray(v) for v in tx.f_traj(ws, params))
    r_ev, r_reg, _ = (np.asarray(v).ravel() for v in tx.f_res(ws, params))
    # the homotopy's earlier stages only warm-start the last: the last stage's convergence decides
    ok = stages[-1]["success"] and np.all(np.isfinite(w))
    # replay through the exact model with the same step and the same inputs
    dt = rec.timestep_s
    x0 = X[:, 0]
    speed0 = float(math.hypot(x0[IX["u_mps"]], x0[IX["v_mps"]]))
    from ..problem import InitialState

    init = InitialState(x_m=float(x0[IX["x_m"]]), y_m=float(x0[IX["y_m"]]), heading_rad=float(x0[IX["psi_rad"]]),
                        speed_mps=speed0, sideslip_rad=float(math.atan2(x0[IX["v_mps"]], x0[IX["u_mps"]])),
                        yaw_rate_radps=float(x0[IX["r_radps"]]))
    surface = replace(case.surface, friction_factor=float(th[0, 0])) if tx.theta else case.surface
    replay_problem = replace(
        case.problem, initial=init, surface=surface,
        driver=replay_driver(case, tx.profiles, tx.node_times, C, tx.linear, dt),
        simulation=replace(case.simulation, timestep_s=dt, output_interval_s=dt, end_time_s=rec.horizon_s))
    replay = simulate(replay_problem) if np.all(np.isfinite(w)) else None
    channels = channel_report(tx.observations, r_ev)
    cov_info = covariance(tx, ws, params, scale, w, lbw, ubw, bound_multipliers) if ok else None
    messages = [] if ok else failure_messages(case, tx, stages, gaps, channels, speed0, scale)
    return Reconstruction(case=case, transcription=tx, w=w, X=X, C=C, theta=th.ravel(), decisions=D.ravel(),
                          substates=S, gaps=gaps, stages=stages, success=ok, build_time_s=build_s,
                          solve_time_s=solve_s, channels=channels, regularization=float(np.sum(r_reg**2)),
                          replay=replay, replay_problem=replay_problem, covariance=cov_info, messages=messages,
                          initial_speed_mps=speed0, multipliers=multipliers, bound_multipliers=bound_multipliers,
                          scale=scale, params=params)

"""Forward simulation: the compiled step chunk run until an EDSVS termination event.

The run ends at the first of: the end time; the vehicle at rest under braking (it never creeps
backward); wheel lift-off (a wheel load negative: the seed's "No Rollover Allowed"); roll or pitch
beyond 15 degrees (the seed's small-angle limit, fatal). Input that already violates the model's
assumptions at t = 0 is refused with an :class:`InputError` before the run.
"""

from __future__ import annotations

import math
import threading

import casadi as ca
import numpy as np

from .build import CHUNK_STEPS, OUTPUT_BLOCK, Built, build
from .errors import InputError
from .layout import INPUTS, OUTPUTS, STATES, STEP_OUTPUTS, WHEEL_NAMES, WHEELS, Layout
from .model import (
    DEFAULT_LOAD_TOLERANCE_G,
    ModelStructure,
    pack_params,
    rest_blend_speed,
)
from .problem import Problem, SimulationControls
from .results import MarkTracker, SimulationResult, merge_extremes, step_extremes
from .surface import G_MPS2

ROLL_PITCH_LIMIT_RAD = math.radians(15.0)
"""The seed's roll/pitch limit ("normally 15 degrees")."""


def model_structure(problem: Problem) -> ModelStructure:
    """The exact model's structure for a problem (its load loops stop once converged)."""
    return ModelStructure.fitted(problem.vehicle, problem.surface, load_iterations=problem.simulation.load_iterations,
                                 load_tolerance_g=DEFAULT_LOAD_TOLERANCE_G)


def problem_params(problem: Problem, structure: ModelStructure, smoothing: float = 0.0) -> np.ndarray:
    """The parameter vector of a problem (a smooth structure's rest blend from the problem's timestep)."""
    d = problem.driver
    blend = rest_blend_speed(problem.simulation.timestep_s) if structure.smooth else 0.0
    return pack_params(structure, problem.vehicle, problem.surface, d.modes("brake"), d.modes("throttle"),
                       smoothing=smoothing, rest_blend_mps=blend)


class ChunkCaller:
    """Calls a chunk Function on numpy memory through CasADi's buffer interface (no DM conversion).

    A large argument that is already a C-contiguous float array of the right size (a slice of a
    run's input table) is passed to the compiled code as it is; any other is copied into an array
    owned by this object. Results are written straight into the caller's arrays (rows ``(columns x
    rows)`` C-contiguous: CasADi's column-major matrices), so a run neither copies nor stacks its
    chunks. The compiled code only ever sees memory that outlives the call: the bound arrays are kept
    here until the next ``into``.
    """

    DIRECT = 64
    """Arguments of more elements than this are passed without a copy when their memory allows."""

    def __init__(self, f: "ca.Function") -> None:
        self.args = [np.zeros((f.size2_in(i), f.size1_in(i))) for i in range(f.n_in())]
        self.shapes = [(f.size2_out(i), f.size1_out(i)) for i in range(f.n_out())]
        self.buf, self.trigger = f.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a.reshape(-1)))
        self.direct = [False] * len(self.args)
        self.bound: list[np.ndarray] = []

    def into(self, outs: list[np.ndarray], *args: np.ndarray) -> None:
        """Evaluate with ``args`` and write result ``i`` into ``outs[i]`` (C-contiguous, its shape)."""
        for i, (o, shape) in enumerate(zip(outs, self.shapes)):
            if o.shape != shape or not o.flags.c_contiguous:
                raise ValueError(f"result {i}: expected a C-contiguous {shape} array, got {o.shape}")
            self.buf.set_res(i, memoryview(o.reshape(-1)))
        bound = list(outs)
        for i, (dst, src) in enumerate(zip(self.args, args)):
            if (dst.size > self.DIRECT and isinstance(src, np.ndarray) and src.dtype == np.float64
                    and src.flags.c_contiguous and src.size == dst.size):
                self.buf.set_arg(i, memoryview(src.reshape(-1)))
                self.direct[i] = True
                bound.append(src)
                continue
            if self.direct[i]:  # back to the owned array
                self.buf.set_arg(i, memoryview(dst.reshape(-1)))
                self.direct[i] = False
            dst[...] = np.reshape(src, dst.shape)
        self.bound = bound
        self.trigger()


_WORK = threading.local()


def _caller(f: "ca.Function") -> ChunkCaller:
    """This thread's :class:`ChunkCaller` of ``f``, made once (a buffer costs about 0.05 ms)."""
    callers = getattr(_WORK, "callers", None)
    if callers is None:
        callers = _WORK.callers = {}
    hit = callers.get(id(f))
    if hit is None or hit[0] is not f:
        hit = callers[id(f)] = (f, ChunkCaller(f))
    return hit[1]


_STEP_COLUMNS = [OUTPUTS.index(f) for f in STEP_OUTPUTS.fields]
_ITERATE = [STEP_OUTPUTS.index("load_fx_N"), STEP_OUTPUTS.index("load_fy_N")]


def _work_array(name: str, rows: int, cols: int) -> np.ndarray:
    """This thread's work array ``name`` (at least ``rows`` x ``cols``), reused from run to run.

    A fresh multi-megabyte array costs a page fault per 4 kB page at its first touch, about as long
    as the compiled chunks take to fill it; a result keeps copies of the rows it needs only. The
    arrays of the thread's longest run so far stay allocated (about 0.2 kB per step).
    """
    a = getattr(_WORK, name, None)
    if a is None or a.shape[0] < rows or a.shape[1] != cols:
        a = np.empty((rows, cols))
        setattr(_WORK, name, a)
    return a[:rows]


def _outputs_at(built: Built, X: np.ndarray, U: np.ndarray, p: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Every output (rows = points, :data:`OUTPUTS` columns) at the states ``X``, inputs ``U`` and load
    iterates ``F`` (rows ``load_fx_N, load_fy_N``), in compiled blocks of
    :data:`~edsvs_opt.build.OUTPUT_BLOCK` points."""
    B, n = OUTPUT_BLOCK, len(X)
    call = _caller(built.outputs_block)
    full = -(-n // B) * B
    Y = np.empty((full, len(OUTPUTS)))
    xdot = np.empty((B, X.shape[1]))
    pad = [np.empty((full, a.shape[1])) for a in (X, U, F)]
    for a, b in zip(pad, (X, U, F)):
        a[:n], a[n:] = b, b[-1]  # the last block padded with the last point
    for k in range(0, full, B):
        call.into([xdot, Y[k:k + B]], pad[0][k:k + B], pad[1][k:k + B], p, pad[2][k:k + B])
    return Y[:n]


MAX_OUTPUT_BYTES = 2e9
"""Largest memory a run's output rows may need (their arrays and CSV text), refused before the run."""

OUTPUT_ROW_BYTES = 8 * (len(STATES) + len(STEP_OUTPUTS) + len(INPUTS) + 2 * len(OUTPUTS)) + 600
"""Memory per output row: its states, step outputs, inputs, outputs and trajectory columns (8 bytes
each), and about 600 bytes of CSV text."""


def _check_memory(sim: SimulationControls) -> None:
    """Refuse, before the run, output rows that would not fit in :data:`MAX_OUTPUT_BYTES` (a run's own
    arrays are a chunk's, whatever its length)."""
    rows = sim.n_steps // sim.output_every + 2
    need = rows * OUTPUT_ROW_BYTES
    if need > MAX_OUTPUT_BYTES:
        raise InputError(f"simulation.output_interval = {sim.output_interval_s:g} s: {rows:,} output rows over "
                         f"{sim.end_time_s:g} s would need about {need / 1e9:.1f} GB of memory; expected at most "
                         f"{MAX_OUTPUT_BYTES / 1e9:g} GB (a longer output interval or a shorter end time)",
                         field="simulation.output_interval")


def _check_start(problem: Problem, y0: np.ndarray) -> None:
    """Refuse a start the model cannot run from; ``y0`` the :data:`STEP_OUTPUTS` at t = 0."""
    Y = STEP_OUTPUTS.view(y0)
    for w in WHEELS:
        fz = Y.wheel("fz", w, "_N")
        if fz < 0:
            raise InputError(f"initial state: the {WHEEL_NAMES[w]} wheel load is {fz:.0f} N at t = 0; the model "
                             f"needs every wheel on the ground (check surface slopes and CG height)", field="initial")
    for name in ("roll", "pitch"):
        ang = Y[f"{name}_rad"]
        if abs(ang) > ROLL_PITCH_LIMIT_RAD:
            s = problem.surface
            raise InputError(f"surface.grade = {s.grade * 100:g} %, surface.cross_slope = {s.cross_slope * 100:g} %: "
                             f"the vehicle's {name} at its initial heading is {math.degrees(ang):.1f} deg, beyond the "
                             f"15 deg small-angle limit of the model", field="surface")


def _span(layout: Layout, names: list[str]) -> slice:
    """The columns of ``names`` in ``layout`` as a slice (a view, no copy): they must be adjacent."""
    idx = [layout.index(f) for f in names]
    if idx != list(range(idx[0], idx[0] + len(idx))):
        raise ValueError(f"{names} are not adjacent in the {layout.name} layout")
    return slice(idx[0], idx[-1] + 1)


_FZ = _span(STEP_OUTPUTS, [f"fz_{w}_N" for w in WHEELS])
_ROLL_PITCH = _span(STEP_OUTPUTS, ["roll_rad", "pitch_rad"])
_BRAKES = _span(INPUTS, [f"brake_{w}" for w in WHEELS])
_UVR = _span(STATES, ["u_mps", "v_mps", "r_radps"])


def _first_row(flags: np.ndarray) -> int:
    """Index of the first True, or the length if none."""
    return int(np.argmax(flags)) if flags.any() else len(flags)


STALL_SHARE = 1e-3
"""A braked vehicle below ``g dt`` whose speed changes by less than this share of ``g dt`` in a step
has stalled within the step (at rest)."""


def _first_event(problem: Problem, X: np.ndarray, Y: np.ndarray, U: np.ndarray, t0: float) -> tuple[int, str, str]:
    """First event in a chunk: (index of the last kept state in X, termination, message) or (-1, '', '').

    ``X[j]`` is the state before step ``j``, ``X[j + 1]`` after it; ``Y[j]`` the :data:`STEP_OUTPUTS`
    at ``X[j]``. Each test is a few whole-array operations (this runs once per chunk).
    """
    dt = problem.simulation.timestep_s
    n = Y.shape[0]
    fz = Y[:, _FZ]
    rp = Y[:, _ROLL_PITCH]
    brakes = U[:, _BRAKES]
    # the common case in a few whole-chunk reductions (a NaN fails a test); on a level road roll and
    # pitch are exactly 0
    level = not problem.surface.sloped
    if (fz.min() >= 0 and (level or (rp.max() <= ROLL_PITCH_LIMIT_RAD and rp.min() >= -ROLL_PITCH_LIMIT_RAD))
            and np.isfinite(X[-1]).all() and not brakes.max() > 0):
        return -1, "", ""
    braking = brakes.max(axis=1) > 0
    j_lift = _first_row((fz < 0).any(axis=1))
    tilt = np.abs(Y[:, _ROLL_PITCH]).max(axis=1) > ROLL_PITCH_LIMIT_RAD
    j_tilt = _first_row(tilt)
    j_bad = _first_row(~np.isfinite(X[1:]).all(axis=1))
    j_rest = n
    if braking.any():
        u, v, r = X[:, _UVR].T
        v_rest = problem.simulation.rest_speed_mps
        speed = np.hypot(u, v)
        # Heun's predictor can reverse the velocity within a step and its corrector undo it: the two
        # stages' sliding forces cancel and the state stalls at a speed below the g dt one step removes
        stalled = (speed[:-1] < G_MPS2 * dt) & (np.abs(speed[1:] - speed[:-1]) <= STALL_SHARE * G_MPS2 * dt)
        stopped = (speed[1:] < v_rest) | (u[1:] * u[:-1] + v[1:] * v[:-1] <= 0) | stalled
        j_rest = _first_row(braking & stopped & (np.abs(r[1:]) * (0.5 * problem.vehicle.wheelbase_m) < v_rest))
    # (row, priority, termination, message) of each event; the earliest wins, ties by priority
    candidates = []
    if j_lift < n:
        j = j_lift
        w = WHEELS[int(np.argmax(fz[j] < 0))]
        candidates.append((j, 0, "wheel_lift_off",
                           f"wheel lift-off at t = {t0 + j * dt:.3f} s: the {WHEEL_NAMES[w]} wheel load went negative "
                           f"({fz[j, WHEELS.index(w)]:.1f} N); run halted (yaw-plane model, no rollover)"))
    if j_tilt < n:
        j = j_tilt
        roll, pitch = Y[j, _ROLL_PITCH]
        candidates.append((j, 1, "excessive_roll_pitch",
                           f"Excessive Roll or Pitch at t = {t0 + j * dt:.3f} s: roll "
                           f"{math.degrees(roll):.1f} deg, pitch {math.degrees(pitch):.1f} deg "
                           f"exceed 15 deg; run terminated (fatal)"))
    if j_rest < n:
        j = j_rest
        candidates.append((j + 1, 2, "at_rest", f"vehicle at rest at t = {t0 + (j + 1) * dt:.3f} s"))
    if j_bad < n:
        j = j_bad
        candidates.append((j, 3, "numerical_failure",
                           f"the state became non-finite at t = {t0 + (j + 1) * dt:.3f} s; run halted"))
    if not candidates:
        return -1, "", ""
    j, _, term, msg = min(candidates)
    return j, term, msg


def simulate(problem: Problem, *, compile: bool = True, structure: ModelStructure | None = None,
             smoothing: float = 0.0) -> SimulationResult:
    """Run the exact EDSVS model forward from the problem's initial state.

    Parameters
    ----------
    problem : Problem
        Vehicle, surface, initial state, driver tables and simulation controls (SI).
    compile : bool, keyword-only
        Use the C-compiled, disk-cached step chunk (default) or CasADi's virtual machine.
    structure : ModelStructure, keyword-only
        The model to run; default the exact EDSVS model (the smooth twin of a reconstruction
        replays its shooting solution exactly).
    smoothing : float, keyword-only
        The smooth twin's width (with a smooth ``structure``).

    Returns
    -------
    SimulationResult
        Named arrays at the output interval, termination reason and messages, tire marks.
    """
    if not isinstance(problem, Problem):
        raise InputError(f"simulate expects a Problem (from edsvs_opt.load_problem), got {type(problem).__name__}")
    sim, drv = problem.simulation, problem.driver
    structure = structure or model_structure(problem)
    p = problem_params(problem, structure, smoothing)
    distance = drv.index == "distance"
    table = drv.merged() if distance else None
    rows = len(table) // (1 + len(INPUTS)) if distance else 0
    built = build(structure, compile, rows)

    x0 = problem.initial.vector()
    _check_memory(sim)

    dt, n, C, every = sim.timestep_s, sim.n_steps, CHUNK_STEPS, sim.output_every
    call = _caller(built.sim_chunk)
    # one chunk's arrays, reused: row j of Xc is the state before step k + j (row C after the chunk's
    # last step), row j of Yc the step outputs there, of Uc the inputs; the run keeps only its output
    # rows, the tire marks' points and the extremes, so memory grows with the output, not the steps
    Xc, Yc = _work_array("X", C + 1, len(x0)), _work_array("Y", C, len(STEP_OUTPUTS))
    Uc = _work_array("U", C + 1, len(INPUTS))
    Xc[0] = x0
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (X, Y, U) at the output rows, per chunk
    marks = MarkTracker(problem.vehicle, dt, every)
    extremes: dict = {}
    u_before = None  # the inputs of the step before the current chunk
    k = 0
    termination, messages = "end_time", []
    while True:
        if not distance:
            drv.values_at(np.arange(k, k + C + 1) * dt, out=Uc)
        outs = [Xc[1:], Yc]
        if distance:
            call.into(outs, Xc[0], table, p, dt)
        else:
            call.into(outs, Xc[0], Uc[:C], Uc[1:], p, dt)
        if k == 0:  # the outputs at t = 0 come first: refuse a start the model cannot run from
            _check_start(problem, Yc[0])
        m = min(C, n - k)
        if distance:
            Uc[:m] = drv.values_at(STATES.view(Xc[:m].T).s_m)
        j, term, msg = _first_event(problem, Xc[:m + 1], Yc[:m], Uc[:m], k * dt)
        used = j if j >= 0 else m  # rows k .. k + used - 1 are done; row k + used is the next start
        rows = np.arange(-k % every, used, every)
        kept.append((Xc[rows], Yc[rows], Uc[rows]))  # copies (an index array)
        if used:
            marks.feed(Xc[:used], Yc[:used])
            extremes = merge_extremes(extremes, step_extremes(Yc[:used]))
            u_before = Uc[used - 1].copy()
        if j >= 0:
            termination, k = term, k + j
            messages.append(msg)
            break
        k += m
        if k >= n:
            messages.append(f"end time reached at t = {n * dt:.3f} s")
            break
        Xc[0] = Xc[m]
    x_last = np.array(Xc[used])
    # the final state keeps the last step's start inputs; it was no step's start: its outputs by a load solve
    u_last = u_before if u_before is not None and k > 0 else np.array(Uc[0])
    y_last = np.empty((1, len(OUTPUTS)))
    _caller(built.outputs).into([np.empty((1, len(x0))), y_last], x_last, u_last, p)
    y_step = y_last[:, _STEP_COLUMNS]
    marks.feed(x_last[None, :], y_step)
    extremes = merge_extremes(extremes, step_extremes(y_step))
    X_keep = np.concatenate([c[0] for c in kept] + [x_last[None, :]])
    Y_keep = np.concatenate([c[1] for c in kept] + [y_step])
    inputs = np.concatenate([c[2] for c in kept] + [u_last[None, :]])
    # every output at the output rows, from the steps' load iterates; the step outputs (which drove
    # the events and hold the larger of both stages' load residuals) as the steps gave them
    Y_out = _outputs_at(built, X_keep, inputs, p, Y_keep[:, _ITERATE])
    Y_out[:, _STEP_COLUMNS] = Y_keep
    keep = np.append(np.arange(0, k, every), k)
    return SimulationResult(problem=problem, time_s=keep * dt, states=X_keep, outputs=Y_out, inputs=inputs,
                            termination=termination, termination_time_s=float(k * dt), messages=messages,
                            tire_marks=marks.finish(), compiled=built.compiled, extremes=extremes)

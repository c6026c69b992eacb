"""Intervals that include what is not known, by Monte Carlo: the reconstruction re-solved with the fixed
parameters drawn from their priors, hot-started from the nominal solution, on any executor.

Every draw is made up front from one seeded generator and each re-solve starts from the same nominal
point, so the result is the same on any executor and any number of workers; a task carries the case
(no client path), and a worker builds the NLP itself (from its compile cache, or compiling).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ..errors import InputError
from .evidence_priors import apply_prior, prior_path, track_headings
from .case import Case
from .context import IX
from .parametric import _check, _resolved
from .uncertainty import Z95

@dataclass(frozen=True)
class MonteCarloRanges:
    """The initial speed over re-solves with the parameters drawn from their priors (SI).

    ``speeds_mps`` holds the re-solved initial speed of every converged draw, in draw order, and
    ``draws`` those draws' parameter values (SI, by path); ``parameter_sd_mps`` is the speeds' sd
    (what the parameters alone spread), ``total_sd_mps`` adds the measurement sd in quadrature, and
    ``ci95_mps`` is the nominal speed +- 1.96 ``total_sd_mps`` (the quantiles of the re-solved speeds
    themselves are in :meth:`summary`), to set beside the linearised interval. ``iterations`` holds
    IPOPT's iterations of every draw, converged or not, in draw order.
    """

    initial_speed_mps: float
    speeds_mps: np.ndarray
    draws: dict
    converged: int
    samples: int
    measurement_sd_mps: float
    parameter_sd_mps: float
    total_sd_mps: float
    ci95_mps: tuple[float, float]
    iterations: np.ndarray | None = None

    def summary(self) -> dict[str, Any]:
        return {"samples": self.samples, "converged": self.converged, "parameter_sd_mps": self.parameter_sd_mps,
                "total_sd_mps": self.total_sd_mps, "initial_speed_ci95_mps": list(self.ci95_mps),
                "initial_speed_quantiles_mps": {q: float(np.quantile(self.speeds_mps, q / 100))
                                                for q in (2.5, 50, 97.5)} if len(self.speeds_mps) else None}


@dataclass(frozen=True)
class ReSolveTask:
    """What a worker needs to re-solve draws of a reconstruction, carried whole by each task.

    The worker rebuilds the NLP from ``case`` (:func:`~.solve.transcription`: built once per
    process, its compiled libraries from the worker's own disk cache or compiled there), never from a
    path on the client's disk: ``case`` names no file (its problem's ``path`` is None, the evidence is
    data), the nominal solution travels as numbers.

    Attributes
    ----------
    case : Case
        The reconstruction case at its nominal parameters (``case.problem.path`` None).
    paths : tuple of str
        The parameter paths drawn, in the order of a draw's values.
    w_scaled : ndarray
        The nominal solution in IPOPT's scaled variables (the warm start).
    scale : ndarray
        The decision variables' scales (unscaled = scaled * scale).
    multipliers : ndarray
        IPOPT's constraint multipliers at the nominal solution (the warm start).
    compile : bool
        Whether the NLP runs compiled C (as the nominal reconstruction did) or CasADi's virtual machine.
    bound_multipliers : ndarray, optional
        IPOPT's bound multipliers at the nominal solution: with them every draw starts hot
        (:data:`HOT_START`); without them, from the nominal point at the settings' barrier.
    headings : ndarray, optional
        The nominal solution's heading at the track's times (rad), for a prior on the tracked point
        (:mod:`.evidence_priors`).
    """

    case: Case
    paths: tuple[str, ...]
    w_scaled: np.ndarray
    scale: np.ndarray
    multipliers: np.ndarray
    compile: bool = True
    bound_multipliers: np.ndarray | None = None
    headings: np.ndarray | None = None


HOT_START = {"mu_init": 1e-8, "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
             "warm_start_mult_bound_push": 1e-9}
"""IPOPT options of a re-solve that starts from the nominal solution with all its multipliers: the
barrier starts near where the nominal solve ended instead of at the settings' 1e-3, and the start is
not pushed off its bounds. Measured per re-solve against a start from the nominal point and constraint
multipliers alone: 4.0 against 6.6 iterations on the video lane change (friction, mass and CG height
priors), 4.0 against 9.8 on the braking twin (``uniform(0.9, 1.1)`` friction), 8.0 against 12.8 with
``uniform(0.7, 1.3)``, 160 against 260 on ``yaw_to_rest`` (12, 12, 16 and 8 draws); the same draws
converge (all but 3 of ``yaw_to_rest``'s 8 either way, at its 600-iteration limit), to the same speeds
within 4e-7 m/s."""

_HOT_SOLVERS: dict[int, tuple[Any, Any]] = {}
"""The :data:`HOT_START` solver of each transcription (by id, the transcription kept alive with it)."""


_SOLVE_LOCK = threading.Lock()
"""One IPOPT solve at a time per process: threads of one process (a thread pool, a Dask worker's
threads) share its cached NLP, whose solver and linear solver are not safe to run concurrently."""


def resolve_draws(task: ReSolveTask, indices: Sequence[int], values: np.ndarray
                  ) -> list[tuple[int, bool, float, int]]:
    """The task of a batch of draws: re-solve each and return ``(index, converged, speed_mps, iterations)``.

    Runs where the executor puts it and needs only its arguments: the NLP is rebuilt from
    ``task.case`` in this process (once; later batches reuse it). Each draw starts from the nominal
    solution and multipliers, so its result depends on its values alone, not on the batch or the worker.
    """
    from .solve import transcription

    with _SOLVE_LOCK:
        tx = transcription(task.case, task.compile)
        return _resolve(tx, task, indices, values)


def _resolve(tx: Any, task: ReSolveTask, indices: Sequence[int], values: np.ndarray
             ) -> list[tuple[int, bool, float, int]]:
    from .solve import decision_bounds, parameter_vector

    case, scale = task.case, task.scale
    if tx.n_w != len(task.w_scaled):
        raise RuntimeError(f"the rebuilt NLP has {tx.n_w} decision variables, the nominal solution "
                           f"{len(task.w_scaled)}: the task does not belong to this case")
    eps = case.settings.smoothing[-1]
    lbw, ubw = (b / scale for b in decision_bounds(tx, case))
    lbg, ubg = tx.constraint_bounds()
    start = {"x0": task.w_scaled, "lam_g0": task.multipliers}
    if task.bound_multipliers is None:
        solver = tx.solver(0, None)
    else:
        solver = hot_solver(tx)
        start["lam_x0"] = task.bound_multipliers
    paths = [prior_path(p, field="priors") for p in task.paths]
    iu, iv = IX["u_mps"], IX["v_mps"]
    out = []
    for i, row in zip(indices, values):
        drawn = case
        for path, v in zip(paths, row):
            drawn = apply_prior(path, drawn, float(v), task.headings)
        sol = solver(p=parameter_vector(tx, drawn, eps, scale), lbx=lbw, ubx=ubw, lbg=lbg,
                     ubg=ubg, **start)
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel() * scale
        ok = bool(st["success"]) and bool(np.all(np.isfinite(w)))
        out.append((int(i), ok, math.hypot(w[iu], w[iv]) if ok else math.nan, int(st["iter_count"])))
    return out


def hot_solver(tx: Any) -> Any:
    """The transcription's IPOPT solver with :data:`HOT_START` (built once per transcription)."""
    if id(tx) not in _HOT_SOLVERS or _HOT_SOLVERS[id(tx)][0] is not tx:
        opts = {**tx.opts, "ipopt": {**tx.opts["ipopt"], **HOT_START, "print_level": 0}}
        _HOT_SOLVERS[id(tx)] = (tx, ca.nlpsol("reconstruction_mc", "ipopt", tx.nlp, opts))
    return _HOT_SOLVERS[id(tx)][1]


def hot_start(rec: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The nominal solution with all its multipliers, scaled: ``rec``'s own where it keeps its bound
    multipliers, else ``rec`` re-solved once by the settings' last stage from its own solution (a few
    iterations); None when that re-solve does not converge."""
    from .solve import decision_bounds, parameter_vector

    case, tx, scale = rec.case, rec.transcription, rec.scale
    if rec.bound_multipliers is not None and rec.multipliers is not None:
        return tuple(np.asarray(v, dtype=float).ravel()  # type: ignore[return-value]
                     for v in (rec.w / scale, rec.multipliers, rec.bound_multipliers))
    eps = case.settings.smoothing[-1]
    lbw, ubw = (b / scale for b in decision_bounds(tx, case))
    lbg, ubg = tx.constraint_bounds()
    solver = tx.solver(0, None)
    sol = solver(x0=rec.w / scale, p=parameter_vector(tx, case, eps, scale), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg,
                 lam_g0=rec.multipliers)
    if not solver.stats()["success"]:
        return None
    return tuple(np.asarray(sol[k], dtype=float).ravel() for k in ("x", "lam_g", "lam_x"))  # type: ignore[return-value]


def monte_carlo_ranges(rec: Any, priors: Mapping[str, Any], samples: int = 200, seed: int | None = None,
                       executor: Executor | None = None, *, workers: int | None = None,
                       batch_size: int | None = None, progress: bool | None = None) -> MonteCarloRanges:
    """The initial speed's range by re-solving with the parameters drawn from their priors.

    Each draw is solved by IPOPT on the last smoothing stage, hot-started from ``rec``'s solution and
    all its multipliers (:data:`HOT_START`; a few iterations where the parameters move the solution
    little; the bound multipliers from one re-solve of the nominal problem first). Every draw is
    made up front from one generator seeded by ``seed``, and each re-solve starts from the same
    nominal point, so the result is the same on any executor and any number of workers. The
    executor conventions are :func:`edsvs_opt.sweep`'s.

    Parameters
    ----------
    rec : Reconstruction
        A solved reconstruction (with its covariance).
    priors : mapping
        As for :func:`parameter_ranges`: parameter path to a distribution (values with units).
    samples : int
        Draws (>= 2).
    seed : int, optional
        Seed (>= 0) of the ``numpy.random.Generator`` the draws come from, in the order of ``priors``.
    executor : concurrent.futures.Executor, optional
        Where the batches of re-solves run (a Dask ``Client.get_executor()`` works unchanged): each task
        carries the case, the nominal solution and its batch's draws (:class:`ReSolveTask`), and its
        worker rebuilds the NLP. Default: a process pool of ``workers`` processes, shut down at the end.
    workers : int, keyword-only
        Processes of the default pool (default the machine's cores); 1 re-solves in this process, on
        ``rec``'s own NLP.
    batch_size : int, keyword-only
        Draws per task (default up to :data:`edsvs_opt.sweeps.MAX_BATCH`, about four tasks per worker).
    progress : bool, keyword-only
        A tqdm progress bar (default: on a terminal when tqdm is installed).

    Returns
    -------
    MonteCarloRanges
        The converged draws' speeds (m/s) and values (SI), their sd, the total sd and 95 % interval
        (m/s), and how many of the ``samples`` re-solves converged.

    Raises
    ------
    InputError
        For a reconstruction that did not solve, bad priors, a bad ``samples``, ``seed``,
        ``executor``, ``workers`` or ``batch_size``, or a draw the problem's validation refuses
        (naming the draw and its values), all before any re-solve.
    """
    from ..sweeps import SweepPlan, _progress, check_run_options, run_batches

    _check(rec, priors)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise InputError(f"samples = {samples!r}: expected a whole number >= 2", field="samples")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise InputError(f"seed = {seed!r}: expected a whole number >= 0", field="seed")
    check_run_options(executor, workers, batch_size)
    samples = int(samples)
    case, tx = rec.case, rec.transcription
    resolved = _resolved(case, priors)
    rng = np.random.default_rng(seed)
    values = np.column_stack([d.draw(rng, samples) for _, d in resolved])  # every draw up front
    plan = SweepPlan(tuple(p for p, _ in resolved), values)
    plan.check(case.problem)  # a draw the problem refuses (a negative friction factor) is an error now
    with _SOLVE_LOCK:
        hot = hot_start(rec)
    if hot is None:  # re-solves from the nominal point and constraint multipliers, at the settings' barrier
        hot = (np.asarray(rec.w / rec.scale, dtype=float), np.asarray(rec.multipliers, dtype=float).ravel(), None)
    task = ReSolveTask(replace(case, problem=replace(case.problem, path=None)), tuple(p.path for p, _ in resolved),
                       hot[0], np.asarray(rec.scale, dtype=float), hot[1], bool(tx.compile), hot[2],
                       track_headings(rec))
    ok = np.zeros(samples, dtype=bool)
    speeds = np.full(samples, math.nan)
    iterations = np.zeros(samples, dtype=int)
    bar = _progress(samples, 0, progress, desc="re-solves", unit="solve")

    def finished(rows: list[tuple[int, bool, float, int]]) -> None:
        for i, good, v, it in rows:
            ok[i], speeds[i], iterations[i] = good, v, it
        bar.update(len(rows))

    try:
        if executor is None and (workers or os.cpu_count() or 1) == 1:
            # in this process, on rec's own NLP (no rebuild, whatever was cached), one draw at a time
            with _SOLVE_LOCK:
                for i in range(samples):
                    finished(_resolve(tx, task, [i], values[i:i + 1]))
        else:
            run_batches(resolve_draws, (task,), list(range(samples)), values, (), finished, executor, workers,
                        batch_size, preload=PRELOAD)
    finally:
        bar.close()
    kept = np.flatnonzero(ok)
    speeds_a = speeds[kept]
    meas = float(rec.covariance.initial_speed_sd_mps)
    psd = float(np.std(speeds_a, ddof=1)) if len(speeds_a) > 1 else math.nan
    total = math.sqrt(meas**2 + psd**2)
    v0 = float(rec.initial_speed_mps)
    return MonteCarloRanges(v0, speeds_a, {p.path: values[kept, k] for k, (p, _) in enumerate(resolved)},
                            len(speeds_a), samples, meas, psd, total, (v0 - Z95 * total, v0 + Z95 * total),
                            iterations)


PRELOAD = ("edsvs_opt.reconstruction.monte_carlo", "edsvs_opt.reconstruction.solve")
"""Modules a fork server imports once for the Monte Carlo's default pool."""

"""Sweeps and Monte Carlo of forward simulations, on any ``concurrent.futures.Executor``.

:func:`sweep` draws every sample up front from one seeded generator, checks each against the
problem's validation (an impossible value is refused before anything runs), and runs the samples in
batches on an executor: a local process pool over the machine's cores by default, or any other
(a thread pool, a Dask ``Client.get_executor()``). A task carries the problem itself (a picklable
frozen dataclass, without its file path), the parameter paths and its samples' values; the worker
loads or builds its own model (:func:`edsvs_opt.build.build`, cached per process and on the worker's
disk), so one compiled step serves every sample of a worker, each sample stopping at its own
termination event. With ``out`` each finished sample is appended to ``out/sweep.jsonl`` as it
completes, so an interrupted sweep resumes where it stopped; the table is written to
``out/sweep.csv`` at the end.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing
import os
import sys
import threading
import warnings
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .distributions import Distribution, parse_spec
from .errors import InputError
from .layout import WHEELS
from .paths import ParameterPath, parameter_path
from .problem import Problem

JOURNAL = "sweep.jsonl"
"""The file of finished samples in a sweep's output directory (one JSON line each)."""
TABLE = "sweep.csv"
"""The sweep's table in its output directory."""
MAX_BATCH = 25
"""Most samples per task (a task's overhead is about a millisecond; a sample about five)."""


@dataclass(frozen=True)
class SweepPlan:
    """What a sweep runs: the paths and one row of SI values per sample.

    Attributes
    ----------
    paths : tuple of ParameterPath
    values : ndarray (samples, paths)
        SI values: grids as a Cartesian product (first path slowest), each grid point repeated for
        ``samples`` draws of the distributions when both are given.
    """

    paths: tuple[ParameterPath, ...]
    values: np.ndarray
    grid: tuple[bool, ...] = ()

    @property
    def columns(self) -> list[str]:
        return [p.column for p in self.paths]

    def problem_at(self, problem: Problem, i: int) -> Problem:
        """The problem with sample ``i``'s values."""
        for path, v in zip(self.paths, self.values[i]):
            problem = path.set(problem, float(v))
        return problem

    def check(self, problem: Problem) -> None:
        """Refuse, before anything runs, a sample that the problem's validation refuses.

        Raises
        ------
        InputError
            Naming the first such sample, its values and the reason.
        """
        for k in range(len(self.values)):
            try:
                self.problem_at(problem, k)
            except InputError as exc:
                shown = ", ".join(f"{p.path} = {v:.6g}{(' ' + p.unit) if p.unit else ''}" for p, v in
                                  zip(self.paths, self.values[k]))
                raise InputError(f"sample {k} ({shown}): {exc}", field=exc.field) from None


def plan_sweep(problem: Problem, vary: Mapping[str, Any], samples: int | None = None,
               seed: int | None = None) -> SweepPlan:
    """Resolve ``vary`` and draw every sample (see :func:`sweep`); each sample is checked against the
    problem's validation, so an impossible value is an :class:`InputError` before any run."""
    if not isinstance(problem, Problem):
        raise InputError(f"sweep expects a Problem (from edsvs_opt.load_problem), got {type(problem).__name__}")
    if not isinstance(vary, Mapping) or not vary:
        raise InputError(f"vary = {vary!r}: expected a mapping of parameter paths to grids or distributions, such "
                         f"as {{'surface.friction_factor': 'uniform(0.6, 0.9)'}}", field="vary")
    paths = tuple(parameter_path(k) for k in vary)
    seen = [p.path for p in paths]
    dup = sorted({p for p in seen if seen.count(p) > 1})
    if dup:
        raise InputError(f"vary: {dup[0]!r} given twice", field="vary")
    specs = [parse_spec(v, p) for p, v in zip(paths, vary.values())]
    grids = [i for i, s in enumerate(specs) if isinstance(s, list)]
    dists = [i for i, s in enumerate(specs) if isinstance(s, Distribution)]
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, (int, np.integer))
                                or samples < 1):
        raise InputError(f"samples = {samples!r}: expected a whole number >= 1", field="samples")
    if dists and samples is None:
        raise InputError(f"samples: missing; {paths[dists[0]].path} has a distribution, so the number of draws "
                         f"is needed (e.g. samples=400)", field="samples")
    if not dists and samples is not None:
        raise InputError(f"samples = {samples!r}: every parameter is a grid, which has no draws; give a "
                         f"distribution or leave samples out", field="samples")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise InputError(f"seed = {seed!r}: expected a whole number >= 0", field="seed")
    points = list(itertools.product(*[specs[i] for i in grids])) or [()]
    draws = int(samples or 1)
    rng = np.random.default_rng(seed)
    # one draw per sample and distribution, in the order of ``vary``, all up front
    drawn = {i: specs[i].draw(rng, draws * len(points)) for i in dists}  # type: ignore[union-attr]
    values = np.empty((len(points) * draws, len(paths)))
    for g, point in enumerate(points):
        rows = slice(g * draws, (g + 1) * draws)
        for j, i in enumerate(grids):
            values[rows, i] = point[j]
        for i in dists:
            values[rows, i] = drawn[i][rows]
    plan = SweepPlan(paths, values, tuple(isinstance(s, list) for s in specs))
    plan.check(problem)
    return plan


def flat_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A run's ``summary.json`` as one flat row: nested keys joined by '.', messages joined by ' | ',
    each wheel's tire marks as their count and total length."""
    row: dict[str, Any] = {}
    for k, v in summary.items():
        if k == "tire_marks":
            for w in WHEELS:
                row[f"tire_marks.{w}.count"] = len(v[w])
                row[f"tire_marks.{w}.length_m"] = float(sum(m["length_m"] for m in v[w]))
        elif k == "messages":
            row[k] = " | ".join(v)
        elif isinstance(v, Mapping):
            for kk, vv in v.items():
                row[f"{k}.{kk}"] = vv
        else:
            row[k] = v
    return row


def run_samples(problem: Problem, paths: Sequence[str], indices: Sequence[int], values: np.ndarray,
                compile: bool = True) -> list[tuple[int, dict[str, Any]]]:
    """The task of a batch: simulate each sample and return ``(index, row)`` pairs.

    Runs where the executor puts it: it needs only its arguments (the model is loaded or built in
    this process). A start the model refuses (a wheel off the ground at t = 0) is a row with
    termination ``refused`` and the reason in ``error``.
    """
    from .simulate import simulate

    resolved = [parameter_path(p) for p in paths]
    case = problem if not isinstance(problem, Problem) else None  # a reconstruction case: reconstruct each
    out = []
    for i, row_values in zip(indices, values):
        p = case.problem if case is not None else problem
        for path, v in zip(resolved, row_values):
            p = path.set(p, float(v))
        try:
            if case is not None:
                from .reconstruction import reconstruct

                row = reconstruction_row(reconstruct(replace(case, problem=p), compile=compile).summary())
            else:
                row = flat_summary(simulate(p, compile=compile).summary())
            row["error"] = ""
        except InputError as exc:
            row = {"problem": p.name, "vehicle": p.vehicle.name, "termination": "refused", "error": str(exc)}
        out.append((int(i), row))
    return out


RECONSTRUCTION_KEYS = ("status", "ipopt_status", "iterations", "solve_time_s", "initial_speed_mps",
                       "replay_max_deviation_m", "friction_factor", "edr_time_offset_s")
"""The scalar ``summary.json`` keys of a reconstruction that a sweep's row keeps."""


def reconstruction_row(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A reconstruction's ``summary.json`` as one flat row: :data:`RECONSTRUCTION_KEYS`, the initial
    speed's 95 % interval (``initial_speed_lo95_mps``, ``..._hi95_mps``, NaN without one), every
    estimate's value and interval (``estimates.initial_x.value``, ...), and the messages."""
    row: dict[str, Any] = {k: summary.get(k) for k in RECONSTRUCTION_KEYS}
    ci = summary.get("initial_speed_ci95_mps") or (math.nan, math.nan)
    row["initial_speed_lo95_mps"], row["initial_speed_hi95_mps"] = ci
    for name, e in (summary.get("estimates") or {}).items():
        lo, hi = e["ci95"] or (math.nan, math.nan)
        row[f"estimates.{name}.value"], row[f"estimates.{name}.lo95"], row[f"estimates.{name}.hi95"] = e["value"], lo, hi
    row["messages"] = " | ".join(summary.get("messages") or [])
    return row


def _fingerprint(problem: Problem, plan: SweepPlan, compile: bool) -> str:
    from . import __version__

    text = repr((__version__, repr(problem), [p.path for p in plan.paths], compile))
    h = hashlib.sha256(text.encode())
    h.update(np.ascontiguousarray(plan.values).tobytes())
    return h.hexdigest()[:24]


class Journal:
    """Finished samples of a sweep, one JSON line each in ``out/sweep.jsonl``, read back on resume.

    The first line names the sweep (a hash of the problem, the paths and the drawn values); a file
    of another sweep is started afresh, with a warning.
    """

    def __init__(self, out: Path, fingerprint: str) -> None:
        self.path = out / JOURNAL
        self.done: dict[int, dict[str, Any]] = {}
        out.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            lines = self.path.read_text().splitlines()
            head = _json_or_none(lines[0]) if lines else None
            if head is not None and head.get("sweep") == fingerprint:
                for line in lines[1:]:
                    rec = _json_or_none(line)  # a line cut short by an interruption is run again
                    if rec is not None and "sample" in rec:
                        self.done[int(rec["sample"])] = rec["row"]
            else:
                warnings.warn(f"{self.path} holds another sweep; starting afresh", stacklevel=3)
                self.path.unlink()
        if not self.path.exists():
            self.path.write_text(json.dumps({"sweep": fingerprint}) + "\n")
        self.fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - open for the sweep, closed by close()

    def add(self, i: int, row: dict[str, Any]) -> None:
        self.fh.write(json.dumps({"sample": i, "row": row}) + "\n")
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


def _json_or_none(line: str) -> dict | None:
    try:
        rec = json.loads(line)
    except json.JSONDecodeError:
        return None
    return rec if isinstance(rec, dict) else None


def _progress(total: int, initial: int, show: bool | None, desc: str = "sweep", unit: str = "run") -> Any:
    """A tqdm bar on a terminal (``show=None``), or a silent stand-in."""
    if show is None:
        show = sys.stderr.isatty()
    if show:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            pass
        else:
            return tqdm(total=total, initial=initial, desc=desc, unit=unit)

    class Silent:
        def update(self, n: int = 1) -> None:
            pass

        def close(self) -> None:
            pass

    return Silent()


def default_executor(workers: int | None = None,
                     preload: Sequence[str] = ("edsvs_opt.sweeps", "edsvs_opt.simulate")) -> ProcessPoolExecutor:
    """A process pool over this machine's cores (``workers`` processes; default ``os.cpu_count()``).

    Workers are forked from this process where that is safe (they inherit the loaded model at no
    cost); a process with other threads running (a notebook kernel, a Dask client) forks them from a
    fork server instead, which has imported the modules ``preload`` once, and where fork is
    unavailable or unreliable (Windows, macOS) they are spawned.
    """
    methods = multiprocessing.get_all_start_methods()
    if "fork" not in methods or sys.platform == "darwin":
        ctx = multiprocessing.get_context("spawn")
    elif threading.active_count() > 1 and "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(list(preload))
    else:
        ctx = multiprocessing.get_context("fork")
    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, mp_context=ctx)


def _width(executor: Executor, workers: int | None) -> int:
    """How many tasks ``executor`` runs at once: a pool's workers, a Dask client's threads, else 32."""
    n = getattr(executor, "_max_workers", None) or workers
    if n:
        return int(n)
    client = getattr(executor, "_client", None)  # a Dask Client.get_executor()
    if client is not None and hasattr(client, "nthreads"):
        return max(1, sum(client.nthreads().values()))
    return 32


def _batches(todo: list[int], batch: int) -> Iterable[list[int]]:
    for k in range(0, len(todo), batch):
        yield todo[k:k + batch]


def check_run_options(executor: Executor | None, workers: int | None, batch_size: int | None) -> None:
    """Refuse a bad ``executor``, ``workers`` or ``batch_size`` (of :func:`sweep` and of the
    reconstruction's Monte Carlo) with an :class:`InputError` naming it."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers = {workers!r}: expected a whole number >= 1", field="workers")
    if executor is not None and workers is not None:
        raise InputError("workers: given with an executor; set the executor's own workers instead", field="workers")
    if executor is not None and not isinstance(executor, Executor):
        raise InputError(f"executor = {executor!r}: expected a concurrent.futures.Executor (e.g. a Dask "
                         f"Client.get_executor())", field="executor")
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1):
        raise InputError(f"batch_size = {batch_size!r}: expected a whole number >= 1", field="batch_size")


def run_batches(task: Any, head: tuple, todo: list[int], values: np.ndarray, tail: tuple,
                finished: Any, executor: Executor | None = None, workers: int | None = None,
                batch_size: int | None = None, preload: Sequence[str] | None = None) -> None:
    """Run ``task(*head, indices, values[indices], *tail)`` over batches of ``todo``.

    The conventions of :func:`sweep`: on ``executor`` when one is given; else, with more than one
    worker (``workers``, default the machine's cores) and more than one sample, on a
    :func:`default_executor` pool started and shut down here; else in this process. ``finished`` is
    called with each batch's result as it completes (in completion order, not sample order): the
    results must depend on the sample alone, never on the batch or the worker.

    Parameters
    ----------
    task : callable
        A module-level function (pickled by reference for the workers).
    head, tail : tuple
        Its arguments before and after ``(indices, values)``; they must pickle.
    todo : list of int
        Sample indices to run.
    values : ndarray (samples, ...)
        One row per sample; a batch gets its rows.
    finished : callable
        Called with each batch's return value.
    executor, workers, batch_size
        As for :func:`sweep` (checked by :func:`check_run_options`).
    preload : sequence of str, optional
        Modules a fork server imports once for the default pool (:func:`default_executor`).
    """
    own = executor is None and (workers or os.cpu_count() or 1) > 1 and len(todo) > 1
    if not todo:
        return
    if executor is None and not own:  # one worker: this process
        for idx in _batches(todo, batch_size or MAX_BATCH):
            finished(task(*head, idx, values[idx], *tail))
        return
    pool = (default_executor(workers, preload) if preload else default_executor(workers)) if own else executor
    width = _width(pool, workers)
    batch = batch_size or max(1, min(MAX_BATCH, math.ceil(len(todo) / (4 * width))))
    try:
        futures: list[Future] = [pool.submit(task, *head, idx, values[idx], *tail) for idx in _batches(todo, batch)]
        for fut in as_completed(futures):
            finished(fut.result())
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)


def sweep(problem: Problem, vary: Mapping[str, Any], samples: int | None = None, seed: int | None = None,
          executor: Executor | None = None, *, workers: int | None = None, out: str | Path | None = None,
          progress: bool | None = None, batch_size: int | None = None, compile: bool = True) -> Any:
    """Forward simulations of ``problem`` over a grid or distributions of its parameters, or, given a
    reconstruction case, its reconstructions.

    Parameters
    ----------
    problem : Problem or Case
        The nominal problem (:func:`edsvs_opt.load_problem`); or a reconstruction case
        (:func:`edsvs_opt.load_case`), whose fixed parameters are varied and which is reconstructed
        for each sample (the row: :func:`reconstruction_row`).
    vary : mapping of str to grid or distribution
        Parameter paths as in the problem and vehicle files (``surface.friction_factor``,
        ``vehicle.mass``, ``vehicle.cg_height``, ``vehicle.tires.*.mu_peak``,
        ``vehicle.tires.lf.cornering_stiffness``, ``initial.speed``, ``driver.brake.scale``; see
        :func:`edsvs_opt.paths.valid_paths`) to a grid (a list of values with units,
        ``["40 mph", "50 mph"]``, or ``'linspace(40 mph, 60 mph, 5)'``) or a distribution
        (``'uniform(lo, hi)'``, ``'normal(mean, sd)'``, ``'truncnormal(mean, sd, lo, hi)'``,
        ``'triangular(lo, mode, hi)'``, or :class:`edsvs_opt.distributions.Distribution`). A plain
        number is SI. Grids combine as a Cartesian product.
    samples : int, optional
        Draws of the distributions (per grid point when grids are given too); required with a
        distribution, refused without one.
    seed : int, optional
        Seed of the one ``numpy.random.Generator`` every sample is drawn from, up front: the same
        seed gives the same table on any executor and any number of workers.
    executor : concurrent.futures.Executor, optional
        Where the batches run (a Dask ``Client.get_executor()`` works unchanged); default a process
        pool of ``workers`` processes, shut down at the end.
    workers : int, keyword-only
        Processes of the default pool (default the machine's cores); 1 runs in this process.
    out : str or Path, keyword-only
        A directory: each finished sample is appended to ``sweep.jsonl`` as it completes (a run with
        the same arguments resumes from it) and the table is written to ``sweep.csv``.
    progress : bool, keyword-only
        A tqdm progress bar (default: on a terminal when tqdm is installed).
    batch_size : int, keyword-only
        Samples per task (default up to :data:`MAX_BATCH`, about four tasks per worker).
    compile : bool, keyword-only
        Run the C-compiled model (default) or CasADi's virtual machine.

    Returns
    -------
    pandas.DataFrame
        One row per sample, in sample order: ``sample``, the varied values in SI (columns named
        with their unit, ``initial.speed_mps``), then every ``summary.json`` key of the run
        (:func:`flat_summary`: ``termination``, ``final_state.x_m``, ``travel_distance_m``,
        ``max_lateral_accel_g``, ...) and ``error`` (empty, or why the model refused the start).

    Raises
    ------
    InputError
        For an unknown path, an empty range, a bad count or seed, or a sample the problem's
        validation refuses, naming the sample and its values.
    """
    pd = require_pandas()
    from .reconstruction.case import Case

    case = problem if isinstance(problem, Case) else None
    plan = plan_sweep(case.problem if case is not None else problem, vary, samples, seed)
    check_run_options(executor, workers, batch_size)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise InputError(f"out = {str(out)!r}: expected a directory (it is a file)", field="out")
    # a worker never reads the client's disk: no file path is carried (a case's evidence is in memory)
    carried = replace(case, problem=replace(case.problem, path=None)) if case is not None else \
        replace(problem, path=None)
    names = [p.path for p in plan.paths]
    n = len(plan.values)
    journal = Journal(Path(out), _fingerprint(carried, plan, compile)) if out is not None else None
    rows: dict[int, dict[str, Any]] = dict(journal.done) if journal else {}
    todo = [i for i in range(n) if i not in rows]
    bar = _progress(n, n - len(todo), progress)

    def finished(pairs: list[tuple[int, dict[str, Any]]]) -> None:
        for i, row in pairs:
            rows[i] = row
            if journal:
                journal.add(i, row)
        bar.update(len(pairs))

    try:
        run_batches(run_samples, (carried, names), todo, plan.values, (compile,), finished, executor, workers,
                    batch_size)
    finally:
        bar.close()
        if journal:
            journal.close()
    table = pd.DataFrame(plan.values, columns=plan.columns)
    table.insert(0, "sample", np.arange(n))
    runs = pd.DataFrame([rows[i] for i in range(n)])
    table = pd.concat([table, runs], axis=1)
    table.attrs.update({"seed": seed, "vary": {k: str(v) for k, v in vary.items()}, "samples": samples,
                        "problem": problem.name, "varied": plan.columns, "reconstruction": case is not None,
                        "grid": [p.path for p, g in zip(plan.paths, plan.grid) if g]})
    if out is not None:
        write_table(table, Path(out) / TABLE)
    return table


def write_table(table: Any, path: Path) -> Path:
    """Write a sweep's table as CSV, atomically (a temporary file renamed into place)."""
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".csv")
    os.close(fd)
    table.to_csv(tmp, index=False)
    os.replace(tmp, path)
    return path


def require_pandas() -> Any:
    """pandas, or an ImportError that names the extra to install."""
    try:
        import pandas as pd
    except ImportError as exc:  # optional dependency
        raise ImportError("sweeps and sensitivities need pandas: pip install 'edsvs_opt[analysis]'") from exc
    return pd

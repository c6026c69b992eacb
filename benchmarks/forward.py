"""Forward-simulation benchmark: how fast does ``simulate`` step the EDSVS model?

The manoeuvre is the lane change (``problems/lane_change.toml``) run to 10 s at its 1 ms step, i.e.
10,000 Heun steps, ending by end time. Measured in one run:

* warm: best of N ``simulate`` calls in this process after one warm-up (library loaded, Functions
  built) -> ``warm_steps_per_s``;
* cold: a fresh interpreter that imports edsvs_opt, loads the problem and simulates once, wall time
  of the whole subprocess: with an empty cache (``cold_s``, includes the symbolic build and the C
  compile) and again with that cache filled (``cold_cached_s``); ``import_s`` is the import of
  casadi + edsvs_opt in a fresh interpreter;
* baseline: the same manoeuvre stepped by a Python loop, one call of the step Function per step:
  ``built.step`` (CasADi's virtual machine) -> ``python_loop_steps_per_s``; and the same step
  compiled to C on its own -> ``python_loop_compiled_steps_per_s``. Each loop's final state must
  equal ``simulate``'s to 1e-9 relative (same model, same integrator), else the exit status is 1;
* where the warm time goes: the bare compiled chunk calls with the inputs precomputed, and the
  CasADi instruction counts of the step's parts (``instructions_per_step``: a step that runs
  every load iteration; the exact model's loops stop once converged, so most steps run fewer).

It prints human-readable lines, then as its LAST line ``key=value`` pairs separated by spaces. It
never asserts a speed. ``--quick`` (fewer repeats, a 2,000-step Python loop) is for a smoke test.

Run from anywhere: ``python benchmarks/forward.py [--quick] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import edsvs_opt  # noqa: E402
from edsvs_opt.build import CFLAGS, CHUNK_STEPS, _cse, build  # noqa: E402
from edsvs_opt.dynamics import rhs_functions  # noqa: E402
from edsvs_opt.integrator import STAGE_OUTPUTS, step_function  # noqa: E402
from edsvs_opt.simulate import model_structure, problem_params, simulate  # noqa: E402
from report import finish  # noqa: E402  (benchmarks/report.py, beside this script)

PROBLEM = ROOT / "problems" / "lane_change.toml"
END_TIME_S = 10.0
TARGET_STEPS_PER_S = 1_000_000.0
REL_TOL = 1e-9

# The cold run: a fresh interpreter doing what a user's script does (import, load, simulate once).
# It reports its own breakdown on stdout as one JSON line; the parent times the whole process.
COLD_CHILD = r"""
import time
t0 = time.perf_counter()
import dataclasses, json, sys
import edsvs_opt
from edsvs_opt.build import build
from edsvs_opt.simulate import model_structure, simulate
t1 = time.perf_counter()
problem = edsvs_opt.load_problem(sys.argv[1])
problem = dataclasses.replace(problem, simulation=dataclasses.replace(problem.simulation, end_time_s=float(sys.argv[2])))
t2 = time.perf_counter()
build(model_structure(problem), True, 0)  # the call simulate makes (lru_cache), timed on its own
t3 = time.perf_counter()
result = simulate(problem)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "load_s": t2 - t1, "build_s": t3 - t2, "simulate_s": t4 - t3,
                  "termination": result.termination, "compiled": result.compiled}))
"""

IMPORT_CHILD = r"""
import time
t0 = time.perf_counter()
import casadi, edsvs_opt
print(time.perf_counter() - t0)
"""


def _env(cache: Path | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    if cache is not None:
        env["EDSVS_OPT_CACHE"] = str(cache)
    return env


def _run_child(code: str, args: list[str], env: dict[str, str]) -> tuple[float, str]:
    """Wall time of a fresh interpreter running ``code``, and its stdout."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"child process failed (status {r.returncode}):\n{r.stderr}")
    lines = r.stdout.strip().splitlines()
    return wall, lines[-1] if lines else ""


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best and median wall time of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def _compiled_step(step: ca.Function, directory: Path) -> ca.Function | None:
    """The single step Function compiled to C (as build.py does for the chunk), or None without gcc."""
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        return None
    gen = ca.CodeGenerator("bench_step.c", {"with_header": False})
    gen.add(step)
    gen.generate(str(directory) + os.sep)
    lib = directory / "bench_step.so"
    subprocess.run([cc, *CFLAGS, str(directory / "bench_step.c"), "-o", str(lib), "-lm"], check=True,
                   capture_output=True, text=True)
    return ca.external(step.name(), str(lib))


def instruction_counts(structure) -> dict[str, int]:
    """CasADi instruction counts of the step's parts, and of a step that runs every load iteration
    (the fixed-count SX step: the most an early-stopping step can do)."""
    kin, it, chord, mo = rhs_functions(structure, STAGE_OUTPUTS)
    full = _cse(step_function(dataclasses.replace(structure, load_tolerance_g=0.0)))
    return {"kinematics": kin.n_instructions(), "load_iteration": it.n_instructions(),
            "load_chord": chord.n_instructions(), "motion": mo.n_instructions(), "step_max": full.n_instructions()}


def _buffer_runner(chunk: ca.Function, x0, U0s, U1s, p, dt):
    """A callable running the chunks through ``Function.buffer`` (numpy memory passed straight to the
    compiled code, no DM), or None if this CasADi has no buffer API."""
    if not hasattr(chunk, "buffer"):
        return None
    buf, evaluate = chunk.buffer()
    x_in = np.array(x0, dtype=float)
    U0f = [np.ascontiguousarray(u.T).ravel() for u in U0s]  # column-major (n_u x n) = row-major (n x n_u)
    U1f = [np.ascontiguousarray(u.T).ravel() for u in U1s]
    p_in, dt_in = np.array(p, dtype=float), np.array([dt], dtype=float)
    X = np.zeros((chunk.size2_out(0), chunk.size1_out(0)))  # row k = state after step k
    Y = np.zeros((chunk.size2_out(1), chunk.size1_out(1)))
    buf.set_arg(0, memoryview(x_in)), buf.set_arg(3, memoryview(p_in)), buf.set_arg(4, memoryview(dt_in))
    buf.set_res(0, memoryview(X.reshape(-1))), buf.set_res(1, memoryview(Y.reshape(-1)))

    def run():
        x_in[:] = x0
        for c in range(len(U0f)):
            buf.set_arg(1, memoryview(U0f[c])), buf.set_arg(2, memoryview(U1f[c]))
            evaluate()
            x_in[:] = X[-1]
        return x_in.copy()

    run.keep_alive = (chunk, buf, evaluate, x_in, U0f, U1f, p_in, dt_in, X, Y)  # the buffer holds raw pointers
    return run


def _python_loop(step: ca.Function, x0: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float, n: int
                 ) -> tuple[float, np.ndarray]:
    """Step ``n`` times by a Python loop, one Function call per step; (seconds, final state)."""
    x, pd = ca.DM(x0), ca.DM(p)
    t0 = time.perf_counter()
    for k in range(n):
        x = step(x, U[k], U[k + 1], pd, dt)[0]
    elapsed = time.perf_counter() - t0
    return elapsed, np.asarray(x).ravel()


def _diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Max absolute and max relative (to |b|, floored at 1e-12) difference."""
    d = np.abs(a - b)
    return float(d.max()), float((d / np.maximum(np.abs(b), 1e-12)).max())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a 2,000-step Python loop (smoke test)")
    ap.add_argument("--repeats", type=int, default=None, help="warm repeats (default 20, --quick 3)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 20)

    problem = edsvs_opt.load_problem(PROBLEM)
    problem = dataclasses.replace(problem, simulation=dataclasses.replace(problem.simulation, end_time_s=END_TIME_S))
    sim = problem.simulation
    n, dt = sim.n_steps, sim.timestep_s
    n_loop = min(n, 2000 if args.quick else n)
    if n_loop % sim.output_every:
        raise SystemExit(f"python loop length {n_loop} is not a multiple of the output interval")
    structure = model_structure(problem)
    p = problem_params(problem, structure)
    x0 = problem.initial.vector()
    U = problem.driver.values_at(np.arange(n + 1) * dt)  # inputs at every step boundary
    failures: list[str] = []

    print(f"edsvs_opt forward benchmark: {problem.name}, {END_TIME_S:g} s at dt = {dt * 1e3:g} ms = {n} steps "
          f"(casadi {ca.__version__}, python {sys.version.split()[0]}{', quick' if args.quick else ''})")

    # ---------------------------------------------------------------- warm
    result = simulate(problem)  # warm-up: builds (or loads) the library, fills build()'s lru_cache
    if result.termination != "end_time" or abs(result.termination_time_s - END_TIME_S) > 1e-9:
        raise SystemExit(f"the manoeuvre ended by {result.termination} at {result.termination_time_s} s, "
                         f"not by end time: the benchmark needs a full {END_TIME_S} s run")
    built = build(structure, True, 0)
    warm_s, warm_median_s = _best(lambda: simulate(problem), repeats)
    warm_sps = n / warm_s
    print(f"warm simulate: best {warm_s * 1e3:.1f} ms, median {warm_median_s * 1e3:.1f} ms of {repeats} "
          f"-> {warm_sps:,.0f} steps/s (compiled={result.compiled}, termination={result.termination})")

    # where the warm time goes: the bare chunk calls, inputs precomputed
    chunks = -(-n // CHUNK_STEPS)
    Upad = problem.driver.values_at(np.arange(chunks * CHUNK_STEPS + 1) * dt)
    U0s = [np.ascontiguousarray(Upad[c * CHUNK_STEPS:(c + 1) * CHUNK_STEPS].T) for c in range(chunks)]
    U1s = [np.ascontiguousarray(Upad[c * CHUNK_STEPS + 1:(c + 1) * CHUNK_STEPS + 1].T) for c in range(chunks)]

    chunks_buffer = _buffer_runner(built.sim_chunk, x0, U0s, U1s, p, dt)  # the compiled code alone
    eval_s = _best(chunks_buffer, max(2 * repeats, 5))[0]
    chunk_eval_sps = n / eval_s
    if n % CHUNK_STEPS == 0:  # the bare chunks must reproduce simulate's final state
        _, rel = _diff(chunks_buffer(), result.states[-1])
        if not rel <= REL_TOL:
            failures.append(f"Function.buffer chunk run differs from simulate's final state by {rel:.3g} relative")
    print(f"  bare sim_chunk calls, {chunks} x {CHUNK_STEPS} steps, inputs precomputed, Function.buffer: "
          f"{eval_s * 1e3:.1f} ms -> {chunk_eval_sps:,.0f} steps/s")
    print(f"  warm simulate {warm_s * 1e3:.1f} ms = compiled chunks {eval_s * 1e3:.1f} ms ({eval_s / warm_s:.0%}) + "
          f"the rest of simulate (input tables, event search, outputs at the output rows, tire marks) "
          f"{max(warm_s - eval_s, 0) * 1e3:.1f} ms ({max(warm_s - eval_s, 0) / warm_s:.0%})")
    counts = instruction_counts(structure)
    print(f"  CasADi instructions: kinematics {counts['kinematics']}, Newton load iteration {counts['load_iteration']}, "
          f"chord load iteration {counts['load_chord']}, motion {counts['motion']} (kinematics and motion twice a "
          f"step, the chord once, Newton until converged); the fixed-count step: {counts['step_max']}")

    # ---------------------------------------------------------------- cold, fresh processes
    with tempfile.TemporaryDirectory(prefix="edsvs_bench_cache_") as cache:
        cold_s, out = _run_child(COLD_CHILD, [str(PROBLEM), repr(END_TIME_S)], _env(Path(cache)))
        cold = json.loads(out)
        n_libs = len(list(Path(cache).glob("*.so")))
        cold_cached_s, out = _run_child(COLD_CHILD, [str(PROBLEM), repr(END_TIME_S)], _env(Path(cache)))
        cold_cached = json.loads(out)
    for label, c in (("cold (empty cache)", cold), ("cold (filled cache)", cold_cached)):
        if c["termination"] != "end_time":
            failures.append(f"{label}: termination {c['termination']}")
    print(f"cold, empty cache: {cold_s:.2f} s wall (import {cold['import_s']:.2f}, load {cold['load_s']:.2f}, "
          f"build + C compile {cold['build_s']:.2f}, simulate {cold['simulate_s']:.2f}; compiled={cold['compiled']}, "
          f"{n_libs} library written)")
    print(f"cold, filled cache: {cold_cached_s:.2f} s wall (import {cold_cached['import_s']:.2f}, load "
          f"{cold_cached['load_s']:.2f}, build + cache lookup {cold_cached['build_s']:.2f}, simulate "
          f"{cold_cached['simulate_s']:.2f})")
    _, out = _run_child(IMPORT_CHILD, [], _env())
    import_s = float(out)
    startup_s, _ = _run_child("pass", [], _env())
    print(f"fresh interpreter: import casadi + edsvs_opt {import_s:.3f} s; bare python startup {startup_s:.3f} s")

    # ---------------------------------------------------------------- baseline: Python loop
    x_ref = result.states[n_loop // sim.output_every]  # simulate's state after n_loop steps
    loop_s, x_loop = _python_loop(built.step, x0, U, p, dt, n_loop)
    loop_sps = n_loop / loop_s
    d_abs, d_rel = _diff(x_loop, x_ref)
    if not d_rel <= REL_TOL:
        failures.append(f"SX python loop state differs from simulate's by {d_rel:.3g} relative")
    print(f"python loop, built.step (CasADi VM), {n_loop} steps: {loop_s:.2f} s -> {loop_sps:,.0f} steps/s; "
          f"state at step {n_loop} vs simulate: max abs diff {d_abs:.3g}, max rel diff {d_rel:.3g}")

    extra = {}
    with tempfile.TemporaryDirectory(prefix="edsvs_bench_step_") as tmp:
        t0 = time.perf_counter()
        step_c = _compiled_step(built.step, Path(tmp))
        step_compile_s = time.perf_counter() - t0
        if step_c is None:
            print("python loop, compiled step: skipped (no C compiler)")
        else:
            loop_c_s, x_loop_c = _python_loop(step_c, x0, U, p, dt, n_loop)
            loop_c_sps = n_loop / loop_c_s
            dc_abs, dc_rel = _diff(x_loop_c, x_ref)
            if not dc_rel <= REL_TOL:
                failures.append(f"compiled python loop state differs from simulate's by {dc_rel:.3g} relative")
            print(f"python loop, compiled single step (compile {step_compile_s:.1f} s), {n_loop} steps: "
                  f"{loop_c_s:.2f} s -> {loop_c_sps:,.0f} steps/s; max abs diff {dc_abs:.3g}, max rel diff "
                  f"{dc_rel:.3g}")
            extra = {"python_loop_compiled_steps_per_s": f"{loop_c_sps:.0f}",
                     "warm_over_python_loop_compiled": f"{warm_sps / loop_c_sps:.3f}",
                     "python_loop_compiled_max_rel_diff": f"{dc_rel:.3g}"}
            del step_c

    ratio = warm_sps / loop_sps
    target_fraction = warm_sps / TARGET_STEPS_PER_S
    print(f"warm simulate / python loop = {ratio:.1f}x; warm simulate is {target_fraction:.3f} of the "
          f"{TARGET_STEPS_PER_S:,.0f} steps/s target (bare chunk eval: {chunk_eval_sps / TARGET_STEPS_PER_S:.3f})")

    kv = {
        "warm_steps_per_s": f"{warm_sps:.0f}",
        "warm_s": f"{warm_s:.4f}",
        "cold_s": f"{cold_s:.3f}",
        "cold_cached_s": f"{cold_cached_s:.3f}",
        "cold_build_s": f"{cold['build_s']:.3f}",
        "cold_cached_build_s": f"{cold_cached['build_s']:.3f}",
        "import_s": f"{import_s:.3f}",
        "python_loop_steps_per_s": f"{loop_sps:.0f}",
        "python_loop_steps": str(n_loop),
        "python_loop_max_rel_diff": f"{d_rel:.3g}",
        **extra,
        "chunk_eval_steps_per_s": f"{chunk_eval_sps:.0f}",
        "instructions_per_step": str(counts["step_max"]),
        "instructions_per_load_iteration": str(counts["load_iteration"]),
        "warm_over_python_loop": f"{ratio:.3f}",
        "target_fraction": f"{target_fraction:.4f}",
        "steps": str(n),
        "quick": str(int(args.quick)),
    }
    return finish(kv, failures)


if __name__ == "__main__":
    sys.exit(main())

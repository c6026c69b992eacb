"""Reconstruction benchmark: how long do the NLP build and the IPOPT solve of a reconstruction take?

The problem is the lane change seen on video (``problems/reconstruction/lane_change_video.toml``:
4 s, 80 control intervals of 5 integrator sub-steps, unknown initial speed and steer), solved as
given and again at 40, 160, 320 and 640 intervals, keeping 5 sub-steps (so the integrator step
shrinks with the interval). Measured in one process:

* cold: the first ``reconstruct`` call of the process, at 80 intervals, with an empty compile cache
  (a new temporary ``EDSVS_OPT_CACHE`` unless ``--keep-cache``): the shooting interval Function is
  built symbolically and compiled to C, then the NLP is built -> ``cold_build_s``. The interval
  Function does not depend on the interval count, so no later layout compiles again. The in-process
  NLP cache is then cleared once, so that the 80-interval layout is built again like the others;
* per interval count: the first ``reconstruct`` call for that layout (``build_s_N``: the NLP build
  with the interval Function already loaded; its solve also creates the IPOPT instance, reported as
  ``first_solve_s_N``), then ``--repeats`` further calls of the same problem (default 3), whose build
  must come from the cache (``build_time_s == 0``, else the exit status is 1) -> ``iterations_N``,
  ``solve_s_N`` (the best of the repeats, as ``timeit`` reports: the machine is shared, and noise only
  adds time) and ``solve_median_s_N``;
* where the second solve's time goes, from IPOPT's stats summed over the homotopy stages: the
  constraint Jacobian ``jac_g`` (the compiled interval Jacobians) against the other NLP functions,
  IPOPT itself (linear solves, line search) and the Python work between stages.

* with ``--examples``: every example case of ``problems/reconstruction/`` reconstructed by a fresh
  interpreter with a new empty compile cache, as a first run on a fresh machine:
  ``cold_wall_s_<case>`` from the interpreter's start to the result (import, load, build, solve),
  ``cold_build_s_<case>`` its build (symbolic Functions, C code, compile, NLP), and ``cold_wall_max_s``
  the largest, against ``target_cold_wall_s`` (20 s).

It prints human-readable lines, then as its LAST line ``key=value`` pairs separated by spaces
(``nan`` for what was not measured). It never asserts a speed. A layout whose first call takes longer
than ``--budget-s`` (default 180 s) gets no second solve and larger layouts are skipped; a failed or
raising solve is reported, not fatal. ``--quick`` runs 40 and 80 intervals only (for a smoke test).

Run from anywhere: ``python benchmarks/reconstruct.py [--quick] [--keep-cache] [--budget-s S] [--examples]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import edsvs_opt  # noqa: E402
from edsvs_opt.cache import cache_dir  # noqa: E402
from report import finish  # noqa: E402  (benchmarks/report.py, beside this script)

solve_module = importlib.import_module("edsvs_opt.reconstruction.solve")

PROBLEM = ROOT / "problems" / "reconstruction" / "lane_change_video.toml"
REFERENCE_INTERVALS = 80
FULL_INTERVALS = (40, 80, 160, 320, 640)
QUICK_INTERVALS = (40, 80)
TARGET_SOLVE_S_80 = 0.5
TARGET_ITERATIONS = 30
MPH = 0.44704
NLP_FUNCTIONS = ("jac_g", "hess_l", "g", "f", "grad_f")
TARGET_COLD_WALL_S = 20.0
EXAMPLES = ROOT / "problems" / "reconstruction"

_COLD_CHILD = """
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, sys.argv[1])
import edsvs_opt
r = edsvs_opt.reconstruct(edsvs_opt.load_case(sys.argv[2]))
print(json.dumps({"wall_s": time.perf_counter() - t0, "build_s": float(r.build_time_s),
                  "solve_s": float(r.solve_time_s), "success": bool(r.success), "iterations": int(r.iterations)}))
"""


def cold_examples() -> dict[str, dict]:
    """Each example case's first reconstruction in a fresh interpreter with an empty compile cache."""
    out = {}
    for path in sorted(EXAMPLES.glob("*.toml")):
        if path.stem.endswith("_truth"):
            continue
        with tempfile.TemporaryDirectory(prefix="edsvs_bench_cold_") as cache:
            env = dict(os.environ, EDSVS_OPT_CACHE=cache)
            proc = subprocess.run([sys.executable, "-c", _COLD_CHILD, str(ROOT), str(path)], env=env,
                                  capture_output=True, text=True, timeout=900, check=False)
        lines = proc.stdout.strip().splitlines()
        try:
            row = json.loads(lines[-1])
        except (IndexError, json.JSONDecodeError):
            row = {"wall_s": NAN, "build_s": NAN, "solve_s": NAN, "success": False, "iterations": NAN,
                   "error": " ".join(proc.stderr.split())[-200:]}
        out[path.stem] = row
        print(f"  {path.stem:<20} wall {_fmt(row['wall_s'], '.1f'):>5} s: build {_fmt(row['build_s'], '.1f'):>5} s, "
              f"solve {_fmt(row['solve_s'], '.2f'):>6} s ({row['iterations']} iterations, "
              f"{'solved' if row['success'] else 'FAILED'}){' ' + row['error'] if 'error' in row else ''}", flush=True)
    return out


NAN = float("nan")


class StageRecorder:
    """Stands in for the built IPOPT solver during one ``reconstruct`` call and keeps, per solver
    call (one per homotopy stage), its wall time and IPOPT's stats (``stats()`` only holds the last)."""

    def __init__(self, solver, calls: list | None = None):
        self.solver = solver
        self.calls: list[tuple[float, dict]] = [] if calls is None else calls  # shared by a layout's solvers

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        sol = self.solver(*args, **kwargs)
        self.calls.append((time.perf_counter() - t0, dict(self.solver.stats())))
        return sol

    def __getattr__(self, name):
        return getattr(self.solver, name)


def _with_intervals(case, n: int):
    return replace(case, settings=replace(case.settings, intervals=n))


def _timed_reconstruct(problem, recorder_for=None):
    """``reconstruct`` (compiled, quiet) and its wall time; with ``recorder_for`` (a built
    Transcription) its solvers (one per stage iteration limit) are wrapped in StageRecorders that
    share one list of calls for the call."""
    recorder, wrapped = None, {}
    solvers = getattr(recorder_for, "solvers", {}) if recorder_for is not None else {}
    if solvers:
        calls: list[tuple[float, dict]] = []
        wrapped = {k: StageRecorder(s, calls) for k, s in solvers.items()}
        solvers.update(wrapped)
        recorder = next(iter(wrapped.values()))
    try:
        t0 = time.perf_counter()
        r = edsvs_opt.reconstruct(problem, compile=True, verbose=False)
        wall = time.perf_counter() - t0
    finally:
        for k, rec in wrapped.items():
            solvers[k] = rec.solver
    return r, wall, recorder


def _speed(r) -> tuple[float, float, float]:
    s = r.summary()
    ci = s.get("initial_speed_ci95_mps") or (NAN, NAN)
    return float(s["initial_speed_mps"]), float(ci[0]), float(ci[1])


def _breakdown(recorder: StageRecorder | None, solve_s: float) -> dict[str, float]:
    """Seconds in each NLP function, in IPOPT itself and outside the solver calls (summed over stages)."""
    if recorder is None or not recorder.calls:
        return {}
    out = {k: sum(st.get(f"t_wall_nlp_{k}", 0.0) for _, st in recorder.calls) for k in NLP_FUNCTIONS}
    out["jac_g_calls"] = float(sum(st.get("n_call_nlp_jac_g", 0) for _, st in recorder.calls))
    out["ipopt_calls"] = sum(w for w, _ in recorder.calls)
    out["ipopt_internal"] = out["ipopt_calls"] - sum(out[k] for k in NLP_FUNCTIONS)
    out["outside"] = solve_s - out["ipopt_calls"]
    out["stages"] = float(len(recorder.calls))
    return out


def _fmt(v: float, spec: str = ".3f") -> str:
    return "nan" if v is None or not math.isfinite(v) else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"only {QUICK_INTERVALS} intervals (smoke test)")
    ap.add_argument("--keep-cache", action="store_true",
                    help="use $EDSVS_OPT_CACHE (or ~/.cache/edsvs_opt) instead of a new empty cache: the cold "
                         "build then only includes the C compile if the library is not there yet")
    ap.add_argument("--repeats", type=int, default=None,
                    help="cached solves per layout, the best reported (default 3, --quick 1)")
    ap.add_argument("--examples", action="store_true",
                    help="also each example case's first reconstruction, in a fresh interpreter with an empty cache")
    ap.add_argument("--budget-s", type=float, default=180.0,
                    help="a layout whose first call takes longer gets no second solve; larger ones are skipped")
    args = ap.parse_args(argv)
    counts = QUICK_INTERVALS if args.quick else FULL_INTERVALS
    args.repeats = args.repeats or (1 if args.quick else 3)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: expected at least 1")

    tmp_cache = None
    if not args.keep_cache:
        tmp_cache = tempfile.TemporaryDirectory(prefix="edsvs_bench_cache_")
        os.environ["EDSVS_OPT_CACHE"] = tmp_cache.name
    try:
        return _run(args, counts)
    finally:
        if tmp_cache is not None:
            tmp_cache.cleanup()


def _run(args, counts: tuple[int, ...]) -> int:
    base = edsvs_opt.load_case(PROBLEM)
    rec = base.settings
    failures: list[str] = []
    print(f"edsvs_opt reconstruction benchmark: {base.name}, horizon {rec.horizon_s:g} s, {rec.substeps} sub-steps "
          f"per interval, intervals {', '.join(map(str, counts))} (casadi {ca.__version__}, python "
          f"{sys.version.split()[0]}{', quick' if args.quick else ''})")
    print(f"compile cache: {cache_dir()}{' (kept)' if args.keep_cache else ' (new, empty)'}")

    # ------------------------------------------------------------------------------ cold
    libs_before = set(cache_dir().glob("edsvs_phi_*.so"))
    cold = {"build_s": NAN, "solve_s": NAN, "wall_s": NAN}
    try:
        r, wall, _ = _timed_reconstruct(_with_intervals(base, REFERENCE_INTERVALS))
        cold = {"build_s": r.build_time_s, "solve_s": r.solve_time_s, "wall_s": wall}
        compiled = len(set(cache_dir().glob("edsvs_phi_*.so")) - libs_before)
        print(f"cold: first reconstruct call of the process ({REFERENCE_INTERVALS} intervals): build "
              f"{r.build_time_s:.2f} s (interval Function built, {compiled} interval librar"
              f"{'y' if compiled == 1 else 'ies'} compiled, NLP built), solve {r.solve_time_s:.2f} s "
              f"(incl. creating the IPOPT instance), whole call {wall:.2f} s (incl. exact replay, covariance); "
              f"compiled={r.transcription.phi_compiled}, success={r.success}")
    except Exception as exc:  # noqa: BLE001 - reported, the layouts below still run
        print(f"cold: reconstruct raised {type(exc).__name__}: {exc}")
        traceback.print_exc(file=sys.stdout)
    solve_module._CACHE.clear()  # so the 80-interval layout is built again below, like every other layout

    # ------------------------------------------------------------------------------ per layout
    results: dict[int, dict] = {}
    stop_reason = ""
    for n in counts:
        row = {"status": "skipped", "iterations": NAN, "build_s": NAN, "first_solve_s": NAN, "solve_s": NAN,
               "solve_median_s": NAN,
               "success": NAN, "speed": NAN, "ci_lo": NAN, "ci_hi": NAN, "wall_s": NAN, "breakdown": {}}
        results[n] = row
        if stop_reason:
            print(f"{n} intervals: skipped ({stop_reason})")
            continue
        problem = _with_intervals(base, n)
        try:
            r1, wall1, _ = _timed_reconstruct(problem)
            row.update(build_s=r1.build_time_s, first_solve_s=r1.solve_time_s)
            if wall1 > args.budget_s:
                row.update(status="over_budget", iterations=float(r1.iterations), success=float(r1.success))
                row["speed"], row["ci_lo"], row["ci_hi"] = _speed(r1)
                stop_reason = f"the first call at {n} intervals took {wall1:.0f} s > budget {args.budget_s:g} s"
                print(f"{n} intervals: first call {wall1:.1f} s (build {r1.build_time_s:.2f} s, solve "
                      f"{r1.solve_time_s:.2f} s, {r1.iterations} iterations, success={r1.success}) exceeds the "
                      f"{args.budget_s:g} s budget: no second solve, larger layouts skipped")
                continue
            runs = [_timed_reconstruct(problem, recorder_for=r1.transcription) for _ in range(args.repeats)]
            r2, wall2, recorder = min(runs, key=lambda run: run[0].solve_time_s)  # best of the repeats
            row["solve_median_s"] = float(np.median([run[0].solve_time_s for run in runs]))
            if any(run[0].build_time_s != 0.0 for run in runs):
                failures.append(f"{n} intervals: the second call rebuilt the NLP (build_time_s = "
                                f"{r2.build_time_s:.3f} s, expected 0 from the in-process cache)")
            row.update(status="ok" if r2.success else "unsuccessful", iterations=float(r2.iterations),
                       solve_s=r2.solve_time_s, success=float(r2.success), wall_s=wall2,
                       breakdown=_breakdown(recorder, r2.solve_time_s))
            row["speed"], row["ci_lo"], row["ci_hi"] = _speed(r2)
            if not r2.success:
                print(f"{n} intervals: the solve did not succeed: {'; '.join(r2.messages) or r2.stages}")
            if wall2 > args.budget_s:
                stop_reason = f"the second call at {n} intervals took {wall2:.0f} s > budget {args.budget_s:g} s"
        except Exception as exc:  # noqa: BLE001 - reported, not fatal (e.g. memory at the largest layout)
            row["status"] = "error"
            stop_reason = f"{n} intervals raised {type(exc).__name__}"
            print(f"{n} intervals: reconstruct raised {type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stdout)

    # ------------------------------------------------------------------------------ tables
    print()
    print(f"cached solves of each layout, best of {args.repeats} (build cached); build = first call's NLP build, "
          "interval Function loaded")
    head = (f"{'intervals':>9} {'dt ms':>6} {'iter':>5} {'build s':>8} {'1st solve s':>11} {'solve s':>8} "
            f"{'s/iter':>8} {'ms/iter/intv':>12} {'success':>7}  {'initial speed m/s (mph)':>24}  95 % CI m/s")
    print(head)
    print("-" * len(head))
    for n, row in results.items():
        it, s = row["iterations"], row["solve_s"]
        per_it = s / it if it and math.isfinite(s) else NAN
        per_it_int = per_it / n * 1e3
        succ = {1.0: "yes", 0.0: "no"}.get(row["success"], "-")
        dt_ms = rec.horizon_s / n / rec.substeps * 1e3
        speed = (f"{row['speed']:.4f} ({row['speed'] / MPH:.3f})" if math.isfinite(row["speed"]) else "-")
        ci = (f"[{row['ci_lo']:.4f}, {row['ci_hi']:.4f}]" if math.isfinite(row["ci_lo"]) else "-")
        status = "" if row["status"] in ("ok", "unsuccessful") else f"  ({row['status']})"
        print(f"{n:>9} {dt_ms:>6.2f} {_fmt(it, '.0f'):>5} {_fmt(row['build_s']):>8} {_fmt(row['first_solve_s']):>11} "
              f"{_fmt(s):>8} {_fmt(per_it, '.4f'):>8} {_fmt(per_it_int, '.3f'):>12} {succ:>7}  {speed:>24}  {ci}"
              f"{status}")

    print()
    print("where the best cached solve's time goes (IPOPT stats, summed over the homotopy stages), s and % of solve")
    head = (f"{'intervals':>9} {'solve s':>8} {'jac_g':>15} {'jac_g calls':>11} {'ms/call/intv':>12} "
            f"{'other NLP fns':>15} {'IPOPT itself':>15} {'outside IPOPT':>15}")
    print(head)
    print("-" * len(head))
    for n, row in results.items():
        b, s = row["breakdown"], row["solve_s"]
        if not b:
            print(f"{n:>9} {'-':>8}")
            continue

        def part(v: float) -> str:
            return f"{v:.3f} ({v / s:4.0%})"

        other = sum(b[k] for k in NLP_FUNCTIONS if k != "jac_g")
        per_call = b["jac_g"] / b["jac_g_calls"] / n * 1e3 if b["jac_g_calls"] else NAN
        print(f"{n:>9} {s:>8.3f} {part(b['jac_g']):>15} {b['jac_g_calls']:>11.0f} {_fmt(per_call, '.3f'):>12} "
              f"{part(other):>15} {part(b['ipopt_internal']):>15} {part(b['outside']):>15}")
    print("  jac_g: constraint Jacobian (the compiled interval Jacobians, mapped over the intervals); other NLP fns: "
          "f, g, grad_f, hess_l (the exact Hessian: the compiled interval Hessians, threaded); IPOPT itself: the rest of the solver calls (KKT factorisations, "
          "line search); outside IPOPT: building the stage vectors in Python between the stages")

    # ------------------------------------------------------------------------------ last line
    s80 = results.get(80, {}).get("solve_s", NAN)
    s640 = results.get(640, {}).get("solve_s", NAN)
    growth = s640 / s80 if math.isfinite(s80) and math.isfinite(s640) and s80 > 0 else NAN
    if math.isfinite(growth):
        print(f"\nsolve time 640 / 80 intervals = {growth:.2f} (linear scaling would be 8); 80 intervals: "
              f"{_fmt(s80, '.2f')} s in {_fmt(results[80]['iterations'], '.0f')} iterations against the target "
              f"{TARGET_SOLVE_S_80:g} s in {TARGET_ITERATIONS}")
    kv: dict[str, str] = {}
    for n in FULL_INTERVALS:
        row = results.get(n, {})
        kv[f"iterations_{n}"] = _fmt(row.get("iterations", NAN), ".0f")
        kv[f"solve_s_{n}"] = _fmt(row.get("solve_s", NAN), ".4f")
        kv[f"solve_median_s_{n}"] = _fmt(row.get("solve_median_s", NAN), ".4f")
        kv[f"build_s_{n}"] = _fmt(row.get("build_s", NAN), ".4f")
        kv[f"first_solve_s_{n}"] = _fmt(row.get("first_solve_s", NAN), ".4f")
        kv[f"jac_g_s_{n}"] = _fmt(row.get("breakdown", {}).get("jac_g", NAN), ".4f")
        kv[f"success_{n}"] = _fmt(row.get("success", NAN), ".0f")
        kv[f"status_{n}"] = row.get("status", "not_run")
    kv |= {
        "solve_growth_640_over_80": _fmt(growth, ".3f"),
        "cold_build_s": _fmt(cold["build_s"], ".3f"),
        "cold_solve_s": _fmt(cold["solve_s"], ".3f"),
        "initial_speed_mps_80": _fmt(results.get(80, {}).get("speed", NAN), ".5f"),
        "target_solve_s_80": f"{TARGET_SOLVE_S_80:g}",
        "target_iterations": str(TARGET_ITERATIONS),
        "substeps": str(rec.substeps),
        "quick": str(int(args.quick)),
    }
    if args.examples:
        print("cold: each example's first reconstruction in a fresh interpreter, empty compile cache")
        rows = cold_examples()
        for name, row in rows.items():
            kv[f"cold_wall_s_{name}"] = _fmt(row["wall_s"], ".2f")
            kv[f"cold_build_s_{name}"] = _fmt(row["build_s"], ".2f")
            if not row["success"]:
                failures.append(f"example {name} did not solve")
        kv["cold_wall_max_s"] = _fmt(max((r["wall_s"] for r in rows.values()), default=NAN), ".2f")
        kv["target_cold_wall_s"] = f"{TARGET_COLD_WALL_S:g}"
    return finish(kv, failures)


if __name__ == "__main__":
    sys.exit(main())

"""The ``edsvs-opt`` command.

``edsvs-opt simulate PROBLEM.toml --out DIR`` runs a forward simulation and writes
``trajectory.csv``, ``tire_marks.csv``, ``summary.json`` and ``trajectory.png`` into DIR.
``edsvs-opt reconstruct PROBLEM.toml --out DIR`` solves a reconstruction and writes ``inputs.csv``,
``trajectory.csv`` (the exact replay), ``summary.json`` and ``reconstruction.png``; a failed solve
writes its diagnostics and exits with status 3. Bad input (including an ``--out`` that cannot be
written, checked before the run) prints one line naming the key and value, exits with status 2 and
writes nothing. Warnings are one line each; a failure to write the outputs (a full disk) is one line
and exit status 1, the previous outputs untouched.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Sequence

from .errors import InputError, one_line
from .layout import WHEELS
from .units import display

EXIT_INPUT_ERROR = 2
EXIT_RUN_FAILED = 3
EXIT_WRITE_FAILED = 1


def simulation_report(result: object) -> str:
    """A short human summary of a run, in the problem's display units."""
    r = result
    s = r.summary()
    sysu = r.problem.units
    fs = s["final_state"]
    lines = [
        f"{one_line(s['problem'])} - {one_line(s['vehicle'])}",  # names as text: no terminal codes
        f"  initial speed    {display(s['initial_speed_mps'], 'speed', sysu)}",
        f"  termination      {r.messages[-1]}",
        f"  travel distance  {display(s['travel_distance_m'], 'length', sysu)}",
        f"  final position   x {display(fs['x_m'], 'length', sysu)}, y {display(fs['y_m'], 'length', sysu)}, "
        f"heading {fs['heading_deg']:.1f} deg, speed {display(fs['speed_mps'], 'speed', sysu)}",
        f"  max lateral acc. {s['max_lateral_accel_g']:.2f} g, max deceleration {s['max_deceleration_g']:.2f} g",
    ]
    marks = []
    for w in WHEELS:
        total = sum(m["length_m"] for m in s["tire_marks"][w])
        if total > 0:
            marks.append(f"{w.upper()} {display(total, 'length', sysu)}")
    lines.append(f"  tire marks       {', '.join(marks) if marks else 'none'}")
    return "\n".join(lines)


def _simulate(args: argparse.Namespace) -> int:
    from .loader import read_problem
    from .outputs import check_out_dir
    from .simulate import simulate
    from .writers import write_simulation

    check_out_dir(args.out)
    problem, top = read_problem(args.problem)
    if "reconstruction" in top.data:
        print("note: a reconstruction problem: this runs its starting values ([initial] and the driver tables), "
              "not a reconstruction (use 'edsvs-opt reconstruct')")
    result = simulate(problem, compile=not args.no_compile)
    with _writing():
        paths = write_simulation(result, args.out, plot=not args.no_plot)
    print(simulation_report(result))
    print(f"  wrote            {one_line(', '.join(str(p) for p in paths.values()))}")
    return 0 if result.termination != "numerical_failure" else EXIT_RUN_FAILED


def reconstruction_report(rec: object) -> str:
    """A short human summary of a reconstruction, in the problem's display units."""
    s = rec.summary()
    sysu = rec.case.units
    ci = s["initial_speed_ci95_mps"]
    band = f" (95 %: {display(ci[0], 'speed', sysu, 2)} to {display(ci[1], 'speed', sysu, 2)})" if ci else ""
    lines = [
        f"{one_line(s['problem'])} - reconstruction {s['status']} ({s['ipopt_status']}, {s['iterations']} iterations, "
        f"solve {s['solve_time_s']:.2f} s, build {s['build_time_s']:.2f} s)",
        f"  initial speed    {display(s['initial_speed_mps'], 'speed', sysu, 2)}{band}",
        f"  unknowns         {', '.join(s['unknowns'])}",
    ]
    mc = s.get("monte_carlo")
    if mc:
        lo, hi = mc["initial_speed_ci95_mps"]
        lines.append(f"  Monte Carlo      95 %: {display(lo, 'speed', sysu, 2)} to {display(hi, 'speed', sysu, 2)} "
                     f"({mc['converged']} of {mc['samples']} re-solves converged; parameters' sd "
                     f"{display(mc['parameter_sd_mps'], 'speed', sysu, 3)})")
    pr = s.get("parameter_ranges")
    if pr:
        lo, hi = pr["initial_speed_ci95_mps"]
        def pct(x: float) -> str:
            return f"{100 * x:.0f} %" if x >= 0.005 else "<1 %"

        shares = ", ".join(f"{p['path']} {pct(p['share'])}" for p in pr["parameters"])
        lines.append(f"  with parameters  95 %: {display(lo, 'speed', sysu, 2)} to {display(hi, 'speed', sysu, 2)} "
                     f"(variance: measurement {pct(pr['measurement_share'])}, {shares})")
    for name, e in s["estimates"].items():
        if name == "initial_speed":
            continue
        kind = e["kind"]

        def show(v: float) -> str:
            return f"{v:.3f}" if kind == "factor" else display(v, kind, sysu, 3 if kind == "time" else 2)

        band = f" (95 %: {show(e['ci95'][0])} to {show(e['ci95'][1])})" if e["ci95"] else ""
        lines.append(f"  {name.replace('_', ' '):<16} {show(e['value'])}{band}")
    for label, m in s.get("marks", {}).items():
        line = (f"  mark {one_line(label):<11} {m['kind']} mark of the {m['wheel']} wheel, {m['points']} points, "
                f"{display(m['rms_distance_m'], 'length', sysu, 2)} RMS from its fitted path; speed where it "
                f"begins {display(m['speed_at_start_mps'], 'speed', sysu, 1)} (t = {round(m['start_time_s'], 2) + 0.0:.2f} s)")
        if m.get("critical_speed_mps") is not None:
            rng = m.get("critical_speed_ci95_mps")
            line += (f"; critical-speed check sqrt(mu g R) {display(m['critical_speed_mps'], 'speed', sysu, 1)}"
                     + (f" (95 %: {display(rng[0], 'speed', sysu, 1)} to {display(rng[1], 'speed', sysu, 1)})"
                        if rng else "")
                     + f", R = {display(m['critical_speed_radius_m'], 'length', sysu, 1)}, "
                       f"mu = {m['critical_speed_friction']:.2f}")
        lines.append(line)
    for label, m in s.get("impact", {}).items():
        parts = [f"at t = {m['time_s']:.2f} s"]
        for key, kind, digits in (("speed", "speed", 1), ("heading", "angle", 1), ("yaw_rate", "angular_rate", 1)):
            unit = {"speed": "mps", "heading": "rad", "yaw_rate": "radps"}[key]
            v, band = m.get(f"{key}_{unit}"), m.get(f"{key}_ci95_{unit}")
            if v is None:
                continue
            text = f"{key.replace('_', ' ')} {display(v, kind, sysu, digits)}"
            if band:
                text += f" (95 %: {display(band[0], kind, sysu, digits)} to {display(band[1], kind, sysu, digits)})"
            parts.append(text)
        lines.append(f"  impact           {', '.join(parts)}")
    for name, c in rec.channels.items():
        lines.append(f"  residual {name:<14} rms {c['rms_sigma']:.2f} sigma over {c['n']} samples")
    lines.append(f"  exact replay     max {display(s['replay_max_deviation_m'], 'length', sysu, 2)} from the observed "
                 f"path")
    lines += [f"  not pinned: {w}" for w in s["not_pinned"]]
    lines += [f"  warning: {w}" for w in s["warnings"]] + [f"  {m}" for m in s["messages"]]
    return "\n".join(lines)


def _reconstruct(args: argparse.Namespace) -> int:
    from .outputs import check_out_dir, check_out_file
    from .reconstruction import load_case, reconstruct
    from .writers import write_reconstruction

    check_out_dir(args.out)
    if args.write_problem is not None:
        check_out_file(args.write_problem, "--write-problem")
    case = load_case(args.problem)
    if args.monte_carlo is not None:
        if args.monte_carlo < 2:
            raise InputError(f"--monte-carlo {args.monte_carlo}: expected a whole number of re-solves >= 2",
                             field="--monte-carlo")
        if not case.settings.priors:
            raise InputError(f"--monte-carlo: {args.problem} has no [uncertainty] priors to draw from",
                             field="--monte-carlo")
    for flag, value, least in (("--seed", args.seed, 0), ("--workers", args.workers, 1)):
        if value is not None and value < least:
            raise InputError(f"{flag} {value}: expected a whole number >= {least}", field=flag)
        if value is not None and args.monte_carlo is None:
            raise InputError(f"{flag}: only used with --monte-carlo N", field=flag)

    def stage_line(st: dict) -> None:
        if not args.quiet and st.get("start", 0) and st["smoothing"] == case.settings.smoothing[0]:
            print("  the first start did not converge: solving again from the second", flush=True)
        if not args.quiet:
            pre, retried = st.get("approach_iterations", 0), st.get("retried_iterations", 0)
            again = f", {retried} in polishes that did not converge" if retried else ""
            print(f"  smoothing {st['smoothing']:<6g} {st['iterations']:4d} iterations"
                  f"{f' ({pre} projected{again})' if pre else ''}  objective {st['objective']:.6g}  "
                  f"largest gap {st['max_gap']:.1e}  {st['status']}", flush=True)

    rec = reconstruct(case, compile=not args.no_compile, verbose=args.verbose, on_stage=stage_line)
    if args.monte_carlo is not None and rec.success and rec.covariance is not None:
        from .reconstruction.monte_carlo import monte_carlo_ranges

        # the re-solves on a pool over the machine's cores, as a sweep's runs (--workers 1: this process)
        rec.monte_carlo = monte_carlo_ranges(rec, dict(case.settings.priors), args.monte_carlo, args.seed,
                                             workers=args.workers)
    with _writing():
        paths = write_reconstruction(rec, args.out, plot=not args.no_plot)
    print(reconstruction_report(rec))
    if args.write_problem is not None:
        if rec.success:
            with _writing("--write-problem"):
                paths["problem"] = rec.write_problem(args.write_problem)
        else:
            print(f"  not written      {one_line(str(args.write_problem))}: the reconstruction failed")
    print(f"  wrote            {one_line(', '.join(str(p) for p in paths.values()))}")
    return 0 if rec.success else EXIT_RUN_FAILED


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="edsvs-opt", description="EDSVS vehicle simulation and reconstruction")
    sub = ap.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run a forward simulation of a problem file")
    sim.add_argument("problem", type=Path, help="problem file (TOML)")
    sim.add_argument("--out", type=Path, required=True, help="output directory")
    sim.add_argument("--no-plot", action="store_true", help="skip trajectory.png")
    sim.add_argument("--no-compile", action="store_true", help="run in CasADi's virtual machine, no C compiler")
    sim.set_defaults(run=_simulate)
    rec = sub.add_parser("reconstruct", help="find the inputs and initial speed that reproduce observed motion")
    rec.add_argument("problem", type=Path, help="reconstruction problem file (TOML)")
    rec.add_argument("--out", type=Path, required=True, help="output directory")
    rec.add_argument("--no-plot", action="store_true", help="skip reconstruction.png")
    rec.add_argument("--no-compile", action="store_true", help="run in CasADi's virtual machine, no C compiler")
    rec.add_argument("--verbose", action="store_true", help="print IPOPT's iteration log")
    rec.add_argument("--write-problem", type=Path, metavar="FILE",
                     help="also write the reconstructed motion as a problem file that 'simulate' replays")
    rec.add_argument("--quiet", action="store_true", help="no line per smoothing stage (the result is printed)")
    rec.add_argument("--monte-carlo", type=int, metavar="N",
                     help="also re-solve N times with the [uncertainty] priors drawn (warm-started)")
    rec.add_argument("--seed", type=int, help="seed of the Monte Carlo draws (the same seed, the same draws)")
    rec.add_argument("--workers", type=int, help="processes of the Monte Carlo's re-solves (default: the machine's "
                                                 "cores)")
    rec.set_defaults(run=_reconstruct)
    from .sweep_cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``edsvs-opt``; returns the exit status."""
    args = parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return args.run(args)
        except InputError as exc:
            print(f"edsvs-opt: error: {one_line(str(exc))}", file=sys.stderr)
            return EXIT_INPUT_ERROR
        except WriteFailed as exc:
            print(f"edsvs-opt: error: {one_line(str(exc))}", file=sys.stderr)
            return EXIT_WRITE_FAILED


class WriteFailed(Exception):
    """Writing a run's outputs failed (a full disk); the previous outputs are untouched."""


@contextmanager
def _writing(what: str = "the outputs") -> Iterator[None]:
    """Turn an OSError while writing ``what`` into one :class:`WriteFailed` line."""
    try:
        yield
    except OSError as exc:
        where = f" {exc.filename!r}" if isinstance(exc.filename, str) else ""
        nothing = "nothing of this run was written" if what == "the outputs" else "not written"
        raise WriteFailed(f"cannot write {what}{where}: {exc.strerror or exc}; {nothing}") from None


def _show_warning(message: Warning | str, category: type, filename: str, lineno: int, file: object = None,
                  line: str | None = None) -> None:
    """A warning as one line on stderr: ``edsvs-opt: warning: ...``."""
    print(f"edsvs-opt: warning: {one_line(str(message))}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())

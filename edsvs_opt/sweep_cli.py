"""``edsvs-opt sweep``: forward simulations over a grid or distributions of a problem's parameters; with
``--reconstruct``, the reconstruction of a case file for each sample of its fixed parameters.

``edsvs-opt sweep P.toml --vary 'surface.friction_factor=uniform(0.6, 0.9)' --samples 400 --seed 1
--out DIR`` writes ``DIR/sweep.csv`` (one row per sample), ``DIR/sweep.png`` (histograms of the
outcomes, or the outcomes against the parameter of a grid) and ``DIR/sweep.jsonl`` (the finished
samples, from which the same command resumes an interrupted sweep).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .units import display


def parse_vary(items: list[str]) -> dict[str, str]:
    """``['path=spec', ...]`` to a ``vary`` mapping; a malformed item is an :class:`InputError`."""
    vary: dict[str, str] = {}
    for item in items:
        path, sep, spec = item.partition("=")
        if not sep or not path.strip() or not spec.strip():
            raise InputError(f"--vary {item!r}: expected PATH=SPEC, such as 'surface.friction_factor=uniform(0.6, "
                             f"0.9)' or 'initial.speed=[40 mph, 50 mph]'", field="--vary")
        if path.strip() in vary:
            raise InputError(f"--vary: {path.strip()!r} given twice", field="--vary")
        vary[path.strip()] = spec.strip()
    return vary


def sweep_report(table: Any, units: str) -> str:
    """Counts of the terminations and the spread of the main outcomes, in display units."""
    lines = [f"{table.attrs.get('problem', '')} - sweep of {len(table)} runs"]
    counts = table["termination"].value_counts()
    lines.append("  terminations     " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    for col, label, kind in (("travel_distance_m", "travel distance", "length"),
                             ("final_state.x_m", "final x", "length"), ("final_state.y_m", "final y", "length")):
        v = table[col].to_numpy(float) if col in table else np.array([])
        v = v[np.isfinite(v)]
        if len(v):
            q = np.quantile(v, [0.025, 0.5, 0.975])
            lines.append(f"  {label:<16} median {display(q[1], kind, units, 2)} (95 % of runs: "
                         f"{display(q[0], kind, units, 2)} to {display(q[2], kind, units, 2)})")
    if "max_lateral_accel_g" in table:
        v = table["max_lateral_accel_g"].to_numpy(float)
        v = v[np.isfinite(v)]
        if len(v):
            lines.append(f"  peak lateral acc. median {np.median(v):.3f} g (range {v.min():.3f} to {v.max():.3f} g)")
    refused = int((table["termination"] == "refused").sum())
    if refused:
        lines.append(f"  refused          {refused} starts (see the error column)")
    return "\n".join(lines)


def reconstruction_report(table: Any, units: str) -> str:
    """Counts of the statuses and the spread of the reconstructed initial speeds, in display units."""
    lines = [f"{table.attrs.get('problem', '')} - sweep of {len(table)} reconstructions"]
    counts = table["status"].value_counts()
    lines.append("  status           " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    solved = table[table["status"] == "solved"]
    v = solved["initial_speed_mps"].to_numpy(float) if len(solved) else np.array([])
    if len(v):
        q = np.quantile(v, [0.025, 0.5, 0.975])
        lines.append(f"  initial speed    median {display(q[1], 'speed', units, 2)} (95 % of samples: "
                     f"{display(q[0], 'speed', units, 2)} to {display(q[2], 'speed', units, 2)})")
        lo = solved["initial_speed_lo95_mps"].to_numpy(float)
        hi = solved["initial_speed_hi95_mps"].to_numpy(float)
        ok = np.isfinite(lo) & np.isfinite(hi)
        if ok.any():
            lines.append(f"  95 % intervals   from {display(float(lo[ok].min()), 'speed', units, 2)} to "
                         f"{display(float(hi[ok].max()), 'speed', units, 2)} (median half-width "
                         f"{display(float(np.median(hi[ok] - lo[ok])) / 2, 'speed', units, 2)})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """The ``sweep`` subcommand."""
    from .loader import read_problem
    from .sweeps import TABLE, sweep

    vary = parse_vary(args.vary)
    problem, top = read_problem(args.problem)
    has_case = "reconstruction" in top.data
    if args.reconstruct:
        if not has_case:
            raise InputError(f"--reconstruct: {args.problem} has no [reconstruction] section; expected a "
                             f"reconstruction case file", field="--reconstruct")
        from .reconstruction.case import load_case

        problem = load_case(args.problem)
    elif has_case:
        print("note: a reconstruction problem: each sample runs its starting values forward ([initial] and the driver "
              "tables), not a reconstruction (add --reconstruct to reconstruct each sample)")
    table = sweep(problem, vary, samples=args.samples, seed=args.seed, workers=args.workers, out=args.out,
                  compile=not args.no_compile)
    written = [args.out / TABLE]
    if not args.no_plot:
        from .plot_sweep import plot_sweep
        from .outputs import atomic_savefig

        written.append(args.out / "sweep.png")
        atomic_savefig(plot_sweep(table, units=problem.units), written[-1])
    print(reconstruction_report(table, problem.units) if args.reconstruct else sweep_report(table, problem.units))
    print(f"  wrote            {', '.join(str(p) for p in written)}")
    return 0


def add_parser(sub: Any) -> None:
    """Register ``sweep`` on the CLI's subparsers."""
    sw = sub.add_parser("sweep", help="forward simulations over a grid or distributions of parameters")
    sw.add_argument("problem", type=Path, help="problem file (TOML)")
    sw.add_argument("--vary", action="append", required=True, metavar="PATH=SPEC",
                    help="a parameter path and a grid or distribution: 'surface.friction_factor=uniform(0.6, 0.9)', "
                         "'initial.speed=[40 mph, 50 mph]', 'vehicle.mass=normal(1500 kg, 50 kg)' (repeatable)")
    sw.add_argument("--samples", type=int, help="draws of the distributions (per grid point)")
    sw.add_argument("--seed", type=int, help="random seed (the same seed gives the same samples)")
    sw.add_argument("--workers", type=int, help="worker processes (default: the machine's cores)")
    sw.add_argument("--out", type=Path, required=True, help="output directory")
    sw.add_argument("--reconstruct", action="store_true",
                    help="a reconstruction case file: reconstruct it for each sample of its fixed parameters")
    sw.add_argument("--no-plot", action="store_true", help="skip sweep.png")
    sw.add_argument("--no-compile", action="store_true", help="run in CasADi's virtual machine, no C compiler")
    sw.set_defaults(run=run)

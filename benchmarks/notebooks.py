"""Notebook benchmark: how long does each notebook of ``notebooks/`` take, top to bottom, in a real kernel?

Each notebook runs through a fresh Jupyter kernel (nbclient), from the folder it expects (the repo
root for the analysis notebooks, ``notebooks/`` for the parameter sweep), with the compile cache as it
is (``$EDSVS_OPT_CACHE``; a first run on a fresh machine adds the model's build). Measured per
notebook: ``seconds_<notebook>`` from the kernel's start to the last cell, and ``max_s`` the largest,
against ``target_s`` (two minutes each, issue 9). The tests execute the same notebooks and check their
numbers, never their time. ``--quick`` runs the tire-model tour only (a smoke run).

It prints one line per notebook, then as its LAST line ``key=value`` pairs; a notebook whose cells
raise is reported and makes the exit status 1. Run from anywhere: ``python benchmarks/notebooks.py
[--quick]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from report import finish  # noqa: E402  (benchmarks/report.py, beside this script)

TARGET_S = 120.0
NOTEBOOKS = {"tire_model_tour": ROOT, "speed_range_uncertainty": ROOT, "lane_change_reconstruction": ROOT,
             "parameter_sweep": ROOT / "notebooks"}
"""Each notebook and the folder its kernel starts in."""


def run_notebook(name: str, cwd: Path) -> float:
    """Execute ``notebooks/<name>.ipynb`` in a new kernel started in ``cwd``; its wall time (s)."""
    import nbclient
    import nbformat

    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(cwd)}})
    t0 = time.perf_counter()
    client.execute()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the tire-model tour only")
    args = ap.parse_args(argv)
    names = ["tire_model_tour"] if args.quick else list(NOTEBOOKS)
    kv: dict[str, str] = {}
    failures: list[str] = []
    times = []
    for name in names:
        try:
            s = run_notebook(name, NOTEBOOKS[name])
        except Exception as exc:  # a cell raised (nbclient's CellExecutionError) or the kernel died
            failures.append(f"{name}: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
            kv[f"seconds_{name}"] = "nan"
            print(f"  {name:<28} FAILED", flush=True)
            continue
        times.append(s)
        kv[f"seconds_{name}"] = f"{s:.2f}"
        print(f"  {name:<28} {s:7.1f} s{'' if s < TARGET_S else '  (over the target)'}", flush=True)
    kv["max_s"] = f"{max(times):.2f}" if times else "nan"
    kv["target_s"] = f"{TARGET_S:g}"
    kv["quick"] = str(int(args.quick))
    return finish(kv, failures)


if __name__ == "__main__":
    sys.exit(main())

"""The benchmarks run and report: ``benchmarks/forward.py --quick``, ``benchmarks/reconstruct.py --quick``,
``benchmarks/sweep.py --quick`` and ``benchmarks/notebooks.py --quick`` exit 0 and their last lines are ``key=value`` pairs with the required
keys. No speed is asserted (timings depend on the machine)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = ("warm_steps_per_s", "cold_s", "cold_cached_s", "python_loop_steps_per_s", "instructions_per_step",
            "import_s", "warm_over_python_loop", "target_fraction")


RECONSTRUCT_REQUIRED = ("iterations_80", "solve_s_80", "build_s_80")
SWEEP_REQUIRED = ("sweep_s", "loop_s", "sweep_over_loop", "workers", "sensitivity_fd_max_rel_err")
NOTEBOOKS_REQUIRED = ("seconds_tire_model_tour", "max_s", "target_s")


@pytest.mark.parametrize("script, required, timeout", [("forward.py", REQUIRED, 300),
                                                       ("reconstruct.py", RECONSTRUCT_REQUIRED, 600),
                                                       ("sweep.py", SWEEP_REQUIRED, 300),
                                                       ("notebooks.py", NOTEBOOKS_REQUIRED, 600)])
def test_benchmark_quick_run_prints_its_key_values(script, required, timeout):
    # a smoke run: the script works and its last line carries the keys; no speed is asserted
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--quick"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout + r.stderr
    last = r.stdout.strip().splitlines()[-1]
    pairs = dict(item.split("=", 1) for item in last.split())
    missing = [k for k in required if k not in pairs]
    assert not missing, f"missing keys {missing} in: {last}"
    for k in required:
        value = float(pairs[k])
        assert value > 0 and value == value and value != float("inf"), f"{k}={pairs[k]}"

"""The same case gives the same reconstruction, bit for bit, in any process: nothing in the solve
depends on Python's per-process string hashing, on thread timing or on what ran before."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import sys
import edsvs_opt
rec = edsvs_opt.reconstruct(edsvs_opt.load_case(sys.argv[1]))
print(repr(rec.initial_speed_mps), rec.initial_speed_ci95_mps, rec.iterations,
      [(s["iterations"], repr(s["objective"])) for s in rec.stages])
"""


def _run(case: Path, hash_seed: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(case)], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


def test_a_reconstruction_is_the_same_in_processes_with_different_string_hashes():
    case = ROOT / "problems" / "reconstruction" / "impact_edr.toml"
    first, second = _run(case, "1"), _run(case, "2")
    assert first == second

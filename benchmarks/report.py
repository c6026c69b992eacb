"""The benchmarks' last line: ``key=value`` pairs (what the tests and scripts parse), and the exit status."""

from __future__ import annotations

import sys


def finish(kv: dict[str, str], failures: list[str]) -> int:
    """Print each failure to stderr, then the ``key=value`` line; 1 if anything failed, else 0."""
    for f in failures:
        print(f"FAILED: {f}", file=sys.stderr)
    print(" ".join(f"{k}={v}" for k, v in kv.items()), flush=True)
    return 1 if failures else 0

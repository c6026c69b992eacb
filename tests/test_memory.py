"""Memory stays bounded (issue 11): a run keeps a chunk of steps, its output rows, the tire marks'
points and the extremes, never the whole history; output rows that would not fit are refused before
the run. :class:`MarkTracker` gives :func:`tire_marks`'s polylines, chunk by chunk."""

from __future__ import annotations

import itertools
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.layout import STATES, STEP_OUTPUTS, WHEELS
from edsvs_opt.results import MarkTracker, tire_marks

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("thin", [1, 3, 10])
def test_mark_tracker_matches_tire_marks_for_any_chunking(seed, thin):
    rng = np.random.default_rng(seed)
    n, dt = 500, 0.001
    vehicle = edsvs_opt.load_vehicle(ROOT / "problems" / "vehicles" / "bmw_320i.toml")
    X = rng.normal(size=(n, len(STATES)))
    Y = np.zeros((n, len(STEP_OUTPUTS)))
    for w in WHEELS:  # runs of marks of random lengths, some one step long, some at the ends
        Y[:, STEP_OUTPUTS.index(f"mark_{w}")] = np.repeat(rng.integers(0, 2, 60), rng.integers(1, 20, 60))[:n]
    want = tire_marks(vehicle, np.arange(n) * dt, X, Y, thin)
    cuts = np.unique(np.r_[0, rng.integers(1, n, 12), n])
    tracker = MarkTracker(vehicle, dt, thin)
    for a, b in itertools.pairwise(cuts):
        tracker.feed(X[a:b], Y[a:b])
    got = tracker.finish()
    for w in WHEELS:
        assert len(got[w]) == len(want[w])
        for g, e in zip(got[w], want[w]):
            np.testing.assert_array_equal(g, e)


def _braking(**simulation: float) -> edsvs_opt.Problem:
    p = edsvs_opt.load_problem(ROOT / "problems" / "braking_locked.toml")
    return replace(p, simulation=replace(p.simulation, **simulation))


def test_a_run_at_the_smallest_step_to_600_s_that_stops_early_needs_little_memory():
    # 0.01 ms steps, 600 s allowed: the car stops within seconds; before, 15 GB were allocated up front
    problem = _braking(timestep_s=1e-5, output_interval_s=1e-2, end_time_s=600.0)
    tracemalloc.start()
    try:
        result = edsvs_opt.simulate(problem)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert result.termination == "at_rest" and result.termination_time_s < 10
    assert peak < 50e6, f"peak {peak / 1e6:.0f} MB"


def test_output_rows_that_would_not_fit_are_refused_before_the_run():
    problem = _braking(timestep_s=1e-5, output_interval_s=1e-5, end_time_s=600.0)
    with pytest.raises(InputError) as e:
        edsvs_opt.simulate(problem)
    assert str(e.value) == ("simulation.output_interval = 1e-05 s: 60,000,002 output rows over 600 s would need "
                            "about 94.1 GB of memory; expected at most 2 GB (a longer output interval or a "
                            "shorter end time)")
    assert e.value.field == "simulation.output_interval"

"""The exact model's early-stopping load loop: it stops at its tolerance, it follows the same Newton
iterates as the fixed-count loop, and the full outputs at the output rows are the step's own."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.build import build
from edsvs_opt.errors import InputError
from edsvs_opt.layout import OUTPUTS, STEP_OUTPUTS
from edsvs_opt.model import DEFAULT_LOAD_TOLERANCE_G, ModelStructure
from edsvs_opt.simulate import model_structure, problem_params

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _run(name: str, **structure: object) -> edsvs_opt.SimulationResult:
    pr = edsvs_opt.load_problem(PROBLEMS / f"{name}.toml")
    return edsvs_opt.simulate(pr, structure=replace(model_structure(pr), **structure))


def test_simulate_uses_the_early_stopping_loop():
    pr = edsvs_opt.load_problem(PROBLEMS / "lane_change.toml")
    assert model_structure(pr).load_tolerance_g == DEFAULT_LOAD_TOLERANCE_G


@pytest.mark.parametrize("name", ["lane_change", "braking_in_turn", "grade_cross_slope"])
def test_early_stop_agrees_with_the_full_iteration_count(name):
    # the same Newton iterates, cut short once below 1e-10 g: the paths agree far below any
    # measurement, and no step ends above the tolerance (the iteration caps are never reached)
    early, full = _run(name), _run(name, load_tolerance_g=0.0)
    assert early.termination == full.termination and len(early.time_s) == len(full.time_s)
    np.testing.assert_allclose(early.states, full.states, rtol=0, atol=1e-8)
    assert early.extremes["max_load_residual_g"] <= DEFAULT_LOAD_TOLERANCE_G


def test_a_coarse_tolerance_stops_early():
    # with 1e-4 g the loops stop after fewer iterations, so the residual is above what the full
    # count reaches (below 1e-9 g) yet at most the tolerance: the early stop really acts
    coarse = _run("braking_in_turn", load_tolerance_g=1e-4)
    assert 1e-9 < coarse.extremes["max_load_residual_g"] <= 1e-4


def test_output_rows_hold_the_outputs_at_their_states():
    pr = edsvs_opt.load_problem(PROBLEMS / "braking_in_turn.toml")
    res = edsvs_opt.simulate(pr)
    built = build(model_structure(pr))
    p = problem_params(pr, model_structure(pr))
    step_cols = [OUTPUTS.index(f) for f in STEP_OUTPUTS.fields]
    other = [i for i in range(len(OUTPUTS)) if i not in step_cols]
    for k in (0, len(res.time_s) // 2, len(res.time_s) - 1):
        y = np.asarray(built.outputs(res.states[k], res.inputs[k], p)[1]).ravel()
        np.testing.assert_allclose(res.outputs[k, other], y[other], rtol=1e-12, atol=1e-9)
        # the step's own outputs: the same loads (the residual is the larger of both stages)
        np.testing.assert_allclose(res.outputs[k, step_cols[:4]], y[step_cols[:4]], rtol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"load_tolerance_g": -1e-9}, r"load_tolerance_g = -1e-09: expected 0 \(fixed iterations\) or a tolerance in "
                                  r"\(0, 1e-3\) g"),
    ({"load_tolerance_g": 0.01}, r"load_tolerance_g = 0.01: expected 0"),
    ({"load_tolerance_g": "1e-9"}, r"load_tolerance_g = '1e-9': expected 0"),
    ({"load_tolerance_g": 1e-10, "smooth": True}, r"load_tolerance_g = 1e-10: an early-stopping load loop is for "
                                                  r"the exact model with the Newton solver"),
    ({"load_tolerance_g": 1e-10, "load_solver": "fixed_point"}, r"an early-stopping load loop is for the exact model"),
])
def test_structure_refuses_a_bad_load_tolerance(kwargs, message):
    with pytest.raises(InputError, match=message):
        ModelStructure(**kwargs)

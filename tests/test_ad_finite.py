"""The exact model's derivatives are finite in both AD modes (no ``0 * inf`` from branches not taken),
and the guarded operators give the old values to the bit."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.integrator import step_function
from edsvs_opt.ops import EXACT, sqrt0
from edsvs_opt.simulate import model_structure, problem_params

POINTS = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (3.0, 4.0), (1e-310, 1.0), (0.6, 0.8), (1e-200, 1e-200),
          (2.5e-301, 1.0), (1.0, 1e-320)]


def _num(f, *args) -> float:
    xs = [ca.SX.sym(f"a{i}") for i in range(len(args))]
    out = f(*xs)
    return float(ca.Function("f", xs, [out])(*args))


@pytest.mark.parametrize("x, y", POINTS)
def test_guarded_operators_keep_the_old_values_to_the_bit(x, y):
    old_norm = math.sqrt(x * x + y * y)
    assert _num(EXACT.norm2, x, y) == old_norm
    n = old_norm + (old_norm == 0)
    cos_old, sin_old = x / n, y / n
    assert _num(lambda a, b: EXACT.direction(a, b)[0], x, y) == cos_old
    assert _num(lambda a, b: EXACT.direction(a, b)[1], x, y) == sin_old
    # the old quadrant angle (y, x >= 0), and libm's atan2
    old_angle = math.atan(y / max(x, 1e-300))
    assert _num(EXACT.quadrant_angle, y, x) == old_angle
    assert _num(EXACT.quadrant_angle, y, x) == pytest.approx(math.atan2(y, x), rel=1e-15, abs=0)


@pytest.mark.parametrize("x, y", POINTS)
def test_guarded_operators_have_finite_derivatives_in_both_modes(x, y):
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    for expr in (EXACT.norm2(a, b), *EXACT.direction(a, b), EXACT.quadrant_angle(b, a), sqrt0(a * a + b * b)):
        for mode in ("forward", "reverse"):
            f = ca.Function("f", [a, b], [expr])
            d = f.forward(1) if mode == "forward" else f.reverse(1)
            val = f(x, y)
            if mode == "forward":
                out = [d(x, y, val, 1.0, 0.0), d(x, y, val, 0.0, 1.0)]
            else:
                out = list(d(x, y, val, 1.0))
            assert np.all(np.isfinite(np.array([float(o) for o in out]))), (mode, expr, out)


@pytest.mark.parametrize("tolerance", [0.0, 1e-10])
def test_reverse_mode_of_a_locked_wheel_step_is_finite_and_matches_forward(tolerance):
    """The issue's case: reverse mode through a braking step gave NaN (a wheel at zero slip angle,
    a converged load loop's residual at 0); forward mode did not."""
    problem = edsvs_opt.load_problem("problems/braking_locked.toml")
    structure = replace(model_structure(problem), load_tolerance_g=tolerance)
    step = step_function(structure)
    p = problem_params(problem, structure)
    x = problem.initial.vector()
    u = problem.driver.values_at(np.array([0.0]))[0]
    xn, y = step(x, u, u, p, 1e-3)
    k = structure.params().index("friction_factor")
    seed = np.zeros(7)
    seed[0] = 1.0
    rev = np.array(step.reverse(1)(x, u, u, p, 1e-3, xn, y, seed, np.zeros(y.shape))[3]).ravel()
    dp = np.zeros(len(p))
    dp[k] = 1.0
    fwd = np.array(step.forward(1)(x, u, u, p, 1e-3, xn, y, np.zeros(7), np.zeros(len(u)), np.zeros(len(u)),
                                   dp, 0.0)[0]).ravel()
    assert np.isfinite(rev).all()
    assert rev[k] == pytest.approx(fwd[0], rel=1e-12)
    assert fwd[0] < 0  # more friction, less distance in the first millisecond


@pytest.mark.parametrize("x, y", POINTS + [(-1.0, 0.5), (-0.3, -0.7), (0.2, -1e-12)])
def test_guarded_atan2_is_atan2_away_from_the_origin(x, y):
    from edsvs_opt.ops import atan2_0

    # 0 where x^2 + y^2 underflows (|(x, y)| < 1e-154: the origin to the model), else atan2 to the bit
    want = math.atan2(y, x) if x * x + y * y > 0 else 0.0
    assert _num(atan2_0, y, x) == want


@pytest.mark.parametrize("smooth", [False, True])
@pytest.mark.parametrize("name", ["braking_locked", "lane_change"])
def test_reverse_mode_of_a_step_is_finite_in_motion_and_at_rest(name, smooth):
    """Both the exact model and the smooth twin (the reconstruction's), at the problem's initial
    state and at rest (zero velocity: every wheel's direction and slip angle at the origin)."""
    problem = edsvs_opt.load_problem(f"problems/{name}.toml")
    structure = replace(model_structure(problem), smooth=smooth, load_tolerance_g=0.0)
    step = step_function(structure)
    p = problem_params(problem, structure, smoothing=0.01 if smooth else 0.0)
    u = problem.driver.values_at(np.array([0.0]))[0]
    for x in (problem.initial.vector(), np.zeros(7)):
        xn, y = step(x, u, u, p, 1e-3)
        for k in range(7):
            seed = np.zeros(7)
            seed[k] = 1.0
            adj = step.reverse(1)(x, u, u, p, 1e-3, xn, y, seed, np.ones(y.shape))
            assert all(np.isfinite(np.array(a)).all() for a in adj), (k, x)

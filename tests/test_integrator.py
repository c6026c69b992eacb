"""The integrator and the built Functions: measured order, numbers vs symbols, AD vs finite
differences, compiled vs virtual machine, mapaccum vs a Python loop, distance vs time tables."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.build import build
from edsvs_opt.controls import Table
from edsvs_opt.dynamics import rhs
from edsvs_opt.integrator import ORDER, outputs_function, step_function
from edsvs_opt.layout import INPUTS, OUTPUTS, STATES, STEP_OUTPUTS
from edsvs_opt.model import ModelStructure, pack_params
from edsvs_opt.build import CHUNK_STEPS
from edsvs_opt.simulate import ChunkCaller, model_structure, problem_params
from edsvs_opt.surface import Surface
from models import all_wheels, problem, sedan

STRUCT = ModelStructure()


def _lane_change(dt: float, end: float = 2.0) -> edsvs_opt.Problem:
    # breakpoints on multiples of every timestep used, so each step sees a linear input
    steer = Table((0.0, 0.4, 0.8, 1.2, 1.6), (0.0, 0.02, 0.0, -0.02, 0.0))
    return problem(speed=25.0, steer=steer, end=end, dt=dt, out=dt * round(0.04 / dt))


def test_measured_order_is_two():
    ref = edsvs_opt.simulate(_lane_change(0.04 / 128)).states[-1]
    dts = [0.04 / 4, 0.04 / 8, 0.04 / 16]
    errs = []
    for dt in dts:
        x = edsvs_opt.simulate(_lane_change(dt)).states[-1]
        errs.append(np.max(np.abs(x - ref)[[STATES.index("x_m"), STATES.index("y_m")]]))
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    assert all(abs(p - ORDER) < 0.15 for p in orders), (errs, orders)


def _point(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = STATES.pack({"x_m": 3.0, "y_m": -1.0, "psi_rad": 0.3, "u_mps": 22.0, "v_mps": 0.8, "r_radps": 0.25,
                     "s_m": 10.0})
    u = np.zeros(len(INPUTS))
    u[INPUTS.index("steer_rad")] = 0.04
    u[INPUTS.index("brake_lf")] = 0.3 + 0.1 * rng.random()
    u[INPUTS.index("brake_rr")] = 0.2
    p = pack_params(STRUCT, sedan(), Surface(grade=0.03, cross_slope=-0.02))
    return x, u, p


def test_model_on_numbers_equals_the_sx_function():
    x, u, p = _point()
    xdot_num, y_num = rhs(STRUCT, ca.DM(x), ca.DM(u), ca.DM(p))
    f = outputs_function(STRUCT)
    xdot_sym, y_sym = f(x, u, p)
    np.testing.assert_allclose(np.array(ca.evalf(xdot_num)).ravel(), np.array(xdot_sym).ravel(), rtol=1e-12)
    np.testing.assert_allclose(np.array(ca.evalf(y_num)).ravel(), np.array(y_sym).ravel(), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("wrt", ["x", "u0", "u1"])
def test_ad_jacobian_matches_central_differences(wrt):
    step = step_function(STRUCT)
    x, u, p = _point()
    args = {"x": x, "u0": u, "u1": u, "p": p, "dt": 0.01}
    jac = step.factory("step_jac", ["x", "u0", "u1", "p", "dt"], [f"jac:x_next:{wrt}"])
    J = ca.DM(jac(*args.values())).full()
    base = args[wrt]
    fd = np.zeros_like(J)
    for i in range(len(base)):
        h = 1e-6 * max(1.0, abs(base[i]))
        plus, minus = base.copy(), base.copy()
        plus[i] += h
        minus[i] -= h
        fp = np.array(step(*{**args, wrt: plus}.values())[0]).ravel()
        fm = np.array(step(*{**args, wrt: minus}.values())[0]).ravel()
        fd[:, i] = (fp - fm) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * np.abs(J).max())


def test_compiled_equals_virtual_machine():
    pr = _lane_change(1e-3, end=1.5)
    a = edsvs_opt.simulate(pr, compile=True)
    b = edsvs_opt.simulate(pr, compile=False)
    assert a.compiled and not b.compiled
    np.testing.assert_allclose(a.states, b.states, rtol=1e-12, atol=1e-12)


def test_mapaccum_simulation_equals_a_python_loop_over_the_step():
    pr = _lane_change(2e-3, end=1.0)
    res = edsvs_opt.simulate(pr)
    st = model_structure(pr)
    step = build(st).step
    p = problem_params(pr, st)
    n = pr.simulation.n_steps
    U = pr.driver.values_at(np.arange(n + 1) * pr.simulation.timestep_s)
    x = pr.initial.vector()
    for k in range(n):
        x = np.array(step(x, U[k], U[k + 1], p, pr.simulation.timestep_s)[0]).ravel()
    np.testing.assert_allclose(res.states[-1], x, rtol=1e-12, atol=1e-12)


def test_chunks_stitch_into_one_run():
    # 2,500 steps: two whole compiled chunks and a partial third, written in place; every output row
    # equals the same steps taken one at a time
    pr = _lane_change(1e-3, end=2.5)
    assert pr.simulation.n_steps > 2 * CHUNK_STEPS
    res = edsvs_opt.simulate(pr)
    st = model_structure(pr)
    step, p, dt = build(st).step, problem_params(pr, st), pr.simulation.timestep_s
    U = pr.driver.values_at(np.arange(pr.simulation.n_steps + 1) * dt)
    x, rows = pr.initial.vector(), {0: pr.initial.vector()}
    for k in range(pr.simulation.n_steps):
        x = np.array(step(x, U[k], U[k + 1], p, dt)[0]).ravel()
        rows[k + 1] = x
    want = np.array([rows[int(round(t / dt))] for t in res.time_s])
    np.testing.assert_allclose(res.states, want, rtol=1e-12, atol=1e-10)


def test_chunk_caller_refuses_a_result_array_of_the_wrong_shape():
    pr = _lane_change(1e-3, end=0.1)
    call = ChunkCaller(build(model_structure(pr)).sim_chunk)
    with pytest.raises(ValueError, match=r"result 0: expected a C-contiguous \(1000, 7\) array, got \(999, 7\)"):
        call.into([np.empty((999, 7)), np.empty((1000, len(STEP_OUTPUTS)))], pr.initial.vector())


@pytest.mark.parametrize("tolerance", [0.0, 1e-10])
def test_step_outputs_are_the_outputs_at_the_step_start(tolerance):
    # the residual is the larger of both stages' (both far below atol here)
    structure = replace(STRUCT, load_tolerance_g=tolerance)
    _, y_step = step_function(structure)(x := _point()[0], u := _point()[1], u, p := _point()[2], 0.001)
    _, y_here = outputs_function(structure)(x, u, p)
    want = np.array(y_here).ravel()[[OUTPUTS.index(f) for f in STEP_OUTPUTS.fields]]
    np.testing.assert_allclose(np.array(y_step).ravel(), want, rtol=1e-13, atol=1e-12)


def test_corrector_warm_start_matches_a_fully_converged_corrector():
    x, u, p = _point()
    a = np.array(step_function(STRUCT)(x, u, u, p, 0.001)[0]).ravel()
    full = replace(STRUCT, corrector_iterations=8)
    b = np.array(step_function(full)(x, u, u, p, 0.001)[0]).ravel()
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_distance_indexed_brake_starts_at_the_same_place_for_any_speed():
    # Brakes ramped from s = 10 m to 100 % lock-up at s = 10.5 m: the wheels lock at 100 % (below it
    # the tire rolls with slip), so the front marks start where the front axle (1.2 m ahead of the
    # CG) is when the CG reaches 10.5 m, whatever the initial speed.
    brake = all_wheels(Table((0.0, 10.0, 10.5), (0.0, 0.0, 1.0)))
    starts = []
    for speed in (15.0, 25.0):
        res = edsvs_opt.simulate(problem(speed=speed, brake=brake, end=10.0, index="distance"))
        assert res.termination == "at_rest"
        mark = res.tire_marks["lf"][0]
        starts.append(mark[0, 1])
    assert starts[0] == pytest.approx(starts[1], abs=0.02)
    assert starts[0] == pytest.approx(10.5 + 1.2, abs=0.03)


def test_distance_and_time_tables_agree_at_constant_speed():
    # No force along the path (steer only, tiny): s = u t, so delta(s) = delta(u t).
    speed = 20.0
    t_tab = Table((0.0, 0.5, 1.0), (0.0, 0.002, 0.0))
    s_tab = Table(tuple(speed * t for t in t_tab.at), t_tab.values)
    a = edsvs_opt.simulate(problem(speed=speed, steer=t_tab, end=1.5))
    b = edsvs_opt.simulate(problem(speed=speed, steer=s_tab, end=1.5, index="distance"))
    np.testing.assert_allclose(a.state("y_m"), b.state("y_m"), atol=2e-4)


def test_output_layout_names_every_output_once():
    assert len(set(OUTPUTS.fields)) == len(OUTPUTS.fields)
    f = outputs_function(STRUCT)
    assert f.size1_out("y") == len(OUTPUTS) and f.size1_out("xdot") == len(STATES)

"""Sensitivities of forward outcomes by AD through the step: closed forms, forward = reverse, central
finite differences, the ranked table, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt import InputError
from edsvs_opt.paths import parameter_path
from edsvs_opt.sensitivity import DEFAULT_OUTCOMES, outcome_function, sensitivities

G = 9.80665


@pytest.fixture(scope="module")
def locked():
    return edsvs_opt.load_problem("problems/braking_locked.toml")


@pytest.mark.parametrize("friction", [1.0, 0.7])
@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test_locked_stop_matches_the_closed_form(locked, friction, mode):
    """d = v^2 / (2 mu_s f g): dd/df = -d/f and dd/dv = v / (mu_s f g), in both AD modes."""
    problem = parameter_path("surface.friction_factor").set(locked, friction)
    of = outcome_function(problem, ["travel_distance_m", "final_state.x_m", "final_state.y_m"],
                          ["surface.friction_factor", "initial.speed", "vehicle.mass"])
    v, mu = problem.initial.speed_mps, problem.vehicle.tires.lf.mu_slide
    d = v**2 / (2 * mu * friction * G)
    J = of.jacobian(mode)
    assert np.isfinite(J).all()
    for row in (0, 1):  # the distance and the rest position along the straight path
        assert J[row, 0] == pytest.approx(-d / friction, rel=1e-7)
        assert J[row, 1] == pytest.approx(v / (mu * friction * G), rel=1e-7)
        assert abs(J[row, 2]) < 1e-12  # a locked stop does not depend on the mass
    assert np.all(J[2] == 0.0)  # nothing moves the car sideways
    assert of.values()[0] == pytest.approx(d, rel=1e-9)


def test_the_issues_case_forward_and_reverse_agree(locked):
    """Issue 9: forward mode gave -36.124 m (closed form -36.143), reverse mode NaN."""
    problem = parameter_path("initial.speed").set(locked, 25.0)
    of = outcome_function(problem, ["travel_distance_m"], ["surface.friction_factor"])
    closed = -25.0**2 / (2 * problem.vehicle.tires.lf.mu_slide * G)
    fwd, rev = of.jacobian("forward")[0, 0], of.jacobian("reverse")[0, 0]
    assert fwd == pytest.approx(closed, rel=1e-7) and rev == pytest.approx(closed, rel=1e-7)


@pytest.fixture(scope="module")
def lane_change():
    """A lane change (no lock-up: no branch switches under small changes) and its outcome Function."""
    problem = edsvs_opt.load_problem("problems/lane_change.toml")
    wrt = ["vehicle.tires.front.cornering_stiffness", "vehicle.cg_height", "driver.steer.scale"]
    return outcome_function(problem, DEFAULT_OUTCOMES, wrt)


def test_reverse_forward_and_central_differences_agree(lane_change):
    of = lane_change
    rev, fwd = of.jacobian("reverse"), of.jacobian("forward")
    assert np.isfinite(rev).all() and np.isfinite(fwd).all()
    scale = np.abs(rev * of.theta0).max(axis=1, keepdims=True)  # each outcome's largest scaled derivative
    assert np.all(rev[of.outcomes.index("termination_time_s")] == 0)  # an end-time run ends at its end time
    scale[scale == 0] = 1.0
    assert (np.abs((rev - fwd) * of.theta0) <= 1e-9 * scale).all()
    fd = np.empty_like(rev)
    for j, t0 in enumerate(of.theta0):
        h = 1e-4 * abs(t0)
        e = np.zeros(len(of.theta0))
        e[j] = h
        fd[:, j] = (of.values(of.theta0 + e) - of.values(of.theta0 - e)) / (2 * h)
    err = np.abs(fd - rev) * of.theta0 / scale
    assert err.max() < 1e-5, err


def test_the_outcome_function_holds_the_runs_values(lane_change):
    s = lane_change.nominal_summary
    v = dict(zip(lane_change.outcomes, lane_change.values()))
    assert v["final_state.x_m"] == pytest.approx(s["final_state"]["x_m"], abs=1e-7)
    assert v["final_state.heading_deg"] == pytest.approx(s["final_state"]["heading_deg"], abs=1e-7)
    assert v["travel_distance_m"] == pytest.approx(s["travel_distance_m"], abs=1e-7)
    assert v["max_lateral_accel_g"] == pytest.approx(s["max_lateral_accel_g"], rel=1e-7)


def test_the_table_is_ranked_with_units_and_elasticities(locked):
    table = sensitivities(locked, ["travel_distance_m"], ["vehicle.mass", "surface.friction_factor", "initial.speed"])
    assert list(table["parameter"]) == ["initial.speed", "surface.friction_factor", "vehicle.mass"]
    assert list(table["rank"]) == [1, 2, 3]
    assert list(table["parameter_unit"]) == ["m/s", "", "kg"]
    assert (table["outcome_unit"] == "m").all()
    # d = v^2 / (2 mu f g): elasticity 2 in the speed, -1 in the friction factor, 0 in the mass
    assert table["elasticity"].tolist() == pytest.approx([2.0, -1.0, 0.0], abs=1e-6)
    assert table["scaled"].iloc[0] == pytest.approx(table["derivative"].iloc[0] * table["parameter_value"].iloc[0])
    assert not table[["derivative", "scaled", "elasticity"]].isna().any().any()


def test_a_spin_to_rest_has_finite_derivatives_in_both_modes():
    problem = edsvs_opt.load_problem("problems/braking_in_turn.toml")
    of = outcome_function(problem, DEFAULT_OUTCOMES, ["surface.friction_factor", "vehicle.mass"])
    rev, fwd = of.jacobian("reverse"), of.jacobian("forward")
    assert np.isfinite(rev).all()
    np.testing.assert_allclose(rev, fwd, rtol=1e-8, atol=1e-12 * np.abs(rev).max())


@pytest.mark.parametrize("kwargs, message", [
    ({"outcomes": ["travel_distance"]}, "unknown outcome 'travel_distance'; did you mean 'travel_distance_m'"),
    ({"wrt": ["initial.sideslip"]}, "enters the model non-linearly"),
    ({"wrt": ["surface.grade"]}, "enters the model non-linearly"),
    ({"wrt": ["vehicle.mas"]}, "did you mean 'vehicle.mass'"),
    ({"wrt": []}, "expected a non-empty list"),
    ({"wrt": ["vehicle.mass", "vehicle.mass"]}, "given twice"),
    ({"mode": "central"}, "mode = 'central': expected one of reverse, forward"),
])
def test_bad_requests_are_refused(locked, kwargs, message):
    with pytest.raises(InputError, match=message):
        sensitivities(locked, **{"outcomes": ["travel_distance_m"], "wrt": ["vehicle.mass"], **kwargs})


def test_unknown_keyword_arguments_are_rejected(locked):
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        sensitivities(locked, ["travel_distance_m"], ["vehicle.mass"], method="reverse")


def test_a_lift_off_moves_with_the_parameters():
    """The lift-off's time and place are interpolated to the load's zero crossing, so the event's own
    shift is in the derivatives: they match differences of simulate's event (2 % steps: the event
    moves by many integration steps) to the curvature, and the outcome Function's differences."""
    problem = edsvs_opt.load_problem("problems/j_turn_liftoff.toml")
    wrt = ["surface.friction_factor", "initial.speed"]
    of = outcome_function(problem, ["termination_time_s", "final_state.x_m"], wrt)
    t_end = of.nominal_summary["termination_time_s"]
    assert of.values()[0] == pytest.approx(t_end, abs=problem.simulation.timestep_s)
    rev, fwd = of.jacobian("reverse"), of.jacobian("forward")
    np.testing.assert_allclose(rev, fwd, rtol=1e-10)
    assert rev[0, 0] < -0.5  # more friction, an earlier lift-off
    for j, name in enumerate(wrt):
        h = 0.02 * of.theta0[j]
        a, b = (edsvs_opt.simulate(parameter_path(name).set(problem, of.theta0[j] + s * h)).summary() for s in (1, -1))
        assert a["termination"] == b["termination"] == "wheel_lift_off"
        sim = [(a["termination_time_s"] - b["termination_time_s"]) / (2 * h),
               (a["final_state"]["x_m"] - b["final_state"]["x_m"]) / (2 * h)]
        np.testing.assert_allclose(rev[:, j], sim, rtol=0.15)
        e = np.zeros(2)
        e[j] = 1e-5 * of.theta0[j]
        fd = (of.values(of.theta0 + e) - of.values(of.theta0 - e)) / (2 * e[j])
        np.testing.assert_allclose(rev[:, j], fd, rtol=1e-3)


def test_the_stopping_time_of_a_locked_stop(locked):
    """t = v / (mu_s f g): its derivatives by AD, with the stop extrapolated to zero speed."""
    of = outcome_function(locked, ["termination_time_s"], ["surface.friction_factor", "initial.speed"])
    v, mu = locked.initial.speed_mps, locked.vehicle.tires.lf.mu_slide
    assert of.values()[0] == pytest.approx(v / (mu * G), rel=1e-9)
    np.testing.assert_allclose(of.jacobian()[0], [-v / (mu * G), 1 / (mu * G)], rtol=1e-7)

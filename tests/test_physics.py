"""Whole-vehicle physics against closed forms: bicycle-model yaw gain, stopping distances, static
load split on a grade, mirror symmetry, energy on a yaw to rest, consistent loads."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.controls import Table
from edsvs_opt.dynamics import rhs
from edsvs_opt.layout import OUTPUTS, STATES
from edsvs_opt.model import ModelStructure
from edsvs_opt.simulate import problem_params
from edsvs_opt.surface import G_MPS2, Surface
from models import C_F, C_R, MU_P, MU_S, all_wheels, problem, sedan

PROBLEMS = sorted(Path(__file__).resolve().parents[1].joinpath("problems").glob("*.toml"))

M, A, B, H = 1500.0, 1.2, 1.5, 0.55  # the test sedan
L = A + B


@pytest.mark.parametrize("speed", [10.0, 20.0, 30.0])
def test_steady_cornering_matches_linear_bicycle_yaw_gain(speed):
    # Linear bicycle model: r / delta = u / (L + K u^2 / g), with the understeer gradient
    # K = W_f / C_f - W_r / C_r (rad per g), W the static axle weights (N), C the axle stiffness
    # (two tires, N/rad). Test sedan: W_f = 1500 g 1.5/2.7, W_r = 1500 g 1.2/2.7.
    w_f, w_r = M * G_MPS2 * B / L, M * G_MPS2 * A / L
    K = w_f / (2 * C_F) - w_r / (2 * C_R)
    assert K > 0  # an understeering car
    delta = math.radians(0.05)  # tiny: alpha_bar << 1, the Fiala tire is linear to 0.3 %
    r_expected = speed * delta / (L + K * speed**2 / G_MPS2)
    steer = Table((0.0, 0.3), (0.0, delta))
    res = edsvs_opt.simulate(problem(speed=speed, steer=steer, end=8.0, out=0.1))
    r_final = res.state("r_radps")[-1]
    assert res.termination == "end_time"
    assert r_final == pytest.approx(r_expected, rel=3e-3)
    # settled: the last second holds the gain within 0.1 %
    tail = res.state("r_radps")[res.time_s > 7.0]
    assert np.ptp(tail) < 1e-3 * abs(r_expected)


def test_cold_load_guess_is_the_steady_cornering_balance():
    # In a steady turn v' = 0, so the tire forces sum to m u r sideways: the load loop's cold start.
    # From it one Newton iteration gains about three orders of magnitude over a start from zero force
    # (the gravity balance of a level road); the coasting car here is close to, not exactly, steady.
    steer = Table((0.0, 0.3), (0.0, math.radians(3.0)))
    pr = problem(speed=20.0, steer=steer, end=6.0, out=0.1)
    res = edsvs_opt.simulate(pr)
    x, u = res.states[-1], pr.driver.values_at([res.time_s[-1]])[0]
    assert abs(res.output("ay_mps2")[-1]) > 3.0  # a real turn
    structure = ModelStructure(rolloff_rows=len(pr.vehicle.rolloff.slip))
    p = problem_params(pr, structure)

    def residual(guess, iterations):
        return OUTPUTS.view(np.asarray(ca.evalf(rhs(structure, x, u, p, guess, iterations)[1])).ravel())

    for k in (1, 2):
        cold, zero = residual(None, k), residual((0.0, 0.0), k)
        assert cold.load_residual_g < 1e-2 * zero.load_residual_g
    assert residual(None, 2).load_residual_g < 1e-8
    y = residual(None, 4)
    u_, r_ = x[STATES.index("u_mps")], x[STATES.index("r_radps")]
    assert y.fy_tires_N == pytest.approx(pr.vehicle.mass_kg * u_ * r_, rel=0.02)


@pytest.mark.parametrize("speed", [15.0, 25.0])
def test_locked_wheel_stop_distance_is_v2_over_2_mu_s_g(speed):
    lock = Table.constant(1.0)
    res = edsvs_opt.simulate(problem(speed=speed, brake=all_wheels(lock), end=10.0))
    assert res.termination == "at_rest"
    expected = speed**2 / (2 * MU_S * G_MPS2)
    assert res.state("s_m")[-1] == pytest.approx(expected, rel=1e-5)
    assert res.state("y_m")[-1] == pytest.approx(0.0, abs=1e-9)
    # every tire marks the whole way
    for w in ("lf", "rf", "lr", "rr"):
        assert len(res.tire_marks[w]) == 1


def test_perfect_antilock_stops_on_mu_peak():
    v = sedan()
    tires = {w: replace(getattr(v.tires, w), antilock=1.0) for w in ("lf", "rf", "lr", "rr")}
    veh = replace(v, tires=replace(v.tires, **tires))
    res = edsvs_opt.simulate(problem(vehicle=veh, speed=20.0, brake=all_wheels(Table.constant(1.0)), end=10.0))
    assert res.state("s_m")[-1] == pytest.approx(20.0**2 / (2 * MU_P * G_MPS2), rel=1e-3)
    assert not any(res.tire_marks[w] for w in ("lf", "rf", "lr", "rr"))  # perfect antilock leaves no marks


@pytest.mark.parametrize("grade", [0.05, 0.10, -0.08])
def test_braked_car_at_rest_on_grade_loads_downhill_axle(grade):
    # Statics of a car held by its brakes, facing +x on a grade of angle t = atan(grade):
    # normal force m g cos t, tire forces balance m g sin t along the slope at ground level, so the
    # moment about the rear contact gives front axle = m g (b cos t - h sin t) / L (uphill facing).
    t = math.atan(grade)
    front = M * G_MPS2 * (B * math.cos(t) - H * math.sin(t)) / L
    rear = M * G_MPS2 * (A * math.cos(t) + H * math.sin(t)) / L
    res = edsvs_opt.simulate(problem(speed=0.0, brake=all_wheels(Table.constant(1.0)), end=1.0,
                                     surface=Surface(grade=grade)))
    assert res.termination == "at_rest"
    fz = {w: res.output(f"fz_{w}_N")[0] for w in ("lf", "rf", "lr", "rr")}
    assert fz["lf"] + fz["rf"] == pytest.approx(front, rel=1e-9)
    assert fz["lr"] + fz["rr"] == pytest.approx(rear, rel=1e-9)
    assert fz["lf"] == pytest.approx(fz["rf"], rel=1e-12)
    # the brakes hold: the car has not moved
    assert abs(res.state("x_m")[-1]) < 1e-9


def test_braked_car_on_cross_slope_loads_downhill_side():
    # Cross-slope c: the +y side higher, so the car (facing +x) leans left; lateral transfer
    # h m g sin(t) split by the roll couple: front (rho / t_f), rear ((1 - rho) / t_r).
    c = 0.06
    t = math.atan(c)
    res = edsvs_opt.simulate(problem(speed=0.0, brake=all_wheels(Table.constant(1.0)), end=1.0,
                                     surface=Surface(cross_slope=c)))
    dfront = 0.55 * H * M * G_MPS2 * math.sin(t) / 1.5
    fz = {w: res.output(f"fz_{w}_N")[0] for w in ("lf", "rf", "lr", "rr")}
    assert fz["lf"] - fz["rf"] == pytest.approx(2 * dfront, rel=1e-9)
    assert fz["lf"] > fz["rf"] and fz["lr"] > fz["rr"]


def test_mirrored_steer_mirrors_the_path():
    steer = Table((0.0, 0.5, 1.0, 1.5, 2.0), (0.0, 0.03, 0.0, -0.03, 0.0))
    mirror = Table(steer.at, tuple(-v for v in steer.values))
    brake = {"lf": Table((0.0, 1.0, 1.2), (0.0, 0.0, 0.4)), "rf": Table((0.0, 1.0, 1.2), (0.0, 0.0, 0.4))}
    a = edsvs_opt.simulate(problem(speed=25.0, steer=steer, brake=brake, end=3.0))
    b = edsvs_opt.simulate(problem(speed=25.0, steer=mirror, brake=brake, end=3.0))
    np.testing.assert_allclose(a.state("x_m"), b.state("x_m"), rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.state("y_m"), -b.state("y_m"), rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.state("psi_rad"), -b.state("psi_rad"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.output("fz_lf_N"), b.output("fz_rf_N"), rtol=1e-9)


def test_all_wheels_locked_energy_never_increases_on_a_yaw_to_rest():
    # A car sliding sideways and spinning with every wheel locked: each tire force opposes its contact
    # point's velocity, so the kinetic energy (translation + yaw) can only fall.
    lock = all_wheels(Table.constant(1.0))
    res = edsvs_opt.simulate(problem(speed=25.0, brake=lock, end=10.0, out=0.001, sideslip_rad=math.radians(40),
                                     yaw_rate_radps=1.5))
    assert res.termination == "at_rest"
    u, v, r = res.state("u_mps"), res.state("v_mps"), res.state("r_radps")
    energy = 0.5 * M * (u**2 + v**2) + 0.5 * 2500.0 * r**2
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert energy[-1] < 1e-3 * energy[0]
    assert abs(res.state("psi_rad")[-1]) > 0.5  # it really did yaw


def test_vehicle_sliding_backward_decelerates():
    # Heading +x, moving -x (sideslip 180 deg), all wheels locked: straight back to rest.
    res = edsvs_opt.simulate(problem(speed=15.0, brake=all_wheels(Table.constant(1.0)), end=10.0,
                                     sideslip_rad=math.pi))
    assert res.termination == "at_rest"
    assert res.state("x_m")[-1] == pytest.approx(-15.0**2 / (2 * MU_S * G_MPS2), rel=1e-3)


def test_load_residual_reports_the_corrector_stage():
    # At the braking-in-turn lock-up instant the forces jump; one corrector iteration from the
    # predictor's loads is then far from consistent, while the predictor (four iterations) is. The
    # reported residual is the larger of the two stages, so it shows it.
    pr = edsvs_opt.load_problem(PROBLEMS[0].parent / "braking_in_turn.toml")
    one = edsvs_opt.simulate(pr, structure=ModelStructure.fitted(pr.vehicle, pr.surface, corrector_iterations=1))
    default = edsvs_opt.simulate(pr)
    assert one.extremes["max_load_residual_g"] > 1e-3
    assert default.extremes["max_load_residual_g"] < 1e-9


def test_summary_peaks_are_taken_at_every_step():
    pr = edsvs_opt.load_problem(PROBLEMS[0].parent / "lane_change.toml")
    coarse = replace(pr, simulation=replace(pr.simulation, output_interval_s=0.25))
    fine = edsvs_opt.simulate(pr).summary()
    s = edsvs_opt.simulate(coarse).summary()
    assert s["max_lateral_accel_g"] == pytest.approx(fine["max_lateral_accel_g"], rel=1e-12)
    thinned = np.abs(edsvs_opt.simulate(coarse).output("ay_mps2")).max() / G_MPS2
    assert s["max_lateral_accel_g"] > thinned  # the output rows alone miss the peak


@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_loads_are_consistent_with_forces_on_every_example(path):
    res = edsvs_opt.simulate(edsvs_opt.load_problem(path))
    # at every step and at both of Heun's stages (the extremes are over every step)
    assert res.extremes["max_load_residual_g"] < 1e-6
    assert res.extremes["max_load_residual_g"] >= res.output("load_residual_g").max()
    fz_total = res.output("fz_total_N")
    gn = res.problem.surface.gravity_components_mps2()[2]
    np.testing.assert_allclose(fz_total, res.problem.vehicle.mass_kg * gn, rtol=1e-12)


def test_wheel_lift_off_halts_where_a_load_goes_negative():
    res = edsvs_opt.simulate(edsvs_opt.load_problem(Path(__file__).parents[1] / "problems" / "j_turn_liftoff.toml"))
    assert res.termination == "wheel_lift_off"
    fz = np.stack([res.output(f"fz_{w}_N") for w in ("lf", "rf", "lr", "rr")], axis=1)
    assert fz[-1].min() < 0 <= fz[:-1].min()  # halted at the first negative load, not before
    wheel = ("left front", "right front", "left rear", "right rear")[int(np.argmin(fz[-1]))]
    assert wheel in res.messages[-1] and f"{res.termination_time_s:.3f}" in res.messages[-1]
    # the same turn on a slippery road slides instead: no lift-off
    p = edsvs_opt.load_problem(Path(__file__).parents[1] / "problems" / "j_turn_liftoff.toml")
    slippery = edsvs_opt.simulate(replace(p, surface=replace(p.surface, friction_factor=0.5)))
    assert slippery.termination == "end_time"


def test_roll_or_pitch_beyond_15_degrees_is_fatal():
    # 20 % grade and 20 % cross-slope: 11.3 deg each way at heading 0, but the steepest line of the
    # plane (heading 45 deg) is atan(0.2 sqrt 2) = 15.8 deg. Turning toward it crosses 15 deg.
    surface = Surface(grade=0.2, cross_slope=0.2)
    steer = Table((0.0, 0.5), (0.0, math.radians(10)))
    res = edsvs_opt.simulate(problem(speed=8.0, steer=steer, end=10.0, surface=surface))
    assert res.termination == "excessive_roll_pitch"
    worst = np.maximum(np.abs(res.output("roll_rad")), np.abs(res.output("pitch_rad")))
    assert worst[-1] > math.radians(15) >= worst[:-1].max()
    assert "15 deg" in res.messages[-1]


def test_initial_state_beyond_15_degrees_is_refused():
    with pytest.raises(edsvs_opt.InputError, match="15 deg"):
        edsvs_opt.simulate(problem(speed=10.0, surface=Surface(grade=0.3)))

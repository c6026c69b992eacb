"""Parameter paths and what a sweep varies: resolution, units, validation, clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt import InputError
from edsvs_opt.distributions import (
    Distribution,
    Normal,
    TruncatedNormal,
    Uniform,
    parse_spec,
)
from edsvs_opt.paths import parameter_path, valid_paths

MPH = 0.44704
LB = 0.45359237


@pytest.fixture(scope="module")
def problem():
    return edsvs_opt.load_problem("problems/braking_in_turn.toml")


def test_every_listed_path_resolves_and_round_trips(problem):
    for name in valid_paths():
        path = parameter_path(name)
        if name.endswith(".antilock") or name.startswith("driver.throttle"):
            continue  # the problem has no antilock to read back exactly / no throttle table
        v = path.get(problem)
        again = path.set(problem, v)
        assert path.get(again) == pytest.approx(v, rel=1e-12), name


def test_paths_set_the_named_field(problem):
    p = parameter_path("vehicle.mass").set(problem, 1500.0)
    assert p.vehicle.mass_kg == 1500.0 and problem.vehicle.mass_kg == 1300.0
    p = parameter_path("vehicle.tires.front.mu_peak").set(problem, 1.2)
    assert [p.vehicle.tires[w].mu_peak for w in ("lf", "rf", "lr", "rr")] == \
        [1.2, 1.2, problem.vehicle.tires.lr.mu_peak, problem.vehicle.tires.rr.mu_peak]
    p = parameter_path("initial.speed").set(problem, 20.0)
    assert p.initial.speed_mps == 20.0
    p = parameter_path("driver.brake.scale").set(problem, 0.5)
    assert max(p.driver.brake["lr"].values) == pytest.approx(0.45)
    assert max(p.driver.brake["lf"].values) == pytest.approx(0.35)
    p = parameter_path("driver.steer.scale").set(problem, 2.0)
    assert min(p.driver.steer.values) == pytest.approx(2 * min(problem.driver.steer.values))


def test_a_tire_group_shift_moves_each_tire_from_its_own_value(problem):
    path = parameter_path("vehicle.tires.*.cornering_stiffness")
    before = [problem.vehicle.tires[w].cornering_stiffness_N_per_rad for w in ("lf", "lr")]
    moved = path.shift(problem, 100.0)
    after = [moved.vehicle.tires[w].cornering_stiffness_N_per_rad for w in ("lf", "lr")]
    assert np.allclose(np.subtract(after, before), 100.0)
    assert path.get(problem) == pytest.approx(np.mean([problem.vehicle.tires[w].cornering_stiffness_N_per_rad
                                                       for w in ("lf", "rf", "lr", "rr")]))


def test_a_tire_scale_multiplies_each_tires_own_value(problem):
    path = parameter_path("vehicle.tires.*.cornering_stiffness.scale")
    before = np.array([problem.vehicle.tires[w].cornering_stiffness_N_per_rad for w in ("lf", "rf", "lr", "rr")])
    assert path.get(problem) == 1.0 and path.kind == "number" and path.linear
    moved = path.set(problem, 1.2)
    after = np.array([moved.vehicle.tires[w].cornering_stiffness_N_per_rad for w in ("lf", "rf", "lr", "rr")])
    np.testing.assert_allclose(after, 1.2 * before, rtol=1e-15)
    shifted = path.shift(problem, 0.1)  # a shift of the factor from 1
    np.testing.assert_allclose([shifted.vehicle.tires[w].cornering_stiffness_N_per_rad for w in ("lf", "rr")],
                               1.1 * before[[0, 3]], rtol=1e-15)
    front = parameter_path("vehicle.tires.front.mu_peak.scale").set(problem, 0.9)
    assert front.vehicle.tires.lf.mu_peak == pytest.approx(0.9 * problem.vehicle.tires.lf.mu_peak)
    assert front.vehicle.tires.lr.mu_peak == problem.vehicle.tires.lr.mu_peak
    with pytest.raises(InputError, match=r"vehicle.tires.\*.cornering_stiffness.scale = 0.0: expected a scale "
                                         r"factor > 0"):
        path.set(problem, 0.0)
    with pytest.raises(InputError, match="unknown parameter path 'vehicle.tires.lf.antilock.scale'"):
        parameter_path("vehicle.tires.lf.antilock.scale")


def test_unknown_path_names_the_closest_valid_one():
    with pytest.raises(InputError, match=r"unknown parameter path 'surface.friction'; did you mean "
                                         r"'surface.friction_factor'\?") as e:
        parameter_path("surface.friction")
    assert "valid:" in str(e.value) and "vehicle.cg_height" in str(e.value)
    with pytest.raises(InputError, match="did you mean 'vehicle.tires.lf.cornering_stiffness'"):
        parameter_path("vehicle.tires.lf.cornering_stifness")
    with pytest.raises(InputError, match="unknown parameter path 'vehicle.tires.xx.mu_peak'"):
        parameter_path("vehicle.tires.xx.mu_peak")
    with pytest.raises(InputError, match="expected a string"):
        parameter_path(3)


def test_impossible_values_get_the_loaders_errors(problem):
    with pytest.raises(InputError, match=r"surface.friction_factor = -0.1: expected a factor in \(0, 2\]"):
        parameter_path("surface.friction_factor").set(problem, -0.1)
    mu_s = problem.vehicle.tires.lf.mu_slide
    with pytest.raises(InputError, match=r"tires.lf.mu_slide = .*expected a number in \(0, mu_peak"):
        parameter_path("vehicle.tires.*.mu_peak").set(problem, mu_s * 0.9)
    with pytest.raises(InputError, match="vehicle.mass = -1.0: expected a positive finite value"):
        parameter_path("vehicle.mass").set(problem, -1.0)
    with pytest.raises(InputError, match="driver.brake for lf: lock-up 140 % exceeds 100 %"):
        parameter_path("driver.brake.scale").set(problem, 2.0)
    with pytest.raises(InputError, match="no throttle table for wheel 'lf'"):
        parameter_path("driver.throttle.lf.scale").set(problem, 2.0)
    with pytest.raises(InputError, match="expected a finite number"):
        parameter_path("vehicle.mass").set(problem, math.nan)


def test_specs_parse_units_for_the_paths_kind():
    speed = parameter_path("initial.speed")
    assert parse_spec(["40 mph", "50 mph"], speed) == pytest.approx([40 * MPH, 50 * MPH])
    assert parse_spec("[40 mph, 50 mph]", speed) == pytest.approx([40 * MPH, 50 * MPH])
    assert parse_spec("linspace(40 mph, 60 mph, 3)", speed) == pytest.approx([40 * MPH, 50 * MPH, 60 * MPH])
    d = parse_spec("normal(45 mph, 2 mph)", speed)
    assert isinstance(d, Distribution) and d.args == pytest.approx((45 * MPH, 2 * MPH))
    assert parse_spec(Uniform("3000 lb", "3500 lb"), parameter_path("vehicle.mass")).args == \
        pytest.approx((3000 * LB, 3500 * LB))
    assert parse_spec("uniform(0.6, 0.9)", parameter_path("surface.friction_factor")).args == (0.6, 0.9)
    assert parse_spec("triangular(1 ft, 2 ft, 3 ft)", parameter_path("vehicle.cg_height")).args == \
        pytest.approx((0.3048, 0.6096, 0.9144))


@pytest.mark.parametrize("spec, message", [
    ("uniform(0.9, 0.6)", r"expected lo < hi \(the range is empty\)"),
    ("uniform(0.6, 0.6)", "the range is empty"),
    ("normal(0.8, 0)", "a standard deviation > 0"),
    ("truncnormal(0.8, 0.1, 0.9, 0.7)", "the range is empty"),
    ("truncnormal(0.8, 0.01, 1.5, 1.6)", "holds some of the normal's probability"),
    ("triangular(0.6, 1.0, 0.9)", "lo <= mode <= hi"),
    ("uniform(0.6)", r"expected 2 arguments \(lo, hi\), got 1"),
    ("gauss(0.8, 0.1)", "unknown distribution 'gauss'; expected one of uniform, normal"),
    ("0.8 +- 0.1", "expected a distribution such as 'uniform"),
    ([], r"the grid is empty"),
    ("linspace(0.6, 0.9, 2.5)", "a whole count"),
    ("uniform(0.6 mph, 0.9)", "expected a plain number"),
    ({"lo": 1}, "expected a list of values"),
])
def test_bad_specs_are_refused_clearly(spec, message):
    with pytest.raises(InputError, match=message):
        parse_spec(spec, parameter_path("surface.friction_factor"))


def test_a_quantity_of_the_wrong_kind_is_refused():
    with pytest.raises(InputError, match=r"initial.speed.*'40 kg'.*expected a speed"):
        parse_spec(["40 kg"], parameter_path("initial.speed"))


def test_draws_are_reproducible_and_within_their_support():
    ff = parameter_path("surface.friction_factor")
    for d in (Uniform(0.6, 0.9), Normal(0.75, 0.05), TruncatedNormal(0.75, 0.1, 0.7, 0.8),
              Distribution("triangular", (0.6, 0.7, 0.9))):
        r = d.resolved(ff)
        a = r.draw(np.random.default_rng(5), 2000)
        b = r.draw(np.random.default_rng(5), 2000)
        assert np.array_equal(a, b) and len(a) == 2000
        lo, hi = r.support()
        assert a.min() >= lo and a.max() <= hi
    # the moments of the drawn samples are the distribution's (sampling error of 2000 draws)
    t = TruncatedNormal(0.0, 1.0, -1.0, 1.0).resolved(ff).draw(np.random.default_rng(1), 20000)
    var = 1 - 2 * math.exp(-0.5) / math.sqrt(2 * math.pi) / math.erf(1 / math.sqrt(2))
    assert t.mean() == pytest.approx(0.0, abs=0.02) and t.var() == pytest.approx(var, rel=0.03)
    tri = Distribution("triangular", (0.0, 0.25, 1.0)).resolved(ff).draw(np.random.default_rng(2), 20000)
    assert tri.mean() == pytest.approx(1.25 / 3, abs=0.01)

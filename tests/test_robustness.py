"""Twin experiments on fresh cases: a fixed handful from every family of ``benchmarks/robustness.py``.

Each case is drawn from its seed (a vehicle of the library, speed, input shapes, evidence rates and
noise), simulated by the exact model at 1 ms, and reconstructed with default settings and the
unknowns a reconstructionist would name. The reconstruction must converge (IPOPT's own optimality at
the last smoothing stage) and its 95 % interval of the initial speed must hold the truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.evidence import Track
from edsvs_opt.reconstruction.twins import FAMILIES, make_case, score

CASES = [("lane_change", 2), ("straight_braking", 0), ("braking_turn", 1), ("spin_to_rest", 3), ("throttle", 2),
         ("skid_marks", 2), ("yaw_marks", 1), ("impact_edr", 8), ("edr_record", 6)]


REPLAY_BOUND_M = {"spin_to_rest": 2.0}
"""The exact replay's largest distance from the evidence, m: a spin's fit may use the band of the smooth
twin's lock test that the exact model lacks, and its replay departs 1-4 m in about half the family's
cases (README, "Performance"; seed 3: 0.26 m on the homotopy, 1.28 m solved directly)."""


def test_every_family_has_a_case():
    assert {f for f, _ in CASES} == set(FAMILIES)


@pytest.mark.parametrize("family, seed", CASES)
def test_fresh_case_solves_and_its_interval_holds_the_truth(family, seed):
    twin = make_case(family, seed)
    rec = edsvs_opt.reconstruct(twin.case)
    row = score(twin, rec)
    assert row["solved"], (twin.description, rec.stages, rec.messages)
    assert row["covered"], (twin.description, row)
    assert 0 < row["sd_mps"] < 0.05 * twin.initial_speed_mps
    assert rec.replay_max_deviation_m() < REPLAY_BOUND_M.get(family, 1.0)
    assert sum(st[2] for st in row["stages"]) == row["iterations"] and row["stages"][-1][3]


def test_a_braking_to_rest_on_a_slope_solves_and_its_interval_holds_the_truth():
    """Straight braking seed 3 on a 6 % downhill grade with a 3 % cross-slope (56 % lock-up, to rest):
    with the exact model's holding force in the smooth twin, its rest phase left the Hessian so
    indefinite that every attempt stopped at the iteration limit (1,214 iterations in all)."""
    from edsvs_opt.surface import Surface

    twin = make_case("straight_braking", 3, Surface(grade=-0.06, cross_slope=0.03))
    rec = edsvs_opt.reconstruct(twin.case)
    row = score(twin, rec)
    assert row["solved"] and row["covered"], (twin.description, rec.stages, rec.messages)
    assert rec.replay_max_deviation_m() < 1.0


def test_cases_are_reproducible_and_name_the_users_unknowns():
    a, b = make_case("braking_turn", 7), make_case("braking_turn", 7)
    assert a.description == b.description and a.initial_speed_mps == b.initial_speed_mps
    np.testing.assert_array_equal(a.case.evidence.first(Track).x.values, b.case.evidence.first(Track).x.values)
    assert make_case("braking_turn", 8).description != a.description
    unknowns = a.case.settings.unknowns
    assert {"initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "steer",
            "brake"} <= set(unknowns)
    # the problem's own initial speed is a prior, not the truth
    assert not math.isclose(a.case.initial.speed_mps, a.initial_speed_mps, rel_tol=1e-6)


def test_a_scene_case_has_marks_no_track_its_own_frame_and_a_prior_pose_off_the_truth():
    from edsvs_opt.reconstruction.evidence import TireMark

    twin = make_case("skid_marks", 13)  # locked from an unknown onset: the brake is an unknown, EDR times it
    ev, unknowns = twin.case.evidence, twin.case.settings.unknowns
    assert ev.first(Track) is None and any(isinstance(t, TireMark) for t in ev.terms)
    assert "steer" not in unknowns and "brake" in unknowns
    assert "brake" not in make_case("skid_marks", 4).case.settings.unknowns  # locked from t = 0: known
    truth, prior = twin.truth.initial, twin.case.initial
    assert math.hypot(truth.x_m, truth.y_m) > 1.0
    assert 0.0 < math.hypot(prior.x_m - truth.x_m, prior.y_m - truth.y_m) < 10.0


def test_a_case_on_a_slope_draws_the_level_cases_vehicle_manoeuvre_and_start():
    from edsvs_opt.surface import Surface

    road = Surface(grade=-0.06, cross_slope=0.03)
    level, sloped = make_case("spin_to_rest", 0), make_case("spin_to_rest", 0, road)
    assert sloped.truth.surface == road and sloped.case.surface == road and level.case.surface == Surface()
    assert sloped.initial_speed_mps == level.initial_speed_mps
    assert sloped.truth.driver.tables() == level.truth.driver.tables()
    assert "grade -6.0 %, cross-slope +3.0 %" in sloped.description and "grade" not in level.description
    # the same noise draws on a motion that differs: downhill, the car slides farther
    assert sloped.case.evidence.first(Track).x.values[-1] != level.case.evidence.first(Track).x.values[-1]
    assert "friction factor 0.6;" in make_case("lane_change", 1, Surface(friction_factor=0.6)).description
    # a scene's truth starts at a random heading: its stopping time (the horizon) is taken there
    scene = make_case("skid_marks", 4, Surface(grade=0.08, cross_slope=-0.04))
    assert scene.truth.initial == make_case("skid_marks", 4).truth.initial
    assert edsvs_opt.simulate(scene.truth).termination == "at_rest"
    with pytest.raises(InputError, match="twin surface: expected a Surface, got float"):
        make_case("spin_to_rest", 0, -0.06)


def test_unknown_family_is_refused_with_the_choices():
    with pytest.raises(InputError, match="expected one of lane_change"):
        make_case("rollover", 0)


def test_a_survey_records_every_mark_of_a_wheel_but_the_specks_at_rest():
    """The yaw_to_rest truth's left front wheel marks twice (a break of 0.09 s) and for a few mm at
    rest: the survey records both marks, in order, each at least 1 m long; a wheel with one mark keeps it."""
    from pathlib import Path

    from edsvs_opt.reconstruction.twins import MARK_MIN_LENGTH_M, surveyed_marks

    folder = Path(__file__).resolve().parents[1] / "problems" / "reconstruction"
    res = edsvs_opt.simulate(edsvs_opt.load_problem(folder / "yaw_to_rest_truth.toml"))

    def length(m):
        return float(np.sum(np.hypot(np.diff(m[:, 1]), np.diff(m[:, 2]))))

    lf = surveyed_marks(res, "lf")
    assert len(res.tire_marks["lf"]) > len(lf) == 2
    assert lf[0][-1, 0] < lf[1][0, 0]  # in the order they were left, with a gap between
    assert all(length(m) >= MARK_MIN_LENGTH_M for m in lf)
    assert min(length(m) for m in res.tire_marks["lf"]) < MARK_MIN_LENGTH_M
    assert len(surveyed_marks(res, "rr")) == 1
    assert len(surveyed_marks(res, "lf", min_length_m=0.0)) == len(res.tire_marks["lf"])

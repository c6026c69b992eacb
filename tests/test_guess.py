"""The reconstruction's start: the evidence misfit of a simulated motion, and the simulated hypotheses
that replace the track's guess for a car that yaws and slides under locked wheels."""

from __future__ import annotations

import math

from dataclasses import replace

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.reconstruction.evidence import RestPosition, Track
from edsvs_opt.reconstruction.guess import (_refine, control_guess, evidence_misfit, guess_context, hypothesis_starts,
                                            initial_guess)
from edsvs_opt.reconstruction.twins import make_case
from edsvs_opt.reconstruction.unknowns import profiles


def _start(twin):
    pr = twin.case
    nodes = np.linspace(0.0, pr.settings.horizon_s, pr.settings.intervals + 1)
    profs = profiles(pr)
    g = initial_guess(pr, nodes)
    C = np.stack([control_guess(pr, p, g, nodes) for p in profs])
    return pr, profs, nodes, g, C


def test_misfit_of_the_truth_is_a_chi_square_of_the_observation_count():
    twin = make_case("spin_to_rest", 7)
    pr = twin.case
    track, rest = pr.evidence.first(Track), pr.evidence.first(RestPosition)
    n = 2 * len(track.time_s) + 2 + (rest.heading_rad is not None)
    m = evidence_misfit(pr, edsvs_opt.simulate(twin.truth))
    assert 0.3 * n < m < 2.5 * n  # noise alone: E = n, sd sqrt(2 n)


def test_spin_hypothesis_replaces_the_no_sideslip_guess_and_finds_the_spin():
    case = make_case("spin_to_rest", 7)  # a 7 deg steer step, rear wheels locked: the car spins 190 deg
    pr, profs, nodes, g, C = _start(case)
    g2, C2 = hypothesis_starts(pr, profs, g, C, nodes)[0]
    assert g2 is not g
    truth = edsvs_opt.simulate(case.truth)
    d = g2["psi_rad"][-1] - truth.state("psi_rad")[-1]
    assert abs(math.degrees(math.atan2(math.sin(d), math.cos(d)))) < 20
    names = [p.name for p in profs]
    assert C2[names.index("brake_rear"), -1] == 1.0 and C2[names.index("brake_front"), -1] == 0.0
    assert C2.shape == C.shape and np.all(C2 >= [[p.lower] for p in profs]) and np.all(C2 <= [[p.upper] for p in profs])


def test_without_an_unknown_lockup_the_track_guess_stays():
    pr, profs, nodes, g, C = _start(make_case("lane_change", 2))
    g2, C2 = hypothesis_starts(pr, profs, g, C, nodes)[0]
    assert g2 is g and C2 is C


def test_below_the_friction_limit_no_hypothesis_is_tried():
    # braking in a turn at 0.19 g, 69 % / 39 % lock-up: rolling tires; a spin hypothesis fits its CG track
    # better than the track guess's own inputs run open loop, so only the limit keeps it out
    pr, profs, nodes, g, C = _start(make_case("braking_turn", 12))
    g2, C2 = hypothesis_starts(pr, profs, g, C, nodes)[0]
    assert g2 is g and C2 is C


def test_a_spin_has_two_starts_the_refined_hypothesis_first_and_it_fits_within_the_gate():
    case = make_case("spin_to_rest", 5)  # the grid's best hypothesis misfits 2,288 for 63 observations
    pr, profs, nodes, g, C = _start(case)
    starts = hypothesis_starts(pr, profs, g, C, nodes)
    assert len(starts) == 2 and starts[1][0] is g and starts[1][1] is C
    # the refined hypothesis follows the spin: its heading at rest near the truth's
    first = starts[0][0]
    truth = edsvs_opt.simulate(case.truth)
    d = first["psi_rad"][-1] - truth.state("psi_rad")[-1]
    assert first is not g and abs(math.degrees(math.atan2(math.sin(d), math.cos(d)))) < 15


def test_each_lock_pattern_is_refined_so_a_slow_guess_still_finds_the_all_locked_spin():
    # every wheel locked 0.35 s after a -6.2 deg step at 37.5 mph; the track's guess starts 0.26 m/s
    # slow, so on the grid five front lock-ups fit better than any all-locked run (misfit 1,522 against
    # 2,180); refined, the all-locked run fits best by far (34 against 666; the truth's own: 21)
    case = make_case("spin_to_rest", 40)
    pr, profs, nodes, g, C = _start(case)
    first, C1 = hypothesis_starts(pr, profs, g, C, nodes)[0]
    names = [p.name for p in profs]
    assert first is not g
    assert C1[names.index("brake_front"), -1] == 1.0 and C1[names.index("brake_rear"), -1] == 1.0
    truth = edsvs_opt.simulate(case.truth)
    d = first["psi_rad"][-1] - truth.state("psi_rad")[-1]
    assert abs(math.degrees(math.atan2(math.sin(d), math.cos(d)))) < 20


def test_refine_is_a_compass_search_that_never_worsens_and_finds_a_quadratic_minimum():
    from edsvs_opt.reconstruction.guess import _Hypothesis

    target = np.array([math.radians(5.0), 0.35, 0.12, 0.5, math.radians(2.0), 0.0, 0.0])
    weights = np.array([1 / math.radians(1.0), 1 / 0.05, 1 / 0.05, 1 / 0.5, 1 / math.radians(1.0), 1.0, 1.0])

    def score(h):
        return float(np.sum(((h.vector() - target) * weights) ** 2))

    start = _Hypothesis(math.radians(2.0), 0.3, (1.0,), (0.1,))
    best, m = _refine(score, start, score(start))
    assert m < score(start) / 20
    np.testing.assert_allclose(best.vector(), target, atol=0.2 / weights.min() + 0.02)
    # an axle that does not lock keeps its lag: nothing to refine there
    off = _Hypothesis(math.radians(2.0), 0.3, (0.0,), (0.1,))
    assert _refine(score, off, score(off))[0].lags == (0.1,)


def test_one_start_where_no_hypothesis_is_tried():
    pr, profs, nodes, g, C = _start(make_case("lane_change", 2))
    assert hypothesis_starts(pr, profs, g, C, nodes) == [(g, C)]


def test_levenberg_marquardt_solves_a_curved_valley_and_leaves_unscaled_coordinates():
    """Rosenbrock's valley as residuals (1 - a, 10 (b - a^2)): from (-1.2, 1) near the minimum (1, 1) (it
    stops where a step gains less than a thousandth, a start's precision), where a search along the
    coordinates crawls; a third coordinate of zero scale is not moved."""
    from edsvs_opt.reconstruction.guess import _levenberg_marquardt

    def residuals(v):
        return np.array([1.0 - v[0], 10.0 * (v[1] - v[0] ** 2), v[2] - 5.0])

    v = _levenberg_marquardt(residuals, np.array([-1.2, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]), 100)
    np.testing.assert_allclose(v[:2], [1.0, 1.0], atol=0.1)
    assert np.sum(residuals(v)[:2] ** 2) < 1e-2 * np.sum(residuals(np.array([-1.2, 1.0, 0.0]))[:2] ** 2)
    assert v[2] == 0.0
    # a start out of reach (None) is returned as it is
    assert _levenberg_marquardt(lambda v: None, np.array([2.0]), np.array([1.0]), 10)[0] == 2.0


def test_a_scene_start_is_fitted_to_the_marks_and_rest_from_a_prior_read_off_a_sketch():
    """No track: a skid to rest surveyed in the scene's own frame, the prior pose 0.8 m and 18 deg off.
    The guess's initial state (fitted speed and pose, exact runs) lands on the truth's."""
    twin = make_case("skid_marks", 4)
    truth, prior = twin.truth.initial, twin.case.initial
    assert abs(math.degrees(prior.heading_rad - truth.heading_rad)) > 10
    nodes = np.linspace(0.0, twin.case.settings.horizon_s, twin.case.settings.intervals + 1)
    g = initial_guess(twin.case, nodes)
    assert math.hypot(g["x_m"][0] - truth.x_m, g["y_m"][0] - truth.y_m) < 0.3
    assert abs(math.degrees(g["psi_rad"][0] - truth.heading_rad)) < 0.5
    assert g["u_mps"][0] == pytest.approx(truth.speed_mps, rel=0.02)


def test_without_a_track_the_skid_mark_start_finds_the_lock_and_the_speed():
    """Marks, rest and EDR speeds, the braking onset unknown: the scanned lock puts the start within a
    metre and 2 % of the truth's speed, and the lock within 0.15 s of the truth's (1.26 s)."""
    twin = make_case("skid_marks", 13)
    pr, profs, nodes, g, C = _start(twin)
    pr = replace(pr, evidence=pr.evidence.resolved(pr.vehicle, guess_context(pr, g, nodes), nodes))
    first, controls = hypothesis_starts(pr, profs, g, C, nodes)[0]
    truth = twin.truth.initial
    assert math.hypot(first["x_m"][0] - truth.x_m, first["y_m"][0] - truth.y_m) < 1.0
    assert first["u_mps"][0] == pytest.approx(truth.speed_mps, rel=0.02)
    brake = controls[[p.name.startswith("brake") for p in profs].index(True)]
    assert nodes[np.argmax(brake > 0.5)] == pytest.approx(1.26, abs=0.15)


def _spin_scene(seed: int = 3):
    """A spin's run surveyed as yaw marks of two wheels and the rest pose: the case, the truth and the
    simulation settings of the run."""
    from edsvs_opt.reconstruction.evidence import Evidence, RestPosition, TireMark
    from edsvs_opt.simulate import simulate

    twin = make_case("spin_to_rest", seed)
    case = twin.case
    sim = replace(case.simulation, end_time_s=case.settings.horizon_s, output_interval_s=case.simulation.timestep_s)
    res = simulate(replace(twin.truth, simulation=sim))
    marks = []
    for w in ("lf", "rr"):
        poly = max(res.tire_marks[w], key=len)
        marks.append(TireMark(poly[::5, 1], poly[::5, 2], 0.05, w, "yaw", f"mark_{w}"))
    rest = RestPosition(float(res.state("x_m")[-1]), float(res.state("y_m")[-1]))
    return replace(case, evidence=Evidence((rest, *marks))), twin.truth, sim


def test_the_alignment_jacobian_matches_central_differences():
    """The distances' gradient (unit vector times the nearest point's rigid motion) and the rest's,
    against central differences of the residuals, away from the fit (a start 2 m and 10 deg off)."""
    from edsvs_opt.reconstruction.guess import _alignment_residuals
    from edsvs_opt.simulate import simulate

    case, truth, sim = _spin_scene()
    off = replace(truth.initial, x_m=truth.initial.x_m + 2.0, heading_rad=truth.initial.heading_rad + 0.17)
    residuals, jacobian = _alignment_residuals(case, simulate(replace(truth, initial=off, simulation=sim)), off)
    for v in (np.zeros(3), np.array([-0.15, -1.8, 0.3])):
        J = jacobian(v)
        fd = np.column_stack([(residuals(v + h * e) - residuals(v - h * e)) / (2 * h)
                              for e, h in zip(np.eye(3), (1e-6, 1e-5, 1e-5))])
        assert J.shape == (len(residuals(v)), 3)
        # per row, against its largest entry (the turn's, a lever of tens of metres): the nearest point's
        # own slide along the path, left out, is of second order
        rel = np.abs(J - fd).max(axis=1) / np.abs(fd).max(axis=1)
        assert rel.max() < 1e-3, rel.max()


def test_a_scene_hypothesis_is_laid_over_the_marks_and_rest_by_a_rigid_motion():
    """A spin's run surveyed as yaw marks of two wheels and the rest pose, then run again from a start
    3 m and 20 deg off: the alignment (Levenberg-Marquardt on the points' distances to the moved wheel
    paths and the rest) moves that start back onto the truth's (a level road: a rigid motion of the
    run is a run)."""
    from edsvs_opt.reconstruction.guess import _alignment, _moved_start
    from edsvs_opt.simulate import simulate

    case, twin_truth, sim = _spin_scene()
    truth = twin_truth.initial
    off = replace(truth, x_m=truth.x_m + 3.0, y_m=truth.y_m - 1.0, heading_rad=truth.heading_rad + math.radians(20))
    back = _moved_start(off, _alignment(case, simulate(replace(twin_truth, initial=off, simulation=sim)), off))
    assert math.hypot(back.x_m - truth.x_m, back.y_m - truth.y_m) < 0.1
    assert abs(math.degrees(back.heading_rad - truth.heading_rad)) < 0.2


def test_a_run_moved_rigidly_on_a_level_road_is_the_run_from_the_moved_start():
    """A spin's run moved by a turn of 25 deg and a shift (RunContext.moved) against the exact model run
    again from the moved start: the same states to rounding, and the same evidence misfit."""
    from edsvs_opt.reconstruction.guess import _moved_start, evidence_misfit, run_context
    from edsvs_opt.simulate import simulate

    case, truth, sim = _spin_scene()
    v = np.array([math.radians(25.0), 3.0, -1.5])
    run = simulate(replace(truth, simulation=sim))
    again = run_context(case, simulate(replace(truth, initial=_moved_start(truth.initial, v), simulation=sim)))
    moved = run_context(case, run).moved(float(v[0]), (float(v[1]), float(v[2])))
    for f in ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps"):
        assert np.max(np.abs(moved.states[f] - again.states[f])) < 1e-9, f
    assert np.max(np.abs(moved.states["x_m"] - run.state("x_m"))) > 1.0  # it did move
    assert evidence_misfit(case, moved) == pytest.approx(evidence_misfit(case, again), rel=1e-9)


def test_yaw_marks_without_a_track_start_the_solve_in_the_spin():
    """The yaw_marks twin (a spin surveyed as two yaw marks and the rest, no video): the guess from the
    problem's own tables slides straight; the scene hypotheses (a steer step at four speeds, each run
    laid over the marks and rest, the best of each steer onset refined) find the spin: the first start
    turns through the truth's 194 deg to within 15 deg, at the truth's speed to 1 % (the best three of
    the grid, all steering late, refined to 3 % fast)."""
    import json
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "problems" / "reconstruction"
    case = edsvs_opt.load_case(folder / "yaw_marks.toml")
    truth = json.loads((folder / "yaw_marks_truth.json").read_text())
    nodes = np.linspace(0.0, case.settings.horizon_s, case.settings.intervals + 1)
    g = initial_guess(case, nodes)
    case = replace(case, evidence=case.evidence.resolved(case.vehicle, guess_context(case, g, nodes), nodes))
    profs = profiles(case)
    C = np.stack([control_guess(case, p, g, nodes) for p in profs])
    starts = hypothesis_starts(case, profs, g, C, nodes)
    first = starts[0][0]
    assert len(starts) == 2 and first is not g
    assert abs(math.degrees(first["psi_rad"][-1] - g["psi_rad"][-1])) > 90  # the guess did not spin
    assert abs(math.degrees(first["psi_rad"][-1]) - truth["truth_simulation"]["final_state"]["heading_deg"]) < 15
    assert first["u_mps"][0] == pytest.approx(truth["initial_speed"]["mps"], rel=0.01)

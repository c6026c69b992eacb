"""Reconstruction: twin experiments (simulate known inputs, reconstruct, assert recovery), the
shooting solution against a replay of the same model, the smooth twin's limit, failures, errors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.reconstruction import Case
from edsvs_opt.reconstruction.evidence import Channel, Evidence, RestPosition, Track
from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.settings import ReconstructionSettings
from edsvs_opt.integrator import outputs_function
from edsvs_opt.layout import INPUTS, STATES
from edsvs_opt.model import ModelStructure, pack_params
from edsvs_opt.surface import Surface
from models import sedan

ROOT = Path(__file__).resolve().parents[1]
TRUTH = edsvs_opt.load_problem(ROOT / "problems" / "lane_change.toml")  # 45 mph, steering-wheel sine
T = 4.0


@pytest.fixture(scope="module")
def truth():
    return edsvs_opt.simulate(TRUTH)


def _problem(truth, noise: float = 0.0, seed: int = 0, intervals: int = 80, **settings) -> Case:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T + 1e-9, 1 / 30)
    x = np.interp(t, truth.time_s, truth.state("x_m")) + noise * rng.standard_normal(len(t))
    y = np.interp(t, truth.time_s, truth.state("y_m")) + noise * rng.standard_normal(len(t))
    sigma = noise if noise > 0 else 0.005  # noise-free data: a small sigma so the data, not the prior, decide
    track = Track(t, Channel(x, sigma, "x"), Channel(y, sigma, "y"))
    rec = ReconstructionSettings(unknowns=("initial_speed", "steer"), horizon_s=T, intervals=intervals, substeps=5,
                                 **({"smoothing": (0.01,)} | settings))
    # the prior initial speed is deliberately wrong: it is an unknown
    return Case(replace(TRUTH, initial=replace(TRUTH.initial, speed_mps=15.0),
                        simulation=replace(TRUTH.simulation, end_time_s=T)), Evidence(terms=(track,)), rec)


@pytest.fixture(scope="module")
def noise_free(truth):
    return edsvs_opt.reconstruct(_problem(truth))


def test_noise_free_twin_recovers_speed_and_steer(truth, noise_free):
    rec = noise_free
    assert rec.success, rec.messages
    v0 = truth.output("speed_mps")[0]
    assert rec.initial_speed_mps == pytest.approx(v0, abs=1e-3)  # 1 mm/s of 20 m/s
    true_steer = np.interp(rec.node_times_s, truth.time_s, truth.input("steer_rad"))
    err = np.degrees(rec.profile("steer") - true_steer)
    assert np.sqrt(np.mean(err**2)) < 0.1  # road-wheel degrees, against a 3.75 deg peak
    assert np.max(np.abs(err)) < 0.5  # at the table's sharp corners, which the rate prior rounds
    assert rec.summary()["replay_max_deviation_m"] < 0.05
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < v0 < hi


def test_iterations_and_a_second_solve_does_not_rebuild(truth, noise_free):
    assert noise_free.iterations <= 60
    again = edsvs_opt.reconstruct(_problem(truth))
    assert again.build_time_s == 0.0
    assert again.transcription is noise_free.transcription
    np.testing.assert_allclose(again.C, noise_free.C, rtol=1e-9, atol=1e-12)


def test_the_process_keeps_a_bounded_number_of_built_layouts(truth, monkeypatch):
    # the least recently used built NLP is dropped: a loop over many layouts stays within memory
    from edsvs_opt.reconstruction import solve as solve_mod

    monkeypatch.setattr(solve_mod, "TRANSCRIPTIONS_KEPT", 1)
    monkeypatch.setattr(solve_mod, "_CACHE", type(solve_mod._CACHE)())
    a, b = _problem(truth, intervals=20), _problem(truth, intervals=21)
    ta = solve_mod.transcription(a, compile=False)
    assert solve_mod.transcription(a, compile=False) is ta
    tb = solve_mod.transcription(b, compile=False)
    assert list(solve_mod._CACHE.values()) == [tb]
    assert solve_mod.transcription(a, compile=False) is not ta


def test_the_kept_layouts_are_bounded_by_the_memory_their_builds_took(truth, monkeypatch):
    from edsvs_opt.reconstruction import solve as solve_mod

    monkeypatch.setattr(solve_mod, "_CACHE", type(solve_mod._CACHE)())
    monkeypatch.setattr(solve_mod, "TRANSCRIPTION_MEMORY_BYTES", 4e9)
    resident = iter(range(0, 100 * 10**9, 3 * 10**9))  # each build adds 3 GB: two exceed the budget
    monkeypatch.setattr(solve_mod, "_resident_bytes", lambda: next(resident))
    ta = solve_mod.transcription(_problem(truth, intervals=20), compile=False)
    assert ta.memory_bytes == 3 * 10**9 and list(solve_mod._CACHE.values()) == [ta]  # the newest stays
    tb = solve_mod.transcription(_problem(truth, intervals=21), compile=False)
    assert list(solve_mod._CACHE.values()) == [tb]


def test_shooting_states_equal_a_replay_of_the_same_model(noise_free):
    rec = noise_free
    tx = rec.transcription
    same = edsvs_opt.simulate(rec.replay_problem, structure=tx.structure, smoothing=rec.stages[-1]["smoothing"])
    S = rec.substates
    for f in ("x_m", "y_m", "psi_rad", "u_mps", "r_radps"):
        np.testing.assert_allclose(np.interp(rec.substep_times_s, same.time_s, same.state(f)), S[STATES.index(f)],
                                   rtol=0, atol=1e-6)


def test_exact_replay_mismatch_is_reported(noise_free):
    s = noise_free.summary()
    assert 0 < s["replay_state_mismatch_m"] < 0.05  # the exact model differs from the smooth twin, a little
    assert s["warnings"] == []


def test_noisy_twin_interval_covers_the_truth(truth):
    rec = edsvs_opt.reconstruct(_problem(truth, noise=0.05, seed=3))
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < truth.output("speed_mps")[0] < hi
    assert rec.channels["track_x"]["rms_sigma"] == pytest.approx(1.0, abs=0.3)  # residuals at the noise level


def test_a_converged_fit_far_from_its_evidence_is_warned_about(truth):
    """5 cm of noise declared as 5 mm: IPOPT converges, the residuals sit near 10 sigma RMS, and the
    result says so; at the declared sigma of the noise it says nothing."""
    from edsvs_opt.reconstruction.diagnostics import fit_rms_sigma
    from edsvs_opt.reconstruction.result import FIT_WARNING_SIGMA

    case = _problem(truth, noise=0.05, seed=3)
    tr = case.evidence.first(Track)
    small = replace(tr, x=replace(tr.x, sigma=0.005), y=replace(tr.y, sigma=0.005))
    rec = edsvs_opt.reconstruct(replace(case, evidence=Evidence(terms=(small,))))
    fit = fit_rms_sigma(rec.channels)
    assert rec.success and fit > FIT_WARNING_SIGMA
    assert sum(w.startswith(f"the fit leaves the evidence {fit:.2g} sigma RMS from the model") for w in rec.warnings()) == 1
    assert not any("sigma RMS" in w for w in edsvs_opt.reconstruct(case).warnings())


def test_a_converged_fit_far_from_its_evidence_sends_the_search_on_to_a_finer_homotopy(truth, monkeypatch):
    """The first attempt converges but is taken for a fit far from the evidence: the finer homotopy
    runs too, and of the two converged attempts the better objective is kept (both in the record)."""
    from edsvs_opt.reconstruction import solve as solve_mod

    calls = []
    real = solve_mod._fits

    def fits(tx, attempt):
        calls.append(attempt[0][-1]["objective"])
        return len(calls) > 1 and real(tx, attempt)

    monkeypatch.setattr(solve_mod, "_fits", fits)
    rec = edsvs_opt.reconstruct(_problem(truth, noise=0.05, seed=3, smoothing=(0.05, 0.01), homotopy="always"))
    assert rec.success and len(calls) == 2
    assert sorted(st["smoothing"] for st in rec.stages) == pytest.approx(sorted([0.05, 0.01, 0.05, 0.01,
                                                                                 math.sqrt(0.05 * 0.01)]))
    assert rec.stages[-1]["objective"] == min(calls)  # the chosen attempt's stages come last
    first = [st for st in rec.stages if st["smoothing"] == 0.05]  # one solve, reused by the finer homotopy
    assert sorted(st["iterations"] for st in first)[0] == 0 < sorted(st["iterations"] for st in first)[1]
    assert first[0]["objective"] == first[1]["objective"]
    assert rec.iterations == sum(st["iterations"] for st in rec.stages)


def test_evidence_that_begins_late_is_warned_about(truth):
    """The same track from 0.67 s on: the steer before it follows the prior alone, and the result says so."""
    case = _problem(truth, noise=0.05, seed=3)
    tr = case.evidence.first(Track)
    keep = tr.time_s > 0.65
    late = replace(tr, time_s=tr.time_s[keep], x=replace(tr.x, values=tr.x.values[keep]),
                   y=replace(tr.y, values=tr.y.values[keep]))
    rec = edsvs_opt.reconstruct(replace(case, evidence=Evidence(terms=(late,))))
    assert rec.success
    assert [w for w in rec.warnings() if w.startswith("the timed evidence begins at 0.67 s")]
    assert not any("timed evidence" in w for w in edsvs_opt.reconstruct(case).warnings())


def test_coverage_over_noisy_seeds_is_near_95_percent(truth):
    # 12 seeds through one built solver (the layout is the same; only the data change).
    v0 = truth.output("speed_mps")[0]
    inside = 0
    for seed in range(12):
        rec = edsvs_opt.reconstruct(_problem(truth, noise=0.05, seed=100 + seed, intervals=40))
        lo, hi = rec.initial_speed_ci95_mps
        inside += lo < v0 < hi
    assert inside >= 9  # binomial(12, 0.95): P(inside <= 8) < 0.2 %


def test_stages_before_the_last_only_warm_start_it(truth):
    # the first stage is cut at 2 iterations (not converged), yet the last converges: a success
    rec = edsvs_opt.reconstruct(_problem(truth, intervals=40, smoothing=(0.05, 0.01), stage_max_iterations=2,
                                         homotopy="always"))
    first, last = rec.stages
    assert first["iterations"] == 2 and not first["success"]
    assert last["success"] and rec.success, rec.messages
    assert abs(rec.initial_speed_mps - truth.output("speed_mps")[0]) < 1e-3


def test_a_warm_start_stage_stops_at_its_looser_tolerance(truth, monkeypatch):
    # the stage before the last stops at WARM_START_TOL: fewer iterations there, the same answer
    from edsvs_opt.reconstruction import solve as solve_mod

    pr = _problem(truth, intervals=40, smoothing=(0.05, 0.01), homotopy="always")
    warm = edsvs_opt.reconstruct(pr)
    real = solve_mod.Transcription.solver
    monkeypatch.setattr(solve_mod.Transcription, "solver",
                        lambda self, print_level=0, max_iterations=None, warm_start=False, **kw:
                        real(self, print_level, max_iterations, False, **kw))
    tight = edsvs_opt.reconstruct(pr)
    assert warm.success and tight.success
    assert warm.stages[0]["iterations"] < tight.stages[0]["iterations"]
    assert warm.initial_speed_mps == pytest.approx(tight.initial_speed_mps, abs=1e-4)


def test_initial_sideslip_bound_is_enforced(truth):
    # the truth starts with no sideslip; a bound of [0.01, 0.02] rad must hold it at 0.01, active
    pr = _problem(truth, intervals=40)
    rec_settings = replace(pr.settings, unknowns=("initial_speed", "steer", "initial_sideslip"),
                           bounds={"initial_sideslip": (0.01, 0.02)})
    rec = edsvs_opt.reconstruct(replace(pr, settings=rec_settings))
    assert rec.success, rec.messages
    u0, v0 = rec.X[STATES.index("u_mps"), 0], rec.X[STATES.index("v_mps"), 0]
    assert math.atan2(v0, u0) == pytest.approx(0.01, abs=1e-6)
    free = edsvs_opt.reconstruct(replace(pr, settings=replace(rec_settings, bounds={})))
    fv0, fu0 = free.X[STATES.index("v_mps"), 0], free.X[STATES.index("u_mps"), 0]
    assert abs(math.atan2(fv0, fu0)) < 0.005  # unbounded, the data put it near the truth's 0
    # the active bound is held fixed in the covariance: the interval stays finite and positive
    lo, hi = rec.initial_speed_ci95_mps
    assert 0 < hi - lo < 1.0


def test_failed_solve_returns_diagnostics_in_physics_words(truth):
    rec = edsvs_opt.reconstruct(_problem(truth, max_iterations=2))
    assert not rec.success
    text = " ".join(rec.messages)
    assert "IPOPT did not settle in 2 iterations" in text and "fits the evidence to" in text
    # the last stage's approach, the polish of its last iterate, then its exact solve from the start
    assert "(after 2 on the projected Hessian and 2 in polishes that did not converge)" in text
    assert "no interval" in text
    assert "cannot join" not in text  # the iteration limit, not an infeasible problem
    open_gap = float(np.max(np.abs(rec.gaps))) > 1e-4
    assert ("shooting gap at t =" in text) == open_gap
    if open_gap:
        assert "stopped before the pieces joined" in text
    assert rec.summary()["status"] == "failed"


class _Tx:
    node_times = np.array([0.0, 0.5, 1.0])


@pytest.mark.parametrize("gap, status, expected, absent", [
    (1e-7, "Maximum_Iterations_Exceeded", "did not settle in 200 iterations", "shooting gap"),
    (0.3, "Maximum_Iterations_Exceeded", "stopped before the pieces joined", "cannot join"),
    (0.3, "Infeasible_Problem_Detected", "the inputs cannot join the pieces", "did not settle"),
])
def test_failure_messages_blame_a_gap_only_where_one_is_open(gap, status, expected, absent):
    from edsvs_opt.reconstruction.diagnostics import failure_messages

    gaps = np.zeros((7, 2))
    gaps[5, 1] = gap
    channels = {"track_x": {"n": 4, "rms_sigma": 1.1, "worst_sigma": 2.0, "worst_time_s": 0.5}}
    stages = [{"status": status, "iterations": 200, "smoothing": 0.01}]
    text = " ".join(failure_messages(None, _Tx(), stages, gaps, channels, 22.26, np.ones(7)))
    assert expected in text and absent not in text
    assert "1.1 sigma RMS" in text and "49.8 mph" in text and "no interval" in text


@pytest.mark.parametrize("eps", [1e-2, 1e-3, 1e-4])
def test_smooth_twin_converges_to_the_exact_model(eps):
    x = STATES.pack({"x_m": 0, "y_m": 0, "psi_rad": 0.1, "u_mps": 20, "v_mps": 0.6, "r_radps": 0.3, "s_m": 0})
    u = np.zeros(len(INPUTS))
    u[INPUTS.index("steer_rad")], u[INPUTS.index("brake_lf")], u[INPUTS.index("brake_rr")] = 0.04, 0.3, 0.5
    exact_s = ModelStructure()
    smooth_s = replace(exact_s, smooth=True)
    veh = sedan()
    xd_e = np.array(outputs_function(exact_s)(x, u, pack_params(exact_s, veh, Surface()))[0]).ravel()
    xd_s = np.array(outputs_function(smooth_s)(x, u, pack_params(smooth_s, veh, Surface(), smoothing=eps))[0]).ravel()
    scale = np.abs(xd_e) + 1e-3
    assert np.max(np.abs(xd_s - xd_e) / scale) < 30 * eps


def test_reconstruct_refuses_a_simulation_problem():
    with pytest.raises(edsvs_opt.InputError, match="expects a Case.*load_case"):
        edsvs_opt.reconstruct(TRUTH)


def test_observation_outside_the_horizon_is_refused(truth):
    p = _problem(truth)
    short = replace(p, settings=replace(p.settings, horizon_s=3.0))
    with pytest.raises(edsvs_opt.InputError, match="outside the reconstruction horizon"):
        edsvs_opt.reconstruct(short)


def test_rest_only_evidence_is_accepted_by_the_dataclasses():
    ev = Evidence(terms=(RestPosition(30.0, 2.0, math.radians(35)),))
    assert ev.times().size == 0
    with pytest.raises(edsvs_opt.InputError, match="evidence"):
        Evidence()


def test_layout_key_tells_an_antilock_vehicle_from_one_without(truth):
    from edsvs_opt.reconstruction.transcription import layout_key

    pr = _problem(truth)
    tires = pr.vehicle.tires
    abs_tires = type(tires)(**{w: replace(tires[w], antilock=1.0) for w in ("lf", "rf", "lr", "rr")})
    assert layout_key(pr) != layout_key(pr.with_problem(vehicle=replace(pr.vehicle, tires=abs_tires)))


class _Failing:
    """An IPOPT solver whose solve is real but reported as not converged."""

    def __init__(self, s):
        self.s = s

    def __call__(self, **kw):
        return self.s(**kw)

    def stats(self):
        return {**self.s.stats(), "success": False, "return_status": "Maximum_Iterations_Exceeded"}


def _last_stage_fails(monkeypatch, times: int) -> None:
    """The last smoothing stage's exact solves fail in its first ``times`` solves (a polish tried again
    from a larger barrier fails with the one before it)."""
    from edsvs_opt.reconstruction import solve as solve_mod
    from edsvs_opt.reconstruction.transcription import POLISH_BARRIERS

    real, calls, failing = solve_mod.Transcription.solver, [], [False]

    def solver(self, print_level=0, max_iterations=None, warm_start=False, polish=None, **kw):
        s = real(self, print_level, max_iterations, warm_start, polish=polish, **kw)
        if max_iterations is None or polish is not None:  # the last stage's exact solvers (a polish: limited)
            if polish in (None, POLISH_BARRIERS[0]):  # a stage's first exact solve
                calls.append(1)
                failing[0] = len(calls) <= times
            return _Failing(s) if failing[0] else s
        return s

    monkeypatch.setattr(solve_mod.Transcription, "solver", solver)


def _always_homotopy(case: Case) -> Case:
    return replace(case, settings=replace(case.settings, homotopy="always"))


def test_the_last_width_is_solved_directly_first_and_the_homotopy_is_the_fallback(monkeypatch):
    """By default (``homotopy = 'auto'``) a case with a track is solved at the last width alone; where
    that fails, the homotopy runs from the start: its stages follow the failed one. A scene of marks
    alone runs the homotopy first; 'fallback' and 'always' say which, and windows moved after a
    solve skip the finer homotopy."""
    from edsvs_opt.reconstruction.solve import finer, schedules

    case = edsvs_opt.load_case(ROOT / "problems" / "reconstruction" / "lane_change_video.toml")
    sm = tuple(case.settings.smoothing)
    assert case.settings.homotopy == "auto" and len(sm) == 2
    assert schedules(case) == [sm[-1:], sm, finer(sm)]
    assert schedules(case, moved=True) == [sm[-1:], sm]
    assert schedules(_always_homotopy(case)) == [sm, finer(sm)]
    scene = edsvs_opt.load_case(ROOT / "problems" / "reconstruction" / "yaw_marks.toml")
    assert schedules(scene) == [sm, finer(sm)]
    assert schedules(replace(scene, settings=replace(scene.settings, homotopy="fallback")))[0] == sm[-1:]
    one = replace(case, settings=replace(case.settings, smoothing=(0.01,)))
    assert schedules(one) == [(0.01,)]

    rec = edsvs_opt.reconstruct(case)
    assert [st["smoothing"] for st in rec.stages] == [sm[-1]] and rec.success
    _last_stage_fails(monkeypatch, 1)
    rec = edsvs_opt.reconstruct(case)
    assert [st["smoothing"] for st in rec.stages] == pytest.approx([sm[-1], *sm])
    assert [st["success"] for st in rec.stages] == [False, True, True] and rec.success


def test_an_unknown_homotopy_names_the_choices_and_a_problem_file_sets_one(tmp_path):
    from test_evidence_loader import changed, load

    with pytest.raises(InputError) as e:
        ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0, homotopy="sometimes")
    assert e.value.field == "reconstruction.homotopy"
    assert all(f"'{k}'" in str(e.value) for k in ("sometimes", "auto", "fallback", "always"))
    assert load(tmp_path, changed("reconstruction.homotopy", "always")).settings.homotopy == "always"


def test_a_stage_that_fails_after_a_converged_one_is_solved_again_after_a_shorter_step(monkeypatch):
    """The continuation's step is refined: when the last stage fails after the first converged, the
    geometric-mean width is solved from the converged solution, then the last stage again."""
    case = _always_homotopy(edsvs_opt.load_case(ROOT / "problems" / "reconstruction" / "lane_change_video.toml"))
    _last_stage_fails(monkeypatch, 1)
    rec = edsvs_opt.reconstruct(case)
    eps = [st["smoothing"] for st in rec.stages]
    sm = case.settings.smoothing
    assert eps == pytest.approx([*sm, math.sqrt(sm[-2] * sm[-1]), sm[-1]])
    assert [st["success"] for st in rec.stages] == [True] * (len(sm) - 1) + [False, True, True] and rec.success
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < 45.0 * 0.44704 < hi


def test_where_no_start_converges_every_start_is_solved_again_on_a_finer_homotopy(monkeypatch):
    from edsvs_opt.reconstruction.solve import finer

    assert finer((0.05, 0.01)) == pytest.approx((0.05, math.sqrt(0.05 * 0.01), 0.01))
    assert finer((0.1,)) == (0.1,)
    case = _always_homotopy(edsvs_opt.load_case(ROOT / "problems" / "reconstruction" / "lane_change_video.toml"))
    sm = case.settings.smoothing
    assert len(sm) == 2
    _last_stage_fails(monkeypatch, 2)  # the settings' homotopy fails, refined or not
    rec = edsvs_opt.reconstruct(case)
    mid = math.sqrt(sm[0] * sm[1])
    assert [st["smoothing"] for st in rec.stages] == pytest.approx([sm[0], sm[1], mid, sm[1], sm[0], mid, sm[1]])
    assert [st["success"] for st in rec.stages] == [True, False, True, False, True, True, True] and rec.success

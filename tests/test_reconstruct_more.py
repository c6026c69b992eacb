"""More reconstruction twin experiments: an EDR with an unknown clock offset, friction identification
from a locked-wheel skid, the ``edsvs-opt reconstruct`` command, piecewise-constant controls and a
track of a point that is not the CG.

Every twin simulates known inputs with the exact model (1 ms steps), samples the observations from
that run, reconstructs, and asserts recovery. Unless noted the data are noise-free but carry the
stated sigma, so the data, not the prior, decide; tolerances are stated where they are asserted.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.cli import main
from edsvs_opt.controls import DriverInputs, Table
from edsvs_opt.reconstruction import Case
from edsvs_opt.reconstruction.evidence import Channel, EdrRecord, Evidence, Track
from edsvs_opt.reconstruction.settings import ReconstructionSettings
from edsvs_opt.integrator import outputs_function
from edsvs_opt.layout import INPUTS, OUTPUTS, STATES
from edsvs_opt.model import ModelStructure, pack_params
from edsvs_opt.surface import Surface
from edsvs_opt.reconstruction.uncertainty import Z95
from test_reconstruct import TRUTH, _problem  # TRUTH: problems/lane_change.toml, BMW 320i at 45 mph

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "problems" / "reconstruction"
WHEELS = ("lf", "rf", "lr", "rr")


def _truth(problem: edsvs_opt.Problem, end: float) -> edsvs_opt.SimulationResult:
    """The exact model at 1 ms steps, output every 1 ms (sampling by interpolation is then ~1e-6 m)."""
    sim = replace(problem.simulation, timestep_s=1e-3, output_interval_s=1e-3, end_time_s=end)
    return edsvs_opt.simulate(replace(problem, simulation=sim))


def _cg_track(truth, t: np.ndarray, sigma: float) -> Track:
    x = np.interp(t, truth.time_s, truth.state("x_m"))
    y = np.interp(t, truth.time_s, truth.state("y_m"))
    return Track(t, Channel(x, sigma, "x"), Channel(y, sigma, "y"))


# ------------------------------------------------------------------ 1. EDR with an unknown clock offset
EDR_T = 2.0
EDR_OFFSET = 0.3  # the EDR's t = 0 is the model's t = 0.3 s: sample i is speed(t_i + 0.3), stamped t_i
EDR_BRAKE = Table((0.0, 0.2, 0.5, 10.0), (0.0, 0.0, 0.5, 0.5))  # 50 % lock-up demand: no wheel locks
EDR_TRUTH = replace(TRUTH, name="straight braking, 50 % lock-up demand",
                    driver=DriverInputs(brake={w: EDR_BRAKE for w in WHEELS}))


@pytest.fixture(scope="module")
def edr_truth():
    return _truth(EDR_TRUTH, EDR_T)


def _edr_problem(truth, noise: float = 0.0, seed: int = 0) -> Case:
    rng = np.random.default_rng(seed)
    track = _cg_track(truth, np.arange(0.0, EDR_T + 1e-9, 0.1), 0.05)  # CG at 10 Hz, sigma 5 cm
    if noise:
        track = Track(track.time_s, Channel(track.x.values + 0.05 * rng.standard_normal(len(track.time_s)), 0.05, "x"),
                      Channel(track.y.values + 0.05 * rng.standard_normal(len(track.time_s)), 0.05, "y"))
    stamps = np.arange(0.0, EDR_T - EDR_OFFSET + 1e-9, 0.5)  # 2 Hz: stamps 0, 0.5, 1.0, 1.5 s
    speed = np.interp(stamps + EDR_OFFSET, truth.time_s, truth.output("speed_mps"))
    if noise:
        speed = speed + 0.1 * rng.standard_normal(len(stamps))
    # nominal offset 0 (the prior), solved within the default bounds [-1, 1] s
    edr = EdrRecord(stamps, Channel(speed, 0.1, "edr_speed"), time_offset_s=0.0, offset_unknown=True)
    rec = ReconstructionSettings(unknowns=("initial_speed", "brake", "edr_time_offset"), horizon_s=EDR_T,
                                 intervals=40, substeps=5, brake_groups="all")
    # the brake is unknown (the problem's driver has none), the prior speed is 5 m/s wrong
    return Case(replace(EDR_TRUTH, driver=DriverInputs(), initial=replace(EDR_TRUTH.initial, speed_mps=15.0),
                        simulation=replace(EDR_TRUTH.simulation, end_time_s=EDR_T)), Evidence(terms=(track, edr)), rec)


def _offset(rec) -> tuple[float, float]:
    """The EDR clock offset and its sd: the one decision of the EDR term."""
    assert [d.name for d in rec.transcription.decisions] == ["edr_time_offset"]
    return float(rec.decisions[0]), float(rec.covariance.decision_sd[0])


def test_edr_clock_offset_is_recovered(edr_truth):
    assert edr_truth.output("speed_mps")[-1] < 13.0  # the speed changes: the offset is observable
    rec = edsvs_opt.reconstruct(_edr_problem(edr_truth))
    assert rec.success, rec.messages
    s = rec.summary()
    offset, sd = _offset(rec)
    assert rec.decision_values() == {"edr_time_offset": offset}
    assert s["edr_time_offset_s"] == pytest.approx(offset)
    assert offset == pytest.approx(EDR_OFFSET, abs=0.05)  # 50 ms, 2.5 of its sigma (about 20 ms)
    assert abs(offset - EDR_OFFSET) < Z95 * sd  # its 95 % interval covers the truth
    lo, hi = s["edr_time_offset_ci95_s"]
    assert lo < EDR_OFFSET < hi and hi - lo == pytest.approx(2 * Z95 * sd)
    v0 = edr_truth.output("speed_mps")[0]
    assert rec.initial_speed_mps == pytest.approx(v0, abs=0.1)  # 0.1 m/s of 20 m/s
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < v0 < hi
    # the single brake profile follows the 50 % plateau once the ramp is over (rate prior rounds the ramp)
    plateau = rec.node_times_s >= 0.8
    assert np.max(np.abs(rec.profile("brake")[plateau] - 0.5)) < 0.05  # lock-up fraction
    assert s["replay_max_deviation_m"] < 0.05  # the exact replay meets the noise-free track within 5 cm


def test_edr_clock_offset_with_noise_interval_covers_the_truth(edr_truth):
    # noise at the stated sigmas: 5 cm on the track, 0.1 m/s on the EDR (fixed seed)
    rec = edsvs_opt.reconstruct(_edr_problem(edr_truth, noise=1.0, seed=1))
    assert rec.success, rec.messages
    offset, sd = _offset(rec)
    assert offset == pytest.approx(EDR_OFFSET, abs=0.05)
    assert abs(offset - EDR_OFFSET) < Z95 * sd
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < edr_truth.output("speed_mps")[0] < hi


# ------------------------------------------------------------------ 2. friction identification
MU_T = 2.0
MU_TRUE = 0.7
LOCKED = DriverInputs(brake={w: Table((0.0, 10.0), (1.0, 1.0)) for w in WHEELS})  # 100 % lock-up from t = 0
MU_TRUTH = replace(TRUTH, name="locked-wheel skid on a 0.7 surface", driver=LOCKED,
                   surface=Surface(friction_factor=MU_TRUE))


@pytest.fixture(scope="module")
def friction(request):
    truth = _truth(MU_TRUTH, MU_T)  # 20.1 -> 7.9 m/s in 2 s, not yet at rest
    track = _cg_track(truth, np.arange(0.0, MU_T + 1e-9, 1 / 30), 0.02)  # CG at 30 Hz, sigma 2 cm, noise-free
    rec = ReconstructionSettings(unknowns=("initial_speed", "friction_factor"), horizon_s=MU_T, intervals=40,
                                 substeps=5)
    # the prior friction factor is the problem's own 1.0; the brake table (100 %) is known
    p = Case(replace(MU_TRUTH, surface=Surface(friction_factor=1.0), initial=replace(MU_TRUTH.initial, speed_mps=15.0),
                     simulation=replace(MU_TRUTH.simulation, end_time_s=MU_T)), Evidence(terms=(track,)), rec)
    return truth, edsvs_opt.reconstruct(p)


def test_friction_factor_is_identified_from_a_locked_wheel_skid(friction):
    truth, rec = friction
    assert rec.success, rec.messages
    assert np.all(truth.output("skid_long_lf") == 1.0)  # the truth's wheels are locked throughout
    assert rec.summary()["friction_factor"] == pytest.approx(float(rec.theta[0]))
    assert rec.theta[0] == pytest.approx(MU_TRUE, abs=0.02)  # 0.02 in the factor
    assert rec.covariance.theta_sd[0] < 0.01  # a skid at 30 Hz, 2 cm, pins the factor down
    assert rec.initial_speed_mps == pytest.approx(truth.output("speed_mps")[0], abs=0.05)  # 5 cm/s


def test_friction_factor_interval_covers_the_truth(friction):
    truth, rec = friction
    lo, hi = rec.summary()["friction_factor_ci95"]
    assert hi - lo == pytest.approx(2 * Z95 * rec.covariance.theta_sd[0])
    assert lo < MU_TRUE < hi  # fails: (0.6876, 0.6928)
    assert rec.summary()["replay_max_deviation_m"] < 0.05  # the exact replay meets the noise-free track


@pytest.mark.parametrize("eps", [1e-3, 1e-4])
def test_smooth_twin_converges_to_the_exact_model_with_locked_wheels(eps):
    x = STATES.pack({"x_m": 0, "y_m": 0, "psi_rad": 0, "u_mps": 18, "v_mps": 0, "r_radps": 0, "s_m": 0})
    u = np.zeros(len(INPUTS))
    for w in WHEELS:
        u[INPUTS.index(f"brake_{w}")] = 1.0  # 100 % lock-up demand: the exact model locks every wheel
    veh, surf = TRUTH.vehicle, Surface(friction_factor=MU_TRUE)
    exact_s = ModelStructure(rolloff_rows=len(veh.rolloff.slip))
    smooth_s = replace(exact_s, smooth=True)
    xd_e, y_e = (np.array(v).ravel() for v in outputs_function(exact_s)(x, u, pack_params(exact_s, veh, surf)))
    xd_s, y_s = (np.array(v).ravel() for v in
                 outputs_function(smooth_s)(x, u, pack_params(smooth_s, veh, surf, smoothing=eps)))
    assert y_e[OUTPUTS.index("skid_long_lf")] == 1.0
    iu = STATES.index("u_mps")
    assert xd_e[iu] == pytest.approx(-veh.tires["lf"].mu_slide * MU_TRUE * 9.80665, rel=1e-6)  # mu_s ff g
    assert abs(xd_s[iu] - xd_e[iu]) < 30 * eps * abs(xd_e[iu])  # the bound of test_smooth_twin_converges...
    assert y_s[OUTPUTS.index("skid_long_lf")] == pytest.approx(1.0, abs=30 * eps)


# ------------------------------------------------------------------ 3. the command
SUMMARY_KEYS = ("status", "ipopt_status", "iterations", "solve_time_s", "build_time_s", "initial_speed_mps",
                "initial_speed_ci95_mps", "residual_rms", "replay_max_deviation_m", "unknowns")


def _run(argv, capfd):
    code = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return code, out, err


def test_cli_reconstruct_writes_its_files(tmp_path, capfd):
    out_dir = tmp_path / "out"
    code, out, err = _run(["reconstruct", FOLDER / "lane_change_video.toml", "--out", out_dir], capfd)
    assert code == 0, out + err
    assert "Traceback" not in out + err
    # quiet by default: a line per smoothing stage, no IPOPT log
    assert "largest gap" in out
    assert out.count(" projected)") == 1  # the last stage's approach on the projected Hessian
    assert "EXIT:" not in out and "Number of Iterations" not in out
    for f in ("inputs.csv", "trajectory.csv", "summary.json", "reconstruction.png"):
        assert (out_dir / f).is_file(), f
    assert out.count("  smoothing ") == len(json.loads((out_dir / "summary.json").read_text())["stages"]) >= 1
    assert not list(out_dir.glob(".tmp-*"))
    header = (out_dir / "inputs.csv").read_text().splitlines()[0].split(",")
    assert header == ["time_s", "steer_deg", "steer_lo95_deg", "steer_hi95_deg"]
    rows = (out_dir / "inputs.csv").read_text().splitlines()[1:]
    assert len(rows) == 81  # 80 intervals
    traj = (out_dir / "trajectory.csv").read_text().splitlines()
    assert {"time_s", "x_m", "y_m", "speed_mps"} <= set(traj[0].split(",")) and len(traj) > 2
    s = json.loads((out_dir / "summary.json").read_text())
    for k in SUMMARY_KEYS:
        assert k in s, k
    assert s["status"] == "solved"
    truth = json.loads((FOLDER / "lane_change_video_truth.json").read_text())
    assert s["unknowns"] == truth["unknowns"]
    assert {"initial_x", "initial_y", "initial_heading", "initial_yaw_rate"} <= set(s["unknowns"])
    # every scalar unknown has its estimate and interval; the twin started at the origin, heading 0, no yaw
    assert set(s["estimates"]) == set(s["unknowns"]) - {"steer"}
    for name in ("initial_x", "initial_y", "initial_heading", "initial_yaw_rate"):
        lo, hi = s["estimates"][name]["ci95"]
        assert lo < 0.0 < hi, (name, lo, hi)
    assert s["estimates"]["initial_speed"]["ci95"] == s["initial_speed_ci95_mps"]
    assert "initial heading" in out and "deg" in out
    lo, hi = s["initial_speed_ci95_mps"]
    assert lo < truth["initial_speed"]["mps"] < hi  # 45 mph inside the 95 % interval
    assert "initial speed" in out and "mph" in out  # the problem's display units are US


def _failing_copy(tmp_path: Path) -> Path:
    text = (FOLDER / "lane_change_video.toml").read_text()
    assert text.count("[reconstruction]\n") == 1
    text = text.replace("[reconstruction]\n", "[reconstruction]\nmax_iterations = 2\n")
    shutil.copy(FOLDER / "lane_change_video_track.csv", tmp_path / "lane_change_video_track.csv")
    path = tmp_path / "lane_change_video_2_iterations.toml"
    path.write_text(text)
    return path


def test_cli_verbose_prints_ipopts_log_and_quiet_no_stage_lines(tmp_path, capfd):
    code, out, _ = _run(["reconstruct", FOLDER / "lane_change_video.toml", "--out", tmp_path / "v", "--verbose",
                         "--no-plot"], capfd)
    assert code == 0 and "EXIT:" in out
    code, out, _ = _run(["reconstruct", FOLDER / "lane_change_video.toml", "--out", tmp_path / "q", "--quiet",
                         "--no-plot"], capfd)
    assert code == 0 and "  smoothing " not in out and "initial speed" in out


def test_cli_failed_solve_exits_3_with_diagnostics(tmp_path, capfd):
    out_dir = tmp_path / "out"
    code, out, err = _run(["reconstruct", _failing_copy(tmp_path), "--out", out_dir, "--quiet"], capfd)
    assert code == 3, out + err
    assert "Traceback" not in out + err
    s = json.loads((out_dir / "summary.json").read_text())
    assert s["status"] == "failed"
    assert any("did not settle in 2 iterations" in m for m in s["messages"]), s["messages"]
    # the approach converged in its limit, and the polish from 1e-5 failed before the one from 1e-3
    assert s["stages"][-1]["polish_barrier"] == 1e-3
    assert any("and 2 in polishes that did not converge" in m for m in s["messages"]), s["messages"]
    assert "did not settle" in out  # the printed report carries the messages too


def test_cli_reconstruct_refuses_a_simulation_problem(tmp_path, capfd):
    out_dir = tmp_path / "out"
    code, out, err = _run(["reconstruct", ROOT / "problems" / "lane_change.toml", "--out", out_dir, "--quiet"], capfd)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "reconstruction" in lines[0], err
    assert "Traceback" not in out + err
    assert not out_dir.exists()  # bad input writes nothing


# ------------------------------------------------------------------ 4, 5. the lane change on the CG track
@pytest.fixture(scope="module")
def truth():
    return edsvs_opt.simulate(TRUTH)


def _sigma(p: Case, sigma: float) -> Case:
    """The same (noise-free) track with another stated sigma in x and y."""
    tr = p.evidence.first(Track)
    tr = replace(tr, x=replace(tr.x, sigma=sigma), y=replace(tr.y, sigma=sigma))
    return replace(p, evidence=Evidence(terms=(tr,)))


def _check_constant_controls(truth, rec) -> None:
    assert rec.success, rec.messages
    assert rec.transcription.linear is False
    s = rec.summary()
    # the replay holds each value and ramps to the next over the interval's last step: it reproduces
    # the shooting states up to the smooth twin's difference from the exact model (5 cm over 80 m)
    assert s["replay_state_mismatch_m"] < 0.05
    assert rec.initial_speed_mps == pytest.approx(truth.output("speed_mps")[0], abs=0.02)  # 2 cm/s of 20 m/s
    # a held value stands for its interval: compare with the truth at mid-interval
    h = rec.transcription.case.settings.interval_s
    mid = np.interp(rec.node_times_s[:-1] + h / 2, truth.time_s, truth.input("steer_rad"))
    err = np.degrees(rec.profile("steer")[:-1] - mid)
    assert np.sqrt(np.mean(err**2)) < 0.2  # road-wheel degrees, against a 3.75 deg peak


def test_piecewise_constant_controls_solve_and_replay_exactly_2cm(truth):
    # noise-free CG track with a stated sigma of 2 cm
    _check_constant_controls(truth, edsvs_opt.reconstruct(_sigma(_problem(truth, controls="constant"), 0.02)))


def test_piecewise_constant_controls_solve_and_replay_exactly(truth):
    _check_constant_controls(truth, edsvs_opt.reconstruct(_problem(truth, controls="constant")))


def _bumper(truth, p: Case, a: float = 2.0) -> Case:
    """The same problem observed through the point ``a`` m ahead of the CG on the centre line (a
    front-bumper centre): x + a cos(psi), y + a sin(psi) of the truth states at the track's times."""
    tr = p.evidence.first(Track)
    t = tr.time_s
    x, y, psi = (np.interp(t, truth.time_s, truth.state(f)) for f in ("x_m", "y_m", "psi_rad"))
    bumper = Track(t, Channel(x + a * np.cos(psi), tr.x.sigma, "x"), Channel(y + a * np.sin(psi), tr.y.sigma, "y"),
                   point_m=(a, 0.0))
    return replace(p, evidence=Evidence(terms=(bumper,)))


def _check_bumper(truth, cg_problem: Case) -> None:
    cg = edsvs_opt.reconstruct(cg_problem)
    rec = edsvs_opt.reconstruct(_bumper(truth, cg_problem))
    assert cg.success, cg.messages
    assert rec.success, rec.messages
    assert rec.initial_speed_mps == pytest.approx(cg.initial_speed_mps, abs=0.01)  # 1 cm/s
    assert rec.initial_speed_mps == pytest.approx(truth.output("speed_mps")[0], abs=0.01)
    np.testing.assert_allclose(rec.profile("steer"), cg.profile("steer"), atol=math.radians(0.3))  # road wheel
    assert rec.summary()["replay_max_deviation_m"] < 0.05  # the replayed bumper point meets its track


def test_front_bumper_track_gives_the_same_initial_speed_as_the_cg_track_2cm(truth):
    # both tracks noise-free with a stated sigma of 2 cm
    _check_bumper(truth, _sigma(_problem(truth), 0.02))


def test_front_bumper_track_gives_the_same_initial_speed_as_the_cg_track(truth):
    _check_bumper(truth, _problem(truth, intervals=40))  # 40 intervals: a third of the time


def test_cli_stage_line_counts_the_projected_approach_and_polishes_that_did_not_converge(tmp_path, capfd):
    code, out, _ = _run(["reconstruct", _failing_copy(tmp_path), "--out", tmp_path / "out", "--no-plot"], capfd)
    assert code == 3
    # two iterations allowed: the approach's, then the polish from 1e-5 fails before the one from 1e-3
    line = [ln for ln in out.splitlines() if ln.startswith("  smoothing ")][-1]
    assert "projected, 2 in polishes that did not converge)" in line, out


def test_a_new_layouts_libraries_are_built_on_side_threads_while_the_guess_is_made(monkeypatch):
    """Libraries not at hand in the process, the replay's (the exact model's simulation, as simulate
    asks for it) and the interval's, are built on side threads while the initial guess and the
    hypotheses are made, before the NLP is built; the replay gets that library; a second call starts
    nothing and reports no build time."""
    import threading

    from edsvs_opt.build import build
    from edsvs_opt.reconstruction import solve as solve_module
    from edsvs_opt.simulate import model_structure

    case = edsvs_opt.load_case(Path(__file__).resolve().parents[1] / "problems" / "reconstruction"
                               / "lane_change_video.toml")
    calls: list[tuple[str, object]] = []
    real = {n: getattr(solve_module, n) for n in ("build", "compiled_interval", "transcription", "hypothesis_starts")}

    def recorded(name):
        def call(*args, **kwargs):
            calls.append((name, threading.current_thread() is threading.main_thread()))
            return real[name](*args, **kwargs)
        if hasattr(real[name], "done"):
            call.done = real[name].done
        return call

    for name in real:
        monkeypatch.setattr(solve_module, name, recorded(name))
    solve_module._CACHE.clear()
    for name in ("build", "compiled_interval"):  # not at hand in the process (loaded from the disk cache)
        real[name].cache_clear()
    r = edsvs_opt.reconstruct(case)
    where = dict(calls)
    assert where == {"build": False, "compiled_interval": False, "hypothesis_starts": True, "transcription": True}
    assert [c for c, _ in calls].index("transcription") == 3  # after both side builds and the hypotheses
    assert r.success and r.replay.compiled and build(model_structure(case.problem), True, 0).library is not None
    calls.clear()
    again = edsvs_opt.reconstruct(case)  # every library at hand, the NLP cached: no side build
    assert [c for c, _ in calls] == ["hypothesis_starts", "transcription"] and again.build_time_s == 0.0


def test_a_polish_before_the_last_barrier_is_cut_at_its_limit(monkeypatch):
    """The polish from each barrier but the last runs at most POLISH_LIMIT iterations (never more than
    max_iterations); the last one has the stage's own limit."""
    from edsvs_opt.reconstruction import transcription as T

    case = edsvs_opt.load_case(FOLDER / "lane_change_video.toml")
    asked: list[tuple] = []
    real = T.Transcription.solver

    def solver(self, print_level=0, max_iterations=None, warm_start=False, projected=False, polish=None):
        if polish is not None:
            asked.append((polish, max_iterations))
        return real(self, print_level, max_iterations, warm_start, projected, polish)

    monkeypatch.setattr(T.Transcription, "solver", solver)
    for limit, first in ((600, T.POLISH_LIMIT), (50, 50)):
        asked.clear()
        case = replace(case, settings=replace(case.settings, max_iterations=limit))
        assert edsvs_opt.reconstruct(case).success
        assert asked and asked[0] == (T.POLISH_BARRIERS[0], first), asked
        assert all(m is None for b, m in asked if b == T.POLISH_BARRIERS[-1])

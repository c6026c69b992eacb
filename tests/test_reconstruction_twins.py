"""The committed twin problems solved end to end: the truth inside the 95 % interval, the exact replay
on the observed path. (The lane change is solved once per session in ``conftest.real_reconstruction``.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.integrator import step_function
from edsvs_opt.layout import STATES
from edsvs_opt.model import ModelStructure, rest_blend_speed
from edsvs_opt.simulate import problem_params

FOLDER = Path(__file__).resolve().parents[1] / "problems" / "reconstruction"


@pytest.mark.parametrize("case", ["braking_turn_edr", "yaw_to_rest"])
def test_twin_reconstruction_recovers_the_true_initial_speed(case):
    truth = json.loads((FOLDER / f"{case}_truth.json").read_text())
    rec = edsvs_opt.reconstruct(edsvs_opt.load_case(FOLDER / f"{case}.toml"))
    assert rec.success, rec.messages
    lo, hi = rec.initial_speed_ci95_mps
    assert lo < truth["initial_speed"]["mps"] < hi
    assert hi - lo < 2.0  # a useful interval: under 4.5 mph wide
    assert rec.replay_max_deviation_m() < 0.5


def test_smooth_twin_stays_at_rest_after_a_yaw_to_rest():
    # Past the stop, the smooth twin at the reconstruction's 10 ms step must neither drift nor ring:
    # the accelerations are blended out below the rest blend speed (model.rest_blend_speed).
    pr = edsvs_opt.load_problem(FOLDER / "yaw_to_rest_truth.toml")
    t_rest = edsvs_opt.simulate(pr).termination_time_s
    dt = 0.01
    structure = ModelStructure.fitted(pr.vehicle, pr.surface, smooth=True, load_iterations=2, corrector_iterations=1)
    p = problem_params(pr, structure, 0.01)
    assert p[structure.params().index("rest_blend_mps")] == pytest.approx(rest_blend_speed(pr.simulation.timestep_s))
    step = step_function(structure)
    x, n = pr.initial.vector(), int(round((t_rest + 1.0) / dt))
    X = [x]
    for k in range(n):
        u0, u1 = pr.driver.values_at([k * dt, (k + 1) * dt])
        x = np.asarray(step(x, u0, u1, p, dt)[0]).ravel()
        X.append(x)
    X = np.array(X)
    Xv = STATES.view(X.T)
    speed = np.hypot(Xv.u_mps, Xv.v_mps)
    after = np.arange(len(X)) * dt > t_rest + 0.2
    blend = rest_blend_speed(dt)
    assert np.all(speed[after] < blend)
    assert np.all(np.abs(Xv.r_radps[after]) * pr.vehicle.wheelbase_m / 2 < blend)
    assert np.all(np.diff(speed[after]) <= 1e-12)  # it slows down monotonically, no ringing
    creep = np.hypot(np.ptp(Xv.x_m[after]), np.ptp(Xv.y_m[after]))
    assert creep < 0.1  # metres in the last 0.8 s


def test_skid_marks_with_an_unknown_braking_onset():
    """skid_onset: a camera track before the braking, two skid marks and the rest pose; the brake
    (onset and level) unknown. The marks' start gives the start of the solve its lock-up (the
    skid-mark hypothesis) and, with their ends as evidence, pins when the wheels locked: the truth's
    initial speed and the speed where the marks begin lie in their 95 % intervals, the latter
    within 1 mph, and the brake is locked from where the marks begin to the rest."""
    from edsvs_opt.reconstruction.evidence import TireMark

    truth = json.loads((FOLDER / "skid_onset_truth.json").read_text())
    case = edsvs_opt.load_case(FOLDER / "skid_onset.toml")
    rec = edsvs_opt.reconstruct(case)
    assert rec.success, rec.messages
    lo, hi = rec.initial_speed_ci95_mps
    assert lo <= truth["initial_speed"]["mps"] <= hi
    t_mark = truth["evidence"]["marks"][0]["from_s"]  # where the truth's wheels began marking
    run = edsvs_opt.simulate(edsvs_opt.load_problem(FOLDER / "skid_onset_truth.toml"))
    speed_true = float(np.interp(t_mark, run.time_s, run.output("speed_mps")))
    for label, m in rec.summary()["marks"].items():
        assert abs(m["start_time_s"] - t_mark) < 0.1, label
        a, b = m["speed_at_start_ci95_mps"]
        assert a <= speed_true <= b, (label, a, speed_true, b)
        assert b - a < 2 * 0.44704  # the ends pin it: without them 95 % spans 6.5 mph here
    assert rec.replay_max_deviation_m() < 0.5
    assert {t.chosen_wheel for t in rec.case.evidence.terms if isinstance(t, TireMark)} == {"lf", "rr"}
    # no braking where the track shows none (before 0.6 s); locked from the marks' start to the rest
    brake, t = rec.profile("brake"), rec.node_times_s
    assert brake[t < 0.6].max() < 0.05
    locked = (t >= t_mark + 0.1) & (t <= truth["truth_simulation"]["termination_time_s"] - 0.3)
    assert brake[locked].min() > 0.99
    # the lock binds there (IPOPT's multipliers): the covariance holds those nodes, their sd is 0
    from edsvs_opt.reconstruction.solve import decision_bounds
    from edsvs_opt.reconstruction.uncertainty import held

    tx = rec.transcription
    lo, hi = decision_bounds(tx, rec.case)
    fixed = held(rec.w / rec.scale, lo / rec.scale, hi / rec.scale, rec.bound_multipliers)
    j = [p.name for p in tx.profiles].index("brake")
    nodes = tx.n_x + j + len(tx.profiles) * np.arange(tx.nc_nodes)
    assert np.all(fixed[nodes][locked])
    assert np.all(rec.covariance.control_sd[j][fixed[nodes]] < 1e-9)

"""Intervals that include what is not known: the reconstructed speed's linearised response to fixed
parameters (the implicit-function theorem on the KKT system, no re-solve).

Checked against what is derived independently: re-solving the reconstruction with the parameter moved
(central differences of whole solves), and the closed form of a locked skid to a surveyed rest position,
v0 = sqrt(2 mu f g d), so d v0 / d f = v0 / (2 f). The priors' standard deviations against draws.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.controls import DriverInputs, Table
from edsvs_opt.distributions import Distribution
from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction import Case
from edsvs_opt.reconstruction.evidence import Evidence, RestPosition, Track
from edsvs_opt.reconstruction.settings import ReconstructionSettings
from edsvs_opt.paths import parameter_path
from edsvs_opt.reconstruction.monte_carlo import monte_carlo_ranges
from edsvs_opt.reconstruction.parametric import _sd, parameter_ranges

ROOT = Path(__file__).resolve().parents[1]
BRAKING = ROOT / "problems" / "reconstruction" / "braking_turn_edr.toml"


@pytest.fixture(scope="module")
def braking():
    case = edsvs_opt.load_case(BRAKING)
    return case, edsvs_opt.reconstruct(case)


@pytest.mark.parametrize("key, rel", [("surface.friction_factor", 0.02), ("vehicle.mass", 0.02),
                                      ("vehicle.tires.*.cornering_stiffness.scale", 0.05)])
def test_linearised_derivative_matches_re_solving_with_the_parameter_moved(braking, key, rel):
    case, rec = braking
    ranges = parameter_ranges(rec, {key: "normal(1300 kg, 50 kg)" if key == "vehicle.mass" else "normal(1, 0.1)"})
    (effect,) = ranges.effects
    path = parameter_path(key)
    h = rel * path.get(case.problem)
    v = [edsvs_opt.reconstruct(replace(case, problem=path.shift(case.problem, s * h))) for s in (1.0, -1.0)]
    assert all(r.success for r in v)
    resolved = (v[0].initial_speed_mps - v[1].initial_speed_mps) / (2 * h)
    assert effect.derivative == pytest.approx(resolved, rel=0.02)


def test_the_variances_add_and_the_shares_sum_to_one(braking):
    _, rec = braking
    r = parameter_ranges(rec, {"surface.friction_factor": "uniform(0.75, 0.95)", "vehicle.cg_height": "normal(0.56 m, 3 cm)"})
    total = math.sqrt(r.measurement_sd_mps**2 + sum(e.sd_speed_mps**2 for e in r.effects))
    assert r.total_sd_mps == pytest.approx(total, rel=1e-12)
    assert r.measurement_share + sum(e.share for e in r.effects) == pytest.approx(1.0)
    assert r.measurement_sd_mps == pytest.approx(rec.covariance.initial_speed_sd_mps)
    lo, hi = r.ci95_mps
    assert lo < rec.initial_speed_ci95_mps[0] and hi > rec.initial_speed_ci95_mps[1]
    assert [row["source"] for row in r.rows()][-1] == "measurement noise"
    assert r.effects[0].share >= r.effects[1].share  # largest share first
    s = r.summary()
    assert s["initial_speed_ci95_mps"] == [lo, hi] and len(s["parameters"]) == 2


@pytest.fixture(scope="module")
def skid():
    """A locked-wheel stop from 20 m/s (no antilock), reconstructed from its surveyed rest position alone."""
    veh = edsvs_opt.load_problem(BRAKING).vehicle
    veh = veh.with_overrides(tires=type(veh.tires)(**{w: replace(veh.tires[w], antilock=0.0)
                                                      for w in ("lf", "rf", "lr", "rr")}))
    locked = DriverInputs(index="time", steer=Table.constant(0.0),
                          brake={w: Table.constant(1.0) for w in ("lf", "rf", "lr", "rr")})
    base = edsvs_opt.load_problem(BRAKING)
    truth = replace(base, vehicle=veh, initial=replace(base.initial, speed_mps=20.0, x_m=0.0, y_m=0.0,
                                                       heading_rad=0.0, yaw_rate_radps=0.0),
                    driver=locked,
                    simulation=replace(base.simulation, timestep_s=0.01, output_interval_s=0.01, end_time_s=5.0))
    res = edsvs_opt.simulate(truth)
    assert res.termination == "at_rest"
    T = math.ceil((res.time_s[-1] + 0.1) / 0.05) * 0.05
    rest = RestPosition(float(res.state("x_m")[-1]), float(res.state("y_m")[-1]), None, 0.05, 0.05)
    settings = ReconstructionSettings(unknowns=("initial_speed",), horizon_s=T, intervals=int(round(T / 0.05)),
                                      substeps=5)
    problem = replace(truth, initial=replace(truth.initial, speed_mps=18.0),
                      simulation=replace(truth.simulation, end_time_s=T))
    case = Case(problem, Evidence(terms=(rest,)), settings)
    rec = edsvs_opt.reconstruct(case)
    assert rec.success and rec.initial_speed_mps == pytest.approx(20.0, rel=0.01)
    return case, rec


def test_locked_skid_to_a_surveyed_rest_follows_the_closed_form(skid):
    case, rec = skid
    (effect,) = parameter_ranges(rec, {"surface.friction_factor": "uniform(0.9, 1.1)"}).effects
    f = case.surface.friction_factor
    assert effect.derivative == pytest.approx(rec.initial_speed_mps / (2 * f), rel=0.01)


def test_monte_carlo_re_solves_follow_the_closed_form_and_agree_with_the_linearised_spread(skid):
    case, rec = skid
    priors = {"surface.friction_factor": "uniform(0.9, 1.1)"}
    mc = monte_carlo_ranges(rec, priors, samples=24, seed=4)
    assert mc.converged == mc.samples == 24
    f = mc.draws["surface.friction_factor"]
    # every re-solve on the closed form v0 = sqrt(2 mu f g d): v0 scales as sqrt(f)
    np.testing.assert_allclose(mc.speeds_mps, rec.initial_speed_mps * np.sqrt(f / case.surface.friction_factor),
                               rtol=0.004)
    lin = parameter_ranges(rec, priors)
    # the spread of these draws through the linearised derivative: the re-solves' spread to 2 %
    d = lin.effects[0].derivative
    assert mc.parameter_sd_mps == pytest.approx(abs(d) * float(np.std(f, ddof=1)), rel=0.02)
    # and within 15 % of the prior's linearised spread, give or take the 24 draws' sampling (3 sd: 27 %)
    assert mc.parameter_sd_mps == pytest.approx(lin.effects[0].sd_speed_mps, rel=0.15 + 0.27)
    assert mc.total_sd_mps >= mc.measurement_sd_mps
    again = monte_carlo_ranges(rec, priors, samples=24, seed=4)
    np.testing.assert_array_equal(again.speeds_mps, mc.speeds_mps)  # reproducible from the seed
    lo, hi = mc.ci95_mps
    assert lo < rec.initial_speed_mps < hi
    with pytest.raises(InputError, match="samples = 1: expected a whole number >= 2"):
        monte_carlo_ranges(rec, priors, samples=1)


FRICTION = {"surface.friction_factor": "uniform(0.9, 1.1)"}


@pytest.fixture(scope="module")
def skid_serial(skid):
    """Eight re-solves of the skid in this process, on its own NLP: the reference of the executors."""
    _, rec = skid
    return monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, workers=1)


def _same(a, b):
    assert a.samples == b.samples and a.converged == b.converged
    np.testing.assert_array_equal(a.speeds_mps, b.speeds_mps)  # to the bit
    np.testing.assert_array_equal(a.iterations, b.iterations)
    assert a.draws.keys() == b.draws.keys()
    for k in a.draws:
        np.testing.assert_array_equal(a.draws[k], b.draws[k])
    assert (a.parameter_sd_mps, a.total_sd_mps, a.ci95_mps) == (b.parameter_sd_mps, b.total_sd_mps, b.ci95_mps)


def test_monte_carlo_on_a_process_pool_equals_the_serial_run(skid, skid_serial):
    """Every draw is made up front and re-solved from the same nominal point: the batches and the
    workers that run them change nothing."""
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    _, rec = skid
    assert skid_serial.converged == 8 and len(set(skid_serial.speeds_mps)) == 8
    with ProcessPoolExecutor(2) as ex:
        pool = monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, executor=ex, batch_size=3)
    _same(pool, skid_serial)
    with ThreadPoolExecutor(3) as ex:  # threads of one process share its NLP: one solve at a time
        _same(monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, executor=ex, batch_size=1), skid_serial)
    _same(monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, workers=2), skid_serial)  # the default pool
    other = monte_carlo_ranges(rec, FRICTION, samples=8, seed=6, workers=1)
    assert not np.allclose(other.speeds_mps, skid_serial.speeds_mps)


@pytest.mark.parametrize("processes", [False, True])
def test_monte_carlo_on_a_dask_cluster_equals_the_serial_run(skid, skid_serial, processes):
    """Dask's worker processes start fresh: they rebuild the NLP from the problem the task carries."""
    distributed = pytest.importorskip("dask.distributed")
    _, rec = skid
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        mc = monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, executor=client.get_executor(), batch_size=2)
    _same(mc, skid_serial)


def test_a_monte_carlo_task_carries_the_problem_without_its_path(braking, monkeypatch):
    """A worker gets the case, the nominal solution and its draws as data; nothing names a file."""
    from concurrent.futures import ThreadPoolExecutor

    from edsvs_opt.reconstruction import monte_carlo as parametric

    case, rec = braking
    seen = []
    real = parametric.resolve_draws

    def spy(task, indices, values):
        seen.append((task, list(indices), np.array(values)))
        return real(task, indices, values)

    monkeypatch.setattr(parametric, "resolve_draws", spy)
    with ThreadPoolExecutor(1) as ex:
        mc = monte_carlo_ranges(rec, FRICTION, samples=3, seed=1, executor=ex, batch_size=2)
    assert case.path is not None and [t.case.path for t, _, _ in seen] == [None, None]
    assert sorted(i for _, idx, _ in seen for i in idx) == [0, 1, 2]
    task = seen[0][0]
    assert task.paths == ("surface.friction_factor",) and task.compile is True
    # the nominal solution, re-solved once for the bound multipliers the hot start needs
    assert len(task.w_scaled) == len(task.bound_multipliers) == len(rec.w)
    np.testing.assert_allclose(task.w_scaled * task.scale, rec.w, rtol=1e-6, atol=1e-6 * np.abs(rec.w).max())
    assert mc.converged == 3


def test_without_the_hot_start_the_re_solves_reach_the_same_speeds(skid, skid_serial, monkeypatch):
    """When the nominal re-solve for the bound multipliers does not converge, each draw starts from the
    nominal point and constraint multipliers at the settings' barrier: more iterations, the same speeds."""
    from edsvs_opt.reconstruction import monte_carlo as parametric

    _, rec = skid
    monkeypatch.setattr(parametric, "hot_start", lambda rec: None)
    cold = monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, workers=1)
    assert cold.converged == 8
    np.testing.assert_allclose(cold.speeds_mps, skid_serial.speeds_mps, rtol=1e-6)
    assert cold.iterations.sum() > skid_serial.iterations.sum()


def test_a_task_of_another_problem_is_refused_by_the_worker(braking, skid):
    from edsvs_opt.reconstruction.monte_carlo import ReSolveTask, resolve_draws

    _, rec = braking
    skid_case, _ = skid
    task = ReSolveTask(skid_case, ("surface.friction_factor",), rec.w / rec.scale, rec.scale,
                       np.asarray(rec.multipliers), True)
    with pytest.raises(RuntimeError, match="the task does not belong to this case"):
        resolve_draws(task, [0], np.array([[1.0]]))


@pytest.mark.parametrize("kwargs, message", [
    ({"samples": 1}, "samples = 1: expected a whole number >= 2"),
    ({"samples": 2.5}, "samples = 2.5: expected a whole number >= 2"),
    ({"seed": -1}, "seed = -1: expected a whole number >= 0"),
    ({"workers": 0}, "workers = 0: expected a whole number >= 1"),
    ({"executor": "dask"}, "executor = 'dask': expected a concurrent.futures.Executor"),
    ({"batch_size": 0}, "batch_size = 0: expected a whole number >= 1"),
    ({"priors": {"surface.friction_factor": "normal(1, 0.8)"}, "samples": 50, "seed": 0},
     r"sample \d+ \(surface.friction_factor = -?[0-9.e-]+\): surface.friction_factor = .*expected a factor"),
])
def test_bad_monte_carlo_arguments_are_refused_before_any_re_solve(skid, kwargs, message, monkeypatch):
    from edsvs_opt.reconstruction import monte_carlo as parametric

    _, rec = skid
    monkeypatch.setattr(parametric, "_resolve", lambda *a: pytest.fail("re-solved"))
    kw = {"priors": FRICTION, "samples": 4} | kwargs
    with pytest.raises(InputError, match=message):
        monte_carlo_ranges(rec, **kw)


def test_monte_carlo_refuses_workers_with_an_executor_and_unknown_keywords(skid):
    from concurrent.futures import ThreadPoolExecutor

    _, rec = skid
    with ThreadPoolExecutor(1) as ex, pytest.raises(InputError, match="workers: given with an executor"):
        monte_carlo_ranges(rec, FRICTION, 4, executor=ex, workers=2)
    with pytest.raises(TypeError, match="unexpected keyword argument 'sample'"):
        monte_carlo_ranges(rec, FRICTION, sample=4)


@pytest.fixture(scope="module")
def lane_change():
    case = edsvs_opt.load_case(ROOT / "problems" / "reconstruction" / "lane_change_video.toml")
    return case, edsvs_opt.reconstruct(case)


def _centred_priors(case):
    """Friction, mass and CG height about the case's own values (the linearisation's point)."""
    m, h = (parameter_path(p).get(case.problem) for p in ("vehicle.mass", "vehicle.cg_height"))
    return {"surface.friction_factor": "uniform(0.9, 1.1)", "vehicle.mass": f"normal({m} kg, 50 kg)",
            "vehicle.cg_height": f"normal({h} m, 3 cm)"}


@pytest.mark.parametrize("twin, priors", [("braking", lambda case: FRICTION), ("lane_change", _centred_priors)],
                         ids=["braking_turn_edr", "lane_change_video"])
def test_linearised_and_monte_carlo_intervals_agree_on_the_twins(request, twin, priors):
    """Issue 9's check: the two 95 % half-widths within 15 %. On these twins the evidence pins the speed
    (EDR speeds, a video track), so the measurement's variance dominates both intervals (about 99 % and
    98 %) and the half-widths alone could hardly disagree; the parameters' own spread is therefore also
    checked: the re-solved speeds' sd against the linearised response ``sum dv0/dp (p - p0)`` evaluated
    on the same draws (so the draws' sampling error cancels and what is left is the response's
    nonlinearity, or a wrong derivative), within the same 15 %."""
    case, rec = request.getfixturevalue(twin)
    P = priors(case)
    lin = parameter_ranges(rec, P)
    n = 32
    mc = monte_carlo_ranges(rec, P, samples=n, seed=11)
    assert mc.converged == n
    lin_half, mc_half = ((hi - lo) / 2 for lo, hi in (lin.ci95_mps, mc.ci95_mps))
    assert mc_half == pytest.approx(lin_half, rel=0.15)
    linear = sum(e.derivative * (mc.draws[e.path] - e.value) for e in lin.effects)
    assert mc.parameter_sd_mps == pytest.approx(float(np.std(linear, ddof=1)), rel=0.15)


@pytest.mark.parametrize("spec", ["uniform(0.6, 0.9)", "normal(1, 0.2)", "triangular(0.5, 0.6, 0.9)",
                                  "truncnormal(0.8, 0.1, 0.7, 0.85)"])
def test_prior_sd_matches_its_draws(spec):
    from edsvs_opt.distributions import parse_spec

    path = parameter_path("surface.friction_factor")
    dist = parse_spec(spec, path).resolved(path)
    draws = dist.draw(np.random.default_rng(3), 200_000)
    assert _sd(dist) == pytest.approx(float(np.std(draws)), rel=0.01)


def test_bad_priors_are_clear_errors(braking):
    _, rec = braking
    with pytest.raises(InputError, match="expected a mapping of parameter paths"):
        parameter_ranges(rec, {})
    with pytest.raises(InputError, match="unknown"):
        parameter_ranges(rec, {"vehicle.masss": "normal(1300 kg, 50 kg)"})
    with pytest.raises(InputError, match="expected a distribution"):
        parameter_ranges(rec, {"vehicle.mass": ["1200 kg", "1300 kg"]})
    with pytest.raises(InputError, match="is an unknown of this reconstruction"):
        parameter_ranges(rec, {"initial.speed": Distribution("normal", ("45 mph", "1 mph"))})
    failed = replace(rec, success=False)
    with pytest.raises(InputError, match="did not converge"):
        parameter_ranges(failed, {"vehicle.mass": "normal(1300 kg, 50 kg)"})


def test_cli_reports_the_interval_with_the_problem_files_priors(tmp_path, capfd):
    import json
    import shutil

    from edsvs_opt.cli import main

    for f in BRAKING.parent.glob("braking_turn_edr_*.csv"):
        shutil.copy(f, tmp_path / f.name)
    problem = tmp_path / "with_priors.toml"
    problem.write_text(BRAKING.read_text() + '\n[uncertainty]\n"surface.friction_factor" = "uniform(0.75, 0.95)"\n'
                       'vehicle.mass = "normal(1300 kg, 50 kg)"\n')
    code = main(["reconstruct", str(problem), "--out", str(tmp_path / "out"), "--no-plot", "--monte-carlo", "6",
                 "--seed", "2"])
    out, err = capfd.readouterr()
    assert code == 0, out + err
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("with parameters"))
    assert "surface.friction_factor" in line and "vehicle.mass" in line and "measurement" in line
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    pr = s["parameter_ranges"]
    assert {p["path"] for p in pr["parameters"]} == {"surface.friction_factor", "vehicle.mass"}
    lo, hi = pr["initial_speed_ci95_mps"]
    assert lo <= s["initial_speed_ci95_mps"][0] and hi >= s["initial_speed_ci95_mps"][1]
    mc = s["monte_carlo"]
    assert mc["samples"] == 6 and mc["converged"] == 6 and mc["total_sd_mps"] >= pr["measurement_sd_mps"]
    assert "Monte Carlo      95 %:" in out and "6 of 6 re-solves converged" in out


@pytest.mark.parametrize("argv, message", [
    (["--monte-carlo", "5"], "has no [uncertainty] priors to draw from"),
    (["--monte-carlo", "1"], "--monte-carlo 1: expected a whole number of re-solves >= 2"),
    (["--workers", "0"], "--workers 0: expected a whole number >= 1"),
    (["--seed", "-2"], "--seed -2: expected a whole number >= 0"),
    (["--seed", "3"], "--seed: only used with --monte-carlo N"),
])
def test_cli_monte_carlo_errors_before_the_run(tmp_path, capfd, argv, message):
    from edsvs_opt.cli import main

    code = main(["reconstruct", str(BRAKING), "--out", str(tmp_path / "out"), *argv])
    out, err = capfd.readouterr()
    assert code == 2 and message in err and err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_a_worker_without_a_compile_cache_builds_its_own_nlp(skid, skid_serial, tmp_path, monkeypatch):
    """Workers of another machine have no cache: here they start with an empty one and compile the
    skid's NLP themselves from the problem the task carries."""
    distributed = pytest.importorskip("dask.distributed")
    _, rec = skid
    empty = tmp_path / "worker_cache"
    monkeypatch.setenv("EDSVS_OPT_CACHE", str(empty))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        mc = monte_carlo_ranges(rec, FRICTION, samples=8, seed=5, executor=client.get_executor())
    _same(mc, skid_serial)
    assert list(empty.glob("edsvs_*.so")), "the worker compiled its own libraries"


# ------------------------------------------------------------------ priors on what the evidence assumes
EDR_ONLY = ROOT / "problems" / "reconstruction" / "edr_record.toml"
VIDEO = ROOT / "problems" / "reconstruction" / "lane_change_video.toml"


@pytest.fixture(scope="module")
def edr_only():
    case = edsvs_opt.load_case(EDR_ONLY)
    return case, edsvs_opt.reconstruct(case)


def test_an_edr_speed_scale_moves_the_speed_as_re_solving_with_the_speeds_rescaled(edr_only):
    """The recorder reads s times the true speed: linearised d v0 / d s against whole re-solves with the
    speeds divided by 1 +- 0.005, and the Monte Carlo's hot re-solves on the same line."""
    from edsvs_opt.reconstruction.evidence_priors import apply_prior, prior_path

    case, rec = edr_only
    v0 = rec.initial_speed_mps
    (effect,) = parameter_ranges(rec, {"evidence.edr.speed_scale": "normal(1, 0.02)"}).effects
    path = prior_path("evidence.edr.speed_scale")
    v = [edsvs_opt.reconstruct(apply_prior(path, case, 1.0 + s * 0.005)).initial_speed_mps for s in (1.0, -1.0)]
    assert effect.derivative == pytest.approx((v[0] - v[1]) / 0.01, rel=1e-3)
    # speeds alone would give -v0; the unscaled yaw-rate, acceleration and steering channels hold it a little
    assert -1.0 < effect.derivative / v0 < -0.9
    mc = monte_carlo_ranges(rec, {"evidence.edr.speed_scale": "normal(1, 0.02)"}, 6, seed=1, workers=1)
    s = mc.draws["evidence.edr.speed_scale"]
    assert mc.converged == 6
    # on the power law of that elasticity, v0 s^k (k = d v0 / d s / v0): the re-solves' curvature too
    np.testing.assert_allclose(mc.speeds_mps, v0 * s ** (effect.derivative / v0), rtol=2e-4)


def test_a_tracked_point_offset_moves_the_speed_as_re_solving_with_the_point_moved():
    """The tracked point 2 cm ahead or behind the file's point: the linearised effect (observations
    moved along the solution's heading) against whole reconstructions with the track's point moved."""
    case = edsvs_opt.load_case(VIDEO)
    rec = edsvs_opt.reconstruct(case)
    (effect,) = parameter_ranges(rec, {"evidence.track.point_forward": "normal(0 m, 0.1 m)"}).effects
    track = case.evidence.first(Track)
    v = []
    for s in (1.0, -1.0):
        moved = replace(track, point_m=(track.point_m[0] + s * 0.02, track.point_m[1]))
        terms = tuple(moved if t is track else t for t in case.evidence.terms)
        v.append(edsvs_opt.reconstruct(replace(case, evidence=replace(case.evidence, terms=terms))).initial_speed_mps)
    assert effect.derivative == pytest.approx((v[0] - v[1]) / 0.04, rel=0.02)
    assert effect.unit == "m" and effect.sd == pytest.approx(0.1)


def test_evidence_priors_in_a_case_file(tmp_path):
    text = EDR_ONLY.read_text() + '\n[uncertainty]\n"evidence.edr.speed_scale" = "normal(1, 0.01)"\n'
    (tmp_path / "p.toml").write_text(text)
    for f in EDR_ONLY.parent.glob("edr_record_*.csv"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    case = edsvs_opt.load_case(tmp_path / "p.toml")
    (path, dist), = case.settings.priors
    assert path == "evidence.edr.speed_scale" and dist.args == pytest.approx((1.0, 0.01))


def test_bad_evidence_priors_are_clear_errors(edr_only, braking):
    _, rec = edr_only
    with pytest.raises(InputError, match="unknown evidence path 'evidence.edr.speed_scal'; did you mean "
                                         "'evidence.edr.speed_scale'"):
        parameter_ranges(rec, {"evidence.edr.speed_scal": "normal(1, 0.01)"})
    with pytest.raises(InputError, match="evidence.track.point_forward: the evidence has no track"):
        parameter_ranges(rec, {"evidence.track.point_forward": "normal(0 m, 0.1 m)"})
    with pytest.raises(InputError, match="expected a scale factor > 0"):
        monte_carlo_ranges(rec, {"evidence.edr.speed_scale": "normal(0.1, 1)"}, 50, seed=1, workers=1)
    with pytest.raises(InputError, match=r"or an evidence path: evidence.edr.speed_scale"):
        parameter_ranges(braking[1], {"nothing.at_all": "normal(1, 0.01)"})

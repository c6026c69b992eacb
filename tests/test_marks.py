"""Tire marks as evidence (reconstruction/evidence/marks.py): the table, the wheel choice, the smooth
interpolation at a free time, and the skid-to-rest twin reconstructed from marks and rest alone."""

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.context import FREE_TIME_WIDTH, NodeContext, RunContext
from edsvs_opt.reconstruction.evidence import TireMark
from edsvs_opt.reconstruction.settings import ReconstructionSettings

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "problems" / "reconstruction"
MPH = 0.44704


def _straight_run(speed=20.0, T=2.0, heading=0.1):
    t = np.linspace(0.0, T, 401)
    s = speed * t
    states = {"x_m": s * math.cos(heading), "y_m": s * math.sin(heading), "psi_rad": np.full_like(t, heading),
              "u_mps": np.full_like(t, speed), "v_mps": np.zeros_like(t), "r_radps": np.zeros_like(t),
              "s_m": s}
    return RunContext(t, states, {}, T)


def _mark_of(run, offset, times, **kw):
    x, y, psi = run.pose(times)
    c, s = np.cos(psi), np.sin(psi)
    return TireMark(x + offset[0] * c - offset[1] * s, y + offset[0] * s + offset[1] * c, **kw)


def test_unknown_wheel_is_the_one_whose_path_runs_through_the_mark():
    veh = edsvs_opt.load_vehicle(ROOT / "edsvs_opt" / "vehicles" / "ford_escort.toml") \
        if (ROOT / "edsvs_opt" / "vehicles" / "ford_escort.toml").exists() else None
    if veh is None:
        from edsvs_opt.loader import LIBRARY
        veh = edsvs_opt.load_vehicle(LIBRARY / "ford_escort.toml")
    run = _straight_run()
    nodes = np.linspace(0.0, 2.0, 41)
    for wheel, allowed in (("rr", "unknown"), ("lf", "any front"), ("lr", "any rear")):
        mark = _mark_of(run, veh.wheel_position_m(wheel), np.linspace(0.2, 1.5, 12), wheel=allowed, ends=False)
        chosen = mark.resolved(veh, run, nodes)
        assert chosen.chosen_wheel == wheel
        assert chosen.wheel_offset_m == pytest.approx(veh.wheel_position_m(wheel))
        # the path times start where the wheel passed each point, and the prediction lands on the points
        starts = chosen.starts(run)
        t = np.array([starts[f"mark1_t{j}"] for j in range(chosen.n)])
        np.testing.assert_allclose(t, np.linspace(0.2, 1.5, 12), atol=2 * 2.0 / 800)
        pred = chosen.predict(RunContext(run.t, run.states, starts, run.horizon_s))
        assert np.max(np.hypot(pred["mark1_x"] - chosen.x_m, pred["mark1_y"] - chosen.y_m)) < 0.06
        assert np.max(chosen.deviation(run)) < 1e-9 + 20.0 * 2.0 / 400


def test_smooth_interpolation_at_a_free_time_matches_linear_interpolation():
    """The rounded hinges differ from linear interpolation only within FREE_TIME_WIDTH of a node, by at
    most the slope change times width / 4 (x^2/sqrt(x^2+e^2) against |x|, at x = 0: e/2 each side)."""
    nodes = np.linspace(0.0, 1.0, 11)
    rng = np.random.default_rng(3)
    vals = rng.normal(size=11)
    X = ca.DM.zeros(7, 11)
    X[0, :] = vals
    t = ca.MX.sym("t", 5)
    ctx = NodeContext(ca.MX(X), nodes, {})
    f = ca.Function("f", [t], [ctx.value_at("x_m", t, smooth=True), ctx.value_at("x_m", t)])
    probe = np.array([0.05, 0.31, 0.5, 0.77, 0.999])
    smooth, exact = (np.asarray(v).ravel() for v in f(probe))
    np.testing.assert_allclose(exact, np.interp(probe, nodes, vals), atol=1e-12)
    slope_change = np.max(np.abs(np.diff(np.diff(vals) / 0.1)))
    assert np.max(np.abs(smooth - exact)) <= slope_change * FREE_TIME_WIDTH * 0.1 / 4 + 1e-12
    # and its derivative in t is continuous across a node
    g = ca.Function("g", [t], [ca.jacobian(ctx.value_at("x_m", t, smooth=True), t)])
    eps = 1e-7
    d = np.diag(np.asarray(g(np.array([0.3 - eps, 0.3 + eps, 0.5, 0.5, 0.5]))))
    assert abs(d[0] - d[1]) < 1e-3 * max(1.0, abs(d[0]))


@pytest.mark.parametrize("field,value,expected", [
    ("wheel", '"left front"', "expected one of 'lf', 'rf', 'lr', 'rr', 'any front', 'any rear', 'unknown'"),
    ("kind", '"scuff"', "expected one of skid, yaw"),
    ("colour", '"black"', "unknown key"),
])
def test_mark_table_errors_name_the_key(tmp_path, field, value, expected):
    text = (FOLDER / "skid_to_rest.toml").read_text()
    for f in FOLDER.glob("skid_to_rest_mark_*.csv"):
        (tmp_path / f.name).write_text(f.read_text())
    old = 'kind = "skid"' if field != "wheel" else 'wheel = "lf"'
    new = f"{field} = {value}" if field != "colour" else f'kind = "skid"\ncolour = {value}'
    (tmp_path / "case.toml").write_text(text.replace(old, new, 1))
    with pytest.raises(InputError) as e:
        edsvs_opt.load_case(tmp_path / "case.toml")
    assert expected in str(e.value)
    assert "evidence.marks[0]" in str(e.value)


def test_mark_survey_errors(tmp_path):
    text = (FOLDER / "skid_to_rest.toml").read_text()
    (tmp_path / "skid_to_rest_mark_rr.csv").write_text((FOLDER / "skid_to_rest_mark_rr.csv").read_text())
    (tmp_path / "skid_to_rest_mark_lf.csv").write_text("x_m,y_m\n1.0,0.0\n")
    (tmp_path / "case.toml").write_text(text)
    with pytest.raises(InputError, match=r"1 survey point\(s\); expected at least 2"):
        edsvs_opt.load_case(tmp_path / "case.toml")
    (tmp_path / "skid_to_rest_mark_lf.csv").write_text("x_m,y_m\n1.0,0.0\n2.0,\n3.0,0.1\n")
    with pytest.raises(InputError, match=r"row 3, column 'y_m': empty cell .*every survey point needs x and y"):
        edsvs_opt.load_case(tmp_path / "case.toml")
    (tmp_path / "case.toml").write_text(text.replace('name = "mark_2"', 'name = "mark_1"'))
    (tmp_path / "skid_to_rest_mark_lf.csv").write_text((FOLDER / "skid_to_rest_mark_lf.csv").read_text())
    with pytest.raises(InputError, match="two marks are named 'mark_1'"):
        edsvs_opt.load_case(tmp_path / "case.toml")


def test_mark_dataclass_errors():
    with pytest.raises(InputError, match="3 x values for 2 y values"):
        TireMark(np.zeros(3), np.zeros(2))
    with pytest.raises(InputError, match="survey point 1 is not finite"):
        TireMark(np.array([0.0, np.nan]), np.zeros(2))
    with pytest.raises(InputError, match="expected a positive standard deviation"):
        TireMark(np.array([0.0, 1.0]), np.zeros(2), sigma_m=0.0)


def test_marks_make_the_pose_unknown_by_default():
    settings = ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0)
    ev = edsvs_opt.load_case(FOLDER / "skid_to_rest.toml").evidence
    assert set(settings.with_pose_defaults(ev).unknowns) >= {"initial_x", "initial_y", "initial_heading"}


def _twin_reconstructed(name):
    """The twin ``name`` of problems/reconstruction reconstructed, and its truth file: converged, the
    truth's initial speed inside the 95 % interval, which marks and rest pin (not a vacuous one)."""
    truth = json.loads((FOLDER / f"{name}_truth.json").read_text())
    rec = edsvs_opt.reconstruct(edsvs_opt.load_case(FOLDER / f"{name}.toml"))
    assert rec.success, rec.messages
    lo, hi = rec.initial_speed_ci95_mps
    v = truth["initial_speed"]["mps"]
    assert lo <= v <= hi, (lo, v, hi)
    assert hi - lo < 0.05 * v
    return truth, rec


@pytest.fixture(scope="module")
def skid_twin():
    return _twin_reconstructed("skid_to_rest")


def test_skid_twin_reconstructed_from_marks_and_rest_covers_the_truth(skid_twin):
    """No video, no EDR: two surveyed skid marks (one of unknown wheel) and the rest pose. The truth's
    initial speed lies in the 95 % interval; the unknown mark is given to the right rear wheel."""
    truth, rec = skid_twin
    v, (lo, hi) = truth["initial_speed"]["mps"], rec.initial_speed_ci95_mps
    marks = {t.label: t.chosen_wheel for t in rec.case.evidence.terms if isinstance(t, TireMark)}
    assert marks == {"mark_1": "lf", "mark_2": "rr"}
    assert rec.summary()["marks"]["mark_2"]["wheel"] == "rr"
    assert rec.replay_max_deviation_m() < 0.25
    # the marks' ends are evidence by default: the exact replay marks where the survey does (within a
    # sub-step's travel)
    assert rec.transcription.mark_wheels == ("lf", "rr")
    step = rec.initial_speed_mps * rec.case.settings.interval_s / rec.case.settings.substeps
    for label in ("mark_1", "mark_2"):
        m = rec.summary()["marks"][label]
        assert max(m["unmarked_within_m"], m["marked_before_start_m"], m["marked_after_end_m"]) < step
    # the speed where each mark begins (the truth's at t = 0), with its own interval: tighter than the
    # initial speed's, since the marks and the rest pin the slide from the marks' start, while where the
    # motion starts is pinned by the marks' ends alone (sigma_ends)
    for label in ("mark_1", "mark_2"):
        m = rec.summary()["marks"][label]
        a, b = m["speed_at_start_ci95_mps"]
        assert a < m["speed_at_start_mps"] < b and a <= v <= b
        assert m["speed_at_start_mps"] == pytest.approx(rec.initial_speed_mps, abs=0.05)
        assert b - a < 0.5 * (hi - lo)


def test_the_lifted_mark_ends_keep_the_hessian_sparse_and_exact(skid_twin):
    """The marks' ends integrate a flag over the whole mark: lifted (a variable per residual, held to
    its prediction by an equality) their Jacobian rows stay rows of the constraints. The objective's
    residuals then read a few decisions each, and the NLP's exact Hessian of the Lagrangian times a
    direction equals the central difference of its gradient ``J^T r + G^T lam`` (AD's first
    derivatives), at the solution with random multipliers."""
    _, rec = skid_twin
    tx = rec.transcription
    assert tx.n_lift == 6 and tx.n_eq == tx.n_gap + tx.n_init + 6
    ws, p = rec.w / rec.scale, rec.params
    J, G, g = (np.asarray(ca.DM(v)) for v in tx.f_jac(ws, p))
    assert np.count_nonzero(J, axis=1).max() < 0.1 * tx.n_w  # no row reads the whole horizon
    # the lifted variables equal their predictions at the solution
    pred = np.asarray(tx.f_res(ws, p)[0]).ravel()[tx.lift_rows]
    assert np.allclose(ws[tx.lift_index], pred, atol=1e-6)
    rng = np.random.default_rng(3)
    lifted = np.zeros(g.size)  # multipliers on the lifted equalities alone: their curvature by itself
    lifted[tx.n_gap + tx.n_init:tx.n_eq] = rng.normal(size=tx.n_lift)
    for lam_f, lam in ((1.0, rng.normal(size=g.size)), (0.0, lifted)):
        def grad(x):
            J, G, _ = tx.f_jac(x, p)
            return np.asarray(lam_f * ca.mtimes(J.T, tx.f_res(x, p)[2]) + ca.mtimes(G.T, ca.DM(lam))).ravel()

        H = ca.DM(tx.opts["hess_lag"](ws, p, lam_f, lam))
        H = np.asarray(H + ca.triu(H, False).T)
        for _ in range(3):
            d = rng.normal(size=ws.size)
            h = 1e-6
            fd = (grad(ws + h * d) - grad(ws - h * d)) / (2 * h)
            assert np.linalg.norm(fd) > 0
            assert np.linalg.norm(H @ d - fd) <= 1e-4 * np.linalg.norm(fd)


def _flagged_run(speed=20.0, T=2.0, on_from=0.5, on_until=1.5):
    run = _straight_run(speed, T, heading=0.0)
    flag = ((run.t >= on_from) & (run.t < on_until)).astype(float)
    return RunContext(run.t, run.states, {}, T, flags={w: flag for w in ("lf", "rf", "lr", "rr")})


def test_mark_length_on_a_run_is_speed_times_flagged_time():
    """At constant speed v and no yaw, the ground a wheel covers with its flag on between lo and hi is
    v times the overlap of [lo, hi] with the flag's span (closed form), and the rest of the time off."""
    v, run = 20.0, _flagged_run(20.0, on_from=0.5, on_until=1.5)
    for lo, hi in ((0.2, 0.7), (0.6, 1.2), (1.3, 1.9), (0.0, 2.0)):
        on = max(0.0, min(hi, 1.5) - max(lo, 0.5))
        got = run.mark_length("lf", (1.3, -0.7), lo, hi, (0.0, 2.0))
        assert got == pytest.approx(v * on, abs=v * 2 * 2.0 / 400)
        off = run.mark_length("lf", (1.3, -0.7), lo, hi, (0.0, 2.0), marked=False)
        assert got + off == pytest.approx(v * (hi - lo), rel=1e-6)


def test_mark_length_in_the_nlp_equals_the_run_s():
    """The CasADi form (flags on the sub-step grid, states linear between nodes, a free limit through
    rounded hinges) against the numpy form on the same motion: a yawing run, flags from 0.52 s."""
    T, N, M = 2.0, 20, 5
    dt = T / (N * M)
    nodes = np.linspace(0.0, T, N + 1)
    t = np.linspace(0.0, T, 2001)
    u, r = 20.0 - 3.0 * t, 0.3 * np.sin(t)
    states = {"x_m": np.zeros_like(t), "y_m": np.zeros_like(t), "psi_rad": np.zeros_like(t), "u_mps": u,
              "v_mps": 0.5 * r, "r_radps": r, "s_m": np.zeros_like(t)}
    from edsvs_opt.reconstruction.context import IX
    X = np.zeros((len(IX), N + 1))
    for f, i in IX.items():
        X[i] = np.interp(nodes, t, states[f])
    sub_t = np.arange(N * M) * dt
    flag_sub = (sub_t >= 0.52).astype(float)
    run = RunContext(nodes, {f: X[i] for f, i in IX.items()}, {}, T,
                     flags={"rr": np.interp(nodes, sub_t, flag_sub)})
    # the run's flags and states at the sub-steps, to compare like with like
    run = RunContext(sub_t, {f: np.interp(sub_t, nodes, X[i]) for f, i in IX.items()}, {}, T, flags={"rr": flag_sub})
    zf = ca.MX.sym("zf", 1, N * M)
    ctx = NodeContext(ca.MX(ca.DM(X)), nodes, {}, flags={"rr": (zf, list(range(N * M)))}, substep_s=dt)
    lo, hi = ca.MX.sym("lo"), ca.MX.sym("hi")
    f = ca.Function("f", [zf, lo, hi], [ctx.mark_length("rr", (-1.4, 0.75), lo, hi, (0.2, 1.8))])
    for a, b in ((0.3, 0.9), (0.61, 1.33), (0.2, 1.7)):
        got = float(f(ca.DM(flag_sub).T, a, b))
        ref = run.mark_length("rr", (-1.4, 0.75), a, b, (0.2, 1.8))
        assert got == pytest.approx(ref, abs=0.02 * 20.0 * dt)


def test_mark_ends_keys_and_their_errors(tmp_path):
    text = (FOLDER / "skid_to_rest.toml").read_text()
    for f in FOLDER.glob("skid_to_rest_mark_*.csv"):
        (tmp_path / f.name).write_text(f.read_text())
    (tmp_path / "case.toml").write_text(text.replace('wheel = "lf"', 'wheel = "lf"\nends = true\nsigma_ends = "1 ft"', 1))
    mark = edsvs_opt.load_case(tmp_path / "case.toml").evidence.terms[1]
    assert mark.ends and mark.sigma_ends_m == pytest.approx(0.3048)
    assert [o.name for o in mark.observations(None)][-1] == "mark_1_ends"
    for new, expected in (('ends = "yes"', "evidence.marks[0].ends = 'yes': expected true or false"),
                          ('sigma_ends = "0 m"', "evidence.marks[0].sigma_ends")):
        (tmp_path / "case.toml").write_text(text.replace('wheel = "lf"', f'wheel = "lf"\n{new}', 1))
        with pytest.raises(InputError) as e:
            edsvs_opt.load_case(tmp_path / "case.toml")
        assert expected in str(e.value)


def test_skid_twin_without_its_mark_ends_reads_no_flags(tmp_path):
    """``ends = false`` (a mark surveyed in part): no flag in the NLP, the same speed as with them."""
    text = (FOLDER / "skid_to_rest.toml").read_text()
    for f in FOLDER.glob("skid_to_rest_mark_*.csv"):
        (tmp_path / f.name).write_text(f.read_text())
    (tmp_path / "case.toml").write_text(text.replace('kind = "skid"', 'kind = "skid"\nends = false'))
    truth = json.loads((FOLDER / "skid_to_rest_truth.json").read_text())
    rec = edsvs_opt.reconstruct(edsvs_opt.load_case(tmp_path / "case.toml"))
    assert rec.success, rec.messages
    lo, hi = rec.initial_speed_ci95_mps
    assert lo <= truth["initial_speed"]["mps"] <= hi
    assert rec.transcription.mark_wheels == ()
    assert "mark_1_ends" not in rec.summary()["residual_rms"]


def _escort():
    from edsvs_opt.loader import LIBRARY
    return edsvs_opt.load_vehicle(LIBRARY / "ford_escort.toml")


def test_marks_left_side_by_side_are_given_two_wheels_and_a_broken_mark_one():
    """Two front marks of unknown wheel, the guess 1 m to the right of the truth: on its own each mark is
    nearest the guess's left front wheel; as a set, left at the same time, they get lf and rf. Two
    pieces of one wheel's mark, left one after the other, may share it."""
    veh = _escort()
    run, nodes = _straight_run(heading=0.0), np.linspace(0.0, 2.0, 41)
    times = np.linspace(0.2, 1.5, 12)
    lf, rf = (_mark_of(run, veh.wheel_position_m(w), times, wheel="any front", ends=False, label=w)
              for w in ("lf", "rf"))
    shifted = RunContext(run.t, {**run.states, "y_m": run.states["y_m"] + 1.0}, {}, run.horizon_s)
    assert {m.resolved(veh, shifted, nodes).chosen_wheel for m in (lf, rf)} == {"lf"}
    both = TireMark.resolved_together([lf, rf], veh, shifted, nodes)
    assert [m.chosen_wheel for m in both] == ["lf", "rf"]
    a, b = (_mark_of(run, veh.wheel_position_m("lf"), t, wheel="unknown", ends=False, label=k)
            for t, k in ((np.linspace(0.1, 0.7, 6), "a"), (np.linspace(1.0, 1.8, 6), "b")))
    assert [m.chosen_wheel for m in TireMark.resolved_together([a, b], veh, run, nodes)] == ["lf", "lf"]


def test_distance_to_the_path_is_to_its_polyline_not_its_nearest_vertex():
    """A point 0.3 m beside a straight path, between two of its samples: 0.3 m, and its path time the
    time the wheel passed abreast of it."""
    run = _straight_run(speed=20.0, T=2.0, heading=0.0)
    mark = TireMark(np.array([10.0 + 0.0123, 20.0]), np.array([0.3, 0.3]), ends=False)
    t, d = mark._nearest((0.0, 0.0), run)
    np.testing.assert_allclose(d, 0.3, atol=1e-9)
    np.testing.assert_allclose(t, [(10.0123) / 20.0, 1.0], atol=1e-9)


def test_before_the_start_a_free_time_continues_the_first_interval_on_both_forms():
    """Down to before_s before the start, the NLP's smooth interpolation and the run's go on along the
    first interval's line; the derivative in t is continuous across the start."""
    nodes = np.linspace(0.0, 1.0, 11)
    vals = np.array([2.0, 3.0, 3.5, 3.6, 3.0, 2.0, 1.5, 1.0, 0.8, 0.5, 0.4])
    X = ca.DM.zeros(7, 11)
    X[0, :] = vals
    t = ca.MX.sym("t", 3)
    ctx = NodeContext(ca.MX(X), nodes, {})
    y = ctx.value_at("x_m", t, smooth=True, windows=[(0, 4)] * 3, before_s=0.5)
    probe = np.array([-0.4, -0.1, -0.02])
    exact = ctx.value_at("x_m", t, windows=[(0, 4)] * 3, before_s=0.5)
    got, rounded = (np.asarray(ca.Function("f", [t], [v])(probe)).ravel() for v in (exact, y))
    np.testing.assert_allclose(got, 2.0 + probe * 10.0, atol=1e-12)
    np.testing.assert_allclose(rounded, got, atol=3e-3)  # the rounded hinges' tails (none at the start)
    d = np.diag(np.asarray(ca.Function("g", [t], [ca.jacobian(y, t)])(np.array([-1e-7, 1e-7, 0.02]))))
    assert d[0] == pytest.approx(d[1], rel=1e-4) and d[0] == pytest.approx(10.0, rel=0.01)
    run = RunContext(nodes, {"x_m": vals}, {}, 1.0)
    np.testing.assert_allclose(run.value_at("x_m", probe, before_s=0.5), 2.0 + probe * 10.0, atol=1e-12)


def test_a_first_point_behind_the_start_costs_its_unmarked_ground_as_one_ahead_its_marked_ground():
    """Marking from t = 0 at 20 m/s: the fitted first path time 0.2 s after the start leaves 4 m marked
    before the survey's start; 0.2 s before it, 4 m of unmarked ground: the first ends residual is +4
    and -4 m, smooth through zero."""
    veh = _escort()
    run = _flagged_run(20.0, on_from=0.0, on_until=2.1)
    mark = _mark_of(run, veh.wheel_position_m("lf"), np.linspace(0.1, 1.5, 8), wheel="lf").resolved(
        veh, run, np.linspace(0.0, 2.0, 41))
    assert mark.decisions(ReconstructionSettings(("initial_speed",), horizon_s=2.0, intervals=40))[0].lower == -0.5
    names = [f"mark1_t{j}" for j in range(mark.n)]
    for t0, want in ((0.2, 4.0), (-0.2, -4.0), (0.0, 0.0)):
        ctx = RunContext(run.t, run.states, {**dict.fromkeys(names, 1.0), names[0]: t0, names[-1]: 1.5},
                         run.horizon_s, flags=run.flags)
        assert mark._ends(ctx)[0] == pytest.approx(want, abs=20.0 * 2.0 / 400)
        assert mark._ends(ctx)[1] == pytest.approx(0.0, abs=20.0 * 2.0 / 400)
    # not marking at the start (flags from 0.5 s): the 4 m before the start are unmarked ground within
    late = _flagged_run(20.0, on_from=0.5, on_until=2.1)
    ctx = RunContext(late.t, late.states, {**dict.fromkeys(names, 1.0), names[0]: -0.2, names[-1]: 1.5},
                     late.horizon_s, flags=late.flags)
    before, within, _ = mark._ends(ctx)
    assert before == pytest.approx(0.0, abs=1e-9)
    assert within == pytest.approx(4.0 + 20.0 * 0.5, abs=20.0 * 2.0 / 400)


def test_a_broken_mark_is_linked_and_its_ends_hold_at_the_truth():
    """The yaw_marks twin surveys the left front wheel's yaw mark as two marks (a 0.09 s break). On the
    exact truth run each mark's three ends lengths are within a survey's reach of 0, because the first
    mark's window after its end stops where the second begins: without the link it counts the second
    mark's ground (metres, several sigma_ends)."""
    from dataclasses import replace

    from edsvs_opt.reconstruction.context import mark_flags

    case = edsvs_opt.load_case(FOLDER / "yaw_marks.toml")
    run = edsvs_opt.simulate(edsvs_opt.load_problem(FOLDER / "yaw_to_rest_truth.toml"))
    T = case.settings.horizon_s
    nodes = np.linspace(0.0, T, case.settings.intervals + 1)
    ctx = RunContext.of_run(run, {}, T)
    marks = [t for t in case.evidence.resolved(case.vehicle, ctx, nodes).terms if isinstance(t, TireMark)]
    first, second, rr = marks
    assert (first.chosen_wheel, second.chosen_wheel, rr.chosen_wheel) == ("lf", "lf", "rr")
    assert first.before_mark == "mark_2_t0" and second.after_mark == f"mark_1_t{first.n - 1}"
    assert first.after_mark is None and second.before_mark is None and rr.after_mark is rr.before_mark is None
    starts = {}
    for m in marks:
        starts |= m.starts(ctx)
    truth = RunContext(run.time_s, {f: run.state(f) for f in ctx.states}, starts, T, flags=mark_flags(run))
    for m in marks:
        np.testing.assert_allclose(m._ends(truth), 0.0, atol=0.3, err_msg=m.label)
    unlinked = replace(first, before_mark=None)._ends(truth)
    assert unlinked[2] > 6 * first.sigma_ends_m  # the second mark's ground after the first's end


def test_yaw_mark_twin_reconstructed_from_marks_and_rest_covers_the_truth():
    """No video, no EDR: a spin surveyed as three yaw marks (the left front's broken in two) and the
    rest pose. The truth's initial speed and the truth's speed where each mark begins lie in their
    95 % intervals; the exact replay stays on the survey, and each mark's ends are where the survey's
    are (within sigma_ends)."""
    truth, rec = _twin_reconstructed("yaw_marks")
    assert rec.replay_max_deviation_m() < 0.5
    run = edsvs_opt.simulate(edsvs_opt.load_problem(FOLDER / truth["truth_problem"]))
    marks = rec.summary()["marks"]
    assert [marks[f"mark_{i + 1}"]["wheel"] for i in range(3)] == ["lf", "lf", "rr"]
    for i, surveyed in enumerate(truth["evidence"]["marks"]):
        m = marks[f"mark_{i + 1}"]
        at = float(np.interp(surveyed["from_s"], run.time_s, run.output("speed_mps")))
        a, b = m["speed_at_start_ci95_mps"]
        assert a <= at <= b, (i, a, at, b)
        assert max(abs(m["marked_before_start_m"]), m["unmarked_within_m"], m["marked_after_end_m"]) < 0.5

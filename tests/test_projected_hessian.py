"""The last stage's projected approach (``reconstruction.approach``): the interval blocks of the exact
Hessian projected onto the PSD cone, by hand and on a built transcription; the setting's errors; and
the approach reaching the exact solve's solution."""

from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.hessian import project_psd
from edsvs_opt.reconstruction.settings import ReconstructionSettings


def test_projection_of_a_block_by_hand():
    # [[1, 2], [2, 1]] has eigenvalues 3 (along (1, 1)) and -1 (along (1, -1)): 3 v v^T remains
    B = np.array([[[1.0, 2.0], [2.0, 1.0]], [[2.0, 0.0], [0.0, -3.0]]])
    P = project_psd(B, np.ones((2, 2)))
    assert P[0] == pytest.approx(np.full((2, 2), 1.5))
    assert P[1] == pytest.approx(np.diag([2.0, 0.0]))


def test_projection_is_done_in_the_scaled_decisions_and_returned_unscaled():
    B = np.array([[[1.0, 2.0], [2.0, 1.0]]])
    s = np.array([[2.0, 0.5]])
    P = project_psd(B, s)
    S = np.diag(s[0])
    Bs = S @ B[0] @ S  # [[4, 2], [2, 0.25]]
    lam, V = np.linalg.eigh(Bs)
    expect = np.linalg.inv(S) @ (V @ np.diag(np.maximum(lam, 0)) @ V.T) @ np.linalg.inv(S)
    assert P[0] == pytest.approx(expect)
    assert np.linalg.eigvalsh(S @ P[0] @ S).min() > -1e-12


def test_a_psd_block_is_left_as_it_is():
    A = np.array([[[2.0, 1.0], [1.0, 3.0]]])
    assert project_psd(A, np.array([[3.0, 0.1]])) == pytest.approx(A)


@pytest.fixture(scope="module")
def small_braking_case():
    from edsvs_opt.reconstruction.twins import make_case

    case = make_case("braking_turn", 0).case
    return replace(case, settings=replace(case.settings, intervals=6, horizon_s=0.6))


def test_the_projected_hessian_takes_only_the_blocks_negative_curvature_away(small_braking_case):
    """At a random point and multipliers: ``H_projected - H_exact`` is positive semidefinite (the
    removed part is the blocks' negative curvature) and not zero (the blocks are indefinite there),
    and where every multiplier is zero (the blocks vanish) the two are the same."""
    from edsvs_opt.reconstruction.solve import parameter_vector
    from edsvs_opt.reconstruction.transcription import Transcription

    tx = Transcription(small_braking_case, compile=False)
    rng = np.random.default_rng(3)
    n_g = tx.nlp["g"].numel()
    x = rng.normal(0.0, 0.3, tx.n_w) + 1.0
    p = parameter_vector(tx, small_braking_case, 0.05, np.ones(tx.n_w))
    lam = rng.normal(0.0, 1.0, n_g)
    exact, proj = tx.opts["hess_lag"], tx.hess_projected

    def full(f, lam_g):
        H = np.asarray(ca.DM(f(x, p, 1.0, lam_g)))
        return H + np.triu(H, 1).T

    D = full(proj, lam) - full(exact, lam)
    assert np.linalg.eigvalsh(D).min() > -1e-8 * max(1.0, np.abs(D).max())
    assert np.abs(D).max() > 1e-6
    zero = np.zeros(n_g)
    assert full(proj, zero) == pytest.approx(full(exact, zero), abs=1e-10)


def test_an_unknown_approach_names_the_choices_and_a_problem_file_sets_one(tmp_path):
    from test_evidence_loader import changed, load

    with pytest.raises(InputError) as e:
        ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0, approach="newton")
    assert e.value.field == "reconstruction.approach"
    assert "'newton'" in str(e.value) and "'projected'" in str(e.value) and "'exact'" in str(e.value)
    assert load(tmp_path, changed("reconstruction.approach", "exact")).settings.approach == "exact"


def test_the_projected_approach_reaches_the_exact_solve_s_solution():
    """The lane-change twin (seed 0) solved with either approach: both converge, the projected one
    records its approach's iterations, and they end at the same initial speed (the first-order
    conditions, not the Hessian, decide where IPOPT stops)."""
    from edsvs_opt.reconstruction.twins import make_case

    case = make_case("lane_change", 0).case
    recs = {a: edsvs_opt.reconstruct(replace(case, settings=replace(case.settings, approach=a)))
            for a in ("projected", "exact")}
    assert all(r.success for r in recs.values())
    assert recs["projected"].stages[-1]["approach_iterations"] > 0
    assert recs["exact"].stages[-1]["approach_iterations"] == 0
    assert recs["projected"].initial_speed_mps == pytest.approx(recs["exact"].initial_speed_mps, abs=1e-4)
    lo, hi = recs["exact"].initial_speed_ci95_mps
    assert recs["projected"].initial_speed_ci95_mps == pytest.approx((lo, hi), abs=1e-3)


def test_only_a_scene_of_marks_alone_warms_up_on_the_projected_hessian():
    from edsvs_opt.reconstruction.transcription import marks_only_scene
    from edsvs_opt.reconstruction.twins import make_case

    assert marks_only_scene(make_case("yaw_marks", 1).case)
    assert marks_only_scene(make_case("skid_marks", 2).case)  # EDR speeds time it, but no position does
    assert not marks_only_scene(make_case("spin_to_rest", 3).case)  # survey points in time, no marks
    assert not marks_only_scene(make_case("edr_record", 6).case)
    folder = Path(__file__).resolve().parents[1] / "problems" / "reconstruction"
    assert not marks_only_scene(edsvs_opt.load_case(folder / "skid_onset.toml"))  # marks and a camera track
    assert marks_only_scene(edsvs_opt.load_case(folder / "skid_to_rest.toml"))


class _FakeSolver:
    """An IPOPT stand-in: returns ``x0`` + 1 with the status it was given, recording its calls."""

    def __init__(self, name: str, success: bool, iterations: int, calls: list) -> None:
        self.name, self.success, self.iterations, self.calls = name, success, iterations, calls

    def __call__(self, **kw):
        self.calls.append((self.name, float(kw["x0"][0])))
        return {"x": np.asarray(kw["x0"]) + 1.0, "lam_g": np.zeros(1), "lam_x": np.zeros(1)}

    def stats(self) -> dict:
        return {"success": self.success, "iter_count": self.iterations}


class _FakeTranscription:
    def __init__(self, polish_success: dict, approach_success: bool = True) -> None:
        self.calls: list = []
        self.polish_success, self.approach_success = polish_success, approach_success

    def solver(self, level=0, max_iterations=None, warm_start=False, projected=False, polish=None):
        if projected:
            return _FakeSolver("approach", self.approach_success, 40, self.calls)
        if polish is not None:
            return _FakeSolver(f"polish {polish:g}", self.polish_success[polish], 200 if not self.polish_success[polish]
                               else 30, self.calls)
        return _FakeSolver("exact", True, 90, self.calls)


def test_the_polish_tries_each_barrier_from_the_approachs_point_until_one_converges():
    from edsvs_opt.reconstruction.solve import _solve_stage
    from edsvs_opt.reconstruction.transcription import POLISH_BARRIERS

    assert POLISH_BARRIERS == (1e-5, 1e-3)
    kw = {"x0": np.zeros(1)}
    # the first converges: the second is never tried
    tx = _FakeTranscription({1e-5: True, 1e-3: True})
    sol, st, before = _solve_stage(tx, kw, 0, 200, True, True)
    assert tx.calls == [("approach", 0.0), ("polish 1e-05", 1.0)] and st["success"]
    assert before == {"approach": 40, "retried": 0, "barrier": 1e-5}
    # the first fails: the second starts from the approach's point too, and the failed one's
    # iterations are counted before it
    tx = _FakeTranscription({1e-5: False, 1e-3: True})
    sol, st, before = _solve_stage(tx, kw, 0, 200, True, True)
    assert tx.calls == [("approach", 0.0), ("polish 1e-05", 1.0), ("polish 0.001", 1.0)]
    assert before == {"approach": 40, "retried": 200, "barrier": 1e-3}
    assert st["success"] and float(sol["x"][0]) == 2.0
    # none converges: the last polish's failure is the stage's
    tx = _FakeTranscription({1e-5: False, 1e-3: False})
    sol, st, before = _solve_stage(tx, kw, 0, 200, True, True)
    assert len(tx.calls) == 3 and before == {"approach": 40, "retried": 200, "barrier": 1e-3} and not st["success"]
    # the approach does not settle: its last iterate is polished from the approach's own barrier
    tx = _FakeTranscription({1e-5: True, 1e-3: True}, approach_success=False)
    sol, st, before = _solve_stage(tx, kw, 0, 200, True, True)
    assert tx.calls == [("approach", 0.0), ("polish 0.001", 1.0)] and st["success"]
    assert before == {"approach": 40, "retried": 0, "barrier": 1e-3}
    # and where that polish fails too, the exact solve from the stage's own start
    tx = _FakeTranscription({1e-5: True, 1e-3: False}, approach_success=False)
    sol, st, before = _solve_stage(tx, kw, 0, 200, True, True)
    assert tx.calls == [("approach", 0.0), ("polish 0.001", 1.0), ("exact", 0.0)]
    assert before == {"approach": 40, "retried": 200, "barrier": None}
    # a warm-up stage (not the last) that does not settle projected: the exact warm-up solve, no polish
    tx = _FakeTranscription({1e-5: True, 1e-3: True}, approach_success=False)
    sol, st, before = _solve_stage(tx, kw, 0, 200, False, True)
    assert tx.calls == [("approach", 0.0), ("exact", 0.0)]

"""What the evidence does not pin, in words: the heading along the way and the split of two brake profiles.

The sentences are checked on covariances made by hand, whose answer is known: two lock-up profiles of
sd 0.2 each (95 % bands of +-0.39, above the 0.25 limit) that are nearly perfectly anti-correlated have
a load-weighted mean of sd ~0.009; uncorrelated, the mean's sd is 0.14 and nothing is said about a split.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from edsvs_opt.reconstruction.result import PIN_LIMITS, Reconstruction
from edsvs_opt.reconstruction.context import IX
from edsvs_opt.reconstruction.transcription import NX
from edsvs_opt.reconstruction.unknowns import Profile
from edsvs_opt.reconstruction.uncertainty import Z95
from edsvs_opt.loader import LIBRARY, load_vehicle

FRONT = Profile("brake_front", ("brake_lf", "brake_rf"), "1", 0.0, 1.0, 5.0)
REAR = Profile("brake_rear", ("brake_lr", "brake_rr"), "1", 0.0, 1.0, 5.0)
STEER = Profile("steer", ("steer_rad",), "rad", -0.6, 0.6, 0.5)


def _fake(cov_nodes: np.ndarray | None = None, heading_sd: np.ndarray | None = None, n: int = 11) -> SimpleNamespace:
    t = np.linspace(0.0, 1.0, n)
    X = np.zeros((NX, n))
    X[IX["psi_rad"]] = np.linspace(0.0, math.radians(60.0), n)
    cov = SimpleNamespace(control_cov=cov_nodes, heading_sd=heading_sd)
    return SimpleNamespace(covariance=cov, node_times_s=t, X=X, profiles=(STEER, FRONT, REAR),
                           case=SimpleNamespace(vehicle=load_vehicle(LIBRARY / "bmw_320i.toml"), units="si"))


def _cov(n: int, rho: float, sd: float = 0.2) -> np.ndarray:
    c = np.zeros((n, 3, 3))
    c[:, 0, 0] = math.radians(0.5) ** 2
    c[:, 1, 1] = c[:, 2, 2] = sd**2
    c[:, 1, 2] = c[:, 2, 1] = rho * sd**2
    return c


def test_anti_correlated_brakes_are_a_split_not_identified_with_the_band_of_their_total():
    veh = load_vehicle(LIBRARY / "bmw_320i.toml")
    n = 11
    c = _cov(n, -0.999)
    c[:4] = _cov(4, 0.0, sd=0.01)  # pinned before 0.4 s
    out = Reconstruction._split_not_pinned(_fake(c, n=n))
    assert len(out) == 1
    # the total of lock-up fractions weights each axle by its static load
    wf = veh.cg_to_rear_axle_m / veh.wheelbase_m
    wr = 1 - wf
    s_tot = math.sqrt(wf**2 * 0.04 + wr**2 * 0.04 - 2 * 0.999 * wf * wr * 0.04)
    assert f"+-{Z95 * s_tot:.3g})" in out[0]
    assert out[0].startswith("the brake split front/rear from 0.40 s to 1.00 s is not identified by the evidence; "
                             "their load-weighted mean is")


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_brakes_that_are_not_anti_correlated_are_no_split_sentence(rho):
    assert Reconstruction._split_not_pinned(_fake(_cov(11, rho))) == []


def test_steer_is_never_paired_and_no_covariance_says_nothing():
    c = _cov(11, -0.999)
    c[:, 0, 0] = 1.0  # a wide steer anti-correlated with nothing: still no pair with a brake
    assert len(Reconstruction._split_not_pinned(_fake(c))) == 1
    assert Reconstruction._split_not_pinned(_fake(None)) == []


def test_heading_not_pinned_after_a_time_with_its_band_at_the_end():
    n = 11
    sd = np.full(n, math.radians(1.0))
    sd[6:] = math.radians(30.0)
    out = Reconstruction._heading_not_pinned(_fake(heading_sd=sd, n=n))
    lo, hi = 60.0 - Z95 * 30.0, 60.0 + Z95 * 30.0
    assert out == [f"the heading from 0.60 s is not pinned by the evidence: 95 % at 1.00 s from {lo:.0f} to "
                   f"{hi:.0f} deg"]


def test_a_wide_initial_heading_alone_is_left_to_its_estimate():
    sd = np.full(11, math.radians(1.0))
    sd[0] = math.radians(30.0)
    assert Reconstruction._heading_not_pinned(_fake(heading_sd=sd)) == []


def test_heading_pinned_within_the_limit_says_nothing():
    sd = np.full(11, PIN_LIMITS["heading"] / Z95 * 0.99)
    assert Reconstruction._heading_not_pinned(_fake(heading_sd=sd)) == []
    assert Reconstruction._heading_not_pinned(_fake(heading_sd=None)) == []


def _kkt(H: np.ndarray, G: np.ndarray):
    import casadi as ca

    from edsvs_opt.reconstruction.uncertainty import KKT

    n, m = len(H), len(G)
    K = ca.DM(np.block([[H, G.T], [G, np.zeros((m, m))]]))
    return KKT(ca.DM(np.eye(n)), K, list(range(m)), np.zeros(0, int), n, m, ca.Linsol("k", "qr", K.sparsity()))


def test_a_singular_kkt_matrix_gives_the_pinned_quantities_their_variance_and_the_free_none():
    """The constraint w1 = w2 leaves the directions e0 and e1 + e2. With H = diag(4, 1, 0), H is
    diag(4, 1) on them: all pinned, w0's solution 1/4. With H = diag(4, 0, 0), e1 + e2 has no
    curvature: w0 and w1 - w2 stay pinned, w1 and w2 are not."""
    from edsvs_opt.reconstruction.uncertainty import solve_kkt

    G = np.array([[0.0, 1.0, -1.0]])
    rhs = np.zeros((4, 4))
    rhs[0, 0] = rhs[1, 1] = rhs[2, 2] = 1.0
    rhs[1, 3], rhs[2, 3] = 1.0, -1.0  # w1 - w2
    sol, free = solve_kkt(_kkt(np.diag([4.0, 1.0, 0.0]), G), rhs)
    assert not free.any()  # regular: the factorisation itself
    np.testing.assert_allclose(sol[0, 0], 0.25)
    sol, free = solve_kkt(_kkt(np.diag([4.0, 0.0, 0.0]), G), rhs)
    assert free.tolist() == [False, True, True, False]
    np.testing.assert_allclose(sol[:3, 0], [0.25, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(sol[:3, 3], [0.0, 0.0, 0.0], atol=1e-6)  # on the constraint: no freedom


def test_with_a_point_of_impact_and_edr_speeds_the_pose_is_free_and_the_speed_still_pinned():
    """Twin impact_edr 1: EDR speeds, the brake switch and the point of impact with its heading pin the
    speed, but a steady steer trades against the initial pose (three observations of the impact's
    pose for the initial x, y, heading and the steer's level) and the initial yaw rate is damped out
    before anything sees it: the KKT matrix is singular, the speed's interval finite and covering the
    truth, and the sentences say what is left free."""
    import edsvs_opt
    from edsvs_opt.reconstruction.twins import make_case, score

    twin = make_case("impact_edr", 1)
    rec = edsvs_opt.reconstruct(twin.case)
    row = score(twin, rec)
    assert row["solved"] and row["covered"] and 0 < row["sd_mps"] < 0.5, row
    est = rec.estimates()
    assert est["initial_heading"]["ci95"] is None and est["initial_yaw_rate"]["ci95"] is None
    words = rec.not_pinned()
    assert "the initial heading is not pinned by the evidence: no finite 95 % interval" in words
    assert any(w.startswith("the steer from 0.00 s") and w.endswith("no finite 95 % band") for w in words)
    impact = rec.summary()["impact"]["impact"]
    assert impact["speed_ci95_mps"][0] < impact["speed_mps"] < impact["speed_ci95_mps"][1]
    assert impact["yaw_rate_ci95_radps"] is None
    lo, hi = rec.control_band("steer")
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))  # the profile's bounds


def test_a_weakly_pinned_direction_that_settles_below_the_ridge_is_pinned():
    """w3 is free (no curvature, no constraint), so the KKT matrix is singular and the ridges serve.
    With H = diag(4, 1e-9, 0, 0) and w1 = w2, the direction e1 + e2 has a curvature of 1e-9, between
    the ridges d = 4e-8 and d / 100: w1's solution grows 45-fold from d to d / 100, then settles
    (1.8-fold to d / 10^4), so w1 is pinned, weakly, with the solution at d / 10^4 (the exact one on
    w1 = w2: 1 / 1e-9); w3 grows a hundredfold at each step and is not pinned."""
    from edsvs_opt.reconstruction.uncertainty import solve_kkt

    G = np.array([[0.0, 1.0, -1.0, 0.0]])
    rhs = np.zeros((5, 3))
    rhs[0, 0] = rhs[1, 1] = rhs[3, 2] = 1.0
    sol, free = solve_kkt(_kkt(np.diag([4.0, 1e-9, 0.0, 0.0]), G), rhs)
    assert free.tolist() == [False, False, True]
    np.testing.assert_allclose(sol[0, 0], 0.25, rtol=1e-6)
    np.testing.assert_allclose(sol[1, 1], 1e9, rtol=0.01)

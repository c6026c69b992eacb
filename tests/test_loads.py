"""Quasi-static wheel loads (loads.py), worked by hand from moment balances about the CG.

Vehicle axes x forward, y right, z down; the ground is h below the CG; loads in the order LF, RF,
LR, RR. Numbers: m = 1500 kg, g_z = 9.80665, a = 1.2, b = 1.5 (L = 2.7), h = 0.55, tracks 1.5 / 1.48,
front roll-couple share 0.6.
"""

import math

import numpy as np
import pytest

from edsvs_opt.loads import Geometry, consistent_loads, wheel_loads

REL = 1e-9
M, GZ, A, B, H, TF, TR, RHO = 1500.0, 9.80665, 1.2, 1.5, 0.55, 1.5, 1.48, 0.6
L = A + B
GEO = Geometry(mass=M, g_z=GZ, a=A, b=B, h=H, track_f=TF, track_r=TR, roll_couple_f=RHO)


def loads(fx, fy, geo=GEO):
    return tuple(float(v) for v in wheel_loads(geo, fx, fy))


def test_static_loads():
    # front per wheel = m g b / L / 2 = 1500 * 9.80665 * 1.5 / 2.7 / 2 = 4086.1042
    # rear  per wheel = m g a / L / 2 = 1500 * 9.80665 * 1.2 / 2.7 / 2 = 3268.8833
    lf, rf, lr, rr = loads(0.0, 0.0)
    assert lf == pytest.approx(M * GZ * B / L / 2, rel=REL) and lf == pytest.approx(4086.1042, rel=1e-7)
    assert rf == pytest.approx(lf, rel=REL)
    assert lr == pytest.approx(M * GZ * A / L / 2, rel=REL) and lr == pytest.approx(3268.8833, rel=1e-7)
    assert rr == pytest.approx(lr, rel=REL)


def test_braking_moves_load_forward():
    # Fx = -6000 N (braking): each axle changes by h |Fx| / L = 0.55 * 6000 / 2.7 = 1222.22 N
    fx = -6000.0
    s = loads(0.0, 0.0)
    lf, rf, lr, rr = loads(fx, 0.0)
    dz = H * 6000.0 / L
    assert dz == pytest.approx(1222.2222, rel=1e-7)
    assert lf + rf == pytest.approx(s[0] + s[1] + dz, rel=REL)
    assert lr + rr == pytest.approx(s[2] + s[3] - dz, rel=REL)
    assert lf == pytest.approx(rf, rel=REL) and lr == pytest.approx(rr, rel=REL)
    # pitch-moment balance about the CG: h Fx + a N_front - b N_rear = 0
    assert H * fx + A * (lf + rf) - B * (lr + rr) == pytest.approx(0.0, abs=1e-8)


def test_acceleration_moves_load_rearward():
    lf, rf, lr, rr = loads(3000.0, 0.0)
    assert lf + rf == pytest.approx(M * GZ * B / L - H * 3000.0 / L, rel=REL)
    assert lr + rr == pytest.approx(M * GZ * A / L + H * 3000.0 / L, rel=REL)


def test_lateral_transfer_split_by_roll_couple():
    # Fy = +5000 N (to the right, a right turn): the left (outer) wheels gain load.
    # front: dF = 0.6 * 0.55 * 5000 / 1.5 = 1100 N; rear: dR = 0.4 * 0.55 * 5000 / 1.48 = 743.2432 N
    fy = 5000.0
    s = loads(0.0, 0.0)
    lf, rf, lr, rr = loads(0.0, fy)
    assert lf - s[0] == pytest.approx(1100.0, rel=REL)
    assert s[1] - rf == pytest.approx(1100.0, rel=REL)
    assert lr - s[2] == pytest.approx(0.4 * 0.55 * 5000 / 1.48, rel=REL)
    assert lr - s[2] == pytest.approx(743.24324, rel=1e-7)
    assert s[3] - rr == pytest.approx(lr - s[2], rel=REL)
    # axle totals unchanged by lateral transfer
    assert lf + rf == pytest.approx(s[0] + s[1], rel=REL)
    # roll-moment balance: sum_axles t/2 (N_left - N_right) = h Fy
    assert TF / 2 * (lf - rf) + TR / 2 * (lr - rr) == pytest.approx(H * fy, rel=REL)


@pytest.mark.parametrize("rho", [0.0, 0.5, 1.0])
def test_roll_couple_extremes(rho):
    geo = Geometry(M, GZ, A, B, H, TF, TR, rho)
    lf, rf, lr, rr = loads(0.0, -4000.0, geo)  # left turn: right wheels gain
    assert rf - lf == pytest.approx(2 * rho * H * 4000.0 / TF, rel=REL, abs=1e-9)
    assert rr - lr == pytest.approx(2 * (1 - rho) * H * 4000.0 / TR, rel=REL, abs=1e-9)


def test_sum_of_loads_is_weight_component():
    rng = np.random.default_rng(12)
    for gz in (GZ, GZ * math.cos(math.atan(0.1))):
        geo = Geometry(M, gz, A, B, H, TF, TR, RHO)
        for fx, fy in rng.uniform(-12000.0, 12000.0, size=(20, 2)):
            assert sum(loads(float(fx), float(fy), geo)) == pytest.approx(M * gz, rel=REL)


# ---------------------------------------------------------------- load -> force -> load loop

# A linear force model written for the test: forces depend on the axle load and the side differences,
#   fx = B0 + A1 (LF + RF) + A2 (LF - RF)
#   fy = E0 + C1 (LF + RF) + C2 ((LF - RF) + (LR - RR))
B0, A1, A2 = -2000.0, -0.5, 0.1
E0, C1, C2 = 3000.0, 0.05, -0.4
# From wheel_loads: LF + RF = (m g b - h fx)/L;  LF - RF = 2 rho h fy / t_f;  LR - RR = 2 (1-rho) h fy / t_r
KF = 2 * RHO * H / TF  # 0.44
KY = KF + 2 * (1 - RHO) * H / TR  # 0.44 + 0.297297 = 0.737297
W_FRONT = M * GZ * B / L
# The sweep F_{k+1} = J F_k + c with
J = np.array([[-A1 * H / L, A2 * KF],
              [-C1 * H / L, C2 * KY]])
CVEC = np.array([B0 + A1 * W_FRONT, E0 + C1 * W_FRONT])


def linear_forces(ld):
    lf, rf, lr, rr = ld
    fx = B0 + A1 * (lf + rf) + A2 * (lf - rf)
    fy = E0 + C1 * (lf + rf) + C2 * ((lf - rf) + (lr - rr))
    return fx, fy, ("payload", fx, fy)


def test_hand_iteration_matrix():
    # J = [[0.5 * 0.2037037, 0.1 * 0.44], [-0.05 * 0.2037037, -0.4 * 0.737297]]
    assert J == pytest.approx(np.array([[0.10185185, 0.044], [-0.01018519, -0.29491892]]), rel=1e-6)
    assert max(abs(np.linalg.eigvals(J))) < 0.3  # a contraction


def test_consistent_loads_converges_to_fixed_point():
    # fixed point (I - J) F* = c, a 2x2 linear system
    f_star = np.linalg.solve(np.eye(2) - J, CVEC)
    ld, payload, residual, _ = consistent_loads(GEO, linear_forces, 0.0, 0.0, 30)
    ld = [float(v) for v in ld]
    want = loads(float(f_star[0]), float(f_star[1]))
    assert ld == pytest.approx(want, rel=REL)
    assert float(payload[1]) == pytest.approx(f_star[0], rel=REL)
    assert float(payload[2]) == pytest.approx(f_star[1], rel=REL)
    assert float(residual) < 1e-9
    # the fixed point is self-consistent under the test's own force model
    fx, fy, _ = linear_forces(want)
    assert (fx, fy) == pytest.approx(tuple(f_star), rel=REL)


def test_residual_decreases_geometrically():
    f0 = np.array([-500.0, 800.0])
    r1 = J @ f0 + CVEC - f0  # first step F_1 - F_0
    res = []
    for k in range(1, 9):
        _, _, r, _ = consistent_loads(GEO, linear_forces, float(f0[0]), float(f0[1]), k)
        res.append(float(r))
        # residual of sweep k is |F_k - F_{k-1}| = |J^(k-1) (F_1 - F_0)|
        assert res[-1] == pytest.approx(np.linalg.norm(np.linalg.matrix_power(J, k - 1) @ r1), rel=1e-8)
    assert all(b < a for a, b in zip(res, res[1:]))
    rho_j = max(abs(np.linalg.eigvals(J)))
    assert res[-1] / res[-2] == pytest.approx(rho_j, rel=1e-2)


def test_one_sweep_returns_loads_of_start_forces():
    ld, payload, residual, _ = consistent_loads(GEO, linear_forces, -1000.0, 2000.0, 1)
    assert [float(v) for v in ld] == pytest.approx(loads(-1000.0, 2000.0), rel=REL)
    fx, fy, _ = linear_forces(loads(-1000.0, 2000.0))
    assert float(payload[1]) == pytest.approx(fx, rel=REL)
    assert float(residual) == pytest.approx(math.hypot(fx + 1000.0, fy - 2000.0), rel=REL)


def test_iterations_must_be_positive():
    with pytest.raises(ValueError):
        consistent_loads(GEO, linear_forces, 0.0, 0.0, 0)


def _quadratic_wheel(i, fz):
    # a wheel force that is nonlinear in its load (so Newton's matrix depends on the point)
    return 0.3 * fz - 1e-5 * fz**2 * (i % 2), -0.2 * fz + 2e-5 * fz**2


def test_chord_update_with_the_newton_matrix_of_the_same_point_is_the_newton_update():
    from edsvs_opt.loads import chord_update, newton_update
    fx, fy = -800.0, 1500.0
    fxn, fyn, gx, gy, inv = newton_update(GEO, _quadratic_wheel, fx, fy)
    cx, cy = chord_update(fx, fy, gx, gy, inv)
    assert float(cx) == pytest.approx(float(fxn), rel=1e-12) and float(cy) == pytest.approx(float(fyn), rel=1e-12)


def test_chord_iterations_converge_linearly_with_a_nearby_newton_matrix():
    # the chord with the Newton matrix from a point 200 N away still contracts (to 1e-9 N in a few
    # sweeps), more slowly than Newton: it starts the corrector stage, Newton finishes
    from edsvs_opt.loads import chord_update, newton_update
    *_, inv = newton_update(GEO, _quadratic_wheel, -600.0, 1300.0)
    fx, fy, residuals = -800.0, 1500.0, []
    for _ in range(8):
        _, _, gx, gy, _ = newton_update(GEO, _quadratic_wheel, fx, fy)
        residuals.append(math.hypot(float(gx) - fx, float(gy) - fy))
        fx, fy = (float(v) for v in chord_update(fx, fy, gx, gy, inv))
    assert residuals[-1] < 1e-9 * residuals[0]
    assert all(b < 0.2 * a for a, b in zip(residuals, residuals[1:]) if a > 1e-9)

"""The EDSVS tire (seed: "Tire Forces", "Antilock Model"), checked against hand-worked values.

Every reference value is computed here from the seed's formulas in plain float arithmetic (never by
calling the code under test another way); the code is evaluated with ops.EXACT on plain floats.
Tire axes: x along the wheel heading, y to its right (SAE); alpha = atan2(v_y, v_x).
"""

from dataclasses import replace
import math

import casadi as ca
import numpy as np
import pytest

from edsvs_opt.ops import EXACT
from edsvs_opt.tire import TireParams, fiala_lateral, tire_forces

REL = 1e-9
C, MU_P, MU_S, MU_SLIP = 60000.0, 0.9, 0.7, 0.15
FZ = 4000.0
SLIP_TABLE = [0.00, 0.05, 0.10, 0.15, 0.20]  # the seed's slip vs rolloff table
ROLLOFF_TABLE = [1.00, 0.88, 0.64, 0.46, 0.33]
BASE = TireParams(c_alpha=C, mu_p=MU_P, mu_s=MU_S, mu_slip=MU_SLIP, n_tires=1.0, eta_a=0.0,
                  brake_mode=0.0, throttle_mode=0.0)


def forces(alpha_deg=None, *, cs=None, tp=BASE, fz_position=FZ, brake=0.0, throttle=0.0):
    """(fx, fy, skid_lat, skid_long) as floats; slip angle given in degrees or as (cos, sin)."""
    if cs is None:
        a = math.radians(alpha_deg)
        cs = (math.cos(a), math.sin(a))
    f = tire_forces(EXACT, tp, fz_position, cs[0], cs[1], brake, throttle, SLIP_TABLE, ROLLOFF_TABLE)
    return float(f.fx), float(f.fy), float(f.skid_lat), float(f.skid_long)


def fiala_by_hand(alpha_deg, fz=FZ, n=1.0):
    """Seed: ab = C sin(a)/(mu_p Fz); Fy = -mu_p Fz (ab - ab|ab|/3 + ab^3/27)(1+dual), |ab| < 3."""
    ab = C * math.sin(math.radians(alpha_deg)) / (MU_P * fz)
    assert abs(ab) < 3.0
    return -MU_P * fz * (ab - ab * abs(ab) / 3.0 + ab**3 / 27.0) * n


def rolloff_by_hand(s):
    """Linear interpolation in the seed's table (written out segment by segment)."""
    for (s0, r0), (s1, r1) in zip(zip(SLIP_TABLE, ROLLOFF_TABLE), zip(SLIP_TABLE[1:], ROLLOFF_TABLE[1:])):
        if s0 <= s <= s1:
            return r0 + (r1 - r0) * (s - s0) / (s1 - s0)
    return ROLLOFF_TABLE[-1] if s > SLIP_TABLE[-1] else ROLLOFF_TABLE[0]


# ---------------------------------------------------------------- Fiala lateral force (free rolling)

def test_fiala_2deg_by_hand():
    # sin(2 deg) = 0.0348995; ab = 60000 * 0.0348995 / (0.9 * 4000) = 0.581658
    # ab - ab^2/3 + ab^3/27 = 0.581658 - 0.112776 + 0.007288 = 0.476171 -> Fy = -3600 * 0.476171
    fx, fy, skid_lat, skid_long = forces(2.0)
    assert fy == pytest.approx(-1714.2169, rel=1e-7)
    assert fy == pytest.approx(fiala_by_hand(2.0), rel=REL)
    assert (fx, skid_lat, skid_long) == (0.0, 0.0, 0.0)


def test_fiala_6deg_by_hand():
    # sin(6 deg) = 0.1045285; ab = 1.742141; ab^2/3 = 1.011685; ab^3/27 = 0.195833
    # Fy = -3600 * (1.742141 - 1.011685 + 0.195833) = -3600 * 0.926289
    fx, fy, skid_lat, _ = forces(6.0)
    assert fy == pytest.approx(-3334.6405, rel=1e-6)
    assert fy == pytest.approx(fiala_by_hand(6.0), rel=REL)
    assert fx == 0.0 and skid_lat == 0.0


@pytest.mark.parametrize("alpha_deg", [0.5, 2.0, 6.0, 9.0, 25.0, 60.0])
def test_sign_symmetry_zero_commands(alpha_deg):
    fx_p, fy_p, lat_p, _ = forces(alpha_deg)
    fx_m, fy_m, lat_m, _ = forces(-alpha_deg)
    assert fy_p < 0.0  # positive slip (velocity to the right) -> force to the left
    assert fy_m == pytest.approx(-fy_p, rel=REL)
    assert fx_p == 0.0 and fx_m == 0.0
    assert lat_p == lat_m


def test_linear_slope_is_minus_c_alpha():
    # dFy/dalpha = -mu_p Fz (1 - 2|ab|/3 + ab^2/9) dab/dalpha, dab/dalpha = C cos(a)/(mu_p Fz) -> -C at 0
    alpha = ca.SX.sym("alpha")
    f = tire_forces(EXACT, BASE, FZ, ca.cos(alpha), ca.sin(alpha), 0.0, 0.0, SLIP_TABLE, ROLLOFF_TABLE)
    slope = ca.Function("slope", [alpha], [ca.jacobian(f.fy, alpha)])
    assert float(slope(0.0)) == pytest.approx(-C, rel=REL)
    # and the same for a dual position (slope doubles: (1 + IsDual) multiplies the force)
    f2 = tire_forces(EXACT, replace(BASE, n_tires=2.0), 2 * FZ, ca.cos(alpha), ca.sin(alpha), 0.0, 0.0,
                     SLIP_TABLE, ROLLOFF_TABLE)
    assert float(ca.Function("s2", [alpha], [ca.jacobian(f2.fy, alpha)])(0.0)) == pytest.approx(-2 * C, rel=REL)


# ---------------------------------------------------------------- saturation at |alpha_bar| >= 3

@pytest.mark.parametrize("sin_a", [0.19, 0.25, 0.5])
def test_saturated_lateral_force_and_flag(sin_a):
    # ab = 60000 sin_a / 3600 = 16.67 sin_a >= 3.17 -> Fy = -mu_p Fz (1 + dual) sign(ab)
    cos_a = math.sqrt(1.0 - sin_a**2)
    for n in (1.0, 2.0):
        fx, fy, skid_lat, skid_long = forces(cs=(cos_a, sin_a), tp=replace(BASE, n_tires=n), fz_position=FZ * n)
        assert fy == pytest.approx(-MU_P * FZ * n, rel=REL)
        assert (fx, skid_lat, skid_long) == (0.0, 1.0, 0.0)
        _, fy_m, lat_m, _ = forces(cs=(cos_a, -sin_a), tp=replace(BASE, n_tires=n), fz_position=FZ * n)
        assert fy_m == pytest.approx(MU_P * FZ * n, rel=REL) and lat_m == 1.0


def test_below_saturation_flag_off():
    # sin_a = 0.17 -> ab = 2.8333 < 3
    sin_a = 0.17
    ab = C * sin_a / (MU_P * FZ)
    _, fy, skid_lat, _ = forces(cs=(math.sqrt(1 - sin_a**2), sin_a))
    assert skid_lat == 0.0
    assert fy == pytest.approx(-MU_P * FZ * (ab - ab * ab / 3 + ab**3 / 27), rel=REL)


def test_continuity_at_alpha_bar_3():
    # at ab = 3: 3 - 9/3 + 27/27 = 1, so the cubic meets -mu_p Fz exactly, with zero slope
    sin3 = 3.0 * MU_P * FZ / C  # 0.18
    lo, flag_lo = fiala_lateral(EXACT, BASE, FZ, sin3 * (1 - 1e-6))
    assert float(flag_lo) == 0.0
    hi, flag_hi = fiala_lateral(EXACT, BASE, FZ, sin3 * (1 + 1e-6))
    assert float(hi) == pytest.approx(-MU_P * FZ, rel=REL) and float(flag_hi) == 1.0
    # cubic near 3: 1 - (3 - ab)^3 / 27 -> deviation (3e-6)^3/27, far below 1e-9
    assert float(lo) == pytest.approx(-MU_P * FZ, rel=REL)


# ---------------------------------------------------------------- rolling with a command: rolloff

def test_rolloff_brake_force_by_hand():
    # brake 1800 N, Fz 4000: mu_x = 1800/4000 = 0.45; S = 0.45/0.9 * 0.15 = 0.075
    # rolloff = 0.88 + (0.64 - 0.88) * (0.075 - 0.05)/0.05 = 0.88 - 0.12 = 0.76
    # F_max = 0.9 (1 - 1.72 * 0.0349066) * 4000 = 3383.87 > 1800 -> rolling
    fx, fy, skid_lat, skid_long = forces(2.0, brake=1800.0)
    assert fx == pytest.approx(-1800.0, rel=REL)  # brake opposes rolling (cos_a > 0)
    assert fy == pytest.approx(0.76 * fiala_by_hand(2.0), rel=REL)
    assert (skid_lat, skid_long) == (0.0, 0.0)


def test_rolloff_throttle_force_positive():
    # throttle 800 N: S = 0.2/0.9 * 0.15 = 0.0333..; rolloff = 1 - 0.12 * 0.0333../0.05 = 0.92
    fx, fy, _, skid_long = forces(6.0, throttle=800.0)
    assert fx == pytest.approx(800.0, rel=REL)
    assert fy == pytest.approx(0.92 * fiala_by_hand(6.0), rel=REL)
    assert skid_long == 0.0


def test_brake_on_backward_rolling_wheel_is_positive():
    # cos_a < 0: the wheel rolls backward, a brake pushes forward (opposes the rolling direction)
    fx, fy, _, _ = forces(178.0, brake=1800.0)
    assert fx == pytest.approx(1800.0, rel=REL)
    # sin(178) = sin(2): same lateral slip velocity -> same Fiala force, same rolloff 0.76
    assert fy == pytest.approx(0.76 * fiala_by_hand(2.0), rel=1e-9)


@pytest.mark.parametrize("fx_cmd, rolloff", [(400.0, 1 - 0.12 / 3), (3000.0, 0.64 - 0.18 / 2),
                                             (3300.0, 0.64 - 0.18 * 0.75)])
def test_rolloff_table_segments(fx_cmd, rolloff):
    # S = fx/4000/0.9*0.15 = fx/24000: 400 -> 1/60 (1/3 into segment 1), 3000 -> 0.125 (half into
    # segment 3), 3300 -> 0.1375 (3/4 into segment 3); alpha = 1 deg, all below F_max = 3491.9
    _, fy, _, skid_long = forces(1.0, brake=fx_cmd)
    assert skid_long == 0.0
    assert fy == pytest.approx(rolloff * fiala_by_hand(1.0), rel=REL)
    assert fy == pytest.approx(rolloff_by_hand(fx_cmd / FZ / MU_P * MU_SLIP) * fiala_by_hand(1.0), rel=REL)


# ---------------------------------------------------------------- F_max and the locked branch

def f_max_by_hand(alpha_deg, fz_pos=FZ):
    a = math.radians(alpha_deg)
    mu_mod = max(MU_P * (1 - 1.72 * abs(a)), abs(MU_S * math.cos(a)))
    return mu_mod * fz_pos


def test_f_max_values_by_hand():
    # 6 deg: 0.9 (1 - 1.72 * 0.1047198) = 0.9 * 0.819882 = 0.737894 > 0.7 cos 6 = 0.696165
    # -> F_max = 0.737894 * 4000 = 2951.575
    assert f_max_by_hand(6.0) == pytest.approx(2951.5753, rel=1e-6)
    # 20 deg: 0.9 (1 - 1.72 * 0.349066) = 0.359646 < 0.7 cos 20 = 0.657785 (floor) -> 2631.139
    assert f_max_by_hand(20.0) == pytest.approx(2631.1393, rel=1e-6)


@pytest.mark.parametrize("alpha_deg", [6.0, 20.0])
def test_command_just_below_and_above_f_max(alpha_deg):
    a = math.radians(alpha_deg)
    f_max = f_max_by_hand(alpha_deg)
    below = f_max * (1 - 1e-6)
    fx, fy, _, skid_long = forces(alpha_deg, brake=below)
    assert skid_long == 0.0 and fx == pytest.approx(-below, rel=REL)
    s = below / FZ / MU_P * MU_SLIP
    fy_free = -MU_P * FZ if alpha_deg == 20.0 else fiala_by_hand(alpha_deg)  # 20 deg: ab = 5.7 saturated
    assert fy == pytest.approx(rolloff_by_hand(s) * fy_free, rel=REL)

    fx, fy, _, skid_long = forces(alpha_deg, brake=f_max * (1 + 1e-6))
    assert skid_long == 1.0
    assert fx == pytest.approx(-MU_S * math.cos(a) * FZ, rel=REL)  # sign.fsx = -1 for a brake
    assert fy == pytest.approx(-MU_S * math.sin(a) * FZ, rel=REL)


def test_throttle_above_f_max_spins():
    fx, fy, _, skid_long = forces(6.0, throttle=3000.0)  # > F_max = 2951.58
    assert skid_long == 1.0
    assert fx == pytest.approx(MU_S * math.cos(math.radians(6)) * FZ, rel=REL)
    assert fy == pytest.approx(-MU_S * math.sin(math.radians(6)) * FZ, rel=REL)


# ---------------------------------------------------------------- lock-up fraction mode

@pytest.mark.parametrize("alpha_deg", [0.0, 2.0, 6.0, 20.0, -6.0])
def test_full_lockup_locks_at_any_alpha(alpha_deg):
    a = math.radians(alpha_deg)
    fx, fy, _, skid_long = forces(alpha_deg, tp=replace(BASE, brake_mode=1.0), brake=1.0)
    assert skid_long == 1.0
    assert fx == pytest.approx(-MU_S * math.cos(a) * FZ, rel=REL)
    assert fy == pytest.approx(-MU_S * math.sin(a) * FZ, rel=REL, abs=1e-9)


def test_half_lockup_converts_to_force():
    # 0.5 -> 0.5 * 0.9 * 4000 * 1 = 1800 N: the rolling case of test_rolloff_brake_force_by_hand
    fx, fy, _, skid_long = forces(2.0, tp=replace(BASE, brake_mode=1.0), brake=0.5)
    assert skid_long == 0.0
    assert fx == pytest.approx(-1800.0, rel=REL)
    assert fy == pytest.approx(0.76 * fiala_by_hand(2.0), rel=REL)
    # dual: 0.5 * 0.9 * 4000 * 2 = 3600 N for the position
    fx2, _, _, _ = forces(2.0, tp=replace(BASE, brake_mode=1.0, n_tires=2.0), fz_position=2 * FZ, brake=0.5)
    assert fx2 == pytest.approx(-3600.0, rel=REL)


def test_throttle_lockup_mode():
    fx, _, _, skid_long = forces(0.0, tp=replace(BASE, throttle_mode=1.0), throttle=0.25)
    assert skid_long == 0.0 and fx == pytest.approx(0.25 * MU_P * FZ, rel=REL)  # 900 N


# ---------------------------------------------------------------- antilock

@pytest.mark.parametrize("alpha_deg", [0.0, 2.0, 6.0])
def test_antilock_perfect_holds_peak(alpha_deg):
    a = math.radians(alpha_deg)
    tp = replace(BASE, brake_mode=1.0, eta_a=1.0)
    fx, fy, _, skid_long = forces(alpha_deg, tp=tp, brake=1.0)
    assert skid_long == 1.0
    # dFx = (0.9 - 0.7) cos Fz (-1); Fx = 0.7 cos Fz (-1) + dFx = -0.9 cos(a) Fz
    assert fx == pytest.approx(-MU_P * math.cos(a) * FZ, rel=REL)
    # module reading: Fy = -mu_s Fz sin + (Fy_fiala * rolloff(S) + mu_s Fz sin) * 1, with
    # S = (0.9 cos a / 0.9) * 0.15 = 0.15 cos a (0.15 at 0 deg, 0.149909 at 2 deg)
    s = math.cos(a) * MU_SLIP
    fy_free = fiala_by_hand(alpha_deg) if alpha_deg else 0.0
    assert fy == pytest.approx(fy_free * rolloff_by_hand(s), rel=REL, abs=1e-9)


def test_antilock_half_is_halfway():
    a = math.radians(2.0)
    tp = replace(BASE, brake_mode=1.0, eta_a=0.5)
    fx, fy, _, _ = forces(2.0, tp=tp, brake=1.0)
    slide, peak = -MU_S * math.cos(a) * FZ, -MU_P * math.cos(a) * FZ
    assert fx == pytest.approx(0.5 * (slide + peak), rel=REL)  # -0.8 cos(2 deg) * 4000 = -3198.05
    assert fx == pytest.approx(-3198.051, rel=1e-6)
    # S = 0.8 cos(a)/0.9 * 0.15 = 0.133252 -> rolloff = 0.64 - 0.18 * 0.033252/0.05 = 0.520292
    s = 0.8 * math.cos(a) / MU_P * MU_SLIP
    fy_lock = -MU_S * math.sin(a) * FZ
    assert fy == pytest.approx(fy_lock + 0.5 * (fiala_by_hand(2.0) * rolloff_by_hand(s) - fy_lock), rel=REL)


def test_antilock_ignores_throttle_spin():
    a = math.radians(6.0)
    tp = replace(BASE, throttle_mode=1.0, eta_a=1.0)
    fx, fy, _, skid_long = forces(6.0, tp=tp, throttle=1.0)
    assert skid_long == 1.0
    assert fx == pytest.approx(MU_S * math.cos(a) * FZ, rel=REL)  # slide, not peak
    assert fy == pytest.approx(-MU_S * math.sin(a) * FZ, rel=REL)


# ---------------------------------------------------------------- dual tires

@pytest.mark.parametrize("alpha_deg, brake_mode, brake", [(2.0, 0.0, 0.0), (6.0, 0.0, 1800.0),
                                                          (6.0, 1.0, 0.5), (3.0, 1.0, 1.0), (40.0, 0.0, 0.0)])
def test_dual_equals_twice_single_at_half_load(alpha_deg, brake_mode, brake):
    # ab = C sin / (mu_p * Fz_per_tire) and Fz_per_tire = 8000/2 = 4000: same ab, same S
    # (S = |Fx|/(Fz(1+dual)) ...), and every force carries the factor (1 + dual) = 2.
    single = forces(alpha_deg, tp=replace(BASE, brake_mode=brake_mode), brake=brake)
    dual_cmd = brake if brake_mode else 2 * brake  # a force command is for the whole position
    dual = forces(alpha_deg, tp=replace(BASE, brake_mode=brake_mode, n_tires=2.0), fz_position=2 * FZ,
                  brake=dual_cmd)
    assert dual[0] == pytest.approx(2 * single[0], rel=REL, abs=1e-9)
    assert dual[1] == pytest.approx(2 * single[1], rel=REL)
    assert dual[2:] == single[2:]


def test_dual_is_not_a_single_tire_at_double_load():
    # a single tire at 8000 N would have ab = 0.290829 (half), a much more linear force
    dual = forces(6.0, tp=replace(BASE, n_tires=2.0), fz_position=2 * FZ)[1]
    assert dual == pytest.approx(2 * fiala_by_hand(6.0), rel=REL)  # -6669.29
    assert dual != pytest.approx(fiala_by_hand(6.0, fz=2 * FZ), rel=1e-3)


# ---------------------------------------------------------------- full-circle slip, standstill

def test_backward_sliding_wheel_lateral_force_opposes_lateral_velocity():
    fx, fy, _, _ = forces(150.0)  # cos < 0, sin = 0.5 > 0: ab = 8.33, saturated
    assert fy == pytest.approx(-MU_P * FZ, rel=REL) and fx == 0.0
    _, fy, _, _ = forces(178.0)  # sin(178 deg) = sin(2 deg): same Fiala force as forward at 2 deg
    assert fy < 0.0 and fy == pytest.approx(fiala_by_hand(2.0), rel=1e-9)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 80.0, 100.0, 150.0, 180.0, 200.0, 260.0, 300.0, 350.0])
def test_locked_force_opposes_sliding_velocity(angle_deg):
    a = math.radians(angle_deg)
    cs = (math.cos(a), math.sin(a))
    for n in (1.0, 2.0):
        tp = replace(BASE, brake_mode=1.0, n_tires=n)
        fx, fy, _, skid_long = forces(cs=cs, tp=tp, fz_position=n * FZ, brake=1.0)
        assert skid_long == 1.0
        mag = MU_S * FZ * n
        assert math.hypot(fx, fy) == pytest.approx(mag, rel=REL)
        assert fx == pytest.approx(-mag * cs[0], rel=REL, abs=1e-9)
        assert fy == pytest.approx(-mag * cs[1], rel=REL, abs=1e-9)


@pytest.mark.parametrize("brake_mode, brake", [(0.0, 1000.0), (1.0, 1.0)])
def test_standstill_brake_gives_no_force(brake_mode, brake):
    cos_a, sin_a = EXACT.direction(0.0, 0.0)  # the dynamics' slip direction of a stopped wheel
    assert (float(cos_a), float(sin_a)) == (0.0, 0.0)  # no direction at rest
    fx, fy, _, _ = forces(cs=(float(cos_a), float(sin_a)), tp=replace(BASE, brake_mode=brake_mode), brake=brake)
    assert fy == 0.0
    assert fx == 0.0  # was -1000 N (force mode) / -mu_s Fz = -2800 N (lock-up mode) before the fix


def test_pure_sideways_slide_without_command_is_continuous():
    # alpha -> 90 deg: ab = 16.7 (saturated) -> Fy = -mu_p Fz = -3600, no longitudinal skid
    near = forces(cs=(1e-12, 1.0))
    assert near[1] == pytest.approx(-MU_P * FZ, rel=REL) and near[3] == 0.0
    fx, fy, skid_lat, skid_long = forces(cs=(0.0, 1.0))
    assert fx == 0.0 and skid_lat == 1.0
    assert skid_long == 0.0  # the tie F_max = 0 with no command stays rolling
    assert fy == pytest.approx(-MU_P * FZ, rel=REL)


def test_quadrant_angle_is_atan2_in_the_first_quadrant():
    # the exact ops compute the acute slip angle as atan(y / x): the same angle as atan2 to a few
    # ulp, pi/2 on the y axis and 0 at the origin (a wheel at rest)
    from edsvs_opt.ops import EXACT, Smooth
    t = np.linspace(0.0, np.pi / 2, 1001)
    y, x = np.sin(t), np.cos(t)
    x[-1] = 0.0  # exactly sideways
    got = np.array([float(EXACT.quadrant_angle(a, b)) for a, b in zip(y, x)])
    np.testing.assert_allclose(got, np.arctan2(y, x), rtol=4e-16, atol=4e-16)
    assert float(EXACT.quadrant_angle(0.0, 0.0)) == 0.0
    assert float(Smooth(0.01).quadrant_angle(0.3, 0.4)) == pytest.approx(math.atan2(0.3, 0.4), rel=1e-15)


def test_full_angle_from_the_acute_angle_is_atan2():
    # the exact outputs' slip angle over the full circle comes from the acute angle (no second
    # atan2): the same as atan2 to a few ulp in every quadrant, on the axes and at the origin
    from edsvs_opt.ops import EXACT
    t = np.linspace(-np.pi, np.pi, 2001)
    y, x = np.sin(t), np.cos(t)
    y[[0, -1]] = 0.0, -0.0  # rolling backward, both signs of zero
    x[[500, 1500]] = 0.0  # exactly sideways
    for a, b in [*zip(y, x), (0.0, 0.0)]:
        acute = EXACT.quadrant_angle(abs(a), abs(b))
        assert float(EXACT.full_angle(a, b, acute)) == pytest.approx(math.atan2(a, b), rel=1e-15, abs=1e-15)


def test_smooth_saturation_flag_turns_on_over_a_share_of_the_threshold():
    """The smooth twin's saturation flag is 0.5 (1 + tanh((|alpha_bar| / 3 - 1) / eps)): near 0.5 at
    |alpha_bar| = 3 and near 0.5 (1 + tanh 1) at 3 (1 + eps), a width of eps of the threshold, not eps
    of alpha_bar (|.| the twin's x^2 / sqrt(x^2 + eps^2)); the exact flag is the step there."""
    from edsvs_opt.ops import Smooth

    eps = 0.05
    for ab in (3.0, 3.0 * (1 + eps), 3.0 * (1 - eps), 3.0 * (1 + 10 * eps)):
        sin_a = ab * MU_P * FZ / C
        abs_s = ab * ab / math.sqrt(ab * ab + eps * eps)
        want = 0.5 * (1 + math.tanh((abs_s / 3.0 - 1.0) / eps))
        _, flag = fiala_lateral(Smooth(eps), BASE, FZ, sin_a)
        assert float(flag) == pytest.approx(want, abs=1e-9), ab
        assert float(fiala_lateral(EXACT, BASE, FZ, sin_a)[1]) == (1.0 if ab >= 3.0 else 0.0)

"""The EDSVS tire: the Fiala lateral force, friction reduction by slip angle, lock-up and antilock.

Implements the seed's "Tire Forces" and "Antilock Model" sections, one tire position at a time, as a
pure expression of the ``ops`` operators. Forces are in tire axes (x along the wheel heading, y to its
right, SAE), in newtons, for the whole position (both tires of a dual pair).

Readings of the seed chosen here (see README, "Readings of the seed"):

* The slip angle is taken over the full circle, ``alpha = atan2(v_y, v_x)`` of the contact-point
  velocity in tire axes. ``sin(alpha)`` therefore carries the sign of the lateral sliding velocity and
  ``cos(alpha)`` the sign of the rolling direction; a wheel rolling backward still gets a lateral force
  opposing its sideslip. The friction reduction ``mu_p (1 - 1.72 |alpha|)`` uses the acute angle
  between the velocity and the wheel plane.
* ``sign.fsx`` is the sign of the attempted force: throttle pushes along the wheel heading, a brake
  opposes the rolling direction. The locked/spinning force is ``mu_s |cos alpha| F_z sign.fsx``, so a
  locked wheel's force is ``-mu_s F_z`` times the unit sliding velocity.
* Lock-up fractions are a declared mode (``brake_mode = 1``), not the seed's ``|F_sx| < 1`` test, so
  that 100 % lock-up (1.0) converts to ``mu_p F_z (1 + IsDual)`` and locks the wheel. A wheel is
  locked/spinning when ``|F_x| >= F_max`` and some force is attempted, rolling otherwise (so a wheel
  sliding exactly sideways with no command, where ``F_max = 0``, keeps the Fiala force).
* Antilock acts only when the attempted force is a braking force. In ``Delta F_y`` the seed's ``F_y``
  is the free-rolling Fiala force, reduced by the rolloff at the slip the antilock holds (the seed's own
  ``S`` rule applied to the antilock force); otherwise ``Delta F_y`` would vanish identically.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca

from .ops import Exact
from .tables import lerp_table

SATURATION_ALPHA_BAR = 3.0
"""|alpha_bar| at which the Fiala lateral force saturates."""

MU_SLIP_ANGLE_GAIN = 1.72
"""Friction reduction per radian of slip angle, mu_mod = mu_p (1 - 1.72 |alpha|)."""

FZ_FLOOR_N = 1.0
"""Denominator guard for alpha_bar and S on a wheel at (or past) lift-off; lift-off halts the run."""


@dataclass(frozen=True)
class TireParams:
    """Symbols or numbers of one tire position, SI (see :class:`edsvs_opt.vehicle.Tire`)."""

    c_alpha: Any
    mu_p: Any
    mu_s: Any
    mu_slip: Any
    n_tires: Any  # 1 + IsDual
    eta_a: Any
    brake_mode: Any  # 1: lock-up fraction, 0: force in N
    throttle_mode: Any


@dataclass(frozen=True)
class TireForces:
    """Result of one tire position, tire axes, N; flags are 0/1 (blends in the smooth twin)."""

    fx: Any
    fy: Any
    skid_lat: Any
    skid_long: Any


def attempted_force(tp: TireParams, command: Any, mode: Any, fz: Any) -> Any:
    """A brake or throttle command as a force magnitude, N: the seed's lock-up conversion in mode 1.

    ``F_sx = lockup * mu_p * F_z * (1 + IsDual)`` where ``fz`` is the per-tire load.
    """
    return mode * command * tp.mu_p * fz * tp.n_tires + (1 - mode) * command


def acute_slip_angle(ops: Exact, cos_a: Any, sin_a: Any) -> Any:
    """The acute angle (rad, 0..pi/2) between the contact-point velocity and the wheel plane."""
    return ops.quadrant_angle(ops.abs(sin_a), ops.abs(cos_a))


def fiala_lateral(ops: Exact, tp: TireParams, fz: Any, sin_a: Any) -> tuple[Any, Any]:
    """Free-rolling Fiala lateral force of the position (N) and the saturation flag.

    ``alpha_bar = C_alpha sin(alpha) / (mu_p F_z)``; saturated at ``|alpha_bar| >= 3``:
    ``F_y = -mu_p F_z (1 + IsDual) sign(alpha_bar)``, otherwise the cubic
    ``F_y = -mu_p F_z (a - a|a|/3 + a^3/27) (1 + IsDual)``.
    """
    mu_fz = tp.mu_p * ops.max(fz, FZ_FLOOR_N)
    ab = (tp.c_alpha * sin_a / tp.mu_p) / ops.max(fz, FZ_FLOOR_N)  # the load-free factor is computed once
    abs_ab = ops.abs(ab)
    cubic = -mu_fz * (ab - ab * abs_ab / 3.0 + ab**3 / 27.0) * tp.n_tires
    saturated = -mu_fz * tp.n_tires * ops.sign(ab)
    margin = abs_ab - SATURATION_ALPHA_BAR
    # |alpha_bar| >= 3 saturates; the cubic meets the saturated value there with zero slope. The flag
    # reads the margin as a share of the threshold, as the lock test reads forces on the load's scale:
    # the smooth twin's flag turns on over eps * 3 of alpha_bar (about 0.5 deg of slip at eps = 0.05).
    return ops.select(margin, saturated, cubic), ops.indicator(margin / SATURATION_ALPHA_BAR)


def tire_forces(
    ops: Exact,
    tp: TireParams,
    fz_position: Any,
    cos_a: Any,
    sin_a: Any,
    brake: Any,
    throttle: Any,
    rolloff_slip: Sequence[Any],
    rolloff: Sequence[Any],
    gravity: tuple[Any, Any, Any] | None = None,
    antilock: bool = True,
    alpha_acute: Any = None,
) -> TireForces:
    """Forces of one tire position from its load, slip angle and driver commands.

    Parameters
    ----------
    ops : Exact
        Exact or smooth operators.
    tp : TireParams
        The position's tire data.
    fz_position : scalar
        Vertical load on the position, N (shared by both tires of a dual).
    cos_a, sin_a : scalar
        Cosine and sine of the full-circle slip angle.
    brake, throttle : scalar
        Commands, as lock-up fraction or force (N) by ``tp.brake_mode``, ``tp.throttle_mode``.
    rolloff_slip, rolloff : sequences
        The slip-vs-rolloff table.
    gravity : (g_x, g_y, g_z) in tire axes, optional
        Enables the holding force of a braked wheel at rest (see :func:`holding_force`).
    antilock : bool
        False leaves the antilock branch out (exact when ``tp.eta_a`` is 0).
    alpha_acute : scalar, optional
        :func:`acute_slip_angle` of ``(cos_a, sin_a)`` when the caller has it already (it does not
        depend on the load, so a load iteration need not recompute it).
    """
    fz = fz_position / tp.n_tires  # per-tire load: the seed's F_z
    fz_pos_g = ops.max(fz, FZ_FLOOR_N) * tp.n_tires  # F_z (1 + IsDual), guarded
    inv_fz = 1.0 / fz_pos_g  # one division per evaluation; the margins below are multiplied by it

    # Attempted longitudinal force, with sign.fsx: throttle along the heading, brake against rolling.
    rolling_dir = ops.sign(cos_a)
    f_brake = attempted_force(tp, brake, tp.brake_mode, fz)
    f_throttle = attempted_force(tp, throttle, tp.throttle_mode, fz)
    fx_att = f_throttle - f_brake * rolling_dir
    # forces are compared on the scale of the tire's load: the smooth twin's width is eps * F_z (1 + IsDual)
    sign_fsx = ops.sign_in(fx_att, fz_pos_g)
    abs_fx_att = ops.abs_in(fx_att, fz_pos_g)

    fy_fiala, skid_lat = fiala_lateral(ops, tp, fz, sin_a)

    # Friction reduced by the (acute) slip angle, floored at |mu_s cos(alpha)|.
    abs_cos = ops.abs(cos_a)
    if alpha_acute is None:
        alpha_acute = acute_slip_angle(ops, cos_a, sin_a)
    mu_mod = ops.max(tp.mu_p * (1.0 - MU_SLIP_ANGLE_GAIN * alpha_acute), tp.mu_s * abs_cos)
    f_max = mu_mod * fz_pos_g

    # Rolling: slip S = (mu_x / mu_p) mu_slip and the rolloff of the lateral force.
    def rolloff_at(abs_fx: Any) -> Any:
        slip = abs_fx * inv_fz * (tp.mu_slip / tp.mu_p)
        return lerp_table(ops, slip, rolloff_slip, rolloff, nonnegative=True)

    fx_roll = fx_att
    fy_roll = fy_fiala * rolloff_at(abs_fx_att)

    # Locked (braking) or spinning (throttle): sliding friction opposing the sliding velocity.
    fx_lock = tp.mu_s * abs_cos * fz_pos_g * sign_fsx
    fy_lock = -tp.mu_s * sin_a * fz_pos_g

    # Antilock, only for a braking attempt (force against the rolling direction).
    if antilock:
        eta = tp.eta_a * ops.indicator(-fx_att * rolling_dir * inv_fz)
        fx_abs = fx_lock + (tp.mu_p - tp.mu_s) * abs_cos * fz_pos_g * sign_fsx * eta
        fy_abs = fy_lock + (fy_fiala * rolloff_at(ops.abs_in(fx_abs, fz_pos_g)) - fy_lock) * eta
    else:
        fx_abs, fy_abs = fx_lock, fy_lock

    # Locked or spinning when |F_x| >= F_max (a 100 % lock-up demand equals F_max at alpha = 0: the
    # ops' tie shift keeps that tie locked despite rounding, and in the smooth twin) and a force is
    # attempted at all.
    lock_margin = (abs_fx_att - f_max) * inv_fz + ops.tie
    locked = ops.indicator(lock_margin) * ops.positive(abs_fx_att)
    fx = fx_roll + (fx_abs - fx_roll) * locked
    fy = fy_roll + (fy_abs - fy_roll) * locked
    if gravity is not None:
        hx, hy = holding_force(ops, tp, fz_position, cos_a, sin_a, f_brake, gravity)
        fx, fy = fx + hx, fy + hy
    return TireForces(fx=fx, fy=fy, skid_lat=skid_lat, skid_long=locked)


def holding_force(
    ops: Exact, tp: TireParams, fz_position: Any, cos_a: Any, sin_a: Any, f_brake: Any,
    gravity: tuple[Any, Any, Any],
) -> tuple[Any, Any]:
    """Static friction of a braked wheel whose contact point is at rest (tire axes, N).

    The seed's forces follow the sliding velocity and vanish with it, which leaves a braked vehicle
    at rest on a slope with no tire force. A braked wheel at rest holds its weight share of gravity's
    in-plane pull, ``-(g_x, g_y) F_z / g_z``, up to ``min(F_brake, mu_s F_z)`` (with ``F_z`` and
    ``F_brake`` taken as at least 0). The weight
    ``1 - cos^2 - sin^2`` is 1 only at rest in the exact model (a bump of width eps in the smooth
    twin), so a moving wheel is never affected. Summed over four braked wheels the holding forces
    are exactly ``-m g_inplane``: a car parked on a grade loads its downhill axle.
    """
    gx, gy, gz = gravity
    at_rest = 1 - cos_a * cos_a - sin_a * sin_a
    # a load below 0 (a load loop's iterate) holds nothing, and the lock-up's attempted force, negative
    # with it, is taken as 0: the ratio below stays in [0, 1] whatever the iterate
    fz_plus = ops.max(fz_position, 0)
    demand_x, demand_y = (-gx / gz) * fz_plus, (-gy / gz) * fz_plus
    slope = ca.sqrt(gx * gx + gy * gy + 1e-30) / gz  # tan of the slope; the 1e-30 keeps AD finite on the level
    demand = slope * fz_plus
    available = ops.min(ops.max(f_brake, 0.0), tp.mu_s * fz_plus)
    scale = at_rest * ops.min(1.0, available / ops.max(demand, FZ_FLOOR_N * 1e-6))
    return demand_x * scale, demand_y * scale

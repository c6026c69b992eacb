"""The branching operators the physics is written with: exact (EDSVS) and smooth (for IPOPT).

The physics modules never call ``if_else``, ``fabs`` or ``sign`` directly; they take an ``ops`` object.
:data:`EXACT` reproduces the EDSVS branches. :class:`Smooth` is the twin used by the optimiser: every
branch, absolute value, sign and max is blended over a width ``eps`` (dimensionless, applied to
dimensionless margins), and ``Smooth(0)`` is not allowed: use :data:`EXACT`.

Every ``select`` takes a *margin* ``m``: the branch ``a`` is taken where ``m >= 0`` (exact), and the
smooth twin blends with ``0.5 (1 + tanh(m / eps))``. Margins are made dimensionless by the caller.
"""

from __future__ import annotations

from typing import Any

import casadi as ca


def sqrt0(z: Any) -> Any:
    """``sqrt(z)`` for ``z >= 0`` whose derivative at ``z = 0`` is 0 instead of ``inf``.

    The double-where pattern: the argument is guarded (1 where ``z <= 0``) as well as the result, so
    the branch not taken never has an infinite partial that a zero seed would turn into ``0 * inf =
    NaN`` in reverse mode. The value is ``sqrt(z)`` to the bit (``sqrt(0) = 0``).
    """
    positive = z > 0
    return ca.if_else(positive, ca.sqrt(ca.if_else(positive, z, 1.0)), 0.0)


def atan2_0(y: Any, x: Any) -> Any:
    """``atan2(y, x)``, 0 at the origin, with finite derivatives there (0) in both AD modes.

    ``atan2``'s partials ``x / (x^2 + y^2)`` are ``0 / 0`` at the origin; the arguments are guarded
    there (double where: ``atan2(0, 1) = 0``), so a zero seed never meets a NaN partial. "The origin"
    is where ``x^2 + y^2`` is 0 in floating point (``|(x, y)| < 1e-154``), the same test that keeps
    the partials finite; elsewhere the value is ``atan2``'s to the bit.
    """
    moving = x * x + y * y > 0
    return ca.atan2(ca.if_else(moving, y, 0.0), ca.if_else(moving, x, 1.0))


class Exact:
    """EDSVS's branches, exactly."""

    eps: Any = 0.0
    smooth = False
    tie: Any = 1e-12
    """Shift of a margin whose tie belongs to the ``a`` branch (100 % lock-up at zero slip locks)."""

    def abs(self, x: Any) -> Any:
        return ca.fabs(x)

    def sign(self, x: Any) -> Any:
        return ca.sign(x)

    def abs_in(self, x: Any, unit: Any) -> Any:
        """``|x|`` of a dimensional ``x``; the smooth twin blends over ``eps * unit`` (``unit > 0``)."""
        return ca.fabs(x)

    def sign_in(self, x: Any, unit: Any) -> Any:
        """``sign(x)`` of a dimensional ``x``; the smooth twin blends over ``eps * unit`` (``unit > 0``)."""
        return ca.sign(x)

    def max(self, a: Any, b: Any) -> Any:
        return ca.fmax(a, b)

    def min(self, a: Any, b: Any) -> Any:
        return ca.fmin(a, b)

    def select(self, margin: Any, a: Any, b: Any) -> Any:
        """``a`` where ``margin >= 0``, else ``b``."""
        return ca.if_else(margin >= 0, a, b)

    def indicator(self, margin: Any) -> Any:
        """1 where ``margin >= 0``, else 0."""
        return ca.if_else(margin >= 0, 1.0, 0.0)

    def positive(self, x: Any) -> Any:
        """1 where ``x > 0`` else 0, for ``x >= 0`` (exact only: the smooth twin returns 1)."""
        return ca.if_else(x > 0, 1.0, 0.0)

    def norm2(self, x: Any, y: Any) -> Any:
        """``sqrt(x^2 + y^2)``; its derivative at the origin is 0, not ``inf * 0`` (:func:`sqrt0`)."""
        return sqrt0(x * x + y * y)

    def direction(self, x: Any, y: Any) -> tuple[Any, Any]:
        """Unit vector ``(cos, sin)`` along ``(x, y)``; ``(0, 0)`` at the origin (no direction at rest).

        The norm is guarded in its argument (double where): at the origin it is 1 by a branch whose
        derivative is 0, so forward and reverse derivatives stay finite there.
        """
        n2 = x * x + y * y
        moving = n2 > 0
        n = ca.if_else(moving, ca.sqrt(ca.if_else(moving, n2, 1.0)), 1.0)
        return x / n, y / n

    def quadrant_angle(self, y: Any, x: Any) -> Any:
        """``atan2(y, x)`` for ``x, y >= 0`` (rad, 0 .. pi/2; 0 at the origin), as ``atan(y / x)``.

        The same angle to a rounding (the ratio's), at about half the cost of libm's ``atan2``. Where
        ``x < 1e-300`` the angle is pi/2 (``y > 0``) or 0 (the origin), by a branch of constants: the
        division's argument is guarded too (double where), so the branch not taken has a finite
        derivative and reverse mode gives no ``0 * inf``. The smooth twin keeps ``atan2``.
        """
        positive = x >= 1e-300
        ratio = y / ca.if_else(positive, x, 1.0)
        return ca.if_else(positive, ca.atan(ratio), ca.if_else(y > 0, 0.5 * ca.pi, 0.0))

    def full_angle(self, y: Any, x: Any, acute: Any) -> Any:
        """``atan2(y, x)`` over the full circle from ``acute = quadrant_angle(|y|, |x|)`` (rad), with no
        further transcendental call: ``acute`` or ``pi - acute`` (by the sign of ``x``), signed as ``y``."""
        return ca.copysign(ca.if_else(x >= 0, acute, ca.pi - acute), y)


class Smooth(Exact):
    """The smooth twin. ``eps`` is a float or a CasADi symbol (so a homotopy needs no rebuild)."""

    smooth = True

    def __init__(self, eps: Any) -> None:
        if isinstance(eps, (int, float)) and not eps > 0:
            raise ValueError(f"smoothing eps must be > 0, got {eps!r}; use ops.EXACT for the exact model")
        self.eps = eps
        self.tie = 3 * eps  # the blend is 0.9975 of the way to ``a`` at the tie

    def abs(self, x: Any) -> Any:
        # x^2 / sqrt(x^2 + eps^2): zero at zero (no offset, so max(a, a) = a), |x| - O(eps^2 / |x|) away
        return x * x / ca.sqrt(x * x + self.eps**2)

    def sign(self, x: Any) -> Any:
        return ca.tanh(x / self.eps)

    def abs_in(self, x: Any, unit: Any) -> Any:
        return self.abs(x / unit) * unit

    def sign_in(self, x: Any, unit: Any) -> Any:
        return self.sign(x / unit)

    def max(self, a: Any, b: Any) -> Any:
        return 0.5 * (a + b + self.abs(a - b))

    def min(self, a: Any, b: Any) -> Any:
        return 0.5 * (a + b - self.abs(a - b))

    def select(self, margin: Any, a: Any, b: Any) -> Any:
        w = self.indicator(margin)
        return b + (a - b) * w

    def indicator(self, margin: Any) -> Any:
        return 0.5 * (1.0 + ca.tanh(margin / self.eps))

    def positive(self, x: Any) -> Any:
        return 1.0

    def norm2(self, x: Any, y: Any) -> Any:
        return ca.sqrt(x * x + y * y + self.eps**2)

    def direction(self, x: Any, y: Any) -> tuple[Any, Any]:
        n = self.norm2(x, y)
        return x / n, y / n

    def quadrant_angle(self, y: Any, x: Any) -> Any:
        return atan2_0(y, x)

    def full_angle(self, y: Any, x: Any, acute: Any) -> Any:
        return atan2_0(y, x)


EXACT = Exact()

"""Linear interpolation in a table, as a pure expression (numbers or CasADi symbols).

Used for the tire's slip-vs-rolloff table and for driver tables indexed by distance. The table's
breakpoints and values may be symbols (entries of the parameter vector ``p``), so one built Function
serves every table of the same length.
"""

from __future__ import annotations

from typing import Any, Sequence

import casadi as ca

from .ops import Exact


def lerp_table(ops: Exact, x: Any, xs: Sequence[Any], ys: Sequence[Any], nonnegative: bool = False) -> Any:
    """Piecewise-linear ``y(x)`` through ``(xs[i], ys[i])``, the end values held beyond the table.

    Written as a sum of hinges, ``y0 + sum_i (k_i - k_{i-1}) max(x - xs[i], 0)`` with ``k_i`` the slope of
    segment ``i`` (``k_{-1} = k_{n-1} = 0``: the end values are held). It equals linear interpolation
    for strictly increasing ``xs``, needs no index search and costs one ``max`` per breakpoint.

    Parameters
    ----------
    ops : Exact
        Operator set (exact or smooth hinges).
    x : scalar or symbol
        Where to evaluate.
    xs, ys : sequences of equal length >= 1
        Breakpoints (strictly increasing) and values.
    nonnegative : bool
        ``x`` is never below ``xs[0]`` (a slip from an absolute value, with ``xs[0] = 0``): the first
        hinge is the straight line it equals there, so the smooth twin has no kink at the table's start.
    """
    if len(xs) != len(ys) or len(xs) == 0:
        raise ValueError(f"table needs equal, non-zero lengths, got {len(xs)} and {len(ys)}")
    slopes = [(ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)] + [0.0]
    y, k_prev = ys[0], 0.0
    for i, (xi, k) in enumerate(zip(xs, slopes)):
        y = y + (k - k_prev) * ((x - xi) if nonnegative and i == 0 else ops.max(x - xi, 0.0))
        k_prev = k
    return y


def lerp_column(ops: Exact, x: Any, xs: Any, ys: Any) -> Any:
    """:func:`lerp_table` through the ``n`` points of the columns ``xs`` and ``ys`` (CasADi symbols),
    built with vector operations: every hinge and slope is the same operation as in
    :func:`lerp_table`, and the hinges are summed in the same order, so the two round alike; only the
    graph is built in a handful of calls instead of about ten per point.
    """
    n = xs.numel()
    if ys.numel() != n or n == 0:
        raise ValueError(f"table needs equal, non-zero lengths, got {n} and {ys.numel()}")
    if n == 1:
        return ys[0]
    k = ca.diff(ys) / ca.diff(xs)
    dk = ca.vertcat(k[0], ca.diff(k), -k[k.numel() - 1])
    terms = dk * ops.max(x - xs, 0.0)
    y = ys[0]
    for i in range(n):
        y = y + terms[i]
    return y

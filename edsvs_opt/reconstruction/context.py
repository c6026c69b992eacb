"""What an evidence term may read of the motion: poses and states at given times, the end state, free
decisions; as CasADi expressions of the shooting nodes (:class:`NodeContext`) or as numbers from a
simulated run (:class:`RunContext`). A term's ``predict(ctx)`` is written once against this interface.

Both return columns (``n x 1`` expressions, or 1-D arrays), one entry per requested time.
"""

from __future__ import annotations

import math
from functools import lru_cache
from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np

from ..layout import STATES, WHEELS
from ..ops import EXACT, Smooth
from ..tables import lerp_column

IX = {f: STATES.index(f) for f in STATES.fields}

CASADI = SimpleNamespace(cos=ca.cos, sin=ca.sin, atan2=ca.atan2, sqrt=ca.sqrt, fmax=ca.fmax, fmin=ca.fmin,
                         vertcat=ca.vertcat)
"""Operators of a term's formulas in the NLP."""
NUMPY = SimpleNamespace(cos=np.cos, sin=np.sin, atan2=np.arctan2, sqrt=np.sqrt, fmax=np.fmax, fmin=np.fmin,
                        vertcat=lambda *a: np.concatenate([np.atleast_1d(np.asarray(x, dtype=float)) for x in a]))
"""The same operators on numbers."""

FREE_TIME_WIDTH = 0.1
"""Width of the rounded hinges of a smooth interpolation at a free time, as a share of the interval."""

QUANTITIES = ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps", "speed_mps", "ax_mps2", "ay_mps2",
              "steering_wheel_rad")
"""What :meth:`value` may be asked for: a state, the speed ``hypot(u, v)``, the accelerations in vehicle
axes ``du/dt - r v`` and ``dv/dt + r u`` (SAE: forward, right), the steering-wheel angle (road-wheel
steer times the steer ratio)."""


SPEED_FLOOR_MPS = 1e-3
"""Added in quadrature to a wheel's ground speed in a mark's length, so that its derivative stays
finite at rest (a bias of at most this speed times the time at rest)."""


def point_speed(m: Any, u: Any, v: Any, r: Any, offset: tuple[float, float]) -> Any:
    """Ground speed of a point fixed on the body (``offset``: forward, right of the CG, m), with
    :data:`SPEED_FLOOR_MPS`: ``|(u - r b, v + r a)|``."""
    a, b = offset
    return m.sqrt((u - r * b) ** 2 + (v + r * a) ** 2 + SPEED_FLOOR_MPS**2)


def cumulative_trapezoid(values: ca.SX, dt: float) -> list:
    """Running integral of the column ``values`` sampled every ``dt`` (trapezoids), from 0."""
    steps = 0.5 * dt * (values[:-1] + values[1:])
    out = [0.0 * values[0]]
    for k in range(values.numel() - 1):
        out.append(out[-1] + steps[k])
    return out


@lru_cache(maxsize=None)
def _length_function(i0: int, n: int, dt: float, offset: tuple[float, float], marked: bool) -> ca.Function:
    """``length(F, u, v, r, lo, hi)``: the integral from ``lo`` to ``hi`` of the flag (or one minus
    it) times the ground speed of the body point ``offset``, all sampled at the ``n`` sub-steps from
    number ``i0`` (an SX Function: the NLP calls it, CasADi differentiates it cheaply)."""
    F, u, v, r = (ca.SX.sym(k, n) for k in ("F", "u", "v", "r"))
    lo, hi = ca.SX.sym("lo"), ca.SX.sym("hi")
    g = (F if marked else 1 - F) * point_speed(ca, u, v, r, offset)
    C = ca.vertcat(*cumulative_trapezoid(g, dt))
    t = ca.DM((i0 + np.arange(n)) * dt)
    ops = Smooth(FREE_TIME_WIDTH * dt)
    return ca.Function("mark_length", [F, u, v, r, lo, hi], [lerp_column(ops, hi, t, C) - lerp_column(ops, lo, t, C)],
                       ["F", "u", "v", "r", "lo", "hi"], ["length"])


@lru_cache(maxsize=None)
def _lerp_function(n: int, width: float) -> ca.Function:
    """``lerp(t, at, vals)``: :func:`~edsvs_opt.tables.lerp_table` through ``n`` points, its hinges
    rounded over ``width`` (s; 0: exact), as one SX Function. The NLP calls it once per free time,
    where the same sum of hinges written in MX would add about ten graph nodes per grid point."""
    t, at, vals = ca.SX.sym("t"), ca.SX.sym("at", n), ca.SX.sym("vals", n)
    y = lerp_column(Smooth(width) if width > 0 else EXACT, t, at, vals)
    return ca.Function("lerp", [t, at, vals], [y], ["t", "at", "vals"], ["y"])


def node_rates(m: Any, row: Any, h: float, n: int) -> list:
    """Time derivatives at ``n`` equally spaced nodes (step ``h``): central differences inside, one-sided
    (second order) at the ends."""
    if n < 3:
        d = (row[1] - row[0]) / h
        return [d] * n
    out = [(-3 * row[0] + 4 * row[1] - row[2]) / (2 * h)]
    out += [(row[k + 1] - row[k - 1]) / (2 * h) for k in range(1, n - 1)]
    out.append((3 * row[n - 1] - 4 * row[n - 2] + row[n - 3]) / (2 * h))
    return out


def interp_matrix(grid: np.ndarray, times: np.ndarray) -> ca.DM:
    """Sparse (len(grid) x len(times)) matrix of linear-interpolation weights: two per column.

    It must be sparse: a dense one makes every residual depend on every state and the NLP's
    derivatives lose all their structure.
    """
    rows, cols, vals = [], [], []
    for j, t in enumerate(times):
        k = int(np.clip(np.searchsorted(grid, t, side="right") - 1, 0, len(grid) - 2))
        lam = (t - grid[k]) / (grid[k + 1] - grid[k])
        rows += [k, k + 1]
        cols += [j, j]
        vals += [1 - lam, lam]
    return ca.DM(ca.Sparsity.triplet(len(grid), len(times), rows, cols), vals)


def hermite_matrices(nodes: np.ndarray, times: np.ndarray) -> tuple[ca.DM, ca.DM]:
    """Sparse weights of cubic Hermite interpolation between nodes: ``p(t) = P Wv + Pdot Wd``.

    With node values and node time-derivatives the error is of fourth order in the interval, so the
    observations depend on the node states only (not on the shooting interval's insides), which
    keeps the objective's derivatives cheap.
    """
    rows, cols, wv, wd = [], [], [], []
    for j, t in enumerate(times):
        k = int(np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, len(nodes) - 2))
        h = nodes[k + 1] - nodes[k]
        s = (t - nodes[k]) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        rows += [k, k + 1]
        cols += [j, j]
        wv += [h00, h01]
        wd += [h10 * h, h11 * h]
    sp = ca.Sparsity.triplet(len(nodes), len(times), rows, cols)
    return ca.DM(sp, wv), ca.DM(sp, wd)


class NodeContext:
    """The NLP's view of the motion: the node states ``X`` (``NX x N+1``) at ``nodes`` (s), and the
    terms' free decisions by name.

    Poses between nodes are cubic Hermite in the node poses and their rates (fourth order); other
    quantities are linear between nodes. At a free (symbolic) time, every quantity is linear between
    nodes (a sum of hinges over the grid, :func:`~edsvs_opt.tables.lerp_table`).
    """

    m = CASADI

    def __init__(self, X: Any, nodes: np.ndarray, decisions: dict[str, Any], steer: Any = None,
                 steer_ratio: float = 1.0, flags: dict[str, tuple[Any, list[int]]] | None = None,
                 substep_s: float | None = None) -> None:
        self.X, self.nodes, self._decisions = X, np.asarray(nodes, dtype=float), decisions
        self.horizon_s = float(self.nodes[-1])
        self._steer, self._ratio = steer, steer_ratio  # road-wheel steer at the nodes (a row)
        self._flags, self._dt = flags or {}, substep_s  # by wheel: a row of mark flags, their sub-step numbers
        psi, u, v = X[IX["psi_rad"], :], X[IX["u_mps"], :], X[IX["v_mps"], :]
        self._pose = ca.vertcat(X[IX["x_m"], :], X[IX["y_m"], :], psi)
        self._pose_dot = ca.vertcat(u * ca.cos(psi) - v * ca.sin(psi), u * ca.sin(psi) + v * ca.cos(psi),
                                    X[IX["r_radps"], :])
        self._speed = ca.sqrt(u**2 + v**2)

    def _row(self, q: str) -> Any:
        if q == "speed_mps":
            return self._speed
        if q in ("ax_mps2", "ay_mps2"):
            n, h = len(self.nodes), float(self.nodes[1] - self.nodes[0])
            u, v, r = (self.X[IX[f], :] for f in ("u_mps", "v_mps", "r_radps"))
            d = ca.horzcat(*node_rates(ca, u if q == "ax_mps2" else v, h, n))
            return d - r * v if q == "ax_mps2" else d + r * u
        if q == "steering_wheel_rad":
            return self._steer * self._ratio
        return self.X[IX[q], :]

    def pose(self, times: np.ndarray) -> tuple[Any, Any, Any]:
        """CG position and heading at fixed ``times`` (columns)."""
        Wv, Wd = hermite_matrices(self.nodes, np.asarray(times, dtype=float))
        P = ca.mtimes(self._pose, Wv) + ca.mtimes(self._pose_dot, Wd)
        return P[0, :].T, P[1, :].T, P[2, :].T

    def value(self, q: str, times: np.ndarray) -> Any:
        """Quantity ``q`` (:data:`QUANTITIES`) at fixed ``times``, linear between nodes."""
        return ca.mtimes(self._row(q), interp_matrix(self.nodes, np.asarray(times, dtype=float))).T

    def value_at(self, q: str, times: Any, smooth: bool = False,
                 windows: list[tuple[int, int]] | None = None, before_s: float = 0.0) -> Any:
        """Quantity ``q`` at free (symbolic) ``times`` (a column), linear between nodes; with ``smooth``
        the hinges at the nodes are rounded over :data:`FREE_TIME_WIDTH` of an interval (C-infinity in
        the time, so a free time crossing a node keeps a continuous gradient). ``windows[i] = (k0, k1)``
        restricts time ``i`` to the nodes ``k0..k1`` (its bounds must keep it there): each residual then
        depends on a few nodes, not on all. Down to ``before_s`` before the start, ``q`` continues the
        first interval's line (a node at ``-before_s``)."""
        row = self._row(q)
        h = float(self.nodes[1] - self.nodes[0])
        width = FREE_TIME_WIDTH * h if smooth else 0.0
        out = []
        for i in range(times.numel()):
            k0, k1 = windows[i] if windows is not None else (0, len(self.nodes) - 1)
            at, vals = self.nodes[k0:k1 + 1], row[0, k0:k1 + 1].T
            if k0 == 0 and before_s > 0:
                at, vals = np.r_[-before_s, at], ca.vertcat(row[0] - before_s / h * (row[1] - row[0]), vals)
            out.append(_lerp_function(len(at), width)(times[i], at, vals))
        return ca.vertcat(*out)

    def mark_length(self, wheel: str, offset: tuple[float, float], lo: Any, hi: Any, window: tuple[float, float],
                    marked: bool = True) -> Any:
        """Ground length (m) the wheel at ``offset`` travels between the times ``lo`` and ``hi`` (free
        scalars, within ``window``, s) with its mark flag on (``marked``) or off: the integral of the
        flag times its ground speed over the sub-steps in ``window`` (the states linear between nodes),
        linear in a limit between sub-steps (rounded hinges, :data:`FREE_TIME_WIDTH` of a sub-step).
        The transcription gives the flags of the sub-steps the terms'
        :meth:`~.evidence.Term.flag_spans` name."""
        dt = self._dt
        n_sub = int(round(self.horizon_s / dt))
        i0, i1 = max(0, int(np.floor(window[0] / dt + 1e-9))), min(n_sub - 1, int(np.ceil(window[1] / dt - 1e-9)))
        row, cols = self._flags[wheel]
        p0 = cols.index(i0) if i0 in cols else -1
        if p0 < 0 or p0 + i1 - i0 >= len(cols) or cols[p0 + i1 - i0] != i1:
            raise RuntimeError(f"mark flags of {wheel} at sub-steps {i0}..{i1} were not requested (flag_spans)")
        t = np.arange(i0, i1 + 1) * dt
        u, v, r = (self.value(q, t) for q in ("u_mps", "v_mps", "r_radps"))
        F = row[p0:p0 + i1 - i0 + 1].T
        f = _length_function(i0, i1 - i0 + 1, dt, tuple(offset), marked)
        return f(F, u, v, r, lo, hi)

    def start_flag(self, wheel: str) -> Any:
        """The wheel's mark flag at t = 0 (0 where the terms asked for no flag there)."""
        row, cols = self._flags.get(wheel, (None, []))
        return row[cols.index(0)] if 0 in cols else 0.0

    def end(self, q: str) -> Any:
        """Quantity ``q`` at the horizon's end."""
        xe = self.X[:, -1]
        return ca.sqrt(xe[IX["u_mps"]] ** 2 + xe[IX["v_mps"]] ** 2) if q == "speed_mps" else xe[IX[q]]

    def decision(self, name: str) -> Any:
        return self._decisions[name]


class RunContext:
    """A simulated (or fitted) motion as numbers: states sampled at ``time_s``, held beyond its end
    (a run that halted at rest stays there), and the decisions' values by name."""

    m = NUMPY

    def __init__(self, time_s: np.ndarray, states: dict[str, np.ndarray], decisions: dict[str, float],
                 horizon_s: float, steer: np.ndarray | None = None, steer_ratio: float = 1.0,
                 flags: dict[str, np.ndarray] | None = None) -> None:
        self.t, self.states, self._decisions, self.horizon_s = np.asarray(time_s, dtype=float), states, decisions, \
            horizon_s
        self._steer, self._ratio = steer, steer_ratio  # road-wheel steer at time_s, if known
        self.flags = flags  # the mark flags at time_s by wheel, if known
        self.memo: dict[Any, Any] = {}  # values of the motion alone (a mark's nearest path points), by key

    @classmethod
    def of_run(cls, run: Any, decisions: dict[str, float], horizon_s: float) -> "RunContext":
        """From a :class:`~edsvs_opt.results.SimulationResult`."""
        return cls(run.time_s, {f: run.state(f) for f in IX}, decisions, horizon_s, run.input("steer_rad"),
                   run.problem.vehicle.steer_ratio, mark_flags(run))

    def with_decisions(self, decisions: dict[str, float]) -> "RunContext":
        """The same motion (and :attr:`memo`) with the decisions' values ``decisions``."""
        out = RunContext(self.t, self.states, decisions, self.horizon_s, self._steer, self._ratio, self.flags)
        out.memo = self.memo
        return out

    def moved(self, turn_rad: float, shift_m: tuple[float, float]) -> "RunContext":
        """The motion moved rigidly in the road plane: turned by ``turn_rad`` about its start position,
        then shifted by ``shift_m`` (x, y). On a level road this is the run from the moved start."""
        x, y = self.states["x_m"], self.states["y_m"]
        xm, ym = rigid_motion(x, y, (float(x[0]), float(y[0])), turn_rad, shift_m)
        states = dict(self.states, x_m=xm, y_m=ym, psi_rad=self.states["psi_rad"] + turn_rad)
        return RunContext(self.t, states, self._decisions, self.horizon_s, self._steer, self._ratio, self.flags)

    def _at(self, q: str, times: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        if q == "speed_mps":
            return np.hypot(self._at("u_mps", times), self._at("v_mps", times))
        if q in ("ax_mps2", "ay_mps2"):
            u, v, r = (self.states[f] for f in ("u_mps", "v_mps", "r_radps"))
            a = np.gradient(u, self.t) - r * v if q == "ax_mps2" else np.gradient(v, self.t) + r * u
            return np.interp(times, self.t, a)
        if q == "steering_wheel_rad":
            if self._steer is None:
                return np.full(times.shape, np.nan)
            return np.interp(times, self.t, self._steer) * self._ratio
        return np.interp(times, self.t, self.states[q])

    def pose(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._at("x_m", times), self._at("y_m", times), self._at("psi_rad", times)

    def value(self, q: str, times: np.ndarray) -> np.ndarray:
        return self._at(q, times)

    def value_at(self, q: str, times: np.ndarray, smooth: bool = False,
                 windows: list[tuple[int, int]] | None = None, before_s: float = 0.0) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        out = self._at(q, times)
        if before_s > 0 and len(self.t) > 1:  # before the start: the first sample interval's line
            slope = (self._at(q, self.t[1:2])[0] - self._at(q, self.t[:1])[0]) / (self.t[1] - self.t[0])
            out = out + np.minimum(np.maximum(times, -before_s), 0.0) * slope
        return out

    def mark_length(self, wheel: str, offset: tuple[float, float], lo: float, hi: float,
                    window: tuple[float, float], marked: bool = True) -> float:
        """As :meth:`NodeContext.mark_length`, on the run's samples (the run held at its end)."""
        if self.flags is None:
            raise RuntimeError("this motion has no mark flags (a guessed motion, not a run)")
        window = (max(window[0], 0.0), min(window[1], self.horizon_s))  # as the NLP's sub-step grid
        t = np.union1d(self.t[(self.t > window[0]) & (self.t < window[1])], window)
        u, v, r = (self._at(q, t) for q in ("u_mps", "v_mps", "r_radps"))
        f = np.interp(t, self.t, self.flags[wheel])
        g = (f if marked else 1 - f) * point_speed(NUMPY, u, v, r, offset)
        C = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (g[1:] + g[:-1]))])
        lo, hi = (float(np.clip(x, window[0], window[1])) for x in (lo, hi))
        return float(np.interp(hi, t, C) - np.interp(lo, t, C))

    def start_flag(self, wheel: str) -> float:
        return float(np.interp(0.0, self.t, self.flags[wheel])) if self.flags is not None else 0.0

    def end(self, q: str) -> float:
        return float(self._at(q, np.array([self.horizon_s]))[0])

    def decision(self, name: str) -> float:
        return self._decisions[name]


def rigid_motion(x: Any, y: Any, about: tuple[float, float], turn_rad: float, shift_m: tuple[float, float],
                 back: bool = False) -> tuple[Any, Any]:
    """Road-plane points ``(x, y)`` (m) turned by ``turn_rad`` about ``about`` and then shifted by
    ``shift_m``; with ``back``, points of the moved place taken back (the inverse motion)."""
    x0, y0 = about
    c, s = math.cos(turn_rad), math.sin(turn_rad)
    if back:
        dx, dy = x - x0 - shift_m[0], y - y0 - shift_m[1]
        return x0 + c * dx + s * dy, y0 - s * dx + c * dy
    return x0 + shift_m[0] + c * (x - x0) - s * (y - y0), y0 + shift_m[1] + s * (x - x0) + c * (y - y0)


def mark_flags(run: Any) -> dict[str, np.ndarray]:
    """A simulation result's mark flags (0 or 1 in the exact model) by wheel."""
    return {w: np.asarray(run.output(f"mark_{w}"), dtype=float) for w in WHEELS}

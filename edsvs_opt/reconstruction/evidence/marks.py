"""Surveyed tire marks: skid and yaw marks as polylines of ground points, no times (``[[evidence.marks]]``).

A mark is the ground path of one wheel while it left a mark. Each survey point ``j`` gets a free
*path time* ``t_j`` (a decision of the NLP, in ``[0, horizon]``): the residual is the distance from
the point to where that wheel was at ``t_j``, ``(wheel(t_j) - p_j) / sigma`` in x and y. This is the
smooth form of "the distance from the point to the wheel's path": no minimum over path points, and
the fitted ``t_j`` say when the wheel passed each point (the first and last: when the mark began and
ended). Poses at a free time are linear between the shooting nodes; with the ends as evidence, down
to :data:`ENDS_WINDOW_S` before the motion's start they continue the first interval's line, so a
first point behind where the motion starts is fitted there (and its unmarked ground before the start
counts against the ends).

Which wheel left the mark may be known (``wheel = "lf"``), known by axle (``"any front"``,
``"any rear"``) or unknown (``"unknown"``): then the wheel whose guessed path lies closest to the
mark is chosen before the solve (:meth:`TireMark.resolved`) and reported.

The mark's surveyed start and end are where the wheel began and stopped marking (``ends``, on by
default): the smooth twin's mark flag of the wheel, an output of the shooting interval at every
sub-step, enters three residuals of ground length (:attr:`TireMark.ends`), through
``ctx.mark_length``.

A yaw mark (``kind = "yaw"``) also gets the practitioners' check: the critical-speed estimate
``v = sqrt(mu g R)`` from the mark's chord and middle ordinate
(:func:`~edsvs_opt.critical_speed.yaw_mark_estimate`), reported next to the reconstructed speed at
the mark's start.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ...errors import InputError
from ...layout import WHEELS
from ...schema import CsvTable, Section, made, sigma_value
from ...units import shown
from ..context import point_speed
from ..uncertainty import Z95
from .base import Decision, Observation, Term, body_point, check_sigma, column_array
WHEEL_CHOICES = {**{w: (w,) for w in WHEELS}, "any front": ("lf", "rf"), "any rear": ("lr", "rr"),
                 "unknown": WHEELS}
"""``wheel`` values and the wheels each allows."""
MARK_KINDS = ("skid", "yaw")
ENDS_WINDOW_S = 0.5
"""How long before a mark's surveyed start and after its end a model mark counts against the survey, s;
also how far before the motion's start a path time may lie."""
JOINT_MARKS = 6
"""Up to this many marks have their wheels chosen jointly (:meth:`TireMark.resolved_together`)."""
OVERLAP_S = 0.1
"""Two marks whose guessed times overlap by more than this, s, were left by two wheels."""


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return min(a[1], b[1]) - max(a[0], b[0]) > OVERLAP_S


WINDOW_S = 0.25
"""A survey point's path time is sought within this time either side of its guessed time (and its
residual depends on the shooting nodes there only, which keeps the NLP's derivatives sparse: the skid
twin solves in a tenth of the time of windows over the whole horizon). A solution at a window's edge
moves the windows there and solves again (``solve.WINDOW_MOVES``)."""


def nearest_on_polyline(t: np.ndarray, x: np.ndarray, y: np.ndarray, px: np.ndarray, py: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Per point ``(px, py)``, the time of the nearest point of the polyline ``(t, x, y)`` and the
    distance to it, m: the point projected on the segments either side of its nearest vertex
    (continuous in the motion, unlike the vertex). The nearest vertex from ``|p|^2 - 2 p.v + |v|^2``
    about the points' centre (one matrix product)."""
    cx, cy = float(np.mean(px)), float(np.mean(py))
    V = np.stack([x - cx, y - cy])
    d2 = np.stack([px - cx, py - cy], axis=1) @ V
    d2 *= -2.0
    d2 += (V * V).sum(axis=0)
    k = np.argmin(d2, axis=1)
    best_t, best_d = t[k], np.hypot(x[k] - px, y[k] - py)
    for a in (np.maximum(k - 1, 0), np.minimum(k, len(t) - 2)):  # the segments either side of vertex k
        ex, ey = x[a + 1] - x[a], y[a + 1] - y[a]
        L2 = np.maximum(ex * ex + ey * ey, 1e-18)
        f = np.clip(((px - x[a]) * ex + (py - y[a]) * ey) / L2, 0.0, 1.0)
        d = np.hypot(x[a] + f * ex - px, y[a] + f * ey - py)
        closer = d < best_d
        best_t = np.where(closer, t[a] + f * (t[a + 1] - t[a]), best_t)
        best_d = np.where(closer, d, best_d)
    return best_t, best_d


@dataclass(frozen=True)
class TireMark(Term):
    """A surveyed tire mark.

    Parameters
    ----------
    x_m, y_m : array
        Survey points in the road plane, m, in order along the mark (from where it begins).
    sigma_m : float
        Standard deviation of each point's x and y, m.
    wheel : str
        One of :data:`WHEEL_CHOICES`.
    mark_kind : {'skid', 'yaw'}
        ``kind`` in the file.
    label : str
        The mark's name in reports and channel names (``mark1``, ...).
    ends : bool
        The surveyed start and end are where the wheel began and stopped leaving a mark (``ends`` in the
        file; false for a mark surveyed in part): three residuals of length, m, each of sigma
        ``sigma_ends_m``: the ground the wheel covered with its mark flag on in the
        :data:`ENDS_WINDOW_S` before the first survey point, with it off between the first and last
        point, and with it on in the :data:`ENDS_WINDOW_S` after the last (zero at rest). Where the
        first point lies behind the motion's start, the ground between counts with the start's flag:
        its marked share off the first length, its unmarked share on the second.
    sigma_ends_m : float
        ``sigma_ends`` in the file: how sharply the survey places the mark's ends (a skid mark begins
        faint), m.
    wheel_offset_m : (float, float) or None
        The chosen wheel's centre (forward, right of the CG), m; set by :meth:`resolved`.
    chosen_wheel : str or None
    windows : tuple of (int, int) or None
        Per survey point, the shooting nodes its path time may lie between (:data:`WINDOW_S` either side
        of the guessed time); set by :meth:`resolved`.
    after_mark, before_mark : str or None
        The path-time decisions of the last survey point of the mark the same wheel left just before
        this one and of the first point of the one it left just after (a broken mark), set by
        :meth:`resolved_together`: the ends' windows stop there, so the gap between two marks counts
        as unmarked and neither mark's end counts the other mark's ground.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    sigma_m: float = 0.05
    wheel: str = "unknown"
    mark_kind: str = "skid"
    label: str = "mark1"
    wheel_offset_m: tuple[float, float] | None = None
    chosen_wheel: str | None = None
    windows: tuple[tuple[int, int], ...] | None = None
    interval_s: float = 0.0  # the shooting interval the windows count in, s
    ends: bool = True
    sigma_ends_m: float = 0.5
    after_mark: str | None = None
    before_mark: str | None = None

    kind: ClassVar[str] = "marks"
    positional: ClassVar[bool] = True

    def __post_init__(self) -> None:
        name = f"evidence.marks ({self.label})"
        object.__setattr__(self, "x_m", column_array(self.x_m, f"{name}.x"))
        object.__setattr__(self, "y_m", column_array(self.y_m, f"{name}.y"))
        if len(self.x_m) != len(self.y_m):
            raise InputError(f"{name}: {len(self.x_m)} x values for {len(self.y_m)} y values", field=name)
        if len(self.x_m) < 2:
            raise InputError(f"{name}: {len(self.x_m)} survey point(s); expected at least 2 (its start and end)",
                             field=name)
        bad = ~(np.isfinite(self.x_m) & np.isfinite(self.y_m))
        if bad.any():
            raise InputError(f"{name}: survey point {int(np.flatnonzero(bad)[0])} is not finite; every point needs "
                             f"x and y", field=name)
        check_sigma(self.sigma_m, f"{name}.sigma")
        check_sigma(self.sigma_ends_m, f"{name}.sigma_ends")
        if self.wheel not in WHEEL_CHOICES:
            raise InputError(f"{name}.wheel = {self.wheel!r}: expected one of {', '.join(map(repr, WHEEL_CHOICES))}",
                             field=f"{name}.wheel")
        if self.mark_kind not in MARK_KINDS:
            raise InputError(f"{name}.kind = {self.mark_kind!r}: expected one of {', '.join(MARK_KINDS)}",
                             field=f"{name}.kind")

    @property
    def n(self) -> int:
        return len(self.x_m)

    def _times(self) -> list[str]:
        return [f"{self.label}_t{j}" for j in range(self.n)]

    @classmethod
    def resolved_together(cls, terms: list[Term], vehicle: Any, guess: Any, nodes: np.ndarray) -> list[Term]:
        """The marks with their wheels chosen as one set: among the allowed wheels of each, the choice
        whose paths in ``guess`` pass closest to the survey points (sum of the marks' mean squared
        distances), two marks on one wheel only where they were not left at the same time (a broken
        mark); more than :data:`JOINT_MARKS` marks are chosen one by one."""
        marks = [t for t in terms if isinstance(t, TireMark)]
        options = [WHEEL_CHOICES[m.wheel] for m in marks]
        fit = {}
        for m, ws in zip(marks, options):
            for w in ws:
                t, d = m._nearest(tuple(float(v) for v in vehicle.wheel_position_m(w)), guess)
                fit[m.label, w] = (float(np.mean(d**2)), float(t.min()), float(t.max()))
        best = [min(ws, key=lambda w: fit[m.label, w][0]) for m, ws in zip(marks, options)]
        if 1 < len(marks) <= JOINT_MARKS:
            cost = math.inf
            for choice in itertools.product(*options):
                if any(a == b and _overlap(fit[m.label, a][1:], fit[n.label, b][1:])
                       for (m, a), (n, b) in itertools.combinations(zip(marks, choice), 2)):
                    continue
                c = sum(fit[m.label, w][0] for m, w in zip(marks, choice))
                if c < cost:
                    best, cost = list(choice), c
        out = [m.resolved(vehicle, guess, nodes, w) for m, w in zip(marks, best)]
        return _linked(out, [fit[m.label, w][1] for m, w in zip(marks, best)])

    def resolved(self, vehicle: Any, guess: Any, nodes: np.ndarray, wheel: str | None = None) -> "TireMark":
        """This mark with its wheel chosen (``wheel`` where given, else the stated one, else among the
        allowed wheels the one whose path in ``guess``, a :class:`~..context.RunContext`, passes closest
        to the survey points, RMS) and each point's window of shooting nodes around its guessed time."""
        wheels = WHEEL_CHOICES[self.wheel]
        if wheel is not None:
            w = wheel
        elif len(wheels) == 1:
            w = wheels[0]
        else:
            w = min(wheels, key=lambda k: self._rms_to_path(vehicle.wheel_position_m(k), guess))
        offset = tuple(float(v) for v in vehicle.wheel_position_m(w))
        t, _ = self._nearest(offset, guess)
        h = float(nodes[1] - nodes[0])
        half = max(3, int(math.ceil(WINDOW_S / h))) if math.isfinite(WINDOW_S) else len(nodes)
        k = np.clip(np.round(t / h).astype(int), 0, len(nodes) - 1)
        windows = tuple((int(max(0, kk - half)), int(min(len(nodes) - 1, kk + half))) for kk in k)
        return replace(self, wheel_offset_m=offset, chosen_wheel=w, windows=windows, interval_s=h)

    def _path(self, offset: tuple[float, float], ctx: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.linspace(0.0, ctx.horizon_s, 801)
        x, y = body_point(ctx.m, *ctx.pose(t), offset)
        return t, x, y

    def _nearest(self, offset: tuple[float, float], ctx: Any) -> tuple[np.ndarray, np.ndarray]:
        """Per survey point, the path time of the wheel's nearest path point and the distance to it, m
        (:func:`nearest_on_polyline` of the wheel's path), kept in a numeric context's ``memo``."""
        memo = getattr(ctx, "memo", None)
        key = ("nearest", offset, np.asarray(self.x_m, dtype=float).tobytes(), np.asarray(self.y_m, dtype=float).tobytes())
        if memo is not None and key in memo:
            return memo[key]
        out = nearest_on_polyline(*self._path(offset, ctx), self.x_m, self.y_m)
        if memo is not None:
            memo[key] = out
        return out

    def _rms_to_path(self, offset: tuple[float, float], ctx: Any) -> float:
        return float(np.sqrt(np.mean(self._nearest(offset, ctx)[1] ** 2)))

    def _offset(self) -> tuple[float, float]:
        if self.wheel_offset_m is None:
            raise RuntimeError(f"mark {self.label}: wheel not resolved (TireMark.resolved)")
        return self.wheel_offset_m

    def observations(self, settings: Any) -> list[Observation]:
        t = np.full(self.n, np.nan)  # no times: the fitted path times are decisions
        s = np.full(self.n, self.sigma_m)
        out = [Observation(f"{self.label}_x", t, self.x_m, s, "m"), Observation(f"{self.label}_y", t, self.y_m, s, "m")]
        if self.ends:
            out.append(Observation(f"{self.label}_ends", np.full(3, np.nan), np.zeros(3), np.full(3, self.sigma_ends_m),
                                   "m", lifted=True))
        return out

    def _ends_windows(self, horizon_s: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where the first and the last survey point's path times may lie, s (their windows once
        :meth:`resolved`, else the horizon)."""
        if self.windows is None:
            return (0.0, horizon_s), (0.0, horizon_s)
        h = self.interval_s
        return (self.windows[0][0] * h, self.windows[0][1] * h), (self.windows[-1][0] * h, self.windows[-1][1] * h)

    def flag_spans(self, settings: Any) -> list[tuple[str, float, float]]:
        if not self.ends:
            return []
        (a, _), (_, b) = self._ends_windows(settings.horizon_s)
        return [(self._wheel(), max(0.0, a - ENDS_WINDOW_S), min(settings.horizon_s, b + ENDS_WINDOW_S))]

    def _wheel(self) -> str:
        if self.chosen_wheel is None:
            raise RuntimeError(f"mark {self.label}: wheel not resolved (TireMark.resolved)")
        return self.chosen_wheel

    def _ends(self, ctx: Any) -> Any:
        """The three lengths of :attr:`ends` on ``ctx``, m."""
        (a0, b0), (a1, b1) = self._ends_windows(ctx.horizon_s)
        names = self._times()
        t0, t1 = ctx.decision(names[0]), ctx.decision(names[-1])
        w, off, W = self._wheel(), self._offset(), ENDS_WINDOW_S
        # a first point behind the motion's start: the ground from it to the start, its flag the start's
        # (as the pose continues the first interval), marked ground against the survey's start, the rest
        # unmarked within the mark; so each length is smooth where the path time crosses 0
        lo, hi = t0 - W, t1 + W  # as far as the wheel's mark before and after this one, if any
        if self.after_mark is not None:
            lo = ctx.m.fmax(lo, ctx.decision(self.after_mark))
        if self.before_mark is not None:
            hi = ctx.m.fmin(hi, ctx.decision(self.before_mark))
        first = ctx.mark_length(w, off, lo, t0, (a0 - W, b0))
        within = ctx.mark_length(w, off, t0, t1, (a0, b1), marked=False)
        if a0 <= 0.0:  # the first path time may lie before the start (its window begins there)
            u, v, r = (ctx.value(q, np.zeros(1))[0] for q in ("u_mps", "v_mps", "r_radps"))
            before, f0 = ctx.m.fmax(-t0, 0.0) * point_speed(ctx.m, u, v, r, off), ctx.start_flag(w)
            first, within = first - f0 * before, within + (1 - f0) * before
        return ctx.m.vertcat(first, within, ctx.mark_length(w, off, t1, hi, (a1, b1 + W)))

    def decisions(self, settings: Any) -> list[Decision]:
        T = settings.horizon_s
        nodes = np.linspace(0.0, T, settings.intervals + 1)
        windows = self.windows or ((0, settings.intervals),) * self.n
        before = ENDS_WINDOW_S if self.ends else 0.0  # without the ends nothing weighs a time before the start
        return [Decision(name, float(nodes[k0]) if k0 > 0 else -before, float(nodes[k1]),
                         float(0.5 * (nodes[k0] + nodes[k1])), kind="time", scale=max(T, 1e-3), reported=False)
                for name, (k0, k1) in zip(self._times(), windows)]

    def starts(self, ctx: Any) -> dict[str, float]:
        """Start values of the path times from a guessed motion: the time of the nearest path point."""
        t, _ = self._nearest(self._offset(), ctx)
        t = np.maximum.accumulate(t)  # in order along the mark (the NLP clips them into their windows)
        return dict(zip(self._times(), map(float, t)))

    def at_window_edge(self, values: dict[str, float]) -> bool:
        if self.windows is None:
            return False
        last = max(k1 for _, k1 in self.windows)
        for name, (k0, k1) in zip(self._times(), self.windows):
            t, h = values[name], self.interval_s
            if (k0 > 0 and abs(t - k0 * h) < 1e-6) or (k1 < last and abs(t - k1 * h) < 1e-6):
                return True
        return False

    def predict(self, ctx: Any) -> dict[str, Any]:
        tj = ctx.m.vertcat(*[ctx.decision(k) for k in self._times()])
        w = list(self.windows) if self.windows is not None else None
        x, y = body_point(ctx.m, *(ctx.value_at(q, tj, smooth=True, windows=w, before_s=ENDS_WINDOW_S)
                                   for q in ("x_m", "y_m", "psi_rad")), self._offset())
        out = {f"{self.label}_x": x, f"{self.label}_y": y}
        if self.ends:
            out[f"{self.label}_ends"] = self._ends(ctx)
        return out

    def derived(self, ctx: Any) -> dict[str, tuple[Any, str]]:
        """The speed where the mark begins (at the first survey point's path time), with its interval:
        what a mark pins down where the braking before it is not known."""
        t0 = ctx.m.vertcat(ctx.decision(self._times()[0]))
        w = [self.windows[0]] if self.windows is not None else None
        return {f"{self.label}_start_speed": (ctx.value_at("speed_mps", t0, smooth=True, windows=w,
                                                            before_s=ENDS_WINDOW_S), "speed")}

    def deviation(self, ctx: Any) -> np.ndarray:
        """Distance from each survey point to the wheel's path (nearest point of the run)."""
        return self._nearest(self._offset(), ctx)[1]

    def span_s(self, decisions: dict[str, float]) -> tuple[float, float]:
        """When the wheel passed the mark's first and last survey points, s (the fitted path times)."""
        return decisions[self._times()[0]], decisions[self._times()[-1]]

    def report(self, fit: Any, case: Any, derived: dict | None = None) -> dict:
        """The wheel, when the wheel passed the mark's ends, the reconstructed speed there, the distance
        of the survey points to the fitted wheel path; with :attr:`ends`, the exact replay's marks against
        the survey (the three lengths, m: where they are far above ``sigma_ends`` the model's mark
        begins or ends elsewhere than the surveyed one); for a yaw mark also the critical-speed estimate
        (friction: the tires' mean peak coefficient times the surface's friction factor)."""
        t0, t1 = (fit.decision(k) for k in (self._times()[0], self._times()[-1]))
        d = self.deviation(fit)
        out = {"wheel": self.chosen_wheel, "kind": self.mark_kind, "points": self.n, "start_time_s": t0,
               "end_time_s": t1,
               "speed_at_start_mps": float(fit.value_at("speed_mps", np.array([t0]), before_s=ENDS_WINDOW_S)[0]),
               "rms_distance_m": float(np.sqrt(np.mean(d**2)))}
        if self.ends and fit.flags is not None:  # the exact replay's flags
            before, gap, after = (float(v) for v in self._ends(fit))
            out |= {"marked_before_start_m": before, "unmarked_within_m": gap, "marked_after_end_m": after}
        value, sd = (derived or {}).get(f"{self.label}_start_speed", (None, None))
        if value is not None:
            out["speed_at_start_mps"] = value
            out["speed_at_start_ci95_mps"] = None if sd is None else [value - Z95 * sd, value + Z95 * sd]
        if self.mark_kind == "yaw" and self.n >= 3:
            from ...critical_speed import yaw_mark_estimate

            tires = case.vehicle.tires
            mu = float(np.mean([tires[w].mu_peak for w in WHEELS])) * case.surface.friction_factor
            try:
                est = yaw_mark_estimate(self.x_m, self.y_m, mu, sigma_m=self.sigma_m)
                out["critical_speed_mps"] = est.speed_mps
                out["critical_speed_ci95_mps"] = list(est.speed_ci95_mps) if est.speed_ci95_mps else None
                out["critical_speed_radius_m"] = est.radius_m
                out["critical_speed_friction"] = mu
            except InputError as exc:  # a mark too straight or too short for the chord method
                out["critical_speed_note"] = str(exc)
        return out

    def layout(self) -> str:
        return (f"{self.label},{self.n},{self.chosen_wheel},{self.mark_kind},{self.windows},{self.ends},"
                f"{self.after_mark},{self.before_mark}")

    def draw(self, ax: Any, scene: Any) -> list:
        f = scene.length[1]
        color = scene.colors["mark"]
        if scene.panel == "path":
            ax.plot(self.x_m * f, self.y_m * f, ls="-", lw=2.6, alpha=0.45, color=color, zorder=2,
                    solid_capstyle="round", gid=scene.gids.get("mark", "tire_mark"),
                    label=f"{self.mark_kind} mark {self.label} ({self.chosen_wheel or self.wheel}, surveyed)")
            ax.plot(self.x_m * f, self.y_m * f, ls="none", marker="+", ms=5, color=color, zorder=6)
        elif scene.panel == "residual":
            unit, fr = scene.residual_length
            d = fr * self.deviation(scene.fit)
            t0, t1 = self.span_s(scene.decisions)
            return ax.plot(np.linspace(t0, t1, self.n), d, color=color, lw=0.7, marker="+", ms=4,
                           label=f"mark {self.label} (RMS {scene.rms(d):.1f} {unit})")
        return []


def _linked(marks: list[TireMark], first_times: list[float]) -> list[TireMark]:
    """``marks`` with each linked to the marks its wheel left just before and after it (in the order of
    their guessed first path times ``first_times``): :attr:`TireMark.after_mark`, :attr:`~TireMark.before_mark`."""
    out = [replace(m, after_mark=None, before_mark=None) for m in marks]  # a new choice of wheels: new links
    for w in {m.chosen_wheel for m in marks}:
        on = sorted((i for i, m in enumerate(marks) if m.chosen_wheel == w), key=lambda i: first_times[i])
        for a, b in zip(on, on[1:]):
            out[a] = replace(out[a], before_mark=marks[b]._times()[0])
            out[b] = replace(out[b], after_mark=marks[a]._times()[-1])
    return out


def parse(sec: Section, base_dir: Path, settings: Any = None) -> TireMark:
    """``[[evidence.marks]]``: a CSV file of x, y survey points (in order from the mark's start), their
    ``sigma``, the ``wheel`` that left it and the mark's ``kind``."""
    f = CsvTable(sec, base_dir)
    x, y = (_column(f, sec.sub(k)) for k in ("x", "y"))
    kw: dict[str, Any] = {"label": sec.text("name", f"mark{_index(sec.path) + 1}")}
    if sec.has("sigma"):  # the other defaults are the dataclass's
        kw["sigma_m"] = sigma_value(sec, "sigma", "length")
    if sec.has("wheel"):
        kw["wheel"] = sec.text("wheel")
        if kw["wheel"] not in WHEEL_CHOICES:
            raise InputError(f"{sec.key('wheel')} = {shown(kw['wheel'])}: expected one of "
                             f"{', '.join(map(repr, WHEEL_CHOICES))}", field=sec.key("wheel"))
    if sec.has("kind"):
        kw["mark_kind"] = sec.text("kind", choices=MARK_KINDS)
    if sec.has("ends"):
        kw["ends"] = sec.boolean("ends")
    if sec.has("sigma_ends"):
        kw["sigma_ends_m"] = sigma_value(sec, "sigma_ends", "length")
    sec.done()
    return made(f.path, TireMark, x, y, **kw)


def _column(f: CsvTable, spec: Section) -> np.ndarray:
    v = f.column(spec, "length")
    spec.done()
    if np.isnan(v).any():
        i = int(np.flatnonzero(np.isnan(v))[0])
        raise InputError(f"{f.path}: row {f.rows[i][0]}, column {spec.raw('column')!r}: empty cell ({spec.path}); "
                         f"every survey point needs x and y", field=spec.path)
    return v


def _index(path: str) -> int:
    """``evidence.marks[2]`` -> 2."""
    return int(path.rsplit("[", 1)[1].rstrip("]")) if path.endswith("]") else 0

"""The point of impact: where a given point of the vehicle was (and optionally how it pointed) at an
unknown time, a known time, or the EDR's time zero (``[evidence.impact]``).

With ``time = "unknown"`` (the default) the time of impact is a decision of the NLP (``impact_time``,
reported with its 95 % interval); with ``time = "edr"`` it is the recorder's time zero on the model's
clock (the EDR's clock offset, itself solved for when ``edr_time_offset`` is unknown); a quantity
(``time = "2.35 s"``) fixes it. The speed, heading and yaw rate at impact are reported with 95 %
intervals (first order, through the same covariance as the initial speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ...errors import InputError
from ...schema import Section, pair, sigma_value
from ...units import shown, to_si
from ..uncertainty import Z95
from .base import Decision, Observation, Term, body_point, check_sigma

TIME = "impact_time"
"""The decision's name (and the estimate's, in ``summary.json``: ``impact_time_s``)."""
EDR_OFFSET = "edr_time_offset"


@dataclass(frozen=True)
class Impact(Term):
    """Where ``point_m`` (forward, right of the CG, m) was at the time of impact, and the heading there.

    ``time`` is ``"unknown"``, ``"edr"`` or a time in s (float); ``time_bounds_s`` bound an unknown
    time (default: the horizon). ``edr_offset_s`` / ``edr_offset_unknown`` are the EDR clock's, set by
    the evidence parser for ``time = "edr"``.
    """

    x_m: float
    y_m: float
    point_m: tuple[float, float] = (0.0, 0.0)
    heading_rad: float | None = None
    sigma_position_m: float = 0.3
    sigma_heading_rad: float = math.radians(5.0)
    time: Any = "unknown"
    time_bounds_s: tuple[float, float] | None = None
    edr_offset_s: float | None = None
    edr_offset_unknown: bool = False

    kind: ClassVar[str] = "impact"
    positional: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_sigma(self.sigma_position_m, "evidence.impact.sigma_position")
        check_sigma(self.sigma_heading_rad, "evidence.impact.sigma_heading")
        if not (self.time in ("unknown", "edr") or (isinstance(self.time, (int, float)) and math.isfinite(self.time)
                                                     and self.time >= 0)):
            raise InputError(f"evidence.impact.time = {self.time!r}: expected 'unknown', 'edr' or a time >= 0 s",
                             field="evidence.impact.time")
        if self.time_bounds_s is not None and self.time != "unknown":
            raise InputError("evidence.impact.time_bounds: given for a known time of impact; they bound an unknown "
                             "one (time = 'unknown')", field="evidence.impact.time_bounds")

    def _t_obs(self, settings: Any) -> float:
        if self.time == "unknown":
            return math.nan
        if self.time == "edr":
            return float(self.edr_offset_s if self.edr_offset_s is not None else 0.0)
        return float(self.time)

    def observations(self, settings: Any) -> list[Observation]:
        t = np.array([self._t_obs(settings)])
        out = [Observation("impact_x", t, np.array([self.x_m]), np.array([self.sigma_position_m]), "m"),
               Observation("impact_y", t, np.array([self.y_m]), np.array([self.sigma_position_m]), "m")]
        if self.heading_rad is not None:
            out.append(Observation("impact_heading", t, np.array([self.heading_rad]),
                                   np.array([self.sigma_heading_rad]), "rad", angle=True))
        return out

    def decisions(self, settings: Any) -> list[Decision]:
        if self.time != "unknown":
            return []
        lo, hi = self.time_bounds_s or (0.0, settings.horizon_s)
        return [Decision(TIME, lo, hi, 0.5 * (lo + hi), kind="time")]

    def starts(self, ctx: Any) -> dict[str, float]:
        if self.time != "unknown":
            return {}
        lo, hi = self.time_bounds_s or (0.0, ctx.horizon_s)
        t = np.linspace(lo, hi, 801)
        x, y = body_point(ctx.m, *ctx.pose(t), self.point_m)
        return {TIME: float(t[int(np.argmin(np.hypot(x - self.x_m, y - self.y_m)))])}

    def _when(self, ctx: Any) -> Any:
        """The time of impact on the model's clock (a column of one), and whether it is free."""
        if self.time == "unknown":
            return ctx.m.vertcat(ctx.decision(TIME)), True
        if self.time == "edr" and self.edr_offset_unknown:
            return ctx.m.vertcat(ctx.decision(EDR_OFFSET)), True
        return np.array([self._t_obs(None)]), False

    def _at(self, ctx: Any, q: str) -> Any:
        t, free = self._when(ctx)
        return ctx.value_at(q, t, smooth=True) if free else ctx.value(q, t)

    def predict(self, ctx: Any) -> dict[str, Any]:
        psi = self._at(ctx, "psi_rad")
        x, y = body_point(ctx.m, self._at(ctx, "x_m"), self._at(ctx, "y_m"), psi, self.point_m)
        out = {"impact_x": x, "impact_y": y}
        if self.heading_rad is not None:
            out["impact_heading"] = psi
        return out

    def derived(self, ctx: Any) -> dict[str, tuple[Any, str]]:
        """The speed, heading and yaw rate at impact (and its time): reported with 95 % intervals."""
        return {"impact_speed": (self._at(ctx, "speed_mps"), "speed"),
                "impact_heading": (self._at(ctx, "psi_rad"), "angle"),
                "impact_yaw_rate": (self._at(ctx, "r_radps"), "angular_rate")}

    def deviation(self, ctx: Any) -> np.ndarray:
        pred = self.predict(ctx)
        x, y = pred["impact_x"], pred["impact_y"]
        return np.atleast_1d(np.hypot(np.asarray(x, dtype=float) - self.x_m, np.asarray(y, dtype=float) - self.y_m))

    def observation_times(self) -> list[tuple[str, np.ndarray, float]]:
        return [("evidence.impact.time", np.array([float(self.time)]), 0.0)] if isinstance(self.time, (int, float)) \
            else []

    def layout(self) -> str:
        return f"{self.time if isinstance(self.time, str) else 'known'},{self.heading_rad is not None}," \
               f"{self.edr_offset_unknown},{self.point_m},{self.time_bounds_s}"

    def with_edr(self, offset_s: float, unknown: bool) -> "Impact":
        return replace(self, edr_offset_s=float(offset_s), edr_offset_unknown=bool(unknown))

    def report(self, fit: Any, case: Any, derived: dict | None = None) -> dict:
        t, _ = self._when(fit)
        out: dict[str, Any] = {"time_s": float(np.asarray(t, dtype=float).ravel()[0]),
                               "distance_m": float(self.deviation(fit)[0])}
        for name, (value, sd) in (derived or {}).items():
            if name.startswith("impact_"):
                key = name.removeprefix("impact_")
                unit = {"speed": "mps", "heading": "rad", "yaw_rate": "radps"}[key]
                out[f"{key}_{unit}"] = value
                out[f"{key}_ci95_{unit}"] = None if sd is None else [value - Z95 * sd, value + Z95 * sd]
        return out

    def draw(self, ax: Any, scene: Any) -> list:
        color, f = scene.colors["impact"], scene.length[1]
        if scene.panel == "path":
            ax.plot(self.x_m * f, self.y_m * f, marker="*", ms=13, color=color, mec="white", ls="none", zorder=7,
                    gid=scene.gids.get("impact", "impact_point"), label="point of impact (evidence)")
        elif scene.panel == "residual":
            unit, fr = scene.residual_length
            d = fr * float(self.deviation(scene.fit)[0])
            t, _ = self._when(scene.fit)
            return ax.plot([float(np.asarray(t, dtype=float).ravel()[0])], [d], ls="none", marker="*", ms=10,
                           color=color, mec="white", clip_on=False, label=f"impact position ({d:.1f} {unit})")
        return []


def parse(sec: Section, base_dir: Path, settings: Any = None) -> Impact:
    """``[evidence.impact]``: ``x``, ``y`` of the vehicle's ``point = [forward, right]`` (default the CG)
    at the time of impact, optional ``heading``; ``time`` ``"unknown"`` (default), ``"edr"`` or a
    time; ``time_bounds`` of an unknown time; sigmas (defaults: the dataclass's)."""
    heading = sec.quantity("heading", "angle", None)
    if heading is None and "sigma_heading" in sec.data:
        raise InputError(f"{sec.key('sigma_heading')}: given without {sec.key('heading')}",
                         field=sec.key("sigma_heading"))
    raw = sec.raw("point", ["0 m", "0 m"])
    if not (isinstance(raw, list) and len(raw) == 2):
        raise InputError(f"{sec.key('point')} = {shown(raw)}: expected [forward, right], two lengths",
                         field=sec.key("point"))
    point = tuple(to_si(v, "length", f"{sec.key('point')}[{i}]") for i, v in enumerate(raw))
    t_raw = sec.raw("time", "unknown")
    time = t_raw if t_raw in ("unknown", "edr") else sec.quantity("time", "time")
    bounds = pair(sec, "time_bounds", "time") if sec.has("time_bounds") else None
    kw: dict[str, Any] = {f: sigma_value(sec, k, kind) for k, f, kind in
                          (("sigma_position", "sigma_position_m", "length"), ("sigma_heading", "sigma_heading_rad", "angle"))
                          if sec.has(k)}  # the defaults are the dataclass's
    imp = Impact(x_m=sec.quantity("x", "length"), y_m=sec.quantity("y", "length"), point_m=point,
                 heading_rad=heading, time=time, time_bounds_s=bounds, **kw)
    sec.done()
    return imp

"""A timed track: positions of a point fixed on the vehicle (video, GPS), with optional heading,
speed and yaw-rate channels (``[evidence.track]``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ...errors import InputError
from ...schema import CsvTable, Section, made
from ...units import shown, to_si
from .base import Channel, Observation, Term, body_point, check_times, column_array, read_channel

UNITS = {"x": "m", "y": "m", "heading": "rad", "speed": "m/s", "yaw_rate": "rad/s"}
KINDS = {"x": "length", "y": "length", "heading": "angle", "speed": "speed", "yaw_rate": "angular_rate"}


@dataclass(frozen=True)
class Track(Term):
    """Positions (and optional heading, speed, yaw rate) of a point fixed on the vehicle.

    Parameters
    ----------
    time_s : array
        Sample times, s, strictly increasing (need not lie on the control grid).
    x, y : Channel
        Position of the tracked point in the road plane, m.
    point_m : (float, float)
        The tracked point in vehicle axes (x forward, y right) from the CG, m.
    heading, speed, yaw_rate : Channel or None
        rad, m/s, rad/s.
    """

    time_s: np.ndarray
    x: Channel
    y: Channel
    point_m: tuple[float, float] = (0.0, 0.0)
    heading: Channel | None = None
    speed: Channel | None = None
    yaw_rate: Channel | None = None

    kind: ClassVar[str] = "track"
    positional: ClassVar[bool] = True
    timed_positions: ClassVar[bool] = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", column_array(self.time_s, "evidence.track.time"))
        check_times(self.time_s, "evidence.track.time")
        for ch in self.channels().values():
            if len(ch.values) != len(self.time_s):
                raise InputError(f"{ch.name}: {len(ch.values)} values for {len(self.time_s)} times", field=ch.name)
        if np.all(np.isnan(self.x.values) | np.isnan(self.y.values)):
            raise InputError("evidence.track: no sample has both x and y", field="evidence.track")

    def channels(self) -> dict[str, Channel]:
        out = {"x": self.x, "y": self.y}
        for k in ("heading", "speed", "yaw_rate"):
            ch = getattr(self, k)
            if ch is not None:
                out[k] = ch
        return out

    @property
    def seen(self) -> np.ndarray:
        """Samples with both x and y."""
        return ~np.isnan(self.x.values) & ~np.isnan(self.y.values)

    def _mask(self, k: str) -> np.ndarray:
        return self.seen if k in ("x", "y") else ~np.isnan(self.channels()[k].values)

    def observations(self, settings: Any) -> list[Observation]:
        out = []
        for k, ch in self.channels().items():
            mask = self._mask(k)
            if mask.any():
                vals = np.unwrap(ch.values[mask]) if k == "heading" else ch.values[mask]
                out.append(Observation(f"track_{k}", self.time_s[mask], vals, np.full(mask.sum(), ch.sigma_total), UNITS[k],
                                       angle=k == "heading"))
        return out

    def predict(self, ctx: Any) -> dict[str, Any]:
        out = {}
        for k in self.channels():
            t = self.time_s[self._mask(k)]
            if not len(t):
                continue
            if k in ("x", "y"):
                px, py = body_point(ctx.m, *ctx.pose(t), self.point_m)
                out[f"track_{k}"] = px if k == "x" else py
            elif k == "heading":
                out["track_heading"] = ctx.pose(t)[2]
            else:
                out[f"track_{k}"] = ctx.value("speed_mps" if k == "speed" else "r_radps", t)
        return out

    def deviation(self, ctx: Any) -> np.ndarray:
        t = self.time_s[self.seen]
        px, py = body_point(ctx.m, *ctx.pose(t), self.point_m)
        return np.hypot(px - self.x.values[self.seen], py - self.y.values[self.seen])

    def observation_times(self) -> list[tuple[str, np.ndarray, float]]:
        return [("evidence.track.time", self.time_s, 0.0)]

    def layout(self) -> str:
        parts = [self.time_s.tobytes().hex(), repr(self.point_m)]
        parts += [f"{k}:{np.isnan(c.values).tobytes().hex()}" for k, c in self.channels().items()]
        return ",".join(parts)

    def draw(self, ax: Any, scene: Any) -> list:
        where = "CG" if tuple(self.point_m) == (0.0, 0.0) else "tracked point"
        if scene.panel == "path":
            f = scene.length[1]
            seen = self.seen
            ax.plot(self.x.values[seen] * f, self.y.values[seen] * f, ls="none", marker="o", ms=3.2,
                    mfc=scene.colors["obs"], mec="white", mew=0.4, zorder=6, gid=scene.gids["track"],
                    label=f"observed {where} ({int(seen.sum())} points)")
            return []
        if scene.panel == "speed" and self.speed is not None:
            name, fs = scene.speed
            ok = ~np.isnan(self.speed.values)
            ax.plot(self.time_s[ok], self.speed.values[ok] * fs, ls="none", marker="o", ms=2.8,
                    color=scene.colors["obs"], label="track speed")
            return []
        if scene.panel == "residual":
            unit, fr = scene.residual_length
            d = fr * self.deviation(scene.fit)
            return ax.plot(self.time_s[self.seen], d, color=scene.colors["obs"], lw=0.7, marker="o", ms=2.8,
                           label=f"track position (RMS {scene.rms(d):.1f} {unit})")
        return []


def parse(sec: Section, base_dir: Path, settings: Any = None) -> Track:
    """``[evidence.track]``: a CSV file of time and x, y (and heading, speed, yaw rate) columns, and the
    tracked ``point = [forward, right]`` from the CG."""
    f = CsvTable(sec, base_dir)
    time = f.times(sec.sub("time"))
    channels = {k: read_channel(f, sec.sub(k), kind) for k, kind in KINDS.items() if k in ("x", "y") or sec.has(k)}
    raw = sec.raw("point", ["0 m", "0 m"])
    if not (isinstance(raw, list) and len(raw) == 2):
        raise InputError(f"{sec.key('point')} = {shown(raw)}: expected [forward, right], two lengths",
                         field=sec.key("point"))
    point = tuple(to_si(v, "length", f"{sec.key('point')}[{i}]") for i, v in enumerate(raw))
    sec.done()
    return made(f.path, Track, time, point_m=point, **channels)

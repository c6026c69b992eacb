"""Figure of a reconstruction: observed and fitted path, reconstructed inputs with their 95 % bands,
speed against the EDR, and the residuals over time.

Conventions are those of :mod:`edsvs_opt.plot`: x horizontal, the y axis inverted so +y (the right of
travel) is down and the path panel is the ground seen from above, equal aspect, a
:class:`matplotlib.figure.Figure` built without pyplot.

The fitted path is the shooting solution on the sub-step grid (``rec.substates``), drawn at the
tracked point (CG + R(psi) @ ``track.point_m``, the CG without a track); the exact replay is the
forward model run with the reconstructed inputs. Each evidence term draws its own layer
(``term.draw(ax, scene)``, see :class:`Scene`) on the path, speed and residual panels, from the
fitted states: observed against fitted, residuals recomputed here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from dataclasses import dataclass, field

from ..errors import InputError
from ..layout import STATES
from ..plot import (OUTLINE_COLOR, _draw_outlines, _nice_interval, draw_tire_marks, finish_path_axes,
                    outline_indices, vehicle_outline)
from ..units import DISPLAY
from .context import NUMPY
from .evidence import TireMark, Track, body_point
from .uncertainty import Z95

FIT_GID = "fitted_path"
"""``gid`` of the fitted (shooting) path line in the path panel."""
REPLAY_GID = "replay_path"
"""``gid`` of the exact replay's path line."""
TRACK_GID = "observed_track"
"""``gid`` of the observed track markers."""
REST_GID = "rest_outline"
"""``gid`` of the rest-position outline (or marker when the rest heading is unknown)."""
BAND_GID = "control_band"
"""``gid`` of every shaded 95 % band of an input profile."""
NOT_PINNED_GID = "not_pinned_note"
"""``gid`` of the path panel's note of what the evidence does not pin."""

FIT_COLOR, REPLAY_COLOR, OBS_COLOR, REST_COLOR, EDR_COLOR = "C3", "#2b5d8a", "0.1", "#d95f02", "#1f78b4"
COLORS = {"fit": FIT_COLOR, "replay": REPLAY_COLOR, "obs": OBS_COLOR, "rest": REST_COLOR, "edr": EDR_COLOR,
          "mark": "#6a3d9a", "impact": "#e31a1c"}
_IX = {f: STATES.index(f) for f in STATES.fields}
RESIDUAL_LENGTH = {"us": ("in", 1 / 0.0254), "si": ("cm", 100.0)}
"""Unit of the residual panel's position residuals by display system, and its factor from m."""
HEADROOM = 1.55  # residual panel: axis top / largest residual, room for the legend


def _rms(r: np.ndarray) -> float:
    """Root mean square of the finite values (NaN where the fit went non-finite), NaN for none."""
    r = r[np.isfinite(r)]
    return float(np.sqrt(np.mean(r**2))) if r.size else math.nan


def _peak(r: np.ndarray) -> float:
    """Largest finite |value|, 1 when there is none (an axis range that always exists)."""
    r = np.abs(r[np.isfinite(r)])
    return float(r.max()) if r.size and r.max() > 0 else 1.0


def _fitted(rec: Any) -> dict[str, np.ndarray]:
    """The shooting solution's states on the sub-step grid, by name, and the grid ``t``."""
    S = np.asarray(rec.substates, dtype=float)
    out = {f: S[_IX[f]] for f in ("x_m", "y_m", "psi_rad", "u_mps", "v_mps")}
    out["t"] = np.asarray(rec.substep_times_s, dtype=float)
    return out


@dataclass
class Scene:
    """What an evidence term's figure layer may use: the panel it draws on (``'path'``, ``'speed'``,
    ``'residual'`` or ``'residual_twin'``), the fitted motion (a :class:`~.context.RunContext`), the
    solved decisions, display units as ``(name, factor from SI)``, colours and gids, and helpers."""

    panel: str
    fit: Any
    decisions: dict
    system: str
    vehicle: Any
    horizon_s: float
    colors: dict = field(default_factory=lambda: dict(COLORS))
    gids: dict = field(default_factory=lambda: {"track": TRACK_GID, "rest": REST_GID})
    z95: float = Z95

    @property
    def speed(self) -> tuple[str, float]:
        return DISPLAY[self.system]["speed"]

    @property
    def length(self) -> tuple[str, float]:
        """Unit of the path panel (ft or m) and its factor from m."""
        return DISPLAY[self.system]["length"]

    @property
    def residual_length(self) -> tuple[str, float]:
        """Unit of position residuals (:data:`RESIDUAL_LENGTH`: in or cm) and its factor from m."""
        return RESIDUAL_LENGTH[self.system]

    @staticmethod
    def rms(r: np.ndarray) -> float:
        return _rms(r)

    def outline(self, ax: Axes, x: float, y: float, psi: float, color: str, label: str, gid: str) -> None:
        """The vehicle's body outline at a pose (dashed, filled lightly): an observed pose."""
        ax.add_patch(Polygon(vehicle_outline(self.vehicle, x, y, psi) * self.length[1], closed=True, zorder=4, gid=gid,
                             facecolor=to_rgba(color, 0.18), edgecolor=color, lw=1.8, ls="--", label=label))


def _scene(rec: Any, panel: str, fit_ctx: Any, system: str) -> Scene:
    return Scene(panel, fit_ctx, rec.decision_values(), system, rec.case.vehicle, rec.case.settings.horizon_s)


def _draw_terms(ax: Axes, rec: Any, panel: str, fit_ctx: Any, system: str) -> list:
    scene = _scene(rec, panel, fit_ctx, system)
    return [h for term in rec.case.evidence.terms for h in term.draw(ax, scene)]


def _path_panel(ax: Axes, rec: Any, fit: dict, fit_ctx: Any, system: str) -> None:
    veh = rec.case.vehicle
    track = rec.case.evidence.first(Track)
    point = track.point_m if track is not None else (0.0, 0.0)
    on_cg = tuple(point) == (0.0, 0.0)
    # vehicle outlines along the exact replay (along the fit when there is none)
    src = rec.replay
    if src is not None:
        t, x, y, psi = src.time_s, src.state("x_m"), src.state("y_m"), src.state("psi_rad")
    else:
        t, x, y, psi = fit["t"], fit["x_m"], fit["y_m"], fit["psi_rad"]
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y) & np.isfinite(psi))
    if ok.size:  # spaced as over the whole run, though a failed fit may be finite only part of the way
        every = _nice_interval(float(t[-1] - t[0]))
        idx = ok[outline_indices(t[ok], every if np.isfinite(every) else None)]
        _draw_outlines(ax, veh, x, y, psi, idx, system)
        if len(idx) > 1:
            ax.plot([], [], color=OUTLINE_COLOR, lw=0.8, label=f"vehicle ({'replay' if src is not None else 'fit'}) "
                    f"every {every:g} s")
    where = "CG" if on_cg else "tracked point"
    if src is not None and any(isinstance(t, TireMark) for t in rec.case.evidence.terms):
        draw_tire_marks(ax, src.tire_marks, system, "model's tire marks, replay")  # over the surveyed ones
    _draw_terms(ax, rec, "path", fit_ctx, system)
    f = DISPLAY[system]["length"][1]
    fx, fy = body_point(NUMPY, fit["x_m"], fit["y_m"], fit["psi_rad"], point)
    ax.plot(fx * f, fy * f, color=FIT_COLOR, lw=1.5, zorder=5, gid=FIT_GID, label=f"fitted {where} (shooting)")
    if src is not None:
        rx, ry = body_point(NUMPY, x, y, psi, point)
        ax.plot(rx * f, ry * f, color=REPLAY_COLOR, lw=1.3, ls=(0, (4, 2.5)), zorder=5, gid=REPLAY_GID,
                label=f"exact replay, {where}")
    finish_path_axes(ax, system)


NOT_PINNED_SHOWN = 4
"""Sentences of what the evidence does not pin shown on the path panel (all are in ``summary.json``)."""


def _not_pinned_note(ax: Axes, summary: dict) -> None:
    """What the evidence does not pin (``summary['not_pinned']``), in the path panel's lower left."""
    lines = summary.get("not_pinned") or []
    if not lines:
        return
    shown = [m if len(m) <= 110 else m[:107] + "..." for m in lines[:NOT_PINNED_SHOWN]]
    if len(lines) > NOT_PINNED_SHOWN:
        shown.append(f"... and {len(lines) - NOT_PINNED_SHOWN} more (summary.json)")
    ax.text(0.01, 0.01, "Not pinned by the evidence:\n" + "\n".join(f"- {m}" for m in shown), transform=ax.transAxes,
            ha="left", va="bottom", fontsize=7, zorder=8, gid=NOT_PINNED_GID, parse_math=False,
            bbox={"boxstyle": "round,pad=0.3", "facecolor": "white", "edgecolor": "0.7", "alpha": 0.85})


def _profile_label(prof: Any, system: str) -> tuple[str, float]:
    words = prof.name.replace("_", " ")
    if prof.unit == "rad":
        return ("steer, road wheel (deg)" if prof.name == "steer" else f"{words} (deg)"), 180.0 / math.pi
    if prof.unit == "1":
        return f"{words}, lock-up (%)", 100.0
    name, factor = DISPLAY[system]["force"]
    return f"{words} ({name})", factor


def _profile_panel(ax: Axes, rec: Any, prof: Any, system: str) -> None:
    label, f = _profile_label(prof, system)
    t = np.asarray(rec.node_times_s, dtype=float)
    steps = rec.case.settings.controls == "constant"
    band = rec.control_band(prof.name)
    if band is not None:  # clipped to the profile's bounds: outside them the band means nothing
        lo = np.clip(band[0], getattr(prof, "lower", -np.inf), getattr(prof, "upper", np.inf)) * f
        hi = np.clip(band[1], getattr(prof, "lower", -np.inf), getattr(prof, "upper", np.inf)) * f
        ax.fill_between(t, lo, hi, color=FIT_COLOR, alpha=0.2, lw=0, step="post" if steps else None, gid=BAND_GID,
                        label="95 % band")
    ax.plot(t, rec.profile(prof.name) * f, color=FIT_COLOR, lw=1.3, drawstyle="steps-post" if steps else "default",
            marker="o" if len(t) <= 60 else None, ms=2.2, label="reconstructed")
    if prof.unit == "1":  # lock-up: from 0, at least 0-10 %, at most 0-100 %
        peak = float(ax.dataLim.y1) if np.isfinite(ax.dataLim.y1) else 0.0
        top = min(105.0, max(10.0, 1.15 * peak))
        ax.set_ylim(-0.04 * top, top)
    ax.set_ylabel(label, fontsize=9)
    if band is not None:
        ax.legend(loc="best", fontsize=7, framealpha=0.9)


def _speed_panel(ax: Axes, rec: Any, fit: dict, fit_ctx: Any, summary: dict, system: str) -> None:
    name, f = DISPLAY[system]["speed"]
    ax.plot(fit["t"], np.hypot(fit["u_mps"], fit["v_mps"]) * f, color=FIT_COLOR, lw=1.5, label="fitted")
    if rec.replay is not None:
        ax.plot(rec.replay.time_s, rec.replay.output("speed_mps") * f, color=REPLAY_COLOR, lw=1.2, ls=(0, (4, 2.5)),
                label="exact replay")
    _draw_terms(ax, rec, "speed", fit_ctx, system)
    v0, ci = summary["initial_speed_mps"], summary.get("initial_speed_ci95_mps")
    if ci is not None:
        ax.errorbar([0.0], [v0 * f], yerr=[[(v0 - ci[0]) * f], [(ci[1] - v0) * f]], fmt="D", ms=4, color="k",
                    elinewidth=1.4, capsize=4, zorder=6, clip_on=False, label="initial speed, 95 %")
    ax.set_ylabel(f"speed ({name})", fontsize=9)
    ax.legend(loc="best", fontsize=7, framealpha=0.9)


def _residual_panel(ax: Axes, rec: Any, fit_ctx: Any, system: str) -> Axes | None:
    """Position residual distances of every term (cm); the speed residuals (an EDR's) on a twin axis
    (returned when a term draws there)."""
    handles = _draw_terms(ax, rec, "residual", fit_ctx, system)
    ax.set_ylabel(f"position residual ({RESIDUAL_LENGTH[system][0]})", fontsize=9)
    if handles:  # data in the lower two thirds, the legend above them
        ax.set_ylim(0.0, HEADROOM * _peak(np.concatenate([h.get_ydata() for h in handles])))
    twin = ax.twinx()
    speed_handles = _draw_terms(twin, rec, "residual_twin", fit_ctx, system)
    if speed_handles:
        name = DISPLAY[system]["speed"][0]
        twin.axhline(0.0, color=EDR_COLOR, lw=0.7, ls=":")
        m = 1.1 * _peak(np.concatenate([h.get_ydata() for h in speed_handles]))
        twin.set_ylim(-m, -m + 2 * m * HEADROOM)
        twin.set_ylabel(f"EDR residual ({name})", color=EDR_COLOR, fontsize=9)
        twin.tick_params(axis="y", colors=EDR_COLOR, labelsize=8)
    else:
        twin.remove()
        twin = None
    handles += speed_handles
    if handles:
        ax.legend(handles=handles, loc="upper center", fontsize=7, framealpha=0.9, ncols=2 if len(handles) > 2 else 1)
    else:
        ax.text(0.5, 0.5, "no track, rest or EDR evidence", transform=ax.transAxes, ha="center", va="center",
                color="0.4")
    return twin


def _title(rec: Any, summary: dict, system: str) -> str:
    name, f = DISPLAY[system]["speed"]
    v0, ci = summary["initial_speed_mps"], summary.get("initial_speed_ci95_mps")
    band = f"({ci[0] * f:.2f}-{ci[1] * f:.2f}, 95 %)" if ci is not None else "(no 95 % interval)"
    lines = [f"{rec.case.name}  |  {summary['status']}  |  initial speed {v0 * f:.2f} {name} {band}"]
    second = [rec.case.vehicle.name]
    dev = summary.get("replay_max_deviation_m")
    if rec.replay is None:
        second.append("no exact replay")
    elif dev is not None and math.isfinite(dev):
        name, f = DISPLAY[system]["length"]
        second.append(f"exact replay within {dev * f:.2f} {name} of the evidence")
    if summary.get("friction_factor") is not None:
        second.append(f"friction factor {summary['friction_factor']:.3f}")
    if summary.get("edr_time_offset_s") is not None:
        second.append(f"EDR clock offset {summary['edr_time_offset_s']:+.3f} s")
    lines.append("  |  ".join(second))
    note = (rec.messages[:1] if not rec.success else []) or summary.get("warnings", [])[:1]
    lines += [m if len(m) <= 150 else m[:147] + "..." for m in note]
    return "\n".join(lines)


def plot_reconstruction(rec: Any, *, units: str | None = None) -> Figure:
    """A reconstruction at a glance: the path seen from above (left) and, on the right, one panel per
    reconstructed input profile, the speed, and the residuals over time.

    Parameters
    ----------
    rec : Reconstruction
        From :func:`edsvs_opt.reconstruct`; ``covariance`` and ``replay`` may be None (no
        bands, no replay line), the evidence may lack a track, EDR or rest position.
    units : {'us', 'si'}, optional, keyword-only
        Lengths in ft, residual distances in in, speeds in mph, forces in lb ('us'); m, cm, km/h, N
        ('si'); default the problem's display units. Steer in deg (road wheel), lock-up in %.

    Returns
    -------
    matplotlib.figure.Figure
        Axes in order: the path panel, one per profile (``rec.profiles`` order), speed, residuals,
        and the residuals' EDR twin when there is EDR evidence. Lines and patches carry the gids
        :data:`FIT_GID`, :data:`REPLAY_GID`, :data:`TRACK_GID`, :data:`REST_GID`, :data:`BAND_GID`; the note of
        what the evidence does not pin
        is the text :data:`NOT_PINNED_GID` of the path panel.
    """
    system = rec.case.units if units is None else units
    if system not in DISPLAY:
        raise InputError(f"units = {system!r}: expected one of {', '.join(DISPLAY)}")
    summary, fit, profs = rec.summary(), _fitted(rec), tuple(rec.profiles)
    fit_ctx = rec.fit_context()
    rows = len(profs) + 2
    fig = Figure(figsize=(14.0, max(7.5, 1.9 * rows + 1.6)), layout="constrained")
    gs = fig.add_gridspec(rows, 2, width_ratios=[1.9, 1.0])
    path_ax = fig.add_subplot(gs[:, 0])
    _path_panel(path_ax, rec, fit, fit_ctx, system)
    _not_pinned_note(path_ax, summary)
    right: list[Axes] = []
    for k in range(rows):
        right.append(fig.add_subplot(gs[k, 1], sharex=right[0] if right else None))
    for ax, prof in zip(right, profs):
        _profile_panel(ax, rec, prof, system)
    _speed_panel(right[-2], rec, fit, fit_ctx, summary, system)
    _residual_panel(right[-1], rec, fit_ctx, system)
    for ax in right:
        ax.grid(True, lw=0.5, alpha=0.4)
        ax.tick_params(labelsize=8)
        if ax is not right[-1]:
            ax.tick_params(labelbottom=False)
    if fit["t"].size > 1:  # a little room either side: the t = 0 interval and the rest residual sit on the ends
        pad = 0.02 * float(fit["t"][-1] - fit["t"][0])
        right[0].set_xlim(fit["t"][0] - pad, fit["t"][-1] + pad)
    right[-1].set_xlabel("time (s)")
    fig.suptitle(_title(rec, summary, system), fontsize=11, parse_math=False)  # names are text, never math
    return fig

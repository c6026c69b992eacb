"""Reading a problem file's ``[reconstruction]`` and ``[evidence]`` tables (and their CSV files).

Called by :func:`edsvs_opt.loader.load_problem`, which hands over its strict
:class:`~edsvs_opt.loader.Section` tables; this module never imports the loader at run time. Every
dimensional value goes through :func:`~edsvs_opt.units.to_si` with its key path; unknown keys,
wrong types and bad units raise :class:`InputError` naming the key (and the CSV file, row and column).

Rules beyond the per-key ones:

* ``[reconstruction]`` and ``[evidence]`` come together (checked by the loader and by :class:`Problem`).
* Naming ``edr_time_offset`` in ``reconstruction.unknowns`` is what makes the EDR's clock offset an
  unknown (there is no ``time_offset_unknown`` key); it needs ``[evidence.edr]``. Its bounds are given
  once, as ``evidence.edr.time_offset_bounds`` or as ``reconstruction.bounds.edr_time_offset``; the
  default is the nominal ``time_offset`` +- 1 s. ``EdrSpeed.offset_bounds_s`` always holds them.
* ``reconstruction.bounds``, ``reconstruction.rate_scales`` and ``evidence.edr.time_offset_bounds`` may
  be given for names that are not (this time) unknowns: they are checked, and unused.
* Brake and throttle bounds and rate scales are in the units of the problem's command mode (the
  ``mode`` of ``[[driver.brake]]`` / ``[[driver.throttle]]``; default brake ``lockup``, throttle
  ``force``): lock-up fractions (``0.8``, ``"80 %"``) and lock-up per second (``5``, ``"500 %/s"``),
  or forces (``"900 lb"``) and force per second (``"5000 N/s"``). A value of the other kind is
  refused, as is a bound when the wheels mix modes.
* Every observation time (EDR at its nominal offset) lies in ``[0, horizon]``.

CSV files (paths relative to the problem file) are read with the standard :mod:`csv` module: a
header row, then one row per sample; blank lines are skipped, every other row has as many cells as
the header. An empty cell is a missing sample (NaN) in a value column, an error in the time column.
Each column is given as ``{ column = "name", unit = "...", sigma = "..." }``: ``unit`` and ``sigma``
are required for value columns; the time column takes no sigma and its unit defaults to ``"s"``.
Rows are numbered from 1 with the header as row 1 (blank lines counted).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .controls import DriverInputs
from .errors import InputError
from .evidence import (
    BRAKE_GROUPS,
    HESSIANS,
    UNKNOWNS,
    Channel,
    EdrSpeed,
    Evidence,
    ReconstructionSettings,
    RestPosition,
    Track,
)
from .files import read_text
from .units import check_unit, finite_number, shown, to_si

if TYPE_CHECKING:  # for annotations only: the loader imports this module
    from .loader import Section

BOUND_KINDS: dict[str, str | None] = {
    "initial_speed": "speed", "initial_x": "length", "initial_y": "length", "initial_heading": "angle",
    "initial_yaw_rate": "angular_rate", "initial_sideslip": "angle", "steer": "angle",
    "brake": None, "throttle": None,  # by the command mode: fraction (lockup) or force
    "friction_factor": "fraction", "edr_time_offset": "time",
}
"""Kind of quantity of each unknown's bounds (see :func:`units.to_si`)."""

RATE_SCALES = ("steer", "brake", "throttle")
DEFAULT_MODES = {"brake": "lockup", "throttle": "force"}
DEFAULT_EDR_OFFSET_HALF_RANGE_S = 1.0


def _is_number(v: Any) -> bool:
    return finite_number(v)


def _integer(sec: Section, k: str, default: int, lo: int, hi: int) -> int:
    v = sec.raw(k, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InputError(f"{sec.key(k)} = {shown(v)}: expected an integer {lo}..{hi}", field=sec.key(k))
    return v


def _pair(sec: Section, k: str, kind: str, default: Any = None) -> tuple[float, float]:
    """``[lower, upper]``: two quantities of ``kind``, lower < upper."""
    raw = sec.raw(k, default) if default is not None else sec.raw(k)
    key = sec.key(k)
    if not (isinstance(raw, list) and len(raw) == 2):
        raise InputError(f"{key} = {shown(raw)}: expected [lower, upper], two quantities", field=key)
    lo, hi = (to_si(v, kind, f"{key}[{i}]") for i, v in enumerate(raw))
    if not lo < hi:
        raise InputError(f"{key} = {shown(raw)}: expected lower < upper", field=key)
    return lo, hi


def _mode(driver: DriverInputs | None, kind: str, key: str) -> str:
    """The one command mode of the problem's brake or throttle (all wheels)."""
    modes = {DEFAULT_MODES[kind]} if driver is None else set(driver.modes(kind).values())
    if len(modes) > 1:
        raise InputError(f"{key}: the {kind} commands mix modes {' and '.join(sorted(modes))} across wheels "
                         f"(driver.{kind}); one {kind} bound or rate scale cannot serve both", field=key)
    return modes.pop()


# ----------------------------------------------------------------------------------------- reconstruction

def _bounds(sec: Section, driver: DriverInputs | None) -> dict:
    out = {}
    for name in list(sec.data):
        key = sec.key(name)
        if name not in UNKNOWNS:
            raise InputError(f"{key}: unknown name; expected one of {', '.join(UNKNOWNS)}", field=key)
        kind = BOUND_KINDS[name]
        if kind is None:
            mode = _mode(driver, name, key)
            kind = "fraction" if mode == "lockup" else "force"
            try:
                out[name] = _pair(sec, name, kind)
            except InputError as exc:
                raise InputError(f"{exc} (the {name} commands are in {mode} mode, see driver.{name})",
                                 field=exc.field) from None
        else:
            out[name] = _pair(sec, name, kind)
    sec.done()
    return out


def _rate(raw: Any, kind: str, key: str) -> float:
    """A rate of ``kind`` per second: a plain number (SI per second) or a quantity string."""
    if _is_number(raw):
        return float(raw)
    if isinstance(raw, str):
        try:
            return to_si(raw, kind, key, per="s")
        except InputError:
            pass
    example = "5 (1/s) or '500 %/s'" if kind == "fraction" else "'5000 N/s' or '1000 lb/s'"
    raise InputError(f"{key} = {shown(raw)}: expected a {'lock-up' if kind == 'fraction' else 'force'} rate such as "
                     f"{example}", field=key)


def _rate_scales(sec: Section, driver: DriverInputs | None) -> dict:
    out = {}
    for name in list(sec.data):
        key = sec.key(name)
        if name not in RATE_SCALES:
            raise InputError(f"{key}: unknown key (valid keys here: {', '.join(RATE_SCALES)})", field=key)
        raw = sec.raw(name)
        if name == "steer":
            v = to_si(raw, "angular_rate", key)
        else:
            mode = _mode(driver, name, key)
            try:
                v = _rate(raw, "fraction" if mode == "lockup" else "force", key)
            except InputError as exc:
                raise InputError(f"{exc} (the {name} commands are in {mode} mode, see driver.{name})",
                                 field=key) from None
        if not v > 0:
            raise InputError(f"{key} = {shown(raw)}: expected a positive rate scale", field=key)
        out[name] = v
    sec.done()
    return out


def _reconstruction(sec: Section, simulation_end_time: float,
                    driver: DriverInputs | None = None) -> ReconstructionSettings:
    """``[reconstruction]`` -> :class:`ReconstructionSettings` (horizon default: the simulation's end time).

    ``driver`` gives the brake and throttle command modes that set the units of their bounds and rate
    scales (default: brake lock-up, throttle force).
    """
    key = sec.key("unknowns")
    unknowns = sec.raw("unknowns")
    if not (isinstance(unknowns, list) and all(isinstance(u, str) for u in unknowns)):
        raise InputError(f"{key} = {shown(unknowns)}: expected a list of names from {', '.join(UNKNOWNS)}", field=key)
    smoothing = sec.raw("smoothing", [0.05, 0.01])
    if not (isinstance(smoothing, list) and all(_is_number(e) for e in smoothing)):
        raise InputError(f"{sec.key('smoothing')} = {shown(smoothing)}: expected a list of numbers",
                         field=sec.key("smoothing"))
    horizon = sec.quantity("horizon", "time", None)
    if horizon is not None and not 0 < horizon <= 120:
        raise InputError(f"{sec.key('horizon')} = {shown(sec.raw('horizon'))}: expected (0, 120] s",
                         field=sec.key("horizon"))
    tolerance = sec.number("tolerance", 1e-7, lo=0, hi=1)
    if tolerance == 0:
        raise InputError(f"{sec.key('tolerance')} = {shown(sec.raw('tolerance'))}: expected a number in (0, 1]",
                         field=sec.key("tolerance"))
    known = sec.raw("known", [])
    if not (isinstance(known, list) and all(isinstance(u, str) for u in known)):
        raise InputError(f"{sec.key('known')} = {shown(known)}: expected a list of names from {', '.join(UNKNOWNS)}",
                         field=sec.key("known"))
    rate_scales = _rate_scales(sec.sub("rate_scales"), driver) if sec.has("rate_scales") else {}
    bounds = _bounds(sec.sub("bounds"), driver) if sec.has("bounds") else {}
    settings = ReconstructionSettings(
        unknowns=tuple(unknowns),
        horizon_s=simulation_end_time if horizon is None else horizon,
        intervals=_integer(sec, "intervals", 80, 2, 5000),
        substeps=_integer(sec, "substeps", 5, 1, 100),
        controls=sec.text("controls", "linear", ("linear", "constant")),
        brake_groups=sec.text("brake_groups", "axle", BRAKE_GROUPS),
        hessian=sec.text("hessian", "exact", HESSIANS),
        smoothing=tuple(float(e) for e in smoothing),
        max_iterations=_integer(sec, "max_iterations", 200, 1, 100000),
        stage_max_iterations=_integer(sec, "stage_max_iterations", 200, 1, 100000),
        load_iterations=_integer(sec, "load_iterations", 2, 1, 50),
        tolerance=tolerance,
        rate_scales=rate_scales,
        bounds=bounds,
        known=tuple(known),
    )
    sec.done()
    return settings


# ----------------------------------------------------------------------------------------------- CSV

class _Csv:
    """A CSV file's header and rows (``(row number, cells)``), cells stripped, blank lines skipped."""

    def __init__(self, sec: Section, base_dir: Path) -> None:
        key = sec.key("file")
        ref = sec.text("file")
        self.path = Path(base_dir) / ref
        text = read_text(self.path, key, encoding="utf-8-sig", prefix=f"{key} = {shown(ref)}: ")
        try:
            rows = [(n, [c.strip() for c in r]) for n, r in enumerate(csv.reader(io.StringIO(text, newline="")),
                                                                      start=1) if any(c.strip() for c in r)]
        except csv.Error as exc:
            raise InputError(f"{key} = {shown(ref)}: cannot read {self.path} ({exc})", field=key) from None
        if len(rows) < 2:
            raise InputError(f"{key} = {shown(ref)}: {self.path} has {'no header row' if not rows else 'no data rows'}; "
                             f"expected a header row and one row per sample", field=key)
        (hn, self.header), self.rows = rows[0], rows[1:]
        for n, cells in self.rows:
            if len(cells) != len(self.header):
                raise InputError(f"{self.path}: row {n} has {len(cells)} cells, the header (row {hn}) has "
                                 f"{len(self.header)}", field=key)

    def column(self, spec: Section, kind: str, times: bool = False) -> np.ndarray:
        """The column ``spec.column`` in SI (one unit factor), NaN for empty cells (refused if ``times``)."""
        col = spec.text("column")
        unit = spec.text("unit", "s") if times else spec.text("unit")
        check_unit(unit, kind, spec.key("unit"))
        factor = to_si(f"1 {unit}", kind, spec.key("unit"))
        if col not in self.header:
            raise InputError(f"{spec.key('column')} = {shown(col)}: no such column in {self.path}; its header has "
                             f"columns: {', '.join(map(repr, self.header))}", field=spec.key("column"))
        if self.header.count(col) > 1:
            raise InputError(f"{spec.key('column')} = {shown(col)}: {self.path} has {self.header.count(col)} columns "
                             f"named {shown(col)}", field=spec.key("column"))
        j = self.header.index(col)
        out = np.empty(len(self.rows))
        for i, (n, cells) in enumerate(self.rows):
            cell = cells[j]
            where = f"{self.path}: row {n}, column {shown(col)}"
            if cell == "":
                if times:
                    raise InputError(f"{where}: empty time cell ({spec.path}); every row needs a time",
                                     field=spec.path)
                out[i] = math.nan
                continue
            try:
                v = float(cell)
            except ValueError:
                raise InputError(f"{where}: {shown(cell)} is not a number ({spec.path}); expected a number"
                                 f"{'' if times else ' or an empty cell'}", field=spec.path) from None
            if math.isinf(v) or (times and math.isnan(v)):
                raise InputError(f"{where}: {shown(cell)} is not a finite number ({spec.path})", field=spec.path)
            out[i] = v * factor
            if times and i and not out[i] > out[i - 1]:
                word = "duplicate" if out[i] == out[i - 1] else "unsorted"
                pn, pcells = self.rows[i - 1]
                raise InputError(f"{where}: {word} time {shown(cell)} (row {pn}: {shown(pcells[j])}) ({spec.path}); expected "
                                 f"strictly increasing times", field=spec.path)
        return out

    def channel(self, spec: Section, kind: str) -> Channel:
        values = self.column(spec, kind)
        raw = spec.raw("sigma")
        sigma = to_si(raw, kind, spec.key("sigma"))
        if not sigma > 0:
            raise InputError(f"{spec.key('sigma')} = {shown(raw)}: expected a positive standard deviation",
                             field=spec.key("sigma"))
        spec.done()
        return Channel(values, sigma, name=spec.path)

    def times(self, spec: Section) -> np.ndarray:
        t = self.column(spec, "time", times=True)
        spec.done()
        return t


def _sigma(sec: Section, k: str, kind: str, default: str) -> float:
    raw = sec.raw(k, default)
    v = to_si(raw, kind, sec.key(k))
    if not v > 0:
        raise InputError(f"{sec.key(k)} = {shown(raw)}: expected a positive standard deviation", field=sec.key(k))
    return v


# ------------------------------------------------------------------------------------------ evidence

def _dataclass(path: Path, make: Any, *args: Any, **kwargs: Any) -> Any:
    """``make(*args, **kwargs)``, its :class:`InputError` naming the CSV file."""
    try:
        return make(*args, **kwargs)
    except InputError as exc:
        raise InputError(f"{path}: {exc}", field=exc.field) from None


def _track(sec: Section, base_dir: Path) -> Track:
    f = _Csv(sec, base_dir)
    time = f.times(sec.sub("time"))
    channels = {k: f.channel(sec.sub(k), kind) for k, kind in
                (("x", "length"), ("y", "length"), ("heading", "angle"), ("speed", "speed"),
                 ("yaw_rate", "angular_rate")) if k in ("x", "y") or sec.has(k)}
    raw = sec.raw("point", ["0 m", "0 m"])
    if not (isinstance(raw, list) and len(raw) == 2):
        raise InputError(f"{sec.key('point')} = {shown(raw)}: expected [forward, right], two lengths",
                         field=sec.key("point"))
    point = tuple(to_si(v, "length", f"{sec.key('point')}[{i}]") for i, v in enumerate(raw))
    sec.done()
    return _dataclass(f.path, Track, time, point_m=point, **channels)


def _edr(sec: Section, base_dir: Path, settings: ReconstructionSettings | None) -> EdrSpeed:
    if "time_offset_unknown" in sec.data:
        k = sec.key("time_offset_unknown")
        raise InputError(f"{k}: not a key; name edr_time_offset in reconstruction.unknowns to solve for the "
                         f"EDR's time offset", field=k)
    f = _Csv(sec, base_dir)
    time = f.times(sec.sub("time"))
    speed = f.channel(sec.sub("speed"), "speed")
    offset = sec.quantity("time_offset", "time", "0 s")
    unknown = settings is not None and "edr_time_offset" in settings.unknowns
    there = settings is not None and "edr_time_offset" in settings.bounds
    key = sec.key("time_offset_bounds")
    if sec.has("time_offset_bounds"):
        if there:
            raise InputError(f"{key}: the bounds are also given as reconstruction.bounds.edr_time_offset; "
                             f"give them once", field=key)
        bounds, where = _pair(sec, "time_offset_bounds", "time"), key
    elif there:
        bounds, where = settings.bounds["edr_time_offset"], "reconstruction.bounds.edr_time_offset"
    else:
        bounds, where = (offset - DEFAULT_EDR_OFFSET_HALF_RANGE_S, offset + DEFAULT_EDR_OFFSET_HALF_RANGE_S), "default"
    if not bounds[0] <= offset <= bounds[1]:
        k = sec.key("time_offset")
        raise InputError(f"{k} = {shown(sec.raw('time_offset'))}: outside its bounds [{bounds[0]:g}, {bounds[1]:g}] s "
                         f"({where})", field=k)
    sec.done()
    return _dataclass(f.path, EdrSpeed, time, speed, time_offset_s=offset, offset_unknown=unknown,
                      offset_bounds_s=bounds)


def _rest(sec: Section) -> RestPosition:
    heading = sec.quantity("heading", "angle", None)
    if heading is None and "sigma_heading" in sec.data:
        raise InputError(f"{sec.key('sigma_heading')}: given without {sec.key('heading')}",
                         field=sec.key("sigma_heading"))
    rest = RestPosition(x_m=sec.quantity("x", "length"), y_m=sec.quantity("y", "length"), heading_rad=heading,
                        sigma_position_m=_sigma(sec, "sigma_position", "length", "0.1 m"),
                        sigma_heading_rad=_sigma(sec, "sigma_heading", "angle", "2 deg"))
    sec.done()
    return rest


def _check_horizon(ev: Evidence, settings: ReconstructionSettings) -> None:
    """Every observation time (EDR at its nominal offset) in ``[0, horizon]``."""
    h = settings.horizon_s
    tol = 1e-9 * max(1.0, h)
    series = []
    if ev.track is not None:
        series.append(("evidence.track.time", ev.track.time_s, 0.0))
    if ev.edr is not None:
        series.append(("evidence.edr.time", ev.edr.time_s, ev.edr.time_offset_s))
    for key, t, offset in series:
        model = t + offset
        out = np.flatnonzero((model < -tol) | (model > h + tol))
        if len(out):
            i = out[0]
            clock = f" ({model[i]:g} s on the model's clock, time_offset {offset:g} s)" if offset else ""
            more = f"; {len(out)} samples lie outside" if len(out) > 1 else ""
            raise InputError(f"{key}: sample at {t[i]:g} s{clock} is outside the reconstruction horizon "
                             f"[0, {h:g}] s{more}", field=key)


def _evidence(sec: Section, base_dir: Path, settings: ReconstructionSettings | None = None) -> Evidence:
    """``[evidence]`` -> :class:`Evidence`, CSV files relative to ``base_dir``.

    With ``settings`` (the problem's ``[reconstruction]``), the EDR time offset is unknown when
    ``edr_time_offset`` is among the unknowns, and the observation times are checked against the horizon.
    """
    if settings is not None and "edr_time_offset" in settings.unknowns and not sec.has("edr"):
        raise InputError("reconstruction.unknowns: 'edr_time_offset' needs EDR speeds ([evidence.edr])",
                         field="reconstruction.unknowns")
    track = _track(sec.sub("track"), base_dir) if sec.has("track") else None
    edr = _edr(sec.sub("edr"), base_dir, settings) if sec.has("edr") else None
    rest = _rest(sec.sub("rest")) if sec.has("rest") else None
    sec.done()
    ev = Evidence(track=track, edr=edr, rest=rest)
    if settings is not None:
        _check_horizon(ev, settings)
    return ev

"""Strict loading of problem and vehicle files (TOML) into SI dataclasses.

Every key is checked: unknown keys, missing required keys, wrong types, bad units and out-of-range
values raise :class:`InputError` naming the key path and the value. The schema is documented in
``docs/problem-files.md`` and ``problems/vehicles/SCHEMA.md``.
"""

from __future__ import annotations

import difflib
from dataclasses import replace
import math
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from .controls import DriverInputs, Table
from .errors import InputError, InputWarning, unknown_key
from .evidence_loader import _evidence, _reconstruction
from .files import read_text
from .layout import WHEELS
from .model import DEFAULT_LOAD_ITERATIONS
from .problem import InitialState, Problem, SimulationControls
from .surface import Surface
from .units import check_unit, finite_number, shown, slope_to_si, to_si
from .vehicle import RolloffTable, Tire, Vehicle, Wheels


def _library() -> Path:
    """The vehicle library: the package data ``edsvs_opt.vehicles`` (``problems/vehicles`` of the
    repository), or that folder itself where an older editable install does not map the package."""
    try:
        return Path(str(resources.files("edsvs_opt.vehicles")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / "problems" / "vehicles"


LIBRARY = _library()
"""The vehicle library shipped with the package."""

_REQUIRED = object()

DEFAULT_END_TIME_S = 10.0
"""``simulation.end_time`` when the problem has no ``[simulation]`` table."""


class Section:
    """One TOML table read strictly: every key taken once, the rest reported as unknown."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, dict):
            raise InputError(f"{path} = {shown(data)}: expected a table ([{path}])", field=path)
        self.data, self.path, self.used = data, path, set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def has(self, k: str) -> bool:
        self.used.add(k)  # a key asked about is a key of the schema
        return k in self.data

    def raw(self, k: str, default: Any = _REQUIRED) -> Any:
        self.used.add(k)
        if k not in self.data:
            if default is _REQUIRED:
                typo = self.misspelt(k)
                if typo is not None:  # 'speeed' given for 'speed': the unknown key is the mistake (the
                    # table's other keys are not known yet: no list of them, which would be incomplete)
                    raise InputError(f"{self.key(typo)}: unknown key; did you mean {shown(k)}?", field=self.key(typo))
                raise InputError(f"{self.key(k)}: missing required key", field=self.key(k))
            return default
        return self.data[k]

    def misspelt(self, k: str) -> str | None:
        """A key of the table, not (yet) asked for, that looks like a misspelling of ``k`` (one letter off:
        close enough that no two keys of one table are as close)."""
        others = [str(x) for x in self.data if x not in self.used]
        hit = difflib.get_close_matches(k, others, n=1, cutoff=0.8)
        return hit[0] if hit else None

    def quantity(self, k: str, kind: str, default: Any = _REQUIRED) -> float:
        v = self.raw(k, default)
        return v if v is default and not isinstance(default, (str, int)) else to_si(v, kind, self.key(k))

    def number(self, k: str, default: Any = _REQUIRED, lo: float = -math.inf, hi: float = math.inf) -> float:
        v = self.raw(k, default)
        if not finite_number(v) or not (lo <= v <= hi):
            rng = "" if math.isinf(lo) and math.isinf(hi) else f" in [{lo:g}, {hi:g}]"
            raise InputError(f"{self.key(k)} = {shown(v)}: expected a finite number{rng}", field=self.key(k))
        return float(v)

    def text(self, k: str, default: Any = _REQUIRED, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(k, default)
        if not isinstance(v, str):
            raise InputError(f"{self.key(k)} = {shown(v)}: expected a string", field=self.key(k))
        if choices is not None and v not in choices:
            raise InputError(f"{self.key(k)} = {shown(v)}: expected one of {', '.join(choices)}", field=self.key(k))
        return v

    def boolean(self, k: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise InputError(f"{self.key(k)} = {shown(v)}: expected true or false", field=self.key(k))
        return v

    def sub(self, k: str, default: Any = _REQUIRED) -> "Section":
        return Section(self.raw(k, default), self.key(k))

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise unknown_key(self.key(extra[0]), extra[0], self.used)


MAX_DEPTH = 16
"""Deepest nesting of tables and arrays a problem or vehicle file may hold (real files need 4)."""

MAX_TOML_BYTES = 5_000_000
"""Largest problem or vehicle file read."""


def _depth(data: Any) -> int:
    """Nesting depth of parsed TOML (tables and arrays), without recursion."""
    deepest, todo = 0, [(data, 1)]
    while todo:
        node, d = todo.pop()
        deepest = max(deepest, d)
        if d <= MAX_DEPTH:
            todo += [(v, d + 1) for v in (node.values() if isinstance(node, dict) else node)
                     if isinstance(v, (dict, list))]
    return deepest


def _duplicate_key(text: str) -> str:
    """The key of the first line at which ``text`` redefines a value (``vehicle.mass``, line 38)."""
    lines = text.splitlines(keepends=True)
    lo, hi = 1, len(lines)  # the shortest prefix that fails so holds the duplicate in its last line
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            tomllib.loads("".join(lines[:mid]))
            lo = mid + 1
        except (tomllib.TOMLDecodeError, RecursionError, ValueError) as exc:
            if "overwrite" in str(exc):
                hi = mid
            else:
                lo = mid + 1
    line = lines[lo - 1] if lines else ""
    key = line.split("=", 1)[0].strip() if "=" in line else line.strip()
    table = next((h.strip().strip("[]").strip() for h in reversed(lines[:lo - 1]) if h.lstrip().startswith("[")), "")
    return f"{table + '.' if table else ''}{key}, line {lo}"


def read_toml(path: Path) -> dict:
    """The parsed TOML file ``path``: a regular UTF-8 file, valid TOML, at most :data:`MAX_DEPTH` deep.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it (a duplicated key by its name and line).
    """
    text = read_text(path, str(path), limit=MAX_TOML_BYTES)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        if "overwrite a value" in str(exc):
            raise InputError(f"{path}: duplicate key {_duplicate_key(text)}; expected each key once",
                             field=str(path)) from None
        raise InputError(f"{path}: not valid TOML ({exc})", field=str(path)) from None
    except RecursionError:
        raise InputError(f"{path}: not valid TOML (nested too deeply; expected at most {MAX_DEPTH} levels)",
                         field=str(path)) from None
    except ValueError:  # an integer of more than 4300 digits (Python's limit of int(str))
        raise InputError(f"{path}: not valid TOML (an integer of more than 4300 digits); expected a finite number",
                         field=str(path)) from None
    if _depth(data) > MAX_DEPTH:
        raise InputError(f"{path}: nested too deeply; expected at most {MAX_DEPTH} levels of tables and arrays",
                         field=str(path))
    return data


# ----------------------------------------------------------------------------------------------- vehicle

TIRE_KEYS = ("cornering_stiffness", "mu_peak", "mu_slide", "slip_at_peak", "dual", "antilock")


def _tire(sec: Section, where: str) -> Tire:
    t = Tire(
        cornering_stiffness_N_per_rad=sec.quantity("cornering_stiffness", "stiffness"),
        mu_peak=sec.number("mu_peak"),
        mu_slide=sec.number("mu_slide"),
        slip_at_peak=sec.quantity("slip_at_peak", "fraction", "15 %"),
        dual=sec.boolean("dual", False),
        antilock=sec.number("antilock", 0.0),
        where=where,
    )
    sec.done()
    return t


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def vehicle_from_dict(data: dict, where: str = "vehicle") -> Vehicle:
    """A :class:`Vehicle` from the parsed content of a vehicle file (see ``problems/vehicles/SCHEMA.md``)."""
    top = Section(data, "")
    v = top.sub("vehicle")
    tires = top.sub("tires")
    axle = {k: tires.sub(k).data for k in ("front", "rear")}
    per: dict[str, Tire] = {}
    for w in WHEELS:
        merged = _merge(axle["front" if w[1] == "f" else "rear"], tires.sub(w, {}).data)
        for k in merged:
            if k not in TIRE_KEYS:
                src = f"tires.{w}" if k in tires.data.get(w, {}) else f"tires.{'front' if w[1] == 'f' else 'rear'}"
                raise unknown_key(f"{src}.{k}", k, TIRE_KEYS)
        per[w] = _tire(Section(merged, f"tires.{w}"), f"tires.{w}")
    tires.done()
    rolloff = RolloffTable()
    if top.has("rolloff"):
        r = top.sub("rolloff")
        rolloff = RolloffTable(tuple(float(s) for s in _numbers(r, "slip")), tuple(float(x) for x in _numbers(r, "rolloff")))
        r.done()
    veh = Vehicle(
        name=v.text("name"),
        source=v.text("source"),
        mass_kg=v.quantity("mass", "mass"),
        yaw_inertia_kgm2=v.quantity("yaw_inertia", "inertia"),
        cg_to_front_axle_m=v.quantity("cg_to_front_axle", "length"),
        cg_to_rear_axle_m=v.quantity("cg_to_rear_axle", "length"),
        cg_height_m=v.quantity("cg_height", "length"),
        track_front_m=v.quantity("track_front", "length"),
        track_rear_m=v.quantity("track_rear", "length"),
        roll_couple_front=v.number("roll_couple_front", lo=0, hi=1),
        length_m=v.quantity("length", "length"),
        width_m=v.quantity("width", "length"),
        front_overhang_m=v.quantity("front_overhang", "length", None),
        steer_ratio=v.number("steer_ratio", 16.0, lo=1, hi=100),
        max_steer_rad=v.quantity("max_steer", "angle", "35 deg"),
        ackermann=v.number("ackermann", 0.0, lo=0, hi=1),
        tires=Wheels(**per),
        rolloff=rolloff,
    )
    v.done()
    top.done()
    return veh


def _numbers(sec: Section, k: str) -> list[float]:
    v = sec.raw(k)
    if not isinstance(v, list) or not all(finite_number(x) for x in v):
        raise InputError(f"{sec.key(k)} = {shown(v)}: expected a list of finite numbers", field=sec.key(k))
    return v


def load_vehicle(path: str | Path) -> Vehicle:
    """Load a vehicle file (TOML)."""
    return vehicle_from_dict(read_toml(Path(path)))


def _resolve_vehicle_file(ref: str, base: Path, field: str) -> Path:
    for cand in (base / ref, LIBRARY / ref, LIBRARY / f"{ref}.toml"):
        if cand.is_file():
            return cand
    names = ", ".join(sorted(p.stem for p in LIBRARY.glob("*.toml")))
    raise InputError(f"{field} = {shown(ref)}: no such vehicle file (relative to {base}) or library vehicle; "
                     f"library: {names}", field=field)


# ----------------------------------------------------------------------------------------------- driver

def _table(sec: Section, index_kind: str, index_unit: str, value: Callable[[Any, str], float]) -> Table:
    pts = sec.raw("points")
    if not isinstance(pts, list) or not pts:
        raise InputError(f"{sec.key('points')} = {shown(pts)}: expected a list of [index, value] rows", field=sec.key("points"))
    at, vals = [], []
    for i, row in enumerate(pts):
        f = f"{sec.key('points')}[{i}]"
        if not (isinstance(row, list) and len(row) == 2 and all(finite_number(x) for x in row)):
            raise InputError(f"{f} = {shown(row)}: expected a row [index, value] of two finite numbers", field=f)
        at.append(to_si(f"{row[0]} {index_unit}", index_kind, f))
        vals.append(value(row[1], f))
    return Table(tuple(at), tuple(vals), where=sec.path)


def _driver(sec: Section, vehicle: Vehicle) -> DriverInputs:
    index = sec.text("index", "time", ("time", "distance"))
    index_kind = "time" if index == "time" else "length"
    default_unit = "s" if index == "time" else "m"

    def index_unit(s: Section) -> str:
        u = s.text("index_unit", default_unit)
        check_unit(u, index_kind, s.key("index_unit"))
        return u

    steer = Table.constant(0.0)
    if sec.has("steer"):
        s = sec.sub("steer")
        kind = s.text("input", "road_wheel", ("road_wheel", "steering_wheel"))
        unit = s.text("unit")
        check_unit(unit, "angle", s.key("unit"))
        ratio = vehicle.steer_ratio if kind == "steering_wheel" else 1.0
        steer = _table(s, index_kind, index_unit(s), lambda v, f: to_si(f"{v} {unit}", "angle", f) / ratio)
        s.done()
    out: dict[str, Any] = {"index": index, "steer": steer}
    for kind in ("brake", "throttle"):
        entries = sec.raw(kind, [])
        if isinstance(entries, dict):
            entries = [entries]
        if not isinstance(entries, list):
            raise InputError(f"driver.{kind} = {shown(entries)}: expected [[driver.{kind}]] tables", field=f"driver.{kind}")
        tables, modes = {}, {}
        for i, e in enumerate(entries):
            s = Section(e, f"driver.{kind}[{i}]")
            wheels = s.raw("wheels", list(WHEELS))
            if not isinstance(wheels, list) or not wheels or any(w not in WHEELS for w in wheels):
                raise InputError(f"{s.key('wheels')} = {shown(wheels)}: expected a list of wheels from {', '.join(WHEELS)}",
                                 field=s.key("wheels"))
            mode = s.text("mode", "lockup" if kind == "brake" else "force", ("lockup", "force"))
            unit = s.text("unit")
            vkind = "fraction" if mode == "lockup" else "force"
            check_unit(unit, vkind, s.key("unit"))
            t = _table(s, index_kind, index_unit(s), lambda v, f: to_si(f"{v} {unit}", vkind, f))
            s.done()
            for w in wheels:
                if w in tables:
                    raise InputError(f"{s.key('wheels')}: wheel {shown(w)} already has a {kind} table", field=s.key("wheels"))
                tables[w], modes[w] = t, mode
        out[kind], out[f"{kind}_modes"] = tables, modes
    sec.done()
    return DriverInputs(**out)


# ----------------------------------------------------------------------------------------------- problem

def _priors(sec: Section) -> tuple:
    """``[uncertainty]``: parameter paths (quoted dotted keys or nested tables) to distributions."""
    from .distributions import parse_distribution
    from .paths import parameter_path

    flat, todo = [], [(k, k, v) for k, v in sec.data.items()]
    while todo:
        top, k, v = todo.pop(0)
        if isinstance(v, dict):
            todo += [(top, f"{k}.{kk}", vv) for kk, vv in v.items()]
        else:
            flat.append((top, k, v))
    out = []
    for top, k, v in flat:
        sec.used.add(top)
        field = f"uncertainty.{k}"
        path = parameter_path(k, field=field)
        out.append((path.path, parse_distribution(v, path, field)))
    if not out:
        raise InputError("[uncertainty]: expected at least one parameter path = distribution", field="uncertainty")
    sec.done()
    return tuple(out)


def load_problem(path: str | Path) -> Problem:
    """Load a problem file (TOML): vehicle, surface, initial state, driver tables, simulation controls.

    A reconstruction adds ``[reconstruction]`` (the unknowns, the transcription) and ``[evidence]``
    (track, EDR and rest observations, CSV files relative to the problem file); both or neither
    (see :mod:`edsvs_opt.evidence_loader`).

    Parameters
    ----------
    path : str or Path
        The problem file. A vehicle ``file`` is looked up relative to it, then in the library.

    Raises
    ------
    InputError
        On any unknown or missing key, bad unit or out-of-range value, naming the key and value.
    """
    path = Path(path)
    try:
        return _load_problem(path)
    except InputError as exc:
        raise _in_given_units(exc, path) from None


def _raw_value(data: dict, dotted: str) -> Any:
    """The value at ``a.b.c`` in a TOML dict, or None."""
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _in_given_units(exc: InputError, path: Path) -> InputError:
    """The error with the value as the user wrote it: ``initial.speed = '500 mph' (223.52 m/s): ...``.

    Range checks run on SI values; the problem file's text (with its unit) is what the user knows.
    """
    text, field = str(exc), exc.field
    if not field or not text.startswith(f"{field} = "):
        return exc
    try:
        raw = _raw_value(read_toml(path), field)
    except InputError:
        return exc
    head, sep, tail = text.partition(": ")
    if not isinstance(raw, str) or not sep or shown(raw) in head:
        return exc
    value = head[len(field) + 3:]
    return InputError(f"{field} = {shown(raw)} ({value}): {tail}", field=field)


def _warn_unused_by_reconstruction(sec: Section, sim: SimulationControls, step_s: float) -> None:
    """One warning per ``[simulation]`` key that a reconstruction does not use: its step is
    horizon / (intervals * substeps), its rows are every step."""
    if "timestep" in sec.data and not math.isclose(sim.timestep_s, step_s, rel_tol=1e-9):
        warnings.warn(InputWarning(
            f"simulation.timestep = {shown(sec.data['timestep'])}: not used by 'edsvs-opt reconstruct', whose step "
            f"is horizon / (intervals * substeps) = {step_s:g} s; it sets the step of 'edsvs-opt simulate' only"),
            stacklevel=3)
    if "output_interval" in sec.data:
        warnings.warn(InputWarning(
            f"simulation.output_interval = {shown(sec.data['output_interval'])}: not used by 'edsvs-opt "
            f"reconstruct', which writes a row per step ({step_s:g} s); it applies to 'edsvs-opt simulate' only"),
            stacklevel=3)


def _load_problem(path: Path) -> Problem:
    top = Section(read_toml(path), "")
    meta = top.sub("problem", {})
    name = meta.text("name", path.stem)
    meta.text("description", "")
    units = meta.text("units", "us", ("us", "si"))
    meta.done()

    vsec = top.sub("vehicle")
    ref = vsec.raw("file", None)
    over = {k: val for k, val in vsec.data.items() if k != "file"}
    vsec.used |= set(vsec.data)
    if ref is not None:
        if not isinstance(ref, str):
            raise InputError(f"vehicle.file = {shown(ref)}: expected a path string", field="vehicle.file")
        base = read_toml(_resolve_vehicle_file(ref, path.parent, "vehicle.file"))
        tires_over = over.pop("tires", {})
        rolloff_over = over.pop("rolloff", None)
        data = _merge(base, {"vehicle": over, "tires": tires_over})
        if rolloff_over is not None:
            data["rolloff"] = rolloff_over
    else:
        data = {"vehicle": {k: v for k, v in over.items() if k not in ("tires", "rolloff")}}
        data |= {k: over[k] for k in ("tires", "rolloff") if k in over}
    vehicle = vehicle_from_dict(data)

    surface = Surface()
    if top.has("surface"):
        s = top.sub("surface")
        surface = Surface(grade=slope_to_si(s.raw("grade", 0.0), "surface.grade"),
                          cross_slope=slope_to_si(s.raw("cross_slope", 0.0), "surface.cross_slope"),
                          friction_factor=s.number("friction_factor", 1.0))
        s.done()

    i = top.sub("initial")
    initial = InitialState(
        x_m=i.quantity("x", "length", "0 m"), y_m=i.quantity("y", "length", "0 m"),
        heading_rad=i.quantity("heading", "angle", "0 deg"), speed_mps=i.quantity("speed", "speed"),
        sideslip_rad=i.quantity("sideslip", "angle", "0 deg"),
        yaw_rate_radps=i.quantity("yaw_rate", "angular_rate", "0 deg/s"),
    )
    i.done()

    driver = _driver(top.sub("driver"), vehicle) if top.has("driver") else DriverInputs()

    given = "simulation" in top.data  # without the table every default applies; in it, end_time is required
    s = top.sub("simulation", {})
    li = s.raw("load_iterations", DEFAULT_LOAD_ITERATIONS)
    if isinstance(li, bool) or not isinstance(li, int):
        raise InputError(f"simulation.load_iterations = {shown(li)}: expected an integer 1..50",
                         field="simulation.load_iterations")
    sim = SimulationControls(
        timestep_s=s.quantity("timestep", "time", "1 ms"),
        output_interval_s=s.quantity("output_interval", "time", "10 ms"),
        end_time_s=s.quantity("end_time", "time", _REQUIRED if given else f"{DEFAULT_END_TIME_S:g} s"),
        rest_speed_mps=s.quantity("rest_speed", "speed", "0.02 m/s"),
        load_iterations=li,
    )
    s.done()

    reconstruction = evidence = None
    if top.has("reconstruction") != top.has("evidence"):
        given, missing = ("reconstruction", "evidence")
        if "evidence" in top.data:
            given, missing = missing, given
        raise InputError(f"[{given}] given without [{missing}]: a reconstruction needs both (the unknowns in "
                         f"[reconstruction], the observations in [evidence])", field=missing)
    if top.has("reconstruction"):
        reconstruction = _reconstruction(top.sub("reconstruction"), sim.end_time_s, driver)
        evidence = _evidence(top.sub("evidence"), path.parent, reconstruction)
        reconstruction = reconstruction.with_pose_defaults(evidence)
        _warn_unused_by_reconstruction(s, sim, reconstruction.timestep_s)
        if top.has("uncertainty"):
            reconstruction = replace(reconstruction, priors=_priors(top.sub("uncertainty")))
    elif top.has("uncertainty"):
        raise InputError("[uncertainty] given without [reconstruction]: priors widen a reconstruction's interval "
                         "(for a forward run, vary parameters with 'edsvs-opt sweep')", field="uncertainty")
    top.done()
    return Problem(name=name, vehicle=vehicle, surface=surface, initial=initial, driver=driver, simulation=sim,
                   units=units, path=path, evidence=evidence, reconstruction=reconstruction)

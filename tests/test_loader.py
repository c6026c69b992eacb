"""loader.py: strict reading of problem and vehicle files (TOML) into SI dataclasses.

Every test writes a small TOML file in ``tmp_path``: a complete valid problem (``base()``), then a
variant of it. Bad input must give an :class:`InputError` whose one-line message names the key path
and the value.
"""

import copy
import dataclasses
import json
import math
import shutil
from pathlib import Path

import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.loader import LIBRARY
from edsvs_opt.model import DEFAULT_LOAD_ITERATIONS
from edsvs_opt.vehicle import DEFAULT_ROLLOFF, DEFAULT_ROLLOFF_SLIP
from dotted import delp, setp

LIBRARY_NAMES = sorted(p.stem for p in LIBRARY.glob("*.toml"))


# --------------------------------------------------------------------------------- a tiny TOML writer

def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(v)


def dumps(data: dict, prefix: str = "") -> str:
    """TOML text of nested dicts (tables) and lists of dicts (arrays of tables)."""
    lines, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{k} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + dumps(v, name + ".")
    for k, v in arrays:
        for item in v:
            name = f"{prefix}{k}"
            out += f"\n[[{name}]]\n" + dumps(item, name + ".")
    return out


# --------------------------------------------------------------------------------- problems

VEHICLE = {
    "name": "Test sedan",
    "source": "made up for the tests",
    "mass": "1500 kg",
    "yaw_inertia": "2500 kg*m^2",
    "cg_to_front_axle": "1.2 m",
    "cg_to_rear_axle": "1.5 m",
    "cg_height": "0.55 m",
    "track_front": "1.5 m",
    "track_rear": "1.5 m",
    "roll_couple_front": 0.55,
    "length": "4.5 m",
    "width": "1.8 m",
    "tires": {
        "front": {"cornering_stiffness": "60000 N/rad", "mu_peak": 0.9, "mu_slide": 0.7},
        "rear": {"cornering_stiffness": "55000 N/rad", "mu_peak": 0.9, "mu_slide": 0.7},
    },
}


def base() -> dict:
    """A complete, minimal valid problem: inline vehicle, initial speed, end time."""
    return {
        "problem": {},
        "vehicle": copy.deepcopy(VEHICLE),
        "initial": {"speed": "45 mph"},
        "simulation": {"end_time": "2 s"},
    }


def vehicle_file() -> dict:
    """The content of a vehicle file with the same car as ``base()``."""
    v = copy.deepcopy(VEHICLE)
    tires = v.pop("tires")
    return {"vehicle": v, "tires": tires}


def write(tmp_path: Path, data, name: str = "problem.toml") -> Path:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(data if isinstance(data, str) else dumps(data))
    return p


def load(tmp_path: Path, data) -> edsvs_opt.Problem:
    return edsvs_opt.load_problem(write(tmp_path, data))


def error(tmp_path: Path, data) -> InputError:
    with pytest.raises(InputError) as e:
        load(tmp_path, data)
    msg = str(e.value)
    assert "\n" not in msg, "the message is one line"
    return e.value


def with_(**changes) -> dict:
    """``base()`` with dotted keys set (``with_(**{"initial.speed": 3})``); None deletes the key."""
    d = base()
    for k, v in changes.items():
        delp(d, k) if v is None else setp(d, k, v)
    return d


def test_writer_round_trip():
    import tomllib

    d = base()
    d["driver"] = {"steer": {"unit": "deg", "points": [[0.0, 0.0], [1, 2.5]]},
                   "brake": [{"unit": "%", "points": [[0, 0]]}, {"unit": "%", "wheels": ["lr"], "points": [[0, 1]]}]}
    assert tomllib.loads(dumps(d)) == d


# --------------------------------------------------------------------------------- valid problems

def test_minimal_problem_loads_with_documented_defaults(tmp_path):
    p = load(tmp_path, base())
    assert isinstance(p, edsvs_opt.Problem)
    # [problem]: name = file stem, units = us
    assert p.name == "problem" and p.units == "us" and p.path == tmp_path / "problem.toml"
    # [vehicle]
    v = p.vehicle
    assert v.name == "Test sedan" and v.source == "made up for the tests"
    assert v.mass_kg == 1500.0 and v.yaw_inertia_kgm2 == 2500.0
    assert (v.cg_to_front_axle_m, v.cg_to_rear_axle_m, v.cg_height_m) == (1.2, 1.5, 0.55)
    assert (v.track_front_m, v.track_rear_m, v.roll_couple_front) == (1.5, 1.5, 0.55)
    assert (v.length_m, v.width_m) == (4.5, 1.8)
    assert v.front_overhang_m == pytest.approx(0.2 * 4.5)      # default 0.2 * length
    assert v.steer_ratio == 16.0                               # default 16
    assert v.max_steer_rad == pytest.approx(math.radians(35))  # default 35 deg
    assert v.ackermann == 0.0                                  # default 0
    assert v.rolloff.slip == DEFAULT_ROLLOFF_SLIP and v.rolloff.rolloff == DEFAULT_ROLLOFF
    # tires: front/rear apply to both wheels of the axle; slip_at_peak 15 %, single, no antilock
    for w, c in (("lf", 60000.0), ("rf", 60000.0), ("lr", 55000.0), ("rr", 55000.0)):
        t = v.tires[w]
        assert t.cornering_stiffness_N_per_rad == c and (t.mu_peak, t.mu_slide) == (0.9, 0.7)
        assert t.slip_at_peak == pytest.approx(0.15) and t.dual is False and t.antilock == 0.0
    # [surface]: level, friction factor 1
    assert (p.surface.grade, p.surface.cross_slope, p.surface.friction_factor) == (0.0, 0.0, 1.0)
    # [initial]: only the speed is required
    i = p.initial
    assert i.speed_mps == pytest.approx(20.1168, rel=1e-12)
    assert (i.x_m, i.y_m, i.heading_rad, i.sideslip_rad, i.yaw_rate_radps) == (0, 0, 0, 0, 0)
    # [driver]: by time, no steer, no brake, no throttle
    d = p.driver
    assert d.index == "time" and d.max_steer() == 0.0 and dict(d.brake) == {} and dict(d.throttle) == {}
    assert d.modes("brake") == dict.fromkeys(("lf", "rf", "lr", "rr"), "lockup")
    assert d.modes("throttle") == dict.fromkeys(("lf", "rf", "lr", "rr"), "force")
    # [simulation]: 1 ms step, 10 ms output, rest at 0.02 m/s
    s = p.simulation
    assert s.end_time_s == 2.0
    assert s.timestep_s == pytest.approx(1e-3) and s.output_interval_s == pytest.approx(1e-2)
    assert s.rest_speed_mps == pytest.approx(0.02) and s.load_iterations == DEFAULT_LOAD_ITERATIONS


def test_every_optional_key_is_read(tmp_path):
    d = base()
    d["problem"] = {"name": "Everything", "description": "all keys", "units": "si"}
    d["vehicle"] |= {"front_overhang": "0.8 m", "steer_ratio": 15.0, "max_steer": "30 deg", "ackermann": 0.5}
    d["vehicle"]["tires"]["rear"] |= {"slip_at_peak": "12 %", "dual": True, "antilock": 0.5}
    d["vehicle"]["tires"]["lf"] = {"mu_peak": 0.8}
    d["vehicle"]["rolloff"] = {"slip": [0.0, 0.1, 0.2], "rolloff": [1.0, 0.6, 0.3]}
    d["surface"] = {"grade": "-6 %", "cross_slope": "2 deg", "friction_factor": 0.8}
    d["initial"] = {"x": "10 ft", "y": "-2 m", "heading": "90 deg", "speed": "30 km/h", "sideslip": "2 deg",
                    "yaw_rate": "5 deg/s"}
    d["driver"] = {"index": "time",
                   "steer": {"input": "road_wheel", "unit": "deg", "index_unit": "ms", "points": [[0, 0], [500, 3]]},
                   "brake": [{"wheels": ["lf", "rf"], "mode": "force", "unit": "lbf", "points": [[0, 0], [1, 500]]}],
                   "throttle": [{"wheels": ["lr", "rr"], "mode": "force", "unit": "N", "points": [[0, 100]]}]}
    d["simulation"] = {"timestep": "2 ms", "output_interval": "20 ms", "end_time": "3 s", "rest_speed": "0.1 m/s",
                       "load_iterations": 3}
    p = load(tmp_path, d)
    assert p.name == "Everything" and p.units == "si"
    v = p.vehicle
    assert (v.front_overhang_m, v.steer_ratio, v.ackermann) == (0.8, 15.0, 0.5)
    assert v.max_steer_rad == pytest.approx(math.radians(30))
    assert v.tires.lf.mu_peak == 0.8 and v.tires.rf.mu_peak == 0.9 and v.tires.lf.mu_slide == 0.7
    assert v.tires.lr.dual and v.tires.rr.dual and not v.tires.lf.dual
    assert v.tires.rr.slip_at_peak == pytest.approx(0.12) and v.tires.rr.antilock == 0.5
    assert v.rolloff.slip == (0.0, 0.1, 0.2) and v.rolloff.rolloff == (1.0, 0.6, 0.3)
    assert p.surface.grade == pytest.approx(-0.06)
    assert p.surface.cross_slope == pytest.approx(math.tan(math.radians(2)))
    assert p.surface.friction_factor == 0.8
    i = p.initial
    assert i.x_m == pytest.approx(3.048) and i.y_m == -2.0 and i.heading_rad == pytest.approx(math.pi / 2)
    assert i.speed_mps == pytest.approx(30 / 3.6) and i.sideslip_rad == pytest.approx(math.radians(2))
    assert i.yaw_rate_radps == pytest.approx(math.radians(5))
    assert p.driver.steer.at == pytest.approx((0.0, 0.5)) and p.driver.steer.values[-1] == pytest.approx(math.radians(3))
    assert p.driver.brake["lf"].values[-1] == pytest.approx(500 * 4.4482216152605)
    assert set(p.driver.brake) == {"lf", "rf"} and p.driver.brake_modes == {"lf": "force", "rf": "force"}
    assert set(p.driver.throttle) == {"lr", "rr"} and p.driver.throttle["rr"].values == (100.0,)
    s = p.simulation
    assert (s.timestep_s, s.output_interval_s, s.end_time_s) == pytest.approx((0.002, 0.02, 3.0))
    assert s.rest_speed_mps == pytest.approx(0.1) and s.load_iterations == 3


def test_brake_defaults_to_lockup_on_every_wheel(tmp_path):
    d = base()
    d["driver"] = {"brake": [{"unit": "%", "points": [[0, 0], [1, 80]]}]}
    p = load(tmp_path, d)
    assert set(p.driver.brake) == {"lf", "rf", "lr", "rr"}
    assert p.driver.modes("brake") == dict.fromkeys(("lf", "rf", "lr", "rr"), "lockup")
    assert p.driver.brake["rr"].values == pytest.approx((0.0, 0.8))


def test_range_errors_show_the_value_as_written(tmp_path):
    # checked in SI, reported in the file's own text first
    e = error(tmp_path, with_(**{"initial.speed": "300 mph"}))
    assert str(e) == "initial.speed = '300 mph' (134.112 m/s): expected at most 100 m/s (224 mph)"
    assert e.field == "initial.speed"
    e = error(tmp_path, with_(**{"vehicle.mass": "-3000 lb"}))
    assert str(e).startswith("vehicle.mass = '-3000 lb' (") and e.field == "vehicle.mass"
    # a plain number is already SI: nothing to add
    e = error(tmp_path, with_(**{"initial.speed": 150}))
    assert str(e) == "initial.speed = 150.0 m/s: expected at most 100 m/s (224 mph)"


def test_plain_numbers_are_si(tmp_path):
    p = load(tmp_path, with_(**{"initial.speed": 20, "vehicle.mass": 1400, "simulation.end_time": 1.5}))
    assert p.initial.speed_mps == 20.0 and p.vehicle.mass_kg == 1400.0 and p.simulation.end_time_s == 1.5


def test_steering_wheel_input_is_divided_by_the_steer_ratio(tmp_path):
    d = with_(**{"vehicle.steer_ratio": 15.0})
    d["driver"] = {"steer": {"input": "steering_wheel", "unit": "deg", "points": [[0, 0], [1, 90], [2, -45]]}}
    p = load(tmp_path, d)
    assert p.driver.steer.values == pytest.approx((0.0, math.radians(6), math.radians(-3)), rel=1e-12)
    d["driver"]["steer"]["input"] = "road_wheel"
    d["driver"]["steer"]["points"] = [[0, 0], [1, 6]]
    assert load(tmp_path, d).driver.steer.values == pytest.approx((0.0, math.radians(6)), rel=1e-12)


def test_steering_wheel_uses_the_library_vehicles_ratio(tmp_path):
    d = base()
    d["vehicle"] = {"file": "ford_escort"}  # no steer_ratio in the file: default 16
    d["driver"] = {"steer": {"input": "steering_wheel", "unit": "deg", "points": [[0, 0], [1, 160]]}}
    p = load(tmp_path, d)
    assert p.vehicle.steer_ratio == 16.0
    assert p.driver.steer.values[-1] == pytest.approx(math.radians(10), rel=1e-12)


def test_distance_index_in_feet(tmp_path):
    d = base()
    d["driver"] = {"index": "distance",
                   "steer": {"unit": "deg", "index_unit": "ft", "points": [[0, 0], [100, 2]]},
                   "brake": [{"unit": "%", "index_unit": "ft", "points": [[0, 0], [50, 50]]},
                             ]}
    p = load(tmp_path, d)
    assert p.driver.index == "distance"
    assert p.driver.steer.at == pytest.approx((0.0, 30.48), rel=1e-12)
    assert p.driver.brake["lf"].at == pytest.approx((0.0, 15.24), rel=1e-12)
    assert p.driver.brake["lf"].values == pytest.approx((0.0, 0.5))


def test_distance_index_defaults_to_metres(tmp_path):
    d = base()
    d["driver"] = {"index": "distance", "steer": {"unit": "deg", "points": [[0, 0], [100, 2]]}}
    assert load(tmp_path, d).driver.steer.at == (0.0, 100.0)


def test_time_index_unit(tmp_path):
    d = base()
    d["driver"] = {"steer": {"unit": "deg", "index_unit": "ms", "points": [[0, 0], [250, 2]]}}
    assert load(tmp_path, d).driver.steer.at == pytest.approx((0.0, 0.25))


def test_single_brake_table_without_double_brackets(tmp_path):
    d = base()
    d["driver"] = {"brake": {"unit": "%", "wheels": ["lr"], "points": [[0, 30]]}}
    p = load(tmp_path, d)
    assert set(p.driver.brake) == {"lr"} and p.driver.brake["lr"].values == pytest.approx((0.3,))


# --------------------------------------------------------------------------------- vehicle files

def _bmw_problem(ref: str) -> dict:
    d = base()
    d["vehicle"] = {"file": ref, "mass": "3000 lb", "tires": {"front": {"mu_peak": 0.95}}}
    return d


def _same_except(a, b, names):
    for f in dataclasses.fields(a):
        if f.name not in names:
            assert getattr(a, f.name) == getattr(b, f.name), f.name


def test_overrides_of_a_vehicle_file_keep_the_rest(tmp_path):
    (tmp_path / "vehicles").mkdir()
    shutil.copy(LIBRARY / "bmw_320i.toml", tmp_path / "vehicles" / "bmw_320i.toml")
    ref = edsvs_opt.load_vehicle(LIBRARY / "bmw_320i.toml")
    p = load(tmp_path, _bmw_problem("vehicles/bmw_320i.toml"))  # relative to the problem file
    v = p.vehicle
    assert v.mass_kg == pytest.approx(3000 * 0.45359237, rel=1e-12)
    _same_except(v, ref, {"mass_kg", "tires"})
    for w in ("lf", "rf"):
        assert v.tires[w].mu_peak == 0.95
        _same_except(v.tires[w], ref.tires[w], {"mu_peak"})
    for w in ("lr", "rr"):
        assert v.tires[w] == ref.tires[w]


@pytest.mark.parametrize("ref", ["bmw_320i", "bmw_320i.toml", str(LIBRARY / "bmw_320i.toml")])
def test_library_vehicle_by_name(tmp_path, ref):
    p = load(tmp_path, _bmw_problem(ref))
    assert p.vehicle.name.startswith("BMW 320i")
    assert p.vehicle.mass_kg == pytest.approx(1360.77711, rel=1e-9) and p.vehicle.tires.rf.mu_peak == 0.95


@pytest.mark.parametrize("name", LIBRARY_NAMES)
def test_every_library_name_resolves(tmp_path, name):
    d = base()
    d["vehicle"] = {"file": name}
    assert load(tmp_path, d).vehicle == edsvs_opt.load_vehicle(LIBRARY / f"{name}.toml")


def test_ford_escort_without_path(tmp_path):
    d = base()
    d["vehicle"] = {"file": "ford_escort", "tires": {"rr": {"mu_slide": 0.5}}}
    v = load(tmp_path, d).vehicle
    ref = edsvs_opt.load_vehicle(LIBRARY / "ford_escort.toml")
    assert v.name == ref.name and v.mass_kg == ref.mass_kg
    assert v.tires.rr.mu_slide == 0.5 and v.tires.lr == ref.tires.lr and v.tires.lf == ref.tires.lf


def test_rolloff_override_replaces_the_table(tmp_path):
    d = base()
    d["vehicle"] = {"file": "bmw_320i", "rolloff": {"slip": [0.0, 0.2], "rolloff": [1.0, 0.5]}}
    v = load(tmp_path, d).vehicle
    assert v.rolloff.slip == (0.0, 0.2) and v.rolloff.rolloff == (1.0, 0.5)


def test_vehicle_file_relative_to_the_problem(tmp_path):
    write(tmp_path, vehicle_file(), "cars/sedan.toml")
    d = base()
    d["vehicle"] = {"file": "cars/sedan.toml"}
    assert load(tmp_path, d).vehicle == load(tmp_path, base()).vehicle


def test_missing_vehicle_file_lists_the_library(tmp_path):
    d = base()
    d["vehicle"] = {"file": "no_such_car"}
    e = error(tmp_path, d)
    msg = str(e)
    assert "vehicle.file" in msg and "'no_such_car'" in msg
    for name in LIBRARY_NAMES:
        assert name in msg
    assert e.field == "vehicle.file"


def test_vehicle_file_missing_mass(tmp_path):
    vf = vehicle_file()
    del vf["vehicle"]["mass"]
    write(tmp_path, vf, "car.toml")
    d = base()
    d["vehicle"] = {"file": "car.toml"}
    e = error(tmp_path, d)
    assert "vehicle.mass" in str(e) and "missing" in str(e) and e.field == "vehicle.mass"
    with pytest.raises(InputError, match=r"vehicle\.mass"):
        edsvs_opt.load_vehicle(tmp_path / "car.toml")


def test_vehicle_file_with_unknown_key(tmp_path):
    vf = vehicle_file()
    vf["tires"]["front"]["grip"] = 1.0
    with pytest.raises(InputError) as e:
        edsvs_opt.load_vehicle(write(tmp_path, vf, "car.toml"))
    assert "tires.front.grip" in str(e.value) and "mu_peak" in str(e.value)


def test_load_vehicle_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        edsvs_opt.load_vehicle(tmp_path / "nope.toml")


@pytest.mark.parametrize("override, key, value", [
    ({"mass": "3 m"}, "vehicle.mass", "'3 m'"),
    ({"wheelbase": "3 m"}, "vehicle.wheelbase", None),
    ({"tires": {"front": {"grip": 1}}}, "tires.front.grip", None),
    ({"tires": {"lf": {"mu_peak": 9}}}, "tires.lf.mu_peak", "9"),
    ({"tires": {"front": {"mu_peak": 0.5}}}, "tires.lf.mu_slide", "0.892"),  # now above mu_peak
])
def test_bad_overrides(tmp_path, override, key, value):
    d = base()
    d["vehicle"] = {"file": "bmw_320i", **override}
    msg = str(error(tmp_path, d))
    assert key in msg and (value is None or value in msg)


# --------------------------------------------------------------------------------- unknown keys

def _extra(path: str, extra_driver: dict | None = None):
    d = base()
    if extra_driver is not None:
        d["driver"] = extra_driver
    return setp(d, path, 1)


UNKNOWN = [
    # (where to add a key, expected key path in the message, a valid key expected in the list)
    ("colour", "colour", "vehicle"),
    ("problem.colour", "problem.colour", "units"),
    ("vehicle.wheelbase", "vehicle.wheelbase", "cg_to_front_axle"),
    ("vehicle.tires.front.grip", "tires.front.grip", "mu_peak"),
    ("vehicle.tires.rear.grip", "tires.rear.grip", "mu_peak"),
    ("vehicle.tires.lf.grip", "tires.lf.grip", "mu_peak"),
    ("vehicle.tires.spare", "tires.spare", "front"),
    ("vehicle.rolloff.extra", "rolloff.extra", "slip"),
    ("surface.bumpiness", "surface.bumpiness", "grade"),
    ("initial.velocity", "initial.velocity", "speed"),
    ("simulation.solver", "simulation.solver", "timestep"),
    ("driver.mood", "driver.mood", "index"),
]


@pytest.mark.parametrize("path, key, valid", UNKNOWN, ids=[u[0] for u in UNKNOWN])
def test_unknown_keys_are_rejected(tmp_path, path, key, valid):
    d = _extra(path)
    if path.startswith("vehicle.rolloff"):
        d["vehicle"]["rolloff"] |= {"slip": [0.0, 0.1], "rolloff": [1.0, 0.5]}
    if path.startswith("surface"):
        d["surface"]["grade"] = 0.0
    e = error(tmp_path, d)
    msg = str(e)
    assert key in msg and "unknown key" in msg and valid in msg
    assert e.field == key


@pytest.mark.parametrize("table, key", [
    ("steer", "driver.steer.smooth"),
    ("brake", "driver.brake[0].pressure"),
    ("throttle", "driver.throttle[0].pressure"),
])
def test_unknown_keys_in_driver_tables(tmp_path, table, key):
    d = base()
    t = {"unit": "deg" if table == "steer" else "%", "points": [[0, 0]], key.rsplit(".", 1)[1]: 3}
    if table == "throttle":
        t["unit"] = "N"
    d["driver"] = {table: t if table == "steer" else [t]}
    e = error(tmp_path, d)
    assert key in str(e) and "points" in str(e) and e.field == key


def test_unknown_key_in_the_second_brake_table(tmp_path):
    d = base()
    d["driver"] = {"brake": [{"wheels": ["lf"], "unit": "%", "points": [[0, 0]]},
                             {"wheels": ["rf"], "unit": "%", "points": [[0, 0]], "wheel": "rf"}]}
    assert "driver.brake[1].wheel" in str(error(tmp_path, d))


def test_unknown_top_level_key_lists_every_valid_section(tmp_path):
    msg = str(error(tmp_path, _extra("colour")))
    for k in ("problem", "vehicle", "surface", "initial", "driver", "simulation"):
        assert k in msg
    d = base()
    d["driver"] = {"mood": 1}
    msg = str(error(tmp_path, d))
    for k in ("index", "steer", "brake", "throttle"):
        assert k in msg


# --------------------------------------------------------------------------------- missing keys

def _driver(steer=None, brake=None):
    d = base()
    d["driver"] = {}
    if steer is not None:
        d["driver"]["steer"] = steer
    if brake is not None:
        d["driver"]["brake"] = [brake]
    return d


MISSING = [
    ("initial.speed", lambda: with_(**{"initial.speed": None})),
    ("initial", lambda: with_(initial=None)),
    ("vehicle", lambda: with_(vehicle=None)),
    ("simulation.end_time", lambda: with_(**{"simulation.end_time": None, "simulation.timestep": "1 ms"})),
    ("vehicle.mass", lambda: with_(**{"vehicle.mass": None})),
    ("vehicle.source", lambda: with_(**{"vehicle.source": None})),
    ("vehicle.cg_height", lambda: with_(**{"vehicle.cg_height": None})),
    ("tires.lf.mu_peak", lambda: with_(**{"vehicle.tires.front.mu_peak": None})),
    ("tires.rear", lambda: with_(**{"vehicle.tires.rear": None})),
    ("driver.steer.unit", lambda: _driver(steer={"points": [[0, 0]]})),
    ("driver.steer.points", lambda: _driver(steer={"unit": "deg"})),
    ("driver.brake[0].unit", lambda: _driver(brake={"points": [[0, 0]]})),
    ("driver.brake[0].points", lambda: _driver(brake={"unit": "%"})),
]


@pytest.mark.parametrize("key, make", MISSING, ids=[m[0] for m in MISSING])
def test_missing_required_keys(tmp_path, key, make):
    e = error(tmp_path, make())
    assert str(e).startswith(key) and "missing required key" in str(e) and e.field == key


def test_simulation_table_is_optional_with_every_default(tmp_path):
    # docs/problem-files.md: without [simulation] every default applies, end time 10 s
    sim = load(tmp_path, with_(simulation=None)).simulation
    assert (sim.end_time_s, sim.timestep_s, sim.output_interval_s) == (10.0, 0.001, 0.01)


def test_end_time_is_required_in_a_simulation_table(tmp_path):
    e = error(tmp_path, with_(simulation={"timestep": "1 ms"}))
    assert str(e) == "simulation.end_time: missing required key"


def test_problem_table_is_optional(tmp_path):
    p = load(tmp_path, with_(problem=None))
    assert p.name == "problem" and p.units == "us"


# --------------------------------------------------------------------------------- bad values

BRAKE = {"unit": "%", "points": [[0, 0], [1, 50]]}
STEER = {"unit": "deg", "points": [[0, 0], [1, 2]]}

BAD = [
    # id, problem, key path expected in the message, value expected in the message
    ("negative speed", with_(**{"initial.speed": -5}), "initial.speed", "-5"),
    ("negative speed mph", with_(**{"initial.speed": "-5 mph"}), "initial.speed", "-2.2352"),
    ("speed 300 mph", with_(**{"initial.speed": "300 mph"}), "initial.speed", "134.112"),
    ("speed without unit", with_(**{"initial.speed": "45"}), "initial.speed", "'45'"),
    ("speed bool", with_(**{"initial.speed": True}), "initial.speed", "True"),
    ("speed list", with_(**{"initial.speed": [45]}), "initial.speed", "[45]"),
    ("speed nan", with_(**{"initial.speed": math.nan}), "initial.speed", "nan"),
    ("speed inf", with_(**{"initial.speed": math.inf}), "initial.speed", "inf"),
    ("speed gibberish", with_(**{"initial.speed": "fast"}), "initial.speed", "'fast'"),
    ("heading length", with_(**{"initial.heading": "3 m"}), "initial.heading", "'3 m'"),
    ("yaw_rate angle", with_(**{"initial.yaw_rate": "10 deg"}), "initial.yaw_rate", "'10 deg'"),
    ("mass length", with_(**{"vehicle.mass": "3 m"}), "vehicle.mass", "'3 m'"),
    ("mass gibberish", with_(**{"vehicle.mass": "3 blargs"}), "vehicle.mass", "'3 blargs'"),
    ("negative a", with_(**{"vehicle.cg_to_front_axle": "-1.2 m"}), "vehicle.cg_to_front_axle", "-1.2"),
    ("length short", with_(**{"vehicle.length": "2 m"}), "vehicle.length", "2.0"),
    ("name number", with_(**{"vehicle.name": 3}), "vehicle.name", "3"),
    ("mu_slide > mu_peak", with_(**{"vehicle.tires.front.mu_slide": 0.95}), "tires.lf.mu_slide", "0.95"),
    ("mu_peak string", with_(**{"vehicle.tires.rear.mu_peak": "0.9"}), "tires.lr.mu_peak", "'0.9'"),
    ("mu_peak 5", with_(**{"vehicle.tires.front.mu_peak": 5}), "tires.lf.mu_peak", "5"),
    ("mu_peak 0", with_(**{"vehicle.tires.front.mu_peak": 0}), "tires.lf.mu_peak", "0"),
    ("mu_peak per wheel", with_(**{"vehicle.tires.rr.mu_peak": 0.5}), "tires.rr.mu_slide", "0.7"),
    ("stiffness negative", with_(**{"vehicle.tires.front.cornering_stiffness": "-1200 lb/deg"}),
     "tires.lf.cornering_stiffness", "-305837"),
    ("stiffness length", with_(**{"vehicle.tires.front.cornering_stiffness": "1200 m"}),
     "tires.lf.cornering_stiffness", "'1200 m'"),
    ("dual string", with_(**{"vehicle.tires.rear.dual": "yes"}), "tires.lr.dual", "'yes'"),
    ("antilock 2", with_(**{"vehicle.tires.rear.antilock": 2}), "tires.lr.antilock", "2"),
    ("slip_at_peak 0", with_(**{"vehicle.tires.rear.slip_at_peak": "0 %"}), "tires.lr.slip_at_peak", "0.0"),
    ("roll couple 1.5", with_(**{"vehicle.roll_couple_front": 1.5}), "vehicle.roll_couple_front", "1.5"),
    ("roll couple string", with_(**{"vehicle.roll_couple_front": "55 %"}), "vehicle.roll_couple_front", "'55 %'"),
    ("steer_ratio 0", with_(**{"vehicle.steer_ratio": 0}), "vehicle.steer_ratio", "0"),
    ("max_steer 90 deg", with_(**{"vehicle.max_steer": "90 deg"}), "vehicle.max_steer", "1.5707"),
    ("ackermann 2", with_(**{"vehicle.ackermann": 2}), "vehicle.ackermann", "2"),
    ("rolloff unsorted", with_(**{"vehicle.rolloff": {"slip": [0.0, 0.2, 0.1], "rolloff": [1, 0.5, 0.6]}}),
     "rolloff.slip", "0.2"),
    ("rolloff strings", with_(**{"vehicle.rolloff": {"slip": ["0", "0.1"], "rolloff": [1, 0.5]}}),
     "rolloff.slip", "'0.1'"),
    ("timestep 0.5 s", with_(**{"simulation.timestep": "0.5 s"}), "simulation.timestep", "0.5"),
    ("timestep 0", with_(**{"simulation.timestep": 0}), "simulation.timestep", "0.0"),
    ("timestep gibberish", with_(**{"simulation.timestep": "1 tick"}), "simulation.timestep", "'1 tick'"),
    ("output not a multiple", with_(**{"simulation.timestep": "10 ms", "simulation.output_interval": "15 ms"}),
     "simulation.output_interval", "0.015"),
    ("output 1.5 ms", with_(**{"simulation.output_interval": "1.5 ms"}), "simulation.output_interval", "0.0015"),
    ("output below timestep", with_(**{"simulation.timestep": "10 ms", "simulation.output_interval": "1 ms"}),
     "simulation.output_interval", "0.001"),
    ("end_time 0", with_(**{"simulation.end_time": "0 s"}), "simulation.end_time", "0.0"),
    ("end_time 1 hour", with_(**{"simulation.end_time": "1 hour"}), "simulation.end_time", "3600"),
    ("rest_speed 2 m/s", with_(**{"simulation.rest_speed": "2 m/s"}), "simulation.rest_speed", "2.0"),
    ("load_iterations 0", with_(**{"simulation.load_iterations": 0}), "simulation.load_iterations", "0"),
    ("load_iterations 2.5", with_(**{"simulation.load_iterations": 2.5}), "simulation.load_iterations", "2.5"),
    ("grade 200 %", with_(**{"surface.grade": "200 %"}), "surface.grade", "2.0"),
    ("grade length", with_(**{"surface.grade": "3 m"}), "surface.grade", "'3 m'"),
    ("cross_slope 60 deg", with_(**{"surface.cross_slope": "60 deg"}), "surface.cross_slope", "1.73"),
    ("friction_factor 0", with_(**{"surface.friction_factor": 0}), "surface.friction_factor", "0"),
    ("friction_factor 3", with_(**{"surface.friction_factor": 3}), "surface.friction_factor", "3"),
    ("units metric", with_(**{"problem.units": "metric"}), "problem.units", "'metric'"),
    ("name number", with_(**{"problem.name": 3}), "problem.name", "3"),
    ("vehicle.file number", with_(vehicle={"file": 3}), "vehicle.file", "3"),
    ("driver index", with_(driver={"index": "space"}), "driver.index", "'space'"),
    ("steer input", with_(driver={"steer": STEER | {"input": "handlebar"}}), "driver.steer.input", "'handlebar'"),
    ("steer unit length", with_(driver={"steer": STEER | {"unit": "m"}}), "driver.steer", "m"),
    ("steer unit gibberish", with_(driver={"steer": STEER | {"unit": "blarg"}}), "driver.steer", "blarg"),
    ("index_unit time for distance", with_(driver={"index": "distance", "steer": STEER | {"index_unit": "s"}}),
     "driver.steer.index_unit", "s"),
    ("index_unit length for time", with_(driver={"steer": STEER | {"index_unit": "ft"}}),
     "driver.steer.index_unit", "ft"),
    ("brake mode", with_(driver={"brake": [BRAKE | {"mode": "abs"}]}), "driver.brake[0].mode", "'abs'"),
    ("brake lock-up 120 %", with_(driver={"brake": [BRAKE | {"points": [[0, 0], [1, 120]]}]}),
     "driver.brake", "120"),
    ("brake lock-up 1.2", with_(driver={"brake": [BRAKE | {"unit": "", "points": [[0, 0], [1, 1.2]]}]}),
     "driver.brake", "120"),
    ("brake negative", with_(driver={"brake": [BRAKE | {"points": [[0, 0], [1, -10]]}]}), "driver.brake", "-0.1"),
    ("brake force unit for lockup", with_(driver={"brake": [BRAKE | {"unit": "N"}]}), "driver.brake[0]", "N"),
    ("brake not a table", with_(driver={"brake": 3}), "driver.brake", "3"),
    ("throttle negative force", with_(driver={"throttle": [{"unit": "N", "points": [[0, -10]]}]}),
     "driver.throttle", "-10"),
    ("unsorted times", with_(driver={"steer": STEER | {"points": [[0, 0], [2, 1], [1, 2]]}}), "driver.steer", "2.0"),
    ("duplicate times", with_(driver={"steer": STEER | {"points": [[0, 0], [1, 1], [1, 2]]}}), "driver.steer", "1.0"),
    ("unsorted brake times", with_(driver={"brake": [BRAKE | {"points": [[1, 0], [0, 1]]}]}), "driver.brake[0]", "0"),
    ("row of 3", with_(driver={"steer": STEER | {"points": [[0, 0], [1, 1, 2]]}}),
     "driver.steer.points[1]", "[1, 1, 2]"),
    ("row of 1", with_(driver={"brake": [BRAKE | {"points": [[0]]}]}), "driver.brake[0].points[0]", "[0]"),
    ("row with a string", with_(driver={"steer": STEER | {"points": [[0, 0], [1, "2"]]}}),
     "driver.steer.points[1]", "'2'"),
    ("row with a bool", with_(driver={"steer": STEER | {"points": [[0, True]]}}), "driver.steer.points[0]", "True"),
    ("flat points", with_(driver={"steer": STEER | {"points": [0, 1]}}), "driver.steer.points[0]", "0"),
    ("empty points", with_(driver={"steer": STEER | {"points": []}}), "driver.steer.points", "[]"),
    ("nan in a table", with_(driver={"steer": STEER | {"points": [[0, math.nan]]}}), "driver.steer.points[0]", "nan"),
    ("wheel xx", with_(driver={"brake": [BRAKE | {"wheels": ["lf", "xx"]}]}), "driver.brake[0].wheels", "'xx'"),
    ("wheels empty", with_(driver={"brake": [BRAKE | {"wheels": []}]}), "driver.brake[0].wheels", "[]"),
    ("wheels a string", with_(driver={"brake": [BRAKE | {"wheels": "lf"}]}), "driver.brake[0].wheels", "'lf'"),
    ("same wheel in two brake tables",
     with_(driver={"brake": [BRAKE | {"wheels": ["lf", "rf"]}, BRAKE | {"wheels": ["rf", "lr"]}]}),
     "driver.brake[1].wheels", "'rf'"),
    ("same wheel twice in one table", with_(driver={"brake": [BRAKE | {"wheels": ["lr", "lr"]}]}),
     "driver.brake[0].wheels", "'lr'"),
    ("same wheel in two throttle tables",
     with_(driver={"throttle": [{"unit": "N", "points": [[0, 1]]}, {"unit": "N", "wheels": ["rr"], "points": [[0, 1]]}]}),
     "driver.throttle[1].wheels", "'rr'"),
    ("steer beyond max_steer", with_(driver={"steer": STEER | {"points": [[0, 0], [1, 40]]}}), "driver.steer", "40.00"),
    ("steer beyond max_steer left", with_(driver={"steer": STEER | {"points": [[0, 0], [1, -36]]}}),
     "driver.steer", "36.00"),
    ("steering wheel beyond max_steer",
     with_(driver={"steer": STEER | {"input": "steering_wheel", "points": [[0, 0], [1, 600]]}}),
     "driver.steer", "37.50"),
    ("steer beyond a lower max_steer", with_(**{"vehicle.max_steer": "20 deg"},
                                             driver={"steer": STEER | {"points": [[0, 25]]}}), "driver.steer", "25.00"),
]


@pytest.mark.parametrize("data, key, value", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_values(tmp_path, data, key, value):
    e = error(tmp_path, data)
    msg = str(e)
    assert key in msg, msg
    assert value in msg, msg
    assert e.field is not None and e.field.startswith(key.split("[")[0].split(".")[0])


def test_steer_within_max_steer_is_accepted(tmp_path):
    d = with_(driver={"steer": STEER | {"input": "steering_wheel", "points": [[0, 0], [1, -560]]}})
    assert load(tmp_path, d).driver.max_steer() == pytest.approx(math.radians(35))  # exactly at the limit


def test_steer_limit_message_says_both_angles(tmp_path):
    msg = str(error(tmp_path, with_(driver={"steer": STEER | {"points": [[0, 0], [1, 40]]}})))
    assert "40.00 deg" in msg and "35.00 deg" in msg and "max_steer" in msg


def test_invalid_toml(tmp_path):
    text = dumps(base()) + "\n[driver\nindex = 'time'\n"
    with pytest.raises(InputError) as e:
        edsvs_opt.load_problem(write(tmp_path, text))
    msg = str(e.value)
    assert "problem.toml" in msg and "not valid TOML" in msg and "line" in msg and "\n" not in msg


def test_invalid_toml_unquoted_quantity(tmp_path):
    text = dumps(base()).replace('speed = "45 mph"', "speed = 45 mph")
    with pytest.raises(InputError, match="not valid TOML"):
        edsvs_opt.load_problem(write(tmp_path, text))


def test_problem_file_not_found(tmp_path):
    with pytest.raises(InputError) as e:
        edsvs_opt.load_problem(tmp_path / "nope.toml")
    assert "not found" in str(e.value) and "nope.toml" in str(e.value)


# --------------------------------------------------------------------------------- known bugs

def test_unit_typo_gives_input_error(tmp_path):
    e = error(tmp_path, with_(**{"initial.speed": "45 mph)"}))
    assert "initial.speed" in str(e) and "'45 mph)'" in str(e)


def test_stiffness_without_angle_is_rejected(tmp_path):
    e = error(tmp_path, with_(**{"vehicle.tires.front.cornering_stiffness": "1200 lb"}))
    assert "tires.lf.cornering_stiffness" in str(e) and "'1200 lb'" in str(e)


@pytest.mark.parametrize("changes, key", [
    ({"vehicle.tires.front.slip_at_peak": "15 deg"}, "tires.lf.slip_at_peak"),
    ({"vehicle.max_steer": "50 %"}, "vehicle.max_steer"),
    ({"driver": {"brake": [BRAKE | {"unit": "deg"}]}}, "driver.brake[0]"),
    ({"driver": {"steer": STEER | {"unit": "%"}}}, "driver.steer"),
])
def test_angle_fraction_confusion_is_rejected(tmp_path, changes, key):
    assert key in str(error(tmp_path, with_(**changes)))


def test_wrong_table_unit_names_the_unit_key(tmp_path):
    msg = str(error(tmp_path, with_(driver={"steer": STEER | {"unit": "m"}})))
    assert "driver.steer.unit" in msg and "'m'" in msg


def test_wrong_index_unit_shows_the_value_written(tmp_path):
    msg = str(error(tmp_path, with_(driver={"index": "distance", "steer": STEER | {"index_unit": "s"}})))
    assert "driver.steer.index_unit = 's'" in msg


@pytest.mark.parametrize("changes, expected", [
    ({"vehicle.tires.front.mu_peak": 5}, "(0, 3]"),
    ({"surface.friction_factor": 3}, "(0, 2]"),
])
def test_range_in_message_matches_the_check(tmp_path, changes, expected):
    assert expected in str(error(tmp_path, with_(**changes)))

"""load_case: a problem file's [reconstruction] and [evidence] tables and their CSV files
(``reconstruction/settings.py``, ``reconstruction/evidence/``, ``schema.py``).

Every test writes a small valid reconstruction problem into ``tmp_path`` (``base()``: the structure
of ``problems/lane_change.toml`` with the library's ``bmw_320i``, plus a track CSV), then a variant of
it. Bad input must give a one-line :class:`InputError` naming the key path (or the CSV file, row and
column) and the bad value.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.problem import Problem
from edsvs_opt.reconstruction import Case
from edsvs_opt.reconstruction.evidence import EdrRecord, RestPosition, Track
from edsvs_opt.reconstruction.settings import BOUND_KINDS, UNKNOWNS, ReconstructionSettings
from dotted import delp, setp

MPH = 0.44704
DEG = math.pi / 180


# --------------------------------------------------------------------------------- a tiny TOML writer

def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def dumps(data: dict, prefix: str = "") -> str:
    """TOML text: nested dicts as tables, except column specs (``{column = ...}``) written inline."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict) and "column" not in v:
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        out += f"\n[{prefix}{k}]\n" + dumps(v, f"{prefix}{k}.")
    return out


# --------------------------------------------------------------------------------- problems

TRACK_CSV = """t,x,y,psi,v,r
0,0,0,0,45,0
0.5,10,0.1,1,44.5,2
1.0,20,,2,44,
1.5,30,0.6,3,43.5,4
"""

EDR_CSV = """t,speed
0.0,45
1.0,44
2.0,43
"""


def base() -> dict:
    """A complete, minimal valid reconstruction: the track's x and y, steer and initial speed unknown."""
    return {
        "problem": {"name": "Reconstruction"},
        "vehicle": {"file": "bmw_320i"},
        "initial": {"speed": "45 mph"},
        "simulation": {"end_time": "4 s"},
        "reconstruction": {"unknowns": ["initial_speed", "steer"]},
        "evidence": {"track": {
            "file": "track.csv",
            "time": {"column": "t", "unit": "s"},
            "x": {"column": "x", "unit": "m", "sigma": "5 cm"},
            "y": {"column": "y", "unit": "m", "sigma": "5 cm"},
        }},
    }


def edr() -> dict:
    return {"file": "edr.csv", "time": {"column": "t", "unit": "s"},
            "speed": {"column": "speed", "unit": "mph", "sigma": "1 mph"}}


def write(tmp_path: Path, data, track: str | None = TRACK_CSV, edr_csv: str | None = EDR_CSV) -> Path:
    if track is not None:
        (tmp_path / "track.csv").write_text(track)
    if edr_csv is not None:
        (tmp_path / "edr.csv").write_text(edr_csv)
    p = tmp_path / "problem.toml"
    p.write_text(data if isinstance(data, str) else dumps(data))
    return p


def load(tmp_path: Path, data, **csv) -> Case:
    return edsvs_opt.load_case(write(tmp_path, data, **csv))


def error(tmp_path: Path, data, **csv) -> InputError:
    with pytest.raises(InputError) as e:
        load(tmp_path, data, **csv)
    assert "\n" not in str(e.value), "the message is one line"
    return e.value


def changed(path: str, value) -> dict:
    return setp(base(), path, value)


# --------------------------------------------------------------------------------- valid files

FULL = """
[problem]
name = "Full reconstruction"

[vehicle]
file = "bmw_320i"

[initial]
speed = "45 mph"

[simulation]
end_time = "4 s"

[reconstruction]
unknowns = ["initial_speed", "steer", "edr_time_offset"]
horizon = "3 s"
intervals = 60
substeps = 4
controls = "constant"
brake_groups = "wheel"
smoothing = [0.1, 0.02, 0.005]
max_iterations = 300
load_iterations = 3
tolerance = 1e-6

[reconstruction.rate_scales]
steer = "20 deg/s"
brake = 5.0
throttle = "5000 N/s"

[reconstruction.bounds]
initial_speed = ["20 mph", "80 mph"]
steer = ["-10 deg", "10 deg"]

[evidence.track]
file = "track.csv"
time = { column = "t", unit = "s" }
x = { column = "x", unit = "m", sigma = "5 cm" }
y = { column = "y", unit = "m", sigma = "5 cm" }
heading = { column = "psi", unit = "deg", sigma = "1 deg" }
speed = { column = "v", unit = "mph", sigma = "1 mph" }
yaw_rate = { column = "r", unit = "deg/s", sigma = "2 deg/s" }
point = ["2.1 m", "0 m"]

[evidence.edr]
file = "edr.csv"
time = { column = "t", unit = "s" }
speed = { column = "speed", unit = "mph", sigma = "1 mph" }
time_offset = "0.2 s"
time_offset_bounds = ["-1 s", "1 s"]

[evidence.rest]
x = "30 m"
y = "2 m"
heading = "35 deg"
sigma_position = "0.3 m"
sigma_heading = "5 deg"
"""


def test_full_example_gives_si_arrays(tmp_path):
    p = load(tmp_path, FULL)
    r = p.settings
    assert isinstance(r, ReconstructionSettings)
    # a track gives positions: the initial pose and yaw rate are unknowns by default
    assert r.unknowns == ("initial_speed", "steer", "edr_time_offset", "initial_x", "initial_y", "initial_heading",
                          "initial_yaw_rate")
    assert (r.horizon_s, r.intervals, r.substeps, r.controls, r.brake_groups) == (3.0, 60, 4, "constant", "wheel")
    assert r.smoothing == (0.1, 0.02, 0.005)
    assert (r.max_iterations, r.load_iterations, r.tolerance) == (300, 3, 1e-6)
    assert r.rate_scales["steer"] == pytest.approx(20 * DEG)
    assert r.rate_scales["brake"] == 5.0
    assert r.rate_scales["throttle"] == pytest.approx(5000.0)
    assert r.bounds["initial_speed"] == pytest.approx((20 * MPH, 80 * MPH))
    assert r.bounds["steer"] == pytest.approx((-10 * DEG, 10 * DEG))

    tr = p.evidence.first(Track)
    np.testing.assert_allclose(tr.time_s, [0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(tr.x.values, [0, 10, 20, 30])
    np.testing.assert_allclose(tr.y.values, [0, 0.1, np.nan, 0.6])  # the empty cell is missing
    assert np.isnan(tr.y.values[2])
    np.testing.assert_allclose(tr.heading.values, np.array([0, 1, 2, 3]) * DEG)
    np.testing.assert_allclose(tr.speed.values, np.array([45, 44.5, 44, 43.5]) * MPH)
    np.testing.assert_allclose(tr.yaw_rate.values, np.array([0, 2, np.nan, 4]) * DEG)
    assert tr.x.sigma == pytest.approx(0.05) and tr.y.sigma == pytest.approx(0.05)
    assert tr.heading.sigma == pytest.approx(DEG)
    assert tr.speed.sigma == pytest.approx(MPH)
    assert tr.yaw_rate.sigma == pytest.approx(2 * DEG)
    assert tr.point_m == pytest.approx((2.1, 0.0))
    assert tr.x.name == "evidence.track.x"

    e = p.evidence.first(EdrRecord)
    np.testing.assert_allclose(e.time_s, [0, 1, 2])
    np.testing.assert_allclose(e.speed.values, np.array([45, 44, 43]) * MPH)
    assert e.time_offset_s == pytest.approx(0.2)
    assert e.offset_unknown is True  # edr_time_offset is among the unknowns
    assert e.offset_bounds_s == pytest.approx((-1.0, 1.0))

    rest = p.evidence.first(RestPosition)
    assert (rest.x_m, rest.y_m) == (30.0, 2.0)
    assert rest.heading_rad == pytest.approx(35 * DEG)
    assert rest.sigma_position_m == pytest.approx(0.3)
    assert rest.sigma_heading_rad == pytest.approx(5 * DEG)


def test_defaults(tmp_path):
    p = load(tmp_path, base())
    r = p.settings
    assert r.horizon_s == p.simulation.end_time_s == 4.0
    assert (r.intervals, r.substeps, r.controls, r.brake_groups) == (80, 5, "linear", "axle")
    assert r.smoothing == (0.05, 0.01)
    assert (r.max_iterations, r.load_iterations, r.tolerance) == (200, 2, 1e-7)
    assert r.stage_max_iterations == 200
    assert r.hessian == "exact"
    assert r.rate_scales == {} and r.bounds == {}
    tr = p.evidence.first(Track)
    assert tr.point_m == (0.0, 0.0)
    assert tr.heading is None and tr.speed is None and tr.yaw_rate is None
    assert p.evidence.first(EdrRecord) is None and p.evidence.first(RestPosition) is None


def test_edr_defaults(tmp_path):
    d = setp(base(), "evidence.edr", edr())
    e = load(tmp_path, d).evidence.first(EdrRecord)
    assert e.time_offset_s == 0.0 and e.offset_unknown is False and e.offset_bounds_s == (-1.0, 1.0)
    d["evidence"]["edr"]["time_offset"] = "1.5 s"  # a known offset: default bounds around it
    e = load(tmp_path, d).evidence.first(EdrRecord)
    assert e.time_offset_s == 1.5 and e.offset_bounds_s == (0.5, 2.5)


def test_rest_defaults_and_rest_only_evidence(tmp_path):
    d = base()
    d["evidence"] = {"rest": {"x": "30 m", "y": "2 m"}}
    rest = load(tmp_path, d).evidence.first(RestPosition)
    assert rest == RestPosition(30.0, 2.0)
    assert rest.sigma_position_m == pytest.approx(0.1) and rest.sigma_heading_rad == pytest.approx(2 * DEG)


def test_edr_time_offset_unknown_is_switched_by_the_unknowns_list(tmp_path):
    d = setp(base(), "evidence.edr", edr())
    d["reconstruction"]["unknowns"].append("edr_time_offset")
    d["reconstruction"]["bounds"] = {"edr_time_offset": ["-0.5 s", "0.5 s"]}
    e = load(tmp_path, d).evidence.first(EdrRecord)
    assert e.offset_unknown is True and e.offset_bounds_s == (-0.5, 0.5)


def test_units_of_columns_and_csv_details(tmp_path):
    track = "\ufefftime_ms, east_ft ,north_ft\n\n0, 0, 0\n500,32.8084,\n1000,65.6168,3.28084\n\n"
    d = base()
    d["evidence"]["track"] |= {"time": {"column": "time_ms", "unit": "ms"},
                               "x": {"column": "east_ft", "unit": "ft", "sigma": "2 in"},
                               "y": {"column": "north_ft", "unit": "ft", "sigma": 0.05}}
    tr = load(tmp_path, d, track=track).evidence.first(Track)
    np.testing.assert_allclose(tr.time_s, [0, 0.5, 1.0])
    np.testing.assert_allclose(tr.x.values, [0, 10, 20], rtol=1e-6)
    np.testing.assert_allclose(tr.y.values, [0, np.nan, 1], rtol=1e-6)
    assert tr.x.sigma == pytest.approx(0.0508) and tr.y.sigma == 0.05


def test_brake_bounds_and_rate_follow_the_command_mode(tmp_path):
    d = base()
    d["reconstruction"]["unknowns"].append("brake")
    d["reconstruction"]["bounds"] = {"brake": [0, "80 %"]}
    d["reconstruction"]["rate_scales"] = {"brake": "500 %/s"}
    r = load(tmp_path, d).settings
    assert r.bounds["brake"] == pytest.approx((0.0, 0.8)) and r.rate_scales["brake"] == pytest.approx(5.0)
    d["driver"] = {"brake": [{"mode": "force", "unit": "lb", "points": [[0, 0]]}]}
    d["reconstruction"]["bounds"] = {"brake": ["0 lb", "2000 N"]}
    d["reconstruction"]["rate_scales"] = {"brake": "1000 lb/s"}
    r = load(tmp_path, d).settings
    assert r.bounds["brake"] == pytest.approx((0.0, 2000.0))
    assert r.rate_scales["brake"] == pytest.approx(1000 * 4.4482216152605)


def test_a_problem_without_the_new_tables_loads_as_before():
    path = Path(__file__).resolve().parents[1] / "problems" / "lane_change.toml"
    p = edsvs_opt.load_problem(path)
    assert isinstance(p, Problem)
    assert not hasattr(p, "evidence") and not hasattr(p, "reconstruction")
    with pytest.raises(InputError) as e:  # a forward problem is not a reconstruction case
        edsvs_opt.load_case(path)
    assert e.value.field == "reconstruction" and "load_problem" in str(e.value)


def test_load_problem_of_a_case_file_gives_its_forward_problem(tmp_path):
    path = write(tmp_path, base())
    p, case = edsvs_opt.load_problem(path), edsvs_opt.load_case(path)
    assert isinstance(p, Problem) and p == case.problem
    assert (case.vehicle, case.surface, case.driver, case.initial, case.simulation, case.name, case.units,
            case.path) == (p.vehicle, p.surface, p.driver, p.initial, p.simulation, p.name, p.units, p.path)


def test_every_unknown_has_a_bound_kind():
    assert set(BOUND_KINDS) == set(UNKNOWNS)


def test_case_needs_problem_evidence_and_settings(tmp_path):
    c = load(tmp_path, base())
    settings, ev = c.settings, c.evidence
    for args, missing in (((c.problem, None, settings), "evidence"), ((c.problem, ev, None), "settings"),
                          ((None, ev, settings), "problem")):
        with pytest.raises(InputError) as e:
            Case(*args)
        assert e.value.field == missing and missing in str(e.value)
    assert Case(c.problem, ev, settings).evidence is ev


# --------------------------------------------------------------------------------- errors: keys

@pytest.mark.parametrize("table", [
    "reconstruction", "reconstruction.rate_scales", "reconstruction.bounds", "evidence", "evidence.track",
    "evidence.track.x", "evidence.track.time", "evidence.edr", "evidence.edr.speed", "evidence.rest",
])
def test_unknown_key_in_each_new_table(tmp_path, table):
    d = setp(base(), "evidence.edr", edr())
    d["evidence"]["rest"] = {"x": "30 m", "y": "2 m"}
    t = d
    for k in table.split("."):
        t = t.setdefault(k, {})
    t["colour"] = 3
    e = error(tmp_path, d)
    assert e.field == f"{table}.colour" and f"{table}.colour" in str(e)
    if table not in ("reconstruction.bounds",):
        assert "unknown key" in str(e)


def test_unknown_bound_name_lists_valid_names(tmp_path):
    e = error(tmp_path, changed("reconstruction.bounds", {"speed": ["1 m/s", "2 m/s"]}))
    assert e.field == "reconstruction.bounds.speed" and "initial_speed" in str(e)


def test_time_offset_unknown_key_points_to_the_unknowns(tmp_path):
    d = setp(base(), "evidence.edr", edr() | {"time_offset_unknown": True})
    e = error(tmp_path, d)
    assert e.field == "evidence.edr.time_offset_unknown" and "reconstruction.unknowns" in str(e)


def test_unknown_unknown_name(tmp_path):
    e = error(tmp_path, changed("reconstruction.unknowns", ["initial_speed", "stear"]))
    assert e.field == "reconstruction.unknowns" and "'stear'" in str(e)
    for name in UNKNOWNS:
        assert name in str(e)


@pytest.mark.parametrize("value", ["steer", [], ["steer", "steer"], ["steer", 3]])
def test_bad_unknowns_list(tmp_path, value):
    e = error(tmp_path, changed("reconstruction.unknowns", value))
    assert e.field == "reconstruction.unknowns"


def test_missing_unknowns(tmp_path):
    e = error(tmp_path, delp(base(), "reconstruction.unknowns"))
    assert e.field == "reconstruction.unknowns" and "missing" in str(e)


def test_reconstruction_without_evidence(tmp_path):
    e = error(tmp_path, delp(base(), "evidence"))
    assert e.field == "evidence" and "[reconstruction] given without [evidence]" in str(e)


def test_evidence_without_reconstruction(tmp_path):
    e = error(tmp_path, delp(base(), "reconstruction"))
    assert e.field == "reconstruction" and "[evidence] given without [reconstruction]" in str(e)


def test_empty_evidence(tmp_path):
    e = error(tmp_path, changed("evidence", {}))
    assert e.field == "evidence" and "no evidence" in str(e)


@pytest.mark.parametrize("key, value, shown", [
    ("controls", "cubic", "'cubic'"), ("brake_groups", "axles", "'axles'"), ("intervals", 1, "= 1:"),
    ("intervals", 80.0, "80.0"), ("intervals", True, "True"), ("substeps", 0, "= 0:"), ("horizon", "4 m", "'4 m'"),
    ("horizon", "-1 s", "'-1 s'"), ("horizon", "200 s", "'200 s'"), ("smoothing", [0.05, 2], "[0.05, 2"),
    ("smoothing", "0.05", "'0.05'"), ("max_iterations", 0, "= 0:"), ("load_iterations", 51, "= 51:"),
    ("stage_max_iterations", 0, "= 0:"), ("stage_max_iterations", 2.5, "2.5"),
    ("tolerance", 0, "= 0:"),
    ("tolerance", "1e-8", "'1e-8'"), ("hessian", "newton", "'newton'"), ("approach", 1, "= 1:"),
])
def test_bad_reconstruction_values(tmp_path, key, value, shown):
    e = error(tmp_path, changed(f"reconstruction.{key}", value))
    assert e.field == f"reconstruction.{key}" and f"reconstruction.{key}" in str(e)
    assert shown in str(e)


def test_integer_ranges_and_their_messages_are_the_dataclass_s(tmp_path):
    from edsvs_opt.reconstruction.settings import INTEGERS

    for k, (lo, hi) in INTEGERS.items():
        for bad in (lo - 1, hi + 1):
            with pytest.raises(InputError) as e:
                ReconstructionSettings(unknowns=("initial_speed",), horizon_s=1.0, **{k: bad})
            assert str(e.value) == f"reconstruction.{k} = {bad!r}: expected an integer {lo}..{hi}"
            assert e.value.field == f"reconstruction.{k}"
    assert str(error(tmp_path, changed("reconstruction.intervals", 1))) == (
        "reconstruction.intervals = 1: expected an integer 2..5000")


def test_hessian_choice_is_read_and_its_error_names_the_choices(tmp_path):
    assert load(tmp_path, changed("reconstruction.hessian", "gauss-newton")).settings.hessian == "gauss-newton"
    e = error(tmp_path, changed("reconstruction.hessian", "bfgs"))
    assert "'bfgs'" in str(e) and "exact" in str(e) and "gauss-newton" in str(e)


def test_known_holds_a_default_pose_unknown_and_is_checked(tmp_path):
    r = load(tmp_path, changed("reconstruction.known", ["initial_x", "initial_heading"])).settings
    assert "initial_x" not in r.unknowns and "initial_heading" not in r.unknowns
    assert "initial_y" in r.unknowns and "initial_yaw_rate" in r.unknowns
    assert r.known == ("initial_x", "initial_heading")
    e = error(tmp_path, changed("reconstruction.known", ["initial_z"]))
    assert e.field == "reconstruction.known" and "'initial_z'" in str(e) and "initial_x" in str(e)
    e = error(tmp_path, changed("reconstruction.known", ["steer"]))
    assert "also in reconstruction.unknowns" in str(e)
    e = error(tmp_path, changed("reconstruction.known", "initial_x"))
    assert e.field == "reconstruction.known" and "expected a list" in str(e)


def test_without_position_evidence_the_pose_stays_held():
    from edsvs_opt.reconstruction.evidence import Channel, Evidence

    edr = EdrRecord(np.array([0.0, 1.0]), Channel(np.array([20.0, 19.0]), 0.3, "evidence.edr.speed"))
    settings = ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0)
    assert settings.with_pose_defaults(Evidence(terms=(edr,))) is settings


def test_bad_controls_names_the_choices(tmp_path):
    e = error(tmp_path, changed("reconstruction.controls", "cubic"))
    assert "'cubic'" in str(e) and "linear" in str(e) and "constant" in str(e)


@pytest.mark.parametrize("name, value, expected", [
    ("initial_speed", ["80 mph", "20 mph"], "lower < upper"), ("steer", ["1 deg", "1 deg"], "lower < upper"),
    ("friction_factor", [1.2, 0.8], "lower < upper"), ("steer", ["1 deg"], "[lower, upper]"),
    ("steer", "1 deg", "[lower, upper]"), ("initial_speed", ["20 deg", "80 deg"], "expected a speed"),
])
def test_bad_bounds(tmp_path, name, value, expected):
    e = error(tmp_path, changed(f"reconstruction.bounds.{name}", value))
    assert e.field.startswith(f"reconstruction.bounds.{name}") and f"reconstruction.bounds.{name}" in str(e)
    assert expected in str(e)


def test_bounds_lo_ge_hi_names_the_values(tmp_path):
    e = error(tmp_path, changed("reconstruction.bounds.initial_speed", ["80 mph", "20 mph"]))
    assert "'80 mph'" in str(e) and "'20 mph'" in str(e) and "lower < upper" in str(e)


def test_brake_bound_of_the_wrong_kind(tmp_path):
    e = error(tmp_path, changed("reconstruction.bounds.brake", ["0 N", "5000 N"]))  # lock-up mode by default
    assert e.field == "reconstruction.bounds.brake[0]" and "'0 N'" in str(e) and "lockup mode" in str(e)


def test_brake_bound_with_mixed_modes(tmp_path):
    d = changed("reconstruction.bounds.brake", [0, 1])
    d["driver"] = {"brake": [{"wheels": ["lf", "rf"], "mode": "force", "unit": "N", "points": [[0, 0]]}]}
    e = error(tmp_path, d)
    assert e.field == "reconstruction.bounds.brake" and "lockup" in str(e) and "force" in str(e)


@pytest.mark.parametrize("name, value", [
    ("steer", "20 deg"), ("steer", "-1 deg/s"), ("brake", "5000 N/s"), ("brake", 0), ("throttle", "5 N"),
    ("throttle", True),
])
def test_bad_rate_scales(tmp_path, name, value):
    e = error(tmp_path, changed(f"reconstruction.rate_scales.{name}", value))
    assert e.field == f"reconstruction.rate_scales.{name}" and repr(value) in str(e)


def test_offset_bounds_given_twice(tmp_path):
    d = setp(base(), "evidence.edr", edr() | {"time_offset_bounds": ["-1 s", "1 s"]})
    d["reconstruction"]["unknowns"].append("edr_time_offset")
    d["reconstruction"]["bounds"] = {"edr_time_offset": ["-0.5 s", "0.5 s"]}
    e = error(tmp_path, d)
    assert e.field == "evidence.edr.time_offset_bounds" and "reconstruction.bounds.edr_time_offset" in str(e)


def test_time_offset_outside_its_bounds(tmp_path):
    d = setp(base(), "evidence.edr", edr() | {"time_offset": "0.8 s", "time_offset_bounds": ["-0.5 s", "0.5 s"]})
    e = error(tmp_path, d)
    assert e.field == "evidence.edr.time_offset" and "'0.8 s'" in str(e)


def test_bad_time_offset_bounds(tmp_path):
    e = error(tmp_path, setp(base(), "evidence.edr", edr() | {"time_offset_bounds": ["1 s", "-1 s"]}))
    assert e.field == "evidence.edr.time_offset_bounds" and "'1 s'" in str(e)


def test_edr_time_offset_unknown_needs_an_edr(tmp_path):
    d = base()
    d["reconstruction"]["unknowns"].append("edr_time_offset")
    e = error(tmp_path, d)
    assert e.field == "reconstruction.unknowns" and "edr_time_offset" in str(e) and "[evidence.edr]" in str(e)


def test_missing_required_column_spec(tmp_path):
    e = error(tmp_path, delp(base(), "evidence.track.x"))
    assert e.field == "evidence.track.x" and "missing" in str(e)


@pytest.mark.parametrize("key", ["column", "unit", "sigma"])
def test_missing_column_spec_key(tmp_path, key):
    e = error(tmp_path, delp(base(), f"evidence.track.x.{key}"))
    assert e.field == f"evidence.track.x.{key}" and "missing" in str(e)


def test_time_column_takes_no_sigma(tmp_path):
    e = error(tmp_path, changed("evidence.track.time.sigma", "1 ms"))
    assert e.field == "evidence.track.time.sigma" and "unknown key" in str(e)


def test_bad_column_unit(tmp_path):
    e = error(tmp_path, changed("evidence.track.x.unit", "deg"))
    assert e.field == "evidence.track.x.unit" and "'deg'" in str(e)


@pytest.mark.parametrize("sigma", ["0 m", "-5 cm", 0, -1.0])
def test_zero_and_negative_sigma(tmp_path, sigma):
    e = error(tmp_path, changed("evidence.track.y.sigma", sigma))
    assert e.field == "evidence.track.y.sigma" and repr(sigma) in str(e) and "positive" in str(e)


@pytest.mark.parametrize("key", ["sigma_position", "sigma_heading"])
def test_zero_rest_sigma(tmp_path, key):
    zero = "0 m" if key == "sigma_position" else "0 deg"
    d = changed("evidence.rest", {"x": "30 m", "y": "2 m", "heading": "10 deg", key: zero})
    e = error(tmp_path, d)
    assert e.field == f"evidence.rest.{key}" and "positive" in str(e)


def test_rest_sigma_heading_without_heading(tmp_path):
    e = error(tmp_path, changed("evidence.rest", {"x": "30 m", "y": "2 m", "sigma_heading": "3 deg"}))
    assert e.field == "evidence.rest.sigma_heading" and "evidence.rest.heading" in str(e)


def test_bad_point(tmp_path):
    e = error(tmp_path, changed("evidence.track.point", ["2 m"]))
    assert e.field == "evidence.track.point" and "'2 m'" in str(e)
    e = error(tmp_path, changed("evidence.track.point", ["2 m", "3 deg"]))
    assert e.field == "evidence.track.point[1]" and "'3 deg'" in str(e)


# --------------------------------------------------------------------------------- errors: CSV files

def test_missing_csv_file(tmp_path):
    e = error(tmp_path, changed("evidence.track.file", "nope.csv"))
    assert e.field == "evidence.track.file" and "'nope.csv'" in str(e) and "not found" in str(e)
    assert str(tmp_path / "nope.csv") in str(e)


def test_csv_path_is_relative_to_the_problem_file(tmp_path, monkeypatch):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "track.csv").write_text(TRACK_CSV)
    monkeypatch.chdir("/")
    p = load(tmp_path, changed("evidence.track.file", "data/track.csv"), track=None)
    assert len(p.evidence.first(Track).time_s) == 4


def test_missing_column_lists_the_header(tmp_path):
    e = error(tmp_path, changed("evidence.track.x.column", "east"))
    msg = str(e)
    assert e.field == "evidence.track.x.column" and "'east'" in msg and "track.csv" in msg
    for col in ("t", "x", "y", "psi", "v", "r"):
        assert repr(col) in msg


def test_non_numeric_cell_names_file_row_and_column(tmp_path):
    track = TRACK_CSV.replace("1.5,30,0.6", "1.5,30,O.6")
    e = error(tmp_path, base(), track=track)
    msg = str(e)
    assert "track.csv" in msg and "row 5" in msg and "column 'y'" in msg and "'O.6'" in msg
    assert e.field == "evidence.track.y"


def test_non_numeric_time_cell(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("0.5,10", "0.5s,10"))
    assert "track.csv" in str(e) and "row 3" in str(e) and "column 't'" in str(e) and "'0.5s'" in str(e)


def test_empty_time_cell(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.0,20", ",20"))
    assert "track.csv" in str(e) and "row 4" in str(e) and "column 't'" in str(e)
    assert e.field == "evidence.track.time"


def test_nan_time(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.0,20", "nan,20"))
    assert "track.csv" in str(e) and "row 4" in str(e) and "'nan'" in str(e)


def test_infinite_value(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.0,20", "1.0,inf"))
    assert "track.csv" in str(e) and "row 4" in str(e) and "column 'x'" in str(e) and "'inf'" in str(e)


def test_unsorted_times(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.5,30", "0.7,30"))
    assert str(e).endswith("track.csv: row 5, column 't': unsorted time '0.7' (row 4: '1.0') (evidence.track.time); "
                           "expected strictly increasing times")
    assert e.field == "evidence.track.time"


def test_duplicate_times(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.0,20", "0.5,20"))
    msg = str(e)
    assert "track.csv" in msg and "row 4" in msg and "duplicate time '0.5'" in msg and e.field == "evidence.track.time"


def test_unsorted_edr_times(tmp_path):
    d = setp(base(), "evidence.edr", edr())
    e = error(tmp_path, d, edr_csv=EDR_CSV.replace("2.0,43", "0.5,43"))
    assert "edr.csv" in str(e) and "row 4" in str(e) and "unsorted" in str(e) and e.field == "evidence.edr.time"


def test_all_positions_missing(tmp_path):
    track = "t,x,y\n0,1,\n1,,2\n"
    e = error(tmp_path, base(), track=track)
    assert "track.csv" in str(e) and "no sample has both x and y" in str(e)


def test_ragged_row(tmp_path):
    e = error(tmp_path, base(), track=TRACK_CSV.replace("1.0,20,,2,44,", "1.0,20,,2,44"))
    assert "track.csv" in str(e) and "row 4" in str(e) and "5 cells" in str(e)


@pytest.mark.parametrize("content", ["", "t,x,y\n"])
def test_csv_without_data(tmp_path, content):
    e = error(tmp_path, base(), track=content)
    assert e.field == "evidence.track.file" and "track.csv" in str(e)


def test_observation_outside_the_horizon(tmp_path):
    track = TRACK_CSV + "5.2,40,1,3,43,4\n"
    e = error(tmp_path, base(), track=track)
    assert str(e) == "evidence.track.time: sample at 5.2 s is outside the reconstruction horizon [0, 4] s"
    assert e.field == "evidence.track.time"


def test_observation_before_zero_and_the_explicit_horizon(tmp_path):
    e = error(tmp_path, base(), track="t,x,y\n-0.1,0,0\n1,1,1\n")
    assert "sample at -0.1 s" in str(e)
    e = error(tmp_path, changed("reconstruction.horizon", "1 s"))
    assert "sample at 1.5 s is outside the reconstruction horizon [0, 1] s" in str(e)


def test_edr_outside_the_horizon_at_its_offset(tmp_path):
    d = setp(base(), "evidence.edr", edr() | {"time_offset": "2.5 s"})
    e = error(tmp_path, d)
    assert e.field == "evidence.edr.time" and "sample at 2 s" in str(e) and "4.5 s on the model's clock" in str(e)


# ----------------------------------------------------------------------------------------- [uncertainty]

def test_uncertainty_priors_as_dotted_keys_and_nested_tables_in_si(tmp_path):
    d = base()
    d["uncertainty"] = {"surface.friction_factor": "uniform(0.7, 0.9)",
                        "vehicle": {"mass": "normal(3000 lb, 100 lb)"}}
    pr = load(tmp_path, d)
    priors = dict(pr.settings.priors)
    assert set(priors) == {"surface.friction_factor", "vehicle.mass"}
    assert priors["surface.friction_factor"].name == "uniform"
    assert priors["surface.friction_factor"].args == pytest.approx((0.7, 0.9))
    assert priors["vehicle.mass"].args == pytest.approx((3000 * 0.45359237, 100 * 0.45359237))


@pytest.mark.parametrize("prior, message", [
    ({"vehicle.masss": "normal(1300 kg, 50 kg)"}, "uncertainty.vehicle.masss"),
    ({"vehicle.mass": ["1200 kg", "1300 kg"]}, "uncertainty.vehicle.mass = ['1200 kg', '1300 kg']: expected a "
                                                 "distribution (uniform, normal, truncnormal or triangular), not a "
                                                 "grid of values"),
    ({"surface.friction_factor": "uniform(0.9, 0.7)"}, "expected lo < hi (the range is empty)"),
    ({}, "[uncertainty]: expected at least one parameter path = distribution"),
])
def test_uncertainty_errors(tmp_path, prior, message):
    d = base()
    d["uncertainty"] = prior
    assert message in str(error(tmp_path, d))


def test_uncertainty_without_a_reconstruction_is_refused(tmp_path):
    d = base()
    for k in ("reconstruction", "evidence"):
        d.pop(k)
    d["uncertainty"] = {"vehicle.mass": "normal(1300 kg, 50 kg)"}
    assert str(error(tmp_path, d)).startswith("[uncertainty] given without [reconstruction]")

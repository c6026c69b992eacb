"""The corpus of bad inputs (issue 11): each, one change away from a valid problem, vehicle, evidence
CSV or ``--out``, gets exactly one line on stderr naming the key, the value as written and what was
expected; exit status 2; and ``--out`` untouched (the previous run's set as it was, nothing added)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

from edsvs_opt import files as files_module
from edsvs_opt import outputs as outputs_module
from edsvs_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]
LANE = (ROOT / "problems" / "lane_change.toml").read_text().replace('file = "vehicles/bmw_320i.toml"',
                                                                    'file = "bmw_320i"')
VIDEO_DIR = ROOT / "problems" / "reconstruction"
VIDEO = (VIDEO_DIR / "lane_change_video.toml").read_text()
OLD_SET = {"summary.json": '{"old": true}\n', "trajectory.csv": "time_s\n0\n"}


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _problem(tmp: Path, text: str | bytes, name: str = "p.toml") -> list[str]:
    path = tmp / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return ["simulate", str(path)]


def _video(tmp: Path, csv: str | None = None, make: Callable[[Path], None] | None = None,
           edit: Callable[[str], str] = lambda t: t) -> list[str]:
    """The video reconstruction with its track file replaced by ``csv`` (made by ``make``)."""
    text = VIDEO
    if csv is not None:
        if make is not None:
            make(tmp / csv)
        text = _sub(text, 'file = "lane_change_video_track.csv"', f'file = "{csv}"')
    else:
        (tmp / "lane_change_video_track.csv").write_bytes((VIDEO_DIR / "lane_change_video_track.csv").read_bytes())
    (tmp / "v.toml").write_text(edit(text))
    return ["reconstruct", str(tmp / "v.toml")]


def _speed(value: str) -> Callable[[Path], list[str]]:
    return lambda tmp: _problem(tmp, _sub(LANE, 'speed = "45 mph"', f'speed = "{value}"'))


BIG = "1" + "0" * 400
SHOWN_BIG = "1000000000000000000000000000...0000000000000000000000000000 (401 characters)"
NESTED = "a = " + "[" * 1000 + "]" * 1000 + "\n"

CASES: list[tuple[str, Callable[[Path], list[str]], str]] = [
    ("latin-1 file", lambda t: _problem(t, _sub(LANE, "Lane change", "Lane change café").encode("latin-1")),
     "{tmp}/p.toml: not UTF-8 text (byte 0xe9 on line 3); expected a file saved as UTF-8"),
    ("utf-16 file", lambda t: _problem(t, LANE.encode("utf-16")),
     "{tmp}/p.toml: not UTF-8 text (byte 0xff on line 1); expected a file saved as UTF-8"),
    ("latin-1 vehicle file", lambda t: (t / "car.toml").write_bytes(
        (ROOT / "problems" / "vehicles" / "bmw_320i.toml").read_text().replace("BMW", "BMW é").encode("latin-1"))
     and _problem(t, _sub(LANE, 'file = "bmw_320i"', 'file = "car.toml"')),
     "{tmp}/car.toml: not UTF-8 text (byte 0xe9 on line 1); expected a file saved as UTF-8"),
    ("vehicle file is a directory", lambda t: (t / "car.toml").mkdir()
     or _problem(t, _sub(LANE, 'file = "bmw_320i"', 'file = "car.toml"')),
     ("vehicle.file = 'car.toml': no such vehicle file (relative to {tmp}) or library vehicle; library: bmw_320i, "
      "ford_crown_victoria, ford_escort, pickup_dual_rear, vw_vanagon")),
    ("directory as problem", lambda t: (t / "d.toml").mkdir() or ["simulate", str(t / "d.toml")],
     "{tmp}/d.toml: is a directory; expected a file"),
    ("missing problem", lambda t: ["simulate", str(t / "none.toml")], "{tmp}/none.toml: file not found"),
    ("/dev/zero as problem", lambda t: ["simulate", "/dev/zero"],
     "/dev/zero: is not a regular file (a device, FIFO or socket); expected a file"),
    ("nested 1000 deep", lambda t: _problem(t, NESTED + LANE),
     "{tmp}/p.toml: not valid TOML (nested too deeply; expected at most 16 levels)"),
    ("nested 20 deep", lambda t: _problem(t, "a = " + "[" * 20 + "]" * 20 + "\n" + LANE),
     "{tmp}/p.toml: nested too deeply; expected at most 16 levels of tables and arrays"),
    ("400-digit mass", lambda t: _problem(t, _sub(LANE, 'file = "bmw_320i"', f'file = "bmw_320i"\nmass = {BIG}')),
     f"vehicle.mass = {SHOWN_BIG}: not a finite number; expected a mass such as '1500 kg' or '3300 lb'"),
    ("400-digit mu_peak", lambda t: _problem(t, _sub(LANE, 'file = "bmw_320i"',
                                                     f'file = "bmw_320i"\ntires.front.mu_peak = {BIG}')),
     f"tires.lf.mu_peak = {SHOWN_BIG}: expected a finite number"),
    ("400-digit heading", lambda t: _problem(t, _sub(LANE, 'speed = "45 mph"', f'speed = "45 mph"\nheading = {BIG}')),
     f"initial.heading = {SHOWN_BIG}: not a finite number; expected an angle such as '3 deg'"),
    ("5000-digit integer", lambda t: _problem(t, _sub(LANE, 'speed = "45 mph"', "speed = 1" + "0" * 5000)),
     "{tmp}/p.toml: not valid TOML (an integer of more than 4300 digits); expected a finite number"),
    ("1e400 mass", lambda t: _problem(t, _sub(LANE, 'file = "bmw_320i"', 'file = "bmw_320i"\nmass = "1e400 kg"')),
     "vehicle.mass = '1e400 kg': not a finite number; expected a mass such as '1500 kg' or '3300 lb'"),
    ("inf steer point", lambda t: _problem(t, _sub(LANE, "[0.5, 0.0]", "[0.5, inf]")),
     "driver.steer.points[1] = [0.5, inf]: expected a row [index, value] of two finite numbers"),
]
QUANTITY = "not a quantity (a number and a unit, nothing else); expected a speed such as '45 mph' or '20 m/s'"
for bad in ("9**9**9 mph", "4,5 m/s", "4 5 mph", "45 mph 3", "m/s", "45 % mph", "45 mph; rm", ""):
    CASES.append((f"speed {bad!r}", _speed(bad), f"initial.speed = {bad!r}: {QUANTITY}"))
CASES += [
    ("unknown unit", _speed("45 mpj"),
     "initial.speed = '45 mpj': not a quantity (unknown unit 'mpj'); expected a speed such as '45 mph' or '20 m/s'"),
    ("hexadecimal", _speed("0x2d mph"),
     ("initial.speed = '0x2d mph': not a quantity (unknown unit 'x2d mph'); expected a speed such as '45 mph' or "
      "'20 m/s'")),
    ("a unit of another kind", _speed("45 mhp"),  # milli-horsepower
     ("initial.speed = '45 mhp': has units of [length] ** 2 * [mass] / [time] ** 3, expected a speed such as "
      "'45 mph' or '20 m/s'")),
    ("table unit with a number", lambda t: _problem(t, _sub(LANE, 'unit = "deg"', 'unit = "10 deg"')),
     ("driver.steer.unit = '10 deg': not a unit (a unit alone, no number); expected a unit of an angle, "
      "examples '3 deg'")),
    ("misspelt required key", lambda t: _problem(t, _sub(LANE, 'speed = "45 mph"', 'speeed = "45 mph"')),
     "initial.speeed: unknown key; did you mean 'speed'?"),
    ("misspelt override", lambda t: _problem(t, _sub(LANE, 'file = "bmw_320i"', 'file = "bmw_320i"\nmas = "3000 lb"')),
     ("vehicle.mas: unknown key; did you mean 'mass'? (valid keys here: ackermann, cg_height, cg_to_front_axle, "
      "cg_to_rear_axle, front_overhang, length, mass, max_steer, name, roll_couple_front, source, steer_ratio, "
      "track_front, track_rear, width, yaw_inertia)")),
    ("misspelt column key", lambda t: _video(t, edit=lambda v: _sub(v, 'x = { column = "x_m", unit = "m", sigma',
                                                                    'x = { column = "x_m", unit = "m", sigm')),
     "evidence.track.x.sigm: unknown key; did you mean 'sigma'?"),
    ("misspelt optional key", lambda t: _problem(t, _sub(LANE, 'end_time = "4 s"', 'end_time = "4 s"\ntimestpe = "1 ms"')),
     ("simulation.timestpe: unknown key; did you mean 'timestep'? (valid keys here: end_time, load_iterations, "
      "output_interval, rest_speed, timestep)")),
    ("key with a newline and escape codes", lambda t: _problem(t, _sub(LANE, 'speed = "45 mph"',
                                                                       'speed = "45 mph"\n"a\\nb\\u001b[31m" = 1')),
     "initial.a\\nb\\x1b[31m: unknown key (valid keys here: heading, sideslip, speed, x, y, yaw_rate)"),
    ("file name with a newline", lambda t: _problem(t, "x = \u0007", "new\nline.toml"),
     "{tmp}/new\\nline.toml: not valid TOML (Invalid value (at line 1, column 5))"),
    ("vehicle file with escape codes", lambda t: _problem(t, _sub(LANE, 'file = "bmw_320i"', 'file = "\\u001b[2J"')),
     ("vehicle.file = '\\x1b[2J': no such vehicle file (relative to {tmp}) or library vehicle; library: "
      "bmw_320i, ford_crown_victoria, ford_escort, pickup_dual_rear, vw_vanagon")),
    ("duplicated key", lambda t: _problem(t, _sub(LANE, 'speed = "45 mph"', 'speed = "45 mph"\nspeed = "50 mph"')),
     "{tmp}/p.toml: duplicate key initial.speed, line 11; expected each key once"),
    ("duplicated table", lambda t: _problem(t, LANE + '\n[initial]\nx = "1 m"\n'),
     "{tmp}/p.toml: not valid TOML (Cannot declare ('initial',) twice (at line 20, column 9))"),
    ("evidence is /dev/zero", lambda t: _video(t, "/dev/zero"),
     "evidence.track.file = '/dev/zero': /dev/zero: is not a regular file (a device, FIFO or socket); expected a file"),
    ("evidence is a FIFO", lambda t: _video(t, "fifo", os.mkfifo),
     "evidence.track.file = 'fifo': {tmp}/fifo: is not a regular file (a device, FIFO or socket); expected a file"),
    ("evidence is a directory", lambda t: _video(t, "dir.csv", Path.mkdir),
     "evidence.track.file = 'dir.csv': {tmp}/dir.csv: is a directory; expected a file"),
    ("evidence in latin-1", lambda t: _video(t, "l1.csv", lambda p: p.write_bytes(b"time,x\n0,\xe9\n")),
     ("evidence.track.file = 'l1.csv': {tmp}/l1.csv: not UTF-8 text (byte 0xe9 on line 2); expected a file saved "
      "as UTF-8")),
    ("evidence too large", lambda t: _video(t, "big.csv", lambda p: p.write_text("time,x\n" + "0,0\n" * 100)),
     "evidence.track.file = 'big.csv': {tmp}/big.csv: is 407 bytes; expected at most 300 bytes"),
]
OUT_CASES: list[tuple[str, Callable[[Path], Path], str]] = [
    ("--out is a file", lambda t: (t / "f").write_text("x") and t / "f",
     "--out = '{tmp}/f': is a file; expected a directory (new or of a previous run)"),
    ("--out below a file", lambda t: (t / "f").write_text("x") and t / "f" / "sub" / "out",
     "--out = '{tmp}/f/sub/out': '{tmp}/f' is a file; expected a directory path"),
]


def _old_set(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in OLD_SET.items():
        (out / name).write_text(text)


def _untouched(out: Path) -> None:
    assert sorted(p.name for p in out.iterdir()) == sorted(OLD_SET)
    for name, text in OLD_SET.items():
        assert (out / name).read_text() == text
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], "no temporary folder left"


def _check(argv: list[str], out: Path, expected: str, tmp: Path, capsys) -> None:
    code = main([*argv, "--out", str(out), "--no-plot"])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err == f"edsvs-opt: error: {expected.format(tmp=tmp)}\n"
    assert captured.out == ""


@pytest.mark.parametrize("name, make, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, monkeypatch, name, make, expected):
    if name == "evidence too large":
        monkeypatch.setattr(files_module, "MAX_INPUT_BYTES", 300)
    work = tmp_path / "in"
    work.mkdir()
    out = tmp_path / "runs" / "out"
    _old_set(out)
    _check(make(work), out, expected, work, capsys)
    _untouched(out)


@pytest.mark.parametrize("name, make, expected", OUT_CASES, ids=[c[0] for c in OUT_CASES])
def test_bad_out_is_refused_before_the_run(tmp_path, capsys, name, make, expected):
    out = make(tmp_path)
    _check(_problem(tmp_path, LANE), out, expected, tmp_path, capsys)


def test_an_out_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    out = tmp_path / "runs" / "out"
    _old_set(out)
    monkeypatch.setattr(outputs_module.os, "access", lambda path, mode: Path(path) != out.parent)
    _check(_problem(tmp_path, LANE), out, f"--out = '{out}': cannot write in '{out.parent}' (permission denied)",
           tmp_path, capsys)


def test_write_problem_that_is_a_directory_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "w").mkdir()
    argv = _video(tmp_path) + ["--write-problem", str(tmp_path / "w")]
    _check(argv, tmp_path / "out", f"--write-problem = '{tmp_path}/w': is a directory; expected a file name",
           tmp_path, capsys)
    assert not (tmp_path / "out").exists()

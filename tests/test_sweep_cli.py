"""``edsvs-opt sweep``: writes sweep.csv and sweep.png; bad input is one line, exit 2, nothing written."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from edsvs_opt.cli import main
from edsvs_opt.sweep_cli import parse_vary

ROOT = Path(__file__).resolve().parents[1]
LOCKED = ROOT / "problems" / "braking_locked.toml"
G = 9.80665


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_monte_carlo_writes_the_table_and_histograms(tmp_path, capsys):
    out = tmp_path / "mc"
    code, text, err = run(["sweep", LOCKED, "--vary", "surface.friction_factor=uniform(0.6, 0.9)", "--samples", 8,
                           "--seed", 1, "--workers", 1, "--out", out], capsys)
    assert code == 0, err
    assert (out / "sweep.csv").is_file() and (out / "sweep.png").stat().st_size > 10_000
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 8 and list(rows[0])[:2] == ["sample", "surface.friction_factor"]
    # each row is its friction factor's locked stop, v^2 / (2 mu_s f g) (BMW 320i: mu_s = 0.892)
    for r in rows:
        f = float(r["surface.friction_factor"])
        assert float(r["travel_distance_m"]) == pytest.approx(20.1168**2 / (2 * 0.892 * f * G), rel=2e-4)
    assert "sweep of 8 runs" in text and "at_rest 8" in text and " ft " in text
    assert "sweep.csv" in text and "sweep.png" in text
    # the same command again resumes from the journal: the same table
    code, _, _ = run(["sweep", LOCKED, "--vary", "surface.friction_factor=uniform(0.6, 0.9)", "--samples", 8,
                      "--seed", 1, "--workers", 1, "--out", out, "--no-plot"], capsys)
    assert code == 0 and _rows(out / "sweep.csv") == rows


def test_a_grid_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "grid"
    code, _, err = run(["sweep", LOCKED, "--vary", "initial.speed=[30 mph, 40 mph]", "--vary",
                        "surface.friction_factor=[0.7, 0.9]", "--workers", 1, "--out", out, "--no-plot"], capsys)
    assert code == 0, err
    rows = _rows(out / "sweep.csv")
    assert [(round(float(r["initial.speed_mps"]) / 0.44704), float(r["surface.friction_factor"])) for r in rows] == \
        [(30, 0.7), (30, 0.9), (40, 0.7), (40, 0.9)]
    assert not (out / "sweep.png").exists()


@pytest.mark.parametrize("vary, extra, message", [
    ("surface.friction=uniform(0.6, 0.9)", ["--samples", "4"], "did you mean 'surface.friction_factor'"),
    ("surface.friction_factor=uniform(0.9, 0.6)", ["--samples", "4"], "the range is empty"),
    ("surface.friction_factor", ["--samples", "4"], "expected PATH=SPEC"),
    ("surface.friction_factor=uniform(0.6, 0.9)", [], "samples: missing"),
    ("initial.speed=normal(45 kmh, 2 mph)", ["--samples", "4"], "not a quantity (unknown unit 'kmh'); expected a speed"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, vary, extra, message):
    out = tmp_path / "bad"
    code, _, err = run(["sweep", LOCKED, "--vary", vary, *extra, "--out", out], capsys)
    assert code == 2
    assert err.startswith("edsvs-opt: error: ") and err.count("\n") == 1 and message in err
    assert not out.exists()


def test_parse_vary_refuses_a_path_given_twice():
    from edsvs_opt import InputError

    assert parse_vary(["a.b=1", "c.d=[1, 2]"]) == {"a.b": "1", "c.d": "[1, 2]"}
    with pytest.raises(InputError, match="given twice"):
        parse_vary(["a.b=1", "a.b=2"])


def test_the_installed_command_runs_a_sweep_on_its_default_pool(tmp_path):
    out = tmp_path / "sub"
    r = subprocess.run([sys.executable, "-m", "edsvs_opt", "sweep", str(LOCKED), "--vary",
                        "vehicle.mass=normal(3300 lb, 100 lb)", "--samples", "4", "--seed", "2", "--out", str(out),
                        "--no-plot"], capture_output=True, text=True, cwd=ROOT, check=False)
    assert r.returncode == 0, r.stderr
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 4 and "vehicle.mass_kg" in rows[0]
    # a locked stop does not depend on the mass
    assert max(float(x["travel_distance_m"]) for x in rows) - min(float(x["travel_distance_m"]) for x in rows) < 1e-6


def test_reconstruct_sweeps_a_case_file_reconstructing_each_sample(tmp_path, capsys):
    """``--reconstruct``: each sample of the fixed parameters is a reconstruction, a row with its status
    and the initial speed's interval; the report and the figure are the reconstructions'."""
    case = ROOT / "problems" / "reconstruction" / "impact_edr.toml"
    out = tmp_path / "rec"
    code, text, err = run(["sweep", case, "--reconstruct", "--vary", "surface.friction_factor=[0.9, 1.1]",
                           "--workers", 1, "--out", out], capsys)
    assert code == 0, err
    rows = _rows(out / "sweep.csv")
    assert [float(r["surface.friction_factor"]) for r in rows] == [0.9, 1.1]
    assert [r["status"] for r in rows] == ["solved", "solved"]
    for r in rows:
        assert float(r["initial_speed_lo95_mps"]) < float(r["initial_speed_mps"]) < float(r["initial_speed_hi95_mps"])
    assert "sweep of 2 reconstructions" in text and "status           solved 2" in text and " mph" in text
    assert (out / "sweep.png").stat().st_size > 10_000


def test_reconstruct_needs_a_case_file(tmp_path, capsys):
    code, _, err = run(["sweep", LOCKED, "--reconstruct", "--vary", "surface.friction_factor=[0.9, 1.1]",
                        "--out", tmp_path / "x"], capsys)
    assert code == 2 and "--reconstruct" in err and "no [reconstruction] section" in err
    assert not (tmp_path / "x").exists()

"""A problem written back as a problem file loads to the same motion (every example, and a
reconstruction's replay through ``--write-problem``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.problem_writer import problem_toml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "problems").glob("*.toml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_written_problem_runs_the_same_motion(path, tmp_path):
    pr = edsvs_opt.load_problem(path)
    again_path = tmp_path / "again.toml"
    again_path.write_text(problem_toml(pr, comment="round trip"))
    again = edsvs_opt.load_problem(again_path)
    assert again.vehicle == pr.vehicle and again.surface == pr.surface and again.initial == pr.initial
    a, b = edsvs_opt.simulate(pr), edsvs_opt.simulate(again)
    assert a.termination == b.termination
    np.testing.assert_allclose(b.states, a.states, rtol=1e-12, atol=1e-9)


def test_cli_write_problem_replays_the_trajectory(tmp_path, capfd):
    from edsvs_opt.cli import main

    src = ROOT / "problems" / "reconstruction" / "lane_change_video.toml"
    out, written = tmp_path / "out", tmp_path / "reconstructed.toml"
    assert main(["reconstruct", str(src), "--out", str(out), "--write-problem", str(written), "--no-plot",
                 "--quiet"]) == 0
    capfd.readouterr()
    traj = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert main(["simulate", str(written), "--out", str(tmp_path / "sim"), "--no-plot"]) == 0
    assert "not a reconstruction" not in capfd.readouterr().out  # an ordinary problem file
    sim = np.genfromtxt(tmp_path / "sim" / "trajectory.csv", delimiter=",", names=True)
    n = min(len(sim), len(traj))
    assert n == len(traj)
    assert np.max(np.hypot(sim["x_m"][:n] - traj["x_m"], sim["y_m"][:n] - traj["y_m"])) < 1e-3


def test_simulate_of_a_reconstruction_file_says_it_runs_the_starting_values(tmp_path, capfd):
    from edsvs_opt.cli import main

    src = ROOT / "problems" / "reconstruction" / "lane_change_video.toml"
    assert main(["simulate", str(src), "--out", str(tmp_path / "sim"), "--no-plot"]) == 0
    assert "runs its starting values" in capfd.readouterr().out

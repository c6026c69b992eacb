"""ModelStructure: the lean structures ``fitted`` picks are exact, and mismatched data is refused."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.errors import InputError
from edsvs_opt.model import DEFAULT_LOAD_TOLERANCE_G, ModelStructure, pack_params
from edsvs_opt.simulate import model_structure
from edsvs_opt.surface import Surface

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


@pytest.mark.parametrize("name, antilock, sloped", [
    ("lane_change", False, False), ("braking_antilock", True, False), ("grade_cross_slope", False, True),
])
def test_fitted_structure_has_only_the_branches_the_data_can_use(name, antilock, sloped):
    pr = edsvs_opt.load_problem(PROBLEMS / f"{name}.toml")
    s = model_structure(pr)
    assert (s.antilock, s.sloped) == (antilock, sloped)
    assert s.rolloff_rows == len(pr.vehicle.rolloff.slip)


@pytest.mark.parametrize("name", ["lane_change", "braking_in_turn", "braking_antilock", "grade_cross_slope"])
def test_lean_structure_gives_the_general_structure_result(name):
    # the branches left out are zero for these data, so the trajectories agree to rounding
    pr = edsvs_opt.load_problem(PROBLEMS / f"{name}.toml")
    lean = edsvs_opt.simulate(pr)
    general = edsvs_opt.simulate(pr, structure=ModelStructure(rolloff_rows=len(pr.vehicle.rolloff.slip),
                                                              load_tolerance_g=DEFAULT_LOAD_TOLERANCE_G))
    assert lean.termination == general.termination
    assert len(lean.time_s) == len(general.time_s)
    for f in ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps"):
        np.testing.assert_allclose(lean.state(f), general.state(f), rtol=0, atol=1e-9)
    np.testing.assert_allclose(lean.output("fz_lf_N"), general.output("fz_lf_N"), rtol=0, atol=1e-6)


def test_structure_without_antilock_refuses_a_vehicle_with_antilock():
    pr = edsvs_opt.load_problem(PROBLEMS / "braking_antilock.toml")
    s = ModelStructure(rolloff_rows=len(pr.vehicle.rolloff.slip), antilock=False)
    with pytest.raises(InputError, match=r"tire lf has antilock \(eta_a = .*\) but the model structure has no "
                                         r"antilock branch"):
        pack_params(s, pr.vehicle, pr.surface)


def test_level_structure_refuses_a_sloped_surface():
    pr = edsvs_opt.load_problem(PROBLEMS / "lane_change.toml")
    s = ModelStructure(rolloff_rows=len(pr.vehicle.rolloff.slip), sloped=False)
    with pytest.raises(InputError, match=r"the surface is sloped \(grade 0.03, cross-slope 0\) but the model "
                                         r"structure is for a level road"):
        pack_params(s, pr.vehicle, replace(pr.surface, grade=0.03))


def test_level_structure_takes_a_level_surface():
    pr = edsvs_opt.load_problem(PROBLEMS / "lane_change.toml")
    s = ModelStructure(rolloff_rows=len(pr.vehicle.rolloff.slip), sloped=False)
    assert pack_params(s, pr.vehicle, Surface()).size == len(s.params())


@pytest.mark.parametrize("name", ["smooth", "antilock", "sloped"])
def test_structure_flags_must_be_booleans(name):
    with pytest.raises(InputError, match=rf"{name} = 1: expected True or False"):
        ModelStructure(**{name: 1})


def test_structure_keys_differ_by_branch_set():
    keys = {ModelStructure(antilock=a, sloped=s).key for a in (True, False) for s in (True, False)}
    assert len(keys) == 4

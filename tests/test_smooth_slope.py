"""The smooth twin on a sloped road: the holding force of a braked wheel stays bounded while the
load loop iterates, so the twin follows the exact model at speed.

Found on a spin reconstructed on a 6 % downhill grade with a 3 % cross-slope: at a sliding state
with the rear wheels locked, a load iterate below 0 made the lock-up's attempted force negative, the
holding force's ratio ``available / demand`` a huge negative number, which the smooth twin's at-rest
bump (about 1e-7 at 30 m/s) did not make up for: the load loop diverged (loads of 48,000 and -35,600 N,
residual 970 g) and the shooting interval returned NaN from an ordinary start.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from edsvs_opt.integrator import outputs_function
from edsvs_opt.layout import INPUTS, OUTPUTS, STATES
from edsvs_opt.loader import LIBRARY, load_vehicle
from edsvs_opt.model import ModelStructure, pack_params
from edsvs_opt.ops import EXACT, Smooth
from edsvs_opt.surface import Surface
from edsvs_opt.tire import TireParams, holding_force

TIRE = TireParams(c_alpha=8e4, mu_p=0.9, mu_s=0.7, mu_slip=0.15, n_tires=1, eta_a=0.0, brake_mode=1.0,
                  throttle_mode=1.0)
GRAVITY = (0.587, -0.294, 9.78)  # in tire axes, m/s^2: about a 6 % grade and a 3 % cross-slope


@pytest.mark.parametrize("ops", [EXACT, Smooth(0.01)], ids=["exact", "smooth"])
@pytest.mark.parametrize("fz", [-10000.0, -500.0, 0.0, 100.0, 4000.0])
@pytest.mark.parametrize("f_brake", [-9000.0, 0.0, 1500.0])
def test_holding_force_is_bounded_by_the_slope_demand(ops, fz, f_brake):
    """At any load iterate and attempted force (negative where a lock-up acts on a negative load),
    a wheel holds at most its share of gravity's in-plane pull, ``|(g_x, g_y)| max(F_z, 0) / g_z``
    (the smooth twin's min exceeds the exact one by at most half its width: 0.5 % here)."""
    c, s = ca.SX.sym("c"), ca.SX.sym("s")
    hx, hy = holding_force(ops, TIRE, fz, c, s, f_brake, GRAVITY)
    f = ca.Function("h", [c, s], [hx, hy])
    gx, gy, gz = GRAVITY
    bound = np.hypot(gx, gy) / gz * max(fz, 0.0) * (1.0 + 0.5 * getattr(ops, "eps", 0.0)) + 1e-6
    for cos_a, sin_a in ((0.0, 0.0), (0.3, 0.1), (0.999, 0.0447)):
        h = np.hypot(*(float(v) for v in f(cos_a, sin_a)))
        assert h <= bound, (fz, f_brake, cos_a, sin_a, h, bound)


def _outputs(structure: ModelStructure, surface: Surface, x: dict, u: dict) -> dict[str, float]:
    veh = load_vehicle(LIBRARY / "ford_crown_victoria.toml")
    p = pack_params(structure, veh, surface, {w: "lockup" for w in ("lf", "rf", "lr", "rr")},
                    {w: "force" for w in ("lf", "rf", "lr", "rr")}, smoothing=0.01, rest_blend_mps=0.05)
    _, y = outputs_function(structure)(STATES.pack(x), INPUTS.pack(u), p)
    return dict(zip(OUTPUTS.fields, np.asarray(y).ravel()))


def test_smooth_twin_follows_the_exact_model_sliding_on_a_slope():
    """The state where the spin's shooting interval returned NaN: 30 m/s, sliding 4 deg, yawing at
    -0.68 rad/s, rear wheels locked. The smooth twin's load loop (two Newton iterations) ends as
    close as on a level road (0.0027 g both) and its accelerations agree with the exact model's
    (measured: within 0.002 m/s^2 and 0.001 rad/s^2; 9,145 m/s^2 apart before the fix)."""
    surface = Surface(grade=-0.06, cross_slope=0.03)
    veh = load_vehicle(LIBRARY / "ford_crown_victoria.toml")
    x = {"x_m": 0.0, "y_m": 0.0, "psi_rad": -0.1296, "u_mps": 29.84, "v_mps": 2.268, "r_radps": -0.683, "s_m": 0.0}
    u = {f: 0.0 for f in INPUTS.fields} | {"steer_rad": -0.0862, "brake_lr": 1.0, "brake_rr": 1.0}
    smooth = _outputs(ModelStructure.fitted(veh, surface, smooth=True, load_iterations=2), surface, x, u)
    exact = _outputs(ModelStructure.fitted(veh, surface), surface, x, u)
    assert smooth["load_residual_g"] < 0.01
    assert all(smooth[f"fz_{w}_N"] > 0 for w in ("lf", "rf", "lr", "rr"))
    for name, tol in (("ax_mps2", 0.05), ("ay_mps2", 0.05), ("yaw_accel_radps2", 0.05)):
        assert abs(smooth[name] - exact[name]) < tol, (name, smooth[name], exact[name])

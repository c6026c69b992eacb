"""The analysis notebooks run top to bottom through a real Jupyter kernel (nbclient), are stored without
outputs, and their numbers are the physics: each run appends one cell (not stored) that prints what
the checks below read, as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
CELL_TIMEOUT_S = 600
"""A hang guard per cell, not a speed target: the notebooks' run times are measured by
``benchmarks/notebooks.py`` (each under two minutes), never asserted here."""
NOTEBOOKS = {"tour": ROOT / "notebooks" / "tire_model_tour.ipynb",
             "uncertainty": ROOT / "notebooks" / "speed_range_uncertainty.ipynb",
             "reconstruction": ROOT / "notebooks" / "lane_change_reconstruction.ipynb"}
G = 9.80665
MPH = 0.44704
FT = 0.3048

REPORT = {
    "tour": '''
import json as _json
_s = summary_table
print("REPORT" + _json.dumps({
    "mu_p": tire.mu_peak, "mu_s": tire.mu_slide, "c_alpha": tire.cornering_stiffness_N_per_rad,
    "peak_fy": {str(k): float(-c["fy_N"].min()) for k, c in curves.groupby("load_N")},
    "secant_fy": {str(k): float(-c["fy_N"].iloc[1] / np.radians(c["alpha_deg"].iloc[1]))
                  for k, c in curves.groupby("load_N")},
    "alpha1_rad": float(np.radians(curves["alpha_deg"].iloc[1])),
    "first_locked": float(first_locked),
    "fx_locked": float(lockup_table["fx_N"].iloc[-1]), "fy_locked": float(lockup_table["fy_N"].iloc[-1]),
    "terminations": list(_s["termination"]), "heading": list(_s["heading_deg"]),
    "marks_ft": list(_s["tire_marks_ft"]), "figures": len(plt.get_fignums())}))
''',
    "uncertainty": '''
import json as _json
print("REPORT" + _json.dumps({
    "samples": len(mc), "rest": len(rest), "linear_sd_m": linear_sd_m, "mc_sd_m": mc_sd_m,
    "ranks": sens[sens["outcome"] == "travel_distance_m"]["parameter"].tolist(),
    "elasticity_f": float(travel.set_index("parameter").loc["surface.friction_factor", "elasticity"]),
    "derivative_f": float(d_dtheta["surface.friction_factor"]),
    "mc_slope_f": float(np.polyfit(rest["surface.friction_factor"], rest["travel_distance_m"], 1)[0]),
    "speed_range_mph": [float(x) for x in speed_range_mph],
    "closed_range_mph": [float(x) for x in np.quantile(closed_mph, [0.025, 0.5, 0.975])],
    "f_in_range": bool(mc["surface.friction_factor"].between(0.7, 1.0).all()),
    "skid": {"success": bool(skid_rec.success), "v0": skid_rec.initial_speed_mps, "v_true": skid_v_true,
             "noise_ci": list(skid_noise_ci), "lin_ci": list(skid_lin_ci),
             "shares": {e.path: e.share for e in skid_lin.effects}, "measurement_share": skid_lin.measurement_share,
             "lin_par_sd": skid_lin_par_sd, "mc_par_sd": skid_mc.parameter_sd_mps,
             "converged": skid_mc.converged, "samples": skid_mc.samples, "textbook": skid_textbook_mps,
             "mc_over_textbook": [float(x) for x in skid_mc.speeds_mps / textbook_drawn_mps]},
    "figures": len(plt.get_fignums())}))
''',
    "reconstruction": '''
import json as _json
print("REPORT" + _json.dumps({
    "success": bool(rec.success), "v0": rec.initial_speed_mps, "ci": list(rec.initial_speed_ci95_mps),
    "v_true": v_true, "inside": float(inside), "replay_m": rec.replay_max_deviation_m(),
    "lin_ci": list(lin.ci95_mps), "lin_par_sd": lin_par_sd, "mc_par_sd": mc.parameter_sd_mps,
    "converged": mc.converged, "samples": mc.samples, "shares": float(lin.measurement_share + sum(e.share for e in lin.effects)),
    "figures": len(plt.get_fignums()) + int(overview.axes != [])}))
''',
}


def _clean(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.mark.parametrize("name", list(NOTEBOOKS))
def test_notebook_is_stored_without_outputs(name):
    nb = _clean(NOTEBOOKS[name])
    assert nb["nbformat"] == 4
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and nb["cells"][0]["cell_type"] == "markdown", "opens with what it shows"
    for i, cell in enumerate(code):
        assert cell.get("outputs") == [] and cell.get("execution_count") is None, f"code cell {i} has outputs"


@pytest.fixture(scope="module", params=list(NOTEBOOKS))
def executed(request):
    """The notebook run by a real kernel from the repo root, with the report cell appended."""
    name = request.param
    nb = nbformat.read(NOTEBOOKS[name], as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(REPORT[name]))
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs if o.get("output_type") == "stream")
    line = next(x for x in text.splitlines() if x.startswith("REPORT"))
    report = json.loads(line[len("REPORT"):])
    # figures: shown as images by the inline backend, or still open under MPLBACKEND=Agg (CI)
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    report["figures"] = max(report["figures"], images)
    return name, report


def test_notebook_runs_and_its_numbers_are_the_physics(executed):
    name, r = executed
    assert r["figures"] >= 3
    if name == "tour":
        for load, peak in r["peak_fy"].items():  # the Fiala curve saturates at mu_p F_z
            assert peak == pytest.approx(r["mu_p"] * float(load), rel=1e-6)
        a1 = r["alpha1_rad"]
        for load, secant in r["secant_fy"].items():  # and starts as the cubic of the cornering stiffness
            ab = r["c_alpha"] * math.sin(a1) / (r["mu_p"] * float(load))
            fiala = r["mu_p"] * float(load) * (ab - ab * ab / 3 + ab**3 / 27)
            assert secant == pytest.approx(fiala / a1, rel=1e-9)
            assert secant == pytest.approx(r["c_alpha"], rel=0.05)
        # the wheel locks once the demand reaches mu_p (1 - 1.72 alpha) F_z, then slides at mu_s F_z
        alpha = math.radians(4.0)
        assert r["first_locked"] == pytest.approx(1 - 1.72 * alpha, abs=0.011)
        assert math.hypot(r["fx_locked"], r["fy_locked"]) == pytest.approx(r["mu_s"] * 4000.0, rel=1e-6)
        assert r["fy_locked"] == pytest.approx(-r["mu_s"] * 4000.0 * math.sin(alpha), rel=1e-6)
        assert r["terminations"] == ["at_rest", "at_rest"]
        assert abs(r["heading"][1]) < abs(r["heading"][0]) - 20  # antilock: less rotation
        assert r["marks_ft"][0] > r["marks_ft"][1] > 0
    elif name == "reconstruction":
        assert r["success"] and r["ci"][0] <= r["v_true"] <= r["ci"][1]  # the truth inside the 95 % interval
        assert r["v0"] == pytest.approx(r["v_true"], rel=0.005)
        assert r["inside"] >= 0.9 and r["replay_m"] < 0.5
        # the priors widen the interval, never narrow it; the shares of the variance sum to one
        assert r["lin_ci"][0] <= r["ci"][0] and r["lin_ci"][1] >= r["ci"][1]
        assert r["shares"] == pytest.approx(1.0)
        # the re-solves' spread is the linearised one, give or take 40 draws' sampling (sd ~11 %)
        assert r["converged"] == r["samples"] == 40
        assert r["mc_par_sd"] == pytest.approx(r["lin_par_sd"], rel=0.35)
    else:
        assert r["samples"] == 200 and r["rest"] >= 190 and r["f_in_range"]
        # the linearised spread matches the Monte Carlo's (first order about the centre)
        assert r["linear_sd_m"] == pytest.approx(r["mc_sd_m"], rel=0.15)
        assert r["ranks"][0] in ("surface.friction_factor", "initial.speed")
        # the braking part of the travel goes as 1/f; the first second, at 50 mph, does not depend on f
        assert -1.0 < r["elasticity_f"] < -0.3
        # the AD derivative is the slope of the Monte Carlo's travel against its friction draws
        assert r["derivative_f"] == pytest.approx(r["mc_slope_f"], rel=0.1)
        # the speed read off the simulated grid is the closed form's, to the grid's interpolation
        for got, want in zip(r["speed_range_mph"], r["closed_range_mph"]):
            assert got == pytest.approx(want, rel=0.01)
        # the skid_to_rest twin from its marks and rest: the truth inside the noise-only interval
        k = r["skid"]
        assert k["success"] and k["noise_ci"][0] <= k["v_true"] <= k["noise_ci"][1]
        assert k["v0"] == pytest.approx(k["v_true"], rel=0.005)
        # the priors widen it; friction carries the variance, the mass cancels in a locked stop
        assert k["lin_ci"][0] <= k["noise_ci"][0] and k["lin_ci"][1] >= k["noise_ci"][1]
        assert sum(k["shares"].values()) + k["measurement_share"] == pytest.approx(1.0)
        # (the survey's few per cent: where the slide began, placed by the marks' ends to sigma_ends)
        assert k["shares"]["surface.friction_factor"] > 0.85 and k["shares"]["vehicle.mass"] < 0.01
        # the re-solves' spread is the linearised one, give or take 60 draws' sampling
        assert k["converged"] == k["samples"] == 60
        assert k["mc_par_sd"] == pytest.approx(k["lin_par_sd"], rel=0.2)
        # a straight four-wheel lock to rest is the textbook's sqrt(2 mu g d), at the case's friction and per draw
        assert k["textbook"] == pytest.approx(k["v0"], rel=0.01)
        assert all(abs(x - 1) < 0.01 for x in k["mc_over_textbook"])


def test_the_parameter_sweep_notebook_runs_through_a_kernel_too():
    """``notebooks/parameter_sweep.ipynb``'s physics is checked by ``test_notebooks.py`` (exec in this
    process); here it runs top to bottom through a real kernel, as a user runs it."""
    nb = nbformat.read(ROOT / "notebooks" / "parameter_sweep.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT / "notebooks")}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors

"""Robustness benchmark: does the reconstruction converge, and are its intervals honest, on fresh cases?

Random twin cases (``edsvs_opt.reconstruction.twins``: seeded, simulated by the exact model at 1 ms,
evidence sampled with noise) in the families of ``twins.FAMILIES``: lane change / curve, straight
braking (antilock on and off), braking in a turn, spin to rest (with and without a surveyed rest
heading), throttle, skid marks and a spin's yaw marks at a scene, braking into an impact (EDR speeds
and the point of impact), and the EDR's full record alone. Each is reconstructed with default
settings and the unknowns a user would name (initial speed, pose and yaw rate where anything places
the vehicle, steer, and brake or throttle per axle where the family uses them).

Reported per family and pooled: the solved fraction; the coverage of the initial speed's 95 % interval;
the sd of z = (estimate - truth) / sd (1 for honest intervals); median and max iterations and solve
time (after the build). The baseline, solved first in the same process, is the lane change seen on
video (``problems/reconstruction/lane_change_video.toml``); ``median_over_baseline`` is the cases'
median solve over its solve. The last line is ``key=value`` pairs with at least ``cases``,
``solved_fraction_min``, ``coverage``, ``coverage_family_min``, ``zsd``, ``median_solve_s``,
``max_solve_s``. No target is asserted; a case that raises is reported as unsolved.

Run: ``python benchmarks/robustness.py [--per-family 20] [--families a,b] [--first-seed 0] [--quick]
[--grade G --cross-slope C --friction-factor F]`` (every case on that road: the truth, its
stopping test and the reconstruction; the seeds draw the same vehicles, manoeuvres and noise as on
the level, dry road).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import edsvs_opt  # noqa: E402
from edsvs_opt.reconstruction.twins import FAMILIES, make_case, score  # noqa: E402
from edsvs_opt.surface import Surface  # noqa: E402
from report import finish  # noqa: E402

BASELINE = ROOT / "problems" / "reconstruction" / "lane_change_video.toml"


def _stats(rows: list[dict]) -> dict[str, float]:
    solved = [r for r in rows if r["solved"]]
    z = np.array([r["z"] for r in solved if math.isfinite(r["z"])])
    t = np.array([r["solve_s"] for r in rows])
    it = np.array([r["iterations"] for r in rows])
    return {"n": len(rows), "solved": len(solved) / max(len(rows), 1),
            "coverage": float(np.mean([r["covered"] for r in solved])) if solved else math.nan,
            "zsd": float(np.std(z, ddof=1)) if len(z) > 1 else math.nan,
            "zmean": float(np.mean(z)) if len(z) else math.nan,
            "median_it": float(np.median(it)) if len(it) else math.nan, "max_it": float(it.max()) if len(it) else 0,
            "median_s": float(np.nanmedian(t)) if np.isfinite(t).any() else math.nan,
            "max_s": float(np.nanmax(t)) if np.isfinite(t).any() else math.nan}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-family", type=int, default=20)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="2 cases per family")
    ap.add_argument("--json", type=Path, help="write every case's row here")
    ap.add_argument("--grade", type=float, default=0.0, help="road grade of every case (rise over run, e.g. -0.06)")
    ap.add_argument("--cross-slope", type=float, default=0.0, help="road cross-slope of every case (e.g. 0.03)")
    ap.add_argument("--friction-factor", type=float, default=1.0, help="road friction factor of every case (e.g. 0.6)")
    args = ap.parse_args(argv)
    per = 2 if args.quick else args.per_family
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    # a bad value: the Surface's own error
    road = Surface(grade=args.grade, cross_slope=args.cross_slope, friction_factor=args.friction_factor)
    failures: list[str] = []

    base = edsvs_opt.reconstruct(edsvs_opt.load_case(BASELINE))
    base = edsvs_opt.reconstruct(base.case)  # built: time the solve alone
    print(f"baseline lane_change_video: {base.solve_time_s:.2f} s, {base.iterations} iterations, "
          f"{'solved' if base.success else 'FAILED'}")
    rows: list[dict] = []
    for fam in fams:
        for seed in range(args.first_seed, args.first_seed + per):
            t0 = time.perf_counter()
            try:
                twin = make_case(fam, seed, road)
                rec = edsvs_opt.reconstruct(twin.case)
                row = score(twin, rec)
            except Exception as exc:  # a case that raises is an unsolved case, reported
                traceback.print_exc()
                row = {"family": fam, "seed": seed, "solved": False, "z": math.nan, "covered": False,
                       "iterations": 0, "solve_s": math.nan, "build_s": math.nan, "status": repr(exc)[:80],
                       "truth_mps": math.nan, "estimate_mps": math.nan, "sd_mps": math.nan, "replay_m": math.nan,
                       "stages": []}
                twin = None
            rows.append(row)
            print(f"{fam:17s} {seed:3d} {'ok ' if row['solved'] else 'FAIL'} truth {row['truth_mps']:6.2f} est "
                  f"{row['estimate_mps']:6.2f} sd {row['sd_mps']:.3f} z {row['z']:+5.2f} "
                  f"{'covered' if row['covered'] else '-------'} it {row['iterations']:4d} solve "
                  f"{row['solve_s']:6.2f} s build {row['build_s']:5.1f} s replay {row['replay_m']:.2f} m "
                  f"[{row['status']}] ({time.perf_counter() - t0:.0f} s) {twin.description if twin else ''}",
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    print(f"\n{'family':17s} {'cases':>5s} {'solved':>7s} {'cover':>6s} {'zsd':>5s} {'zmean':>6s} {'med it':>6s} "
          f"{'max it':>6s} {'med s':>6s} {'max s':>6s}")
    fam_stats = {f: _stats([r for r in rows if r["family"] == f]) for f in fams}
    pooled = _stats(rows)
    for name, s in [*fam_stats.items(), ("pooled", pooled)]:
        print(f"{name:17s} {s['n']:5d} {s['solved']:7.2f} {s['coverage']:6.2f} {s['zsd']:5.2f} {s['zmean']:+6.2f} "
              f"{s['median_it']:6.0f} {s['max_it']:6.0f} {s['median_s']:6.2f} {s['max_s']:6.2f}")
    kv = {"cases": str(len(rows)),
          "solved_fraction_min": f"{min(s['solved'] for s in fam_stats.values()):.3f}",
          "solved_fraction": f"{pooled['solved']:.3f}",
          "coverage": f"{pooled['coverage']:.3f}",
          "coverage_family_min": f"{min((s['coverage'] for s in fam_stats.values()), default=math.nan):.3f}",
          "zsd": f"{pooled['zsd']:.3f}", "zmean": f"{pooled['zmean']:.3f}",
          "median_solve_s": f"{pooled['median_s']:.3f}", "max_solve_s": f"{pooled['max_s']:.3f}",
          "median_iterations": f"{pooled['median_it']:.0f}", "max_iterations": f"{pooled['max_it']:.0f}",
          "baseline_solve_s": f"{base.solve_time_s:.3f}",
          "median_over_baseline": f"{pooled['median_s'] / max(base.solve_time_s, 1e-9):.2f}",
          "grade": f"{road.grade:g}", "cross_slope": f"{road.cross_slope:g}",
          "friction_factor": f"{road.friction_factor:g}"}
    kv |= {f"solved_{f}": f"{s['solved']:.3f}" for f, s in fam_stats.items()}
    return finish(kv, failures)


if __name__ == "__main__":
    sys.exit(main())

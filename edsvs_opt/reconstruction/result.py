"""The result of a reconstruction: inputs with bands, residuals, solver report, replay, writers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..layout import INPUTS
from ..units import DISPLAY
from ..results import _atomic_write
from .context import IX, RunContext, mark_flags
from .diagnostics import fit_rms_sigma
from .uncertainty import Z95


@dataclass
class Reconstruction:
    """What :func:`edsvs_opt.reconstruct` found.

    Attributes
    ----------
    X : ndarray (states x nodes)
        States at the shooting nodes (SI, :data:`STATES` rows).
    C : ndarray (profiles x nodes)
        Reconstructed input profiles at the control nodes (rad, lock-up fraction or N).
    substates : ndarray (states x sub-steps)
        States on the integration grid.
    success : bool
        The last homotopy stage converged (earlier stages only warm-start it).
    stages : list of dict
        One IPOPT solve per smoothing width: status, iterations, success.
    channels : dict
        Residuals per evidence channel.
    replay : SimulationResult
        The exact model run with the reconstructed inputs.
    covariance : CovarianceInfo or None
    messages : list of str
    """

    case: Any
    transcription: Any
    w: np.ndarray
    X: np.ndarray
    C: np.ndarray
    theta: np.ndarray
    decisions: np.ndarray  # the evidence terms' free decisions, in transcription.decisions order
    substates: np.ndarray
    gaps: np.ndarray
    stages: list[dict]
    success: bool
    build_time_s: float
    solve_time_s: float
    channels: dict
    regularization: float
    replay: Any
    replay_problem: Any
    covariance: Any
    messages: list[str] = field(default_factory=list)
    initial_speed_mps: float = 0.0
    multipliers: np.ndarray | None = None  # IPOPT's constraint multipliers at the reported iterate
    bound_multipliers: np.ndarray | None = None  # and its bound multipliers (of the scaled decisions)
    scale: np.ndarray | None = None  # the decision variables' scales of that solve
    params: np.ndarray | None = None  # the NLP's parameter vector of that solve (last smoothing stage)
    parameter_ranges: Any = None  # ParameterRanges with the settings' priors (parametric.py), or None
    monte_carlo: Any = None  # MonteCarloRanges over those priors, when asked for (monte_carlo.py)

    @property
    def iterations(self) -> int:
        return sum(s["iterations"] for s in self.stages)

    @property
    def profiles(self) -> tuple:
        return self.transcription.profiles

    @property
    def node_times_s(self) -> np.ndarray:
        return self.transcription.node_times

    @property
    def substep_times_s(self) -> np.ndarray:
        return self.transcription.substep_times

    def profile(self, name: str) -> np.ndarray:
        names = [p.name for p in self.profiles]
        return self.C[names.index(name)]

    @property
    def initial_speed_ci95_mps(self) -> tuple[float, float] | None:
        if self.covariance is None or not math.isfinite(self.covariance.initial_speed_sd_mps):
            return None
        d = Z95 * self.covariance.initial_speed_sd_mps
        return (self.initial_speed_mps - d, self.initial_speed_mps + d)

    def estimates(self) -> dict[str, dict[str, Any]]:
        """Every scalar unknown: its estimate (SI), 95 % interval (None without a covariance) and kind.

        Keys are the unknowns' names (``initial_speed``, ``initial_x``, ``initial_heading``, ...,
        ``friction_factor``, ``edr_time_offset``); ``kind`` is the quantity's kind for display
        (``speed``, ``length``, ``angle``, ``angular_rate``, ``time`` or ``factor``).
        """
        cov, x0 = self.covariance, self.X[:, 0]
        u0, v0 = float(x0[IX["u_mps"]]), float(x0[IX["v_mps"]])
        rows = {"initial_speed": (self.initial_speed_mps, "speed",
                                  cov.initial_speed_sd_mps if cov else None),
                "initial_sideslip": (math.atan2(v0, u0), "angle", cov.initial_sideslip_sd_rad if cov else None)}
        for name, field_, kind in (("initial_x", "x_m", "length"), ("initial_y", "y_m", "length"),
                                   ("initial_heading", "psi_rad", "angle"),
                                   ("initial_yaw_rate", "r_radps", "angular_rate")):
            rows[name] = (float(x0[IX[field_]]), kind, float(cov.initial_state_sd[IX[field_]]) if cov else None)
        if len(self.theta):
            rows["friction_factor"] = (float(self.theta[0]), "factor", float(cov.theta_sd[0]) if cov else None)
        for k, d in enumerate(self.transcription.decisions):
            if d.reported:
                rows[d.name] = (float(self.decisions[k]), d.kind, float(cov.decision_sd[k]) if cov else None)
        out = {}
        names = list(self.case.settings.unknowns) + [d.name for d in self.transcription.decisions
                                                      if d.reported and d.name not in self.case.settings.unknowns]
        for name in names:
            if name in rows:
                value, kind, sd = rows[name]
                ci = [value - Z95 * sd, value + Z95 * sd] if sd is not None and math.isfinite(sd) else None
                out[name] = {"value": value, "ci95": ci, "kind": kind}
        return out

    def not_pinned(self) -> list[str]:
        """What the evidence does not pin down, in words: every scalar unknown whose 95 % interval is
        wider than :data:`PIN_LIMITS` allows or not finite (a direction the evidence leaves free), and
        every input profile whose band is wider than its limit somewhere (with the time span). Empty
        without a covariance."""
        if self.covariance is None:
            return []
        out = []
        for name, e in self.estimates().items():
            if e["ci95"] is None:
                out.append(f"the {name.replace('_', ' ')} is not pinned by the evidence: no finite 95 % interval")
                continue
            limit = PIN_LIMITS.get(name, PIN_LIMITS["edr_time_offset"] if e["kind"] == "time" else math.inf) * \
                (abs(e["value"]) if name == "initial_speed" else 1.0)
            if e["ci95"] and (e["ci95"][1] - e["ci95"][0]) / 2 > limit:
                lo, hi = e["ci95"]
                unit, f = _pin_unit(e["kind"], self.case.units)
                out.append(f"the {name.replace('_', ' ')} is not pinned by the evidence: 95 % from {lo * f:.3g} to "
                           f"{hi * f:.3g} {unit}".rstrip())
        t = self.node_times_s
        for j, prof in enumerate(self.profiles):
            half = Z95 * self.covariance.control_sd[j]
            limit = PIN_LIMITS[prof.unit]
            wide = half > limit
            if wide.any():
                k0, k1 = int(np.flatnonzero(wide)[0]), int(np.flatnonzero(wide)[-1])
                unit, f = _pin_unit({"rad": "angle", "1": "fraction", "N": "force"}[prof.unit], self.case.units)
                band = (f"its 95 % band is up to +-{half.max() * f:.3g} {unit}".rstrip() if np.isfinite(half.max())
                        else "no finite 95 % band")
                out.append(f"the {prof.name.replace('_', ' ')} from {t[k0]:.2f} s to {t[k1]:.2f} s is not pinned by "
                           f"the evidence: {band}")
        out += self._heading_not_pinned() + self._split_not_pinned()
        return out

    def _heading_not_pinned(self) -> list[str]:
        """The heading's span after t = 0 where its 95 % band is wider than ``PIN_LIMITS['heading']``."""
        sd = self.covariance.heading_sd
        if sd is None or not len(sd):
            return []
        wide = Z95 * sd > PIN_LIMITS["heading"]
        wide[0] = False  # the initial heading is an estimate of its own (see estimates())
        if not wide.any():
            return []
        t, psi = self.node_times_s, self.X[IX["psi_rad"]]
        k0, k1 = int(np.flatnonzero(wide)[0]), int(np.flatnonzero(wide)[-1])
        span = f"from {t[k0]:.2f} s" if k1 == len(t) - 1 else f"from {t[k0]:.2f} s to {t[k1]:.2f} s"
        lo, hi = psi[k1] - Z95 * sd[k1], psi[k1] + Z95 * sd[k1]
        if not math.isfinite(sd[k1]):
            return [f"the heading {span} is not pinned by the evidence: no finite 95 % interval"]
        return [f"the heading {span} is not pinned by the evidence: 95 % at {t[k1]:.2f} s from "
                f"{math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg"]

    def _split_not_pinned(self) -> list[str]:
        """Pairs of brake (or throttle) profiles whose split is not identified although their total is:
        each band wider than its limit while the band of the total is within it. The total of lock-up
        fractions weights each profile by its wheels' static load (the force it asks for); of forces, N,
        it is the plain sum."""
        cov = self.covariance.control_cov
        if cov is None:
            return []
        veh = self.case.vehicle
        L = veh.wheelbase_m
        share = {w: (veh.cg_to_rear_axle_m if w[1] == "f" else veh.cg_to_front_axle_m) / (2 * L)
                 for w in ("lf", "rf", "lr", "rr")}
        out, t = [], self.node_times_s
        profs = list(self.profiles)
        for i, a in enumerate(profs):
            for j in range(i + 1, len(profs)):
                b = profs[j]
                kind = a.name.partition("_")[0]
                if a.unit != b.unit or a.unit == "rad" or b.name.partition("_")[0] != kind:
                    continue
                wa, wb = ((sum(share[f.partition("_")[2]] for f in p.inputs) for p in (a, b)) if a.unit == "1"
                          else (1.0, 1.0))
                wa, wb = wa / (wa + wb), wb / (wa + wb)  # a weighted mean: in the profiles' own unit
                sa, sb = np.sqrt(cov[:, i, i]), np.sqrt(cov[:, j, j])
                s_tot = np.sqrt(np.clip(wa**2 * cov[:, i, i] + wb**2 * cov[:, j, j] + 2 * wa * wb * cov[:, i, j],
                                        0.0, np.inf))
                limit = PIN_LIMITS[a.unit]
                split = (Z95 * np.minimum(sa, sb) > limit) & (Z95 * s_tot <= limit)
                if split.any():
                    k0, k1 = int(np.flatnonzero(split)[0]), int(np.flatnonzero(split)[-1])
                    unit, f = _pin_unit({"1": "fraction", "N": "force"}[a.unit], self.case.units)
                    pair = f"{a.name.partition('_')[2]}/{b.name.partition('_')[2]}"
                    total = "load-weighted mean" if a.unit == "1" else "mean"
                    out.append(f"the {kind} split {pair} from {t[k0]:.2f} s to {t[k1]:.2f} s is not identified by "
                               f"the evidence; their {total} is (95 % band up to +-{Z95 * s_tot[split].max() * f:.3g}"
                               f"{' ' + unit if unit else ''})")
        return out

    def control_band(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        if self.covariance is None:
            return None
        names = [p.name for p in self.profiles]
        j = names.index(name)
        d = Z95 * self.covariance.control_sd[j]
        prof = self.profiles[j]  # a band the evidence leaves unbounded spans the profile's bounds
        return np.maximum(self.C[j] - d, prof.lower), np.minimum(self.C[j] + d, prof.upper)

    def decision_values(self) -> dict[str, float]:
        """The evidence terms' decisions at the solution, by name."""
        return {d.name: float(self.decisions[k]) for k, d in enumerate(self.transcription.decisions)}

    def replay_context(self) -> RunContext | None:
        """The exact replay as a :class:`~.context.RunContext` (None without a replay)."""
        if self.replay is None:
            return None
        return RunContext.of_run(self.replay, self.decision_values(), self.case.settings.horizon_s)

    def fit_context(self) -> RunContext:
        """The shooting solution on the sub-step grid as a :class:`~.context.RunContext` (with the exact
        replay's mark flags)."""
        S = np.asarray(self.substates, dtype=float)
        t = self.substep_times_s
        steer = self.replay_problem.driver.values_at(t)[:, INPUTS.index("steer_rad")] \
            if self.replay_problem is not None else None
        flags = None if self.replay is None else \
            {w: np.interp(t, self.replay.time_s, f) for w, f in mark_flags(self.replay).items()}
        return RunContext(t, {f: S[IX[f]] for f in IX}, self.decision_values(), self.case.settings.horizon_s, steer,
                          self.case.vehicle.steer_ratio, flags)

    def replay_max_deviation_m(self) -> float:
        """Largest distance between the exact replay's and the observed positions (every term's), m."""
        ctx = self.replay_context()
        if ctx is None:
            return math.inf
        devs = [term.deviation(ctx) for term in self.case.evidence.terms]
        return float(max((d.max() for d in devs if len(d)), default=0.0))

    def replay_state_mismatch(self) -> float:
        """Largest difference in position (m) between the shooting solution and the exact replay."""
        if self.replay is None:
            return math.inf
        S = self.substates
        t = self.substep_times_s
        rp = self.replay
        dx = np.interp(t, rp.time_s, rp.state("x_m")) - S[IX["x_m"]]
        dy = np.interp(t, rp.time_s, rp.state("y_m")) - S[IX["y_m"]]
        return float(np.max(np.hypot(dx, dy)))

    def warnings(self) -> list[str]:
        out = []
        dev = self.replay_max_deviation_m()
        if dev > REPLAY_WARNING_M:
            out.append(f"the exact model replayed with these inputs departs {dev:.2f} m from the observed path "
                       f"(more than {REPLAY_WARNING_M} m): treat the reconstruction with care")
        late = self._evidence_starts_late()
        if late is not None:
            out.append(f"the timed evidence begins at {late:.2f} s: before it the reconstructed inputs follow the "
                       f"prior alone, and the state at t = 0 leans on that; start the clock (t = 0) at the first "
                       f"observation")
        fit = fit_rms_sigma(self.channels)
        if self.success and fit > FIT_WARNING_SIGMA:
            out.append(f"the fit leaves the evidence {fit:.2g} sigma RMS from the model (about 1 is expected): a "
                       f"local solution, sigmas set too small, or a model that cannot follow the evidence (see "
                       f"residual_rms_sigma per channel): treat the reconstruction with care")
        if self.replay is not None and self.replay.termination not in ("end_time", "at_rest"):
            out.append(f"the exact replay ended early: {self.replay.messages[-1]}")
        return out

    def _evidence_starts_late(self) -> float | None:
        """The first observation time where the timed evidence begins more than
        :data:`EVIDENCE_START_WARNING_S` (or two intervals) after t = 0 while inputs are reconstructed
        and nothing untimed (a mark) can place the start; else None."""
        from .evidence import TireMark

        ev = self.case.evidence
        t = ev.times()
        t = t[np.isfinite(t)]
        if not self.profiles or not len(t) or any(isinstance(term, TireMark) for term in ev.terms):
            return None
        first = float(t.min())
        limit = max(EVIDENCE_START_WARNING_S, 2 * self.case.settings.interval_s)
        return first if first > limit + 1e-9 else None

    def summary(self) -> dict[str, Any]:
        ci = self.initial_speed_ci95_mps
        last = self.stages[-1]
        return {
            "problem": self.case.name,
            "status": "solved" if self.success else "failed",
            "ipopt_status": last["status"],
            "iterations": self.iterations,
            "stages": self.stages,
            "solve_time_s": self.solve_time_s,
            "build_time_s": self.build_time_s,
            "initial_speed_mps": self.initial_speed_mps,
            "initial_speed_ci95_mps": list(ci) if ci else None,
            "parameter_ranges": self.parameter_ranges.summary() if self.parameter_ranges is not None else None,
            "monte_carlo": self.monte_carlo.summary() if self.monte_carlo is not None else None,
            "residual_rms": {k: v["rms"] for k, v in self.channels.items()},
            "residual_rms_sigma": {k: v["rms_sigma"] for k, v in self.channels.items()},
            "replay_max_deviation_m": self.replay_max_deviation_m(),
            "replay_state_mismatch_m": self.replay_state_mismatch(),
            "unknowns": list(self.case.settings.unknowns),
            "estimates": self.estimates(),
            "not_pinned": self.not_pinned(),
            "friction_factor": float(self.theta[0]) if len(self.theta) else None,
            "friction_factor_ci95": self._ci(self.theta, "theta_sd"),
            **self._decision_summary(),
            **self._term_reports(),
            "intervals": self.transcription.N,
            "substeps": self.transcription.M,
            "warnings": self.warnings(),
            "messages": self.messages,
        }

    def derived(self) -> dict[str, tuple[float, float | None]]:
        """The evidence terms' derived quantities (the speed at impact...): name -> (value, sd or None), SI."""
        tx = self.transcription
        if not tx.derived:
            return {}
        q = np.asarray(tx.f_derived(self.w / self.scale, self.params)[0]).ravel()
        sd = self.covariance.derived_sd if self.covariance is not None else None
        return {name: (float(q[k]), float(sd[k]) if sd is not None and math.isfinite(sd[k]) else None)
                for k, (name, _) in enumerate(tx.derived)}

    def _term_reports(self) -> dict[str, Any]:
        """Each evidence term's report (:meth:`~.evidence.Term.report`), by kind and label."""
        fit, out, derived = self.fit_context(), {}, self.derived()
        for term in self.case.evidence.terms:
            r = term.report(fit, self.case, derived)
            if r is not None:
                out.setdefault(term.kind, {})[getattr(term, "label", term.kind)] = r
        return out

    def _decision_summary(self) -> dict[str, Any]:
        """``<name>_s`` and ``<name>_ci95_s`` (by the decision's unit) of every reported decision; the EDR
        clock offset's keys always (None without one)."""
        out: dict[str, Any] = {"edr_time_offset_s": None, "edr_time_offset_ci95_s": None}
        for k, d in enumerate(self.transcription.decisions):
            if d.reported:
                suffix = DECISION_SUFFIX.get(d.kind, "")
                v = float(self.decisions[k])
                ci = None
                if self.covariance is not None and math.isfinite(self.covariance.decision_sd[k]):
                    h = Z95 * float(self.covariance.decision_sd[k])
                    ci = [v - h, v + h]
                out[f"{d.name}{suffix}"], out[f"{d.name}_ci95{suffix}"] = v, ci
        return out

    def _ci(self, values: np.ndarray, sd_name: str) -> list[float] | None:
        if not len(values) or self.covariance is None or not math.isfinite(getattr(self.covariance, sd_name)[0]):
            return None
        d = Z95 * float(getattr(self.covariance, sd_name)[0])
        return [float(values[0]) - d, float(values[0]) + d]

    def input_columns(self) -> dict[str, np.ndarray]:
        cols = {"time_s": self.node_times_s}
        for p in self.profiles:
            unit = {"rad": "deg", "1": "lockup", "N": "N"}[p.unit]
            f = 180 / math.pi if p.unit == "rad" else 1.0
            cols[f"{p.name}_{unit}"] = self.profile(p.name) * f
            band = self.control_band(p.name)
            if band is not None:  # the Gaussian band, clipped to the profile's bounds
                lo, hi = np.clip(band[0], p.lower, p.upper), np.clip(band[1], p.lower, p.upper)
                cols[f"{p.name}_lo95_{unit}"], cols[f"{p.name}_hi95_{unit}"] = lo * f, hi * f
        return cols

    def write_problem(self, path: str | Path) -> Path:
        """Write the reconstructed motion as an ordinary problem file (the initial state, the input tables,
        a fitted friction factor, the reconstruction's step): ``edsvs-opt simulate`` of it replays
        ``trajectory.csv``."""
        from ..problem_writer import problem_toml

        pr = replace(self.replay_problem, name=f"{self.case.name} (reconstructed)")
        path = Path(path)
        _atomic_write(path, problem_toml(pr, comment=(
            f"The reconstruction of {self.case.name!r}, written by edsvs-opt reconstruct --write-problem.\n"
            f"Initial state and inputs as reconstructed (IPOPT: {self.stages[-1]['status']}); simulating it "
            f"replays trajectory.csv.")))
        return path


DECISION_SUFFIX = {"time": "_s", "length": "_m", "angle": "_rad", "speed": "_mps", "angular_rate": "_radps"}
"""Unit suffix of a decision's ``summary.json`` keys, by its kind."""

REPLAY_WARNING_M = 0.5
EVIDENCE_START_WARNING_S = 0.25
"""Timed evidence that begins later than this after t = 0 (with inputs reconstructed) is warned about."""
FIT_WARNING_SIGMA = 3.0
"""A converged fit whose evidence residuals exceed this RMS, in sigma units, is warned about."""

PIN_LIMITS = {"initial_speed": 0.05, "initial_x": 1.0, "initial_y": 1.0, "initial_heading": math.radians(10.0),
              "initial_yaw_rate": math.radians(20.0), "initial_sideslip": math.radians(5.0), "friction_factor": 0.1,
              "edr_time_offset": 0.25, "impact_time": 0.25, "rad": math.radians(2.0), "1": 0.25, "N": 2000.0,
              "heading": math.radians(10.0)}
"""Half-widths of a 95 % interval above which a quantity is reported as not pinned by the evidence:
the initial speed as a share of itself (5 %), positions 1 m, heading 10 deg, yaw rate 20 deg/s,
sideslip 5 deg, friction factor 0.1, EDR offset and impact time 0.25 s; input bands: steer 2 deg, lock-up 0.25,
force 2000 N; the heading along the way 10 deg."""
PIN_UNITS = {"angle": ("deg", 180 / math.pi), "angular_rate": ("deg/s", 180 / math.pi), "time": ("s", 1.0),
             "factor": ("", 1.0), "fraction": ("", 1.0)}
"""Units of the not-pinned sentences; speed, length and force are in the case's display units."""


def _pin_unit(kind: str, system: str) -> tuple[str, float]:
    return PIN_UNITS[kind] if kind in PIN_UNITS else DISPLAY[system][kind]


def finite(obj: Any) -> Any:
    """JSON-safe: non-finite floats become None."""
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj

"""Direct multiple shooting of a reconstruction: decision variables, constraints, residuals, IPOPT.

Decision vector (every entry scaled by a parameter ``scale``, so the same built solver serves
any data of the same layout)::

    w = [ vec(X) (states at the N+1 nodes) | vec(C) (profile values at the control nodes) |
          theta (unknown model parameters) | tau (EDR clock offset, if unknown) ]

Constraints: shooting gaps ``Phi(X_k, C_k, C_k+1) - X_k+1 = 0`` (scaled by the state scale), the
initial-state conditions for states not named as unknowns, and path constraints: every wheel load
>= 0 at every sub-step, and on a sloped road |roll|, |pitch| <= 15 deg. The objective is
``0.5 * ||r||^2`` with ``r`` the evidence residuals in units of their sigma plus the input-rate prior;
IPOPT runs on the Gauss-Newton Hessian ``J_r^T J_r``.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..layout import INPUTS, STATES
from ..model import ModelStructure, rest_blend_speed
from ..problem import Problem
from ..simulate import ROLL_PITCH_LIMIT_RAD
from ..tables import lerp_table
from ..ops import EXACT
from .interval import IntervalLayout, compiled_interval
from .unknowns import INITIAL, Profile, control_map, profiles, theta_fields

NX = len(STATES)
PRIOR_TIME_S = 0.05
"""Time unit of the input-rate prior: the prior adds ``integral (dc/dt / rate_scale)^2 dt / 0.05 s``, i.e.
each 0.05 s of input history weighs like one observation whose sigma is the rate scale."""
IX = {f: STATES.index(f) for f in STATES.fields}
THREADS = max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))
"""Threads that evaluate the intervals' Hessians (CasADi's threaded map): the cores this process may use,
at most 4."""


def interp_matrix(grid: np.ndarray, times: np.ndarray) -> ca.DM:
    """Sparse (len(grid) x len(times)) matrix of linear-interpolation weights: two per column.

    It must be sparse: a dense one makes every residual depend on every state and the NLP's
    derivatives lose all their structure.
    """
    rows, cols, vals = [], [], []
    for j, t in enumerate(times):
        k = int(np.clip(np.searchsorted(grid, t, side="right") - 1, 0, len(grid) - 2))
        lam = (t - grid[k]) / (grid[k + 1] - grid[k])
        rows += [k, k + 1]
        cols += [j, j]
        vals += [1 - lam, lam]
    return ca.DM(ca.Sparsity.triplet(len(grid), len(times), rows, cols), vals)


def hermite_matrices(nodes: np.ndarray, times: np.ndarray) -> tuple[ca.DM, ca.DM]:
    """Sparse weights of cubic Hermite interpolation between nodes: ``p(t) = P Wv + Pdot Wd``.

    With node values and node time-derivatives the error is of fourth order in the interval, so the
    observations depend on the node states only (not on the shooting interval's insides), which
    keeps the objective's derivatives cheap.
    """
    rows, cols, wv, wd = [], [], [], []
    for j, t in enumerate(times):
        k = int(np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, len(nodes) - 2))
        h = nodes[k + 1] - nodes[k]
        s = (t - nodes[k]) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        rows += [k, k + 1]
        cols += [j, j]
        wv += [h00, h01]
        wd += [h10 * h, h11 * h]
    sp = ca.Sparsity.triplet(len(nodes), len(times), rows, cols)
    return ca.DM(sp, wv), ca.DM(sp, wd)


@dataclass
class Block:
    """One residual channel: model values ``expr`` against parameters ``obs``, ``sigma``."""

    name: str
    times: np.ndarray
    n: int
    unit: str


@dataclass
class Transcription:
    """The built NLP of one reconstruction layout (cache it: building costs, solving is cheap)."""

    problem: Problem
    compile: bool = True
    build_time_s: float = 0.0
    profiles: tuple[Profile, ...] = ()
    blocks: list[Block] = field(default_factory=list)

    def __post_init__(self) -> None:
        t0 = time.perf_counter()
        pr, rec = self.problem, self.problem.reconstruction
        self.N, self.M = rec.intervals, rec.substeps
        self.linear = rec.controls == "linear"
        self.profiles = profiles(pr)
        self.theta = theta_fields(pr)
        self.tau_unknown = "edr_time_offset" in rec.unknowns
        self.structure = ModelStructure.fitted(pr.vehicle, pr.surface, smooth=True,
                                               load_iterations=rec.load_iterations, corrector_iterations=1)
        nc = len(self.profiles)
        self.nc_nodes = self.N + 1
        lay = IntervalLayout(self.structure, self.M, nc, tuple(map(tuple, control_map(self.profiles))), self.linear,
                             self.theta)
        self.phi, self.hess_phi, self.phi_compiled = compiled_interval(lay, self.compile)
        self._build()
        self.build_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------ sizes
    @property
    def n_x(self) -> int:
        return NX * (self.N + 1)

    @property
    def n_c(self) -> int:
        return len(self.profiles) * self.nc_nodes

    @property
    def n_w(self) -> int:
        return self.n_x + self.n_c + len(self.theta) + int(self.tau_unknown)

    def split(self, w: Any) -> tuple[Any, Any, Any, Any]:
        """Unscaled ``X (NX x N+1)``, ``C (nc x nodes)``, ``theta``, ``tau`` from an unscaled ``w``."""
        nx, nc = self.n_x, self.n_c
        X = ca.reshape(w[:nx], NX, self.N + 1)
        C = ca.reshape(w[nx:nx + nc], len(self.profiles), self.nc_nodes)
        th = w[nx + nc:nx + nc + len(self.theta)]
        tau = w[nx + nc + len(self.theta):]
        return X, C, th, tau

    @property
    def substep_times(self) -> np.ndarray:
        return np.linspace(0.0, self.problem.reconstruction.horizon_s, self.N * self.M + 1)

    @property
    def node_times(self) -> np.ndarray:
        return np.linspace(0.0, self.problem.reconstruction.horizon_s, self.N + 1)

    # ------------------------------------------------------------------------------------------ build
    def _build(self) -> None:
        pr, rec = self.problem, self.problem.reconstruction
        N, M, nc = self.N, self.M, len(self.profiles)
        n_p = len(self.structure.params())
        ws = ca.MX.sym("w", self.n_w)
        scale = ca.MX.sym("scale", self.n_w)
        pfix = ca.MX.sym("pfix", n_p)
        ufix = ca.MX.sym("ufix", len(INPUTS), N * M + 1)
        h = rec.interval_s
        w = ws * scale
        X, C, th, tau = self.split(w)
        c0 = C[:, :N] if nc else ca.MX(0, N)
        c1 = C[:, 1:] if nc else ca.MX(0, N)
        ublocks = ca.horzcat(*[ufix[:, k * M:k * M + M + 1] for k in range(N)])
        th_rep = ca.repmat(th, 1, N) if self.theta else ca.MX(0, N)
        x_end, X_sub, Z_sub = self.phi.map(N)(X[:, :N], c0, c1, th_rep, ublocks, pfix, h)
        sx = ca.reshape(scale[:self.n_x], NX, N + 1)
        gaps = (x_end - X[:, 1:]) / sx[:, 1:]
        S = ca.horzcat(X_sub, X[:, N])  # states on the sub-step grid, NX x (N M + 1)

        # residuals: obs and sigma are parameters, the interpolation in time is fixed by the layout
        res, obs_parts, self.blocks = [], [], []
        pr = self.problem

        def add(name: str, times: np.ndarray, expr: Any, unit: str) -> None:
            n = expr.numel()
            o, s = ca.MX.sym(f"obs_{name}", n), ca.MX.sym(f"sig_{name}", n)
            d = expr - o
            if name.endswith("heading"):  # an angle residual: whole turns do not count
                d = ca.atan2(ca.sin(d), ca.cos(d))
            res.append(d / s)
            obs_parts.extend([o, s])
            self.blocks.append(Block(name, times, n, unit))

        nodes = self.node_times
        psi_n, u_n, v_n = X[IX["psi_rad"], :], X[IX["u_mps"], :], X[IX["v_mps"], :]
        pose = ca.vertcat(X[IX["x_m"], :], X[IX["y_m"], :], psi_n)
        pose_dot = ca.vertcat(u_n * ca.cos(psi_n) - v_n * ca.sin(psi_n), u_n * ca.sin(psi_n) + v_n * ca.cos(psi_n),
                              X[IX["r_radps"], :])
        speed_n = ca.sqrt(u_n**2 + v_n**2)
        for ch in evidence_channels(pr):
            t = ch.times
            if ch.model == "rest":
                xe = X[:, N]
                q = ch.name.removeprefix("rest_")
                expr = ca.sqrt(xe[IX["u_mps"]] ** 2 + xe[IX["v_mps"]] ** 2) if q == "speed" else xe[IX[ch.state]]
                add(ch.name, t, expr, ch.unit)
                continue
            if ch.model == "edr" and self.tau_unknown:
                vals = [lerp_table(EXACT, ti + tau[0], list(nodes), [speed_n[k] for k in range(N + 1)])
                        for ti in ch.clock_times]
                add(ch.name, t, ca.vertcat(*vals), ch.unit)
                continue
            if ch.name in ("track_speed", "edr_speed", "track_yaw_rate"):
                Wl = interp_matrix(nodes, t)
                src = X[IX["r_radps"], :] if ch.name == "track_yaw_rate" else speed_n
                add(ch.name, t, ca.mtimes(src, Wl).T, ch.unit)
                continue
            Wv, Wd = hermite_matrices(nodes, t)
            P = ca.mtimes(pose, Wv) + ca.mtimes(pose_dot, Wd)
            xs, ys, psi = P[0, :], P[1, :], P[2, :]
            px, py = ch.point
            expr = {
                "track_x": lambda: xs + px * ca.cos(psi) - py * ca.sin(psi),
                "track_y": lambda: ys + px * ca.sin(psi) + py * ca.cos(psi),
                "track_heading": lambda: psi,
            }[ch.name]()
            add(ch.name, t, expr.T, ch.unit)
        # input-rate prior: integral of (dc/dt / scale)^2 dt / PRIOR_TIME_S, one row per interval and profile
        reg = []
        for j, prof in enumerate(self.profiles):
            d = (C[j, 1:] - C[j, :-1]) / (h * prof.rate_scale) * math.sqrt(h / PRIOR_TIME_S)
            reg.append(d.T)
        r_reg = ca.vertcat(*reg) if reg else ca.MX(0, 1)
        r_ev = ca.vertcat(*res)
        self.n_evidence = r_ev.numel()
        r = ca.vertcat(r_ev, r_reg)

        # initial-state conditions (states not named as unknowns stay at the problem's values)
        x0 = X[:, 0]
        init = ca.MX.sym("init", 6)  # x, y, psi, r, speed, sideslip (SI)
        g_init = [x0[IX["s_m"]] / sx[IX["s_m"], 0]]
        for name, fieldname in INITIAL.items():
            if name in rec.unknowns:
                continue
            k = list(INITIAL).index(name)
            if fieldname in IX:
                g_init.append((x0[IX[fieldname]] - init[k]) / sx[IX[fieldname], 0])
        u0, v0 = x0[IX["u_mps"]], x0[IX["v_mps"]]
        speed_known, slip_known = "initial_speed" not in rec.unknowns, "initial_sideslip" not in rec.unknowns
        if speed_known and slip_known:
            g_init += [(u0 - init[4] * ca.cos(init[5])) / sx[IX["u_mps"], 0],
                       (v0 - init[4] * ca.sin(init[5])) / sx[IX["u_mps"], 0]]
        elif slip_known:
            g_init.append((v0 * ca.cos(init[5]) - u0 * ca.sin(init[5])) / sx[IX["u_mps"], 0])
        elif speed_known:
            g_init.append((ca.sqrt(u0**2 + v0**2) - init[4]) / sx[IX["u_mps"], 0])
        g_init = ca.vertcat(*g_init)

        weight = pr.vehicle.mass_kg * 9.80665
        g_path = [ca.vec(Z_sub[:4, :]) / weight]
        self.sloped = pr.surface.sloped
        if self.sloped:
            g_path.append(ca.vec(Z_sub[4:, :]))
        g_path = ca.vertcat(*g_path)
        # a bound on an unknown initial sideslip bounds atan2(v0, u0), a constraint, not a box
        self.slip_bounds = rec.bounds.get("initial_sideslip") if "initial_sideslip" in rec.unknowns else None
        g_slip = ca.atan2(v0, u0) if self.slip_bounds is not None else ca.MX(0, 1)
        self.n_gap, self.n_init, self.n_path = gaps.numel(), g_init.numel(), g_path.numel()
        g = ca.vertcat(ca.vec(gaps), g_init, g_path, g_slip)

        self.obs_syms = obs_parts
        params = ca.vertcat(scale, pfix, ca.vec(ufix), init, *obs_parts)
        self.param_sizes = {"scale": self.n_w, "pfix": n_p, "ufix": ufix.numel(), "init": 6,
                            "obs": sum(o.numel() for o in obs_parts)}
        f = 0.5 * ca.sumsqr(r)
        nlp = {"x": ws, "p": params, "f": f, "g": g}
        J = ca.jacobian(r, ws)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        if rec.hessian == "exact":
            # the objective and the small constraints by CasADi's AD, the intervals by hess_phi
            k_init = self.n_gap
            k_slip = self.n_gap + self.n_init + self.n_path
            L_rest = lam_f * f + ca.dot(lam_g[k_init:k_init + self.n_init], g_init) + \
                ca.dot(lam_g[k_slip:], g_slip)
            H_rest = ca.hessian(L_rest, ws)[0]
            lam_end = ca.reshape(lam_g[:self.n_gap], NX, N) / sx[:, 1:]
            k_path = self.n_gap + self.n_init
            mu = [ca.reshape(lam_g[k_path:k_path + 4 * N * M], 4, N * M) / weight]
            mu.append(ca.reshape(lam_g[k_path + 4 * N * M:k_path + 6 * N * M], 2, N * M) if self.sloped
                      else ca.MX(2, N * M))
            blocks = self.hess_phi.map(N, "thread", THREADS)(X[:, :N], c0, c1, th_rep, ublocks, pfix, h, lam_end,
                                                             ca.vertcat(*mu))
            nd = NX + 2 * nc + len(self.theta)
            P = self._decision_selection(nd)
            BD = ca.diagcat(*[blocks[:, k * nd:(k + 1) * nd] for k in range(N)])
            D = ca.diag(scale)
            H = H_rest + ca.mtimes([D, P.T, BD, P, D])
        else:
            H = lam_f * ca.mtimes(J.T, J)
        hess = ca.Function("nlp_hess_l", [ws, params, lam_f, lam_g], [ca.triu(H)], ["x", "p", "lam_f", "lam_g"],
                           ["hess"])
        self.opts = {"hess_lag": hess, "error_on_fail": False, "print_time": False,
                     "ipopt": {"print_level": 0, "sb": "yes", "max_iter": rec.max_iterations, "tol": rec.tolerance,
                               # a small monotone barrier: the start comes from the evidence and a wheel
                               # locked at 100 % sits on its bound; the adaptive rule began at mu ~ 60
                               # there, unlocked the wheel and wandered off (spins, throttle cases)
                               "mu_strategy": "monotone", "mu_init": 1e-3, "nlp_scaling_method": "none",
                               # Gauss-Newton converges linearly once the fit is made: stop when the
                               # objective has settled (five acceptable iterates), gaps closed to 1e-8
                               "acceptable_tol": 1e-2, "acceptable_iter": 5,
                               "acceptable_constr_viol_tol": 1e-8, "acceptable_obj_change_tol": 1e-8}}
        self.nlp = nlp
        self.solvers: dict[int, Any] = {}
        # evaluation helpers (unscaled pieces at a solution)
        self.f_res = ca.Function("residuals", [ws, params], [r_ev, r_reg, r])
        self.f_jac = ca.Function("residual_jacobian", [ws, params], [J, ca.jacobian(g, ws), g])
        self.f_traj = ca.Function("trajectory", [ws, params], [S, gaps, Z_sub])

    def _decision_selection(self, nd: int) -> ca.DM:
        """Sparse 0/1 matrix (N nd x n_w): row ``k nd + a`` picks entry ``a`` of interval k's decision
        inputs ``d_k = (X[:, k], C[:, k], C[:, k+1], theta)`` from ``w``."""
        nc, rows, cols = len(self.profiles), [], []
        for k in range(self.N):
            idx = [k * NX + i for i in range(NX)]
            idx += [self.n_x + k * nc + j for j in range(nc)] + [self.n_x + (k + 1) * nc + j for j in range(nc)]
            idx += [self.n_x + self.n_c + t for t in range(len(self.theta))]
            rows += [k * nd + a for a in range(nd)]
            cols += idx
        return ca.DM(ca.Sparsity.triplet(self.N * nd, self.n_w, rows, cols), 1.0)

    def solver(self, print_level: int = 0, max_iterations: int | None = None) -> Any:
        """The IPOPT solver (built once per print level and iteration limit; default the settings')."""
        key = print_level if max_iterations is None else (print_level, max_iterations)
        if key not in self.solvers:
            ipopt = {**self.opts["ipopt"], "print_level": print_level}
            if max_iterations is not None:
                ipopt["max_iter"] = max_iterations
            self.solvers[key] = ca.nlpsol("reconstruction", "ipopt", self.nlp, {**self.opts, "ipopt": ipopt})
        return self.solvers[key]

    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n_eq = self.n_gap + self.n_init
        lo = [np.zeros(n_eq), np.zeros(4 * self.N * self.M)]
        hi = [np.zeros(n_eq), np.full(4 * self.N * self.M, np.inf)]
        if self.sloped:
            lo.append(np.full(2 * self.N * self.M, -ROLL_PITCH_LIMIT_RAD))
            hi.append(np.full(2 * self.N * self.M, ROLL_PITCH_LIMIT_RAD))
        if self.slip_bounds is not None:
            lo.append(np.array([self.slip_bounds[0]]))
            hi.append(np.array([self.slip_bounds[1]]))
        return np.concatenate(lo), np.concatenate(hi)


@dataclass(frozen=True)
class EvidenceChannel:
    """One residual channel of the evidence, with its data (SI)."""

    name: str  # track_x, track_y, track_heading, track_speed, track_yaw_rate, edr_speed, rest_x, ...
    model: str  # 'track', 'edr' or 'rest'
    times: np.ndarray  # on the model's clock (EDR at its nominal offset)
    values: np.ndarray
    sigma: np.ndarray
    unit: str
    point: tuple[float, float] = (0.0, 0.0)
    clock_times: np.ndarray | None = None  # EDR: its own clock, before the offset
    state: str = ""


def evidence_channels(problem: Problem) -> list[EvidenceChannel]:
    """The evidence as residual channels (missing samples dropped), in the NLP's order."""
    ev, out = problem.evidence, []
    if ev.track is not None:
        tr = ev.track
        both = ~np.isnan(tr.x.values) & ~np.isnan(tr.y.values)
        units = {"x": "m", "y": "m", "heading": "rad", "speed": "m/s", "yaw_rate": "rad/s"}
        for k, ch in tr.channels().items():
            mask = both if k in ("x", "y") else ~np.isnan(ch.values)
            if mask.any():
                vals = ch.values[mask]
                if k == "heading":
                    vals = np.unwrap(vals)
                out.append(EvidenceChannel(f"track_{k}", "track", tr.time_s[mask], vals,
                                           np.full(mask.sum(), ch.sigma), units[k], tr.point_m))
    if ev.edr is not None:
        ed = ev.edr
        mask = ~np.isnan(ed.speed.values)
        out.append(EvidenceChannel("edr_speed", "edr", ed.time_s[mask] + ed.time_offset_s, ed.speed.values[mask],
                                   np.full(mask.sum(), ed.speed.sigma), "m/s", clock_times=ed.time_s[mask]))
    if ev.rest is not None:
        T = np.array([problem.reconstruction.horizon_s])
        rs = ev.rest
        out.append(EvidenceChannel("rest_x", "rest", T, np.array([rs.x_m]), np.array([rs.sigma_position_m]), "m",
                                   state="x_m"))
        out.append(EvidenceChannel("rest_y", "rest", T, np.array([rs.y_m]), np.array([rs.sigma_position_m]), "m",
                                   state="y_m"))
        if rs.heading_rad is not None:
            out.append(EvidenceChannel("rest_heading", "rest", T, np.array([rs.heading_rad]),
                                       np.array([rs.sigma_heading_rad]), "rad", state="psi_rad"))
        rec = problem.reconstruction
        sigma_v = max(REST_SPEED_SIGMA_MPS, rest_blend_speed(rec.timestep_s))
        out.append(EvidenceChannel("rest_speed", "rest", T, np.zeros(1), np.array([sigma_v]), "m/s"))
    return out


REST_SPEED_SIGMA_MPS = 0.05
"""A rest position means the vehicle is at rest there: final speed 0 with this sigma, or the smooth
twin's rest blend speed where that is larger (the twin creeps below it, see ``model.rest_blend_speed``)."""


def layout_key(problem: Problem) -> str:
    """Everything about a reconstruction problem that fixes its NLP's shape (not its data values)."""
    ev, rec = problem.evidence, problem.reconstruction
    structure = ModelStructure.fitted(problem.vehicle, problem.surface, smooth=True,
                                      load_iterations=rec.load_iterations, corrector_iterations=1)
    parts = [repr(rec), structure.key, repr(problem.driver.modes("brake")), repr(problem.driver.modes("throttle")),
             str(len(problem.vehicle.rolloff.slip)), repr(problem.surface.sloped),
             repr(problem.vehicle.max_steer_rad), repr(problem.vehicle.mass_kg)]
    if ev.track is not None:
        parts += [ev.track.time_s.tobytes().hex(), repr(ev.track.point_m)]
        parts += [f"{k}:{np.isnan(c.values).tobytes().hex()}" for k, c in ev.track.channels().items()]
    if ev.edr is not None:
        parts += [ev.edr.time_s.tobytes().hex(), repr(ev.edr.time_offset_s), np.isnan(ev.edr.speed.values).tobytes().hex()]
    if ev.rest is not None:
        parts.append(f"rest:{ev.rest.heading_rad is not None}")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]

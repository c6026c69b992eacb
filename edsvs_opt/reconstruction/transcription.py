"""Direct multiple shooting of a reconstruction: decision variables, constraints, residuals, IPOPT.

Decision vector (every entry scaled by a parameter ``scale``, so the same built solver serves
any data of the same layout)::

    w = [ vec(X) (states at the N+1 nodes) | vec(C) (profile values at the control nodes) |
          theta (unknown model parameters) | D (the evidence terms' free decisions: an EDR clock offset...) ]

Constraints: shooting gaps ``Phi(X_k, C_k, C_k+1) - X_k+1 = 0`` (scaled by the state scale), the
initial-state conditions for states not named as unknowns, the lifted residuals' ``s = r(w)`` (a
residual that reads a long span, :attr:`~.evidence.Observation.lifted`, is a decision of its own),
and path constraints: every wheel load >= 0 at every sub-step, and on a sloped road |roll|, |pitch|
<= 15 deg. The objective is ``0.5 * ||r||^2`` with ``r`` the evidence residuals in units of their
sigma (the lifted ones' variables in their place), the input-rate prior and the steady-start prior
(``reconstruction.steady_start``).
The residuals are the evidence terms' predictions (:mod:`.evidence`) on a :class:`~.context.NodeContext`
of the node states: this module knows no kind of evidence by name.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..build import usable_cores
from ..layout import INPUTS, STATES, WHEELS
from ..model import ModelStructure
from ..simulate import ROLL_PITCH_LIMIT_RAD
from .case import Case
from .context import IX, NodeContext
from .evidence import Decision, Observation, wrap
from .hessian import ProjectedHessian
from .interval import IntervalLayout, compiled_interval
from .unknowns import INITIAL, Profile, control_map, profiles, theta_fields

NX = len(STATES)
PRIOR_TIME_S = 0.05
"""Time unit of the input-rate prior: the prior adds ``integral (dc/dt / rate_scale)^2 dt / 0.05 s``, i.e.
each 0.05 s of input history weighs like one observation whose sigma is the rate scale."""
HUBER_RATE_SHARE = 0.25
"""Where the pseudo-Huber rate prior (``rate_prior = 'huber'``) turns from quadratic to linear: at this
share of the profile's rate scale."""
WARM_START_TOL, WARM_START_GAP = 1e-2, 1e-3
"""IPOPT's ``tol`` and ``compl_inf_tol``, and its ``constr_viol_tol`` (the gaps in units of the state
scales), in a homotopy stage before the last."""
POLISH = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}
"""IPOPT options of the exact polish after the projected approach (``reconstruction.approach``): from
the approach's point and multipliers, not pushed off the bounds."""
POLISH_BARRIERS = (1e-5, 1e-3)
"""The barriers the polish starts from, tried in turn until one converges: below the approach's final
1e-3 first (fewer iterations, mostly), then at it. From 1e-5 the first step re-centres every bound
and inequality at once; where that throws the polish into restoration (fresh spin seed 40: 200
iterations, objective 11.8 -> 187), the barrier's own decrease from 1e-3 converges (71 iterations,
objective 11.77); on spin seed 8 it is the other way round."""
POLISH_LIMIT = 120
"""Iterations a polish from a barrier before the last of :data:`POLISH_BARRIERS` may take: where it
converges it takes at most 89 (spins 0-19, straight braking, braking in a turn and skid marks 0-11;
median 10); where it does not (fresh spin seeds 40 and 59) it would run on to the stage's limit
before the polish from the next barrier converges."""
THREADS = max(1, min(4, usable_cores()))
"""Threads that evaluate the intervals' Hessians (CasADi's threaded map): the cores this process may use,
at most 4."""


@dataclass
class Transcription:
    """The built NLP of one reconstruction layout (cache it: building costs, solving is cheap)."""

    case: Case
    compile: bool = True
    build_time_s: float = 0.0
    profiles: tuple[Profile, ...] = ()
    observations: list[Observation] = field(default_factory=list)
    memory_bytes: int = 0  # resident memory its build added (set by the in-process cache)

    def __post_init__(self) -> None:
        t0 = time.perf_counter()
        pr, rec = self.case, self.case.settings
        self.N, self.M = rec.intervals, rec.substeps
        self.linear = rec.controls == "linear"
        self.profiles = profiles(pr)
        self.theta = theta_fields(pr)
        self.observations = pr.evidence.observations(rec)
        # the lifted residuals (Observation.lifted) are decisions of their own, after the terms'
        lifted = [f"{ob.name}[{i}]" for ob in self.observations if ob.lifted for i in range(ob.n)]
        self.decisions = tuple(pr.evidence.decisions(rec)) + tuple(
            Decision(name, -math.inf, math.inf, 0.0, kind="residual", scale=1.0, reported=False) for name in lifted)
        self.n_lift = len(lifted)
        self.nc_nodes = self.N + 1
        self.flag_spans = pr.evidence.flag_spans(rec)
        lay = interval_layout(pr)
        self.structure, self.mark_wheels = lay.structure, lay.marks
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
        return self.n_x + self.n_c + len(self.theta) + len(self.decisions)

    @property
    def n_eq(self) -> int:
        """The equality constraints, first in ``g``: the shooting gaps, the initial conditions and the
        lifted residuals' (``r = prediction``)."""
        return self.n_gap + self.n_init + self.n_lift

    @property
    def lift_index(self) -> np.ndarray:
        """Where the lifted residuals' variables are in ``w`` (the last decisions)."""
        return np.arange(self.n_w - self.n_lift, self.n_w)

    def split(self, w: Any) -> tuple[Any, Any, Any, Any]:
        """Unscaled ``X (NX x N+1)``, ``C (nc x nodes)``, ``theta`` and the decisions ``D`` from an
        unscaled ``w``."""
        nx, nc = self.n_x, self.n_c
        X = ca.reshape(w[:nx], NX, self.N + 1)
        C = ca.reshape(w[nx:nx + nc], len(self.profiles), self.nc_nodes)
        th = w[nx + nc:nx + nc + len(self.theta)]
        D = w[nx + nc + len(self.theta):]
        return X, C, th, D

    @property
    def substep_times(self) -> np.ndarray:
        return np.linspace(0.0, self.case.settings.horizon_s, self.N * self.M + 1)

    @property
    def node_times(self) -> np.ndarray:
        return np.linspace(0.0, self.case.settings.horizon_s, self.N + 1)

    # ------------------------------------------------------------------------------------------ build
    def _build(self) -> None:
        pr, rec = self.case, self.case.settings
        N, M, nc = self.N, self.M, len(self.profiles)
        n_p = len(self.structure.params())
        ws = ca.MX.sym("w", self.n_w)
        scale = ca.MX.sym("scale", self.n_w)
        pfix = ca.MX.sym("pfix", n_p)
        ufix = ca.MX.sym("ufix", len(INPUTS), N * M + 1)
        h = rec.interval_s
        w = ws * scale
        X, C, th, D = self.split(w)
        c0 = C[:, :N] if nc else ca.MX(0, N)
        c1 = C[:, 1:] if nc else ca.MX(0, N)
        ublocks = ca.horzcat(*[ufix[:, k * M:k * M + M + 1] for k in range(N)])
        th_rep = ca.repmat(th, 1, N) if self.theta else ca.MX(0, N)
        x_end, X_sub, Z_sub = self.phi.map(N, "thread", THREADS)(X[:, :N], c0, c1, th_rep, ublocks, pfix, h)
        sx = ca.reshape(scale[:self.n_x], NX, N + 1)
        gaps = (x_end - X[:, 1:]) / sx[:, 1:]
        S = ca.horzcat(X_sub, X[:, N])  # states on the sub-step grid, NX x (N M + 1)

        # residuals: obs and sigma are parameters, the interpolation in time is fixed by the layout
        isteer = INPUTS.index("steer_rad")
        steer = ufix[isteer, ::M]  # road-wheel steer at the nodes: the known table plus any steer profile
        A = control_map(self.profiles)
        for j in range(nc):
            if A[isteer, j]:
                steer = steer + A[isteer, j] * C[j, :]
        zf, Zf, flags = self._flag_symbols(Z_sub, h)
        ctx = NodeContext(X, self.node_times, {d.name: D[k] for k, d in enumerate(self.decisions)}, steer,
                          pr.vehicle.steer_ratio, flags, h / M)
        res, obs_parts, rows = [], [], []
        predicted = {}
        for term in pr.evidence.terms:
            predicted |= term.predict(ctx)
        s_lift, k_lift = (D[D.numel() - self.n_lift:] if self.n_lift else ca.MX(0, 1)), 0
        for ob in self.observations:
            o, sg = ca.MX.sym(f"obs_{ob.name}", ob.n), ca.MX.sym(f"sig_{ob.name}", ob.n)
            d = predicted[ob.name] - o
            res.append((wrap(ca, d) if ob.angle else d) / sg)
            obs_parts.extend([o, sg])
            if ob.lifted:  # the objective sees the residuals' own variables
                rows.append(s_lift[k_lift:k_lift + ob.n])
                k_lift += ob.n
            elif zf.numel() and ca.depends_on(predicted[ob.name], zf):
                raise RuntimeError(f"{ob.name} reads the mark flags and is not lifted (Observation.lifted)")
            else:
                rows.append(res[-1])
        # input-rate prior (rate_prior_rows): one row per interval and profile
        reg = []
        for j, prof in enumerate(self.profiles):
            huber = rec.rate_prior == "huber" and prof.name != "steer"
            reg.append(rate_prior_rows(C[j, 1:] - C[j, :-1], h, prof.rate_scale, huber).T)
        if steady_start_applies(pr):
            # steady start: the first interval's mean yaw acceleration, one observation of 0
            ir = IX["r_radps"]
            reg.append((X[ir, 1] - X[ir, 0]) / (h * rec.steady_start_radps2))
        r_reg = ca.vertcat(*reg) if reg else ca.MX(0, 1)
        r_pred = ca.vertcat(*res)  # the predictions' residuals, of the mark flags' symbols zf
        self.n_evidence = r_pred.numel()
        self.lift_rows = np.concatenate([np.arange(o.n) + sum(p.n for p in self.observations[:i])
                                         for i, o in enumerate(self.observations) if o.lifted] or [np.zeros(0, int)])
        # the NLP's residuals: the lifted rows' variables, the rest of the predictions, the priors
        r = ca.vertcat(*rows, r_reg)
        r_lift_z = r_pred[self.lift_rows.tolist()] if self.n_lift else ca.MX(0, 1)
        g_lift = s_lift - self._of_flags(r_lift_z, ws, zf, Zf, expand=True)
        r_pred = self._of_flags(r_pred, ws, zf, Zf)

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
            g_path.append(ca.vec(Z_sub[4:6, :]))
        g_path = ca.vertcat(*g_path)
        # a bound on an unknown initial sideslip bounds atan2(v0, u0), a constraint, not a box
        self.slip_bounds = rec.bounds.get("initial_sideslip") if "initial_sideslip" in rec.unknowns else None
        g_slip = ca.atan2(v0, u0) if self.slip_bounds is not None else ca.MX(0, 1)
        self.n_gap, self.n_init, self.n_path = gaps.numel(), g_init.numel(), g_path.numel()
        g = ca.vertcat(ca.vec(gaps), g_init, g_lift, g_path, g_slip)

        self.obs_syms = obs_parts
        params = ca.vertcat(scale, pfix, ca.vec(ufix), init, *obs_parts)
        self.param_sizes = {"scale": self.n_w, "pfix": n_p, "ufix": ufix.numel(), "init": 6,
                            "obs": sum(o.numel() for o in obs_parts)}
        f = 0.5 * ca.sumsqr(r)
        nlp = {"x": ws, "p": params, "f": f, "g": g}
        J = ca.jacobian(r, ws)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        self.hess_projected: ProjectedHessian | None = None
        if rec.hessian == "exact":
            # the objective in scalar code, the small constraints by CasADi's AD, the lifted residuals'
            # equalities through the flags, the intervals by hess_phi
            k_init, k_lift = self.n_gap, self.n_gap + self.n_init
            k_path = k_lift + self.n_lift
            k_slip = k_path + self.n_path
            L_small = ca.dot(lam_g[k_init:k_init + self.n_init], g_init) + ca.dot(lam_g[k_slip:], g_slip)
            H_rest = ca.hessian(L_small, ws)[0] + lam_f * self._sum_of_squares_hessian(r, ws)
            if self.n_lift:  # g_lift = s - r_lift(w): its curvature, weighted by -lam
                H_lift, dL_dz = self._lift_hessian(r_lift_z, ws, zf, Zf, -lam_g[k_lift:k_path])
                H_rest = H_rest + H_lift
            lam_end = ca.reshape(lam_g[:self.n_gap], NX, N) / sx[:, 1:]
            mu = [ca.reshape(lam_g[k_path:k_path + 4 * N * M], 4, N * M) / weight]
            mu.append(ca.reshape(lam_g[k_path + 4 * N * M:k_path + 6 * N * M], 2, N * M) if self.sloped
                      else ca.MX(2, N * M))
            if zf.numel():  # the flags' own curvature: their weights on the sub-step grid
                mu.append(ca.mtimes(dL_dz, self._flag_grid))
            blocks = self.hess_phi.map(N, "thread", THREADS)(X[:, :N], c0, c1, th_rep, ublocks, pfix, h, lam_end,
                                                             ca.vertcat(*mu))
            nd = NX + 2 * nc + len(self.theta)
            P = self._decision_selection(nd)
            # H_rest + D P^T diag(B_k) P D for given blocks: the exact Hessian with hess_phi's, the
            # projected one (the last stage's approach) with theirs projected
            B_in = ca.MX.sym("B", nd, N * nd)
            BD = ca.diagcat(*[B_in[:, k * nd:(k + 1) * nd] for k in range(N)])
            D = ca.diag(scale)
            assemble = ca.Function("hess_assemble", [ws, params, lam_f, lam_g, B_in],
                                   [ca.triu(H_rest + ca.mtimes([D, P.T, BD, P, D]))])
            H_triu = assemble(ws, params, lam_f, lam_g, blocks)
            rows, cols = P.sparsity().get_triplet()
            self.hess_projected = ProjectedHessian(ca.Function("hess_blocks", [ws, params, lam_f, lam_g], [blocks]),
                                                   assemble, np.array(cols)[np.argsort(rows)].reshape(N, nd))
        else:
            H_triu = ca.triu(lam_f * ca.mtimes(J.T, J))
        hess = ca.Function("nlp_hess_l", [ws, params, lam_f, lam_g], [H_triu], ["x", "p", "lam_f", "lam_g"],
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
        # evaluation helpers (unscaled pieces at a solution): the predictions' residuals (for reports),
        # the priors' and the NLP's own
        self.f_res = ca.Function("residuals", [ws, params], [r_pred, r_reg, r])
        # quantities the terms report with intervals (the speed at impact...), and their gradients
        derived = {}
        for term in pr.evidence.terms:
            derived |= term.derived(ctx)
        self.derived = tuple((name, kind) for name, (_, kind) in derived.items())
        q = ca.vertcat(*[ca.reshape(e, 1, 1) for e, _ in derived.values()]) if derived else ca.MX(0, 1)
        self.f_derived = ca.Function("derived", [ws, params], [q, ca.jacobian(q, ws)])
        self.f_jac = ca.Function("residual_jacobian", [ws, params], [J, ca.jacobian(g, ws), g])
        self.f_traj = ca.Function("trajectory", [ws, params], [S, gaps, Z_sub])

    def _sum_of_squares_hessian(self, r: Any, ws: Any) -> Any:
        """The Hessian in ``ws`` of ``0.5 ||r(ws)||^2``, ``J^T J + sum_i r_i d^2 r_i``, in scalar code
        (the residuals expanded: each reads a few nodes, and CasADi's matrix-level Hessian of the
        sum ran six times slower on a scene of marks)."""
        free = self._free_symbols(r, (ws,))
        f_r = ca.Function("nlp_residuals", [ws, *free], [r]).expand()
        sym = f_r.sx_in()
        rs, lam = f_r(*sym), ca.SX.sym("lam", r.numel())  # lam: the residuals' values
        J = ca.jacobian(rs, sym[0])
        H = ca.mtimes(J.T, J) + ca.hessian(ca.dot(lam, rs), sym[0])[0]
        return ca.Function("sum_of_squares_hessian", [*sym, lam], [H])(ws, *free, f_r(ws, *free))

    def _lift_hessian(self, r_z: Any, ws: Any, zf: Any, Zf: Any, weights: Any) -> tuple[Any, Any]:
        """For ``phi(ws, z) = weights^T r(ws, z)`` at ``z = Zf(ws)``: its Hessian in ``ws`` through ``z``
        to first order, ``T^T H T`` with ``H`` the Hessian in ``(ws, z)`` and ``T = [I; dZf/dws]`` (from
        the interval Jacobians), and ``d phi / d z``, the weights of the flags' own curvature that the
        interval Hessians add (as a path output's multiplier). In scalar code: a residual reads
        hundreds of scalars."""
        z = [zf] if zf.numel() else []
        free = self._free_symbols(r_z, (ws, *z))
        f_r = ca.Function("lifted_residuals", [ws, *z, *free], [r_z]).expand()
        sym = f_r.sx_in()
        r, lam = f_r(*sym), ca.SX.sym("lam", r_z.numel())
        v = ca.vertcat(sym[0], *[ca.vec(x) for x in sym[1:1 + len(z)]])
        dz = ca.mtimes(ca.jacobian(r, sym[1]).T, lam) if z else ca.SX(0, 0)
        parts = ca.Function("lift_hessian", [*sym, lam], [ca.hessian(ca.dot(lam, r), v)[0], dz])
        Hc, dz = parts(ws, *([Zf] if z else []), *free, weights)
        if not z:
            return Hc, ca.MX(0, 0)
        T = ca.vertcat(ca.MX(ca.DM.eye(self.n_w)), ca.jacobian(ca.vec(Zf), ws))
        return ca.mtimes([T.T, Hc, T]), ca.reshape(dz, zf.size1(), zf.size2())

    def _of_flags(self, expr: Any, ws: Any, zf: Any, Zf: Any, expand: bool = False) -> Any:
        """``expr`` of the flags' symbols ``zf`` with the intervals' own flags ``Zf`` in their place (in
        scalar code with ``expand``: the lifted residuals' constraint Jacobian is evaluated every
        iteration)."""
        if not zf.numel() or not expr.numel():
            return expr
        free = self._free_symbols(expr, (ws, zf))
        f = ca.Function("of_flags", [ws, zf, *free], [expr])
        return (f.expand() if expand else f)(ws, Zf, *free)

    @staticmethod
    def _free_symbols(expr: Any, but: tuple[Any, ...]) -> list[Any]:
        """The symbols ``expr`` depends on other than ``but``'s."""
        return [v for v in ca.symvar(expr) if not any(ca.is_equal(v, b) for b in but)]

    def _flag_symbols(self, Z_sub: Any, h: float) -> tuple[Any, Any, dict[str, tuple[Any, list[int]]]]:
        """The mark flags the terms read (:meth:`~.evidence.Term.flag_spans`): symbols ``zf`` (wheels x
        sub-steps of the intervals the spans touch), their values ``Zf`` (the intervals' path outputs
        ``Z_sub`` there), and by wheel its row of ``zf`` and the sub-step numbers of its columns."""
        N, M = self.N, self.M
        if not self.mark_wheels:
            return ca.MX(0, 0), ca.MX(0, 0), {}
        sel = sorted({k for _, t0, t1 in self.flag_spans
                      for k in range(max(0, int(t0 / h + 1e-9) - 1), min(N, int(math.ceil(t1 / h - 1e-9)) + 1))})
        cols = [k * M + j for k in sel for j in range(M)]
        n_path = self.phi.size1_out(2) - len(self.mark_wheels)
        zf = ca.MX.sym("zf", len(self.mark_wheels), len(sel) * M)
        flags = {w: (zf[a, :], cols) for a, w in enumerate(self.mark_wheels)}
        self._flag_grid = ca.DM(ca.Sparsity.triplet(len(cols), N * M, list(range(len(cols))), cols), 1.0)
        return zf, Z_sub[n_path:, cols], flags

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

    def solver(self, print_level: int = 0, max_iterations: int | None = None, warm_start: bool = False,
               projected: bool = False, polish: float | None = None) -> Any:
        """The IPOPT solver (built once per print level, iteration limit and kind; default the settings').

        ``warm_start``: for a homotopy stage that only starts the next one, converged at
        :data:`WARM_START_TOL` and :data:`WARM_START_GAP`: its solution is a
        start, and driving the barrier further down there only spends iterations (and, near a lock-up
        boundary, can throw a nearly converged stage into restoration).
        ``projected``: on :attr:`hess_projected` (the exact Hessian where there is none).
        ``polish``: from a nearly converged point and all its multipliers (:data:`POLISH`), at this
        initial barrier (:data:`POLISH_BARRIERS`)."""
        projected = projected and self.hess_projected is not None
        key = (print_level, max_iterations, warm_start, projected, polish)
        if key not in self.solvers:
            ipopt = {**self.opts["ipopt"], "print_level": print_level}
            if max_iterations is not None:
                ipopt["max_iter"] = max_iterations
            if warm_start:
                ipopt |= {"tol": WARM_START_TOL, "compl_inf_tol": WARM_START_TOL,
                          "constr_viol_tol": WARM_START_GAP}
            if polish is not None:
                ipopt |= POLISH | {"mu_init": polish}
            hess = {"hess_lag": self.hess_projected} if projected else {}
            self.solvers[key] = ca.nlpsol("reconstruction", "ipopt", self.nlp, {**self.opts, **hess, "ipopt": ipopt})
        return self.solvers[key]

    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n_eq = self.n_eq
        lo = [np.zeros(n_eq), np.zeros(4 * self.N * self.M)]
        hi = [np.zeros(n_eq), np.full(4 * self.N * self.M, np.inf)]
        if self.sloped:
            lo.append(np.full(2 * self.N * self.M, -ROLL_PITCH_LIMIT_RAD))
            hi.append(np.full(2 * self.N * self.M, ROLL_PITCH_LIMIT_RAD))
        if self.slip_bounds is not None:
            lo.append(np.array([self.slip_bounds[0]]))
            hi.append(np.array([self.slip_bounds[1]]))
        return np.concatenate(lo), np.concatenate(hi)


def rate_prior_rows(dc: Any, h: float, rate_scale: float, huber: bool = False) -> Any:
    """Residual rows of the input-rate prior for control steps ``dc`` over intervals of ``h`` s (CasADi
    or numbers): their squares sum to ``integral rho(dc/dt / rate_scale) dt / PRIOR_TIME_S``.

    ``rho(q) = q^2`` (quadratic), or with ``huber`` the pseudo-Huber ``rho(q) = 2 delta^2 (sqrt(1 +
    (q / delta)^2) - 1)``, ``delta`` = :data:`HUBER_RATE_SHARE`: ``q^2`` for small rates, ``2 delta |q|``
    for large ones, so that a step costs about ``2 delta |step| / (rate_scale PRIOR_TIME_S)`` whatever
    its steepness. Each row is ``q sqrt(h / PRIOR_TIME_S)``, times ``sqrt(2 / (1 + sqrt(1 + (q /
    delta)^2)))`` for the pseudo-Huber (smooth at ``q = 0``)."""
    q = dc / (h * rate_scale)
    d = q * math.sqrt(h / PRIOR_TIME_S)
    if huber:
        d = d * ca.sqrt(2.0 / (1.0 + ca.sqrt(1.0 + (q / HUBER_RATE_SHARE) ** 2)))
    return d


def sliding_at_start(case: Case) -> bool:
    """Whether a known brake holds a wheel locked (lock-up 1) at t = 0: the car slides from the start."""
    drv = case.driver
    u0 = drv.values_at(np.array([0.0]))[0]
    return any(mode == "lockup" and u0[INPUTS.index(f"brake_{w}")] >= 1.0 - 1e-9
               for w, mode in drv.modes("brake").items())


def steady_start_applies(case: Case) -> bool:
    """Whether the steady-start prior is in the NLP: set, the initial yaw rate an unknown, the car not
    sliding at t = 0 (:func:`sliding_at_start`: its yaw acceleration jumps with the sign of its yaw
    rate there, which the prior would make a cliff at zero yaw rate), and the start's yaw either seen
    by a track (whose first frames' noise a transient would follow) or not seen at all (EDR speeds, a
    point of impact: a transient's drag would follow their noise). Marks without a track draw the
    path's yaw themselves: there the prior only slowed the solve (yaw-mark scene 2 did not converge in
    2,096 iterations with it, and converges without it)."""
    rec = case.settings
    return (rec.steady_start_radps2 is not None and "initial_yaw_rate" in rec.unknowns
            and not marks_only_scene(case) and not sliding_at_start(case))


def marks_only_scene(case: Case) -> bool:
    """Whether the case is a scene of tire marks without timed positions (no track, no survey points
    in time): nothing times the motion, and the start is a simulated hypothesis of it."""
    from .evidence import TireMark

    ev = case.evidence
    return any(isinstance(t, TireMark) for t in ev.terms) and not ev.has_timed_positions


def twin_structure(case: Case) -> ModelStructure:
    """The smooth twin's structure that the case's NLP shoots with."""
    pr = case.problem
    return ModelStructure.fitted(pr.vehicle, pr.surface, smooth=True, load_iterations=case.settings.load_iterations,
                                 corrector_iterations=1)


def interval_layout(case: Case) -> IntervalLayout:
    """The shape of the case's shooting interval (:mod:`.interval`): the smooth twin's structure, the
    sub-steps, the profiles' control map, the unknown parameters and the wheels whose mark flags the
    evidence reads (as resolved on the case)."""
    rec = case.settings
    spans = case.evidence.flag_spans(rec)
    profs = profiles(case)
    marks = tuple(w for w in WHEELS if any(s[0] == w for s in spans))
    return IntervalLayout(twin_structure(case), rec.substeps, len(profs), tuple(map(tuple, control_map(profs))),
                          rec.controls == "linear", theta_fields(case), marks)


def layout_key(case: Case) -> str:
    """Everything about a reconstruction case that fixes its NLP's shape (not its data values)."""
    ev, rec, pr = case.evidence, case.settings, case.problem
    parts = [repr(rec), twin_structure(case).key, repr(pr.driver.modes("brake")), repr(pr.driver.modes("throttle")),
             str(len(pr.vehicle.rolloff.slip)), repr(pr.surface.sloped), repr(pr.vehicle.max_steer_rad),
             repr(pr.vehicle.mass_kg), ev.layout(), repr(steady_start_applies(case))]
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]

"""Uncertainty of a reconstruction: the covariance of the constrained least-squares estimate.

At the solution the residuals ``r = (r_ev, r_prior)`` (evidence in sigma units, so unit variance, and
the input-rate prior) have Jacobian ``J`` and the equality constraints (shooting gaps, initial
conditions) Jacobian ``G``. The estimate's response to the evidence noise is ``dw = -B J_ev^T e`` with
``B`` the upper-left block of ``[[J^T J, G^T], [G, 0]]^-1``, so its covariance is the sandwich
``B J_ev^T J_ev B``: the scatter of the estimate over repeated noise, the prior held as part of the
estimator (a posterior ``B`` alone would also count the prior's own spread, and over-cover).
Decision variables held at a bound (a wheel locked at 100 %) and active inequality constraints are
treated as fixed (:func:`held`). 95 % intervals are +-1.96 sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

Z95 = 1.959963984540054


@dataclass
class CovarianceInfo:
    """Standard deviations (unscaled, SI) of selected quantities."""

    initial_speed_sd_mps: float
    control_sd: np.ndarray  # profiles x nodes
    theta_sd: np.ndarray
    decision_sd: np.ndarray
    initial_state_sd: np.ndarray  # NX, at t = 0
    initial_sideslip_sd_rad: float = float("nan")
    heading_sd: np.ndarray | None = None  # rad, at every node
    control_cov: np.ndarray | None = None  # nodes x profiles x profiles, SI
    derived_sd: np.ndarray | None = None  # the terms' derived quantities (transcription.derived order), SI


@dataclass
class KKT:
    """The linearised estimator at a solution: ``K = [[H, G^T], [G, 0]]`` (``H = J^T J`` unless an
    exact Hessian is given) over the equality
    constraints, the active inequalities and the decision variables held at a bound (``rows`` of the
    constraint vector, ``active`` decision indices), with a solver for it."""

    J: ca.DM
    K: ca.DM
    rows: list[int]
    active: np.ndarray
    n: int
    n_eq: int
    lin: ca.Linsol

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return np.asarray(self.lin.solve(self.K, ca.DM(rhs)))


def held(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, lam: np.ndarray | None = None) -> np.ndarray:
    """Which of the values ``v`` are held at a bound ``lo`` or ``hi`` (infinite: none).

    At an interior-point solution a bound that binds has its value a small distance ``d`` from it
    and its multiplier ``lam`` large, ``d lam`` about the final barrier; a bound that does not bind has
    ``lam`` small. A value is held where ``|lam| > d`` (``lam`` given: IPOPT's multipliers, of the
    same scaling as ``v``), or where it lies on the bound to ``1e-6`` relative (a bound that binds
    with a zero multiplier, or no multipliers)."""
    v = np.asarray(v, dtype=float)
    mult = np.zeros_like(v) if lam is None else np.abs(np.asarray(lam, dtype=float).ravel())
    out = np.zeros(v.shape, dtype=bool)
    for b in (np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)):
        fin = np.isfinite(b)
        d = np.abs(v - np.where(fin, b, 0.0))
        out |= fin & ((d <= 1e-6 * (1 + np.abs(np.where(fin, b, 0.0)))) | (mult > d))
    return out


def kkt(tx, ws: np.ndarray, params: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, hessian: ca.DM | None = None,
        lam_x: np.ndarray | None = None) -> KKT:
    """:class:`KKT` at the scaled solution ``ws`` (scaled bounds ``lbw``, ``ubw``), on ``J^T J`` or on
    ``hessian`` when given; the active bounds by :func:`held` with IPOPT's bound multipliers ``lam_x``
    where given, the active inequalities by their distance alone (by their multipliers, a wheel's
    load held at 0 over consecutive sub-steps gave dependent rows and a singular matrix); raises
    RuntimeError when the KKT matrix is singular."""
    J, G, g = tx.f_jac(ws, params)
    J, G, g = ca.DM(J), ca.DM(G), np.asarray(g).ravel()
    n_eq = tx.n_eq

    # equalities, plus the inequality constraints and variable bounds that are active: held fixed
    lbg, ubg = tx.constraint_bounds()
    rows = list(range(n_eq)) + [n_eq + i for i in np.flatnonzero(held(g[n_eq:], lbg[n_eq:], ubg[n_eq:]))]
    G = G[rows, :]
    n_eq = len(rows)
    active = np.flatnonzero(held(ws, lbw, ubw, lam_x))
    if len(active):
        G = ca.vertcat(G, ca.DM.eye(len(ws))[active.tolist(), :])
        n_eq += len(active)
    H = ca.mtimes(J.T, J) if hessian is None else ca.DM(hessian)
    K = ca.blockcat([[H, G.T], [G, ca.DM(n_eq, n_eq)]])
    lin = ca.Linsol("kkt", "qr", K.sparsity())  # the KKT matrix is indefinite: no LDL without pivoting
    return KKT(J, K, rows, active, len(ws), n_eq, lin)


def initial_speed_gradient(w: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The gradient of the initial speed ``sqrt(u0^2 + v0^2)`` with respect to the scaled decision
    vector (``w`` unscaled, ``scale`` its scales): nonzero at node 0's ``u`` and ``v`` only."""
    from .transcription import IX

    iu, iv = IX["u_mps"], IX["v_mps"]
    spd = max(float(np.hypot(w[iu], w[iv])), 1e-9)
    g = np.zeros(len(w))
    g[iu], g[iv] = w[iu] / spd * scale[iu], w[iv] / spd * scale[iv]
    return g


RIDGE = 1e-8
"""The regularisation of a singular KKT matrix, relative to the largest entry of ``H``'s diagonal
(:func:`ridge_solve`)."""


def ridge_solve(system: KKT, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve a singular KKT system column by column: ``H + d I`` and ``-d I`` on the constraints' block
    at ``d`` = :data:`RIDGE` and at ``d / 100`` (IPOPT's own regularisation, made explicit), and, for
    the columns that grew between the two, at ``d / 10^4``.

    A KKT matrix is singular where the evidence and the priors leave a direction of the decisions
    free (with only a point of impact and EDR speeds, a steady steer traded against the initial pose,
    or an initial yaw rate the tires damp out before anything sees it). A quantity the evidence pins
    (one orthogonal to those directions) has a solution that changes by ``O(d)`` between the ridges;
    one it does not grows as ``1 / d``, a hundredfold at each step. One that the evidence pins only
    weakly (along a direction whose curvature lies between ``d / 100`` and ``d``) may grow tenfold at
    the first step and then settle: it is not pinned only where it grows more than tenfold at both
    (impact twin seed 21's initial speed, which its EDR speeds observe: 12.4 then 1.4). Returns the
    solution at ``d / 100`` (at ``d / 10^4`` for such a weakly pinned column) and, per column, whether
    it is not pinned (its variance infinite)."""
    n, m = system.n, system.n_eq
    d = RIDGE * max(float(np.max(np.abs(np.asarray(ca.diag(system.K[:n, :n]))))), 1e-300)

    def solve(ridge: float, columns: np.ndarray) -> np.ndarray:
        K = system.K + ca.diagcat(ridge * ca.DM.eye(n), -ridge * ca.DM.eye(m))
        return np.asarray(ca.Linsol("kkt_ridge", "qr", K.sparsity()).solve(K, ca.DM(columns)))

    def growth(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        g = np.linalg.norm(b[:n], axis=0) / np.maximum(np.linalg.norm(a[:n], axis=0), 1e-300)
        return ~np.isfinite(g) | (g > 10.0)

    a, b = solve(d, rhs), solve(d / 100, rhs)
    free = growth(a, b)
    if free.any():
        idx = np.flatnonzero(free)
        c = solve(d / 1e4, rhs[:, idx])
        still = growth(b[:, idx], c)
        b[:, idx[~still]] = c[:, ~still]  # weakly pinned: the solution nearer no ridge
        free[idx] = still
    return b, free


def solve_kkt(system: KKT, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``system``'s solution for the columns of ``rhs``, and per column whether it is not pinned: by the
    factorisation where the KKT matrix is regular (every column pinned), else :func:`ridge_solve`."""
    try:
        sol = system.solve(rhs)
        if np.all(np.isfinite(sol)):
            return sol, np.zeros(rhs.shape[1], dtype=bool)
    except RuntimeError:
        pass
    return ridge_solve(system, rhs)


def covariance(tx, ws: np.ndarray, params: np.ndarray, scale: np.ndarray, w: np.ndarray, lbw: np.ndarray,
               ubw: np.ndarray, lam_x: np.ndarray | None = None) -> CovarianceInfo | None:
    """The covariance summary at the scaled solution ``ws`` (scaled bounds ``lbw``, ``ubw``; IPOPT's
    bound multipliers ``lam_x`` decide which bounds bind, see :func:`held`). Where the KKT matrix is
    singular (directions the evidence leaves free), by :func:`ridge_solve`: a quantity along such a
    direction gets an infinite sd, the others their sd. None if the solve fails."""
    try:
        sys_ = kkt(tx, ws, params, lbw, ubw, lam_x=lam_x)
    except RuntimeError:
        return None
    J, n, n_eq = sys_.J, sys_.n, sys_.n_eq
    # selected unit vectors: initial u, v and every control node, theta, tau
    from .transcription import IX, NX

    # the initial state, controls, theta, tau; then the heading at every node
    sel = list(range(NX)) + list(range(tx.n_x, n)) + [k * NX + IX["psi_rad"] for k in range(tx.N + 1)]
    D = np.asarray(tx.f_derived(ws, params)[1]) if tx.derived else np.zeros((0, n))  # d q / d ws
    iu, iv = IX["u_mps"], IX["v_mps"]
    rhs = np.zeros((n + n_eq, len(sel) + len(D) + 1))
    rhs[sel, np.arange(len(sel))] = 1.0
    rhs[:n, len(sel):-1] = D.T
    rhs[:n, -1] = initial_speed_gradient(w, scale)
    sol, free = solve_kkt(sys_, rhs)
    # sandwich: B[:, sel] is sol[:n]; the evidence rows of J map it to the residuals
    n_ev = tx.n_evidence
    JQ_all = np.asarray(ca.mtimes(J[:n_ev, :], ca.DM(sol[:n, :])))
    JQ, JD = JQ_all[:, :len(sel)], JQ_all[:, len(sel):-1]
    derived_sd = np.where(free[len(sel):-1], np.inf, np.sqrt(np.sum(JD**2, axis=0)))
    cov_sel = JQ.T @ JQ  # selected x selected, scaled
    cov_scaled = np.zeros((n, len(sel)))
    cov_scaled[sel, :] = cov_sel
    var = np.clip(np.diag(cov_sel), 0.0, np.inf) * scale[sel] ** 2
    sd = np.where(free[:len(sel)], np.inf, np.sqrt(var))
    if not np.all(np.isfinite(sd) | free[:len(sel)]):
        return None
    cuv = cov_scaled[np.ix_([iu, iv], [iu, iv])]  # columns 0..NX-1 are the initial state
    g = initial_speed_gradient(w, scale)[[iu, iv]]
    speed_sd = math.inf if free[-1] else float(np.sqrt(max(g @ cuv @ g, 0.0)))
    u0, v0 = w[iu], w[iv]
    spd2 = max(u0 * u0 + v0 * v0, 1e-18)
    gb = np.array([-v0 / spd2 * scale[iu], u0 / spd2 * scale[iv]])  # d atan2(v, u)
    slip_sd = math.inf if free[iu] or free[iv] else float(np.sqrt(max(gb @ cuv @ gb, 0.0)))
    nw = n - tx.n_x  # controls, theta, tau
    nc = len(tx.profiles)
    ctrl = sd[NX:NX + tx.n_c].reshape(tx.nc_nodes, nc).T if tx.n_c else np.zeros((0, 0))
    rest = sd[NX + tx.n_c:NX + nw]
    # the profiles' covariance node by node (controls are stored node-major: nc per node)
    cc = cov_sel[NX:NX + tx.n_c, NX:NX + tx.n_c] * np.outer(scale[sel][NX:NX + tx.n_c], scale[sel][NX:NX + tx.n_c])
    loose = free[NX:NX + tx.n_c]
    cc[loose, :], cc[:, loose] = np.inf, np.inf
    ccov = np.stack([cc[k * nc:(k + 1) * nc, k * nc:(k + 1) * nc] for k in range(tx.nc_nodes)]) if nc else None
    return CovarianceInfo(speed_sd, ctrl, rest[:len(tx.theta)], rest[len(tx.theta):], sd[:NX], slip_sd,
                          heading_sd=sd[NX + nw:], control_cov=ccov, derived_sd=derived_sd)

"""The exact Hessian of a shooting interval's Lagrangian terms, by the second-order adjoint chain.

Gauss-Newton (``J^T J`` of the evidence alone) leaves out the curvature that the multipliers of
the shooting gaps carry, ``sum lambda_k^T d^2 Phi_k / dd^2``. On problems whose evidence pins some
direction only weakly (an initial yaw-rate transient seen through a position track, a brake level
near a kink of the rolloff table) that curvature dominates, and Gauss-Newton iterates cycle with full
steps. Here it is computed exactly, interval by interval, without differentiating the compiled chain:

for the interval ``x_{j+1} = f_j(x_j, q)``, ``j = 0..M-1`` (``q = (c0, c1, theta)``) with multipliers
``lam`` on ``x_M`` and ``mu_j`` on the path outputs ``z_j(x_j, q)``, the Lagrangian term
``lam^T x_M + sum_j mu_j^T z_j`` has the Hessian with respect to ``d = (x_0, q)``::

    H = sum_j A_j^T  d^2/dv^2 [ lbar_{j+1}^T f_j + mu_j^T z_j ]  A_j,      v = (x_j, q),
    lbar_M = lam,   lbar_j = (d f_j / d x)^T lbar_{j+1} + (d z_j / d x)^T mu_j,

with ``A_j = [S_j; 0 I]`` and ``S_j = dx_j/dd`` the forward sensitivities. The one sub-step Function
``sub_hess`` gives both the adjoint ``lbar_j`` and the sub-step Hessian; ``hess_phi`` chains ``M`` of
them (``hess_core``) after a forward pass of ``sub_sens``, the interval Jacobian's own compiled sub-step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..layout import INPUTS
from .interval import NX, IntervalLayout, substep_functions


SPLIT_DECISIONS = 12
"""An interval with this many decisions or more (brakes per axle unknown: 13) has its Hessian's
columns generated in two libraries, compiled side by side with the interval's. Measured on the
braking case with EDR: the interval's libraries build in 15.9 s in two halves against 20.8 s with
its columns in one, and the interval Hessian runs in 0.83 against 1.74 ms a call in one part
(``ca.hessian``; gcc allocates the registers of the smaller functions better). The
lane change's (9 decisions) runs faster split too, 0.45 against 0.77 ms, but builds in 22 against
14-16 s: a first run that the split would make longer than its solves save there. One part is
CasADi's symmetric ``ca.hessian``: forward over reverse in all columns runs as fast on the lane
change (0.77 ms) but rounds differently, and the ``yaw_to_rest`` twin, a loss-of-control case whose
convergence flips with rounding, then stopped at the iteration limit."""


def hessian_parts(lay: IntervalLayout) -> int:
    """In how many libraries the Hessian's columns are generated (:data:`SPLIT_DECISIONS`)."""
    return 2 if lay.n_decision >= SPLIT_DECISIONS else 1


def hessian_columns(lay: IntervalLayout, part: int, parts: int) -> tuple[int, ...]:
    """The columns of ``v = (x, c0, c1, theta)`` that part ``part`` of ``parts`` computes (contiguous,
    as equal as they split)."""
    n = lay.n_decision
    return tuple(range(part * n // parts, (part + 1) * n // parts))


def substep_hessian(lay: IntervalLayout, cols: tuple[int, ...] | None = None) -> ca.Function:
    """``sub_hess(x, c0, c1, theta, uf0, uf1, pfix, dt, s0, s1, lam, mu) -> (lam_x, H)``: the adjoint
    ``d(lam^T x_next + mu^T z)/dx`` and the Hessian of that scalar in ``v = (x, c0, c1, theta)``, or
    its columns ``cols`` (forward over reverse in those directions)."""
    sub, _ = substep_functions(lay)
    nc, nth = lay.n_controls, len(lay.theta)
    x = ca.SX.sym("x", NX)
    c0, c1, theta = ca.SX.sym("c0", nc), ca.SX.sym("c1", nc), ca.SX.sym("theta", nth)
    uf0, uf1 = ca.SX.sym("uf0", len(INPUTS)), ca.SX.sym("uf1", len(INPUTS))
    pfix, dt, s0, s1 = ca.SX.sym("pfix", sub.numel_in(6)), ca.SX.sym("dt"), ca.SX.sym("s0"), ca.SX.sym("s1")
    lam, mu = ca.SX.sym("lam", NX), ca.SX.sym("mu", len(lay.outputs))
    xn, z = sub(x, c0, c1, theta, uf0, uf1, pfix, dt, s0, s1)
    L = ca.dot(lam, xn) + ca.dot(mu, z)
    v = ca.vertcat(x, c0, c1, theta)
    if cols is None:
        H, grad = ca.hessian(L, v)
    else:  # forward over reverse in the columns' directions
        grad = ca.gradient(L, v)
        H = ca.jacobian(grad, v[list(cols)])
    return ca.Function("sub_hess", [x, c0, c1, theta, uf0, uf1, pfix, dt, s0, s1, lam, mu],
                       ca.cse([grad[:NX], H]),
                       ["x", "c0", "c1", "theta", "uf0", "uf1", "pfix", "dt", "s0", "s1", "lam", "mu"],
                       ["lam_x", "H"])


def _data_symbols(lay: IntervalLayout, n_pfix: int) -> tuple[ca.MX, ...]:
    """The interval's inputs after its state, and the multipliers: ``c0, c1, theta, ufix, pfix, h, lam, mu``."""
    nc, M = lay.n_controls, lay.substeps
    return (ca.MX.sym("c0", nc), ca.MX.sym("c1", nc), ca.MX.sym("theta", len(lay.theta)),
            ca.MX.sym("ufix", len(INPUTS), M + 1), ca.MX.sym("pfix", n_pfix), ca.MX.sym("h"),
            ca.MX.sym("lam", NX), ca.MX.sym("mu", len(lay.outputs), M))


def hessian_core(lay: IntervalLayout, part: int = 0, parts: int = 1) -> ca.Function:
    """``hess_core(X_sub, S_sub, c0, c1, theta, ufix, pfix, h, lam, mu) -> H``: the backward pass of
    :func:`hessian_function`, given the forward pass (the states ``X_sub`` at the sub-step starts,
    ``NX x M``, and their sensitivities ``S_sub = dx_j/dd`` stacked, ``NX M x n_decision``); part
    ``part`` of ``parts`` gives ``sum_j A_j^T Hj[:, c] A_j[c, :]`` for its columns ``c``
    (:func:`hessian_columns`), and the parts sum to ``H``.

    The forward pass is the interval Jacobian's own sub-step Function, compiled once with it; these
    libraries hold the backward pass alone."""
    M, nd = lay.substeps, lay.n_decision
    nq = nd - NX
    sub, _ = substep_functions(lay)
    cols = hessian_columns(lay, part, parts)
    sub_hess = substep_hessian(lay, cols if parts > 1 else None)
    X_sub, S_sub = ca.MX.sym("X_sub", NX, M), ca.MX.sym("S_sub", NX * M, nd)
    c0, c1, theta, ufix, pfix, h, lam, mu = _data_symbols(lay, sub.numel_in(6))
    s, dt = lay.fractions(), h / M
    E = ca.MX(ca.horzcat(ca.DM(nq, NX), ca.DM.eye(nq)))
    lbar, H = lam, ca.MX(nd, nd)
    for j in reversed(range(M)):
        lbar_j, Hj = sub_hess(X_sub[:, j], c0, c1, theta, ufix[:, j], ufix[:, j + 1], pfix, dt, s[j], s[j + 1], lbar,
                              mu[:, j])
        A = ca.vertcat(S_sub[j * NX:(j + 1) * NX, :], E)
        H = H + ca.mtimes([A.T, Hj, A[list(cols), :]])
        lbar = lbar_j
    return ca.Function("hess_core", [X_sub, S_sub, c0, c1, theta, ufix, pfix, h, lam, mu], [H],
                       ["X_sub", "S_sub", "c0", "c1", "theta", "ufix", "pfix", "h", "lam", "mu"], ["H"])


def hessian_function(lay: IntervalLayout, sub_sens: ca.Function | None = None,
                     cores: tuple[ca.Function, ...] | None = None) -> ca.Function:
    """``hess_phi(x, c0, c1, theta, ufix, pfix, h, lam, mu) -> H``: the Hessian (``n_decision`` square)
    of ``lam^T x_end + sum_j mu[:, j]^T Z_sub[:, j]`` with respect to ``d = (x, c0, c1, theta)``.

    ``sub_sens`` and ``cores`` are the forward sub-step Function and the parts of :func:`hessian_core`,
    compiled where they were (by default the symbolic ones, in one part)."""
    M, nd = lay.substeps, lay.n_decision
    nq = nd - NX
    sub_sens = substep_functions(lay)[1] if sub_sens is None else sub_sens  # given: nothing symbolic is built
    cores = (hessian_core(lay),) if cores is None else cores
    x = ca.MX.sym("x", NX)
    c0, c1, theta, ufix, pfix, h, lam, mu = _data_symbols(lay, sub_sens.numel_in(sub_sens.index_in("pfix")))
    s, dt = lay.fractions(), h / M
    # forward: the states and their sensitivities at every sub-step start
    Sk = ca.MX(ca.horzcat(ca.DM.eye(NX), ca.DM(NX, nq)))
    xk, xs, Ss = x, [], []
    for j in range(M):
        xs.append(xk)
        Ss.append(Sk)
        xk, Sk, _, _ = sub_sens(xk, Sk, c0, c1, theta, ufix[:, j], ufix[:, j + 1], pfix, dt, s[j], s[j + 1])
    X_sub, S_sub = ca.horzcat(*xs), ca.vertcat(*Ss)
    H = sum(core(X_sub, S_sub, c0, c1, theta, ufix, pfix, h, lam, mu) for core in cores)
    return ca.Function("hess_phi", [x, c0, c1, theta, ufix, pfix, h, lam, mu], [H],
                       ["x", "c0", "c1", "theta", "ufix", "pfix", "h", "lam", "mu"], ["H"])


class ProjectedHessian(ca.Callback):
    """IPOPT's ``hess_lag`` with every shooting interval's block projected onto the PSD cone.

    The Hessian of the Lagrangian is ``H_rest + D P^T diag(B_k) P D`` (:class:`~.transcription.Transcription`):
    the objective's and small constraints' part, and the interval blocks ``B_k`` (:func:`hessian_function`,
    unscaled) gathered by ``P`` and scaled by ``D``. Each block is scaled, ``B = D_k B_k D_k``, symmetrised
    and replaced by ``V max(Lambda, 0) V^T`` of its eigendecomposition (acados' ``PROJECT``
    regularisation), then unscaled: the block-diagonal part is then positive semidefinite, and IPOPT
    needs no inertia correction for it. The first-order conditions IPOPT stops on are not changed.

    Parameters
    ----------
    blocks : casadi.Function
        ``(x, p, lam_f, lam_g) -> B``: the blocks side by side, ``nd x N nd``.
    assemble : casadi.Function
        ``(x, p, lam_f, lam_g, B) -> triu(H)`` for given blocks.
    index : ndarray of int, shape (N, nd)
        The decision-vector index of each block's rows (the scales are ``p[:n_w][index]``).
    """

    def __init__(self, blocks: ca.Function, assemble: ca.Function, index: np.ndarray) -> None:
        ca.Callback.__init__(self)
        self.blocks, self.assemble, self.index = blocks, assemble, np.asarray(index)
        self.construct("nlp_hess_l", {})

    def get_n_in(self) -> int:
        return 4

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ("x", "p", "lam_f", "lam_g")[i]

    def get_name_out(self, i: int) -> str:
        return "hess"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self.blocks.sparsity_in(i)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self.assemble.sparsity_out(0)

    def eval(self, arg: list) -> list:
        N, nd = self.index.shape
        B = np.asarray(self.blocks(*arg)).reshape(nd, N, nd).transpose(1, 0, 2)
        sc = np.asarray(arg[1]).ravel()[self.index]  # the decisions' scales, block by block
        return [self.assemble(*arg, ca.DM(project_psd(B, sc).transpose(1, 0, 2).reshape(nd, N * nd)))]


def project_psd(B: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The blocks ``B`` (``K x n x n``) with ``diag(scale_k) B_k diag(scale_k)`` projected onto the PSD
    cone (negative eigenvalues set to 0), in ``B``'s own units."""
    S = scale[:, :, None] * scale[:, None, :]
    Bs = S * 0.5 * (B + B.transpose(0, 2, 1))
    lam, V = np.linalg.eigh(Bs)
    return np.einsum("kij,kj,klj->kil", V, np.maximum(lam, 0.0), V) / S

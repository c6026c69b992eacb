"""The shooting interval: the integrator step applied ``M`` times under one control interval.

``Phi(x, c0, c1, theta, ufix, pfix, h) -> (x_end, X_sub, Z_sub)`` runs the *same* step Function
``F(x, u0, u1, p, dt)`` that :func:`edsvs_opt.simulate` runs, ``M`` times with ``dt = h / M``, the inputs
``u = A c(s) + ufix`` at the interval fraction ``s`` (linear: ``c0 + (c1 - c0) s``; held: ``c0``, ramping
to the next node's value over the last sub-step, so a time table replays exactly). ``X_sub`` are the
states at the sub-step starts, ``Z_sub`` the wheel loads and roll/pitch there (path constraints), and the mark flags of the wheels
whose marks are evidence (:attr:`IntervalLayout.outputs`).

Two small Functions do the work of one sub-step: ``sub`` (the step with the inputs formed from the
controls) and ``sub_sens`` (the step and its forward sensitivities: given ``S = dx/dd`` for the
interval's decision inputs ``d = (x0, c0, c1, theta)`` it returns ``dx_next/dd`` and ``dz/dd``).
``Phi`` and its Jacobian ``jac_phi`` chain ``M`` calls of them. Compiled, the chain is C code calling
the two sub-step functions, which are small enough for gcc's optimiser; CasADi takes ``jac_phi`` from
the library as ``Phi``'s Jacobian, so the multiple-shooting NLP never differentiates the constant data
(``ufix``, ``pfix``, ``h``) nor the interval's insides symbolically.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..build import GCC_PASSES_OFF, built_once, compiled_many
from ..integrator import step_function
from ..layout import INPUTS, STATES, STEP_OUTPUTS, WHEELS
from ..model import ModelStructure

PATH_OUTPUTS = tuple(f"fz_{w}_N" for w in WHEELS) + ("roll_rad", "pitch_rad")
NX = len(STATES)


@dataclass(frozen=True)
class IntervalLayout:
    """What fixes the interval Function's shape."""

    structure: ModelStructure
    substeps: int
    n_controls: int
    control_map: tuple[tuple[float, ...], ...]  # INPUTS x controls matrix A, row-major
    linear: bool
    theta: tuple[str, ...]  # parameter-vector fields that are unknowns (e.g. 'friction_factor')
    marks: tuple[str, ...] = ()  # wheels whose mark flag the evidence reads (outputs after PATH_OUTPUTS)

    @property
    def key(self) -> str:
        a = hash(self.control_map) & 0xFFFFFFFF
        marks = f"_k{''.join(self.marks)}" if self.marks else ""
        return (f"{self.structure.key}_m{self.substeps}_c{self.n_controls}_{'lin' if self.linear else 'const'}_"
                f"a{a:08x}_t{'_'.join(self.theta) or 'none'}{marks}").replace("-", "_")

    @property
    def outputs(self) -> tuple[str, ...]:
        """The rows of ``Z_sub``: the path outputs, then the mark flags of :attr:`marks` (smooth, 0..1)."""
        return PATH_OUTPUTS + tuple(f"mark_{w}" for w in self.marks)

    @property
    def n_decision(self) -> int:
        """Entries of ``d = (x0, c0, c1, theta)``."""
        return NX + 2 * self.n_controls + len(self.theta)

    def fractions(self) -> list[float]:
        """Where in the interval the controls are read at each sub-step boundary ``j = 0..M``."""
        M = self.substeps
        return [j / M if self.linear else float(j == M) for j in range(M + 1)]


@lru_cache(maxsize=None)
def substep_functions(lay: IntervalLayout) -> tuple[ca.Function, ca.Function]:
    """``sub(x, c0, c1, theta, uf0, uf1, pfix, dt, s0, s1) -> (x_next, z)`` and
    ``sub_sens(x, S, c0, c1, theta, uf0, uf1, pfix, dt, s0, s1) -> (x_next, S_next, z, S_z)``."""
    nc, nth = lay.n_controls, len(lay.theta)
    step = step_function(lay.structure)
    params = lay.structure.params()
    x = ca.SX.sym("x", NX)
    c0, c1, theta = ca.SX.sym("c0", nc), ca.SX.sym("c1", nc), ca.SX.sym("theta", nth)
    uf0, uf1 = ca.SX.sym("uf0", len(INPUTS)), ca.SX.sym("uf1", len(INPUTS))
    pfix, dt, s0, s1 = ca.SX.sym("pfix", len(params)), ca.SX.sym("dt"), ca.SX.sym("s0"), ca.SX.sym("s1")
    p = ca.vertcat(*[theta[lay.theta.index(f)] if f in lay.theta else pfix[i] for i, f in enumerate(params.fields)])
    A = ca.DM(np.array(lay.control_map).reshape(len(INPUTS), nc)) if nc else None

    def u_at(s: ca.SX, uf: ca.SX) -> ca.SX:
        return ca.mtimes(A, c0 + (c1 - c0) * s) + uf if nc else uf

    xn, y = step(x, u_at(s0, uf0), u_at(s1, uf1), p, dt)
    z = y[[STEP_OUTPUTS.index(n) for n in lay.outputs]]
    data = [uf0, uf1, pfix, dt, s0, s1]
    names = ["uf0", "uf1", "pfix", "dt", "s0", "s1"]
    sub = ca.Function("sub", [x, c0, c1, theta, *data], ca.cse([xn, z]),
                      ["x", "c0", "c1", "theta", *names], ["x_next", "z"])
    S = ca.SX.sym("S", NX, lay.n_decision)
    q = ca.vertcat(c0, c1, theta)
    out = ca.vertcat(xn, z)
    # total derivative: through x (carried in S) plus the direct dependence on (c0, c1, theta)
    dout = ca.mtimes(ca.jacobian(out, x), S) + ca.horzcat(ca.SX(out.numel(), NX), ca.jacobian(out, q))
    sens = ca.cse([xn, dout[:NX, :], z, dout[NX:, :]])
    sub_sens = ca.Function("sub_sens", [x, S, c0, c1, theta, *data], sens,
                           ["x", "S", "c0", "c1", "theta", *names], ["x_next", "S_next", "z", "S_z"])
    return sub, sub_sens


def interval_functions(lay: IntervalLayout) -> tuple[ca.Function, ca.Function]:
    """``phi`` and its Jacobian ``jac_phi`` (CasADi's Jacobian signature: every output against every
    input, zero blocks for the constant data), as MX chains of the sub-step Functions."""
    M, nc, nth, nd = lay.substeps, lay.n_controls, len(lay.theta), lay.n_decision
    sub, sub_sens = substep_functions(lay)
    x = ca.MX.sym("x", NX)
    c0, c1, theta = ca.MX.sym("c0", nc), ca.MX.sym("c1", nc), ca.MX.sym("theta", nth)
    ufix = ca.MX.sym("ufix", len(INPUTS), M + 1)
    pfix, h = ca.MX.sym("pfix", sub.numel_in(6)), ca.MX.sym("h")
    ins = [x, c0, c1, theta, ufix, pfix, h]
    in_names = ["x", "c0", "c1", "theta", "ufix", "pfix", "h"]
    out_names = ["x_end", "X_sub", "Z_sub"]
    s, dt = lay.fractions(), h / M

    xs, zs, xk = [], [], x
    for j in range(M):
        xs.append(xk)
        xk, z = sub(xk, c0, c1, theta, ufix[:, j], ufix[:, j + 1], pfix, dt, s[j], s[j + 1])
        zs.append(z)
    phi = ca.Function("phi", ins, [xk, ca.horzcat(*xs), ca.horzcat(*zs)], in_names, out_names)

    Sk = ca.MX(ca.horzcat(ca.DM.eye(NX), ca.DM(NX, nd - NX)))
    xk, S_sub, Z_sens = x, [], []
    for j in range(M):
        S_sub.append(Sk)
        xk, Sk, _, Sz = sub_sens(xk, Sk, c0, c1, theta, ufix[:, j], ufix[:, j + 1], pfix, dt, s[j], s[j + 1])
        Z_sens.append(Sz)
    # columns of d = (x0, c0, c1, theta) per decision input; the constant data get zero blocks
    cols = {"x": (0, NX), "c0": (NX, NX + nc), "c1": (NX + nc, NX + 2 * nc), "theta": (NX + 2 * nc, nd)}
    blocks = []
    for sens in (Sk, ca.vertcat(*S_sub), ca.vertcat(*Z_sens)):  # d vec(out) / d d, per output
        for name, arg in zip(in_names, ins):
            if name in cols:
                blocks.append(sens[:, cols[name][0]:cols[name][1]])
            else:
                blocks.append(ca.MX(sens.size1(), arg.numel()))
    # CasADi's Jacobian signature: the inputs, then the nominal outputs; a block per output and input
    nominal = [ca.MX.sym(f"out_{o}", phi.sparsity_out(k)) for k, o in enumerate(out_names)]
    jac = ca.Function("jac_phi", ins + nominal, blocks, in_names + [f"out_{o}" for o in out_names],
                      [f"jac_{o}_{i}" for o in out_names for i in in_names])
    return phi, jac


INTERVAL_CFLAGS = ("-O1", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY",
                   "--param=ira-max-conflict-table-size=0", *GCC_PASSES_OFF)
"""The interval's sensitivity and Hessian code is one straight-line function per sub-step, tens of
thousands of lines long, where gcc's -O2 passes add little: measured on the braking-in-a-turn case
with EDR (brakes per axle unknown), the interval Jacobian compiles in 3.9 s at -O1 against 35 s at -O2
and runs as fast (0.124 against 0.126 ms a call). Register allocation is most of what is left, and
on some of these functions gcc's conflict table makes it slow: without the table one half of the
lane change's Hessian compiles in 17.6 against 34 s, and runs as fast (0.080 against 0.084 ms). Of
-O1's passes, those of :data:`~edsvs_opt.build.GCC_PASSES_OFF` are left out. The ``--param`` and
those flags are given to gcc only (:func:`~edsvs_opt.build.target_flags` answered)."""


@built_once
def compiled_interval(lay: IntervalLayout, compile: bool = True) -> tuple[ca.Function, ca.Function, bool]:
    """The interval Function with its decision Jacobian, and the Hessian of its Lagrangian terms
    (:mod:`.hessian`), compiled and cached on disk when possible (a cache hit builds nothing
    symbolic). Uncompiled, CasADi differentiates the MX chain itself."""
    from .hessian import hessian_core, hessian_function, hessian_parts

    if not compile:
        return interval_functions(lay)[0], hessian_function(lay), False
    # the forward sub-step is exported from the interval library and serves the Hessian's forward pass;
    # the Hessian's backward pass, a large one split by columns, in libraries compiled side by side
    parts = hessian_parts(lay)
    built = compiled_many([
        (f"phi_{lay.key}", ["phi", "jac_phi", "sub_sens"],
         lambda: [*interval_functions(lay), substep_functions(lay)[1]], INTERVAL_CFLAGS),
        *[(f"hess{k}of{parts}_{lay.key}", ["hess_core"], (lambda k=k: [hessian_core(lay, k, parts)]),
           INTERVAL_CFLAGS) for k in range(parts)]])
    (funcs, lib), cores = built[0], built[1:]
    hess = hessian_function(lay, sub_sens=funcs[2], cores=tuple(fs[0] for fs, _ in cores))
    return funcs[0], hess, lib is not None and all(clib is not None for _, clib in cores)

"""Intervals that include what is not known: the reconstructed speed's response to fixed parameters.

A reconstruction holds the friction factor, the mass, the CG height... at one value; the 95 % interval
of :mod:`.uncertainty` covers the measurement noise only. Here each such parameter ``p`` gets a prior
(a :class:`~edsvs_opt.distributions.Distribution`), and the estimate's response ``dw/dp`` follows from
the implicit-function theorem on the same linearised estimator, with no re-solve::

    [[H_L, G^T], [G, 0]] [dw; dlam] = -[d(J^T r + G^T lam)/dp; dg/dp]

(``H_L`` the exact Hessian of the Lagrangian at IPOPT's multipliers ``lam``, ``r`` the residuals,
``g`` the shooting gaps, initial conditions and active bounds, at the solution; the ``p``
derivatives by central differences of the NLP's own functions with the parameter moved in the
problem). The initial speed's variance is then the measurement variance plus
``sum (d v0 / dp)^2 sd(p)^2`` (the parameters independent), each parameter's share reported. The
derivative is taken at the problem's value of the parameter; the spread is the prior's sd.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ..distributions import Distribution, parse_distribution
from ..errors import InputError
from .evidence_priors import POINT_FORWARD, apply_prior, check_applies, point_moved, prior_path, track_headings
from .uncertainty import Z95, initial_speed_gradient, kkt, solve_kkt

RELATIVE_STEP = 1e-4
"""Central-difference step of a parameter, as a share of its value (absolute where the value is 0)."""


@dataclass(frozen=True)
class ParameterEffect:
    """One parameter's effect on the reconstructed initial speed (SI)."""

    path: str
    unit: str
    value: float
    sd: float
    derivative: float  # d v0 / d p, m/s per unit of p
    sd_speed_mps: float  # |derivative| * sd
    share: float  # of the total variance


@dataclass(frozen=True)
class ParameterRanges:
    """The initial speed's interval with the parameters' uncertainty (linearised).

    ``measurement_sd_mps`` is the noise-only sd of :mod:`.uncertainty`; ``total_sd_mps`` adds every
    parameter's ``sd_speed_mps`` in quadrature; ``measurement_share`` is the noise's share of the total
    variance.
    """

    initial_speed_mps: float
    measurement_sd_mps: float
    total_sd_mps: float
    measurement_share: float
    effects: tuple[ParameterEffect, ...]

    @property
    def ci95_mps(self) -> tuple[float, float]:
        return (self.initial_speed_mps - Z95 * self.total_sd_mps, self.initial_speed_mps + Z95 * self.total_sd_mps)

    def rows(self) -> list[dict[str, Any]]:
        """One row per parameter, largest share first, then the measurement noise."""
        out = [{"source": e.path, "unit": e.unit, "value": e.value, "sd": e.sd, "dv0_dp": e.derivative,
                "sd_speed_mps": e.sd_speed_mps, "share": e.share} for e in self.effects]
        out.append({"source": "measurement noise", "unit": "", "value": math.nan, "sd": math.nan,
                    "dv0_dp": math.nan, "sd_speed_mps": self.measurement_sd_mps, "share": self.measurement_share})
        return out

    def summary(self) -> dict[str, Any]:
        """For ``summary.json``."""
        lo, hi = self.ci95_mps
        return {"initial_speed_ci95_mps": [lo, hi], "total_sd_mps": self.total_sd_mps,
                "measurement_sd_mps": self.measurement_sd_mps, "measurement_share": self.measurement_share,
                "parameters": [{k: v for k, v in r.items() if k != "source"} | {"path": r["source"]}
                               for r in self.rows()[:-1]]}


def _sd(dist: Distribution) -> float:
    """The standard deviation of a resolved (SI) distribution."""
    a = [float(x) for x in dist.args]
    if dist.name == "uniform":
        return (a[1] - a[0]) / math.sqrt(12.0)
    if dist.name == "normal":
        return a[1]
    if dist.name == "triangular":
        lo, mode, hi = a
        return math.sqrt((lo * lo + mode * mode + hi * hi - lo * mode - lo * hi - mode * hi) / 18.0)
    mu, sd, lo, hi = a  # truncated normal
    al, be = (lo - mu) / sd, (hi - mu) / sd
    phi = lambda z: math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)  # noqa: E731
    Phi = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))  # noqa: E731
    Z = Phi(be) - Phi(al)
    t1 = (al * phi(al) - be * phi(be)) / Z
    t2 = (phi(al) - phi(be)) / Z
    return sd * math.sqrt(max(1 + t1 - t2 * t2, 0.0))


def _check(rec: Any, priors: Any) -> None:
    if not rec.success or rec.covariance is None or rec.scale is None:
        raise InputError("parameter ranges need a solved reconstruction with its covariance; this one "
                         f"{'did not converge' if not rec.success else 'has no covariance'}", field="priors")
    if not isinstance(priors, Mapping) or not priors:
        raise InputError(f"priors = {priors!r}: expected a mapping of parameter paths to distributions",
                         field="priors")


def _resolved(problem: Any, priors: Mapping[str, Any]) -> list[tuple[Any, Distribution]]:
    """The priors as (ParameterPath, resolved Distribution); a prior on an unknown is refused."""
    unknowns = set(problem.settings.unknowns)
    out = []
    for key, spec in priors.items():
        path = prior_path(key, field="priors")
        check_applies(path, problem, f"priors[{key!r}]")
        if path.path.split(".")[-1] in {"friction_factor"} and "friction_factor" in unknowns or (
                path.path.startswith("initial.") and f"initial_{path.path.split('.')[-1]}" in unknowns):
            raise InputError(f"priors[{key!r}]: {path.path} is an unknown of this reconstruction, estimated "
                             f"from the evidence; a prior applies to a fixed parameter", field="priors")
        out.append((path, parse_distribution(spec, path, f"priors[{key!r}]")))
    return out


def parameter_ranges(rec: Any, priors: Mapping[str, Any]) -> ParameterRanges:
    """The initial speed's 95 % interval with the uncertainty of fixed parameters, linearised.

    Parameters
    ----------
    rec : Reconstruction
        A solved reconstruction (with its covariance).
    priors : mapping
        Parameter path (as for :func:`edsvs_opt.sweep`: ``surface.friction_factor``, ``vehicle.mass``,
        ``vehicle.cg_height``, ``vehicle.tires.front.cornering_stiffness``, ...) to a distribution: a
        :class:`~edsvs_opt.distributions.Distribution` or its text (``"uniform(0.7, 0.9)"``,
        ``"normal(1500 kg, 50 kg)"``).

    Returns
    -------
    ParameterRanges
        The measurement sd, each parameter's ``d v0 / dp`` (m/s per SI unit), its sd in SI and its share
        of the variance, and the combined interval (m/s).
    """
    from .solve import decision_bounds, parameter_vector, transcription

    _check(rec, priors)
    problem, tx = rec.case, rec.transcription
    scale = rec.scale
    ws = rec.w / scale
    eps = problem.settings.smoothing[-1]
    params = parameter_vector(tx, problem, eps, scale)
    lbw, ubw = (b / scale for b in decision_bounds(tx, problem))
    lam = np.asarray(rec.multipliers, dtype=float).ravel()
    # the exact Hessian of the Lagrangian: the parameters move the gaps, whose multipliers carry curvature
    H = ca.DM(tx.opts["hess_lag"](ws, params, 1.0, lam))
    system = kkt(tx, ws, params, lbw, ubw, hessian=H + ca.triu(H, False).T, lam_x=rec.bound_multipliers)
    grad = initial_speed_gradient(rec.w, scale)

    resolved = _resolved(problem, priors)
    headings = track_headings(rec)
    rhs, values = [], []
    for path, _ in resolved:
        value = path.get(problem.problem)
        h = RELATIVE_STEP * (abs(value) if value != 0 else 1.0)
        # d/dp of the Lagrangian's gradient J^T r + G^T lam (scaled w) and of the constraints
        grad_pm, g_pm = [], []
        for sgn in (1.0, -1.0):
            at = tx
            if path.path == POINT_FORWARD:  # the model's point moved: the lever arm's Jacobian moves too
                moved = point_moved(problem, value + sgn * h)
                at = transcription(moved, tx.compile)
            elif path.evidence:
                moved = apply_prior(path, problem, value + sgn * h, headings)
            else:
                moved = replace(problem, problem=path.shift(problem.problem, sgn * h))
            pv = parameter_vector(at, moved, eps, scale)
            J, G, g = at.f_jac(ws, pv)
            r = at.f_res(ws, pv)[2]
            grad_pm.append(np.asarray(ca.mtimes(J.T, r) + ca.mtimes(G.T, ca.DM(lam))).ravel())
            g_pm.append(np.asarray(g).ravel())
        dgrad = (grad_pm[0] - grad_pm[1]) / (2 * h)
        dg = (g_pm[0] - g_pm[1]) / (2 * h)
        rhs.append(np.concatenate([-dgrad, -dg[system.rows], np.zeros(len(system.active))]))
        values.append(value)
    dw = solve_kkt(system, np.column_stack(rhs))[0][:system.n, :]  # one factorisation for every parameter
    effects = [(path, value, _sd(dist), float(grad @ dw[:, k]))
               for k, ((path, dist), value) in enumerate(zip(resolved, values))]
    meas = float(rec.covariance.initial_speed_sd_mps)
    var = meas**2 + sum((d * sd) ** 2 for _, _, sd, d in effects)
    total = math.sqrt(var)
    out = [ParameterEffect(p.path, p.unit, v, sd, d, abs(d) * sd, (d * sd) ** 2 / var if var > 0 else 0.0)
           for p, v, sd, d in effects]
    out.sort(key=lambda e: -e.share)
    return ParameterRanges(float(rec.initial_speed_mps), meas, total, meas**2 / var if var > 0 else 1.0, tuple(out))

"""The shooting interval: the compiled chains of sub-step sensitivities and of the Lagrangian's second-order
adjoint equal CasADi's own AD of the uncompiled chain (and central differences of its Jacobian)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import edsvs_opt
from edsvs_opt.model import pack_params
from edsvs_opt.reconstruction.interval import IntervalLayout, compiled_interval
from edsvs_opt.reconstruction.transcription import Transcription
from edsvs_opt.reconstruction.unknowns import control_map

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "reconstruction" / "lane_change_video.toml"
DECISION = ("x", "c0", "c1", "theta")


def _interval(linear: bool) -> tuple:
    """The video lane change's transcription, its interval layout, the compiled and uncompiled
    interval Functions and a parameter vector of the smooth twin (skips without a C compiler)."""
    pr = edsvs_opt.load_case(PROBLEM)
    tx = Transcription(pr, compile=False)
    lay = IntervalLayout(tx.structure, tx.M, len(tx.profiles), tuple(map(tuple, control_map(tx.profiles))), linear,
                         tx.theta)
    compiled_fs, uncompiled_fs = compiled_interval(lay, True), compiled_interval(lay, False)
    if not compiled_fs[2]:
        pytest.skip("no C compiler")
    p = pack_params(tx.structure, pr.vehicle, pr.surface, smoothing=0.01, rest_blend_mps=0.3)
    return tx, lay, compiled_fs, uncompiled_fs, p


@pytest.mark.parametrize("linear", [True, False])
def test_compiled_interval_jacobian_matches_ad_of_the_chain(linear):
    tx, lay, (phi_c, _, _), (phi_u, _, _), p = _interval(linear)
    x0 = np.array([1.0, -0.5, 0.05, 20.0, 0.3, 0.1, 3.0])  # x, y, psi, u, v, r, s
    c0, c1 = np.full(lay.n_controls, 0.02), np.full(lay.n_controls, -0.01)
    args = [x0, c0, c1, np.zeros(len(tx.theta)), np.zeros((phi_u.size1_in(4), tx.M + 1)), p, 0.05]
    for a, b in zip(phi_c(*args), phi_u(*args)):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)
    jc, ju = phi_c.jacobian(), phi_u.jacobian()
    outs = phi_u(*args)
    got, want = jc(*args, *outs), ju(*args, *outs)
    checked = 0
    for k in range(jc.n_out()):
        name = jc.name_out(k)  # jac_<output>_<input>
        if not name.endswith(tuple(f"_{d}" for d in DECISION)):
            continue  # the constant data (ufix, pfix, h) are never differentiated
        a, b = np.array(ca.densify(got[k])), np.array(ca.densify(want[k]))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(b).max(initial=0)))
        checked += a.size
    assert checked > 0


def test_compiled_lagrangian_hessian_matches_ad_and_differences():
    tx, lay, (_, hess_c, _), (phi_u, _, _), p = _interval(True)
    rng = np.random.default_rng(3)
    M, nc = tx.M, lay.n_controls
    ufix = np.zeros((phi_u.size1_in(4), M + 1))
    lam, mu = rng.normal(size=7), rng.normal(size=(6, M)) * 1e-3
    # the Lagrangian terms of one interval as an MX expression of d = (x, c0, c1), differentiated by CasADi
    d = ca.MX.sym("d", lay.n_decision)
    x_end, _, Z = phi_u(d[:7], d[7:7 + nc], d[7 + nc:], ca.DM(0, 1), ufix, p, 0.05)
    L = ca.dot(ca.DM(lam), x_end) + ca.sum2(ca.sum1(ca.DM(mu) * Z))
    H_ad = ca.Function("h", [d], [ca.hessian(L, d)[0]])
    g_ad = ca.Function("g", [d], [ca.gradient(L, d)])
    d0 = np.concatenate([[1.0, -0.5, 0.05, 20.0, 0.3, 0.1, 3.0], np.full(nc, 0.02), np.full(nc, -0.01)])
    got = np.array(hess_c(d0[:7], d0[7:7 + nc], d0[7 + nc:], np.zeros(0), ufix, p, 0.05, lam, mu))
    want = np.array(H_ad(d0))
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-8 * np.abs(want).max())
    np.testing.assert_allclose(got, got.T, atol=1e-10 * np.abs(want).max())
    # central differences of the AD gradient, column by column
    fd = np.zeros_like(want)
    for k in range(len(d0)):
        e = np.zeros_like(d0)
        e[k] = 1e-5 * max(1.0, abs(d0[k]))
        fd[:, k] = (np.array(g_ad(d0 + e)) - np.array(g_ad(d0 - e))).ravel() / (2 * e[k])
    np.testing.assert_allclose(got, fd, rtol=1e-4, atol=1e-5 * np.abs(want).max())


def test_hessian_in_column_parts_sums_to_the_whole():
    """The Hessian generated in two column parts (as a layout with many decisions is compiled) is
    the one-part Hessian; which layouts are split."""
    from edsvs_opt.reconstruction.hessian import SPLIT_DECISIONS, hessian_core, hessian_function, hessian_parts

    pr = edsvs_opt.load_case(PROBLEM)
    tx = Transcription(pr, compile=False)
    lay = IntervalLayout(tx.structure, tx.M, len(tx.profiles), tuple(map(tuple, control_map(tx.profiles))), True,
                         tx.theta)
    whole = hessian_function(lay)
    split = hessian_function(lay, cores=(hessian_core(lay, 0, 2), hessian_core(lay, 1, 2)))
    p = pack_params(tx.structure, pr.vehicle, pr.surface, smoothing=0.01, rest_blend_mps=0.3)
    rng = np.random.default_rng(5)
    nc, M = lay.n_controls, tx.M
    args = [np.array([1.0, -0.5, 0.05, 20.0, 0.3, 0.1, 3.0]), np.full(nc, 0.02), np.full(nc, -0.01), np.zeros(0),
            np.zeros((len(edsvs_opt.layout.INPUTS), M + 1)), p, 0.05, rng.normal(size=7), rng.normal(size=(6, M)) * 1e-3]
    want, got = np.array(whole(*args)), np.array(split(*args))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    assert lay.n_decision < SPLIT_DECISIONS and hessian_parts(lay) == 1
    assert hessian_parts(dataclasses.replace(lay, n_controls=3, control_map=((0.0,) * 3,) * 9)) == 2

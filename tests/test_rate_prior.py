"""The input-rate prior's shapes: the quadratic prior charges a step by its steepness, the pseudo-Huber
one (``rate_prior = 'huber'``) by its height; closed forms worked by hand from the docstring of
:func:`edsvs_opt.reconstruction.transcription.rate_prior_rows`."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.settings import ReconstructionSettings
from edsvs_opt.reconstruction.transcription import HUBER_RATE_SHARE, PRIOR_TIME_S, rate_prior_rows

H = 0.05  # s, one control interval
SCALE = 10.0  # lock-up per second, the brake's default rate scale


def cost(width_intervals: int, huber: bool, height: float = 1.0) -> float:
    """The prior's sum of squares for a ramp of ``height`` over ``width_intervals`` intervals."""
    dc = np.full(width_intervals, height / width_intervals)
    rows = np.array([float(rate_prior_rows(d, H, SCALE, huber)) for d in dc])
    return float(np.sum(rows**2))


@pytest.mark.parametrize("k", [1, 2, 4, 8])
def test_the_quadratic_prior_charges_a_step_by_its_steepness(k):
    # integral (1 / (k h scale))^2 dt / T0 over k h: 1 / (k h scale^2 T0)
    assert cost(k, False) == pytest.approx(1.0 / (k * H * SCALE**2 * PRIOR_TIME_S), rel=1e-12)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_the_huber_prior_is_the_pseudo_huber_of_the_rate(k):
    q = 1.0 / (k * H * SCALE)
    d = HUBER_RATE_SHARE
    rho = 2 * d * d * (math.sqrt(1 + (q / d) ** 2) - 1)
    assert cost(k, True) == pytest.approx(k * rho * H / PRIOR_TIME_S, rel=1e-12)


def test_the_huber_prior_charges_a_sharp_step_about_its_height():
    linear = 2 * HUBER_RATE_SHARE / (SCALE * PRIOR_TIME_S)  # the limit of a sharp step of height 1
    sharp, slow = cost(1, True), cost(4, True)
    assert sharp == pytest.approx(linear, rel=0.15)
    assert sharp / slow < 1.5  # the quadratic's ratio is 4
    assert cost(1, True, 0.5) == pytest.approx(0.5 * sharp, rel=0.15)  # half the height, about half the cost


def test_the_huber_prior_is_quadratic_for_slow_inputs():
    dc = 1e-4 * H * SCALE * HUBER_RATE_SHARE
    assert float(rate_prior_rows(dc, H, SCALE, True)) == pytest.approx(float(rate_prior_rows(dc, H, SCALE)),
                                                                       rel=1e-8)


def test_an_unknown_rate_prior_names_the_choices():
    with pytest.raises(InputError) as e:
        ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0, rate_prior="l1")
    assert e.value.field == "reconstruction.rate_prior"
    assert "'l1'" in str(e.value) and "'quadratic'" in str(e.value) and "'huber'" in str(e.value)


def test_a_problem_file_sets_the_rate_prior(tmp_path):
    from test_evidence_loader import changed, error, load

    assert load(tmp_path, changed("reconstruction.rate_prior", "huber")).settings.rate_prior == "huber"
    e = error(tmp_path, changed("reconstruction.rate_prior", 2))
    assert e.field == "reconstruction.rate_prior" and "'quadratic'" in str(e)


@pytest.mark.parametrize("shape", ["quadratic", "huber"])
def test_the_transcription_charges_the_brake_by_the_chosen_shape_and_the_steer_quadratically(shape):
    from dataclasses import replace

    from edsvs_opt.reconstruction.transcription import Transcription
    from edsvs_opt.reconstruction.twins import make_case

    case = make_case("braking_turn", 0).case
    case = replace(case, settings=replace(case.settings, intervals=6, horizon_s=0.6, rate_prior=shape,
                                          steady_start_radps2=None))
    tx = Transcription(case, compile=False)
    rng = np.random.default_rng(1)
    ws = rng.uniform(0.0, 1.0, tx.n_w)
    X, C, _, _ = (np.asarray(v) for v in tx.split(ws))
    params = np.ones(tx.f_res.size1_in(1))
    r_reg = np.asarray(tx.f_res(ws, params)[1]).ravel()
    h = case.settings.horizon_s / case.settings.intervals
    expected = [np.asarray(rate_prior_rows(np.diff(C[j]), h, p.rate_scale,
                                           shape == "huber" and p.name != "steer"), dtype=float).ravel()
                for j, p in enumerate(tx.profiles)]
    assert [p.name for p in tx.profiles][0] == "steer" and len(tx.profiles) > 1
    np.testing.assert_allclose(r_reg, np.concatenate(expected), rtol=1e-12)
    if shape == "huber":  # the brakes' rows are not the quadratic's
        quad = np.asarray(rate_prior_rows(np.diff(C[1]), h, tx.profiles[1].rate_scale), dtype=float).ravel()
        assert not np.allclose(expected[1], quad)

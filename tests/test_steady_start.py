"""The steady-start prior (``reconstruction.steady_start``): its row worked by hand, where it applies,
its setting's parsing and errors, and what it does on a lane-change twin whose fit otherwise starts
in a yaw transient."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from edsvs_opt.errors import InputError
from edsvs_opt.reconstruction.context import IX
from edsvs_opt.reconstruction.settings import STEADY_START_RADPS2, ReconstructionSettings
from edsvs_opt.reconstruction.transcription import Transcription, rate_prior_rows
from edsvs_opt.reconstruction.twins import make_case

from test_evidence_loader import base, changed, error, load


def small_transcription(**settings) -> tuple[Transcription, float]:
    case = make_case("braking_turn", 0).case
    case = replace(case, settings=replace(case.settings, intervals=6, horizon_s=0.6, **settings))
    return Transcription(case, compile=False), case.settings.interval_s


def prior_rows(tx: Transcription, ws: np.ndarray) -> np.ndarray:
    return np.asarray(tx.f_res(ws, np.ones(tx.f_res.size1_in(1)))[1]).ravel()


def test_the_prior_is_the_first_interval_s_yaw_acceleration_over_its_sigma():
    tx, h = small_transcription()
    ws = np.random.default_rng(2).uniform(0.0, 1.0, tx.n_w)
    X, C, _, _ = (np.asarray(v) for v in tx.split(ws))
    rows = prior_rows(tx, ws)
    rates = np.concatenate([np.asarray(rate_prior_rows(np.diff(C[j]), h, p.rate_scale), dtype=float).ravel()
                            for j, p in enumerate(tx.profiles)])
    assert len(rows) == len(rates) + 1
    np.testing.assert_allclose(rows[:-1], rates, rtol=1e-12)
    r = X[IX["r_radps"]]
    assert rows[-1] == pytest.approx((r[1] - r[0]) / h / STEADY_START_RADPS2, rel=1e-12)


def test_the_prior_scales_with_its_sigma_and_can_be_dropped():
    tx3, _ = small_transcription()
    tx1, _ = small_transcription(steady_start_radps2=1.0)
    off, _ = small_transcription(steady_start_radps2=None)
    ws = np.random.default_rng(3).uniform(0.0, 1.0, tx3.n_w)
    assert prior_rows(tx1, ws)[-1] == pytest.approx(STEADY_START_RADPS2 * prior_rows(tx3, ws)[-1], rel=1e-12)
    assert len(prior_rows(off, ws)) == len(prior_rows(tx3, ws)) - 1


def test_the_prior_applies_only_where_the_initial_yaw_rate_is_an_unknown():
    free, _ = small_transcription()
    held, _ = small_transcription(unknowns=tuple(u for u in free.case.settings.unknowns if u != "initial_yaw_rate"))
    ws = np.random.default_rng(4).uniform(0.0, 1.0, free.n_w)
    assert len(prior_rows(held, ws)) == len(prior_rows(free, ws)) - 1


def test_the_prior_applies_without_a_track_too_but_not_to_a_car_sliding_from_the_start():
    """A rest position alone: the prior is in (a transient's drag could follow EDR speeds as well as a
    track's noise); the same case with a known brake locking every wheel at t = 0: it is not (the
    sliding car's yaw acceleration jumps with the sign of its yaw rate)."""
    from edsvs_opt.controls import Table
    from edsvs_opt.layout import WHEELS
    from edsvs_opt.reconstruction.evidence import Evidence, RestPosition
    from edsvs_opt.reconstruction.transcription import layout_key, sliding_at_start, steady_start_applies

    tracked, _ = small_transcription()
    rest = Evidence((RestPosition(30.0, 1.0, None, 0.1, 0.05),))  # a position, but no track
    case = replace(tracked.case, evidence=rest)
    assert not rest.has_timed_positions and "initial_yaw_rate" in case.settings.unknowns
    assert steady_start_applies(case) and not sliding_at_start(case)
    on = Transcription(case, compile=False)
    off = Transcription(replace(case, settings=replace(case.settings, steady_start_radps2=None)), compile=False)
    ws = np.random.default_rng(5).uniform(0.0, 1.0, on.n_w)
    assert len(prior_rows(on, ws)) == len(prior_rows(off, ws)) + 1 == len(prior_rows(tracked, ws))

    unknowns = tuple(u for u in case.settings.unknowns if u != "brake")
    locked = replace(case.driver, brake={w: Table.constant(1.0) for w in WHEELS})
    slide = replace(case, problem=replace(case.problem, driver=locked),
                    settings=replace(case.settings, unknowns=unknowns))
    assert sliding_at_start(slide) and not steady_start_applies(slide)
    later = replace(locked, brake={w: Table((0.0, 0.3, 0.35), (0.0, 0.0, 1.0)) for w in WHEELS})
    assert not sliding_at_start(replace(slide, problem=replace(slide.problem, driver=later)))
    nolock = Transcription(slide, compile=False)
    unlocked = replace(slide, problem=replace(slide.problem, driver=later))
    assert len(prior_rows(Transcription(unlocked, compile=False), ws[:nolock.n_w])) == \
        len(prior_rows(nolock, ws[:nolock.n_w])) + 1
    assert layout_key(slide) != layout_key(unlocked)


def test_the_prior_stays_out_of_a_scene_whose_marks_draw_the_path():
    from edsvs_opt.reconstruction.evidence import Evidence, RestPosition, TireMark
    from edsvs_opt.reconstruction.transcription import steady_start_applies

    tracked, _ = small_transcription()
    mark = TireMark(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 0.1]), 0.05, "lf", "yaw", "m1")
    scene = replace(tracked.case, evidence=Evidence((RestPosition(30.0, 1.0, None, 0.1, 0.05), mark)))
    assert not steady_start_applies(scene)
    with_track = replace(tracked.case, evidence=Evidence(tuple(tracked.case.evidence.terms) + (mark,)))
    assert steady_start_applies(with_track) and steady_start_applies(tracked.case)


def test_a_problem_file_sets_the_prior_in_its_units(tmp_path):
    assert load(tmp_path, changed("reconstruction.steady_start", "100 deg/s^2")).settings.steady_start_radps2 \
        == pytest.approx(math.radians(100.0), rel=1e-12)
    assert load(tmp_path, changed("reconstruction.steady_start", 2)).settings.steady_start_radps2 == 2.0
    assert load(tmp_path, changed("reconstruction.steady_start", False)).settings.steady_start_radps2 is None
    assert load(tmp_path, base()).settings.steady_start_radps2 == STEADY_START_RADPS2


@pytest.mark.parametrize("value, shown", [("3 m/s", "'3 m/s'"), ("fast", "'fast'"), (True, "True"), (-1, "-1"),
                                          (0, "= 0:"), ("-5 deg/s^2", "'-5 deg/s^2'"), ([1], "[1]")])
def test_a_bad_steady_start_names_the_field_the_value_and_what_was_expected(tmp_path, value, shown):
    e = error(tmp_path, changed("reconstruction.steady_start", value))
    assert e.field == "reconstruction.steady_start"
    assert shown in str(e) and "'170 deg/s^2'" in str(e) and "false" in str(e)


def test_the_dataclass_refuses_a_bad_sigma():
    with pytest.raises(InputError) as e:
        ReconstructionSettings(unknowns=("initial_speed",), horizon_s=2.0, steady_start_radps2=float("nan"))
    assert e.value.field == "reconstruction.steady_start" and "nan" in str(e.value)


def test_without_the_prior_the_fit_starts_in_a_yaw_transient_and_the_speed_comes_out_high():
    # lane-change twin 4: straight at t = 0 (truth yaw rate 0), a 30 Hz track with 17 cm noise
    from edsvs_opt import reconstruct
    from edsvs_opt.reconstruction.twins import score

    twin = make_case("lane_change", 4)
    out = {}
    for sigma in (None, STEADY_START_RADPS2):
        case = replace(twin.case, settings=replace(twin.case.settings, steady_start_radps2=sigma))
        rec = reconstruct(case)
        assert rec.success
        s = score(replace(twin, case=case), rec)
        r = rec.X[IX["r_radps"]]
        out[sigma] = (abs(r[0]), abs(r[1] - r[0]) / case.settings.interval_s, s["estimate_mps"] - s["truth_mps"],
                      s["sd_mps"], s["covered"])
    r0, rdot, err, sd, _ = out[None]
    assert r0 > 0.5 and rdot > 5.0  # a yaw transient decaying at more than 5 rad/s^2
    r0, rdot, err_p, sd_p, covered = out[STEADY_START_RADPS2]
    assert rdot < 1.0 and covered
    assert abs(err_p) < 0.5 * abs(err) and sd_p < 0.5 * sd

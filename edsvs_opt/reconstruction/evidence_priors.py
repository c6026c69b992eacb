"""Priors on what the evidence assumes: the EDR's speed scale and where the tracked point sits.

A reconstruction takes the evidence as given. Two of its assumptions are uncertain in practice and may
get a prior in ``[uncertainty]`` beside the problem's parameters (:mod:`.parametric`, :mod:`.monte_carlo`):

``evidence.edr.speed_scale`` (a factor, nominal 1)
    The recorder reads this factor times the true speed (tire size and wear, calibration): the
    observed speeds are divided by it.
``evidence.track.point_forward`` (a length, nominal 0)
    The tracked point lies this far ahead of where the track's ``point`` puts it (a bumper picked on
    video): each observed position moves back by the offset along the vehicle's heading at that time,
    the nominal solution's (given as ``headings``), so the NLP is the same. That leaves out how the
    lever arm turns with the heading: on the video lane change re-solves with the observations so
    moved respond 7 % more than re-solves with the point itself moved. The linearised range
    (:func:`~.parametric.parameter_ranges`) therefore takes its derivative on NLPs with the point
    moved (:func:`point_moved`; to 1e-4 of re-solving); the Monte Carlo re-solves move the
    observations. A *lateral* offset is not offered: it trades
    against the heading (a point 30 cm to the side looks like the body turned by 8 deg), and
    re-solves with the point moved 2, 10 and 30 cm sideways gave slopes of -0.09, -0.14 and
    -0.37 m/s per m against -0.037 at the nominal headings, a response no fixed-heading shift follows.

Either is applied to the case's evidence, not its problem, so the NLP is the same: only the observed
values, which are its parameters, change.
"""

from __future__ import annotations

import difflib
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..paths import ParameterPath, parameter_path, valid_paths
from .evidence.base import Channel
from .evidence.edr import EdrRecord
from .evidence.track import Track

EVIDENCE_PRIORS = {"evidence.edr.speed_scale": ("number", 1.0), "evidence.track.point_forward": ("length", 0.0)}
"""Path -> (kind, nominal value)."""


def _checked(path: str) -> Any:
    def set_(problem: Any, v: float) -> Any:
        if path.endswith("speed_scale") and not v > 0:
            raise InputError(f"{path} = {v!r}: expected a scale factor > 0", field=path)
        return problem  # the value applies to the evidence (apply_prior)
    return set_


def prior_path(key: Any, field: str = "priors") -> ParameterPath:
    """A prior's path: an evidence path of :data:`EVIDENCE_PRIORS` or a problem path
    (:func:`~edsvs_opt.paths.parameter_path`); an unknown one is an :class:`InputError` naming both."""
    if isinstance(key, str) and key.strip() in EVIDENCE_PRIORS:
        k = key.strip()
        kind, nominal = EVIDENCE_PRIORS[k]
        return ParameterPath(k, kind, True, lambda p: nominal, _checked(k), evidence=True)
    if isinstance(key, str) and key.strip().startswith("evidence."):
        close = difflib.get_close_matches(key.strip(), list(EVIDENCE_PRIORS), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise InputError(f"{field}: unknown evidence path {key!r}{hint} (valid: {', '.join(EVIDENCE_PRIORS)})",
                         field=field)
    try:
        return parameter_path(key, field=field)
    except InputError as exc:
        if isinstance(key, str) and difflib.get_close_matches(key, valid_paths(), n=1, cutoff=0.6):
            raise
        raise InputError(f"{exc} (or an evidence path: {', '.join(EVIDENCE_PRIORS)})", field=field) from None


def check_applies(path: ParameterPath, case: Any, field: str) -> None:
    """An evidence path's evidence is in ``case`` (EDR speeds for the speed scale, a track for its point)."""
    if not path.evidence:
        return
    if path.path == "evidence.edr.speed_scale":
        edr = case.evidence.first(EdrRecord)
        if edr is None or edr.speed is None:
            raise InputError(f"{field}: {path.path}: the evidence has no EDR speeds", field=field)
    elif case.evidence.first(Track) is None:
        raise InputError(f"{field}: {path.path}: the evidence has no track", field=field)


def track_headings(rec: Any) -> np.ndarray | None:
    """The solution's heading (rad) at the track's sample times (None without a track)."""
    track = rec.case.evidence.first(Track)
    if track is None:
        return None
    return np.asarray(rec.fit_context().pose(track.time_s)[2], dtype=float)


def apply_prior(path: ParameterPath, case: Any, value: float, headings: np.ndarray | None = None) -> Any:
    """``case`` with the value (SI) of ``path``: a problem path sets the problem (:meth:`ParameterPath.set`),
    an evidence path changes the observed values (see the module docstring; ``headings`` at the track's
    times for a tracked point's offset)."""
    if not path.evidence:
        return replace(case, problem=path.set(case.problem, value))
    path.set(case.problem, value)  # validates
    terms = []
    for t in case.evidence.terms:
        if path.path == "evidence.edr.speed_scale" and isinstance(t, EdrRecord) and t.speed is not None:
            t = replace(t, speed=replace(t.speed, values=t.speed.values / value))
        elif path.path.startswith("evidence.track.") and isinstance(t, Track):
            if headings is None:
                raise ValueError(f"{path.path}: the track's offset needs the solution's headings")
            t = replace(t, x=_moved(t.x, -value * np.cos(headings)), y=_moved(t.y, -value * np.sin(headings)))
        terms.append(t)
    return replace(case, evidence=replace(case.evidence, terms=tuple(terms)))


POINT_FORWARD = "evidence.track.point_forward"


def point_moved(case: Any, forward_m: float) -> Any:
    """``case`` with its track's point itself ``forward_m`` further forward (m): another NLP layout."""
    terms = tuple(replace(t, point_m=(t.point_m[0] + forward_m, t.point_m[1])) if isinstance(t, Track) else t
                  for t in case.evidence.terms)
    return replace(case, evidence=replace(case.evidence, terms=terms))


def _moved(ch: Channel, d: np.ndarray) -> Channel:
    return replace(ch, values=ch.values + d)

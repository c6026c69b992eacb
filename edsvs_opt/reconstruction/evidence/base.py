"""What every kind of evidence shares: observed channels, residual channels, free decisions, the term.

A kind of evidence is one module of this package holding a frozen dataclass that is a :class:`Term`:

* ``observations(settings)`` - its residual channels (:class:`Observation`: values, sigmas, times, unit), in
  a fixed order that the NLP's parameter vector follows;
* ``decisions(settings)`` - free scalars it adds to the NLP (an EDR clock offset, a time of impact, a path
  time per survey point), with bounds, a start value and a scale;
* ``predict(ctx)`` - the model's value of each channel, written once against a
  :class:`~edsvs_opt.reconstruction.context.Context`: CasADi expressions of the shooting nodes in the
  NLP, numbers from a simulated run in the guess, the replay and the figure;
* ``deviation(ctx)`` - distances (m) between the model's and the observed positions, the exact
  replay's judge;
* ``layout()`` - what fixes the NLP's shape (sample times, missing samples; never values);
* ``draw(ax, scene)`` - its layer of the reconstruction figure (``scene`` hands it the fitted and
  replayed motion, the units and the drawing helpers, so this package imports no figure code).

The transcription, the guess, the result and the figure loop over the terms and know no kind by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ...errors import InputError
from ...schema import CsvTable, Section
from ...units import shown, to_si


def column_array(values: object, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise InputError(f"{name}: expected a column of numbers", field=name)
    return a


def check_times(t: np.ndarray, name: str) -> None:
    """Finite, strictly increasing sample times."""
    if len(t) == 0:
        raise InputError(f"{name}: no samples", field=name)
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(f"{name}: time of sample {i} is {t[i]!r}; expected a finite time", field=name)
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        word = "duplicate" if d[i - 1] == 0 else "unsorted"
        raise InputError(f"{name}: {word} time {t[i]!r} s at sample {i} (previous {t[i - 1]!r} s); expected "
                         f"strictly increasing times", field=name)


def check_sigma(sigma: float, name: str) -> None:
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0):
        raise InputError(f"{name} = {sigma!r}: expected a positive standard deviation", field=name)


@dataclass(frozen=True)
class Channel:
    """One observed channel: values (SI, NaN where missing), their standard deviation, and the step
    they were recorded to (an EDR's whole mph), whose rounding adds its uniform variance
    ``resolution^2 / 12`` (:attr:`sigma_total`)."""

    values: np.ndarray
    sigma: float
    name: str
    resolution: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", column_array(self.values, self.name))
        check_sigma(self.sigma, f"{self.name}.sigma")
        if self.resolution is not None:
            check_sigma(self.resolution, f"{self.name}.resolution")
        bad = ~np.isnan(self.values) & ~np.isfinite(self.values)
        if bad.any():
            raise InputError(f"{self.name}: sample {int(np.flatnonzero(bad)[0])} is not finite", field=self.name)

    @property
    def sigma_total(self) -> float:
        """The standard deviation with the rounding to :attr:`resolution`."""
        return math.sqrt(self.sigma**2 + (self.resolution or 0.0) ** 2 / 12.0)


def read_channel(table: CsvTable, spec: Section, kind: str) -> Channel:
    """``{ column, unit, sigma[, resolution] }`` of ``table`` as a :class:`Channel` (SI)."""
    resolution = spec.quantity("resolution", kind, None)
    values = table.column(spec, kind)
    raw = spec.raw("sigma")
    sigma = to_si(raw, kind, spec.key("sigma"))
    if not sigma > 0:
        raise InputError(f"{spec.key('sigma')} = {shown(raw)}: expected a positive standard deviation",
                         field=spec.key("sigma"))
    spec.done()
    return Channel(values, sigma, name=spec.path, resolution=resolution)


@dataclass(frozen=True)
class Observation:
    """One residual channel: the residual is ``(model - values) / sigma`` (an angle's wrapped to
    (-pi, pi]).

    ``times`` are on the model's clock (an EDR's at its nominal offset), for reports; a ``condition``
    is not a measurement but part of what the evidence means (a rest position means speed 0 there):
    it is fitted, and left out of the hypotheses' misfit and the observation count. A ``lifted``
    channel's prediction reads the motion over a long span (a mark's ends integrate its flag over
    the whole mark): the NLP carries each of its residuals as a variable of its own, held to the
    prediction by an equality, so that a residual's Jacobian row stays one row of the constraints
    and does not fill the Hessian with its outer product.
    """

    name: str
    times: np.ndarray
    values: np.ndarray
    sigma: np.ndarray
    unit: str
    angle: bool = False
    condition: bool = False
    lifted: bool = False

    @property
    def n(self) -> int:
        return len(self.values)


@dataclass(frozen=True)
class Decision:
    """A free scalar a term adds to the NLP (SI), with its bounds, start value and scale.

    ``kind`` names its quantity for display; ``reported`` ones are estimates of the result (with a 95 %
    interval), the others (a path time per survey point) are internal to the fit.
    """

    name: str
    lower: float
    upper: float
    start: float
    kind: str = "time"
    scale: float = 1.0
    reported: bool = True


@dataclass(frozen=True)
class Term:
    """Base of every kind of evidence (see the module docstring)."""

    kind: ClassVar[str] = ""
    """The ``[evidence]`` key of this kind."""

    def observations(self, settings: Any) -> list[Observation]:
        """Its residual channels (``settings``: the case's :class:`ReconstructionSettings`)."""
        raise NotImplementedError

    def decisions(self, settings: Any) -> list[Decision]:
        return []

    def resolved(self, vehicle: Any, guess: Any, nodes: np.ndarray) -> "Term":
        """This term with what is chosen before the solve settled from the guessed motion ``guess`` (a
        :class:`~edsvs_opt.reconstruction.context.RunContext`) on the shooting ``nodes`` (s): which wheel
        left a mark, where to seek its path times. Default: itself."""
        return self

    @classmethod
    def resolved_together(cls, terms: list["Term"], vehicle: Any, guess: Any, nodes: np.ndarray) -> list["Term"]:
        """``terms`` (all of this class, in the evidence's order) resolved as one set, for choices that
        depend on each other (two marks side by side are two wheels). Default: each on its own."""
        return [t.resolved(vehicle, guess, nodes) for t in terms]

    def starts(self, ctx: Any) -> dict[str, float]:
        """Start values of its decisions from a guessed motion ``ctx`` (default: the decisions' own)."""
        return {}

    def at_window_edge(self, values: dict[str, float]) -> bool:
        """Whether a solution's decisions (``values`` by name) sit at the edge of a search window that was
        set from the guess (not at the horizon's ends): then the windows move and the solve repeats."""
        return False

    def held_inputs(self, settings: Any) -> dict[str, list[tuple[float, float]]]:
        """Spans ``(t0, t1)`` of model time (s) over which the evidence holds an input kind (``'brake'``,
        ``'throttle'``) at 0 (an EDR's brake switch reading off); default none."""
        return {}

    def flag_spans(self, settings: Any) -> list[tuple[str, float, float]]:
        """``(wheel, t0, t1)``: the spans of model time (s) over which :meth:`predict` reads a wheel's mark
        flag (``ctx.mark_length``); default none."""
        return []

    def predict(self, ctx: Any) -> dict[str, Any]:
        """Model value of each channel of :meth:`observations`, by name (a column of CasADi or numpy
        values, as long as the channel)."""
        raise NotImplementedError

    def deviation(self, ctx: Any) -> np.ndarray:
        """Distances (m) between the modelled and the observed positions (empty when it has none)."""
        return np.zeros(0)

    def observation_times(self) -> list[tuple[str, np.ndarray, float]]:
        """``(key, times on its own clock, offset to the model's clock)`` of every timed series."""
        return []

    def layout(self) -> str:
        raise NotImplementedError

    def derived(self, ctx: Any) -> dict[str, tuple[Any, str]]:
        """Quantities of the motion it reports with 95 % intervals (the speed at impact...): name ->
        (value on ``ctx``, kind). Their intervals come from the solution's covariance."""
        return {}

    def report(self, fit: Any, case: Any, derived: dict | None = None) -> dict | None:
        """What this term adds to ``summary.json`` (under its kind, by its label), from the fitted motion
        ``fit`` (a :class:`~edsvs_opt.reconstruction.context.RunContext` with the solved decisions) and
        ``derived`` (name -> (value, sd or None) of every term's :meth:`derived`); None for nothing."""
        return None

    def draw(self, ax: Any, scene: Any) -> list:
        """Draw this term's layer on the panel ``ax`` (``scene.panel`` says which); return the legend
        handles of the residual panel (empty elsewhere)."""
        return []


@dataclass(frozen=True)
class Evidence:
    """What was observed: the terms of a reconstruction, at least one."""

    terms: tuple[Term, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", tuple(self.terms))
        if not self.terms:
            raise InputError("evidence: no evidence given; expected [evidence.track], [evidence.edr], "
                             "[evidence.rest] or [[evidence.marks]]", field="evidence")
        bad = [t for t in self.terms if not isinstance(t, Term)]
        if bad:
            raise InputError(f"evidence: {type(bad[0]).__name__} is not a kind of evidence", field="evidence")

    def first(self, cls: type) -> Any:
        """The first term of class ``cls``, or None."""
        return next((t for t in self.terms if isinstance(t, cls)), None)

    def observations(self, settings: Any) -> list[Observation]:
        """Every residual channel, in the NLP's order."""
        return [o for t in self.terms for o in t.observations(settings)]

    def decisions(self, settings: Any) -> list[Decision]:
        """Every term's free scalars, in the NLP's order."""
        return [d for t in self.terms for d in t.decisions(settings)]

    def decision_starts(self, settings: Any, ctx: Any) -> dict[str, float]:
        """Every decision's start value, from the guessed motion ``ctx`` where its term says how."""
        out = {d.name: d.start for d in self.decisions(settings)}
        for t in self.terms:
            out |= t.starts(ctx)
        return out

    def flag_spans(self, settings: Any) -> list[tuple[str, float, float]]:
        """Every term's :meth:`Term.flag_spans`."""
        return [s for t in self.terms for s in t.flag_spans(settings)]

    def resolved(self, vehicle: Any, guess: Any, nodes: np.ndarray) -> "Evidence":
        """The terms with their pre-solve choices made (:meth:`Term.resolved`)."""
        out = list(self.terms)
        for cls in dict.fromkeys(type(t) for t in self.terms):
            at = [i for i, t in enumerate(self.terms) if type(t) is cls]
            for i, term in zip(at, cls.resolved_together([self.terms[i] for i in at], vehicle, guess, nodes)):
                out[i] = term
        return Evidence(tuple(out))

    def times(self) -> np.ndarray:
        """Every observation time on the model's clock (an EDR's at its nominal offset)."""
        return np.concatenate([np.zeros(0)] + [t + off for term in self.terms
                                               for _, t, off in term.observation_times()])

    @property
    def has_positions(self) -> bool:
        """Whether any term observes where the vehicle was (then its initial pose is unknown by default)."""
        return any(getattr(t, "positional", False) for t in self.terms)

    @property
    def has_timed_positions(self) -> bool:
        """Whether any term observes where the vehicle was at known times from its start (a track): then
        the steady-start prior applies (``reconstruction.steady_start``)."""
        return any(getattr(t, "timed_positions", False) for t in self.terms)

    def layout(self) -> str:
        return "|".join(f"{t.kind}:{t.layout()}" for t in self.terms)


def body_point(m: Any, x: Any, y: Any, psi: Any, point: tuple[float, float]) -> tuple[Any, Any]:
    """Road-plane position of ``point`` (forward, right of the CG, m) on a body at ``(x, y, psi)``.

    ``m`` is the context's operator namespace (:data:`~edsvs_opt.reconstruction.context.CASADI` or
    :data:`~edsvs_opt.reconstruction.context.NUMPY`): the one transform serves the NLP and the numbers.
    """
    px, py = point
    c, s = m.cos(psi), m.sin(psi)
    return x + px * c - py * s, y + px * s + py * c


def wrap(m: Any, d: Any) -> Any:
    """An angle difference wrapped to (-pi, pi]: whole turns do not count."""
    return m.atan2(m.sin(d), m.cos(d))

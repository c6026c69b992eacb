"""What a reconstruction solves for and how: the unknowns, the transcription, the solver's settings
(``[reconstruction]``), in one frozen dataclass that holds every default and range.

Brake and throttle bounds and rate scales are in the units of the problem's command mode (the ``mode``
of ``[[driver.brake]]`` / ``[[driver.throttle]]``; default brake ``lockup``, throttle ``force``):
lock-up fractions (``0.8``, ``"80 %"``) and lock-up per second (``5``, ``"500 %/s"``), or forces
(``"900 lb"``) and force per second (``"5000 N/s"``). A value of the other kind is refused, as is a
bound when the wheels mix modes. ``reconstruction.bounds`` and ``reconstruction.rate_scales`` may be
given for names that are not (this time) unknowns: they are checked, and unused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from ..controls import DriverInputs
from ..errors import InputError
from ..schema import Section, pair
from ..units import finite_number, shown, to_si

UNKNOWNS = (
    "initial_speed", "initial_x", "initial_y", "initial_heading", "initial_yaw_rate", "initial_sideslip",
    "steer", "brake", "throttle", "friction_factor", "edr_time_offset",
)
"""Names a reconstruction may solve for; anything not named stays at its problem-file value."""

POSE_UNKNOWNS = ("initial_x", "initial_y", "initial_heading", "initial_yaw_rate")
"""Unknowns by default wherever the evidence holds positions (a track or a rest position), unless named
in ``known``: where the vehicle was, how it pointed and turned at t = 0 is rarely known to the
centimetre, and holding a wrong value fixed biases everything else."""

HESSIANS = ("exact", "gauss-newton")
"""IPOPT's Hessian of the Lagrangian: exact (the evidence's and the shooting intervals' curvature), or
Gauss-Newton ``J^T J`` of the evidence alone (cheaper per iteration; cycles where the multipliers'
curvature matters)."""

APPROACHES = ("projected", "exact")
"""How the last smoothing stage approaches its solution (``reconstruction.approach``): on the exact
Hessian with each shooting interval's block projected onto the positive semidefinite cone, then on
the exact Hessian to the tolerance; or on the exact Hessian throughout."""

HOMOTOPIES = ("auto", "fallback", "always")
"""When the homotopy over the smoothing widths runs (``reconstruction.homotopy``): 'fallback' solves
directly at the last width first and runs the homotopy only where no start converges to a fit;
'always' runs it from the start; 'auto' is 'always' at a scene of marks alone (no track, no survey
points in time: the start is a simulated hypothesis, far from the solution) and 'fallback' elsewhere."""

RATE_PRIORS = ("quadratic", "huber")
"""Shapes of the brake and throttle rate prior (``reconstruction.rate_prior``)."""

BRAKE_GROUPS = ("all", "axle", "wheel")
"""How brake (and throttle) unknowns are shared among wheels: one profile, one per axle, one per wheel."""

STEADY_START_RADPS2 = 3.0
"""Default sigma of the steady-start prior (``reconstruction.steady_start``), rad/s^2 (172 deg/s^2).
With the initial yaw rate free and the sideslip held, a fit could start the vehicle in a yaw
transient that decays within 0.2 s (0.8 rad/s on a straight approach) to follow the noise of the
first few positions: its tire forces slow the vehicle, and the initial speed came out high with an
interval four times as wide (``docs/reconstruction.md``, "The steady-start prior"). A real
transient at t = 0 (evidence that begins in the middle of a manoeuvre) of up to a few rad/s^2 costs
little at this sigma; ``false`` drops the prior. Scene
evidence without a track has no first frames to follow, and a car sliding on locked wheels from
t = 0 has a yaw acceleration that jumps with the sign of its yaw rate: the prior made a skid-mark
twin take 1,053 iterations instead of 76, so it applies only with a track."""

INTEGERS = {"intervals": (2, 5000), "substeps": (1, 100), "max_iterations": (1, 100000),
            "stage_max_iterations": (1, 100000), "load_iterations": (1, 50)}
"""The integer settings and their ranges."""


@dataclass(frozen=True)
class ReconstructionSettings:
    """The unknowns and the transcription of a reconstruction.

    Parameters
    ----------
    unknowns : tuple of str
        From :data:`UNKNOWNS`.
    horizon_s : float
        Length of the reconstructed motion, s (from t = 0).
    intervals : int
        Control intervals (shooting nodes - 1).
    substeps : int
        Integrator steps per interval (the problem's step serves inside each interval).
    controls : {'linear', 'constant'}
        Input profiles piecewise linear or piecewise constant on the control grid.
    brake_groups : {'all', 'axle', 'wheel'}
        One brake (and throttle) profile for all wheels, one per axle or one per wheel.
    smoothing : tuple of float
        Homotopy of the smooth twin's width, solved in order, each from the last; the last is the
        width of the solution.
    homotopy : {'auto', 'fallback', 'always'}
        Whether the last width is solved directly first and the homotopy only where that does not
        converge to a fit (see :data:`HOMOTOPIES`).
    rate_scales : dict
        Prior scale of input rates per profile: steer rad/s, brake 1/s (lock-up) or N/s, throttle N/s.
        The regularisation adds ``integral (dc/dt / scale)^2 dt / 0.05 s`` per profile (independent of
        the control grid).
    rate_prior : {'quadratic', 'huber'}
        Shape of the brake and throttle rate prior (the steer's stays quadratic): 'quadratic' charges a
        step by its steepness (a lock-up in 0.05 s four times one in 0.2 s); 'huber' is quadratic
        below :data:`~.transcription.HUBER_RATE_SHARE` of the rate scale and linear above, so a step
        costs about its height however sharp (see :func:`~.transcription.rate_prior_rows`).
    bounds : dict name -> (lo, hi)
        Tightened bounds (SI) of unknowns.
    max_iterations, stage_max_iterations : int
        IPOPT iteration limits of the last smoothing stage and of each stage before it (which only
        warm-starts the last; at most ``max_iterations``).
    hessian : {'exact', 'gauss-newton'}
        IPOPT's Hessian of the Lagrangian (see :data:`HESSIANS`).
    approach : {'projected', 'exact'}
        How the last stage approaches its solution with the exact Hessian (see :data:`APPROACHES`):
        'projected' first solves it to the warm-start tolerances on the Hessian whose interval blocks
        are projected onto the PSD cone (IPOPT then needs no inertia correction there, and its steps
        stay Newton-like where the exact Hessian is strongly indefinite: spins), then polishes on the
        exact Hessian; 'exact' solves it on the exact Hessian alone. Ignored with Gauss-Newton.
    steady_start_radps2 : float or None
        The steady-start prior, rad/s^2 (``reconstruction.steady_start``, ``false`` for None): where the
        initial yaw rate is an unknown and the evidence holds a track, the first control interval's
        mean yaw acceleration counts as one observation of 0 with this sigma
        (:data:`STEADY_START_RADPS2`). None drops it.
    known : tuple of str
        Names held at their problem-file values although they would be unknowns by default
        (:data:`POSE_UNKNOWNS` with position evidence; see :meth:`with_pose_defaults`).
    priors : tuple of (str, Distribution)
        Fixed parameters' uncertainty (``[uncertainty]``): parameter paths with resolved (SI)
        distributions; a solved reconstruction then also reports the interval that includes them
        (:func:`~edsvs_opt.reconstruction.parametric.parameter_ranges`).
    """

    unknowns: tuple[str, ...]
    horizon_s: float
    intervals: int = 80
    substeps: int = 5
    controls: str = "linear"
    brake_groups: str = "axle"
    smoothing: tuple[float, ...] = (0.05, 0.01)
    homotopy: str = "auto"
    rate_scales: dict = field(default_factory=dict)
    rate_prior: str = "quadratic"
    bounds: dict = field(default_factory=dict)
    max_iterations: int = 200
    stage_max_iterations: int = 200
    load_iterations: int = 2
    tolerance: float = 1e-7
    hessian: str = "exact"
    approach: str = "projected"
    steady_start_radps2: float | None = STEADY_START_RADPS2
    known: tuple[str, ...] = ()
    priors: tuple = ()

    def __post_init__(self) -> None:
        bad = [u for u in self.unknowns if u not in UNKNOWNS]
        if bad:
            raise InputError(f"reconstruction.unknowns: unknown name {bad[0]!r}; expected names from "
                             f"{', '.join(UNKNOWNS)}", field="reconstruction.unknowns")
        bad = [k for k in self.known if k not in UNKNOWNS]
        if bad:
            raise InputError(f"reconstruction.known: unknown name {bad[0]!r}; expected names from "
                             f"{', '.join(UNKNOWNS)}", field="reconstruction.known")
        both = [k for k in self.known if k in self.unknowns]
        if both:
            raise InputError(f"reconstruction.known: {both[0]!r} is also in reconstruction.unknowns; name it in "
                             f"one of them", field="reconstruction.known")
        if len(set(self.unknowns)) != len(self.unknowns):
            raise InputError(f"reconstruction.unknowns = {list(self.unknowns)}: a name appears twice",
                             field="reconstruction.unknowns")
        if isinstance(self.tolerance, bool) or not (isinstance(self.tolerance, (int, float))
                                                    and 0 < self.tolerance <= 1):
            raise InputError(f"reconstruction.tolerance = {self.tolerance!r}: expected a number in (0, 1]",
                             field="reconstruction.tolerance")
        if not self.unknowns:
            raise InputError("reconstruction.unknowns: empty; expected at least one of " + ", ".join(UNKNOWNS),
                             field="reconstruction.unknowns")
        if not (math.isfinite(self.horizon_s) and 0 < self.horizon_s <= 120):
            raise InputError(f"reconstruction.horizon = {self.horizon_s!r} s: expected (0, 120] s",
                             field="reconstruction.horizon")
        for k, (lo, hi) in INTEGERS.items():
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise InputError(f"reconstruction.{k} = {v!r}: expected an integer {lo}..{hi}",
                                 field=f"reconstruction.{k}")
        ss = self.steady_start_radps2
        if ss is not None and (isinstance(ss, bool) or not finite_number(ss) or not ss > 0):
            raise InputError(f"reconstruction.steady_start = {shown(ss)}: expected a positive yaw acceleration "
                             f"such as '170 deg/s^2', or false", field="reconstruction.steady_start")
        if self.homotopy not in HOMOTOPIES:
            raise InputError(f"reconstruction.homotopy = {self.homotopy!r}: expected one of "
                             f"{', '.join(repr(k) for k in HOMOTOPIES)}", field="reconstruction.homotopy")
        if self.approach not in APPROACHES:
            raise InputError(f"reconstruction.approach = {self.approach!r}: expected one of "
                             f"{', '.join(repr(k) for k in APPROACHES)}", field="reconstruction.approach")
        if self.rate_prior not in RATE_PRIORS:
            raise InputError(f"reconstruction.rate_prior = {self.rate_prior!r}: expected one of "
                             f"{', '.join(repr(k) for k in RATE_PRIORS)}", field="reconstruction.rate_prior")
        if self.controls not in ("linear", "constant"):
            raise InputError(f"reconstruction.controls = {self.controls!r}: expected 'linear' or 'constant'",
                             field="reconstruction.controls")
        if self.hessian not in HESSIANS:
            raise InputError(f"reconstruction.hessian = {self.hessian!r}: expected one of {', '.join(HESSIANS)}",
                             field="reconstruction.hessian")
        if self.brake_groups not in BRAKE_GROUPS:
            raise InputError(f"reconstruction.brake_groups = {self.brake_groups!r}: expected one of "
                             f"{', '.join(BRAKE_GROUPS)}", field="reconstruction.brake_groups")
        if not self.smoothing or any(not (isinstance(e, (int, float)) and 0 < e <= 1) for e in self.smoothing):
            raise InputError(f"reconstruction.smoothing = {list(self.smoothing)!r}: expected a list of widths in "
                             f"(0, 1], largest first", field="reconstruction.smoothing")
        for k, (lo, hi) in self.bounds.items():
            if k not in UNKNOWNS:
                raise InputError(f"reconstruction.bounds.{k}: unknown name; expected one of {', '.join(UNKNOWNS)}",
                                 field=f"reconstruction.bounds.{k}")
            if not lo < hi:
                raise InputError(f"reconstruction.bounds.{k} = [{lo}, {hi}]: expected lower < upper",
                                 field=f"reconstruction.bounds.{k}")

    def with_pose_defaults(self, evidence: Any) -> "ReconstructionSettings":
        """These settings with :data:`POSE_UNKNOWNS` added to the unknowns where ``evidence`` holds
        positions (:attr:`~.evidence.Evidence.has_positions`), except those named in ``known`` (or
        already unknown)."""
        if not evidence.has_positions:
            return self
        extra = tuple(k for k in POSE_UNKNOWNS if k not in self.unknowns and k not in self.known)
        return replace(self, unknowns=self.unknowns + extra) if extra else self

    @property
    def interval_s(self) -> float:
        return self.horizon_s / self.intervals

    @property
    def timestep_s(self) -> float:
        return self.interval_s / self.substeps


# ------------------------------------------------------------------------------------------ parser

BOUND_KINDS: dict[str, str | None] = {
    "initial_speed": "speed", "initial_x": "length", "initial_y": "length", "initial_heading": "angle",
    "initial_yaw_rate": "angular_rate", "initial_sideslip": "angle", "steer": "angle",
    "brake": None, "throttle": None,  # by the command mode: fraction (lockup) or force
    "friction_factor": "fraction", "edr_time_offset": "time",
}
"""Kind of quantity of each unknown's bounds (see :func:`units.to_si`)."""

RATE_SCALES = ("steer", "brake", "throttle")
DEFAULT_MODES = {"brake": "lockup", "throttle": "force"}


def _mode(driver: DriverInputs | None, kind: str, key: str) -> str:
    """The one command mode of the problem's brake or throttle (all wheels)."""
    modes = {DEFAULT_MODES[kind]} if driver is None else set(driver.modes(kind).values())
    if len(modes) > 1:
        raise InputError(f"{key}: the {kind} commands mix modes {' and '.join(sorted(modes))} across wheels "
                         f"(driver.{kind}); one {kind} bound or rate scale cannot serve both", field=key)
    return modes.pop()


# ----------------------------------------------------------------------------------------- reconstruction

def _in_command_mode(driver: DriverInputs | None, name: str, key: str, read: Callable[[str], Any]) -> Any:
    """``read(kind)`` with the kind of quantity of the brake's or throttle's command mode (a lock-up
    fraction or a force); its error says which mode that is."""
    mode = _mode(driver, name, key)
    try:
        return read("fraction" if mode == "lockup" else "force")
    except InputError as exc:
        raise InputError(f"{exc} (the {name} commands are in {mode} mode, see driver.{name})",
                         field=exc.field) from None


def _bounds(sec: Section, driver: DriverInputs | None) -> dict:
    out = {}
    for name in list(sec.data):
        key = sec.key(name)
        if name not in UNKNOWNS:
            raise InputError(f"{key}: unknown name; expected one of {', '.join(UNKNOWNS)}", field=key)
        kind = BOUND_KINDS[name]
        if kind is None:
            out[name] = _in_command_mode(driver, name, key, lambda kind: pair(sec, name, kind))
        else:
            out[name] = pair(sec, name, kind)
    sec.done()
    return out


def _rate(raw: Any, kind: str, key: str) -> float:
    """A rate of ``kind`` per second: a plain number (SI per second) or a quantity string."""
    if finite_number(raw):
        return float(raw)
    if isinstance(raw, str):
        try:
            return to_si(raw, kind, key, per="s")
        except InputError:
            pass
    example = "5 (1/s) or '500 %/s'" if kind == "fraction" else "'5000 N/s' or '1000 lb/s'"
    raise InputError(f"{key} = {shown(raw)}: expected a {'lock-up' if kind == 'fraction' else 'force'} rate such as "
                     f"{example}", field=key)


def _rate_scales(sec: Section, driver: DriverInputs | None) -> dict:
    out = {}
    for name in list(sec.data):
        key = sec.key(name)
        if name not in RATE_SCALES:
            raise InputError(f"{key}: unknown key (valid keys here: {', '.join(RATE_SCALES)})", field=key)
        raw = sec.raw(name)
        if name == "steer":
            v = to_si(raw, "angular_rate", key)
        else:
            v = _in_command_mode(driver, name, key, lambda kind: _rate(raw, kind, key))
        if not v > 0:
            raise InputError(f"{key} = {shown(raw)}: expected a positive rate scale", field=key)
        out[name] = v
    sec.done()
    return out


def _steady_start(raw: Any, key: str) -> float | None:
    """``reconstruction.steady_start``: ``false`` (None), a plain number (rad/s^2) or a quantity string
    (``'170 deg/s^2'``); checked by the dataclass."""
    if raw is False:
        return None
    if isinstance(raw, str):
        try:
            return to_si(raw, "angular_rate", key, per="s")
        except InputError:
            raise InputError(f"{key} = {shown(raw)}: expected a yaw acceleration such as '170 deg/s^2', or false",
                             field=key) from None
    return raw


def _names(sec: Section, k: str) -> tuple[str, ...] | None:
    raw = sec.raw(k, None)
    if raw is None:
        return None
    if not (isinstance(raw, list) and all(isinstance(u, str) for u in raw)):
        raise InputError(f"{sec.key(k)} = {shown(raw)}: expected a list of names from {', '.join(UNKNOWNS)}",
                         field=sec.key(k))
    return tuple(raw)


def parse(sec: Section, simulation_end_time: float, driver: DriverInputs | None = None) -> ReconstructionSettings:
    """``[reconstruction]`` -> :class:`ReconstructionSettings`: the keys given, converted to SI; every
    default and range is the dataclass's (the horizon's default is the simulation's end time).

    ``driver`` gives the brake and throttle command modes that set the units of their bounds and rate
    scales (default: brake lock-up, throttle force).
    """
    kw: dict[str, Any] = {"unknowns": _names(sec, "unknowns") if sec.has("unknowns") else sec.raw("unknowns")}
    known = _names(sec, "known")
    if known is not None:
        kw["known"] = known
    if sec.has("smoothing"):
        smoothing = sec.raw("smoothing")
        if not (isinstance(smoothing, list) and all(finite_number(e) for e in smoothing)):
            raise InputError(f"{sec.key('smoothing')} = {shown(smoothing)}: expected a list of numbers",
                             field=sec.key("smoothing"))
        kw["smoothing"] = tuple(float(e) for e in smoothing)
    horizon = sec.quantity("horizon", "time", None)
    kw["horizon_s"] = simulation_end_time if horizon is None else horizon
    if sec.has("tolerance"):  # checked by the dataclass, shown as written
        kw["tolerance"] = sec.raw("tolerance")
    # checked by the dataclass
    for k in (*INTEGERS, "controls", "brake_groups", "hessian", "approach", "homotopy", "rate_prior"):
        if sec.has(k):
            kw[k] = sec.raw(k)
    if sec.has("steady_start"):
        kw["steady_start_radps2"] = _steady_start(sec.raw("steady_start"), sec.key("steady_start"))
    if sec.has("rate_scales"):
        kw["rate_scales"] = _rate_scales(sec.sub("rate_scales"), driver)
    if sec.has("bounds"):
        kw["bounds"] = _bounds(sec.sub("bounds"), driver)
    sec.done()
    return ReconstructionSettings(**kw)


def parse_priors(sec: Section) -> tuple:
    """``[uncertainty]``: parameter paths (quoted dotted keys or nested tables) to distributions."""
    from ..distributions import parse_distribution
    from .evidence_priors import prior_path

    flat, todo = [], [(k, k, v) for k, v in sec.data.items()]
    while todo:
        top, k, v = todo.pop(0)
        if isinstance(v, dict):
            todo += [(top, f"{k}.{kk}", vv) for kk, vv in v.items()]
        else:
            flat.append((top, k, v))
    out = []
    for top, k, v in flat:
        sec.used.add(top)
        field = f"uncertainty.{k}"
        path = prior_path(k, field=field)
        out.append((path.path, parse_distribution(v, path, field)))
    if not out:
        raise InputError("[uncertainty]: expected at least one parameter path = distribution", field="uncertainty")
    sec.done()
    return tuple(out)

"""What a sweep varies: a grid of values or a distribution, with units.

``vary`` values of :func:`edsvs_opt.sweep` are a list (a grid: ``["40 mph", "50 mph"]``), a
:class:`Distribution`, or its text form (``'uniform(0.6, 0.9)'``, ``'normal(45 mph, 2 mph)'``,
``'truncnormal(0.75, 0.08, 0.55, 0.95)'``, ``'triangular(0.6, 0.75, 0.9)'``, ``'linspace(40 mph,
60 mph, 5)'``). Values with units are read by :mod:`edsvs_opt.units` for the path's kind; a plain
number is SI. Draws come from a ``numpy.random.Generator``: the caller draws every sample up front
from one seeded generator, so a sweep is the same whatever runs it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .paths import ParameterPath
from .units import shown

DISTRIBUTIONS = ("uniform", "normal", "truncnormal", "triangular")
"""Distribution names of the text form (``linspace`` makes a grid)."""


@dataclass(frozen=True)
class Distribution:
    """A distribution of one parameter, in user units until :meth:`resolved` for a path.

    Parameters
    ----------
    name : {'uniform', 'normal', 'truncnormal', 'triangular'}
    args : tuple
        ``uniform(lo, hi)``, ``normal(mean, sd)``, ``truncnormal(mean, sd, lo, hi)``,
        ``triangular(lo, mode, hi)``: numbers (SI) or quantity strings ('45 mph').
    """

    name: str
    args: tuple[Any, ...]

    def __post_init__(self) -> None:
        if self.name not in DISTRIBUTIONS:
            raise InputError(f"distribution {self.name!r}: expected one of {', '.join(DISTRIBUTIONS)}",
                             field="vary")
        want = {"uniform": 2, "normal": 2, "truncnormal": 4, "triangular": 3}[self.name]
        if len(self.args) != want:
            raise InputError(f"{self}: expected {want} arguments ({_SIGNATURE[self.name]}), got {len(self.args)}",
                             field="vary")

    def __str__(self) -> str:
        return f"{self.name}({', '.join(str(a) for a in self.args)})"

    def resolved(self, path: ParameterPath) -> Distribution:
        """The same distribution in SI for ``path``, its arguments checked (an empty range is refused)."""
        where = f"vary[{path.path!r}] = {str(self)!r}"
        # a spread (sd) is a difference of values: parsed as a value of the same kind
        v = [path.parse(a, where) for a in self.args]
        bad = None
        if self.name == "uniform" and not v[0] < v[1]:
            bad = "lo < hi (the range is empty)"
        elif self.name in ("normal", "truncnormal") and not v[1] > 0:
            bad = "a standard deviation > 0"
        elif self.name == "truncnormal" and not v[2] < v[3]:
            bad = "lo < hi (the range is empty)"
        elif self.name == "truncnormal" and _mass(v) < 1e-6:
            bad = "a range that holds some of the normal's probability (lo..hi is beyond 5 sd of the mean)"
        elif self.name == "triangular" and not (v[0] <= v[1] <= v[2] and v[0] < v[2]):
            bad = "lo <= mode <= hi and lo < hi"
        if bad:
            raise InputError(f"{where}: expected {bad}", field=path.path)
        return Distribution(self.name, tuple(v))

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws (SI arguments: call :meth:`resolved` first)."""
        a = [float(x) for x in self.args]
        if self.name == "uniform":
            return rng.uniform(a[0], a[1], n)
        if self.name == "normal":
            return rng.normal(a[0], a[1], n)
        if self.name == "triangular":
            return rng.triangular(a[0], a[1], a[2], n)
        # truncated normal by rejection, in blocks: deterministic for a given generator state
        out = np.empty(0)
        while len(out) < n:
            z = rng.normal(a[0], a[1], max(2 * (n - len(out)), 64))
            out = np.concatenate([out, z[(z >= a[2]) & (z <= a[3])]])
        return out[:n]

    def support(self) -> tuple[float, float]:
        """The interval that holds every draw (SI)."""
        a = [float(x) for x in self.args]
        if self.name == "normal":
            return -math.inf, math.inf
        return (a[2], a[3]) if self.name == "truncnormal" else (a[0], a[-1])


_SIGNATURE = {"uniform": "lo, hi", "normal": "mean, sd", "truncnormal": "mean, sd, lo, hi",
              "triangular": "lo, mode, hi", "linspace": "first, last, count"}


def _mass(v: list[float]) -> float:
    """Probability of a normal(mean, sd) within [lo, hi]."""
    m, s, lo, hi = v
    return 0.5 * (math.erf((hi - m) / (s * math.sqrt(2))) - math.erf((lo - m) / (s * math.sqrt(2))))


def Uniform(lo: Any, hi: Any) -> Distribution:
    """Uniform on ``[lo, hi]`` (numbers in SI or quantity strings)."""
    return Distribution("uniform", (lo, hi))


def Normal(mean: Any, sd: Any) -> Distribution:
    """Normal of ``mean`` and standard deviation ``sd``."""
    return Distribution("normal", (mean, sd))


def TruncatedNormal(mean: Any, sd: Any, lo: Any, hi: Any) -> Distribution:
    """Normal of ``mean`` and ``sd`` conditioned on ``[lo, hi]``."""
    return Distribution("truncnormal", (mean, sd, lo, hi))


def Triangular(lo: Any, mode: Any, hi: Any) -> Distribution:
    """Triangular on ``[lo, hi]`` with its peak at ``mode``."""
    return Distribution("triangular", (lo, mode, hi))


_CALL = re.compile(r"^\s*([A-Za-z_]+)\s*\((.*)\)\s*$")


def _arg(text: str) -> Any:
    """One argument of the text form: a number, or a quantity string kept for the path's parser."""
    t = text.strip()
    try:
        return float(t)
    except ValueError:
        return t


def parse_spec(spec: Any, path: ParameterPath, where: str | None = None) -> Distribution | list[float]:
    """A ``vary`` value for ``path``: a :class:`Distribution` (SI) or a grid (list of SI values).

    Accepts a list or tuple (a grid), a :class:`Distribution`, or text: ``'uniform(0.6, 0.9)'``,
    ``'linspace(40 mph, 60 mph, 5)'``, ``'[40 mph, 50 mph]'``. ``where`` names the value in errors
    (default ``vary['<path>']``).
    """
    where = where or f"vary[{path.path!r}]"
    if isinstance(spec, Distribution):
        return spec.resolved(path)
    if isinstance(spec, str):
        text = spec.strip()
        if text.startswith("[") and text.endswith("]"):
            items = [s for s in text[1:-1].split(",") if s.strip()]
            return parse_spec([_arg(s) for s in items], path, where)
        m = _CALL.match(text)
        if m is None:
            raise InputError(f"{where} = {spec!r}: expected a distribution such as 'uniform(0.6, 0.9)' "
                             f"({', '.join(f'{k}({v})' for k, v in _SIGNATURE.items())}) or a list of values",
                             field=path.path)
        name, args = m.group(1).lower(), [_arg(a) for a in m.group(2).split(",") if a.strip()]
        if name == "linspace":
            if len(args) != 3 or not (isinstance(args[2], float) and args[2] == int(args[2]) and args[2] >= 1):
                raise InputError(f"{where} = {spec!r}: expected linspace(first, last, count) with a whole count "
                                 f">= 1", field=path.path)
            lo, hi = path.parse(args[0], where), path.parse(args[1], where)
            return parse_spec(list(np.linspace(lo, hi, int(args[2]))), path, where)
        if name not in DISTRIBUTIONS:
            raise InputError(f"{where} = {spec!r}: unknown distribution {name!r}; expected one of "
                             f"{', '.join(DISTRIBUTIONS)} or linspace", field=path.path)
        return Distribution(name, tuple(args)).resolved(path)
    if isinstance(spec, (list, tuple, np.ndarray)):
        values = [path.parse(v.item() if isinstance(v, np.generic) else v, where) for v in spec]
        if not values:
            raise InputError(f"{where} = []: expected at least one value (the grid is empty)", field=path.path)
        return values
    raise InputError(f"{where} = {spec!r}: expected a list of values (a grid), a distribution such as "
                     f"'uniform(0.6, 0.9)' or an edsvs_opt.Distribution", field=path.path)


def parse_distribution(spec: Any, path: ParameterPath, where: str) -> Distribution:
    """:func:`parse_spec` for a prior: a distribution (SI), never a grid (``where`` names it in errors)."""
    dist = parse_spec(spec, path, where)
    if not isinstance(dist, Distribution):
        raise InputError(f"{where} = {shown(spec)}: expected a distribution (uniform, normal, truncnormal or triangular), "
                         f"not a grid of values", field=where)
    return dist

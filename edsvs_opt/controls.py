"""Driver tables: steer, brake and throttle per wheel, indexed by time or by distance travelled.

Each table is a list of rows ``(index, value)`` interpolated linearly between rows, its end values held
beyond it. Values are SI: steer as a road-wheel angle (rad; a steering-wheel table is divided by the
steering ratio at load time), brakes and throttle as a lock-up fraction (0..1) or a force (N) by the
wheel's mode. Indexing by distance keeps a path in place when the initial speed changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import InputError
from .layout import INPUTS, WHEELS
from .model import MODES

INDEXES = ("time", "distance")


@dataclass(frozen=True)
class Table:
    """A piecewise-linear table ``value(index)`` with strictly increasing breakpoints."""

    at: tuple[float, ...]
    values: tuple[float, ...]
    where: str = "table"

    def __post_init__(self) -> None:
        at, val = self.at, self.values
        if len(at) == 0 or len(at) != len(val):
            raise InputError(f"{self.where}: expected rows of (index, value), got {len(at)} indexes and "
                             f"{len(val)} values", field=self.where)
        if not all(math.isfinite(a) for a in at) or not all(math.isfinite(v) for v in val):
            raise InputError(f"{self.where}: every index and value must be a finite number, got {list(zip(at, val))}",
                             field=self.where)
        for i in range(1, len(at)):
            if not at[i] > at[i - 1]:
                raise InputError(f"{self.where}: row {i} index {at[i]!r} is not after row {i - 1} index "
                                 f"{at[i - 1]!r}; expected strictly increasing indexes (ramp a step change over "
                                 f"a short interval)", field=self.where)

    @staticmethod
    def constant(value: float = 0.0) -> "Table":
        return Table((0.0,), (value,))

    def __call__(self, index: np.ndarray) -> np.ndarray:
        """Linear interpolation with end values held (``numpy.interp``)."""
        if len(self.at) == 1:  # a constant
            return np.full(np.shape(index), float(self.values[0]))
        return np.interp(index, self.at, self.values)


@dataclass(frozen=True)
class DriverInputs:
    """Steer, brake and throttle tables for a run.

    Parameters
    ----------
    index : {'time', 'distance'}
        What the tables' first column is: time (s) or CG distance travelled (m).
    steer : Table
        Front road-wheel angle, rad (positive = steer right).
    brake, throttle : mapping wheel -> Table
        Per-wheel commands; a wheel without a table gets zero.
    brake_modes, throttle_modes : mapping wheel -> 'lockup' | 'force'
    """

    index: str = "time"
    steer: Table = field(default_factory=Table.constant)
    brake: Mapping[str, Table] = field(default_factory=dict)
    throttle: Mapping[str, Table] = field(default_factory=dict)
    brake_modes: Mapping[str, str] = field(default_factory=dict)
    throttle_modes: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.index not in INDEXES:
            raise InputError(f"driver.index = {self.index!r}: expected one of {', '.join(INDEXES)}",
                             field="driver.index")
        for kind in ("brake", "throttle"):
            tables, modes = getattr(self, kind), getattr(self, f"{kind}_modes")
            for w in list(tables) + list(modes):
                if w not in WHEELS:
                    raise InputError(f"driver.{kind}: unknown wheel {w!r}; expected one of {', '.join(WHEELS)}",
                                     field=f"driver.{kind}.wheels")
            for w, mode in modes.items():
                if mode not in MODES:
                    raise InputError(f"driver.{kind} mode for {w} = {mode!r}: expected one of {', '.join(MODES)}",
                                     field=f"driver.{kind}.mode")
            for w, t in tables.items():
                mode = self.mode(kind, w)
                lo = min(t.values)
                hi = max(t.values)
                if lo < 0:
                    raise InputError(f"driver.{kind} for {w}: value {lo!r} is negative; expected >= 0",
                                     field=f"driver.{kind}.points")
                if mode == "lockup" and hi > 1.0 + 1e-12:
                    raise InputError(f"driver.{kind} for {w}: lock-up {hi * 100:g} % exceeds 100 %",
                                     field=f"driver.{kind}.points")

    def mode(self, kind: str, wheel: str) -> str:
        """Mode of a wheel's brake or throttle command (brake default 'lockup', throttle 'force')."""
        default = "lockup" if kind == "brake" else "force"
        return getattr(self, f"{kind}_modes").get(wheel, default)

    def modes(self, kind: str) -> dict[str, str]:
        return {w: self.mode(kind, w) for w in WHEELS}

    def tables(self) -> dict[str, Table]:
        """One table per input field, in :data:`INPUTS` order."""
        zero = Table.constant(0.0)
        out = {"steer_rad": self.steer}
        for w in WHEELS:
            out[f"brake_{w}"] = self.brake.get(w, zero)
        for w in WHEELS:
            out[f"throttle_{w}"] = self.throttle.get(w, zero)
        return out

    def values_at(self, index: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Inputs at the given index values: array of shape (len(index), len(INPUTS)), written into
        ``out`` when given."""
        index = np.atleast_1d(np.asarray(index, dtype=float))
        tabs = [self.tables()[f] for f in INPUTS.fields]
        if out is None:
            out = np.empty((len(index), len(INPUTS)))
        out[...] = 0.0  # most tables are constant zeros: one contiguous fill, then the others
        for j, t in enumerate(tabs):
            if len(t.at) > 1 or t.values[0] != 0.0:
                out[:, j] = t(index)
        return out

    def merged(self, pad_to: int = 8) -> np.ndarray:
        """All tables on one breakpoint grid, for distance indexing inside the step Function.

        Returns the flat vector ``[breakpoints (R), input_0 values (R), input_1 values (R), ...]`` with
        ``R`` padded up to a multiple of ``pad_to`` by breakpoints past the end (values held), so
        tables of similar length share one built Function.
        """
        grid = np.unique(np.concatenate([np.asarray(t.at) for t in self.tables().values()]))
        rows = max(2, int(math.ceil(len(grid) / pad_to) * pad_to))
        extra = rows - len(grid)
        last = grid[-1]
        grid = np.concatenate([grid, last + 1.0 + np.arange(extra, dtype=float)])
        vals = self.values_at(grid)  # held beyond the tables
        return np.concatenate([grid, vals.T.ravel()])

    def max_steer(self) -> float:
        return float(np.max(np.abs(self.steer.values)))

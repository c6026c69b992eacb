"""The figure of a sweep: histograms of the outcomes (Monte Carlo), or each outcome against the
parameter (a grid of one parameter), in the problem's display units."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .units import to_display

OUTCOMES: tuple[tuple[str, str, str], ...] = (
    ("travel_distance_m", "travel distance", "length"),
    ("final_state.x_m", "final x", "length"),
    ("final_state.y_m", "final y", "length"),
    ("final_state.heading_deg", "final heading", "deg"),
    ("max_lateral_accel_g", "peak lateral acceleration", "g"),
    ("termination_time_s", "end of run", "time"),
)
"""Outcome columns shown: (column, label, kind); 'deg', 'g' and 'count' columns are shown as they are."""
RECONSTRUCTION_OUTCOMES: tuple[tuple[str, str, str], ...] = (
    ("initial_speed_mps", "reconstructed initial speed", "speed"),
    ("half_width_mps", "95 % interval's half-width", "speed"),
    ("replay_max_deviation_m", "exact replay's largest deviation", "length"),
    ("iterations", "IPOPT iterations", "count"),
    ("solve_time_s", "solve time", "time"),
)
"""The same for a sweep of reconstructions (``half_width_mps`` from the interval's bounds)."""


def _scaled(values: np.ndarray, kind: str, system: str) -> tuple[np.ndarray, str]:
    if kind in ("deg", "g", "count"):
        return values, kind
    return to_display(values, kind, system)


def _parameter_axis(table: Any, column: str, system: str) -> tuple[np.ndarray, str]:
    """A varied column in display units when its kind has one (speed, length, mass), else as is."""
    values = table[column].to_numpy(float)
    for suffix, kind in (("_N_per_rad", "N/rad"), ("_kgm2", "kg m^2"), ("_radps", "angular_rate"), ("_mps", "speed"),
                         ("_kg", "mass"), ("_m", "length"), ("_rad", "angle")):
        if column.endswith(suffix):
            v, unit = (values, kind) if "/" in kind or " " in kind else _scaled(values, kind, system)
            return v, f"{column[:-len(suffix)]} ({unit})"
    return values, column


def plot_sweep(table: Any, *, units: str = "us", title: str | None = None) -> Figure:
    """Histograms of a sweep's outcomes, or the outcomes against its one grid parameter.

    Parameters
    ----------
    table : pandas.DataFrame
        :func:`edsvs_opt.sweep`'s table (its ``attrs``: ``varied`` columns, ``grid`` paths, ``vary``).
    units : {'us', 'si'}
        Display units of lengths and speeds.
    title : str, optional
        Defaults to the problem's name and the sample count.

    Returns
    -------
    matplotlib.figure.Figure
    """
    grid = list(table.attrs.get("grid", []))
    varied = list(table.attrs.get("varied", []))
    reconstruction = bool(table.attrs.get("reconstruction"))
    if reconstruction:
        table = table.assign(half_width_mps=0.5 * (table["initial_speed_hi95_mps"].astype(float)
                                                   - table["initial_speed_lo95_mps"].astype(float)))
    shown = [o for o in (RECONSTRUCTION_OUTCOMES if reconstruction else OUTCOMES) if o[0] in table.columns]
    fig = Figure(figsize=(13.0, 7.0), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    against = len(grid) == 1 and len(varied) == 1
    for ax, (col, label, kind) in zip(axes, shown):
        y, unit = _scaled(table[col].to_numpy(float), kind, units)
        if against:
            x, xlabel = _parameter_axis(table, varied[0], units)
            order = np.argsort(x)
            ax.plot(x[order], y[order], "o-", color="C0", ms=4)
            if reconstruction and col == "initial_speed_mps":  # each sample's 95 % interval
                lo, _ = _scaled(table["initial_speed_lo95_mps"].to_numpy(float), kind, units)
                hi, _ = _scaled(table["initial_speed_hi95_mps"].to_numpy(float), kind, units)
                ax.fill_between(x[order], lo[order], hi[order], color="C0", alpha=0.2, label="95 % interval")
                ax.legend(loc="best", fontsize=8)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"{label} ({unit})")
        else:
            finite = y[np.isfinite(y)]
            ax.hist(finite, bins=max(5, min(40, int(np.sqrt(len(finite))) + 1)), color="C0", alpha=0.8)
            if len(finite):
                for q, ls in ((0.025, ":"), (0.5, "-"), (0.975, ":")):
                    ax.axvline(np.quantile(finite, q), color="k", ls=ls, lw=1)
            ax.set_xlabel(f"{label} ({unit})")
            ax.set_ylabel("samples")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    for ax in axes[len(shown):]:
        ax.set_visible(False)
    what = "against " + varied[0] if against else "2.5 %, median, 97.5 % marked"
    vary = ", ".join(f"{k} = {v}" for k, v in table.attrs.get("vary", {}).items())
    runs = "reconstructions" if reconstruction else "runs"
    fig.suptitle(title or f"{table.attrs.get('problem', 'sweep')}: {len(table)} {runs} ({vary}); {what}")
    return fig

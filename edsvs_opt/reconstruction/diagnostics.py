"""What a solve says about itself: the residuals per evidence channel, and in physics words why a
failed solve failed."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..layout import STATES


def channel_report(observations: list, r_ev: np.ndarray) -> dict[str, dict]:
    """Per evidence channel (:class:`~.evidence.Observation`, in the NLP's order): RMS of the normalised
    residual and of the residual in SI, its worst sample."""
    out, k = {}, 0
    for ch in observations:
        n = ch.n
        r = r_ev[k:k + n]
        k += n
        si = r * ch.sigma
        i = int(np.argmax(np.abs(r))) if n else 0
        out[ch.name] = {"n": n, "rms_sigma": float(np.sqrt(np.mean(r**2))) if n else 0.0,
                        "rms": float(np.sqrt(np.mean(si**2))) if n else 0.0, "unit": ch.unit,
                        "worst_time_s": float(ch.times[i]) if n else 0.0,
                        "worst_sigma": float(abs(r[i])) if n else 0.0}
    return out


GAP_REPORTED = 1e-4
"""A shooting gap (in units of the state's scale: 10 m, 1 rad, 5 m/s, ...) above which a failed solve
says that the motion is not yet continuous there."""

INFEASIBLE = ("Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation")


def fit_rms_sigma(channels: dict[str, dict]) -> float:
    """The RMS of every evidence residual in sigma units, over all channels (NaN without any)."""
    count = sum(c["n"] for c in channels.values())
    r2 = sum(c["rms_sigma"] ** 2 * c["n"] for c in channels.values())
    return math.sqrt(r2 / count) if count else math.nan


def failure_messages(problem: Any, tx: Any, stages: list[dict], gaps: np.ndarray, channels: dict,
                     speed_mps: float = math.nan, scale: np.ndarray | None = None) -> list[str]:
    """What went wrong, in physics words and honestly: how IPOPT stopped, how well its last iterate
    fits the evidence, and a shooting gap only where one is open (``gaps`` in units of the state
    scales, the first ``len(STATES)`` of ``scale``)."""
    last = stages[-1]
    status, eps = last["status"], last["smoothing"]
    pre, retried = last.get("approach_iterations", 0), last.get("retried_iterations", 0)
    n = last["iterations"] - pre - retried  # the exact solve's, which max_iterations limits
    after = f" (after {pre} on the projected Hessian" if pre else ""
    if retried:
        after += f" and {retried} in polishes that did not converge"
    after += ")" if pre else ""
    fit = fit_rms_sigma(channels)
    where = f"the last iterate fits the evidence to {fit:.2g} sigma RMS (initial speed {speed_mps:.2f} m/s = " \
            f"{speed_mps / 0.44704:.1f} mph, no interval)"
    if status == "Maximum_Iterations_Exceeded":
        msgs = [f"IPOPT did not settle in {n} iterations{after} at smoothing {eps:g}; {where}"]
    elif status in INFEASIBLE:
        msgs = [f"IPOPT found no motion of the model that meets the constraints ('{status}' after {n} iterations"
                f"{after} at smoothing {eps:g}); {where}"]
    else:
        msgs = [f"IPOPT stopped with '{status}' after {n} iterations{after} at smoothing {eps:g}; {where}"]
    if gaps.size and np.all(np.isfinite(gaps)):
        scaled = np.abs(gaps)
        i, k = np.unravel_index(int(np.argmax(scaled)), scaled.shape)
        if scaled[i, k] > GAP_REPORTED:
            name = STATES.fields[i]
            t = tx.node_times[k + 1]
            sx = scale[i] if scale is not None else 1.0
            cause = ("the inputs cannot join the pieces" if status in INFEASIBLE
                     else "the solver stopped before the pieces joined")
            msgs.append(f"shooting gap at t = {t:.2f} s in {name}: {gaps[i, k] * sx:.3g} (the motion is not "
                        f"continuous there: {cause})")
    elif gaps.size:
        msgs.append("the model returned NaN: a state left the model's range (check initial speed and bounds)")
    worst = max(channels.items(), key=lambda kv: kv[1]["worst_sigma"], default=None)
    if worst and worst[1]["worst_sigma"] > 5:
        name, c = worst
        msgs.append(f"observation {name} at t = {c['worst_time_s']:.2f} s is not reached: its residual is "
                    f"{c['worst_sigma']:.1f} sigma")
    return msgs

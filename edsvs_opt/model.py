"""The model's structure (what fixes the shape of the built Functions) and its parameter vector ``p``.

Everything numeric about a vehicle, its tires, the surface and the driver-input modes lives in ``p``,
so one built (and compiled) Function serves every vehicle and every sample of a sweep. What changes
the *expressions* (number of rolloff rows, load iterations, exact or smooth twin, and whether the
antilock and the sloped-road holding force can act at all) is the :class:`ModelStructure`, which is
the key of the build cache.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .errors import InputError
from .layout import WHEELS, Layout, per_wheel
from .surface import Surface
from .vehicle import Vehicle

DEFAULT_LOAD_ITERATIONS = 4
DEFAULT_CORRECTOR_ITERATIONS = 3
DEFAULT_LOAD_TOLERANCE_G = 1e-10
"""The exact model's load-loop tolerance, g: each stage's loop stops once its residual is below it."""
REST_BLEND_SPEED_PER_STEP = 30.0
"""The smooth twin's rest blend speed per second of integrator step, m/s per s (0.3 m/s at 10 ms)."""


def rest_blend_speed(dt: float) -> float:
    """Speed (m/s) below which the smooth twin comes to rest, for an integrator step ``dt`` (s).

    Near rest a rolling tire's lateral force is a stiff damper (of rate ``C_alpha / (m u)``); the
    smooth twin scales the accelerations by ``s^2 / (s^2 + v_0^2)`` (``s`` the speed including the yaw
    rate times half the wheelbase), the smooth form of EDSVS's halt at rest, and with
    ``v_0 = 30 dt`` that rate stays inside the explicit step's stability region.
    """
    return REST_BLEND_SPEED_PER_STEP * dt


@dataclass(frozen=True)
class ModelStructure:
    """What fixes the shape of the model's expressions.

    Parameters
    ----------
    rolloff_rows : int
        Rows of the slip-vs-rolloff table.
    load_iterations : int
        Iterations of the load -> force loop per right-hand-side evaluation.
    load_solver : {'newton', 'fixed_point'}
        Newton's method on the two tire-force sums (default), or plain fixed-point sweeps.
    corrector_iterations : int
        Iterations at the integrator's corrector stage, which starts from the predictor stage's
        converged force sums (a change of order dt) and so needs fewer.
    smooth : bool
        False: the exact EDSVS branches. True: the smooth twin, its width the parameter ``smoothing``.
    antilock : bool
        False leaves the antilock branch out of the expressions: exact when every ``eta_a`` is 0
        (:func:`pack_params` refuses a vehicle with antilock for such a structure).
    sloped : bool
        False leaves the holding force of braked wheels at rest out: exact on a level road, where it
        is zero (:func:`pack_params` refuses a grade or cross-slope for such a structure). The smooth
        twin never has it (``dynamics.wheel_forces``: below its rest blend speed it is frozen).
    load_tolerance_g : float
        0: every load loop runs its full iteration count (one SX expression; the smooth twin, whose
        derivatives must not jump). > 0: each loop stops as soon as its residual is at most this
        (in g), the iteration counts above being the most it runs (the step is then an MX Function
        of SX parts). The exact model's default is :data:`DEFAULT_LOAD_TOLERANCE_G`.

    :meth:`fitted` gives the leanest structure that is exact for a vehicle and a surface.
    """

    rolloff_rows: int = 5
    load_iterations: int = DEFAULT_LOAD_ITERATIONS
    smooth: bool = False
    load_solver: str = "newton"
    corrector_iterations: int = DEFAULT_CORRECTOR_ITERATIONS
    antilock: bool = True
    sloped: bool = True
    load_tolerance_g: float = 0.0

    @classmethod
    def fitted(cls, vehicle: Vehicle, surface: Surface, **kwargs: object) -> "ModelStructure":
        """The structure for ``vehicle`` on ``surface``: its rolloff rows, the antilock branch only if
        some tire has antilock, the holding force only on a sloped road; ``kwargs`` set the rest."""
        return cls(rolloff_rows=len(vehicle.rolloff.slip),
                   antilock=any(vehicle.tires[w].antilock > 0 for w in WHEELS),
                   sloped=surface.sloped, **kwargs)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        if not (isinstance(self.rolloff_rows, int) and self.rolloff_rows >= 2):
            raise InputError(f"rolloff_rows = {self.rolloff_rows!r}: expected an integer >= 2")
        if not (isinstance(self.load_iterations, int) and 1 <= self.load_iterations <= 50):
            raise InputError(f"load_iterations = {self.load_iterations!r}: expected an integer in 1..50")
        if not (isinstance(self.corrector_iterations, int) and 1 <= self.corrector_iterations <= 50):
            raise InputError(f"corrector_iterations = {self.corrector_iterations!r}: expected an integer in 1..50")
        if self.load_solver not in ("newton", "fixed_point"):
            raise InputError(f"load_solver = {self.load_solver!r}: expected 'newton' or 'fixed_point'")
        tol = self.load_tolerance_g
        if not (isinstance(tol, (int, float)) and not isinstance(tol, bool) and 0 <= tol < 1e-3):
            raise InputError(f"load_tolerance_g = {tol!r}: expected 0 (fixed iterations) or a tolerance in (0, 1e-3) g")
        if tol > 0 and (self.smooth or self.load_solver != "newton"):
            raise InputError(f"load_tolerance_g = {tol!r}: an early-stopping load loop is for the exact model with "
                             f"the Newton solver (the smooth twin's derivatives must not jump); use 0")
        for name in ("smooth", "antilock", "sloped"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} = {getattr(self, name)!r}: expected True or False")

    @property
    def key(self) -> str:
        return (f"r{self.rolloff_rows}-{self.load_solver}{self.load_iterations}c{self.corrector_iterations}-"
                f"{'smooth' if self.smooth else 'exact'}{'' if self.antilock else '-noabs'}"
                f"{'' if self.sloped else '-level'}{f'-tol{self.load_tolerance_g:g}' if self.load_tolerance_g else ''}")

    def params(self) -> Layout:
        """The parameter layout ``p`` for this structure."""
        fields: list[str] = [
            "mass_kg", "izz_kgm2", "a_m", "b_m", "h_m", "track_f_m", "track_r_m", "roll_couple_f", "ackermann",
        ]
        for w in WHEELS:
            fields += [f"c_alpha_{w}_N_per_rad", f"mu_p_{w}", f"mu_s_{w}", f"mu_slip_{w}", f"n_tires_{w}",
                       f"eta_a_{w}"]
        fields += list(per_wheel("brake_mode")) + list(per_wheel("throttle_mode"))
        fields += [f"rolloff_s_{k}" for k in range(self.rolloff_rows)]
        fields += [f"rolloff_r_{k}" for k in range(self.rolloff_rows)]
        fields += ["g1_mps2", "g2_mps2", "gn_mps2", "friction_factor", "smoothing", "rest_blend_mps"]
        return Layout("parameter", tuple(fields))


MODES = {"force": 0.0, "lockup": 1.0}
"""Driver-command modes per wheel: a force in N, or a lock-up fraction (0..1)."""


def pack_params(
    structure: ModelStructure,
    vehicle: Vehicle,
    surface: Surface,
    brake_modes: Mapping[str, str] | None = None,
    throttle_modes: Mapping[str, str] | None = None,
    smoothing: float = 0.0,
    rest_blend_mps: float = 0.0,
) -> np.ndarray:
    """The parameter vector ``p`` (SI) for a vehicle on a surface.

    Parameters
    ----------
    brake_modes, throttle_modes : mapping wheel -> 'force' | 'lockup'
        How each wheel's command is read; default 'lockup' for brakes and 'force' for throttle.
    smoothing : float
        Width of the smooth twin's blends (ignored by the exact model).
    rest_blend_mps : float
        The smooth twin's rest blend speed, m/s (see :func:`rest_blend_speed`; ignored by the exact model).
    """
    if len(vehicle.rolloff.slip) != structure.rolloff_rows:
        raise InputError(f"vehicle rolloff table has {len(vehicle.rolloff.slip)} rows, the model structure "
                         f"{structure.rolloff_rows}")
    bm = {w: "lockup" for w in WHEELS} | dict(brake_modes or {})
    tm = {w: "force" for w in WHEELS} | dict(throttle_modes or {})
    values: dict[str, float] = {
        "mass_kg": vehicle.mass_kg, "izz_kgm2": vehicle.yaw_inertia_kgm2, "a_m": vehicle.cg_to_front_axle_m,
        "b_m": vehicle.cg_to_rear_axle_m, "h_m": vehicle.cg_height_m, "track_f_m": vehicle.track_front_m,
        "track_r_m": vehicle.track_rear_m, "roll_couple_f": vehicle.roll_couple_front,
        "ackermann": vehicle.ackermann,
    }
    for w in WHEELS:
        t = vehicle.tires[w]
        values |= {f"c_alpha_{w}_N_per_rad": t.cornering_stiffness_N_per_rad, f"mu_p_{w}": t.mu_peak,
                   f"mu_s_{w}": t.mu_slide, f"mu_slip_{w}": t.slip_at_peak, f"n_tires_{w}": t.per_position,
                   f"eta_a_{w}": t.antilock}
        for name, modes in (("brake_mode", bm), ("throttle_mode", tm)):
            if modes[w] not in MODES:
                raise InputError(f"{name} for {w} = {modes[w]!r}: expected one of {', '.join(MODES)}")
            values[f"{name}_{w}"] = MODES[modes[w]]
    for k in range(structure.rolloff_rows):
        values[f"rolloff_s_{k}"] = vehicle.rolloff.slip[k]
        values[f"rolloff_r_{k}"] = vehicle.rolloff.rolloff[k]
    if not structure.antilock:
        for w in WHEELS:
            if vehicle.tires[w].antilock > 0:
                raise InputError(f"tire {w} has antilock (eta_a = {vehicle.tires[w].antilock:g}) but the model "
                                 "structure has no antilock branch: use ModelStructure.fitted(vehicle, surface)")
    g1, g2, gn = surface.gravity_components_mps2()
    if not structure.sloped and surface.sloped:
        raise InputError(f"the surface is sloped (grade {surface.grade:g}, cross-slope {surface.cross_slope:g}) but "
                         "the model structure is for a level road: use ModelStructure.fitted(vehicle, surface)")
    values |= {"g1_mps2": g1, "g2_mps2": g2, "gn_mps2": gn, "friction_factor": surface.friction_factor,
               "smoothing": smoothing, "rest_blend_mps": rest_blend_mps}
    return structure.params().pack(values)

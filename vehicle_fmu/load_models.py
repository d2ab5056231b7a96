"""The four railway load models as batches of small wheelset systems.

Every wheelset (one contact point, two wheels) is an independent linear
system of ``n_dof`` vertical DOFs z [m], positive downward from the position
of unstrained springs, in contact with the rail through a spring k_c and a
dashpot c_c on DOF ``contact_dof``.  The contact force on the rail, positive
pressing down, is::

    F = k_c·(z_c − w) + c_c·(ż_c − ẇ)          (w: rail elevation, downward)

and the wheelset obeys M z̈ + C ż + K z = g − e_c·F with g the weights.

========  ========  =============================================================
model     n_dof     per wheelset
========  ========  =============================================================
``mf``    0         constant force (M + Mp)·g/4
``mm``    1         mass (M + Mp)/4 on the linearised Hertz spring 2·k_H
``smo``   1         mass (M + Mp)/4 on 2·k and 2·c attached to the rail
``tmo``   2         (M1 + Mp)/4 on 2·k1, 2·c1 above M2/4 on 2·k_H
========  ========  =============================================================
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cars import GRAVITY_M_S2, WHEELSETS_PER_CAR, CarParameters
from .errors import VehicleParameterError

LOAD_MODELS = {
    "mf": "moving forces",
    "mm": "moving masses",
    "smo": "single-mass oscillators",
    "tmo": "two-mass oscillators",
}


@dataclass(frozen=True)
class WheelsetSystem:
    """``n`` wheelsets of one load model, as stacked arrays.

    mass_kg, damping_N_s_m, stiffness_N_m: (n, d, d); weight_N: (n, d);
    contact_stiffness_N_m, contact_damping_N_s_m, static_force_N: (n,).
    ``static_force_N`` is the full static wheelset load (M + Mp)·g/4; for
    ``mf`` (d = 0) it is the applied force itself.
    """

    model: str
    mass_kg: np.ndarray
    damping_N_s_m: np.ndarray
    stiffness_N_m: np.ndarray
    weight_N: np.ndarray
    contact_dof: int
    contact_stiffness_N_m: np.ndarray
    contact_damping_N_s_m: np.ndarray
    static_force_N: np.ndarray

    @property
    def n_wheelsets(self) -> int:
        return int(self.static_force_N.shape[0])

    @property
    def n_dof(self) -> int:
        return int(self.mass_kg.shape[1])

    @staticmethod
    def concatenate(systems) -> "WheelsetSystem":
        systems = list(systems)
        first = systems[0]
        if any(s.model != first.model for s in systems):
            raise VehicleParameterError("load model", [s.model for s in systems],
                                        "must be the same for every car of a train")
        cat = lambda name: np.concatenate([getattr(s, name) for s in systems], axis=0)
        return WheelsetSystem(
            first.model, cat("mass_kg"), cat("damping_N_s_m"), cat("stiffness_N_m"),
            cat("weight_N"), first.contact_dof, cat("contact_stiffness_N_m"),
            cat("contact_damping_N_s_m"), cat("static_force_N"))


def wheelset_system(model: str, car: CarParameters) -> WheelsetSystem:
    """The four wheelsets of ``car`` under load model ``model``."""
    if model not in LOAD_MODELS:
        raise VehicleParameterError("load model", model, f"is unknown (known: {sorted(LOAD_MODELS)})")
    n = WHEELSETS_PER_CAR
    g = GRAVITY_M_S2
    total = car.total_mass_kg / n
    static = np.full(n, total * g)

    def batch(matrix):
        return np.broadcast_to(np.asarray(matrix, dtype=float), (n,) + np.shape(matrix)).copy()

    if model == "mf":
        empty = np.zeros((n, 0, 0))
        return WheelsetSystem(model, empty, empty.copy(), empty.copy(), np.zeros((n, 0)), -1,
                              np.zeros(n), np.zeros(n), static)
    if model in ("mm", "smo"):
        if model == "mm":
            kc, cc = 2.0 * car.hertz_stiffness_N_per_m, 0.0
        else:
            kc, cc = 2.0 * car.suspension_stiffness_N_per_m, 2.0 * car.suspension_damping_N_s_per_m
        return WheelsetSystem(model, batch([[total]]), batch([[0.0]]), batch([[0.0]]),
                              batch([total * g]), 0, np.full(n, kc), np.full(n, cc), static)
    # tmo: DOF 0 sprung mass, DOF 1 unsprung mass in contact.
    m1 = (car.sprung_mass_kg + car.passenger_mass_kg) / n
    m2 = car.unsprung_mass_kg / n
    if m2 <= 0.0:
        raise VehicleParameterError(f"car {car.letter} unsprung_mass_kg", car.unsprung_mass_kg,
                                    "must be positive for the two-mass oscillator")
    coupling = np.array([[1.0, -1.0], [-1.0, 1.0]])
    k1 = 2.0 * car.primary_stiffness_N_per_m
    c1 = 2.0 * car.primary_damping_N_s_per_m
    return WheelsetSystem(
        model, batch(np.diag([m1, m2])), batch(c1 * coupling), batch(k1 * coupling),
        batch([m1 * g, m2 * g]), 1, np.full(n, 2.0 * car.hertz_stiffness_N_per_m),
        np.zeros(n), np.full(n, (m1 + m2) * g))

"""Newmark time stepping of a batch of wheelset systems, vectorised over wheelsets.

For a fixed step h every wheelset's effective matrix
A = K + a0·M + a1·C + (k_c + a1·c_c)·e_c·e_cᵀ is constant, so it is inverted
once.  A step then costs a handful of batched products.

The contact force at t + h is affine in the rail input q = k_c·w + c_c·ẇ at
t + h (rail elevation w [m] and its rate ẇ [m/s], both downward)::

    F = F_p − D·q

where F_p depends on the state at t only and D is constant.  The monolithic
solver uses this form (:meth:`VehicleModel.contact_law`) to couple all
wheelsets to the span in one solve; the FMU calls :meth:`VehicleModel.step`.
Both go through the same arithmetic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import VehicleDivergedError, VehicleInputError, VehicleParameterError
from .load_models import WheelsetSystem

DIVERGENCE_LIMIT_M = 1.0e3


@dataclass(frozen=True)
class VehicleState:
    """Wheelset DOFs z [m], ż [m/s], z̈ [m/s²], each (n_wheelsets, n_dof), downward."""

    z: np.ndarray
    zd: np.ndarray
    zdd: np.ndarray

    def copy(self) -> "VehicleState":
        return VehicleState(self.z.copy(), self.zd.copy(), self.zdd.copy())

    def as_vector(self) -> np.ndarray:
        return np.concatenate([self.z.ravel(), self.zd.ravel(), self.zdd.ravel()])

    @classmethod
    def from_vector(cls, vector: np.ndarray, shape: tuple[int, int]) -> "VehicleState":
        z, zd, zdd = (p.reshape(shape) for p in np.split(np.array(vector, dtype=float), 3))
        return cls(z, zd, zdd)


def newmark_coefficients(beta: float, gamma: float, h: float) -> tuple[float, ...]:
    """(a0, a1, a2, a3, a4, a5) of Newmark's displacement form for step h [s]."""
    for name, value in (("newmark beta", beta), ("newmark gamma", gamma), ("time_step_s", h)):
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise VehicleParameterError(name, value, "must be a positive number")
    return (1.0 / (beta * h * h), gamma / (beta * h), 1.0 / (beta * h),
            0.5 / beta - 1.0, gamma / beta - 1.0, h * (0.5 * gamma / beta - 1.0))


class VehicleModel:
    """Wheelsets of one load model, stepped with Newmark's method at step h [s]."""

    def __init__(self, system: WheelsetSystem, time_step_s: float,
                 beta: float = 0.25, gamma: float = 0.5):
        self.system = system
        self.h = float(time_step_s)
        self.gamma = float(gamma)
        self.coef = newmark_coefficients(beta, gamma, self.h)
        a0, a1 = self.coef[:2]
        s = system
        n, d = s.n_wheelsets, s.n_dof
        self.kappa = s.contact_stiffness_N_m + a1 * s.contact_damping_N_s_m
        if d == 0:
            self._A_inv = np.zeros((n, 0, 0))
            self._D = np.zeros(n)
            return
        e = np.zeros(d)
        e[s.contact_dof] = 1.0
        self._e = e
        A = s.stiffness_N_m + a0 * s.mass_kg + a1 * s.damping_N_s_m \
            + self.kappa[:, None, None] * np.outer(e, e)[None]
        self._A_inv = np.linalg.inv(A)
        # D = 1 − κ·(A⁻¹)_cc : how much of the rail input the wheelset "gives back".
        self._D = 1.0 - self.kappa * self._A_inv[:, s.contact_dof, s.contact_dof]
        # Static flexibility on rigid ground: (K + k_c e eᵀ)⁻¹.
        self._K_static_inv = np.linalg.inv(
            s.stiffness_N_m + s.contact_stiffness_N_m[:, None, None] * np.outer(e, e)[None])

    @property
    def n_wheelsets(self) -> int:
        return self.system.n_wheelsets

    def static_state(self, rail_w_m: np.ndarray | float = 0.0) -> VehicleState:
        """Static equilibrium on rigid ground whose rail lies at ``rail_w_m`` [m] (downward)."""
        s = self.system
        n, d = s.n_wheelsets, s.n_dof
        if d == 0:
            empty = np.zeros((n, 0))
            return VehicleState(empty, empty.copy(), empty.copy())
        w = np.broadcast_to(np.asarray(rail_w_m, dtype=float), (n,))
        load = s.weight_N + (s.contact_stiffness_N_m * w)[:, None] * self._e[None, :]
        z = np.einsum("nij,nj->ni", self._K_static_inv, load)
        return VehicleState(z, np.zeros_like(z), np.zeros_like(z))

    def contact_law(self, state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
        """(F_p, D) such that the contact force at t + h is F = F_p − D·q, q = k_c·w + c_c·ẇ."""
        s = self.system
        if s.n_dof == 0:
            return s.static_force_N.copy(), self._D
        z_p = self._predict(state, np.zeros(s.n_wheelsets))
        j = s.contact_dof
        zd_hist = self._velocity_history(state)[:, j]
        F_p = self.kappa * z_p[:, j] - s.contact_damping_N_s_m * zd_hist
        return F_p, self._D

    def step(self, state: VehicleState, rail_w_m: np.ndarray, rail_v_m_s: np.ndarray,
             time_s: float = math.nan) -> tuple[VehicleState, np.ndarray]:
        """Advance one step with the rail elevation and rate at t + h.

        Returns the new state and the contact forces at t + h [N, pressing down].
        ``time_s`` only labels errors.
        """
        s = self.system
        w = np.asarray(rail_w_m, dtype=float)
        wd = np.asarray(rail_v_m_s, dtype=float)
        _check_finite("rail displacement w [m]", w)
        _check_finite("rail velocity v [m/s]", wd)
        if s.n_dof == 0:
            return state, s.static_force_N.copy()
        q = s.contact_stiffness_N_m * w + s.contact_damping_N_s_m * wd
        z_new = self._predict(state, q)
        peak = float(np.max(np.abs(z_new), initial=0.0))
        if not math.isfinite(peak) or peak > DIVERGENCE_LIMIT_M:
            raise VehicleDivergedError(time_s, "max |z| [m]", peak)
        new = self.complete_step(state, z_new)
        j = s.contact_dof
        F = s.contact_stiffness_N_m * (new.z[:, j] - w) + s.contact_damping_N_s_m * (new.zd[:, j] - wd)
        return new, F

    def step_with_contact_input(self, state: VehicleState, q: np.ndarray) -> VehicleState:
        """Advance one step given q = k_c·w + c_c·ẇ at t + h (monolithic solver)."""
        if self.system.n_dof == 0:
            return state
        return self.complete_step(state, self._predict(state, q))

    def complete_step(self, state: VehicleState, z_new: np.ndarray) -> VehicleState:
        a0, _, a2, a3, _, _ = self.coef
        zdd = a0 * (z_new - state.z) - a2 * state.zd - a3 * state.zdd
        zd = state.zd + self.h * ((1.0 - self.gamma) * state.zdd + self.gamma * zdd)
        return VehicleState(z_new, zd, zdd)

    # -- internals --------------------------------------------------------
    def _velocity_history(self, state: VehicleState) -> np.ndarray:
        """a1·z + a4·ż + a5·z̈ at t, so that ż(t + h) = a1·z(t + h) − this."""
        _, a1, _, _, a4, a5 = self.coef
        return a1 * state.z + a4 * state.zd + a5 * state.zdd

    def _predict(self, state: VehicleState, q: np.ndarray) -> np.ndarray:
        a0, _, a2, a3, _, _ = self.coef
        s = self.system
        hist_v = self._velocity_history(state)
        rhs = (np.einsum("nij,nj->ni", s.mass_kg, a0 * state.z + a2 * state.zd + a3 * state.zdd)
               + np.einsum("nij,nj->ni", s.damping_N_s_m, hist_v) + s.weight_N)
        j = s.contact_dof
        rhs[:, j] += s.contact_damping_N_s_m * hist_v[:, j] + q
        return np.einsum("nij,nj->ni", self._A_inv, rhs)


def _check_finite(name: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values)):
        bad = np.asarray(values)[~np.isfinite(values)].ravel()[0]
        raise VehicleInputError(name, float(bad), "is not finite")

"""Monolithic reference: span and every wheelset integrated as one system.

Each step solves the Newmark equations of bridge and vehicles at t + h
together.  The vehicles' contact forces are affine in their rail input,
F_i = F_p,i − D_i·q_i (see :mod:`vehicle_fmu.model`), and the rail input of a
wheelset on the span is affine in the new bridge displacement,
q_i = g_iᵀu + q0_i, so the coupled bridge equation is the factorised
effective matrix plus a rank-n_on update::

    (K_eff + B·diag(D)·Gᵀ) u = y_rhs

solved with the Woodbury identity from the factor made once: n_on + 1
banded solves and an n_on × n_on dense solve per step (n_on: wheelsets on
the span).  The bridge and vehicle steps themselves are the very functions
the FMUs call, so a converged co-simulation must reproduce this solution.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from bridge_fmu import BridgeModel
from bridge_fmu.errors import BridgeError
from vehicle_fmu import VehicleModel, wheelset_system
from vehicle_fmu.load_models import WheelsetSystem
from vehicle_fmu.errors import VehicleError

from .errors import SimulationError
from .progress import progress_bar
from .results import SimulationResult
from .scenario import Scenario

log = logging.getLogger(__name__)

DOF_NAMES = {"mf": (), "mm": ("mass",), "smo": ("mass",), "tmo": ("sprung", "unsprung")}


def train_wheelsets(scenario: Scenario) -> WheelsetSystem:
    """All wheelsets of the scenario's train under its load model, leading first."""
    return WheelsetSystem.concatenate(wheelset_system(scenario.model, car)
                                      for car in scenario.train.cars)


def build_models(scenario: Scenario, profile=None) -> tuple[BridgeModel, VehicleModel]:
    bridge = BridgeModel(scenario.bridge, scenario.time_step_s, scenario.newmark, profile)
    vehicle = VehicleModel(train_wheelsets(scenario), scenario.time_step_s,
                           scenario.newmark.beta, scenario.newmark.gamma)
    return bridge, vehicle


class MonolithicSolver:
    """Steps a scenario's bridge and train as one system; see the module docstring."""

    def __init__(self, scenario: Scenario, profile=None):
        self.scenario = scenario
        self.bridge, self.vehicle = build_models(scenario, profile)
        s = self.vehicle.system
        self._kc, self._cc = s.contact_stiffness_N_m, s.contact_damping_N_s_m

    def coupled_step(self, bstate, vstate, x, speed, time_s):
        """One monolithic Newmark step to time ``time_s``; axles at ``x`` [m] then."""
        br, ve = self.bridge, self.vehicle
        a1 = br.coef[1]
        F_p, D = ve.contact_law(vstate)
        rhs = br.history_rhs(bstate)
        prof = br.profile
        r, dr = prof.elevation_m(x), prof.slope(x)
        on = (x >= 0.0) & (x <= br.params.span_m) & (D != 0.0)
        # Rail input of wheelsets off the span (rigid ground) or rigidly loading (D = 0).
        q_known = self._kc * r + self._cc * speed * dr
        F_off = F_p - D * q_known
        f = br.load_vector(x[~on], F_off[~on])
        if np.any(on):
            dofs, n, dn, _ = br.mesh.interpolation(x[on])
            kc, cc, Don = self._kc[on], self._cc[on], D[on]
            hist = br.velocity_history(bstate)
            q0 = kc * r[on] + cc * (speed * dr[on] - (n * hist[dofs]).sum(axis=1))
            m = int(on.sum())
            B = np.zeros((br.n_dofs, m))
            G = np.zeros((br.n_dofs, m))
            cols = np.repeat(np.arange(m), 4)
            np.add.at(B, (dofs.ravel(), cols), n.ravel())
            np.add.at(G, (dofs.ravel(), cols),
                      ((kc + a1 * cc)[:, None] * n + (cc * speed)[:, None] * dn).ravel())
            y = br.solve(rhs + f + B @ (F_p[on] - Don * q0))
            Z = br.solve(B)
            small = np.eye(m) + Don[:, None] * (G.T @ Z)
            X = np.linalg.solve(small, Don * (G.T @ y))
            u_new = y - Z @ X
        else:
            u_new = br.solve(rhs + f)
        bnew = br.complete_step(bstate, u_new, time_s)
        rail = br.rail_response(bnew, x, speed)
        vnew, F = ve.step(vstate, rail.w_m, rail.v_m_s, time_s)
        return bnew, vnew, F, rail


def run_monolithic(scenario: Scenario, profile=None, progress: bool | None = None
                   ) -> SimulationResult:
    """Integrate one passage; returns the recorded time histories.

    Columns: time_s, displacement_m, acceleration_m_s2, velocity_m_s (sensor,
    downward), F_axleNN_N (contact force, pressing down), w_axleNN_m (rail
    elevation under the axle, downward) and, per vehicle DOF,
    z_<dof>_axleNN_m and a_<dof>_axleNN_m_s2 (downward, z from unstrained
    springs).
    """
    solver = MonolithicSolver(scenario, profile)
    br, ve = solver.bridge, solver.vehicle
    n_steps, h = scenario.n_steps, scenario.time_step_s
    n_ax = ve.n_wheelsets
    speed = scenario.speed_m_s
    times = np.arange(n_steps + 1) * h
    positions = scenario.axle_positions_m(times)
    rec = _Recorder(scenario, n_steps + 1, n_ax)
    bstate = br.initial_state()
    rail0 = br.rail_response(bstate, positions[0], speed)
    vstate = ve.static_state(rail0.w_m)
    rec.store(0, br, bstate, vstate, _static_force(ve, vstate, rail0), rail0.w_m)
    start = time.perf_counter()
    last = 0
    try:
        for n in progress_bar(range(n_steps), enabled=progress, desc=scenario.describe()):
            bstate, vstate, F, rail = solver.coupled_step(
                bstate, vstate, positions[n + 1], speed, times[n + 1])
            rec.store(n + 1, br, bstate, vstate, F, rail.w_m)
            last = n + 1
    except (BridgeError, VehicleError, SimulationError) as exc:
        partial = rec.result(last + 1, complete=False, wall_time_s=time.perf_counter() - start)
        raise SimulationError(f"{scenario.describe()}: {exc}", partial) from exc
    return rec.result(n_steps + 1, complete=True, wall_time_s=time.perf_counter() - start)


def _static_force(vehicle: VehicleModel, state, rail) -> np.ndarray:
    s = vehicle.system
    if s.n_dof == 0:
        return s.static_force_N.copy()
    j = s.contact_dof
    return s.contact_stiffness_N_m * (state.z[:, j] - rail.w_m)


class _Recorder:
    """Preallocated arrays for one run."""

    def __init__(self, scenario: Scenario, n_rows: int, n_axles: int):
        self.scenario = scenario
        self.dof_names = DOF_NAMES[scenario.model]
        self.sensor = np.zeros((n_rows, 3))
        self.F = np.zeros((n_rows, n_axles))
        self.w = np.zeros((n_rows, n_axles))
        self.z = np.zeros((n_rows, n_axles, len(self.dof_names)))
        self.a = np.zeros_like(self.z)
        self.h = scenario.time_step_s

    def store(self, row, bridge, bstate, vstate, F, w):
        self.sensor[row] = bridge.sensor(bstate)
        self.F[row] = F
        self.w[row] = w
        self.z[row] = vstate.z
        self.a[row] = vstate.zdd

    def result(self, n_rows: int, complete: bool, **meta) -> SimulationResult:
        sc = self.scenario
        cols = {"time_s": np.arange(n_rows) * self.h,
                "displacement_m": self.sensor[:n_rows, 0],
                "acceleration_m_s2": self.sensor[:n_rows, 2],
                "velocity_m_s": self.sensor[:n_rows, 1]}
        for i in range(self.F.shape[1]):
            cols[f"F_axle{i + 1:02d}_N"] = self.F[:n_rows, i]
        for i in range(self.F.shape[1]):
            cols[f"w_axle{i + 1:02d}_m"] = self.w[:n_rows, i]
        for j, dof in enumerate(self.dof_names):
            for i in range(self.F.shape[1]):
                cols[f"z_{dof}_axle{i + 1:02d}_m"] = self.z[:n_rows, i, j]
                cols[f"a_{dof}_axle{i + 1:02d}_m_s2"] = self.a[:n_rows, i, j]
        metadata = dict(solver="monolithic", scenario=sc.describe(), bridge=sc.bridge.name,
                        composition=sc.train.composition, model=sc.model,
                        speed_kmh=sc.speed_kmh, time_step_s=sc.time_step_s,
                        sensor_x_m=sc.bridge.sensor_position_m,
                        entry_time_s=sc.entry_time_s, exit_time_s=sc.exit_time_s,
                        sign_convention="vertical displacement and acceleration positive downward",
                        **meta)
        return SimulationResult(cols, metadata, complete)

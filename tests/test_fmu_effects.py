"""Sim-to-real effects as FMU parameters: the same physics as the monolithic solver.

Track effects (entry step, dipped joint, random irregularity) are parameters
of Bridge.fmu; payload and a wheel flat are parameters of the car FMUs.  A
converged implicit coupling of the FMUs with all of them switched on must
reproduce the monolithic solver given the same rail profile, payload and
wheel flat through its own Python interface.  The single-mass oscillator is
used because a plain Gauss-Seidel fixed point (this test's own loop)
converges on its soft contact; the master's accelerated schemes are tested
elsewhere.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bridge_fmu.irregularities import EntryStep, RailJoint, RandomIrregularity
from bridge_fmu.track import CompositeProfile
from master.reference.monolithic import run_monolithic
from master.scenario import scenario_from_presets
from vehicle_fmu import Train
from vehicle_fmu.wheels import WheelFlat

pytestmark = pytest.mark.integration

H = 0.004
PORTS = range(1, 5)
TRACK = dict(entry_step_height_m=0.003, entry_step_x_m=-0.1, entry_step_ramp_m=0.4,
             rail_joint_x_m=4.0, rail_joint_depth_m=0.002,
             track_irregularity_rms_m=0.001, track_irregularity_seed=7,
             track_irregularity_x_start_m=-15.0, track_irregularity_x_end_m=30.0)
PAYLOAD_KG = 6000.0
FLAT = dict(wheel_flat_depth_m=2e-4, wheel_flat_wheelset=2, wheel_flat_phase_m=0.4)


def _cosimulate(built_fmus, open_fmu, scenario, n_steps):
    car = scenario.train.cars[0]
    bridge = open_fmu(built_fmus / "Bridge.fmu", "bridge")
    vehicle = open_fmu(built_fmus / "SingleMassOscillator.fmu", "car1")
    x_front = float(scenario.axle_positions_m(0.0)[0] + car.axle_offsets_m[0])
    rail_names = [f"contact[{j}].{q}" for j in PORTS for q in "wv"]
    car_names = [f"contact[{j}].{q}" for j in PORTS for q in "xF"]
    for fmu in (bridge, vehicle):
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
    bridge.set_values(dict(n_contacts=4, **TRACK))
    vehicle.set_values(dict(front_x0_m=x_front, speed_m_s=scenario.speed_m_s,
                            payload_mass_kg=PAYLOAD_KG, **FLAT))
    # initial exchange: the car starts in equilibrium on the (irregular) rail under it
    for _ in range(2):
        bridge.set_values(dict(zip(car_names, vehicle.get(*car_names))))
        vehicle.set_values(dict(zip(rail_names, bridge.get(*rail_names))))
    for fmu in (bridge, vehicle):
        fmu.slave.exitInitializationMode()
    rail = bridge.get(*rail_names)
    displacement, forces = [bridge.get("midspan.w")[0]], []
    for k in range(n_steps):
        saved = bridge.slave.getFMUstate(), vehicle.slave.getFMUstate()
        for _ in range(80):
            vehicle.set_values(dict(zip(rail_names, rail)))
            vehicle.slave.doStep(k * H, H)
            x_and_F = vehicle.get(*car_names)
            bridge.set_values(dict(zip(car_names, x_and_F)))
            bridge.slave.doStep(k * H, H)
            new = bridge.get(*rail_names)
            change = np.max(np.abs(np.subtract(new, rail)))
            rail = new
            if change <= 1e-12 * max(np.max(np.abs(new)), 1e-9):
                break
            bridge.slave.setFMUstate(saved[0])
            vehicle.slave.setFMUstate(saved[1])
        else:
            raise AssertionError(f"no convergence at step {k}")
        for fmu, state in zip((bridge, vehicle), saved):
            fmu.slave.freeFMUstate(state)
        displacement.append(bridge.get("midspan.w")[0])
        forces.append(x_and_F[1::2])
    assert bridge.errors() == [] and vehicle.errors() == []
    return np.array(displacement), np.array(forces)


def test_effect_parameters_match_the_monolithic_solver(built_fmus, open_fmu):
    base = scenario_from_presets("KO30", "R", 26.0, "smo", approach_m=0.5, free_vibration_s=0.0)
    # the car FMU sees the vehicle-side effects; the scenario gets the same through Python
    car = base.train.cars[0].with_payload(PAYLOAD_KG)
    scenario = replace(base, train=Train((car,)))
    n_steps = 320
    w_fmu, F_fmu = _cosimulate(built_fmus, open_fmu, base, n_steps)
    profile = CompositeProfile((
        EntryStep(TRACK["entry_step_height_m"], TRACK["entry_step_x_m"],
                  TRACK["entry_step_ramp_m"]),
        RailJoint(TRACK["rail_joint_x_m"], TRACK["rail_joint_depth_m"], 1.0),
        RandomIrregularity(TRACK["track_irregularity_rms_m"], -15.0, 30.0, seed=7)))
    flat = WheelFlat(FLAT["wheel_flat_depth_m"], car.wheel_radius_m, 1, 4,
                     first_contact_m=FLAT["wheel_flat_phase_m"])
    ref = run_monolithic(scenario, profile=profile, wheel_profile=flat, progress=False)
    plain = run_monolithic(scenario, progress=False)
    w_ref = ref.displacement_m[:n_steps + 1]
    F_ref = np.stack([ref[f"F_axle{j:02d}_N"][1:n_steps + 1] for j in PORTS], axis=1)
    F_plain = np.stack([plain[f"F_axle{j:02d}_N"][1:n_steps + 1] for j in PORTS], axis=1)
    # the effects matter (so the comparison below can fail) ...
    assert np.max(np.abs(F_ref - F_plain)) > 0.05 * np.max(np.abs(F_plain))
    # ... and the FMUs reproduce them
    assert np.max(np.abs(w_fmu - w_ref)) <= 1e-9 * np.max(np.abs(w_ref))
    assert np.max(np.abs(F_fmu - F_ref)) <= 1e-9 * np.max(np.abs(F_ref))


@pytest.mark.parametrize("fmu_name, values, needle", [
    ("Bridge.fmu", {"rail_joint_depth_m": 0.002, "rail_joint_x_m": 45.0}, "rail_joint_x_m"),
    ("Bridge.fmu", {"track_irregularity_rms_m": -0.001}, "rms_m"),
    ("Bridge.fmu", {"entry_step_height_m": 0.002, "entry_step_x_m": float("inf")},
     "entry_step_x_m"),
    ("Bridge.fmu", {"track_profile_n": 300}, "track_profile_n"),
    ("Bridge.fmu", {"track_profile_n": 4, "track_profile_spacing_m": -0.5},
     "track_profile_spacing_m"),
    ("Bridge.fmu", {"track_profile_n": 4, "track_profile_coefficient[3]": float("nan")},
     "track_profile_coefficient[3]"),
    ("TwoMassOscillator.fmu", {"wheel_flat_depth_m": 0.001, "wheel_flat_wheelset": 5},
     "wheel_flat_wheelset"),
    ("TwoMassOscillator.fmu", {"payload_mass_kg": -1e5}, "payload"),
])
def test_invalid_effect_parameters_are_refused(built_fmus, open_fmu, fmu_name, values, needle):
    fmu = open_fmu(built_fmus / fmu_name, "x")
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set_values(values)
    with pytest.raises(Exception):
        fmu.slave.exitInitializationMode()
    assert any(needle in text for text in fmu.errors())

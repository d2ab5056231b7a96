"""The co-simulation master on the real FMUs (fmpy), loaded through the scenario's SSP."""
from __future__ import annotations

import math
import re
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from master.cosim.run import run_cosim, run_ssp
from master.cosim.errors import ComponentError, SystemDescriptionError
from master.reference.monolithic import run_monolithic
from master.scenario import scenario_from_presets
from master.cosim.ssp import write_ssp

pytestmark = pytest.mark.integration


def short(bridge="Radunia", composition="R", model="tmo", free_vibration_s=0.2, speed_kmh=None,
          **kw):
    """A short passage: one car, 1 m approach, short free vibration, the preset's step."""
    speed = speed_kmh or (26.0 if bridge == "KO30" else 49.0)
    sc = scenario_from_presets(bridge, composition, speed, model, **kw)
    return replace(sc, free_vibration_s=free_vibration_s, approach_m=1.0)


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("model", ["mf", "mm", "smo", "tmo"])
def test_iqn_ils_on_fmus_matches_monolithic(built_fmus, model):
    sc = short(model=model)
    ref = run_monolithic(sc, progress=False)
    res = run_cosim(sc, coupling="iqn-ils", fmu_dir=built_fmus, progress=False,
                    record_vehicles=True)
    assert res.complete
    assert rel_l2(res.displacement_m, ref.displacement_m) < 1e-6
    assert rel_l2(res.acceleration_m_s2, ref.acceleration_m_s2) < 1e-6
    for col in ref.columns:
        if col.startswith(("F_axle", "w_axle", "z_", "a_")):
            assert col in res.columns
            scale = max(np.linalg.norm(ref[col]), 1e-12)
            assert np.linalg.norm(res[col] - ref[col]) / scale < 1e-6, col


@pytest.mark.parametrize("coupling", ["aitken", "newton"])
def test_other_implicit_couplings_on_fmus(built_fmus, coupling):
    sc = short(bridge="KO30", model="tmo", speed_kmh=60.0, free_vibration_s=0.1)
    ref = run_monolithic(sc, progress=False)
    res = run_cosim(sc, coupling=coupling, fmu_dir=built_fmus, progress=False)
    assert rel_l2(res.displacement_m, ref.displacement_m) < 1e-6
    assert rel_l2(res.acceleration_m_s2, ref.acceleration_m_s2) < 1e-6


@pytest.mark.parametrize("coupling", ["aitken", "iqn-ils", "newton"])
def test_moving_force_one_iteration_on_fmus(built_fmus, coupling):
    res = run_cosim(short(model="mf", composition="RS"), coupling=coupling, fmu_dir=built_fmus,
                    progress=False)
    assert np.all(res["coupling_iterations"][2:] == 1)


def test_explicit_first_order_on_fmus(built_fmus):
    sc = short(model="smo")
    errs = []
    for h in (sc.time_step_s, sc.time_step_s / 2):
        s = sc.with_time_step(h)
        ref = run_monolithic(s, progress=False)
        res = run_cosim(s, coupling="jacobi", fmu_dir=built_fmus, progress=False)
        errs.append(rel_l2(res.displacement_m, ref.displacement_m))
    assert errs[0] > 1e-5 and math.log2(errs[0] / errs[1]) > 0.9


def test_diverging_fmu_stops_run_with_partial_csv(built_fmus, tmp_path):
    """Explicit Gauss–Seidel of the two-mass model blows up; the car FMU reports it."""
    sc = short(model="tmo", free_vibration_s=1.0)
    with pytest.raises(ComponentError) as info:
        run_cosim(sc, coupling="gauss-seidel", fmu_dir=built_fmus, progress=False)
    exc = info.value
    assert exc.function == "fmi2DoStep" and exc.status == "error"
    assert exc.component in ("car1", "bridge") and "diverged" in str(exc)
    assert exc.time_s > 0
    from master.cosim.fmu_component import _MESSAGES
    assert not _MESSAGES  # every instance was freed (each unregisters its logger buffer)
    path = exc.partial.write_csv(tmp_path / "gs.csv")
    assert path.name == "gs.partial.csv"
    head = path.read_text().splitlines()[0]
    assert head.startswith("time_s,displacement_m,acceleration_m_s2")


def test_run_ssp_package(built_fmus, tmp_path):
    sc = short(model="smo")
    ssp = write_ssp(sc, tmp_path / "s.ssp", built_fmus)
    ref = run_cosim(sc, coupling="iqn-ils", fmu_dir=built_fmus, progress=False)
    res = run_ssp(ssp, coupling="iqn-ils", step_s=sc.time_step_s,
                  stop_time_s=sc.n_steps * sc.time_step_s)
    np.testing.assert_allclose(res.displacement_m, ref.displacement_m, rtol=0, atol=1e-15)


def _unpacked(ssp, folder):
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(folder)
    return folder / "SystemStructure.ssd"


def test_mismatched_unit_in_ssd_is_refused(built_fmus, tmp_path):
    sc = short(model="mf")
    ssd = _unpacked(write_ssp(sc, tmp_path / "s.ssp", built_fmus), tmp_path / "pkg")
    text, count = re.subn(r'(<ssd:Connector name="contact\[1\]\.F" kind="input">\s*<ssc:Real)',
                          r'\1 unit="kN"', ssd.read_text(), count=1)
    assert count == 1
    ssd.write_text(text)
    with pytest.raises(SystemDescriptionError, match="mismatched units") as info:
        run_ssp(tmp_path / "pkg", step_s=sc.time_step_s, stop_time_s=0.1)
    assert "bridge.contact[1].F" in str(info.value) and "kN" in str(info.value)


def test_missing_connection_in_ssd_is_refused(built_fmus, tmp_path):
    sc = short(model="mf")
    ssd = _unpacked(write_ssp(sc, tmp_path / "s.ssp", built_fmus), tmp_path / "pkg")
    lines = [l for l in ssd.read_text().splitlines()
             if 'endConnector="contact[2].w"' not in l]
    ssd.write_text("\n".join(lines))
    with pytest.raises(SystemDescriptionError, match="missing connection") as info:
        run_ssp(tmp_path / "pkg", step_s=sc.time_step_s, stop_time_s=0.1)
    assert "car1.contact[2].w" in str(info.value)


def test_track_effect_parameters_reach_the_bridge_fmu(built_fmus):
    """run_cosim's fmu_parameters build the same rail as the monolithic solver's profile."""
    from bridge_fmu.irregularities import BSplineProfile, EntryStep, RailJoint
    from bridge_fmu.track import CompositeProfile
    from master.diagnosis.effects import bridge_fmu_parameters
    sc = short()
    spline = BSplineProfile(-3.0, 0.5, 4e-4 * np.sin(np.arange(30)))   # an identified rail
    # an entry step whose ramp starts on the approach (entry_step_x_m ≠ 0)
    profile = CompositeProfile([EntryStep(0.003, -0.12, 0.4), RailJoint(4.0, 0.002), spline])
    smooth = run_monolithic(sc, progress=False)
    ref = run_monolithic(sc, profile=profile, progress=False)
    assert rel_l2(smooth.acceleration_m_s2, ref.acceleration_m_s2) > 0.1   # the effect matters
    res = run_cosim(sc, coupling="iqn-ils", fmu_dir=built_fmus, progress=False,
                    fmu_parameters={"bridge": bridge_fmu_parameters(profile)})
    assert rel_l2(res.displacement_m, ref.displacement_m) < 1e-6
    assert rel_l2(res.acceleration_m_s2, ref.acceleration_m_s2) < 1e-6


def test_unknown_fmu_parameter_is_refused_by_name(built_fmus):
    from master.errors import ScenarioError
    with pytest.raises(ScenarioError, match="entry_step_hieght_m"):
        run_cosim(short(), fmu_dir=built_fmus, progress=False,
                  fmu_parameters={"bridge": {"entry_step_hieght_m": 0.003}})
    with pytest.raises(ScenarioError, match="car9"):
        run_cosim(short(), fmu_dir=built_fmus, progress=False,
                  fmu_parameters={"car9": {"payload_mass_kg": 0.0}})


@pytest.mark.parametrize("composition, payload_kg", [("R", 0.0), ("S", 6000.0)])
def test_wheel_flat_flight_path_reaches_the_car_fmu(built_fmus, composition, payload_kg):
    """A flat on the second wheelset, as the diagnosis's linear model sees it (flight path),
    on a trailer and on a (heavier) motor car with payload (carried into the car FMU's
    parameters by the SSP): the flat's free fall depends on the car's whole mass."""
    from master.diagnosis.effects import car_fmu_parameters
    from master.diagnosis.effects import with_payload
    from vehicle_fmu.wheels import FlatFlightPath, free_fall_acceleration_m_s2
    sc = short(composition=composition)
    sc = replace(sc, train=with_payload(sc.train, payload_kg))
    car = sc.train.cars[0]
    flat = dict(depth_m=5e-4, wheelset=1, phase_m=0.3, path="flight")
    path = FlatFlightPath(5e-4, car.wheel_radius_m, 1, 4, 0.3, sc.speed_m_s,
                          free_fall_acceleration_m_s2(car, sc.model))
    smooth = run_monolithic(sc, progress=False)
    ref = run_monolithic(sc, wheel_profile=path, progress=False)
    assert rel_l2(smooth.acceleration_m_s2, ref.acceleration_m_s2) > 0.01   # the flat matters
    params = car_fmu_parameters(flat, 0)
    assert params == {"car1": {"wheel_flat_depth_m": 5e-4, "wheel_flat_wheelset": 2,
                               "wheel_flat_phase_m": 0.3, "wheel_flat_flight_path": True}}
    res = run_cosim(sc, coupling="iqn-ils", fmu_dir=built_fmus, progress=False,
                    fmu_parameters=params)
    assert rel_l2(res.displacement_m, ref.displacement_m) < 1e-6
    assert rel_l2(res.acceleration_m_s2, ref.acceleration_m_s2) < 1e-6


def test_bench_cosim_table_states_speed_with_accuracy(built_fmus):
    from master.studies.bench_cosim import BENCH_ALGORITHMS, bench_cosim
    sc = short(model="smo", free_vibration_s=0.05)
    table = bench_cosim(fmu_dir=built_fmus, scenario=sc, repeat=1)
    lines = table.splitlines()
    assert "best of 1" in lines[0] and "disp err" in lines[1] and "acc err" in lines[1]
    rows = {line[:30].strip(): line[30:].split() for line in lines[3:]}
    for name, extrapolation, rel_tol in BENCH_ALGORITHMS:
        label = f"{name} ({extrapolation}" + (f", tol {rel_tol:g})" if rel_tol else ")")
        assert label in rows, label
        if rel_tol is not None and rel_tol <= 1e-8:   # implicit: the accuracy target
            disp, acc = float(rows[label][-2]), float(rows[label][-1])
            assert disp < 1e-6 and acc < 1e-6, (label, disp, acc)
    with pytest.raises(ValueError, match="repeat"):
        bench_cosim(fmu_dir=built_fmus, scenario=sc, repeat=0)

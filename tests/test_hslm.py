"""HSLM-A trains (EN 1991-2 Annex E) and the design-train sweep (``sweep --trains``).

The standard's numbers are written here independently of vehicle_fmu.hslm:
Table E.1 (N intermediate coaches, coach length D, bogie axle spacing d,
point force P) and what Figure E.1 makes of them, counted by hand: 2 power
cars of 4 axles, 2 end-coach bogies and N + 1 articulated bogies of 2 axles;
first-to-last axle 2 × (3 + 11 + 3 + 3.525/2) m + (N + 2)·D.
"""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from master.analysis import lowpass, window_mask
from master.cli import main
from master.errors import ScenarioError
from master.reference.monolithic import run_monolithic
from master.studies.design_trains import (DesignRun, design_report, design_speeds_kmh,
                                          en_damping_percent, execute_design_run, expand_trains)
from master.studies.sweep import SweepRun, execute_run, resonance_speeds_kmh
from vehicle_fmu import Train
from vehicle_fmu.errors import VehicleParameterError

# name: (axles, first-to-last axle [m], axle load [N], D [m], d [m])
STANDARD = {
    "HSLM-A1": (50, 397.525, 170e3, 18.0, 2.0),
    "HSLM-A2": (48, 398.525, 200e3, 19.0, 3.5),
    "HSLM-A3": (46, 397.525, 180e3, 20.0, 2.0),
    "HSLM-A4": (44, 394.525, 190e3, 21.0, 3.0),
    "HSLM-A5": (42, 389.525, 170e3, 22.0, 2.0),
    "HSLM-A6": (40, 382.525, 180e3, 23.0, 2.0),
    "HSLM-A7": (40, 397.525, 190e3, 24.0, 2.0),
    "HSLM-A8": (38, 387.525, 190e3, 25.0, 2.5),
    "HSLM-A9": (36, 375.525, 210e3, 26.0, 2.0),
    "HSLM-A10": (36, 388.525, 210e3, 27.0, 2.0),
}


@pytest.mark.parametrize("name", sorted(STANDARD))
def test_hslm_geometry_and_loads_are_the_standards(name):
    n_axles, length, load, D, d = STANDARD[name]
    train = Train.from_composition(name)
    x = train.axle_offsets_m()
    assert train.composition == name and len(x) == n_axles
    assert train.axle_base_m() == pytest.approx(length, abs=1e-9)
    np.testing.assert_array_equal(train.static_axle_loads_N(), np.full(n_axles, load))
    gaps = np.diff(x)
    np.testing.assert_allclose(gaps[:5], [3.0, 11.0, 3.0, 3.525, d], atol=1e-12)  # power car, end coach
    np.testing.assert_allclose(gaps[-5:], [d, 3.525, 3.0, 11.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(x[-1] - x[::-1], x, atol=1e-9)          # symmetric train
    jacobs = x[6:-6].reshape(-1, 2)                                    # articulated bogies
    np.testing.assert_allclose(jacobs[:, 1] - jacobs[:, 0], d, atol=1e-12)
    np.testing.assert_allclose(np.diff(jacobs.mean(axis=1)), D, atol=1e-9)
    assert train.regular_length_m == D


def test_hslm_names_and_errors():
    assert expand_trains("HSLM") == list(STANDARD)
    assert expand_trains("hslm-a2, RSR,HSLM-A2") == ["HSLM-A2", "RSR"]
    assert Train.from_composition("hslm-a2").composition == "HSLM-A2"
    with pytest.raises(VehicleParameterError, match="HSLM-A11"):
        from vehicle_fmu.hslm import hslm_a
        hslm_a("HSLM-A11")
    with pytest.raises(ScenarioError, match="names no train"):
        expand_trains(" , ")


def test_en_damping_lower_bounds_of_table_6_6():
    assert en_damping_percent("steel", 10.0) == pytest.approx(0.5 + 0.125 * 10.0)
    assert en_damping_percent("composite", 25.0) == 0.5
    assert en_damping_percent("prestressed", 5.0) == pytest.approx(1.0 + 0.07 * 15.0)
    assert en_damping_percent("reinforced", 20.0) == 1.5
    assert en_damping_percent("filler", 12.0) == pytest.approx(1.5 + 0.07 * 8.0)
    with pytest.raises(ScenarioError, match="'timber'"):
        en_damping_percent("timber", 10.0)
    sc = DesignRun("Radunia", "HSLM-A1", 200.0, "reinforced").scenario()
    zeta = (1.5 + 0.07 * (20.0 - 10.24)) / 100.0
    assert sc.bridge.damping_ratio == pytest.approx(zeta)
    # stiffness-proportional damping b = ζ/(π f1) at the FE f1: the first mode gets ζ
    from bridge_fmu import BridgeModel
    f1 = BridgeModel(sc.bridge, sc.time_step_s).natural_frequencies_hz(1)[0]
    assert sc.bridge.stiffness_damping_s * math.pi * f1 == pytest.approx(zeta)


def test_design_speeds_reach_1_2_times_the_line_speed():
    speeds = design_speeds_kmh(250.0, 5.0)
    assert speeds[0] == 144.0 and speeds[-1] == 300.0 and speeds[-2] == 299.0
    assert np.allclose(np.diff(speeds[:-1]), 5.0)
    assert design_speeds_kmh(200.0, 10.0, 220.0) == [220.0, 230.0, 240.0]
    with pytest.raises(ScenarioError, match="--speed-min-kmh"):
        design_speeds_kmh(100.0, 5.0)          # 144 km/h is above 1.2 × 100
    with pytest.raises(ScenarioError, match="--speed-step-kmh"):
        design_speeds_kmh(250.0, 0.0)


def test_an_hslm_train_in_the_ordinary_sweep():
    sc = SweepRun("KO30", "HSLM-A1", "mf", 200.0).scenario()
    res, f1, D = resonance_speeds_kmh(sc, 400.0)
    assert D == 18.0 and res[0] == (1, pytest.approx(3.6 * f1 * 18.0))
    assert execute_run(SweepRun("KO30", "HSLM-A1", "mf", 200.0))["status"] == "ok"
    with pytest.raises(ScenarioError, match="tmo"):
        SweepRun("KO30", "HSLM-A1", "tmo", 200.0).scenario()


def test_design_sweep_end_to_end(tmp_path, capsys):
    out = tmp_path / "hslm"
    argv = ["sweep", "--trains", "HSLM-A1,HSLM-A10", "--spans", "KO30", "--line-speed-kmh",
            "200", "--speed-min-kmh", "230", "--speed-step-kmh", "10", "--speeds", "235",
            "--scheduler", "serial", "-o", str(out)]
    assert main(argv) == 0
    with (out / "design_trains.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["train"], r["speed_kmh"]) for r in rows] == [
        (t, v) for t in ("HSLM-A1", "HSLM-A10") for v in ("230", "235", "240")]
    assert all(r["status"] == "ok" for r in rows)
    f1 = float(rows[0]["f1_hz"])
    # KO30: f3 ≈ 9·f1 > max(30 Hz, 1.5·f1) sets the cut-off (EN 1990 A2.4.4.2.1(4)P)
    assert float(rows[0]["cutoff_hz"]) == pytest.approx(9.0 * f1, rel=0.01)
    # one row recomputed from the run: peak of the low-passed acceleration, forced window
    sc = DesignRun("KO30", "HSLM-A10", 240.0).scenario()
    res = run_monolithic(sc, progress=False)
    acc = lowpass(res.acceleration_m_s2, 1.0 / sc.time_step_s, float(rows[5]["cutoff_hz"]))
    forced = window_mask(res.time_s, sc.entry_time_s, sc.exit_time_s)
    assert float(rows[5]["peak_acceleration_m_s2"]) == pytest.approx(
        np.max(np.abs(acc[forced])), rel=1e-8)
    assert float(rows[5]["max_displacement_m"]) == pytest.approx(np.max(res.displacement_m),
                                                                 rel=1e-8)
    # the report names the governing train and speed: the largest of the table
    best = max(rows, key=lambda r: float(r["peak_acceleration_m_s2"]))
    report = (out / "design_trains.md").read_text()
    line = next(s for s in report.splitlines() if s.startswith("| peak deck acceleration"))
    assert f"| {best['train']} | {best['speed_kmh']} |" in line and "| 3.5 |" in line
    assert "Damping: the span's own" in report and "f1·D/i" in report
    assert (out / "design_trains_KO30.png").stat().st_size > 10_000
    # resumed: nothing is run again
    assert main(argv) == 0
    with (out / "design_trains.csv").open() as fh:
        assert list(csv.DictReader(fh)) == rows
    capsys.readouterr()


def test_design_sweep_with_en_damping_records_it(tmp_path):
    row = execute_design_run(DesignRun("KO30", "HSLM-A4", 250.0, "steel"))
    assert row["status"] == "ok" and float(row["damping_ratio"]) == pytest.approx(0.005)
    own = execute_design_run(DesignRun("KO30", "HSLM-A4", 250.0))
    assert float(own["damping_ratio"]) == pytest.approx(0.0117)
    # less damping, more response
    assert float(row["peak_acceleration_m_s2"]) > float(own["peak_acceleration_m_s2"])
    report = design_report([row], "direct", 250.0, "steel")
    assert "EN 1991-2 6.4.6.3.1 Table 6.6, span type 'steel'" in report
    assert "| 5 |" in report and "1.2 × 250 = 300" in report


@pytest.mark.parametrize("extra, message", [
    (["--models", "tmo"], "--models"),
    (["--solver", "cosim", "--models", "smo"], "--models"),
    (["--solver", "cosim", "--coupling", "iqn"], "--coupling"),
    (["--line-speed-kmh", "100"], "--speed-min-kmh"),
    ([], "--line-speed-kmh"),
])
def test_design_sweep_refuses_what_it_cannot_do(tmp_path, capsys, extra, message):
    argv = ["sweep", "--trains", "HSLM-A1", "--spans", "KO30", "--scheduler", "serial",
            "-o", str(tmp_path)]
    if message != "--line-speed-kmh" and "--line-speed-kmh" not in extra:
        argv += ["--line-speed-kmh", "250"]
    assert main(argv + extra) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "design_trains.csv").exists()


def test_design_sweep_records_every_sensor_of_the_span(tmp_path):
    span = tmp_path / "ko30_sensors.toml"
    span.write_text('[bridge]\npreset = "KO30"\nsensors_x_m = [15.0, 7.5, 22.0]\n'
                    '[train]\ncomposition = "RSR"\n[run]\nspeed_kmh = 100.0\nmodel = "mf"\n')
    row = execute_design_run(DesignRun(str(span), "HSLM-A1", 250.0))
    assert row["status"] == "ok", row["error"]
    assert row["sensor_x_m"] == "15;7.5;22"
    disp = [float(v) for v in row["sensor_max_displacement_m"].split(";")]
    acc = [float(v) for v in row["sensor_peak_acceleration_m_s2"].split(";")]
    assert len(disp) == len(acc) == 3
    assert float(row["max_displacement_m"]) == max(disp)
    assert float(row["peak_acceleration_m_s2"]) == max(acc)
    # the first mode dominates: the quarter point moves about sin(pi/4) of mid-span
    assert 0.65 < disp[1] / disp[0] < 0.78


def test_design_sweep_takes_a_continuous_span(tmp_path):
    span = tmp_path / "three_fields.toml"
    span.write_text('[bridge]\nspans_m = [10.0, 12.0, 10.0]\nmass_per_m_kg_m = 8000.0\n'
                    'bending_stiffness_N_m2 = 6.0e9\ndamping_ratio = 0.02\n'
                    'damping_frequency_hz = 10.0\nn_elements = 8\n'
                    'sensors_x_m = [5.0, 16.0]\n'
                    '[train]\ncomposition = "RSR"\n'
                    '[run]\nspeed_kmh = 100.0\nmodel = "mf"\ntime_step_s = 0.002\n')
    row = execute_design_run(DesignRun(str(span), "HSLM-A2", 200.0, "steel"))
    assert row["status"] == "ok", row["error"]
    # Table 6.6 at the mean field length, 32/3 m < 20 m
    assert float(row["damping_ratio"]) == pytest.approx((0.5 + 0.125 * (20 - 32 / 3)) / 100)
    assert row["sensor_x_m"] == "5;16" and len(row["sensor_peak_acceleration_m_s2"].split(";")) == 2


def test_a_time_step_too_coarse_for_the_cut_off_is_refused(tmp_path):
    span = tmp_path / "coarse.toml"     # Radunia: f3 ≈ 197 Hz, above the Nyquist of 5 ms
    span.write_text('[bridge]\npreset = "Radunia"\n[train]\ncomposition = "R"\n'
                    '[run]\nspeed_kmh = 50.0\nmodel = "mf"\ntime_step_s = 0.005\n')
    with pytest.raises(ScenarioError, match="time_step_s.*0.005.*cut-off"):
        DesignRun(str(span), "HSLM-A1", 150.0).check()
    DesignRun("Radunia", "HSLM-A1", 150.0).check()      # 2 ms carries it

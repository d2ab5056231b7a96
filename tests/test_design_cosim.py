"""The design-train sweep co-simulated (``sweep --trains ... --solver cosim``).

Independent check: the monolithic reference (master.reference.monolithic), run
beside every co-simulated design run; the co-simulated rows (Bridge.fmu and
AxleLoads.fmu, through master.cosim.run.run_cosim) must equal it within 1e-6
relative in every sensor's peak deck acceleration and max displacement, on a
short 10 m span with two sensors, EN damping (which must reach the bridge FMU),
a seeded random axle list and seeded random speeds.  Then the table: both
solvers' rows kept side by side through resumes, a table written before the
solver column read as monolithic, a foreign one refused naming the file; the
report and the figure say the solver; the FMUs are built once per sweep, not
per run; bad input is refused by name.  Vertical quantities positive downward.
"""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from master.cli import main
from master.studies import design_trains as dt
from master.studies.bench_sweep import bench_hslm

pytestmark = pytest.mark.integration

RNG_SEED = 20261222
TOLERANCE = 1e-6
# 10 m, 20 elements: f1 ≈ 13.6 Hz, f3 ≈ 122 Hz, below the Nyquist 256 Hz of h = 2^-9 s
SPAN_TOML = """[bridge]
span_m = 10.0
mass_per_m_kg_m = 4000.0
bending_stiffness_N_m2 = 3.0e9
damping_ratio = 0.015
damping_frequency_hz = 15.0
n_elements = 20
sensors_x_m = [5.0, 3.0]
[train]
composition = "R"
[run]
speed_kmh = 100.0
model = "mf"
time_step_s = 0.001953125
free_vibration_s = 0.2
"""


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """The span TOML, a seeded random axle-list train TOML and seeded random speeds [km/h]."""
    rng = np.random.default_rng(RNG_SEED)
    folder = tmp_path_factory.mktemp("design_cosim")
    span = folder / "span10.toml"
    span.write_text(SPAN_TOML)
    gaps = rng.uniform(1.5, 6.0, size=5)
    positions = np.concatenate([[0.0], np.cumsum(gaps)])
    loads = rng.uniform(1.0e5, 2.2e5, size=positions.size)
    train = folder / "random_axles.toml"
    train.write_text("[train]\nname = \"random6\"\n"
                     f"axle_positions_m = [{', '.join(f'{x:.4f}' for x in positions)}]\n"
                     f"axle_loads_N = [{', '.join(f'{p:.1f}' for p in loads)}]\n")
    speeds = sorted(float(v) for v in np.round(rng.uniform(120.0, 260.0, size=3), 1))
    return span, train, speeds


def _argv(case, out, *extra, speeds=None):
    span, train, all_speeds = case
    speeds = all_speeds if speeds is None else speeds
    return ["sweep", "--trains", str(train), "--spans", str(span), "--en-damping", "steel",
            "--speeds", ",".join(f"{v:g}" for v in speeds), "--scheduler", "serial",
            "-o", str(out), *extra]


def _rows(out):
    with (out / dt.TABLE_NAME).open(newline="") as fh:
        return list(csv.DictReader(fh))


def _values(row, column):
    return np.array([float(v) for v in row[column].split(";")])


def test_cosimulated_design_rows_equal_the_monolithic_rows(case, built_fmus, tmp_path, capsys):
    out = tmp_path / "design"
    assert main(_argv(case, out, "--solver", "cosim", "--fmu-dir", str(built_fmus))) == 0
    rows = _rows(out)
    speeds = {f"{v:g}" for v in case[2]}
    by = {(r["solver"], r["coupling"], r["speed_kmh"]): r for r in rows}
    assert len(rows) == 2 * len(speeds) == len(by)
    assert {k[:2] for k in by} == {("cosim", "iqn-ils"), ("monolithic", "")}
    worst = 0.0
    for v in speeds:
        c, m = by[("cosim", "iqn-ils", v)], by[("monolithic", "", v)]
        assert c["status"] == m["status"] == "ok", (c["error"], m["error"])
        # EN damping, steel, L = 10 m: 0.5 + 0.125·(20 − 10) = 1.75 %
        assert float(c["damping_ratio"]) == pytest.approx(0.0175)
        assert c["sensor_x_m"] == m["sensor_x_m"] == "5;3"
        for column in ("sensor_peak_acceleration_m_s2", "sensor_max_displacement_m"):
            cv, mv = _values(c, column), _values(m, column)
            assert cv.shape == (2,) and np.all(mv > 0)
            worst = max(worst, float(np.max(np.abs(cv - mv) / mv)))
        assert float(c["peak_acceleration_m_s2"]) == max(
            _values(c, "sensor_peak_acceleration_m_s2"))
    assert worst <= TOLERANCE
    report = (out / "design_trains.md").read_text()
    assert "Solver: co-simulation of the FMUs" in report and "coupling iqn-ils" in report
    line = next(s for s in report.splitlines() if s.startswith("Co-simulation against"))
    assert f"({len(speeds)} runs paired, every sensor)" in line
    # the report's governing value is the co-simulated row's
    best = max((r for r in rows if r["solver"] == "cosim"),
               key=lambda r: float(r["peak_acceleration_m_s2"]))
    gov = next(s for s in report.splitlines() if s.startswith("| peak deck acceleration"))
    value = float(best["peak_acceleration_m_s2"])
    assert f"| {best['train']} | {best['speed_kmh']} | {value:.4g} |" in gov
    assert (out / "design_trains_span10.png").stat().st_size > 10_000
    capsys.readouterr()


def test_a_cosimulated_run_goes_through_the_fmus(case, tmp_path):
    """No Bridge.fmu in the folder: the co-simulated run fails saying so, the reference runs."""
    span, train, speeds = case
    run = dt.DesignRun(str(span), str(train), speeds[0], solver="cosim")
    row = dt.execute_design_run(run, fmu_dir=str(tmp_path))
    assert row["status"] == "failed" and "no Bridge.fmu in" in row["error"], row["error"]
    assert (row["solver"], row["coupling"]) == ("cosim", "iqn-ils")
    assert dt.execute_design_run(dt.DesignRun(str(span), str(train), speeds[0]),
                                 fmu_dir=str(tmp_path))["status"] == "ok"


def test_a_resumed_table_keeps_both_solvers(case, built_fmus, tmp_path, capsys):
    out = tmp_path / "design"
    two = case[2][:2]
    assert main(_argv(case, out, speeds=two)) == 0
    first = _rows(out)
    assert [r["solver"] for r in first] == ["monolithic"] * 2
    assert "Solver: the monolithic reference" in (out / "design_trains.md").read_text()
    assert main(_argv(case, out, "--solver", "cosim", "--fmu-dir", str(built_fmus),
                      speeds=two)) == 0
    both = _rows(out)
    assert len(both) == 4 and [r for r in both if r["solver"] == "monolithic"] == first
    assert "Co-simulation against" in (out / "design_trains.md").read_text()
    # monolithic again: nothing runs, the co-simulated rows stay, the report is monolithic
    assert main(_argv(case, out, speeds=two)) == 0
    assert _rows(out) == both
    report = (out / "design_trains.md").read_text()
    assert "Solver: the monolithic reference" in report and "Co-simulation against" not in report
    capsys.readouterr()


def test_a_table_written_before_the_solver_column_is_read_as_monolithic(case, tmp_path,
                                                                       capsys):
    out = tmp_path / "design"
    two = case[2][:2]
    assert main(_argv(case, out, speeds=two)) == 0
    rows = _rows(out)
    rows[0]["run_time_s"] = "123.5"          # a mark: a row that is run again loses it
    with (out / dt.TABLE_NAME).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=dt.LEGACY_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    assert main(_argv(case, out, speeds=two)) == 0
    again = _rows(out)
    assert tuple(again[0]) == dt.COLUMNS
    assert again == rows and again[0]["run_time_s"] == "123.5"
    # a table of some other header is refused, naming the file
    (out / dt.TABLE_NAME).write_text("span,train,speed\nKO30,HSLM-A1,250\n")
    assert main(_argv(case, out, speeds=two)) == 2
    assert str(out / dt.TABLE_NAME) in capsys.readouterr().err


def test_the_fmus_are_built_once_per_sweep_not_per_run(case, built_fmus, tmp_path, monkeypatch,
                                                       capsys):
    import master.cosim.fmus as fmus
    calls = []

    def ensure(folder=None):
        calls.append(folder)
        return built_fmus

    monkeypatch.setattr(fmus, "ensure_fmus", ensure)
    out = tmp_path / "design"
    assert main(_argv(case, out, "--solver", "cosim")) == 0        # no --fmu-dir
    rows = _rows(out)
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    assert calls == [None]
    capsys.readouterr()


def test_the_comparison_finds_a_difference_and_says_where():
    def row(solver, speed, acc, disp, status="ok"):
        return dict(span="S", train="T", speed_kmh=speed, damping="", solver=solver,
                    coupling="iqn-ils" if solver == "cosim" else "", status=status,
                    sensor_peak_acceleration_m_s2=";".join(map(str, acc)),
                    sensor_max_displacement_m=";".join(map(str, disp)))

    rows = [row("monolithic", "100", [2.0, 1.0], [0.01, 0.005]),
            row("monolithic", "110", [3.0, 1.5], [0.02, 0.01]),
            row("cosim", "100", [2.0, 1.0 * (1 + 3e-4)], [0.01, 0.005]),
            row("cosim", "110", [3.0, 1.5], [0.02 * (1 - 2e-5), 0.01]),
            row("cosim", "120", [1.0, 1.0], [0.01, 0.01])]            # no reference
    diff = dt.solver_differences(rows)["S"]
    assert (diff.pairs, diff.unpaired) == (2, 1)
    assert diff.acceleration == pytest.approx(3e-4) and diff.acceleration_at == ("T", 100.0)
    assert diff.displacement == pytest.approx(2e-5) and diff.displacement_at == ("T", 110.0)
    line = dt.comparison_line(diff)
    assert "3.00e-04 (T, 100 km/h)" in line and "2.00e-05 (T, 110 km/h)" in line
    assert "2 runs paired, 1 not" in line


@pytest.mark.parametrize("extra, words", [
    (["--solver", "cosim", "--models", "tmo"], ["sweep --models", "tmo", "mf"]),
    (["--solver", "cosim", "--coupling", "iqn_ils"], ["sweep --coupling", "iqn_ils", "known:",
                                                      "iqn-ils"]),
])
def test_bad_input_is_refused_by_name(case, tmp_path, capsys, extra, words):
    assert main(_argv(case, tmp_path, *extra)) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err, (word, err)
    assert not (tmp_path / dt.TABLE_NAME).exists()


def test_a_design_run_refuses_an_unknown_solver_or_a_monolithic_coupling():
    with pytest.raises(dt.ScenarioError, match="sweep --solver.*fmu.*known: monolithic, cosim"):
        dt.DesignRun("KO30", "HSLM-A1", 250.0, solver="fmu")
    with pytest.raises(dt.ScenarioError, match="coupling.*jacobi.*co-simulation only"):
        dt.DesignRun("KO30", "HSLM-A1", 250.0, coupling="jacobi")
    assert dt.DesignRun("KO30", "HSLM-A1", 250.0, solver="cosim").coupling == dt.DEFAULT_COUPLING


def test_the_ordinary_sweep_refuses_an_unknown_coupling_too(tmp_path, capsys):
    argv = ["sweep", "--spans", "Radunia", "--compositions", "R", "--models", "mf", "--speeds",
            "50", "--solver", "cosim", "--coupling", "newtonian", "--scheduler", "serial",
            "-o", str(tmp_path)]
    assert main(argv) == 2
    assert "sweep --coupling" in capsys.readouterr().err


def test_bench_hslm_times_the_cosimulated_sweep_beside_the_monolithic(built_fmus):
    text = bench_hslm("KO30", line_speed_kmh=121.0, step_kmh=10.0, solver="cosim",
                      fmu_dir=built_fmus, trains=["HSLM-A9"], scheduler="serial")
    lines = text.splitlines()
    assert "co-simulation (iqn-ils" in lines[0] and "144-145.2 km/h" in lines[0]
    cos = next(s for s in lines if s.startswith("| cosim |"))
    mono = next(s for s in lines if s.startswith("| monolithic |"))
    assert cos.split("|")[3].strip() == mono.split("|")[3].strip() == "2"
    diff = next(s for s in lines if s.startswith("co-simulation against monolithic"))
    acc, disp = (float(w.rstrip(",")) for w in diff.split() if w[0].isdigit() and "e" in w)
    assert acc <= TOLERANCE and disp <= TOLERANCE and not math.isnan(acc)


def test_the_shared_fmu_folder_is_built_here_unless_a_cluster_builds_its_own(monkeypatch,
                                                                             tmp_path):
    import master.cosim.fmus as fmus
    from master.studies.sweep import shared_fmu_dir
    calls = []
    monkeypatch.setattr(fmus, "ensure_fmus", lambda folder=None: calls.append(folder) or tmp_path)
    assert shared_fmu_dir(None, None) == str(tmp_path)              # LocalCluster
    assert shared_fmu_dir(None, "serial") == str(tmp_path)
    assert shared_fmu_dir("/shared/fmus", "tcp://10.0.0.1:8786") == str(tmp_path)
    assert calls == [None, None, "/shared/fmus"]
    assert shared_fmu_dir(None, "tcp://10.0.0.1:8786") is None      # each node its own
    assert len(calls) == 3

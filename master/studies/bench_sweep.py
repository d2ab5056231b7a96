"""``python -m master bench sweep``: sweep throughput for 1 and 2 local workers.

Runs the same set of monolithic passages (Radunia/RSR and KO30/RSSR, two-mass
oscillators, several speeds) through :func:`master.studies.sweep.run_sweep` with one
and with two dask worker processes, and prints runs per minute, the speed-up,
and the wall time of one run made alone in this process.

``python -m master bench hslm``: the wall time of one design-train sweep
(:mod:`.design_trains`): the ten HSLM-A trains over one span, speeds from
40 m/s to 1.2 × the line speed, monolithic, on local worker processes;
``--solver cosim``: co-simulated through the FMUs (built once before the
clock starts), timed beside the monolithic sweep, with the largest relative
difference between the two.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from .sweep import execute_run, run_sweep, sweep_runs

BENCH_SPEEDS_KMH = [40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0, 180.0]


def bench_sweep() -> str:
    runs = sweep_runs(["Radunia", "KO30"], ["RSR"], ["tmo"], BENCH_SPEEDS_KMH)
    single = execute_run(runs[0])
    lines = ["sweep throughput (monolithic, tmo, Radunia and KO30 with RSR, "
             f"{len(runs)} runs at {BENCH_SPEEDS_KMH[0]:g}-{BENCH_SPEEDS_KMH[-1]:g} km/h)", "",
             f"one run alone ({runs[0].span} {runs[0].speed_kmh:g} km/h, in process): "
             f"{float(single['run_time_s']):.3f} s", "",
             "| workers | wall time [s] | runs / min | speed-up |", "|---|---|---|---|"]
    base = None
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            rows = run_sweep(runs, Path(tmp) / "sweep.csv", workers=workers, progress=False)
            wall = time.perf_counter() - start
        failed = sum(r["status"] != "ok" for r in rows)
        if failed:
            raise RuntimeError(f"bench sweep: {failed} runs failed")
        base = base or wall
        lines.append(f"| {workers} | {wall:.2f} | {60 * len(runs) / wall:.1f} | {base / wall:.2f} |")
    lines += ["", "Wall times include starting the local cluster (a few seconds)."]
    return "\n".join(lines)


def bench_hslm(span: str = "KO30", line_speed_kmh: float = 250.0, step_kmh: float = 5.0,
               workers: int = 2, solver: str = "monolithic", coupling: str = "iqn-ils",
               fmu_dir=None, trains=None, scheduler: str | None = None) -> str:
    """Wall time of one HSLM sweep (ten trains, one span) on ``workers`` local processes.

    ``solver="cosim"``: the runs co-simulated through Bridge.fmu and AxleLoads.fmu with
    ``coupling``, the FMUs in ``fmu_dir`` (built there, or in the default folder, once
    before the clock starts); the monolithic sweep of the same runs is timed too, and the
    largest relative co-sim/monolithic difference of peak acceleration and max
    displacement is printed.  ``trains`` (default HSLM-A1 … A10) and ``scheduler`` (e.g.
    ``"serial"``) are for tests.
    """
    from vehicle_fmu.hslm import HSLM_A_NAMES
    from .design_trains import (COLUMNS, KEY_COLUMNS, design_frequencies_hz, design_runs,
                                design_speeds_kmh, execute_design_run, governing,
                                solver_differences)
    from .sweep import check_coupling, shared_fmu_dir

    if solver not in ("monolithic", "cosim"):
        raise ValueError(f"bench hslm --solver {solver!r} is not monolithic or cosim")
    trains = list(HSLM_A_NAMES if trains is None else trains)
    speeds = design_speeds_kmh(line_speed_kmh, step_kmh)
    solvers = ["monolithic"]
    if solver == "cosim":
        check_coupling(coupling)
        fmu_dir = shared_fmu_dir(fmu_dir, scheduler)    # built before any clock starts
        solvers.insert(0, "cosim")
    timed = {}
    for which in solvers:
        runs = design_runs([span], trains, speeds, solver=which,
                           coupling=coupling if which == "cosim" else "")
        alone = execute_design_run(runs[-1], fmu_dir)   # the fastest train is the longest record
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            rows = run_sweep(runs, Path(tmp) / "design.csv", workers=workers,
                             scheduler=scheduler, progress=False, fmu_dir=fmu_dir,
                             execute=execute_design_run, columns=COLUMNS, key_columns=KEY_COLUMNS)
            wall = time.perf_counter() - start
        failed = [r for r in rows if r["status"] != "ok"]
        if failed or alone["status"] != "ok":
            first = (failed or [alone])[0]["error"]
            raise RuntimeError(f"bench hslm: {len(failed)} {which} runs failed; first: {first}")
        timed[which] = (rows, wall, float(alone["run_time_s"]))
    sc = runs[-1].scenario()
    f1 = design_frequencies_hz(sc)[0]
    label = ("co-simulation (" + coupling + ", Bridge.fmu + AxleLoads.fmu) and monolithic"
             if solver == "cosim" else "monolithic")
    names = (f"{trains[0]}..{trains[-1]}" if len(trains) > 2 else ", ".join(trains))
    lines = [f"HSLM sweep ({label}, moving forces): {span}, f1 = {f1:.3g} Hz, h = "
             f"{sc.time_step_s:g} s; {names} at {speeds[0]:g}-{speeds[-1]:g} km/h "
             f"by {step_kmh:g} km/h (line speed {line_speed_kmh:g} km/h)", "",
             "| solver | workers | runs | wall time [s] | runs / min | sum of run times [s] | "
             "one run alone [s] |", "|---|---|---|---|---|---|---|"]
    for which, (rows, wall, alone_s) in timed.items():
        busy = sum(float(r["run_time_s"]) for r in rows)
        lines.append(f"| {which} | {'serial' if scheduler == 'serial' else workers} | "
                     f"{len(rows)} | {wall:.1f} | "
                     f"{60 * len(rows) / wall:.0f} | {busy:.1f} | {alone_s:.3f} |")
    rows = timed[solver][0]
    acc = governing(rows, "peak_acceleration_m_s2")
    lines += ["", f"governing ({solver}): {acc.train} at {acc.speed_kmh:g} km/h, peak deck "
              f"acceleration {acc.value:.3g} m/s²"]
    if solver == "cosim":
        diff = solver_differences(timed["cosim"][0] + timed["monolithic"][0])[span]
        lines.append(f"co-simulation against monolithic over {diff.pairs} runs (every sensor): "
                     f"max relative difference of peak acceleration {diff.acceleration:.2e}, "
                     f"of max displacement {diff.displacement:.2e} (0: equal in the table's "
                     "9 significant digits)")
    lines.append("Wall time includes starting the local cluster (a few seconds); one run alone: "
                 f"{runs[-1].train} at {runs[-1].speed_kmh:g} km/h in this process, measures "
                 "included.")
    return "\n".join(lines)

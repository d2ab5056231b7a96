"""Speed sweeps: every span × composition × load model × speed, on dask.distributed.

``python -m master sweep`` fans the runs out over worker *processes* (the
Python FMUs share one interpreter lock inside a process), writes one CSV row
per run as soon as it finishes — so an interrupted sweep resumes where it
stopped — and records a failed run with its error while the others go on.
Figures: dynamic amplification and peak deck acceleration versus speed, one
curve per load model, with resonance speeds v_i = f1·d/i and the EN 1990
Annex A2 deck-acceleration limits.  A composition may also be an axle-list
train (HSLM-A1 … A10, a TOML train file; moving forces only).

``sweep --trains HSLM`` runs the design-train check instead
(:mod:`.design_trains`), through the same :func:`run_sweep` with its own
table.  ``--solver cosim`` co-simulates every run through the FMUs, built
once before the fan-out (:func:`shared_fmu_dir`).
"""
from __future__ import annotations

import csv
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..analysis import lowpass, passage_measures, window_mask
from ..errors import ScenarioError, VbiError
from ..scenario import Scenario, load_scenario, scenario_from_presets

log = logging.getLogger(__name__)

# EN 1990 Annex A2 (A2.4.4.2.1): peak deck acceleration limits [m/s²].
EN1990_LIMIT_BALLASTED_M_S2 = 3.5
EN1990_LIMIT_DIRECT_FASTENING_M_S2 = 5.0

COLUMNS = ("span", "composition", "model", "speed_kmh", "solver", "max_displacement_m",
           "quasi_static_max_m", "dynamic_amplification", "peak_acceleration_m_s2",
           "rms_acceleration_m_s2", "sensor_x_m", "sensor_max_displacement_m",
           "sensor_peak_acceleration_m_s2", "run_time_s", "status", "error")
KEY_COLUMNS = ("span", "composition", "model", "speed_kmh", "solver")


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep. ``span`` is a preset name or a scenario TOML path."""

    span: str
    composition: str
    model: str
    speed_kmh: float
    solver: str = "monolithic"
    coupling: str = "iqn-ils"

    @property
    def key(self) -> tuple:
        return (self.span, self.composition, self.model, _speed_text(self.speed_kmh), self.solver)

    def scenario(self) -> Scenario:
        if Path(self.span).suffix == ".toml":
            return load_scenario(self.span, speed_kmh=self.speed_kmh, model=self.model,
                                 composition=self.composition)
        return scenario_from_presets(self.span, self.composition, self.speed_kmh, self.model)


def _speed_text(speed_kmh: float) -> str:
    return f"{float(speed_kmh):.6g}"


def parse_speeds(text: str) -> list[float]:
    """``"10:200:2"`` (start:stop:step, inclusive, km/h) or ``"20,30,45.5"``."""
    try:
        if ":" in text:
            start, stop, step = (float(p) for p in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            speeds = [round(start + i * step, 9) for i in range(n)]
        else:
            speeds = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ScenarioError("sweep --speeds", text,
                            "must be start:stop:step with step > 0 and stop >= start, "
                            "or a comma-separated list, in km/h") from None
    if not speeds or any(not math.isfinite(v) or v <= 0 for v in speeds):
        raise ScenarioError("sweep --speeds", text, "must give positive speeds in km/h")
    return speeds


def sweep_runs(spans, compositions, models, speeds, solver="monolithic",
               coupling="iqn-ils") -> list[SweepRun]:
    return [SweepRun(s, c, m, v, solver, coupling)
            for s in spans for c in compositions for m in models for v in speeds]


def execute_run(run: SweepRun, fmu_dir: str | None = None) -> dict:
    """Run one passage and return its table row; an exception becomes a failed row."""
    start = time.perf_counter()
    row = dict(span=run.span, composition=run.composition, model=run.model,
               speed_kmh=_speed_text(run.speed_kmh), solver=run.solver)
    try:
        scenario = run.scenario()
        if run.solver == "monolithic":
            from ..reference.monolithic import run_monolithic
            result = run_monolithic(scenario, progress=False)
        else:
            from ..cosim.run import run_cosim
            result = run_cosim(scenario, coupling=run.coupling, fmu_dir=fmu_dir, progress=False)
        m, _ = passage_measures(scenario, result.time_s, result.displacement_m,
                                result.acceleration_m_s2)
        row.update({k: f"{v:.9g}" for k, v in asdict(m).items() if k != "forced_window_s"},
                   status="ok", error="")
        row.update(sensor_measures(scenario, result))
    except Exception as exc:  # recorded in the table; the sweep goes on
        log.warning("sweep run %s failed: %s", run.key, exc)
        row.update({k: "" for k in COLUMNS if k not in row}, status="failed",
                   error=f"{type(exc).__name__}: {exc}".replace("\n", " "))
    row["run_time_s"] = f"{time.perf_counter() - start:.4f}"
    return row


def sensor_peaks(scenario: Scenario, result, cutoff_hz: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Every sensor's maximum displacement [m] and peak low-passed acceleration [m/s²] over
    the forced window (as :func:`~master.analysis.passage_measures` takes them for the
    first; cut-off ``cutoff_hz``, default the scenario's ``lowpass_hz``), sensor order."""
    t = result.time_s
    acc = lowpass(result.sensor_signals("acceleration"), 1.0 / float(np.median(np.diff(t))),
                  scenario.lowpass_hz if cutoff_hz is None else cutoff_hz)
    forced = window_mask(t, scenario.entry_time_s, scenario.exit_time_s)
    return (np.max(result.sensor_signals("displacement"), axis=1),
            np.max(np.abs(acc[:, forced]), axis=1))


def join_values(values) -> str:
    """``;``-joined values of one table cell (one per sensor)."""
    return ";".join(f"{float(v):.9g}" for v in values)


def sensor_measures(scenario: Scenario, result) -> dict:
    """Every sensor's position [m], maximum displacement [m] and peak low-passed acceleration
    [m/s²] (:func:`sensor_peaks`), each as ``;``-joined values in sensor order."""
    disp, acc = sensor_peaks(scenario, result)
    return dict(sensor_x_m=join_values(scenario.bridge.sensor_positions_m),
                sensor_max_displacement_m=join_values(disp),
                sensor_peak_acceleration_m_s2=join_values(acc))


class ResultTable:
    """The sweep's CSV, appended row by row and read back for resuming; ``columns`` its header."""

    def __init__(self, path: Path, columns: tuple[str, ...] = COLUMNS):
        self.path = Path(path)
        self.columns = tuple(columns)

    def read(self) -> list[dict]:
        """Complete rows already on disk; a torn last line (interrupted write) is dropped."""
        if not self.path.exists():
            return []
        with self.path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None:
                return []
            if tuple(reader.fieldnames) != self.columns:
                raise VbiError(f"sweep table {self.path} has columns {reader.fieldnames}, "
                               f"expected {list(self.columns)}: use another --output")
            rows = [r for r in reader
                    if None not in r.values() and r.get("status") in ("ok", "failed")]
        return rows

    def rewrite(self, rows: list[dict]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(rows)

    def append(self, row: dict) -> None:
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=self.columns).writerow(row)
            fh.flush()


def run_sweep(runs: list[SweepRun], table_path: Path, workers: int = 2,
              scheduler: str | None = None, retry_failed: bool = False,
              progress: bool | None = None, fmu_dir: str | None = None,
              execute=execute_run, columns: tuple[str, ...] = COLUMNS,
              key_columns: tuple[str, ...] = KEY_COLUMNS) -> list[dict]:
    """Run what the table does not hold yet; returns every row for ``runs``.

    ``execute(run, fmu_dir=...)`` makes one run's row (a dict of ``columns``,
    failures recorded as rows); a run's ``key`` matches its row's
    ``key_columns`` (the design-train sweep, :mod:`.design_trains`, brings its own).

    ``scheduler``: None (a LocalCluster of ``workers`` processes), an address
    of an existing dask cluster (every node must import this project; checked
    before the table is touched) or ``"serial"``.  When a run still to do is
    co-simulated (``run.solver == "cosim"``) the FMUs are built (or found
    current) once before the fan-out, by :func:`shared_fmu_dir`, and every
    run gets that folder.
    """
    from ..fanout import fan_out
    from ..progress import progress_bar

    table = ResultTable(table_path, columns)
    done = {tuple(r[k] for k in key_columns): r for r in table.read()}
    if retry_failed:
        done = {k: r for k, r in done.items() if r["status"] == "ok"}
    todo = [r for r in runs if r.key not in done]
    log.info("sweep: %d runs, %d already in %s, %d to do", len(runs), len(runs) - len(todo),
             table_path, len(todo))
    if not todo:
        table.rewrite(list(done.values()))
        return [done[r.key] for r in runs]
    if any(getattr(r, "solver", "monolithic") == "cosim" for r in todo):
        fmu_dir = shared_fmu_dir(fmu_dir, scheduler)     # built once, here, not per run
    with fan_out(workers, scheduler) as fan:   # a cluster that cannot run them stops here
        table.rewrite(list(done.values()))
        for finished in progress_bar(fan.as_completed(execute, todo, fmu_dir=fmu_dir),
                                     enabled=progress, total=len(todo), desc="sweep"):
            if finished.error is not None:   # execute_run records its own failures as rows
                raise finished.error
            row = finished.value
            table.append(row)
            done[tuple(row[k] for k in key_columns)] = row
    return [done[r.key] for r in runs]


def shared_fmu_dir(fmu_dir: str | Path | None, scheduler: str | None) -> str | None:
    """The FMU folder every co-simulated run of a sweep gets, built once before the fan-out.

    On this machine (``scheduler`` None: a LocalCluster, or ``"serial"``) and whenever
    ``fmu_dir`` is given: :func:`~master.cosim.fmus.ensure_fmus` of ``fmu_dir`` (None: the
    default folder) here, in the calling process, and that folder; with an existing cluster
    a given folder must be one every node sees.  On an existing cluster without
    ``fmu_dir``: None, each node builds or reuses its own default folder (under a lock,
    once per node), since a folder of this machine may not exist there.
    """
    from ..cosim.fmus import ensure_fmus
    from ..fanout import SERIAL
    if scheduler is None or scheduler == SERIAL or fmu_dir is not None:
        return str(ensure_fmus(fmu_dir))
    return None


def check_coupling(name: str) -> str:
    """``name`` if it is a registered coupling algorithm (:data:`master.cosim.coupling.ALGORITHMS`),
    else a :class:`ScenarioError` naming it and the known ones."""
    from ..cosim.coupling import ALGORITHMS
    if name not in ALGORITHMS:
        raise ScenarioError("sweep --coupling", name,
                            f"is not a coupling algorithm (known: {', '.join(ALGORITHMS)})")
    return name


def resonance_speeds_kmh(scenario: Scenario, max_speed_kmh: float, orders=(1, 2, 3, 4)):
    """v_i = f1·d/i [km/h] with f1 the FE first frequency and d the train's regular length
    (:attr:`vehicle_fmu.train.Train.regular_length_m`: the median car length, an HSLM's
    coach length D); none for an axle list without one (d is then NaN)."""
    from bridge_fmu import BridgeModel
    f1 = BridgeModel(scenario.bridge, scenario.time_step_s).natural_frequencies_hz(1)[0]
    d = scenario.train.regular_length_m
    if d is None:
        return [], f1, math.nan
    return [(i, 3.6 * f1 * d / i) for i in orders if 3.6 * f1 * d / i <= max_speed_kmh], f1, d


def write_sweep_figures(rows: list[dict], out_dir: Path) -> list[Path]:
    """One figure per span × composition: DAF and peak acceleration vs speed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .reproduce_figures import MODEL_COLOURS, MODEL_LABELS

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    groups = {}
    for r in rows:
        groups.setdefault((r["span"], r["composition"]), []).append(r)
    for (span, comp), group in groups.items():
        ok = [r for r in group if r["status"] == "ok"]
        if not ok:
            continue
        speeds_all = [float(r["speed_kmh"]) for r in group]
        fig, (ax_d, ax_a) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        for model in MODEL_LABELS:
            pts = sorted((float(r["speed_kmh"]), float(r["dynamic_amplification"]),
                          float(r["peak_acceleration_m_s2"])) for r in ok if r["model"] == model)
            if not pts:
                continue
            v, daf, acc = (np.array(x) for x in zip(*pts))
            kw = dict(color=MODEL_COLOURS[model], label=MODEL_LABELS[model], lw=1.2, marker=".")
            ax_d.plot(v, daf, **kw)
            ax_a.plot(v, acc, **kw)
        failed = [r for r in group if r["status"] != "ok"]
        sc = SweepRun(span, comp, ok[0]["model"], float(ok[0]["speed_kmh"])).scenario()
        res, f1, d = resonance_speeds_kmh(sc, max(speeds_all))
        for i, v in res:
            if v >= min(speeds_all):
                for ax in (ax_d, ax_a):
                    ax.axvline(v, color="0.5", ls=":", lw=1)
                ax_d.text(v, ax_d.get_ylim()[1], f" f1·d/{i}", rotation=90, va="top", fontsize=7)
        ax_a.axhline(EN1990_LIMIT_BALLASTED_M_S2, color="tab:orange", ls="--", lw=1,
                     label="EN 1990 A2 limit, ballasted track (3.5 m/s²)")
        ax_a.axhline(EN1990_LIMIT_DIRECT_FASTENING_M_S2, color="tab:red", ls="--", lw=1,
                     label="EN 1990 A2 limit, direct fastening (5 m/s²)")
        ax_d.set_ylabel("dynamic amplification\nmax w / quasi-static max w [-]")
        ax_a.set_ylabel(f"peak deck acceleration [m/s²]\nlow-pass {sc.lowpass_hz:g} Hz, "
                        "forced window")
        ax_a.set_xlabel("speed [km/h]")
        title = (f"{Path(span).stem}, {comp}: f1 = {f1:.2f} Hz, d = {d:.2f} m"
                 + (f" ({len(failed)} failed runs not shown)" if failed else ""))
        ax_d.set_title(title)
        for ax in (ax_d, ax_a):
            ax.grid(True, lw=0.3)
        ax_d.legend(fontsize=8)
        ax_a.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        path = out_dir / f"sweep_{Path(span).stem}_{comp}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        paths.append(path)
    return paths


def sweep_main(args) -> int:
    if getattr(args, "trains", None) is not None:
        from .design_trains import design_sweep_main
        return design_sweep_main(args)
    spans = [s.strip() for s in args.spans.split(",") if s.strip()]
    compositions = [c.strip() for c in args.compositions.split(",") if c.strip()]
    models = [m.strip() for m in (args.models or DEFAULT_MODELS).split(",") if m.strip()]
    speeds = parse_speeds(args.speeds or DEFAULT_SPEEDS)
    if args.solver == "cosim":
        check_coupling(args.coupling)
    runs = sweep_runs(spans, compositions, models, speeds, args.solver, args.coupling)
    for run in {(r.span, r.composition, r.model): r for r in runs}.values():
        run.scenario()  # validate every span/composition/model before anything runs
    out = Path(args.output)
    table = out / "sweep.csv"
    start = time.perf_counter()
    rows = run_sweep(runs, table, workers=args.workers, scheduler=args.scheduler,
                     retry_failed=args.retry_failed, fmu_dir=args.fmu_dir)
    figures = write_sweep_figures(rows, out)
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} runs ({failed} failed) in {table}; "
          f"{time.perf_counter() - start:.1f} s; figures: {', '.join(str(p) for p in figures)}")
    return 1 if failed else 0


DEFAULT_MODELS = "mf,mm,smo,tmo"
DEFAULT_SPEEDS = "20:200:5"


def add_sweep_parser(sub) -> None:
    from .design_trains import EN_DAMPING_TYPES, EN_MIN_SPEED_KMH, LIMITS_M_S2
    p = sub.add_parser("sweep", help="speed sweep over spans, compositions and load models; "
                                     "with --trains the design-train (HSLM) check")
    p.add_argument("--spans", default="KO30,Radunia",
                   help="comma-separated span presets or scenario TOML files")
    p.add_argument("--compositions", default="RSSR",
                   help="comma-separated trains: EN57 car letters (RSSR,RSR), HSLM-A1 ... "
                        "HSLM-A10 or TOML train files (axle lists: moving forces only)")
    p.add_argument("--models", default=None, help=f"default {DEFAULT_MODELS}")
    p.add_argument("--speeds", default=None,
                   help=f"km/h: start:stop:step or a list (default {DEFAULT_SPEEDS}); with "
                        "--trains and --line-speed-kmh, speeds added to the design range "
                        "(e.g. finer steps near a resonance)")
    g = p.add_argument_group(
        "design trains (EN 1991-2 6.4.6)",
        "--trains runs the design-train sweep instead: moving forces, envelopes over the "
        "trains, EN 1990 A2 limits, resonance speeds, governing train and speed "
        "(master/studies/design_trains.py)")
    g.add_argument("--trains", default=None,
                   help="HSLM (the ten HSLM-A trains of EN 1991-2 Annex E), HSLM-A1 ... "
                        "HSLM-A10, car letters or TOML train files, comma-separated")
    g.add_argument("--line-speed-kmh", type=float, default=None,
                   help="maximum line speed [km/h]: speeds up to 1.2 x it (EN 1991-2 6.4.6.2)")
    g.add_argument("--speed-step-kmh", type=float, default=5.0, help="speed step [km/h]")
    g.add_argument("--speed-min-kmh", type=float, default=EN_MIN_SPEED_KMH,
                   help="lowest speed [km/h] (default 40 m/s, EN 1991-2 6.4.6.2)")
    g.add_argument("--en-damping", choices=EN_DAMPING_TYPES, default=None,
                   help="span damping = the lower bound of EN 1991-2 6.4.6.3.1 Table 6.6 for "
                        "this span type and the span length (default: the span's own)")
    g.add_argument("--track", choices=tuple(LIMITS_M_S2), default="ballasted",
                   help="EN 1990 A2.4.4.2.1 deck-acceleration limit: ballasted 3.5 m/s², "
                        "direct fastening 5 m/s²")
    p.add_argument("--solver", choices=("monolithic", "cosim"), default="monolithic",
                   help="monolithic reference or co-simulation of the FMUs; with --trains, "
                        "cosim also runs the monolithic reference beside every run and reports "
                        "the largest relative difference")
    p.add_argument("--coupling", default="iqn-ils",
                   help="co-simulation coupling algorithm (with --solver cosim)")
    p.add_argument("--fmu-dir", default=None,
                   help="folder of the built FMUs (with --solver cosim; built there once "
                        "before the runs if missing or stale; default: see fmus --help)")
    p.add_argument("--workers", type=int, default=2, help="local dask worker processes")
    p.add_argument("--scheduler", default=None,
                   help="an existing dask cluster: scheduler address (tcp://host:port) or "
                        "scheduler file (.json); vbi-cosim must be installed on every node. "
                        "'serial' runs in this process")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    p.add_argument("-o", "--output", type=Path, default=Path("results/sweep"))
    p.set_defaults(execute=sweep_main)

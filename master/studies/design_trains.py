"""Design-train sweep: the HSLM-A trains (EN 1991-2) over a span, checked against EN 1990 A2.

``python -m master sweep --trains HSLM --spans KO30 --line-speed-kmh 250`` runs
every train as moving forces over every speed from ``--speed-min-kmh``
(default 40 m/s, EN 1991-2 6.4.6.2) to the maximum design speed
1.2 × the line speed (EN 1991-2 6.4.6.2(1)) at ``--speed-step-kmh``,
fanned out as the other sweeps (:func:`master.studies.sweep.run_sweep`,
one table row per run, resumable), and writes:

* ``design_trains.csv``: one row per span × train × speed × solver: deck peak
  acceleration and maximum displacement (the largest over every sensor of
  the span, each sensor's value too), the dynamic amplification at the
  first sensor; ``solver`` and ``coupling`` are part of a row's key, so
  monolithic and co-simulated rows of the same run never replace each
  other in a resumed table (a table written before these columns is
  upgraded in place, its rows monolithic: :func:`upgrade_legacy_table`);
* ``design_trains.md``: which solver produced the numbers; per span, the
  governing train and speed of the acceleration and of the displacement,
  the EN 1990 A2 limit and its utilisation, each train's first resonance
  speed f1·D and maxima; co-simulated, the largest relative difference
  co-sim/monolithic of peak acceleration and max displacement
  (:func:`solver_differences`);
* ``design_trains_<span>.png``: the envelopes over the trains versus
  speed, every train's curve, the limits and the resonance speeds
  v_i = f1·D/i of each train; the solver in the title.

Solver: the monolithic reference by default.  ``--solver cosim
[--coupling NAME] [--fmu-dir DIR]`` co-simulates every run through the
FMUs (:func:`master.cosim.run.run_cosim`: Bridge.fmu and AxleLoads.fmu for
an HSLM or any axle list), the FMUs built once before the fan-out
(:func:`master.studies.sweep.shared_fmu_dir`), and always runs the
monolithic reference of every run beside it (a few per cent of the
co-simulation's time, nothing when a monolithic sweep of the same runs is
already in the table) so that the report can say how far the co-simulated
envelope is from it.

Peak deck acceleration (EN 1990 A2.4.4.2.1(4)P; EN 1991-2 6.4.6.5(3)): the
project's passage measure, the peak of the zero-phase low-passed
acceleration (:func:`master.analysis.lowpass`, 4th-order Butterworth run
forward and backward) over the forced window (first axle on the span to
last axle off it), with the cut-off at the highest frequency those clauses
consider, max(30 Hz, 1.5·f1, f3) of the FE model.  Limits: 3.5 m/s²
ballasted track, 5 m/s² direct fastening (EN 1990 A2.4.4.2.1(4)P).

Damping: the span's own by default; ``--en-damping TYPE`` takes the lower
bound of EN 1991-2 6.4.6.3.1 Table 6.6 for the span type and length instead
(:func:`en_damping_percent`), as the ratio of the first mode.

Vertical quantities positive downward; speeds km/h in tables, m/s inside.
"""
from __future__ import annotations

import csv
import functools
import logging
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..scenario import Scenario
from .sweep import (EN1990_LIMIT_BALLASTED_M_S2, EN1990_LIMIT_DIRECT_FASTENING_M_S2, ResultTable,
                    SweepRun, _speed_text, check_coupling, join_values, run_sweep, sensor_peaks)

log = logging.getLogger(__name__)

# EN 1991-2 6.4.6.2(3): speeds from 40 m/s up to the maximum design speed.
EN_MIN_SPEED_KMH = 40.0 * 3.6
# EN 1991-2 6.4.6.2(1): maximum design speed = 1.2 × maximum line speed.
EN_DESIGN_SPEED_FACTOR = 1.2
# EN 1990 A2.4.4.2.1(4)P and EN 1991-2 6.4.6.5(3): frequencies considered up to
# max(30 Hz, 1.5·f1, f3).
EN_MIN_CUTOFF_HZ = 30.0
LIMITS_M_S2 = {"ballasted": EN1990_LIMIT_BALLASTED_M_S2,
               "direct": EN1990_LIMIT_DIRECT_FASTENING_M_S2}

# EN 1991-2 6.4.6.3.1 Table 6.6: lower bound of the damping ratio ζ [%] for span L [m]:
# ζ = base + slope·(20 − L) for L < 20 m, ζ = base for L >= 20 m.
EN_DAMPING_TABLE_6_6 = {
    "steel": (0.5, 0.125),          # steel and composite
    "composite": (0.5, 0.125),
    "prestressed": (1.0, 0.07),     # prestressed concrete
    "reinforced": (1.5, 0.07),      # filler beam and reinforced concrete
    "filler": (1.5, 0.07),
}
EN_DAMPING_TYPES = tuple(EN_DAMPING_TABLE_6_6)

SOLVERS = ("monolithic", "cosim")
DEFAULT_COUPLING = "iqn-ils"
COLUMNS = ("span", "train", "speed_kmh", "damping", "solver", "coupling", "damping_ratio",
           "f1_hz", "cutoff_hz", "max_displacement_m", "peak_acceleration_m_s2",
           "dynamic_amplification", "sensor_x_m", "sensor_max_displacement_m",
           "sensor_peak_acceleration_m_s2", "run_time_s", "status", "error")
# monolithic and co-simulated rows of the same span, train, speed and damping are two rows
KEY_COLUMNS = ("span", "train", "speed_kmh", "damping", "solver", "coupling")
# the table's header before it recorded the solver: every row of such a table is monolithic
LEGACY_COLUMNS = tuple(c for c in COLUMNS if c not in ("solver", "coupling"))
TABLE_NAME = "design_trains.csv"
ORDERS = (1, 2, 3, 4)   # resonance orders i of v_i = f1·D/i marked


def en_damping_percent(span_type: str, span_m: float) -> float:
    """Lower bound ζ [%] of EN 1991-2 6.4.6.3.1 Table 6.6 for ``span_type`` and span ``span_m`` [m].

    steel/composite: 0.5 + 0.125·(20 − L) for L < 20 m, else 0.5; prestressed
    concrete: 1.0 + 0.07·(20 − L), else 1.0; filler beam and reinforced
    concrete: 1.5 + 0.07·(20 − L), else 1.5.
    """
    if span_type not in EN_DAMPING_TABLE_6_6:
        raise ScenarioError("sweep --en-damping", span_type,
                            f"is not a span type of EN 1991-2 Table 6.6 "
                            f"(known: {', '.join(EN_DAMPING_TYPES)})")
    if isinstance(span_m, bool) or not isinstance(span_m, (int, float)) \
            or not math.isfinite(span_m) or span_m <= 0:
        raise ScenarioError("span length for EN 1991-2 Table 6.6", span_m,
                            "must be a positive finite length [m]")
    base, slope = EN_DAMPING_TABLE_6_6[span_type]
    return base + slope * (20.0 - span_m) if span_m < 20.0 else base


def table_6_6_length_m(bridge) -> float:
    """The span length L [m] Table 6.6 is read at: the span, or the mean field length of a
    continuous span (an assumption: the table is written for simple spans)."""
    return float(np.mean(bridge.field_lengths_m))


def design_speeds_kmh(line_speed_kmh: float, step_kmh: float,
                      min_kmh: float = EN_MIN_SPEED_KMH) -> list[float]:
    """Speeds [km/h] from ``min_kmh`` to 1.2 × ``line_speed_kmh`` by ``step_kmh``, both ends in."""
    for where, value in (("--line-speed-kmh", line_speed_kmh), ("--speed-step-kmh", step_kmh),
                         ("--speed-min-kmh", min_kmh)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value <= 0:
            raise ScenarioError(f"sweep {where}", value, "must be a positive speed in km/h")
    top = EN_DESIGN_SPEED_FACTOR * line_speed_kmh
    if min_kmh >= top:
        raise ScenarioError("sweep --speed-min-kmh", min_kmh,
                            f"is not below the maximum design speed 1.2 × {line_speed_kmh:g} "
                            f"= {top:g} km/h")
    n = int(math.floor((top - min_kmh) / step_kmh + 1e-9))
    speeds = [round(min_kmh + i * step_kmh, 9) for i in range(n + 1)]
    if top - speeds[-1] > 1e-9:
        speeds.append(round(top, 9))
    return speeds


def expand_trains(text: str) -> list[str]:
    """``--trains``: comma-separated HSLM-A names, ``HSLM`` (all ten), car letters or TOML
    train files (:func:`vehicle_fmu.train.train_from_spec`)."""
    from vehicle_fmu.hslm import HSLM_A_NAMES, hslm_a, is_hslm_name
    out = []
    for word in (w.strip() for w in text.split(",")):
        if not word:
            continue
        if word.upper() == "HSLM":
            out.extend(HSLM_A_NAMES)
        else:
            out.append(hslm_a(word).name if is_hslm_name(word) else word)
    if not out:
        raise ScenarioError("sweep --trains", text, "names no train")
    return list(dict.fromkeys(out))


@dataclass(frozen=True)
class DesignRun:
    """One moving-force passage of a design sweep; ``damping`` a Table 6.6 type or "".

    ``solver``: ``monolithic`` (the reference, ``coupling`` "") or ``cosim`` (the FMUs
    through :func:`master.cosim.run.run_cosim` with the coupling algorithm ``coupling``,
    default :data:`DEFAULT_COUPLING`).
    """

    span: str
    train: str
    speed_kmh: float
    damping: str = ""
    solver: str = "monolithic"
    coupling: str = ""

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ScenarioError("sweep --solver", self.solver, "is not a solver of the design "
                                f"sweep (known: {', '.join(SOLVERS)})")
        if self.solver == "monolithic" and self.coupling:
            raise ScenarioError("design run coupling", self.coupling,
                                "applies to co-simulation only: a monolithic run has none")
        if self.solver == "cosim":
            object.__setattr__(self, "coupling", check_coupling(self.coupling or DEFAULT_COUPLING))

    @property
    def key(self) -> tuple:
        return (self.span, self.train, _speed_text(self.speed_kmh), self.damping, self.solver,
                self.coupling)

    @property
    def pair_key(self) -> tuple:
        """What a co-simulated run and its monolithic reference share."""
        return (self.span, self.train, _speed_text(self.speed_kmh), self.damping)

    def scenario(self) -> Scenario:
        """The span (preset or TOML) with the train as moving forces; EN damping if asked."""
        sc = SweepRun(self.span, self.train, "mf", self.speed_kmh).scenario()
        if not self.damping:
            return sc
        f1 = design_frequencies_hz(sc)[0]
        zeta = en_damping_percent(self.damping, table_6_6_length_m(sc.bridge)) / 100.0
        return replace(sc, bridge=sc.bridge.with_overrides(damping_ratio=zeta,
                                                           damping_frequency_hz=f1))

    def check(self) -> None:
        """Refuse, before anything runs, a span whose time step cannot carry the cut-off."""
        sc = self.scenario()
        cutoff = design_cutoff_hz(design_frequencies_hz(sc))
        if not cutoff < 0.5 / sc.time_step_s:
            raise ScenarioError(
                f"{self.span} time_step_s", sc.time_step_s,
                f"is too coarse for the EN cut-off max(30 Hz, 1.5·f1, f3) = {cutoff:.4g} Hz "
                f"(Nyquist {0.5 / sc.time_step_s:.4g} Hz): give a finer [run] time_step_s")


def design_frequencies_hz(scenario: Scenario) -> np.ndarray:
    """f1, f2, f3 [Hz] of the scenario's FE span (once per span and step in a process)."""
    return np.array(_frequencies_hz(scenario.bridge, scenario.time_step_s))


@functools.lru_cache(maxsize=32)
def _frequencies_hz(bridge, time_step_s: float) -> tuple[float, ...]:
    from bridge_fmu import BridgeModel
    return tuple(BridgeModel(bridge, time_step_s).natural_frequencies_hz(3))


def design_cutoff_hz(frequencies_hz) -> float:
    """max(30 Hz, 1.5·f1, f3) [Hz] (EN 1990 A2.4.4.2.1(4)P, EN 1991-2 6.4.6.5(3))."""
    f = np.asarray(frequencies_hz, dtype=float)
    return float(max(EN_MIN_CUTOFF_HZ, 1.5 * f[0], f[2] if f.size > 2 else 0.0))


def execute_design_run(run: DesignRun, fmu_dir: str | None = None) -> dict:
    """One passage's table row (:data:`COLUMNS`); an exception becomes a failed row.

    ``fmu_dir``: the built FMUs of a co-simulated run (None: the default folder,
    :func:`master.cosim.fmus.ensure_fmus`); a monolithic run ignores it.
    """
    from ..analysis import quasi_static_displacement

    start = time.perf_counter()
    row = dict(span=run.span, train=run.train, speed_kmh=_speed_text(run.speed_kmh),
               damping=run.damping, solver=run.solver, coupling=run.coupling)
    try:
        sc = run.scenario()
        freqs = design_frequencies_hz(sc)
        cutoff = design_cutoff_hz(freqs)
        if run.solver == "cosim":
            from ..cosim.run import run_cosim
            result = run_cosim(sc, coupling=run.coupling, fmu_dir=fmu_dir, progress=False)
        else:
            from ..reference.monolithic import run_monolithic
            result = run_monolithic(sc, progress=False)
        max_disp, peak_acc = sensor_peaks(sc, result, cutoff)
        qs = float(np.max(quasi_static_displacement(sc, result.time_s)))
        row.update(damping_ratio=f"{sc.bridge.damping_ratio:.9g}", f1_hz=f"{freqs[0]:.9g}",
                   cutoff_hz=f"{cutoff:.9g}", max_displacement_m=f"{np.max(max_disp):.9g}",
                   peak_acceleration_m_s2=f"{np.max(peak_acc):.9g}",
                   dynamic_amplification=f"{max_disp[0] / qs:.9g}",
                   sensor_x_m=join_values(sc.bridge.sensor_positions_m),
                   sensor_max_displacement_m=join_values(max_disp),
                   sensor_peak_acceleration_m_s2=join_values(peak_acc), status="ok", error="")
    except Exception as exc:  # recorded in the table; the sweep goes on
        log.warning("design sweep run %s failed: %s", run.key, exc)
        row.update({k: "" for k in COLUMNS if k not in row}, status="failed",
                   error=f"{type(exc).__name__}: {exc}".replace("\n", " "))
    row["run_time_s"] = f"{time.perf_counter() - start:.4f}"
    return row


def design_runs(spans, trains, speeds_kmh, damping: str = "", solver: str = "monolithic",
                coupling: str = "") -> list[DesignRun]:
    """Every span × train × speed with one solver (``coupling`` for ``cosim`` only)."""
    return [DesignRun(s, tr, v, damping, solver, coupling)
            for s in spans for tr in trains for v in speeds_kmh]


def row_solver(row: dict) -> str:
    """The solver of a table row (``monolithic`` for a row of a table written without one)."""
    return row.get("solver") or "monolithic"


def primary_solver(rows: list[dict]) -> str:
    """The solver a report is about: ``cosim`` if any row is co-simulated (the monolithic
    rows beside it are its reference), else ``monolithic``."""
    return "cosim" if any(row_solver(r) == "cosim" for r in rows) else "monolithic"


def solver_text(rows: list[dict], solver: str) -> str:
    """A sentence saying which solver produced ``rows``' numbers."""
    if solver != "cosim":
        return ("Solver: the monolithic reference (span and moving forces stepped as one "
                "system, master/reference/monolithic.py).")
    couplings = sorted({r["coupling"] for r in rows if row_solver(r) == "cosim"})
    return ("Solver: co-simulation of the FMUs (Bridge.fmu and AxleLoads.fmu for an axle-list "
            f"train, one FMU per car for car letters), coupling {', '.join(couplings)}; every "
            "number below is co-simulated, the monolithic reference ran beside each run for the "
            "comparison at the end of each span.")


@dataclass(frozen=True)
class SolverDifference:
    """Co-simulated rows of one span against their monolithic references.

    ``acceleration`` and ``displacement``: the largest relative difference
    |cosim − monolithic| / |monolithic| of the peak deck acceleration and of the max
    displacement over every paired row and every sensor, ``*_at`` (train, speed [km/h])
    where; ``pairs`` the rows compared, ``unpaired`` co-simulated rows without an ok
    reference (or failed themselves).
    """

    pairs: int
    unpaired: int
    acceleration: float
    acceleration_at: tuple[str, float] | None
    displacement: float
    displacement_at: tuple[str, float] | None


def _relative_difference(cosim: str, reference: str) -> float:
    c = np.array([float(v) for v in cosim.split(";")])
    m = np.array([float(v) for v in reference.split(";")])
    if c.shape != m.shape:
        return math.inf
    diff = np.abs(c - m)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(diff == 0.0, 0.0, diff / np.abs(m))
    return float(np.max(rel))


def solver_differences(rows: list[dict]) -> dict[str, SolverDifference]:
    """Per span with co-simulated rows: :class:`SolverDifference` against the monolithic rows
    of the same span, train, speed and damping."""
    def pair(r):
        return (r["span"], r["train"], r["speed_kmh"], r["damping"])

    reference = {pair(r): r for r in rows
                 if row_solver(r) == "monolithic" and r["status"] == "ok"}
    out = {}
    for span in dict.fromkeys(r["span"] for r in rows if row_solver(r) == "cosim"):
        cosim = [r for r in rows if r["span"] == span and row_solver(r) == "cosim"]
        pairs = [(r, reference[pair(r)]) for r in cosim
                 if r["status"] == "ok" and pair(r) in reference]
        worst = {}
        for column in ("sensor_peak_acceleration_m_s2", "sensor_max_displacement_m"):
            best = (0.0, None)
            for c, m in pairs:
                d = _relative_difference(c[column], m[column])
                if best[1] is None or d > best[0]:
                    best = (d, (c["train"], float(c["speed_kmh"])))
            worst[column] = best if pairs else (math.nan, None)
        (acc, acc_at), (disp, disp_at) = (worst["sensor_peak_acceleration_m_s2"],
                                          worst["sensor_max_displacement_m"])
        out[span] = SolverDifference(len(pairs), len(cosim) - len(pairs), acc, acc_at,
                                     disp, disp_at)
    return out


def comparison_line(diff: SolverDifference) -> str:
    """The report's line of a span's co-simulation against the monolithic reference."""
    if not diff.pairs:
        return (f"Co-simulation against the monolithic reference: no pair to compare "
                f"({diff.unpaired} co-simulated rows without an ok reference).")
    def value(rel, where):
        if rel == 0.0:
            return "0 (equal in the table's 9 significant digits)"
        return f"{rel:.2e} ({where[0]}, {where[1]:g} km/h)"
    return (f"Co-simulation against the monolithic reference ({diff.pairs} runs paired"
            + (f", {diff.unpaired} not" if diff.unpaired else "") + ", every sensor): max "
            f"relative difference of the peak deck acceleration "
            f"{value(diff.acceleration, diff.acceleration_at)}, of the max displacement "
            f"{value(diff.displacement, diff.displacement_at)} (the table keeps 9 significant "
            "digits: below about 1e-8 a difference is the rounding of the two values).")


def upgrade_legacy_table(path: Path) -> int | None:
    """Rewrite a design table written before it recorded the solver (header
    :data:`LEGACY_COLUMNS`) with ``solver = monolithic`` and an empty ``coupling`` on every
    row (the design sweep ran the monolithic reference only then); returns the rows kept,
    or None when ``path`` is not such a table (missing, current, or foreign: the sweep's
    :class:`~master.studies.sweep.ResultTable` refuses a foreign header naming the file).
    The new table is written beside it and moved over it, so an interruption loses nothing.
    """
    path = Path(path)
    if not path.is_file():
        return None
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or tuple(reader.fieldnames) != LEGACY_COLUMNS:
            return None
        rows = [dict(r, solver="monolithic", coupling="") for r in reader
                if None not in r.values() and r.get("status") in ("ok", "failed")]
    new = path.with_name(path.name + ".upgrade")
    ResultTable(new, COLUMNS).rewrite(rows)
    os.replace(new, path)
    log.warning("%s was written before the design table recorded the solver: its %d rows are "
                "monolithic and kept as such (solver column added)", path, len(rows))
    return len(rows)


@dataclass(frozen=True)
class Governing:
    """The largest value of one measure over every train and speed of a span."""

    train: str
    speed_kmh: float
    value: float


def governing(rows: list[dict], column: str) -> Governing | None:
    """The row with the largest ``column`` among the ok rows (None if none)."""
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return None
    best = max(ok, key=lambda r: float(r[column]))
    return Governing(best["train"], float(best["speed_kmh"]), float(best[column]))


def envelope(rows: list[dict], column: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Speeds [km/h], the largest ``column`` over the trains at each, and the train giving it."""
    by_speed: dict[float, tuple[float, str]] = {}
    for r in rows:
        if r["status"] != "ok":
            continue
        v, value = float(r["speed_kmh"]), float(r[column])
        if v not in by_speed or value > by_speed[v][0]:
            by_speed[v] = (value, r["train"])
    speeds = np.array(sorted(by_speed))
    return (speeds, np.array([by_speed[v][0] for v in speeds]),
            [by_speed[v][1] for v in speeds])


def design_report(rows: list[dict], track: str, line_speed_kmh: float | None,
                  damping: str, solver: str | None = None) -> str:
    """Markdown: per span, the governing train and speed, the limit, each train's maxima.

    Every number is from the rows of ``solver`` (None: :func:`primary_solver`); with
    co-simulated rows each span ends with its :func:`comparison_line` against the
    monolithic rows of the same runs.
    """
    limit = LIMITS_M_S2[track]
    solver = solver or primary_solver(rows)
    differences = solver_differences(rows) if solver == "cosim" else {}
    rows = [r for r in rows if row_solver(r) == solver]
    lines = ["# Design-train sweep (EN 1991-2 6.4.6, EN 1990 A2.4.4.2.1)", "",
             solver_text(rows, solver), "",
             "Moving forces; vertical quantities positive downward.  Peak deck acceleration: "
             "zero-phase 4th-order Butterworth low-pass (forward and backward) at "
             "max(30 Hz, 1.5·f1, f3) (EN 1990 A2.4.4.2.1(4)P, EN 1991-2 6.4.6.5(3)), peak over "
             "the forced window, largest over the span's sensors.  Limit "
             f"{limit:g} m/s² ({track} track, EN 1990 A2.4.4.2.1(4)P).", ""]
    if line_speed_kmh is not None:
        lines += [f"Line speed {line_speed_kmh:g} km/h; speeds up to the maximum design speed "
                  f"1.2 × {line_speed_kmh:g} = {EN_DESIGN_SPEED_FACTOR * line_speed_kmh:g} "
                  "km/h (EN 1991-2 6.4.6.2(1)).", ""]
    lines += ["Damping: " + (f"lower bound of EN 1991-2 6.4.6.3.1 Table 6.6, span type "
                             f"'{damping}'" if damping else "the span's own") + ".", ""]
    spans = list(dict.fromkeys(r["span"] for r in rows))
    for span in spans:
        group = [r for r in rows if r["span"] == span]
        ok = [r for r in group if r["status"] == "ok"]
        failed = len(group) - len(ok)
        lines += [f"## {Path(span).stem}", ""]
        if not ok:
            lines += [f"All {len(group)} runs failed; first error: {group[0]['error']}", ""]
            if span in differences:
                lines += [comparison_line(differences[span]), ""]
            continue
        f1, cutoff, zeta = (float(ok[0][k]) for k in ("f1_hz", "cutoff_hz", "damping_ratio"))
        h = DesignRun(span, ok[0]["train"], float(ok[0]["speed_kmh"])).scenario().time_step_s
        lines += [f"f1 = {f1:.4g} Hz, filter cut-off {cutoff:.4g} Hz, damping ratio "
                  f"ζ = {100 * zeta:.4g} %, time step {h:g} s ({1 / (h * cutoff):.3g} steps "
                  f"per period at the cut-off, {1 / (h * f1):.3g} at f1); {len(ok)} runs"
                  + (f" ({failed} failed, not counted)" if failed else "") + ".", ""]
        acc, disp = governing(ok, "peak_acceleration_m_s2"), governing(ok, "max_displacement_m")
        verdict = "within" if acc.value <= limit else "EXCEEDS"
        lines += ["| measure | governing train | at speed [km/h] | value | limit | ratio |",
                  "|---|---|---|---|---|---|",
                  f"| peak deck acceleration [m/s²] | {acc.train} | {acc.speed_kmh:g} | "
                  f"{acc.value:.4g} | {limit:g} | {acc.value / limit:.3g} ({verdict}) |",
                  f"| max deck displacement [mm] | {disp.train} | {disp.speed_kmh:g} | "
                  f"{1e3 * disp.value:.4g} | – | – |", ""]
        speeds = [float(r["speed_kmh"]) for r in ok]
        lines += ["| train | D [m] | resonance speeds f1·D/i in the range [km/h] | "
                  "peak acc. [m/s²] | at [km/h] | max disp. [mm] | at [km/h] |",
                  "|---|---|---|---|---|---|---|"]
        for train in dict.fromkeys(r["train"] for r in ok):
            mine = [r for r in ok if r["train"] == train]
            a, d = governing(mine, "peak_acceleration_m_s2"), governing(mine, "max_displacement_m")
            D = _regular_length(train)
            res = ", ".join(f"{3.6 * f1 * D / i:.4g} (i = {i})" for i in ORDERS
                            if D and min(speeds) <= 3.6 * f1 * D / i <= max(speeds)) or "–"
            lines.append(f"| {train} | {D if D else '–'} | {res} | {a.value:.4g} | "
                         f"{a.speed_kmh:g} | {1e3 * d.value:.4g} | {d.speed_kmh:g} |")
        lines.append("")
        if span in differences:
            lines += [comparison_line(differences[span]), ""]
    return "\n".join(lines)


def _regular_length(train: str) -> float | None:
    from vehicle_fmu.train import train_from_spec
    try:
        return train_from_spec(train).regular_length_m
    except Exception:   # a train file that moved since the run: no D to show
        return None


def write_design_figures(rows: list[dict], out_dir: Path, track: str,
                         solver: str | None = None) -> list[Path]:
    """One figure per span: envelopes and every train's curve of acceleration and displacement,
    from the rows of ``solver`` (None: :func:`primary_solver`), named in the title."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    solver = solver or primary_solver(rows)
    rows = [r for r in rows if row_solver(r) == solver]
    by = ("monolithic reference" if solver == "monolithic" else
          "co-simulation, " + ", ".join(sorted({r["coupling"] for r in rows})))
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for span in dict.fromkeys(r["span"] for r in rows):
        ok = [r for r in rows if r["span"] == span and r["status"] == "ok"]
        if not ok:
            continue
        f1 = float(ok[0]["f1_hz"])
        trains = list(dict.fromkeys(r["train"] for r in ok))
        colours = plt.cm.tab10(np.linspace(0, 1, max(len(trains), 2)))
        fig, (ax_a, ax_d) = plt.subplots(2, 1, figsize=(12, 8), sharex=True)
        top = max(float(r["speed_kmh"]) for r in ok)
        low = min(float(r["speed_kmh"]) for r in ok)
        for colour, train in zip(colours, trains):
            pts = sorted((float(r["speed_kmh"]), float(r["peak_acceleration_m_s2"]),
                          float(r["max_displacement_m"])) for r in ok if r["train"] == train)
            v, a, d = (np.array(x) for x in zip(*pts))
            ax_a.plot(v, a, color=colour, lw=0.8, alpha=0.8, label=train)
            ax_d.plot(v, 1e3 * d, color=colour, lw=0.8, alpha=0.8)
            D = _regular_length(train)
            for i in ORDERS:
                if D and low <= 3.6 * f1 * D / i <= top:
                    ax_a.plot([3.6 * f1 * D / i], [1.0], marker="v", color=colour, ms=6,
                              clip_on=False, transform=ax_a.get_xaxis_transform())
        for ax, column, scale in ((ax_a, "peak_acceleration_m_s2", 1.0),
                                  (ax_d, "max_displacement_m", 1e3)):
            v, env, _ = envelope(ok, column)
            ax.plot(v, scale * env, color="k", lw=2.0, label="envelope" if ax is ax_a else None)
            ax.set_ylim(bottom=0.0)
            ax.grid(True, lw=0.3)
        for name, limit in LIMITS_M_S2.items():
            ax_a.axhline(limit, color="tab:red" if name == track else "0.6",
                         ls="--", lw=1.2 if name == track else 0.8,
                         label=f"EN 1990 A2.4.4.2.1 limit, {name} ({limit:g} m/s²)")
        acc = governing(ok, "peak_acceleration_m_s2")
        ax_a.plot([acc.speed_kmh], [acc.value], "o", mfc="none", mec="k", ms=10)
        ax_a.annotate(f"{acc.train}, {acc.speed_kmh:g} km/h", (acc.speed_kmh, acc.value),
                      textcoords="offset points", xytext=(6, 6), fontsize=8)
        ax_a.set_ylabel(f"peak deck acceleration [m/s²]\nlow-pass {float(ok[0]['cutoff_hz']):.3g}"
                        " Hz, forced window")
        ax_d.set_ylabel("max deck displacement [mm]\n(downward)")
        ax_d.set_xlabel("speed [km/h]   (▼ on the upper axis: resonance speeds f1·D/i of each "
                        "train, i = 1..4)")
        ax_a.set_title(f"{Path(span).stem}: design trains ({by}), f1 = {f1:.3g} Hz, ζ = "
                       f"{100 * float(ok[0]['damping_ratio']):.3g} %")
        ax_a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        fig.tight_layout()
        path = out_dir / f"design_trains_{Path(span).stem}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        paths.append(path)
    return paths


def design_sweep_main(args) -> int:
    """``sweep --trains ...``: the design-train sweep (see the module docstring)."""
    spans = [s.strip() for s in args.spans.split(",") if s.strip()]
    trains = expand_trains(args.trains)
    if args.models is not None and [m.strip() for m in args.models.split(",")] != ["mf"]:
        raise ScenarioError("sweep --models", args.models,
                            "must be mf with --trains: the design trains are moving forces")
    if args.solver not in SOLVERS:
        raise ScenarioError("sweep --solver", args.solver,
                            f"is not a solver of the design sweep (known: {', '.join(SOLVERS)})")
    coupling = check_coupling(args.coupling) if args.solver == "cosim" else ""
    from .sweep import parse_speeds
    speeds = [] if args.speeds is None else parse_speeds(args.speeds)   # e.g. finer near resonance
    if args.line_speed_kmh is not None:
        speeds = sorted(set(speeds) | set(design_speeds_kmh(
            args.line_speed_kmh, args.speed_step_kmh, args.speed_min_kmh)))
    elif not speeds:
        raise ScenarioError("sweep --line-speed-kmh", None,
                            "is required with --trains (or give --speeds)")
    damping = args.en_damping or ""
    # co-simulated runs first (the longer ones), then, with cosim, their monolithic references
    runs = design_runs(spans, trains, speeds, damping, args.solver, coupling)
    if args.solver == "cosim":
        runs += design_runs(spans, trains, speeds, damping)
    for span in spans:           # validate every span and train before anything runs
        for train in trains:
            DesignRun(span, train, speeds[-1], damping).check()
    out = Path(args.output)
    start = time.perf_counter()
    upgrade_legacy_table(out / TABLE_NAME)
    rows = run_sweep(runs, out / TABLE_NAME, workers=args.workers, scheduler=args.scheduler,
                     retry_failed=args.retry_failed, fmu_dir=args.fmu_dir,
                     execute=execute_design_run, columns=COLUMNS, key_columns=KEY_COLUMNS)
    report = design_report(rows, args.track, args.line_speed_kmh, damping, args.solver)
    (out / "design_trains.md").write_text(report + "\n")
    figures = write_design_figures(rows, out, args.track, args.solver)
    failed = sum(r["status"] != "ok" for r in rows)
    print(report)
    print(f"{len(rows)} runs ({failed} failed) in {out / TABLE_NAME}; "
          f"{time.perf_counter() - start:.1f} s; figures: {', '.join(str(p) for p in figures)}")
    return 1 if failed else 0

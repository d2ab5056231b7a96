"""Blind test of the diagnosis: hidden truths, diagnosed from the campaign folder alone.

``python -m master blind --cases N --seed S`` draws N cases
(:func:`draw_cases`), writes each campaign with its answer *beside* the
folder, runs the diagnosis on the folder as a separate step — a function
that is given only the folder path (default) or a ``python -m master
diagnose`` subprocess (``--subprocess``) — reads its ``report.json`` and
only then opens the answer to score it (:func:`score`).

Case kinds (interleaved so that any N mixes them):

* ``clear`` — one catalogue effect at a clearly visible size (every effect in turn);
* ``none`` — no effect: only the field model's own differences (Hertz
  contact, finer step, noise, offset);
* ``near_floor`` — one effect at a size close to the noise floor (``none``
  or the effect both count as acceptable);
* ``confounded`` — ``support_flexibility`` or ``bridge_stiffness`` at sizes
  that shift f1 alike (the verdict or its ``confounded_with`` must hold the truth);
* ``outside`` — an effect outside the catalogue (added mass, accelerometer
  gain, detector offset): ``unexplained`` is the right answer.

``vehicle_dynamics`` cases are diagnosed with a poorer baseline load model
(``mf``) than the field's two-mass oscillators: that is what the effect
means; every other case uses the default ``tmo`` baseline.

Fields (``--field``): ``old`` is the field of :mod:`.truth` and :mod:`.synth`
(the model's mesh, damping law and effect shapes; one sensor); ``independent``
is :mod:`master.diagnosis.field` (finer mesh and step, Rayleigh damping,
drawn effect shapes, sensor chains, three sensors, mixed compositions and
temperatures; cases of :mod:`.field.cases`: single effects, pairs, none,
outside the catalogue); ``both`` runs the two and reports them apart.  On
the independent field a case is scored on the report's ``verdicts``
(format 2; the version-1 ``verdict`` where they are absent): singles top-1,
pairs both named and no false third, none without a verdict, outside
``unexplained`` and never a wrong effect, the main parameter's relative
error and whether its 90 % interval holds the true value, the held-out
shrink against the oracle's (every true catalogue effect added to the
diagnosis's model with its catalogue parameters and the nuisance values the
model can take: ramp and joint length, the very rail profile, the flat's
wheelset and phases), and the time per campaign.

Scores: top-1 accuracy on clear cases, a confusion matrix (truth × verdict),
the relative parameter error of correct verdicts, false verdicts on
no-effect cases, and the held-out shrink against the oracle's — the shrink
that the true effect with its true parameters (and nuisance values) gives
in the diagnosis's own model on the same held-out passages.
"""
from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .effects import CATALOGUE
from .field.cases import effect_parameters
from .campaign import read_campaign
from .context import prepare_context
from .gap import gap_of
from .models import simulate
from .synth import FieldSettings, answer_path_for, synthesize

log = logging.getLogger(__name__)

CLEAR_ORDER = ("entry_step", "damping", "rail_joint", "payload", "bridge_stiffness",
               "track_irregularity", "speed_error", "support_flexibility", "wheel_flat",
               "vehicle_dynamics")
KIND_PATTERN = ("clear", "none", "clear", "outside", "clear", "near_floor", "clear",
                "confounded", "clear", "none", "clear", "outside", "clear", "clear", "pair")
# Two effects at once on the old field (cycled); the second one's parameters drawn like a clear case.
OLD_PAIRS = (("entry_step", "payload"), ("rail_joint", "bridge_stiffness"), ("damping", "entry_step"))
OUTSIDE = ("added_mass", "sensor_gain", "detector_offset")
BASE_SPEEDS_KMH = (20.0, 30.0, 40.0, 50.0, 60.0)


@dataclass
class BlindCase:
    """One blind case: what the synthesiser gets (the answer stays with it)."""

    name: str
    kind: str
    effect: str
    parameters: dict
    speeds_kmh: list
    seed: int
    baseline_model: str = "tmo"
    bridge: str = "KO30"
    composition: str = "RSSR"
    sensors: str | None = None          # a layout of synth.SENSOR_LAYOUTS (None: one sensor)
    extra_effects: list = field(default_factory=list)   # [(id, params)] beside ``effect``
    compositions: list | None = None    # per-passage compositions (None: the campaign's)


def _sign(rng):
    return 1.0 if rng.uniform() < 0.5 else -1.0


def _near_floor(rng, span_m):
    effect = ("entry_step", "damping", "payload", "rail_joint")[int(rng.integers(0, 4))]
    if effect == "entry_step":
        return effect, {"height_m": _sign(rng) * rng.uniform(2e-4, 4e-4)}
    if effect == "damping":
        return effect, {"ratio": 0.0117 * rng.uniform(1.05, 1.1)}
    if effect == "payload":
        return effect, {"mass_per_car_kg": rng.uniform(200.0, 500.0)}
    return effect, {"x_m": rng.uniform(5.0, span_m - 5.0), "depth_m": rng.uniform(2e-4, 4e-4)}


def _outside(rng, k):
    effect = OUTSIDE[k % len(OUTSIDE)]
    if effect == "added_mass":
        return effect, {"factor": rng.uniform(1.1, 1.25)}
    if effect == "sensor_gain":
        return effect, {"gain": rng.uniform(1.2, 1.4) if rng.uniform() < 0.5 else rng.uniform(0.65, 0.8)}
    return effect, {"offset_s": _sign(rng) * rng.uniform(0.05, 0.15)}


def draw_cases(n: int, seed: int, span_m: float = 30.0, layout: str | None = "quarters",
               mixed_compositions: bool = True) -> list[BlindCase]:
    """``n`` cases drawn reproducibly from ``seed``; ``layout``: the sensors of every case
    (a layout of :data:`master.diagnosis.synth.SENSOR_LAYOUTS`; None: one mid-span sensor),
    ``mixed_compositions``: every second passage runs an RSR (after the case's draws, so the
    draws of the effects stay those of the one-sensor blind test)."""
    rng = np.random.default_rng(seed)
    cases = []
    n_clear = n_out = 0
    for k in range(n):
        kind = KIND_PATTERN[k % len(KIND_PATTERN)]
        speeds = [round(v + rng.uniform(-2.0, 2.0), 1) for v in BASE_SPEEDS_KMH]
        case_seed = int(rng.integers(0, 2**31 - 1))
        baseline = "tmo"
        if kind == "clear":
            effect = CLEAR_ORDER[n_clear % len(CLEAR_ORDER)]
            n_clear += 1
            params = effect_parameters(effect, rng, span_m)
            if effect == "vehicle_dynamics":
                baseline = "mf"
        elif kind == "none":
            effect, params = "none", {}
        elif kind == "near_floor":
            effect, params = _near_floor(rng, span_m)
        elif kind == "pair":
            first, second = OLD_PAIRS[(k // len(KIND_PATTERN)) % len(OLD_PAIRS)]
            effect, params = first, effect_parameters(first, rng, span_m)
            extra = [[second, effect_parameters(second, rng, span_m)]]
        elif kind == "confounded":
            if rng.uniform() < 0.5:
                effect, params = "bridge_stiffness", {"factor": rng.uniform(0.9, 0.95)}
            else:
                effect, params = "support_flexibility", {
                    "stiffness_N_per_m": float(np.exp(rng.uniform(np.log(1e9), np.log(3e9))))}
        else:
            effect, params = _outside(rng, n_out)
            n_out += 1
        case = BlindCase(f"case{k + 1:02d}", kind, effect, params, speeds, case_seed, baseline,
                         sensors=layout, extra_effects=extra if kind == "pair" else [])
        if mixed_compositions:
            case.compositions = ["RSSR", "RSR"]
        cases.append(case)
    return cases


def synth_case(case: BlindCase, work: Path, settings: FieldSettings = FieldSettings()) -> Path:
    folder = work / case.name
    effects = [] if case.effect == "none" else [(case.effect, case.parameters)]
    effects += [tuple(e) for e in case.extra_effects]
    extra = {}
    if case.sensors is not None:
        extra["sensors"] = case.sensors
    if case.compositions:
        extra["compositions"] = case.compositions
    synthesize(folder, case.bridge, case.composition, case.speeds_kmh, effects, case.seed,
               settings, **extra)
    return folder


def _synth_task(shared, case_dict):
    work, settings = shared
    case = BlindCase(**case_dict)
    return str(synth_case(case, Path(work), FieldSettings(**settings)))


def run_diagnosis(folder: Path, out: Path, baseline_model: str, executor=None,
                  use_subprocess: bool = False, scheduler: str | None = None) -> dict:
    """Diagnose ``folder`` knowing nothing but its path; returns the written report.json."""
    if use_subprocess:
        cmd = [sys.executable, "-m", "master", "diagnose", str(folder), "-o", str(out),
               "--baseline-model", baseline_model, "--no-fmu-check"]
        if scheduler:
            cmd += ["--scheduler", scheduler]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"diagnose {folder} failed: {done.stderr.strip()[-500:]}")
    else:
        from .diagnose import diagnose
        diagnose(folder, out, baseline_model=baseline_model, executor=executor, check_fmus=False)
    return json.loads((out / "report.json").read_text())


def oracle_shrink(folder: Path, answer: dict, baseline_model: str, report: dict) -> float | None:
    """Held-out shrink of the *true* effect in the diagnosis's own model (None if outside)."""
    effect = answer["effect"]
    if effect == "none" or effect not in CATALOGUE:
        return None
    campaign = read_campaign(folder)
    ctx = prepare_context(campaign, baseline_model)
    effects = answer.get("effects") or [{"effect": effect, "parameters": answer["parameters"],
                                         "nuisance": answer.get("nuisance", {})}]
    setup = ctx.setup
    for e in effects:       # every true catalogue effect, with its nuisance values
        if e["effect"] not in CATALOGUE:
            continue
        true_effect = CATALOGUE[e["effect"]]
        params = true_effect.in_linear_model({**e["parameters"], **e.get("nuisance", {})})
        setup = true_effect.apply(setup, params, check_range=False)
    preds = [simulate(setup, p) for p in ctx.held()]
    after = gap_of(ctx.held(), preds)
    before = report["gap"]["holdout_before"]
    return 1.0 - after / before


def parameter_error(effect: str, truth: dict, found: dict) -> float | None:
    """Relative error of the effect's main parameter (:meth:`Effect.parameter_error`)."""
    return CATALOGUE[effect].parameter_error(truth, found)


@dataclass
class CaseResult:
    name: str
    kind: str
    truth: str
    parameters: dict
    verdict: str
    confounded_with: list
    found: dict
    correct: bool
    acceptable: bool
    parameter_error: float | None
    shrink: float | None
    oracle_shrink: float | None
    gap_before: float
    gap_after: float
    floor: float
    diagnose_s: float
    extra: dict = field(default_factory=dict)


def score(case: BlindCase, answer: dict, report: dict, oracle: float | None, seconds: float) -> CaseResult:
    verdict = report["verdict"]
    truth = answer["effect"]
    expected = answer["expected_verdict"]
    found = next((c["parameters"] for c in report["candidates"] if c["effect"] == verdict), {})
    chosen = next((c for c in report["candidates"] if c["effect"] == verdict), None)
    correct = verdict == expected
    if case.kind == "pair":     # both named (format 2 verdicts), nothing else
        named = {v["effect"] for v in report_verdicts(report)}
        truths = {e["effect"] for e in answer.get("effects", [])}
        correct = truths <= named and not named - truths
        acceptable = correct
    elif case.kind == "near_floor":
        acceptable = verdict in (truth, "none")
    elif case.kind == "confounded":
        acceptable = truth == verdict or truth in report["confounded_with"]
    else:
        acceptable = correct
    perr = parameter_error(truth, answer["parameters"], found) if correct and truth in CATALOGUE else None
    return CaseResult(case.name, case.kind, truth, answer["parameters"], verdict,
                      report["confounded_with"], found, correct, acceptable, perr,
                      chosen["shrink"] if chosen else 0.0, oracle,
                      report["gap"]["holdout_before"], report["gap"]["holdout_after"],
                      report["noise_floor"]["holdout"], seconds)


def summarise(results: list[CaseResult]) -> dict:
    clear = [r for r in results if r.kind == "clear"]
    none = [r for r in results if r.kind == "none"]
    outside = [r for r in results if r.kind == "outside"]
    near = [r for r in results if r.kind == "near_floor"]
    conf = [r for r in results if r.kind == "confounded"]
    perr = [r.parameter_error for r in results if r.parameter_error is not None]
    pairs = [(r.shrink, r.oracle_shrink) for r in results
             if r.kind in ("clear", "confounded") and r.oracle_shrink is not None]
    verdicts = sorted({r.verdict for r in results})
    matrix = {t: {v: sum(1 for r in results if r.truth == t and r.verdict == v) for v in verdicts}
              for t in sorted({r.truth for r in results})}
    med = lambda xs: float(np.median(xs)) if xs else math.nan
    return {
        "cases": len(results),
        "top1_clear": (sum(r.correct for r in clear), len(clear)),
        "false_verdicts_none": (sum(r.verdict != "none" for r in none), len(none)),
        "unexplained_outside": (sum(r.verdict == "unexplained" for r in outside), len(outside)),
        "wrong_effect_outside": (sum(r.verdict not in ("unexplained", "none") for r in outside),
                                 len(outside)),
        "near_floor_acceptable": (sum(r.acceptable for r in near), len(near)),
        "confounded_acceptable": (sum(r.acceptable for r in conf), len(conf)),
        "median_parameter_error": med(perr),
        "parameter_errors": perr,
        "median_shrink": med([p[0] for p in pairs]),
        "median_oracle_shrink": med([p[1] for p in pairs]),
        "shrink_ratio": (med([p[0] for p in pairs]) / med([p[1] for p in pairs])
                         if pairs and med([p[1] for p in pairs]) > 0 else math.nan),
        "confusion": matrix,
        "median_diagnose_s": med([r.diagnose_s for r in results]),
    }


def format_table(results: list[CaseResult], summary: dict, seconds: float, command: str) -> str:
    lines = [f"blind test: {command}", "",
             f"{'case':7s} {'kind':10s} {'truth':20s} {'verdict':20s} {'ok':3s} {'param err':>9s} "
             f"{'shrink':>7s} {'oracle':>7s} {'gap':>7s} {'floor':>7s} {'t [s]':>6s}"]
    for r in results:
        pe = f"{r.parameter_error:.1%}" if r.parameter_error is not None else "-"
        orc = f"{r.oracle_shrink:.3f}" if r.oracle_shrink is not None else "-"
        v = r.verdict + ("~" + "+".join(r.confounded_with) if r.confounded_with else "")
        lines.append(f"{r.name:7s} {r.kind:10s} {r.truth:20s} {v[:20]:20s} "
                     f"{'yes' if r.acceptable else 'NO':3s} {pe:>9s} {r.shrink or 0:7.3f} {orc:>7s} "
                     f"{r.gap_before:7.4f} {r.floor:7.4f} {r.diagnose_s:6.0f}")
    s = summary
    frac = lambda p: f"{p[0]}/{p[1]}" + (f" ({p[0] / p[1]:.0%})" if p[1] else "")
    lines += ["", "targets and results",
              f"  top-1 accuracy, clear single effects (>= 90 %): {frac(s['top1_clear'])}",
              f"  false verdicts on no-effect cases (<= 10 %):   {frac(s['false_verdicts_none'])}",
              f"  outside the catalogue -> unexplained (most):   {frac(s['unexplained_outside'])}"
              f"  (a wrong effect: {frac(s['wrong_effect_outside'])})",
              f"  near the noise floor, none or the effect:      {frac(s['near_floor_acceptable'])}",
              f"  confounded pair, truth in verdict/confounds:   {frac(s['confounded_acceptable'])}",
              f"  median relative parameter error (<= 15 %):     {s['median_parameter_error']:.1%}",
              f"  median held-out shrink / oracle (>= 80 %):     {s['median_shrink']:.3f} / "
              f"{s['median_oracle_shrink']:.3f} = {s['shrink_ratio']:.0%}",
              f"  median diagnose time per campaign: {s['median_diagnose_s']:.0f} s; "
              f"total {seconds:.0f} s", "", "confusion matrix (rows: truth, columns: verdict)"]
    cols = sorted({v for row in s["confusion"].values() for v, n in row.items()})
    short = {c: c[:10] for c in cols}
    lines.append(f"{'':20s} " + " ".join(f"{short[c]:>10s}" for c in cols))
    for t, row in s["confusion"].items():
        lines.append(f"{t:20s} " + " ".join(f"{row.get(c, 0) or '.':>10}" for c in cols))
    return "\n".join(lines)


FAILED_REPORT = {"verdict": "failed", "verdicts": [], "confounded_with": [], "candidates": [],
                 "gap": {"holdout_before": math.nan, "holdout_after": math.nan},
                 "noise_floor": {"holdout": math.nan}}


def _diagnose_case(case, folder: Path, out: Path, ex, use_subprocess: bool, scheduler
                   ) -> tuple[dict, float]:
    """(report, seconds) of one blind case; a failed diagnosis is scored, not raised."""
    t0 = time.perf_counter()
    try:
        report = run_diagnosis(folder, out, case.baseline_model, executor=ex,
                               use_subprocess=use_subprocess, scheduler=scheduler)
    except Exception as exc:  # scored as a failure, the blind test goes on
        log.error("%s: diagnosis failed: %s", case.name, exc)
        report = json.loads(json.dumps(FAILED_REPORT))
    return report, time.perf_counter() - t0


def _oracle(name: str, report: dict, compute):
    """The oracle's shrink (``compute()``), None where the diagnosis or the oracle failed."""
    if report["verdict"] == "failed":
        return None
    try:
        return compute()
    except Exception as exc:
        log.warning("%s: oracle failed: %s", name, exc)
        return None


def _save_results(work: Path, results) -> None:
    (work / "blind_results.json").write_text(json.dumps(
        [asdict(r) for r in results], indent=1, default=str))


def blind(n_cases: int, seed: int, work: Path, scheduler: str | None = None, workers: int = 2,
          use_subprocess: bool = False, settings: FieldSettings = FieldSettings()) -> tuple:
    """Run the blind test; returns (results, summary, table)."""
    from ..fanout import fan_out
    start = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    cases = draw_cases(n_cases, seed)
    results = []
    with fan_out(workers, scheduler) as ex:
        todo = [c for c in cases if not (work / c.name / "campaign.json").exists()
                or not answer_path_for(work / c.name).exists()]
        if todo:
            log.info("synthesising %d campaigns", len(todo))
            ex.map(_synth_task, [asdict(c) for c in todo], shared=(str(work), asdict(settings)))
        address = ex.address
        for case in cases:
            folder = work / case.name
            out = work / f"{case.name}.diagnosis"
            report, seconds = _diagnose_case(case, folder, out, ex, use_subprocess,
                                             address or scheduler)
            answer = json.loads(answer_path_for(folder).read_text())   # opened only now
            oracle = _oracle(case.name, report, lambda: oracle_shrink(
                folder, answer, case.baseline_model, report))
            res = score(case, answer, report, oracle, seconds)
            results.append(res)
            log.info("%s %s: truth %s, verdict %s (%.0f s)", case.name, case.kind, res.truth,
                     res.verdict, seconds)
            _save_results(work, results)
    summary = summarise(results)
    table = format_table(results, summary, time.perf_counter() - start,
                         f"python -m master blind --cases {n_cases} --seed {seed}")
    (work / "blind_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (work / "blind_table.txt").write_text(table + "\n")
    return results, summary, table


# -- the independent field ------------------------------------------------------------------
FIELDS = ("old", "independent", "both")


def report_verdicts(report: dict) -> list[dict]:
    """Every effect the report names (format 2 ``verdicts``; from format 1's ``verdict`` and
    its candidate where they are absent): [{"effect", "parameters", "intervals"}]."""
    if "verdicts" in report:
        return [dict(v) for v in report["verdicts"]]
    verdict = report.get("verdict")
    if verdict in (None, "none", "unexplained", "failed"):
        return []
    cand = next((c for c in report.get("candidates", []) if c["effect"] == verdict), {})
    return [{"effect": verdict, "parameters": cand.get("parameters", {}),
             "intervals": cand.get("intervals", {})}]


def _model_parameters(effect_id: str, params: dict, hidden: dict, answer: dict, setup) -> dict:
    """The true effect as the diagnosis's model can take it (the oracle): catalogue
    parameters and the nuisance values of the field's realisation the model has."""
    from vehicle_fmu.cars import WHEELSETS_PER_CAR
    from .field.profiles import SpectrumIrregularity
    h = next((x for x in hidden.get("effects", []) if x.get("effect") == effect_id), {})
    out = dict(params)
    if effect_id == "entry_step":
        out["ramp_m"] = h.get("ramp_m", 0.3)
        if "start_m" in h:        # the field's ramp starts there; the model's is centred
            out["x_m"] = h["start_m"] + 0.5 * out["ramp_m"]
    elif effect_id == "rail_joint":
        out["length_m"] = h.get("length_m", 1.0)
    elif effect_id == "track_irregularity":
        out["profile"] = SpectrumIrregularity(params["rms_m"], h["x_start_m"], h["x_end_m"],
                                              h["family"], h["spectrum"], h["wavelength_min_m"],
                                              h["wavelength_max_m"], h["seed"])
    elif effect_id == "support_flexibility" and "support_stiffness_N_per_m" in hidden:
        k = hidden["support_stiffness_N_per_m"]
        out["stiffness_N_per_m"] = float(math.sqrt(k[0] * k[1]))
    elif effect_id == "wheel_flat":
        ws = int(h["wheelset"])
        radius = setup.train.cars[min(ws // WHEELSETS_PER_CAR, len(setup.train.cars) - 1)].wheel_radius_m
        fresh = 2.0 * math.sqrt(2.0 * radius * params["depth_m"])
        # the model's flat centred where the field's rounded one is
        out["wheelset"] = ws
        out["phase_m"] = [q["flat_phase_m"] + 0.5 * (q["flat_length_m"] - fresh)
                          for q in hidden["passages"]]
    return out


def oracle_shrink_field(folder: Path, answer: dict, baseline_model: str, report: dict
                        ) -> float | None:
    """Held-out shrink of the true catalogue effects added to the diagnosis's own model
    (None without a catalogue effect), at the report's model step where it says one.

    Where the report's measurement timing was calibrated a second time, on top of the
    effects found (METHOD.md §1), the oracle's records are too, on top of the true
    effects: otherwise the diagnosis is credited, against the oracle, with what its
    better timing gained (independent field, an entry step: baseline gap 0.248 with the
    first pass, 0.208 with the second)."""
    from dataclasses import replace
    inside = [e for e in answer["effects"] if e["in_catalogue"]]
    if not inside:
        return None
    campaign = read_campaign(folder)
    model = report.get("model") or {}
    step = model.get("time_step_s") or report.get("model_step_s")
    ctx = prepare_context(campaign, baseline_model, **({"converge": False} if step else {}))
    if step:
        ctx.setup = replace(ctx.setup, time_step_s=float(step))
    setup = ctx.setup
    for e in inside:
        effect = CATALOGUE[e["effect"]]
        params = _model_parameters(e["effect"], e["parameters"], answer["hidden"], answer, setup)
        setup = effect.apply(setup, effect.in_linear_model(params), check_range=False)
    timing = model.get("measurement_timing") or {}
    # taken (the report's timing is the second pass's) or calibrated and refused only for
    # gaining too little over the first: the oracle is retimed on top of the true effects
    retime = timing.get("pass") == 2 or bool((timing.get("second_pass") or {}).get("applied"))
    if retime and ctx.untimed:
        again, _ = ctx.retimed(setup, [e["effect"] for e in inside])
        if again is not None:
            ctx = again
    held = ctx.held()
    before = gap_of(held, [simulate(ctx.setup, p) for p in held])
    after = gap_of(held, [simulate(setup, p) for p in held])
    return 1.0 - after / before


@dataclass
class FieldResult:
    """One scored case of the independent field."""

    name: str
    kind: str
    truths: list
    verdict: str
    named: list
    correct: bool
    param_errors: dict
    covered: dict
    shrink: float | None
    oracle_shrink: float | None
    gap_before: float
    gap_after: float
    floor: float
    diagnose_s: float
    n_passages: int
    n_sensors: int


def score_field(case, answer: dict, report: dict, oracle: float | None, seconds: float
                ) -> FieldResult:
    """Score one independent-field case (see the module docstring)."""
    verdict = report["verdict"]
    named_v = report_verdicts(report)
    named = [v["effect"] for v in named_v]
    truths = [e["effect"] for e in answer["effects"]]
    expected = answer["expected_effects"]
    if case.kind == "none":
        correct = verdict == "none" and not named
    elif case.kind == "outside":
        correct = verdict == "unexplained" and not named
    elif case.kind == "single":
        correct = bool(named) and named[0] == expected[0]
    else:   # pair: both named, nothing else
        correct = set(expected) <= set(named) and not (set(named) - set(expected))
    errors, covered = {}, {}
    truth_params = {e["effect"]: e["parameters"] for e in answer["effects"]}
    for v in named_v:
        e = v["effect"]
        if e not in truth_params or e not in CATALOGUE:
            continue
        err = CATALOGUE[e].parameter_error(truth_params[e], v.get("parameters", {}))
        if err is not None:
            errors[e] = err
        main = CATALOGUE[e].main_parameter or CATALOGUE[e].parameters[0].name
        iv = (v.get("intervals") or {}).get(main)
        if iv is not None and main in truth_params[e]:
            covered[e] = bool(iv[0] <= truth_params[e][main] <= iv[1])
    gap = report.get("gap", {})
    before, after = gap.get("holdout_before", math.nan), gap.get("holdout_after", math.nan)
    shrink = (1.0 - after / before) if named and before and math.isfinite(before) else 0.0
    camp = case.spec
    return FieldResult(case.name, case.kind, truths, verdict, named, correct, errors, covered,
                       shrink, oracle, before, after,
                       report.get("noise_floor", {}).get("holdout", math.nan), seconds,
                       len(camp["passages"]), len(camp["sensors"]))


def summarise_field(results: list[FieldResult]) -> dict:
    """The issue's targets on the independent field."""
    by = lambda kind: [r for r in results if r.kind == kind]
    singles, pairs, none, outside = by("single"), by("pair"), by("none"), by("outside")
    errs = [e for r in results for e in r.param_errors.values()]
    cov = [c for r in results for c in r.covered.values()]
    named_with_params = sum(len(r.param_errors) for r in results)
    pairs_ok = [(r.shrink, r.oracle_shrink) for r in singles + pairs
                if r.oracle_shrink is not None and r.shrink is not None]
    med = lambda xs: float(np.median(xs)) if xs else math.nan
    ms, mo = med([p[0] for p in pairs_ok]), med([p[1] for p in pairs_ok])
    big = [r.diagnose_s for r in results if r.n_passages >= 5 and r.n_sensors >= 3]
    return {
        "cases": len(results),
        "top1_single": (sum(r.correct for r in singles), len(singles)),
        "pairs_both_named": (sum(set(r.truths) <= set(r.named) for r in pairs), len(pairs)),
        "pairs_no_false_third": (sum(not (set(r.named) - set(r.truths)) for r in pairs), len(pairs)),
        "false_verdicts_none": (sum(not r.correct for r in none), len(none)),
        "unexplained_outside": (sum(r.verdict == "unexplained" for r in outside), len(outside)),
        "wrong_effect_outside": (sum(bool(r.named) for r in outside), len(outside)),
        "median_parameter_error": med(errs), "parameter_errors": errs,
        "interval_coverage": (sum(cov), len(cov)), "named_with_parameters": named_with_params,
        "median_shrink": ms, "median_oracle_shrink": mo,
        "shrink_ratio": ms / mo if pairs_ok and mo > 0 else math.nan,
        "median_diagnose_s": med([r.diagnose_s for r in results]),
        "max_diagnose_s_5x3": max(big) if big else math.nan,
        "median_diagnose_s_5x3": med(big),
    }


def _frac(p) -> str:
    return f"{p[0]}/{p[1]}" + (f" ({p[0] / p[1]:.0%})" if p[1] else "")


def _met(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "NOT met")


def format_field_table(results: list[FieldResult], s: dict, seconds: float, command: str,
                       workers: int) -> str:
    lines = [f"blind test, independent field: {command}", "",
             f"{'case':8s} {'kind':8s} {'truth':34s} {'verdicts':34s} {'ok':3s} {'param err':>10s} "
             f"{'in 90%':>6s} {'shrink':>7s} {'oracle':>7s} {'gap':>7s} {'floor':>7s} {'t [s]':>6s}"]
    for r in results:
        pe = ",".join(f"{v:.0%}" for v in r.param_errors.values()) or "-"
        cv = ",".join("y" if c else "n" for c in r.covered.values()) or "-"
        orc = f"{r.oracle_shrink:.3f}" if r.oracle_shrink is not None else "-"
        named = "+".join(r.named) if r.named else r.verdict
        lines.append(f"{r.name:8s} {r.kind:8s} {'+'.join(r.truths) or 'none':34.34s} {named:34.34s} "
                     f"{'yes' if r.correct else 'NO':3s} {pe:>10s} {cv:>6s} {r.shrink or 0:7.3f} "
                     f"{orc:>7s} {r.gap_before:7.4f} {r.floor:7.4f} {r.diagnose_s:6.0f}")
    rate = lambda p: p[0] / p[1] if p[1] else None
    t1, pb, p3 = rate(s["top1_single"]), rate(s["pairs_both_named"]), rate(s["pairs_no_false_third"])
    fn, ow = rate(s["false_verdicts_none"]), rate(s["wrong_effect_outside"])
    cov = rate(s["interval_coverage"])
    pe, sr, tmax = s["median_parameter_error"], s["shrink_ratio"], s["max_diagnose_s_5x3"]
    lines += ["", "targets (issue 14) and results",
              f"  single effects, top-1 >= 90 %:                 {_frac(s['top1_single'])}  "
              f"{_met(None if t1 is None else t1 >= 0.9)}",
              f"  pairs, both named >= 75 %:                     {_frac(s['pairs_both_named'])}  "
              f"{_met(None if pb is None else pb >= 0.75)}",
              f"  pairs, no false third effect:                  {_frac(s['pairs_no_false_third'])}  "
              f"{_met(None if p3 is None else p3 == 1.0)}",
              f"  none cases, at most 1 false verdict in 10:     {_frac(s['false_verdicts_none'])}  "
              f"{_met(None if fn is None else fn <= 0.1)}",
              f"  outside the catalogue -> unexplained:          {_frac(s['unexplained_outside'])}"
              f"  (a wrong effect: {_frac(s['wrong_effect_outside'])})  "
              f"{_met(None if ow is None else ow == 0.0)}",
              f"  parameters within 15 % (median):               {pe:.1%}  "
              f"{_met(None if math.isnan(pe) else pe <= 0.15)}",
              f"  90 % intervals hold the truth >= 80 %:         {_frac(s['interval_coverage'])}"
              f" of {s['named_with_parameters']} named effects  "
              f"{_met(None if cov is None else cov >= 0.8)}",
              f"  held-out shrink / oracle >= 80 %:              {s['median_shrink']:.3f} / "
              f"{s['median_oracle_shrink']:.3f} = {sr:.0%}  {_met(None if math.isnan(sr) else sr >= 0.8)}",
              f"  5-passage, 3-sensor campaign <= 5 min:         longest {tmax:.0f} s, median "
              f"{s['median_diagnose_s_5x3']:.0f} s ({workers} workers, shared CPU)  "
              f"{_met(None if math.isnan(tmax) else tmax <= 300)}",
              f"  total {seconds:.0f} s"]
    return "\n".join(lines)


def _field_synth_task(work, case_dict):
    from .field import synthesize_field
    from .field.cases import FieldCase
    case = FieldCase(**case_dict)
    folder = Path(work) / case.name
    synthesize_field(folder, case.field_spec(), case.seed)
    return str(folder)


def blind_independent(n_cases: int, seed: int, work: Path, scheduler: str | None = None,
                      workers: int = 2, use_subprocess: bool = False, cases=None,
                      command: str | None = None, reuse_reports: bool = False) -> tuple:
    """The blind test on the independent field; returns (results, summary, table).

    ``cases``: the cases to run (default :func:`~.field.cases.draw_field_cases`
    (``n_cases``, ``seed``)).  Campaigns already in ``work`` (folder and answer)
    are reused; with ``reuse_reports`` also a ``<case>.diagnosis/report.json``
    written after its campaign (its time is the report's ``runtime.total_s``).
    """
    from ..fanout import fan_out
    from .field import answer_path_for as field_answer
    from .field.cases import case_dict, draw_field_cases
    start = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    cases = draw_field_cases(n_cases, seed) if cases is None else cases
    results = []
    with fan_out(workers, scheduler) as ex:
        todo = [c for c in cases if not (work / c.name / "campaign.json").exists()
                or not field_answer(work / c.name).exists()]
        if todo:
            log.info("synthesising %d independent-field campaigns", len(todo))
            ex.map(_field_synth_task, [case_dict(c) for c in todo], shared=str(work))
        address = ex.address
        for case in cases:
            folder = work / case.name
            out = work / f"{case.name}.diagnosis"
            old = out / "report.json"
            if reuse_reports and old.exists() and \
                    old.stat().st_mtime > (folder / "campaign.json").stat().st_mtime:
                report = json.loads(old.read_text())
                seconds = float(report.get("runtime", {}).get("total_s", math.nan))
                log.info("%s: report reused (%s)", case.name, old)
            else:
                report, seconds = _diagnose_case(case, folder, out, ex, use_subprocess,
                                                 address or scheduler)
            answer = json.loads(field_answer(folder).read_text())   # opened only now
            oracle = _oracle(case.name, report, lambda: oracle_shrink_field(
                folder, answer, case.baseline_model, report))
            res = score_field(case, answer, report, oracle, seconds)
            results.append(res)
            log.info("%s %s: truth %s, verdicts %s (%.0f s)", case.name, case.kind, res.truths,
                     res.named or res.verdict, seconds)
            _save_results(work, results)
    summary = summarise_field(results)
    table = format_field_table(results, summary, time.perf_counter() - start,
                               command or f"python -m master blind --field independent --cases "
                                          f"{n_cases} --seed {seed}", workers)
    (work / "blind_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (work / "blind_table.txt").write_text(table + "\n")
    return results, summary, table


def blind_fields(field: str, n_cases: int, seed: int, work: Path, scheduler: str | None = None,
                 workers: int = 2, use_subprocess: bool = False, reuse_reports: bool = False,
                 only: tuple | None = None) -> tuple:
    """``--field old|independent|both``: (results by field, summaries by field, the tables).

    The old field runs in ``work`` (``--field old``, as before) or ``work/old``
    (``both``); the independent one in ``work/independent``.  ``only``: names of the
    independent field's cases to run (a subset of the draw; not for the old field).
    """
    if field not in FIELDS:
        raise ValueError(f"--field {field!r} is unknown (known: {', '.join(FIELDS)})")
    cases = None
    if only is not None:
        from .field.cases import draw_field_cases
        if field != "independent":
            raise ValueError(f"--only selects cases of the independent field, not of --field "
                             f"{field}")
        drawn = draw_field_cases(n_cases, seed)
        unknown = [n for n in only if n not in {c.name for c in drawn}]
        if unknown:
            raise ValueError(f"--only: no case {', '.join(unknown)} in --cases {n_cases} --seed "
                             f"{seed} (its cases: {', '.join(c.name for c in drawn)})")
        cases = [c for c in drawn if c.name in only]
    results, summaries, tables = {}, {}, []
    if field in ("old", "both"):
        r, s, t = blind(n_cases, seed, work / "old" if field == "both" else work, scheduler,
                        workers, use_subprocess)
        results["old"], summaries["old"] = r, s
        tables.append("== old field (master.diagnosis.truth) ==\n" + t)
    if field in ("independent", "both"):
        r, s, t = blind_independent(
            n_cases, seed, work / "independent", scheduler, workers, use_subprocess,
            cases=cases, reuse_reports=reuse_reports,
            command=f"python -m master blind --field {field} --cases {n_cases} --seed {seed}"
                    + (" --reuse-reports" if reuse_reports else "")
                    + (f" --only {','.join(only)} (a subset of the draw)" if only else ""))
        results["independent"], summaries["independent"] = r, s
        tables.append("== independent field (master.diagnosis.field) ==\n" + t)
    return results, summaries, "\n\n".join(tables)

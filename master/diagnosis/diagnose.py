"""The diagnosis of one campaign: where the gap lies, which effect, how much it shrinks.

Steps (method in ``METHOD.md``):

1. read and validate the campaign (nothing is written if it is malformed);
2. prepare every passage (offsets and noise from the record before the
   train, common filtering on the model grid), split calibration / held-out;
3. baseline simulations of every passage, and of the held-out ones at half
   the step for the discretisation floor;
4. every catalogue candidate calibrated on the calibration passages and
   simulated on the held-out ones (one dask task per candidate; a candidate
   that fails is reported as failed, the others go on);
5. the decision rule of :mod:`.decide` on held-out scores only, and forward
   selection: while a significant held-out excess is left, the candidates
   not yet found (nor confounded with one found) are fitted again on top of
   the effects found (:func:`.decide.forward_select`, at most
   ``Thresholds.max_effects`` effects);
   where effects are found, the measurement timing is calibrated again against the
   model with them and, where that is taken, steps 3–5 run again on the re-timed
   records (:func:`_second_timing_pass`);
6. 90 % intervals of the held-out gaps, shrink and shares by a block
   bootstrap of the held-out residuals (:mod:`.holdout_bootstrap`);
7. the consistency check of the FMUs against the monolithic reference on the
   verdict's held-out passages, where available
   (:func:`.consistency.check_fmu_consistency`);
8. ``report.json`` (format ``vbi-diagnosis/2``), ``report.md`` and figures
   in the output folder.
"""
from __future__ import annotations

import logging
import math
import time
import traceback
from pathlib import Path

import numpy as np

from vehicle_fmu import LOAD_MODELS

from ..errors import VbiError
from .calibrate import NotApplicable
from .campaign import read_campaign, train_table
from .context import prepare_context
from .decide import Level, Search, Thresholds, forward_select, score_step
from .effects import CATALOGUE, get_effect
from ..fanout import fan_out
from .gap import breakdown, gap_of
from .holdout_bootstrap import holdout_intervals
from .timing import DETECTOR_SPEED_BOUND
from .models import simulate

log = logging.getLogger(__name__)

REPORT_FORMAT = "vbi-diagnosis/2"
# A second timing pass after a first one that was applied is taken only when it lowers the
# found model's gap² by this fraction (METHOD.md §1, "Second pass").
RETIME_GAIN = 0.2
# The catalogue's order: slow candidates first, so that two workers finish together.
CANDIDATE_ORDER = tuple(CATALOGUE)


class DiagnosisError(VbiError, RuntimeError):
    """The diagnosis could not run (the baseline model failed, bad options)."""


def _baseline_task(ctx, item):
    index, step = item
    return simulate(ctx.setup, ctx.passages[index], step)


def _prediction_task(ctx, item):
    setup, index = item
    return simulate(setup, ctx.passages[index])


class _ModelSearch(Search):
    """Forward selection's fits on top of the effects found: the model with them is rebuilt
    from their calibrated parameters (``Effect.calibrated_setup``, in the order found),
    simulated on every passage, and its predictions take the baseline's place
    (:meth:`.context.DiagnosisContext.on_top_of`); the candidates are then fitted and
    predicted as in step 1 (one task each on the executor ``ex``)."""

    def __init__(self, ctx, ex, effects):
        self.ctx, self.ex, self.effects = ctx, ex, list(effects)

    def setup_of(self, found):
        setup = self.ctx.setup
        for c in found:
            setup = get_effect(c["effect"]).calibrated_setup(setup, dict(c["parameters"]),
                                                            c.get("nuisance", {}))
        return setup

    def _context(self, found):
        setup = self.setup_of(found)
        n = len(self.ctx.passages)
        sims = self.ex.map(_prediction_task, [(setup, i) for i in range(n)], shared=self.ctx)
        return self.ctx.on_top_of(setup, dict(enumerate(sims)))

    def candidates(self, found, excluded):
        todo = [e for e in self.effects if e not in excluded]
        log.info("campaign %s: %s found; trying %s on top", self.ctx.campaign,
                 " + ".join(c["effect"] for c in found), ", ".join(todo) or "nothing")
        if not todo:
            return []
        try:
            ctx = self._context(found)
        except Exception as exc:   # the enriched model fails: no next effect, said in the log
            log.warning("campaign %s: the model with %s failed (%s): no further effect tried",
                        self.ctx.campaign, " + ".join(c["effect"] for c in found), exc)
            return []
        return self.ex.map(run_candidate, todo, shared=ctx)

    def refit(self, found, k):
        others = [c for j, c in enumerate(found) if j != k]
        try:
            ctx = self._context(others)
        except Exception as exc:
            log.warning("campaign %s: the model with %s failed (%s): %s not fitted again",
                        self.ctx.campaign, " + ".join(c["effect"] for c in others), exc,
                        found[k]["effect"])
            return None
        return self.ex.map(run_candidate, [found[k]["effect"]], shared=ctx)[0]

    def fit_in_place(self, found, k, effect_id):
        if effect_id not in self.effects:
            return None
        return self.refit([*found[:k], {"effect": effect_id}, *found[k + 1:]], k)

    def predict(self, found):
        setup = self.setup_of(found)
        return self.ex.map(_prediction_task, [(setup, i) for i in self.ctx.holdout],
                           shared=self.ctx)


def run_candidate(ctx, effect_id: str) -> dict:
    """Calibrate ``effect_id`` and predict the held-out passages; never raises."""
    start = time.perf_counter()
    out = {"effect": effect_id, "status": "ok", "parameters": {}, "nuisance": {}}
    try:
        fit = CATALOGUE[effect_id].fit(ctx)
        preds = [simulate(fit.setup, ctx.passages[i]) for i in ctx.holdout]
        out.update(parameters=fit.parameters, nuisance=fit.nuisance,
                   intervals=dict(fit.intervals), setup=fit.setup,
                   calibration_gap=fit.calibration_gap,
                   simulations=fit.simulations + len(ctx.holdout), notes=fit.notes,
                   holdout_predictions=preds)
        at_bound = CATALOGUE[effect_id].at_bounds(fit.parameters)
        if at_bound:
            out["at_bound"] = at_bound
        if CATALOGUE[effect_id].holds_baseline(fit.parameters, fit.intervals, ctx.setup):
            out["holds_baseline"] = True
    except NotApplicable as exc:
        out.update(status="not_applicable", reason=str(exc))
    except Exception as exc:  # reported, never dropped: the diagnosis goes on
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=6))
        log.warning("candidate %s failed: %s", effect_id, exc)
    out["wall_time_s"] = time.perf_counter() - start
    return out


def diagnose(campaign_dir, out_dir=None, baseline_model: str = "tmo",
             scheduler: str | None = None, workers: int = 2, candidates=None,
             figures: bool = True, check_fmus: bool = True,
             thresholds: Thresholds = Thresholds(), executor=None, fmu_dir=None,
             timing: bool = True) -> dict:
    """Diagnose the campaign in ``campaign_dir``; writes ``out_dir`` if given; returns the report.

    ``scheduler``: None (local dask cluster of ``workers`` processes), an
    address, or ``"serial"`` (in-process).  ``candidates``: effect ids to try
    (default: the whole catalogue).  ``executor``: a :class:`master.fanout.FanOut`
    to reuse (overrides ``scheduler``).  ``check_fmus``: run the consistency check of
    the FMUs against the monolithic reference; ``fmu_dir``: the built FMUs
    it uses (default ``fmus/``, built when stale).  ``timing`` False: the records'
    timing is taken as exact (no calibration, no second pass; a campaign whose
    acquisition is synchronised and delay-compensated, or a synthetic one without a chain).
    """
    t0 = time.perf_counter()
    if baseline_model not in LOAD_MODELS:
        raise DiagnosisError(f"baseline model {baseline_model!r} is unknown "
                             f"(known: {', '.join(sorted(LOAD_MODELS))})")
    campaign = read_campaign(campaign_dir)
    effects = list(candidates) if candidates is not None else list(CANDIDATE_ORDER)
    unknown = [e for e in effects if e not in CATALOGUE]
    if unknown:
        raise DiagnosisError(f"unknown candidate effects {unknown} (known: {sorted(CATALOGUE)})")
    ctx = prepare_context(campaign, baseline_model, timing=timing)
    # candidates this campaign cannot show whatever the records (an axle-list train runs as
    # moving forces: no vehicle, no wheel-rail contact): left out, listed in the report
    left_out = [{"effect": e, "reason": why} for e in effects
                if (why := CATALOGUE[e].not_applicable(ctx.setup)) is not None]
    for item in left_out:
        log.info("campaign %s: candidate %s left out: %s", campaign.name, item["effect"],
                 item["reason"])
    effects = [e for e in effects if e not in {item["effect"] for item in left_out}]
    if not effects:
        raise DiagnosisError(f"campaign {campaign.name}: no candidate effect can act on it ("
                             + "; ".join(f"{x['effect']}: {x['reason']}" for x in left_out)
                             + ")")
    own = executor is None
    ex = executor if executor is not None else fan_out(workers, scheduler)
    try:
        run = _search(ctx, ex, effects, thresholds)
        found, first_verdict = retiming_basis(ctx, run["decision"], run["scored"], thresholds)
        if found and ctx.untimed:
            retimed = _second_timing_pass(ctx, ex, effects, run["decision"], found,
                                          first_verdict)
            if retimed is not None:
                ctx, run = retimed, _search_again(retimed, ex, effects, thresholds, run)
        if _wants_detector_bias_pass(ctx, run["decision"]):
            retimed = _detector_bias_pass(ctx, ex, run["bd"].floor, thresholds)
            if retimed is not None:
                ctx, run = retimed, _search_again(retimed, ex, effects, thresholds, run)
        bd, scored, decision = run["bd"], run["scored"], run["decision"]
        held_p = ctx.held()
        intervals = holdout_intervals(held_p, decision["path_predictions"], bd.floor, ctx.f1_hz)
        consistency = None
        if check_fmus:
            from .consistency import check_fmu_consistency
            consistency = check_fmu_consistency(ctx, decision["verdict"], scored, executor=ex,
                                                fmu_dir=fmu_dir)
    finally:
        if own:
            ex.close()
    t_base, t_cand, t_sel = (run["times"][k] for k in ("baseline_s", "candidates_s",
                                                       "forward_selection_s"))
    report = build_report(campaign, ctx, bd, scored, decision, thresholds, consistency,
                          runtime={"total_s": time.perf_counter() - t0, "baseline_s": t_base,
                                   "candidates_s": t_cand, "forward_selection_s": t_sel,
                                   "executor": getattr(ex, "name", "?")},
                          intervals=intervals, left_out=left_out)
    if out_dir is not None:
        from .report import write_outputs
        write_outputs(Path(out_dir), report, ctx, bd, scored, decision, figures=figures)
    log.info("campaign %s: verdict %s in %.1f s", campaign.name, report["verdict"],
             report["runtime"]["total_s"])
    return report


def retiming_basis(ctx, decision, scored, thresholds) -> tuple[list, str]:
    """(candidates, verdict) the second timing pass is calibrated on top of: the effects a
    first search found; or, where it found none (``unexplained``) on records left as
    measured, its best candidate that shrinks the held-out gap significantly (z ≥
    ``thresholds.z_min``) — a joint's or a flat's impacts dominate the misfit, the first
    calibration was refused for them, and the candidates then compete against a misfit
    that is mostly timing; ([], "") where there is none."""
    if decision.get("verdicts"):
        return [v["candidate"] for v in decision["verdicts"]], decision["verdict"]
    if ctx.timing.get("applied") or decision.get("verdict") != "unexplained":
        return [], ""
    ok = [c for c in scored if c.get("holdout_after") is not None and c["shrink"] > 0
          and c["z"] >= thresholds.z_min]
    if not ok:
        return [], ""
    return [ok[0]], f"unexplained (best candidate: {ok[0]['effect']})"


def _second_timing_pass(ctx, ex, effects, decision, found=None, first_verdict=None):
    """The context re-timed against the model with the effects a first search found
    (``decision``: its :func:`.decide.forward_select` result; ``found``: the candidates to
    re-time on, default its verdicts', with ``first_verdict`` recorded, default its
    verdict — :func:`retiming_basis`), or None (then ``ctx.timing`` gets the attempt under
    ``second_pass``); METHOD.md §1, "Second pass".

    Where the first calibration (against the baseline) was not applied, the second is
    taken when its own rule accepts it.  Where the first was applied, it was fitted with the
    effects' misfit in the records; the second is taken only when it also lowers the found
    model's gap² by :data:`RETIME_GAIN` against the first calibration's records.
    """
    if found is None:
        found = [v["candidate"] for v in decision["verdicts"]]
    first_verdict = decision["verdict"] if first_verdict is None else first_verdict
    names = [c["effect"] for c in found]
    setup = _ModelSearch(ctx, ex, effects).setup_of(found)
    try:
        retimed, report = ctx.retimed(setup, names)
    except (VbiError, ValueError, ArithmeticError) as exc:
        # a refinement that fails leaves the first pass's timing and search standing (one
        # probe out of range once stopped a 35-minute diagnosis with no report); the
        # report says it failed and why
        log.warning("campaign %s: second timing pass on top of %s failed: %s", ctx.campaign,
                    " + ".join(names), exc)
        ctx.timing = {**ctx.timing, "second_pass": {
            "applied": False, "pass": 2, "failed": True, "fitted_on_top_of": names,
            "reason": f"failed, the first pass stands: {type(exc).__name__}: {exc}"}}
        return None
    if retimed is not None and ctx.timing.get("applied"):
        sims = ex.map(_prediction_task, [(setup, i) for i in range(len(ctx.passages))],
                      shared=ctx)
        g_first = float(gap_of(ctx.passages, sims))
        g_second = float(report["baseline_gap_after"])
        report = {**report, "gap_with_first_pass_timing": g_first}
        if g_second ** 2 > (1.0 - RETIME_GAIN) * g_first ** 2:
            retimed = None
            report["reason"] = (f"not taken: against the model with {' + '.join(names)} the "
                                f"re-timed records' gap {g_second:.4g} is not {RETIME_GAIN:.0%} "
                                f"(in gap²) below the first pass's {g_first:.4g}")
    if retimed is None:
        ctx.timing = {**ctx.timing, "second_pass": report}
        return None
    verdicts = [v["effect"] for v in decision.get("verdicts") or ()]
    retimed.timing = {**report, "first_pass_verdicts": verdicts,
                      "first_pass_verdict": first_verdict}
    return retimed


def _wants_detector_bias_pass(ctx, decision) -> bool:
    """Whether the search on applied timing ended ``unexplained`` without any effect found:
    the misfit may then be a wheel detector's common speed bias, which the first pass held
    at the recorded speed."""
    return (bool(ctx.untimed) and bool(ctx.timing.get("applied"))
            and decision.get("verdict") == "unexplained" and not decision.get("verdicts"))


def _detector_bias_pass(ctx, ex, floor: float, thresholds):
    """The context with the timing calibrated again against the baseline, the records'
    common speed factor taken into the speeds where it is within a wheel detector's bias
    (:data:`.timing.DETECTOR_SPEED_BOUND`) and no effect fitted beside it (METHOD.md §1,
    "Detector bias"), or None.  Taken only when the baseline's held-out gap on the re-timed
    records is within rule 2's margin of the first search's ``floor``, gap² ≤ (1 +
    UNEXPLAINED_MARGIN)·floor² — the misfit that no effect explained was timing —;
    otherwise the first search stands and the attempt goes to ``ctx.timing`` under
    ``detector_bias_pass``."""
    try:
        retimed, report = ctx.retimed(ctx.setup, [], common_bound=DETECTOR_SPEED_BOUND)
    except (VbiError, ValueError, ArithmeticError) as exc:
        log.warning("campaign %s: detector-bias timing pass failed: %s", ctx.campaign, exc)
        report, retimed = {"applied": False, "failed": True,
                           "reason": f"failed, the first pass stands: {type(exc).__name__}: "
                                     f"{exc}"}, None
    if retimed is not None:
        held = [retimed.passages[i] for i in retimed.holdout]
        sims = ex.map(_prediction_task, [(ctx.setup, i) for i in retimed.holdout],
                      shared=retimed)
        g = float(gap_of(held, sims))
        report = {**report, "holdout_gap": g, "floor": floor}
        bar = (1.0 + thresholds.unexplained_margin) * floor ** 2
        if g ** 2 > bar:
            report["reason"] = (f"not taken: on the re-timed records the baseline's held-out "
                                f"gap {g:.4g} is not within the unexplained margin of the floor "
                                f"{floor:.4g}: timing is not what no effect explained")
            retimed = None
        else:
            report["reason"] = (f"taken: with the common speed factor "
                                f"{report['common_speed_factor_applied']:.5g} (a detector's "
                                f"bias, within ±{DETECTOR_SPEED_BOUND:.1%}) the baseline's "
                                f"held-out gap is {g:.4g} against the floor {floor:.4g}")
    log.info("campaign %s: detector-bias timing pass %s", ctx.campaign, report["reason"])
    if retimed is None:
        ctx.timing = {**ctx.timing, "detector_bias_pass": {**report, "applied": False}}
        return None
    retimed.timing = {**report, "pass": "detector bias", "first_pass_verdict": "unexplained"}
    return retimed


def _search_again(ctx, ex, effects, thresholds, first) -> dict:
    """:func:`_search` on re-timed ``ctx``, its times including the ``first`` search's."""
    run = _search(ctx, ex, effects, thresholds)
    for key in ("baseline_s", "candidates_s", "forward_selection_s"):
        run["times"][key] += first["times"][key]
    return run


def _search(ctx, ex, effects, thresholds) -> dict:
    """Steps 3–5 on ``ctx``: baseline runs (every passage, and the held-out ones at half the
    step), every candidate, the decision and forward selection.  Sets ``ctx.baseline`` and
    ``ctx.discretisation``; returns bd, scored, decision and the times [s] of each part."""
    t0 = time.perf_counter()
    held = ctx.holdout
    h = ctx.setup.time_step_s
    items = [(i, None) for i in range(len(ctx.passages))] + [(i, h / 2) for i in held]
    try:
        sims = ex.map(_baseline_task, items, shared=ctx)
    except Exception as exc:
        raise DiagnosisError(f"campaign {ctx.campaign}: the baseline model failed: {exc}") from exc
    n = len(ctx.passages)
    ctx.baseline = {i: sims[i] for i in range(n)}
    for k, i in enumerate(held):
        ctx.discretisation[i] = (4.0 / 3.0) * (sims[i] - sims[n + k])
    t_base = time.perf_counter() - t0
    held_p = ctx.held()
    base = [ctx.baseline[i] for i in held]
    disc = [ctx.discretisation[i] for i in held]
    bd = breakdown(held_p, base, ctx.bands, ctx.lowpass_hz, extra_floor=disc)
    # a baseline at the floor is `none` whatever the candidates (rule 1): none is fitted
    at_floor = thresholds.at_floor(bd.gap, bd.floor)
    results = [] if at_floor else ex.map(run_candidate, effects, shared=ctx)
    t_cand = time.perf_counter() - t0 - t_base
    scored = score_step(held_p, base, Level(bd.gap, bd.floor, bd.signal), results)
    decision = forward_select(held_p, base, bd, scored, _ModelSearch(ctx, ex, effects),
                              thresholds)
    t_sel = time.perf_counter() - t0 - t_base - t_cand
    return {"bd": bd, "scored": scored, "decision": decision,
            "times": {"baseline_s": t_base, "candidates_s": t_cand, "forward_selection_s": t_sel}}


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _candidate_entry(c: dict) -> dict:
    entry = {"effect": c["effect"], "parameters": c.get("parameters", {}),
             "intervals": c.get("intervals", {}),
             "holdout_before": c["holdout_before"], "holdout_after": c["holdout_after"],
             "shrink": c["shrink"], "status": c["status"], "z": c["z"],
             "explained": c["explained"], "calibration_gap": c.get("calibration_gap"),
             "simulations": c.get("simulations"), "wall_time_s": c.get("wall_time_s")}
    for key in ("error", "reason", "notes", "z_vs_best", "z_channels", "residual_rel_channels",
                "at_bound", "holds_baseline"):
        if key in c:
            entry[key] = c[key]
    if c.get("nuisance"):
        entry["nuisance"] = c["nuisance"]
    refits = [r for r in c.get("joint_refits", ()) if r is not None]
    if refits:   # scored with earlier effects fitted again on top of it (forward selection)
        entry["with_refits"] = [{"effect": r["effect"], "parameters": r.get("parameters", {})}
                                for r in refits]
        entry["holdout_after_on_its_own"] = c["on_its_own"]["holdout_after"]
    return entry


def _channels(ctx, bd) -> list:
    """(sensor id, channel) of every channel of the gap, in its order."""
    return [list(c) for c in bd.channels]


def _noise(ctx, channels) -> list:
    out = []
    for p in ctx.passages:
        per = []
        for k, (sensor, channel) in enumerate(channels):
            ch = p.noise.channel(k)
            per.append({"sensor": sensor, "channel": channel, "offset": ch.offset,
                        "psd_per_hz": ch.psd_level})
        entry = {"passage": p.id, "channels": per}
        for item in per:   # the keys of version 1, for the first sensor with the channel
            if item["channel"] == "displacement":
                entry.setdefault("displacement_offset_m", item["offset"])
                entry.setdefault("displacement_psd_m2_per_hz", item["psd_per_hz"])
            else:
                entry.setdefault("acceleration_psd_m2_s4_per_hz", item["psd_per_hz"])
        out.append(entry)
    return out


def _passage_conditions(campaign, ctx) -> list:
    """Per passage: speed, role and the conditions the fits used (train, temperature, …)."""
    out = []
    for k, (p, q) in enumerate(zip(campaign.passages, ctx.passages)):
        train = ctx.setup.train_for(k)
        out.append({"id": p.id, "role": q.role, "speed_kmh": p.speed_kmh,
                    "train": ({"preset": p.train_preset, "composition": p.composition}
                              if train.axles is None else train_table(train)),
                    "temperature_c": p.temperature_c, "conditions": dict(p.conditions)})
    return out


def _model_step(ctx) -> dict:
    b = ctx.setup.bridge
    law = ("Rayleigh: damping ratio {:.4g} at {:.4g} Hz and {:.4g} Hz".format(
        b.damping_ratio, *b.rayleigh_hz) if b.rayleigh_hz is not None else
        "stiffness-proportional: damping ratio {:.4g} at {:.4g} Hz".format(
            b.damping_ratio, b.damping_frequency_hz))
    return {"time_step_s": ctx.model_step_s, "convergence": ctx.convergence,
            "damping_law": law, "measurement_timing": ctx.timing}


def build_report(campaign, ctx, bd, scored, decision, thresholds, consistency, runtime,
                 intervals=None, left_out=()) -> dict:
    """The report.json content (``vbi-diagnosis/2``): every key of the shared format, version 1
    and 2, then the project's extensions.

    ``decision`` is :func:`.decide.forward_select`'s result; ``intervals``
    :func:`.holdout_bootstrap.holdout_intervals`' (None: not computed); ``left_out`` the
    candidates not tried because the campaign cannot show them ({effect, reason}, from
    :meth:`.effects.base.Effect.not_applicable`).
    """
    verdict = decision["verdict"]
    found = decision.get("verdicts", [])
    after = decision.get("holdout_after", bd.gap) if found else bd.gap
    iv = intervals or {}
    share_iv = iv.get("shares", [])
    verdicts = []
    for k, f in enumerate(found):
        c = f["candidate"]
        verdicts.append({"effect": f["effect"], "parameters": c.get("parameters", {}),
                         "intervals": c.get("intervals", {}), "share": f["share"],
                         "share_interval": share_iv[k] if k < len(share_iv) else None,
                         "step": f["step"], "holdout_before": f["holdout_before"],
                         "holdout_after": f["holdout_after"],
                         "confounded_with": f["confounded_with"], "refined": f["refined"],
                         "evidence": f["evidence"],
                         **({"in_place_of": f["general"]} if f.get("general") else {}),
                         **({"nuisance": c["nuisance"]} if c.get("nuisance") else {}),
                         **({"at_bound": c["at_bound"]} if c.get("at_bound") else {})})
    loc = bd.location()
    channels = _channels(ctx, bd)
    sensor = loc["sensor"]
    gap = {"holdout_before": bd.gap, "holdout_after": after,
           "shrink": 1.0 - after / bd.gap if bd.gap > 0 else 0.0,
           "after_each_effect": decision.get("gaps", [bd.gap])[1:]}
    if iv:
        gap.update(shrink_interval=iv["shrink"], holdout_before_interval=iv["holdout_before"],
                   holdout_after_interval=iv["holdout_after"], interval_level=iv["level"],
                   interval_method=iv["method"])
    report = {
        "format": REPORT_FORMAT,
        "campaign": str(campaign.path),
        "baseline_model": ctx.setup.model,
        "verdict": verdict,
        "verdicts": verdicts,
        "remaining": decision.get("remaining", verdict if not found else "none"),
        "remaining_share": decision.get("remaining_share"),
        "confounded_with": decision["confounded_with"],
        "location": {"sensor": sensor, "channel": loc["channel"], "window": loc["window"],
                     "band_hz": loc["band_hz"]},
        "gap": gap,
        "candidates": [_candidate_entry(c) for c in scored],
        # project extensions
        "left_out": [dict(item) for item in left_out],
        "refits": decision.get("refits", []),
        "dropped": decision.get("dropped", []),
        "forward_selection": [{"step": s["step"], "on_top_of": s["on_top_of"],
                               "verdict": s["verdict"], "reasons": s["reasons"],
                               "candidates": [_candidate_entry(c) for c in s["candidates"]]}
                              for s in decision.get("steps", [])],
        "model": _model_step(ctx),
        "passages": _passage_conditions(campaign, ctx),
        "noise_floor": {"holdout": bd.floor, "gap_to_floor": decision["gap_to_floor_ratio"]},
        "location_detail": {**loc, "sensor": sensor},
        "split": {"calibration": [ctx.passages[i].id for i in ctx.calibration],
                  "validation": [ctx.passages[i].id for i in ctx.holdout],
                  "how": ctx.split_source},
        "bands": [{"name": b.name, "band_hz": b.as_list()} for b in ctx.bands],
        "f1_hz": ctx.f1_hz,
        "breakdown": {"channels": [c for _, c in channels], "sensors": [s for s, _ in channels],
                      "windows": ["approach", "entry", "forced", "exit", "free"],
                      "bands": [b.name for b in ctx.bands],
                      "gap2_cells": bd.cells.tolist(), "floor2_cells": bd.floor_cells.tolist()},
        "noise": _noise(ctx, channels),
        "decision": {"reasons": decision["reasons"], "thresholds": thresholds.as_dict()},
        "cosim_confirmation": consistency,   # the FMU consistency check (key of format 1)
        "runtime": runtime,
    }
    return _clean(report)

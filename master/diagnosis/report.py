"""Writing a diagnosis: report.json (shared format + extensions), report.md, figures."""
from __future__ import annotations

import json
import logging
from pathlib import Path

from .gap import WINDOWS, window_edges

log = logging.getLogger(__name__)


def _fmt(value, spec=".3g"):
    if value is None:
        return "–"
    if isinstance(value, float):
        return format(value, spec)
    return str(value)


def _params(p: dict) -> str:
    return ", ".join(f"{k} = {_fmt(v, '.4g')}" for k, v in p.items()) or "–"


def _candidate_table(candidates) -> list:
    lines = ["| effect | status | parameters [90 % interval] | gap after | shrink | explained | z |",
             "|---|---|---|---|---|---|---|"]
    for c in candidates:
        status = c["status"] + (f": {c.get('error') or c.get('reason')}"
                                if c["status"] != "ok" else "")
        joint = "".join(f"; with `{r['effect']}` fitted again: {_params(r['parameters'])}"
                        for r in c.get("with_refits", ()))
        lines.append(f"| `{c['effect']}` | {status} | "
                     f"{_described_params(c)}{joint} | "
                     f"{_fmt(c['holdout_after'], '.4f')} | {_fmt(c['shrink'], '.3f')} | "
                     f"{_fmt(c['explained'], '.2f')} | {_fmt(c['z'], '.1f')} |")
    return lines


def _interval(iv, spec=".4g") -> str:
    if not iv:
        return "–"
    return f"[{_fmt(iv[0], spec)}, {_fmt(iv[1], spec)}]"


def _params_with_intervals(params: dict, intervals: dict, at_bound=()) -> str:
    return ", ".join(f"{k} = {_fmt(v, '.4g')}"
                     + (f" {_interval(intervals[k])}" if intervals and k in intervals else "")
                     + (" (**at the end of its physical range**)" if k in at_bound else "")
                     for k, v in params.items()) or "–"


def _described_params(entry: dict) -> str:
    """A candidate's or verdict's parameters with their intervals, those at an end of their
    physical range marked."""
    return _params_with_intervals(entry.get("parameters", {}), entry.get("intervals", {}),
                                  entry.get("at_bound", ()))


def markdown(report: dict) -> str:
    """A person's summary of ``report``."""
    r = report
    loc = r["location"]
    gap = r["gap"]
    found = r.get("verdicts", [])
    names = " + ".join(f"`{v['effect']}`" for v in found) or f"`{r['verdict']}`"
    lines = [f"# Diagnosis of `{r['campaign']}`", "",
             f"**Verdict: {names}**"
             + (f" (the first confounded with {', '.join(f'`{c}`' for c in r['confounded_with'])})"
                if r["confounded_with"] else "")
             + (f"; a remaining excess is **unexplained** ({r['remaining_share']:.0%} of the "
                "baseline's excess over the floor)"
                if found and r.get("remaining") == "unexplained" else ""), ""]
    shrink_iv = gap.get("shrink_interval")
    lines += [f"- baseline load model: `{r['baseline_model']}`; first natural frequency of the "
              f"model f1 = {r['f1_hz']:.3f} Hz; model step "
              f"{1e3 * r['model']['time_step_s']:.3g} ms"
              + (f" ({r['model']['convergence'].get('why')})"
                 if isinstance(r["model"].get("convergence"), dict)
                 and r["model"]["convergence"].get("why") else ""),
              f"- calibration passages: {', '.join(r['split']['calibration'])}; held out: "
              f"{', '.join(r['split']['validation'])} ({r['split']['how']})",
              f"- held-out gap: {gap['holdout_before']:.4f} before"
              + (f" {_interval(gap.get('holdout_before_interval'))}" if shrink_iv else "")
              + f", {gap['holdout_after']:.4f} after"
              + (f" {_interval(gap.get('holdout_after_interval'))}" if shrink_iv else "")
              + f"; shrink {_fmt(gap.get('shrink'))}"
              + (f", 90 % interval {_interval(shrink_iv, '.3f')}" if shrink_iv else "")
              + f"; noise + discretisation floor {r['noise_floor']['holdout']:.4f} (gap/floor = "
              f"{_fmt(r['noise_floor']['gap_to_floor'])})",
              f"- where the gap lies: sensor **{loc.get('sensor', 'sensor')}**, "
              f"**{loc['channel']}**, window **{loc['window']}**, band "
              f"**{loc['band_hz'][0]:g}–{loc['band_hz'][1]:g} Hz** "
              f"({r['location_detail']['share_of_excess']:.0%} of the excess over the floor)", ""]
    if found:
        lines += ["## Effects found (strongest first; 90 % intervals in brackets)", "",
                  "| # | effect | parameters | share of the excess | gap after | z | "
                  "confounded with |", "|---|---|---|---|---|---|---|"]
        for k, v in enumerate(found, 1):
            lines.append(f"| {k} | `{v['effect']}` | "
                         f"{_described_params(v)} | "
                         f"{_fmt(v['share'], '.2f')} {_interval(v.get('share_interval'), '.2f')} | "
                         f"{_fmt(v['holdout_after'], '.4f')} | {_fmt(v['evidence']['z'], '.1f')} | "
                         f"{', '.join(v['confounded_with']) or '–'} |")
        lines += ["", f"What is left after them: **{r.get('remaining')}** "
                      f"({_fmt(r.get('remaining_share'), '.2f')} of the excess). "
                      "Shares: the part of the baseline's held-out gap² above the floor that "
                      "each effect removes, in the order found.", ""]
        if gap.get("interval_method"):
            lines += [f"Intervals of the gaps, shrink and shares: {gap['interval_method']}; "
                      "parameter intervals: from each fit.", ""]
    lines += ["## Why", ""] + [f"- {reason}" for reason in r["decision"]["reasons"]] + [""]
    lines += ["## Candidates (held-out scores, best first)", ""]
    lines += (_candidate_table(r["candidates"]) if r["candidates"] else
              ["None fitted: the baseline's held-out gap is at the floor (rule 1), so no effect "
               "could be credited with a part of it."])
    if r.get("left_out"):
        lines += ["", "Left out (this campaign cannot show them, whatever the records):", ""]
        lines += [f"- `{x['effect']}`: {x['reason']}" for x in r["left_out"]]
    for step in r.get("forward_selection", []):
        lines += ["", f"### Step {step['step']}: on top of "
                      f"{' + '.join(f'`{e}`' for e in step['on_top_of'])} "
                      f"(found: `{step['verdict']}`)", ""] + _candidate_table(step["candidates"])
    conditions = r.get("passages", [])
    if conditions:
        lines += ["", "## Passages and their conditions", "",
                  "| passage | role | speed [km/h] | train | temperature [°C] | other |",
                  "|---|---|---|---|---|---|"]
        for p in conditions:
            other = ", ".join(f"{k} = {_fmt(v, '.4g')}" for k, v in p["conditions"].items())
            lines.append(f"| {p['id']} | {p['role']} | {p['speed_kmh']:g} | "
                         f"{_train_words(p['train'])} | "
                         f"{_fmt(p['temperature_c'], '.3g')} | {other or '–'} |")
    timing = r.get("model", {}).get("measurement_timing")
    if isinstance(timing, dict) and timing and "delays_s" not in timing:
        lines += ["", "## Measurement timing", "", f"**{timing.get('reason', '')}**"]
    elif isinstance(timing, dict) and timing:
        lines += ["", "## Measurement timing (calibrated before the gap)", "",
                  timing.get("method", ""), "", f"**{timing.get('reason', '')}**", "",
                  "| channel | delay [ms] |", "|---|---|"]
        lines += [f"| {c} | {1e3 * d:.2f} |" for c, d in timing.get("delays_s", {}).items()]
        lines += ["", "| passage | recorded [km/h] | speed factor |", "|---|---|---|"]
        lines += [f"| {p} | {timing['recorded_speeds_kmh'][p]:g} | {f:.5f} |"
                  for p, f in timing.get("speed_factors", {}).items()]
        lines += ["", f"common speed factor left in the data (for `speed_error`): "
                      f"{timing.get('common_speed_factor_left_in_data', 1.0):.4f}; baseline gap "
                      f"{timing.get('baseline_gap_before', float('nan')):.4f} → "
                      f"{timing.get('baseline_gap_after', float('nan')):.4f}"
                      + (f"; at the bounds: {', '.join(timing['at_bound'])}"
                         if timing.get("at_bound") else "")
                      + ("; delays fitted with the mean speed held at the recorded one"
                         if timing.get("mean_speed_held") else "")]
        if timing.get("nuisance_effects"):
            lines += ["", "Fitted beside the timing and dropped (linearised, relative to the "
                          "model; the search decides on effects): "
                      + ", ".join(f"`{e}` {v:.4g}" for e, v in timing["nuisance_effects"].items())
                      + f"; gap of the model with them {timing.get('gap_reference', float('nan')):.4f}"
                        f" → {timing.get('gap_judged', float('nan')):.4f} (the acceptance rule's)"]
        if timing.get("pass") == 2:
            lines += ["", "Second pass: calibrated against the model with "
                          f"{' + '.join(f'`{e}`' for e in timing.get('fitted_on_top_of', []))} "
                          f"from a first search (verdict `{timing.get('first_pass_verdict')}`)"
                          f"; the search was repeated on the re-timed records. First pass: "
                          f"{timing.get('first_pass', {}).get('reason', '?')}"]
        elif timing.get("pass") == "detector bias":
            lines += ["", "Detector-bias pass: the first search found no effect; calibrated "
                          "again against the baseline with the common speed factor "
                          f"{timing.get('common_speed_factor_applied', 1.0):.5f} taken into the "
                          f"speeds ({timing.get('reason', '?')}); the search was repeated on "
                          "the re-timed records. First pass: "
                          f"{timing.get('first_pass', {}).get('reason', '?')}"]
        elif isinstance(timing.get("second_pass"), dict):
            lines += ["", "Second pass (against the model with the effects found) not taken: "
                          f"{timing['second_pass'].get('reason', '?')}"]
        if isinstance(timing.get("detector_bias_pass"), dict):
            lines += ["", "Detector-bias pass (common speed factor free within a detector's "
                          f"bias) not taken: {timing['detector_bias_pass'].get('reason', '?')}"]
    if r.get("model", {}).get("damping_law"):
        lines += ["", f"Damping law of the diagnosis model: {r['model']['damping_law']}."]
    conv = r.get("model", {}).get("convergence")
    if isinstance(conv, dict) and conv:
        lines += ["", "## Convergence of the diagnosis model", "",
                  "```", json.dumps(conv, indent=1, default=str), "```"]
    lines += ["", "## Gap breakdown (baseline, held out): share of gap² per cell [%]", ""]
    total = sum(sum(sum(w) for w in ch[1:]) for ch in r["breakdown"]["gap2_cells"]) or 1.0
    bands = r["breakdown"]["bands"]
    sensors = r["breakdown"].get("sensors") or ["sensor"] * len(r["breakdown"]["channels"])
    for c, ch in enumerate(r["breakdown"]["channels"]):
        lines += [f"**{sensors[c]} {ch}**", "", "| window | " + " | ".join(bands) + " |",
                  "|---" * (len(bands) + 1) + "|"]
        for w, name in enumerate(WINDOWS):
            cells = r["breakdown"]["gap2_cells"][c][w]
            lines.append(f"| {name} | " + " | ".join(f"{100 * v / total:.1f}" for v in cells) + " |")
        lines.append("")
    conf = r.get("cosim_confirmation") or {}
    lines += ["## Consistency of the FMUs with the monolithic reference", "",
              "The co-simulated FMUs run the same model code as the monolithic solver the "
              "diagnosis used: this checks the FMUs, their parameters and the coupling, it "
              "does not confirm the verdict independently.", "",
              f"status: {conf.get('status', 'not run')}"
              + (f" — {conf['reason']}" if conf.get("reason") else ""), ""]
    if conf.get("status") in ("ok", "disagrees"):
        after = conf.get("holdout_after")
        lines.append(f"held-out gap by co-simulation ({conf['coupling']}): "
                     f"{conf['holdout_before']:.4f} before"
                     + (f", {after:.4f} after" if after is not None else "")
                     + f" (monolithic: {conf['holdout_before_monolithic']:.4f}"
                     + (f", {conf['holdout_after_monolithic']:.4f}" if after is not None else "")
                     + "); largest difference FMUs vs monolithic: "
                     f"{conf['max_relative_difference']['displacement']:.2g} (displacement), "
                     f"{conf['max_relative_difference']['acceleration']:.2g} (acceleration) "
                     "of the signal maxima")
    rt = r["runtime"]
    lines += ["", f"Runtime {rt['total_s']:.1f} s on {rt['executor']} (baseline "
                  f"{rt['baseline_s']:.1f} s, candidates {rt['candidates_s']:.1f} s).", "",
              "Gap measure, windows, bands and the decision rule: "
              "`master/diagnosis/METHOD.md`.", ""]
    return "\n".join(lines)


def write_outputs(out_dir: Path, report: dict, ctx, bd, scored, decision, figures=True) -> None:
    """report.json, report.md and (``figures``) the four figures in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    (out_dir / "report.md").write_text(markdown(report))
    if not figures:
        return
    from .figures import gap_heatmap, holdout_overlay, intervals_figure, residual_tf
    gap_heatmap(out_dir / "gap_heatmap.png", bd)
    k = ctx.holdout[0]
    p = ctx.passages[k]
    base = ctx.baseline[k]
    edges = window_edges(ctx.setup.bridge.span_m, ctx.setup.train.axle_base_m(),
                         p.speed_kmh / 3.6, p.start_s, p.end_s)
    edges["lowpass_hz"] = ctx.lowpass_hz
    channels = report["breakdown"]["channels"]
    sensors = report["breakdown"]["sensors"]
    residual_tf(out_dir / "residual_tf.png", p, p.measured - base, edges, channels, sensors)
    found = decision.get("verdicts", [])
    enriched = decision["final_predictions"][0] if found else None
    label = " + ".join(f["effect"] for f in found) or decision["verdict"]
    holdout_overlay(out_dir / "holdout_overlay.png", p, base, enriched, label, channels, sensors)
    intervals_figure(out_dir / "intervals.png", report)
    log.info("wrote %s", out_dir)


def _train_words(train: dict) -> str:
    """A report's passage train table in words: ``EN57 RSSR``, ``HSLM-A4``, or an axle
    list's name and axle count."""
    if "axles" in train:
        return f"{train.get('name', 'axle list')} ({len(train['axles'])} axles)"
    return " ".join(str(train[k]) for k in ("preset", "composition") if k in train)

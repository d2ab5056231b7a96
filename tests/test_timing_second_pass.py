"""The second timing pass (master/diagnosis/context.py ``DiagnosisContext.retimed``): where a real
effect dominates the baseline's misfit the timing calibration against the baseline is not
applied, and against the model with that effect it finds the chain delays again.

The records here are the diagnosis's own moving-force model with a stiffer span, each channel
delayed by a known amount and with white noise: what the machinery must recover.
"""
import numpy as np
import pytest

from bridge_fmu import bridge_preset
from vehicle_fmu import Train
from master.diagnosis.context import build_context
from master.diagnosis.effects import apply_effect
from master.diagnosis.model_setup import ModelSetup, passage_scenario
from master.diagnosis.timing import delayed
from master.reference.monolithic import run_monolithic
from test_diagnosis_channels import Record

CHANNELS = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "acceleration"))
DELAYS_S = np.array([0.0062, 0.0031, 0.0124])     # per channel: a chain's latency
SPEEDS_KMH = (31.0, 44.0, 57.0)
FACTOR = 0.85                                      # EI of the "real" span / the model's


def _base():
    preset = bridge_preset("KO30")
    span = preset.parameters.span_m
    sensors = (("mid", 0.5 * span), ("q1", 0.25 * span))
    bridge = preset.parameters.with_overrides(sensor_x_m=sensors[0][1],
                                              sensors_x_m=tuple(x for _, x in sensors))
    setup = ModelSetup(bridge=bridge, train=Train.from_composition("RS"), model="mf",
                       time_step_s=preset.time_step_s, lowpass_hz=preset.lowpass_hz)
    return setup, sensors


def _records(truth, seed, lead_s=1.0, tail_s=2.0, real_speed_factors=None):
    """Records of ``truth`` at SPEEDS_KMH × ``real_speed_factors`` (default 1), recorded at
    SPEEDS_KMH, each channel delayed by DELAYS_S, with white noise."""
    rng = np.random.default_rng(seed)
    h = truth.time_step_s
    factors = np.ones(len(SPEEDS_KMH)) if real_speed_factors is None else real_speed_factors
    out = []
    for k, (v, f) in enumerate(zip(SPEEDS_KMH, factors)):
        end = (truth.bridge.span_m + truth.train.axle_base_m()) / (v / 3.6) + tail_s
        res = run_monolithic(passage_scenario(truth, v * f, -lead_s, end), progress=False)
        n = int(np.floor((end + lead_s) / h + 1e-9)) + 1
        index = {"mid": 0, "q1": 1}
        rows = np.array([res.sensor_signals(q)[index[s], :n] for s, q in CHANNELS])
        rows = np.array([delayed(r, d, h) for r, d in zip(rows, DELAYS_S)])
        sigma = np.array([2e-5 if q == "displacement" else 0.01 for _, q in CHANNELS])[:, None]
        out.append(Record(f"p{k + 1:02d}", v, None, -lead_s + h * np.arange(n),
                          rows + sigma * rng.normal(size=rows.shape), CHANNELS))
    return out


@pytest.fixture(scope="module")
def case():
    base, sensors = _base()
    truth = apply_effect(base, "bridge_stiffness", {"factor": FACTOR})
    ctx = build_context("second-pass", base, sensors, _records(truth, seed=21), converge=False)
    return base, truth, ctx


def test_first_pass_against_the_baseline_is_not_applied(case):
    base, truth, ctx = case
    assert ctx.timing["pass"] == 1
    assert not ctx.timing["applied"], ctx.timing["reason"]
    # the records are left as measured, and kept as such for a second pass
    assert all(np.array_equal(p.measured, q.measured) for p, q in zip(ctx.passages, ctx.untimed))


def test_second_pass_on_top_of_the_effect_finds_the_chain_delays(case):
    base, truth, ctx = case
    retimed, report = ctx.retimed(truth, ["bridge_stiffness"])
    assert retimed is not None, report["reason"]
    assert report["pass"] == 2 and report["applied"]
    assert report["fitted_on_top_of"] == ["bridge_stiffness"]
    assert report["first_pass"]["applied"] is False
    found = np.array([report["delays_s"][f"{s}.{q}"] for s, q in CHANNELS])
    assert np.max(np.abs(found - DELAYS_S)) < 0.3e-3, found
    # no speed scatter in these records: the factors stay at 1
    assert max(abs(f - 1.0) for f in report["speed_factors"].values()) < 1e-3
    assert report["baseline_gap_after"] < 0.3 * report["baseline_gap_before"]
    # the re-timed context starts over: no baseline yet, the records shifted, the originals kept
    assert retimed.baseline == {} and retimed.discretisation == {}
    assert retimed.timing is report and retimed.untimed is ctx.untimed
    assert not np.allclose(retimed.passages[0].measured, ctx.untimed[0].measured)
    assert retimed.setup is ctx.setup


def test_second_pass_without_the_effect_is_refused(case):
    base, truth, ctx = case
    again, report = ctx.retimed(ctx.setup, [])
    assert again is None and not report["applied"]
    assert "not applied" in report["reason"]


def test_retimed_needs_the_records_as_measured(case):
    base, truth, _ = case
    ctx = build_context("no-timing", base, _base()[1], _records(truth, seed=22)[:2],
                        converge=False, timing=False)
    with pytest.raises(ValueError, match="timing=False"):
        ctx.retimed(truth, ["bridge_stiffness"])


# -- the diagnosis's rule (diagnose._second_timing_pass) ------------------------------------
def _serial():
    from master.fanout import fan_out
    return fan_out(1, "serial")


def _second(ctx, factor):
    """diagnose's second pass after a first search that found bridge_stiffness ``factor``."""
    from master.diagnosis.diagnose import _second_timing_pass
    decision = {"verdict": "bridge_stiffness", "verdicts": [
        {"effect": "bridge_stiffness",
         "candidate": {"effect": "bridge_stiffness", "parameters": {"factor": factor}}}]}
    ex = _serial()
    try:
        return _second_timing_pass(ctx, ex, ["bridge_stiffness"], decision)
    finally:
        ex.close()


def test_diagnosis_takes_the_second_pass_when_the_first_was_not_applied(case):
    base, truth, ctx = case
    retimed = _second(ctx, FACTOR)
    assert retimed is not None
    assert retimed.timing["pass"] == 2
    assert retimed.timing["first_pass_verdicts"] == ["bridge_stiffness"]
    assert retimed.timing["first_pass_verdict"] == "bridge_stiffness"
    assert "second_pass" not in ctx.timing


def _applied_first(factor, seed):
    base, sensors = _base()
    truth = apply_effect(base, "bridge_stiffness", {"factor": factor})
    ctx = build_context("applied-first", base, sensors, _records(truth, seed=seed),
                        converge=False)
    assert ctx.timing["applied"], ctx.timing["reason"]
    return ctx


def test_an_applied_first_pass_that_a_second_does_not_beat_stands():
    """A span 0.1 % stiffer behind chain delays: the first pass (against the baseline) is
    applied — timing is nearly all of the misfit — and re-timing against the stiffer model
    gains less than RETIME_GAIN: the first pass stands, the attempt is reported."""
    ctx = _applied_first(0.999, seed=23)
    assert _second(ctx, 0.999) is None
    second = ctx.timing["second_pass"]
    assert second["pass"] == 2 and "not taken" in second["reason"]
    assert second["gap_with_first_pass_timing"] > 0


def _without_nuisances(monkeypatch):
    """Timing fitted against the model alone, with no effect beside it (as for an effect
    outside master.diagnosis.timing_nuisances: a joint, a flexible support)."""
    from master.diagnosis import context
    monkeypatch.setattr(context.EffectNuisances, "for_setup",
                        classmethod(lambda cls, setup: cls(setup, ())))


def test_fitted_beside_the_effect_the_first_pass_is_less_biased():
    """A span 1 % less stiff: the first pass fits the stiffness beside the timing (as a
    nuisance, dropped afterwards), so its delays absorb much less of it than against the
    baseline alone (below)."""
    ctx = _applied_first(0.99, seed=23)
    first = np.array([ctx.timing["delays_s"][f"{s}.{q}"] for s, q in CHANNELS])
    assert np.max(np.abs(first - DELAYS_S)) < 1.5e-3, first
    nuisance = ctx.timing["nuisance_effects"]
    assert set(nuisance) == {"payload", "bridge_stiffness", "damping"}   # moving forces: no rail
    assert nuisance["bridge_stiffness"] == pytest.approx(-0.01, abs=0.004)
    assert "fitted beside it" in ctx.timing["reason"]
    assert ctx.timing["gap_reference"] < ctx.timing["baseline_gap_before"]


def test_an_applied_first_pass_biased_by_an_effect_is_retimed(monkeypatch):
    """A span 1 % less stiff and the timing fitted against the baseline alone: the first pass
    is still applied, but its delays absorb part of the stiffness (the mid-span
    displacement's 6.2 ms read as ~9.6 ms); against the stiffer model the second pass finds
    the chain's delays and is taken."""
    _without_nuisances(monkeypatch)
    ctx = _applied_first(0.99, seed=23)
    first = np.array([ctx.timing["delays_s"][f"{s}.{q}"] for s, q in CHANNELS])
    assert np.max(np.abs(first - DELAYS_S)) > 2e-3
    retimed = _second(ctx, 0.99)
    assert retimed is not None
    second = np.array([retimed.timing["delays_s"][f"{s}.{q}"] for s, q in CHANNELS])
    # within 0.5 ms (the first pass: > 2 ms off), and the channels' relative delays to 0.1 ms
    assert np.max(np.abs(second - DELAYS_S)) < 0.5e-3, second
    assert np.ptp((second - DELAYS_S)) < 0.1e-3, second
    assert retimed.timing["baseline_gap_after"] ** 2 < \
        0.8 * retimed.timing["gap_with_first_pass_timing"] ** 2


# -- re-timing on the best candidate of a search that found nothing -------------------------
def _scored(effect, z, shrink=0.1, params=None, failed=False):
    return {"effect": effect, "z": z, "shrink": shrink, "explained": 0.2,
            "holdout_after": None if failed else 0.5, "parameters": params or {}}


@pytest.mark.parametrize("applied, verdict, want", [
    (False, "unexplained", ["rail_joint"]),     # the best significant candidate
    (True, "unexplained", []),                  # the records were re-timed already
    (False, "none", []),                        # nothing to explain
])
def test_the_second_pass_of_a_search_that_found_nothing_uses_its_best_candidate(
        applied, verdict, want):
    from types import SimpleNamespace
    from master.diagnosis.decide import Thresholds
    from master.diagnosis.diagnose import retiming_basis
    t = Thresholds()
    scored = [_scored("wheel_flat", 0.0, failed=True), _scored("payload", t.z_min - 1),
              _scored("track_irregularity", 50.0, shrink=-0.01),
              _scored("rail_joint", t.z_min + 1), _scored("damping", 100.0)]
    ctx = SimpleNamespace(timing={"applied": applied})
    found, first = retiming_basis(ctx, {"verdict": verdict, "verdicts": []}, scored, t)
    assert [c["effect"] for c in found] == want
    assert first == (f"unexplained (best candidate: {want[0]})" if want else "")
    # a search with verdicts re-times on them, whatever the scores
    decision = {"verdict": "damping", "verdicts": [{"effect": "damping",
                                                    "candidate": scored[-1]}]}
    assert retiming_basis(ctx, decision, scored, t) == ([scored[-1]], "damping")


def test_the_best_candidate_of_an_unexplained_search_re_times_the_records(case):
    """The first pass refused (a 15 % stiffer span), a first search that named nothing but
    whose best candidate is the stiffness: the second pass on top of it is taken, and the
    report says it came from an unexplained search."""
    from master.diagnosis.diagnose import _second_timing_pass
    base, truth, ctx = case
    best = {"effect": "bridge_stiffness", "parameters": {"factor": FACTOR}}
    ex = _serial()
    try:
        retimed = _second_timing_pass(ctx, ex, ["bridge_stiffness"],
                                      {"verdict": "unexplained", "verdicts": []}, [best],
                                      "unexplained (best candidate: bridge_stiffness)")
    finally:
        ex.close()
    assert retimed is not None and retimed.timing["pass"] == 2
    assert retimed.timing["fitted_on_top_of"] == ["bridge_stiffness"]
    assert retimed.timing["first_pass_verdicts"] == []
    assert retimed.timing["first_pass_verdict"] == "unexplained (best candidate: bridge_stiffness)"
    got = np.array([retimed.timing["delays_s"][f"{s}.{q}"] for s, q in CHANNELS])
    assert np.max(np.abs(got - DELAYS_S)) < 1e-3, got


def test_a_second_pass_that_fails_leaves_the_first_standing(case, monkeypatch):
    """An error inside the second calibration does not stop the diagnosis: the first
    pass's timing stands and the report says the second failed, and why."""
    from dataclasses import replace
    from master.diagnosis import context
    from master.diagnosis.model_setup import EffectError
    base, truth, ctx = case
    mine = replace(ctx)                     # _second_timing_pass records on ctx.timing

    def fails(self, setup, on_top_of):
        raise EffectError("effect damping parameter ratio = 0.072 lies outside its range")

    monkeypatch.setattr(context.DiagnosisContext, "retimed", fails)
    assert _second(mine, FACTOR) is None
    second = mine.timing["second_pass"]
    assert second["failed"] and not second["applied"]
    assert second["fitted_on_top_of"] == ["bridge_stiffness"]
    assert "EffectError" in second["reason"] and "0.072" in second["reason"]
    assert mine.timing["pass"] == 1 and "second_pass" not in ctx.timing


def test_on_top_of_an_effect_on_the_speed_the_common_factor_is_not_held(case, monkeypatch):
    """The second pass on top of ``speed_error`` (an effect that acts on the speed) leaves a
    small common speed factor to it; on top of any other effect it is held at 1."""
    from master.diagnosis import context
    base, truth, ctx = case
    seen = []

    def spy(*args, hold_small_common=True, **kw):
        seen.append(hold_small_common)
        raise ValueError("spied")

    monkeypatch.setattr(context, "calibrate_timing", spy)
    for on_top_of in (["speed_error"], ["bridge_stiffness"], ["payload", "speed_error"]):
        with pytest.raises(ValueError, match="spied"):
            ctx.retimed(truth, on_top_of)
    assert seen == [False, True, False]

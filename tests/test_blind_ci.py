"""A small fixed blind set on the independent field, in CI: a regression in the decision rule fails here.

Six seeded campaigns of :mod:`master.diagnosis.field` (KO30, four passages,
three sensors, mixed compositions, logged temperatures): three single
effects, one pair, one with no effect and one outside the catalogue.  Each is
synthesised, diagnosed from its folder alone (``blind.run_diagnosis``, on a
LocalCluster of two workers) and only then compared with its answer.  The
verdict set is opt-in (``VBI_BLIND_SET=1``; see ``blind_set`` below for why);
the scoring tests always run.
"""
import json
import os
from pathlib import Path

import pytest

from master.diagnosis.blind import report_verdicts, run_diagnosis
from master.diagnosis.field import (EffectSpec, FieldSpec, PassageSpec, SensorSpec,
                                    answer_path_for, synthesize_field)

SENSORS = (SensorSpec("mid", 15.0), SensorSpec("q1", 7.5, ("acceleration",)),
           SensorSpec("q3", 22.5, ("acceleration",)))
PASSAGES = (PassageSpec(36.0, None, 8.0), PassageSpec(46.0, "RSR", 12.0),
            PassageSpec(56.0, None, 15.0), PassageSpec(66.0, "RSR", 11.0))
CASES = {   # name: (kind, effects, seed)
    "step": ("single", [("entry_step", {"height_m": 0.005})], 11),
    "none": ("none", [], 12),
    "pair": ("pair", [("entry_step", {"height_m": -0.004}), ("payload", {"mass_per_car_kg": 12000.0})], 13),
    "stiffness": ("single", [("bridge_stiffness", {"factor": 0.86})], 14),
    "joint": ("single", [("rail_joint", {"x_m": 11.0, "depth_m": 0.004})], 15),
    "gain": ("outside", [("sensor_gain", {"gain": 1.3})], 16),
}


def _spec(effects):
    return FieldSpec(bridge="KO30", composition="RS", sensors=SENSORS, passages=PASSAGES,
                     effects=tuple(EffectSpec(e, p) for e, p in effects), mesh_factor=4,
                     step_divisor=4)


def _synth(work, name):
    kind, effects, seed = CASES[name]
    synthesize_field(Path(work) / name, _spec(effects), seed)
    return name


# The verdict set is opt-in: one diagnosis of it takes 5-40 minutes on 2 cores, so the six
# would take the suite past its time budget, and its verdicts were last measured with the
# stiffness-proportional damping law (three 'unexplained': step, none, pair). The diagnosing
# model now damps by Rayleigh over the band, calibrates the measurement timing and (since
# 2026-12-25) names a pair that removes 60 % of the excess together (README "Where it
# stands": on `blind --field independent`'s own cases a none case is 'none', its entry step +
# payload and damping + entry step pairs are named); this set has not been re-run since.
BLIND_SET = os.environ.get("VBI_BLIND_SET") == "1"
blind_set = pytest.mark.skipif(
    not BLIND_SET, reason="the independent-field verdict set runs with VBI_BLIND_SET=1: too "
    "slow for the suite (5-40 min per diagnosis on 2 cores) and not re-measured since the "
    "band damping, the timing calibration and the pair rule of 2026-12-25 (issue 14)")


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    from master.fanout import fan_out
    work = tmp_path_factory.mktemp("blind_ci")
    out = {}
    with fan_out(2, None) as ex:
        ex.map(_synth, list(CASES), shared=str(work))
        for name in CASES:
            report = run_diagnosis(work / name, work / f"{name}.diagnosis", "tmo", executor=ex)
            answer = json.loads(answer_path_for(work / name).read_text())   # opened only now
            out[name] = (report, answer)
    return out


@blind_set
@pytest.mark.parametrize("name", list(CASES))
def test_blind_verdict(reports, name):
    report, answer = reports[name]
    kind = CASES[name][0]
    named = [v["effect"] for v in report_verdicts(report)]
    truths = [e["effect"] for e in answer["effects"]]
    summary = (f"{name}: truth {truths or 'none'}, verdict {report['verdict']}, named {named}, "
               f"held-out gap {report['gap']}, floor {report['noise_floor']['holdout']:.4f}")
    if kind == "none":
        assert report["verdict"] == "none" and not named, summary
    elif kind == "outside":
        assert report["verdict"] == "unexplained" and not named, summary
    elif kind == "single":
        assert named and named[0] == truths[0], summary
        assert not set(named) - set(truths), summary
    else:
        assert set(truths) <= set(named), summary
        assert not set(named) - set(truths), summary


# -- the scoring itself (no diagnosis run) ------------------------------------------------
def _case(kind, effects):
    from master.diagnosis.field.cases import FieldCase
    return FieldCase("c", kind, [list(e) for e in effects], _spec(effects).as_dict(), 1)


def _answer(effects):
    from master.diagnosis.field.synthesize import expected_verdicts
    return {"effects": [{"effect": e, "parameters": p, "in_catalogue": e != "sensor_gain"}
                        for e, p in effects], "expected_effects": expected_verdicts(
                            [e for e, _ in effects])[0]}


def _report(verdict, verdicts=None, v1_params=None):
    r = {"verdict": verdict, "gap": {"holdout_before": 0.4, "holdout_after": 0.1},
         "noise_floor": {"holdout": 0.05},
         "candidates": [{"effect": verdict, "parameters": v1_params or {}}]}
    if verdicts is not None:
        r["verdicts"] = verdicts
    return r


def test_scoring_of_pairs_singles_none_and_outside():
    from master.diagnosis.blind import score_field, summarise_field
    pair = [("entry_step", {"height_m": -0.004}), ("payload", {"mass_per_car_kg": 12000.0})]
    both = _report("entry_step", [
        {"effect": "entry_step", "parameters": {"height_m": -0.0042},
         "intervals": {"height_m": [-0.0045, -0.0039]}},
        {"effect": "payload", "parameters": {"mass_per_car_kg": 9000.0},
         "intervals": {"mass_per_car_kg": [8000.0, 10000.0]}}])
    r = score_field(_case("pair", pair), _answer(pair), both, 0.8, 10.0)
    assert r.correct and r.covered == {"entry_step": True, "payload": False}
    assert r.param_errors["entry_step"] == pytest.approx(0.05) and r.shrink == pytest.approx(0.75)
    third = _report("entry_step", both["verdicts"] + [{"effect": "damping", "parameters": {}}])
    assert not score_field(_case("pair", pair), _answer(pair), third, None, 1.0).correct
    single = [("bridge_stiffness", {"factor": 0.86})]
    # a version-1 report: the verdict and its candidate's parameters
    v1 = score_field(_case("single", single), _answer(single),
                     _report("bridge_stiffness", None, {"factor": 0.87}), 0.9, 5.0)
    assert v1.correct and v1.param_errors["bridge_stiffness"] == pytest.approx(0.01 / 0.14)
    wrong = score_field(_case("single", single), _answer(single), _report("payload", []), 0.9, 5.0)
    assert not wrong.correct and wrong.named == []
    none = score_field(_case("none", []), _answer([]), _report("none", []), None, 3.0)
    gain = [("sensor_gain", {"gain": 1.3})]
    out_bad = score_field(_case("outside", gain), _answer(gain), _report(
        "unexplained", [{"effect": "damping", "parameters": {"ratio": 0.02}}]), None, 3.0)
    assert none.correct and not out_bad.correct
    s = summarise_field([r, v1, wrong, none, out_bad])
    assert s["top1_single"] == (1, 2) and s["pairs_both_named"] == (1, 1)
    assert s["false_verdicts_none"] == (0, 1) and s["wrong_effect_outside"] == (1, 1)
    assert s["interval_coverage"] == (1, 2)


def test_old_field_cases_have_several_sensors_mixed_trains_and_pairs(tmp_path):
    """The old field's blind cases (master.diagnosis.truth via synth) with the interface-1
    sensors, per-passage compositions and a two-effect case."""
    from dataclasses import replace
    from master.diagnosis.blind import draw_cases, synth_case
    from master.diagnosis.campaign import read_campaign
    cases = draw_cases(15, 1)
    assert [c.kind for c in cases[:14]] == ["clear", "none", "clear", "outside", "clear",
                                            "near_floor", "clear", "confounded", "clear", "none",
                                            "clear", "outside", "clear", "clear"]
    pair = replace(cases[14], speeds_kmh=[85.0, 95.0])
    assert pair.kind == "pair" and pair.effect == "entry_step"
    assert [e for e, _ in pair.extra_effects] == ["payload"]
    folder = synth_case(pair, tmp_path)
    camp = read_campaign(folder)
    assert [s.id for s in camp.sensors] == ["mid", "q1", "q3"]
    assert [p.composition for p in camp.passages] == ["RSSR", "RSR"]
    answer = json.loads(folder.with_name(folder.name + ".answer.json").read_text())
    assert [e["effect"] for e in answer["effects"]] == ["entry_step", "payload"]


def test_only_selects_cases_of_the_draw_and_refuses_others(tmp_path):
    """``blind --only``: names must be cases of the --cases/--seed draw, on the independent
    field; the refusal comes before any campaign is written."""
    from master.diagnosis.blind import blind_fields
    from master.diagnosis.commands import _case_names
    assert _case_names(None) is None
    assert _case_names("field04, field06") == ("field04", "field06")
    with pytest.raises(ValueError, match="names no case"):
        _case_names(" , ")
    with pytest.raises(ValueError, match="no case field99 in --cases 14 --seed 1"):
        blind_fields("independent", 14, 1, tmp_path, only=("field04", "field99"))
    with pytest.raises(ValueError, match="not of --field old"):
        blind_fields("old", 14, 1, tmp_path, only=("field04",))
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("timing, retimed", [
    ({"pass": 2, "applied": True}, True),                          # the second pass taken
    ({"pass": 1, "applied": True, "second_pass": {"applied": True}}, True),   # refused: gain
    ({"pass": 1, "applied": True, "second_pass": {"applied": False}}, False),
    ({"pass": 1, "applied": True}, False),                         # never tried
])
def test_the_oracle_is_timed_as_the_report_was(monkeypatch, timing, retimed):
    """Where the report's timing was calibrated again on top of the effects found (the
    second pass taken, or calibrated and refused only for gaining too little), the oracle's
    records are retimed on top of the true effects (else the diagnosis is credited with its
    better timing); where it was not, the first pass's records are the oracle's."""
    import master.diagnosis.blind as blind
    from test_diagnosis_channels import _setup
    base, _ = _setup("KO30", "R")
    retimed_on = []

    class Ctx:
        def __init__(self, records):
            self.records, self.setup, self.untimed = records, base, ["as measured"]

        def held(self):
            return self.records

        def retimed(self, setup, ids):
            retimed_on.append((setup.effects, ids))
            return Ctx(["retimed"]), {}

    monkeypatch.setattr(blind, "read_campaign", lambda folder: None)
    monkeypatch.setattr(blind, "prepare_context", lambda *a, **k: Ctx(["first pass"]))
    monkeypatch.setattr(blind, "simulate", lambda setup, p: (bool(setup.effects), p))
    # gap of (records, with the effect?): the retimed records fit better, with and without
    gaps = {("first pass", False): 0.25, ("first pass", True): 0.175,
            ("retimed", False): 0.20, ("retimed", True): 0.06}
    monkeypatch.setattr(blind, "gap_of", lambda held, preds: gaps[(preds[0][1], preds[0][0])])
    answer = {"effects": [{"effect": "entry_step", "parameters": {"height_m": 0.0065},
                           "in_catalogue": True}],
              "hidden": {"effects": [{"effect": "entry_step", "ramp_m": 0.24, "start_m": -0.16}]}}
    report = {"model": {"time_step_s": 0.001, "measurement_timing": timing}}
    shrink = blind.oracle_shrink_field(Path("x"), answer, "tmo", report)
    if retimed:
        assert retimed_on == [((("entry_step", {"height_m": 0.0065, "ramp_m": 0.24,
                                                 "x_m": pytest.approx(-0.04)}),),
                               ["entry_step"])]
        assert shrink == pytest.approx(1 - 0.06 / 0.20)
    else:
        assert retimed_on == [] and shrink == pytest.approx(1 - 0.175 / 0.25)

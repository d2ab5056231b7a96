"""synth → diagnose end to end on small campaigns (serial executor, a subset of candidates)."""
import argparse
import json

import numpy as np
import pytest

from master.diagnosis.commands import add_diagnosis_parsers
from master.diagnosis.diagnose import diagnose
from master.diagnosis.sensitivity import ProfileInputs, column_responses
from master.diagnosis.synth import answer_path_for, synthesize
from master.diagnosis.effects import CATALOGUE, passage_scenario
from master.reference.monolithic import run_monolithic
from master.diagnosis.synth import base_setup

SHARED_KEYS = {"format", "campaign", "baseline_model", "verdict", "confounded_with", "location",
               "gap", "candidates"}
CANDIDATES = ["entry_step", "rail_joint", "damping"]


def _parser():
    parser = argparse.ArgumentParser()
    add_diagnosis_parsers(parser.add_subparsers(dest="command"))
    return parser


@pytest.fixture(scope="module")
def step_campaign(tmp_path_factory):
    folder = tmp_path_factory.mktemp("e2e") / "step"
    args = _parser().parse_args(["synth", "--bridge", "KO30", "--train", "RS", "--effect",
                                 "entry_step", "--param", "height_m=0.005", "--speeds", "40,55,70",
                                 "--seed", "3", "-o", str(folder)])
    assert args.execute(args) == 0
    return folder


def test_synth_writes_the_campaign_and_a_separate_answer(step_campaign):
    assert (step_campaign / "campaign.json").exists()
    assert sorted(p.name for p in step_campaign.iterdir()) == ["campaign.json", "p01.csv",
                                                               "p02.csv", "p03.csv"]
    answer = json.loads(answer_path_for(step_campaign).read_text())
    assert answer["effect"] == "entry_step" and answer["parameters"] == {"height_m": 0.005}
    meta = json.loads((step_campaign / "campaign.json").read_text())
    assert "entry_step" not in json.dumps(meta)


def test_diagnosis_recovers_the_entry_step(step_campaign, tmp_path):
    out = tmp_path / "diag"
    report = diagnose(step_campaign, out, scheduler="serial", candidates=CANDIDATES, check_fmus=False)
    assert SHARED_KEYS <= set(report)
    assert report["format"] == "vbi-diagnosis/2"       # version 2 keeps every key of 1
    assert report["verdict"] == "entry_step" and report["confounded_with"] == []
    assert [v["effect"] for v in report["verdicts"]] == ["entry_step"]
    best = report["candidates"][0]
    assert best["effect"] == "entry_step"
    assert best["parameters"]["height_m"] == pytest.approx(0.005, rel=0.1)
    assert report["gap"]["holdout_after"] < 0.5 * report["gap"]["holdout_before"]
    for c in report["candidates"]:
        assert {"effect", "parameters", "holdout_before", "holdout_after", "shrink"} <= set(c)
    assert set(report["location"]) == {"sensor", "channel", "window", "band_hz"}
    assert report["location"]["channel"] in ("displacement", "acceleration")
    assert report["location"]["window"] in ("approach", "entry", "forced", "exit", "free")
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["verdict"] == "entry_step"
    for name in ("report.md", "gap_heatmap.png", "residual_tf.png", "holdout_overlay.png",
                 "intervals.png"):
        assert (out / name).stat().st_size > 0


def test_a_failing_candidate_is_reported_and_the_others_finish(step_campaign, monkeypatch):
    def broken(ctx):
        raise RuntimeError("simulated solver blow-up")
    monkeypatch.setattr(CATALOGUE["damping"], "fit", broken)
    report = diagnose(step_campaign, None, scheduler="serial", candidates=["damping", "entry_step"],
                      check_fmus=False, timing=False)
    failed = [c for c in report["candidates"] if c["effect"] == "damping"]
    assert failed and failed[0]["status"] == "failed" and "blow-up" in failed[0]["error"]
    assert failed[0]["holdout_after"] is None
    assert report["verdict"] == "entry_step"


def test_no_effect_gives_no_verdict(tmp_path):
    folder = tmp_path / "clean"
    synthesize(folder, "KO30", "RS", (40, 60), (), seed=5)
    # the old field has no sensor chain to calibrate: its records' timing is taken as exact
    report = diagnose(folder, None, scheduler="serial", candidates=["entry_step", "damping"],
                      check_fmus=False, timing=False)
    assert report["verdict"] == "none" and report["verdicts"] == []
    timing = report["model"]["measurement_timing"]
    assert timing["pass"] == 0 and not timing["applied"] and "not run" in timing["reason"]
    from master.diagnosis.report import markdown
    assert "timing is taken as exact" in markdown(report)
    assert report["gap"]["holdout_after"] == report["gap"]["holdout_before"]
    # gap² is 1.42 floor²: above rule 1's margin, so the candidates were fitted (rule 2: none)
    ratio2 = (report["gap"]["holdout_before"] / report["noise_floor"]["holdout"]) ** 2
    assert 1.25 < ratio2 < 2.0
    assert [c["effect"] for c in report["candidates"]] and "None fitted" not in markdown(report)
    # with a wider none margin the baseline is at the floor: no candidate is fitted, rule 1
    # decides whatever they would do
    from master.diagnosis.decide import Thresholds
    wide = diagnose(folder, None, scheduler="serial", candidates=["entry_step", "damping"],
                    check_fmus=False, timing=False, thresholds=Thresholds(none_margin=0.5))
    assert wide["verdict"] == "none" and wide["candidates"] == []
    assert wide["runtime"]["candidates_s"] < 1.0 and "None fitted" in markdown(wide)
    assert wide["gap"]["holdout_before"] == report["gap"]["holdout_before"]


def test_column_responses_superpose_exactly():
    setup = base_setup("KO30", "RS", "tmo")
    sc = passage_scenario(setup, 50.0, -0.5, 7.0)
    from bridge_fmu.irregularities import EntryStep, RailJoint
    profiles = [EntryStep(0.003), RailJoint(11.0, 0.002)]
    cols = column_responses(sc, ProfileInputs(profiles))
    base = run_monolithic(sc, progress=False)
    for k, p in enumerate(profiles):
        full = run_monolithic(sc, profile=p, progress=False)
        diff = full.acceleration_m_s2 - base.acceleration_m_s2
        np.testing.assert_allclose(cols.acceleration_m_s2[:, k], diff, atol=1e-8 * np.abs(diff).max())


def test_fmus_are_consistent_with_the_reference_on_the_verdict(step_campaign, built_fmus):
    """The entry step's before/after gaps from the FMUs equal the monolithic ones."""
    report = diagnose(step_campaign, None, scheduler="serial", candidates=["entry_step"],
                      figures=False, fmu_dir=built_fmus, timing=False)
    conf = report["cosim_confirmation"]
    assert report["verdict"] == "entry_step" and conf["status"] == "ok", conf
    assert conf["holdout_before"] == pytest.approx(report["gap"]["holdout_before"], rel=1e-6)
    assert conf["holdout_after"] == pytest.approx(report["gap"]["holdout_after"], rel=1e-6)
    assert conf["max_relative_difference"]["displacement"] < 1e-6


def test_fmus_missing_an_effect_disagree_with_the_reference(step_campaign, built_fmus,
                                                          monkeypatch):
    """The check's thresholds (1e-6 of the signal maxima) catch FMUs run without the verdict's
    parameters: here the bridge FMU does not get the entry step."""
    from master.diagnosis import consistency
    monkeypatch.setattr(consistency, "fmu_parameters", lambda setup, passage_index=0: {})
    report = diagnose(step_campaign, None, scheduler="serial", candidates=["entry_step"],
                      figures=False, fmu_dir=built_fmus, timing=False)
    conf = report["cosim_confirmation"]
    assert report["verdict"] == "entry_step" and conf["status"] == "disagrees", conf
    assert conf["max_relative_difference"]["acceleration"] > 1e-3
    assert conf["thresholds"] == {"displacement": 1e-6, "acceleration": 1e-6}


def test_fmu_parameters_of_model_setups():
    from bridge_fmu.irregularities import BSplineProfile, EntryStep, RandomIrregularity
    from master.diagnosis.effects import NoFmuParameters, bridge_fmu_parameters
    assert bridge_fmu_parameters(None) == {}
    assert bridge_fmu_parameters(EntryStep(-0.002, ramp_m=0.5)) == {
        "entry_step_height_m": -0.002, "entry_step_ramp_m": 0.5, "entry_step_x_m": 0.0}
    assert bridge_fmu_parameters(EntryStep(0.002, x_m=-0.2))["entry_step_x_m"] == -0.2
    assert bridge_fmu_parameters(RandomIrregularity(1e-3, -15.0, 30.0, seed=4))[
        "track_irregularity_seed"] == 4
    spline = bridge_fmu_parameters(BSplineProfile(-20.0, 0.5, np.arange(12) * 1e-5))
    assert spline["track_profile_n"] == 12 and spline["track_profile_coefficient[12]"] == 1.1e-4
    with pytest.raises(NoFmuParameters, match="BSplineProfile"):
        bridge_fmu_parameters(BSplineProfile(-20.0, 0.5, np.zeros(257)))
    from bridge_fmu.track import CompositeProfile
    with pytest.raises(NoFmuParameters, match="EntryStep"):     # the FMU takes one step
        bridge_fmu_parameters(CompositeProfile([EntryStep(0.002), EntryStep(0.001, x_m=3.0)]))


def test_the_no_timing_flag_reaches_the_diagnosis(monkeypatch, tmp_path):
    import master.diagnosis.diagnose as module

    class Called(Exception):
        """Raised by the stand-in diagnosis with the keyword arguments it was given."""

    def fake(*args, **kwargs):
        raise Called(kwargs)

    monkeypatch.setattr(module, "diagnose", fake)
    for flags, expected in (([], True), (["--no-timing"], False)):
        args = _parser().parse_args(["diagnose", str(tmp_path), *flags])
        with pytest.raises(Called) as got:
            args.execute(args)
        assert got.value.args[0]["timing"] is expected

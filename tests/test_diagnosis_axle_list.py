"""Axle-list trains in the diagnosis (PROJECT EXTENSION of vbi-campaign/2, FORMATS.md
"Axle-list trains"): campaign.json trains ``{"preset": "HSLM-A4"}`` or ``{"axles": [{"x_m",
"load_N"}, ...]}`` are read (every bad value named), mixed EN57 / axle-list campaigns refused,
such trains run as moving forces, the effects that need a vehicle or a wheel–rail contact say
so (``Effect.not_applicable``), synth writes such a campaign that reads back as written, and a
small diagnosis names a hidden bridge_stiffness with its factor.

SI units; displacement and acceleration positive downward.
"""
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from bridge_fmu.irregularities import EntryStep
from master.diagnosis.campaign import (CampaignError, column_name, read_campaign, train_table,
                                       write_campaign)
from master.diagnosis.effects import (CATALOGUE, FIELD_ONLY, EffectError, apply_effect,
                                      default_parameters, passage_scenario)
from master.diagnosis.synth import FieldSettings, SynthError, base_setup, synthesize
from master.reference.monolithic import run_monolithic
from vehicle_fmu import Train
from vehicle_fmu.hslm import hslm_a

FS = 250.0
SPAN = 30.0                                   # KO30
FOUR = [{"x_m": 0.0, "load_N": 170e3}, {"x_m": 3.0, "load_N": 170e3},
        {"x_m": 14.0, "load_N": 150e3}, {"x_m": 17.0, "load_N": 150e3}]
SENSORS = [{"id": "mid", "x_m": 15.0, "channels": ["displacement", "acceleration"]},
           {"id": "q1", "x_m": 7.5, "channels": ["acceleration"]}]
CHANNELS = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "acceleration"))
# The effects moving forces cannot show (FORMATS.md table): rail level and wheel defects act
# through the wheel–rail contact, payload and vehicle dynamics through the cars.
NOT_FOR_MOVING_FORCES = {"track_irregularity", "entry_step", "rail_joint", "wheel_flat",
                         "payload", "vehicle_dynamics"}
CHEAP = FieldSettings(substeps=2, sample_rate_hz=FS)


# -- campaign files -----------------------------------------------------------------------------

def _record(speed_kmh, axle_base_m, rng, start=-1.2, tail=2.2):
    end = (SPAN + axle_base_m) / (speed_kmh / 3.6) + tail
    t = start + np.arange(int((end - start) * FS) + 1) / FS
    return t, {column_name(s, c): (1e-3 if c == "displacement" else 1e-2)
               * rng.standard_normal(t.size) for s, c in CHANNELS}


def _meta(train, passages):
    """A version-2 campaign on KO30; ``passages``: (speed_kmh, own train table or None)."""
    entries = []
    for k, (v, own) in enumerate(passages):
        e = {"id": f"p{k + 1}", "file": f"p{k + 1}.csv", "speed_kmh": v}
        if own is not None:
            e["train"] = own
        entries.append(e)
    return {"format": "vbi-campaign/2", "bridge": {"preset": "KO30"}, "train": train,
            "sensors": json.loads(json.dumps(SENSORS)), "passages": entries}


def _signals(meta, axle_base_m=400.0, seed=0):
    """Records long enough for any train up to ``axle_base_m`` (longer than every HSLM-A)."""
    rng = np.random.default_rng(seed)
    return {p["id"]: _record(p["speed_kmh"], axle_base_m, rng) for p in meta["passages"]}


def test_hslm_preset_and_axle_list_trains_are_read(tmp_path):
    meta = _meta({"preset": "HSLM-A4"},
                 [(200.0, None), (250.0, {"preset": "hslm-a1"}),
                  (180.0, {"axles": FOUR, "name": "four"}),
                  (160.0, {"axle_positions_m": [2.0, 4.5], "axle_loads_N": [1e5, 1.2e5]})])
    c = read_campaign(write_campaign(tmp_path / "c", meta, _signals(meta)))
    assert c.axle_list and c.format_version == 2
    assert c.train == hslm_a("HSLM-A4").train() and c.train.axles.regular_length_m == 21.0
    p1, p2, p3, p4 = c.passages
    assert (p1.train_preset, p1.composition) == ("HSLM-A4", "HSLM-A4") and p1.train == c.train
    assert (p2.train_preset, p2.composition) == ("HSLM-A1", "HSLM-A1")
    assert p2.train.axle_base_m() == pytest.approx(37.525 + 20 * 18.0)   # 37.525 + (N+2)·D
    assert (p3.train_preset, p3.composition) == ("axles", "four")
    np.testing.assert_array_equal(p3.train.axle_offsets_m(), [0.0, 3.0, 14.0, 17.0])
    np.testing.assert_array_equal(p3.train.static_axle_loads_N(), [170e3, 170e3, 150e3, 150e3])
    # a list that starts behind 0 is measured from its first axle
    np.testing.assert_array_equal(p4.train.axle_offsets_m(), [0.0, 2.5])
    assert p4.train.composition == "axles" and c.compositions == ("HSLM-A4", "HSLM-A1", "four",
                                                                  "axles")


def test_en57_campaigns_read_as_before(tmp_path):
    meta = _meta({"preset": "EN57", "composition": "RSR"}, [(40.0, None),
                                                            (60.0, {"composition": "R"})])
    c = read_campaign(write_campaign(tmp_path / "c", meta, _signals(meta)))
    assert not c.axle_list and c.train.axles is None
    assert [(p.train_preset, p.composition) for p in c.passages] == [("EN57", "RSR"),
                                                                     ("EN57", "R")]


BAD_TRAINS = [
    ("decreasing offsets", {"axles": [FOUR[0], FOUR[2], FOUR[1]]},
     ["axle 3 position x_m = 3.0", "is not behind axle 2"]),
    ("two axles at one place", {"axles": [FOUR[0], {"x_m": 0.0, "load_N": 1e5}]},
     ["axle 2 position x_m = 0.0"]),
    ("negative load", {"axles": [FOUR[0], {"x_m": 3.0, "load_N": -1e5}]},
     ["axle 2 load_N = -100000.0", "positive finite force"]),
    ("NaN load", {"axles": [{"x_m": 0.0, "load_N": math.nan}]}, ["axle 1 load_N = nan"]),
    ("zero load", {"axles": [{"x_m": 0.0, "load_N": 0.0}]}, ["axle 1 load_N = 0.0"]),
    ("load not a number", {"axles": [{"x_m": 0.0, "load_N": "heavy"}]},
     ["axle 1 load_N = 'heavy'"]),
    ("empty list", {"axles": []}, ["is empty", "at least one axle"]),
    ("unknown preset", {"preset": "HSLM-A11"}, ["'HSLM-A11' is unknown", "HSLM-A10"]),
    ("both composition and axles", {"composition": "RSSR", "axles": FOUR},
     ["composition 'RSSR' beside an axle-list train"]),
    ("composition beside an HSLM preset", {"preset": "HSLM-A4", "composition": "RSSR"},
     ["composition 'RSSR' beside", "HSLM-A4"]),
    ("preset beside axles", {"preset": "EN57", "axles": FOUR},
     ["both preset 'EN57' and axles"]),
    ("HSLM name as EN57 letters", {"preset": "EN57", "composition": "HSLM-A4"},
     ["'HSLM-A4' is an axle-list preset", '{"preset": "HSLM-A4"}']),
    ("offset_m for x_m", {"axles": [{"offset_m": 0.0, "load_N": 1e5}]},
     ["axles[1]", "offset_m", "x_m"]),
    ("an axle with another key", {"axles": [{"x_m": 0.0, "load_N": 1e5, "mass_kg": 3.0}]},
     ["axles[1]", "x_m", "load_N"]),
    ("lengths differ", {"axle_positions_m": [0.0, 3.0], "axle_loads_N": [1e5]},
     ["has 1 loads for 2 axle positions"]),
    ("an axle list named like a preset", {"axles": FOUR, "name": "HSLM-A2"},
     ["name", "'HSLM-A2' names an HSLM-A preset"]),
]


@pytest.mark.parametrize("label,train,message", BAD_TRAINS, ids=[b[0] for b in BAD_TRAINS])
@pytest.mark.parametrize("where", ["campaign", "passage"])
def test_bad_axle_list_trains_are_named_and_nothing_is_written(label, train, message, where,
                                                                tmp_path):
    if where == "campaign":
        meta, place = _meta(train, [(200.0, None), (250.0, None)]), "campaign.json train"
    else:
        meta = _meta({"preset": "HSLM-A4"}, [(200.0, None), (250.0, train)])
        place = "passage p2 train"
    with pytest.raises(CampaignError) as err:
        write_campaign(tmp_path / "bad", meta, _signals(meta))
    text = str(err.value)
    assert place in text, text
    for part in message:
        assert part in text, text
    assert not (tmp_path / "bad").exists()


def test_axle_lists_are_a_version_2_extension(tmp_path):
    meta = {"format": "vbi-campaign/1", "bridge": {"preset": "KO30"},
            "train": {"preset": "HSLM-A4"}, "sensor": {"x_m": 15.0},
            "passages": [{"id": "p1", "file": "p1.csv", "speed_kmh": 200.0}]}
    t, _ = _record(200.0, 400.0, np.random.default_rng(0))
    with pytest.raises(CampaignError, match=r"campaign.json train: .*axle-list train: a project "
                                            r"extension of vbi-campaign/2, not available in "
                                            r"vbi-campaign/1"):
        write_campaign(tmp_path / "v1", meta, {"p1": (t, 0 * t, 0 * t)})


@pytest.mark.parametrize("campaign_train,passage_train,named", [
    ({"preset": "EN57", "composition": "RSSR"}, {"preset": "HSLM-A4"}, "'HSLM-A4' is an axle list"),
    ({"preset": "HSLM-A4"}, {"preset": "EN57", "composition": "RSR"}, "'RSR' is EN57"),
    ({"axles": FOUR}, {"preset": "EN57", "composition": "R"}, "'R' is EN57")])
def test_mixed_en57_and_axle_list_campaigns_are_refused(campaign_train, passage_train, named,
                                                        tmp_path):
    meta = _meta(campaign_train, [(100.0, None), (120.0, passage_train)])
    with pytest.raises(CampaignError) as err:
        write_campaign(tmp_path / "mixed", meta, _signals(meta))
    text = str(err.value)
    assert "passage p2 train" in text and named in text and "not supported" in text, text


def test_an_axle_list_campaign_gives_no_en57_defaults(tmp_path):
    """A passage of an axle-list campaign that names only a composition does not borrow the
    campaign's preset (it has no EN57 one): the missing preset is named."""
    meta = _meta({"preset": "HSLM-A4"}, [(200.0, None), (250.0, {"composition": "RSR"})])
    with pytest.raises(CampaignError, match=r"passage p2 train: required key 'preset'"):
        write_campaign(tmp_path / "c", meta, _signals(meta))


def test_the_record_must_outlast_the_passages_own_axle_list(tmp_path):
    """The last axle of a passage's own (long) axle list must leave the span 2 s before the
    record ends: 4 axles over 300 m at 100 km/h leave at (30 + 300)/27.8 = 11.9 s."""
    long = [{"x_m": x, "load_N": 1e5} for x in (0.0, 100.0, 200.0, 300.0)]
    meta = _meta({"axles": FOUR}, [(100.0, None), (100.0, {"axles": long})])
    signals = _signals(meta, axle_base_m=17.0)
    with pytest.raises(CampaignError, match=r"passage p2 .*train axles.*too short a record: it "
                                            r"ends at 3\.8\d* s.*at 11\.8\d* s"):
        write_campaign(tmp_path / "short", meta, signals)


@pytest.mark.parametrize("train", [hslm_a("HSLM-A7").train(), Train.from_composition("RSSR"),
                                   Train.from_axles([0.0, 2.5, 9.75], [1e5, 1.25e5, 9e4], "m1"),
                                   Train.from_axles([0.0, 1.8], [8e4, 8e4])])
def test_train_table_reads_back_as_the_same_train(train, tmp_path):
    meta = _meta(train_table(train), [(150.0, None), (180.0, None)])
    c = read_campaign(write_campaign(tmp_path / "c", meta, _signals(meta)))
    assert c.train == train and all(p.train == train for p in c.passages)
    assert c.axle_list == (train.axles is not None)


# -- the model: moving forces, and which effects apply ----------------------------------------

@pytest.fixture(scope="module")
def setups():
    en57 = base_setup("KO30", "RSSR", "tmo")
    hslm = base_setup("KO30", "HSLM-A4", "tmo")
    return en57, hslm


def test_an_axle_list_setup_runs_moving_forces(setups):
    en57, hslm = setups
    assert hslm.model == "mf" and hslm.moving_forces_only and hslm.axle_list_trains() == ("HSLM-A4",)
    assert not en57.moving_forces_only and en57.axle_list_trains() == ()
    # whatever the setup's model says, an axle-list passage runs mf; an EN57 one the model
    tmo_hslm = replace(hslm, model="tmo")
    assert passage_scenario(tmo_hslm, 200.0, -1.0, 12.0).model == "mf"
    assert passage_scenario(en57, 40.0, -1.0, 8.0).model == "tmo"
    mixed = replace(en57, passage_trains=(en57.train, hslm.train))
    assert [mixed.model_for(k) for k in (0, 1)] == ["tmo", "mf"]
    assert passage_scenario(mixed, 200.0, -1.0, 12.0, passage_index=1).model == "mf"
    # the axle list's first-to-last axle distance sets the run's end
    sc = passage_scenario(hslm, 200.0, -1.0, 12.0)
    assert sc.exit_time_s == pytest.approx(sc.entry_time_s + (SPAN + 394.525) / (200 / 3.6))


@pytest.mark.parametrize("change,named", [
    (dict(contact="hertz"), "a Hertz contact"),
    (dict(profile=EntryStep(0.004, 0.3)), "a rail profile"),
    (dict(wheel_flat={"depth_m": 1e-3, "wheelset": 0}), "a wheel flat")])
def test_contact_things_on_moving_forces_are_refused(setups, change, named):
    _, hslm = setups
    with pytest.raises(EffectError, match=f"axle-list train HSLM-A4 runs as moving forces.*{named}"):
        passage_scenario(replace(hslm, **change), 200.0, -1.0, 12.0, name="p1")


def test_effects_say_whether_moving_forces_can_show_them(setups):
    en57, hslm = setups
    every = {**CATALOGUE, **FIELD_ONLY}
    assert all(e.not_applicable(en57) is None for e in every.values())
    refused = {k for k, e in every.items() if e.not_applicable(hslm) is not None}
    assert refused == NOT_FOR_MOVING_FORCES
    for effect_id in refused:
        why = every[effect_id].not_applicable(hslm)
        assert why.startswith(effect_id) and "HSLM-A4" in why and "moving forces" in why
        with pytest.raises(EffectError, match=f"effect {effect_id} cannot be applied: "):
            apply_effect(hslm, effect_id, default_parameters(effect_id, SPAN), field_only=True)
    # a setup with one axle-list passage among EN57 ones cannot show them either
    mixed = replace(en57, passage_trains=(en57.train, hslm.train))
    assert {k for k, e in every.items() if e.not_applicable(mixed)} == NOT_FOR_MOVING_FORCES


def test_span_effects_reach_the_moving_force_scenario(setups):
    _, hslm = setups
    sc0 = passage_scenario(hslm, 200.0, -1.0, 12.0)
    for effect_id, key, value in (("bridge_stiffness", "bending_stiffness_N_m2", 1.25),
                                  ("added_mass", "mass_per_m_kg_m", 1.2)):
        out = apply_effect(hslm, effect_id, {"factor": value}, field_only=True)
        sc = passage_scenario(out, 200.0, -1.0, 12.0)
        assert sc.model == "mf"
        assert getattr(sc.bridge, key) == pytest.approx(value * getattr(sc0.bridge, key))
    out = apply_effect(hslm, "support_flexibility", {"stiffness_N_per_m": 2e9})
    assert passage_scenario(out, 200.0, -1.0, 12.0).bridge.support_stiffnesses_N_per_m == (2e9, 2e9)
    out = apply_effect(hslm, "damping", {"ratio": 0.03})
    assert passage_scenario(out, 200.0, -1.0, 12.0).bridge.damping_ratio == 0.03
    out = apply_effect(replace(hslm, temperatures_c=(10.0, 30.0)), "temperature_stiffness",
                       {"factor_at_20c": 1.1, "per_degree": -0.01})
    ei = [passage_scenario(out, 200.0, -1.0, 12.0, passage_index=k).bridge.bending_stiffness_N_m2
          for k in (0, 1)]
    np.testing.assert_allclose(ei, sc0.bridge.bending_stiffness_N_m2
                               * 1.1 * np.array([1.1, 0.9]), rtol=1e-12)
    out = apply_effect(hslm, "speed_error", {"ratio": 1.05})
    assert passage_scenario(out, 200.0, -1.0, 12.0).speed_m_s == pytest.approx(1.05 * 200 / 3.6)


def test_a_stiffer_span_under_one_crawling_axle_deflects_less_by_the_factor():
    """One 100 kN axle crawling at 5 km/h over KO30 as a moving force: the mid-span peak is the
    static P·L³/(48·EI) (dynamic amplification < 0.5 %), and bridge_stiffness 1.25 divides it
    by 1.25."""
    one = replace(base_setup("KO30", "RSSR", "tmo"), train=Train.from_axles([0.0], [1e5], "one"),
                  model="mf")
    peaks = []
    for factor in (1.0, 1.25):
        s = apply_effect(one, "bridge_stiffness", {"factor": factor})
        sc = passage_scenario(s, 5.0, -1.0, (SPAN + 1.0) / (5 / 3.6), time_step_s=0.02)
        res = run_monolithic(sc, progress=False)
        peaks.append(float(np.max(res.sensor_signals("displacement")[0])))
        ei = s.bridge.bending_stiffness_N_m2
        assert peaks[-1] == pytest.approx(1e5 * SPAN ** 3 / (48 * ei), rel=5e-3)
    assert peaks[0] / peaks[1] == pytest.approx(1.25, rel=1e-3)


# -- synth ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def four_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("trains") / "four.toml"
    axles = ", ".join(f"{{x_m = {a['x_m']}, load_N = {a['load_N']}}}" for a in FOUR)
    path.write_text(f'[train]\nname = "four"\naxles = [{axles}]\n')
    return str(path)


def test_synth_writes_an_hslm_campaign_that_reads_back(tmp_path):
    """HSLM-A4 and HSLM-A1 passages with EI × 1.2: campaign.json names the presets, the answer
    says mf, and each record is the moving-force model of its own train with the effect, to
    the field's noise."""
    folder = tmp_path / "hslm"
    answer = synthesize(folder, "KO30", "HSLM-A4", (220.0, 260.0),
                        [("bridge_stiffness", {"factor": 1.2})], 3, CHEAP,
                        compositions=["HSLM-A4", "HSLM-A1"])
    meta = json.loads((folder / "campaign.json").read_text())
    assert meta["train"] == {"preset": "HSLM-A4"}
    assert "train" not in meta["passages"][0] and meta["passages"][1]["train"] == {"preset": "HSLM-A1"}
    assert answer["load_model"] == "mf" and answer["compositions"] == ["HSLM-A4", "HSLM-A1"]
    assert answer["expected_effects"] == ["bridge_stiffness"]
    c = read_campaign(folder)
    assert c.axle_list and [p.composition for p in c.passages] == ["HSLM-A4", "HSLM-A1"]
    truth = apply_effect(base_setup("KO30", "HSLM-A4", "tmo",
                                    sensors_x_m=[s.x_m for s in c.sensors]),
                         "bridge_stiffness", {"factor": 1.2})
    base = base_setup("KO30", "HSLM-A4", "tmo", sensors_x_m=[s.x_m for s in c.sensors])
    truth = replace(truth, passage_trains=tuple(p.train for p in c.passages))
    base = replace(base, passage_trains=truth.passage_trains)
    for k, p in enumerate(c.passages):
        measured = p.signal("mid", "displacement") - answer["displacement_offsets_m"][k]["mid"]
        res = []
        for setup in (truth, base):
            sc = passage_scenario(setup, p.speed_kmh, p.time_s[0], p.time_s[-1],
                                  time_step_s=setup.time_step_s / CHEAP.substeps,
                                  passage_index=k)
            run = run_monolithic(sc, progress=False)
            model = np.interp(p.time_s - p.time_s[0], run.time_s,
                              run.sensor_signals("displacement")[0])
            res.append(float(np.std(measured - model)))
        # the field's own model: the residual is its white noise (2e-5 m); the EI of the
        # model without the effect leaves a residual many times larger
        assert res[0] == pytest.approx(CHEAP.displacement_noise_m, rel=0.1), res
        assert res[1] > 5 * res[0], res


def test_synth_takes_an_axle_list_from_a_toml_train_file(four_toml, tmp_path):
    answer = synthesize(tmp_path / "four", "KO30", four_toml, (120.0, 150.0),
                        [("damping", {"ratio": 0.02})], 1, CHEAP)
    meta = json.loads((tmp_path / "four" / "campaign.json").read_text())
    assert meta["train"] == {"axles": FOUR, "name": "four"}
    c = read_campaign(tmp_path / "four")
    assert c.train == Train.from_axles([a["x_m"] for a in FOUR], [a["load_N"] for a in FOUR],
                                       "four")
    assert answer["effects"][0]["effect"] == "damping"


@pytest.mark.parametrize("kwargs,message", [
    (dict(composition="HSLM-A4", effects=[("wheel_flat", {"depth_m": 1e-3})]),
     "effect wheel_flat cannot act on this campaign: wheel_flat acts through the wheel–rail"),
    (dict(composition="HSLM-A4", effects=[("payload", {"mass_per_car_kg": 2000.0})]),
     "effect payload cannot act on this campaign"),
    (dict(composition="RSSR", compositions=["RSSR", "HSLM-A1"]),
     "mix EN57 and axle-list trains"),
    (dict(composition="HSLM-A1", field="independent"), "field 'independent' runs EN57 trains"),
    (dict(composition="HSLM-B3"), "composition 'HSLM-B3'")])
def test_synth_refuses_what_an_axle_list_campaign_cannot_hold(kwargs, message, tmp_path):
    kwargs = {"effects": (), **kwargs}
    with pytest.raises(SynthError, match=message):
        synthesize(tmp_path / "no", "KO30", kwargs.pop("composition"), (200.0, 250.0),
                   kwargs.pop("effects"), 1, CHEAP, **kwargs)
    assert not (tmp_path / "no").exists()


# -- a small diagnosis end to end -----------------------------------------------------------------

@pytest.fixture(scope="module")
def stiff_campaign(tmp_path_factory, four_toml):
    folder = tmp_path_factory.mktemp("axle_diag") / "stiff"
    synthesize(folder, "KO30", four_toml, (120.0, 160.0, 200.0),
               [("bridge_stiffness", {"factor": 1.2})], 2, CHEAP)
    return folder


def test_diagnosis_names_bridge_stiffness_under_moving_forces(stiff_campaign):
    """Three passages of a four-axle list (moving forces), EI 20 % above the model's: the
    diagnosis (baseline mf) names bridge_stiffness with its factor, over damping."""
    from master.diagnosis.diagnose import diagnose
    report = diagnose(stiff_campaign, None, baseline_model="mf", scheduler="serial",
                      candidates=["bridge_stiffness", "damping"], figures=False,
                      check_fmus=False)
    assert report["verdict"] == "bridge_stiffness", report["candidates"]
    found = report["verdicts"][0]
    assert found["parameters"]["factor"] == pytest.approx(1.2, rel=0.01)
    low, high = found["intervals"]["factor"]
    assert low < found["parameters"]["factor"] < high
    assert report["gap"]["holdout_after"] < 0.1 * report["gap"]["holdout_before"]
    train = report["passages"][0]["train"]      # the axle list itself, as campaign.json has it
    assert train["name"] == "four" and len(train["axles"]) == 4
    assert all(a["load_N"] > 0 for a in train["axles"]) and train["axles"][0]["x_m"] == 0.0


def test_diagnosis_leaves_out_what_moving_forces_cannot_show(stiff_campaign, tmp_path):
    """The default baseline (tmo) becomes mf for the axle list; the candidates that need a
    vehicle or a wheel–rail contact are left out with their reason (report.json left_out,
    report.md); bridge_stiffness is still named with its factor.  (The diagnosis's side:
    context.baseline_setup, diagnose.diagnose, report.markdown.)"""
    from master.diagnosis.diagnose import diagnose
    asked = ["bridge_stiffness", "entry_step", "payload", "vehicle_dynamics"]
    report = diagnose(stiff_campaign, tmp_path / "out", scheduler="serial", candidates=asked,
                      figures=False, check_fmus=False)
    assert report["baseline_model"] == "mf"
    left = {x["effect"]: x["reason"] for x in report["left_out"]}
    assert set(left) == {"entry_step", "payload", "vehicle_dynamics"}
    assert all("four" in why and "moving forces" in why for why in left.values())
    assert [c["effect"] for c in report["candidates"]] == ["bridge_stiffness"]
    assert report["verdict"] == "bridge_stiffness"
    assert report["verdicts"][0]["parameters"]["factor"] == pytest.approx(1.2, rel=0.01)
    text = (tmp_path / "out" / "report.md").read_text()
    assert "Left out" in text and all(f"`{e}`" in text for e in left)
    # the report's passage table names the axle list (a train table without preset/composition)
    assert "four (4 axles)" in text
    # report.md says which timing pass the diagnosis stands on (rendered from this report with
    # each of the three timing outcomes)
    from master.diagnosis.report import markdown
    first = dict(report["model"]["measurement_timing"])
    taken = {**first, "pass": 2, "fitted_on_top_of": ["bridge_stiffness"],
             "first_pass_verdict": "bridge_stiffness", "first_pass": {"reason": "FIRST-REASON"}}
    refused = {**first, "pass": 1, "second_pass": {"reason": "NOT-TAKEN-REASON"}}
    for timing, words in ((taken, ["Second pass: calibrated", "`bridge_stiffness`",
                                   "FIRST-REASON"]),
                          (refused, ["Second pass (against the model with the effects found) "
                                     "not taken: NOT-TAKEN-REASON"])):
        md = markdown({**report, "model": {**report["model"], "measurement_timing": timing}})
        assert all(w in md for w in words), (words, md)

"""Forward selection, shares, the held-out bootstrap and report v2 (master/diagnosis/decide.py,
holdout_bootstrap.py, diagnose.py, report.py, figures.py).

Unit level: a real campaign folder is written whose records are made-up signal
components plus white noise, read and prepared like any campaign; the
"baseline" predicts nothing and each "candidate" predicts one component, so
the effects at work are known exactly.  End to end: a short synthetic
campaign with two effects at once (entry step + payload, the old field).
"""
import json
from pathlib import Path

import numpy as np
import pytest

from master.diagnosis.campaign import read_campaign, write_campaign
from master.diagnosis.context import prepare_context
from master.diagnosis.decide import (Search, Thresholds, decide, forward_select,
                                     score_candidates, shares)
from master.diagnosis.gap import gap_of
from master.diagnosis.holdout_bootstrap import bootstrap_gaps, holdout_intervals

FS_HZ = 500.0
SPEEDS_KMH = (40.0, 50.0, 60.0)


def _time():
    return np.arange(-1.5, 9.0, 1.0 / FS_HZ)


def _components(t):
    """Raw (displacement [m], acceleration [m/s²]) of made-up effects, zero before t = 0."""
    on = np.where(t >= 0, 1.0 - np.exp(-np.clip(t, 0, None) / 0.05), 0.0)
    bump = np.where((t >= 0) & (t <= 4), np.sin(np.pi * t / 4) ** 2, 0.0)
    return {
        # strong: quasi-static deflection and a decaying f1-like oscillation
        "payload": (1.0e-3 * bump, 0.4 * on * np.exp(-t / 3) * np.sin(2 * np.pi * 4.5 * t)),
        # weaker: another band and shape
        "entry_step": (4.0e-4 * on * np.exp(-t / 4) * np.sin(2 * np.pi * 0.8 * t),
                       0.25 * on * np.exp(-t / 2) * np.sin(2 * np.pi * 12.0 * t)),
        # a candidate that is not at work
        "damping": (1.0e-4 * on * np.sin(2 * np.pi * 1.3 * t),
                    0.15 * on * np.sin(2 * np.pi * 8.0 * t) * np.exp(-(t - 3) ** 2)),
        # at work but no candidate has it
        "unknown": (2.0e-4 * on * np.sin(2 * np.pi * 2.1 * t) * np.exp(-(t - 5) ** 2),
                    0.2 * on * np.sin(2 * np.pi * 21.0 * t) * np.exp(-(t - 2) ** 2 / 2)),
    }


def _campaign(folder, parts: dict, seed: int, noise=(2e-5, 0.01)):
    """A prepared context of a KO30/RS campaign whose records are Σ weight·component + noise."""
    t = _time()
    comps = _components(t)
    rng = np.random.default_rng(seed)
    signals, passages = {}, []
    for k, v in enumerate(SPEEDS_KMH):
        pid = f"p{k + 1:02d}"
        d = sum(w * comps[name][0] for name, w in parts.items()) + rng.normal(0, noise[0], t.size)
        a = sum(w * comps[name][1] for name, w in parts.items()) + rng.normal(0, noise[1], t.size)
        signals[pid] = (t, np.asarray(d, float) + 0 * t, np.asarray(a, float) + 0 * t)
        passages.append({"id": pid, "file": f"{pid}.csv", "speed_kmh": v})
    meta = {"format": "vbi-campaign/1", "bridge": {"preset": "KO30"},
            "train": {"preset": "EN57", "composition": "RS"}, "sensor": {"x_m": 15.0},
            "passages": passages}
    write_campaign(folder, meta, signals)
    # no convergence check of the model step and no timing calibration: these campaigns are
    # never simulated
    return prepare_context(read_campaign(folder), converge=False, timing=False)


@pytest.fixture(scope="module")
def filtered(tmp_path_factory):
    """Each component as the diagnosis sees it (filtered on the analysis grid), per passage."""
    root = tmp_path_factory.mktemp("components")
    out = {}
    for name in _components(_time()):
        ctx = _campaign(root / name, {name: 1.0}, seed=0, noise=(0.0, 0.0))
        out[name] = {p.index: p.measured for p in ctx.passages}
    return out


class FakeSearch(Search):
    """Candidates that predict their component on top of the ones found, with the scale
    ``fitted`` gives them (default 1); refits (with ``refits``) find that scale again."""

    def __init__(self, ctx, filtered, offered, fitted=None, refits=False, schedule=None):
        self.ctx, self.f, self.offered = ctx, filtered, offered
        self.fitted, self.refits = dict(fitted or {}), refits
        self.schedule = {k: list(v) for k, v in (schedule or {}).items()}
        self.calls = []

    def scale(self, effect):
        return self.fitted.get(effect, 1.0)

    def predict(self, found):
        return [sum((c["parameters"]["scale"] * self.f[c["effect"]][i] for c in found),
                    np.zeros_like(self.ctx.passages[i].measured)) for i in self.ctx.holdout]

    def candidate(self, effect, scale, others=()):
        own = {"effect": effect, "parameters": {"scale": scale}}
        preds = self.predict(list(others) + [own])
        return {**own, "status": "ok", "holdout_predictions": preds}

    def candidates(self, found, excluded):
        self.calls.append(list(excluded))
        return [self.candidate(e, self.scale(e), found) for e in self.offered
                if e not in excluded]

    def refit(self, found, k):
        if not self.refits:
            return None
        others = [c for j, c in enumerate(found) if j != k]
        effect = found[k]["effect"]
        queue = self.schedule.get(effect)
        scale = queue.pop(0) if queue else self.scale(effect)
        return self.candidate(effect, scale, others)


def _select(ctx, filtered, first_scales: dict, offered=(), fitted=None, refits=False,
            thresholds=Thresholds(), schedule=None):
    """Forward selection from first-step candidates predicting ``first_scales`` × their
    component; later steps and refits fit the scales ``fitted`` (default 1); refits of an
    effect take the scales of ``schedule[effect]`` in turn while there are any."""
    held = ctx.held()
    base = [np.zeros_like(p.measured) for p in held]
    disc = [np.zeros_like(p.measured) for p in held]
    search = FakeSearch(ctx, filtered, list(offered), fitted, refits, schedule)
    first = [search.candidate(e, s) for e, s in first_scales.items()]
    bd, scored = score_candidates(held, base, disc, first, ctx.bands, ctx.lowpass_hz)
    single = decide(held, base, bd, [dict(c) for c in scored], thresholds)
    return forward_select(held, base, bd, scored, search, thresholds), single, search, bd


def _check_shares(out):
    total = sum(v["share"] for v in out["verdicts"]) + out["remaining_share"]
    assert all(v["share"] >= 0 for v in out["verdicts"]) and out["remaining_share"] >= 0
    assert sum(v["share"] for v in out["verdicts"]) <= 1.0 + 1e-12
    assert total == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("seed, weak", [(1, 0.6), (2, 0.8), (3, 1.0)])
def test_two_effects_are_found_strongest_first(tmp_path, filtered, seed, weak):
    """Two effects at work: both found, the stronger first, the first refitted on top of the
    second (it had absorbed part of it), shares summing to one with what is left."""
    ctx = _campaign(tmp_path / "two", {"payload": 1.0, "entry_step": weak}, seed)
    out, single, search, bd = _select(ctx, filtered, {"payload": 1.1, "entry_step": weak,
                                                      "damping": 1.0},
                                      offered=("entry_step", "damping", "payload"),
                                      fitted={"payload": 1.0, "entry_step": weak}, refits=True)
    assert out["verdict"] == single["verdict"] == "payload"
    assert [v["effect"] for v in out["verdicts"]] == ["payload", "entry_step"]
    assert out["remaining"] == "none"
    first, second = out["verdicts"]
    assert first["share"] > second["share"] > 0.05
    _check_shares(out)
    assert first["refined"] and first["candidate"]["parameters"]["scale"] == 1.0
    assert search.calls[0] == ["payload"]          # what was found is not tried again
    assert out["gaps"][0] > out["gaps"][1] > out["gaps"][2]
    assert out["holdout_after"] == pytest.approx(gap_of(ctx.held(), out["final_predictions"]))
    assert out["holdout_after"] ** 2 <= 1.25 * bd.floor ** 2


def test_a_later_effect_credited_with_the_refits_of_earlier_ones_is_dropped(tmp_path,
                                                                           filtered):
    """A third candidate that mimics a part of the first effect's calibration error looks
    good on top of the others while their refits still improve them; the backward check
    (every later effect must still improve the final model) drops it."""
    ctx = _campaign(tmp_path / "drop", {"payload": 1.0, "entry_step": 0.8}, seed=13)
    mimic = dict(filtered, damping={i: -0.4 * y for i, y in filtered["payload"].items()})
    out, single, search, bd = _select(ctx, mimic, {"payload": 1.2, "entry_step": 0.8,
                                                   "damping": 0.1},
                                      offered=("entry_step", "damping"),
                                      fitted={"entry_step": 0.8, "damping": 0.1}, refits=True,
                                      schedule={"payload": [1.1, 1.0]})
    assert [s["verdict"] for s in out["steps"]] == ["entry_step", "damping"]
    assert [d["effect"] for d in out["dropped"]] == ["damping"]
    assert [v["effect"] for v in out["verdicts"]] == ["payload", "entry_step"]
    assert out["verdicts"][0]["candidate"]["parameters"]["scale"] == 1.0
    assert out["remaining"] == "none"
    _check_shares(out)


def test_two_effects_that_neither_explains_alone_are_found_together(tmp_path, filtered):
    """Neither effect removes 60 % of the excess alone (step 1 says unexplained); the best
    significant one with the other on top of it removes more than 80 %: both are named."""
    ctx = _campaign(tmp_path / "pair", {"payload": 0.5, "entry_step": 1.5}, seed=14)
    out, single, search, _ = _select(ctx, filtered, {"payload": 0.5, "entry_step": 1.5,
                                                     "damping": 1.0},
                                     offered=("entry_step", "damping", "payload"),
                                     fitted={"payload": 0.5, "entry_step": 1.5}, refits=True)
    assert single["verdict"] == "unexplained"
    assert out["verdict"] == out["verdicts"][0]["effect"]
    assert sorted(v["effect"] for v in out["verdicts"]) == ["entry_step", "payload"]
    assert out["remaining"] == "none"
    assert out["verdicts"][0]["evidence"]["explained"] < 0.6
    _check_shares(out)


def test_a_pair_beside_a_model_form_rest_is_named_with_the_rest_unexplained(tmp_path, filtered):
    """As on the independent field (an entry step and a payload; even the true pair leaves
    28 % of the excess): the second effect explains less than 60 % of what the first leaves
    and the pair less than 80 % together, but each part is significant and large: both are
    named, and what is left is ``unexplained`` with its share."""
    ctx = _campaign(tmp_path / "pair_rest", {"payload": 0.5, "entry_step": 1.5, "unknown": 2.0},
                    seed=14)
    out, single, search, _ = _select(ctx, filtered, {"payload": 0.5, "entry_step": 1.5,
                                                     "damping": 1.0},
                                     offered=("entry_step", "damping", "payload"),
                                     fitted={"payload": 0.5, "entry_step": 1.5}, refits=True)
    assert single["verdict"] == "unexplained"
    assert sorted(v["effect"] for v in out["verdicts"]) == ["entry_step", "payload"]
    second = out["steps"][0]["candidates"][0]
    assert second["effect"] == out["verdicts"][1]["effect"]
    assert 0.2 <= second["explained"] < 0.6
    assert out["remaining"] == "unexplained"
    assert 0.2 < out["remaining_share"] < 0.4
    _check_shares(out)


def test_a_pair_that_leaves_most_of_the_excess_stays_unexplained(tmp_path, filtered):
    """The same pair beside a larger unknown rest: together they remove less than 60 %,
    so neither is named."""
    ctx = _campaign(tmp_path / "pair_big_rest",
                    {"payload": 0.5, "entry_step": 1.5, "unknown": 3.0}, seed=14)
    out, single, search, _ = _select(ctx, filtered, {"payload": 0.5, "entry_step": 1.5,
                                                     "damping": 1.0},
                                     offered=("entry_step", "damping", "payload"),
                                     fitted={"payload": 0.5, "entry_step": 1.5}, refits=True)
    assert single["verdict"] == "unexplained"
    assert out["verdict"] == "unexplained" and out["verdicts"] == []
    assert out["steps"][0].get("tentative")
    assert out["steps"][0]["candidates"][0]["explained"] >= 0.2   # significant, but too little


def test_a_partial_effect_beside_an_unknown_rest_stays_unexplained(tmp_path, filtered):
    """One effect explains a part, nothing in the catalogue the rest: no verdict."""
    ctx = _campaign(tmp_path / "part", {"payload": 0.4, "unknown": 2.5}, seed=15)
    out, single, search, _ = _select(ctx, filtered, {"payload": 0.4, "damping": 1.0},
                                     offered=("damping", "entry_step"),
                                     fitted={"payload": 0.4}, refits=True)
    assert single["verdict"] == "unexplained"
    assert out["verdict"] == "unexplained" and out["verdicts"] == []
    assert out["remaining"] == "unexplained"
    assert out["steps"] and out["steps"][0].get("tentative")


def test_one_effect_gives_the_single_effect_verdict(tmp_path, filtered):
    """One effect at work, fitted slightly off: the others are tried on top of it, none
    qualifies, and the result is today's single-effect verdict."""
    ctx = _campaign(tmp_path / "one", {"payload": 1.0}, seed=4)
    out, single, search, bd = _select(ctx, filtered, {"payload": 0.9, "entry_step": 1.0,
                                                      "damping": 1.0},
                                      offered=("entry_step", "damping"))
    assert out["verdict"] == single["verdict"] == "payload"
    assert out["confounded_with"] == single["confounded_with"] == []
    assert [v["effect"] for v in out["verdicts"]] == ["payload"]
    assert search.calls == [["payload"]]
    assert out["steps"] and out["steps"][0]["verdict"] in ("none", "unexplained")
    _check_shares(out)
    assert out["verdicts"][0]["share"] == pytest.approx(1.0 - out["remaining_share"])


def test_an_effect_fitted_exactly_stops_the_search_at_the_floor(tmp_path, filtered):
    ctx = _campaign(tmp_path / "exact", {"payload": 1.0}, seed=5)
    out, _, search, bd = _select(ctx, filtered, {"payload": 1.0, "damping": 1.0},
                                 offered=("damping",))
    assert [v["effect"] for v in out["verdicts"]] == ["payload"]
    assert search.calls == []                         # nothing left: no second round
    assert out["remaining"] == "none"


def test_no_effect_gives_none(tmp_path, filtered):
    ctx = _campaign(tmp_path / "none", {}, seed=6)
    out, single, search, _ = _select(ctx, filtered, {"payload": 1.0, "entry_step": 1.0},
                                     offered=("entry_step",))
    assert out["verdict"] == single["verdict"] == "none"
    assert out["verdicts"] == [] and out["remaining"] == "none" and search.calls == []


def test_an_excess_no_candidate_explains_is_unexplained_beside_the_effect(tmp_path, filtered):
    ctx = _campaign(tmp_path / "rest", {"payload": 1.0, "unknown": 1.0}, seed=7)
    out, single, search, _ = _select(ctx, filtered, {"payload": 1.0, "damping": 1.0},
                                     offered=("damping", "entry_step"))
    assert out["verdict"] == single["verdict"] == "payload"
    assert [v["effect"] for v in out["verdicts"]] == ["payload"]
    assert out["remaining"] == "unexplained"
    assert 0.05 < out["remaining_share"] < 0.4
    _check_shares(out)


def test_an_excess_alone_that_no_candidate_explains_is_unexplained(tmp_path, filtered):
    ctx = _campaign(tmp_path / "alone", {"unknown": 1.0}, seed=8)
    out, single, search, _ = _select(ctx, filtered, {"payload": 1.0, "damping": 1.0},
                                     offered=("damping",))
    assert out["verdict"] == single["verdict"] == "unexplained"
    assert out["verdicts"] == [] and out["remaining"] == "unexplained" and search.calls == []


def test_the_number_of_effects_is_bounded(tmp_path, filtered):
    ctx = _campaign(tmp_path / "bound", {"payload": 1.0, "entry_step": 1.0}, seed=9)
    out, _, search, _ = _select(ctx, filtered, {"payload": 1.0, "entry_step": 1.0},
                                offered=("entry_step",), thresholds=Thresholds(max_effects=1))
    assert [v["effect"] for v in out["verdicts"]] == ["payload"] and search.calls == []
    assert out["remaining"] == "unexplained"
    with pytest.raises(ValueError, match="max_effects"):
        Thresholds(max_effects=0)


def test_shares_add_up_on_random_gap_sequences():
    rng = np.random.default_rng(11)
    for _ in range(200):
        floor = rng.uniform(0.01, 0.2)
        gaps = np.sort(rng.uniform(0.0, 1.0, rng.integers(2, 5)))[::-1]
        each, left = shares(list(gaps), floor)
        assert len(each) == len(gaps) - 1
        assert all(s >= 0 for s in each) and left >= 0
        if gaps[0] > floor:
            assert sum(each) + left == pytest.approx(1.0)
        else:
            assert sum(each) == 0 and left == 0


def test_bootstrap_points_are_the_gaps_and_the_interval_holds_the_shrink(tmp_path, filtered):
    ctx = _campaign(tmp_path / "boot", {"payload": 1.0, "entry_step": 0.7}, seed=12)
    held = ctx.held()
    sets = [[0.5 * filtered["payload"][p.index] for p in held],
            [filtered["payload"][p.index] for p in held],
            [filtered["payload"][p.index] + filtered["entry_step"][p.index] for p in held]]
    point, reps = bootstrap_gaps(held, sets, ctx.f1_hz, replicates=500)
    np.testing.assert_allclose(point, [gap_of(held, s) for s in sets], rtol=1e-12)
    assert reps.shape == (500, 3) and np.all(reps.std(axis=0) > 0)
    iv = holdout_intervals(held, sets, 0.01, ctx.f1_hz)
    lo, hi = iv["shrink"]
    assert lo < iv["shrink_point"] < hi and hi - lo < 0.2
    assert iv["holdout_before"][0] < point[0] < iv["holdout_before"][1]
    assert len(iv["shares"]) == 2
    assert iv == holdout_intervals(held, sets, 0.01, ctx.f1_hz)     # seeded
    with pytest.raises(ValueError, match="no held-out"):
        bootstrap_gaps([], sets, ctx.f1_hz)


# -- end to end: two effects at once in a short synthetic campaign -------------------------
V1_KEYS = {"format", "campaign", "baseline_model", "verdict", "confounded_with", "location",
           "gap", "candidates"}


@pytest.fixture(scope="module")
def two_effect_report(tmp_path_factory):
    from master.diagnosis.diagnose import diagnose
    from master.diagnosis.synth import FieldSettings, synthesize
    root = tmp_path_factory.mktemp("two_effects")
    folder = root / "campaign"
    synthesize(folder, "KO30", "RS", (40, 55, 70),
               [("entry_step", {"height_m": 0.005}), ("payload", {"mass_per_car_kg": 8000.0})],
               seed=3, settings=FieldSettings(lead_s=1.2, tail_s=2.05, substeps=2))
    out = root / "diagnosis"
    # the old field has no sensor chain: its timing is taken as exact (the decision is the subject)
    report = diagnose(folder, out, scheduler="serial",
                      candidates=["entry_step", "payload", "damping"], check_fmus=False,
                      timing=False)
    return report, out


def test_two_effects_end_to_end(two_effect_report):
    report, out = two_effect_report
    found = {v["effect"]: v for v in report["verdicts"]}
    assert set(found) == {"entry_step", "payload"}, report["decision"]["reasons"]
    assert report["verdict"] == report["verdicts"][0]["effect"]
    assert found["entry_step"]["parameters"]["height_m"] == pytest.approx(0.005, rel=0.2)
    assert found["payload"]["parameters"]["mass_per_car_kg"] == pytest.approx(8000.0, rel=0.2)
    assert 0 < sum(v["share"] for v in report["verdicts"]) <= 1.0 + 1e-9
    assert report["remaining"] in ("none", "unexplained")


def test_report_v2_keeps_every_v1_key(two_effect_report):
    report, out = two_effect_report
    assert V1_KEYS <= set(report) and report["format"] == "vbi-diagnosis/2"
    assert {"channel", "window", "band_hz"} <= set(report["location"])
    meta = json.loads((Path(report["campaign"]) / "campaign.json").read_text())
    ids = [s["id"] for s in meta["sensors"]] if "sensors" in meta else ["sensor"]
    assert report["location"]["sensor"] in ids
    assert {"holdout_before", "holdout_after"} <= set(report["gap"])
    for c in report["candidates"]:
        assert {"effect", "parameters", "holdout_before", "holdout_after", "shrink",
                "intervals"} <= set(c)
    for v in report["verdicts"]:
        assert {"effect", "parameters", "intervals", "share"} <= set(v)
    assert report["model"]["time_step_s"] > 0 and "convergence" in report["model"]
    assert [p["id"] for p in report["passages"]] == ["p01", "p02", "p03"]
    assert all(p["train"]["composition"] == "RS" and "temperature_c" in p
               for p in report["passages"])
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["verdicts"] == report["verdicts"]


def test_the_shrink_interval_holds_the_shrink_and_the_figure_is_written(two_effect_report):
    report, out = two_effect_report
    gap = report["gap"]
    lo, hi = gap["shrink_interval"]
    assert lo <= gap["shrink"] <= hi
    assert gap["shrink"] == pytest.approx(1 - gap["holdout_after"] / gap["holdout_before"])
    assert gap["holdout_before_interval"][0] <= gap["holdout_before"] \
        <= gap["holdout_before_interval"][1]
    assert (out / "intervals.png").stat().st_size > 10_000
    md = (out / "report.md").read_text()
    assert "Effects found" in md and "90 % interval" in md


@pytest.mark.parametrize("refit_scale, kept", [(1.01, True), (1.3, False)])
def test_a_refit_at_the_floor_is_kept_though_a_little_worse_on_held_out(tmp_path, filtered,
                                                                       refit_scale, kept):
    """Payload exactly fitted first, entry step on top: the payload's refit on top of the step
    leaves the held-out gap at the floor though a little above the first fit's, and is kept
    (the held-out passages cannot tell them apart; the refit calibrates the model with both);
    a refit that lifts the gap above the floor is not."""
    ctx = _campaign(tmp_path / "floor", {"payload": 1.0, "entry_step": 1.0}, seed=4)
    out, _, _, bd = _select(ctx, filtered, {"payload": 1.0, "damping": 1.0},
                            offered=("entry_step", "damping"),
                            fitted={"entry_step": 1.0}, refits=True,
                            schedule={"payload": [refit_scale]})
    assert [v["effect"] for v in out["verdicts"]] == ["payload", "entry_step"]
    record = [r for r in out["refits"] if r["effect"] == "payload"][0]
    assert record["parameters"]["scale"] == refit_scale and record["kept"] is kept
    exact = gap_of(ctx.held(), [filtered["payload"][i] + filtered["entry_step"][i]
                                for i in ctx.holdout])
    assert record["holdout_after"] > exact          # the refit is worse on held-out
    assert (record["holdout_after"] ** 2 <= 1.25 * bd.floor ** 2) is kept
    payload = out["verdicts"][0]
    assert payload["refined"] is kept
    assert payload["candidate"]["parameters"]["scale"] == (refit_scale if kept else 1.0)
    _check_shares(out)


class NestedSearch(FakeSearch):
    """``temperature_stiffness`` and its special case ``bridge_stiffness`` both predict the
    payload component; the temperature fit's per_degree interval is ``first_iv`` at step 1
    and ``refit_iv`` when it is fitted again on top of a later effect."""

    COMPONENT = {"temperature_stiffness": "payload", "bridge_stiffness": "payload"}

    def __init__(self, *args, first_iv, refit_iv, **kw):
        super().__init__(*args, **kw)
        self.iv, self.refit_iv, self.in_place = first_iv, refit_iv, []

    def predict(self, found):
        return super().predict([dict(c, effect=self.COMPONENT.get(c["effect"], c["effect"]))
                                for c in found])

    def candidate(self, effect, scale, others=()):
        out = super().candidate(effect, scale, others)
        if effect == "temperature_stiffness":
            out["parameters"]["per_degree"] = 0.5 * (self.iv[0] + self.iv[1])
            out["intervals"] = {"per_degree": list(self.iv)}
        return out

    def refit(self, found, k):
        self.iv = self.refit_iv
        return super().refit(found, k)

    def fit_in_place(self, found, k, effect_id):
        self.in_place.append((found[k]["effect"], effect_id))
        others = [c for j, c in enumerate(found) if j != k]
        return self.candidate(effect_id, self.scale(effect_id), others)


@pytest.mark.parametrize("refit_iv, special_scale, swapped", [
    ((-1.0e-4, 3.7e-4), 1.0, True),      # field08: the refit holds 0, the special case as good
    ((1.0e-4, 3.7e-4), 1.0, False),      # the refit still shows a trend with temperature
    ((-1.0e-4, 3.7e-4), 0.5, False),     # it reduces, but the special case is clearly worse
])
def test_a_general_effect_whose_refit_reduces_is_replaced_by_its_special_case(
        tmp_path, filtered, refit_iv, special_scale, swapped):
    """Step 1 names temperature_stiffness (its per_degree interval excludes 0 while the later
    effect's misfit is in the records; bridge_stiffness is its confound); refitted on top of
    the entry step its interval holds 0.  After the search the special case, fitted in its
    place, is the verdict where it explains the gap as well (independent field08)."""
    ctx = _campaign(tmp_path / "nested", {"payload": 1.0, "entry_step": 0.8}, seed=21)
    held = ctx.held()
    base = [np.zeros_like(p.measured) for p in held]
    search = NestedSearch(ctx, filtered, ["entry_step", "damping"],
                          fitted={"entry_step": 0.8, "temperature_stiffness": 1.0,
                                  "bridge_stiffness": special_scale},
                          refits=True, first_iv=(4.2e-4, 1.7e-3), refit_iv=refit_iv)
    first = [search.candidate("temperature_stiffness", 1.05),
             search.candidate("bridge_stiffness", 1.1), search.candidate("damping", 1.0)]
    bd, scored = score_candidates(held, base, base, first, ctx.bands, ctx.lowpass_hz)
    single = decide(held, base, bd, [dict(c) for c in scored])
    assert single["verdict"] == "temperature_stiffness"
    assert single["confounded_with"] == ["bridge_stiffness"]
    out = forward_select(held, base, bd, scored, search)
    names = [v["effect"] for v in out["verdicts"]]
    reduces = refit_iv[0] <= 0.0 <= refit_iv[1]
    assert search.in_place == ([("temperature_stiffness", "bridge_stiffness")] if reduces
                               else [])
    assert out["verdicts"][0]["refined"]
    if swapped:
        assert names == ["bridge_stiffness", "entry_step"]
        assert out["verdict"] == "bridge_stiffness" and out["confounded_with"] == []
        first_found = out["verdicts"][0]
        assert first_found["general"] == "temperature_stiffness"
        assert first_found["candidate"]["parameters"] == {"scale": 1.0}
        assert any("reduces to its special case bridge_stiffness" in r for r in out["reasons"])
    else:
        assert names == ["temperature_stiffness", "entry_step"]
        assert out["verdict"] == "temperature_stiffness"
        assert not any("reduces to its special case" in r for r in out["reasons"])
    assert out["remaining"] == "none"
    assert out["holdout_after"] == pytest.approx(gap_of(held, out["final_predictions"],
                                                        bd.signal))
    _check_shares(out)


def test_a_candidate_whose_interval_holds_the_models_value_is_no_verdict(tmp_path, filtered):
    """A damping fit whose ratio interval holds the model's own ratio removes what its
    damping-law nuisance removed (independent field02, a campaign without any effect): it
    does not qualify, and the next qualifying candidate is the verdict."""
    from master.diagnosis.effects import CATALOGUE
    from master.diagnosis.synth import base_setup
    setup = base_setup("KO30", "RS", "tmo")
    ratio = setup.bridge.damping_ratio
    damping = CATALOGUE["damping"]
    assert damping.holds_baseline({"ratio": ratio}, {"ratio": [0.97 * ratio, 1.02 * ratio]},
                                  setup)
    assert not damping.holds_baseline({"ratio": 1.6 * ratio},
                                      {"ratio": [1.5 * ratio, 1.7 * ratio]}, setup)
    assert not damping.holds_baseline({"ratio": ratio}, {}, setup)
    # the same rule for every effect with a value that leaves the model as it is
    stiffness = CATALOGUE["bridge_stiffness"]
    assert stiffness.holds_baseline({"factor": 1.001}, {"factor": [0.998, 1.004]}, setup)
    assert not stiffness.holds_baseline({"factor": 0.89}, {"factor": [0.888, 0.891]}, setup)
    temperature = CATALOGUE["temperature_stiffness"]
    assert not temperature.holds_baseline(      # a trend with temperature is an effect
        {}, {"factor_at_20c": [0.99, 1.01], "per_degree": [-8e-3, -4e-3]}, setup)
    assert temperature.holds_baseline(
        {}, {"factor_at_20c": [0.99, 1.01], "per_degree": [-1e-4, 2e-4]}, setup)
    assert CATALOGUE["payload"].holds_baseline({}, {"mass_per_car_kg": [-80.0, 120.0]}, setup)
    assert not CATALOGUE["payload"].holds_baseline({"mass_per_car_kg": 0.0}, {}, setup)
    assert CATALOGUE["entry_step"].holds_baseline({}, {"height_m": [-1e-4, 1e-4]}, setup)
    assert not CATALOGUE["rail_joint"].holds_baseline(
        {}, {"x_m": [13.6, 13.7], "depth_m": [4.6e-3, 5.3e-3]}, setup)
    assert not CATALOGUE["track_irregularity"].holds_baseline({}, {"rms_m": [2e-4, 3e-4]}, setup)
    ctx = _campaign(tmp_path / "held", {"payload": 1.0}, seed=5)
    held = ctx.held()
    base = [np.zeros_like(p.measured) for p in held]
    search = FakeSearch(ctx, filtered, [])
    best = dict(search.candidate("payload", 1.0), holds_baseline=True)
    second = search.candidate("payload", 0.9)
    second["effect"] = "bridge_stiffness"
    bd, scored = score_candidates(held, base, base, [best, second], ctx.bands, ctx.lowpass_hz)
    out = decide(held, base, bd, scored)
    assert out["verdict"] == "bridge_stiffness"
    flagged = dict(second, holds_baseline=True)
    bd, scored = score_candidates(held, base, base, [best, flagged], ctx.bands, ctx.lowpass_hz)
    assert decide(held, base, bd, scored)["verdict"] == "unexplained"

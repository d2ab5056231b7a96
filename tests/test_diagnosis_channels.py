"""The diagnosis on several sensors: channels, noise weights, converged step, per-passage
conditions, deep wheel flats, intervals and forward selection's context (master/diagnosis/).

The campaigns here are made by the diagnosis's own model plus white noise (exactly what the
machinery must recover, not a test of the model against an independent truth: that is the
blind test's job, tests/test_blind_ci.py).
"""
from dataclasses import dataclass, replace

import numpy as np
import pytest

from bridge_fmu import bridge_preset
from vehicle_fmu import Train
from master.diagnosis.context import build_context, converge_step
from master.diagnosis.effects import CATALOGUE, apply_effect
from master.diagnosis.gap import (MODEL_ERROR_REL, breakdown, channel_weights, gap_of,
                                  improvement_z, noise_energy, signal_energy)
from master.diagnosis.model_setup import (EffectError, ModelSetup, contact_law_of,
                                          passage_scenario)
from master.diagnosis.models import simulate, simulate_columns
from master.diagnosis.noise import ChannelNoise, NoiseEstimate
from master.diagnosis.sensitivity import ProfileInputs
from master.diagnosis.signals import PreparedPassage
from master.reference.monolithic import run_monolithic
from bridge_fmu.irregularities import EntryStep

V1 = (("sensor", "displacement"), ("sensor", "acceleration"))
THREE = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "displacement"),
         ("q1", "acceleration"), ("q3", "acceleration"))


@dataclass
class Record:
    """A recorded passage as the context builder reads it (a campaign.Passage has these)."""

    id: str
    speed_kmh: float
    role: object
    time_s: np.ndarray
    signals: np.ndarray
    channels: tuple
    temperature_c: object = None
    train: object = None


def _setup(bridge="KO30", composition="R", sensors=(("sensor", 0.5),)):
    preset = bridge_preset(bridge)
    span = preset.parameters.span_m
    xs = tuple(f * span for _, f in sensors)
    params = preset.parameters.with_overrides(sensor_x_m=xs[0],
                                              sensors_x_m=xs if len(xs) > 1 else None)
    setup = ModelSetup(bridge=params, train=Train.from_composition(composition), model="tmo",
                       time_step_s=preset.time_step_s, lowpass_hz=preset.lowpass_hz)
    return setup, tuple((sid, f * span) for sid, f in sensors)


def _clean(truth, sensors, channels, speeds, lead_s=1.1, tail_s=2.0):
    """Noise-free records of ``truth`` on its own step: [(speed, time, (C, n), train)]."""
    h = truth.time_step_s
    index = {s: k for k, (s, _) in enumerate(sensors)}
    out = []
    for k, v in enumerate(speeds):
        train = truth.train_for(k)
        end = (truth.bridge.span_m + train.axle_base_m()) / (v / 3.6) + tail_s
        sc = passage_scenario(truth, v, -lead_s, end, passage_index=k)
        res = run_monolithic(sc, profile=truth.profile,
                             wheel_profile=truth.wheel_profile(k, sc.speed_m_s),
                             contact=contact_law_of(truth, sc), progress=False)
        n = int(np.floor((end + lead_s) / h + 1e-9)) + 1
        rows = np.array([res.sensor_signals(kind)[index[sid], :n] for sid, kind in channels])
        out.append((float(v), -lead_s + h * np.arange(n), rows, train))
    return out


def _noisy(clean, channels, seed, noise=(2e-5, 0.01), temps=None):
    """Records of ``clean`` with white noise per channel (downward)."""
    rng = np.random.default_rng(seed)
    sigma = np.array([noise[kind == "acceleration"] for _, kind in channels])[:, None]
    return [Record(f"p{k + 1:02d}", v, None, t, rows + sigma * rng.normal(size=rows.shape),
                   tuple(channels), None if temps is None else temps[k], train)
            for k, (v, t, rows, train) in enumerate(clean)]


def _records(truth, sensors, channels, speeds, seed, noise=(2e-5, 0.01), temps=None,
             lead_s=1.1, tail_s=2.0):
    return _noisy(_clean(truth, sensors, channels, speeds, lead_s, tail_s), channels, seed,
                  noise, temps)


def _context(base, sensors, records, converge=False):
    # records made by the diagnosis's own model: no chain delays or speed scatter to calibrate
    ctx = build_context("test", base, sensors, records, converge=converge, timing=False)
    for i, p in enumerate(ctx.passages):
        ctx.baseline[i] = simulate(ctx.setup, p)
    return ctx


def _passage(measured, channels, psd, index=0, h=0.004):
    t = -1.0 + h * np.arange(measured.shape[1])
    noise = NoiseEstimate(tuple(ChannelNoise(0.0, q, 0.0) for q in psd),
                          tuple(k for _, k in channels), 100)
    windows = {"approach": t < 0, "entry": (t >= 0) & (t < 2), "forced": (t >= 2) & (t < 4),
               "exit": (t >= 4) & (t < 6), "free": t >= 6}
    return PreparedPassage(f"p{index}", index, 40.0, "validation", t[0], t[-1], h, t, measured,
                           noise, windows, tuple(channels), tuple(range(len(channels))),
                           lowpass_hz=30.0)


# -- channels and weights (no simulation) ---------------------------------------------------
def test_version1_gap_is_the_old_two_channel_gap():
    rng = np.random.default_rng(1)
    y = rng.normal(size=(2, 2500)) * np.array([[1e-3], [0.1]])
    model = y * np.array([[0.93], [0.8]]) + 1e-3 * rng.normal(size=y.shape)
    p = _passage(y, V1, (1e-13, 1e-6))
    late = p.time_s >= 0
    E = ((y - model)[:, late] ** 2).sum(axis=1)
    S = (y[:, late] ** 2).sum(axis=1)
    old = np.sqrt(0.5 * np.sum(E / S))
    assert gap_of([p], [model]) == pytest.approx(old, rel=1e-14)
    np.testing.assert_allclose(channel_weights([p]), 0.5 / S, rtol=1e-14)
    bd = breakdown([p], [model], analysis_bands_ko30(), 30.0)
    assert bd.gap == pytest.approx(old, rel=1e-14)
    assert bd.location()["sensor"] == "sensor"


def analysis_bands_ko30():
    from master.diagnosis.gap import analysis_bands
    return analysis_bands(4.06, 30.0)


def test_noise_weights_count_a_noisy_channel_less_and_cap_a_precise_one():
    rng = np.random.default_rng(2)
    chans = (("a", "acceleration"), ("b", "acceleration"), ("c", "acceleration"))
    y = 0.1 * rng.normal(size=(3, 3000))
    # relative noise ν = N/S of each channel: far below ε², below ε², 16 ε²
    S_sample = 0.01
    nu = np.array([1e-5, 0.5 * MODEL_ERROR_REL ** 2, 16 * MODEL_ERROR_REL ** 2])
    from master.diagnosis.gap import noise_variance
    unit = noise_variance(1.0, 0.004, 30.0)
    p = _passage(y, chans, tuple(S_sample * nu / unit))
    nu_est = noise_energy([p]) / signal_energy([p])
    np.testing.assert_allclose(nu_est, nu, rtol=0.1)
    pi = channel_weights([p]) * signal_energy([p])
    assert pi.sum() == pytest.approx(1.0)
    # the two precise channels count equally (capped at the model-error level), the noisy
    # one by ε²/ν less
    assert pi[0] == pytest.approx(pi[1], rel=1e-12)
    assert pi[2] / pi[0] == pytest.approx(MODEL_ERROR_REL ** 2 / nu_est[2], rel=1e-12)
    # a residual on the noisy channel moves the gap less than the same on a precise one
    bad_a, bad_c = y.copy(), y.copy()
    bad_a[0] *= 0.8
    bad_c[2] *= 0.8
    assert gap_of([p], [bad_c]) < 0.3 * gap_of([p], [bad_a])
    z = improvement_z([p], [bad_a], [y], per_channel=True)
    assert z.shape == (3,) and z[0] > 10 and abs(z[1]) < 1e-9


# -- several sensors through the model -----------------------------------------------------
def test_one_run_gives_every_sensor_and_the_columns_superpose():
    base, sensors = _setup("KO30", "R", (("mid", 0.5), ("q1", 0.25), ("q3", 0.75)))
    recs = _records(base, sensors, THREE, (60.0, 70.0), seed=3)
    ctx = _context(base, sensors, recs)
    p = ctx.passages[0]
    assert ctx.channels == THREE and p.measured.shape[0] == 5
    y = ctx.baseline[0]
    # each sensor alone (its own one-sensor span) gives its rows of the multi-sensor run
    for sid, frac in (("q1", 0.25), ("q3", 0.75)):
        single = replace(base, bridge=base.bridge.with_overrides(
            sensor_x_m=frac * base.bridge.span_m, sensors_x_m=None))
        rows = [c for c, (s, _) in enumerate(THREE) if s == sid]
        alone = replace(p, channels=tuple(THREE[c] for c in rows), sensor_index=(0,) * len(rows),
                        measured=p.measured[rows])
        np.testing.assert_allclose(simulate(single, alone), y[rows], rtol=0,
                                   atol=1e-9 * np.abs(y[rows]).max())
    # the multi-column sensitivities at every sensor are the loaded run less the baseline
    step = EntryStep(0.002)
    cols = simulate_columns(ctx.setup, p, ProfileInputs([step]))
    full = simulate(ctx.setup.add_profile(step), p)
    for c in range(5):
        np.testing.assert_allclose(cols[c, :, 0], full[c] - y[c], rtol=0,
                                   atol=1e-7 * np.abs(full[c] - y[c]).max())


def test_support_flexibility_and_bridge_stiffness_separated_by_three_sensors():
    base, sensors = _setup("KO30", "R", (("mid", 0.5), ("q1", 0.25), ("q3", 0.75)))
    truth = apply_effect(base, "support_flexibility", {"stiffness_N_per_m": 2e9})
    ctx = _context(base, sensors, _records(truth, sensors, THREE, (45.0, 60.0, 75.0), seed=4))
    held = ctx.held()
    base_preds = [ctx.baseline[i] for i in ctx.holdout]
    bd = breakdown(held, base_preds, ctx.bands, ctx.lowpass_hz)
    fits = {e: CATALOGUE[e].fit(ctx) for e in ("support_flexibility", "bridge_stiffness")}
    preds = {e: [simulate(f.setup, q) for q in held] for e, f in fits.items()}
    explained = {e: (bd.gap ** 2 - gap_of(held, preds[e]) ** 2) / (bd.gap ** 2 - bd.floor ** 2)
                 for e in preds}
    assert fits["support_flexibility"].parameters["stiffness_N_per_m"] == pytest.approx(2e9,
                                                                                        rel=0.1)
    # the rule of decide.py: separated when the drop from the other's prediction to the best's
    # is significant (z ≥ 3) and the best explains ≥ 0.1 more of the excess
    z = improvement_z(held, preds["bridge_stiffness"], preds["support_flexibility"])
    assert z >= 3 and explained["support_flexibility"] - explained["bridge_stiffness"] >= 0.1
    z_ch = improvement_z(held, preds["bridge_stiffness"], preds["support_flexibility"],
                         per_channel=True)
    assert z_ch.shape == (5,) and min(z_ch[2:]) > 0     # the quarter sensors see it too


# -- the converged model step ---------------------------------------------------------------
def test_convergence_picks_a_finer_step_for_radunia_than_for_ko30():
    chosen = {}
    for bridge, speeds in (("KO30", (60.0, 80.0)), ("Radunia", (60.0, 80.0))):
        base, sensors = _setup(bridge, "R")
        ctx = build_context("test", base, sensors, _records(base, sensors, V1, speeds, seed=5),
                            converge=False, timing=False)
        step, report = converge_step(ctx)
        chosen[bridge] = step / base.time_step_s
        assert report["chosen_step_s"] == step and report["steps_s"][0] == base.time_step_s
        assert len(report["errors"]) == len(report["steps_s"])
        # errors fall with the step (second order: about 4× per halving)
        errs = [e for e in report["errors"] if e is not None]
        assert all(b < 0.5 * a for a, b in zip(errs, errs[1:]))
    assert chosen["Radunia"] < chosen["KO30"]


# -- per-passage conditions -----------------------------------------------------------------
def test_temperature_stiffness_recovers_both_parameters():
    base, sensors = _setup("KO30", "R")
    temps = [2.0, 8.0, 14.0, 21.0, 28.0]
    base = replace(base, temperatures_c=tuple(temps))
    truth = apply_effect(base, "temperature_stiffness", {"factor_at_20c": 0.92,
                                                         "per_degree": -0.004})
    assert truth.bridge_for(0).bending_stiffness_N_m2 == pytest.approx(
        base.bridge.bending_stiffness_N_m2 * 0.92 * (1 - 0.004 * (2 - 20)))
    ctx = _context(base, sensors, _records(truth, sensors, V1, (40, 50, 60, 70, 80), seed=6,
                                           temps=temps))
    fit = CATALOGUE["temperature_stiffness"].fit(ctx)
    assert fit.parameters["factor_at_20c"] == pytest.approx(0.92, abs=0.01)
    assert fit.parameters["per_degree"] == pytest.approx(-0.004, abs=0.0008)
    lo, hi = fit.intervals["per_degree"]
    assert lo < fit.parameters["per_degree"] < hi
    # a real trend with temperature: the fit does not reduce to a stiffness change
    assert hi < 0.0
    assert not CATALOGUE["temperature_stiffness"].reduces_to("bridge_stiffness",
                                                             fit.parameters, fit.intervals)
    # without temperatures the effect cannot be tried
    from master.diagnosis.calibrate import NotApplicable
    with pytest.raises(NotApplicable, match="temperature_c"):
        CATALOGUE["temperature_stiffness"].fit(replace(ctx, setup=replace(ctx.setup,
                                                                          temperatures_c=())))


def test_a_stiffness_change_fitted_as_a_temperature_effect_reduces_to_it():
    """EI × 0.89 whatever the temperature: the temperature fit finds the factor and a
    per_degree interval that holds 0, so it reduces to ``bridge_stiffness`` (the decision's
    parsimony rule, decide.py; the independent field's field09 in small).  A 90 % interval
    misses 0 one time in ten: over four noise draws at least three must hold it."""
    base, sensors = _setup("KO30", "R")
    temps = (15.0, 4.0, 27.0, 9.0, 22.0)          # not in the order of the speeds
    base = replace(base, temperatures_c=temps)
    truth = apply_effect(base, "bridge_stiffness", {"factor": 0.89})
    clean = _clean(truth, sensors, V1, (40, 50, 60, 70, 80))
    effect = CATALOGUE["temperature_stiffness"]
    reduced = 0
    for seed in (8, 9, 10, 11):
        ctx = _context(base, sensors, _noisy(clean, V1, seed, temps=list(temps)))
        fit = effect.fit(ctx)
        assert fit.parameters["factor_at_20c"] == pytest.approx(0.89, abs=0.003)
        lo, hi = fit.intervals["per_degree"]
        assert hi - lo < 0.001 and abs(fit.parameters["per_degree"]) < 5e-4
        reduced += effect.reduces_to("bridge_stiffness", fit.parameters, fit.intervals)
        assert not effect.reduces_to("payload", fit.parameters, fit.intervals)
    assert reduced >= 3


def test_per_passage_trains_run_their_own_composition():
    base, sensors = _setup("KO30", "R")
    trains = (Train.from_composition("R"), Train.from_composition("RS"))
    setup = replace(base, passage_trains=trains)
    sc = [passage_scenario(setup, 50.0, -1.0, 8.0, passage_index=k) for k in range(2)]
    assert [s.train.composition for s in sc] == ["R", "RS"]
    heavier = apply_effect(setup, "payload", {"mass_per_car_kg": 1000.0})
    assert [t.cars[0].passenger_mass_kg for t in heavier.passage_trains] == \
        [t.cars[0].passenger_mass_kg + 1000.0 for t in trains]



def test_a_flat_is_sought_only_on_wheelsets_every_passage_train_has():
    """Calibration passages with a two-car train, a held-out one with a single car: a
    flat found on the second car's wheelsets could not be applied to the held-out
    passage, so the fit keeps to the four wheelsets both trains have."""
    base, sensors = _setup("KO30", "RS")
    truth = apply_effect(base, "wheel_flat", {"depth_m": 1.5e-3, "wheelset": 6,
                                              "phase_m": [0.4, 2.2], "path": "flight"})
    records = _records(truth, sensors, V1, (45.0, 60.0), seed=8, lead_s=1.0, tail_s=1.0)
    model = replace(base, passage_trains=(Train.from_composition("RS"),
                                          Train.from_composition("R")))
    with pytest.raises(EffectError, match=r"wheelset = 6 must lie in \[0, 3\]"):
        apply_effect(model, "wheel_flat", {"depth_m": 1e-3, "wheelset": 6})
    ctx = _context(model, sensors, records)
    fit = CATALOGUE["wheel_flat"].fit(ctx)
    assert 0 <= fit.nuisance["wheelset"] < 4
    assert fit.setup.wheel_flat["wheelset"] == fit.nuisance["wheelset"]

# -- intervals and forward selection ---------------------------------------------------------
def test_entry_step_intervals_contain_the_true_height_on_seeded_cases():
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(base, "entry_step", {"height_m": 0.003})
    clean = _clean(truth, sensors, V1, (40, 55, 70))
    inside = 0
    for seed in range(5):
        ctx = _context(base, sensors, _noisy(clean, V1, seed=10 + seed))
        fit = CATALOGUE["entry_step"].fit(ctx)
        lo, hi = fit.intervals["height_m"]
        assert lo < fit.parameters["height_m"] < hi and hi - lo < 0.001
        inside += lo <= 0.003 <= hi
    assert inside >= 4


def test_an_effect_is_fitted_on_top_of_another():
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(apply_effect(base, "payload", {"mass_per_car_kg": 6000.0}),
                         "entry_step", {"height_m": 0.004})
    ctx = _context(base, sensors, _records(truth, sensors, V1, (40, 55, 70), seed=7))
    first = CATALOGUE["payload"].fit(ctx)
    preds = {i: simulate(first.setup, p) for i, p in enumerate(ctx.passages)}
    with pytest.raises(ValueError, match="every passage"):
        ctx.on_top_of(first.setup, {0: preds[0]})
    on_top = ctx.on_top_of(first.setup, preds)
    assert on_top.baseline[0] is not ctx.baseline[0] and on_top.setup is first.setup
    second = CATALOGUE["entry_step"].fit(on_top)
    assert second.parameters["height_m"] == pytest.approx(0.004, rel=0.15)
    assert [e for e, _ in second.setup.effects] == ["payload", "entry_step"]
    # on top of the baseline alone the step is found too, but less well
    alone = CATALOGUE["entry_step"].fit(ctx)
    assert second.calibration_gap < alone.calibration_gap


# -- a deep wheel flat ----------------------------------------------------------------------
def test_a_deep_wheel_flat_is_named_with_its_own_depth():
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(base, "wheel_flat", {"depth_m": 2.5e-3, "wheelset": 2,
                                              "phase_m": [0.4, 2.2]})
    assert truth.contact == "hertz" and truth.time_step_s < base.time_step_s
    # one calibration and one held-out passage (the slower calibrates)
    ctx = _context(base, sensors, _records(truth, sensors, V1, (45.0, 60.0), seed=8,
                                           lead_s=1.0, tail_s=1.0))
    fit = CATALOGUE["wheel_flat"].fit(ctx)
    assert fit.nuisance["wheelset"] == 2 and fit.setup.contact == "hertz"
    assert fit.parameters["depth_m"] == pytest.approx(2.5e-3, rel=0.15)
    lo, hi = fit.intervals["depth_m"]
    assert lo <= fit.parameters["depth_m"] <= hi

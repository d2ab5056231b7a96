"""Gap measure, breakdown, noise floor and decision rule on synthetic signals (no simulation)."""
import numpy as np
import pytest

from master.diagnosis.decide import Thresholds, decide, score_candidates
from master.diagnosis.gap import (analysis_bands, breakdown, gap_of, improvement_z, split_bands,
                                  window_edges, window_masks)
from master.diagnosis.noise import estimate_noise
from master.diagnosis.signals import PreparedPassage, prepare_measured

H, LP = 0.004, 30.0
BANDS = analysis_bands(4.06, LP)


def _passage(measured, noise_psd=(1e-12, 1e-6), index=0):
    t = -1.5 + H * np.arange(measured.shape[1])
    edges = window_edges(30.0, 82.79, 40 / 3.6, t[0], t[-1])
    from master.diagnosis.noise import ChannelNoise, NoiseEstimate
    noise = NoiseEstimate.two_channel(ChannelNoise(0.0, noise_psd[0], 0.0),
                                      ChannelNoise(0.0, noise_psd[1], 0.0), 100)
    return PreparedPassage(f"p{index}", index, 40.0, "validation", t[0], t[-1], H, t, measured,
                           noise, window_masks(t, edges))


def _signal(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    t = -1.5 + H * np.arange(n)
    on = t > 0
    d = np.where(on, 0.01 * np.sin(0.3 * t) ** 2, 0.0)
    a = np.where(on, 0.1 * np.sin(2 * np.pi * 4.06 * t) + 0.02 * rng.normal(size=n), 0.0)
    return np.vstack([d, a])


def test_gap_is_zero_for_a_perfect_match_and_one_for_nothing():
    y = _signal()
    p = _passage(y)
    assert gap_of([p], [y]) == 0.0
    assert gap_of([p], [np.zeros_like(y)]) == pytest.approx(1.0)
    # scale-free: the same relative error gives the same gap at any signal size
    assert gap_of([p], [0.9 * y]) == pytest.approx(gap_of([_passage(10 * y)], [9 * y]))


def test_bands_sum_to_the_signal_and_windows_partition_time():
    y = _signal()
    parts = split_bands(y, H, BANDS)
    np.testing.assert_allclose(parts.sum(axis=1), y, atol=1e-12)
    assert [b.name for b in BANDS] == ["quasi_static", "f1", "above_f1", "high"]
    p = _passage(y)
    total = sum(m.astype(int) for m in p.windows.values())
    assert np.all(total == 1)


def test_breakdown_locates_a_gap_in_its_cell():
    y = _signal()
    p = _passage(y)
    model = y.copy()
    # the model misses a 12 Hz burst of acceleration in the exit window
    t = p.time_s
    exit_lo, exit_hi = 82.79 / (40 / 3.6), (82.79 + 30) / (40 / 3.6)
    burst = (t > exit_lo) & (t < exit_hi)
    y_meas = y.copy()
    y_meas[1] += np.where(burst, 0.05 * np.sin(2 * np.pi * 9.0 * t), 0.0)
    p = _passage(y_meas)
    bd = breakdown([p], [model], BANDS, LP)
    loc = bd.location()
    assert (loc["channel"], loc["window"], loc["band"]) == ("acceleration", "exit", "above_f1")
    assert bd.cells[:, 1:, :].sum() == pytest.approx(bd.gap ** 2, rel=0.05)


def test_noise_estimate_from_the_quiet_record():
    rng = np.random.default_rng(3)
    fs, sigma_d, sigma_a, offset = 500.0, 2e-5, 0.01, 3e-4
    t = -1.5 + np.arange(int(20 * fs)) / fs
    d = offset + sigma_d * rng.normal(size=t.size)
    a = sigma_a * rng.normal(size=t.size)
    est = estimate_noise(t, np.vstack([d, a]), LP)
    assert est.displacement.offset == pytest.approx(offset, abs=3 * sigma_d / np.sqrt(700))
    # white noise of variance σ² at rate fs has the one-sided PSD 2σ²/fs
    assert est.acceleration.psd_level == pytest.approx(2 * sigma_a ** 2 / fs, rel=0.2)
    assert est.displacement.psd_level == pytest.approx(2 * sigma_d ** 2 / fs, rel=0.2)
    # prepared on the model grid, the in-band noise of the quiet window matches the floor
    grid, meas, noise = prepare_measured(t, np.vstack([d, a]), H, LP)
    quiet = (grid < -0.2) & (grid > -1.3)
    var_expected = noise.acceleration.psd_level * LP
    assert np.var(meas[1][quiet]) == pytest.approx(var_expected, rel=0.35)


def _noise_passage(seed, sigma=0.01):
    rng = np.random.default_rng(seed)
    y = _signal(seed=seed)
    fs = 1 / H
    noisy = y.copy()
    from master.analysis import lowpass
    noisy[1] += lowpass(sigma * rng.normal(size=y.shape[1]), fs, LP)
    return _passage(noisy, noise_psd=(1e-14, 2 * sigma ** 2 / fs), index=seed), y


def test_improvement_z_tells_a_real_correction_from_fitting_noise():
    p, truth = _noise_passage(1)
    base = truth.copy()
    base[1] *= 0.8                      # the baseline misses 20 % of the acceleration
    z_true = improvement_z([p], [base], [truth])
    rng = np.random.default_rng(9)
    wiggle = truth.copy()
    wiggle[1] += 0.005 * np.sin(2 * np.pi * 7.3 * p.time_s + rng.uniform(0, 6))
    z_fake = improvement_z([p], [truth], [wiggle])
    assert z_true > 20 and z_fake < 2


def _candidate(effect, preds, status="ok"):
    return {"effect": effect, "status": status, "parameters": {}, "holdout_predictions": preds}


def test_decision_rule():
    p, truth = _noise_passage(2)
    base = truth.copy()
    base[1] *= 0.7
    half = 0.5 * (base + truth)
    part = base + 0.15 * (truth - base)          # removes ~28 % of the gap²
    cands = [_candidate("damping", [truth]), _candidate("payload", [half]),
             _candidate("wheel_flat", None, status="failed")]
    bd, scored = score_candidates([p], [base], [None], cands, BANDS, LP)
    out = decide([p], [base], bd, scored)
    assert out["verdict"] == "damping" and out["confounded_with"] == []
    assert scored[-1]["effect"] == "wheel_flat" and scored[-1]["holdout_after"] is None
    # two candidates that explain the gap equally are confounded
    cands = [_candidate("support_flexibility", [truth]), _candidate("bridge_stiffness", [truth.copy()])]
    bd, scored = score_candidates([p], [base], [None], cands, BANDS, LP)
    out = decide([p], [base], bd, scored)
    assert out["verdict"] in ("support_flexibility", "bridge_stiffness")
    assert len(out["confounded_with"]) == 1
    # the simpler of a nested pair wins, without a confound
    cands = [_candidate("track_irregularity", [truth]), _candidate("entry_step", [truth.copy()])]
    bd, scored = score_candidates([p], [base], [None], cands, BANDS, LP)
    out = decide([p], [base], bd, scored)
    assert out["verdict"] == "entry_step" and out["confounded_with"] == []
    # only a partial explanation: unexplained
    bd, scored = score_candidates([p], [base], [None], [_candidate("payload", [part])], BANDS, LP)
    assert decide([p], [base], bd, scored)["verdict"] == "unexplained"
    # a gap at the noise level: none
    bd, scored = score_candidates([p], [truth], [None], [_candidate("payload", [half])], BANDS, LP)
    assert decide([p], [truth], bd, scored, Thresholds())["verdict"] == "none"


@pytest.mark.parametrize("seed", [3, 11])
def test_a_temperature_effect_without_a_temperature_trend_is_a_stiffness_change(seed):
    """bridge_stiffness is temperature_stiffness with per_degree = 0: where the two are not
    separated on held-out passages and per_degree's 90 % interval holds 0, the verdict is the
    simpler one (the independent field's stiffness × 0.889 was once named a temperature effect
    with per_degree 5.8e-5 [−5.9e-5, 1.8e-4]); where the interval excludes 0 it is not."""
    p, truth = _noise_passage(seed)
    base = truth.copy()
    base[1] *= 0.7
    near = truth + 0.02 * (base - truth)         # a little worse, within the noise: not separated

    def run(intervals, first="temperature_stiffness"):
        temp = dict(_candidate("temperature_stiffness", [truth if first else near]),
                    parameters={"factor_at_20c": 0.8896, "per_degree": 5.8e-5},
                    intervals={"factor_at_20c": [0.8885, 0.8907], "per_degree": intervals})
        stiff = dict(_candidate("bridge_stiffness", [near if first else truth]),
                     parameters={"factor": 0.889}, intervals={"factor": [0.888, 0.890]})
        bd, scored = score_candidates([p], [base], [None], [temp, stiff], BANDS, LP)
        assert scored[0]["effect"] == ("temperature_stiffness" if first else "bridge_stiffness")
        return decide([p], [base], bd, scored)

    out = run([-5.9e-5, 1.8e-4])
    assert out["verdict"] == "bridge_stiffness" and out["confounded_with"] == []
    assert any("special case of temperature_stiffness" in r for r in out["reasons"])
    assert set(out["excluded"]) == {"bridge_stiffness", "temperature_stiffness"}
    out = run([2.0e-5, 1.8e-4])                  # a trend with temperature: the general effect
    assert out["verdict"] == "temperature_stiffness"
    assert out["confounded_with"] == ["bridge_stiffness"]
    # the stiffness change first: the temperature effect is a confound only with a trend
    out = run([-5.9e-5, 1.8e-4], first=None)
    assert out["verdict"] == "bridge_stiffness" and out["confounded_with"] == []
    out = run([2.0e-5, 1.8e-4], first=None)
    assert out["verdict"] == "bridge_stiffness"
    assert out["confounded_with"] == ["temperature_stiffness"]


def test_a_candidate_that_worsens_a_channel_does_not_qualify():
    p, truth = _noise_passage(4)
    base = truth.copy()
    base[1] *= 0.7                                   # the acceleration is off
    trade = truth.copy()
    trade[0] *= 1.1                                  # fixes it, but spoils the displacement
    bd, scored = score_candidates([p], [base], [None], [_candidate("bridge_stiffness", [trade])],
                                  BANDS, LP)
    assert scored[0]["explained"] > 0.6 and scored[0]["z_channels"][0] < -5
    assert decide([p], [base], bd, scored)["verdict"] == "unexplained"


def test_a_channel_left_within_a_sensor_gain_tolerance_is_not_made_worse():
    """The displacement 1 % off before and 2 % off after (a transducer's gain is known to a
    few per cent): significant under the noise, but no worse than the data can tell; the
    candidate that fixes the acceleration qualifies.  At 10 % off it would not (above)."""
    p, truth = _noise_passage(4)
    base = truth.copy()
    base[0] *= 1.01
    base[1] *= 0.7
    fix = truth.copy()
    fix[0] *= 1.02
    bd, scored = score_candidates([p], [base], [None], [_candidate("bridge_stiffness", [fix])],
                                  BANDS, LP)
    assert scored[0]["z_channels"][0] < -5                   # significantly worse ...
    assert scored[0]["residual_rel_channels"][0] == pytest.approx(0.02 ** 2, rel=0.05)
    assert decide([p], [base], bd, scored)["verdict"] == "bridge_stiffness"
    strict = Thresholds(gain_tolerance=0.0)                   # the guard without tolerance
    assert decide([p], [base], bd, scored, strict)["verdict"] == "unexplained"

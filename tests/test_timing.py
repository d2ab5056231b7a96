"""Measurement timing calibration (master.diagnosis.timing): channel delays and per-passage
speed scatter, on signals whose delays and speeds are known exactly."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from master.diagnosis.noise import ChannelNoise, NoiseEstimate
from master.diagnosis.signals import PreparedPassage
from master.diagnosis.timing import (MAX_DELAY_S, MAX_SPEED_DEVIATION, calibrate_timing,
                                     delayed, fit_delays)
from master.diagnosis.gap import gap_of

H = 0.004            # analysis grid step [s] (KO30's)
SPAN_M = 30.0


def _waveform(x_m: np.ndarray, channel: int) -> np.ndarray:
    """A smooth 'response' of a train at position x [m]: a quasi-static bump (displacement
    channel 0) or a band-limited oscillation (acceleration channels), zero off the span."""
    inside = np.clip(x_m / SPAN_M, 0.0, 1.0)
    bump = np.sin(np.pi * inside) ** 2
    if channel == 0:
        return 1e-3 * bump
    return bump * (np.sin(2 * np.pi * (0.9 + 0.35 * channel) * x_m)
                   + 0.4 * np.sin(2 * np.pi * 0.45 * x_m + channel))


def _prediction(time_s: np.ndarray, speed_kmh: float, n_channels: int) -> np.ndarray:
    x = time_s * speed_kmh / 3.6
    return np.array([_waveform(x, c) for c in range(n_channels)])


def _passage(k: int, speed_kmh: float, measured: np.ndarray, time_s: np.ndarray) -> PreparedPassage:
    c = measured.shape[0]
    kinds = ("displacement",) + ("acceleration",) * (c - 1)
    noise = NoiseEstimate(tuple(ChannelNoise(0.0, 1e-12 if q == "displacement" else 1e-8, 0.0)
                                for q in kinds), kinds, 100)
    return PreparedPassage(f"p{k + 1:02d}", k, speed_kmh, "calibration", float(time_s[0]),
                           float(time_s[-1]), H, time_s, measured, noise, {},
                           tuple((f"s{j}", q) for j, q in enumerate(kinds)),
                           tuple(range(c)), None, "RSSR", 30.0)


def _campaign(rng, delays_s, speed_factors, recorded_kmh, n_channels=4):
    passages = []
    for k, (v, r) in enumerate(zip(recorded_kmh, speed_factors)):
        t = np.arange(-1.0, SPAN_M / (v / 3.6) + 2.0, H)
        true = _prediction(t, v * r, n_channels)
        measured = np.array([delayed(true[c], delays_s[c], H) for c in range(n_channels)])
        measured += rng.normal(0.0, 1e-9, measured.shape)
        passages.append(_passage(k, v, measured, t))
    return passages


def _simulate(setup, passage):
    return _prediction(passage.time_s, passage.speed_kmh, passage.n_channels)


def test_delayed_is_an_exact_shift_of_a_band_limited_signal():
    t = np.arange(0.0, 8.0, H)
    x = np.exp(-((t - 4.0) / 0.4) ** 2) * np.sin(2 * np.pi * 5.0 * t)
    for tau in (0.0013, -0.0071, 0.004):
        exact = np.exp(-((t - tau - 4.0) / 0.4) ** 2) * np.sin(2 * np.pi * 5.0 * (t - tau))
        assert np.max(np.abs(delayed(x, tau, H) - exact)) < 1e-9
    stack = delayed(x, np.array([0.001, 0.002]), H)
    assert stack.shape == (2, t.size)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_delays_recovers_each_channels_delay(seed):
    rng = np.random.default_rng(seed)
    delays = rng.uniform(-0.8, 0.8, 4) * MAX_DELAY_S
    passages = _campaign(rng, delays, [1.0, 1.0, 1.0], [25.0, 40.0, 55.0])
    predictions = [_simulate(None, p) for p in passages]
    found = fit_delays(passages, predictions)
    # the displacement bump is smooth: its delay is the least sharp, still well below a sample
    assert np.max(np.abs(found[1:] - delays[1:])) < 0.05e-3
    assert abs(found[0] - delays[0]) < 0.5e-3


@pytest.mark.parametrize("seed", [3, 4])
def test_calibrate_timing_removes_speed_scatter_and_keeps_a_common_bias(seed):
    rng = np.random.default_rng(seed)
    delays = rng.uniform(-6e-3, 6e-3, 4)            # a chain's few ms (a 4 % bias on top)
    scatter = rng.uniform(-0.002, 0.002, 5)
    bias = 1.04                                     # a speed_error the catalogue must still see
    factors = bias * np.exp(scatter - scatter.mean())
    recorded = [22.0, 31.0, 40.0, 49.0, 58.0]
    passages = _campaign(rng, delays, factors, recorded)
    refined, cal = calibrate_timing(passages, None, _simulate, 4.0)
    got = np.log(cal.speed_factors)
    want = scatter - scatter.mean()
    assert np.max(np.abs(got - want)) < 5e-4, (got, want)   # scatter ±2e-3
    assert cal.common_speed_factor == pytest.approx(bias, rel=2e-3)
    # the bias is still in the data: the refined model at the recorded mean speed misses,
    # so timing is not most of the misfit and the records are left as measured
    assert cal.gap_after > 0.05
    assert not cal.applied and "not applied" in cal.reason
    assert [q.speed_kmh for q in refined] == [p.speed_kmh for p in passages]
    assert all(np.array_equal(q.measured, p.measured) for p, q in zip(passages, refined))
    report = cal.as_dict()
    assert set(report["delays_s"]) == {f"s{j}.{q}" for j, q in
                                       enumerate(("displacement",) + ("acceleration",) * 3)}


def test_calibrate_timing_without_bias_closes_the_gap():
    rng = np.random.default_rng(7)
    delays = np.array([0.002, 0.0055, -0.003, 0.0008])
    scatter = np.array([0.001, -0.0008, 0.0004, -0.0012, 0.0006])
    passages = _campaign(rng, delays, np.exp(scatter - scatter.mean()), [22.0, 31.0, 40.0, 49.0, 58.0])
    refined, cal = calibrate_timing(passages, None, _simulate, 4.0)
    assert cal.gap_before > 0.05
    after = gap_of(refined, [_simulate(None, p) for p in refined])
    assert after < 0.02 * cal.gap_before
    assert cal.at_bound == () and cal.applied
    for p, q, f in zip(passages, refined, cal.speed_factors):
        assert q.speed_kmh == pytest.approx(p.speed_kmh * f, rel=1e-12)


def test_a_delay_beyond_the_chain_bound_is_reported_not_absorbed():
    rng = np.random.default_rng(9)
    delays = np.array([0.0, 0.06, 0.0, 0.0])          # a 60 ms lag: not a sensor chain's
    passages = _campaign(rng, delays, [1.0] * 3, [25.0, 40.0, 55.0])
    refined, cal = calibrate_timing(passages, None, _simulate, 4.0)
    assert all(abs(d) <= MAX_DELAY_S + 1e-12 for d in cal.delays_s)
    assert max(abs(math.log(f)) for f in cal.speed_factors) <= MAX_SPEED_DEVIATION + 1e-12
    assert cal.gap_after > 0.3 * cal.gap_before      # the lag is left for the diagnosis
    assert not cal.applied          # bound hit or too little of the misfit removed
    assert all(np.array_equal(q.measured, p.measured) for p, q in zip(passages, refined))


@pytest.mark.parametrize("seed", [3, 4])
def test_delays_answer_to_the_model_at_the_recorded_mean_speed(seed, monkeypatch):
    """A common speed factor of 0.8 % (within the refit bound: as likely model error as a
    detector's) is removed from the model applied, so the delays are fitted with the
    speeds' mean held: against that model, at the refined speeds, the advanced records
    have no delay left.  Fitted beside the free common factor (the refit switched off),
    they would have several milliseconds left."""
    from master.diagnosis import timing
    rng = np.random.default_rng(seed)
    delays = rng.uniform(-5e-3, 5e-3, 4)
    scatter = rng.uniform(-0.002, 0.002, 5)
    factors = 0.992 * np.exp(scatter - scatter.mean())
    passages = _campaign(rng, delays, factors, [22.0, 31.0, 40.0, 49.0, 58.0])

    def left_over(cal):
        at = [replace(p, measured=timing._advance(p, np.array(cal.delays_s)),
                      speed_kmh=p.speed_kmh * f) for p, f in zip(passages, cal.speed_factors)]
        return fit_delays(at, [_simulate(None, q) for q in at])

    _, cal = calibrate_timing(passages, None, _simulate, 4.0)
    assert cal.mean_speed_held and cal.as_dict()["mean_speed_held"] is True
    assert cal.common_speed_factor == pytest.approx(0.992, rel=2e-3)    # still reported
    assert np.max(np.abs(left_over(cal))) < 3e-4
    monkeypatch.setattr(timing, "COMMON_REFIT_BOUND", 0.0)
    _, free = calibrate_timing(passages, None, _simulate, 4.0)
    assert not free.mean_speed_held
    assert np.max(np.abs(left_over(free))) > 2e-3


@pytest.mark.parametrize("seed", [5, 6])
def test_a_small_common_factor_is_left_to_a_fitted_speed_error(seed):
    """On top of a model with ``speed_error`` applied (``hold_small_common=False``: the second
    pass of a diagnosis that found it) a small common factor (0.4 %) refines that ratio: the
    delays are fitted beside it and are the chains' own, and the factor stays in the records
    for the ratio's refit.  Held at 1 (the default), the delays absorb part of it."""
    rng = np.random.default_rng(seed)
    delays = rng.uniform(-5e-3, 5e-3, 4)
    scatter = rng.uniform(-0.002, 0.002, 5)
    factors = 0.996 * np.exp(scatter - scatter.mean())
    recorded = [22.0, 31.0, 40.0, 49.0, 58.0]
    passages = _campaign(rng, delays, factors, recorded)
    _, held = calibrate_timing(passages, None, _simulate, 4.0)
    refined, free = calibrate_timing(passages, None, _simulate, 4.0, hold_small_common=False)
    assert held.mean_speed_held and not free.mean_speed_held
    assert np.max(np.abs(np.array(free.delays_s) - delays)) < 3e-4
    assert np.max(np.abs(np.array(held.delays_s) - delays)) > 1e-3
    assert free.common_speed_factor == pytest.approx(0.996, rel=5e-4)
    # judged with the factor taken (by the ratio's refit) the timing is applied; only the
    # scatter is corrected in the records, the common factor is left in them for the ratio
    assert free.applied and free.gap_after < 0.05 * free.gap_before
    got = np.log(free.speed_factors)
    assert np.max(np.abs(got - (scatter - scatter.mean()))) < 5e-4
    assert np.mean(np.log([q.speed_kmh / v for q, v in zip(refined, recorded)])) \
        == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("seed, bias, taken", [(7, 1.0011, True), (8, 0.997, True),
                                               (9, 1.009, False)])
def test_a_detector_bias_within_its_bound_is_taken_into_the_speeds(seed, bias, taken):
    """``common_bound``: a common factor within a wheel detector's bias (±0.5 %) is taken into
    the refined speeds with the scatter, each passage's real speed recovered; the delays are
    the chains' own.  A larger one (0.9 %) is a speed error: the calibration is at a bound,
    the records stay as measured and the factor is reported as left in them."""
    from master.diagnosis.timing import DETECTOR_SPEED_BOUND
    rng = np.random.default_rng(seed)
    delays = rng.uniform(-5e-3, 5e-3, 4)
    scatter = rng.uniform(-0.002, 0.002, 5)
    factors = bias * np.exp(scatter - scatter.mean())
    recorded = [22.0, 31.0, 40.0, 49.0, 58.0]
    passages = _campaign(rng, delays, factors, recorded)
    refined, cal = calibrate_timing(passages, None, _simulate, 4.0,
                                    common_bound=DETECTOR_SPEED_BOUND)
    assert not cal.mean_speed_held
    report = cal.as_dict()
    if taken:
        assert cal.applied and cal.at_bound == ()
        assert cal.common_speed_applied == pytest.approx(bias, rel=2e-4)
        assert report["common_speed_factor_left_in_data"] == pytest.approx(1.0, abs=1e-12)
        real = np.array([q.speed_kmh / v for q, v in zip(refined, recorded)])
        assert np.max(np.abs(np.log(real / factors))) < 2e-4
        assert np.max(np.abs(np.array(cal.delays_s) - delays)) < 3e-4
        after = gap_of(refined, [_simulate(None, p) for p in refined])
        assert after < 0.05 * cal.gap_before
        # held at the recorded mean (the default) the bias stays as a misfit in the records
        held_refined, held = calibrate_timing(passages, None, _simulate, 4.0)
        held_after = gap_of(held_refined, [_simulate(None, p) for p in held_refined])
        assert held.common_speed_applied == 1.0 and held_after > 3 * after
    else:
        assert not cal.applied
        assert any("common speed factor" in b for b in cal.at_bound)
        assert cal.common_speed_applied == 1.0
        assert report["common_speed_factor_left_in_data"] == pytest.approx(bias, rel=2e-3)
        assert all(np.array_equal(q.measured, p.measured) for p, q in zip(passages, refined))

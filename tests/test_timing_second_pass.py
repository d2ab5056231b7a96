"""The second timing pass (master/diagnosis/context.py ``DiagnosisContext.retimed``): where a real
effect dominates the baseline's misfit the timing calibration against the baseline is not
applied, and against the model with that effect it finds the chain delays again.

The records here are the diagnosis's own moving-force model with a stiffer span, each channel
delayed by a known amount and with white noise: what the machinery must recover.
"""
from dataclasses import dataclass

import numpy as np
import pytest

from bridge_fmu import bridge_preset
from vehicle_fmu import Train
from master.diagnosis.context import build_context
from master.diagnosis.effects import apply_effect
from master.diagnosis.model_setup import ModelSetup, passage_scenario
from master.diagnosis.timing import delayed
from master.reference.monolithic import run_monolithic

CHANNELS = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "acceleration"))
DELAYS_S = np.array([0.0062, 0.0031, 0.0124])     # per channel: a chain's latency
SPEEDS_KMH = (31.0, 44.0, 57.0)
FACTOR = 0.85                                      # EI of the "real" span / the model's


@dataclass
class Record:
    id: str
    speed_kmh: float
    role: object
    time_s: np.ndarray
    signals: np.ndarray
    channels: tuple
    temperature_c: object = None
    train: object = None


def _base():
    preset = bridge_preset("KO30")
    span = preset.parameters.span_m
    sensors = (("mid", 0.5 * span), ("q1", 0.25 * span))
    bridge = preset.parameters.with_overrides(sensor_x_m=sensors[0][1],
                                              sensors_x_m=tuple(x for _, x in sensors))
    setup = ModelSetup(bridge=bridge, train=Train.from_composition("RS"), model="mf",
                       time_step_s=preset.time_step_s, lowpass_hz=preset.lowpass_hz)
    return setup, sensors


def _records(truth, seed, lead_s=1.0, tail_s=2.0):
    rng = np.random.default_rng(seed)
    h = truth.time_step_s
    out = []
    for k, v in enumerate(SPEEDS_KMH):
        end = (truth.bridge.span_m + truth.train.axle_base_m()) / (v / 3.6) + tail_s
        res = run_monolithic(passage_scenario(truth, v, -lead_s, end), progress=False)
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

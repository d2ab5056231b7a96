"""The damping fit's nuisance (master/diagnosis/effects/span.py, DampingEffect): the upper
frequency of the Rayleigh law.  A span whose higher modes are damped less than the model's
law says biases a first-mode ratio fitted with the model's law held; fitted beside it, the
ratio comes back and its interval holds it.  Records of our own model with a quarter-point
sensor (the second mode is what tells the law apart), white noise, seeded.
"""
from dataclasses import replace

import pytest

from master.diagnosis.calibrate import fit_scalar
from master.diagnosis.effects import CATALOGUE, EffectError, apply_effect
from master.diagnosis.effects.span import UPPER_ANCHOR_FACTORS, with_upper_damping_hz
from master.diagnosis.models import band_damping
from test_diagnosis_channels import _context, _records, _setup

CHANNELS = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "acceleration"))
SENSORS = (("mid", 0.5), ("q1", 0.25))
TRUE_RATIO = 0.03


@pytest.fixture(scope="module")
def case():
    base, sensors = _setup("KO30", "RS", SENSORS)
    banded = replace(base, bridge=band_damping(base.bridge, base.lowpass_hz))
    model_upper = banded.bridge.rayleigh_hz[1]
    true_upper = UPPER_ANCHOR_FACTORS[1] * model_upper
    truth = with_upper_damping_hz(apply_effect(banded, "damping", {"ratio": TRUE_RATIO}),
                                  true_upper)
    ctx = _context(banded, sensors, _records(truth, sensors, CHANNELS, (45.0, 60.0, 75.0),
                                             seed=5))
    return ctx, model_upper, true_upper


def test_the_upper_frequency_is_found_and_the_ratio_with_it(case):
    ctx, model_upper, true_upper = case
    assert ctx.setup.bridge.rayleigh_hz[1] == pytest.approx(model_upper)
    fit = CATALOGUE["damping"].fit(ctx)
    assert fit.nuisance["upper_hz"] == pytest.approx(true_upper)
    assert fit.setup.bridge.rayleigh_hz[1] == pytest.approx(true_upper)
    assert fit.parameters["ratio"] == pytest.approx(TRUE_RATIO, rel=0.02)
    lo, hi = fit.intervals["ratio"]
    assert lo <= TRUE_RATIO <= hi and hi - lo < 0.2 * TRUE_RATIO
    # held at the model's law the ratio is further off, and the misfit larger
    held = fit_scalar(ctx, CATALOGUE["damping"], ctx.setup.bridge.damping_ratio)
    assert abs(held.parameters["ratio"] - TRUE_RATIO) > abs(fit.parameters["ratio"] - TRUE_RATIO)
    assert held.calibration_gap > fit.calibration_gap
    # the report's parameters and nuisance rebuild the calibrated model
    rebuilt = CATALOGUE["damping"].calibrated_setup(ctx.setup, fit.parameters, fit.nuisance)
    assert rebuilt.bridge.rayleigh_hz == pytest.approx(fit.setup.bridge.rayleigh_hz)
    assert rebuilt.bridge.damping_ratio == pytest.approx(fit.setup.bridge.damping_ratio)


@pytest.mark.parametrize("bad", [0.0, -30.0, float("nan"), "30"])
def test_a_report_nuisance_that_is_no_frequency_is_refused(case, bad):
    ctx, *_ = case
    with pytest.raises(EffectError, match="upper"):
        CATALOGUE["damping"].calibrated_setup(ctx.setup, {"ratio": 0.02}, {"upper_hz": bad})


def test_an_upper_frequency_below_f1_is_refused(case):
    ctx, *_ = case
    with pytest.raises(EffectError, match="above f1"):
        with_upper_damping_hz(ctx.setup, 2.0)


@pytest.mark.parametrize("true_upper_hz, seed", [(42.0, 21), (26.0, 22)])
def test_an_upper_frequency_off_the_grid_leaves_the_truth_in_the_ratio_interval(true_upper_hz,
                                                                               seed):
    """The field's law between two tried frequencies: the nearer one is kept and the
    two-parameter interval still holds the true ratio."""
    base, sensors = _setup("KO30", "RS", SENSORS)
    banded = replace(base, bridge=band_damping(base.bridge, base.lowpass_hz))
    truth = with_upper_damping_hz(apply_effect(banded, "damping", {"ratio": 0.02}),
                                  true_upper_hz)
    ctx = _context(banded, sensors, _records(truth, sensors, CHANNELS, (45.0, 60.0, 75.0),
                                             seed=seed))
    fit = CATALOGUE["damping"].fit(ctx)
    model_upper = banded.bridge.rayleigh_hz[1]
    tried = sorted(k * model_upper for k in UPPER_ANCHOR_FACTORS)
    nearest = sorted(tried, key=lambda f: abs(f - true_upper_hz))[:2]
    assert min(abs(fit.nuisance["upper_hz"] - f) for f in nearest) < 1e-9
    lo, hi = fit.intervals["ratio"]
    assert lo <= 0.02 <= hi
    assert fit.parameters["ratio"] == pytest.approx(0.02, rel=0.05)

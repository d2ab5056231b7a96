"""The speed_error ratio's interval holds the mean of the passages' speed scatter
(master/diagnosis/effects/measurement.py): with the campaign's timing calibrated, each passage's
scatter about the mean is removed, so the ratio fitted is that of the passages' mean real speed,
which differs from the detector's systematic error by the mean of its scatter."""
import math

import numpy as np
import pytest

from master.diagnosis.effects import CATALOGUE, apply_effect
from master.diagnosis.effects.measurement import scatter_half_width
from test_diagnosis_channels import V1, _clean, _context, _noisy, _setup


def _timing(logs, applied=True):
    return {"applied": applied,
            "speed_factors": {f"p{k:02d}": float(math.exp(v)) for k, v in enumerate(logs)}}


def test_the_half_width_covers_the_scatter_mean_nine_times_in_ten():
    """Draws of five passages' log speed scatter (σ = 0.1 %, the field's): the fitted factors
    are the draws less their mean; the mean is what the ratio takes on.  The half-width from
    the factors alone must hold it in 90 % of the draws."""
    rng = np.random.default_rng(3)
    held = 0
    draws = 4000
    for _ in range(draws):
        x = rng.normal(0.0, 1e-3, 5)
        held += abs(x.mean()) <= scatter_half_width(_timing(x - x.mean()))
    assert 0.88 <= held / draws <= 0.92


def test_no_scatter_estimate_without_an_applied_timing_or_with_few_passages():
    assert scatter_half_width({}) == 0.0
    assert scatter_half_width(_timing([1e-3, -1e-3, 0.0], applied=False)) == 0.0
    assert scatter_half_width(_timing([1e-3, -1e-3])) == 0.0
    one = scatter_half_width(_timing([1e-3, -1e-3, 0.0]))
    assert one == pytest.approx(2.919986 * 1e-3 / math.sqrt(3), rel=1e-5)   # t(0.95, 2)


def test_the_fitted_interval_is_widened_by_the_scatter_and_holds_the_fit():
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(base, "speed_error", {"ratio": 0.95})
    ctx = _context(base, sensors, _noisy(_clean(truth, sensors, V1, (40, 60)), V1, seed=2))
    plain = CATALOGUE["speed_error"].fit(ctx)
    assert plain.parameters["ratio"] == pytest.approx(0.95, abs=2e-3)
    ctx.timing = _timing([8e-4, -9e-4, 1e-4, 1.1e-3, -1.1e-3])
    wide = CATALOGUE["speed_error"].fit(ctx)
    assert wide.parameters == plain.parameters
    (lo, hi), (plo, phi) = wide.intervals["ratio"], plain.intervals["ratio"]
    extra = scatter_half_width(ctx.timing) * plain.parameters["ratio"]
    assert 0.5 * (hi - lo) == pytest.approx(math.hypot(0.5 * (phi - plo), extra), rel=1e-9)
    assert lo < plain.parameters["ratio"] < hi and "scatter" in wide.notes

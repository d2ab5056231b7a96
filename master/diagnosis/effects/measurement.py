"""Effects of the measurement chain: a wrong recorded speed (and, field only, sensor
gain and detector timing).

They change how a passage's scenario is made from the record (speed, the
time of the first axle at x = 0) or how the model's output is read, so they
reach the FMUs through the passage's scenario and the sampling of the outputs.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.stats import t as student_t

from ..calibrate import CandidateFit, fit_scalar
from .base import Effect, FactorEffect, ParameterRange


class SpeedErrorEffect(FactorEffect):
    """The real speed is ``ratio`` × the recorded one (the detector time stays);
    fitted as one bounded scalar.

    Where the campaign's timing was calibrated, each passage's speed scatter about the
    campaign's mean was removed (:mod:`..timing`), so the ratio is that of the mean of
    the passages' real speeds: a detector's systematic error plus the mean of its
    scatter, which no record can tell apart.  The interval adds that mean's 90 %
    half-width, t·s/√n (s the spread of the n fitted log speed factors, t Student's 95 %
    quantile at n − 1 degrees of freedom), to the fit's in quadrature
    (:func:`scatter_half_width`).
    """

    id = "speed_error"
    meaning = "the real speed differs from the recorded one"
    parameters = (ParameterRange("ratio", "-", 0.9, 1.1, False, "real speed / recorded speed"),)
    acts_on = "speed"
    error_origin = 1.0
    field = "speed_ratio"

    def fit(self, ctx) -> CandidateFit:
        fit = fit_scalar(ctx, self, 1.0)
        extra = scatter_half_width(getattr(ctx, "timing", None) or {})
        if extra == 0.0:
            return fit
        spec = self.parameters[0]
        ratio = fit.parameters["ratio"]
        lo, hi = fit.intervals["ratio"]
        half = math.hypot(0.5 * (hi - lo), extra * ratio)
        return replace(fit, intervals={"ratio": (float(max(ratio - half, spec.low)),
                                                 float(min(ratio + half, spec.high)))},
                       notes=(fit.notes + "; " if fit.notes else "")
                       + f"interval with the passages' mean speed scatter ±{extra:.2g}")


def scatter_half_width(timing: dict) -> float:
    """Relative 90 % half-width of the mean of a campaign's passage speed scatter, from its
    applied timing calibration's fitted ``speed_factors`` (0 where the timing was not
    applied, or with fewer than three passages: the records' speeds are then as
    recorded)."""
    factors = list((timing.get("speed_factors") or {}).values()) if timing.get("applied") \
        else []
    if len(factors) < 3:
        return 0.0
    logs = np.log(np.asarray(factors, dtype=float))
    n = logs.size
    return float(student_t.ppf(0.95, n - 1) * np.std(logs, ddof=1) / math.sqrt(n))


class SensorGainEffect(FactorEffect):
    """Field only: the accelerometer records ``gain`` × the true acceleration."""

    id = "sensor_gain"
    meaning = "the accelerometer's gain is wrong"
    parameters = (ParameterRange("gain", "-", 0.5, 2.0, False, "recorded / true acceleration"),)
    acts_on = "sensor"
    in_catalogue = False
    field = "acceleration_gain"


class DetectorOffsetEffect(Effect):
    """Field only: the wheel detector's t = 0 is late by ``offset_s``."""

    id = "detector_offset"
    meaning = "the wheel detector's t = 0 is late"
    parameters = (ParameterRange("offset_s", "s", -0.3, 0.3, False,
                                 "true arrival − recorded t = 0"),)
    acts_on = "sensor"
    in_catalogue = False

    def modify(self, setup, params, check_range):
        return replace(setup, detector_offset_s=setup.detector_offset_s
                       + self.number(params, "offset_s", check_range))

"""Measurement timing: each channel's delay and each passage's speed, refined before any effect.

A real acquisition chain delays every channel by its own few milliseconds
(anti-alias filters: an 8th-order Butterworth at 200 Hz alone delays low
frequencies by about 4 ms; transducer, cabling and converter skew add to
it), and a wheel detector gives each passage's speed to about 0.1 %.  At the
second mode of a 30 m span (16 Hz) a 4 ms delay turns the phase by 0.4 rad
and a 0.1 % speed error shifts the last axle's exit by several
milliseconds: residuals of 10–40 % of a quarter-point acceleration, far
above sensor noise, that no catalogue effect should be credited with.  So,
before the gap is measured, the campaign's timing is calibrated against the
baseline model (:func:`calibrate_timing`):

* **channel delays** τ_c (|τ_c| ≤ :data:`MAX_DELAY_S`), one per channel,
  common to every passage: the measured channel is taken as the true
  response delayed by τ_c, y_c(t) ≈ ŷ_c(t − τ_c), and τ_c minimises
  Σ_passages Σ_{t ≥ 0} (y_c(t + τ) − ŷ_c(t))² (grid of
  :data:`DELAY_RESOLUTION_S`, then a parabola through the best three);
* **passage speeds**: each passage's speed factor r_k is fitted
  (Gauss–Newton on log r, derivative by a probe at +0.5 %) to the channels'
  content below 1.5·f1 — quasi-static deflection and first mode, smooth in the
  speed, so the fit has no phase-wrapping local minima — with every channel
  weighted by the gap's weights; then the campaign's geometric-mean factor is
  *removed*: only the passage-to-passage scatter about the recorded speeds is
  corrected (each deviation clipped to ±:data:`MAX_SPEED_DEVIATION`).  A common
  speed bias stays in the data for the catalogue's ``speed_error``; a delay
  of 20 ms at most cannot absorb a wheel detector late by 50 ms or more.
  The delays, though, must answer to the model applied, at the recorded mean
  speed: where the common factor is small (within ±:data:`COMMON_REFIT_BOUND`,
  as likely model error as a detector's), delays and speeds are fitted again
  with the geometric mean held at 1.  Where no catalogue effect explains what the
  records show, a last calibration may take a common factor within a wheel
  detector's bias (±:data:`DETECTOR_SPEED_BOUND`) into the speeds as well
  (``common_bound``; :func:`master.diagnosis.diagnose` says when).

The calibration is *applied* only where timing is a large part of the
baseline's misfit: when it lowers the baseline's gap² by at least
:data:`ACCEPT_GAP2_DROP` (a third: a first pass biased by an effect is
corrected by the second pass against the effects found, a refused one leaves
the search a misfit mostly of timing) and no value sits at its bound.  A large effect
(a 25 % stiffness change turns the modal phases by far more than a chain
delay) would otherwise be partly absorbed by delays and speeds at their
bounds; then the records are used as measured, and the report says why.
Applied, the measured signals are shifted by −τ_c (exact Fourier shift on a
zero-padded record) and each passage's speed becomes the refined one; the
fitted values, what they removed and the bounds hit go to the report
(``measurement_timing``).  SI units; signals positive downward.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .gap import _lowpass_mask, channel_weights, gap_of

log = logging.getLogger(__name__)

# A measurement chain's latency, not a detector error: an 8th-order Butterworth anti-alias
# filter at 0.35 × a 200 Hz sample rate delays by about 12 ms alone, a displacement
# transducer's lag and the logger's time-stamp skew add a few ms more.
MAX_DELAY_S = 0.020
DELAY_RESOLUTION_S = 0.25e-3   # delay grid (refined by a parabola)
MAX_SPEED_DEVIATION = 0.01     # per-passage speed scatter about the campaign's mean
SPEED_PROBE = 0.005            # relative speed step of the displacement fit's probe
LOCAL_PROBE = 0.0005           # log speed step of the joint refinement's derivative
SPEED_ITERATIONS = 3
TIMING_ROUNDS = 4             # joint Gauss–Newton steps per linearisation
OUTER_ROUNDS = 2              # linearisations (runs at the current speeds)
COMMON_REFIT_BOUND = 0.02     # |log common speed factor| below which the delays are refitted with it at 1
# A wheel detector's systematic speed error: a common factor within it may be taken into the
# timing (``calibrate_timing``'s ``common_bound``) where no catalogue effect explains the misfit
DETECTOR_SPEED_BOUND = 0.005
ACCEPT_GAP2_DROP = 1.0 / 3.0  # applied only where timing is a large part of the baseline's misfit
SPEED_BAND_F1 = 1.5            # the speed fit uses content below this × f1


class TimingError(ValueError):
    """Timing calibration inputs that do not fit together."""


@dataclass(frozen=True)
class TimingCalibration:
    """Fitted channel delays [s] (per channel, measured later than the model by τ_c) and
    per-passage speed factors [-] (refined / recorded speed, geometric mean 1)."""

    applied: bool
    reason: str
    channels: tuple
    delays_s: tuple
    passages: tuple
    recorded_speeds_kmh: tuple
    speed_factors: tuple
    common_speed_factor: float
    gap_before: float
    gap_after: float
    at_bound: tuple = ()
    gap_reference: float = math.nan      # the gap the drop is measured against
    gap_judged: float = math.nan         # ... and the gap after it (with the nuisance effects)
    nuisance_effects: dict = field(default_factory=dict)
    mean_speed_held: bool = False        # delays refitted with the common speed factor at 1
    common_speed_applied: float = 1.0    # common speed factor taken into the records' speeds

    def as_dict(self) -> dict:
        return {
            "method": ("channel delays (common to all passages, |delay| <= "
                       f"{MAX_DELAY_S * 1e3:g} ms) and per-passage speed scatter (geometric "
                       f"mean removed, |deviation| <= {MAX_SPEED_DEVIATION:.0%}) fitted "
                       "against the baseline model before the gap is measured"),
            "applied": bool(self.applied), "reason": self.reason,
            "delays_s": {f"{s}.{q}": float(d) for (s, q), d in zip(self.channels, self.delays_s)},
            "speed_factors": {p: float(f) for p, f in zip(self.passages, self.speed_factors)},
            "recorded_speeds_kmh": {p: float(v) for p, v in
                                    zip(self.passages, self.recorded_speeds_kmh)},
            "common_speed_factor_left_in_data": float(self.common_speed_factor),
            "baseline_gap_before": float(self.gap_before),
            "baseline_gap_after": float(self.gap_after),
            "at_bound": list(self.at_bound),
            "gap_reference": float(self.gap_before if math.isnan(self.gap_reference)
                                   else self.gap_reference),
            "gap_judged": float(self.gap_after if math.isnan(self.gap_judged)
                                else self.gap_judged),
            "nuisance_effects": dict(self.nuisance_effects),
            "mean_speed_held": bool(self.mean_speed_held),
            "common_speed_factor_applied": float(self.common_speed_applied),
        }


def _spectral(x: np.ndarray, time_step_s: float, gain) -> np.ndarray:
    """Rows x (..., n) [unit] sampled at ``time_step_s`` [s] filtered by ``gain(f)`` (f [Hz]
    of the zero-padded record; the gain may add leading axes)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    f = np.fft.rfftfreq(2 * n, time_step_s)
    return np.fft.irfft(np.fft.rfft(x, 2 * n) * gain(f), 2 * n)[..., :n]


def delayed(x: np.ndarray, delay_s, time_step_s: float) -> np.ndarray:
    """x(t − delay) for rows x (..., n) sampled at ``time_step_s`` [s] (exact Fourier shift
    of the zero-padded record; ``delay_s`` scalar or (D,) → (D, ..., n))."""
    x = np.asarray(x, dtype=float)
    d = np.asarray(delay_s, dtype=float)

    def gain(f):
        phase = np.exp(-2j * np.pi * np.multiply.outer(d, f))
        return phase.reshape(d.shape + (1,) * (x.ndim - 1) + f.shape) if d.ndim else phase
    return _spectral(x, time_step_s, gain)


def fit_delays(passages, predictions) -> np.ndarray:
    """Per-channel delay τ_c [s] of the measured signals behind ``predictions`` (list of
    (C, n) per passage), |τ_c| ≤ MAX_DELAY_S: minimiser of Σ_p Σ_{t≥0} (y_c(t+τ) − ŷ_c(t))²."""
    h = passages[0].time_step_s
    grid = np.arange(-MAX_DELAY_S, MAX_DELAY_S + 0.5 * DELAY_RESOLUTION_S, DELAY_RESOLUTION_S)
    n_c = passages[0].n_channels
    cost = np.zeros((grid.size, n_c))
    for p, y in zip(passages, predictions):
        late = p.time_s >= 0.0
        advanced = delayed(p.measured, -grid, h)            # y(t + τ): (D, C, n)
        cost += np.sum((advanced - np.asarray(y)[None])[:, :, late] ** 2, axis=2)
    out = np.empty(n_c)
    for c in range(n_c):
        k = int(np.argmin(cost[:, c]))
        if 0 < k < grid.size - 1:
            a, b, d = cost[k - 1, c], cost[k, c], cost[k + 1, c]
            curv = a - 2.0 * b + d
            step = 0.5 * (a - d) / curv if curv > 0 else 0.0
            out[c] = grid[k] + float(np.clip(step, -1.0, 1.0)) * DELAY_RESOLUTION_S
        else:
            out[c] = grid[k]
    return out


def _low_band(x: np.ndarray, time_step_s: float, edge_hz: float) -> np.ndarray:
    return _spectral(x, time_step_s, lambda f: _lowpass_mask(f, edge_hz))


def fit_speed_factor(passage, measured, predict, y0, weights, rows, edge_hz) -> tuple:
    """log speed factor [-] of one passage: Gauss–Newton on the weighted residual of the
    channels ``rows`` (below ``edge_hz`` [Hz] when given).

    ``predict(log_factor)`` → (C, n) prediction; ``y0`` its value at 0.  Returns
    (log factor, prediction there).
    """
    h = passage.time_step_s
    late = passage.time_s >= 0.0
    w = np.sqrt(np.asarray(weights, dtype=float))[rows, None]

    def band(x):
        x = np.asarray(x)[rows]
        return x if edge_hz is None else _low_band(x, h, edge_hz)

    target = band(measured)
    probe = math.log1p(SPEED_PROBE)
    derivative = (np.asarray(predict(probe)) - y0) / probe
    d_band = (w * band(derivative))[:, late].ravel()
    denominator = float(d_band @ d_band)
    if not denominator > 0:
        return 0.0, y0
    s, y = 0.0, y0
    for _ in range(SPEED_ITERATIONS):
        r_band = (w * (target - band(y)))[:, late].ravel()
        s_new = float(np.clip(s + float(d_band @ r_band) / denominator, -0.15, 0.15))
        if abs(s_new - s) < 1e-6:
            break
        s = s_new
        y = np.asarray(predict(s))
    return s, y


def calibrate_timing(passages, setup, simulate, f1_hz: float, nuisances=None,
                     hold_small_common: bool = True, common_bound: float | None = None
                     ) -> tuple:
    """(passages with refined timing, :class:`TimingCalibration`) of ``passages`` under the
    baseline ``setup``; ``simulate(setup, passage)`` → (C, n) prediction.

    Order: each passage's full speed factor (the displacement channels where there are
    any — the quasi-static deflection is smooth in the speed —, else every channel below
    1.5·f1); the channel delays against the predictions at those speeds (so a common speed
    bias does not leak into the delays); then the common factor is removed from the speeds.
    Where that common factor is within ±:data:`COMMON_REFIT_BOUND` (in log) — as likely a
    model error as a wheel detector's —, delays and speeds are fitted again with the
    speeds' geometric mean held at the recorded one, so the delays answer to the model
    that is applied (``mean_speed_held``); a larger one is a speed error the catalogue must
    see and the first fit stands.  ``hold_small_common`` False: the first fit stands
    whatever the common factor — for a ``setup`` that has ``speed_error`` applied, whose
    ratio a small common factor refines: held at 1, the delays would absorb it and the
    ratio, fitted again on the refined records, would keep its bias (independent field,
    a speed error of 0.9399: 0.9389 with a common factor of 1.0010 left to the delays);
    the acceptance rule then judges the model at the common factor too (the ratio's refit
    takes it), while the records keep it.

    ``common_bound`` (a relative bound, e.g. :data:`DETECTOR_SPEED_BOUND`): the common factor
    is taken into the refined speeds too (the wheel detector's own bias) where
    |log common| ≤ ``common_bound``, and the first fit stands (no mean-held refit); a larger
    one puts the calibration at a bound (not applied).  For records whose misfit no effect
    explains: with the speeds' mean held at the recorded one, a detector's bias of 0.1 %
    leaves residuals of 15–30 % in a 30 m span's second mode, which the delays cannot absorb
    (independent field10, a campaign without any effect).

    ``nuisances`` (optional, :class:`master.diagnosis.timing_nuisances.EffectNuisances`):
    effects linearised about ``setup`` — ``names`` and ``columns(passage, prediction)`` →
    (C, n, E),
    the prediction's change per unit of each — fitted beside the timing with
    coefficients common to every passage and then dropped: the delays are those of a
    model that could also have these effects, so an effect in the records is not
    absorbed by them.  The acceptance rule then measures the timing's drop of gap²
    against the baseline plus those effects fitted without timing.
    """
    if not passages:
        raise TimingError("timing calibration needs at least one passage")
    weights = channel_weights(passages)
    kinds = [q for _, q in passages[0].channels]
    rows = [c for c, q in enumerate(kinds) if q == "displacement"]
    edge = None if rows else SPEED_BAND_F1 * f1_hz
    rows = rows or list(range(len(kinds)))
    y0 = [np.asarray(simulate(setup, p)) for p in passages]
    gap_before = float(gap_of(passages, y0))
    cols = ([np.asarray(nuisances.columns(p, y), dtype=float) for p, y in zip(passages, y0)]
            if nuisances is not None and nuisances.names else None)
    coef = np.zeros(0 if cols is None else cols[0].shape[2])
    gap_reference = gap_before
    if cols is not None:       # the effects alone, at the records' own timing
        coef = _effect_coefficients(passages, [p.measured - y for p, y in zip(passages, y0)],
                                    cols, weights)
        gap_reference = float(gap_of(passages, [y + _effects(cols, k, coef)
                                                for k, y in enumerate(y0)]))
    logs, predictors, runs = [], [], []
    for k, (p, y) in enumerate(zip(passages, y0)):
        def predict(s, p=p):
            return simulate(setup, replace(p, speed_kmh=p.speed_kmh * math.exp(s)))
        s, ys = fit_speed_factor(p, p.measured - _effects(cols, k, coef), predict, y, weights,
                                 rows, edge)
        logs.append(s)
        predictors.append(predict)
        runs.append(np.asarray(ys))
    logs = np.asarray(logs, dtype=float)
    coef_alone = coef
    logs, delays, coef, fitted, derivatives = _refine(passages, predictors, weights, cols,
                                                      logs, coef_alone, runs, zero_mean=False)
    common = float(np.mean(logs))
    refitted = common_bound is None and hold_small_common and abs(common) <= COMMON_REFIT_BOUND
    if refitted:
        # the common factor is removed from the model applied, and one this small is as
        # likely model error as a speed error: the delays fitted beside it would answer
        # to a model that is not used (independent field, an entry step and a payload:
        # a common −0.8 % pushed three delays to −20 ms), so they are fitted again with
        # the speeds' geometric mean held at the recorded one
        logs, delays, coef, fitted, derivatives = _refine(
            passages, predictors, weights, cols, logs - common, coef_alone, None,
            zero_mean=True)
    left_in_data = common
    common = float(np.mean(logs))
    deviation = np.clip(logs - common, -MAX_SPEED_DEVIATION, MAX_SPEED_DEVIATION)
    at_bound = [f"speed of {p.id}" for p, d in zip(passages, logs - common)
                if abs(d) > MAX_SPEED_DEVIATION]
    at_bound += [f"delay of {s}.{q}" for (s, q), d in zip(passages[0].channels, delays)
                 if abs(d) >= MAX_DELAY_S - 0.5 * DELAY_RESOLUTION_S]
    taken = 0.0
    if common_bound is not None:
        if abs(common) <= math.log1p(common_bound):
            taken = common
        else:
            at_bound.append(f"common speed factor {math.exp(common):.5g} (beyond "
                            f"±{common_bound:.2%})")
    refined = [replace(p, measured=_advance(p, delays),
                       speed_kmh=p.speed_kmh * math.exp(d + taken))
               for p, d in zip(passages, deviation)]
    # the baseline at the refined speeds, linear in the small deviation (report only)
    # (with the effects fitted beside the timing: the acceptance rule's; without: the
    # baseline's, what the search starts from)
    # on top of a speed_error (not hold_small_common) the common factor left in the records
    # is the ratio's to take when it is fitted again: judged as taken, not as a misfit
    judged = deviation if hold_small_common and common_bound is None else deviation + common
    at_refined = [y + (d - s) * dy for y, d, s, dy in zip(fitted, judged, logs, derivatives)]
    gap_judged = float(gap_of(refined, at_refined))
    gap_after = gap_judged if cols is None else \
        float(gap_of(refined, [y - c @ coef for y, c in zip(at_refined, cols)]))
    applied = not at_bound and gap_judged ** 2 <= (1.0 - ACCEPT_GAP2_DROP) * gap_reference ** 2
    model = "the baseline's" if cols is None else \
        f"the baseline's (with {', '.join(nuisances.names)} fitted beside it)"
    drop = 1 - (gap_judged / gap_reference) ** 2 if gap_reference > 0 else 0.0
    if applied:
        reason = (f"applied: {model} gap² falls by {drop:.0%} "
                  f"(≥ {ACCEPT_GAP2_DROP:.0%}), no value at its bound")
    else:
        reason = ("not applied: " + (f"values at their bounds ({', '.join(at_bound)})"
                                     if at_bound else
                                     f"{model} gap² falls by only {drop:.0%} (< "
                                     f"{ACCEPT_GAP2_DROP:.0%})")
                  + ": timing is not a large part of the misfit, the records are used as measured")
        refined = list(passages)
        taken = 0.0
    calibration = TimingCalibration(
        applied=applied, reason=reason,
        channels=tuple(passages[0].channels), delays_s=tuple(float(d) for d in delays),
        passages=tuple(p.id for p in passages),
        recorded_speeds_kmh=tuple(float(p.speed_kmh) for p in passages),
        speed_factors=tuple(float(math.exp(d)) for d in deviation),
        common_speed_factor=float(math.exp(left_in_data - taken)), gap_before=gap_before,
        gap_after=gap_after, at_bound=tuple(at_bound),
        gap_reference=gap_reference, gap_judged=gap_judged,
        nuisance_effects=({} if cols is None else
                          {n: float(c) for n, c in zip(nuisances.names, coef)}),
        mean_speed_held=refitted, common_speed_applied=float(math.exp(taken)))
    log.info("timing calibration %s", reason)
    return refined, calibration


def _effects(cols, k: int, coef: np.ndarray):
    """Passage ``k``'s prediction change (C, n) by the effects fitted beside the timing
    (0 without any)."""
    return 0.0 if cols is None else cols[k] @ coef


def _refine(passages, predictors, weights, cols, logs, coef, runs, zero_mean: bool) -> tuple:
    """The joint Gauss–Newton refinement of delays, log speed factors ``logs`` and effect
    coefficients ``coef`` (delays from the grid first); ``runs``: the predictions at
    ``logs`` without effects where they are at hand (the speed fit's own), else None;
    ``zero_mean``: the log speed factors' mean is held.  Returns (logs, delays, coef,
    predictions with the effects, their speed derivatives)."""
    delays = None
    # a channel delay looks like a speed change to the speed fit (and the reverse): refine
    # both together, Gauss–Newton on every channel, linear in the speed about runs at the
    # current speeds (re-run after each round: the acceleration's phase turns fast with the
    # speed), the delays through the aligned signals' time derivative
    for outer in range(OUTER_ROUNDS):
        if outer or runs is None:
            runs = [np.asarray(predict(s)) for predict, s in zip(predictors, logs)]
        derivatives = [(np.asarray(predict(s + LOCAL_PROBE)) - y) / LOCAL_PROBE
                       for predict, s, y in zip(predictors, logs, runs)]
        fitted = [y + _effects(cols, k, coef) for k, y in enumerate(runs)]
        if delays is None:
            delays = fit_delays(passages, fitted)
        for _ in range(TIMING_ROUNDS):
            d_logs, d_delays, d_coef = _joint_step(passages, delays, fitted, derivatives,
                                                   weights, cols, zero_mean)
            logs = np.clip(logs + d_logs, -0.15, 0.15)
            delays = np.clip(delays + d_delays, -MAX_DELAY_S, MAX_DELAY_S)
            coef = coef + d_coef
            fitted = [y + d * dy + _effects(cols, k, d_coef)
                      for k, (y, d, dy) in enumerate(zip(fitted, d_logs, derivatives))]
    return logs, delays, coef, fitted, derivatives


def _effect_coefficients(passages, residuals, cols, weights) -> np.ndarray:
    """Least-squares coefficients (E,) of the effect columns ``cols`` ((C, n, E) per
    passage) on ``residuals`` ((C, n) per passage), gap-weighted, samples t ≥ 0."""
    w = np.sqrt(np.asarray(weights, dtype=float))[:, None, None]
    X = np.concatenate([(w * c)[:, p.time_s >= 0.0].reshape(-1, c.shape[2])
                        for p, c in zip(passages, cols)])
    r = np.concatenate([(w[:, :, 0] * e)[:, p.time_s >= 0.0].ravel()
                        for p, e in zip(passages, residuals)])
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    return coef


def _joint_step(passages, delays, fitted, derivatives, weights, cols=None,
                zero_mean: bool = False) -> tuple:
    """One Gauss–Newton step (Δ log speed factor per passage, Δ delay per channel [s],
    Δ effect coefficients) of Σ_k Σ_c w_c Σ_{t≥0} (y_kc(t + τ_c) − ŷ_kc(t))², ŷ_k linear in
    its log speed factor and in the effect coefficients (columns ``cols``, (C, n, E) per
    passage, common to every passage; None: no effects); ``zero_mean``: the step of the
    log speed factors sums to zero (their mean is held)."""
    n_k, n_c = len(passages), passages[0].n_channels
    n_e = 0 if cols is None else cols[0].shape[2]
    w = np.sqrt(np.asarray(weights, dtype=float))[:, None]
    blocks_j, blocks_r = [], []
    for k, p in enumerate(passages):
        late = p.time_s >= 0.0
        aligned = _advance(p, delays)
        rate = _time_derivative(aligned, p.time_step_s)
        r = (w * (aligned - fitted[k]))[:, late]              # (C, m)
        m = r.shape[1]
        j = np.zeros((n_c, m, n_k + n_c + n_e))
        j[:, :, k] = (w * derivatives[k])[:, late]             # ∂ŷ/∂s_k (enters with −)
        for c in range(n_c):
            j[c, :, n_k + c] = -(w[c] * rate[c])[late]          # ∂(−y(t+τ))/∂τ_c
        if n_e:
            j[:, :, n_k + n_c:] = (w[:, :, None] * cols[k])[:, late]
        blocks_j.append(j.reshape(n_c * m, -1))
        blocks_r.append(r.ravel())
    jac = np.vstack(blocks_j)
    res = np.concatenate(blocks_r)
    if zero_mean and n_k > 1:
        # Δs = P·u with P an orthonormal basis of the zero-sum vectors
        P = np.linalg.svd(np.eye(n_k) - 1.0 / n_k)[0][:, :n_k - 1]
        u, *_ = np.linalg.lstsq(np.hstack([jac[:, :n_k] @ P, jac[:, n_k:]]), res, rcond=None)
        step = np.concatenate([P @ u[:n_k - 1], u[n_k - 1:]])
    elif zero_mean:
        u, *_ = np.linalg.lstsq(jac[:, 1:], res, rcond=None)
        step = np.concatenate([[0.0], u])
    else:
        step, *_ = np.linalg.lstsq(jac, res, rcond=None)
    return step[:n_k], step[n_k:n_k + n_c], step[n_k + n_c:]


def _time_derivative(x: np.ndarray, time_step_s: float) -> np.ndarray:
    """dx/dt of rows x (..., n) [unit/s] (spectral, on the zero-padded record)."""
    return _spectral(x, time_step_s, lambda f: 2j * np.pi * f)


def _advance(passage, delays_s: np.ndarray) -> np.ndarray:
    """The passage's measured channels advanced by their delays: y_c(t + τ_c)."""
    d = np.asarray(delays_s, dtype=float)[:, None]
    return _spectral(passage.measured, passage.time_step_s,
                     lambda f: np.exp(2j * np.pi * d * f))

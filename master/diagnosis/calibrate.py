"""What every candidate's calibration shares: the objective, the fit record, the scalar fit.

The objective is the gap² of :mod:`.gap` over the calibration passages,
written as a weighted residual vector (every channel of every sensor, weight
√w_c — the gap's noise-aware channel weights —, samples t ≥ 0), so that
every fit is a least-squares problem (:class:`Objective`).  Each effect
fits itself (``Effect.fit`` in :mod:`.effects`; the structure each one
exploits — linear response columns, impact combs, the identified rail — is
described there); this module holds what they share:

* :class:`Objective` — residual vectors and multi-column responses
  (:mod:`.sensitivity`) of the calibration passages;
* :class:`CandidateFit` — what a fit returns; :class:`NotApplicable` — the
  candidate cannot be tried on this campaign;
* :func:`fit_scalar` — one bounded parameter (log scale where the range spans
  decades): a secant Gauss–Newton iteration on the residual vector from the
  model's own value, a second start at the optimum of the displacement
  residual alone (smooth in the parameter: it avoids the local minima that
  the acceleration's phase creates), then probes at up to three more points
  of the range (multi-start: those not near the start or the optimum) and a
  restart from any that does better;
* :func:`impact_envelope` and :func:`comb_peaks` — the impact envelope of the
  baseline residual and peak picking, for effects whose impacts recur at
  times the geometry sets (rail joint, wheel flat);
* :func:`require_rail_contact` — rail-level effects need a load model with a
  wheel–rail contact;
* :func:`sandwich_covariance` and :func:`unit_interval` — the 90 % intervals
  of the calibrated parameters (``CandidateFit.intervals``): the
  Gauss–Newton sandwich A⁻¹·B·A⁻¹ of the weighted objective, A = JᵀJ, with
  B the variance of Jᵀ·e under a noise whose spectrum is the fitted
  residual's own (smoothed periodogram, never below the sensor noise): the
  misfit the model leaves — model error as well as noise — widens the
  interval, in the frequency bands where the parameter acts;
  :func:`group_jackknife_covariance` — the delete-one-segment (passage ×
  channel) jackknife of the linearised fit, which grows where passages or
  sensors disagree about the parameter (model error that differs between
  them); :func:`gain_covariance` — what the channels' gain uncertainty
  (:data:`GAIN_UNCERTAINTY`, common to a channel's passages, so no average over
  passages shrinks it) does to the fitted values; :func:`interval_covariance`
  takes, per parameter, the larger of the first two (the jackknife scaled by
  Student's t), adds the third, and is what the fits use.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import t as student_t

from .gap import _filter_gain, channel_weights, split_bands
from .model_setup import ModelSetup
from .models import simulate, simulate_columns

log = logging.getLogger(__name__)

UNIT_M = 1.0e-3                # columns are computed for 1 mm inputs
INTERVAL_Z = 1.6449            # two-sided 90 % of a normal distribution
SPECTRUM_SMOOTHING_HZ = 0.5    # half-width of the residual periodogram's moving average
JACKKNIFE_MAX_LEVERAGE = 0.9   # a group holding more of a parameter's information is not checked
JACKKNIFE_MIN_LEVERAGE = 0.01  # a group holding less of every parameter's is not a group
# Relative standard uncertainty of a sensor channel's sensitivity (gain): a transducer
# calibrated against a reference is known to about 1 % (k = 1) in the band of a span's
# first modes; its cable, conditioning and logger add their own tolerance.
GAIN_UNCERTAINTY = 0.01


class NotApplicable(Exception):
    """The candidate cannot be tried on this campaign (e.g. no richer load model)."""


@dataclass
class CandidateFit:
    """A calibrated candidate: reported parameters, nuisance values, the calibrated setup.

    ``intervals``: 90 % interval (low, high) per calibrated continuous
    parameter, in its unit (:func:`sandwich_covariance`).
    """

    effect: str
    parameters: dict
    setup: ModelSetup
    calibration_gap: float
    simulations: int
    nuisance: dict = field(default_factory=dict)
    notes: str = ""
    intervals: dict = field(default_factory=dict)


class Objective:
    """Weighted residual vectors of the calibration passages (‖·‖² = gap²).

    Vectors run passage by passage, channel by channel (the passages' (C, n)
    order), over the samples t ≥ 0; ``sw`` are the square roots of the gap's
    channel weights (:func:`.gap.channel_weights` of these passages).
    """

    def __init__(self, ctx, indices, weights=None):
        self.ctx = ctx
        self.passages = [ctx.passages[i] for i in indices]
        self.sw = (np.sqrt(channel_weights(self.passages)) if weights is None
                   else np.asarray(weights))
        self.masks = [p.time_s >= 0.0 for p in self.passages]
        self.simulations = 0

    def single(self, passage) -> "Objective":
        """The objective of one of the passages, with this objective's channel weights."""
        return Objective(self.ctx, [passage.index], self.sw)

    def vec(self, signals) -> np.ndarray:
        return np.concatenate([(self.sw[:, None] * s[:, m]).ravel()
                               for s, m in zip(signals, self.masks)])

    def cols(self, columns) -> np.ndarray:
        return np.concatenate([(self.sw[:, None, None] * c[:, m, :]).reshape(-1, c.shape[2])
                               for c, m in zip(columns, self.masks)], axis=0)

    def channel_rows(self, channel) -> np.ndarray:
        """Boolean mask of the entries of :meth:`vec` that belong to ``channel``: a channel
        index, or a quantity (``"displacement"``, ``"acceleration"``: all its channels)."""
        out = []
        for p, m in zip(self.passages, self.masks):
            if isinstance(channel, str):
                sel = np.array([k == channel for k in p.kinds])
            else:
                sel = np.arange(p.n_channels) == channel
            out.append(np.repeat(sel, int(m.sum())))
        return np.concatenate(out)

    def segments(self):
        """(passage, channel index, slice of :meth:`vec`) of every passage's channel."""
        out, at = [], 0
        for p, m in zip(self.passages, self.masks):
            n = int(m.sum())
            for c in range(p.n_channels):
                out.append((p, c, slice(at, at + n)))
                at += n
        return out

    def measured(self) -> np.ndarray:
        return self.vec([p.measured for p in self.passages])

    def baseline_residual(self) -> np.ndarray:
        return self.measured() - self.vec([self.ctx.baseline[p.index] for p in self.passages])

    def residual(self, setup: ModelSetup) -> np.ndarray:
        self.simulations += len(self.passages)
        return self.measured() - self.vec([simulate(setup, p) for p in self.passages])

    def predictions(self, setup: ModelSetup) -> list:
        """(C, n) predictions of ``setup`` for every passage of this objective."""
        self.simulations += len(self.passages)
        return [simulate(setup, p) for p in self.passages]

    def columns(self, setup: ModelSetup, inputs_for) -> list:
        """Filtered column responses per passage; ``inputs_for(passage)`` gives the inputs."""
        out = []
        for p in self.passages:
            inputs = inputs_for(p)
            self.simulations += 1
            out.append(simulate_columns(setup, p, inputs))
        return out


def require_rail_contact(ctx) -> None:
    """Rail-level effects act through the wheel–rail contact: moving forces have none."""
    if ctx.setup.model == "mf":
        raise NotApplicable("the baseline load model 'mf' (moving forces) does not feel the "
                            "rail level")


def impact_envelope(ctx, p) -> np.ndarray:
    """Energy envelope of the baseline residual acceleration above 1.4·f1 (~20 ms smoothing),
    summed over the acceleration channels, each relative to its noise variance (so a precise
    sensor counts more); the displacement channels where no sensor records acceleration."""
    kinds = p.kinds
    rows = [c for c, k in enumerate(kinds) if k == "acceleration"] or list(range(len(kinds)))
    resid = p.measured[rows] - ctx.baseline[p.index][rows]
    parts = split_bands(resid, p.time_step_s, ctx.bands)        # (R, n_b, n)
    high = parts[:, [k for k, b in enumerate(ctx.bands) if b.low_hz >= 1.4 * ctx.f1_hz]].sum(axis=1)
    scale = np.array([max(p.noise.channel(c).psd_level, 1e-300) for c in rows])
    energy = (high ** 2 / scale[:, None]).sum(axis=0)
    width = max(1, int(round(0.02 / p.time_step_s)))
    return np.convolve(energy, np.ones(width) / width, mode="same")


def comb_peaks(x: np.ndarray, score: np.ndarray, count: int, separation_m: float) -> list:
    """The ``count`` highest points of ``score`` over ``x``, at least ``separation_m`` apart."""
    order = np.argsort(score)[::-1]
    peaks = []
    for k in order:
        if all(abs(x[k] - q) >= separation_m for q in peaks):
            peaks.append(float(x[k]))
        if len(peaks) == count:
            break
    return peaks


# -- one bounded scalar ------------------------------------------------------------------
def fit_scalar(ctx, effect, model_value: float, max_iter: int = 8, probes=(0.2, 0.5, 0.8)
               ) -> CandidateFit:
    """Bounded fit of ``effect``'s one parameter, from the model's own value ``model_value``,
    by a secant Gauss–Newton iteration with probes."""
    spec = effect.parameters[0]
    name = spec.name
    obj = Objective(ctx, ctx.calibration)
    cache: dict[float, tuple[float, np.ndarray]] = {}

    def ev(s):
        s = float(np.clip(s, 0.0, 1.0))
        key = round(s, 6)
        if key not in cache:
            setup = effect.apply(ctx.setup, {name: spec.from_unit(s)})
            e = obj.residual(setup)
            cache[key] = (float(e @ e), e)
        return key, cache[key]

    rows_disp = obj.channel_rows("displacement")

    def descend(s_start, rows=None):
        """Secant Gauss–Newton from ``s_start`` on the residual (or its ``rows``)."""
        sel = (lambda e: e) if rows is None else (lambda e: e[rows])
        J_of = lambda e: float(sel(e) @ sel(e))
        s_a, (_, e_a) = ev(s_start)
        J_a = J_of(e_a)
        ds = 0.04 if s_a + 0.04 <= 1.0 else -0.04
        s_b, (_, e_b) = ev(s_a + ds)
        J_b = J_of(e_b)
        for _ in range(max_iter):
            if J_b < J_a:
                s_a, J_a, e_a, s_b, J_b, e_b = s_b, J_b, e_b, s_a, J_a, e_a
            jac = (sel(e_b) - sel(e_a)) / (s_b - s_a)
            jj = float(jac @ jac)
            if jj <= 0:
                break
            step = float(np.clip(-float(sel(e_a) @ jac) / jj, -0.35, 0.35))
            s_new = float(np.clip(s_a + step, 0.0, 1.0))
            if abs(s_new - s_a) < 1e-3:
                break
            s_new, (_, e_new) = ev(s_new)
            J_new = J_of(e_new)
            if J_new >= J_a:
                s_half, (_, e_half) = ev(0.5 * (s_new + s_a))
                if J_of(e_half) < J_new:
                    s_new, J_new, e_new = s_half, J_of(e_half), e_half
            s_b, J_b, e_b = s_new, J_new, e_new
        s_end = s_a if J_a <= J_b else s_b
        return s_end, cache[round(s_end, 6)][0]

    start = spec.to_unit(model_value)
    s_best, J_best = descend(start)
    # the displacement alone is a smooth function of most parameters (quasi-static
    # response): its optimum is a start that avoids the acceleration's phase minima
    s_disp = s_best
    if rows_disp.any():
        s_disp, _ = descend(start, rows_disp)
    if abs(s_disp - s_best) >= 0.01:
        s_new, J_new = descend(s_disp)
        if J_new < J_best:
            s_best, J_best = s_new, J_new
    for s in probes:
        if abs(s - s_best) < 0.15 or abs(s - start) < 0.15:
            continue
        _, (J_p, _) = ev(s)
        if J_p < J_best:
            s_new, J_new = descend(s)
            if J_new < J_best:
                s_best, J_best = s_new, J_new
    value = spec.from_unit(s_best)
    params = {name: value}
    # interval: the secant slope to the nearest value tried (or one more value)
    e_best = cache[round(s_best, 6)][1]
    near = [k for k in cache if 0.002 <= abs(k - s_best) <= 0.05]
    if near:
        s_1 = min(near, key=lambda k: abs(k - s_best))
    else:
        s_1, _ = ev(s_best + (0.01 if s_best <= 0.99 else -0.01))
    jac = -(cache[round(s_1, 6)][1] - e_best) / (s_1 - s_best)
    cov = interval_covariance(obj, jac[:, None], e_best)
    intervals = {name: unit_interval(spec, s_best, math.sqrt(max(cov[0, 0], 0.0)))}
    return CandidateFit(effect.id, params, effect.apply(ctx.setup, params),
                        math.sqrt(J_best), obj.simulations,
                        notes=f"{len(cache)} parameter values tried", intervals=intervals)


# -- intervals ------------------------------------------------------------------------------
def _smooth(x: np.ndarray, half: int) -> np.ndarray:
    """Moving average of ``x`` over ±``half`` bins (edges: the bins inside)."""
    if half <= 0:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def sandwich_covariance(obj: Objective, jacobian: np.ndarray, residual: np.ndarray,
                        ridge: np.ndarray | None = None) -> np.ndarray:
    """Covariance (P, P) of parameters fitted by least squares on ``obj``'s weighted vectors.

    ``jacobian`` (m, P): derivative of the weighted *prediction* vector with
    respect to the parameters (in the fit's own coordinates); ``residual``
    (m,): the weighted residual at the optimum; ``ridge``: a (P, P) penalty
    added to JᵀJ where the fit used one.  Cov = A⁻¹·B·A⁻¹ with A = JᵀJ
    (+ ridge) and B = Var(Jᵀ·n) for a noise n whose spectrum per passage and
    channel is the fitted residual's own (its periodogram averaged over
    ±:data:`SPECTRUM_SMOOTHING_HZ`, never below the sensor noise after the
    analysis filter): B = Σ_segments (1/N)·Σ_k Ŝ_k·Re(G_kᴴ·G_k), G the DFT of
    the Jacobian's segment (zero-padded to N ≥ 2·length).
    """
    J = np.asarray(jacobian, dtype=float)
    e = np.asarray(residual, dtype=float)
    P = J.shape[1]
    A = J.T @ J + (0.0 if ridge is None else ridge)
    B = np.zeros((P, P))
    for p, c, sl in obj.segments():
        e_s, J_s = e[sl], J[sl]
        L = e_s.size
        if L == 0:
            continue
        nfft = int(2 ** np.ceil(np.log2(2 * L)))
        E = np.fft.rfft(e_s, nfft)
        G = np.fft.rfft(J_s, nfft, axis=0)                  # (n_f, P)
        df = 1.0 / (nfft * p.time_step_s)
        S_k = _smooth(np.abs(E) ** 2 / L, int(round(SPECTRUM_SMOOTHING_HZ / df)))
        f_k = np.fft.rfftfreq(nfft, p.time_step_s)
        f_g, gain = _filter_gain(p.time_step_s, obj.ctx.lowpass_hz)
        sigma2 = obj.sw[c] ** 2 * p.noise.channel(c).psd_level * 0.5 / p.time_step_s
        S_k = np.maximum(S_k, sigma2 * np.interp(f_k, f_g, gain))
        mult = np.full(f_k.size, 2.0)                       # one-sided sum of a real DFT
        mult[0] = 1.0
        if nfft % 2 == 0:
            mult[-1] = 1.0
        B += ((G.conj() * (mult * S_k)[:, None]).T @ G).real / nfft
    Ainv = np.linalg.pinv(A)
    return Ainv @ B @ Ainv


def group_jackknife_covariance(obj: Objective, jacobian: np.ndarray, residual: np.ndarray,
                               ridge: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """(Cov (P, P), groups used) of the delete-one-group jackknife of the linearised fit.

    Groups are ``obj``'s segments (one passage's channel each).  Without group g the
    Gauss–Newton step from the optimum is Δ_g = (A − A_g)⁻¹·(b − b_g) − A⁻¹·b, A = JᵀJ
    (+ ridge), b = Jᵀe; Cov = (G − 1)/G·Σ (Δ_g − Δ̄)(Δ_g − Δ̄)ᵀ.  Where the model is
    right, the groups agree to within their noise and this is the noise covariance again;
    where it is wrong in a way that differs between passages or sensors (a damping law
    whose modes are not the field's, a dip whose shape is not the model's), the groups
    disagree and this is larger than the sandwich.  A group that holds more than
    :data:`JACKKNIFE_MAX_LEVERAGE` of a parameter's information cannot be checked against
    the others and is left out, and so is one that holds less than
    :data:`JACKKNIFE_MIN_LEVERAGE` of every parameter's (a displacement channel for a
    joint's depth: it would count as a group that agrees); with fewer than three groups
    left the result is (zeros, 0).
    """
    J = np.asarray(jacobian, dtype=float)
    e = np.asarray(residual, dtype=float)
    P = J.shape[1]
    A = J.T @ J + (0.0 if ridge is None else ridge)
    b = J.T @ e
    diag = np.maximum(np.diag(A), 1e-300)
    parts = []
    for _, _, sl in obj.segments():
        J_g, e_g = J[sl], e[sl]
        A_g = J_g.T @ J_g
        leverage = np.diag(A_g) / diag
        if e_g.size == 0 or np.max(leverage) > JACKKNIFE_MAX_LEVERAGE \
                or np.max(leverage) < JACKKNIFE_MIN_LEVERAGE:
            continue
        parts.append((A_g, J_g.T @ e_g))
    G = len(parts)
    if G < 3:
        return np.zeros((P, P)), 0
    step = np.linalg.pinv(A) @ b
    deltas = np.array([np.linalg.pinv(A - A_g) @ (b - b_g) - step for A_g, b_g in parts])
    dev = deltas - deltas.mean(axis=0)
    return (G - 1) / G * dev.T @ dev, G


def interval_covariance(obj: Objective, jacobian: np.ndarray, residual: np.ndarray,
                        ridge: np.ndarray | None = None) -> np.ndarray:
    """The covariance (P, P) the 90 % intervals are drawn from (± :data:`INTERVAL_Z`·σ).

    Each parameter's variance is the larger of the sandwich's
    (:func:`sandwich_covariance`: noise and the residual's own spectrum) and the
    group jackknife's (:func:`group_jackknife_covariance`: disagreement between
    passages and channels), the latter scaled by (t/z)² with t Student's 95 % quantile
    at G − 1 degrees of freedom (G groups estimate it); the sandwich's correlations are
    kept (its rows and columns are scaled).  The gain uncertainty's covariance
    (:func:`gain_covariance`) is added: an error common to all of a channel's passages,
    which neither of the two sees.
    """
    gains = gain_covariance(obj, jacobian, residual, ridge)
    cov = sandwich_covariance(obj, jacobian, residual, ridge)
    jack, G = group_jackknife_covariance(obj, jacobian, residual, ridge)
    if G == 0:
        return cov + gains
    t = float(student_t.ppf(0.95, G - 1))
    want = np.diag(jack) * (t / INTERVAL_Z) ** 2
    have = np.diag(cov)
    scale = np.ones_like(have)
    pos = have > 0
    scale[pos] = np.sqrt(np.maximum(1.0, want[pos] / have[pos]))
    out = cov * scale[:, None] * scale[None, :]
    idx = np.flatnonzero(~pos)
    out[idx, idx] = want[idx]
    return out + gains


def gain_covariance(obj: Objective, jacobian: np.ndarray, residual: np.ndarray,
                    ridge: np.ndarray | None = None,
                    uncertainty: float = GAIN_UNCERTAINTY) -> np.ndarray:
    """Covariance (P, P) of the fitted parameters from each channel's gain uncertainty.

    A channel (one sensor's displacement or acceleration) whose gain is 1 + ε_c
    scales its records in every passage alike: to first order the residual moves by
    ε_c·ŷ_c (ŷ the weighted prediction at the optimum, = measured − ``residual``, on
    that channel's rows of every passage) and the fit by A⁻¹·Jᵀ·ε_c·ŷ_c, A = JᵀJ
    (+ ``ridge``), ``jacobian`` J (m, P) the derivative of the weighted prediction.
    With independent ε_c of standard deviation ``uncertainty``:
    Cov = uncertainty²·Σ_c d_c·d_cᵀ, d_c = A⁻¹·Jᵀ·ŷ_c.  A damping ratio fitted to
    resonant amplitudes or a payload fitted to a static deflection moves almost one
    for one with such a gain; a rail joint's place does not.
    """
    J = np.asarray(jacobian, dtype=float)
    P = J.shape[1]
    if uncertainty == 0.0:
        return np.zeros((P, P))
    if not (math.isfinite(uncertainty) and uncertainty > 0.0):
        raise ValueError(f"gain uncertainty {uncertainty!r} must be a finite number >= 0")
    predicted = obj.measured() - np.asarray(residual, dtype=float)
    A = J.T @ J + (0.0 if ridge is None else ridge)
    by_channel: dict = {}
    for p, c, sl in obj.segments():
        by_channel.setdefault(p.channels[c], []).append(sl)
    Ainv = np.linalg.pinv(A)
    out = np.zeros((P, P))
    for slices in by_channel.values():
        b = sum(J[sl].T @ predicted[sl] for sl in slices)
        d = Ainv @ b
        out += np.outer(d, d)
    return uncertainty ** 2 * out


def unit_interval(spec, s: float, sigma_s: float) -> tuple[float, float]:
    """90 % interval [unit] of a parameter fitted at ``s`` on its unit scale
    (:meth:`ParameterRange.to_unit`) with standard deviation ``sigma_s`` there, clipped to
    the range."""
    return (float(spec.from_unit(s - INTERVAL_Z * sigma_s)),
            float(spec.from_unit(s + INTERVAL_Z * sigma_s)))


def value_interval(spec, value: float, sigma: float) -> tuple[float, float]:
    """90 % interval [unit] of a parameter fitted at ``value`` with standard deviation
    ``sigma`` [unit], clipped to its range."""
    lo, hi = value - INTERVAL_Z * sigma, value + INTERVAL_Z * sigma
    return (float(min(max(lo, spec.low), spec.high)), float(max(min(hi, spec.high), spec.low)))

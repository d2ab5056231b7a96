"""The gap between measurement and model, and where it lies.

Gap measure (documented in ``METHOD.md``).  For a set P of passages, with
e_c = y_c − ŷ_c the residual of channel c (every channel of every sensor,
:attr:`~.signals.PreparedPassage.channels`) after the common filtering of
:mod:`.signals`, summed over the samples from the first axle's arrival on
(t ≥ 0)::

    E_c = Σ_P Σ_t e_c(t)²,   S_c = Σ_P Σ_t y_c(t)²,   N_c = expected noise energy
    ν_c = N_c / S_c,   π_c ∝ 1 / max(ε², ν_c)  (Σ_c π_c = 1),   w_c = π_c / S_c
    gap = √(Σ_c w_c·E_c) = √(Σ_c π_c·E_c/S_c)

i.e. the root of the weighted mean over the channels of the residual energy
relative to the measured energy: 0 for a perfect match, ≈ 1 when the model
explains nothing, dimensionless and comparable between campaigns.  The
weight π_c of a channel falls with its relative noise ν_c (a noisy channel
counts less), but only once ν_c exceeds ε² (ε = :data:`MODEL_ERROR_REL`, the
relative accuracy a model can be expected to reach): a sensor more precise
than the model counts no more than the model deserves.  Where every channel
is that precise, every channel counts equally — for a version-1 campaign
(two channels) this is the gap √(½·Σ_c E_c/S_c) of version 1, exactly.

Breakdown: the residual is split into complementary frequency bands (smooth
FFT masks that sum to one) and the samples into time windows; cell
(c, window, band) holds w_c·E_c,w,b, so the cells of t ≥ 0 add up to gap²
(up to the small cross terms of overlapping band edges).  The noise floor
of each cell is the energy that sensor noise (:mod:`.noise`) leaves there,
plus, where given, the model's discretisation error.

Windows (campaign time, nominal speed v, span L, first-to-last axle
distance A): ``approach`` [start, 0), ``entry`` [0, min(L, A)/v),
``forced`` [min(L, A)/v, max(L, A)/v), ``exit`` [max(L, A)/v, (L + A)/v),
``free`` [(L + A)/v, end].

Bands (f1 the model's first natural frequency, f_lp the filter limit):
``quasi_static`` [0, 0.6·f1), ``f1`` [0.6·f1, 1.5·f1), ``above_f1``
[1.5·f1, f_m), ``high`` [f_m, f_lp] with f_m = √(1.5·f1·f_lp) (the last two
merge into ``above_f1`` when f_lp < 4.5·f1).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.signal import butter, sosfreqz

from ..analysis import FILTER_ORDER

CHANNELS = ("displacement", "acceleration")
WINDOWS = ("approach", "entry", "forced", "exit", "free")
SCORED_WINDOWS = WINDOWS[1:]
CROSSOVER_WIDTH = 0.15   # relative half-width of the smooth band crossovers
# ε: relative model accuracy; a channel whose noise energy exceeds ε² of its signal counts less
MODEL_ERROR_REL = 0.1


@dataclass(frozen=True)
class Band:
    name: str
    low_hz: float
    high_hz: float

    def as_list(self) -> list[float]:
        return [round(self.low_hz, 4), round(self.high_hz, 4)]


def analysis_bands(f1_hz: float, lowpass_hz: float) -> tuple[Band, ...]:
    """The frequency bands of the breakdown (see the module docstring)."""
    lo, hi = 0.6 * f1_hz, min(1.5 * f1_hz, lowpass_hz)
    bands = [Band("quasi_static", 0.0, lo), Band("f1", lo, hi)]
    if lowpass_hz >= 4.5 * f1_hz:
        mid = float(np.sqrt(1.5 * f1_hz * lowpass_hz))
        bands += [Band("above_f1", hi, mid), Band("high", mid, lowpass_hz)]
    elif lowpass_hz > hi:
        bands.append(Band("above_f1", hi, lowpass_hz))
    return tuple(bands)


def _lowpass_mask(f: np.ndarray, edge_hz: float) -> np.ndarray:
    """1 below edge·(1 − w), 0 above edge·(1 + w), cos² in between."""
    if edge_hz <= 0:
        return np.zeros_like(f)
    a, b = edge_hz * (1 - CROSSOVER_WIDTH), edge_hz * (1 + CROSSOVER_WIDTH)
    s = np.clip((f - a) / (b - a), 0.0, 1.0)
    return np.cos(0.5 * np.pi * s) ** 2


def band_masks(f: np.ndarray, bands) -> np.ndarray:
    """(n_bands, n_f) masks summing to 1 at every frequency (the top band is open)."""
    edges = [b.low_hz for b in bands[1:]]
    lows = [_lowpass_mask(f, e) for e in edges]
    masks = []
    prev = np.zeros_like(f)
    for k in range(len(bands)):
        cur = lows[k] if k < len(lows) else np.ones_like(f)
        masks.append(cur - prev)
        prev = cur
    return np.array(masks)


def split_bands(x: np.ndarray, time_step_s: float, bands) -> np.ndarray:
    """Band components of ``x`` (…, n) → (…, n_bands, n); they sum to ``x``."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    nfft = int(2 ** np.ceil(np.log2(2 * n)))
    X = np.fft.rfft(x, nfft, axis=-1)
    f = np.fft.rfftfreq(nfft, time_step_s)
    masks = band_masks(f, bands)
    out = np.fft.irfft(X[..., None, :] * masks, nfft, axis=-1)[..., :n]
    return out


def window_edges(span_m: float, axle_base_m: float, speed_m_s: float,
                 start_s: float, end_s: float) -> dict[str, tuple[float, float]]:
    """Campaign-time limits [s] of the five windows."""
    a, b = min(span_m, axle_base_m) / speed_m_s, max(span_m, axle_base_m) / speed_m_s
    c = (span_m + axle_base_m) / speed_m_s
    return {"approach": (start_s, 0.0), "entry": (0.0, a), "forced": (a, b),
            "exit": (b, c), "free": (c, end_s + 1.0)}


def window_masks(time_s: np.ndarray, edges: dict) -> dict[str, np.ndarray]:
    return {w: (time_s >= lo - 1e-9) & (time_s < hi - 1e-9) for w, (lo, hi) in edges.items()}


@lru_cache(maxsize=32)
def _filter_gain(time_step_s: float, lowpass_hz: float):
    sos = butter(FILTER_ORDER, lowpass_hz / (0.5 / time_step_s), output="sos")
    f, H = sosfreqz(sos, worN=4096, fs=1.0 / time_step_s)
    return f, np.abs(H) ** 4       # forward-backward filtering


def noise_band_variance(psd_level: float, time_step_s: float, lowpass_hz: float, bands
                        ) -> np.ndarray:
    """Variance per band of white noise of PSD ``psd_level`` after the analysis filtering."""
    f, gain = _filter_gain(time_step_s, lowpass_hz)
    masks = band_masks(f, bands)
    df = f[1] - f[0]
    return psd_level * (masks ** 2 * gain).sum(axis=1) * df


def noise_variance(psd_level: float, time_step_s: float, lowpass_hz: float) -> float:
    """Variance of white noise of PSD ``psd_level`` [unit²/Hz] after the analysis filtering."""
    f, gain = _filter_gain(time_step_s, lowpass_hz)
    return float(psd_level * gain.sum() * (f[1] - f[0]))


def _layout(passages) -> tuple:
    """The channel layout shared by ``passages``; ValueError if they differ."""
    layouts = {tuple(p.channels) for p in passages}
    if len(layouts) != 1:
        raise ValueError(f"passages have different channel layouts: {sorted(layouts)}")
    return layouts.pop()


@dataclass
class Breakdown:
    """Gap and its cells for one set of passages.

    ``gap``: the gap measure; ``floor``: the gap that noise (and
    discretisation, where given) alone would leave; ``cells``, ``floor_cells``:
    (C channels, 5 windows, n_bands) contributions to gap²; ``energy``,
    ``signal``: E_c and S_c per channel (t ≥ 0); ``weights``: w_c;
    ``channels``: the (sensor_id, quantity) of each channel.
    """

    gap: float
    floor: float
    cells: np.ndarray
    floor_cells: np.ndarray
    energy: np.ndarray
    signal: np.ndarray
    bands: tuple
    weights: np.ndarray = None
    channels: tuple = field(default=(("sensor", "displacement"), ("sensor", "acceleration")))

    @property
    def excess_cells(self) -> np.ndarray:
        return self.cells - self.floor_cells

    def location(self) -> dict:
        """The cell with the largest excess over the floor, among t ≥ 0 windows."""
        ex = self.excess_cells[:, 1:, :]
        c, w, b = np.unravel_index(int(np.argmax(ex)), ex.shape)
        band = self.bands[b]
        sensor, channel = self.channels[c]
        return {"sensor": sensor, "channel": channel, "window": SCORED_WINDOWS[w],
                "band_hz": band.as_list(), "band": band.name,
                "share_of_excess": float(ex[c, w, b] / max(ex[ex > 0].sum(), 1e-300))}

    def channel_gaps(self) -> np.ndarray:
        """Per channel √(E_c/S_c): the relative residual of each channel alone."""
        return np.sqrt(self.energy / self.signal)


def signal_energy(passages, channels_first=True) -> np.ndarray:
    """S_c: measured energy per channel over t ≥ 0, pooled over ``passages``, (C,)."""
    S = np.zeros(len(_layout(passages)))
    for p in passages:
        m = p.time_s >= 0.0
        S += (p.measured[:, m] ** 2).sum(axis=1)
    return S


def noise_energy(passages) -> np.ndarray:
    """N_c: energy per channel that the sensor noise alone leaves over t ≥ 0 after the
    analysis filtering (each passage's ``lowpass_hz``; where a passage has none, 0.4 of its
    grid's sample rate), pooled over ``passages``, (C,)."""
    N = np.zeros(len(_layout(passages)))
    for p in passages:
        late = int((p.time_s >= 0.0).sum())
        lp = getattr(p, "lowpass_hz", None) or 0.4 / p.time_step_s
        N += late * np.array([noise_variance(p.noise.channel(c).psd_level, p.time_step_s, lp)
                              for c in range(p.n_channels)])
    return N


def channel_weights(passages, signal=None) -> np.ndarray:
    """w_c of the gap measure (module docstring): π_c/S_c with π_c ∝ 1/max(ε², N_c/S_c)."""
    S = signal_energy(passages) if signal is None else np.asarray(signal, dtype=float)
    if np.any(S <= 0):
        raise ValueError("a channel has no measured energy after t = 0: cannot weight it")
    nu = noise_energy(passages) / S
    pi = 1.0 / np.maximum(MODEL_ERROR_REL ** 2, nu)
    return (pi / pi.sum()) / S


def _weights(passages, signal, weights):
    if weights is not None:
        return np.asarray(weights, dtype=float)
    return channel_weights(passages, signal)


def gap_of(passages, predictions, signal=None, weights=None) -> float:
    """The gap measure of ``predictions`` ((C, n) per passage) against the measurements.

    ``signal``: S_c to reuse (else pooled over ``passages``); ``weights``: w_c to
    reuse (else :func:`channel_weights`).
    """
    w = _weights(passages, signal, weights)
    return float(np.sqrt(np.sum(w * _residual_energy(passages, predictions))))


def _residual_energy(passages, predictions) -> np.ndarray:
    """Σ over passages of each channel's residual energy after t = 0, (C,)."""
    E = 0.0
    for p, y in zip(passages, predictions):
        m = p.time_s >= 0.0
        E = E + ((p.measured[:, m] - y[:, m]) ** 2).sum(axis=1)
    return np.asarray(E, dtype=float)


def relative_residual(passages, predictions, signal=None) -> np.ndarray:
    """Each channel's residual energy after t = 0 over its measured energy S_c, (C,):
    0 for a perfect match, (0.03)² for a channel 3 % off in amplitude."""
    S = signal_energy(passages) if signal is None else np.asarray(signal, dtype=float)
    return _residual_energy(passages, predictions) / S


def breakdown(passages, predictions, bands, lowpass_hz: float, extra_floor=None,
              weights=None) -> Breakdown:
    """Gap, cells and floor of ``predictions`` against ``passages``.

    ``extra_floor``: optional per-passage (C, n) residual that the model's
    discretisation alone leaves (added to the noise floor).
    """
    channels = _layout(passages)
    S = signal_energy(passages)
    wc = _weights(passages, S, weights)
    C = len(channels)
    n_b = len(bands)
    cells = np.zeros((C, len(WINDOWS), n_b))
    floor = np.zeros_like(cells)
    E = np.zeros(C)
    F = np.zeros(C)
    for k, (p, y) in enumerate(zip(passages, predictions)):
        e = p.measured - y
        parts = split_bands(e, p.time_step_s, bands)         # (C, n_b, n)
        var = np.array([noise_band_variance(p.noise.channel(c).psd_level, p.time_step_s,
                                            lowpass_hz, bands) for c in range(C)])  # (C, n_b)
        disc = None
        if extra_floor is not None and extra_floor[k] is not None:
            disc = split_bands(extra_floor[k], p.time_step_s, bands)
        late = p.time_s >= 0.0
        E += (e[:, late] ** 2).sum(axis=1)
        F += var.sum(axis=1) * late.sum()
        if extra_floor is not None and extra_floor[k] is not None:
            F += (extra_floor[k][:, late] ** 2).sum(axis=1)
        for w, name in enumerate(WINDOWS):
            m = p.windows[name]
            cells[:, w, :] += (parts[:, :, m] ** 2).sum(axis=2)
            floor[:, w, :] += var * m.sum()
            if disc is not None:
                floor[:, w, :] += (disc[:, :, m] ** 2).sum(axis=2)
    return Breakdown(float(np.sqrt(np.sum(wc * E))), float(np.sqrt(np.sum(wc * F))),
                     cells * wc[:, None, None], floor * wc[:, None, None], E, S, bands, wc,
                     channels)


def improvement_z(passages, before, after, signal=None, per_channel: bool = False,
                  weights=None):
    """Significance of the drop of gap² from ``before`` to ``after`` under sensor noise alone.

    With δ = after − before the change of the prediction, the drop of the
    weighted residual energy is Σ_c w_c(2⟨e_before, δ⟩ − ‖δ‖²); under the
    hypothesis that δ fits noise only, ⟨noise, δ⟩ has the standard deviation
    σ_c‖δ‖ with σ_c² = P̄_c·f_s/2 on the grid (white in-band noise).  The
    result is the drop divided by that standard deviation (z-score); with
    ``per_channel`` the z-scores of every channel's drop, shape (C,).
    """
    w = _weights(passages, signal, weights)
    drop = np.zeros(w.size)
    var = np.zeros(w.size)
    for p, yb, ya in zip(passages, before, after):
        m = p.time_s >= 0.0
        eb = (p.measured - yb)[:, m]
        ea = (p.measured - ya)[:, m]
        delta = (ya - yb)[:, m]
        drop += w * ((eb ** 2).sum(axis=1) - (ea ** 2).sum(axis=1))
        sig2 = np.array([p.noise.channel(c).psd_level * 0.5 / p.time_step_s
                         for c in range(w.size)])
        var += w ** 2 * 4.0 * sig2 * (delta ** 2).sum(axis=1)
    if per_channel:
        return np.where(var > 0, drop / np.sqrt(np.where(var > 0, var, 1.0)), 0.0)
    total = float(var.sum())
    if total <= 0:
        return 0.0
    return float(drop.sum()) / float(np.sqrt(total))

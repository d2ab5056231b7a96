"""Sensor offset and noise level estimated from the record before the train arrives.

Before the first axle reaches the span (campaign time t < 0) the span is at
rest, so the record there is sensor offset plus sensor noise.  Per channel:

* offset: the mean over the quiet window (subtracted from the channel);
* noise: one-sided power spectral density P(f) by Welch's method over the
  quiet window; the noise is taken as white, at the mean level P̄ of P(f)
  between :data:`PSD_FROM_HZ` and :data:`PSD_BAND_FACTOR` × the filter limit
  (at most 80 % of the Nyquist frequency): a band wider than the analysis
  band, so that the short quiet record still gives a stable level.

The quiet window is [record start, −:data:`QUIET_MARGIN_S`].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import welch

QUIET_MARGIN_S = 0.05
PSD_FROM_HZ = 1.0
PSD_BAND_FACTOR = 4.0


@dataclass(frozen=True)
class ChannelNoise:
    """Offset [unit] and in-band white-noise PSD level P̄ [unit²/Hz] of one channel."""

    offset: float
    psd_level: float
    quiet_std: float


@dataclass(frozen=True)
class NoiseEstimate:
    """Offsets and noise levels of displacement [m] and acceleration [m/s²]."""

    displacement: ChannelNoise
    acceleration: ChannelNoise
    quiet_samples: int

    def channel(self, index: int) -> ChannelNoise:
        return (self.displacement, self.acceleration)[index]


def _channel(x: np.ndarray, fs: float, band_high_hz: float) -> ChannelNoise:
    offset = float(np.mean(x))
    y = x - offset
    nper = int(min(len(y), max(64, 2 ** int(np.floor(np.log2(len(y) / 4))))))
    f, p = welch(y, fs=fs, nperseg=nper, detrend="constant")
    top = min(PSD_BAND_FACTOR * band_high_hz, 0.4 * fs)
    sel = (f >= PSD_FROM_HZ) & (f <= top)
    if not sel.any():
        sel = f > 0
    return ChannelNoise(offset, float(np.mean(p[sel])), float(np.std(y)))


def estimate_noise(time_s: np.ndarray, displacement_m: np.ndarray, acceleration_m_s2: np.ndarray,
                   band_high_hz: float) -> NoiseEstimate:
    """Offsets and noise PSD levels from the samples with time_s < −QUIET_MARGIN_S."""
    quiet = time_s < -QUIET_MARGIN_S
    n = int(quiet.sum())
    if n < 32:
        raise ValueError(f"only {n} samples before the train arrives: cannot estimate the noise")
    fs = 1.0 / float(np.mean(np.diff(time_s)))
    return NoiseEstimate(_channel(displacement_m[quiet], fs, band_high_hz),
                         _channel(acceleration_m_s2[quiet], fs, band_high_hz), n)

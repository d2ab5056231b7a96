"""Measured and simulated signals on one analysis grid, filtered alike.

The analysis grid of a passage is the model's own time grid: campaign time
t_k = t_start + k·h (h the model step, t_start the first recorded sample).
Both signals pass the same zero-phase low-pass at the preset's filter limit
*on that grid*, so any filter artefact is common to measurement and model:

* measured: offset removed (:mod:`.noise`), an anti-alias low-pass at the
  recorded rate where that rate exceeds the grid's, cubic-spline
  interpolation onto the grid, then the analysis low-pass;
* simulated: sampled at the grid points (model time τ = t − t_start), then
  the analysis low-pass; the acceleration gain of the measurement chain, if
  a model setup has one, is applied.

Channel 0 is the displacement [m], channel 1 the acceleration [m/s²].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..analysis import lowpass
from .noise import NoiseEstimate, estimate_noise

ANTI_ALIAS_FRACTION = 0.8   # of the grid's Nyquist frequency


@dataclass
class PreparedPassage:
    """One passage ready for comparison.

    ``time_s``: campaign time of the grid [s]; ``measured``: (2, n)
    filtered displacement [m] and acceleration [m/s²]; ``noise``: the
    offsets and noise levels; ``windows``: name → boolean mask on the grid.
    """

    id: str
    index: int
    speed_kmh: float
    role: str
    start_s: float
    end_s: float
    time_step_s: float
    time_s: np.ndarray
    measured: np.ndarray
    noise: NoiseEstimate
    windows: dict

    @property
    def n(self) -> int:
        return self.time_s.size


def analysis_grid(start_s: float, end_s: float, time_step_s: float) -> np.ndarray:
    """Campaign times t_start + k·h up to ``end_s`` [s]."""
    n = int(np.floor((end_s - start_s) / time_step_s + 1e-9)) + 1
    return start_s + time_step_s * np.arange(n)


def prepare_measured(time_s, displacement_m, acceleration_m_s2, time_step_s: float,
                     lowpass_hz: float) -> tuple[np.ndarray, np.ndarray, NoiseEstimate]:
    """(grid times, (2, n) filtered signals, noise estimate) of one recorded passage."""
    noise = estimate_noise(time_s, displacement_m, acceleration_m_s2, lowpass_hz)
    fs = 1.0 / float(np.mean(np.diff(time_s)))
    grid = analysis_grid(float(time_s[0]), float(time_s[-1]), time_step_s)
    fs_grid = 1.0 / time_step_s
    out = np.empty((2, grid.size))
    for c, (x, ch) in enumerate(((displacement_m, noise.displacement),
                                 (acceleration_m_s2, noise.acceleration))):
        y = np.asarray(x, dtype=float) - ch.offset
        if fs > fs_grid * 1.0001:
            y = lowpass(y, fs, ANTI_ALIAS_FRACTION * 0.5 * fs_grid, order=8)
        y = CubicSpline(time_s, y)(grid)
        out[c] = lowpass(y, fs_grid, lowpass_hz)
    return grid, out, noise


def model_on_grid(model_time_s: np.ndarray, displacement_m: np.ndarray,
                  acceleration_m_s2: np.ndarray, n: int, time_step_s: float, lowpass_hz: float,
                  acceleration_gain: float = 1.0) -> np.ndarray:
    """(2, n) filtered model signals on the first ``n`` grid points (model time k·h)."""
    h = time_step_s
    t = np.asarray(model_time_s)
    stride = int(round(h / (t[1] - t[0])))
    if abs(stride * (t[1] - t[0]) - h) > 1e-9 * h or t.size < (n - 1) * stride + 1:
        raise ValueError(f"model record (step {t[1] - t[0]:.6g} s, {t.size} samples) does not "
                         f"cover {n} grid points of step {h:.6g} s")
    sel = slice(0, (n - 1) * stride + 1, stride)
    out = np.empty((2, n))
    out[0] = lowpass(np.asarray(displacement_m)[sel], 1.0 / h, lowpass_hz)
    out[1] = acceleration_gain * lowpass(np.asarray(acceleration_m_s2)[sel], 1.0 / h, lowpass_hz)
    return out


def filter_columns(columns: np.ndarray, time_step_s: float, lowpass_hz: float) -> np.ndarray:
    """The analysis low-pass along axis 0 of (n, B) response columns."""
    return lowpass(np.asarray(columns).T, 1.0 / time_step_s, lowpass_hz).T

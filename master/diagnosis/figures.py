"""Figures of a diagnosis (PNG, matplotlib's Agg backend).

* ``gap_heatmap.png`` — the held-out baseline gap per channel × window ×
  band, as the share of gap² in each cell (cells at the noise floor hatched);
* ``residual_tf.png`` — time–frequency map (short-time Fourier transform) of
  the baseline residual of a held-out passage, both channels, with the
  window edges;
* ``holdout_overlay.png`` — measured, baseline and enriched (verdict)
  signals of a held-out passage.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import stft  # noqa: E402

from .gap import CHANNELS, WINDOWS  # noqa: E402

UNITS = ("m", "m/s²")


def gap_heatmap(path: Path, bd) -> Path:
    total = max(float(bd.cells[:, 1:, :].sum()), 1e-300)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    vmax = float(bd.cells.max() / total * 100)
    for c, ax in enumerate(axes):
        share = bd.cells[c] / total * 100
        im = ax.imshow(share, cmap="magma_r", vmin=0, vmax=max(vmax, 1e-9), aspect="auto")
        for w in range(share.shape[0]):
            for b in range(share.shape[1]):
                at_floor = bd.cells[c, w, b] <= 1.5 * bd.floor_cells[c, w, b]
                ax.text(b, w, f"{share[w, b]:.1f}" + ("*" if at_floor else ""), ha="center",
                        va="center", fontsize=8,
                        color="white" if share[w, b] > 0.6 * vmax else "black")
        ax.set_xticks(range(len(bd.bands)))
        ax.set_xticklabels([f"{b.name}\n{b.low_hz:.1f}-{b.high_hz:.1f} Hz" for b in bd.bands],
                           fontsize=7)
        ax.set_yticks(range(len(WINDOWS)))
        ax.set_yticklabels(WINDOWS)
        ax.set_title(CHANNELS[c])
    fig.colorbar(im, ax=axes, label="share of held-out gap² [%]  (* at noise floor)")
    fig.suptitle(f"Baseline gap on held-out passages: {bd.gap:.3f} (floor {bd.floor:.3f})")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def residual_tf(path: Path, passage, residual: np.ndarray, window_edges) -> Path:
    fs = 1.0 / passage.time_step_s
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    nper = int(min(256, max(32, 2 ** int(np.log2(fs * 1.0)))))
    for c, ax in enumerate(axes):
        f, t, Z = stft(residual[c], fs=fs, nperseg=nper, noverlap=nper * 3 // 4)
        mag = 20 * np.log10(np.abs(Z) + 1e-30)
        top = mag.max()
        mesh = ax.pcolormesh(t + passage.time_s[0], f, mag, shading="auto", cmap="viridis",
                             vmin=top - 60, vmax=top)
        ax.set_ylim(0, min(fs / 2, 1.2 * window_edges["lowpass_hz"]))
        for name in ("entry", "forced", "exit", "free"):
            ax.axvline(window_edges[name][0], color="w", lw=0.8, ls="--")
        ax.set_ylabel(f"{CHANNELS[c]}\nfrequency [Hz]")
        fig.colorbar(mesh, ax=ax, label=f"dB re 1 {UNITS[c]}")
    axes[-1].set_xlabel("campaign time [s]")
    fig.suptitle(f"Baseline residual, held-out passage {passage.id} ({passage.speed_kmh:g} km/h)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def holdout_overlay(path: Path, passage, baseline: np.ndarray, enriched, verdict: str) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t = passage.time_s
    scale = (1e3, 1.0)
    labels = ("displacement [mm]", "acceleration [m/s²]")
    for c, ax in enumerate(axes):
        ax.plot(t, passage.measured[c] * scale[c], color="k", lw=0.9, label="measured")
        ax.plot(t, baseline[c] * scale[c], color="tab:blue", lw=0.8, label="baseline")
        if enriched is not None:
            ax.plot(t, enriched[c] * scale[c], color="tab:red", lw=0.8, ls="--",
                    label=f"with {verdict}")
        ax.set_ylabel(labels[c])
        ax.grid(alpha=0.3)
    axes[0].invert_yaxis()
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("campaign time [s] (0: first axle at the entry support)")
    fig.suptitle(f"Held-out passage {passage.id} ({passage.speed_kmh:g} km/h), filtered, "
                 "positive downward")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path

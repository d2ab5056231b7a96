"""The intervals' gain term (master/diagnosis/calibrate.py, gain_covariance): a channel's
sensitivity error is common to all its passages, so neither the noise sandwich nor the
jackknife over passage × channel groups sees it.  Checked against a Monte Carlo of refits
with drawn gains on seeded linear least-squares problems (several passages sharing channels).
"""
import numpy as np
import pytest

from master.diagnosis import calibrate
from master.diagnosis.calibrate import (GAIN_UNCERTAINTY, gain_covariance,
                                        interval_covariance)


class Passage:
    def __init__(self, channels):
        self.channels = channels


class GainObjective:
    """An objective as the gain term reads it: measured vector and (passage, channel, rows)."""

    def __init__(self, measured, n_passages, channels, rows):
        self._measured = measured
        passages = [Passage(channels) for _ in range(n_passages)]
        self._segments = [(p, c, slice((k * len(channels) + c) * rows,
                                       (k * len(channels) + c + 1) * rows))
                          for k, p in enumerate(passages) for c in range(len(channels))]

    def measured(self):
        return self._measured

    def segments(self):
        return self._segments


CHANNELS = (("mid", "displacement"), ("mid", "acceleration"), ("q1", "acceleration"))


def _problem(rng, n_passages=4, rows=50, P=2):
    J = rng.normal(size=(n_passages * len(CHANNELS) * rows, P))
    J[:, 0] += 1.0                               # a parameter with a mean response (a mass)
    return J, rows, n_passages


def _gains(rng, n_passages, rows, sigma):
    """Per-row gain factors: one draw per channel, the same in every passage."""
    eps = sigma * rng.normal(size=len(CHANNELS))
    return 1.0 + np.tile(np.repeat(eps, rows), n_passages)


def test_matches_the_spread_of_refits_with_drawn_channel_gains():
    rng = np.random.default_rng(11)
    J, rows, n_passages = _problem(rng)
    theta = np.array([2.0, -0.7])
    sigma = 0.02
    truth = J @ theta
    fits = []
    for _ in range(2000):
        y = _gains(rng, n_passages, rows, sigma) * truth
        fits.append(np.linalg.lstsq(J, y, rcond=None)[0])
    empirical = np.cov(np.array(fits).T)
    obj = GainObjective(truth, n_passages, CHANNELS, rows)
    cov = gain_covariance(obj, J, np.zeros_like(truth), uncertainty=sigma)
    assert np.diag(cov) == pytest.approx(np.diag(empirical), rel=0.12)
    corr = lambda c: c[0, 1] / np.sqrt(c[0, 0] * c[1, 1])
    assert corr(cov) == pytest.approx(corr(empirical), abs=0.08)


def test_a_scale_seen_by_one_channel_moves_one_for_one_with_its_gain():
    """Prediction θ·u on one channel: a gain 1 + ε gives θ(1 + ε), σ_θ = uncertainty·θ."""
    rng = np.random.default_rng(12)
    rows = 80
    u = rng.normal(size=rows)
    theta = 3.5
    obj = GainObjective(theta * u, 1, CHANNELS[:1], rows)
    cov = gain_covariance(obj, u[:, None], np.zeros(rows))
    assert np.sqrt(cov[0, 0]) == pytest.approx(GAIN_UNCERTAINTY * theta, rel=1e-9)


def test_is_part_of_the_interval_covariance_where_the_model_fits_exactly(monkeypatch):
    """No misfit: the jackknife is zero and the sandwich (here without its sensor-noise
    floor) too, so the interval is the gain term's alone (not zero: a perfect fit to
    records of an uncertain gain)."""
    rng = np.random.default_rng(13)
    J, rows, n_passages = _problem(rng)
    y = J @ np.array([1.0, 0.5])
    obj = GainObjective(y, n_passages, CHANNELS, rows)
    e = np.zeros_like(y)
    gains = gain_covariance(obj, J, e)
    assert np.all(np.diag(gains) > 0)
    monkeypatch.setattr(calibrate, "sandwich_covariance", lambda *a, **k: np.zeros((2, 2)))
    cov = interval_covariance(obj, J, e)
    assert np.diag(cov) == pytest.approx(np.diag(gains), rel=1e-9)


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf")])
def test_refuses_a_gain_uncertainty_that_is_not_a_finite_non_negative_number(bad):
    rng = np.random.default_rng(14)
    J, rows, n_passages = _problem(rng)
    obj = GainObjective(J @ np.ones(2), n_passages, CHANNELS, rows)
    with pytest.raises(ValueError, match="gain uncertainty"):
        gain_covariance(obj, J, np.zeros(J.shape[0]), uncertainty=bad)
    assert not gain_covariance(obj, J, np.zeros(J.shape[0]), uncertainty=0.0).any()

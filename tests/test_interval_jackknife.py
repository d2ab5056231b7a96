"""The intervals' group jackknife (master/diagnosis/calibrate.py): where the groups (one passage's
channel each) agree, it is the noise covariance again; where the model is wrong in a way that
differs between groups, it widens the interval to cover the truth, which the sandwich alone does
not.  Linear least-squares problems with seeded random Jacobians, then a fit on records the
diagnosis's own model did not make (an asymmetric dipped joint of the independent field).
"""
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import t as student_t

from master.diagnosis.calibrate import (INTERVAL_Z, JACKKNIFE_MAX_LEVERAGE,
                                        group_jackknife_covariance, interval_covariance,
                                        sandwich_covariance)
from master.diagnosis.effects import CATALOGUE
from master.diagnosis.field.profiles import ShapedJoint
from test_diagnosis_channels import V1, _clean, _context, _noisy, _setup


class Segments:
    """An objective as the jackknife reads it: its segments' slices of the vectors."""

    def __init__(self, sizes):
        edges = np.concatenate([[0], np.cumsum(sizes)])
        self._segments = [(None, k, slice(int(a), int(b)))
                          for k, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]

    def segments(self):
        return self._segments


def _problem(rng, groups=8, rows=60, P=2):
    J = rng.normal(size=(groups * rows, P))
    return J, Segments([rows] * groups)


def _fit(J, y):
    theta, *_ = np.linalg.lstsq(J, y, rcond=None)
    return theta, y - J @ theta


def test_consistent_groups_give_the_noise_covariance():
    rng = np.random.default_rng(1)
    J, obj = _problem(rng)
    sigma = 0.3
    truth = sigma ** 2 * np.linalg.inv(J.T @ J)
    mean = np.zeros((2, 2))
    draws = 300
    for _ in range(draws):
        _, e = _fit(J, J @ np.array([1.0, -2.0]) + sigma * rng.normal(size=J.shape[0]))
        cov, G = group_jackknife_covariance(obj, J, e)
        assert G == 8
        mean += cov / draws
    assert np.diag(mean) == pytest.approx(np.diag(truth), rel=0.2)


def test_groups_that_disagree_widen_the_interval_to_cover_the_truth():
    """Each group sees its own parameter (model error that differs between passages and
    sensors) and almost no noise: the noise-level interval misses, the jackknife's covers
    about 90 % of the draws."""
    rng = np.random.default_rng(2)
    groups, rows = 8, 60
    J, obj = _problem(rng, groups, rows)
    theta = np.array([1.0, -2.0])
    t = student_t.ppf(0.95, groups - 1)
    covered = covered_noise = 0
    draws = 400
    for _ in range(draws):
        shift = 0.05 * rng.normal(size=(groups, 2))
        y = np.concatenate([J[g * rows:(g + 1) * rows] @ (theta + shift[g])
                            for g in range(groups)]) + 1e-3 * rng.normal(size=J.shape[0])
        est, e = _fit(J, y)
        cov, G = group_jackknife_covariance(obj, J, e)
        noise = 1e-6 * np.linalg.inv(J.T @ J)
        covered += abs(est[0] - theta[0]) <= t * np.sqrt(cov[0, 0])
        covered_noise += abs(est[0] - theta[0]) <= INTERVAL_Z * np.sqrt(noise[0, 0])
    assert 0.82 <= covered / draws <= 0.98
    assert covered_noise / draws < 0.2


def test_a_group_that_holds_a_parameter_alone_is_not_checked():
    rng = np.random.default_rng(3)
    J, obj = _problem(rng, groups=4, rows=30, P=1)
    J[30:] *= 1e-3                        # the first group holds nearly all the information
    assert (J[:30] ** 2).sum() / (J ** 2).sum() > JACKKNIFE_MAX_LEVERAGE
    _, e = _fit(J, J[:, 0] + 0.1 * rng.normal(size=J.shape[0]))
    cov, G = group_jackknife_covariance(obj, J, e)
    assert G == 0 and not cov.any()      # three groups of no information are not three groups


def test_an_asymmetric_joint_depth_interval_covers_the_true_depth(monkeypatch):
    """The independent field's battered joint (two half-cosines, lowest point at 0.7 of its
    1.69 m) is not the model's versine: every passage fits a depth a little off in its own
    way: the jackknife's interval holds the true 4.6 mm and is more than twice the sandwich's
    (whose width is the noise's and the residual spectrum's alone)."""
    base, sensors = _setup("KO30", "R")
    truth = replace(base, profile=ShapedJoint(13.62, 0.0046, 1.69, "asymmetric", 0.7))
    records = _noisy(_clean(truth, sensors, V1, (35, 45, 55, 65, 75)), V1, seed=4)
    ctx = _context(base, sensors, records)
    fit = CATALOGUE["rail_joint"].fit(ctx)
    lo, hi = fit.intervals["depth_m"]
    assert lo <= 0.0046 <= hi, (fit.parameters, fit.intervals)
    assert fit.parameters["depth_m"] == pytest.approx(0.0046, rel=0.1)
    assert hi - lo < 0.5 * fit.parameters["depth_m"]           # still an interval, not the range
    import master.diagnosis.effects.track as track
    seen = {}
    real = track.interval_covariance

    def spy(obj, J, e, ridge=None):
        seen["sandwich"] = sandwich_covariance(obj, J, e, ridge)
        return real(obj, J, e, ridge)

    monkeypatch.setattr(track, "interval_covariance", spy)
    again = CATALOGUE["rail_joint"].fit(ctx)
    assert again.intervals == fit.intervals
    sd_sandwich = np.sqrt(seen["sandwich"][1, 1])
    assert 2 * INTERVAL_Z * sd_sandwich < 0.5 * (hi - lo)

"""Rail profiles of track defects (bridge_fmu/irregularities.py)."""
import math

import numpy as np
import pytest

from bridge_fmu.errors import BridgeParameterError
from bridge_fmu.irregularities import (BSplineProfile, EntryStep, RailJoint, RandomIrregularity,
                                       ore_b176_psd)


def _fd_slope(profile, x):
    return np.gradient(profile.elevation_m(x), x)


@pytest.mark.parametrize("rms", [5e-4, 2e-3, 6e-3])
def test_random_profile_has_the_requested_variance(rms):
    p = RandomIrregularity(rms, -15.0, 30.0, seed=7)
    grid = p.grid_m()
    r = p.elevation_m(grid)
    assert np.std(r) == pytest.approx(rms, rel=1e-12)
    assert abs(np.mean(r)) < 1e-12 * rms
    # on an independent, much finer grid the variance is still the requested one
    fine = np.linspace(-15.0, 30.0, 60_001)
    assert np.std(p.elevation_m(fine)) == pytest.approx(rms, rel=5e-3)


def test_random_profile_is_seeded_and_tapered():
    a = RandomIrregularity(2e-3, -15.0, 30.0, seed=3)
    b = RandomIrregularity(2e-3, -15.0, 30.0, seed=3)
    c = RandomIrregularity(2e-3, -15.0, 30.0, seed=4)
    x = np.linspace(-30.0, 45.0, 5001)
    np.testing.assert_array_equal(a.elevation_m(x), b.elevation_m(x))
    assert np.max(np.abs(a.elevation_m(x) - c.elevation_m(x))) > 1e-3
    outside = (x < -15.0 - a.taper_m) | (x > 30.0 + a.taper_m)
    assert np.all(a.elevation_m(x)[outside] == 0.0)


def test_random_profile_slope_is_its_derivative():
    p = RandomIrregularity(2e-3, -15.0, 30.0, seed=1)
    x = np.linspace(-20.0, 35.0, 110_001)
    err = np.abs(_fd_slope(p, x) - p.slope(x))[1:-1]
    assert err.max() < 5e-4 * np.abs(p.slope(x)).max()


def test_random_profile_follows_the_psd_shape():
    # variance in two wavelength bands, relative to each other, as the ORE shape says
    p = RandomIrregularity(2e-3, -200.0, 200.0, seed=11, n_components=400)
    x = np.arange(-200.0, 200.0, 0.05)
    r = p.elevation_m(x)
    R = np.fft.rfft(r)
    k = 2 * math.pi * np.fft.rfftfreq(x.size, 0.05)
    band = lambda lo, hi: np.sum(np.abs(R[(k >= 2 * math.pi / hi) & (k < 2 * math.pi / lo)]) ** 2)
    measured = band(1.0, 3.0) / band(5.0, 15.0)
    w = np.linspace(2 * math.pi / 3.0, 2 * math.pi / 1.0, 2000)
    v = np.linspace(2 * math.pi / 15.0, 2 * math.pi / 5.0, 2000)
    expected = np.trapezoid(ore_b176_psd(w), w) / np.trapezoid(ore_b176_psd(v), v)
    assert measured == pytest.approx(expected, rel=0.35)


def test_entry_step_and_joint_shapes():
    step = EntryStep(0.004, ramp_m=0.3)
    x = np.linspace(-2.0, 2.0, 400_001)
    r = step.elevation_m(x)
    assert r[x < -0.15].max() == 0.0 and np.allclose(r[x > 0.15], 0.004)
    assert np.trapezoid(step.slope(x), x) == pytest.approx(0.004, rel=1e-6)
    joint = RailJoint(12.0, 0.003, length_m=1.0)
    x = np.linspace(10.0, 14.0, 400_001)
    assert joint.elevation_m(np.array([12.0]))[0] == pytest.approx(0.003)
    assert np.all(joint.elevation_m(x)[np.abs(x - 12.0) >= 0.5] == 0.0)
    np.testing.assert_allclose(_fd_slope(joint, x)[1:-1], joint.slope(x)[1:-1], atol=1e-6)


def test_bspline_profile_partition_of_unity_and_basis():
    p = BSplineProfile(-5.0, 0.5, np.ones(41))
    x = np.linspace(-4.0, 14.0, 777)
    np.testing.assert_allclose(p.elevation_m(x), 1.0, atol=1e-12)
    c = np.random.default_rng(0).normal(size=41)
    q = BSplineProfile(-5.0, 0.5, c)
    b, db = q.basis(x)
    np.testing.assert_allclose(b @ c, q.elevation_m(x), atol=1e-12)
    np.testing.assert_allclose(db @ c, q.slope(x), atol=1e-12)


def test_bad_parameters_are_errors():
    with pytest.raises(BridgeParameterError):
        RandomIrregularity(-1e-3, 0.0, 10.0)
    with pytest.raises(BridgeParameterError):
        RandomIrregularity(1e-3, 10.0, 0.0)
    with pytest.raises(BridgeParameterError):
        EntryStep(float("nan"))
    with pytest.raises(BridgeParameterError):
        RailJoint(5.0, 0.002, length_m=0.0)

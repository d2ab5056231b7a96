"""The rail-level effects fit the shape nuisance a real track has: the entry step's ramp length and
the dipped joint's length (master/diagnosis/effects/track.py), not the model's 0.3 m and 1 m.

Records are the diagnosis's own model (linearised contact) with white noise, made with a ramp or
a joint length on the fit's grid and one off it.
"""
import numpy as np
import pytest

from master.diagnosis.effects import CATALOGUE, apply_effect
from master.diagnosis.effects.track import JOINT_LENGTHS_M, RAMP_LENGTHS_M
from master.diagnosis.gap import gap_of
from master.diagnosis.model_setup import EffectError
from master.diagnosis.models import simulate
from test_diagnosis_channels import V1, _clean, _context, _noisy, _setup


@pytest.mark.parametrize("ramp_m, x_m", [(1.2, 0.0), (2.0, 0.0), (0.5, -0.2), (0.4, 0.15)])
def test_entry_step_fits_its_ramp_length_and_place(ramp_m, x_m):
    """Ramps on the grid and off it, centred on the joint and not: the fitted ramp and the
    place of its middle are the true ones to within the refined grid's step."""
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(base, "entry_step", {"height_m": 0.005, "ramp_m": ramp_m, "x_m": x_m})
    ctx = _context(base, sensors, _noisy(_clean(truth, sensors, V1, (40, 60)), V1, seed=3))
    fit = CATALOGUE["entry_step"].fit(ctx)
    assert fit.nuisance["ramp_m"] == pytest.approx(ramp_m, rel=0.2)
    assert fit.nuisance["x_m"] == pytest.approx(x_m, abs=0.1 * ramp_m)
    assert fit.parameters["height_m"] == pytest.approx(0.005, rel=0.1)
    lo, hi = fit.intervals["height_m"]
    assert lo <= 0.005 <= hi
    # the model the report's parameters and nuisance rebuild is the fitted one
    again = CATALOGUE["entry_step"].calibrated_setup(base, fit.parameters, fit.nuisance)
    assert (again.profile.ramp_m, again.profile.x_m) == (fit.setup.profile.ramp_m,
                                                         fit.setup.profile.x_m)
    assert (again.profile.ramp_m, again.profile.x_m) == (fit.nuisance["ramp_m"],
                                                         fit.nuisance["x_m"])
    # with the model's 0.3 m ramp at the joint (no nuisance) the same height fits worse
    fixed = CATALOGUE["entry_step"].calibrated_setup(base, fit.parameters, {})
    assert (fixed.profile.ramp_m, fixed.profile.x_m) == (0.3, 0.0)
    held = ctx.passages
    assert gap_of(held, [simulate(again, p) for p in held]) \
        < gap_of(held, [simulate(fixed, p) for p in held])


def test_rail_joint_fits_its_dipped_length():
    base, sensors = _setup("KO30", "R")
    truth = apply_effect(base, "rail_joint", {"x_m": 12.3, "depth_m": 0.004, "length_m": 1.8})
    ctx = _context(base, sensors, _noisy(_clean(truth, sensors, V1, (40, 60)), V1, seed=4))
    fit = CATALOGUE["rail_joint"].fit(ctx)
    assert fit.nuisance["length_m"] == 1.8
    assert fit.parameters["x_m"] == pytest.approx(12.3, abs=0.05)
    assert fit.parameters["depth_m"] == pytest.approx(0.004, rel=0.1)
    lo, hi = fit.intervals["depth_m"]
    assert lo <= 0.004 <= hi
    again = CATALOGUE["rail_joint"].calibrated_setup(base, fit.parameters, fit.nuisance)
    assert again.profile.length_m == 1.8


def test_the_grids_are_physical_lengths():
    assert RAMP_LENGTHS_M == tuple(sorted(RAMP_LENGTHS_M)) and 0.3 in RAMP_LENGTHS_M
    assert JOINT_LENGTHS_M == tuple(sorted(JOINT_LENGTHS_M)) and JOINT_LENGTHS_M[0] > 0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "long", True])
def test_a_bad_length_nuisance_is_refused_by_name(bad):
    base, _ = _setup("KO30", "R")
    with pytest.raises(EffectError, match="nuisance length_m"):
        CATALOGUE["rail_joint"].calibrated_setup(base, {"x_m": 10.0, "depth_m": 0.002},
                                                 {"length_m": bad})
    with pytest.raises(EffectError, match="nuisance ramp_m"):
        CATALOGUE["entry_step"].calibrated_setup(base, {"height_m": 0.002}, {"ramp_m": bad})


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "left", True])
def test_a_bad_position_nuisance_is_refused_by_name(bad):
    base, _ = _setup("KO30", "R")
    with pytest.raises(EffectError, match="nuisance x_m"):
        CATALOGUE["entry_step"].calibrated_setup(base, {"height_m": 0.002}, {"x_m": bad})


def test_the_joint_scan_covers_the_centre_between_two_comb_starts():
    """The independent field's asymmetric 1.69 m joint at 13.62 m gave comb starts at 12.88,
    15.38, 14.20 and 19.74 m: a long dip is struck at both its ends, so the scan must cover the
    midpoint of two starts that could be one dip's ends, and only of those."""
    from master.diagnosis.effects.track import JOINT_SCAN_M, JOINT_SCAN_STEP_M, _scan_positions
    starts = [12.88, 15.38, 14.20, 19.74]
    x = _scan_positions(starts, 0.5, 29.5)
    assert np.all(np.diff(x) > 0.5 * JOINT_SCAN_STEP_M)                  # a lattice, no repeats
    assert np.allclose(np.diff(x)[np.diff(x) < 0.1], JOINT_SCAN_STEP_M)
    assert np.min(np.abs(x - 13.62)) <= 0.5 * JOINT_SCAN_STEP_M          # the true centre
    for s in starts:                                                      # every start's window
        assert np.min(np.abs(x - (s - JOINT_SCAN_M))) <= JOINT_SCAN_STEP_M
        assert np.min(np.abs(x - (s + JOINT_SCAN_M))) <= JOINT_SCAN_STEP_M
    assert not np.any(np.abs(x - 17.56) < 0.5)       # 15.38 and 19.74 are too far to be one dip
    # the span's ends bound it
    y = _scan_positions([0.6, 29.3], 0.5, 29.5)
    assert y.min() >= 0.5 and y.max() <= 29.5 and y.size < 40

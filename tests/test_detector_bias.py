"""The detector-bias timing pass (master/diagnosis/diagnose.py ``_detector_bias_pass``): where a
search on applied timing finds no effect and says ``unexplained``, the timing is calibrated
again with the records' common speed factor taken into the speeds when it is within a wheel
detector's bias, and the search runs again when that brings the baseline to the floor.

The records are the diagnosis's own moving-force model (test_timing_second_pass's span, three
channels behind known chain delays, white noise) at real speeds a common factor off the
recorded ones, each passage with its own scatter: what the first pass, holding the speeds' mean
at the recorded one, cannot remove.
"""
import numpy as np
import pytest

from master.diagnosis.context import build_context
from master.diagnosis.decide import Thresholds
from master.diagnosis.diagnose import (_detector_bias_pass, _search, _search_again,
                                       _wants_detector_bias_pass)
from master.diagnosis.effects import apply_effect
from test_timing_second_pass import SPEEDS_KMH, _base, _records, _serial

SCATTER = np.array([0.0002, -0.0004, 0.0007])     # each passage's own speed error


def _first_search(truth_effect, common, effects, seed=31):
    base, sensors = _base()
    truth = base if truth_effect is None else apply_effect(base, *truth_effect)
    ctx = build_context("detector-bias", base, sensors,
                        _records(truth, seed, real_speed_factors=common * (1 + SCATTER)),
                        converge=False)
    ex = _serial()
    try:
        run = _search(ctx, ex, effects, Thresholds())
        assert ctx.timing["applied"], ctx.timing["reason"]
        assert run["decision"]["verdict"] == "unexplained" and not run["decision"]["verdicts"]
        assert _wants_detector_bias_pass(ctx, run["decision"])
        retimed = _detector_bias_pass(ctx, ex, run["bd"].floor, Thresholds())
        ctx2, run2 = ((ctx, run) if retimed is None else
                      (retimed, _search_again(retimed, ex, effects, Thresholds(), run)))
    finally:
        ex.close()
    return ctx, run, ctx2, run2


def test_a_detector_bias_that_no_effect_explains_is_taken_into_the_timing():
    """A common 0.4 %: the first pass holds it at 1, the search (no speed effect among its
    candidates) says unexplained; re-timed with the factor taken, the baseline is at the
    floor, the search runs again and says none, and the report says why."""
    ctx, run, ctx2, run2 = _first_search(None, 1.004, ["bridge_stiffness", "damping"])
    assert run["bd"].gap ** 2 > 2 * run["bd"].floor ** 2
    t = ctx2.timing
    assert t["pass"] == "detector bias" and t["applied"] and "taken" in t["reason"]
    assert t["first_pass_verdict"] == "unexplained" and t["first_pass"]["pass"] == 1
    assert t["common_speed_factor_applied"] == pytest.approx(1.004, rel=3e-4)
    real = np.array([p.speed_kmh / v for p, v in zip(ctx2.passages, SPEEDS_KMH)])
    assert np.max(np.abs(np.log(real / (1.004 * (1 + SCATTER))))) < 2e-4
    assert t["holdout_gap"] ** 2 <= 2 * t["floor"] ** 2
    assert run2["decision"]["verdict"] == "none"
    assert run2["bd"].gap < 0.5 * run["bd"].gap
    assert run2["times"]["baseline_s"] > run["times"]["baseline_s"]   # both searches counted


def test_a_common_factor_beyond_a_detectors_bias_is_not_taken():
    """0.8 % is a speed error, not a detector's bias: the re-timing is at its bound, the
    first search stands and the attempt is reported."""
    ctx, run, ctx2, run2 = _first_search(None, 1.008, ["bridge_stiffness", "damping"])
    assert ctx2 is ctx and run2 is run
    attempt = ctx.timing["detector_bias_pass"]
    assert not attempt["applied"] and "common speed factor" in attempt["reason"]
    assert ctx.timing["common_speed_factor_applied"] == 1.0


def test_a_misfit_that_timing_does_not_remove_stays_unexplained():
    """A span damped 2.5 times as much and no damping among the candidates: the re-timing
    cannot bring the baseline to the floor, so it is not taken; the first search's
    unexplained stands."""
    ctx, run, ctx2, run2 = _first_search(("damping", {"ratio": 0.03}), 1.0,
                                         ["bridge_stiffness"])
    assert ctx2 is ctx and run2 is run
    attempt = ctx.timing["detector_bias_pass"]
    assert not attempt["applied"]
    assert attempt["reason"].startswith("not ")
    assert ctx.timing["pass"] == 1


def test_the_pass_is_asked_for_only_where_nothing_was_found_on_applied_timing():
    from types import SimpleNamespace
    found = {"verdict": "damping", "verdicts": [{"effect": "damping"}]}
    nothing = {"verdict": "unexplained", "verdicts": []}
    applied = SimpleNamespace(untimed=[1], timing={"applied": True})
    assert _wants_detector_bias_pass(applied, nothing)
    assert not _wants_detector_bias_pass(applied, found)
    assert not _wants_detector_bias_pass(applied, {"verdict": "none", "verdicts": []})
    assert not _wants_detector_bias_pass(SimpleNamespace(untimed=[1], timing={"applied": False}),
                                         nothing)
    assert not _wants_detector_bias_pass(SimpleNamespace(untimed=[], timing={"applied": True}),
                                         nothing)

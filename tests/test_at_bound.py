"""A fitted parameter at an end of its physical range is marked (master/diagnosis/effects/base.py
Effect.at_bounds, diagnose.run_candidate, report.py, commands.report_summary): the records ask
for more than the effect can give, which a person reading the verdict must see."""
import math

import pytest

from master.diagnosis.commands import report_summary
from master.diagnosis.effects import CATALOGUE
from master.diagnosis.effects.base import AT_BOUND_UNIT
from master.diagnosis.report import _candidate_table


@pytest.mark.parametrize("effect, params, expected", [
    ("damping", {"ratio": 0.06}, ["ratio"]),
    ("damping", {"ratio": 0.002}, ["ratio"]),
    ("damping", {"ratio": 0.0599}, ["ratio"]),          # within 0.5 % of the log range
    ("damping", {"ratio": 0.05}, []),
    ("entry_step", {"height_m": -0.015}, ["height_m"]),  # a signed range has two ends
    ("entry_step", {"height_m": 0.0}, []),
    ("rail_joint", {"x_m": 0.0, "depth_m": 0.004}, []),  # the place's range is open
    ("rail_joint", {"x_m": 12.0, "depth_m": 0.008}, ["depth_m"]),
    ("temperature_stiffness", {"factor_at_20c": 1.0, "per_degree": 0.02}, ["per_degree"]),
    ("damping", {"ratio": math.nan}, []),                # not a fitted value: nothing to mark
    ("damping", {"ratio": "0.06"}, []),
    ("damping", {}, []),
])
def test_values_at_an_end_of_their_range_are_named(effect, params, expected):
    assert CATALOGUE[effect].at_bounds(params) == expected


def test_the_margin_is_on_the_unit_scale():
    spec = CATALOGUE["bridge_stiffness"].parameters[0]
    inside = spec.from_unit(1.0 - 2 * AT_BOUND_UNIT)
    at = spec.from_unit(1.0 - 0.5 * AT_BOUND_UNIT)
    assert CATALOGUE["bridge_stiffness"].at_bounds({"factor": inside}) == []
    assert CATALOGUE["bridge_stiffness"].at_bounds({"factor": at}) == ["factor"]


def test_the_report_and_the_terminal_mark_it():
    entry = {"effect": "damping", "status": "ok", "parameters": {"ratio": 0.06},
             "intervals": {"ratio": [0.055, 0.06]}, "at_bound": ["ratio"],
             "holdout_after": 0.1, "shrink": 0.2, "explained": 0.5, "z": 9.0}
    row = _candidate_table([entry])[-1]
    assert "ratio = 0.06 [0.055, 0.06] (**at the end of its physical range**)" in row
    plain = _candidate_table([{**entry, "at_bound": []}])[-1]
    assert "physical range" not in plain
    report = {"verdict": "damping", "confounded_with": [], "remaining": "none",
              "verdicts": [{**entry, "share": 0.9}],
              "location": {"sensor": "mid", "channel": "acceleration", "window": "forced",
                           "band_hz": [2.4, 6.1]},
              "gap": {"holdout_before": 0.3, "holdout_after": 0.1}, "noise_floor": {}}
    assert "ratio = 0.06 [0.055, 0.06] (at the end of its range)" in report_summary(report)

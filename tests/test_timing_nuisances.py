"""The effects the timing is fitted beside (master/diagnosis/timing_nuisances.py): their
columns are the prediction's change per unit of each parameter, also where the model
sits at the edge of a parameter's physical range (a damping ratio found at 0.06 made the
probe at 1.2 × 0.06 refuse the whole diagnosis of an independent-field campaign)."""
import numpy as np
import pytest

from master.diagnosis.effects import CATALOGUE, apply_effect
from master.diagnosis.models import simulate
from master.diagnosis.timing_nuisances import PROBES, EffectNuisances
from test_diagnosis_channels import V1, _clean, _context, _noisy, _setup


@pytest.mark.parametrize("edge", [{"damping": {"ratio": 0.06}},
                                  {"bridge_stiffness": {"factor": 1.4}},
                                  {"damping": {"ratio": 0.004}, "payload": {"mass_per_car_kg": 0.0}}])
def test_columns_at_the_edge_of_a_range_are_finite_differences(edge):
    base, sensors = _setup("KO30", "R")
    model = base
    for effect_id, params in edge.items():
        model = apply_effect(model, effect_id, params)
    ctx = _context(model, sensors, _noisy(_clean(model, sensors, V1, (50, 60)), V1, seed=1))
    passage = ctx.passages[0]
    baseline = simulate(model, passage)
    nuisances = EffectNuisances.for_setup(model)
    assert {"damping", "bridge_stiffness", "payload"} <= set(nuisances.names)
    cols = nuisances.columns(passage, baseline)
    assert cols.shape == baseline.shape + (len(nuisances.names),)
    assert np.all(np.isfinite(cols))
    # each column is the change per unit of its parameter: against a central difference of
    # half the probe's step about the model (the responses are smooth in these parameters)
    own = {"damping": model.bridge.damping_ratio, "bridge_stiffness": 1.0, "payload": 0.0}
    for k, name in enumerate(nuisances.names):
        if name not in own:
            continue
        key = PROBES[name][0]
        h = 0.1 * own[name] if name == "damping" else 0.5 * (PROBES[name][1])
        if name == "payload":      # a lighter car than the model's is no physical train
            lo, hi = own[name], own[name] + 2 * h
        else:
            lo, hi = own[name] - h, own[name] + h
        up, down = (simulate(CATALOGUE[name].apply(model, {key: v}, check_range=False), passage)
                    for v in (hi, lo))
        expected = ((up - down) / (hi - lo)).ravel()
        col = cols[:, :, k].ravel()
        # the same direction and the same scale per unit (a probe step or sign wrong, a
        # column per percent instead of per unit, would be off by far more); the 1 % probe
        # of a 10 s record is not linear to better than ~20 % in its acceleration's phase
        corr = col @ expected / (np.linalg.norm(col) * np.linalg.norm(expected))
        scale = col @ expected / (expected @ expected)
        assert corr > 0.95 and 0.8 < scale < 1.25, (name, corr, scale)

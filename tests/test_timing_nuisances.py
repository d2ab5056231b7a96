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
    for k, name in enumerate(nuisances.names):
        if name not in PROBES:
            continue
        params, step = nuisances._probe(name)
        probed = simulate(CATALOGUE[name].apply(model, params, check_range=False), passage)
        np.testing.assert_allclose(cols[:, :, k], (probed - baseline) / step, rtol=0, atol=1e-12 *
                                   np.max(np.abs(probed - baseline)) / abs(step))
        assert np.max(np.abs(cols[:, :, k])) > 0, name          # each effect is felt

"""The sim-to-real diagnosis on a continuous span (two fields): the catalogue effects change
the model as closed forms written here say, the campaign format carries the continuous-span
overrides and round-trips them, synth writes such a campaign, and a small diagnosis on it
names the hidden bridge_stiffness.

Spans are seeded random layouts on the KO30 preset (field lengths, EI and mass per field,
element counts, rigid or elastic supports).  SI units; deflections positive downward.
"""
import argparse
import json
import math

import numpy as np
import pytest
from scipy.sparse.linalg import spsolve

from bridge_fmu import BridgeModel
from bridge_fmu.variables import span_parameter_values
from master.analysis import quasi_static_displacement
from master.diagnosis.campaign import CampaignError, read_campaign, write_campaign
from master.diagnosis.commands import add_diagnosis_parsers
from master.diagnosis.effects import CATALOGUE, apply_effect, fmu_parameters, passage_scenario
from master.diagnosis.effects.span import RIGID_START_N_PER_M, model_support_stiffness
from master.diagnosis.synth import (FieldSettings, SynthError, answer_path_for, base_setup,
                                    sensor_layout, span_spec, synthesize)
from master.reference.monolithic import run_monolithic

SEEDS = (0, 1, 2)
STEP_S = 0.004                       # KO30's step


def _layout(seed: int, elastic: bool = True) -> dict:
    """A random two-field span on KO30: lengths 10..18 m, EI 0.8..2e10 N·m² and mass
    2500..4500 kg/m per field, 6..12 elements per field, and (``elastic``) each support
    rigid or elastic (3e8..3e9 N/m) at random, at least one elastic."""
    rng = np.random.default_rng(seed)
    spans = [float(round(v, 2)) for v in rng.uniform(10.0, 18.0, 2)]
    out = {"preset": "KO30", "spans_m": spans,
           "bending_stiffness_N_m2": [float(v) for v in rng.uniform(0.8e10, 2.0e10, 2)],
           "mass_per_m_kg_m": [float(v) for v in rng.uniform(2500.0, 4500.0, 2)],
           "n_elements": [int(v) for v in 2 * rng.integers(3, 7, 2)]}     # even: a mid node
    if elastic:
        k = [math.inf if r < 0.5 else float(s) for r, s in
             zip(rng.random(3), rng.uniform(3e8, 3e9, 3))]
        if all(math.isinf(v) for v in k):
            k[1] = 1e9
        out["support_stiffness_N_per_m"] = k
    return out


def _setup(seed: int, elastic: bool = True, model: str = "tmo", composition: str = "R"):
    layout = _layout(seed, elastic)
    spans = layout["spans_m"]
    sensors = (0.5 * spans[0], spans[0] + 0.5 * spans[1], 0.3 * spans[0])
    return base_setup(layout, composition, model, sensors_x_m=sensors)


def _frequencies(bridge, count=4):
    return BridgeModel(bridge, STEP_S).natural_frequencies_hz(count)


# -- the span effects -------------------------------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS)
def test_bridge_stiffness_scales_every_fields_EI_and_the_frequencies_by_its_root(seed):
    setup = _setup(seed, elastic=False)
    k = 1.0 + 0.3 * np.random.default_rng(100 + seed).uniform(-1.0, 1.0)
    out = apply_effect(setup, "bridge_stiffness", {"factor": k}).bridge
    np.testing.assert_allclose(out.field_bending_stiffness_N_m2,
                               k * np.array(setup.bridge.field_bending_stiffness_N_m2), rtol=1e-15)
    assert out.field_mass_kg_m == setup.bridge.field_mass_kg_m
    assert out.spans_m == setup.bridge.spans_m and out.n_elements == setup.bridge.n_elements
    # rigid supports: K is linear in EI, M unchanged, so every ω scales by √k
    np.testing.assert_allclose(_frequencies(out), math.sqrt(k) * _frequencies(setup.bridge),
                               rtol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_bridge_stiffness_leaves_the_bearing_springs_alone(seed):
    """On elastic supports K(k·EI) − k·K(EI) = (1 − k)·S: diagonal, the bearing springs at
    the elastic supports' deflections and nothing else."""
    setup = _setup(seed, elastic=True)
    k = 1.3
    out = apply_effect(setup, "bridge_stiffness", {"factor": k}).bridge
    model_old, model_new = BridgeModel(setup.bridge, STEP_S), BridgeModel(out, STEP_S)
    D = (model_new.K - k * model_old.K).toarray()
    scale = np.abs(model_old.K).max()
    assert np.abs(D - np.diag(np.diag(D))).max() < 1e-12 * scale
    expected = np.zeros(D.shape[0])
    nodes = np.concatenate([[0], np.cumsum(setup.bridge.field_n_elements)])
    for node, stiffness in zip(nodes, setup.bridge.support_stiffnesses_N_per_m):
        row = model_old.mesh.free_index[2 * node]
        if math.isfinite(stiffness):
            expected[row] = (1.0 - k) * stiffness
        else:
            assert row < 0                               # a rigid support's DOF is removed
    np.testing.assert_allclose(np.diag(D), expected, atol=1e-12 * scale)
    assert out.support_stiffness_N_per_m == setup.bridge.support_stiffness_N_per_m


def _point_load_deflection(spans, ei, k, a, x):
    """Deflection [m] at x of two fields (supports at 0, L1, L on springs k = (k0, k1, k2)
    [N/m], inf = rigid; EI per field) under a unit downward load at a: force method with the
    inner reaction X as the redundant, on the simply supported beam over the end springs.

    δ(x, a) = ∫ m_a·m_x/EI dξ (the simply supported beam's unit-load moments, exact by
    Simpson's rule between the breakpoints, where the integrand is quadratic) plus the rigid
    motion of the end springs' settlements; compatibility at the inner support:
    δ(L1, a) − X·δ(L1, L1) = X/k1."""
    L1, L = spans[0], spans[0] + spans[1]

    def moment(xi, p):
        return np.where(xi <= p, xi * (L - p) / L, p * (L - xi) / L)

    def ei_of(xi):
        return np.where(xi < L1, ei[0], ei[1])

    def delta(x, p):
        cuts = sorted({0.0, p, x, L1, L})
        total = 0.0
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            if hi - lo <= 0:
                continue
            xs = np.array([lo, 0.5 * (lo + hi), hi])
            mid = 0.5 * (lo + hi)
            f = moment(xs, p) * moment(xs, x) / ei_of(np.full(3, mid))
            total += (hi - lo) / 6.0 * (f[0] + 4 * f[1] + f[2])
        r0, r2 = (L - p) / L, p / L
        s0 = 0.0 if math.isinf(k[0]) else r0 / k[0]
        s2 = 0.0 if math.isinf(k[2]) else r2 / k[2]
        return total + s0 * (1 - x / L) + s2 * x / L

    flex1 = 0.0 if math.isinf(k[1]) else 1.0 / k[1]
    X = delta(L1, a) / (delta(L1, L1) + flex1)
    return delta(x, a) - X * delta(x, L1)


@pytest.mark.parametrize("seed", SEEDS)
def test_support_flexibility_makes_every_support_elastic_as_the_force_method_says(seed):
    setup = _setup(seed, elastic=True)
    rng = np.random.default_rng(200 + seed)
    k = float(10 ** rng.uniform(8.0, 9.5))
    out = apply_effect(setup, "support_flexibility", {"stiffness_N_per_m": k}).bridge
    assert out.support_stiffnesses_N_per_m == (k, k, k)            # ends and the inner one
    assert out.field_bending_stiffness_N_m2 == setup.bridge.field_bending_stiffness_N_m2
    assert out.transition_m == out.support_transition_m             # elastic end bearings
    model = BridgeModel(out, STEP_S)
    spans, ei = out.field_lengths_m, out.field_bending_stiffness_N_m2
    nodes_x = model.mesh.node_x_m
    for field in (0, 1):
        start = out.support_positions_m[field]
        a = start + float(rng.uniform(0.1, 0.9)) * spans[field]     # inside an element
        u = spsolve(model.K.tocsc(), model.load_vector(np.array([a]), np.array([1.0e5])))
        for x in nodes_x[1:-1:3]:                                    # nodes: exact (Tong)
            dofs, n, _, _ = model.mesh.interpolation([float(x)])
            w_fe = float(n[0] @ u[dofs[0]])
            w_cf = 1.0e5 * _point_load_deflection(spans, ei, (k, k, k), a, float(x))
            assert w_fe == pytest.approx(w_cf, rel=1e-9, abs=1e-12 * abs(w_cf) + 1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_support_flexibility_lowers_every_frequency_and_the_fit_starts_from_the_softest(seed):
    """Softer springs make K smaller (Loewner order), so no frequency rises
    (Courant–Fischer), and f1 falls monotonically as the springs soften."""
    setup = _setup(seed, elastic=False)
    f_rigid = _frequencies(setup.bridge)
    previous = f_rigid
    for k in (1e11, 3e9, 1e9, 3e8, 1e8):
        f = _frequencies(apply_effect(setup, "support_flexibility",
                                      {"stiffness_N_per_m": k}).bridge)
        assert np.all(f <= previous * (1 + 1e-12)) and f[0] < previous[0]
        previous = f
    assert previous[0] < 0.9 * f_rigid[0]
    assert model_support_stiffness(setup.bridge) == RIGID_START_N_PER_M
    elastic = _setup(seed, elastic=True).bridge
    assert model_support_stiffness(elastic) == min(elastic.support_stiffnesses_N_per_m)


@pytest.mark.parametrize("seed", SEEDS)
def test_temperature_stiffness_scales_every_field_per_passage(seed):
    from dataclasses import replace
    rng = np.random.default_rng(300 + seed)
    temps = tuple(float(t) for t in rng.uniform(-5.0, 35.0, 3))
    setup = replace(_setup(seed, elastic=False), temperatures_c=temps)
    f20, per_degree = 0.9, -0.004
    out = apply_effect(setup, "temperature_stiffness",
                       {"factor_at_20c": f20, "per_degree": per_degree})
    f_model = _frequencies(setup.bridge, 2)
    ei = np.array(setup.bridge.field_bending_stiffness_N_m2)
    for p, t in enumerate(temps):
        phi = f20 * (1 + per_degree * (t - 20.0))
        span = out.bridge_for(p)
        np.testing.assert_allclose(span.field_bending_stiffness_N_m2, phi * ei, rtol=1e-15)
        np.testing.assert_allclose(_frequencies(span, 2), math.sqrt(phi) * f_model, rtol=1e-9)
        assert passage_scenario(out, 60.0, -0.5, 3.0, passage_index=p).bridge == span
    assert out.bridge == setup.bridge                    # the campaign's span stays


# -- the other effects on a two-field span ----------------------------------------------------

def _run(setup, speed_kmh=120.0, end_s=3.0, time_step_s=None):
    sc = passage_scenario(setup, speed_kmh, -0.5, end_s, time_step_s)
    return sc, run_monolithic(sc, profile=setup.profile, progress=False)


@pytest.fixture(scope="module")
def two_fields():
    return _setup(1, elastic=True)


def test_rail_joint_on_the_second_field_acts_when_the_axles_pass_it(two_fields):
    x_joint = two_fields.bridge.spans_m[0] + 0.6 * two_fields.bridge.spans_m[1]
    sc, base = _run(two_fields)
    _, dip = _run(apply_effect(two_fields, "rail_joint", {"x_m": x_joint, "depth_m": 0.003}))
    diff = dip.sensor_signals("acceleration") - base.sensor_signals("acceleration")
    t_first = (sc.approach_m + x_joint - 0.5) / sc.speed_m_s
    assert np.all(diff[:, base.time_s < t_first - sc.time_step_s] == 0.0)        # causal
    assert np.abs(diff[:, base.time_s > t_first]).max(axis=1).min() > 0.05   # every sensor
    assert fmu_parameters(apply_effect(two_fields, "rail_joint",
                                       {"x_m": x_joint, "depth_m": 0.003}))["bridge"][
        "rail_joint_x_m"] == x_joint
    with pytest.raises(Exception, match="must lie on the span"):
        apply_effect(two_fields, "rail_joint", {"x_m": two_fields.bridge.span_m + 1.0,
                                                "depth_m": 0.003})


def test_entry_step_and_track_irregularity_on_two_fields(two_fields):
    _, base = _run(two_fields)
    _, one = _run(apply_effect(two_fields, "entry_step", {"height_m": 0.002}))
    _, two = _run(apply_effect(two_fields, "entry_step", {"height_m": 0.004}))
    d1 = one.sensor_signals("acceleration") - base.sensor_signals("acceleration")
    d2 = two.sensor_signals("acceleration") - base.sensor_signals("acceleration")
    assert np.abs(d1).max(axis=1).min() > 0.01
    np.testing.assert_allclose(d2, 2.0 * d1, atol=1e-9 * np.abs(d2).max())
    irr = apply_effect(two_fields, "track_irregularity", {"rms_m": 0.001, "seed": 3})
    assert irr.profile.x_end_m == two_fields.bridge.span_m          # over both fields
    _, rough = _run(irr)
    assert np.abs(rough.sensor_signals("acceleration")
                  - base.sensor_signals("acceleration")).max() > 0.01


def test_payload_raises_the_quasi_static_deflection_in_proportion(two_fields):
    sc0 = passage_scenario(two_fields, 20.0, -0.5, 5.0)
    heavy = apply_effect(two_fields, "payload", {"mass_per_car_kg": 8000.0})
    sc1 = passage_scenario(heavy, 20.0, -0.5, 5.0)
    t = np.linspace(0.0, sc0.exit_time_s, 300)
    car = two_fields.train.cars[0]
    q0, q1 = quasi_static_displacement(sc0, t), quasi_static_displacement(sc1, t)
    np.testing.assert_allclose(q1, q0 * (car.total_mass_kg + 8000.0) / car.total_mass_kg,
                               rtol=1e-9, atol=1e-15)
    assert heavy.bridge == two_fields.bridge


def test_damping_sets_the_first_modes_decay_on_two_fields():
    """The diagnosis's damping law (models.band_damping): Rayleigh damping with ξ at the FE
    model's f1 and at the analysis band's limit, so mode 1 decays at ξ; measured by the log
    decrement of the free vibration at the sensor on the longer field (moving forces), at
    a 1 ms step (f1 ≈ 19 Hz: at the preset's 4 ms Newmark's own period elongation shifts
    the decay by ~7 %)."""
    setup = _setup(2, elastic=False, model="mf")
    f = _frequencies(setup.bridge, 2)
    for ratio in (0.01, 0.03):
        s = apply_effect(setup, "damping", {"ratio": ratio})
        assert s.bridge.rayleigh_hz[0] == pytest.approx(f[0], rel=1e-6)
        alpha, beta = s.bridge.rayleigh_coefficients
        w1 = 2 * math.pi * f[0]
        assert alpha / (2 * w1) + beta * w1 / 2 == pytest.approx(ratio, rel=1e-9)
        sc, res = _run(s, speed_kmh=100.0, end_s=4.0, time_step_s=0.001)
        longer = int(np.argmax(s.bridge.spans_m))
        w = res.sensor_signals("displacement")[longer]
        t = res.time_s
        t0 = sc.exit_time_s + 0.3
        cycles = 10
        peaks = [np.abs(w[(t >= a) & (t < a + 1 / f[0])]).max()
                 for a in (t0, t0 + cycles / f[0])]
        xi = -math.log(peaks[1] / peaks[0]) / (2 * math.pi * cycles)
        # mode 2 (f2/f1 ≈ 1.5 on two fields) is damped about as much as mode 1 now, and its
        # remnant beats with mode 1 in the 10 cycles: 10 % (the old law, C = b·K with the
        # preset's f_d, would give ξ·f1/f_d, more than twice ξ here)
        assert xi == pytest.approx(ratio, rel=0.10)


def test_every_catalogue_effect_applies_and_reaches_the_fmu_on_two_fields(two_fields):
    """Each effect's model reaches Bridge.fmu: its span has FMU slot values (a continuous
    span on every support's stiffness), and its effect parameters map as on one field."""
    for effect_id, effect in CATALOGUE.items():
        params = effect.default_parameters(two_fields.bridge.span_m)
        if effect_id == "vehicle_dynamics":
            params = {"model": "mb"}
        setup = two_fields
        if effect_id == "temperature_stiffness":
            from dataclasses import replace
            setup = replace(two_fields, temperatures_c=(10.0,))
        out = apply_effect(setup, effect_id, params)
        values = span_parameter_values(out.bridge_for(0))
        assert values["n_fields"] == 2, effect_id
        stiff = [values[f"support[{i}].stiffness_N_per_m"] for i in (1, 2, 3)
                 if not values[f"support[{i}].rigid"]]
        if effect_id == "support_flexibility":
            assert stiff == [params["stiffness_N_per_m"]] * 3
        if effect_id in ("bridge_stiffness", "temperature_stiffness"):
            phi = params.get("factor", out.stiffness_factor(0))
            assert [values[f"field[{i}].EI_N_m2"] for i in (1, 2)] == pytest.approx(
                [phi * e for e in two_fields.bridge.field_bending_stiffness_N_m2], rel=1e-15)
        if effect_id != "wheel_flat":    # (its Hertz model's damping has no FMU parameter,
            fmu_parameters(out, 0)       # on any span: tests/test_effects.py)


# -- the campaign format ----------------------------------------------------------------------

def _campaign_meta(bridge: dict, sensors) -> dict:
    return {"format": "vbi-campaign/2", "bridge": bridge,
            "train": {"preset": "EN57", "composition": "R"},
            "sensors": [{"id": sid, "x_m": x, "channels": ["displacement", "acceleration"]}
                        for sid, x in sensors],
            "passages": [{"id": "p1", "file": "p1.csv", "speed_kmh": 150.0},
                         {"id": "p2", "file": "p2.csv", "speed_kmh": 170.0}]}


def _noise(meta, span_m, seed=0):
    from vehicle_fmu import Train
    rng = np.random.default_rng(seed)
    base = Train.from_composition("R").axle_base_m()
    out = {}
    for p in meta["passages"]:
        end = (span_m + base) / (p["speed_kmh"] / 3.6) + 2.2
        t = -1.2 + np.arange(int((end + 1.2) * 250.0) + 1) / 250.0
        out[p["id"]] = (t, {f"{s['id']}.{c}": 1e-3 * rng.standard_normal(t.size)
                            for s in meta["sensors"]
                            for c in ("displacement_m", "acceleration_m_s2")})
    return out


def _strict(text):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("seed", SEEDS)
def test_campaign_round_trip_with_continuous_span_overrides(seed, tmp_path):
    layout = _layout(seed, elastic=True)
    spans = layout["spans_m"]
    sensors = [("f1", 0.5 * spans[0]), ("f2", spans[0] + 0.5 * spans[1]), ("q", 0.2 * spans[0])]
    meta = _campaign_meta(dict(layout), sensors)
    signals = _noise(meta, sum(spans), seed)
    c = read_campaign(write_campaign(tmp_path / "a", meta, signals))
    b = c.bridge
    assert b.spans_m == tuple(spans) and b.span_m == pytest.approx(sum(spans), rel=1e-15)
    assert b.field_bending_stiffness_N_m2 == tuple(layout["bending_stiffness_N_m2"])
    assert b.field_mass_kg_m == tuple(layout["mass_per_m_kg_m"])
    assert b.field_n_elements == tuple(layout["n_elements"])
    assert b.support_stiffnesses_N_per_m == tuple(layout["support_stiffness_N_per_m"])
    assert b.sensor_positions_m == tuple(x for _, x in sensors)
    assert b.damping_ratio == 0.0117                          # the preset's, not overridden
    text = (tmp_path / "a" / "campaign.json").read_text()
    written = _strict(text)["bridge"]                          # strict JSON: no Infinity
    assert written["support_stiffness_N_per_m"] == [
        "inf" if math.isinf(v) else v for v in layout["support_stiffness_N_per_m"]]
    # written again from what was read: the same file and the same span
    again = read_campaign(write_campaign(tmp_path / "b", c.raw, signals))
    assert (tmp_path / "b" / "campaign.json").read_text() == text
    assert again.bridge == c.bridge and again.overrides == c.overrides
    # the baseline model of the diagnosis is that span with every sensor
    from master.diagnosis.context import baseline_setup
    from master.diagnosis.models import band_damping
    assert baseline_setup(c, "tmo").bridge == band_damping(c.bridge, c.preset.lowpass_hz)
    # JSON's own Infinity (Python's json writes it) reads as rigid too
    meta_inf = json.loads(json.dumps(meta))
    meta_inf["bridge"]["support_stiffness_N_per_m"] = layout["support_stiffness_N_per_m"]
    (tmp_path / "b" / "campaign.json").write_text(json.dumps(meta_inf))
    assert read_campaign(tmp_path / "b").bridge == c.bridge


DROP = object()           # the key is removed
CONTINUOUS_ERRORS = [
    ("negative field", {"spans_m": [12.0, -15.0]}, r"spans_m\[1\] \(field 2\) = -15.0 must be a positive"),
    ("EI count", {"spans_m": [12.0, 15.0], "bending_stiffness_N_m2": [1e10, 1e10, 1e10]},
     r"bending_stiffness_N_m2 = \[.*\] needs 2 values \(one per field\), got 3"),
    ("per-field without spans", {"spans_m": DROP, "mass_per_m_kg_m": [3000.0, 4000.0]},
     r"bridge.mass_per_m_kg_m: gives 2 values \(one per field\) but the span has one field: "
     "give spans_m"),
    ("support count", {"spans_m": [12.0, 15.0], "support_stiffness_N_per_m": [1e9, 1e9]},
     r"needs 3 values \(one per support\), got 2"),
    ("support word", {"spans_m": [12.0, 15.0], "support_stiffness_N_per_m": ["inf", "soft", "inf"]},
     r"support_stiffness_N_per_m\[1\]: 'soft' is not a stiffness: give a number \[N/m\] or 'inf'"),
    ("elements", {"spans_m": [12.0, 15.0], "n_elements": [8, 9.5]},
     r"n_elements\[1\] \(field 2\) = 9.5 must be an integer >= 2"),
    ("nested", {"spans_m": [12.0, [15.0]]}, r"bridge.spans_m\[1\]: \[15.0\] must be a number"),
    ("scalar spans", {"spans_m": 27.0}, r"spans_m = 27.0 must be a sequence, one value per field"),
    ("array damping", {"spans_m": [12.0, 15.0], "damping_ratio": [0.01, 0.02]},
     r"bridge.damping_ratio: \[0.01, 0.02\] must be one number"),
    ("contradicting span", {"spans_m": [12.0, 15.0], "span_m": 30.0},
     r"span_m = 30.0 contradicts spans_m \[12.0, 15.0\]"),
    ("null", {"spans_m": None}, r"bridge.spans_m: None must be a number or an array"),
]


@pytest.mark.parametrize("label,change,message", CONTINUOUS_ERRORS,
                         ids=[c[0] for c in CONTINUOUS_ERRORS])
def test_bad_continuous_span_overrides_are_named(label, change, message, tmp_path):
    good = _campaign_meta({"preset": "KO30", "spans_m": [12.0, 15.0]}, [("f1", 6.0)])
    signals = _noise(good, 27.0)
    folder = write_campaign(tmp_path / "c", good, signals)
    meta = json.loads(json.dumps(good))
    for key, value in change.items():
        if value is DROP:
            meta["bridge"].pop(key)
        else:
            meta["bridge"][key] = value
    (folder / "campaign.json").write_text(json.dumps(meta))
    with pytest.raises(CampaignError, match=message) as err:
        read_campaign(folder)
    assert f"campaign {folder}:" in str(err.value)
    with pytest.raises(CampaignError, match=message):       # the writer refuses it too
        write_campaign(tmp_path / "d", meta, signals)
    assert not (tmp_path / "d").exists()


def test_a_sensor_beyond_the_whole_length_is_refused(tmp_path):
    meta = _campaign_meta({"preset": "KO30", "spans_m": [12.0, 15.0]}, [("f1", 6.0), ("out", 27.5)])
    with pytest.raises(CampaignError, match=r"sensor 'out' at x_m = 27.5 m lies beyond the span "
                                            r"\[0, 27\] m"):
        write_campaign(tmp_path / "c", meta, _noise(meta, 27.0))


# -- synth --------------------------------------------------------------------------------------

CHEAP = FieldSettings(substeps=2, sample_rate_hz=250.0)
TWO_FIELDS = '{preset = "KO30", spans_m = [12.0, 15.0], n_elements = [8, 10]}'


def test_span_spec_takes_inline_toml_a_file_and_a_dict(tmp_path):
    inline = span_spec('{preset = "KO30", spans_m = [12.0, 15.0], '
                       'support_stiffness_N_per_m = [inf, 2e9, inf]}')
    assert inline.parameters.support_stiffnesses_N_per_m == (math.inf, 2e9, math.inf)
    assert inline.table() == {"preset": "KO30", "spans_m": [12.0, 15.0],
                              "support_stiffness_N_per_m": ["inf", 2e9, "inf"]}
    toml = tmp_path / "span.toml"
    toml.write_text('[bridge]\npreset = "KO30"\nspans_m = [12.0, 15.0]\n'
                    'support_stiffness_N_per_m = [inf, 2e9, inf]\n')
    assert span_spec(toml) == inline == span_spec(
        {"preset": "KO30", "spans_m": [12.0, 15.0],
         "support_stiffness_N_per_m": [math.inf, 2e9, math.inf]})
    assert span_spec("KO30", {"spans_m": [12.0, 15.0]}).parameters.n_fields == 2
    for bad, message in [('{preset = "KO30", sensors = [{x_m = 1.0}]}', "give sensors with"),
                         ('{spans_m = [1.0, 2.0]}', "needs a preset"),
                         ('{preset = "KO31"}', "KO31"),
                         ('{preset = KO30}', "not an inline TOML table"),
                         (str(tmp_path / "none.toml"), "does not exist"),
                         ('{preset = "KO30", spans_m = [12.0, 0.0]}',
                          r"spans_m\[1\] \(field 2\) = 0.0 must be a positive")]:
        with pytest.raises(SynthError, match=message):
            span_spec(bad)


def test_sensor_layouts_on_a_continuous_span():
    bridge = span_spec('{preset = "KO30", spans_m = [15.0, 15.0]}').parameters
    assert sensor_layout(None, bridge.span_m, bridge=bridge)[0].x_m == 7.5   # not the pier
    fields = sensor_layout("fields", bridge.span_m, bridge=bridge)
    assert [(s.id, s.x_m) for s in fields] == [("f1", 7.5), ("f2", 22.5)]


def _parser():
    parser = argparse.ArgumentParser()
    add_diagnosis_parsers(parser.add_subparsers(dest="command"))
    return parser


def test_synth_command_writes_a_campaign_on_a_continuous_span(tmp_path):
    """`synth --bridge '{inline TOML}'`: the campaign carries the span, the old field runs
    it (the inner support sensor records its offset alone: it is rigid), the answer says it."""
    out = tmp_path / "camp"
    args = _parser().parse_args([
        "synth", "--bridge", TWO_FIELDS, "--train", "R", "--speeds", "150,170",
        "--sensors", "f1:6:disp,acc", "pier:12:disp", "f2:0.75L:acc",
        "--effect", "bridge_stiffness", "factor=1.2", "--substeps", "2", "--sample-rate", "250",
        "--noise-disp", "0", "--noise-acc", "0", "-o", str(out)])
    assert args.execute(args) == 0
    c = read_campaign(out)
    assert c.bridge.spans_m == (12.0, 15.0) and c.bridge.field_n_elements == (8, 10)
    assert [s.x_m for s in c.sensors] == [6.0, 12.0, 20.25]
    meta = _strict((out / "campaign.json").read_text())
    assert meta["bridge"] == {"preset": "KO30", "spans_m": [12.0, 15.0], "n_elements": [8, 10]}
    answer = json.loads(answer_path_for(out).read_text())
    assert answer["bridge"] == "KO30"
    assert answer["bridge_overrides"] == {"spans_m": [12.0, 15.0], "n_elements": [8, 10]}
    for p, offsets in zip(c.passages, answer["displacement_offsets_m"]):
        pier = p.signal("pier", "displacement")
        assert np.all(pier == offsets["pier"])                    # a rigid inner support
        assert (p.signal("f1", "displacement") - offsets["f1"]).max() > 1e-5
    with pytest.raises(SynthError, match="independent.*preset span only"):
        synthesize(tmp_path / "ind", TWO_FIELDS, "R", (150,), (), 1, CHEAP, field="independent")
    assert not (tmp_path / "ind").exists()


# -- a small diagnosis end to end ---------------------------------------------------------------

def test_diagnosis_names_bridge_stiffness_on_two_fields(tmp_path):
    """Three passages of one car, three sensors on two short fields (12 m and 15 m, EI per
    field), EI 25 % above the model's in both fields: the diagnosis names bridge_stiffness
    with its factor, over damping and an entry step."""
    from master.diagnosis.diagnose import diagnose
    span = ('{preset = "KO30", spans_m = [12.0, 15.0], n_elements = [8, 10], '
            'bending_stiffness_N_m2 = [1.2e10, 1.6e10]}')
    folder = tmp_path / "stiff"
    synthesize(folder, span, "R", (140, 160, 180), [("bridge_stiffness", {"factor": 1.25})], 2,
               CHEAP, sensors=["f1:6:disp,acc", "f2:19.5:disp,acc", "q:9:acc"])
    report = diagnose(folder, None, scheduler="serial",      # old field: no chain to calibrate
                      candidates=["bridge_stiffness", "damping", "entry_step"],
                      figures=False, check_fmus=False, timing=False)
    assert report["verdict"] == "bridge_stiffness", report["candidates"]
    assert [v["effect"] for v in report["verdicts"]] == ["bridge_stiffness"]
    found = report["verdicts"][0]
    assert found["parameters"]["factor"] == pytest.approx(1.25, rel=0.03)
    low, high = found["intervals"]["factor"]
    assert low < found["parameters"]["factor"] < high
    assert report["gap"]["holdout_after"] < 0.3 * report["gap"]["holdout_before"]
    assert report["location"]["sensor"] in ("f1", "f2", "q")

"""Verification of the span model (bridge_fmu): modes, damping, statics, moving force.

Vertical quantities are positive downward; SI units throughout.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.linalg import spsolve

from bridge_fmu import BridgeModel, BridgeParameters, BridgeState, PRESETS, bridge_preset
from bridge_fmu.errors import BridgeInputError, BridgeParameterError

# --------------------------------------------------------------------------
# helpers


def static_deflection(model: BridgeModel, x_load_m, force_N, x_out_m) -> np.ndarray:
    """Static deflection [m] at ``x_out_m`` under point forces, from K u = f."""
    f = model.load_vector(np.atleast_1d(x_load_m), np.atleast_1d(force_N))
    u = spsolve(model.K.tocsc(), f)
    state = BridgeState(u, np.zeros_like(u), np.zeros_like(u))
    return model.deflection_at(state, np.atleast_1d(x_out_m))


def midspan_influence_m_per_N(a_m, span_m, ei_N_m2):
    """Mid-span deflection [m/N] of a simply supported beam under a unit load at a [m]."""
    a = np.asarray(a_m, dtype=float)
    a = np.where(a <= 0.5 * span_m, a, span_m - a)
    on = (a >= 0.0) & (a <= 0.5 * span_m)
    return np.where(on, a * (3.0 * span_m**2 - 4.0 * a**2) / (48.0 * ei_N_m2), 0.0)


def fryba_midspan_m(t_s, span_m, ei_N_m2, mass_per_m, speed_m_s, force_N, n_modes=199):
    """Frýba's modal series: mid-span deflection [m] of an undamped simply supported
    beam crossed by a constant force, during the passage and in the free vibration after.

    Mode n: q̈ + ω_n² q = (2P/(mL))·sin(Ω_n t) for t ≤ L/c (Ω_n = nπc/L), then free;
    the resonant case Ω_n = ω_n uses the limit (sin ωt − ωt·cos ωt)/(2ω²).
    Only odd modes move the mid-span.
    """
    t = np.asarray(t_s, dtype=float)
    T = span_m / speed_m_s
    F = 2.0 * force_N / (mass_per_m * span_m)
    w = np.zeros_like(t)
    for n in range(1, n_modes + 1, 2):
        wn = (n * math.pi / span_m) ** 2 * math.sqrt(ei_N_m2 / mass_per_m)
        On = n * math.pi * speed_m_s / span_m

        def q_and_rate(tt):
            if abs(wn - On) < 1e-12 * wn:
                c = F / (2.0 * wn**2)
                return (c * (np.sin(wn * tt) - wn * tt * np.cos(wn * tt)),
                        c * wn**2 * tt * np.sin(wn * tt))
            c = F / (wn**2 - On**2)
            return (c * (np.sin(On * tt) - On / wn * np.sin(wn * tt)),
                    c * On * (np.cos(On * tt) - np.cos(wn * tt)))

        q_forced, _ = q_and_rate(np.minimum(t, T))
        qT, vT = q_and_rate(np.asarray(T))
        q_free = qT * np.cos(wn * (t - T)) + vT / wn * np.sin(wn * (t - T))
        w += np.where(t <= T, q_forced, q_free) * math.sin(0.5 * n * math.pi)
    return w


# --------------------------------------------------------------------------
# 1. modes, damping, statics


@pytest.mark.parametrize("name", ["KO30", "Radunia"])
def test_first_frequency_matches_study_fe_value(name):
    preset = bridge_preset(name)
    model = BridgeModel(preset.parameters, preset.time_step_s)
    f1 = model.natural_frequencies_hz(1)[0]
    # study: KO30 4.06 Hz, Radunia 21.91 Hz (measured here: 4.0597, 21.9091)
    assert f1 == pytest.approx(preset.study_fe_f1_hz, rel=2e-3)
    # the 40-element mesh is converged against Euler–Bernoulli theory
    assert f1 == pytest.approx(preset.parameters.analytic_frequency_hz(1), rel=1e-6)


@pytest.mark.parametrize("name", ["KO30", "Radunia"])
def test_higher_modes_follow_n_squared(name):
    preset = bridge_preset(name)
    f = BridgeModel(preset.parameters, preset.time_step_s).natural_frequencies_hz(5)
    n = np.arange(1, 6)
    np.testing.assert_allclose(f / f[0], n**2, rtol=1e-2)
    # and each mode agrees with the beam theory, not just the ratio
    np.testing.assert_allclose(
        f, [preset.parameters.analytic_frequency_hz(k) for k in n], rtol=1e-3)


@pytest.mark.parametrize("name, printed", [("KO30", "9.150e-4"), ("Radunia", "1.492e-4")])
def test_damping_coefficient_reproduces_study(name, printed):
    preset = bridge_preset(name)
    b = preset.parameters.stiffness_damping_s
    assert preset.study_b_s == float(printed)
    # ξ1/(π·f1): KO30 9.1504e-4 s, Radunia 1.49253e-4 s.  The study's numbers agree to
    # all printed digits if truncated (Radunia would round to 1.493e-4), so the
    # test allows one unit of the last printed digit, below.
    unit = 10.0 ** (math.floor(math.log10(abs(b))) - 3)
    assert 0.0 <= b - float(printed) < unit
    model = BridgeModel(preset.parameters, preset.time_step_s)
    assert model.b == b
    # C = b·K gives the measured damping ratio at the measured frequency
    assert b * math.pi * preset.measured_f1_hz == pytest.approx(preset.parameters.damping_ratio,
                                                                rel=1e-12)


def test_static_midspan_deflection_under_point_load():
    p = bridge_preset("KO30").parameters
    model = BridgeModel(p, 0.004)
    P, L, EI = 1.0e5, p.span_m, p.bending_stiffness_N_m2
    w = static_deflection(model, 0.5 * L, P, 0.5 * L)[0]
    # Hermite elements are nodally exact for point loads
    assert w == pytest.approx(P * L**3 / (48.0 * EI), rel=1e-10)
    # ... also for loads between nodes: the mid-span influence line
    a = np.array([0.3, 7.31, 11.0, 19.87, 29.5])
    w_a = [static_deflection(model, ai, P, 0.5 * L)[0] for ai in a]
    np.testing.assert_allclose(w_a, P * midspan_influence_m_per_N(a, L, EI), rtol=1e-9)


@pytest.mark.parametrize("k_s", [2.0e8, 5.0e9])
def test_elastic_supports_soften_by_bearing_compression(k_s):
    rigid = bridge_preset("KO30").parameters
    soft = rigid.with_overrides(support_stiffness_N_per_m=k_s)
    P, L = 1.0e5, rigid.span_m
    w_rigid = static_deflection(BridgeModel(rigid, 0.004), 0.5 * L, P, 0.5 * L)[0]
    w_soft = static_deflection(BridgeModel(soft, 0.004), 0.5 * L, P, 0.5 * L)[0]
    # each bearing carries P/2 and compresses by P/(2·k_s); the mid-span follows rigidly
    assert w_soft - w_rigid == pytest.approx(P / (2.0 * k_s), rel=1e-9)
    # off-centre load: bearings carry P·(L−a)/L and P·a/L, mid-span sees their mean
    a = 8.0
    d_rigid = static_deflection(BridgeModel(rigid, 0.004), a, P, 0.5 * L)[0]
    d_soft = static_deflection(BridgeModel(soft, 0.004), a, P, 0.5 * L)[0]
    assert d_soft - d_rigid == pytest.approx(0.5 * (P * (L - a) / L + P * a / L) / k_s, rel=1e-9)


# --------------------------------------------------------------------------
# 2. moving constant force against Frýba's series


def _undamped_ko30_span(n_elements: int) -> BridgeParameters:
    p = bridge_preset("KO30").parameters
    return p.with_overrides(damping_ratio=0.0, n_elements=n_elements, name="KO30 undamped")


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
def test_fryba_series_reproduces_quoted_daf(alpha):
    """The reference implementation itself reproduces Frýba's printed values."""
    quoted = {0.1: 1.0965, 0.5: 1.7054, 1.0: 1.548}[alpha]
    p = _undamped_ko30_span(40)
    L, EI, m = p.span_m, p.bending_stiffness_N_m2, p.mass_per_m_kg_m
    f1 = p.analytic_frequency_hz(1)
    c = alpha * 2.0 * f1 * L
    t = np.linspace(0.0, L / c + 1.0 / f1, 40_001)
    daf = fryba_midspan_m(t, L, EI, m, c, 1.0).max() / (L**3 / (48.0 * EI))
    assert daf == pytest.approx(quoted, rel=5e-4)


@pytest.mark.parametrize("alpha, quoted", [(0.1, 1.0965), (0.5, 1.7054), (1.0, 1.548)])
def test_moving_force_daf_matches_fryba(alpha, quoted):
    """DAF = max w(L/2) / (P·L³/48EI) over the passage and one period of free vibration.

    Discretisation: the mid-span response is mode 1 plus a few per cent of
    modes 3 and 5; 20 Hermite elements give those frequencies within 0.1 %
    (mode 5 is the 10th eigenvalue of a 40-DOF model).  The step is T1/200:
    Newmark's period error (ω1·h)²/12 is 8e-5 and the sampled maximum lies
    within 1 − cos(π/200) ≈ 1e-4 of the true peak; it also keeps the force
    within one element per step (c·h = 0.30 m at α = 1, elements of 1.5 m).  At α = 1 the maximum occurs after the force has left, so the
    free vibration must be included (measured: 1.0968, 1.7048, 1.5490).
    """
    p = _undamped_ko30_span(20)
    L, EI, m = p.span_m, p.bending_stiffness_N_m2, p.mass_per_m_kg_m
    f1 = p.analytic_frequency_hz(1)
    c = alpha * 2.0 * f1 * L
    h = 1.0 / (200.0 * f1)
    model = BridgeModel(p, h)
    model.check_passing(c)
    P = 1.0e5
    t_end = L / c + 1.0 / f1
    n_steps = int(math.ceil(t_end / h))
    state = model.initial_state()
    w = np.zeros(n_steps + 1)
    for k in range(1, n_steps + 1):
        state = model.step(state, np.array([c * k * h]), np.array([P]), k * h)
        w[k] = model.sensor(state)[0]
    w_static = P * L**3 / (48.0 * EI)
    daf = w.max() / w_static
    assert daf == pytest.approx(quoted, rel=1e-2)
    # tighter: against the series over the same window, sample by sample
    t = np.arange(n_steps + 1) * h
    series = fryba_midspan_m(t, L, EI, m, c, P)
    assert daf == pytest.approx(series.max() / w_static, rel=2e-3)
    assert np.max(np.abs(w - series)) < 5e-3 * series.max()


# --------------------------------------------------------------------------
# state, stepping and bad input


def test_bridge_state_vector_round_trip_and_restart():
    p = bridge_preset("Radunia").parameters
    model = BridgeModel(p, 0.002)
    state = model.initial_state()
    for k in range(1, 30):
        state = model.step(state, np.array([0.3 * k, 0.3 * k - 2.5]), np.array([8e4, 8e4]), k * 0.002)
    restored = BridgeState.from_vector(state.as_vector())
    for a, b in ((state.u, restored.u), (state.v, restored.v), (state.a, restored.a)):
        np.testing.assert_array_equal(a, b)
    assert restored.as_vector().shape == (3 * model.n_dofs,)
    x, F = np.array([9.3]), np.array([8e4])
    np.testing.assert_array_equal(model.step(state, x, F).u, model.step(restored, x, F).u)


def test_unloaded_span_stays_at_rest_and_forces_off_span_do_nothing():
    model = BridgeModel(bridge_preset("KO30").parameters, 0.004)
    state = model.step(model.initial_state(), np.array([-3.0, 31.0]), np.array([1e5, 1e5]))
    assert np.all(state.u == 0.0) and np.all(state.v == 0.0) and np.all(state.a == 0.0)


def test_newmark_step_conserves_energy_without_damping():
    """Average acceleration is non-dissipative: an undamped free vibration keeps its energy."""
    p = _undamped_ko30_span(20)
    model = BridgeModel(p, 0.002)
    state = model.initial_state()
    for k in range(1, 40):  # push with a force, then release
        state = model.step(state, np.array([15.0]), np.array([1e5]), k * 0.002)

    def energy(s):
        return 0.5 * s.v @ (model.M @ s.v) + 0.5 * s.u @ (model.K @ s.u)

    state = model.step(state, np.array([15.0]), np.array([0.0]))  # release (work ½·P·Δu)
    e0 = energy(state)
    for _ in range(500):
        state = model.step(state, np.array([15.0]), np.array([0.0]))
    assert energy(state) == pytest.approx(e0, rel=1e-9)


def test_repeated_steps_from_one_state_match_the_newmark_formula():
    """An implicit coupling steps again from a restored state with new forces (and the
    model caches the history part per state): every step must equal Newmark written out."""
    p = bridge_preset("KO30").parameters
    model = BridgeModel(p, 0.004)
    rng = np.random.default_rng(3)

    def reference(state, x, F):
        dofs, n, _, _ = model.mesh.interpolation(x)
        load = np.zeros(model.n_dofs)
        np.add.at(load, dofs.ravel(), (n * F[:, None]).ravel())
        return model.complete_step(state, model.solve(model.history_rhs(state) + load))

    s0 = model.step(model.initial_state(), np.array([10.0, 12.5]), np.array([9e4, 9e4]))
    s1 = model.step(s0, np.array([10.03, 12.53]), np.array([9.1e4, 8.9e4]))
    x = np.array([-1.0, 10.06, 12.56, 31.0])          # two axles off the span
    for state in (s1, s0, s1, s1.copy()):              # back and forth, and an equal copy
        F = 9e4 + 1e3 * rng.standard_normal(4)
        new = model.step(state, x, F)
        ref = reference(state, x, F)
        np.testing.assert_allclose(new.uva, ref.uva, rtol=1e-12, atol=1e-18)
        assert not new.uva.flags.writeable            # states are immutable
    rail = model.rail_response(s1, x, 7.2)
    dofs, n, dn, _ = model.mesh.interpolation(x)
    w = (n * s1.u[dofs]).sum(axis=1)
    v = (n * s1.v[dofs]).sum(axis=1) + 7.2 * (dn * s1.u[dofs]).sum(axis=1)
    np.testing.assert_allclose(rail.w_m, w, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(rail.v_m_s, v, rtol=1e-12, atol=1e-18)


_GOOD = dict(span_m=30.0, mass_per_m_kg_m=3000.0, bending_stiffness_N_m2=1.6e10,
             damping_ratio=0.01, damping_frequency_hz=4.0)


@pytest.mark.parametrize("key, value", [
    ("mass_per_m_kg_m", 0.0), ("mass_per_m_kg_m", -3000.0),
    ("bending_stiffness_N_m2", 0.0), ("bending_stiffness_N_m2", -1.0e10),
    ("span_m", 0.0), ("span_m", -30.0), ("span_m", math.inf), ("span_m", math.nan),
    ("damping_frequency_hz", 0.0), ("damping_ratio", -0.1), ("damping_ratio", 1.0),
    ("support_stiffness_N_per_m", 0.0), ("support_stiffness_N_per_m", -1.0),
    ("n_elements", 1), ("n_elements", 40.0), ("sensor_x_m", -0.5), ("sensor_x_m", 30.5),
])
def test_bad_span_parameter_is_a_named_error(key, value):
    with pytest.raises(BridgeParameterError) as info:
        BridgeParameters(**dict(_GOOD, **{key: value}))
    assert info.value.name == key
    assert key in str(info.value) and repr(value) in str(info.value)


@pytest.mark.parametrize("h", [0.0, -0.004, math.nan, math.inf])
def test_bad_time_step_is_a_named_error(h):
    with pytest.raises(BridgeParameterError) as info:
        BridgeModel(BridgeParameters(**_GOOD), h)
    assert info.value.name == "time_step_s" and "time_step_s" in str(info.value)


def test_too_coarse_time_step_for_element_passing():
    model = BridgeModel(BridgeParameters(**_GOOD, n_elements=40), 0.01)  # elements of 0.75 m
    model.check_passing(75.0)  # exactly one element per step is allowed
    with pytest.raises(BridgeParameterError) as info:
        model.check_passing(80.0)
    assert info.value.name == "time_step_s" and "0.01" in str(info.value)
    assert "too coarse" in str(info.value)


def test_unknown_preset_and_override_are_named_errors():
    with pytest.raises(BridgeParameterError, match="'KO31'"):
        bridge_preset("KO31")
    with pytest.raises(BridgeParameterError, match="spam_m"):
        PRESETS["KO30"].parameters.with_overrides(spam_m=3.0)


def test_non_finite_step_input_is_a_named_error():
    model = BridgeModel(BridgeParameters(**_GOOD), 0.004)
    with pytest.raises(BridgeInputError, match="contact force"):
        model.step(model.initial_state(), np.array([3.0]), np.array([math.nan]))
    with pytest.raises(BridgeInputError, match="contact position"):
        model.step(model.initial_state(), np.array([math.inf]), np.array([1.0]))

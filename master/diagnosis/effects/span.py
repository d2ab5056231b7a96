"""Effects on the span: bearing flexibility, damping, bending stiffness, its temperature
dependence (and added mass), on one field or a continuous span of several.

Each changes the span's :class:`~bridge_fmu.BridgeParameters` (the temperature
effect per passage), so it reaches the bridge FMU through the passage's
scenario; the first three are fitted as one bounded scalar
(:func:`master.diagnosis.calibrate.fit_scalar`, from the model's own value),
``temperature_stiffness`` by a two-parameter Gauss–Newton iteration.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..calibrate import (CandidateFit, NotApplicable, Objective, fit_scalar, interval_covariance,
                         unit_interval, value_interval)
from .base import Effect, EffectError, FactorEffect, ParameterRange

# The rigid supports' "stiffness" the support fit starts from [N/m] (the range's top).
RIGID_START_N_PER_M = 1e11


class SupportFlexibilityEffect(Effect):
    """Elastic bearings: **every** support gets vertical stiffness ``stiffness_N_per_m``.

    One field: both end bearings.  A continuous span of F fields: all F + 1
    bearings, the end ones and every intermediate one, with the one stiffness (the
    parameter is "the vertical stiffness of each support"; a deck rests on bearings
    of one kind on abutments and piers alike).  The stiffness *replaces* the model's
    support stiffnesses, rigid or elastic.  With elastic end bearings the support
    transition (``support_transition_m``) acts at both span ends, as on the single
    span; intermediate supports have none.  Reaches the bridge FMU through the
    passage's scenario (``support[i].stiffness_N_per_m`` on a continuous span).

    Fit: one bounded scalar (log scale) from the model's softest support, or from
    :data:`RIGID_START_N_PER_M` (the range's top) where every support is rigid.
    """

    id = "support_flexibility"
    meaning = "elastic bearings / temporary supports"
    parameters = (ParameterRange("stiffness_N_per_m", "N/m", 1e7, 1e11, True,
                                 "vertical stiffness of each support"),)
    acts_on = "span"

    def modify(self, setup, params, check_range):
        return replace(setup, bridge=setup.bridge.with_overrides(
            support_stiffness_N_per_m=self.number(params, "stiffness_N_per_m", check_range)))

    def fit(self, ctx) -> CandidateFit:
        return fit_scalar(ctx, self, model_support_stiffness(ctx.setup.bridge))


def model_support_stiffness(bridge) -> float:
    """The model's support stiffness the support fit starts from [N/m]: the softest of the
    span's F + 1 supports, at most :data:`RIGID_START_N_PER_M` (rigid supports: that)."""
    return min(min(bridge.support_stiffnesses_N_per_m), RIGID_START_N_PER_M)


class DampingEffect(Effect):
    """The first-mode damping ratio ξ1 of the span is ``ratio``.

    The diagnosing model's damping is Rayleigh's with ξ1 at f1 and again at an upper
    frequency (the band limit: :func:`master.diagnosis.models.band_damping`).  A real
    span's higher modes are damped at ratios of their own, so where the model has such
    a law the upper frequency is a nuisance (``upper_hz``): ξ1 is fitted with it at
    :data:`UPPER_ANCHOR_FACTORS` × the model's (the second and third only towards the
    better of the first two), the least misfit is kept, and the ratio's interval is
    that of the two-parameter fit (ξ1, log upper_hz) linearised at the optimum, so the
    trade between the two widens it.  A span with stiffness-proportional damping has
    one parameter.
    """

    id = "damping"
    meaning = "bridge damping differs from the model's"
    parameters = (ParameterRange("ratio", "-", 0.002, 0.06, True, "first-mode damping ratio"),)
    acts_on = "span"

    def modify(self, setup, params, check_range):
        return replace(setup, bridge=setup.bridge.with_overrides(
            damping_ratio=self.number(params, "ratio", check_range)))

    def calibrated_setup(self, setup, parameters, nuisance):
        upper = (nuisance or {}).get("upper_hz")
        if upper is not None:
            if not (isinstance(upper, (int, float)) and math.isfinite(upper) and upper > 0):
                raise EffectError(f"nuisance upper_hz = {upper!r} must be a positive "
                                  "frequency [Hz]")
            setup = with_upper_damping_hz(setup, float(upper))
        return self.apply(setup, parameters)

    def baseline_values(self, setup):
        return {"ratio": setup.bridge.damping_ratio}

    def fit(self, ctx) -> CandidateFit:
        bridge = ctx.setup.bridge
        if bridge.rayleigh_hz is None:
            return fit_scalar(ctx, self, bridge.damping_ratio)
        model_upper = bridge.rayleigh_hz[1]

        def at(factor):
            sub = replace(ctx, setup=with_upper_damping_hz(ctx.setup, factor * model_upper))
            return fit_scalar(sub, self, bridge.damping_ratio)

        first, up = UPPER_ANCHOR_FACTORS[:2]
        fits = {first: at(first), up: at(up)}
        further = (UPPER_ANCHOR_FACTORS[2] if fits[up].calibration_gap < fits[first].calibration_gap
                   else UPPER_ANCHOR_FACTORS[3])
        fits[further] = at(further)
        best = min(fits, key=lambda k: fits[k].calibration_gap)
        fit = fits[best]
        upper = best * model_upper
        intervals = self._anchor_intervals(ctx, fit, upper)
        return CandidateFit(self.id, fit.parameters, fit.setup, fit.calibration_gap,
                            sum(f.simulations for f in fits.values()) + 3 * len(ctx.calibration),
                            nuisance={"upper_hz": float(upper)}, intervals=intervals,
                            notes=f"upper Rayleigh frequency {upper:.3g} Hz (model "
                                  f"{model_upper:.3g} Hz; tried "
                                  + ", ".join(f"{k * model_upper:.3g}" for k in sorted(fits))
                                  + " Hz)")

    def _anchor_intervals(self, ctx, fit, upper_hz) -> dict:
        """The ratio's 90 % interval from the fit (unit ratio, log upper_hz) at the optimum."""
        spec = self.parameters[0]
        obj = Objective(ctx, ctx.calibration)
        s = spec.to_unit(fit.parameters["ratio"])
        ds = UNIT_PROBE if s + UNIT_PROBE <= 1.0 else -UNIT_PROBE
        e = obj.residual(fit.setup)
        e_s = obj.residual(self.apply(fit.setup, {"ratio": spec.from_unit(s + ds)}))
        e_a = obj.residual(with_upper_damping_hz(fit.setup, upper_hz * ANCHOR_PROBE))
        J = -np.column_stack([(e_s - e) / ds, (e_a - e) / math.log(ANCHOR_PROBE)])
        cov = interval_covariance(obj, J, e)
        return {"ratio": unit_interval(spec, s, math.sqrt(max(cov[0, 0], 0.0)))}


# The damping law's upper Rayleigh frequency, × the model's, in the order tried: the
# model's, one above it, then one further above or one below (towards the better).
UPPER_ANCHOR_FACTORS = (1.0, 1.25, 1.6, 0.75)
ANCHOR_PROBE = 1.1          # factor on upper_hz of the interval's derivative
UNIT_PROBE = 0.01           # step on the ratio's unit scale of the interval's derivative


def with_upper_damping_hz(setup, upper_hz: float):
    """``setup`` with the Rayleigh damping law's upper frequency at ``upper_hz`` [Hz] (ξ1 and
    f1 as they are)."""
    f1 = setup.bridge.rayleigh_hz[0]
    if not upper_hz > f1:
        raise EffectError(f"upper Rayleigh frequency {upper_hz!r} Hz must be above f1 = "
                          f"{f1:.4g} Hz")
    return replace(setup, bridge=setup.bridge.with_overrides(rayleigh_hz=(f1, float(upper_hz))))


class BridgeStiffnessEffect(FactorEffect):
    """The bending stiffness EI of the span is ``factor`` × the model's.

    ``factor`` = real EI / model EI, one factor for the whole deck: on a continuous
    span **every field's** EI is multiplied by it (each field keeps its own EI
    relative to the others); the supports are unchanged.  On rigid supports every
    natural frequency scales by √factor.  Fitted as one bounded scalar from 1.
    """

    id = "bridge_stiffness"
    meaning = "bending stiffness differs from the model's"
    parameters = (ParameterRange("factor", "-", 0.6, 1.4, False, "real EI / model EI"),)
    acts_on = "span"
    error_origin = 1.0
    field = "bending_stiffness_N_m2"
    on_bridge = True

    def fit(self, ctx) -> CandidateFit:
        return fit_scalar(ctx, self, 1.0)


class AddedMassEffect(FactorEffect):
    """Field only: the span's mass per metre is ``factor`` × the model's (ballast, a second
    track), in every field of a continuous span."""

    id = "added_mass"
    meaning = "mass per metre of the span differs (ballast, second track)"
    parameters = (ParameterRange("factor", "-", 0.7, 1.5, False, "real mass / model mass"),)
    acts_on = "span"
    in_catalogue = False
    field = "mass_per_m_kg_m"
    on_bridge = True


class TemperatureStiffnessEffect(Effect):
    """The span's EI changes with the deck temperature (bearings, surfacing, the material).

    In passage p, logged at T_p [°C]: EI_p = EI·``factor_at_20c``·(1 +
    ``per_degree``·(T_p − 20 °C)) (:meth:`ModelSetup.bridge_for`); on a
    continuous span every field's EI by that one factor (the deck shares one
    temperature); reaches the bridge FMU through each passage's scenario.  Needs every passage's
    ``temperature_c`` and a spread of at least :data:`MIN_TEMPERATURE_SPREAD_C`
    over the calibration passages (else not applicable).

    Fit: Gauss–Newton on both parameters.  A passage's response depends on
    its own factor φ_p only, so one run per calibration passage at every φ_p
    scaled by 1 + :data:`FACTOR_STEP` gives ∂r_p/∂φ_p of all of them at once,
    and the chain rule ∂φ_p/∂(f20, k) = (1 + k·ΔT_p, f20·ΔT_p) the Jacobian:
    two runs per calibration passage an iteration.  It starts on the
    displacement channels alone (smooth in EI: no phase minima of the
    acceleration), then goes on with every channel.
    """

    id = "temperature_stiffness"
    meaning = "bending stiffness changes with deck temperature"
    parameters = (ParameterRange("factor_at_20c", "-", 0.6, 1.4, False, "EI / model EI at 20 °C"),
                  ParameterRange("per_degree", "1/K", -0.02, 0.02, False,
                                 "relative change of EI per °C"))
    acts_on = "span"
    main_parameter = "per_degree"
    error_origin = 0.0
    special_cases = ("bridge_stiffness",)     # per_degree = 0

    def baseline_values(self, setup):
        return {"factor_at_20c": 1.0, "per_degree": 0.0}

    def reduces_to(self, simple, parameters, intervals):
        """``bridge_stiffness`` where the 90 % interval of ``per_degree`` holds 0 (without
        an interval: where the fitted value is 0): the passages' temperatures then show no
        change of EI with temperature, only one factor for all of them."""
        if simple != "bridge_stiffness":
            return False
        iv = (intervals or {}).get("per_degree")
        if iv is not None and all(v is not None for v in iv):
            return iv[0] <= 0.0 <= iv[1]
        return parameters.get("per_degree") == 0.0

    def default_parameters(self, span_m):
        return {"factor_at_20c": 0.95, "per_degree": -0.005}

    def modify(self, setup, params, check_range):
        f20 = self.number(params, "factor_at_20c", check_range)
        k = self.number(params, "per_degree", check_range)
        return replace(setup, temperature_stiffness=(f20, k))

    def fit(self, ctx) -> CandidateFit:
        temps = ctx.setup.temperatures_c
        if not temps or any(t is None for t in temps):
            raise NotApplicable("temperature_stiffness needs every passage's logged "
                                "temperature_c")
        cal_t = np.array([temps[i] for i in ctx.calibration], dtype=float)
        if cal_t.max() - cal_t.min() < MIN_TEMPERATURE_SPREAD_C:
            raise NotApplicable(f"the calibration passages' temperatures span "
                                f"{cal_t.max() - cal_t.min():.3g} °C: less than "
                                f"{MIN_TEMPERATURE_SPREAD_C:g} °C cannot tell a temperature "
                                "effect")
        obj = Objective(ctx, ctx.calibration)
        specs = self.parameters
        dT = {p.index: temps[p.index] - 20.0 for p in obj.passages}
        seg = np.concatenate([np.full(int(m.sum()) * p.n_channels, j)
                              for j, (p, m) in enumerate(zip(obj.passages, obj.masks))])
        lo = np.array([s.low for s in specs])
        hi = np.array([s.high for s in specs])

        def residual(theta):
            return obj.residual(self.apply(ctx.setup, dict(zip(("factor_at_20c", "per_degree"),
                                                                 map(float, theta)))))

        def jacobian(theta, e):
            f20, k = theta
            e_up = obj.residual(replace(self.apply(ctx.setup, {"factor_at_20c": float(f20),
                                                               "per_degree": float(k)}),
                                        temperature_stiffness=(f20 * (1 + FACTOR_STEP), k)))
            de_dphi = np.empty_like(e)
            J = np.empty((e.size, 2))
            for j, p in enumerate(obj.passages):
                phi = f20 * (1 + k * dT[p.index])
                sel = seg == j
                de_dphi[sel] = (e_up[sel] - e[sel]) / (phi * FACTOR_STEP)
                J[sel, 0] = de_dphi[sel] * (1 + k * dT[p.index])
                J[sel, 1] = de_dphi[sel] * f20 * dT[p.index]
            return J

        disp = obj.channel_rows("displacement")
        theta = np.array([1.0, 0.0])
        e = residual(theta)
        J = jacobian(theta, e)
        for rows_sel in ((disp if disp.any() else None), None):
            for _ in range(GN_ITERATIONS):
                sel = slice(None) if rows_sel is None else rows_sel
                step = np.linalg.lstsq(J[sel], -e[sel], rcond=None)[0]
                step = np.clip(step, -MAX_STEP, MAX_STEP)
                cost = float(e[sel] @ e[sel])
                for _ in range(3):
                    trial = np.clip(theta + step, lo, hi)
                    e_t = residual(trial)
                    if float(e_t[sel] @ e_t[sel]) < cost:
                        break
                    step = 0.5 * step
                else:
                    break
                converged = np.all(np.abs(trial - theta) < CONVERGED_STEP)
                theta, e = trial, e_t
                J = jacobian(theta, e)
                if converged:
                    break
        cov = interval_covariance(obj, -J, e)
        params = {"factor_at_20c": float(theta[0]), "per_degree": float(theta[1])}
        intervals = {s.name: value_interval(s, v, math.sqrt(max(cov[k, k], 0.0)))
                     for k, (s, v) in enumerate(zip(specs, theta))}
        return CandidateFit(self.id, params, self.apply(ctx.setup, params),
                            float(np.sqrt(e @ e)), obj.simulations, intervals=intervals,
                            notes=f"calibration temperatures {cal_t.min():.1f}.."
                                  f"{cal_t.max():.1f} °C")


MIN_TEMPERATURE_SPREAD_C = 2.0
FACTOR_STEP = 0.01          # relative step of φ_p for the Jacobian
GN_ITERATIONS = 4
MAX_STEP = np.array([0.15, 0.006])
CONVERGED_STEP = np.array([5e-4, 2e-5])

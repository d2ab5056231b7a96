"""The effect catalogue: sim-to-real effects as switchable, parameterised model enrichments.

Each effect is one class (:class:`~.base.Effect`) that knows its parameters
and their physical ranges, how to apply itself to a
:class:`~master.diagnosis.model_setup.ModelSetup`, how to express itself as
FMU parameters and how to fit itself to the calibration passages; this
module is the registry of one instance of each.  Adding an effect means
writing its class (in the module of what it acts on) and listing it in
:data:`CATALOGUE_EFFECTS` or :data:`FIELD_ONLY_EFFECTS` below.  The same code
builds the synthetic "field" truth (:mod:`master.diagnosis.synth`) and the
diagnosis's candidate models, so an effect means the same thing on both sides.

Catalogue (ids and parameters of the shared campaign format; SI units,
vertical quantities positive downward):

========================  ===========================  ======================================
id                        parameters [range]           model change
========================  ===========================  ======================================
``track_irregularity``    rms_m [2e-4, 6e-3]           random rail profile (ORE B176 shape)
                                                       over approach and span, or an
                                                       identified profile (``profile``)
``entry_step``            height_m [-0.015, 0.015]     :class:`EntryStep` at the joint
``rail_joint``            x_m [0, span], depth_m       :class:`RailJoint` dip (x on any
                          [0, 0.008]                   field of a continuous span)
``support_flexibility``   stiffness_N_per_m            elastic bearings: every support (both
                          [1e7, 1e11], log             ends, and every intermediate support
                                                       of a continuous span)
``damping``               ratio [0.002, 0.06]          first-mode damping ratio ξ1
``bridge_stiffness``      factor [0.6, 1.4]            EI × factor (every field's)
``payload``               mass_per_car_kg              passenger mass + Δ on every car
                          [-4500, 20000]               (linearised Hertz stiffness follows)
``wheel_flat``            depth_m [2e-4, 4e-3]         :class:`WheelFlat` on one wheelset,
                                                       Hertz contact with loss of contact
``speed_error``           ratio [0.9, 1.1]             real speed = ratio × recorded speed
``vehicle_dynamics``      model (mf < mm < smo < tmo)  a richer load model
``temperature_stiffness`` factor_at_20c [0.6, 1.4],    EI_p = EI·factor_at_20c·(1 +
                          per_degree [-0.02, 0.02] /K  per_degree·(T_p − 20 °C)) per passage,
                                                       every field's EI (needs every
                                                       ``temperature_c``)
========================  ===========================  ======================================

Nuisance parameters (not catalogue parameters, defaults in brackets):
``track_irregularity`` — ``seed`` [0], ``x_start_m`` [-15], ``x_end_m``
[span], or ``profile`` (a RailProfile) instead of rms/seed; ``entry_step`` —
``ramp_m`` [0.3], ``x_m`` [0, the ramp's middle]; ``rail_joint`` — ``length_m`` [1.0]; ``wheel_flat`` —
``wheelset`` [0], ``phase_m`` [0.0], ``path`` ["geometric"]
(:class:`~.vehicle.WheelFlatEffect`).

Axle-list trains (moving forces, PROJECT EXTENSION of vbi-campaign/2): an
effect that acts through the wheel–rail contact (``track_irregularity``,
``entry_step``, ``rail_joint``, ``wheel_flat``) or the cars (``payload``,
``vehicle_dynamics``) says why it cannot act on such a setup,
:meth:`Effect.not_applicable` (its :attr:`Effect.needs`), and refuses to be
applied; the span effects, ``speed_error`` and the field-only effects act on
moving forces as on cars.

Field-only effects (:data:`FIELD_ONLY`, outside the catalogue; used by the
blind test to check that the diagnosis answers ``unexplained``):
``added_mass`` (mass per metre × factor: ballast, a second track),
``sensor_gain`` (accelerometer gain), ``detector_offset`` (the wheel
detector's t = 0 is late by ``offset_s``).
"""
from __future__ import annotations

from bridge_fmu.track import CompositeProfile, FlatProfile
from vehicle_fmu.wheels import FlatFlightPath

from ..model_setup import EffectError, ModelSetup, free_fall_acceleration, passage_scenario
from .base import Effect, NoFmuParameters, ParameterRange, RailProfileEffect, no_bridge_parameters
from .measurement import DetectorOffsetEffect, SensorGainEffect, SpeedErrorEffect
from .span import (AddedMassEffect, BridgeStiffnessEffect, DampingEffect,
                   SupportFlexibilityEffect, TemperatureStiffnessEffect)
from .track import EntryStepEffect, RailJointEffect, TrackIrregularityEffect
from .vehicle import (PayloadEffect, VehicleDynamicsEffect, WheelFlatEffect, car_fmu_parameters,
                      richer_models, with_payload)

# The catalogue, in the order the diagnosis tries the candidates (slow fits first,
# so that two workers finish together).
CATALOGUE_EFFECTS = (WheelFlatEffect, TrackIrregularityEffect, RailJointEffect,
                     SupportFlexibilityEffect, TemperatureStiffnessEffect, BridgeStiffnessEffect,
                     DampingEffect, SpeedErrorEffect, PayloadEffect, EntryStepEffect,
                     VehicleDynamicsEffect)
FIELD_ONLY_EFFECTS = (AddedMassEffect, SensorGainEffect, DetectorOffsetEffect)

CATALOGUE: dict[str, Effect] = {cls.id: cls() for cls in CATALOGUE_EFFECTS}
FIELD_ONLY: dict[str, Effect] = {cls.id: cls() for cls in FIELD_ONLY_EFFECTS}
assert all(e.in_catalogue for e in CATALOGUE.values())
assert not any(e.in_catalogue for e in FIELD_ONLY.values())

__all__ = ["CATALOGUE", "FIELD_ONLY", "Effect", "EffectError", "FlatFlightPath", "ModelSetup",
           "NoFmuParameters", "ParameterRange", "apply_effect", "bridge_fmu_parameters",
           "car_fmu_parameters", "default_parameters", "fmu_parameters", "free_fall_acceleration",
           "get_effect", "passage_scenario", "richer_models", "with_payload"]


def get_effect(effect_id: str, field_only: bool = False) -> Effect:
    """The effect ``effect_id``; field-only effects only when ``field_only``."""
    if effect_id in CATALOGUE:
        return CATALOGUE[effect_id]
    if field_only and effect_id in FIELD_ONLY:
        return FIELD_ONLY[effect_id]
    known = sorted(CATALOGUE) + (sorted(FIELD_ONLY) if field_only else [])
    raise EffectError(f"effect {effect_id!r} is unknown (known: {', '.join(known)})")


def apply_effect(setup: ModelSetup, effect_id: str, params: dict, field_only: bool = False,
                 check_range: bool = True) -> ModelSetup:
    """``setup`` with effect ``effect_id`` added with parameters ``params``
    (:meth:`Effect.apply`).

    Raises EffectError for unknown effects, missing or non-numeric
    parameters and (with ``check_range``) values outside the physical range.
    """
    return get_effect(effect_id, field_only).apply(setup, params, check_range)


def default_parameters(effect_id: str, span_m: float) -> dict:
    """A mid-range value of every parameter of ``effect_id`` (for tests and examples)."""
    return get_effect(effect_id, field_only=True).default_parameters(span_m)


def fmu_parameters(setup: ModelSetup, passage_index: int = 0) -> dict:
    """Per-component FMU parameters of every effect of ``setup`` beyond its scenario, in
    passage ``passage_index`` (0-based); raises NoFmuParameters where the FMUs cannot
    represent an effect (or two of the same kind on one FMU)."""
    out: dict = {}
    for effect_id, params in setup.effects:
        effect = get_effect(effect_id, field_only=True)
        for component, values in effect.fmu_parameters(setup, params, passage_index).items():
            mine = out.setdefault(component, {})
            if set(mine) & set(values):
                raise NoFmuParameters(f"the {component} FMU takes one {effect_id} "
                                      "(this setup has more)")
            mine.update(values)
    return {component: values for component, values in out.items() if values}


def bridge_fmu_parameters(profile) -> dict:
    """Bridge FMU parameters that build rail ``profile`` (None: flat track), part by part
    through the rail-profile effect that owns each part's type; raises NoFmuParameters."""
    if profile is None or isinstance(profile, FlatProfile):
        return {}
    parts = profile.parts if isinstance(profile, CompositeProfile) else (profile,)
    owners = [e for e in CATALOGUE.values() if isinstance(e, RailProfileEffect)]
    out: dict = {}
    seen: set[str] = set()
    for part in parts:
        kind = type(part).__name__
        if kind in seen:
            raise NoFmuParameters(f"the bridge FMU takes one {kind} (this profile has more)")
        seen.add(kind)
        owner = next((e for e in owners if isinstance(part, e.part_types)), None)
        if owner is None:
            raise no_bridge_parameters(part)
        out.update(owner.bridge_parameters(part))
    return out

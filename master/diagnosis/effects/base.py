"""What every effect is: parameters with physical ranges, and four things it knows.

An :class:`Effect` (one subclass per effect of the catalogue, one instance
each in :data:`master.diagnosis.effects.CATALOGUE`) knows

* its calibrated parameters and their ranges (:attr:`Effect.parameters`);
* how to apply itself to a :class:`~master.diagnosis.model_setup.ModelSetup`
  (:meth:`Effect.apply`, the model change in :meth:`Effect.modify`);
* how to express itself as FMU parameters beyond the passage's scenario
  (:meth:`Effect.fmu_parameters`: per component, e.g. ``{"bridge": {...}}``);
* how to fit itself to the calibration passages (:meth:`Effect.fit`, with
  the shared machinery of :mod:`master.diagnosis.calibrate`);
* whether a setup can show it at all (:meth:`Effect.not_applicable`: an
  effect that acts through a vehicle or a wheel–rail contact cannot act on
  an axle-list train, which runs as moving forces).

SI units; every vertical quantity is positive downward.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ..calibrate import CandidateFit, NotApplicable
from ..model_setup import EffectError, ModelSetup, scaled_span


class NoFmuParameters(ValueError):
    """The FMUs have no parameters for a part of the model setup (the message says which)."""


AT_BOUND_UNIT = 0.005   # a fitted value this close to an end of its range (unit scale) is at it


@dataclass(frozen=True)
class ParameterRange:
    """A calibrated parameter [unit] and its physical range [low, high]."""

    name: str
    unit: str
    low: float
    high: float
    log: bool = False
    description: str = ""

    def contains(self, value: float) -> bool:
        return self.low - 1e-12 * abs(self.low) <= value <= self.high + 1e-12 * abs(self.high)

    def to_unit(self, value: float) -> float:
        """Map a value to [0, 1] over the range (logarithmically where ``log``)."""
        if self.log:
            return (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, s: float) -> float:
        s = min(max(s, 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.low) + s * (math.log(self.high) - math.log(self.low)))
        return self.low + s * (self.high - self.low)


class Effect(ABC):
    """One sim-to-real effect: id, meaning, calibrated parameters, what it acts on.

    Subclasses set the class attributes and implement :meth:`modify` and, for
    catalogue effects, :meth:`fit`; the other methods have defaults that
    suit an effect that reaches the FMUs through the passage's scenario and
    has no nuisance parameters.
    """

    id: ClassVar[str]
    meaning: ClassVar[str]
    parameters: ClassVar[tuple[ParameterRange, ...]]
    acts_on: ClassVar[str]
    in_catalogue: ClassVar[bool] = True
    # Catalogue effects that are special cases of this one: where this one is not clearly
    # better and its fit :meth:`reduces_to` the special case, the decision prefers it.
    special_cases: ClassVar[tuple[str, ...]] = ()
    # The parameter the blind test scores (None: the first) and the origin its relative
    # error is taken from: |found − true| / |true − error_origin|.
    main_parameter: ClassVar[str | None] = None
    error_origin: ClassVar[float] = 0.0
    # What the effect acts through beyond the span, the speed and the sensors (None: nothing
    # more): "contact" (a wheel–rail contact: rail level, wheel defects) or "vehicle" (cars
    # with masses and suspensions).  Axle-list trains (moving forces) have neither.
    needs: ClassVar[str | None] = None

    def __repr__(self) -> str:
        return f"<effect {self.id}>"

    # -- parameters -------------------------------------------------------------------
    def parameter(self, name: str) -> ParameterRange:
        for p in self.parameters:
            if p.name == name:
                return p
        raise EffectError(f"effect {self.id} has no parameter {name!r}")

    def reduces_to(self, simple: str, parameters: dict, intervals: dict) -> bool:
        """Whether a fit of this effect (its ``parameters`` and their 90 % ``intervals``) is
        consistent with its special case ``simple`` (one of :attr:`special_cases`).  By
        default always: the special case is a member of this effect's family (a rail step
        is one rail profile), so held-out passages that cannot tell them apart decide for
        the simpler one.  An effect whose special case is a parameter value overrides it."""
        return simple in self.special_cases

    def baseline_values(self, setup) -> dict:
        """The parameter values at which this effect leaves ``setup`` as it is (the
        diagnosing model's own), by name; empty where there is none in the range (an
        irregularity's rms starts at 0.2 mm, a model choice has no value)."""
        return {}

    def holds_baseline(self, parameters: dict, intervals: dict, setup) -> bool:
        """Whether a fit is consistent with the diagnosing model itself: every parameter
        with a :meth:`baseline_values` entry has a 90 % interval holding it.  What such a
        fit removes came from its nuisances (a damping law's upper frequency), not from
        the effect (independent field02, no effect: damping 0.01165 [0.01138, 0.01193]
        against the model's 0.0117, upper frequency 37.5 Hz, 126 % of the excess
        "explained")."""
        values = self.baseline_values(setup)
        ivs = intervals or {}
        if not values or any(ivs.get(n) is None or None in tuple(ivs[n]) for n in values):
            return False
        return all(ivs[n][0] <= v <= ivs[n][1] for n, v in values.items())

    def at_bounds(self, params: dict) -> list[str]:
        """Names of the calibrated parameters in ``params`` that sit at an end of their
        physical range (within :data:`AT_BOUND_UNIT` of it on the range's unit scale): the
        records ask for more than the effect can give, a sign of another cause."""
        out = []
        for spec in self.parameters:
            if not (math.isfinite(spec.low) and math.isfinite(spec.high)):
                continue            # an open range (a joint's place) has no end to sit at
            value = params.get(spec.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or not math.isfinite(value) or not spec.contains(value):
                continue
            s = spec.to_unit(float(value))
            if s <= AT_BOUND_UNIT or s >= 1.0 - AT_BOUND_UNIT:
                out.append(spec.name)
        return out

    def number(self, params: dict, name: str, check_range: bool = True) -> float:
        """Parameter ``name`` of ``params`` as a float, checked against its range."""
        if name not in params:
            raise EffectError(f"effect {self.id} needs parameter {name!r}")
        value = params[name]
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                or not math.isfinite(value):
            raise EffectError(f"effect {self.id} parameter {name} = {value!r} must be a finite "
                              "number")
        value = float(value)
        spec = next((p for p in self.parameters if p.name == name), None)
        if check_range and spec is not None and not spec.contains(value):
            raise EffectError(f"effect {self.id} parameter {name} = {value!r} lies outside its "
                              f"physical range [{spec.low:g}, {spec.high:g}] {spec.unit}")
        return value

    def parameter_error(self, truth: dict, found: dict) -> float | None:
        """Relative error of the found main parameter against the true one (blind test),
        or None where either is missing."""
        name = self.main_parameter or self.parameters[0].name
        if name not in truth or name not in found or found[name] is None:
            return None
        return abs(found[name] - truth[name]) / abs(truth[name] - self.error_origin)

    def default_parameters(self, span_m: float) -> dict:
        """A mid-range value of every parameter (for tests and examples)."""
        return {p.name: p.from_unit(0.5) for p in self.parameters}

    # -- where it applies -----------------------------------------------------------------
    def not_applicable(self, setup: ModelSetup) -> str | None:
        """Why ``setup`` cannot show this effect whatever the records, or None (it can).

        An effect that acts through a wheel–rail contact or a vehicle (:attr:`needs`)
        cannot act on an axle-list train: it runs as moving forces, loads only (PROJECT
        EXTENSION of vbi-campaign/2, FORMATS.md "Axle-list trains").  The diagnosis leaves
        such candidates out and lists them with this reason; :meth:`apply` refuses them.
        Reasons that depend on the records (too little temperature spread, ...) are the
        fit's (:class:`~master.diagnosis.calibrate.NotApplicable`)."""
        if self.needs is None:
            return None
        names = setup.axle_list_trains()
        if not names:
            return None
        return (f"{self.id} acts through {NEEDS_WORDS[self.needs]}; the axle-list train"
                f"{'s' if len(names) > 1 else ''} {', '.join(dict.fromkeys(names))} "
                "run" + ("" if len(names) > 1 else "s") + " as moving forces (loads only), "
                "which have none")

    # -- the model change -----------------------------------------------------------------
    def apply(self, setup: ModelSetup, params: dict, check_range: bool = True) -> ModelSetup:
        """``setup`` with this effect added with parameters ``params``.

        Raises EffectError for missing or non-numeric parameters, (with
        ``check_range``) values outside the physical range, and a setup that cannot show
        the effect (:meth:`not_applicable`).
        """
        why = self.not_applicable(setup)
        if why is not None:
            raise EffectError(f"effect {self.id} cannot be applied: {why}")
        out = replace(setup, effects=setup.effects + ((self.id, dict(params)),))
        return self.modify(out, dict(params), check_range)

    @abstractmethod
    def modify(self, setup: ModelSetup, params: dict, check_range: bool) -> ModelSetup:
        """The model change itself (``setup`` already lists the effect)."""

    def calibrated_setup(self, setup: ModelSetup, parameters: dict, nuisance: dict) -> ModelSetup:
        """The calibrated model, rebuilt from a report's ``parameters`` and ``nuisance``."""
        return self.apply(setup, parameters)

    def in_linear_model(self, params: dict) -> dict:
        """``params`` (true values of a synthetic truth) as the diagnosis's linear model
        represents the effect (the oracle of the blind test)."""
        return dict(params)

    def draw_nuisance(self, params: dict, n_passages: int, setup: ModelSetup,
                      rng: np.random.Generator) -> dict:
        """``params`` with the nuisance values a synthetic campaign needs drawn from ``rng``."""
        return dict(params)

    # -- the FMUs -------------------------------------------------------------------------
    def fmu_parameters(self, setup: ModelSetup, params: dict, passage_index: int) -> dict:
        """FMU parameters beyond the passage's scenario, per component (``{"bridge": {...}}``),
        of this effect with ``params`` in passage ``passage_index`` (0-based) of ``setup``;
        raises NoFmuParameters where the FMUs cannot represent it.  Default: none (the
        effect reaches the FMUs through the scenario's span, train, speed or, for the
        measurement chain, the sampling of the outputs)."""
        return {}

    # -- calibration ----------------------------------------------------------------------
    def fit(self, ctx) -> CandidateFit:
        """Calibrate on ``ctx``'s calibration passages (:mod:`master.diagnosis.calibrate`)."""
        raise NotApplicable(f"effect {self.id} lies outside the catalogue: it is not fitted")


# How :meth:`Effect.not_applicable` names what an effect needs (:attr:`Effect.needs`).
NEEDS_WORDS = {"contact": "the wheel–rail contact",
               "vehicle": "the vehicle's cars (masses, suspensions)"}


class RailProfileEffect(Effect):
    """An effect that is a rail profile part r(x) (:mod:`bridge_fmu.irregularities`).

    Subclasses build the part (:meth:`profile_part`) and map a part of their
    :attr:`part_types` onto the bridge FMU's track parameters
    (:meth:`bridge_parameters`).
    """

    acts_on = "track"
    needs = "contact"
    part_types: ClassVar[tuple[type, ...]] = ()

    @abstractmethod
    def profile_part(self, setup: ModelSetup, params: dict, check_range: bool):
        """The rail profile part of this effect with ``params``."""

    @abstractmethod
    def bridge_parameters(self, part) -> dict:
        """Bridge FMU parameters that build ``part``, or raise NoFmuParameters."""

    def modify(self, setup, params, check_range):
        return setup.add_profile(self.profile_part(setup, params, check_range))

    def fmu_parameters(self, setup, params, passage_index):
        return {"bridge": self.bridge_parameters(self.profile_part(setup, params, False))}


class FactorEffect(Effect):
    """An effect whose one parameter is a factor on one field of the model setup
    (:attr:`field`) or, with :attr:`on_bridge`, on a per-field value of its span's
    :class:`~bridge_fmu.BridgeParameters` (EI or mass per metre), which on a continuous
    span is every field's value × the factor
    (:func:`~master.diagnosis.model_setup.scaled_span`)."""

    field: ClassVar[str]
    on_bridge: ClassVar[bool] = False

    def baseline_values(self, setup):
        return {self.parameters[0].name: 1.0}

    def modify(self, setup, params, check_range):
        factor = self.number(params, self.parameters[0].name, check_range)
        if self.on_bridge:
            return replace(setup, bridge=scaled_span(setup.bridge, self.field, factor))
        return replace(setup, **{self.field: getattr(setup, self.field) * factor})


def no_bridge_parameters(part, why: str = "") -> NoFmuParameters:
    """The error for a rail profile part the bridge FMU cannot build."""
    from bridge_fmu.variables import PROFILE_COEFFICIENTS
    return NoFmuParameters(f"the bridge FMU has no parameters for this {type(part).__name__} rail "
                           f"profile{why or ''} (at most {PROFILE_COEFFICIENTS} B-spline "
                           "coefficients)")

"""The model an effect modifies, and the scenario of one recorded passage from it.

A :class:`ModelSetup` is everything the passages of one campaign share
(span with its sensors, train, load model, contact law, rail profile, wheel
defect, measurement chain) plus what differs per passage (its own train,
its logged deck temperature); the catalogue effects (:mod:`.effects`) each
turn one setup into another, and :func:`passage_scenario` makes the
:class:`~master.scenario.Scenario` of one passage from it.  The same code builds the synthetic "field" truth
(:mod:`.synth`) and the diagnosis's candidate models, so an effect means the
same thing on both sides.  An axle-list train (PROJECT EXTENSION of
vbi-campaign/2) runs as moving forces, ``"mf"``, in every passage scenario
(:meth:`ModelSetup.model_for`).  SI units; every vertical quantity is positive
downward.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from bridge_fmu import BridgeParameters
from bridge_fmu.track import CompositeProfile, RailProfile
from vehicle_fmu import Train
from vehicle_fmu.cars import WHEELSETS_PER_CAR
from vehicle_fmu.wheels import FlatFlightPath, WheelFlat, free_fall_acceleration_m_s2

from ..errors import VbiError
from ..scenario import Scenario


class EffectError(VbiError, ValueError):
    """An unknown effect, a missing or out-of-range effect parameter."""


@dataclass(frozen=True)
class ModelSetup:
    """Everything the passages of one campaign share (SI units, downward).

    ``profile`` is the rail profile r(x) (None: design level); ``wheel_flat``
    the flat's parameters ``depth_m``, ``wheelset``, ``phase_m`` (scalar or
    per passage), ``path`` or None; ``speed_ratio`` real/recorded speed;
    ``acceleration_gain`` and ``detector_offset_s`` describe the measurement
    chain (field-only effects); ``effects`` the (id, parameters) of every
    effect applied, in order.

    Per passage (index = the passage's 0-based position in the campaign):
    ``passage_trains`` one :class:`Train` per passage (empty: every passage
    runs ``train``); ``temperatures_c`` the logged deck temperature [°C] per
    passage (None where not logged); ``temperature_stiffness`` =
    (factor_at_20c, per_degree) or None: the span's EI in passage p is
    EI·factor_at_20c·(1 + per_degree·(T_p − 20 °C)), in every field of a
    continuous span (each field's own EI times that one factor).  ``contact``: the
    wheel–rail contact law of every run (``"linear"``, or ``"hertz"`` with
    loss of contact, :mod:`vehicle_fmu.contact`, in series with a rail pad of
    ``rail_pad_stiffness_N_per_m`` per wheel and with the Hunt–Crossley
    damping ``contact_damping_s_per_m``).  ``time_step_s`` is the
    model's integration step (a divisor of the analysis grid's step).
    """

    bridge: BridgeParameters
    train: Train
    model: str
    time_step_s: float
    lowpass_hz: float
    speed_ratio: float = 1.0
    profile: RailProfile | None = None
    wheel_flat: dict | None = None
    acceleration_gain: float = 1.0
    detector_offset_s: float = 0.0
    effects: tuple = field(default_factory=tuple)
    contact: str = "linear"
    rail_pad_stiffness_N_per_m: float = math.inf
    contact_damping_s_per_m: float = 0.0
    passage_trains: tuple = ()
    temperatures_c: tuple = ()
    temperature_stiffness: tuple | None = None

    def train_for(self, passage_index: int | None) -> Train:
        """The train of passage ``passage_index`` (None or no per-passage trains: ``train``)."""
        if passage_index is None or not self.passage_trains:
            return self.train
        if not 0 <= passage_index < len(self.passage_trains):
            raise EffectError(f"passage index {passage_index} has no train in this setup "
                              f"({len(self.passage_trains)} passages)")
        return self.passage_trains[passage_index]

    @property
    def moving_forces_only(self) -> bool:
        """True when every train of the setup is an axle list (PROJECT EXTENSION of
        vbi-campaign/2, FORMATS.md "Axle-list trains"): loads only, so every passage runs
        as moving forces ("mf", :meth:`model_for`) and nothing acts through a vehicle or a
        wheel–rail contact (:meth:`.effects.base.Effect.not_applicable`)."""
        return all(t.axles is not None for t in self.trains())

    def axle_list_trains(self) -> tuple[str, ...]:
        """The names of the setup's axle-list trains (moving forces), in order; empty when
        every train is a composition of cars."""
        return tuple(t.composition for t in self.trains() if t.axles is not None)

    def model_for(self, passage_index: int | None) -> str:
        """The load model passage ``passage_index`` runs: ``"mf"`` for an axle-list train
        (it has loads only; :class:`~master.scenario.Scenario` refuses any other model for
        it), else :attr:`model`."""
        return "mf" if self.train_for(passage_index).axles is not None else self.model

    def trains(self) -> tuple:
        """Every distinct train the passages run (the campaign's first)."""
        out = [self.train]
        for t in self.passage_trains:
            if t not in out:
                out.append(t)
        return tuple(out)

    def map_trains(self, change) -> "ModelSetup":
        """This setup with ``change(train)`` applied to the campaign's and every passage's train."""
        return replace(self, train=change(self.train),
                       passage_trains=tuple(change(t) for t in self.passage_trains))

    def temperature_of(self, passage_index: int | None) -> float | None:
        if passage_index is None or not self.temperatures_c:
            return None
        return self.temperatures_c[passage_index]

    def stiffness_factor(self, passage_index: int | None) -> float:
        """EI factor [-] of passage ``passage_index`` from ``temperature_stiffness`` (1 if none)."""
        if self.temperature_stiffness is None:
            return 1.0
        t = self.temperature_of(passage_index)
        if t is None:
            raise EffectError(f"temperature_stiffness needs the deck temperature of passage "
                              f"{passage_index} (temperature_c is not logged)")
        f20, per_degree = self.temperature_stiffness
        factor = f20 * (1.0 + per_degree * (t - 20.0))
        if not factor > 0:
            raise EffectError(f"temperature_stiffness factor_at_20c = {f20:g}, per_degree = "
                              f"{per_degree:g} gives EI factor {factor:g} at {t:g} °C")
        return factor

    def bridge_for(self, passage_index: int | None) -> BridgeParameters:
        """The span of passage ``passage_index`` (its temperature's EI where that effect is on:
        every field's EI × the passage's factor, :func:`scaled_span`)."""
        factor = self.stiffness_factor(passage_index)
        if factor == 1.0:
            return self.bridge
        return scaled_span(self.bridge, "bending_stiffness_N_m2", factor)

    def add_profile(self, part: RailProfile) -> "ModelSetup":
        new = part if self.profile is None else CompositeProfile((self.profile, part))
        return replace(self, profile=new)

    def wheel_profile(self, passage_index: int = 0, speed_m_s: float | None = None):
        """The wheel defect of passage ``passage_index`` (0-based) at ``speed_m_s``, or None.

        A :class:`WheelFlat` for ``path = "geometric"``, a :class:`FlatFlightPath`
        (which needs the speed) for ``path = "flight"``.
        """
        if self.wheel_flat is None:
            return None
        wf = self.wheel_flat
        phase = wf.get("phase_m", 0.0)
        if np.ndim(phase):
            phase = np.asarray(phase, dtype=float)[passage_index]
        wheelset = int(wf.get("wheelset", 0))
        train = self.train_for(passage_index)
        n_ws = WHEELSETS_PER_CAR * len(train.cars)
        if not 0 <= wheelset < n_ws:
            raise EffectError(f"wheel_flat wheelset {wheelset} is not on the train "
                              f"{train.composition} of passage {passage_index}")
        radius = train.cars[wheelset // WHEELSETS_PER_CAR].wheel_radius_m
        if wf.get("path", "geometric") == "flight":
            if speed_m_s is None:
                raise EffectError("wheel_flat with path 'flight' needs the passage speed")
            return FlatFlightPath(float(wf["depth_m"]), radius, wheelset, n_ws, float(phase),
                                  speed_m_s, free_fall_acceleration(self, wheelset, train))
        return WheelFlat(float(wf["depth_m"]), radius, wheelset, n_ws,
                         first_contact_m=float(phase))


# Per-field values of a span that an effect may scale (BridgeParameters keys).
PER_FIELD_KEYS = ("bending_stiffness_N_m2", "mass_per_m_kg_m")


def scaled_span(bridge: BridgeParameters, key: str, factor: float) -> BridgeParameters:
    """``bridge`` with per-field value ``key`` (``bending_stiffness_N_m2`` [N·m²] or
    ``mass_per_m_kg_m`` [kg/m]) × ``factor`` in **every field**.

    One field, or one value for all fields: that value × factor.  A continuous span
    with a value per field: each field's value × factor (the same factor: the ratio
    real / model is taken to be one for the whole deck).  Supports, lengths and
    elements are unchanged.
    """
    if key not in PER_FIELD_KEYS:
        raise EffectError(f"span key {key!r} is not a per-field value that can be scaled "
                          f"(known: {', '.join(PER_FIELD_KEYS)})")
    if isinstance(factor, bool) or not isinstance(factor, (int, float, np.floating)) \
            or not math.isfinite(factor) or not factor > 0:
        raise EffectError(f"the factor on {key} = {factor!r} must be a positive finite number")
    value = getattr(bridge, key)
    if isinstance(value, tuple):
        scaled = tuple(float(v) * float(factor) for v in value)
    else:
        scaled = value * float(factor)
    return bridge.with_overrides(**{key: scaled})


def contact_law_of(setup: ModelSetup, scenario: Scenario):
    """The contact law a run of ``scenario`` under ``setup`` needs beyond the scenario's own
    (the Hunt–Crossley damped Hertz law), or None (the scenario's law)."""
    if setup.contact != "hertz" or setup.contact_damping_s_per_m == 0.0:
        return None
    from ..reference.monolithic import scenario_contact, train_wheelsets
    return scenario_contact(scenario, train_wheelsets(scenario), "hertz",
                            setup.rail_pad_stiffness_N_per_m, setup.contact_damping_s_per_m)


def free_fall_acceleration(setup: ModelSetup, wheelset: int, train: Train | None = None
                           ) -> float:
    """Free-fall acceleration [m/s²] of lifted wheelset ``wheelset`` (0-based, train-wide)
    of ``train`` (default: the setup's) (:func:`vehicle_fmu.wheels.free_fall_acceleration_m_s2`)."""
    train = setup.train if train is None else train
    return free_fall_acceleration_m_s2(train.cars[wheelset // WHEELSETS_PER_CAR], setup.model)


def passage_scenario(setup: ModelSetup, speed_kmh: float, start_s: float, end_s: float,
                     time_step_s: float | None = None, name: str = "passage",
                     passage_index: int | None = None) -> Scenario:
    """The scenario of a passage recorded from ``start_s`` to ``end_s`` (campaign time).

    ``passage_index`` (0-based) selects the passage's own train and
    temperature-dependent span (:meth:`ModelSetup.train_for`,
    :meth:`ModelSetup.bridge_for`); the scenario's contact law is the setup's.
    An axle-list train runs as moving forces, ``"mf"``, whatever ``setup.model``
    (:meth:`ModelSetup.model_for`); a setup that gives it a Hertz contact, a rail
    profile or a wheel flat is an EffectError (moving forces have no wheel–rail contact,
    so these would silently do nothing).

    Campaign time is 0 when the detector sees the first axle at x = 0; the
    scenario's time 0 is the record start.  Speed = recorded × ``speed_ratio``;
    the approach puts the first axle at x = 0 at campaign time
    ``detector_offset_s``; the run lasts at least to ``end_s`` (longer if the
    last axle leaves the span later).
    """
    if not start_s < 0.0 < end_s:
        raise EffectError(f"passage {name}: record [{start_s}, {end_s}] s must contain t = 0")
    speed = speed_kmh / 3.6 * setup.speed_ratio
    lead_s = -start_s + setup.detector_offset_s
    if lead_s < 0:
        raise EffectError(f"passage {name}: the first axle would be on the span before the record")
    approach = speed * lead_s
    train = setup.train_for(passage_index)
    model = setup.model_for(passage_index)
    if train.axles is not None:
        _check_moving_forces(setup, train, name)
    bridge = setup.bridge_for(passage_index)
    exit_s = (approach + train.axle_base_m() + bridge.span_m) / speed
    free = max(end_s - start_s - exit_s, 0.0) + (time_step_s or setup.time_step_s)
    return Scenario(bridge=bridge, train=train, speed_m_s=speed, model=model,
                    time_step_s=time_step_s or setup.time_step_s, approach_m=approach,
                    free_vibration_s=free, lowpass_hz=setup.lowpass_hz, name=name,
                    contact=setup.contact,
                    rail_pad_stiffness_N_per_m=(setup.rail_pad_stiffness_N_per_m
                                                if setup.contact == "hertz" else math.inf))


def _check_moving_forces(setup: ModelSetup, train: Train, name: str) -> None:
    """EffectError where ``setup`` gives the axle-list ``train`` (moving forces) something
    that acts through a wheel–rail contact only."""
    given = [what for what, on in (("a Hertz contact", setup.contact != "linear"),
                                   ("a rail profile", setup.profile is not None),
                                   ("a wheel flat", setup.wheel_flat is not None)) if on]
    if given:
        raise EffectError(f"passage {name}: the axle-list train {train.composition} runs as "
                          f"moving forces (no wheel–rail contact), so {' and '.join(given)} "
                          "cannot act on it")

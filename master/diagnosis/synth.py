"""Synthetic field campaigns with known (hidden) effects, written in ``vbi-campaign/2``.

Two synthetic fields make the records (``field``):

* ``"old"`` (default): :func:`master.diagnosis.truth.run_truth` — the
  diagnosis's own span and train model integrated at ``substeps`` finer steps
  with the non-linear Hertz contact with loss of contact — then measured like
  a field campaign: a zero-phase anti-alias filter and sampling at
  ``sample_rate_hz``, white noise on every channel and a random offset on
  every displacement channel.  Every effect is applied in turn through the
  effect registry (:func:`master.diagnosis.effects.get_effect` with
  ``field_only=True``), so field-only effects outside the catalogue are
  allowed; ``temperature_stiffness`` makes each passage's EI from its logged
  temperature.
* ``"independent"``: the field of :mod:`master.diagnosis.field`, written
  independently of the diagnosis's model (its own mesh, step, damping model,
  effect shapes and sensor chains): synth hands it the campaign's public spec
  (:class:`~master.diagnosis.field.FieldSpec`: span, sensors, passages with
  their compositions and temperatures, effects) and the seed, and
  :func:`~master.diagnosis.field.synthesize_field` writes the folder and its
  own answer file.

The span is a preset or a preset with overrides in the campaign's bridge keys,
e.g. a continuous span (:func:`span_spec`: ``spans_m``, per-field EI, mass and
elements, per-support stiffnesses), written into campaign.json's ``bridge``
table (old field only).

Axle-list trains (PROJECT EXTENSION of vbi-campaign/2, FORMATS.md "Axle-list
trains"): a composition may be an HSLM-A name (``"HSLM-A4"``) or a TOML train
file with an axle list (anything :func:`vehicle_fmu.train.train_from_spec`
takes); such a campaign runs as moving forces, and the old field is then the
moving-force model itself at ``substeps`` finer steps
(:func:`master.reference.monolithic.run_monolithic`: no contact, so no Hertz
law), measured as above.  Effects that need a vehicle or a wheel–rail contact
are refused (:meth:`~master.diagnosis.effects.base.Effect.not_applicable`), so
are a mix of EN57 and axle-list trains and the independent field.

The campaign folder holds only what a field team would have (the shared
campaign format, version 2: the sensor layout, per-passage trains and
logged temperatures); the answer — every effect with its parameters,
nuisance values, noise, offsets — goes to a separate JSON file beside the
folder, ``<folder>.answer.json`` by default.  SI units, vertical quantities
positive downward.
"""
from __future__ import annotations

import json
import logging
import math
import tomllib
from dataclasses import asdict, dataclass, field as dataclass_field, replace
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from bridge_fmu import BridgeParameters, BridgePreset, bridge_preset
from bridge_fmu.errors import BridgeError
from vehicle_fmu import Train
from vehicle_fmu.errors import VehicleError
from vehicle_fmu.train import train_from_spec

from ..analysis import lowpass
from ..reference.monolithic import run_monolithic
from ..errors import VbiError
from .campaign import (BRIDGE_OVERRIDES, CHANNELS, FORMAT_V2, CampaignError, Sensor,
                       bridge_overrides, bridge_table, column_name, sensor_channels,
                       train_table, write_campaign)
from .effects import get_effect
from .model_setup import ModelSetup, passage_scenario
from .models import band_damping
from .truth import run_truth

log = logging.getLogger(__name__)

FIELDS = ("old", "independent")
# Named sensor layouts: (id, position as a fraction of the span, channels).
SENSOR_LAYOUTS = {
    "mid": (("mid", 0.5, CHANNELS),),
    "quarters": (("mid", 0.5, CHANNELS), ("q1", 0.25, ("acceleration",)),
                 ("q3", 0.75, ("acceleration",))),
    "support": (("mid", 0.5, CHANNELS), ("near", 0.1, CHANNELS)),
}
CHANNEL_ALIASES = {"disp": "displacement", "displacement": "displacement", "d": "displacement",
                   "acc": "acceleration", "acceleration": "acceleration", "a": "acceleration"}


# One sensor at the middle of every field (ids f1, f2, ...; both channels): a layout for
# continuous spans, where the named layouts' fractions of the whole length may fall on an
# inner support.
FIELDS_LAYOUT = "fields"


class SynthError(VbiError, ValueError):
    """A synthetic campaign that cannot be made as asked (the message names the option
    and its value)."""


@dataclass(frozen=True)
class SpanSpec:
    """The span of a synthetic campaign: a preset and overrides in the campaign format's
    keys (:data:`~.campaign.BRIDGE_OVERRIDES`, the scenario TOML's ``[bridge]`` keys:
    ``spans_m`` [m], per-field ``bending_stiffness_N_m2`` [N·m²], ``mass_per_m_kg_m``
    [kg/m], ``n_elements``, per-support ``support_stiffness_N_per_m`` [N/m, inf = rigid],
    ...), as :meth:`BridgeParameters.with_overrides` takes them (arrays as tuples).
    Build it with :func:`span_spec`, which checks it."""

    preset_name: str
    overrides: dict = dataclass_field(default_factory=dict)

    @property
    def preset(self) -> BridgePreset:
        return bridge_preset(self.preset_name)

    @property
    def parameters(self) -> BridgeParameters:
        """The preset span with the overrides (no sensors yet)."""
        return self.preset.parameters.with_overrides(**self.overrides)

    def table(self) -> dict:
        """The campaign.json ``bridge`` table (strict JSON, :func:`~.campaign.bridge_table`)."""
        return bridge_table(self.preset_name, self.overrides)


def span_spec(bridge, overrides: dict | None = None) -> SpanSpec:
    """The :class:`SpanSpec` of ``bridge`` with ``overrides`` on top, checked.

    ``bridge``: a preset name (``"KO30"``), an inline TOML table of the scenario's
    ``[bridge]`` keys (``'{preset = "KO30", spans_m = [20.0, 25.0], n_elements = [10,
    12]}'``: what ``synth --bridge`` takes), a path to a TOML file whose ``[bridge]``
    table is a preset with overrides, a dict of those keys, or a SpanSpec.  Keys
    outside :data:`~.campaign.BRIDGE_OVERRIDES` (sensors: give them as ``sensors``) and
    values the span model refuses are a SynthError naming the key and the value.
    """
    if isinstance(bridge, SpanSpec):
        table = {"preset": bridge.preset_name, **bridge.overrides}
    elif isinstance(bridge, dict):
        table = dict(bridge)
    elif isinstance(bridge, (str, Path)):
        text = str(bridge).strip()
        if text.startswith("{"):
            try:
                table = tomllib.loads(f"bridge = {text}")["bridge"]
            except tomllib.TOMLDecodeError as exc:
                raise SynthError(f"bridge {text!r} is not an inline TOML table "
                                 f"({{preset = \"KO30\", spans_m = [20.0, 25.0]}}): {exc}") from None
        elif text.lower().endswith(".toml"):
            try:
                data = tomllib.loads(Path(text).read_text())
            except FileNotFoundError:
                raise SynthError(f"bridge file {text!r} does not exist") from None
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise SynthError(f"bridge file {text!r} cannot be read as TOML: {exc}") from None
            table = data.get("bridge")
            if not isinstance(table, dict):
                raise SynthError(f"bridge file {text!r} has no [bridge] table")
        else:
            table = {"preset": text}
    else:
        raise SynthError(f"bridge {bridge!r} must be a preset name, an inline TOML table, a "
                         "TOML file or a dict of [bridge] keys")
    table.update(overrides or {})
    preset_name = table.pop("preset", None)
    if not isinstance(preset_name, str):
        raise SynthError(f"bridge {bridge!r} needs a preset (KO30 or Radunia) that the "
                         f"overrides change; got preset = {preset_name!r}")
    try:
        preset = bridge_preset(preset_name)
    except BridgeError as exc:
        raise SynthError(f"bridge preset: {exc}") from None
    for key in table:
        if key not in BRIDGE_OVERRIDES:
            hint = (" (give sensors with --sensors / sensors=)" if "sensor" in key else "")
            raise SynthError(f"bridge key {key} = {table[key]!r} is not a campaign bridge "
                             f"override{hint} (known: {', '.join(BRIDGE_OVERRIDES)})")
    json_table = bridge_table(preset_name, table)          # the spelling campaign.json has
    try:
        parsed = bridge_overrides(json_table, "synth", "bridge", preset.parameters.n_fields)
        spec = SpanSpec(preset.parameters.name, parsed)
        spec.parameters                                    # the span model checks the values
    except CampaignError as exc:
        raise SynthError(f"{exc.where}: {exc.problem}") from None
    except (BridgeError, TypeError) as exc:
        raise SynthError(f"bridge {json_table!r}: {exc}") from None
    return spec


@dataclass(frozen=True)
class FieldSettings:
    """How the synthetic field data are made (SI units).

    Noise standard deviations are per sample at ``sample_rate_hz`` (white),
    the same on every channel of a kind; every displacement channel gets its
    own offset drawn uniformly in ±``offset_max_m`` per passage.
    """

    sample_rate_hz: float = 500.0
    lead_s: float = 1.5
    tail_s: float = 2.5
    displacement_noise_m: float = 2.0e-5
    acceleration_noise_m_s2: float = 0.01
    offset_max_m: float = 5.0e-4
    substeps: int = 4
    contact: str = "hertz"
    model: str = "tmo"


@dataclass(frozen=True)
class TemperatureRange:
    """Deck temperatures drawn uniformly in [``low_c``, ``high_c``] °C, one per passage."""

    low_c: float
    high_c: float

    def __post_init__(self):
        if not (math.isfinite(self.low_c) and math.isfinite(self.high_c)
                and self.low_c <= self.high_c):
            raise SynthError(f"temperature range {self.low_c}:{self.high_c} °C must be two finite "
                             "numbers, low first")

    def draw(self, n: int, rng: np.random.Generator) -> list[float]:
        return [float(v) for v in rng.uniform(self.low_c, self.high_c, n)]


def parse_sensor(text: str, span_m: float) -> Sensor:
    """A sensor from ``ID:X[:CHANNELS]``: X in metres (``7.5``) or as a fraction of the
    span (``0.25L``); CHANNELS comma-separated ``disp``/``acc`` (default both)."""
    parts = text.split(":")
    if len(parts) not in (2, 3) or not parts[0]:
        raise SynthError(f"sensor {text!r} must be ID:X[:CHANNELS], e.g. q1:7.5:acc or q1:0.25L:acc")
    sid, xs = parts[0], parts[1].strip()
    try:
        x = float(xs[:-1]) * span_m if xs.upper().endswith("L") else float(xs)
    except ValueError:
        raise SynthError(f"sensor {text!r}: position {xs!r} must be metres (7.5) or a fraction "
                         "of the span (0.25L)") from None
    chans = CHANNELS
    if len(parts) == 3:
        names = [c.strip().lower() for c in parts[2].split(",") if c.strip()]
        bad = [c for c in names if c not in CHANNEL_ALIASES]
        if bad or not names:
            raise SynthError(f"sensor {text!r}: channel {bad[0] if bad else parts[2]!r} is unknown "
                             "(disp, acc)")
        given = {CHANNEL_ALIASES[c] for c in names}
        chans = tuple(c for c in CHANNELS if c in given)
    if not math.isfinite(x) or not 0.0 <= x <= span_m:
        raise SynthError(f"sensor {text!r}: x = {x:g} m lies beyond the span [0, {span_m:g}] m")
    if any(c in sid for c in ",\" ."):
        raise SynthError(f"sensor {text!r}: id {sid!r} must hold no comma, quote, dot or space")
    return Sensor(sid, float(x), chans)


def sensor_layout(spec, span_m: float, sensor_x_m: float | None = None,
                  bridge: BridgeParameters | None = None) -> tuple[Sensor, ...]:
    """The sensors of ``spec``: None (one sensor ``sensor`` at ``sensor_x_m``, or ``mid``
    at mid-span, both channels), a layout name of :data:`SENSOR_LAYOUTS` (positions as
    fractions of the whole length ``span_m``), :data:`FIELDS_LAYOUT` (one sensor at the
    middle of every field of ``bridge``), or a sequence of :class:`Sensor` /
    ``ID:X[:CHANNELS]`` strings (:func:`parse_sensor`).

    ``bridge`` (the campaign's span): on a continuous span the default ``mid`` sits at
    the span's own default sensor position, the middle of its longest field
    (:attr:`BridgeParameters.sensor_position_m`), not at half the length, which may be
    an inner support."""
    if spec is None:
        if sensor_x_m is None:
            x = 0.5 * span_m if bridge is None else bridge.sensor_position_m
            return (Sensor("mid", x, CHANNELS),)
        return (parse_sensor(f"sensor:{sensor_x_m!r}", span_m),)
    if isinstance(spec, str):
        spec = [spec]
    if len(spec) == 1 and spec[0] == FIELDS_LAYOUT:
        if bridge is None:
            raise SynthError(f"sensor layout {FIELDS_LAYOUT!r} needs the span")
        starts, lengths = bridge.support_positions_m, bridge.field_lengths_m
        return tuple(Sensor(f"f{k + 1}", starts[k] + 0.5 * lengths[k], CHANNELS)
                     for k in range(bridge.n_fields))
    if len(spec) == 1 and isinstance(spec[0], str) and spec[0] in SENSOR_LAYOUTS:
        return tuple(Sensor(sid, frac * span_m, chans) for sid, frac, chans in SENSOR_LAYOUTS[spec[0]])
    out = []
    for item in spec:
        if isinstance(item, Sensor):
            out.append(item)
        elif isinstance(item, str) and ":" in item:
            out.append(parse_sensor(item, span_m))
        else:
            raise SynthError(f"sensor layout {item!r} is unknown (layouts: "
                             f"{', '.join(SENSOR_LAYOUTS)}, {FIELDS_LAYOUT}; or "
                             "ID:X[:CHANNELS])")
    ids = [s.id for s in out]
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise SynthError(f"sensor id {twice[0]!r} is used twice")
    return tuple(out)


def passage_compositions(composition: str, compositions, n: int, draw: bool,
                         rng: np.random.Generator) -> list[str]:
    """Per-passage compositions: all ``composition``, or ``compositions`` cycled (or, with
    ``draw``, drawn uniformly per passage from ``rng``)."""
    choices = [composition] if not compositions else list(compositions)
    kinds = {}
    for c in [composition] + choices:
        kinds[c] = train_of(c).axles is not None
    if len(set(kinds.values())) > 1:
        raise SynthError(f"compositions {', '.join(kinds)} mix EN57 and axle-list trains: a "
                         "campaign holds one kind (axle lists run as moving forces)")
    if draw:
        return [choices[int(k)] for k in rng.integers(0, len(choices), n)]
    return [choices[k % len(choices)] for k in range(n)]


def train_of(composition: str) -> Train:
    """The train of ``composition``: EN57 car letters (``"RSSR"``), an HSLM-A name
    (``"HSLM-A4"``) or a TOML train file (:func:`vehicle_fmu.train.train_from_spec`; an axle
    list there: ``[train] axles = [{x_m = 0.0, load_N = 170e3}, ...]``); SynthError naming
    it when it is none of these."""
    try:
        return train_from_spec(composition)
    except VehicleError as exc:
        raise SynthError(f"composition {composition!r}: {exc}") from None


def passage_temperatures(temperatures, n: int, rng: np.random.Generator) -> list[float] | None:
    """Per-passage temperatures [°C]: None, a :class:`TemperatureRange` (drawn), one value
    for all or one value per passage."""
    if temperatures is None:
        return None
    if isinstance(temperatures, TemperatureRange):
        return [round(t, 2) for t in temperatures.draw(n, rng)]   # as a logger writes them
    values = [float(v) for v in np.atleast_1d(np.asarray(temperatures, dtype=float))]
    if len(values) == 1:
        values = values * n
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise SynthError(f"temperatures {temperatures!r} must be one finite value or one per "
                         f"passage ({n})")
    return values


def base_setup(bridge, composition: str, model: str, sensor_x_m: float | None = None,
               sensors_x_m=None) -> ModelSetup:
    """The span and train as a :class:`ModelSetup` (the preset's step and filter), with
    the sensor at ``sensor_x_m`` or, given ``sensors_x_m``, sensors there.

    ``bridge``: a preset name or a preset with overrides, e.g. a continuous span
    (anything :func:`span_spec` takes); ``composition``: anything :func:`train_of`
    takes.  An axle-list train runs as moving forces: its setup's model is ``"mf"``
    whatever ``model``."""
    spec = span_spec(bridge)
    preset = spec.preset
    params = spec.parameters
    if sensors_x_m is not None:
        params = params.with_overrides(sensors_x_m=tuple(float(x) for x in sensors_x_m))
    elif sensor_x_m is not None:
        params = params.with_overrides(sensor_x_m=float(sensor_x_m))
    # the diagnosing model's damping law (models.band_damping): this field is our own model
    params = band_damping(params, preset.lowpass_hz)
    train = train_of(composition)
    model = "mf" if train.axles is not None else model
    return ModelSetup(bridge=params, train=train, model=model,
                      time_step_s=preset.time_step_s, lowpass_hz=preset.lowpass_hz)


def answer_path_for(campaign_dir: str | Path) -> Path:
    p = Path(campaign_dir)
    return p.with_name(p.name + ".answer.json")


def record_window(span_m: float, train: Train, speed_kmh: float, settings: FieldSettings
                  ) -> tuple[float, float]:
    """(start, end) [s] campaign time of a passage's record: ``lead_s`` before t = 0 to
    ``tail_s`` after the last axle leaves the span, on the sampling grid."""
    fs = settings.sample_rate_hz
    last_off = (span_m + train.axle_base_m()) / (speed_kmh / 3.6)
    return -settings.lead_s, math.ceil((last_off + settings.tail_s) * fs) / fs


def old_field_setups(bridge, comps, temps, sensors, effects, model: str,
                     rng: np.random.Generator) -> tuple[list[ModelSetup], list]:
    """The old field's model setup of every passage and the effects as applied.

    ``bridge``: a preset name or a preset with overrides (:func:`span_spec`).
    One setup per composition (the span with every sensor, that
    composition's EN57 train, the logged temperatures), every effect applied
    in turn to each through the effect registry (field-only effects allowed),
    so that a change of the train (payload) reaches every composition;
    nuisance values not given are drawn from ``rng`` once, against the
    shortest train, so that they fit every passage.  Returns (setup of each
    passage, [(effect id, parameters with nuisance)])."""
    temps_tuple = tuple(temps) if temps is not None else ()
    bases = {c: replace(base_setup(bridge, c, model, sensors_x_m=[s.x_m for s in sensors]),
                        temperatures_c=temps_tuple) for c in dict.fromkeys(comps)}
    shortest = min(bases, key=lambda c: len(bases[c].train.cars))
    setups, applied = dict(bases), []
    for effect_id, params in effects:
        effect = get_effect(effect_id, field_only=True)
        why = effect.not_applicable(setups[shortest])
        if why is not None:
            raise SynthError(f"effect {effect_id} cannot act on this campaign: {why}")
        full = effect.draw_nuisance(params, len(comps), setups[shortest], rng)
        setups = {c: effect.apply(su, full) for c, su in setups.items()}
        applied.append((effect_id, full))
    return [setups[c] for c in comps], applied


def _truth_field(setups: list[ModelSetup], sensors, speeds, settings, rng, out_name):
    """Per passage (time_s, {column: array}) and the displacement offsets of the old field;
    ``setups[k]`` is passage k's model setup (its composition's, with every effect)."""
    fs = settings.sample_rate_hz
    channels = sensor_channels(sensors)
    rows = {s.id: k for k, s in enumerate(sensors)}
    signals, offsets = {}, []
    for k, (v, setup) in enumerate(zip(speeds, setups)):
        pid = f"p{k + 1:02d}"
        start, end = record_window(setup.bridge.span_m, setup.train, v, settings)
        sc = passage_scenario(setup, v, start, end, name=pid, passage_index=k)
        if sc.train.axles is not None:      # moving forces: no contact, the model finer
            res = run_monolithic(replace(sc, time_step_s=sc.time_step_s / settings.substeps),
                                 progress=False)
        else:
            res = run_truth(sc, profile=setup.profile, wheel_profile=setup.wheel_profile(k),
                            contact=settings.contact, substeps=settings.substeps)
        tau = np.arange(int(round((end - start) * fs)) + 1) / fs
        t_fine = res.time_s
        fine_fs = 1.0 / (t_fine[1] - t_fine[0])
        sampled = {}
        for ch in CHANNELS:
            y = lowpass(res.sensor_signals(ch), fine_fs, 0.4 * fs, order=8)   # (K, n_fine)
            sampled[ch] = CubicSpline(t_fine, y, axis=1)(tau)
        cols, passage_offsets = {}, {}
        for sid, ch in channels:
            y = sampled[ch][rows[sid]]
            if ch == "displacement":
                off = float(rng.uniform(-settings.offset_max_m, settings.offset_max_m))
                passage_offsets[sid] = off
                y = y + off + rng.normal(0.0, settings.displacement_noise_m, tau.size)
            else:
                y = y * setup.acceleration_gain + rng.normal(0.0, settings.acceleration_noise_m_s2,
                                                             tau.size)
            cols[column_name(sid, ch)] = y
        signals[pid] = (start + tau, cols)
        offsets.append(passage_offsets)
        log.info("synth %s: %s at %g km/h (%s), %d samples, %d steps with a lifted wheel",
                 out_name, pid, v, setup.train.composition, tau.size,
                 res.metadata.get("steps_with_lifted_wheel", 0))
    return signals, offsets


def _independent_field(out_dir, bridge, composition, sensors, speeds, comps, temps, effects,
                       seed, settings, answer_path, notes, options) -> dict:
    """Write the campaign with the independent field (:mod:`master.diagnosis.field`,
    :func:`~master.diagnosis.field.synthesize_field`, which also writes its answer file);
    returns that answer.  ``options``: further :class:`~master.diagnosis.field.FieldSpec`
    keys (e.g. ``mesh_factor``, ``step_divisor``)."""
    try:
        from .field import EffectSpec, FieldSpec, PassageSpec, SensorSpec, synthesize_field
    except ImportError as exc:
        raise SynthError(f"field 'independent' needs master.diagnosis.field.synthesize_field, "
                         f"which cannot be imported: {exc}") from None
    try:
        spec = FieldSpec(
            bridge=bridge, composition=composition,
            sensors=tuple(SensorSpec(s.id, s.x_m, s.channels) for s in sensors),
            passages=tuple(PassageSpec(v, None if c == composition else c,
                                       None if temps is None else temps[k])
                           for k, (v, c) in enumerate(zip(speeds, comps))),
            effects=tuple(EffectSpec(e, dict(p)) for e, p in effects),
            sample_rate_hz=settings.sample_rate_hz, lead_s=settings.lead_s,
            tail_s=settings.tail_s, displacement_noise_m=settings.displacement_noise_m,
            acceleration_noise_m_s2=settings.acceleration_noise_m_s2, notes=notes,
            **(options or {}))
    except (TypeError, ValueError) as exc:
        raise SynthError(f"independent field: {exc}") from None
    try:
        path = synthesize_field(out_dir, spec, seed, answer_path)
    except ValueError as exc:       # a spec the field cannot realise (it writes nothing then)
        raise SynthError(f"independent field: {exc}") from exc
    return json.loads(Path(path).read_text())


def synthesize(out_dir: str | Path, bridge: str = "KO30", composition: str = "RSSR",
               speeds_kmh=(20, 30, 40, 50, 60), effects=(), seed: int = 1,
               settings: FieldSettings = FieldSettings(), sensor_x_m: float | None = None,
               answer_path: str | Path | None = None, notes: str = "", progress=None, *,
               sensors=None, compositions=None, draw_compositions: bool = False,
               temperatures_c=None, field: str = "old", field_options: dict | None = None,
               bridge_overrides: dict | None = None) -> dict:
    """Write a ``vbi-campaign/2`` campaign with the hidden ``effects`` [(id, params), ...]
    to ``out_dir`` and its answer file; returns the answer.

    ``sensors``: the layout (:func:`sensor_layout`; default one sensor at
    ``sensor_x_m`` or mid-span recording both channels).  ``compositions``:
    per-passage compositions, cycled over the passages (drawn with
    ``draw_compositions``); the campaign's train is ``composition`` and the
    passages that run another write a ``train`` override.  A composition is EN57
    car letters or, a project extension, an axle-list train (an HSLM-A name or a
    TOML train file, :func:`train_of`): then every passage's must be one, the
    campaign runs as moving forces and only effects that can act on moving forces
    are allowed (module docstring).  ``temperatures_c``:
    logged deck temperatures (a :class:`TemperatureRange` drawn per passage, one
    value, or one per passage; needed by ``temperature_stiffness``).  Several
    effects act at once; field-only effects (outside the catalogue) are
    allowed.  Nuisance values not given (wheel-flat wheelset and per-passage
    phase, irregularity seed) are drawn from ``seed``.  ``field``: ``"old"``
    or ``"independent"`` (module docstring; ``field_options`` are further
    keys of the independent field's spec, and that field writes its own
    answer file, whose keys it documents).  ``settings``: the measurement
    chain of the old field; the independent field takes its sample rate,
    lead, tail and noise levels.  Nothing is written when an option is wrong.

    ``bridge``: a preset name, or a preset with overrides in the campaign's bridge
    keys — a continuous span, e.g. ``'{preset = "KO30", spans_m = [20.0, 25.0],
    n_elements = [10, 12]}'`` (inline TOML, a TOML file with a ``[bridge]`` table or
    a dict: :func:`span_spec`); ``bridge_overrides`` adds overrides on top.  The
    campaign.json ``bridge`` table carries them, so the diagnosis models the same
    span; the old field runs it (every effect on every field, as the effects say);
    the independent field takes a preset alone.
    """
    out_dir = Path(out_dir)
    if field not in FIELDS:
        raise SynthError(f"field {field!r} is unknown (known: {', '.join(FIELDS)})")
    span = span_spec(bridge, bridge_overrides)
    if field == "independent" and span.overrides:
        raise SynthError(f"field 'independent' models a preset span only "
                         f"({span.preset_name}); bridge overrides {span.table()} need the old "
                         "field (--field old)")
    rng = np.random.default_rng(seed)
    speeds = [float(s) for s in speeds_kmh]
    n = len(speeds)
    if not n or any(not math.isfinite(s) or s <= 0 for s in speeds):
        raise SynthError(f"speeds {speeds_kmh!r} must be positive numbers [km/h]")
    span_m = span.parameters.span_m
    layout = sensor_layout(sensors, span_m, sensor_x_m, span.parameters)
    comps = passage_compositions(composition, compositions, n, draw_compositions, rng)
    if field == "independent" and train_of(composition).axles is not None:
        raise SynthError(f"field 'independent' runs EN57 trains only; the axle-list train "
                         f"{composition!r} needs the old field (--field old)")
    temps = passage_temperatures(temperatures_c, n, rng)
    effects = [(e, dict(p)) for e, p in effects]
    for effect_id, _ in effects:
        if effect_id == "temperature_stiffness" and temps is None:
            raise SynthError("effect temperature_stiffness needs logged deck temperatures "
                             "(give temperatures_c / --temperatures-c)")
    applied = []
    if field == "old":
        for effect_id, _ in effects:
            get_effect(effect_id, field_only=True)      # unknown ids fail before any run
        fine_hz = settings.substeps / span.preset.time_step_s
        if fine_hz < settings.sample_rate_hz * (1 - 1e-9):
            raise SynthError(f"the old field's step ({settings.substeps} substeps of the "
                             f"preset's {span.preset.time_step_s:g} s: {fine_hz:g} Hz) is "
                             f"coarser than the sample rate {settings.sample_rate_hz:g} Hz: raise "
                             "--substeps or lower --sample-rate")
        setup_of, applied = old_field_setups(span, comps, temps, layout, effects, settings.model,
                                             rng)
        signals, offsets = _truth_field(setup_of, layout, speeds, settings, rng, out_dir.name)
    else:
        return _independent_field(out_dir, span.preset_name, composition, layout, speeds,
                                  comps, temps, effects, seed, settings, answer_path, notes,
                                  field_options)
    passages = []
    for k, v in enumerate(speeds):
        entry = {"id": f"p{k + 1:02d}", "file": f"p{k + 1:02d}.csv", "speed_kmh": v}
        if comps[k] != composition:
            entry["train"] = train_table(train_of(comps[k]))
        if temps is not None:
            entry["temperature_c"] = temps[k]
        passages.append(entry)
    meta = {"format": FORMAT_V2, "bridge": span.table(),
            "train": train_table(train_of(composition)),
            "sensors": [{"id": s.id, "x_m": s.x_m, "channels": list(s.channels)} for s in layout],
            "passages": passages,
            "notes": notes or f"synthetic campaign (master.diagnosis.synth, field {field})"}
    write_campaign(out_dir, meta, signals)
    answer = _answer(out_dir, applied, seed, speeds, offsets, settings, span, composition,
                     comps, temps, layout, setup_of[0].model)
    path = Path(answer_path) if answer_path is not None else answer_path_for(out_dir)
    path.write_text(json.dumps(answer, indent=2, default=_json_default))
    return answer


def _answer(out_dir, applied, seed, speeds, offsets, settings, span: SpanSpec, composition,
            comps, temps, layout, load_model: str) -> dict:
    from .field.synthesize import expected_verdicts     # one rule for both fields' answers
    primary = applied[0] if applied else ("none", {})
    in_catalogue = all(get_effect(e, True).in_catalogue for e, _ in applied)
    public = _public(primary[0], primary[1])
    expected, main = expected_verdicts([e for e, _ in applied])
    return {
        "campaign": str(out_dir), "effect": primary[0], "parameters": public,
        "nuisance": {k: v for k, v in primary[1].items() if k not in public},
        "effects": [{"effect": e, "parameters": _public(e, p),
                     "nuisance": {k: v for k, v in p.items() if k not in _public(e, p)},
                     "in_catalogue": get_effect(e, True).in_catalogue} for e, p in applied],
        "in_catalogue": in_catalogue,
        "expected_verdict": main, "expected_effects": expected,
        "expected_remaining": "none" if in_catalogue else "unexplained",
        "seed": seed, "speeds_kmh": speeds, "compositions": comps, "temperatures_c": temps,
        "sensors": [asdict(s) for s in layout], "displacement_offsets_m": offsets,
        "field": asdict(settings), "field_model": "old", "load_model": load_model,
        "bridge": span.preset_name, "bridge_overrides": {k: v for k, v in span.table().items() if k != "preset"},
        "composition": composition,
    }


def _public(effect_id: str, params: dict) -> dict:
    if effect_id == "none":
        return {}
    names = [p.name for p in get_effect(effect_id, True).parameters]
    return {k: params[k] for k in names if k in params}


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)

"""Measurement campaigns: read, validate and write the folder format (versions 1 and 2).

The format is documented in ``master/diagnosis/FORMATS.md``.  Version 1
(``vbi-campaign/1``) has one sensor recording displacement and acceleration;
version 2 (``vbi-campaign/2``) has several sensors, each with its own
channels, per-passage trains and logged conditions (``temperature_c`` and
other ``<name>_<unit>`` numbers).  A version 1 campaign reads as version 2
with one sensor of id ``sensor`` recording both channels.  The span is a preset
plus overrides in the project's scenario keys (:data:`BRIDGE_OVERRIDES`),
including a continuous span: ``spans_m``, per-field arrays of EI, mass and
element counts, per-support stiffnesses ("inf" = rigid).

PROJECT EXTENSION of version 2 (FORMATS.md "Axle-list trains"; strict readers
of the shared contract refuse such files): a campaign's and a passage's
train may be an axle list, ``{"preset": "HSLM-A4"}`` or ``{"axles": [{"x_m":
0.0, "load_N": 170000.0}, ...]}`` (parsed by the scenario's
:func:`vehicle_fmu.train.train_from_table`); such trains run as moving forces,
and a campaign does not mix them with EN57 trains.

Reading validates *everything* (JSON keys, presets, sensors, every CSV:
header, numbers, finiteness, uniform sampling, rate, record length for the
passage's own train) before anything is returned, so a command that reads a
campaign first writes nothing when it is malformed.  Every error is a
:class:`CampaignError` naming the campaign, the file / passage / sensor and
the offending value.  :func:`write_campaign` writes only what
:func:`read_campaign` accepts: it writes into a temporary folder, reads it
back and only then moves the files into place.

Signals are raw (unfiltered, noise included), SI units, vertical quantities
**positive downward**: displacement [m], acceleration [m/s²], over campaign
time [s] (0 when the first axle passes the entry support).
"""
from __future__ import annotations

import json
import logging
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge_fmu import BridgeParameters, BridgePreset, bridge_preset
from bridge_fmu.errors import BridgeError
from vehicle_fmu import Train
from vehicle_fmu.errors import VehicleError
from vehicle_fmu.hslm import HSLM_A_NAMES, is_hslm_name
from vehicle_fmu.train import train_from_table

from ..errors import VbiError

log = logging.getLogger(__name__)

FORMAT_V1 = "vbi-campaign/1"
FORMAT_V2 = "vbi-campaign/2"
FORMAT = FORMAT_V1                      # the version-1 name (kept for old callers)
FORMATS = {1: FORMAT_V1, 2: FORMAT_V2}
HEADER = ("time_s", "displacement_m", "acceleration_m_s2")   # the version-1 header
CHANNELS = ("displacement", "acceleration")                  # in this order, always
CHANNEL_UNITS = {"displacement": "displacement_m", "acceleration": "acceleration_m_s2"}
V1_SENSOR_ID = "sensor"
MIN_RATE_HZ = 200.0
MIN_LEAD_S = 1.0       # record starts at least this long before t = 0
MIN_TAIL_S = 2.0       # ... and ends this long after the last axle leaves the span
MIN_SAMPLES = 16
ROLES = ("calibration", "validation")
# Keys of campaign.json "bridge" that override the preset (the project's scenario keys,
# ``[bridge]`` of a scenario TOML, master/scenario.py; bridge_fmu/CONTINUOUS_SPANS.md).  A
# continuous span: ``spans_m`` (field lengths [m], entry first), the per-field keys one
# number for every field or an array of one per field, ``support_stiffness_N_per_m`` one
# number for every support or an array of one per support (fields + 1, entry first), each
# a number [N/m] or "inf" (rigid).
BRIDGE_OVERRIDES = ("span_m", "spans_m", "mass_per_m_kg_m", "bending_stiffness_N_m2",
                    "damping_ratio", "n_elements", "damping_frequency_hz",
                    "support_stiffness_N_per_m")
PER_FIELD_OVERRIDES = ("mass_per_m_kg_m", "bending_stiffness_N_m2", "n_elements")
PER_SUPPORT_OVERRIDES = ("support_stiffness_N_per_m",)
ARRAY_OVERRIDES = ("spans_m",) + PER_FIELD_OVERRIDES + PER_SUPPORT_OVERRIDES   # may be arrays
RIGID_SUPPORT = "inf"       # how campaign.json spells a rigid support's stiffness
TRAIN_PRESETS = ("EN57",)
# PROJECT EXTENSION of version 2 (FORMATS.md "Axle-list trains"): a train given axle by axle,
# run as moving forces; the keys of a scenario TOML's [train] (vehicle_fmu.train).
AXLE_LIST_KEYS = ("axles", "axle_positions_m", "axle_loads_N")
AXLE_LIST_PRESET = "axles"      # Passage.train_preset of an explicit axle list
# Keys of a passage entry with a meaning of their own (not logged conditions).
PASSAGE_KEYS = ("id", "file", "speed_kmh", "role", "train", "temperature_c")
TEMPERATURE_KEY = "temperature_c"
# Plausible deck temperatures [°C]; outside this a logged value is taken for a unit error.
TEMPERATURE_RANGE_C = (-60.0, 80.0)


class CampaignError(VbiError, ValueError):
    """A malformed campaign; the message names the campaign, the file / passage / sensor
    and the problem with its value."""

    def __init__(self, campaign, where: str, problem: str):
        self.campaign, self.where, self.problem = str(campaign), where, problem
        super().__init__(f"campaign {campaign}: {where}: {problem}")


def column_name(sensor_id: str, channel: str) -> str:
    """CSV column of ``channel`` of sensor ``sensor_id`` in version 2:
    ``<id>.displacement_m`` or ``<id>.acceleration_m_s2``."""
    return f"{sensor_id}.{CHANNEL_UNITS[channel]}"


@dataclass(frozen=True)
class Sensor:
    """One sensor: ``id``, position ``x_m`` [m] from the entry support and the channels
    it records, a non-empty subset of ("displacement", "acceleration") in that order."""

    id: str
    x_m: float
    channels: tuple[str, ...] = CHANNELS

    def __post_init__(self):
        if tuple(c for c in CHANNELS if c in self.channels) != tuple(self.channels) \
                or not self.channels:
            raise ValueError(f"sensor {self.id!r}: channels {self.channels!r} must be a non-empty "
                             f"subset of {CHANNELS} in that order")


@dataclass(frozen=True)
class Passage:
    """One recorded passage.

    ``signals`` (C, n) holds the raw records of ``channels`` ((sensor_id, channel)
    pairs, the campaign's :attr:`Campaign.channels` order) over campaign time
    ``time_s`` (n,) [s]: displacement [m], acceleration [m/s²], positive
    downward.  ``train`` is the passage's own train (the campaign's unless the
    passage overrides it); ``temperature_c`` the logged deck temperature [°C]
    or None; ``conditions`` the other logged ``<name>_<unit>`` numbers.
    """

    id: str
    file: str
    speed_kmh: float
    role: str | None
    time_s: np.ndarray
    signals: np.ndarray
    channels: tuple[tuple[str, str], ...]
    train_preset: str
    composition: str
    train: Train
    temperature_c: float | None = None
    conditions: dict = field(default_factory=dict)
    campaign: str = ""

    @property
    def sample_rate_hz(self) -> float:
        return 1.0 / float(np.mean(np.diff(self.time_s)))

    @property
    def speed_m_s(self) -> float:
        return self.speed_kmh / 3.6

    def channel_index(self, sensor_id: str, channel: str) -> int:
        """Row of (``sensor_id``, ``channel``) in :attr:`signals`; CampaignError if absent."""
        try:
            return self.channels.index((sensor_id, channel))
        except ValueError:
            raise CampaignError(self.campaign, f"passage {self.id}",
                                f"sensor {sensor_id!r} has no {channel!r} channel (channels: "
                                f"{', '.join(f'{s}.{c}' for s, c in self.channels)})") from None

    def signal(self, sensor_id: str, channel: str) -> np.ndarray:
        """The raw record of ``channel`` of sensor ``sensor_id`` [m] or [m/s²], downward."""
        return self.signals[self.channel_index(sensor_id, channel)]

    def _first(self, channel: str) -> np.ndarray:
        for k, (_, c) in enumerate(self.channels):
            if c == channel:
                return self.signals[k]
        raise CampaignError(self.campaign, f"passage {self.id}",
                            f"no sensor records {channel} (channels: "
                            f"{', '.join(f'{s}.{c}' for s, c in self.channels)})")

    @property
    def displacement_m(self) -> np.ndarray:
        """Displacement [m], downward, of the first sensor that records it."""
        return self._first("displacement")

    @property
    def acceleration_m_s2(self) -> np.ndarray:
        """Acceleration [m/s²], downward, of the first sensor that records it."""
        return self._first("acceleration")


@dataclass(frozen=True)
class Campaign:
    """A validated campaign folder.

    ``bridge`` carries the campaign's overrides (``overrides``, as
    :func:`bridge_overrides` reads them: e.g. a continuous span's ``spans_m`` and
    per-field tuples) with ``sensor_x_m`` at the first sensor and, in version 2,
    ``sensors_x_m`` at every sensor (in ``sensors`` order); ``train_preset``/``composition``/``train`` are the campaign's train
    (each passage has its own, :attr:`Passage.train`; an axle list, :attr:`axle_list`, has
    preset "HSLM-A…" or "axles" and its name as composition); ``sensors`` every sensor,
    ``channels`` every (sensor_id, channel) in sensors order, displacement
    before acceleration (the row order of :attr:`Passage.signals`).
    """

    path: Path
    preset_name: str
    preset: BridgePreset
    bridge: BridgeParameters
    train_preset: str
    composition: str
    train: Train
    sensor_x_m: float
    passages: tuple[Passage, ...]
    notes: str = ""
    raw: dict = field(default_factory=dict)
    format_version: int = 1
    sensors: tuple[Sensor, ...] = ()
    overrides: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def channels(self) -> tuple[tuple[str, str], ...]:
        return sensor_channels(self.sensors)

    @property
    def axle_list(self) -> bool:
        """True when the campaign's trains are axle lists (PROJECT EXTENSION of version 2,
        FORMATS.md "Axle-list trains"): every passage then runs as moving forces ("mf");
        a campaign never mixes them with EN57 trains (the reader refuses it)."""
        return self.train.axles is not None

    @property
    def compositions(self) -> tuple[str, ...]:
        """The distinct compositions of the passages, in order of first appearance."""
        return tuple(dict.fromkeys(p.composition for p in self.passages))

    def sensor(self, sensor_id: str) -> Sensor:
        for s in self.sensors:
            if s.id == sensor_id:
                return s
        raise CampaignError(self.path, "campaign.json sensors",
                            f"no sensor {sensor_id!r} (sensors: "
                            f"{', '.join(s.id for s in self.sensors)})")


def sensor_channels(sensors) -> tuple[tuple[str, str], ...]:
    """Every (sensor_id, channel) of ``sensors`` in order, displacement before acceleration."""
    return tuple((s.id, c) for s in sensors for c in s.channels)


def _require(obj, key, where, campaign, kind=None):
    if not isinstance(obj, dict) or key not in obj:
        raise CampaignError(campaign, where, f"required key {key!r} is missing")
    value = obj[key]
    if kind is not None and not isinstance(value, kind):
        raise CampaignError(campaign, where, f"key {key!r} = {value!r} has the wrong type")
    return value


def _real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def format_version(fmt, meta: dict, campaign: str) -> int:
    """The major version (1 or 2) of ``format`` value ``fmt``; absent: 2 if ``meta`` has
    ``sensors`` and no ``sensor``, else 1."""
    where = "campaign.json format"
    if fmt is None:
        return 2 if "sensors" in meta and "sensor" not in meta else 1
    if not isinstance(fmt, str) or fmt.split("/")[0] != "vbi-campaign" or "/" not in fmt:
        raise CampaignError(campaign, where, f"{fmt!r} is not a campaign format (need "
                                             f"{FORMAT_V1} or {FORMAT_V2})")
    major = fmt.split("/", 1)[1].split(".")[0]
    if major not in ("1", "2"):
        raise CampaignError(campaign, where, f"format {fmt!r} is not supported: version "
                                             f"{major!r} is unknown (need {FORMAT_V1} or "
                                             f"{FORMAT_V2})")
    return int(major)


def _train(tab, where, campaign, default_preset=None, default_composition=None, version=2):
    """(preset, composition, Train) of a ``train`` table.

    An EN57 table ``{"preset": "EN57", "composition": "RSSR"}`` (missing keys:
    the defaults, i.e. the campaign's EN57 train) or, a project extension of
    version 2 (:func:`_axle_list_train`), an axle-list train: ``{"preset":
    "HSLM-A4"}`` or ``{"axles": [{"x_m": ..., "load_N": ...}, ...]}``.
    """
    if not isinstance(tab, dict):
        raise CampaignError(campaign, where, f"train {tab!r} must be an object")
    preset = tab.get("preset")
    if any(k in tab for k in AXLE_LIST_KEYS) or is_hslm_name(preset):
        if version < 2:
            raise CampaignError(campaign, where, f"train {tab!r} is an axle-list train: a "
                                                 f"project extension of {FORMAT_V2}, not "
                                                 f"available in {FORMAT_V1}")
        return _axle_list_train(tab, where, campaign)
    if default_preset is None or "preset" in tab:
        preset = _require(tab, "preset", where, campaign, str)
    else:
        preset = default_preset
    if preset.upper() not in TRAIN_PRESETS:
        raise CampaignError(campaign, f"{where}.preset",
                            f"{preset!r} is unknown (known: {', '.join(TRAIN_PRESETS)}; "
                            f"project extension: {', '.join(HSLM_A_NAMES)} or an axle list "
                            f"\"axles\")")
    if default_composition is None or "composition" in tab:
        composition = _require(tab, "composition", where, campaign, str)
    else:
        composition = default_composition
    if is_hslm_name(composition):
        raise CampaignError(campaign, f"{where}.composition",
                            f"{composition!r} is an axle-list preset, not EN57 car letters: give "
                            f"it as {{\"preset\": \"{composition}\"}}")
    try:
        train = Train.from_composition(composition)
    except VehicleError as exc:
        raise CampaignError(campaign, f"{where}.composition",
                            f"{composition!r}: {exc}") from None
    return preset.upper(), composition, train


def _axle_list_train(tab: dict, where: str, campaign) -> tuple[str, str, Train]:
    """(preset, composition, Train) of an axle-list ``train`` table (PROJECT EXTENSION of
    version 2, FORMATS.md "Axle-list trains"): exactly one of

    * ``{"preset": "HSLM-A1"}`` … ``"HSLM-A10"`` (EN 1991-2 Annex E, :mod:`vehicle_fmu.hslm`):
      preset and composition are the train's name;
    * ``{"axles": [{"x_m": 0.0, "load_N": 170000.0}, ...], "name": "..."}`` or
      ``{"axle_positions_m": [...], "axle_loads_N": [...], "name": "..."}``: ``x_m`` [m]
      behind the leading axle, strictly increasing, ``load_N`` [N] > 0, downward (the keys
      of a scenario TOML's ``[train]``); preset :data:`AXLE_LIST_PRESET`, composition the
      ``name`` (default "axles").

    Parsed and validated by :func:`vehicle_fmu.train.train_from_table`, the scenario's
    reader (one parser for both); its error, naming the axle and the value, becomes a
    CampaignError at ``where``.
    """
    preset = tab.get("preset")
    given = [k for k in AXLE_LIST_KEYS if k in tab]
    if "composition" in tab:
        raise CampaignError(campaign, where, f"gives composition {tab['composition']!r} beside "
                                             f"an axle-list train "
                                             f"({preset if is_hslm_name(preset) else given[0]}): "
                                             "give one train")
    if given and preset is not None:
        raise CampaignError(campaign, where, f"gives both preset {preset!r} and {given[0]}: an "
                                             "axle list has no preset (give one train)")
    if is_hslm_name(preset):
        table = {"composition": preset.strip().upper()}
    else:
        table = {k: tab[k] for k in given + ["name"] if k in tab}
        if is_hslm_name(tab.get("name")):
            raise CampaignError(campaign, f"{where}.name",
                                f"{tab['name']!r} names an HSLM-A preset: give the preset as "
                                f"{{\"preset\": \"{tab['name']}\"}} or name the axle list "
                                "otherwise")
        axles = tab.get("axles")
        if isinstance(axles, list):
            for i, axle in enumerate(axles, start=1):
                if isinstance(axle, dict) and "offset_m" in axle and "x_m" not in axle:
                    raise CampaignError(campaign, f"{where}.axles[{i}]",
                                        f"{axle!r}: give the axle's distance behind the leading "
                                        "axle as x_m [m] (the scenario's [train] axles key), "
                                        "not offset_m")
    try:
        train = train_from_table(table, where=where)
    except VehicleError as exc:
        raise CampaignError(campaign, where, str(exc)) from None
    name = train.composition
    return (name if is_hslm_name(preset) else AXLE_LIST_PRESET), name, train


def train_table(train: Train) -> dict:
    """The campaign.json ``train`` table of ``train``: ``{"preset": "EN57", "composition":
    letters}`` for EN57 cars; for an axle list (PROJECT EXTENSION of version 2)
    ``{"preset": "HSLM-A4"}`` for an HSLM-A train of :mod:`vehicle_fmu.hslm` (its axles as
    the preset has them), else ``{"axles": [{"x_m": ..., "load_N": ...}, ...], "name": ...}``
    (x_m [m] behind the leading axle, load_N [N] downward).  :func:`read_campaign` reads
    it back as the same train."""
    if train.axles is None:
        return {"preset": "EN57", "composition": train.composition}
    name = train.composition
    if is_hslm_name(name) and Train.from_composition(name) == train:
        return {"preset": name}
    return {"axles": [{"x_m": x, "load_N": f} for x, f in zip(train.axles.offsets_m,
                                                                  train.axles.loads_N)],
            "name": name}


def _sensors(meta, version, span_m, campaign) -> tuple[Sensor, ...]:
    where = "campaign.json"
    if version == 1:
        sensor = _require(meta, "sensor", where, campaign, dict)
        x = _require(sensor, "x_m", f"{where} sensor", campaign)
        if not _real(x):
            raise CampaignError(campaign, f"{where} sensor.x_m", f"{x!r} is not a number")
        entries = [(V1_SENSOR_ID, float(x), CHANNELS, f"{where} sensor")]
    else:
        raw = _require(meta, "sensors", where, campaign, list)
        if not raw:
            raise CampaignError(campaign, f"{where} sensors", "is empty (need at least one sensor)")
        entries, seen = [], set()
        for k, entry in enumerate(raw):
            label = f"{where} sensors[{k}]"
            sid = _require(entry, "id", label, campaign, str)
            if not sid or sid != sid.strip() or "," in sid or '"' in sid:
                raise CampaignError(campaign, label, f"id {sid!r} must be a non-empty name without "
                                                     "commas, quotes or surrounding spaces")
            if sid in seen:
                raise CampaignError(campaign, label, f"sensor id {sid!r} is used twice")
            seen.add(sid)
            label = f"{where} sensor {sid}"
            x = _require(entry, "x_m", label, campaign)
            if not _real(x):
                raise CampaignError(campaign, f"{label} x_m", f"{x!r} is not a number")
            chans = _require(entry, "channels", label, campaign, list)
            bad = [c for c in chans if c not in CHANNELS]
            if bad:
                raise CampaignError(campaign, f"{label} channels", f"channel {bad[0]!r} is unknown "
                                                                   f"(known: {', '.join(CHANNELS)})")
            twice = [c for c in CHANNELS if chans.count(c) > 1]
            if twice:
                raise CampaignError(campaign, f"{label} channels", f"lists {twice[0]!r} twice")
            if not chans:
                raise CampaignError(campaign, f"{label} channels", "is empty")
            entries.append((sid, float(x), tuple(c for c in CHANNELS if c in chans), label))
    for sid, x, _, label in entries:
        if not 0.0 <= x <= span_m:
            raise CampaignError(campaign, f"{label} x_m", f"sensor {sid!r} at x_m = {x:g} m lies "
                                                          f"beyond the span [0, {span_m:g}] m")
    return tuple(Sensor(sid, x, chans) for sid, x, chans, _ in entries)


def _rigid_value(value, where: str, campaign):
    """A support stiffness of campaign.json as a number: "inf" (any case, also JSON's
    Infinity) is a rigid support; other strings are an error naming the value."""
    if isinstance(value, str):
        if value.strip().lower() in ("inf", "+inf", "infinity", "+infinity"):
            return math.inf
        raise CampaignError(campaign, where, f"{value!r} is not a stiffness: give a number "
                                             f"[N/m] or {RIGID_SUPPORT!r} (a rigid support)")
    return value


def bridge_overrides(tab: dict, campaign, where: str = "campaign.json bridge",
                     preset_fields: int = 1) -> dict:
    """The preset overrides of a campaign.json ``bridge`` table (:data:`BRIDGE_OVERRIDES`;
    other keys are ignored), as :meth:`BridgeParameters.with_overrides` takes them: arrays
    as tuples, "inf" support stiffnesses as ``math.inf``.  Shapes are checked here (an
    array holds numbers; on a preset of ``preset_fields`` = 1 field a per-field array
    needs ``spans_m`` unless it has one value); values by the span model, when the
    overrides are applied."""
    out = {}
    for key in BRIDGE_OVERRIDES:
        if key not in tab:
            continue
        value = tab[key]
        label = f"{where}.{key}"
        if isinstance(value, dict) or value is None:
            raise CampaignError(campaign, label, f"{value!r} must be a number" + (
                " or an array of numbers" if key in ARRAY_OVERRIDES else ""))
        if isinstance(value, list):
            if key not in ARRAY_OVERRIDES:
                raise CampaignError(campaign, label, f"{value!r} must be one number (it is "
                                                     "the same for the whole span)")
            items = []
            for i, v in enumerate(value):
                if isinstance(v, (list, dict)) or v is None:
                    raise CampaignError(campaign, f"{label}[{i}]", f"{v!r} must be a number")
                items.append(_rigid_value(v, f"{label}[{i}]", campaign)
                             if key in PER_SUPPORT_OVERRIDES else v)
            value = tuple(items)
        elif key in PER_SUPPORT_OVERRIDES:
            value = _rigid_value(value, label, campaign)
        out[key] = value
    if "spans_m" not in out and preset_fields == 1:
        for key in PER_FIELD_OVERRIDES + PER_SUPPORT_OVERRIDES:
            need = 2 if key in PER_SUPPORT_OVERRIDES else 1
            if isinstance(out.get(key), tuple) and len(out[key]) != need:
                per = "support" if key in PER_SUPPORT_OVERRIDES else "field"
                raise CampaignError(campaign, f"{where}.{key}",
                                    f"gives {len(out[key])} values (one per {per}) but the "
                                    "span has one field: give spans_m (the field lengths [m], "
                                    "entry first) beside it")
    return out


def bridge_table(preset: str, overrides: dict | None = None) -> dict:
    """A campaign.json ``bridge`` table: ``preset`` and the ``overrides``
    (:data:`BRIDGE_OVERRIDES`, e.g. ``spans_m``, per-field arrays), in strict JSON: arrays
    as lists, an infinite (rigid) support stiffness as "inf".  Unknown keys are an error
    (the table would carry something the reader ignores)."""
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(BRIDGE_OVERRIDES))
    if unknown:
        raise CampaignError("campaign.json", f"bridge.{unknown[0]}",
                            f"is not a bridge override (known: {', '.join(BRIDGE_OVERRIDES)})")
    return {"preset": preset, **{k: _json_value(overrides[k]) for k in BRIDGE_OVERRIDES
                                 if k in overrides}}


def _json_value(value):
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_json_value(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and math.isinf(value) and value > 0:
        return RIGID_SUPPORT
    return value


def _conditions(entry, label, campaign) -> tuple[float | None, dict]:
    """(temperature_c or None, other logged numeric ``<name>_<unit>`` conditions)."""
    temperature = entry.get(TEMPERATURE_KEY)
    if temperature is not None:
        if not _real(temperature):
            raise CampaignError(campaign, f"{label} {TEMPERATURE_KEY}",
                                f"{temperature!r} is not a finite number [°C]")
        lo, hi = TEMPERATURE_RANGE_C
        if not lo <= temperature <= hi:
            raise CampaignError(campaign, f"{label} {TEMPERATURE_KEY}",
                                f"{temperature!r} °C lies outside [{lo:g}, {hi:g}] °C")
        temperature = float(temperature)
    conditions = {}
    for key, value in entry.items():
        if key in PASSAGE_KEYS or "_" not in key.strip("_"):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue                    # not a logged number: an unknown key, ignored
        if not math.isfinite(value):
            raise CampaignError(campaign, f"{label} {key}", f"{value!r} is not a finite number")
        conditions[key] = float(value)
    return temperature, conditions


def read_campaign(path: str | Path) -> Campaign:
    """Read and validate the campaign folder ``path`` (version 1 or 2); raises CampaignError."""
    path = Path(path)
    name = str(path)
    if not path.is_dir():
        raise CampaignError(name, str(path), "is not a folder")
    meta_file = path / "campaign.json"
    try:
        meta = json.loads(meta_file.read_text())
    except FileNotFoundError:
        raise CampaignError(name, "campaign.json", "is missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CampaignError(name, "campaign.json", f"is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise CampaignError(name, "campaign.json", "must hold a JSON object")
    version = format_version(meta.get("format"), meta, name)
    where = "campaign.json"
    bridge_tab = _require(meta, "bridge", where, name, dict)
    preset_name = _require(bridge_tab, "preset", f"{where} bridge", name, str)
    try:
        preset = bridge_preset(preset_name)
    except BridgeError as exc:
        raise CampaignError(name, f"{where} bridge.preset", str(exc)) from None
    overrides = bridge_overrides(bridge_tab, name, preset_fields=preset.parameters.n_fields)
    ignored = sorted(set(bridge_tab) - set(BRIDGE_OVERRIDES) - {"preset"})
    if ignored:
        log.info("campaign %s: ignoring unknown bridge keys %s", name, ignored)
    train_tab = _require(meta, "train", where, name, dict)
    train_preset, composition, train = _train(train_tab, f"{where} train", name,
                                              version=version)
    try:
        span_only = preset.parameters.with_overrides(**overrides)
    except (BridgeError, TypeError) as exc:
        raise CampaignError(name, f"{where} bridge", str(exc)) from None
    sensors = _sensors(meta, version, span_only.span_m, name)
    _warn_rigid_support_sensors(sensors, span_only, name)
    placement = {"sensor_x_m": sensors[0].x_m}
    if version >= 2:        # every sensor on the span model (shared interface 1)
        placement["sensors_x_m"] = tuple(s.x_m for s in sensors)
    try:
        bridge = span_only.with_overrides(**placement)
    except (BridgeError, TypeError) as exc:
        raise CampaignError(name, f"{where} bridge/sensor", str(exc)) from None
    channels = sensor_channels(sensors)
    entries = _require(meta, "passages", where, name, list)
    if not entries:
        raise CampaignError(name, f"{where} passages", "is empty")
    seen = set()
    passages = []
    for k, entry in enumerate(entries):
        label = f"{where} passages[{k}]"
        pid = _require(entry, "id", label, name, str)
        if pid in seen:
            raise CampaignError(name, label, f"id {pid!r} is used twice")
        seen.add(pid)
        label = f"passage {pid}"
        file = _require(entry, "file", label, name, str)
        speed = _require(entry, "speed_kmh", label, name)
        if not _real(speed) or speed <= 0:
            raise CampaignError(name, label, f"speed_kmh = {speed!r} must be a positive number")
        role = entry.get("role")
        if role is not None and role not in ROLES:
            raise CampaignError(name, label, f"role {role!r} is unknown (known: {', '.join(ROLES)})")
        p_preset, p_comp, p_train = train_preset, composition, train
        temperature, conditions = None, {}
        if version >= 2:
            if "train" in entry:
                en57 = train.axles is None     # an axle list lends no defaults
                p_preset, p_comp, p_train = _train(entry["train"], f"{label} train", name,
                                                   train_preset if en57 else None,
                                                   composition if en57 else None, version)
            temperature, conditions = _conditions(entry, label, name)
        if version == 1:
            t, d, a = read_passage_csv(path / file, name, label)
            signals = np.vstack([d, a])
        else:
            t, signals = read_passage_columns(path / file, channels, name, label)
        _check_record(t, float(speed), span_only.span_m, p_train, name,
                      f"{label} ({file}, train {p_comp})")
        passages.append(Passage(pid, file, float(speed), role, t, signals, channels, p_preset,
                                p_comp, p_train, temperature, conditions, name))
    _refuse_mixed_trains(train, passages, name)
    ignored = sorted(set(meta) - {"format", "bridge", "train", "sensor", "sensors", "passages",
                                  "notes"})
    if ignored:
        log.info("campaign %s: ignoring unknown keys %s", name, ignored)
    return Campaign(path, preset_name, preset, bridge, train_preset, composition, train,
                    sensors[0].x_m, tuple(passages), str(meta.get("notes", "")), meta, version,
                    sensors, overrides)


def _refuse_mixed_trains(train: Train, passages, campaign) -> None:
    """CampaignError where axle-list trains (moving forces) and EN57 trains (the baseline
    vehicle model) share one campaign (FORMATS.md "Axle-list trains": why)."""
    kinds = [("an axle list" if p.train.axles is not None else "EN57", p) for p in passages]
    first = "an axle list" if train.axles is not None else "EN57"
    other = next(((k, p) for k, p in kinds if k != first), None)
    if other is None:
        return
    kind, p = other
    raise CampaignError(campaign, f"passage {p.id} train",
                        f"{p.composition!r} is {kind}, the campaign's train {train.composition!r} "
                        f"is {first}: a campaign mixing EN57 and axle-list trains is not "
                        "supported (one baseline load model per campaign; axle lists run as "
                        "moving forces): split it into two campaigns")


def _warn_rigid_support_sensors(sensors, bridge: BridgeParameters, campaign) -> None:
    """Log a warning for every sensor on a rigid support (it records noise alone)."""
    for sensor in sensors:
        for k, (x, stiffness) in enumerate(zip(bridge.support_positions_m,
                                               bridge.support_stiffnesses_N_per_m)):
            if math.isinf(stiffness) and abs(sensor.x_m - x) <= 1e-9 * bridge.span_m:
                log.warning("campaign %s: sensor %r at x_m = %g m sits on rigid support %d: "
                            "its channels record noise alone", campaign, sensor.id, sensor.x_m,
                            k + 1)


def _read_table(file: Path, campaign: str, label: str):
    """(header line, header names, body text, where) of a CSV; CampaignError if unreadable."""
    where = f"{label} ({file.name})"
    try:
        # utf-8-sig: a byte-order mark (spreadsheet exports) is not part of the header
        with open(file, "r", encoding="utf-8-sig") as fh:
            header = fh.readline().strip()
            body = fh.read()
    except FileNotFoundError:
        raise CampaignError(campaign, where, "file is missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(campaign, where, f"cannot be read: {exc}") from None
    return header, [h.strip() for h in header.split(",")], body, where


def _parse_rows(body: str, columns: list[int], names: list[str], campaign, where) -> np.ndarray:
    """The numbers of ``columns`` (indices into each line's cells) as (n, len(columns))."""
    need = max(columns) + 1
    rows = []
    for line_no, line in enumerate(body.splitlines(), start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) < need:
            raise CampaignError(campaign, where, f"line {line_no} has {len(cells)} cells, need "
                                                 f"{need}")
        try:
            values = [float(cells[c]) if cells[c].strip() else math.nan for c in columns]
        except ValueError:
            raise CampaignError(campaign, where, f"line {line_no} holds a cell that is not a "
                                                 f"number: {line.strip()[:80]!r}") from None
        if not all(math.isfinite(v) for v in values):
            j = [not math.isfinite(v) for v in values].index(True)
            raise CampaignError(campaign, where, f"line {line_no}: {names[j]} is empty or not "
                                                 f"finite ({cells[columns[j]].strip()!r}; gaps "
                                                 "are not supported)")
        rows.append(values)
    if len(rows) < MIN_SAMPLES:
        raise CampaignError(campaign, where, f"holds {len(rows)} samples: too short a record")
    return np.asarray(rows, dtype=float)


def _check_time(t: np.ndarray, campaign, where) -> None:
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise CampaignError(campaign, where, f"time_s does not increase at line {k + 3} "
                                             f"({t[k + 1]!r} s after {t[k]!r} s)")
    step = float(np.median(dt))
    bad = np.abs(dt - step) > 1e-3 * step
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise CampaignError(campaign, where, f"sampling is not uniform: step {dt[k]:.6g} s at "
                                             f"line {k + 3} against {step:.6g} s")
    rate = 1.0 / step
    if rate < MIN_RATE_HZ * (1 - 1e-6):
        raise CampaignError(campaign, where, f"sample rate {rate:.4g} Hz is below {MIN_RATE_HZ:g} Hz")


def read_passage_csv(file: Path, campaign: str = "", label: str = "passage"):
    """(time_s, displacement_m, acceleration_m_s2) of one version-1 passage CSV, validated."""
    header, names, body, where = _read_table(file, campaign, label)
    if tuple(names[:3]) != HEADER:
        raise CampaignError(campaign, where, f"header {header!r} must start with {','.join(HEADER)}")
    data = _parse_rows(body, [0, 1, 2], list(HEADER), campaign, where)
    _check_time(data[:, 0], campaign, where)
    return data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy()


def read_passage_columns(file: Path, channels, campaign: str = "", label: str = "passage"):
    """(time_s (n,), signals (C, n)) of one version-2 passage CSV, validated.

    ``channels``: the (sensor_id, channel) pairs to read, in the order of the
    rows returned.  Columns are found by name in any order (``time_s``, then
    ``<id>.displacement_m`` / ``<id>.acceleration_m_s2``; extra columns are
    ignored); with a single sensor a version-1 header (``displacement_m``,
    ``acceleration_m_s2``) means that sensor.
    """
    header, names, body, where = _read_table(file, campaign, label)
    index = {}
    for k, n in enumerate(names):
        if n in index:
            raise CampaignError(campaign, where, f"header {header[:120]!r} names column {n!r} twice")
        index[n] = k
    if "time_s" not in index:
        raise CampaignError(campaign, where, f"header {header[:120]!r} has no time_s column")
    single = len({s for s, _ in channels}) == 1
    wanted, cols = ["time_s"], [index["time_s"]]
    for sid, ch in channels:
        name = column_name(sid, ch)
        if name not in index and single and CHANNEL_UNITS[ch] in index:
            name = CHANNEL_UNITS[ch]            # a version-1 header: the single sensor
        if name not in index:
            raise CampaignError(campaign, where, f"channel {ch} of sensor {sid!r}: column "
                                                 f"{column_name(sid, ch)!r} is not in the CSV "
                                                 f"header {header[:120]!r}")
        wanted.append(name)
        cols.append(index[name])
    data = _parse_rows(body, cols, wanted, campaign, where)
    _check_time(data[:, 0], campaign, where)
    return data[:, 0].copy(), np.ascontiguousarray(data[:, 1:].T)


def _check_record(t, speed_kmh, span_m, train, campaign, where):
    step = float(np.median(np.diff(t)))
    if t[0] > -MIN_LEAD_S + step:
        raise CampaignError(campaign, where, f"too short a record: it starts at {t[0]:.4g} s, "
                                             f"need at least {MIN_LEAD_S:g} s before t = 0")
    last_off = (span_m + train.axle_base_m()) / (speed_kmh / 3.6)
    if t[-1] < last_off + MIN_TAIL_S - step:
        raise CampaignError(campaign, where, f"too short a record: it ends at {t[-1]:.4g} s, need "
                                             f"{MIN_TAIL_S:g} s after the last axle leaves the span "
                                             f"(at {last_off:.4g} s at {speed_kmh:g} km/h)")


def _meta_sensors(meta: dict, version: int, campaign: str) -> tuple[Sensor, ...]:
    """The sensors a meta dict declares, without the span check (the read-back does it)."""
    return _sensors(meta, version, math.inf, campaign)


def _columns(signals_entry, version: int, channels, pid: str, campaign: str):
    """(time_s, [(column name, array)]) of one passage's ``signals`` entry, checked."""
    where = f"signals[{pid!r}]"
    if not isinstance(signals_entry, tuple | list):
        raise CampaignError(campaign, where, "must be (time_s, {column: array}) or, in "
                                             "version 1, (time_s, displacement_m, "
                                             "acceleration_m_s2)")
    if len(signals_entry) == 3 and not isinstance(signals_entry[1], dict):
        if version != 1:
            raise CampaignError(campaign, where, "the (t, d, a) tuple form is for version 1 only; "
                                                 "give (time_s, {column: array})")
        t, d, a = signals_entry
        cols = {HEADER[1]: d, HEADER[2]: a}
    elif len(signals_entry) == 2 and isinstance(signals_entry[1], dict):
        t, cols = signals_entry
    else:
        raise CampaignError(campaign, where, "must be (time_s, {column: array})")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise CampaignError(campaign, where, f"time_s has shape {t.shape}, need (n,)")
    needed = list(HEADER[1:]) if version == 1 else [column_name(s, c) for s, c in channels]
    missing = [c for c in needed if c not in cols]
    if missing:
        raise CampaignError(campaign, where, f"column {missing[0]!r} is missing (columns given: "
                                             f"{', '.join(map(str, cols))})")
    out = []
    for name in needed + [c for c in cols if c not in needed]:
        if not isinstance(name, str) or "," in name or name == "time_s":
            raise CampaignError(campaign, where, f"column name {name!r} is not allowed")
        y = np.asarray(cols[name], dtype=float)
        if y.shape != t.shape:
            raise CampaignError(campaign, where, f"column {name!r} has shape {y.shape}, "
                                                 f"time_s {t.shape}")
        out.append((name, y))
    return t, out


def _strict_bridge(meta: dict) -> dict:
    """``meta`` with its ``bridge`` overrides in strict JSON (arrays as lists, a rigid
    support's infinite stiffness as "inf", :func:`bridge_table`); the rest as given."""
    tab = meta.get("bridge")
    if not isinstance(tab, dict):
        return meta
    return {**meta, "bridge": {k: _json_value(v) if k in BRIDGE_OVERRIDES else v
                               for k, v in tab.items()}}


def write_campaign(path: str | Path, meta: dict, signals: dict[str, tuple]) -> Path:
    """Write ``campaign.json`` and one CSV per passage; returns ``path``.

    ``signals[id] = (time_s, {column_name: array})`` with the format's column
    names (version 2: ``<id>.displacement_m``, ``<id>.acceleration_m_s2`` for
    every channel of every sensor; version 1: ``displacement_m``,
    ``acceleration_m_s2``); further columns are written after them.  The
    version-1 tuple form ``(time_s, displacement_m, acceleration_m_s2)`` keeps
    working for a version-1 ``meta``.  File names come from ``meta["passages"]``.
    Numbers are written with 17 significant digits, so reading gives the same
    arrays bit for bit.  The ``bridge`` overrides are written in strict JSON
    (tuples as arrays, an infinite support stiffness as "inf"), which reads back
    as the same span.

    Writes only a campaign that :func:`read_campaign` accepts: everything is
    written to a temporary folder beside ``path`` and read back first; on a
    :class:`CampaignError` nothing is written (an existing folder is left as
    it was).  Files of ``path`` not written by this call are left alone.
    """
    path = Path(path)
    name = str(path)
    if not isinstance(meta, dict):
        raise CampaignError(name, "campaign.json", "meta must be a dict")
    version = format_version(meta.get("format"), meta, name)
    channels = sensor_channels(_meta_sensors(meta, version, name))
    entries = _require(meta, "passages", "campaign.json", name, list)
    tables = []
    for entry in entries:
        pid = _require(entry, "id", "campaign.json passages[]", name, str)
        file = _require(entry, "file", f"passage {pid}", name, str)
        if Path(file).name != file:
            raise CampaignError(name, f"passage {pid}", f"file {file!r} must be a plain file name")
        if pid not in signals:
            raise CampaignError(name, f"passage {pid}", "has no signals to write")
        tables.append((file, *_columns(signals[pid], version, channels, pid, name)))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        for file, t, cols in tables:
            data = np.column_stack([t] + [y for _, y in cols])
            np.savetxt(tmp / file, data, delimiter=",", comments="", fmt="%.17g",
                       header=",".join(["time_s"] + [c for c, _ in cols]))
        (tmp / "campaign.json").write_text(json.dumps(_strict_bridge(meta), indent=2))
        try:
            read_campaign(tmp)
        except CampaignError as exc:
            raise CampaignError(name, exc.where, exc.problem) from None
        path.mkdir(parents=True, exist_ok=True)
        for file in [f for f, _, _ in tables] + ["campaign.json"]:
            os.replace(tmp / file, path / file)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path

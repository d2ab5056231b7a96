"""Measurement campaigns: read, validate and write the folder format.

The format is documented in ``master/diagnosis/FORMATS.md``.  Reading
validates *everything* (JSON keys, presets, every CSV: header, numbers,
finiteness, uniform sampling, rate, record length) before anything is
returned, so a command that reads a campaign first writes nothing when it is
malformed.  Every error is a :class:`CampaignError` naming the campaign, the
file and the problem.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge_fmu import BridgeParameters, BridgePreset, bridge_preset
from bridge_fmu.errors import BridgeError
from vehicle_fmu import Train
from vehicle_fmu.errors import VehicleError

from ..errors import VbiError

log = logging.getLogger(__name__)

FORMAT = "vbi-campaign/1"
HEADER = ("time_s", "displacement_m", "acceleration_m_s2")
MIN_RATE_HZ = 200.0
MIN_LEAD_S = 1.0       # record starts at least this long before t = 0
MIN_TAIL_S = 2.0       # ... and ends this long after the last axle leaves the span
ROLES = ("calibration", "validation")
# Keys of campaign.json "bridge" that override the preset (the project's scenario keys).
BRIDGE_OVERRIDES = ("span_m", "mass_per_m_kg_m", "bending_stiffness_N_m2", "damping_ratio",
                    "n_elements", "damping_frequency_hz", "support_stiffness_N_per_m")
TRAIN_PRESETS = ("EN57",)


class CampaignError(VbiError, ValueError):
    """A malformed campaign; the message names the campaign, the file and the problem."""

    def __init__(self, campaign, where: str, problem: str):
        self.campaign, self.where, self.problem = str(campaign), where, problem
        super().__init__(f"campaign {campaign}: {where}: {problem}")


@dataclass(frozen=True)
class Passage:
    """One recorded passage: signals [m], [m/s²] downward over campaign time [s]."""

    id: str
    file: str
    speed_kmh: float
    role: str | None
    time_s: np.ndarray
    displacement_m: np.ndarray
    acceleration_m_s2: np.ndarray

    @property
    def sample_rate_hz(self) -> float:
        return 1.0 / float(np.mean(np.diff(self.time_s)))

    @property
    def speed_m_s(self) -> float:
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class Campaign:
    """A validated campaign folder."""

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

    @property
    def name(self) -> str:
        return self.path.name


def _require(obj, key, where, campaign, kind=None):
    if not isinstance(obj, dict) or key not in obj:
        raise CampaignError(campaign, where, f"required key {key!r} is missing")
    value = obj[key]
    if kind is not None and not isinstance(value, kind):
        raise CampaignError(campaign, where, f"key {key!r} = {value!r} has the wrong type")
    return value


def _real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_campaign(path: str | Path) -> Campaign:
    """Read and validate the campaign folder ``path``; raises CampaignError."""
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
    fmt = meta.get("format")
    if fmt is not None and not (isinstance(fmt, str) and fmt.split("/")[0] == "vbi-campaign"
                                and fmt.split("/")[-1].split(".")[0] == "1"):
        raise CampaignError(name, "campaign.json", f"format {fmt!r} is not supported (need {FORMAT})")
    where = "campaign.json"
    bridge_tab = _require(meta, "bridge", where, name, dict)
    preset_name = _require(bridge_tab, "preset", f"{where} bridge", name, str)
    try:
        preset = bridge_preset(preset_name)
    except BridgeError as exc:
        raise CampaignError(name, f"{where} bridge.preset", str(exc)) from None
    overrides = {k: v for k, v in bridge_tab.items() if k in BRIDGE_OVERRIDES}
    ignored = sorted(set(bridge_tab) - set(BRIDGE_OVERRIDES) - {"preset"})
    if ignored:
        log.info("campaign %s: ignoring unknown bridge keys %s", name, ignored)
    train_tab = _require(meta, "train", where, name, dict)
    train_preset = _require(train_tab, "preset", f"{where} train", name, str)
    if train_preset.upper() not in TRAIN_PRESETS:
        raise CampaignError(name, f"{where} train.preset",
                            f"{train_preset!r} is unknown (known: {', '.join(TRAIN_PRESETS)})")
    composition = _require(train_tab, "composition", f"{where} train", name, str)
    try:
        train = Train.from_composition(composition)
    except VehicleError as exc:
        raise CampaignError(name, f"{where} train.composition", str(exc)) from None
    sensor = _require(meta, "sensor", where, name, dict)
    sensor_x = _require(sensor, "x_m", f"{where} sensor", name)
    if not _real(sensor_x):
        raise CampaignError(name, f"{where} sensor.x_m", f"{sensor_x!r} is not a number")
    try:
        bridge = preset.parameters.with_overrides(**overrides, sensor_x_m=float(sensor_x))
    except (BridgeError, TypeError) as exc:
        raise CampaignError(name, f"{where} bridge/sensor", str(exc)) from None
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
        t, d, a = read_passage_csv(path / file, name, label)
        _check_record(t, float(speed), bridge, train, name, f"{label} ({file})")
        passages.append(Passage(pid, file, float(speed), role, t, d, a))
    return Campaign(path, preset_name, preset, bridge, train_preset.upper(), composition, train,
                    float(sensor_x), tuple(passages), str(meta.get("notes", "")), meta)


def read_passage_csv(file: Path, campaign: str = "", label: str = "passage"):
    """(time_s, displacement_m, acceleration_m_s2) of one passage CSV, validated."""
    where = f"{label} ({file.name})"
    try:
        with open(file, "r", encoding="utf-8") as fh:
            header = fh.readline().strip()
            body = fh.read()
    except FileNotFoundError:
        raise CampaignError(campaign, where, "file is missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(campaign, where, f"cannot be read: {exc}") from None
    names = [h.strip() for h in header.split(",")]
    if tuple(names[:3]) != HEADER:
        raise CampaignError(campaign, where, f"header {header!r} must start with {','.join(HEADER)}")
    rows = []
    for line_no, line in enumerate(body.splitlines(), start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) < 3:
            raise CampaignError(campaign, where, f"line {line_no} has {len(cells)} cells, need 3")
        try:
            values = [float(c) if c.strip() else math.nan for c in cells[:3]]
        except ValueError:
            raise CampaignError(campaign, where, f"line {line_no} holds a cell that is not a "
                                                 f"number: {line.strip()[:80]!r}") from None
        if not all(math.isfinite(v) for v in values):
            col = HEADER[[not math.isfinite(v) for v in values].index(True)]
            raise CampaignError(campaign, where, f"line {line_no}: {col} is empty or not finite "
                                                 "(gaps are not supported)")
        rows.append(values)
    if len(rows) < 16:
        raise CampaignError(campaign, where, f"holds {len(rows)} samples: too short a record")
    data = np.asarray(rows)
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise CampaignError(campaign, where, f"time_s does not increase at line {k + 3}")
    step = float(np.median(dt))
    bad = np.abs(dt - step) > 1e-3 * step
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise CampaignError(campaign, where, f"sampling is not uniform: step {dt[k]:.6g} s at "
                                             f"line {k + 3} against {step:.6g} s")
    rate = 1.0 / step
    if rate < MIN_RATE_HZ * (1 - 1e-6):
        raise CampaignError(campaign, where, f"sample rate {rate:.4g} Hz is below {MIN_RATE_HZ:g} Hz")
    return t, data[:, 1].copy(), data[:, 2].copy()


def _check_record(t, speed_kmh, bridge, train, campaign, where):
    step = float(np.median(np.diff(t)))
    if t[0] > -MIN_LEAD_S + step:
        raise CampaignError(campaign, where, f"too short a record: it starts at {t[0]:.4g} s, "
                                             f"need at least {MIN_LEAD_S:g} s before t = 0")
    last_off = (bridge.span_m + train.axle_base_m()) / (speed_kmh / 3.6)
    if t[-1] < last_off + MIN_TAIL_S - step:
        raise CampaignError(campaign, where, f"too short a record: it ends at {t[-1]:.4g} s, need "
                                             f"{MIN_TAIL_S:g} s after the last axle leaves the span "
                                             f"(at {last_off:.4g} s at {speed_kmh:g} km/h)")


def write_campaign(path: str | Path, meta: dict, signals: dict[str, tuple]) -> Path:
    """Write ``campaign.json`` and one CSV per passage id in ``signals``.

    ``signals[id] = (time_s, displacement_m, acceleration_m_s2)``; the file
    names are taken from ``meta["passages"]``.
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    for entry in meta["passages"]:
        t, d, a = signals[entry["id"]]
        data = np.column_stack([t, d, a])
        np.savetxt(path / entry["file"], data, delimiter=",", header=",".join(HEADER),
                   comments="", fmt=("%.6f", "%.9e", "%.9e"))
    (path / "campaign.json").write_text(json.dumps(meta, indent=2))
    return path

"""What every step of a diagnosis shares: the baseline model and the prepared passages.

:func:`prepare_context` turns a validated :class:`~.campaign.Campaign` into a
:class:`DiagnosisContext`: the baseline :class:`~.model_setup.ModelSetup`
(preset span with the campaign's overrides and *all* its sensors, the
campaign's train and each passage's own, the logged temperatures, the
chosen baseline load model, the converged model step), every passage on its
analysis grid with its noise estimate per channel and its windows, the
calibration / held-out split and the frequency bands.  The context is plain
data, cheap to send to dask workers.

Channels: ``ctx.channels`` lists every (sensor_id, quantity) of the
campaign (sensors in order, displacement before acceleration); every
per-passage array of the diagnosis — measurements, predictions, residuals —
is (C, n) in that order.

Model step: the analysis grid keeps the preset's step; the model step is
chosen per span by :func:`converge_step` (Richardson estimate of the
discretisation error on a calibration passage against its noise floor) and
recorded in ``ctx.model_step_s`` and ``ctx.convergence``.

Damping and timing: the baseline span is damped by the diagnosing model's
law (:func:`.models.band_damping`: Rayleigh with ξ1 at f1 and at the band
limit), and once the step is chosen the campaign's measurement timing —
channel delays, per-passage speed scatter — is calibrated against it and
applied where timing is a large part of the misfit (:mod:`.timing`; ``ctx.timing``).

Split: passages keep the ``role`` the campaign gives them.  Where no role is
given, the passages are ordered by speed and every second one, starting
with the second slowest, is held out (``validation``), so held-out speeds
lie between calibration speeds; with two passages the faster is held out.

Forward selection: :meth:`DiagnosisContext.on_top_of` gives the context in
which the next effect is fitted on top of an enriched setup (its
predictions become the baseline).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from bridge_fmu import BridgeModel

from .gap import (analysis_bands, channel_weights, noise_energy, window_edges,
                  window_masks)
from .model_setup import ModelSetup
from .signals import PreparedPassage, prepare_measured
from .timing import calibrate_timing
from .timing_nuisances import EffectNuisances

log = logging.getLogger(__name__)

# Convergence check of the model step (METHOD.md §3).
CONVERGENCE_TARGET = 0.2      # discretisation error ≤ this × the noise floor (gap units)
MAX_REFINEMENT = 4            # the model step is at least the grid step / this (cost cap)


@dataclass
class DiagnosisContext:
    """The prepared campaign (see the module docstring).

    ``baseline``: passage index → (C, n) predictions of ``setup``;
    ``discretisation``: passage index → (C, n) discretisation error estimate;
    ``channels``: (sensor_id, quantity) per row; ``sensors``: (sensor_id, x_m)
    per sensor of the model span; ``grid_step_s``: the analysis grid's step;
    ``model_step_s``: the model's integration step (``setup.time_step_s``);
    ``convergence``: how it was chosen.
    """

    campaign: str
    setup: ModelSetup
    passages: list
    calibration: list
    holdout: list
    bands: tuple
    f1_hz: float
    split_source: str
    baseline: dict = field(default_factory=dict)      # passage index -> (C, n)
    discretisation: dict = field(default_factory=dict)  # passage index -> (C, n) error estimate
    channels: tuple = (("sensor", "displacement"), ("sensor", "acceleration"))
    sensors: tuple = ()
    grid_step_s: float = math.nan
    convergence: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    untimed: list = field(default_factory=list)   # the passages before any timing calibration

    @property
    def lowpass_hz(self) -> float:
        return self.setup.lowpass_hz

    @property
    def model_step_s(self) -> float:
        return self.setup.time_step_s

    def cal(self) -> list:
        return [self.passages[i] for i in self.calibration]

    def held(self) -> list:
        return [self.passages[i] for i in self.holdout]

    def channel_rows(self, kind: str) -> np.ndarray:
        """Boolean (C,) mask of the channels that record ``kind``."""
        return np.array([k == kind for _, k in self.channels])

    def on_top_of(self, setup: ModelSetup, predictions: dict) -> "DiagnosisContext":
        """The context for fitting the next effect on top of ``setup`` (forward selection).

        ``predictions``: passage index → (C, n) predictions of ``setup`` for
        *every* passage (calibration and held out): they become the
        baseline every fit starts from.  The split, passages, bands and
        discretisation estimate stay; ``setup``'s step must be the converged model step
        or a divisor of it (a wheel flat's Hertz model runs finer).
        """
        missing = sorted(set(range(len(self.passages))) - set(predictions))
        if missing:
            raise ValueError(f"on_top_of needs the predictions of every passage; missing "
                             f"{[self.passages[i].id for i in missing]}")
        for i, y in predictions.items():
            p = self.passages[i]
            if np.shape(y) != p.measured.shape:
                raise ValueError(f"on_top_of: prediction of passage {p.id} has shape "
                                 f"{np.shape(y)}, need {p.measured.shape} (channels x grid)")
        ratio = self.setup.time_step_s / setup.time_step_s
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"on_top_of: setup step {setup.time_step_s:g} s is not the "
                             f"converged model step {self.setup.time_step_s:g} s or a divisor")
        return replace(self, setup=setup, baseline={i: np.asarray(y) for i, y in
                                                    predictions.items()})

    def retimed(self, setup: ModelSetup, on_top_of, common_bound: float | None = None
                ) -> tuple:
        """(context, timing report) with the measurement timing calibrated again, against
        ``setup`` — the baseline with the effects ``on_top_of`` (ids) found — instead of
        the baseline alone (:mod:`.timing`, second pass, METHOD.md §1).

        The calibration starts from the passages as measured (``untimed``), so the first
        pass's values do not carry over.  The context is None when that calibration is
        not applied (its own rule: gap² against ``setup`` down by a third, nothing at a
        bound); otherwise it has the refined passages and no baseline yet.  The timing
        report is the calibration's with ``pass`` 2, ``fitted_on_top_of`` and the first
        pass's report (``first_pass``).

        ``common_bound`` given: the records' common speed factor, where within it, is taken
        into the speeds, and no effect is fitted beside the timing (``calibrate_timing``'s
        ``common_bound``: a detector's bias where no effect explains the records; the
        effects linearised beside the timing trade with the common speed — independent
        field10: common 0.9983 with them, 1.0010 without, true 1.0011).
        """
        from .effects import get_effect
        from .models import simulate
        if not self.untimed:
            raise ValueError("retimed: the context has no passages as measured (built with "
                             "timing=False)")
        # with an effect on the speed in the model (speed_error) a small common speed factor
        # refines it, so it is left in the records for its refit, not held at 1 (timing.py)
        on_speed = any(get_effect(e, field_only=True).acts_on == "speed" for e in on_top_of)
        nuisances = EffectNuisances.for_setup(setup) if common_bound is None else None
        passages, cal = calibrate_timing(self.untimed, setup, simulate, self.f1_hz, nuisances,
                                         hold_small_common=not on_speed,
                                         common_bound=common_bound)
        report = {**cal.as_dict(), "pass": 2, "fitted_on_top_of": list(on_top_of),
                  "first_pass": self.timing}
        log.info("campaign %s: timing calibration on top of %s %s", self.campaign,
                 " + ".join(on_top_of) or "the baseline", cal.reason)
        if not cal.applied:
            return None, report
        return replace(self, passages=passages, baseline={}, discretisation={},
                       timing=report), report


def choose_split(passages, name: str = "campaign") -> tuple[list[int], list[int], str]:
    """(calibration indices, held-out indices, how they were chosen) of ``passages``
    (a :class:`~.campaign.Campaign`'s passages, or the campaign itself)."""
    if hasattr(passages, "passages"):
        name, passages = passages.name, passages.passages
    roles = [p.role for p in passages]
    n = len(roles)
    if n < 2:
        raise ValueError(f"campaign {name}: a diagnosis needs at least two passages "
                         f"(one to calibrate, one to hold out), found {n}")
    if all(r is not None for r in roles):
        cal = [i for i, r in enumerate(roles) if r == "calibration"]
        val = [i for i, r in enumerate(roles) if r == "validation"]
        if cal and val:
            return cal, val, "campaign roles"
        log.warning("campaign %s: roles give no calibration or no validation passage; "
                    "choosing the split", name)
    order = sorted(range(n), key=lambda i: (passages[i].speed_kmh, i))
    given_cal = [i for i, r in enumerate(roles) if r == "calibration"]
    given_val = [i for i, r in enumerate(roles) if r == "validation"]
    free = [i for i in order if roles[i] is None]
    if n == 2 and not given_cal and not given_val:
        return [order[0]], [order[1]], "automatic (faster passage held out)"
    val = list(given_val) + [i for k, i in enumerate(free) if k % 2 == 1]
    cal = list(given_cal) + [i for k, i in enumerate(free) if k % 2 == 0]
    if not val:
        val, cal = [cal[-1]], cal[:-1]
    return sorted(cal), sorted(val), "automatic (alternate passages by speed held out)"


def baseline_setup(campaign, model: str) -> ModelSetup:
    """The campaign's baseline: preset span with every sensor, the campaign's and each
    passage's train, logged temperatures, the preset's step and filter.

    A campaign of axle-list trains (:attr:`~.campaign.Campaign.axle_list`, a project
    extension of vbi-campaign/2, FORMATS.md "Axle-list trains") runs as moving forces: its
    baseline model is ``"mf"`` whatever ``model`` (an axle list has loads only)."""
    preset = campaign.preset
    if getattr(campaign, "axle_list", False) and model != "mf":
        log.info("campaign %s: axle-list trains (%s) run as moving forces: baseline model "
                 "mf, not %s", campaign.name, "/".join(campaign.compositions), model)
        model = "mf"
    return _setup(campaign.bridge, campaign.train, _sensors_of(campaign), campaign.passages,
                  model, preset.time_step_s, preset.lowpass_hz)


def _sensors_of(campaign) -> tuple:
    sensors = getattr(campaign, "sensors", ())
    if sensors:
        return tuple((s.id, float(s.x_m)) for s in sensors)
    return (("sensor", float(campaign.sensor_x_m)),)


def _setup(bridge, train, sensors, passages, model, time_step_s, lowpass_hz) -> ModelSetup:
    positions = tuple(x for _, x in sensors)
    if tuple(bridge.sensor_positions_m) != positions:
        bridge = bridge.with_overrides(sensor_x_m=positions[0],
                                       sensors_x_m=positions if len(positions) > 1 else None)
    from .models import band_damping      # the diagnosing model's damping law (METHOD.md §1)
    bridge = band_damping(bridge, lowpass_hz)
    trains = tuple(getattr(p, "train", None) or train for p in passages)
    temps = tuple(getattr(p, "temperature_c", None) for p in passages)
    return ModelSetup(bridge=bridge, train=train, model=model, time_step_s=time_step_s,
                      lowpass_hz=lowpass_hz,
                      passage_trains=trains if any(t != train for t in trains) else (),
                      temperatures_c=temps if any(t is not None for t in temps) else ())


def prepare_context(campaign, baseline_model: str = "tmo", converge: bool = True,
                    max_refinement: int = MAX_REFINEMENT, timing: bool = True
                    ) -> DiagnosisContext:
    """The prepared passages, split, bands, converged model step and measurement timing of
    ``campaign`` for ``baseline_model`` (``converge`` False: the preset's step, no check;
    ``timing`` False: no timing calibration, :mod:`.timing`)."""
    setup = baseline_setup(campaign, baseline_model)
    return build_context(str(campaign.path), setup, _sensors_of(campaign), campaign.passages,
                         converge=converge, max_refinement=max_refinement, name=campaign.name,
                         timing=timing)


def build_context(campaign: str, setup: ModelSetup, sensors, records, converge: bool = True,
                  max_refinement: int = MAX_REFINEMENT, name: str | None = None,
                  timing: bool = True) -> DiagnosisContext:
    """The context of recorded passages ``records`` under ``setup`` (whose step is the
    analysis grid's).

    ``sensors``: (sensor_id, x_m) of every sensor, in the span's sensor order;
    ``records``: objects with ``id``, ``speed_kmh``, ``role``, ``time_s`` (n,),
    ``signals`` (C, n) raw [m], [m/s²] downward, ``channels`` ((sensor_id,
    quantity) per row) and optionally ``temperature_c``, ``composition``
    (a :class:`~.campaign.Passage` is one).
    """
    name = name or campaign
    h = setup.time_step_s
    cal, val, how = choose_split(list(records), name)
    index_of = {sid: k for k, (sid, _) in enumerate(sensors)}
    passages = []
    channels = None
    for k, p in enumerate(records):
        chans = tuple(tuple(c) for c in p.channels)
        if channels is None:
            channels = chans
        elif chans != channels:
            raise ValueError(f"campaign {name}: passage {p.id} has channels {chans}, the "
                             f"first passage {channels}")
        unknown = sorted({s for s, _ in chans} - set(index_of))
        if unknown:
            raise ValueError(f"campaign {name}: passage {p.id} names unknown sensors {unknown}")
        kinds = tuple(kind for _, kind in chans)
        grid, measured, noise = prepare_measured(p.time_s, p.signals, h, setup.lowpass_hz, kinds)
        train = setup.train_for(k)
        edges = window_edges(setup.bridge.span_m, train.axle_base_m(), p.speed_kmh / 3.6,
                             float(grid[0]), float(grid[-1]))
        role = "calibration" if k in cal else "validation"
        passages.append(PreparedPassage(p.id, k, p.speed_kmh, role, float(grid[0]),
                                        float(grid[-1]), h, grid, measured, noise,
                                        window_masks(grid, edges), chans,
                                        tuple(index_of[s] for s, _ in chans),
                                        getattr(p, "temperature_c", None),
                                        train.composition, setup.lowpass_hz))
    f1 = float(BridgeModel(setup.bridge, h).natural_frequencies_hz(1)[0])
    bands = analysis_bands(f1, setup.lowpass_hz)
    ctx = DiagnosisContext(campaign, setup, passages, cal, val, bands, f1, how,
                           channels=channels, sensors=tuple(sensors), grid_step_s=h)
    if converge:
        step, report = converge_step(ctx, max_refinement)
        ctx.setup = replace(setup, time_step_s=step)
        ctx.convergence = report
    else:
        ctx.convergence = {"steps_s": [h], "errors": [None], "chosen_step_s": h,
                           "reason": "convergence check not run: the preset's step"}
    if timing:
        from .models import simulate
        ctx.untimed = list(ctx.passages)
        ctx.passages, calibration = calibrate_timing(ctx.passages, ctx.setup, simulate, f1,
                                                     EffectNuisances.for_setup(ctx.setup))
        ctx.timing = {**calibration.as_dict(), "pass": 1}
        log.info("campaign %s: timing calibration %s; delays %s ms, speed factors %s "
                 "(baseline gap %.4g -> %.4g)", name,
                 "applied" if calibration.applied else "not applied",
                 ", ".join(f"{d * 1e3:.2f}" for d in calibration.delays_s),
                 ", ".join(f"{f:.4f}" for f in calibration.speed_factors),
                 calibration.gap_before, calibration.gap_after)
    else:
        ctx.timing = {"applied": False, "pass": 0,
                      "reason": "not run: the records' timing is taken as exact (timing "
                                "calibration switched off)"}
    log.info("campaign %s: %d passages, %d channels, calibration %s, held out %s (%s); "
             "f1 = %.3f Hz; model step %.4g s (%s)", name, len(passages), len(channels),
             [passages[i].id for i in cal], [passages[i].id for i in val], how, f1,
             ctx.model_step_s, ctx.convergence["reason"])
    return ctx


def converge_step(ctx: DiagnosisContext, max_refinement: int = MAX_REFINEMENT
                  ) -> tuple[float, dict]:
    """The model step for ``ctx``'s span: the coarsest of h, h/2, h/4, … (h the grid step,
    at most ``max_refinement`` times finer) whose discretisation error on the fastest
    calibration passage is at most :data:`CONVERGENCE_TARGET` × that passage's noise floor.

    Error of the h_k-solution (Richardson, second-order scheme):
    (4/3)·(y(h_k) − y(h_k/2)), measured in gap units √(Σ_c w_c·Σ_t err_c²)
    (the gap's channel weights, t ≥ 0); the noise floor √(Σ_c w_c·N_c).
    Returns (step [s], report dict for ``ctx.convergence``).
    """
    from .models import simulate
    start = time.perf_counter()
    p = max(ctx.cal(), key=lambda q: (q.speed_kmh, -q.index))
    w = channel_weights([p])
    floor = float(np.sqrt(np.sum(w * noise_energy([p]))))
    late = p.time_s >= 0.0
    h = ctx.grid_step_s
    steps, errors, runs = [h], [], 1
    y_prev = simulate(ctx.setup, p, h)
    reason = None
    chosen = None
    while True:
        h_next = steps[-1] / 2
        if h / h_next > max_refinement:
            chosen = steps[-1]
            reason = (f"cost cap: the step stops at the grid step / {max_refinement}; error "
                      f"at the previous step {errors[-1]:.3g} against the target "
                      f"{CONVERGENCE_TARGET * floor:.3g}" if errors else "cost cap")
            errors.append(None)
            break
        y_next = simulate(ctx.setup, p, h_next)
        runs += 1
        err = (4.0 / 3.0) * (y_prev - y_next)[:, late]
        e_gap = float(np.sqrt(np.sum(w * (err ** 2).sum(axis=1))))
        errors.append(e_gap)
        if e_gap <= CONVERGENCE_TARGET * floor:
            chosen = steps[-1]
            reason = (f"discretisation error {e_gap:.3g} ≤ {CONVERGENCE_TARGET:g} × noise floor "
                      f"{floor:.3g} (gap units) on passage {p.id}")
            break
        steps.append(h_next)
        y_prev = y_next
    report = {"passage": p.id, "grid_step_s": h, "steps_s": steps, "errors": errors,
              "noise_floor": floor, "target": CONVERGENCE_TARGET * floor,
              "chosen_step_s": chosen, "reason": reason, "simulations": runs,
              "wall_time_s": time.perf_counter() - start}
    return chosen, report

"""Effects on the train: payload, a wheel flat, richer vehicle dynamics.

The load models, poorest to richest, are the order of
:data:`vehicle_fmu.LOAD_MODELS` (mf < mm < smo < tmo).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vehicle_fmu import LOAD_MODELS, Train
from vehicle_fmu.cars import (GRAVITY_M_S2, WHEELS_PER_CAR, WHEELSETS_PER_CAR,
                              linearised_hertz_stiffness)
from vehicle_fmu.wheels import FlatFlightPath

from vehicle_fmu.contact import HERTZ_MODELS

from ..calibrate import (INTERVAL_Z, CandidateFit, NotApplicable, Objective, fit_scalar,
                         impact_envelope, interval_covariance, require_rail_contact)
from ..gap import channel_weights
from ..models import simulate
from ..model_setup import EffectError, ModelSetup, free_fall_acceleration
from ..sensitivity import WheelInputs
from .base import Effect, NoFmuParameters, ParameterRange

FLAT_PATHS = ("geometric", "flight")
FLAT_PHASE_SCANS = ((0.45, 19), (0.05, 7))   # (half width [m], phases) of the two scans
FLAT_NOMINAL_DEPTH_M = 1.0e-3
# The diagnosis's model of a flat: Hertz contact with loss of contact in series with a rail
# pad of this nominal stiffness per wheel [N/m] (pad, sleeper; it also keeps the contact
# Newton well conditioned when a wheel lands).
FLAT_RAIL_PAD_N_PER_M = 5.0e8
# ... and Hunt–Crossley contact damping χ [s/m] (restitution ≈ 1 − 2/3·χ·v_impact): a wheel
# that lifts lands and settles instead of bouncing on for ever.
FLAT_CONTACT_DAMPING_S_PER_M = 1.0
# ... integrated at a step of at most this fraction of the wheelset's contact period
# (unsprung mass on the linearised Hertz spring in series with the pads): an impact lasts
# about half a period and must be resolved.
FLAT_STEPS_PER_CONTACT_PERIOD = 8


def flat_time_step_s(setup: ModelSetup) -> float:
    """The model step [s] of a flat under Hertz contact: ``setup.time_step_s`` divided by the
    smallest integer that makes it at most 1/:data:`FLAT_STEPS_PER_CONTACT_PERIOD` of the
    shortest contact period of the setup's trains."""
    period = math.inf
    for train in setup.trains():
        for car in train.cars:
            k_pad = WHEELS_PER_CAR / WHEELSETS_PER_CAR * FLAT_RAIL_PAD_N_PER_M
            k = 1.0 / (1.0 / car.hertz_stiffness_N_per_m + 1.0 / k_pad)
            m = car.unsprung_mass_kg / WHEELSETS_PER_CAR
            period = min(period, 2 * math.pi * math.sqrt(m / k))
    m = max(1, math.ceil(setup.time_step_s * FLAT_STEPS_PER_CONTACT_PERIOD / period - 1e-9))
    return setup.time_step_s / m
FLAT_DEPTH_EVALUATIONS = 4      # Gauss–Newton evaluations of the depth in the Hertz model
FLAT_SHIFT_HALF_M = 0.5         # phase search of the flat model's shifted response: ±0.5 m
FLAT_SHIFT_STEP_M = 0.01        # ... every centimetre
FLAT_DEPTH_PROBES = (1.0, 0.6)   # × the linear equivalent depth: the Hertz model's starts


# The load models the vehicle_dynamics effect ranges over, poorest to richest (the shared
# catalogue's mf < mm < smo < tmo < mb: the multibody car is the candidate of a tmo baseline).
CATALOGUE_LOAD_MODELS = ("mf", "mm", "smo", "tmo", "mb")


def richer_models(model: str) -> tuple[str, ...]:
    """Catalogue load models richer than ``model`` (vehicle_dynamics candidates)."""
    order = tuple(m for m in CATALOGUE_LOAD_MODELS if m in LOAD_MODELS)
    if model not in LOAD_MODELS:
        raise EffectError(f"load model {model!r} is unknown (known: {tuple(LOAD_MODELS)})")
    if model not in order:
        return ()
    return order[order.index(model) + 1:]


def with_payload(train: Train, mass_per_car_kg: float) -> Train:
    """``train`` with ``mass_per_car_kg`` added to every car's carried mass.

    The linearised Hertz stiffness is re-derived at the new static wheel load.
    """
    cars = []
    for car in train.cars:
        mp = car.passenger_mass_kg + mass_per_car_kg
        if mp < 0:
            raise EffectError(f"effect payload mass_per_car_kg = {mass_per_car_kg:g} leaves car "
                              f"{car.letter} with a negative carried mass ({mp:g} kg)")
        wheel_load = (car.body_mass_kg + mp) * GRAVITY_M_S2 / WHEELS_PER_CAR
        cars.append(replace(car, passenger_mass_kg=mp, hertz_stiffness_N_per_m=
                            linearised_hertz_stiffness(car.wheel_radius_m, wheel_load)))
    return Train(tuple(cars))


class PayloadEffect(Effect):
    """``mass_per_car_kg`` (signed) added to every car's carried mass (:func:`with_payload`);
    reaches the car FMUs through the scenario's train.  Fitted as one bounded scalar."""

    id = "payload"
    meaning = "vehicle mass differs (passengers, cargo)"
    parameters = (ParameterRange("mass_per_car_kg", "kg", -4500.0, 20000.0, False,
                                 "mass added to every car"),)
    acts_on = "vehicle"
    needs = "vehicle"

    def modify(self, setup, params, check_range):
        mass = self.number(params, "mass_per_car_kg", check_range)
        return setup.map_trains(lambda train: with_payload(train, mass))

    def baseline_values(self, setup):
        return {"mass_per_car_kg": 0.0}

    def fit(self, ctx) -> CandidateFit:
        return fit_scalar(ctx, self, 0.0)


class VehicleDynamicsEffect(Effect):
    """The load model lacks vehicle inertia or suspension: ``model`` is a richer one.

    Fit: every load model richer than the baseline, once; not applicable to a
    ``tmo`` baseline.
    """

    id = "vehicle_dynamics"
    meaning = "the load model lacks vehicle inertia or suspension"
    parameters = (ParameterRange("model", "-", math.nan, math.nan, False,
                                 "the richer load model that closes the gap"),)
    acts_on = "vehicle"
    needs = "vehicle"

    def default_parameters(self, span_m):
        return {"model": tuple(LOAD_MODELS)[-1]}

    def parameter_error(self, truth, found):
        return 0.0 if found.get("model") == truth.get("model") else 1.0

    def modify(self, setup, params, check_range):
        model = params.get("model")
        if model not in LOAD_MODELS:
            raise EffectError(f"effect vehicle_dynamics model = {model!r} is unknown "
                              f"(known: {sorted(LOAD_MODELS)})")
        return replace(setup, model=model)

    def fit(self, ctx) -> CandidateFit:
        models = richer_models(ctx.setup.model)
        if not models:
            raise NotApplicable(f"the baseline load model {ctx.setup.model!r} is the richest one")
        obj = Objective(ctx, ctx.calibration)
        best = None
        for m in models:
            setup = self.apply(ctx.setup, {"model": m})
            e = obj.residual(setup)
            J = float(e @ e)
            if best is None or J < best[0]:
                best = (J, m, setup)
        return CandidateFit(self.id, {"model": best[1]}, best[2], math.sqrt(best[0]),
                            obj.simulations, notes=f"tried {', '.join(models)}")


class WheelFlatEffect(Effect):
    """A flat of ``depth_m`` on one wheelset.

    Nuisance parameters: ``wheelset`` (0, 0-based over the train, leading
    first); ``phase_m`` (0.0): rolled distance [m] from the start of the
    record at which the flat first meets the rail, a number or one per
    passage (the flat's angular position changes from passage to passage);
    ``path`` ("geometric"): ``"geometric"`` feeds the flat's shape itself to
    the contact, and the model's contact becomes Hertz with loss of contact
    (:mod:`vehicle_fmu.contact`, rail pad :data:`FLAT_RAIL_PAD_N_PER_M`) for
    the load models that have a wheel–rail spring (mm, tmo), so the wheel
    lifts and strikes the rail as it does on site, at a step that resolves
    the impacts (:func:`flat_time_step_s`); ``"flight"`` the
    wheel-centre path of :class:`FlatFlightPath` (free flight, then landing:
    the view of a linear contact, which cannot lift).  Reaches the car FMU
    that carries the wheelset as its wheel-flat parameters (and the scenario's
    contact law).

    Fit: a flat's position on the tread at the detector changes from passage
    to passage, so its rolled-distance phase is a per-passage nuisance; the
    wheelset and the depth are common.  Every wheelset rolls the same
    distance, so the impacts of a flat recur at times set by the phase alone:
    the phase of each passage is read from the comb of impacts in the
    baseline residual (no simulation), then one run per calibration passage
    with a flat on each wheelset at that phase picks the wheelset (largest
    least-squares reduction), scans of 19 phases within ±45 cm and 7 within
    ±5 cm refine the phase, a secant iteration on the depth follows (the
    response is not linear in the depth) and the phases are scanned again at
    that depth (a deeper flat's wheel flies further before it strikes).  The flat enters the linear model
    as its flight path for this search.  The depth itself is then fitted in
    the diagnosis's model of a flat — the flat's shape under Hertz contact
    with loss of contact — by a secant Gauss–Newton iteration on log depth
    from the linear model's equivalent depth (:data:`FLAT_DEPTH_EVALUATIONS`
    evaluations, one run per calibration passage each), so the reported depth
    is the flat's own, not a linear contact's equivalent (where the linear
    stage finds no flat — its equivalent depth at the range's bottom — the
    costly Hertz stage is skipped and the flight path kept).  On held-out
    passages only the phase is found (comb and scan), wheelset and depth
    fixed.  With several trains the wheelset counts over each passage's own
    train (the candidates: those every calibration train has).
    """

    id = "wheel_flat"
    meaning = "a flat on one wheelset"
    parameters = (ParameterRange("depth_m", "m", 2e-4, 4e-3, True, "flat depth"),)
    acts_on = "vehicle"
    needs = "contact"

    def _flat(self, setup, params, check_range=True) -> dict:
        depth = self.number(params, "depth_m", check_range)
        n_ws = flat_wheelsets(setup)
        wheelset = int(params.get("wheelset", 0))
        if not 0 <= wheelset < n_ws:
            raise EffectError(f"effect wheel_flat wheelset = {wheelset} must lie in [0, {n_ws - 1}]")
        path = params.get("path", "geometric")
        if path not in FLAT_PATHS:
            raise EffectError(f"effect wheel_flat path = {path!r} must be 'geometric' or 'flight'")
        return dict(depth_m=depth, wheelset=wheelset, phase_m=params.get("phase_m", 0.0),
                    path=path)

    def modify(self, setup, params, check_range):
        flat = self._flat(setup, params, check_range)
        if flat["path"] == "geometric" and setup.model in HERTZ_MODELS:
            return replace(setup, wheel_flat=flat, contact="hertz",
                           time_step_s=flat_time_step_s(setup),
                           rail_pad_stiffness_N_per_m=FLAT_RAIL_PAD_N_PER_M,
                           contact_damping_s_per_m=FLAT_CONTACT_DAMPING_S_PER_M)
        return replace(setup, wheel_flat=flat)

    def in_linear_model(self, params):
        """The flat as the diagnosis models it: its shape under the Hertz contact."""
        return {**params, "path": "geometric"}

    def calibrated_setup(self, setup, parameters, nuisance):
        p = {**parameters, **{k: nuisance[k] for k in ("wheelset", "phase_m") if k in nuisance}}
        return self.apply(setup, {**self.in_linear_model(p),
                                  "path": nuisance.get("path", "geometric")})

    def draw_nuisance(self, params, n_passages, setup, rng):
        p = dict(params)
        p.setdefault("wheelset", int(rng.integers(0, WHEELSETS_PER_CAR * len(setup.train.cars))))
        circumference = 2 * math.pi * setup.train.cars[0].wheel_radius_m
        p.setdefault("phase_m", [float(v) for v in rng.uniform(0, circumference, n_passages)])
        return p

    def fmu_parameters(self, setup, params, passage_index):
        if setup.model == "mf":
            raise NoFmuParameters("a moving-force car FMU has no wheel flat")
        if setup.contact == "hertz" and setup.contact_damping_s_per_m > 0:
            raise NoFmuParameters("the car FMUs' Hertz contact has no Hunt–Crossley damping "
                                  "(the diagnosis's model of a flat has)")
        return car_fmu_parameters(self._flat(setup, params, False), passage_index)

    def fit(self, ctx) -> CandidateFit:
        require_rail_contact(ctx)
        obj = Objective(ctx, ctx.calibration)
        trains = [ctx.setup.train_for(p.index) for p in obj.passages]
        # every passage's train (held-out ones too) must carry the flat's wheelset
        n_ws = flat_wheelsets(ctx.setup)
        d0 = FLAT_NOMINAL_DEPTH_M
        circ = 2 * math.pi * trains[0].cars[0].wheel_radius_m
        # phase per passage from the impact comb, then one run per calibration passage
        # with a flat on each wheelset at that phase: the wheelset with the largest
        # least-squares reduction over the calibration passages
        comb = {p.index: _comb_phase(ctx, p, circ, d0) for p in obj.passages}
        scores = np.zeros(n_ws)
        for p in obj.passages:
            sub = obj.single(p)
            r = sub.baseline_residual()
            X = sub.cols(sub.columns(ctx.setup, lambda q: WheelInputs(
                [_flight_path(ctx, d0, i, comb[p.index], p) for i in range(n_ws)])))
            obj.simulations += 1
            xr = X.T @ r
            scores += np.where(xr > 0, xr ** 2 / np.einsum("ij,ij->j", X, X), 0.0)
        wheelset = int(np.argmax(scores))
        phases = {p.index: _phase_scan(ctx, obj, p, wheelset, d0, comb[p.index], True)[0]
                  for p in obj.passages}
        spec = self.parameter("depth_m")
        depth = _linear_equivalent_depth(ctx, obj, wheelset, phases, spec, d0)
        # a deeper flat flies further: the landing (the impact) comes later, so the phases
        # found with the nominal depth's flight are re-read with the equivalent depth's
        phases = {p.index: _phase_scan(ctx, obj, p, wheelset, depth, phases[p.index], True)[0]
                  for p in obj.passages}
        # the depth in the diagnosis's model of a flat (Hertz with loss of contact); where
        # the linear stage sees no flat (its equivalent depth at the range's bottom) the
        # costly Hertz stage is skipped and the flight path in the linear model stays
        seen = depth > spec.low * (1 + 1e-6)
        path = "geometric" if ctx.setup.model in HERTZ_MODELS and seen else "flight"
        n_all = len(ctx.passages)

        def setup_at(d, phase_map):
            return self.apply(ctx.setup, {"depth_m": d, "wheelset": wheelset, "path": path,
                                          "phase_m": [phase_map.get(k, 0.0)
                                                      for k in range(n_all)]})

        def run(d, phase_map, passages):
            s = setup_at(d, phase_map)
            obj.simulations += len(passages)
            return {q.index: simulate(s, q) for q in passages}

        def refine(preds, passages):
            """Phases re-read from the flat model's own response, shifted in time."""
            for q in passages:
                phases[q.index] = _shifted_phase(ctx, q, preds[q.index], phases[q.index])[0]


        phases_at = {}

        def residual_of(d):
            """Residual at depth ``d``: under Hertz, at the phases re-read from the flat
            model's own response (a lifting wheel bounces, so its impacts are not the
            flight's), the response shifted to them (no further run)."""
            trial = dict(phases)
            preds = run(d, trial, obj.passages)
            if path == "geometric":
                for q in obj.passages:
                    trial[q.index], preds[q.index] = _shifted_phase(
                        ctx, q, preds[q.index], trial[q.index])
            phases_at[round(math.log(d), 5)] = trial
            return obj.measured() - obj.vec([preds[q.index] for q in obj.passages])

        starts = [float(np.clip(depth * f, spec.low, spec.high)) for f in FLAT_DEPTH_PROBES]
        depth, e, jac, evaluations = _depth_gauss_newton(residual_of, starts, spec)
        phases.update(phases_at[round(math.log(depth), 5)])
        if path == "geometric":     # the residual of the flat model itself at those phases
            preds = run(depth, phases, obj.passages)
            e = obj.measured() - obj.vec([preds[q.index] for q in obj.passages])
        cov = interval_covariance(obj, -jac[:, None], e)
        sigma_u = math.sqrt(max(cov[0, 0], 0.0))
        interval = (float(max(depth * math.exp(-INTERVAL_Z * sigma_u), spec.low)),
                    float(min(depth * math.exp(INTERVAL_Z * sigma_u), spec.high)))
        # held-out passages: the phase only (nuisance), wheelset and depth fixed
        held = [ctx.passages[i] for i in ctx.holdout]
        for q in held:
            centre = _comb_phase(ctx, q, circ, depth)
            phases[q.index] = _phase_scan(ctx, obj, q, wheelset, depth, centre,
                                          amplitude_free=True)[0]
        if path == "geometric":
            refine(run(depth, phases, held), held)
        phase_list = [phases.get(k, 0.0) for k in range(n_all)]
        params = {"depth_m": depth}
        setup = setup_at(depth, phases)
        return CandidateFit(self.id, params, setup, float(np.sqrt(e @ e)), obj.simulations,
                            nuisance={"wheelset": wheelset, "phase_m": phase_list,
                                      "path": path},
                            intervals={"depth_m": interval},
                            notes=f"depth in the {setup.contact} contact model after "
                                  f"{evaluations} evaluations; phase per passage (held-out "
                                  "included) is a nuisance fitted with wheelset and depth fixed")


def _shifted_phase(ctx, q, prediction, phase_m, half_m=FLAT_SHIFT_HALF_M,
                   step_m=FLAT_SHIFT_STEP_M):
    """(phase [m], prediction (C, n)) of passage ``q``: the phase that best fits its baseline
    residual with the flat's part of ``prediction`` (made at ``phase_m``) shifted in time,
    and the prediction with that part shifted there (at its own size).

    Shifting a flat's phase by δ delays its impacts by δ/v; over a few decimetres the span
    responds to them alike, so the flat's part of the response moves with them: its
    shifts (FFT phase ramp, band-limited) over ±``half_m`` every ``step_m``, each scaled by
    least squares (≥ 0), score the phases without a simulation; a parabola refines the best.
    """
    base = ctx.baseline[q.index]
    late = q.time_s >= 0.0
    sw = np.sqrt(channel_weights([q]))[:, None]
    r = (sw * (q.measured - base))[:, late]
    dy = sw * (prediction - base)
    n = dy.shape[1]
    nfft = int(2 ** np.ceil(np.log2(2 * n)))
    D = np.fft.rfft(dy, nfft, axis=1)                                   # (C, n_f)
    f = np.fft.rfftfreq(nfft, q.time_step_s)
    v = q.speed_kmh / 3.6 * ctx.setup.speed_ratio
    deltas = np.arange(-half_m, half_m + 1e-12, step_m)
    ramp = np.exp(-2j * np.pi * f[None, :] * deltas[:, None] / v)      # (n_d, n_f)
    shifted = np.fft.irfft(D[None, :, :] * ramp[:, None, :], nfft, axis=2)[:, :, :n]
    X = shifted[:, :, late].reshape(deltas.size, -1)                   # (n_d, m)
    rv = r.ravel()
    xr = X @ rv
    xx = np.einsum("ij,ij->i", X, X)
    a = np.maximum(xr / np.maximum(xx, 1e-300), 0.0)
    J = rv @ rv - 2 * a * xr + a ** 2 * xx
    k = int(np.argmin(J))
    delta = float(deltas[k])
    if 0 < k < deltas.size - 1 and J[k - 1] - 2 * J[k] + J[k + 1] > 0:
        delta += 0.5 * step_m * (J[k - 1] - J[k + 1]) / (J[k - 1] - 2 * J[k] + J[k + 1])
    circ = 2 * math.pi * ctx.setup.train_for(q.index).cars[0].wheel_radius_m
    moved = np.fft.irfft(D * np.exp(-2j * np.pi * f * delta / v)[None, :], nfft, axis=1)[:, :n]
    return float(np.mod(phase_m + delta, circ)), base + moved / sw


def _linear_equivalent_depth(ctx, obj, wheelset, phases, spec, d0) -> float:
    """The depth whose flight path, scaled by least squares, matches the baseline residual
    best (secant on log depth: the linear contact's equivalent depth, a starting value)."""

    def amplitude(depth):
        cols = obj.columns(ctx.setup, lambda q: WheelInputs(
            [_flight_path(ctx, depth, wheelset, phases[q.index], q)]))
        X = obj.cols(cols)[:, 0]
        r = obj.baseline_residual()
        return float((X @ r) / (X @ X))

    depth = d0
    log_pts = []
    a = amplitude(depth)
    for _ in range(3):
        if a <= 0:
            return spec.low
        log_pts.append((math.log(depth), math.log(a)))
        if len(log_pts) >= 2 and abs(log_pts[-1][0] - log_pts[-2][0]) > 1e-9:
            (x0, y0), (x1, y1) = log_pts[-2], log_pts[-1]
            slope = (y1 - y0) / (x1 - x0)
            # ln a decreases as the trial depth approaches the true one: ln a(x) = 0
            new = x1 - y1 / slope if slope < -1e-3 else x1 + y1 / 1.5
        else:
            new = math.log(depth) + math.log(a) / 1.5
        depth = float(np.clip(math.exp(new), spec.low, spec.high))
        if abs(math.log(a)) < 0.02:
            break
        a = amplitude(depth)
    return depth


def _depth_gauss_newton(residual_of, starts, spec, evaluations=FLAT_DEPTH_EVALUATIONS):
    """Depth minimising ‖residual_of(depth)‖² by a secant Gauss–Newton iteration on
    u = ln depth within the range, from the two best of the depths ``starts``; returns
    (depth, residual, d residual/du, evaluations)."""
    lo, hi = math.log(spec.low), math.log(spec.high)
    pts = {}

    def ev(u):
        u = float(np.clip(u, lo, hi))
        key = round(u, 5)
        if key not in pts:
            pts[key] = residual_of(math.exp(u))
        return key, pts[key]

    for d in starts:
        ev(math.log(d))
    if len(pts) < 2:
        u0 = next(iter(pts))
        ev(u0 + (0.15 if u0 + 0.15 <= hi else -0.15))
    (u_a, e_a), (u_b, e_b) = sorted(pts.items(), key=lambda kv: float(kv[1] @ kv[1]))[:2]
    while len(pts) < evaluations:
        if e_b @ e_b < e_a @ e_a:
            u_a, e_a, u_b, e_b = u_b, e_b, u_a, e_a
        jac = (e_b - e_a) / (u_b - u_a)
        jj = float(jac @ jac)
        if jj <= 0:
            break
        step = float(np.clip(-(e_a @ jac) / jj, -0.7, 0.7))
        if abs(step) < 0.01:
            break
        u_new, e_new = ev(u_a + step)
        if u_new in (u_a, u_b):
            break
        u_b, e_b = u_new, e_new
    best = min(pts, key=lambda k: float(pts[k] @ pts[k]))
    others = [k for k in pts if k != best]
    near = min(others, key=lambda k: abs(k - best))
    jac = (pts[near] - pts[best]) / (near - best)
    return math.exp(best), pts[best], -jac, len(pts)


def car_fmu_parameters(wheel_flat: dict, passage_index: int) -> dict:
    """Car FMU parameters of a model setup's wheel flat in passage ``passage_index`` (0-based).

    The setup numbers wheelsets over the train (0-based, leading first); the
    FMUs per car (``car1`` …, wheelsets 1..4).  The phase may differ per passage.
    """
    from ...cosim.ssp import car_name
    wheelset = int(wheel_flat.get("wheelset", 0))
    phase = wheel_flat.get("phase_m", 0.0)
    if np.ndim(phase):
        phase = np.asarray(phase, dtype=float)[passage_index]
    car = car_name(wheelset // WHEELSETS_PER_CAR + 1)
    return {car: {"wheel_flat_depth_m": float(wheel_flat["depth_m"]),
                  "wheel_flat_wheelset": wheelset % WHEELSETS_PER_CAR + 1,
                  "wheel_flat_phase_m": float(phase),
                  "wheel_flat_flight_path": wheel_flat.get("path", "geometric") == "flight"}}


def flat_wheelsets(setup) -> int:
    """How many wheelsets a flat can sit on in ``setup``: those of its shortest train (a
    flat on the 17th wheelset of a five-car unit has no wheelset in a four-car one)."""
    return WHEELSETS_PER_CAR * min(len(t.cars) for t in setup.trains())


def _flight_path(ctx, depth, wheelset, phase, passage):
    """The flat's wheel-centre path (:class:`~vehicle_fmu.wheels.FlatFlightPath`) in ``passage``
    (on the passage's own train)."""
    train = ctx.setup.train_for(passage.index)
    n_ws = WHEELSETS_PER_CAR * len(train.cars)
    speed = passage.speed_kmh / 3.6 * ctx.setup.speed_ratio
    return FlatFlightPath(depth, train.cars[wheelset // WHEELSETS_PER_CAR].wheel_radius_m,
                          wheelset, n_ws, phase, speed,
                          free_fall_acceleration(ctx.setup, wheelset, train))


def _comb_phase(ctx, p, circumference_m: float, depth_m: float) -> float:
    """Rolled-distance phase [m] of periodic impacts in the baseline residual of passage ``p``.

    All wheelsets roll the same distance, so a flat on any of them strikes
    at sim times τ_k = (φ + l/2 + k·C)/v.  The score of a phase φ is the mean
    energy envelope of the residual acceleration above 1.4·f1 (smoothed over
    ~20 ms) at those times while the train is on the span; the best of a
    3 cm grid is returned.  No simulation is needed.
    """
    env = impact_envelope(ctx, p)
    on = p.windows["entry"] | p.windows["forced"] | p.windows["exit"]
    v = p.speed_kmh / 3.6 * ctx.setup.speed_ratio
    length = 2.0 * math.sqrt(2.0 * circumference_m / (2 * math.pi) * depth_m)
    phases = np.arange(0.0, circumference_m, 0.03)
    k = np.arange(int((p.end_s - p.start_s) * v / circumference_m) + 2)
    tau = (phases[:, None] + 0.5 * length + k[None, :] * circumference_m) / v   # (n_phi, n_k)
    idx = np.rint(tau / p.time_step_s).astype(int)
    valid = idx < p.n
    idx = np.where(valid, idx, 0)
    use = valid & on[idx]
    score = np.where(use, env[idx], 0.0).sum(axis=1) / np.maximum(use.sum(axis=1), 1)
    return float(phases[int(np.argmax(score))])


def _phase_scan(ctx, obj, p, wheelset, depth, centre, amplitude_free: bool):
    """Best phase [m] near ``centre`` for a flat on ``wheelset`` in passage ``p``.

    Returns (phase, J, amplitude): the amplitude is fitted (≥ 0) when
    ``amplitude_free`` and fixed at 1 otherwise.
    """
    train = ctx.setup.train_for(p.index)
    circ = 2 * math.pi * train.cars[wheelset // WHEELSETS_PER_CAR].wheel_radius_m
    sub = obj.single(p)
    r = sub.baseline_residual()
    best = None
    for half, count in FLAT_PHASE_SCANS:
        centre = best[0] if best is not None else centre
        phases = np.mod(centre + half * np.linspace(-1, 1, count), circ)
        X = sub.cols(sub.columns(ctx.setup, lambda q: WheelInputs(
            [_flight_path(ctx, depth, wheelset, ph, p) for ph in phases])))
        obj.simulations += 1
        nn = np.einsum("ij,ij->j", X, X)
        a = np.maximum((X.T @ r) / nn, 0.0) if amplitude_free else np.ones(X.shape[1])
        J = r @ r - 2 * a * (X.T @ r) + a ** 2 * nn
        k = int(np.argmin(J))
        best = (float(phases[k]), float(J[k]), float(a[k]))
    return best

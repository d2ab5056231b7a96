"""Rail-level effects: track irregularity, entry step, dipped rail joint.

Each is a rail profile part r(x) of :mod:`bridge_fmu.irregularities`
(positive downward, x from the entry support), reaches the bridge FMU as its
track-effect parameters, and acts through the wheel–rail contact (not
applicable to moving forces).  With a linear load model the response is
affine in the rail, which every fit here exploits through the multi-column
responses of :mod:`master.diagnosis.sensitivity`.
"""
from __future__ import annotations

import math

import numpy as np

from bridge_fmu.irregularities import BSplineProfile, EntryStep, RailJoint, RandomIrregularity

from ..calibrate import (UNIT_M, CandidateFit, Objective, comb_peaks, impact_envelope,
                         interval_covariance, require_rail_contact, value_interval)
from ..model_setup import EffectError
from ..sensitivity import BasisInputs, ProfileInputs
from .base import ParameterRange, RailProfileEffect, no_bridge_parameters

ENTRY_RAMP_M = 0.3              # the step's half-sine ramp (default; fitted as a nuisance)
JOINT_LENGTH_M = 1.0            # the dipped zone of a joint (default; fitted as a nuisance)
# Nuisance grids, physical ranges (not the field's): a step is ridden across within a few cm
# (a sharp step, the wheel's own contact patch) up to a few metres (a transition wedge);
# a dipped joint spans 0.3 m (a battered joint) to about 3 m (a dipped weld zone).
RAMP_LENGTHS_M = (0.1, 0.2, 0.3, 0.6, 1.2, 2.4)
# where the ramp's middle lies, in ramp lengths from the abutment joint (x = 0): the ramp
# holds the joint, from wholly on the approach (−½) to wholly on the span (+½)
RAMP_CENTRES = tuple(np.linspace(-0.5, 0.5, 9))
RAMP_REFINE_FACTORS = tuple(2.0 ** (k / 4) for k in (-2, -1, 0, 1, 2))
RAMP_REFINE_CENTRES = tuple(np.linspace(-0.125, 0.125, 5))
JOINT_LENGTHS_M = (0.3, 0.5, 0.8, 1.2, 1.8, 2.7)
JOINT_STARTS = 4
JOINT_SCAN_M = 0.4             # half-width of the wide scan around a comb start [m]
JOINT_SCAN_STEP_M = 0.05       # its position step [m]
IRREGULARITY_X_START_M = -15.0
PROFILE_SPACING_M = 0.5
PROFILE_APPROACH_M = 20.0
RIDGE_GRID = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


class TrackIrregularityEffect(RailProfileEffect):
    """A random vertical rail profile over the approach and the span.

    Applied: an ORE B176-shaped :class:`RandomIrregularity` of standard
    deviation ``rms_m`` over [``x_start_m`` (−15 m), ``x_end_m`` (span)] with
    ``seed`` (0), or a given ``profile`` (a RailProfile, e.g. the identified
    one) instead of rms/seed.

    Fit: the rail profile itself is identified: cubic B-splines every 0.5 m
    over approach and span, one multi-column run per passage, ridge least
    squares with the ridge weight chosen by leave-one-passage-out
    cross-validation *within* the calibration set.  ``rms_m`` is the standard
    deviation of the identified profile.
    """

    id = "track_irregularity"
    meaning = "random vertical rail profile over the approach and the span"
    parameters = (ParameterRange("rms_m", "m", 2e-4, 6e-3, True,
                                 "standard deviation of the profile"),)
    special_cases = ("entry_step", "rail_joint")
    part_types = (BSplineProfile, RandomIrregularity)

    def profile_part(self, setup, params, check_range):
        if params.get("profile") is not None:
            return params["profile"]
        return RandomIrregularity(
            self.number(params, "rms_m", check_range),
            float(params.get("x_start_m", IRREGULARITY_X_START_M)),
            float(params.get("x_end_m", setup.bridge.span_m)), seed=int(params.get("seed", 0)))

    def bridge_parameters(self, part):
        from bridge_fmu.variables import PROFILE_COEFFICIENTS
        if isinstance(part, BSplineProfile) and part.coefficients_m.size <= PROFILE_COEFFICIENTS:
            c = part.coefficients_m
            out = dict(track_profile_n=int(c.size), track_profile_x0_m=part.x0_m,
                       track_profile_spacing_m=part.spacing_m)
            out.update({f"track_profile_coefficient[{k}]": float(v) for k, v in enumerate(c, 1)})
            return out
        if isinstance(part, RandomIrregularity) and _fmu_default_spectrum(part):
            return dict(track_irregularity_rms_m=part.rms_m, track_irregularity_seed=part.seed,
                        track_irregularity_x_start_m=part.x_start_m,
                        track_irregularity_x_end_m=part.x_end_m)
        raise no_bridge_parameters(part)

    def calibrated_setup(self, setup, parameters, nuisance):
        profile = BSplineProfile(nuisance["profile_x0_m"], nuisance["profile_spacing_m"],
                                 nuisance["profile_coefficients_m"])
        return self.apply(setup, {**parameters, "profile": profile})

    def draw_nuisance(self, params, n_passages, setup, rng):
        p = dict(params)
        p.setdefault("seed", int(rng.integers(0, 2**31 - 1)))
        return p

    def fit(self, ctx) -> CandidateFit:
        require_rail_contact(ctx)
        obj = Objective(ctx, ctx.calibration)
        basis = profile_basis(ctx)
        cols = obj.columns(ctx.setup, lambda p: BasisInputs(basis))
        # per-passage normal equations, for leave-one-passage-out cross-validation
        parts = []
        for p, c in zip(obj.passages, cols):
            sub = obj.single(p)
            Xp = sub.cols([c])
            rp = sub.baseline_residual()
            parts.append((Xp.T @ Xp, Xp.T @ rp, Xp, rp))
        A = sum(q[0] for q in parts)
        b = sum(q[1] for q in parts)
        lam_best, cv_best = RIDGE_GRID[-1], math.inf
        if len(parts) >= 2:
            for lam in RIDGE_GRID:
                cv = 0.0
                for k, (Ak, bk, Xk, rk) in enumerate(parts):
                    c = _ridge_solve(A - Ak, b - bk, lam)
                    e = rk - Xk @ c
                    cv += float(e @ e)
                if cv < cv_best:
                    lam_best, cv_best = lam, cv
        else:
            lam_best = 1e-3
        coef = _ridge_solve(A, b, lam_best)   # basis functions carry 1 m coefficients
        profile = BSplineProfile(basis.x0_m, basis.spacing_m, coef)
        span = ctx.setup.bridge.span_m
        xs = np.linspace(basis.x0_m, span, 4000)
        y = profile.elevation_m(xs)
        rms = float(np.std(y))
        spec = self.parameter("rms_m")
        rms_rep = float(np.clip(rms, spec.low, spec.high))
        X = obj.cols(cols)
        e = obj.baseline_residual() - X @ coef
        # interval of rms_m: the coefficients' sandwich covariance (with the ridge), then the
        # gradient of the profile's standard deviation with respect to them (delta method)
        ridge = lam_best * np.trace(A) / A.shape[0] * np.eye(A.shape[0])
        cov = interval_covariance(obj, X, e, ridge)
        phi = basis.basis(xs)[0]                                   # (n_x, n_coef)
        grad = phi.T @ (y - y.mean()) / (xs.size * max(rms, 1e-300))
        sigma = math.sqrt(max(float(grad @ cov @ grad), 0.0))
        setup = self.apply(ctx.setup, {"rms_m": rms_rep, "profile": profile})
        return CandidateFit(self.id, {"rms_m": rms_rep}, setup, float(np.sqrt(e @ e)),
                            obj.simulations, intervals={"rms_m": value_interval(spec, rms, sigma)},
                            nuisance={"profile_x0_m": basis.x0_m,
                                      "profile_spacing_m": basis.spacing_m,
                                      "profile_coefficients_m": coef.tolist(), "ridge": lam_best},
                            notes=f"identified profile, {coef.size} B-splines, ridge {lam_best:g}")


def _fmu_default_spectrum(part: RandomIrregularity) -> bool:
    """Whether a random irregularity uses the spectrum settings the bridge FMU builds."""
    ref = RandomIrregularity(part.rms_m, part.x_start_m, part.x_end_m, seed=part.seed)
    return all(getattr(ref, k) == getattr(part, k) for k in
               ("wavelength_min_m", "wavelength_max_m", "taper_m", "shape")) \
        and len(ref.omega) == len(part.omega)


def profile_basis(ctx) -> BSplineProfile:
    """Zero-coefficient B-spline basis over [−PROFILE_APPROACH_M, span + 1 m]."""
    x0 = -PROFILE_APPROACH_M
    n = int(math.ceil((ctx.setup.bridge.span_m + 1.0 - x0) / PROFILE_SPACING_M)) + 1
    return BSplineProfile(x0, PROFILE_SPACING_M, np.zeros(n))


def _ridge_solve(A, b, lam):
    scale = np.trace(A) / A.shape[0]
    return np.linalg.solve(A + lam * scale * np.eye(A.shape[0]), b)


class EntryStepEffect(RailProfileEffect):
    """A step in rail level at the entry abutment joint.

    Applied: :class:`EntryStep` of ``height_m`` with a half-sine ramp of
    ``ramp_m`` (default 0.3 m) whose middle lies at ``x_m`` (default 0, the
    abutment joint; < 0 on the approach).  Fit: the response is linear in the
    height for a given ramp and place: one response column per ramp length of
    :data:`RAMP_LENGTHS_M` × middle of :data:`RAMP_CENTRES` (ramp lengths from
    the joint: the ramp holds the joint), one multi-column run per passage, a
    least-squares height for each; then around the best a finer grid of
    :data:`RAMP_REFINE_FACTORS` × :data:`RAMP_REFINE_CENTRES` (one more run).
    The ramp and place of least calibration misfit are reported as the nuisance
    ``ramp_m``, ``x_m`` (a real step's ramp is not the model's 0.3 m, nor is it
    centred on the joint).
    """

    id = "entry_step"
    meaning = "step in rail level at the entry abutment joint"
    parameters = (ParameterRange("height_m", "m", -0.015, 0.015, False,
                                 "rail on the span minus rail on the approach, downward"),)
    part_types = (EntryStep,)

    def baseline_values(self, setup):
        return {"height_m": 0.0}

    def profile_part(self, setup, params, check_range):
        return EntryStep(self.number(params, "height_m", check_range),
                         float(params.get("x_m", 0.0)), float(params.get("ramp_m", ENTRY_RAMP_M)))

    def bridge_parameters(self, part):
        return dict(entry_step_height_m=part.height_m, entry_step_ramp_m=part.ramp_m,
                    entry_step_x_m=part.x_m)

    def calibrated_setup(self, setup, parameters, nuisance):
        return self.apply(setup, {**parameters, **_lengths(nuisance, "ramp_m"),
                                  **_position(nuisance, "x_m")})

    def fit(self, ctx) -> CandidateFit:
        require_rail_contact(ctx)
        obj = Objective(ctx, ctx.calibration)
        r = obj.baseline_residual()
        spec = self.parameter("height_m")

        def scan(shapes):
            """(columns, misfit, height [UNIT_M]) of a step of every (ramp, middle)."""
            return _unit_part_scan(obj, ctx.setup, r, spec,
                                   [EntryStep(UNIT_M, x, ramp) for ramp, x in shapes])

        shapes = [(ramp, c * ramp) for ramp in RAMP_LENGTHS_M for c in RAMP_CENTRES]
        X, J, amp = scan(shapes)
        ramp0, x0 = shapes[int(np.argmin(J))]
        shapes = [(ramp0 * f, x0 + c * ramp0) for f in RAMP_REFINE_FACTORS
                  for c in RAMP_REFINE_CENTRES]        # holds (ramp0, x0): never worse
        X, J, amp = scan(shapes)
        k = int(np.argmin(J))
        (ramp, x), height = (float(v) for v in shapes[k]), float(amp[k] * UNIT_M)
        e = r - X[:, k] * amp[k]
        cov = interval_covariance(obj, X[:, k:k + 1] / UNIT_M, e)
        setup = self.apply(ctx.setup, {"height_m": height, "ramp_m": ramp, "x_m": x})
        return CandidateFit(self.id, {"height_m": height}, setup, float(np.sqrt(e @ e)),
                            obj.simulations, intervals={"height_m": value_interval(
                                spec, height, math.sqrt(max(cov[0, 0], 0.0)))},
                            nuisance={"ramp_m": ramp, "x_m": x},
                            notes=f"ramp {ramp:.3g} m with its middle at x = {x:+.3g} m "
                                  f"(grid {list(RAMP_LENGTHS_M)} m, middles ±½ ramp, refined)")


def _unit_part_scan(obj, setup, r: np.ndarray, spec, parts: list) -> tuple:
    """(X, J, a): the response columns X (m, K) of rail profile ``parts`` of unit amplitude
    (:data:`UNIT_M`; one multi-column run per passage of ``obj``), each one's misfit J_k
    on the residual ``r`` and its least-squares amplitude a_k [UNIT_M] within ``spec``'s
    range (:func:`_scaled_columns`)."""
    X = obj.cols(obj.columns(setup, lambda p: ProfileInputs(parts)))
    amp, J = _scaled_columns(X, r, spec.low / UNIT_M, spec.high / UNIT_M)
    return X, J, amp


def _scaled_columns(X: np.ndarray, r: np.ndarray, low: float, high: float) -> tuple:
    """(a, J) per column of ``X`` (m, K): the least-squares scale a_k of column k on the
    residual ``r`` (m,), clipped to [low, high], and the misfit J_k = |r − a_k·X_k|²."""
    nn = np.einsum("ij,ij->j", X, X)
    a = np.clip((X.T @ r) / nn, low, high)
    return a, r @ r - 2 * a * (X.T @ r) + a ** 2 * nn


def _lengths(nuisance, key) -> dict:
    """The fitted length nuisance ``key`` of a report's ``nuisance`` (absent: the default)."""
    if not nuisance or nuisance.get(key) is None:
        return {}
    value = nuisance[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not value > 0:
        raise EffectError(f"nuisance {key} = {value!r} must be a positive length [m]")
    return {key: float(value)}


def _position(nuisance, key) -> dict:
    """The fitted position nuisance ``key`` [m] of a report's ``nuisance`` (absent: the
    default)."""
    if not nuisance or nuisance.get(key) is None:
        return {}
    value = nuisance[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise EffectError(f"nuisance {key} = {value!r} must be a finite position [m]")
    return {key: float(value)}


class RailJointEffect(RailProfileEffect):
    """A dipped rail joint on the span.

    Applied: :class:`RailJoint`, a versine dip of ``depth_m`` and
    ``length_m`` (default 1 m) centred at ``x_m`` on the span.

    Fit: linear in the depth for a given position, but the response is
    dominated by short waves, so its correlation with the data is lost
    within a few decimetres of the true position: the comb of axle crossing
    times (every axle strikes the dip) in the residual's impact envelope
    gives :data:`JOINT_STARTS` candidate positions (no simulation), a scan of
    ±0.4 m at 5 cm around all of them and around the midpoints of those that
    could be the two ends of one dip (:func:`_scan_positions`; one multi-column
    run per calibration passage) picks one at 1 m length; then every length of
    :data:`JOINT_LENGTHS_M` at ±0.2 m around it (one run) picks the dipped
    zone's length (reported as the nuisance ``length_m``: a real joint's is
    not the model's 1 m), and a scan of ±5 cm at 1 cm and a parabola refine
    the position at that length, each position with a least-squares depth (≥ 0).
    """

    id = "rail_joint"
    meaning = "a dipped rail joint on the span"
    parameters = (ParameterRange("x_m", "m", 0.0, math.inf, False, "joint position on the span"),
                  ParameterRange("depth_m", "m", 0.0, 8e-3, False, "dip depth"))
    part_types = (RailJoint,)
    main_parameter = "depth_m"

    def baseline_values(self, setup):
        return {"depth_m": 0.0}

    def default_parameters(self, span_m):
        return {"x_m": 0.4 * span_m, "depth_m": self.parameter("depth_m").from_unit(0.5)}

    def calibrated_setup(self, setup, parameters, nuisance):
        return self.apply(setup, {**parameters, **_lengths(nuisance, "length_m")})

    def profile_part(self, setup, params, check_range):
        span = setup.bridge.span_m
        x = self.number(params, "x_m", check_range=False)
        if check_range and not 0.0 <= x <= span:
            raise EffectError(f"effect rail_joint parameter x_m = {x!r} must lie on the span "
                              f"[0, {span:g}] m")
        return RailJoint(x, self.number(params, "depth_m", check_range),
                         float(params.get("length_m", JOINT_LENGTH_M)))

    def bridge_parameters(self, part):
        return dict(rail_joint_x_m=part.x_m, rail_joint_depth_m=part.depth_m,
                    rail_joint_length_m=part.length_m)

    def fit(self, ctx) -> CandidateFit:
        require_rail_contact(ctx)
        obj = Objective(ctx, ctx.calibration)
        r = obj.baseline_residual()
        span = ctx.setup.bridge.span_m
        spec = self.parameter("depth_m")
        lo, hi = 0.5 * JOINT_LENGTH_M, span - 0.5 * JOINT_LENGTH_M
        xs = np.arange(lo, hi, 0.02)
        starts = comb_peaks(xs, _joint_comb(ctx, obj.passages, xs), JOINT_STARTS, 1.0)

        def scan(positions, lengths):
            """(positions, misfit, depth [UNIT_M]) of a joint at every position × length
            (``lengths`` scalar or per position): one multi-column run per passage."""
            positions = np.clip(np.asarray(positions, dtype=float), lo, hi)
            lengths = np.broadcast_to(np.asarray(lengths, dtype=float), positions.shape)
            _, J, amp = _unit_part_scan(obj, ctx.setup, r, spec, [
                RailJoint(x, UNIT_M, length) for x, length in zip(positions, lengths)])
            return positions, J, amp

        pos, J, amp = scan(_scan_positions(starts, lo, hi), JOINT_LENGTH_M)
        k = int(np.argmin(J))
        # the dipped zone's length (a nuisance): every length of the grid around the best
        # position (one run), then the position again at that length
        near = np.tile(pos[k] + np.linspace(-0.2, 0.2, 5), len(JOINT_LENGTHS_M))
        pos, J, amp = scan(near, np.repeat(JOINT_LENGTHS_M, 5))
        k = int(np.argmin(J))
        length = JOINT_LENGTHS_M[k // 5]
        pos, J, amp = scan(pos[k] + np.linspace(-0.05, 0.05, 11), length)
        k = int(np.argmin(J))
        best = (float(J[k]), float(pos[k]), float(amp[k] * UNIT_M))
        if 0 < k < pos.size - 1 and J[k - 1] - 2 * J[k] + J[k + 1] > 0:
            step = pos[1] - pos[0]
            x_ref = float(pos[k] + 0.5 * step * (J[k - 1] - J[k + 1])
                          / (J[k - 1] - 2 * J[k] + J[k + 1]))
            p_ref, J_ref, a_ref = scan([x_ref], length)
            if J_ref[0] < best[0]:
                best = (float(J_ref[0]), float(p_ref[0]), float(a_ref[0] * UNIT_M))
        params = {"x_m": best[1], "depth_m": best[2]}
        # interval: Jacobian in (x, depth) from columns at x and x ± 1 cm (one more run each)
        dx = 0.01
        Xj = obj.cols(obj.columns(ctx.setup, lambda p: ProfileInputs(
            [RailJoint(x, UNIT_M, length) for x in (best[1] - dx, best[1], best[1] + dx)])))
        depth_units = best[2] / UNIT_M
        J = np.column_stack([(Xj[:, 2] - Xj[:, 0]) / (2 * dx) * depth_units, Xj[:, 1] / UNIT_M])
        e = r - Xj[:, 1] * depth_units
        cov = interval_covariance(obj, J, e)
        sx, sd = (math.sqrt(max(cov[k, k], 0.0)) for k in range(2))
        x_spec = ParameterRange("x_m", "m", 0.0, span)
        intervals = {"x_m": value_interval(x_spec, best[1], sx),
                     "depth_m": value_interval(spec, best[2], sd)}
        setup = self.apply(ctx.setup, {**params, "length_m": length})
        return CandidateFit(self.id, params, setup, math.sqrt(max(best[0], 0.0)),
                            obj.simulations, intervals=intervals, nuisance={"length_m": length},
                            notes=f"comb starts {[round(x, 2) for x in starts]} m; dipped "
                                  f"length {length:g} m of {list(JOINT_LENGTHS_M)}")


def _scan_positions(starts, lo: float, hi: float) -> np.ndarray:
    """Positions [m] of the joint's wide scan: a 5 cm lattice over ±:data:`JOINT_SCAN_M`
    around every comb start and around the midpoint of every two starts closer than the
    longest dipped length of :data:`JOINT_LENGTHS_M`, within [``lo``, ``hi``].

    A dip longer than the model's 1 m is struck at both its ends, so the comb's peaks
    can bracket its centre (independent field: an asymmetric 1.69 m joint at 13.62 m gave
    starts at 12.88 and 14.20 m; their windows alone left 13.28–13.80 m unscanned).
    """
    s = [float(x) for x in starts]
    centres = s + [0.5 * (a + b) for i, a in enumerate(s) for b in s[i + 1:]
                   if abs(a - b) <= max(JOINT_LENGTHS_M)]
    lattice = np.arange(math.floor(lo / JOINT_SCAN_STEP_M),
                        math.ceil(hi / JOINT_SCAN_STEP_M) + 1) * JOINT_SCAN_STEP_M
    near = np.min(np.abs(lattice[:, None] - np.asarray(centres)[None, :]), axis=1)
    keep = (near <= JOINT_SCAN_M + 1e-9) & (lattice >= lo) & (lattice <= hi)
    return lattice[keep]


def _joint_comb(ctx, passages, positions_m: np.ndarray) -> np.ndarray:
    """Mean impact envelope at the times every axle crosses each position [m] (no simulation)."""
    score = np.zeros(positions_m.size)
    for p in passages:
        rel = ctx.setup.train_for(p.index).axle_offsets_m()
        rel = rel - rel[0]
        env = impact_envelope(ctx, p)
        v = p.speed_kmh / 3.6 * ctx.setup.speed_ratio
        tau = (positions_m[:, None] + v * (-p.start_s) + rel[None, :]) / v
        idx = np.clip(np.rint(tau / p.time_step_s).astype(int), 0, p.n - 1)
        score += env[idx].mean(axis=1) / max(float(env.mean()), 1e-300)
    return score

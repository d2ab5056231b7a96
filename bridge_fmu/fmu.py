"""FMI 2.0 co-simulation facade of the span: FMI variables onto :class:`BridgeModel` calls.

``build.py`` bundles this package under a unique name and generates the entry
script that subclasses :class:`BridgeSlave` with the number of contact ports.

Step semantics (documented in every input's description): the inputs set
before ``doStep(t, h)`` are x and F at t + h; the step calls
:meth:`BridgeModel.step` and then :meth:`BridgeModel.rail_response` with the
contact speed ẋ = (x(t + h) − x(t))/h, so the outputs w, v are those at
t + h.  The effective Newmark matrix is factorised on the first step of each
step size and cached (communication step sizes equal to 12 significant
digits share one factor).

Error handling and the FMI plumbing (variable access, life cycle, state
serialisation) are shared with the other FMU: see ``fmi_slave.py``.
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from .fmi_slave import TableSlave, decode_state, encode_state
from .errors import BridgeError, BridgeInputError, BridgeParameterError
from .irregularities import BSplineProfile, EntryStep, RailJoint, RandomIrregularity
from .track import CompositeProfile, FlatProfile, RailProfile
from .model import BridgeModel, BridgeState, NewmarkScheme
from .parameters import PRESETS, BridgeParameters
from .variables import (DEFAULT_PRESET, MAX_FIELDS, MAX_SENSORS, PROFILE_COEFFICIENTS,
                        bridge_variables)

DEFAULT_STEP_S = PRESETS[DEFAULT_PRESET].time_step_s
STATE_FORMAT = "vbi-bridge-fmu-state/3"


class FmuUsageError(BridgeError):
    """A call the FMI standard does not allow in the current state (named in the message)."""


class BridgeSlave(TableSlave):
    """Bridge.fmu: the span and its track with ``n_ports`` contact ports."""

    n_ports = 32  # the generated entry script sets the built number
    description = ("Railway span, simply supported or continuous over several fields "
                   "(Euler-Bernoulli beam, Newmark), with moving "
                   "contact ports; vertical quantities positive downward.")
    author = "vbi-cosim"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, step_size=DEFAULT_STEP_S)
    model_error = BridgeError
    usage_error = FmuUsageError
    state_format = STATE_FORMAT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = int(self.n_ports)
        self.table = bridge_variables(n)
        self._par = {v.name: v.start for v in self.table if v.causality == "parameter"}
        # Real inputs and outputs in one buffer [x, F, w, v, sensors, sensor[k]]; the names
        # are views.
        self._io = np.zeros(4 * n + 6 + 3 * MAX_SENSORS)
        self._x, self._F, self._w, self._v = (self._io[k * n:(k + 1) * n] for k in range(4))
        self._x[:] = [v.start for v in self.table if v.group == "x"]
        self._sensors = self._io[4 * n:4 * n + 6].reshape(3, 2)  # (w, v, a) x (mid-span, sensor_x_m)
        self._sensor_k = self._io[4 * n + 6:].reshape(3, MAX_SENSORS)  # (w, v, a) x sensor[k]
        self._sensor_k_weights = np.zeros((0, 0))   # (n_dofs, n_sensors)
        self._state: BridgeState | None = None
        self._x_last: np.ndarray | None = None
        # _config: (BridgeParameters, NewmarkScheme, profile key, RailProfile)
        self._active = np.ones(n)  # 1 for the ports in use (n_contacts), 0 above
        self._n_used = n
        self._sensor_weights = None
        self._sensors_x: tuple[float, ...] = ()
        offsets = {"x": 0, "F": n, "w": 2 * n, "v": 3 * n, "midspan": 4 * n, "sensor": 4 * n,
                   "sensors": 4 * n + 6}

        def io_position(var):
            if var.group not in offsets:
                return None
            if var.group in ("midspan", "sensor"):   # (w, v, a) rows, (mid-span, sensor) columns
                return offsets[var.group] + 2 * var.index + (var.group == "sensor")
            return offsets[var.group] + var.index    # sensor[k]: index = row·MAX_SENSORS + k - 1
        self._register(self.table, io_position, n_inputs=2 * n)

    # -- variable access ----------------------------------------------------
    def _io_accessors(self, var):
        name, i = var.name, var.index
        if var.group in ("x", "F"):
            array = self._x if var.group == "x" else self._F
            return (lambda: float(array[i])), self._input_setter(name, array, i)
        if var.group in ("w", "v"):
            array = self._w if var.group == "w" else self._v
            return (lambda: float(array[i])), self._refuser(name, "is an output")
        if var.group == "sensors":
            flat = self._sensor_k.reshape(-1)   # a view: row·MAX_SENSORS + k - 1
            return (lambda: float(flat[i])), self._refuser(name, "is an output")
        column = 0 if var.group == "midspan" else 1
        return (lambda: float(self._sensors[i, column])), self._refuser(name, "is an output")

    # -- model ----------------------------------------------------------------
    def _configure(self) -> None:
        """Validate the parameters and (re)build the models when they changed."""
        p = self._par
        params = bridge_parameters(p, self.instance_name)
        sensors_x = sensor_positions(p, params.span_m)
        beta, gamma = p["newmark_beta"], p["newmark_gamma"]
        try:
            scheme = NewmarkScheme(beta, gamma)
        except BridgeParameterError as exc:  # name the FMI variables
            raise BridgeParameterError(f"newmark_beta = {beta!r}, newmark_gamma", gamma,
                                       exc.problem) from None
        used = p["n_contacts"]
        if not 0 <= used <= self.n_ports:
            raise BridgeParameterError(
                "n_contacts", used, f"is a port count mismatch: this FMU was built with "
                f"{self.n_ports} contact ports (rebuild with build.py --ports {used})")
        self._active = (np.arange(self.n_ports) < used).astype(float)
        self._n_used = used
        profile_key = tuple(p[k] for k in PROFILE_PARAMETERS)
        if self._config is None or self._config[:2] != (params, scheme) \
                or self._config[2] != profile_key:
            self._config = (params, scheme, profile_key, rail_profile(p, params.span_m))
            self._forget_models()
            self._sensor_weights = None
        if self._sensor_weights is None or self._sensor_k_weights.shape[1] != len(sensors_x) \
                or self._sensors_x != sensors_x:
            mesh = self._model(DEFAULT_STEP_S).mesh
            self._sensor_weights = _dense_weights(
                mesh, [0.5 * params.span_m, params.sensor_position_m])
            self._sensor_k_weights = _dense_weights(mesh, list(sensors_x))
            self._sensors_x = sensors_x
            self._sensor_k.fill(0.0)   # unused sensors read 0

    def _build_model(self, step_s: float) -> BridgeModel:
        params, scheme, _, profile = self._config
        return BridgeModel(params, step_s, scheme, profile)

    def _initialise(self) -> None:
        """Unloaded span at rest; outputs at the initial contact positions."""
        self._configure()
        self._check_unused_ports()   # first: undeclared loads are the likelier mistake
        _check_inputs(self.table, "x", self._x)
        _check_inputs(self.table, "F", self._F)
        model = self._model(DEFAULT_STEP_S)
        state = model.initial_state()
        x = self._x.copy()
        self._publish(model, state, model.contact_points(x), np.zeros_like(x))
        self._state, self._x_last, self._time = state, x, self._start_time
        self._dirty = False

    def _refresh_initial_outputs(self) -> None:
        """Initialisation mode: outputs for the current parameters and inputs (NaN if invalid)."""
        try:
            self._initialise()
        except BridgeError as exc:
            self._warn(f"initial outputs are NaN until parameters and inputs are valid: {exc}")
            for array in (self._w, self._v, self._sensors, self._sensor_k):
                array.fill(math.nan)
            self._dirty = False

    def _advance(self, t: float, h: float) -> None:
        self._check_step_call(t)
        x = self._x.copy()
        if not math.isfinite(float(np.vdot(x, x)) + float(np.vdot(self._F, self._F))):
            _check_inputs(self.table, "x", x)
            _check_inputs(self.table, "F", self._F)
        if self._n_used < self.n_ports and np.count_nonzero(self._F[self._n_used:]):
            self._check_unused_ports()
        model = self._model(h)
        points = model.contact_points(x)
        state = model.step_at(self._state, points, self._F * self._active, t + h)
        self._publish(model, state, points, (x - self._x_last) / h)
        self._state, self._x_last, self._time = state, x, t + h

    def _check_unused_ports(self) -> None:
        """Refuse a force on a port above n_contacts: the wheelsets were not declared.

        (n_contacts starts at 0, so a system that leaves the bridge's parameters at
        their defaults, e.g. an SSP run without its parameter set, fails here
        instead of silently running other values.)
        """
        unused = self._F[self._n_used:]
        if np.count_nonzero(unused):
            k = self._n_used + int(np.argmax(unused != 0))
            raise BridgeInputError(
                f"contact[{k + 1}].F", float(self._F[k]),
                f"[N] acts on a port above n_contacts = {self._n_used}: set n_contacts to the "
                "number of wheelsets on the track (an SSP package's parameter set does; "
                "run it with that set applied)")

    def _publish(self, model: BridgeModel, state: BridgeState, points, speed) -> None:
        """Rail under every port (unused ones too) at ``points`` and the sensors."""
        rail = model.rail_response_at(state, points, speed)
        self._w[:] = rail.w_m
        self._v[:] = rail.v_m_s
        np.matmul(state.uva, self._sensor_weights, out=self._sensors)   # (3, 2 sensors)
        k = self._sensor_k_weights.shape[1]
        if k:
            self._sensor_k[:, :k] = state.uva @ self._sensor_k_weights   # (3, n_sensors)

    # -- FMU state ------------------------------------------------------------
    def _state_fields(self) -> dict:
        return {"n_ports": int(self.n_ports), "x_last": self._x_last, "uva": self._state}

    def _model_state_problem(self, state, checked: bool) -> str:
        if state["n_ports"] != self.n_ports:
            return f"it has {state['n_ports']!r} contact ports, this FMU {self.n_ports}"
        x_last, uva = state["x_last"], state["uva"]
        if isinstance(uva, BridgeState):
            uva = uva.uva
        if checked or x_last is not None:
            problem = self._array_problem("x_last", x_last, (self.n_ports,))
            if problem:
                return problem
        if checked or uva is not None:
            problem = self._array_problem("the span state uva", uva, None)
            if problem or uva.shape[0] != 3:
                return problem or f"the span state uva has shape {uva.shape}, not (3, n_dofs)"
        return ""

    def _check_restored(self) -> None:
        n_dofs = self._model(DEFAULT_STEP_S).n_dofs
        if self._state.uva.shape != (3, n_dofs):
            raise FmuUsageError(f"the span state has shape {self._state.uva.shape}, the "
                                f"parameters give (3, {n_dofs})")

    def _restore_fields(self, state) -> None:
        self._x_last = state["x_last"]          # never modified in place
        uva = state["uva"]
        if isinstance(uva, np.ndarray):      # a deserialised state
            uva = BridgeState.from_rows(np.array(uva, dtype=float).reshape(3, -1))
        self._state = uva

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if isinstance(state, dict):
            state = {k: (v.uva if isinstance(v, BridgeState) else v) for k, v in state.items()}
        return encode_state(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return decode_state(data)


PROFILE_PARAMETERS = ("entry_step_height_m", "entry_step_ramp_m", "entry_step_x_m",
                      "rail_joint_x_m",
                      "rail_joint_depth_m", "rail_joint_length_m", "track_irregularity_rms_m",
                      "track_irregularity_seed", "track_irregularity_x_start_m",
                      "track_irregularity_x_end_m", "track_profile_n", "track_profile_x0_m",
                      "track_profile_spacing_m") + tuple(
    f"track_profile_coefficient[{k}]" for k in range(1, PROFILE_COEFFICIENTS + 1))


# FMI names of the per-field and per-support parameters, by BridgeParameters field
_SLOT_NAMES = {"spans_m": "field[{}].length_m", "mass_per_m_kg_m": "field[{}].mass_kg_m",
               "bending_stiffness_N_m2": "field[{}].EI_N_m2", "n_elements": "field[{}].n_elements",
               "support_stiffness_N_per_m": "support[{}].stiffness_N_per_m"}


def bridge_parameters(p: dict, name: str) -> BridgeParameters:
    """The span of the FMU parameter values ``p``: one field (the single-span parameters)
    or, with n_fields >= 2, the field[i].* and support[i].* slots in use.

    Raises BridgeParameterError naming the FMI parameter and its value.
    """
    n_fields = p["n_fields"]
    if not 1 <= n_fields <= MAX_FIELDS:
        raise BridgeParameterError("n_fields", n_fields, f"must lie in 1..{MAX_FIELDS}")
    common = dict(damping_ratio=p["damping_ratio"], damping_frequency_hz=p["damping_frequency_hz"],
                  sensor_x_m=p["sensor_x_m"], name=name,
                  support_transition_m=p["support_transition_m"],
                  rayleigh_hz=_rayleigh_hz(p))
    if n_fields == 1:
        rigid = bool(p["rigid_supports"])
        return BridgeParameters(
            span_m=p["span_m"], mass_per_m_kg_m=p["mass_per_m_kg_m"],
            bending_stiffness_N_m2=p["bending_stiffness_N_m2"], n_elements=int(p["n_elements"]),
            support_stiffness_N_per_m=math.inf if rigid else p["support_stiffness_N_per_m"],
            **common)
    fields = range(1, n_fields + 1)
    supports = range(1, n_fields + 2)
    try:
        return BridgeParameters(
            span_m=None, spans_m=tuple(p[f"field[{i}].length_m"] for i in fields),
            mass_per_m_kg_m=tuple(p[f"field[{i}].mass_kg_m"] for i in fields),
            bending_stiffness_N_m2=tuple(p[f"field[{i}].EI_N_m2"] for i in fields),
            n_elements=tuple(int(p[f"field[{i}].n_elements"]) for i in fields),
            support_stiffness_N_per_m=tuple(
                math.inf if p[f"support[{i}].rigid"] else p[f"support[{i}].stiffness_N_per_m"]
                for i in supports), **common)
    except BridgeParameterError as exc:   # name the FMI slot: spans_m[1] -> field[2].length_m
        key, _, rest = exc.name.partition("[")
        if key in _SLOT_NAMES and rest[:1].isdigit():
            slot = _SLOT_NAMES[key].format(int(rest.partition("]")[0]) + 1)
            raise BridgeParameterError(slot, exc.value, exc.problem) from None
        raise


def _rayleigh_hz(p: dict):
    """(f_a, f_b) [Hz] of Rayleigh damping from rayleigh_a_hz / rayleigh_b_hz, or None (both 0)."""
    a, b = p["rayleigh_a_hz"], p["rayleigh_b_hz"]
    if a == 0.0 and b == 0.0:
        return None
    for name, f in (("rayleigh_a_hz", a), ("rayleigh_b_hz", b)):
        if not (math.isfinite(f) and f > 0.0):
            raise BridgeParameterError(name, f, "must be a positive finite frequency when "
                                       "Rayleigh damping is on (both 0: stiffness-proportional)")
    return (a, b)


def sensor_positions(p: dict, span_m: float) -> tuple[float, ...]:
    """Positions [m] of the sensors in use, sensor[1..n_sensors].x_m, checked on the span."""
    n = p["n_sensors"]
    if not 0 <= n <= MAX_SENSORS:
        raise BridgeParameterError("n_sensors", n, f"must lie in 0..{MAX_SENSORS}")
    out = []
    for k in range(1, n + 1):
        x = p[f"sensor[{k}].x_m"]
        if not 0.0 <= x <= span_m:   # NaN fails too
            raise BridgeParameterError(f"sensor[{k}].x_m", x,
                                       f"must lie on the span, in [0, {span_m}] m")
        out.append(float(x))
    return tuple(out)


def _dense_weights(mesh, x_m: list) -> np.ndarray:
    """(n_dofs, k) Hermite weights of the deflection at ``x_m`` [m], one column per point."""
    weights = np.zeros((mesh.n_dofs, len(x_m)))
    if x_m:
        dofs, n, _, _ = mesh.interpolation(x_m)
        for j in range(len(x_m)):
            np.add.at(weights[:, j], dofs[j], n[j])
    return weights


def rail_profile(p: dict, span_m: float) -> RailProfile:
    """The rail profile of the track-effect parameters ``p`` (flat when all are off).

    Raises BridgeParameterError (naming the FMI parameter) for invalid values.
    """
    parts: list[RailProfile] = []
    if p["entry_step_height_m"] != 0.0:
        parts.append(EntryStep(p["entry_step_height_m"], _finite(p, "entry_step_x_m"),
                               _positive(p, "entry_step_ramp_m")))
    if p["rail_joint_depth_m"] != 0.0:
        x = p["rail_joint_x_m"]
        if not 0.0 <= x <= span_m:
            raise BridgeParameterError("rail_joint_x_m", x, f"must lie on the span [0, {span_m}] m")
        parts.append(RailJoint(x, p["rail_joint_depth_m"], p["rail_joint_length_m"]))
    if p["track_irregularity_rms_m"] != 0.0:
        parts.append(RandomIrregularity(
            p["track_irregularity_rms_m"], p["track_irregularity_x_start_m"],
            p["track_irregularity_x_end_m"], seed=int(p["track_irregularity_seed"])))
    n = p["track_profile_n"]
    if n != 0:
        if not 0 < n <= PROFILE_COEFFICIENTS:
            raise BridgeParameterError("track_profile_n", n,
                                       f"must lie in 0..{PROFILE_COEFFICIENTS}")
        coefficients = [p[f"track_profile_coefficient[{k}]"] for k in range(1, n + 1)]
        bad = next((k for k, c in enumerate(coefficients, 1) if not math.isfinite(c)), None)
        if bad is not None:
            raise BridgeParameterError(f"track_profile_coefficient[{bad}]",
                                       coefficients[bad - 1], "must be finite")
        parts.append(BSplineProfile(_finite(p, "track_profile_x0_m"),
                                    _positive(p, "track_profile_spacing_m"), coefficients))
    return CompositeProfile(parts) if parts else FlatProfile()


def _finite(p: dict, name: str) -> float:
    """Parameter ``name`` of ``p``, or BridgeParameterError where it is not finite."""
    if not math.isfinite(p[name]):
        raise BridgeParameterError(name, p[name], "must be finite")
    return p[name]


def _positive(p: dict, name: str) -> float:
    """Parameter ``name`` of ``p``, or BridgeParameterError where it is not a positive
    finite number."""
    if not (math.isfinite(p[name]) and p[name] > 0):
        raise BridgeParameterError(name, p[name], "must be a positive finite number")
    return p[name]


def _check_inputs(table, group: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        name = next(v.name for v in table if v.group == group and v.index == i)
        raise BridgeInputError(name, float(values[i]), "is not finite")


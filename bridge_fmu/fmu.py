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

Error handling: pythonfmu 0.7.0 turns a Python exception into fmi2Fatal and
releases the instance, so no entry point here ever raises.  A refused
parameter, input or step is logged (naming the variable and value), latched
in ``status.error`` and makes every later doStep fail; ``do_step`` returning
False is fmi2Discard in pythonfmu, which the status shim that ``build.py``
compiles into the FMU reports as fmi2Error.
"""
from __future__ import annotations

import base64
import json
import math

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

from .errors import BridgeError, BridgeInputError, BridgeParameterError
from .irregularities import BSplineProfile, EntryStep, RailJoint, RandomIrregularity
from .track import CompositeProfile, FlatProfile, RailProfile
from .model import BridgeModel, BridgeState, NewmarkScheme
from .parameters import PRESETS, BridgeParameters
from .variables import DEFAULT_PRESET, PROFILE_COEFFICIENTS, bridge_variables

DEFAULT_STEP_S = PRESETS[DEFAULT_PRESET].time_step_s
STATE_FORMAT = "vbi-bridge-fmu-state/2"
TIME_TOLERANCE = 1e-9   # relative: doStep must start where the last one ended
MAX_CACHED_STEPS = 8    # factorisations kept for different communication step sizes
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class FmuUsageError(BridgeError):
    """A call the FMI standard does not allow in the current state (named in the message)."""


class BridgeSlave(Fmi2Slave):
    """Bridge.fmu: the span and its track with ``n_ports`` contact ports."""

    n_ports = 32  # the generated entry script sets the built number
    description = ("Simply supported railway span (Euler-Bernoulli beam, Newmark) with moving "
                   "contact ports; vertical quantities positive downward.")
    author = "vbi-cosim"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, step_size=DEFAULT_STEP_S)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = int(self.n_ports)
        self.table = bridge_variables(n)
        self._par = {v.name: v.start for v in self.table if v.causality == "parameter"}
        # Real inputs and outputs in one buffer [x, F, w, v, sensors]; the names are views.
        self._io = np.zeros(4 * n + 6)
        self._x, self._F, self._w, self._v = (self._io[k * n:(k + 1) * n] for k in range(4))
        self._x[:] = [v.start for v in self.table if v.group == "x"]
        self._sensors = self._io[4 * n:].reshape(3, 2)  # (w, v, a) x (mid-span, sensor_x_m)
        self._mode = "instantiated"
        self._failed = False
        self._error = ""
        self._dirty = True
        self._start_time = 0.0
        self._time = 0.0
        self._state: BridgeState | None = None
        self._x_last: np.ndarray | None = None
        self._config = None      # (BridgeParameters, NewmarkScheme, profile key, RailProfile)
        self._models: dict[float, BridgeModel] = {}
        self._last_model = None  # (step size, model) of the latest doStep
        self._active = np.ones(n)  # 1 for the ports in use (n_contacts), 0 above
        self._sensor_weights = None
        self._get = {kind: {} for kind in _TYPES}  # per FMI type: value reference -> getter
        self._set = {kind: {} for kind in _TYPES}
        offsets = {"x": 0, "F": n, "w": 2 * n, "v": 3 * n, "midspan": 4 * n, "sensor": 4 * n}
        self._io_index = {}  # value reference of a Real input or output -> position in _io
        for var in self.table:
            getter, setter = self._accessors(var)
            scalar = _TYPES[var.kind](
                var.name, causality=Fmi2Causality[var.causality],
                variability=Fmi2Variability[var.variability],
                initial=Fmi2Initial[var.initial] if var.initial else None,
                description=var.description, getter=getter, setter=setter)
            self.register_variable(scalar)
            self._get[var.kind][scalar.value_reference] = getter
            self._set[var.kind][scalar.value_reference] = setter
            if var.group in offsets:
                column = 1 if var.group == "sensor" else 0
                where = offsets[var.group] + (2 * var.index + column if var.group in
                                              ("midspan", "sensor") else var.index)
                self._io_index[scalar.value_reference] = where
        self._input_index = {vr: k for vr, k in self._io_index.items() if k < 2 * n}
        self._read_slots, self._write_slots = {}, {}   # see _slots()

    # -- variable access ----------------------------------------------------
    def _accessors(self, var):
        name, i = var.name, var.index
        if var.group == "status":
            return (lambda: self._failed), self._refuser(name, "is computed by the FMU")
        if var.group == "parameter":
            return (lambda: self._par[name]), self._parameter_setter(name)
        if var.group in ("x", "F"):
            array = self._x if var.group == "x" else self._F
            return (lambda: float(array[i])), self._input_setter(name, array, i)
        if var.group in ("w", "v"):
            array = self._w if var.group == "w" else self._v
            return (lambda: float(array[i])), self._refuser(name, "is an output")
        column = 0 if var.group == "midspan" else 1
        return (lambda: float(self._sensors[i, column])), self._refuser(name, "is an output")

    def _refuser(self, name, why):
        return lambda value: self._fail(f"{name} {why} and cannot be set (value {value!r})")

    def _parameter_setter(self, name):
        def setter(value):
            if self._mode not in ("instantiated", "init"):
                self._fail(f"parameter {name} = {value!r} cannot be set after "
                           "initialisation (variability fixed)")
                return
            self._par = {**self._par, name: value}   # never changed in place: states share it
            self._dirty = True
        return setter

    def _input_setter(self, name, array, i):
        def setter(value):  # finiteness is checked by the doStep that uses the value
            array[i] = value
            self._dirty = True
        return setter

    def get_real(self, vrs):
        return self._read(vrs, "Real", float)

    def get_integer(self, vrs):
        return self._read(vrs, "Integer", int)

    def get_boolean(self, vrs):
        return self._read(vrs, "Boolean", bool)

    def set_real(self, vrs, values):
        self._write(vrs, values, "Real", float)

    def set_integer(self, vrs, values):
        self._write(vrs, values, "Integer", int)

    def set_boolean(self, vrs, values):
        self._write(vrs, values, "Boolean", bool)

    @staticmethod
    def _slots(cache: dict, index: dict, vrs):
        """Positions in ``_io`` of value references ``vrs`` if ``index`` has them all, else None.

        Cached per list of references: a master sets and gets the same lists every step.
        """
        key = tuple(vrs)
        slots = cache.get(key)
        if slots is None:
            if len(cache) >= 64:
                cache.clear()
            slots = cache[key] = (np.array([index[vr] for vr in key], dtype=np.intp)
                                  if all(vr in index for vr in key) else False)
        return None if slots is False else slots

    def _read(self, vrs, kind, cast):
        try:
            if self._mode == "init" and self._dirty:
                self._refresh_initial_outputs()
            if kind == "Real":
                slots = self._slots(self._read_slots, self._io_index, vrs)
                if slots is not None:                  # inputs and outputs only
                    return self._io[slots].tolist()
            get = self._get[kind]
            return [cast(get[vr]()) for vr in vrs]
        except Exception as exc:  # noqa: BLE001 - raising here is fmi2Fatal in pythonfmu
            self._fail(f"fmi2Get{kind} of value references {list(vrs)} failed: {exc!r}")
            return [cast(math.nan) if kind == "Real" else cast(0) for _ in vrs]

    def _write(self, vrs, values, kind, cast):
        try:
            if kind == "Real":
                slots = self._slots(self._write_slots, self._input_index, vrs)
                if slots is not None:                  # inputs only
                    self._io[slots] = values
                    self._dirty = True
                    return
            put = self._set[kind]
            for vr, value in zip(vrs, values):
                put[vr](cast(value))
        except Exception as exc:  # noqa: BLE001
            self._fail(f"fmi2Set{kind} of value references {list(vrs)} failed: {exc!r}")

    # -- life cycle -------------------------------------------------------------
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        self._start_time = float(start_time)
        self._time = self._start_time

    def enter_initialization_mode(self):
        self._mode = "init"
        self._dirty = True

    def exit_initialization_mode(self):
        try:
            self._initialise()
        except BridgeError as exc:
            self._fail(str(exc))
        except Exception as exc:  # noqa: BLE001
            self._fail(f"internal error in exitInitializationMode: {exc!r}")
        self._mode = "step"

    def terminate(self):
        self._mode = "terminated"

    def do_step(self, current_time, step_size):
        if self._failed:
            self.log(f"doStep at t = {current_time!r} s refused: this instance failed "
                     f"earlier: {self._error}", Fmi2Status.error)
            return False
        try:
            self._advance(current_time, step_size)
        except BridgeError as exc:
            return self._fail(str(exc))
        except Exception as exc:  # noqa: BLE001
            return self._fail(f"internal error in doStep: {exc!r}")
        return True

    def _fail(self, message: str) -> bool:
        """Latch the failure, log it as an error and return False (the doStep result)."""
        if not self._failed:
            self._failed, self._error = True, message
        self.log(message, Fmi2Status.error)
        return False

    # -- model ----------------------------------------------------------------
    def _configure(self) -> None:
        """Validate the parameters and (re)build the models when they changed."""
        p = self._par
        rigid = bool(p["rigid_supports"])
        params = BridgeParameters(
            span_m=p["span_m"], mass_per_m_kg_m=p["mass_per_m_kg_m"],
            bending_stiffness_N_m2=p["bending_stiffness_N_m2"],
            damping_ratio=p["damping_ratio"], damping_frequency_hz=p["damping_frequency_hz"],
            n_elements=int(p["n_elements"]),
            support_stiffness_N_per_m=math.inf if rigid else p["support_stiffness_N_per_m"],
            sensor_x_m=p["sensor_x_m"], name=self.instance_name)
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
        profile_key = tuple(p[k] for k in PROFILE_PARAMETERS)
        if self._config is None or self._config[:2] != (params, scheme) \
                or self._config[2] != profile_key:
            self._config, self._models = (params, scheme, profile_key,
                                          rail_profile(p, params.span_m)), {}
            self._last_model = None
            mesh = self._model(DEFAULT_STEP_S).mesh
            dofs, n, _, _ = mesh.interpolation([0.5 * params.span_m, params.sensor_position_m])
            weights = np.zeros((mesh.n_dofs, 2))   # column j: Hermite weights of sensor j
            for j in range(2):
                np.add.at(weights[:, j], dofs[j], n[j])
            self._sensor_weights = weights

    def _model(self, step_size) -> BridgeModel:
        """The model factorised for ``step_size`` [s] (equal to 12 digits: same model)."""
        last = self._last_model
        if last is not None and last[0] == step_size:
            return last[1]
        if not isinstance(step_size, float) or not math.isfinite(step_size) or step_size <= 0:
            raise FmuUsageError(f"communication step size h = {step_size!r} s must be "
                                "positive and finite")
        key = float(f"{step_size:.12g}")
        model = self._models.get(key)
        if model is None:
            if len(self._models) >= MAX_CACHED_STEPS:
                self._models.clear()
            params, scheme, _, profile = self._config
            model = self._models[key] = BridgeModel(params, key, scheme, profile)
        self._last_model = (step_size, model)
        return model

    def _initialise(self) -> None:
        """Unloaded span at rest; outputs at the initial contact positions."""
        self._configure()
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
        except BridgeError:
            for array in (self._w, self._v, self._sensors):
                array.fill(math.nan)
            self._dirty = False

    def _advance(self, t: float, h: float) -> None:
        if self._mode != "step":
            raise FmuUsageError(f"doStep at t = {t!r} s is not allowed in mode {self._mode!r}")
        if not abs(t - self._time) <= TIME_TOLERANCE * max(1.0, abs(t)):
            raise FmuUsageError(f"doStep current time t = {t!r} s does not continue the "
                                f"FMU time {self._time!r} s")
        x = self._x.copy()
        if not math.isfinite(float(np.vdot(x, x)) + float(np.vdot(self._F, self._F))):
            _check_inputs(self.table, "x", x)
            _check_inputs(self.table, "F", self._F)
        model = self._model(h)
        points = model.contact_points(x)
        state = model.step_at(self._state, points, self._F * self._active, t + h)
        self._publish(model, state, points, (x - self._x_last) / h)
        self._state, self._x_last, self._time = state, x, t + h

    def _publish(self, model: BridgeModel, state: BridgeState, points, speed) -> None:
        """Rail under every port (unused ones too) at ``points`` and the sensors."""
        rail = model.rail_response_at(state, points, speed)
        self._w[:] = rail.w_m
        self._v[:] = rail.v_m_s
        np.matmul(state.uva, self._sensor_weights, out=self._sensors)   # (3, 2 sensors)

    # -- FMU state ------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            return {
                "format": STATE_FORMAT, "n_ports": int(self.n_ports), "mode": self._mode,
                "failed": self._failed, "error": self._error, "params": self._par,
                "start_time": self._start_time, "time": self._time,
                "io": self._io.copy(), "x_last": self._x_last, "uva": self._state}
        except Exception as exc:  # noqa: BLE001
            self._fail(f"fmi2GetFMUstate failed: {exc!r}")
            return {"invalid": f"fmi2GetFMUstate failed: {exc!r}"}

    def _set_fmu_state(self, state):
        try:
            problem = _state_problem(state, self.n_ports)
            if problem:
                self._fail(f"fmi2SetFMUstate refused: {problem}")
                return
            self._mode, self._failed, self._error = state["mode"], state["failed"], state["error"]
            same = state["params"] is self._par or state["params"] == self._par
            reconfigure = not same or self._config is None
            if not same:
                self._par = dict(state["params"])
            self._start_time, self._time = state["start_time"], state["time"]
            self._io[:] = state["io"]
            self._x_last = state["x_last"]          # never modified in place
            uva = state["uva"]
            if isinstance(uva, np.ndarray):      # a deserialised state
                uva = BridgeState.from_rows(np.array(uva, dtype=float).reshape(3, -1))
            self._state = uva
            self._dirty = self._mode == "init"
            if self._mode == "step" and not self._failed and reconfigure:
                self._configure()  # a rollback keeps the parameters: nothing to rebuild
        except Exception as exc:  # noqa: BLE001
            self._fail(f"fmi2SetFMUstate failed: {exc!r}")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if isinstance(state, dict):
            state = {k: (v.uva if isinstance(v, BridgeState) else v) for k, v in state.items()}
        return _encode_state(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return _decode_state(data)


PROFILE_PARAMETERS = ("entry_step_height_m", "entry_step_ramp_m", "rail_joint_x_m",
                      "rail_joint_depth_m", "rail_joint_length_m", "track_irregularity_rms_m",
                      "track_irregularity_seed", "track_irregularity_x_start_m",
                      "track_irregularity_x_end_m", "track_profile_n", "track_profile_x0_m",
                      "track_profile_spacing_m") + tuple(
    f"track_profile_coefficient[{k}]" for k in range(1, PROFILE_COEFFICIENTS + 1))


def rail_profile(p: dict, span_m: float) -> RailProfile:
    """The rail profile of the track-effect parameters ``p`` (flat when all are off).

    Raises BridgeParameterError (naming the FMI parameter) for invalid values.
    """
    parts: list[RailProfile] = []
    if p["entry_step_height_m"] != 0.0:
        parts.append(EntryStep(p["entry_step_height_m"], 0.0, p["entry_step_ramp_m"]))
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
        x0, spacing = p["track_profile_x0_m"], p["track_profile_spacing_m"]
        if not math.isfinite(x0):
            raise BridgeParameterError("track_profile_x0_m", x0, "must be finite")
        if not (math.isfinite(spacing) and spacing > 0):
            raise BridgeParameterError("track_profile_spacing_m", spacing,
                                       "must be a positive finite number")
        parts.append(BSplineProfile(x0, spacing, coefficients))
    return CompositeProfile(parts) if parts else FlatProfile()


def _check_inputs(table, group: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        name = next(v.name for v in table if v.group == group and v.index == i)
        raise BridgeInputError(name, float(values[i]), "is not finite")


def _state_problem(state, n_ports: int) -> str:
    if not isinstance(state, dict):
        return f"not an FMU state of this FMU ({type(state).__name__})"
    if "invalid" in state:
        return str(state["invalid"])
    if state.get("format") != STATE_FORMAT:
        return f"format {state.get('format')!r} is not {STATE_FORMAT!r}"
    if state.get("n_ports") != n_ports:
        return f"it has {state.get('n_ports')} contact ports, this FMU {n_ports}"
    return ""


def _encode_state(state) -> bytes:
    """JSON, with float arrays as base64 of little-endian float64 (bit-exact)."""
    def default(obj):
        if isinstance(obj, np.ndarray):
            data = np.ascontiguousarray(obj, dtype="<f8")
            return {"__f8__": base64.b64encode(data.tobytes()).decode("ascii"),
                    "shape": list(data.shape)}
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"cannot serialise {type(obj).__name__}")
    try:
        return json.dumps(state, default=default).encode("utf-8")
    except Exception as exc:  # noqa: BLE001 - never raise into pythonfmu
        return json.dumps({"invalid": f"fmi2SerializeFMUstate failed: {exc!r}"}).encode()


def _decode_state(data: bytes):
    def hook(obj):
        if "__f8__" in obj:
            raw = base64.b64decode(obj["__f8__"])
            return np.frombuffer(raw, dtype="<f8").reshape(obj["shape"]).astype(float)
        return obj
    try:
        return json.loads(bytes(data).decode("utf-8"), object_hook=hook)
    except Exception as exc:  # noqa: BLE001
        return {"invalid": f"fmi2DeSerializeFMUstate got no state of this FMU: {exc!r}"}

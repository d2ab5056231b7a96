"""FMI 2.0 co-simulation facade of one car: FMI variables onto :class:`VehicleModel` calls.

``build.py`` bundles this package under a name unique to each FMU and
generates the entry script that subclasses :class:`VehicleSlave` with the load
model (mf, mm, smo or tmo).  One instance is one car with four wheelset
ports; a train is several instances.

Step semantics (documented in every input's description): the inputs w, v set
before ``doStep(t, h)`` are the rail elevation and its rate at t + h; the
step calls :meth:`VehicleModel.step` and outputs the contact forces F and the
positions x = x0 + speed·(t + h) at t + h.  At initialisation the car sits in
static equilibrium on the rail at the initial w inputs
(:meth:`VehicleModel.static_state`) and F is the static wheelset force.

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
from dataclasses import replace

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

from .cars import WHEELSETS_PER_CAR, en57_car
from .errors import VehicleError, VehicleInputError, VehicleParameterError
from .load_models import LOAD_MODELS, wheelset_system
from .model import VehicleModel, VehicleState
from .wheels import FlatFlightPath, WheelFlat, free_fall_acceleration_m_s2
from .variables import DEFAULT_CAR, DOF_NAMES, MODEL_CAR_FIELDS, vehicle_variables

DEFAULT_STEP_S = 0.004
STATE_FORMAT = "vbi-vehicle-fmu-state/2"
TIME_TOLERANCE = 1e-9   # relative: doStep must start where the last one ended
MAX_CACHED_STEPS = 8    # Newmark inverses kept for different communication step sizes
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class FmuUsageError(VehicleError):
    """A call the FMI standard does not allow in the current state (named in the message)."""


class VehicleSlave(Fmi2Slave):
    """One railway car of load model ``load_model`` with four wheelset ports."""

    load_model = "tmo"  # the generated entry script sets the FMU's model
    author = "vbi-cosim"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, step_size=DEFAULT_STEP_S)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = (f"One EN57-type railway car as {LOAD_MODELS[self.load_model]} on "
                            "four wheelset ports; vertical quantities positive downward.")
        n, d = WHEELSETS_PER_CAR, len(DOF_NAMES[self.load_model])
        self.table = vehicle_variables(self.load_model)
        # Replaced, never changed in place: an FMU state shares it, and a rollback that
        # brings back the same dict knows that the parameters did not change.
        self._par = {v.name: v.start for v in self.table if v.causality == "parameter"}
        # All Real inputs and outputs in one buffer [w, v, x, F, z, a] (an FMU state copies
        # it at once); the names below are views into it.
        offsets = {"w": 0, "v": n, "x": 2 * n, "F": 3 * n, "z": 4 * n, "a": 4 * n + n * d}
        self._io = np.zeros(4 * n + 2 * n * d)
        self._w_in, self._v_in, self._x, self._F = (self._io[k * n:(k + 1) * n] for k in range(4))
        self._z, self._a = self._io[4 * n:4 * n + n * d], self._io[4 * n + n * d:]
        self._inputs = self._io[:2 * n]
        self._z_by_wheelset, self._a_by_wheelset = self._z.reshape(n, d), self._a.reshape(n, d)
        self._mode = "instantiated"
        self._failed = False
        self._error = ""
        self._dirty = True
        self._start_time = 0.0
        self._time = 0.0
        self._state: VehicleState | None = None
        self._config = None      # (CarParameters, beta, gamma) the models are built for
        self._system = None
        self._models: dict[float, VehicleModel] = {}
        self._last_step, self._last_model = None, None  # the model of the last doStep's h
        self._x0 = np.zeros(n)
        self._speed = 0.0
        self._get = {kind: {} for kind in _TYPES}  # per FMI type: value reference -> getter
        self._set = {kind: {} for kind in _TYPES}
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
                self._io_index[scalar.value_reference] = offsets[var.group] + var.index
        self._input_index = {vr: k for vr, k in self._io_index.items() if k < 2 * n}
        self._read_slots, self._write_slots = {}, {}   # see _slots()

    # -- variable access ----------------------------------------------------
    def _accessors(self, var):
        name, i = var.name, var.index
        if var.group == "status":
            return (lambda: self._failed), self._refuser(name, "is computed by the FMU")
        if var.group == "parameter":
            return (lambda: self._par[name]), self._parameter_setter(name)
        if var.group in ("w", "v"):
            array = self._w_in if var.group == "w" else self._v_in
            return (lambda: float(array[i])), self._input_setter(name, array, i)
        array = {"x": self._x, "F": self._F, "z": self._z, "a": self._a}[var.group]
        return (lambda: float(array[i])), self._refuser(name, "is an output")

    def _refuser(self, name, why):
        return lambda value: self._fail(f"{name} {why} and cannot be set (value {value!r})")

    def _parameter_setter(self, name):
        def setter(value):
            if self._mode not in ("instantiated", "init"):
                self._fail(f"parameter {name} = {value!r} cannot be set after "
                           "initialisation (variability fixed)")
                return
            self._par = {**self._par, name: value}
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
        except VehicleError as exc:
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
        except VehicleError as exc:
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
        exposed = {f: p[f] for f in MODEL_CAR_FIELDS[self.load_model]}
        if "body_mass_kg" not in exposed:   # two-mass model: the car is M = M1 + M2
            exposed["body_mass_kg"] = p["sprung_mass_kg"] + p["unsprung_mass_kg"]
        car = replace(en57_car(DEFAULT_CAR), letter=self.instance_name,
                      **exposed).with_payload(p["payload_mass_kg"])
        beta, gamma = p.get("newmark_beta", 0.25), p.get("newmark_gamma", 0.5)
        for key, value in (("speed_m_s", p["speed_m_s"]), ("front_x0_m", p["front_x0_m"]),
                           ("newmark_beta", beta), ("newmark_gamma", gamma)):
            if not math.isfinite(value) or (key != "front_x0_m" and value <= 0):
                need = "finite" if key == "front_x0_m" else "a positive finite number"
                raise VehicleParameterError(key, value, f"must be {need}")
        if self._config != (car, beta, gamma):
            self._system = wheelset_system(self.load_model, car)
            self._config, self._models = (car, beta, gamma), {}
            self._last_step, self._last_model = None, None
        self._speed = float(p["speed_m_s"])
        self._x0 = p["front_x0_m"] - np.array(car.axle_offsets_m)
        self._flat = None
        if p.get("wheel_flat_depth_m", 0.0) != 0.0:
            wheelset = int(p["wheel_flat_wheelset"])
            if not 1 <= wheelset <= WHEELSETS_PER_CAR:
                raise VehicleParameterError("wheel_flat_wheelset", wheelset,
                                            f"must lie in 1..{WHEELSETS_PER_CAR}")
            if p.get("wheel_flat_flight_path", False):
                self._flat = FlatFlightPath(
                    p["wheel_flat_depth_m"], car.wheel_radius_m, wheelset - 1, WHEELSETS_PER_CAR,
                    p["wheel_flat_phase_m"], self._speed,
                    free_fall_acceleration_m_s2(car, self.load_model))
            else:
                self._flat = WheelFlat(p["wheel_flat_depth_m"], car.wheel_radius_m, wheelset - 1,
                                       WHEELSETS_PER_CAR, first_contact_m=p["wheel_flat_phase_m"])

    def _wheel_offset(self, time_s: float) -> tuple[np.ndarray | float, np.ndarray | float]:
        """Wheel-flat offset [m] and its rate [m/s] at ``time_s``: added to the rail input."""
        if self._flat is None:
            return 0.0, 0.0
        rolled = np.full(WHEELSETS_PER_CAR, self._speed * time_s)
        return self._flat.offset_m(rolled), self._speed * self._flat.slope(rolled)

    def _model(self, step_size) -> VehicleModel:
        """The model for ``step_size`` [s] (equal to 12 digits: same model)."""
        if step_size == self._last_step and type(step_size) is float:
            return self._last_model
        if not isinstance(step_size, float) or not math.isfinite(step_size) or step_size <= 0:
            raise FmuUsageError(f"communication step size h = {step_size!r} s must be "
                                "positive and finite")
        key = float(f"{step_size:.12g}")
        model = self._models.get(key)
        if model is None:
            if len(self._models) >= MAX_CACHED_STEPS:
                self._models.clear()
            _, beta, gamma = self._config
            model = self._models[key] = VehicleModel(self._system, key, beta, gamma)
        self._last_step, self._last_model = step_size, model
        return model

    def _initialise(self) -> None:
        """Static equilibrium on the rail at the initial w inputs; static contact forces."""
        self._configure()
        self._check_inputs()
        model = self._model(DEFAULT_STEP_S)
        contact_w = self._w_in + self._wheel_offset(self._start_time)[0]
        state = model.static_state(contact_w)
        s = self._system
        if s.n_dof == 0:
            F = s.static_force_N.copy()
        else:
            F = s.contact_stiffness_N_m * (state.z[:, s.contact_dof] - contact_w)
        self._publish(state, F, self._start_time)
        self._state, self._time = state, self._start_time
        self._dirty = False

    def _refresh_initial_outputs(self) -> None:
        """Initialisation mode: outputs for the current parameters and inputs (NaN if invalid)."""
        try:
            self._initialise()
        except VehicleError:
            for array in (self._x, self._F, self._z, self._a):
                array.fill(math.nan)
            self._dirty = False

    def _advance(self, t: float, h: float) -> None:
        if self._mode != "step":
            raise FmuUsageError(f"doStep at t = {t!r} s is not allowed in mode {self._mode!r}")
        if not abs(t - self._time) <= TIME_TOLERANCE * max(1.0, abs(t)):
            raise FmuUsageError(f"doStep current time t = {t!r} s does not continue the "
                                f"FMU time {self._time!r} s")
        model = self._model(h)
        w, v = self._w_in, self._v_in  # the model keeps no reference to them
        if self._flat is not None:
            d, dd = self._wheel_offset(t + h)
            w, v = w + d, v + dd
        try:
            state, F = model.step(self._state, w, v, t + h)  # refuses non-finite w, v
        except VehicleInputError:
            self._check_inputs()  # name the FMI input
            raise
        self._publish(state, F, t + h)
        self._state, self._time = state, t + h

    def _check_inputs(self) -> None:
        """Refuse a non-finite input, naming the first one (w before v) and its value."""
        if math.isfinite(float(np.dot(self._inputs, self._inputs))):
            return
        for group, values in (("w", self._w_in), ("v", self._v_in)):
            bad = ~np.isfinite(values)
            if bad.any():
                i = int(np.argmax(bad))
                name = next(v.name for v in self.table if v.group == group and v.index == i)
                raise VehicleInputError(name, float(values[i]), "is not finite")

    def _publish(self, state: VehicleState, F, time_s: float) -> None:
        """Outputs at ``time_s`` [s]: contact forces F [N], positions x [m], z [m], a [m/s²]."""
        self._F[:] = F
        np.add(self._x0, self._speed * time_s, out=self._x)
        self._z_by_wheelset[...] = state.z
        self._a_by_wheelset[...] = state.zdd

    # -- FMU state ------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            return {  # the vehicle state and the parameter dict are immutable: shared
                "format": STATE_FORMAT, "load_model": self.load_model, "mode": self._mode,
                "failed": self._failed, "error": self._error, "params": self._par,
                "start_time": self._start_time, "time": self._time, "io": self._io.copy(),
                "vehicle": self._state}
        except Exception as exc:  # noqa: BLE001
            self._fail(f"fmi2GetFMUstate failed: {exc!r}")
            return {"invalid": f"fmi2GetFMUstate failed: {exc!r}"}

    def _set_fmu_state(self, state):
        try:
            problem = _state_problem(state, self.load_model)
            if problem:
                self._fail(f"fmi2SetFMUstate refused: {problem}")
                return
            self._mode, self._failed, self._error = state["mode"], state["failed"], state["error"]
            params = state["params"]  # the same dict on a rollback: no comparison needed
            reconfigure = self._config is None or (params is not self._par and params != self._par)
            self._par = params
            self._start_time, self._time = state["start_time"], state["time"]
            self._io[...] = state["io"]
            self._state = state["vehicle"]
            self._dirty = self._mode == "init"
            if self._mode == "step" and not self._failed and reconfigure:
                self._configure()  # a rollback keeps the parameters: nothing to rebuild
        except Exception as exc:  # noqa: BLE001
            self._fail(f"fmi2SetFMUstate failed: {exc!r}")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return _encode_state(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return _decode_state(data)


def _state_problem(state, load_model: str) -> str:
    if not isinstance(state, dict):
        return f"not an FMU state of this FMU ({type(state).__name__})"
    if "invalid" in state:
        return str(state["invalid"])
    if state.get("format") != STATE_FORMAT:
        return f"format {state.get('format')!r} is not {STATE_FORMAT!r}"
    if state.get("load_model") != load_model:
        return f"it is a state of load model {state.get('load_model')!r}, this FMU {load_model!r}"
    if not (state.get("vehicle") is None or isinstance(state["vehicle"], VehicleState)):
        return f"its vehicle state is a {type(state['vehicle']).__name__}"
    return ""


def _encode_state(state) -> bytes:
    """JSON, with float arrays as base64 of little-endian float64 (bit-exact)."""
    def default(obj):
        if isinstance(obj, VehicleState):
            return {"__vehicle_state__": obj.as_vector(), "shape": list(obj.z.shape)}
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
        if "__vehicle_state__" in obj:
            return VehicleState.from_vector(obj["__vehicle_state__"], obj["shape"])
        return obj
    try:
        return json.loads(bytes(data).decode("utf-8"), object_hook=hook)
    except Exception as exc:  # noqa: BLE001
        return {"invalid": f"fmi2DeSerializeFMUstate got no state of this FMU: {exc!r}"}

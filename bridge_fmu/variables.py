"""Interface table of Bridge.fmu: the single source of truth of its FMI variables.

``fmu.py`` registers exactly these variables (in this order, so that the value
reference is the position in the table) and ``build.py`` writes their units,
descriptions and start values into modelDescription.xml from the same table.

Sign convention: every vertical quantity (contact force, rail elevation,
deflection, velocity, acceleration) is **positive downward**.  Positions x are
measured along the track from the entry support [m].

Input semantics: an input set before ``fmi2DoStep(t, h)`` is the value at the
*end* of the step, t + h, as in Newmark's scheme, so that a converged implicit
coupling reproduces the monolithic solution.

Only relative imports are used: ``build.py`` bundles this package under a name
unique to the FMU.
"""
from __future__ import annotations

from .fmi_table import FmiVariable, check_units
from .parameters import DEFAULT_SUPPORT_TRANSITION_M, PRESETS

# SI base-unit exponents of every unit used below (FMI 2.0 <BaseUnit> attributes).
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "kg/m": {"kg": 1, "m": -1},
    "Hz": {"s": -1},
}

STATUS_NAME = "status.error"  # value reference 0 (the builder checks it)


DEFAULT_PRESET = "KO30"
# B-spline coefficients a given rail profile may have (0.5 m spacing over 20 m of approach
# and a span of up to 100 m).
PROFILE_COEFFICIENTS = 256
OFF_SPAN_X_M = -1.0  # start position of a contact port: on the approach, rigid ground
# FMI 2.0 has no arrays: a continuous span and its sensors are given through a fixed number
# of field, support and sensor slots, declared here when the FMU is built.
MAX_FIELDS = 8      # field[1..MAX_FIELDS].*, support[1..MAX_FIELDS + 1].*
MAX_SENSORS = 8     # sensor[1..MAX_SENSORS].x_m and the outputs sensor[k].w, .v, .a
SENSOR_QUANTITIES = (("w", "m", "Deflection"), ("v", "m/s", "Vertical velocity"),
                     ("a", "m/s2", "Vertical acceleration"))


# min/max/nominal of the parameters in modelDescription.xml: the ranges their descriptions
# state (a bound of 0 for "> 0": the FMU refuses the bound itself at initialisation).
PARAMETER_BOUNDS: dict[str, dict] = {
    "span_m": {"min": 0.0, "nominal": 30.0},
    "mass_per_m_kg_m": {"min": 0.0, "nominal": 3.0e3},
    "bending_stiffness_N_m2": {"min": 0.0, "nominal": 1.0e10},
    "damping_ratio": {"min": 0.0, "max": 1.0},
    "damping_frequency_hz": {"min": 0.0},
    "n_elements": {"min": 2},
    "support_stiffness_N_per_m": {"min": 0.0, "nominal": 1.0e10},
    "support_transition_m": {"min": 0.0},
    "sensor_x_m": {"min": 0.0},
    "newmark_beta": {"min": 0.0},
    "newmark_gamma": {"min": 0.5},
    "entry_step_ramp_m": {"min": 0.0},
    "rail_joint_x_m": {"min": 0.0},
    "rail_joint_length_m": {"min": 0.0},
    "track_irregularity_rms_m": {"min": 0.0},
    "track_profile_n": {"min": 0, "max": PROFILE_COEFFICIENTS},
    "track_profile_spacing_m": {"min": 0.0},
    "n_fields": {"min": 1, "max": MAX_FIELDS},
    "n_sensors": {"min": 0, "max": MAX_SENSORS},
    **{f"field[{i}].{q}": bound for i in range(1, MAX_FIELDS + 1) for q, bound in (
        ("length_m", {"min": 0.0, "nominal": 20.0}), ("EI_N_m2", {"min": 0.0, "nominal": 1.0e10}),
        ("mass_kg_m", {"min": 0.0, "nominal": 3.0e3}), ("n_elements", {"min": 2}))},
    **{f"support[{i}].stiffness_N_per_m": {"min": 0.0, "nominal": 1.0e10}
       for i in range(1, MAX_FIELDS + 2)},
    **{f"sensor[{k}].x_m": {"min": 0.0} for k in range(1, MAX_SENSORS + 1)},
}


def _parameters() -> list[FmiVariable]:
    p = PRESETS[DEFAULT_PRESET].parameters
    sensor = 0.25 * p.span_m

    def par(name, unit, start, description, kind="Real"):
        return FmiVariable.parameter(name, kind, unit, start, description, PARAMETER_BOUNDS)

    return [
        par("span_m", "m", p.span_m, "Distance between the two supports [m]."),
        par("mass_per_m_kg_m", "kg/m", p.mass_per_m_kg_m,
            "Mass per unit length of span and track [kg/m], > 0."),
        par("bending_stiffness_N_m2", "N.m2", p.bending_stiffness_N_m2,
            "Bending stiffness EI of the span [N.m2], > 0."),
        par("damping_ratio", "1", p.damping_ratio,
            "First-mode damping ratio xi1 [-] in [0, 1); stiffness-proportional damping "
            "C = b.K with b = xi1/(pi.f1)."),
        par("damping_frequency_hz", "Hz", p.damping_frequency_hz,
            "Frequency f1 at which damping_ratio was identified [Hz], > 0."),
        par("rayleigh_a_hz", "Hz", 0.0,
            "0 (with rayleigh_b_hz 0): stiffness-proportional damping. Both > 0 and "
            "distinct: Rayleigh damping C = alpha.M + beta.K with the modal ratio "
            "damping_ratio at rayleigh_a_hz and at rayleigh_b_hz [Hz] (damping_frequency_hz "
            "then unused)."),
        par("rayleigh_b_hz", "Hz", 0.0,
            "Second frequency of Rayleigh damping [Hz] (see rayleigh_a_hz); 0 = off."),
        par("n_elements", None, p.n_elements,
            "Number of Hermite beam elements over the span [-], integer >= 2.", "Integer"),
        par("rigid_supports", None, True,
            "true: simply supported span on rigid bearings; false: elastic bearings of "
            "stiffness support_stiffness_N_per_m.", "Boolean"),
        par("support_stiffness_N_per_m", "N/m", 1.0e10,
            "Vertical stiffness of each bearing [N/m], > 0; used only when "
            "rigid_supports is false."),
        par("support_transition_m", "m", DEFAULT_SUPPORT_TRANSITION_M,
            "Length of rail before the entry and after the exit bearing over which a wheel's "
            "load and the rail elevation it sees pass smoothly from rigid ground to the beam "
            "end (cubic smoothstep on the end deflection) [m], >= 0 (0: the whole load jumps "
            "onto the bearing at the support); checked always, in effect only when "
            "rigid_supports is false."),
        par("sensor_x_m", "m", sensor,
            "Position of the second sensor from the entry support [m], on the span "
            "(outputs sensor.*)."),
        par("newmark_beta", "1", 0.25,
            "Newmark beta [-] (0.25: average acceleration); unconditionally stable "
            "combinations only."),
        par("newmark_gamma", "1", 0.5, "Newmark gamma [-], >= 0.5."),
        # Track effects (rail profile r(x), positive downward = dip); zero amplitude = off.
        par("entry_step_height_m", "m", 0.0,
            "Entry-joint step of the rail level [m]: rail on the span minus rail on the "
            "approach, positive downward (> 0: the span's rail lies lower); 0 = no step."),
        par("entry_step_ramp_m", "m", 0.3,
            "Length over which the wheel rides across the entry step [m], > 0."),
        par("entry_step_x_m", "m", 0.0,
            "Position of the middle of the entry step's ramp from the entry support [m] "
            "(< 0: on the approach); the ramp runs from x - ramp/2 to x + ramp/2."),
        par("rail_joint_x_m", "m", 0.5 * p.span_m,
            "Position of a dipped rail joint from the entry support [m]."),
        par("rail_joint_depth_m", "m", 0.0,
            "Depth of the dipped rail joint [m], positive downward; 0 = no joint."),
        par("rail_joint_length_m", "m", 1.0, "Length of the dipped zone of the joint [m], > 0."),
        par("track_irregularity_rms_m", "m", 0.0,
            "Standard deviation of a seeded random vertical rail profile (ORE B176 PSD shape, "
            "wavelengths 1-25 m) over [x_start, x_end] [m]; 0 = no irregularity."),
        par("track_irregularity_seed", None, 0,
            "Seed of the random rail profile [-] (the same seed gives the same profile).",
            "Integer"),
        par("track_irregularity_x_start_m", "m", -15.0,
            "Start of the irregular stretch [m] (on the approach; tapered to zero over 2 m)."),
        par("track_irregularity_x_end_m", "m", p.span_m,
            "End of the irregular stretch [m] (usually the span's exit support)."),
        # A measured or identified rail profile: uniform cubic B-splines.
        par("track_profile_n", None, 0,
            f"Number of B-spline coefficients of a given rail profile, 0..{PROFILE_COEFFICIENTS} "
            "[-]; 0 = none. r(x) = sum_j c_j.B((x - x0)/dx - j), cardinal cubic B-splines.",
            "Integer"),
        par("track_profile_x0_m", "m", -20.0,
            "Centre of the first B-spline of the given rail profile [m] from the entry support."),
        par("track_profile_spacing_m", "m", 0.5,
            "Spacing dx of the B-splines of the given rail profile [m], > 0."),
    ] + [par(f"track_profile_coefficient[{k}]", "m", 0.0,
             f"Coefficient c_{k - 1} of the given rail profile [m], positive downward "
             "(used when k <= track_profile_n).")
         for k in range(1, PROFILE_COEFFICIENTS + 1)]


def bridge_variables(n_ports: int) -> tuple[FmiVariable, ...]:
    """The variables of a bridge FMU with ``n_ports`` contact ports, in value-reference order."""
    if isinstance(n_ports, bool) or not isinstance(n_ports, int) or n_ports < 1:
        raise ValueError(f"n_ports = {n_ports!r} must be a positive integer")
    out: list[FmiVariable] = [FmiVariable(
        STATUS_NAME, "Boolean", "local", "discrete",
        "true once this instance has failed (invalid parameters at initialisation, a "
        "non-finite input, a diverging step; the log names the variable and value): it is then "
        "in the FMI error state and every later doStep is refused until fmi2Reset or "
        "fmi2SetFMUstate of an earlier state.", group="status")]
    out += _parameters()
    out.append(FmiVariable(
        "n_contacts", "Integer", "parameter", "fixed",
        f"Number of contact ports in use, 0..{n_ports} (the ports this FMU was built with): "
        "the wheelsets on the track. A non-zero force on a port above it is an error (so a "
        "system that leaves this parameter at its start value 0 with loads on the ports is "
        "refused rather than run with other values); a larger value than the built ports "
        "is a port count mismatch and an error.", start=0, initial="exact", group="parameter",
        min=0, max=n_ports))
    for i in range(n_ports):
        k = i + 1
        out.append(FmiVariable(
            f"contact[{k}].x", "Real", "input", "continuous",
            f"Position of wheelset {k} along the track from the entry support [m] at the END "
            "of the coming step (t + h); off the span [0, span_m] the ground is rigid (on "
            "elastic bearings, beyond support_transition_m of a bearing).",
            "m", OFF_SPAN_X_M, group="x", index=i))
        out.append(FmiVariable(
            f"contact[{k}].F", "Real", "input", "continuous",
            f"Vertical contact force of wheelset {k} on the rail [N], positive pressing down, "
            "at the END of the coming step (t + h).", "N", 0.0, group="F", index=i))
    for i in range(n_ports):
        k = i + 1
        out.append(FmiVariable(
            f"contact[{k}].w", "Real", "output", "continuous",
            f"Rail elevation displacement under wheelset {k} [m], positive downward: beam "
            f"deflection at contact[{k}].x (zero off the span and its support transitions) at "
            "the current time.",
            "m", group="w", index=i))
        out.append(FmiVariable(
            f"contact[{k}].v", "Real", "output", "continuous",
            f"Time derivative of contact[{k}].w along the moving wheelset [m/s], positive "
            "downward; the contact speed is (x(t+h) - x(t))/h from successive x inputs.",
            "m/s", group="v", index=i))
    for prefix, where, group in (("midspan", "at mid-span", "midspan"),
                                 ("sensor", "at sensor_x_m", "sensor")):
        for j, (q, unit, what) in enumerate(SENSOR_QUANTITIES):
            out.append(FmiVariable(
                f"{prefix}.{q}", "Real", "output", "continuous",
                f"{what} of the span {where} [{unit}], positive downward.",
                unit, group=group, index=j))
    # appended last, so that the value references above stay those of earlier builds
    out += _field_parameters() + _sensor_parameters()
    for k in range(1, MAX_SENSORS + 1):
        for j, (q, unit, what) in enumerate(SENSOR_QUANTITIES):
            out.append(FmiVariable(
                f"sensor[{k}].{q}", "Real", "output", "continuous",
                f"{what} of the span at sensor[{k}].x_m [{unit}], positive downward; 0 "
                f"while sensor {k} is unused (k > n_sensors).",
                unit, group="sensors", index=j * MAX_SENSORS + (k - 1)))
    return check_units(out, UNITS)


def span_parameter_values(bridge) -> dict:
    """The FMU parameter values that give Bridge.fmu the span ``bridge`` (a
    :class:`~.parameters.BridgeParameters`): its geometry, stiffness, mass, damping,
    supports and sensors (not the integrator, the ports or the track effects).

    One field: the single-span parameters, exactly as before continuous spans existed;
    several fields: ``n_fields`` and the field[i].* / support[i].* slots.  With
    ``sensors_x_m``: ``n_sensors`` and sensor[k].x_m.  Raises BridgeParameterError for
    what the FMU cannot carry (more than MAX_FIELDS fields or MAX_SENSORS sensors).
    Rayleigh damping goes to rayleigh_a_hz / rayleigh_b_hz.
    """
    from .errors import BridgeParameterError
    b = bridge
    if b.n_fields == 1:
        if isinstance(b.support_stiffness_N_per_m, tuple):
            raise BridgeParameterError(
                "support_stiffness_N_per_m", list(b.support_stiffness_N_per_m),
                "differs between the two bearings of a single span: Bridge.fmu's single span "
                "has one support_stiffness_N_per_m (run it with the monolithic solver)")
        params = {"span_m": b.span_m, "mass_per_m_kg_m": b.mass_per_m_kg_m,
                  "bending_stiffness_N_m2": b.bending_stiffness_N_m2,
                  "damping_ratio": b.damping_ratio, "damping_frequency_hz": b.damping_frequency_hz,
                  "n_elements": int(b.n_elements), "rigid_supports": bool(b.rigid_supports)}
        if not b.rigid_supports:
            params["support_stiffness_N_per_m"] = b.support_stiffness_N_per_m
            params["support_transition_m"] = b.support_transition_m
    else:
        if b.n_fields > MAX_FIELDS:
            raise BridgeParameterError("spans_m", list(b.spans_m),
                                       f"has {b.n_fields} fields; Bridge.fmu carries at most "
                                       f"{MAX_FIELDS} (variables.MAX_FIELDS)")
        params = {"damping_ratio": b.damping_ratio,
                  "damping_frequency_hz": b.damping_frequency_hz, "n_fields": b.n_fields}
        for i, (length, ei, mass, n) in enumerate(zip(
                b.field_lengths_m, b.field_bending_stiffness_N_m2, b.field_mass_kg_m,
                b.field_n_elements), start=1):
            params.update({f"field[{i}].length_m": length, f"field[{i}].EI_N_m2": ei,
                           f"field[{i}].mass_kg_m": mass, f"field[{i}].n_elements": int(n)})
        for i, k in enumerate(b.support_stiffnesses_N_per_m, start=1):
            params[f"support[{i}].rigid"] = k == float("inf")
            if k != float("inf"):
                params[f"support[{i}].stiffness_N_per_m"] = k
        if not b.rigid_end_supports:
            params["support_transition_m"] = b.support_transition_m
    if getattr(b, "rayleigh_hz", None) is not None:
        params["rayleigh_a_hz"], params["rayleigh_b_hz"] = (float(f) for f in b.rayleigh_hz)
    params["sensor_x_m"] = b.sensor_position_m
    if b.sensors_x_m is not None:
        if len(b.sensors_x_m) > MAX_SENSORS:
            raise BridgeParameterError("sensors_x_m", list(b.sensors_x_m),
                                       f"has {len(b.sensors_x_m)} sensors; Bridge.fmu carries "
                                       f"at most {MAX_SENSORS} (variables.MAX_SENSORS)")
        params["n_sensors"] = len(b.sensors_x_m)
        params.update({f"sensor[{k}].x_m": x for k, x in enumerate(b.sensors_x_m, start=1)})
    return params


def sensor_output_names(n_sensors: int) -> list[str]:
    """The outputs sensor[k].w, .v, .a of sensors 1..``n_sensors``."""
    return [f"sensor[{k}].{q}" for k in range(1, n_sensors + 1) for q, _, _ in SENSOR_QUANTITIES]


def _field_parameters() -> list[FmiVariable]:
    """n_fields and the field[i].* / support[i].* slots of a continuous span."""
    p = PRESETS[DEFAULT_PRESET].parameters

    def par(name, unit, start, description, kind="Real"):
        return FmiVariable.parameter(name, kind, unit, start, description, PARAMETER_BOUNDS)

    out = [par("n_fields", None, 1,
               f"Number of fields of the span, 1..{MAX_FIELDS} [-]. 1: the simply supported "
               "span of span_m, mass_per_m_kg_m, bending_stiffness_N_m2, n_elements, "
               "rigid_supports and support_stiffness_N_per_m (field[i].* and support[i].* "
               "unused). >= 2: a beam continuous over the supports support[1..n_fields+1] "
               "with the fields field[1..n_fields] (entry first); those single-span "
               "parameters are then unused and span_m is ignored (the length is the sum of "
               "the field lengths; midspan.* read its middle, which may be an inner "
               "support).", "Integer")]
    for i in range(1, MAX_FIELDS + 1):
        used = f"used when n_fields >= 2 and {i} <= n_fields"
        out += [
            par(f"field[{i}].length_m", "m", 20.0, f"Length of field {i} [m], > 0; {used}."),
            par(f"field[{i}].EI_N_m2", "N.m2", p.bending_stiffness_N_m2,
                f"Bending stiffness EI of field {i} [N.m2], > 0; {used}."),
            par(f"field[{i}].mass_kg_m", "kg/m", p.mass_per_m_kg_m,
                f"Mass per unit length of field {i}, span and track [kg/m], > 0; {used}."),
            par(f"field[{i}].n_elements", None, 20,
                f"Number of Hermite beam elements over field {i} [-], integer >= 2; {used}.",
                "Integer")]
    for i in range(1, MAX_FIELDS + 2):
        where = "the entry support" if i == 1 else f"the support after field {i - 1}"
        used = f"used when n_fields >= 2 and {i} <= n_fields + 1"
        out += [
            par(f"support[{i}].rigid", None, True,
                f"true: {where} is rigid (no deflection there); false: elastic, of stiffness "
                f"support[{i}].stiffness_N_per_m; {used}.", "Boolean"),
            par(f"support[{i}].stiffness_N_per_m", "N/m", 1.0e10,
                f"Vertical stiffness of {where} [N/m], > 0; used when support[{i}].rigid is "
                f"false and n_fields >= 2 and {i} <= n_fields + 1.")]
    return out


def _sensor_parameters() -> list[FmiVariable]:
    """n_sensors and the sensor[k].x_m slots."""
    def par(name, unit, start, description, kind="Real"):
        return FmiVariable.parameter(name, kind, unit, start, description, PARAMETER_BOUNDS)

    out = [par("n_sensors", None, 0,
               f"Number of sensors in use, 0..{MAX_SENSORS} [-]: sensor[1..n_sensors] read "
               "the span (outputs sensor[k].w, .v, .a); the others output 0.", "Integer")]
    out += [par(f"sensor[{k}].x_m", "m", 0.0,
                f"Position of sensor {k} from the entry support [m], anywhere on the span "
                f"[0, span length]; used when {k} <= n_sensors.")
            for k in range(1, MAX_SENSORS + 1)]
    return out

"""Car data (SI units): the EN57 electric unit of the reference study.

Suspension and contact values are *derived* here from the car masses, the
identified car-body mode and Hertz theory; :data:`EN57_STUDY_TABLE` keeps the
study's printed values so that tests and reports can compare the two.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .errors import VehicleParameterError

GRAVITY_M_S2 = 9.81
WHEELS_PER_CAR = 8
WHEELSETS_PER_CAR = 4

# Identified car-body bounce mode of the EN57 (reference study).
EN57_BODY_MODE_HZ = 2.03
EN57_BODY_MODE_DAMPING = 0.0497
EN57_WHEEL_RADIUS_M = 0.47

# Geometry not given by the study (assumed, see README).
EN57_LENGTH_M = {"R": 21.55, "S": 21.87}
EN57_PIVOT_SPACING_M = 15.0
EN57_WHEELBASE_M = 2.5

# The study's Table 1 in its units: masses [t], stiffness [kN/m], damping [kN·s/m].
EN57_STUDY_TABLE = {
    "R": dict(M=34.00, M1=28.72, M2=5.28, Mp=4.96, k=690.74, k1=583.47,
              c=5.39, c1=4.55, kH=1.167e6),
    "S": dict(M=57.00, M1=50.12, M2=6.88, Mp=7.68, k=1158.00, k1=1018.22,
              c=9.03, c1=7.94, kH=1.382e6),
}


@dataclass(frozen=True)
class CarParameters:
    """One railway car, planar, four wheelsets on two bogies.

    Masses [kg]: ``body_mass_kg`` M (whole empty car), ``sprung_mass_kg`` M1,
    ``unsprung_mass_kg`` M2 (four wheelsets), ``passenger_mass_kg`` Mp
    (carried as sprung mass).  Per-wheel suspension: ``suspension_stiffness``
    k and ``suspension_damping`` c of the whole-car oscillator (single-mass
    model), ``primary_stiffness`` k1 and ``primary_damping`` c1 of the sprung
    mass (two-mass model) [N/m, N·s/m]; ``hertz_stiffness_N_per_m`` k_H,
    linearised per wheel.  Geometry [m]: length over couplers, bogie pivot
    spacing, bogie wheelbase; axles sit symmetrically about the car centre.
    """

    letter: str
    body_mass_kg: float
    sprung_mass_kg: float
    unsprung_mass_kg: float
    passenger_mass_kg: float
    suspension_stiffness_N_per_m: float
    suspension_damping_N_s_per_m: float
    primary_stiffness_N_per_m: float
    primary_damping_N_s_per_m: float
    hertz_stiffness_N_per_m: float
    wheel_radius_m: float
    length_m: float
    pivot_spacing_m: float = EN57_PIVOT_SPACING_M
    wheelbase_m: float = EN57_WHEELBASE_M

    def __post_init__(self):
        for f in fields(self):
            if f.name == "letter":
                continue
            value = getattr(self, f.name)
            allow_zero = f.name in ("passenger_mass_kg", "suspension_damping_N_s_per_m",
                                    "primary_damping_N_s_per_m", "unsprung_mass_kg")
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
            if not ok:
                need = "a non-negative" if allow_zero else "a positive"
                raise VehicleParameterError(f"car {self.letter} {f.name}", value,
                                            f"must be {need} finite number")
        if self.pivot_spacing_m + self.wheelbase_m > self.length_m:
            raise VehicleParameterError(
                f"car {self.letter} length_m", self.length_m,
                f"is shorter than pivot spacing + wheelbase "
                f"({self.pivot_spacing_m + self.wheelbase_m} m)")

    @property
    def total_mass_kg(self) -> float:
        """M + Mp [kg]: everything the car puts on the rails."""
        return self.body_mass_kg + self.passenger_mass_kg

    @property
    def axle_offsets_m(self) -> tuple[float, float, float, float]:
        """Axle positions behind the front coupler face [m], leading axle first."""
        a0 = 0.5 * (self.length_m - self.pivot_spacing_m - self.wheelbase_m)
        p, b = self.pivot_spacing_m, self.wheelbase_m
        return (a0, a0 + b, a0 + p, a0 + p + b)

    def with_payload(self, mass_kg: float) -> "CarParameters":
        """The car carrying ``mass_kg`` [kg] more (passengers, cargo; may be negative).

        The payload rides as sprung mass like the passengers; the linearised
        Hertz stiffness follows the static wheel load, k_H ∝ F^(1/3).
        """
        if not isinstance(mass_kg, (int, float)) or not math.isfinite(mass_kg):
            raise VehicleParameterError(f"car {self.letter} payload mass_kg", mass_kg,
                                        "must be a finite number")
        if mass_kg == 0.0:
            return self
        carried = self.passenger_mass_kg + mass_kg
        if carried < 0.0:
            raise VehicleParameterError(
                f"car {self.letter} payload mass_kg", mass_kg,
                f"leaves a negative carried mass ({carried:g} kg)")
        ratio = (self.body_mass_kg + carried) / self.total_mass_kg
        return replace(self, passenger_mass_kg=carried,
                       hertz_stiffness_N_per_m=self.hertz_stiffness_N_per_m * ratio ** (1 / 3))

    def with_overrides(self, **overrides) -> "CarParameters":
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise VehicleParameterError(unknown[0], overrides[unknown[0]],
                                        f"is not a car parameter (known: {sorted(known)})")
        return replace(self, **overrides)


def suspension_per_wheel(mass_kg: float, frequency_hz: float,
                         damping_ratio: float) -> tuple[float, float]:
    """Per-wheel stiffness [N/m] and damping [N·s/m] giving a mass a bounce mode.

    k = (2πf)²·M/8 and c = ξ·2·M·(2πf)/8: the mass rests on eight wheels.
    """
    omega = 2.0 * math.pi * frequency_hz
    return (omega**2 * mass_kg / WHEELS_PER_CAR,
            damping_ratio * 2.0 * mass_kg * omega / WHEELS_PER_CAR)


def hertz_flexibility_m_per_N23(wheel_radius_m: float) -> float:
    """G [m/N^(2/3)]: mean of the new-wheel and worn-wheel Hertz flexibilities."""
    new = 4.57 * wheel_radius_m ** -0.149 * 1e-8
    worn = 3.86 * wheel_radius_m ** -0.115 * 1e-8
    return 0.5 * (new + worn)


def linearised_hertz_stiffness(wheel_radius_m: float, wheel_load_N: float) -> float:
    """k_H = 1.5·F^(1/3)/G [N/m]: tangent of δ = G·F^(2/3) at the static wheel load."""
    return 1.5 * wheel_load_N ** (1.0 / 3.0) / hertz_flexibility_m_per_N23(wheel_radius_m)


def en57_car(letter: str) -> CarParameters:
    """An EN57 car, ``R`` (control car) or ``S`` (motor car), derived values."""
    key = str(letter).upper()
    if key not in EN57_STUDY_TABLE:
        raise VehicleParameterError("car letter", letter,
                                    f"is unknown (known: {sorted(EN57_STUDY_TABLE)})")
    t = EN57_STUDY_TABLE[key]
    body, sprung, unsprung, pax = (1e3 * t[k] for k in ("M", "M1", "M2", "Mp"))
    k, c = suspension_per_wheel(body, EN57_BODY_MODE_HZ, EN57_BODY_MODE_DAMPING)
    k1, c1 = suspension_per_wheel(sprung, EN57_BODY_MODE_HZ, EN57_BODY_MODE_DAMPING)
    wheel_load = (body + pax) * GRAVITY_M_S2 / WHEELS_PER_CAR
    return CarParameters(
        letter=key, body_mass_kg=body, sprung_mass_kg=sprung, unsprung_mass_kg=unsprung,
        passenger_mass_kg=pax, suspension_stiffness_N_per_m=k, suspension_damping_N_s_per_m=c,
        primary_stiffness_N_per_m=k1, primary_damping_N_s_per_m=c1,
        hertz_stiffness_N_per_m=linearised_hertz_stiffness(EN57_WHEEL_RADIUS_M, wheel_load),
        wheel_radius_m=EN57_WHEEL_RADIUS_M, length_m=EN57_LENGTH_M[key])

"""Trains as compositions of cars, and where their axles are.

Positions x [m] are measured along the track from the entry support of the
span; the train runs towards +x, so an axle at offset a behind the front
coupler of a car whose front is at p sits at x = p - a.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cars import CarParameters, en57_car
from .errors import VehicleParameterError


def parse_composition(composition: str, cars: dict[str, CarParameters] | None = None
                      ) -> tuple[CarParameters, ...]:
    """Cars of a composition string such as ``"RSSR"`` (first letter leading).

    ``cars`` maps letters to car data; by default the EN57 ``R`` and ``S`` cars.
    """
    if not isinstance(composition, str) or not composition:
        raise VehicleParameterError("composition", composition,
                                    "must be a non-empty string of car letters")
    table = cars if cars is not None else {}
    out = []
    for position, letter in enumerate(composition):
        if letter in table:
            out.append(table[letter])
        elif cars is None and letter.upper() in ("R", "S"):
            out.append(en57_car(letter))
        else:
            known = sorted(table) if cars is not None else ["R", "S"]
            raise VehicleParameterError(
                f"composition {composition!r} car {position + 1}", letter,
                f"is an unknown car letter (known: {known})")
    return tuple(out)


@dataclass(frozen=True)
class Train:
    """Cars coupled end to end; the first car leads."""

    cars: tuple[CarParameters, ...]

    @classmethod
    def from_composition(cls, composition: str, cars=None) -> "Train":
        return cls(parse_composition(composition, cars))

    @property
    def composition(self) -> str:
        return "".join(c.letter for c in self.cars)

    @property
    def length_m(self) -> float:
        return float(sum(c.length_m for c in self.cars))

    def car_front_offsets_m(self) -> np.ndarray:
        """Distance of each car's front coupler behind the train's front [m]."""
        lengths = np.array([c.length_m for c in self.cars])
        return np.concatenate([[0.0], np.cumsum(lengths)[:-1]])

    def axle_offsets_m(self) -> np.ndarray:
        """Every axle's distance behind the train's front coupler [m], leading first."""
        fronts = self.car_front_offsets_m()
        return np.concatenate([f + np.array(c.axle_offsets_m) for f, c in zip(fronts, self.cars)])

    def axle_base_m(self) -> float:
        """Distance from the first to the last axle [m]."""
        a = self.axle_offsets_m()
        return float(a[-1] - a[0])

    def forced_window_s(self, span_m: float, speed_m_s: float) -> float:
        """Duration from the first axle entering to the last axle leaving the span [s]."""
        return (span_m + self.axle_base_m()) / speed_m_s

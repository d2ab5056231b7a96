"""Wheel tread defects: an extra contact gap that travels with the wheelset.

A defect lowers the wheel centre by d(s) [m] (positive downward) when the
defective part of the tread is in contact; s [m] is the distance the wheelset
has rolled.  For the contact spring it acts like a rail dip under that
wheelset only, so the vehicle sees the rail input w + d and ẇ + ḋ.

A wheel profile is any object with ``offset_m(rolled_m)`` and
``slope(rolled_m)`` (dd/ds [-]) returning arrays of shape (n_wheelsets,)
for the rolled distances of every wheelset.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import VehicleParameterError


class NoWheelDefect:
    """Perfectly round wheels."""

    def offset_m(self, rolled_m):
        return np.zeros(np.shape(rolled_m))

    def slope(self, rolled_m):
        return np.zeros(np.shape(rolled_m))


class WheelFlat:
    """A flat of depth ``depth_m`` on wheelset ``wheelset`` (0-based), once per revolution.

    The flat's dip follows the usual versine shape over the flat length
    l = 2·√(2·R·d): d(s) = depth/2·(1 − cos(2π·σ/l)) for σ = (s − s0) mod 2πR
    within [0, l], zero elsewhere; s0 = ``first_contact_m`` is where the flat
    first meets the rail.
    """

    def __init__(self, depth_m: float, wheel_radius_m: float, wheelset: int,
                 n_wheelsets: int, first_contact_m: float = 0.0):
        for name, value in (("wheel_flat depth_m", depth_m), ("wheel radius_m", wheel_radius_m)):
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise VehicleParameterError(name, value, "must be a positive finite number")
        if depth_m >= wheel_radius_m:
            raise VehicleParameterError("wheel_flat depth_m", depth_m,
                                        f"must be smaller than the wheel radius {wheel_radius_m} m")
        if not 0 <= int(wheelset) < n_wheelsets:
            raise VehicleParameterError("wheel_flat wheelset", wheelset,
                                        f"must lie in [0, {n_wheelsets - 1}]")
        self.depth_m = float(depth_m)
        self.circumference_m = 2.0 * math.pi * wheel_radius_m
        self.length_m = 2.0 * math.sqrt(2.0 * wheel_radius_m * depth_m)
        self.mask = np.zeros(n_wheelsets)
        self.mask[int(wheelset)] = 1.0
        self.first_contact_m = float(first_contact_m)

    def _phase(self, rolled_m):
        sigma = np.mod(np.asarray(rolled_m, dtype=float) - self.first_contact_m,
                       self.circumference_m)
        return sigma, sigma <= self.length_m

    def offset_m(self, rolled_m):
        sigma, inside = self._phase(rolled_m)
        dip = 0.5 * self.depth_m * (1.0 - np.cos(2.0 * math.pi * sigma / self.length_m))
        return np.where(inside, dip, 0.0) * self.mask

    def slope(self, rolled_m):
        sigma, inside = self._phase(rolled_m)
        k = 2.0 * math.pi / self.length_m
        return np.where(inside, 0.5 * self.depth_m * k * np.sin(k * sigma), 0.0) * self.mask

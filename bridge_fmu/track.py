"""Rail profile r(x) over approach, span and exit.

The rail elevation seen by a wheel is the beam deflection (on the span; rigid
ground off it) plus r(x).  Like every vertical quantity of the project, r is
**positive downward**: r > 0 is a dip of the rail below its design level.
x is measured along the track from the entry support [m]; negative x is the
approach, x > span the exit.

A profile is any object with ``elevation_m(x)`` and ``slope(x)`` (dr/dx [-]),
both vectorised over x.  New track effects (entry step, dipped joint, random
irregularity) are new :class:`RailProfile` subclasses, summed with
:class:`CompositeProfile`; the beam never needs to change.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class RailProfile(ABC):
    """A vertical rail profile r(x) [m], positive downward."""

    @abstractmethod
    def elevation_m(self, x_m: np.ndarray) -> np.ndarray:
        """r(x) [m] at positions ``x_m`` [m]."""

    @abstractmethod
    def slope(self, x_m: np.ndarray) -> np.ndarray:
        """dr/dx [-] at positions ``x_m`` [m]."""

    def __add__(self, other: "RailProfile") -> "RailProfile":
        return CompositeProfile((self, other))


class FlatProfile(RailProfile):
    """The design profile: r(x) = 0 everywhere."""

    def elevation_m(self, x_m):
        return np.zeros(np.shape(x_m))

    def slope(self, x_m):
        return np.zeros(np.shape(x_m))


class CompositeProfile(RailProfile):
    """Sum of several profiles."""

    def __init__(self, parts):
        flat = []
        for part in parts:
            flat.extend(part.parts if isinstance(part, CompositeProfile) else [part])
        self.parts = tuple(p for p in flat if not isinstance(p, FlatProfile))

    def elevation_m(self, x_m):
        return sum((p.elevation_m(x_m) for p in self.parts), np.zeros(np.shape(x_m)))

    def slope(self, x_m):
        return sum((p.slope(x_m) for p in self.parts), np.zeros(np.shape(x_m)))

"""Exceptions of the vehicle models; each names the offending quantity and value."""
from __future__ import annotations


class VehicleError(Exception):
    """Base class of every error raised by the vehicle models."""


class VehicleParameterError(VehicleError, ValueError):
    """An invalid car, train or load-model parameter."""

    def __init__(self, name: str, value, problem: str):
        self.name, self.value, self.problem = name, value, problem
        super().__init__(f"vehicle parameter {name} = {value!r} {problem}")


class VehicleInputError(VehicleError, ValueError):
    """An invalid input to a time step (NaN rail displacement...)."""

    def __init__(self, name: str, value, problem: str):
        self.name, self.value, self.problem = name, value, problem
        super().__init__(f"vehicle input {name} = {value!r} {problem}")


class VehicleDivergedError(VehicleError, ArithmeticError):
    """The Newmark step produced a non-finite or exploding state."""

    def __init__(self, time_s: float, quantity: str, value: float):
        self.time_s, self.quantity, self.value = time_s, quantity, value
        super().__init__(f"vehicle step diverged at t = {time_s:.6g} s: {quantity} = {value!r}")

"""Exceptions of the span model; each names the offending quantity and value."""
from __future__ import annotations


class BridgeError(Exception):
    """Base class of every error raised by the span model."""


class BridgeParameterError(BridgeError, ValueError):
    """An invalid span, track or integrator parameter."""

    def __init__(self, name: str, value, problem: str):
        self.name, self.value, self.problem = name, value, problem
        super().__init__(f"bridge parameter {name} = {value!r} {problem}")


class BridgeInputError(BridgeError, ValueError):
    """An invalid input to a time step (NaN force, non-finite position...)."""

    def __init__(self, name: str, value, problem: str):
        self.name, self.value, self.problem = name, value, problem
        super().__init__(f"bridge input {name} = {value!r} {problem}")


class BridgeDivergedError(BridgeError, ArithmeticError):
    """The Newmark step produced a non-finite or exploding state."""

    def __init__(self, time_s: float, quantity: str, value: float):
        self.time_s, self.quantity, self.value = time_s, quantity, value
        super().__init__(f"bridge step diverged at t = {time_s:.6g} s: {quantity} = {value!r}")

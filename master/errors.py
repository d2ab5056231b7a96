"""Exception hierarchy of the master; every error names the thing and the value."""
from __future__ import annotations


class VbiError(Exception):
    """Base class of the master's errors."""


class ScenarioError(VbiError, ValueError):
    """A scenario (preset flags or TOML file) is malformed or invalid."""

    def __init__(self, where: str, value, problem: str):
        self.where, self.value, self.problem = where, value, problem
        super().__init__(f"scenario {where} = {value!r} {problem}")


class SimulationError(VbiError, RuntimeError):
    """A run stopped before its end; ``partial`` holds what was recorded up to then."""

    def __init__(self, message: str, partial=None):
        self.partial = partial
        super().__init__(message)

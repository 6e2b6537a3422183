"""Exceptions that flexrail raises for user mistakes and design failures.

Every message is one line that names the offending parameter (or matrix, or
file), its value and what is allowed; the CLI prints it and exits with status 2.
"""

from __future__ import annotations


class FlexrailError(Exception):
    """Base class of every error flexrail reports to a user without a traceback."""


class ParameterError(FlexrailError, ValueError):
    """A parameter is unknown, missing, of the wrong type or outside its allowed range."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"parameter '{name}' = {value!r}: {allowed}")


class ModelError(FlexrailError):
    """A generated model is missing, malformed or stale (hash does not match)."""


class DesignError(FlexrailError):
    """The LQG design failed (no stabilising Riccati solution, unobservable sensors, ...)."""


class OptionError(FlexrailError, ValueError):
    """A command or generator option (not a model parameter) has a value that is not allowed."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"option '{name}' = {value!r}: {allowed}")


class DerivationError(FlexrailError):
    """The symbolic derivation met a case it cannot handle (a structure, a degenerate mode)."""

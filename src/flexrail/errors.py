"""Exceptions that flexrail raises for user mistakes and design failures.

Every message is one line that names the offending parameter (or matrix, or
file), its value and what is allowed; the CLI prints it and exits with status 2.
"""

from __future__ import annotations


class FlexrailError(Exception):
    """Base class of every error flexrail reports to a user without a traceback."""


MISSING = object()
"""The ``value`` of a :class:`ParameterError` for a parameter that was not given at all."""
NO_VALUE = object()
"""The ``value`` of a :class:`ParameterError` for a name given without ``=VALUE``."""


class ParameterError(FlexrailError, ValueError):
    """A parameter is unknown, missing, of the wrong type or outside its allowed range."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        if value is MISSING:
            super().__init__(f"parameter '{name}' is missing: {allowed}")
        elif value is NO_VALUE:
            super().__init__(f"parameter '{name}' has no value: {allowed}")
        else:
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


class FileError(FlexrailError):
    """A file or folder cannot be read or written (missing, unreadable, not UTF-8, a
    folder where a file is expected, a read-only or full disk); the message names it."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def describe_os_error(exc: OSError) -> str:
    """An OS fault as one line naming its path: ``'d/r.json: Is a directory'``."""
    what = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return what
    where = exc.filename if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}"
    return f"{where}: {what}"

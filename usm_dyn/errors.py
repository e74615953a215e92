"""The usm-dyn exception family.

Every error the toolkit raises on bad input or a failed computation derives
from :class:`UsmError`, so callers can catch one type. Messages say what was
expected and what was received.
"""

from __future__ import annotations


class UsmError(Exception):
    """Root of every usm-dyn error."""


class ParameterError(UsmError, ValueError):
    """A parameter, gain or option is out of its valid range or malformed."""


class StateError(UsmError, ValueError):
    """A state or input vector has the wrong length, a non-finite entry, or a
    quaternion that is not of unit norm."""


class VariantError(UsmError, KeyError):
    """An unknown robot variant or scenario name."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ModelError(UsmError):
    """A URDF or parameter file is missing, unreadable, or inconsistent with
    the other (e.g. the URDF lacks a link the parameters name)."""


class ParameterFileError(ParameterError, ModelError):
    """A parameter file is missing, unreadable, incomplete or out of range; the
    message names the file, the table and the field."""


class InputCheckError(StateError):
    """A compiled call refused an input or an output: its type, size, a
    non-finite entry, a bound or the unit quaternion (the binding's checks)."""

    def __init__(self, function: str, name: str, reason: str):
        super().__init__(f"{function}: {name}: {reason}")
        self.function, self.name, self.reason = function, name, reason


class NonFiniteError(UsmError, FloatingPointError):
    """A simulation produced a non-finite value.

    Attributes:
        t: Simulation time [s] at which it was detected.
        term: Name of the term that went bad (e.g. ``"damping"``).
    """

    def __init__(self, message: str, t: float | None = None, term: str | None = None):
        super().__init__(message)
        self.t = t
        self.term = term


class ResultFileError(UsmError):
    """A saved run is missing, corrupt, or not a usm-dyn result file."""


class ViewerError(UsmError):
    """The meshcat viewer cannot start, or a browser cannot show the scene."""


class CodegenError(UsmError):
    """Generating, compiling or loading the compiled C backend failed (for
    example: no C compiler, a compiler error, or a stale library)."""


def at_time(t) -> str:
    """``"t = ... s: "`` for messages, or nothing when ``t`` is None."""
    return "" if t is None else f"t = {t:.6g} s: "


def require_finite(value, term: str, t=None):
    """Return ``value``, or raise :class:`NonFiniteError` naming ``term`` and the time."""
    import numpy as np

    if not np.all(np.isfinite(value)):
        raise NonFiniteError(f"{at_time(t)}{term} is not finite: {np.asarray(value).tolist()}", t, term)
    return value

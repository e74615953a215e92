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


class IntegrationError(UsmError):
    """The ODE solver failed or stopped: a non-finite state, too many steps, a solver error.

    Attributes:
        t: The last time [s] the solver reached, where known.
    """

    def __init__(self, message: str, t: float | None = None):
        super().__init__(message)
        self.t = t


class DivergedError(UsmError):
    """A closed loop left the states it can be evaluated at (it diverged).

    Attributes:
        t: Time [s] of the last accepted step before it failed.
        signal: The state entry furthest beyond its scale there (e.g. ``"zeta[3]"``).
    """

    def __init__(self, message: str, t: float | None = None, signal: str | None = None):
        super().__init__(message)
        self.t, self.signal = t, signal


class ResultFileError(UsmError):
    """A saved run is missing, corrupt, or not a usm-dyn result file."""


class ViewerError(UsmError):
    """The meshcat viewer cannot start, or a browser cannot show the scene."""


class EngineInterrupted(UsmError):
    """A sweep's engine went away (a Dask scheduler lost) before every sample
    came back: the finished rows are kept, ``--resume`` runs the rest.

    Attributes:
        unfinished: Samples that did not come back.
    """

    def __init__(self, message: str, unfinished: int = 0):
        super().__init__(message)
        self.unfinished = unfinished


class CodegenError(UsmError):
    """Generating, compiling or loading the compiled C backend failed (for
    example: no C compiler, a compiler error, or a stale library)."""


def at_time(t) -> str:
    """``"t = ... s: "`` for messages, or nothing when ``t`` is None."""
    return "" if t is None else f"t = {t:.6g} s: "


#: Longest summary of an array in a message [characters].
MAX_ARRAY_CHARS = 300


def summarize(values) -> str:
    """An array for a message, on one line and at most :data:`MAX_ARRAY_CHARS`
    characters: its values (elided in the middle when long), and the indices of
    its non-finite entries, which are what a reader looks for."""
    import numpy as np

    try:
        arr = np.asarray(values)
        if arr.dtype.kind not in "iufb":  # complex, strings, objects: as written, not cast
            raise TypeError
        arr = arr.astype(float)
    except (TypeError, ValueError):
        text = " ".join(repr(values).split())  # one line
        return text if len(text) <= MAX_ARRAY_CHARS else text[: MAX_ARRAY_CHARS - 3] + "..."
    text = np.array2string(arr.ravel(), precision=6, threshold=12, edgeitems=4, max_line_width=10**6, separator=", ")
    bad = np.flatnonzero(~np.isfinite(arr.ravel()))
    if bad.size and arr.size > 1:
        shown = ", ".join(str(i) for i in bad[:8]) + (", ..." if bad.size > 8 else "")
        text = f"{text} (shape {arr.shape}; non-finite at flat indices {shown})"
    return text if len(text) <= MAX_ARRAY_CHARS else text[: MAX_ARRAY_CHARS - 3] + "..."


def require_finite(value, term: str, t=None):
    """Return ``value``, or raise :class:`NonFiniteError` naming ``term`` and the time."""
    import numpy as np

    if not np.all(np.isfinite(value)):
        raise NonFiniteError(f"{at_time(t)}{term} is not finite: {summarize(value)}", t, term)
    return value

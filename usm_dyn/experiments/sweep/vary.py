"""The ``--vary`` grammar: what a sweep varies, and how its values are drawn.

``NAME=SPEC``, with ``SPEC`` one of::

    uniform:A:B        one draw from U[A, B]
    loguniform:A:B     one draw, uniform in log between A and B (0 < A < B)
    normal:MU:SIGMA    one draw from N(MU, SIGMA^2)
    randint:A:B        one integer draw in [A, B], both included
    choice:V1,V2,...   one of the values, each as likely
    grid:V1,V2,...     every value in turn (every grid is crossed with the others)
    linspace:A:B:N     a grid of N values evenly spaced from A to B
    scale:SPEC         the base value times one factor drawn by SPEC

The base value of ``scale:`` is the fixed option when one is given, else the
scenario's default (theta: spec §3; a gain: the thesis's). A vector without
``scale:`` draws each component on its own (``current=normal:0:0.1`` draws
the three components of the current). Examples::

    theta=scale:uniform:0.5:2      every drag coefficient times one factor in [0.5, 2]
    current=normal:0:0.1           each current component from N(0, 0.1^2) [m/s]
    run_seed=randint:0:999999      the run's seed (sensor noise, model-error draws)
    model_error=grid:0,0.1,0.3     spec §10's e
    controller=grid:aidc,nrac
    gain.K_D=scale:loguniform:0.2:2
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.experiments.options import OPTIONS


class VaryError(ParameterError):
    """A ``--vary`` that cannot be read or does not apply."""


# ---------------------------------------------------------------- distributions
class Distribution(ABC):
    """Where the values of one varied parameter come from."""

    #: True: a seeded draw per sample; False: a grid, every value in turn.
    random: bool = True

    @abstractmethod
    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` values drawn from ``rng``."""

    def values(self) -> list:
        """A grid's values (random distributions have none)."""
        raise VaryError(f"{self} is a random draw, not a grid")

    #: The value kinds it can give: "float", "int", "str", "bool".
    kinds: tuple[str, ...] = ("float",)


@dataclass(frozen=True)
class Uniform(Distribution):
    low: float
    high: float

    def __post_init__(self):
        if not self.low < self.high:
            raise VaryError(f"uniform:A:B needs A < B, got {self.low:g} and {self.high:g}")

    def draw(self, rng, size):
        return rng.uniform(self.low, self.high, size)


@dataclass(frozen=True)
class LogUniform(Distribution):
    low: float
    high: float

    def __post_init__(self):
        if not 0 < self.low < self.high:
            raise VaryError(f"loguniform:A:B needs 0 < A < B, got {self.low:g} and {self.high:g}")

    def draw(self, rng, size):
        return np.exp(rng.uniform(math.log(self.low), math.log(self.high), size))


@dataclass(frozen=True)
class Normal(Distribution):
    mean: float
    std: float

    def __post_init__(self):
        if not self.std >= 0:
            raise VaryError(f"normal:MU:SIGMA needs SIGMA >= 0, got {self.std:g}")

    def draw(self, rng, size):
        return rng.normal(self.mean, self.std, size)


@dataclass(frozen=True)
class RandInt(Distribution):
    low: int
    high: int
    kinds = ("int", "float")

    def __post_init__(self):
        if not self.low <= self.high:
            raise VaryError(f"randint:A:B needs A <= B, got {self.low} and {self.high}")

    def draw(self, rng, size):
        return rng.integers(self.low, self.high, size, endpoint=True)


@dataclass(frozen=True)
class Choice(Distribution):
    options: tuple
    kinds = ("float", "int", "str", "bool")

    def draw(self, rng, size):
        picks = rng.integers(0, len(self.options), size)
        return np.array([self.options[i] for i in picks], dtype=object)


@dataclass(frozen=True)
class Grid(Distribution):
    points: tuple
    random = False
    kinds = ("float", "int", "str", "bool")

    def draw(self, rng, size):  # a grid is not drawn: its point comes from the sample's index
        raise VaryError("a grid is not drawn")

    def values(self) -> list:
        return list(self.points)


# ---------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Parameter:
    """A parameter a sweep can vary.

    Attributes:
        name: Its ``--vary`` name.
        option: The :class:`~usm_dyn.experiments.options.RunOptions` field it sets.
        kind: ``float``, ``int``, ``str``, ``bool`` or ``vector``.
        columns: Component names of a vector (its table columns are ``name_<component>``).
        unit: Unit of its values, for the summary.
    """

    name: str
    option: str
    kind: str
    columns: tuple[str, ...] = ()
    unit: str = ""


#: Every parameter ``--vary`` knows, besides the gains (``gain.FIELD``): the
#: options that declare a ``vary`` name (:data:`usm_dyn.experiments.options.OPTIONS`).
PARAMETERS: dict[str, Parameter] = {
    option.vary: Parameter(
        option.vary, name, "bool" if option.kind == "toggle" else option.kind, option.vary_columns, option.unit
    )
    for name, option in OPTIONS.items()
    if option.vary is not None
}

#: Most samples a sweep may have (grid points times draws), and most points of one linspace.
MAX_SAMPLES = 1_000_000

#: Prefix of a varied gain: ``gain.K_D``, ``gain.lambda_``.
GAIN_PREFIX = "gain."

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")
_BOOLS = {"true": True, "on": True, "yes": True, "1": True, "false": False, "off": False, "no": False, "0": False}


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise VaryError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise VaryError(f"{what}: expected a finite number, got {text!r}")
    return value


def _integer(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise VaryError(f"{what}: expected an integer, got {text!r}") from None


def _value(text: str, kind: str, what: str):
    if kind == "str":
        if not text:
            raise VaryError(f"{what}: empty value")
        return text
    if kind == "bool":
        if text.lower() not in _BOOLS:
            raise VaryError(f"{what}: expected true or false, got {text!r}")
        return _BOOLS[text.lower()]
    if kind == "int":
        return _integer(text, what)
    return _number(text, what)


def _made(what: str, cls, *args) -> Distribution:
    try:
        return cls(*args)
    except VaryError as exc:
        raise VaryError(f"{what}: {exc}") from None


def parse_distribution(text: str, kind: str, what: str) -> Distribution:
    """A distribution of the grammar above for values of ``kind``."""
    head, _, rest = text.partition(":")
    args = rest.split(":") if rest else []

    def need(n, form):
        if len(args) != n:
            raise VaryError(f"{what}: expected {form}, got {text!r}")

    value_kind = "float" if kind == "vector" else kind
    if head in ("grid", "choice"):
        need(1, f"{head}:V1,V2,...")
        values = tuple(_value(v.strip(), value_kind, what) for v in args[0].split(","))
        if len(set(values)) != len(values):
            raise VaryError(f"{what}: the values of {head} repeat: {args[0]!r}")
        dist = Grid(values) if head == "grid" else Choice(values)
    elif head == "linspace":
        need(3, "linspace:A:B:N")
        count = _integer(args[2], what)
        if not 2 <= count <= MAX_SAMPLES:
            raise VaryError(f"{what}: linspace needs 2 <= N <= {MAX_SAMPLES} points, got {count}")
        dist = Grid(tuple(np.linspace(_number(args[0], what), _number(args[1], what), count).tolist()))
    elif head in ("uniform", "loguniform", "normal"):
        need(2, f"{head}:{'MU:SIGMA' if head == 'normal' else 'A:B'}")
        a, b = (_number(v, what) for v in args)
        dist = _made(what, {"uniform": Uniform, "loguniform": LogUniform, "normal": Normal}[head], a, b)
    elif head == "randint":
        need(2, "randint:A:B")
        dist = _made(what, RandInt, _integer(args[0], what), _integer(args[1], what))
    else:
        raise VaryError(
            f"{what}: unknown distribution {head!r}; expected uniform, loguniform, normal, randint, "
            "choice, grid, linspace or scale:..."
        )
    if value_kind not in dist.kinds:
        raise VaryError(
            f"{what}: {head} gives numbers, and {what.split('=')[0]} takes {value_kind} values; "
            "use grid:... or choice:..."
        )
    if value_kind == "int" and head == "linspace":
        raise VaryError(f"{what}: takes integers; use grid:... or randint:A:B")
    return dist


@dataclass(frozen=True)
class Vary:
    """One ``--vary NAME=SPEC``.

    Attributes:
        name: The parameter (:data:`PARAMETERS`, or ``gain.FIELD``).
        dist: Its distribution.
        scale: The draw is a factor on the base value, not the value.
        text: As written.
    """

    name: str
    dist: Distribution
    scale: bool
    text: str

    @property
    def random(self) -> bool:
        """Whether the values are drawn at random (not a grid)."""
        return self.dist.random

    @property
    def is_gain(self) -> bool:
        """Whether it varies a controller gain (``gain.NAME``)."""
        return self.name.startswith(GAIN_PREFIX)

    @property
    def parameter(self) -> Parameter | None:
        """The run option it varies (:data:`PARAMETERS`), or None for a gain."""
        return PARAMETERS.get(self.name)

    def columns(self, size: int = 1) -> list[str]:
        """Table columns of its drawn values (a factor: ``<name>_scale``)."""
        base = self.name.replace(".", "_")
        if self.scale:
            return [base + "_scale"]
        p = self.parameter
        if p is not None and p.kind == "vector":
            return [f"{base}_{c}" for c in p.columns]
        return [base] if size == 1 else [f"{base}_{i}" for i in range(size)]

    def size(self) -> int:
        """Values drawn per sample: a vector's components, else one."""
        p = self.parameter
        return len(p.columns) if (p is not None and p.kind == "vector" and not self.scale) else 1


def parse_vary(text: str) -> Vary:
    """Read one ``--vary NAME=SPEC`` (grammar: module docstring).

    Raises:
        VaryError: a bad name, distribution or value, with what was expected.
    """
    name, eq, spec = str(text).partition("=")
    name, spec = name.strip(), spec.strip()
    if not eq or not name or not spec:
        raise VaryError(f"--vary {text!r}: expected NAME=SPEC, e.g. theta=scale:uniform:0.5:2")
    if not _NAME.match(name):
        raise VaryError(f"--vary {text!r}: bad name {name!r}")
    what = f"--vary {text}"
    if name.startswith(GAIN_PREFIX):
        field = name[len(GAIN_PREFIX) :]
        if not field.isidentifier():
            raise VaryError(f"{what}: expected gain.FIELD, a field of the controller's gains (e.g. gain.K_D)")
        kind = "float"
    elif name in PARAMETERS:
        kind = PARAMETERS[name].kind
    else:
        import difflib

        close = difflib.get_close_matches(name, list(PARAMETERS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise VaryError(f"{what}: unknown parameter {name!r}{hint}; expected one of {list(PARAMETERS)} or gain.FIELD")
    scale = spec.startswith("scale:")
    if scale:
        if kind not in ("vector", "float"):
            raise VaryError(f"{what}: scale applies to numbers, and {name} takes {kind} values")
        spec = spec[len("scale:") :]
        kind = "float"
    elif kind == "vector" and spec.split(":")[0] in ("grid", "choice", "linspace"):
        raise VaryError(
            f"{what}: {name} is a vector; a grid or a choice scales it (scale:grid:...), or each "
            "component is drawn (e.g. normal:MU:SIGMA)"
        )
    return Vary(name, parse_distribution(spec, kind, what), scale, str(text))


def resolve(vary: Vary, drawn, base: Any) -> Any:
    """The option value of a drawn ``vary``: the draw, or ``base`` times it.

    Args:
        drawn: The drawn value (one factor, or a vector's components).
        base: The base value of a scaled parameter (number, vector or matrix).
    """
    if not vary.scale:
        if vary.size() > 1:
            return tuple(float(v) for v in drawn)
        return drawn
    if base is None:
        raise VaryError(f"--vary {vary.text}: {vary.name} has no base value to scale; give it as an option")
    arr = np.asarray(base, dtype=float)
    if not np.any(arr):
        raise VaryError(
            f"--vary {vary.text}: the base value of {vary.name} is zero, and a factor keeps it zero; "
            f"draw it instead (e.g. {vary.name}=normal:0:0.1)"
        )
    scaled = float(drawn) * arr
    return float(scaled) if scaled.ndim == 0 else (tuple(scaled.tolist()) if scaled.ndim == 1 else scaled.tolist())

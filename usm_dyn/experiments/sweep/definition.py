"""A sweep's definition, and its samples drawn up front from one seed.

The samples of a definition are a function of the definition alone: the
same seed gives the same parameters in the same order, whatever engine then
runs them. A sample's identity (``sample_id``) is a hash of its full
parameter set: the scenario and every option of its run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.experiments.options import OPTIONS, RunOptions
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.experiments.runs import check_run, metric_names
from usm_dyn.experiments.sweep.vary import (
    MAX_SAMPLES,
    Choice,
    Grid,
    LogUniform,
    Normal,
    RandInt,
    Uniform,
    Vary,
    VaryError,
    parse_vary,
    resolve,
)

#: Characters of the SHA-256 kept as a sample's id (64 bits).
ID_LENGTH = 16


@dataclass(frozen=True)
class Sample:
    """One run of a sweep.

    Attributes:
        index: Its place in draw order (0, 1, ...).
        sample_id: Hash of ``scenario`` and ``options``.
        scenario: The scenario it runs.
        options: Its :class:`~usm_dyn.experiments.options.RunOptions`, as JSON-ready values.
        columns: The varied values by table column (a factor for ``scale:``),
            or a named run's labels.
        name: The stem of its files (``runs/<name>.npz``): a named run's
            name, else ``<index>-<sample_id>``.
    """

    index: int
    sample_id: str
    scenario: str
    options: dict
    columns: dict
    name: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", f"{self.index:06d}-{self.sample_id}")

    def run_options(self) -> RunOptions:
        """The sample's options as the run takes them."""
        return RunOptions.from_mapping(self.options)


def canonical(options: dict) -> dict:
    """The options that differ from their defaults, as JSON values: what identifies a run.
    An option added later, at its default, leaves it unchanged (an old sweep still resumes)."""
    values = RunOptions.from_mapping(options).to_dict()
    defaults = RunOptions().to_dict()
    return {k: v for k, v in values.items() if v != defaults[k]}


def sample_id(scenario: str, options: dict) -> str:
    """The hash of a full parameter set: the scenario and the :func:`canonical` options (JSON, SHA-256)."""
    text = json.dumps({"scenario": scenario, "options": canonical(options)}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:ID_LENGTH]


@dataclass(frozen=True)
class SweepDefinition:
    """What a sweep runs.

    Attributes:
        scenario: ``thesis-motion`` or ``thesis-valve`` (the scenarios with a
            summary table).
        fixed: The options every sample shares (``usm simulate``'s).
        vary: What varies (:func:`~usm_dyn.experiments.sweep.vary.parse_vary`; strings are parsed).
        samples: Random draws per grid point; needed with a random ``vary``,
            and none without one (the grid alone gives the samples).
        seed: Seed of the draws.
    """

    scenario: str
    fixed: RunOptions = field(default_factory=RunOptions)
    vary: tuple[Vary, ...] = ()
    samples: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.fixed, dict):
            object.__setattr__(self, "fixed", RunOptions.from_mapping(self.fixed))
        if not isinstance(self.fixed, RunOptions):
            raise ParameterError(f"fixed: expected RunOptions or a mapping, got {type(self.fixed).__name__}")
        vary = tuple(parse_vary(v) if isinstance(v, str) else v for v in self.vary)
        if not all(isinstance(v, Vary) for v in vary):
            raise ParameterError("vary: expected Vary objects or NAME=SPEC strings")
        object.__setattr__(self, "vary", vary)
        metric_names(self.scenario)  # a scenario without a summary table cannot be swept
        names = [v.name for v in vary]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise VaryError(f"--vary: {repeated} varied twice")
        for v in vary:
            if not v.is_gain and getattr(self.fixed, v.parameter.option) not in (None, False) and not v.scale:
                raise VaryError(f"--vary {v.text}: {v.name} is also fixed; give it one way")
        gains = [v for v in vary if v.is_gain]
        if gains:
            if self.scenario not in OPTIONS["gains"].scenarios:
                raise VaryError(f"--vary {gains[0].text}: gains vary in {', '.join(OPTIONS['gains'].scenarios)} only")
            if "controller" in names:
                raise VaryError("--vary: gains need one controller; the controller cannot vary with them")
            if self.fixed.gains:
                raise VaryError("--vary gain.*: the fixed options already replace gains")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError(f"seed: expected an integer >= 0, got {self.seed!r}")
        random = any(v.random for v in vary)
        if random and self.samples is None:
            raise VaryError("--samples: needed with a random --vary (the number of draws)")
        if self.samples is not None:
            if not isinstance(self.samples, (int, np.integer)) or isinstance(self.samples, bool) or self.samples < 1:
                raise ParameterError(f"--samples: expected an integer >= 1, got {self.samples!r}")
            if not random and self.samples != 1:
                raise VaryError(
                    f"--samples {self.samples}: applies to random draws; with grids alone the grid "
                    f"gives the samples ({self.grid_size()})"
                )
        if not vary:
            raise VaryError("--vary: nothing varies; a sweep needs at least one --vary")
        size = self.size()
        if size > MAX_SAMPLES:
            raise VaryError(
                f"the sweep has {size} samples ({self.grid_size()} grid points x {self.samples or 1} "
                f"draws); at most {MAX_SAMPLES}"
            )
        for v in vary:
            _check_support(v)

    def grid_size(self) -> int:
        """The number of grid points (exact: Python integers, no overflow)."""
        return math.prod(len(v.dist.values()) for v in self.vary if not v.random)

    def size(self) -> int:
        """The number of samples: grid points times draws."""
        return self.grid_size() * (self.samples or 1)

    def to_dict(self) -> dict:
        """The definition as JSON (``sweep.json``): what ``--resume`` must match."""
        return {
            "scenario": self.scenario,
            "fixed": self.fixed.to_dict(),
            "vary": [v.text for v in self.vary],
            "samples": self.samples,
            "seed": int(self.seed),
        }

    def _bases(self) -> dict[str, Any]:
        """The base values of the scaled parameters: the fixed option, else the default."""
        bases = {}
        for v in self.vary:
            if not v.scale:
                continue
            if v.is_gain:
                bases[v.name] = getattr(self._gains(), v.name.split(".", 1)[1])
            elif v.name == "theta":
                import usm_dyn

                fixed = self.fixed.theta
                bases[v.name] = fixed if fixed is not None else usm_dyn.load(get_scenario(self.scenario).variant).theta
            elif v.name == "current":  # still water, unless fixed
                bases[v.name] = self.fixed.current or (0.0, 0.0, 0.0)
            else:
                bases[v.name] = getattr(self.fixed, v.parameter.option)
        return bases

    def _controller(self) -> str:
        return self.fixed.controller or get_scenario(self.scenario).default_controller

    def _gains(self):
        """The gains the varied ``gain.FIELD`` replace fields of (the fixed options' set, ``--gains``)."""
        return get_scenario(self.scenario).default_gains(self._controller(), self.fixed)

    def _check_gain_names(self) -> None:
        names = [v.name.split(".", 1)[1] for v in self.vary if v.is_gain]
        if names:
            gains = self._gains()
            fields = [f.name for f in dataclasses.fields(gains)]
            unknown = [n for n in names if n not in fields]
            if unknown:
                raise VaryError(
                    f"--vary gain.{unknown[0]}: no such gain of {self._controller()}; expected one of {fields}"
                )

    def draw(self) -> list[Sample]:
        """Every sample in draw order: grid point ``i // samples``, draw ``i % samples``.

        Raises:
            UsmError: a sample whose options do not apply to the scenario
                (before anything runs).
        """
        rng = np.random.default_rng(int(self.seed))
        grids = [v for v in self.vary if not v.random]
        randoms = [v for v in self.vary if v.random]
        self._check_gain_names()
        bases = self._bases()
        base_options = self.fixed.to_dict()
        out = []
        points = list(itertools.product(*(v.dist.values() for v in grids))) or [()]
        for point in points:
            for _ in range(self.samples or 1):
                drawn = dict(zip((v.name for v in grids), point))
                for v in randoms:
                    value = v.dist.draw(rng, v.size())
                    drawn[v.name] = value if v.size() > 1 else value[0]
                options, columns = dict(base_options), {}
                for v in self.vary:
                    value = _plain(drawn[v.name])
                    resolved = resolve(v, value, bases.get(v.name))
                    if v.is_gain:
                        options["gains"] = {**(options["gains"] or {}), v.name.split(".", 1)[1]: resolved}
                    else:
                        options[v.parameter.option] = list(resolved) if isinstance(resolved, tuple) else resolved
                    values = value if isinstance(value, (list, tuple)) else [value]
                    columns.update(zip(v.columns(len(values)), values))
                opts = RunOptions.from_mapping(options)
                check_run(self.scenario, opts)
                clean = opts.to_dict()
                out.append(Sample(len(out), sample_id(self.scenario, clean), self.scenario, clean, columns))
        return out


#: A normal draw's support, for the bounds check: its mean plus or minus this many standard deviations.
NORMAL_SIGMAS = 6.0


def _check_support(v: Vary) -> None:
    """Refuse, before anything is drawn, a varied value that its option's declaration refuses:
    every point of a grid or choice, the ends of a uniform or randint, a normal's mean +-
    :data:`NORMAL_SIGMAS` standard deviations (a scaled parameter's factor is checked in its samples)."""
    if v.is_gain or v.scale:
        return
    name = v.parameter.option
    option = OPTIONS[name]
    d = v.dist
    if isinstance(d, (Grid, Choice)):
        values = list(d.values()) if isinstance(d, Grid) else list(d.options)
    elif isinstance(d, (Uniform, LogUniform, RandInt)):
        values = [d.low, d.high]
    elif isinstance(d, Normal):
        values = [d.mean - NORMAL_SIGMAS * d.std, d.mean + NORMAL_SIGMAS * d.std]
    else:
        return
    for value in values:
        probe = [value] * len(v.parameter.columns) if option.kind == "vector" else value
        try:
            option.check_value(name, probe if option.kind != "toggle" else bool(value))
        except ParameterError as exc:
            raise VaryError(f"--vary {v.text}: {exc}") from None


def _plain(value):
    """numpy scalars and arrays as Python numbers and lists (JSON, hashing, parquet)."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class NamedRun:
    """One run of a :class:`Batch`.

    Attributes:
        name: Its name, the stem of its files (letters, digits, ``-``, ``_``, ``.``).
        scenario: The scenario it runs.
        options: Its options.
        labels: How the batch's tables name it (columns of its row, e.g. ``case``).
    """

    name: str
    scenario: str
    options: RunOptions = field(default_factory=RunOptions)
    labels: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        import re

        if not isinstance(self.name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", self.name):
            raise ParameterError(f"run name: expected letters, digits, '-', '_' or '.', got {self.name!r}")
        if not isinstance(self.options, RunOptions):
            raise ParameterError(f"run {self.name}: options: expected RunOptions, got {type(self.options).__name__}")


@dataclass(frozen=True)
class Batch:
    """Named runs of one scenario, as a sweep runs them: a report's cases, a study's runs.

    Attributes:
        title: What the batch is (``sweep.json`` stores it).
        runs: The runs, in order (distinct names).
    """

    title: str
    runs: tuple[NamedRun, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "runs", tuple(self.runs))
        names = [r.name for r in self.runs]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ParameterError(f"batch {self.title!r}: runs named twice: {repeated}")
        scenarios = {r.scenario for r in self.runs}
        if len(scenarios) != 1:
            raise ParameterError(f"batch {self.title!r}: expected the runs of one scenario, got {sorted(scenarios)}")
        metric_names(self.scenario)  # a scenario without a summary table cannot be run as a batch

    @property
    def scenario(self) -> str:
        """The scenario every run of the batch belongs to."""
        return self.runs[0].scenario

    def size(self) -> int:
        """Number of runs."""
        return len(self.runs)

    def to_dict(self) -> dict:
        """The batch as JSON (``sweep.json``): what ``--resume`` must match."""
        return {
            "batch": self.title,
            "scenario": self.scenario,
            "runs": [{"name": r.name, "options": r.options.to_dict(), "labels": r.labels} for r in self.runs],
        }

    def draw(self) -> list[Sample]:
        """Its samples, in order; each run's options are checked against its scenario first."""
        out = []
        for run in self.runs:
            check_run(run.scenario, run.options)
            options = run.options.to_dict()
            out.append(
                Sample(len(out), sample_id(run.scenario, options), run.scenario, options, dict(run.labels), run.name)
            )
        return out

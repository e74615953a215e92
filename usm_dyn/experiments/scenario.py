"""A named scenario as an object: what it runs, what it accepts, how it is measured and drawn.

Every behaviour that depends on which scenario runs is a method of its
:class:`Scenario` subclass (``passive``, ``thesis-motion``, ``thesis-valve``;
:mod:`usm_dyn.experiments.registry`), so that the command line, the one
run path (:mod:`usm_dyn.experiments.runs`) and the sweeps never branch on a
scenario's name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

import numpy as np

from usm_dyn.errors import UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.plant.model import UsmModel
from usm_dyn.simulation.result import SimulationResult


class Scenario(ABC):
    """A named run (spec §5-6, and the passive robot).

    Attributes:
        name: Command-line name.
        summary: One line for ``usm scenarios``.
        variant: Robot variant.
        t_final: Default duration [s].
        dt_out: Default output spacing [s].
        controllers: The controllers it accepts (empty: none, a passive run).
        default_controller: The one run when none is named.
    """

    name: ClassVar[str]
    summary: ClassVar[str]
    variant: ClassVar[str]
    t_final: ClassVar[float]
    dt_out: ClassVar[float]
    controllers: ClassVar[tuple[str, ...]] = ()
    default_controller: ClassVar[str | None] = None

    @abstractmethod
    def initial_state(self, usm: UsmModel) -> np.ndarray:
        """The initial plant state ``x0`` of the scenario on ``usm`` (spec §1 layout)."""

    def check(self, options: RunOptions) -> str | None:
        """Check, before anything runs, that every option applies to this
        scenario and its controller (the options' own declarations,
        :meth:`~usm_dyn.experiments.options.RunOptions.check_for`, then
        :meth:`check_own`).

        Returns:
            The controller's name (None without one).

        Raises:
            UsmError: an unknown controller, or an option that does not apply.
        """
        if not isinstance(options, RunOptions):
            raise UsmError(f"options: expected RunOptions, got {type(options).__name__}")
        controller = None
        if self.controllers:
            controller = options.controller or self.default_controller
            if controller not in self.controllers:
                raise UsmError(
                    f"unknown controller {controller!r} for {self.name}; expected one of {list(self.controllers)}"
                )
        options.check_for(self.name, controller)
        self.check_own(options, controller)
        if options.control_rate is not None:
            from usm_dyn.controllers.loop.closed_loop import control_samples

            control_samples(self.duration(options), options.control_rate)
        return controller

    def check_own(self, options: RunOptions, controller: str | None) -> None:
        """The scenario's own rules beyond the options' declarations (default none)."""

    @abstractmethod
    def run(self, options: RunOptions, *, progress: bool = False, observers: tuple = ()) -> SimulationResult:
        """Run the scenario with ``options`` (checked by :meth:`check` first).

        Args:
            options: The run's options.
            progress: Show a progress bar on a terminal.
            observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).
        """

    def duration(self, options: RunOptions) -> float:
        """The run's duration [s]: ``options.t_final``, else the scenario's."""
        return self.t_final if options.t_final is None else options.t_final

    def tag(self, options: RunOptions) -> str:
        """The stem of the run's files (``aidc``, ``ic_stuck``; the scenario's name without a controller)."""
        return options.controller or self.default_controller or self.name

    def title(self, options: RunOptions) -> str:
        """What ran, in words (``thesis-motion with aidc``)."""
        controller = options.controller or self.default_controller
        return self.name if controller is None else f"{self.name} with {controller}"

    #: The one-row summary's dataclass (None: the scenario has none, and cannot be swept).
    metrics_type: ClassVar[type | None] = None

    def metrics(self, label: str, result: SimulationResult):
        """The one-row summary of a run (a :attr:`metrics_type`), labelled ``label``."""
        raise UsmError(f"scenario {self.name!r} has no summary metrics")

    def metric_names(self) -> list[str]:
        """The columns of :meth:`metrics`'s row, without its label."""
        import dataclasses

        if self.metrics_type is None:
            raise UsmError(f"scenario {self.name!r} has no summary metrics; it cannot be swept")
        return [f.name for f in dataclasses.fields(self.metrics_type) if f.name != "label"]

    #: The metrics a sweep's summary and figures show (all are in its table).
    main_metrics: ClassVar[tuple[str, ...]] = ()

    @abstractmethod
    def plot(self, options: RunOptions, result: SimulationResult, out_dir: Path) -> tuple[list[Path], str]:
        """Write the run's figures (and summary tables) into ``out_dir``.

        Returns:
            The paths written, and the summary as markdown ("" without one).
        """

    def default_gains(self, controller: str, options=None):
        """The gains dataclass that ``gains`` (and a sweep's ``gain.FIELD``) replace fields of, for a
        run with ``options`` (a :class:`~usm_dyn.experiments.options.RunOptions`; its ``--gains``)."""
        raise UsmError(f"scenario {self.name!r} takes no gains")

    def surroundings(self) -> list[dict] | None:
        """What the viewer draws around the robot (the contact's description; None: nothing)."""
        return None


class ClosedLoopScenario(Scenario):
    """A scenario with a controller: what its runs share (the solver's choice, the
    actuation, the model error, the summary and figures of a closed-loop run)."""

    dt_out = 0.05

    @staticmethod
    def actuation(options: RunOptions):
        """The run's :class:`~usm_dyn.controllers.loop.actuation.Actuation` (spec §9)."""
        from usm_dyn.controllers.loop.actuation import Actuation

        return Actuation(
            options.actuators or "ideal", options.allocation or "pinv", options.control_rate, options.delay_samples or 0
        )

    @staticmethod
    def model_error(options: RunOptions):
        """Spec §10's :class:`~usm_dyn.plant.model_error.ModelMismatch` of the run, or None."""
        from usm_dyn.plant.model_error import ModelMismatch

        return None if options.model_error is None else ModelMismatch(options.model_error, options.seed or 0)

    def solver_options(self, options: RunOptions) -> dict:
        """The integrator options the scenario's function takes from ``options``."""
        return dict(
            method=options.method,
            rtol=options.rtol,
            atol=options.atol,
            max_step=options.solver_max_step(),
            dt_out=self.dt_out if options.dt_out is None else options.dt_out,
            backend=options.backend,
            current=options.current,
            actuation=self.actuation(options),
            model_error=self.model_error(options),
        )

    def metrics(self, label: str, result: SimulationResult):
        return self.metrics_function(label, result)

    def plot(self, options: RunOptions, result: SimulationResult, out_dir: Path) -> tuple[list[Path], str]:
        tag = self.tag(options)
        row = self.metrics(tag, result)
        return self.figures(result, out_dir, tag) + self.write_tables([row], out_dir, f"{tag}_summary"), self.markdown(
            [row]
        )


def run_closed_loop(
    loop,
    x0,
    t_final: float,
    solver,
    *,
    method=None,
    rtol=None,
    atol=None,
    dt_out: float = 0.05,
    max_step: float = np.inf,
    fixed_step=None,
    progress: bool = False,
    observers: tuple = (),
):
    """Run ``loop`` from ``x0`` with the controller's default integrator ``solver``
    (:class:`~usm_dyn.controllers.base.SolverChoice`) where the caller gives none.

    A given ``method``, ``rtol`` or ``atol`` replaces the defaults as a whole
    (no ``atol_velocity``, no default fixed step); on a compiled loop the
    default method is the solver's ``compiled_method`` (CVODES), and on the
    compiled sampled loop RK23 at its :attr:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop.sampled_fixed_step`.
    """
    explicit = method is not None or rtol is not None or atol is not None
    default_method = solver.compiled_method if loop.compiled and solver.compiled_method else solver.method
    if loop.sampled_compiled and not explicit and fixed_step is None:
        # The compiled sampled loop: the whole run in C, the plant at its fixed step (ClosedLoop.sampled_fixed_step).
        default_method, fixed_step = "RK23", loop.sampled_fixed_step
    return loop.run(
        x0,
        t_final,
        method=default_method if method is None else method,
        rtol=solver.rtol if rtol is None else rtol,
        atol=solver.atol if atol is None else atol,
        dt_out=dt_out,
        max_step=max_step,
        fixed_step=fixed_step if (fixed_step is not None or explicit) else solver.fixed_step,
        atol_velocity=None if explicit else solver.atol_velocity,
        progress=progress,
        observers=observers,
    )

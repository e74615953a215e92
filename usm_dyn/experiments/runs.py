"""The one run path: a named scenario run from its options, and its one-row summary.

``usm simulate``, ``usm sweep`` (each sample), the reports and the studies
all run through :func:`run_scenario`, so a sample of a sweep is exactly the
``usm simulate`` run with the same options.
"""

from __future__ import annotations

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.simulation.result import SimulationResult


def check_run(scenario: str, options: RunOptions | None = None):
    """Check that every option applies to the scenario, before anything runs.

    Returns:
        ``(scenario, controller)``: the :class:`~usm_dyn.experiments.scenario.Scenario`
        and the controller's name (None without one).

    Raises:
        UsmError: an unknown scenario or controller, or an option that does not apply.
    """
    sc = get_scenario(scenario)
    return sc, sc.check(RunOptions() if options is None else options)


def run_scenario(
    scenario: str, options: RunOptions | None = None, *, progress: bool = False, observers: tuple = ()
) -> SimulationResult:
    """Run a named scenario (``usm scenarios``) with ``options``, as ``usm simulate`` does.

    Args:
        scenario: A name of :data:`~usm_dyn.experiments.registry.SCENARIOS`.
        options: The run's options (default: the scenario's defaults).
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).

    Raises:
        UsmError: an option that does not apply to the scenario (:func:`check_run`), or a bad value.
    """
    sc, _ = check_run(scenario, options)
    return sc.run(RunOptions() if options is None else options, progress=progress, observers=observers)


def summary_metrics(scenario: str, label: str, result: SimulationResult):
    """The one-row summary of a run that ``usm simulate --plot`` writes as ``<tag>_summary.csv``
    (:meth:`~usm_dyn.experiments.scenario.Scenario.metrics`).

    Raises:
        UsmError: a scenario without a summary table (``passive``).
    """
    return get_scenario(scenario).metrics(label, result)


def metric_names(scenario: str) -> list[str]:
    """The columns of :func:`summary_metrics`'s row, without its label."""
    return get_scenario(scenario).metric_names()

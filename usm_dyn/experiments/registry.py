"""The scenarios by name (``usm scenarios``): the one registry that the command line, the run path and the sweeps read.

**Adding a scenario**: write its module (a
:class:`~usm_dyn.experiments.scenario.Scenario` subclass: its initial state,
its run from :class:`~usm_dyn.experiments.options.RunOptions`, its metrics
and figures), add it to :data:`SCENARIOS` below, and name it in the
``scenarios`` of the options it takes (:mod:`usm_dyn.experiments.options`).
"""

from __future__ import annotations

from usm_dyn.errors import VariantError
from usm_dyn.experiments.passive import Passive
from usm_dyn.experiments.scenario import Scenario
from usm_dyn.experiments.thesis_motion import ThesisMotion
from usm_dyn.experiments.thesis_valve import ThesisValve

#: Every scenario by its command-line name.
SCENARIOS: dict[str, Scenario] = {s.name: s for s in (Passive(), ThesisMotion(), ThesisValve())}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``, or a :class:`~usm_dyn.errors.VariantError` listing them."""
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        raise VariantError(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}") from None


def sweepable() -> list[str]:
    """The scenarios with a summary table (those a sweep can run)."""
    return [name for name, sc in SCENARIOS.items() if sc.metrics_type is not None]

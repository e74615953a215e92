"""A switch that depends on the state (a grip that opens), which the integrator locates.

The plant's parts declare their switches as :class:`StateEvent` s (a contact term's
``events``, :mod:`usm_dyn.plant.grasp`); :func:`usm_dyn.simulation.integrators.integrate`
locates them on its solver's dense output and restarts there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class StateEvent:
    """A switch that depends on the state: the zero crossing of ``function(t, z)``,
    located by the integrator on the solver's dense output (as ``solve_ivp``'s events).

    Attributes:
        function: ``g(t, z) -> float``; the event is where it changes sign.
        direction: ``+1`` a rising crossing only, ``-1`` a falling one, ``0`` either.
        action: Called at the crossing, ``action(t, z) -> (z_new, breakpoints)``:
            the state the integration restarts from (a reset, or ``z``) and
            further breakpoints [s] it adds (a timer), or ``()``.
        name: What the event is (in the errors).
    """

    function: Callable
    direction: int
    action: Callable
    name: str = "event"

"""A switch that depends on the state (a grip that opens), which the integrator locates.

The plant's parts and the controllers declare their switches as :class:`StateEvent` s (a
contact term's ``events``, :mod:`usm_dyn.plant.grasp`; an outer loop's supervisor,
:mod:`usm_dyn.controllers.interaction.supervisor`);
:func:`usm_dyn.simulation.integrators.integrate` locates them on its solver's dense output
and restarts there. What a switch latches is a history of ``(t, *values)`` in the run's
state (:func:`latched_at`), so that the loop's inputs change only where the integration restarts.
"""

from __future__ import annotations

import bisect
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


def latched_at(switches, t: float, default: tuple) -> tuple:
    """The values of the last switch ``(t_k, *values)`` at or before ``t`` [s] (a switch's
    own time belongs to it; ``default`` before the first). A run keeps the whole history,
    not the last switch, so that its signals, recorded after it, see each output time's values."""
    k = bisect.bisect_right([s[0] for s in switches], t) - 1
    return default if k < 0 else tuple(switches[k][1:])


def held_condition(
    t: float, state: dict, key: str, margin: Callable, margin_now: float, duration: float, elapsed: Callable, name: str
) -> tuple[StateEvent, ...]:
    """The events of a condition that must hold for ``duration`` [s] before it acts
    (a re-grasp, a supervisor's resumption): ``margin(t, z) < 0`` where it holds.

    ``state[key]`` is the time the condition started to hold (None: it does not). One
    event starts or stops that timer where the margin crosses zero; a second, the timer
    running out, calls ``elapsed(t, z) -> (z_new, breakpoints)`` and clears it.

    Args:
        t: Where the events are armed [s].
        state: The run's state that keeps the timer.
        key: The timer's key in ``state``.
        margin: ``g(t, z)``, negative where the condition holds.
        margin_now: ``g`` at ``t`` (a condition that already holds starts the timer at ``t``).
        duration: How long it must hold [s].
        elapsed: The action once it has held for ``duration``.
        name: What the condition is (in the events' names).
    """
    if state.get(key) is None and margin_now < 0:
        state[key] = float(t)

    def toggle(t, z):
        state[key] = float(t) if state.get(key) is None else None
        return z, ()

    out = [StateEvent(margin, 0, toggle, f"{name} starts or breaks")]
    since = state.get(key)
    if since is not None:

        def act(t, z):
            state[key] = None
            return elapsed(t, z)

        out.append(StateEvent(lambda t, z: t - (since + duration), +1, act, f"{name} has held {duration:g} s"))
    return tuple(out)

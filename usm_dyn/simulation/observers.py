"""Watching a run while it integrates: observers of the solver's accepted steps.

An observer (the progress bar, the live meshcat view) is called after every
step the solver accepts, never on the trial states of its stages, rejected
steps or Jacobian probes, so what it shows is the solution. (CVODES, which
steps in C, calls it at the output times instead, chunk by chunk:
:mod:`usm_dyn.simulation.native`.) It first says
whether it wants this step (:meth:`RunObserver.due`, e.g. to draw at most 25
frames per second of wall time); the signals of a step (``u_T``, ...) are
computed only if a due observer reads them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Callable, Iterable, Iterator

import numpy as np

from usm_dyn.errors import ParameterError


class RunObserver(ABC):
    """Sees a run's accepted steps."""

    def due(self, t: float) -> bool:
        """Whether :meth:`update` wants the step that ends at ``t`` [s] (default: every step)."""
        return True

    @abstractmethod
    def update(self, t: float, x: np.ndarray, signals: Mapping[str, np.ndarray]) -> None:
        """One accepted step.

        Args:
            t: Time at the end of the step [s].
            x: Plant state there (spec §1), unit quaternion.
            signals: The run's signals at ``t`` (at least ``u_T`` [N] and
                ``u_J`` [N m]), computed on first access.
        """

    def close(self) -> None:
        """The run has ended (or failed)."""


class LazySignals(Mapping):
    """A mapping that calls ``compute()`` on first access and keeps the result."""

    def __init__(self, compute: Callable[[], Mapping[str, np.ndarray]]):
        self._compute = compute
        self._values: Mapping[str, np.ndarray] | None = None

    def _get(self) -> Mapping[str, np.ndarray]:
        if self._values is None:
            self._values = self._compute()
        return self._values

    def __getitem__(self, key: str) -> np.ndarray:
        return self._get()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def step_callback(
    observers: Iterable[RunObserver | None],
    state_of: Callable[[np.ndarray], np.ndarray],
    signals_of: Callable[[float, np.ndarray], Mapping[str, np.ndarray]],
) -> Callable[[float, np.ndarray], None] | None:
    """The ``on_step(t, z)`` of :func:`usm_dyn.simulation.integrators.integrate` that feeds ``observers``.

    Args:
        observers: Observers (``None`` entries are skipped).
        state_of: Plant state from the integrated vector ``z``.
        signals_of: ``signals_of(t, z)``, the signals at one instant.

    Returns:
        The callback, or ``None`` when there is no observer.
    """
    chosen = [o for o in observers if o is not None]
    if not chosen:
        return None

    def on_step(t: float, z: np.ndarray) -> None:
        due = [o for o in chosen if o.due(t)]
        if due:
            x = state_of(z)
            signals = LazySignals(lambda: signals_of(t, z))
            for observer in due:
                observer.update(t, x, signals)

    return on_step


def check_observers(observers) -> tuple:
    """``observers`` as a tuple of :class:`~usm_dyn.simulation.observers.RunObserver`, or a ParameterError."""
    try:
        observers = tuple(observers)
    except TypeError:
        raise ParameterError(f"observers: expected a sequence of RunObserver, got {observers!r}") from None
    for obs in observers:
        if not isinstance(obs, RunObserver):
            raise ParameterError(f"observers: expected RunObserver instances, got {obs!r}")
    return observers

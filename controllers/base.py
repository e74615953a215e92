"""The controller family: one abstract base, shared context and output.

A controller maps the :class:`ControlContext` (state, desired state, tracking
errors) and its own internal state ``xc`` to a desired generalized force
``tau`` and ``xc_dot``; the closed loop integrates ``xc`` with the plant and
allocates ``tau`` to thrusters and joints (thesis figure 3.4).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.tracking import TrackingErrors
from usm_dyn.model import UsmModel


@dataclass(frozen=True, eq=False)
class ControlContext:
    """What every controller sees at one instant.

    Attributes:
        t: Time [s].
        x: Plant state.
        x_d: Desired state ``[eta1_d, p_d, q_d, zeta_d]`` (thesis 4.1.1).
        zeta_d_dot: Time derivative of ``zeta_d``.
        errors: Tracking errors with their derivatives.
    """

    t: float
    x: np.ndarray
    x_d: np.ndarray
    zeta_d_dot: np.ndarray
    errors: TrackingErrors


@dataclass(frozen=True, eq=False)
class ControlOutput:
    """Attributes:
    tau: Desired generalized force, the bracket of thesis (4.7)-(4.72) before
        ``B_tot^+`` [N, N m].
    xc_dot: Derivative of the controller's internal state.
    s: The controller's error variable or sliding surface.
    signals: Further named values to record (time is prepended).
    """

    tau: np.ndarray
    xc_dot: np.ndarray
    s: np.ndarray
    signals: dict = field(default_factory=dict)


class Controller(ABC):
    """A dynamic motion controller (thesis ch. 4).

    Args:
        usm: The model the controller knows. Only the terms its design
            assumes known are used (e.g. AIDC never calls ``damping``).
        gains: The controller's frozen gains dataclass.
    """

    #: Command-line name.
    name: ClassVar[str]
    #: Human-readable name.
    label: ClassVar[str]

    def __init__(self, usm: UsmModel, gains):
        self.usm = usm
        self.gains = gains
        gains.check_for(usm.nv)

    @property
    def n_states(self) -> int:
        return self.initial_state().size

    def initial_state(self) -> np.ndarray:
        """Initial internal state (adaptive estimates, integrators)."""
        return np.zeros(0)

    @abstractmethod
    def control(self, ctx: ControlContext, xc: np.ndarray) -> ControlOutput:
        """Desired generalized force and internal-state derivative."""

    def describe(self) -> dict:
        """JSON-ready gains for result metadata."""
        out = {}
        for key, value in vars(self.gains).items():
            out[key] = value.describe() if hasattr(value, "describe") else None if value is None \
                else np.asarray(value).tolist()
        return {"name": self.name, "label": self.label, "gains": out}

"""A water current that changes at known times: spec §12's gust, the plant's current in between.

The plant's current (spec §1: a constant water velocity in the inertial frame,
met by the drag only) is a parameter of its model. :class:`CurrentGust` adds a
second one for a time window: the closed loop restarts its integration at the
window's edges and evaluates the plant there with the gust's current
(:meth:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop.plant_at`); the
controller's model does not know it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import positive_number

#: Spec §12's gust: 0.6 m/s along inertial -x [m/s], from 40 s to 46 s.
SPEC_GUST = ((-0.6, 0.0, 0.0), 40.0, 46.0)


@dataclass(frozen=True)
class CurrentGust:
    """A change of the water velocity for ``[t_start, t_end)``, added to the plant's current.

    Attributes:
        velocity: The gust's water velocity, inertial frame [m/s] (3).
        t_start: When it starts [s].
        t_end: When it stops [s] (after ``t_start``).
    """

    velocity: tuple[float, float, float] = SPEC_GUST[0]
    t_start: float = SPEC_GUST[1]
    t_end: float = SPEC_GUST[2]

    def __post_init__(self) -> None:
        v = np.asarray(self.velocity, dtype=float).reshape(-1)
        if v.size != 3 or not np.all(np.isfinite(v)):
            raise ParameterError(f"gust velocity: expected 3 finite components [m/s], got {self.velocity!r}")
        object.__setattr__(self, "velocity", tuple(v.tolist()))
        object.__setattr__(self, "t_start", positive_number("gust t_start [s]", self.t_start, allow_zero=True))
        object.__setattr__(self, "t_end", positive_number("gust t_end [s]", self.t_end))
        if self.t_end <= self.t_start:
            raise ParameterError(f"gust: expected t_end > t_start, got {self.t_start:g} s to {self.t_end:g} s")

    def active(self, t: float) -> bool:
        """Whether the gust blows at ``t`` [s] (its start belongs to it, its end does not)."""
        return self.t_start <= t < self.t_end

    def current(self, base, t: float) -> np.ndarray:
        """The water velocity at ``t`` [s]: ``base`` [m/s], plus the gust's while it blows."""
        base = np.asarray(base, dtype=float)
        return base + np.asarray(self.velocity) if self.active(t) else base

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Where the current jumps [s]: the integration restarts there."""
        return (self.t_start, self.t_end)

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {"velocity": list(self.velocity), "t_start": self.t_start, "t_end": self.t_end}

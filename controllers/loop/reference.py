"""Reference trajectory generation (thesis 3.4.1).

A step or ramp reference ``r(t)`` is smoothed by the mass-damper-spring filter of
thesis (3.1), ``M_d eta_ddot + D_d eta_dot + G_d eta = G_d r``. The filter's
state ``(eta_ee_d, eta_ee_d_dot)`` is integrated with the plant; its
acceleration is algebraic in that state, so the IK derivative is exact.

A realistic run may limit the filter's acceleration (spec §11: a reference
the thrusters can follow): ``eta_ddot`` is clipped componentwise to
``+-acceleration_limit`` (:data:`THRUSTER_FOLLOWABLE`), which slows the start of
a step and leaves its end (where the acceleration is small) as the thesis's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.gains import positive_definite
from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY, Ops

#: The acceleration limit of spec §11's thruster-followable reference, ``[linear (3) m/s^2, angular (3)
#: rad/s^2]``: thesis-motion's ideal runs (thesis gains) then ask no thruster for more than the T200's
#: limits, forward or reverse (AIDC 29.8 N against 54.0 N without it, NRAC -30.1 N against -52.8 N;
#: ``docs/embedded-rate.md``).
THRUSTER_FOLLOWABLE = (0.07, 0.07, 0.07, 0.03, 0.03, 0.03)


@dataclass(frozen=True, eq=False)
class ReferenceFilterGains:
    """Gains of thesis (3.1), each 6x6 positive definite (scalar = multiple of I).

    Attributes:
        M_d: Mass [s^2]. Spec §4: ``4 I``.
        D_d: Damping [s]. Spec §4: ``3 I``.
        G_d: Stiffness [-]. Spec §4: ``0.5 I``.
        acceleration_limit: Largest ``|eta_ddot|`` per component [m/s^2 (3), rad/s^2 (3)];
            thesis: none (inf).
    """

    M_d: np.ndarray = 4.0
    D_d: np.ndarray = 3.0
    G_d: np.ndarray = 0.5
    acceleration_limit: tuple[float, ...] = (np.inf,) * 6

    def __post_init__(self) -> None:
        for name in ("M_d", "D_d", "G_d"):
            object.__setattr__(self, name, positive_definite(name, getattr(self, name), 6))
        limit = np.asarray(self.acceleration_limit, dtype=float).reshape(-1)
        if limit.size != 6 or np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise ParameterError(
                f"reference acceleration_limit: expected 6 values > 0 (inf: none), got {self.acceleration_limit!r}"
            )
        object.__setattr__(self, "acceleration_limit", tuple(limit.tolist()))

    @property
    def limited(self) -> bool:
        """Whether any component's acceleration is limited."""
        return bool(np.isfinite(self.acceleration_limit).any())


def filter_acceleration(A_f, B_f, eta, eta_dot, r, a_max, ops: Ops = NUMPY):
    """``eta_ddot = A_f (r - eta) - B_f eta_dot`` of thesis (3.1), ``A_f = M_d^-1 G_d``,
    ``B_f = M_d^-1 D_d``, clipped to ``+-a_max`` (the module docstring) [m/s^2, rad/s^2]."""
    a = A_f @ (r - eta) - B_f @ eta_dot
    return ops.fmin(ops.fmax(a, -a_max), a_max)


class ReferenceFilter:
    """The filter of thesis (3.1) on the 6 end-effector pose coordinates."""

    n_states = 12

    def __init__(self, gains: ReferenceFilterGains | None = None):
        self.gains = gains or ReferenceFilterGains()
        self._M_inv = np.linalg.inv(self.gains.M_d)

    def acceleration(self, eta: np.ndarray, eta_dot: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``eta_ddot = M_d^-1 (G_d (r - eta) - D_d eta_dot)`` [m/s^2, rad/s^2], limited
        (:func:`filter_acceleration`)."""
        g = self.gains
        return filter_acceleration(
            self._M_inv @ g.G_d, self._M_inv @ g.D_d, eta, eta_dot, r, np.array(g.acceleration_limit)
        )


def _check_poses(reference, what: str) -> None:
    """Validate and freeze the ``after`` and ``before`` poses of a reference."""
    for name in ("after", "before"):
        v = np.asarray(getattr(reference, name), dtype=float).reshape(-1)
        if v.size != 6 or not np.all(np.isfinite(v)):
            raise ParameterError(f"{what} {name}: expected 6 finite numbers, got {getattr(reference, name)!r}")
        object.__setattr__(reference, name, tuple(v.tolist()))


@dataclass(frozen=True, eq=False)
class StepReference:
    """``r(t) = before`` for ``t < t_step``, else ``after`` (spec §5).

    Attributes:
        after: Pose ``[x, y, z, phi, theta, psi]`` after the step [m, rad].
        t_step: Step time [s].
        before: Pose before the step (default zeros).
    """

    after: tuple[float, ...]
    t_step: float = 10.0
    before: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        _check_poses(self, "step reference")
        if not np.isfinite(self.t_step) or self.t_step < 0:
            raise ParameterError(f"step reference t_step: expected a time >= 0, got {self.t_step!r}")

    #: r is constant between breakpoints (a compiled loop may then be stepped natively).
    piecewise_constant: ClassVar[bool] = True

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.after if t >= self.t_step else self.before)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times where r jumps; the integrator restarts there."""
        return (self.t_step,)

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {"type": "step", "before": list(self.before), "after": list(self.after), "t_step": self.t_step}


@dataclass(frozen=True, eq=False)
class RampReference:
    """``r(t)`` moves linearly from ``before`` at ``t_start`` to ``after`` at
    ``t_end`` and holds (spec §6: roll 0 -> pi/4 over 10-70 s).

    Attributes:
        after: Pose at and after ``t_end`` [m, rad].
        t_start: Start of the ramp [s].
        t_end: End of the ramp [s], > ``t_start``.
        before: Pose up to ``t_start`` (default zeros).
    """

    after: tuple[float, ...]
    t_start: float
    t_end: float
    before: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        _check_poses(self, "ramp reference")
        if not (np.isfinite(self.t_start) and np.isfinite(self.t_end) and 0 <= self.t_start < self.t_end):
            raise ParameterError(
                f"ramp reference: expected 0 <= t_start < t_end [s], got {self.t_start!r}, {self.t_end!r}"
            )

    #: r moves between breakpoints.
    piecewise_constant: ClassVar[bool] = False

    def __call__(self, t: float) -> np.ndarray:
        w = min(max((t - self.t_start) / (self.t_end - self.t_start), 0.0), 1.0)
        return (1.0 - w) * np.array(self.before) + w * np.array(self.after)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Kinks of r; the integrator restarts there."""
        return (self.t_start, self.t_end)

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {
            "type": "ramp",
            "before": list(self.before),
            "after": list(self.after),
            "t_start": self.t_start,
            "t_end": self.t_end,
        }

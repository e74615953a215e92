"""The environment at the end-effector: a gripped valve and a compliant wall
(thesis 2.5-2.6, spec §6).

Every contact term gives part of ``h_ee``, the wrench the end-effector
*exerts on* its environment, in the inertial frame ``[f (3) N; mu (3) N m]``
(thesis 2.47). The robot feels ``-J_w^T h_ee`` (thesis 2.48). A term may add
an inertia ``Lambda`` (6x6, end-effector coordinates aligned with the
inertial frame): its share of the wrench is then ``Lambda a_ee`` with
``a_ee = J_w zeta_dot + J_w_dot zeta``, and :meth:`UsmModel.forward_dynamics
<usm_dyn.model.UsmModel.forward_dynamics>` puts ``J_w^T Lambda J_w`` into the
mass matrix (``ee_inertia``), so the valve's inertia needs neither a
finite-difference acceleration nor an algebraic loop.

:class:`Contact` sums the terms; :func:`thesis_valve_contact` is spec §6.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.parameters import positive_number
from usm_dyn.state import rotation_to_quaternion


def _unit(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float).reshape(-1)
    norm = np.linalg.norm(a) if a.size == 3 and np.all(np.isfinite(a)) else 0.0
    if norm == 0.0:
        raise ParameterError(f"{name}: expected a non-zero 3-vector, got {value!r}")
    return a / norm


@dataclass(frozen=True)
class EndEffectorMotion:
    """The end-effector's pose and velocity at one instant (inertial frame).

    Attributes:
        position: Origin of the end-effector frame [m] (3,).
        R_ee_to_world: Rotation end-effector -> inertial (3, 3).
        twist_world: ``J_w zeta = [p_dot (3) m/s; omega (3) rad/s]`` (thesis 2.26).
    """

    position: np.ndarray
    R_ee_to_world: np.ndarray
    twist_world: np.ndarray

    @classmethod
    def of(cls, usm, x) -> "EndEffectorMotion":
        """The motion of ``usm``'s end-effector at state ``x``."""
        M = usm.ee_placement(x)
        return cls(M.translation.copy(), M.rotation.copy(), usm.ee_velocity_world(x))


class ContactTerm(ABC):
    """One part of the end-effector wrench ``h_ee`` (inertial frame).

    Subclasses give the velocity- and position-dependent wrench; the inertial
    part, if any, is :meth:`inertia` (zero by default). Between breakpoints
    terms are memoryless: what they report (:meth:`signals`) follows from the
    end-effector's motion. At a breakpoint, where the integration restarts, a
    term may latch what it needs of the motion there (:meth:`on_breakpoint`);
    :meth:`reset` forgets it before a new run.
    """

    #: Short name used in metadata.
    name: ClassVar[str]

    def inertia(self) -> np.ndarray:
        """Inertia the term adds at the end-effector, 6x6 [kg, kg m^2]."""
        return np.zeros((6, 6))

    @abstractmethod
    def wrench(self, t: float, motion: EndEffectorMotion) -> np.ndarray:
        """Wrench exerted by the end-effector, without the inertial part, (6,) [N, N m]."""

    def signals(self, motion: EndEffectorMotion) -> dict[str, float]:
        """Named values to record (e.g. the valve angle)."""
        return {}

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times at which the term changes discontinuously [s]."""
        return ()

    def on_breakpoint(self, t: float, motion: EndEffectorMotion) -> None:
        """Called when the integration restarts at a breakpoint ``t`` [s] (and at 0)."""

    def reset(self) -> None:
        """Forget what :meth:`on_breakpoint` latched (called before every run)."""

    @abstractmethod
    def describe(self) -> dict:
        """JSON-ready parameters."""


@dataclass(frozen=True)
class ValveParameters:
    """A valve gripped by the end-effector, thesis (2.49): ``h_v = J_v w_dot + k_mu w``.

    ``w`` is the end-effector's angular velocity about the valve axis (the
    grip makes the valve and the end-effector turn together, thesis 2.6.1).
    A stuck valve's shaft locks elastically (spec §6, revised 2026-12-16):
    from ``stuck_time`` on, ``h_v = J_v w_dot + k_mu w + k_lock (phi - phi_stick)``
    with ``phi_stick`` the valve angle at ``stuck_time``.

    Attributes:
        J_v: Inertia about the axis [kg m^2]. Spec §6: 3.
        k_mu: Viscous friction [N m s/rad]. Spec §6: 450 (the thesis does not
            print it; 450 gives its ~6 N m peak).
        axis: Valve axis in the inertial frame (normalised). Spec §6: x.
        stuck_time: From this time the valve is locked (``None``: never) [s].
        k_lock: Stiffness of the lock [N m/rad]. Spec §6: 1000.
    """

    J_v: float = 3.0
    k_mu: float = 450.0
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    stuck_time: float | None = None
    k_lock: float = 1000.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "J_v", positive_number("valve J_v [kg m^2]", self.J_v, allow_zero=True))
        object.__setattr__(self, "k_mu", positive_number("valve k_mu [N m s/rad]", self.k_mu, allow_zero=True))
        object.__setattr__(self, "axis", tuple(_unit("valve axis", self.axis).tolist()))
        object.__setattr__(self, "k_lock", positive_number("valve k_lock [N m/rad]", self.k_lock, allow_zero=True))
        if self.stuck_time is not None:
            object.__setattr__(
                self, "stuck_time", positive_number("valve stuck_time [s]", self.stuck_time, allow_zero=True)
            )


class Valve(ContactTerm):
    """The gripped valve of thesis (2.49).

    Its angle is the end-effector's rotation about the valve axis: the twist
    angle of the swing-twist decomposition of ``R_ee`` about the axis, with
    the object frame aligned with the inertial frame at angle zero (thesis
    5.2), in (-pi, pi] [rad]. Its rate is ``w`` up to terms of second order in
    the swing (the end-effector's small rotation about the other axes).
    It needs no state of its own: an integrated ``int w dt`` would be a state
    nothing depends on, which drives the finite-difference Jacobian of an
    implicit integrator's Newton iteration (scipy ``num_jac``) to overflow.
    """

    name = "valve"

    def __init__(self, params: ValveParameters | None = None):
        self.params = params or ValveParameters()
        self._axis = np.array(self.params.axis)
        self._inertia = np.zeros((6, 6))
        self._inertia[3:, 3:] = self.params.J_v * np.outer(self._axis, self._axis)
        self._phi_stick: float | None = None

    def locked(self, t: float) -> bool:
        """Whether the shaft is locked at time ``t`` [s]: after the stuck time.
        At the stuck time itself the lock's moment is zero (``phi =
        phi_stick``), so the segment that ends there needs no lock angle."""
        return self.params.stuck_time is not None and t > self.params.stuck_time

    @property
    def lock_angle(self) -> float | None:
        """``phi_stick`` [rad], once latched (None before)."""
        return self._phi_stick

    def lock_at(self, angle: float) -> None:
        """Set ``phi_stick`` [rad] by hand (e.g. to linearise a locked valve at rest)."""
        self._phi_stick = float(angle)

    def on_breakpoint(self, t, motion):
        if self.params.stuck_time is not None and t >= self.params.stuck_time and self._phi_stick is None:
            self._phi_stick = self.angle(motion)

    def reset(self):
        self._phi_stick = None

    def lock_moment(self, t: float, motion: EndEffectorMotion) -> float:
        """``k_lock (phi - phi_stick)`` about the axis once locked, else 0 [N m]
        (the angle difference wrapped to (-pi, pi])."""
        if not self.locked(t):
            return 0.0
        if self._phi_stick is None:
            raise UsmError(f"the valve is locked at t = {t:g} s but its lock angle was never latched: run it through "
                           "ClosedLoop (which latches it at the stuck time), or call Valve.lock_at(angle)")
        turn = self.angle(motion) - self._phi_stick
        return self.params.k_lock * float(np.angle(np.exp(1j * turn)))

    def angular_rate(self, motion: EndEffectorMotion) -> float:
        """``w``: the end-effector's angular velocity about the axis [rad/s]."""
        return float(self._axis @ motion.twist_world[3:])

    def angle(self, motion: EndEffectorMotion) -> float:
        """Valve angle [rad] (see the class docstring)."""
        p = rotation_to_quaternion(motion.R_ee_to_world)
        return float(2.0 * np.arctan2(self._axis @ p[1:], p[0]))

    def kinetic_energy(self, motion: EndEffectorMotion) -> float:
        """``1/2 J_v w^2`` [J]."""
        return 0.5 * self.params.J_v * self.angular_rate(motion) ** 2

    def inertia(self) -> np.ndarray:
        return self._inertia.copy()

    def wrench(self, t, motion):
        out = np.zeros(6)
        out[3:] = (self.params.k_mu * self.angular_rate(motion) + self.lock_moment(t, motion)) * self._axis
        return out

    def signals(self, motion):
        return {"valve_angle": self.angle(motion)}

    @property
    def breakpoints(self):
        return () if self.params.stuck_time is None else (self.params.stuck_time,)

    def describe(self) -> dict:
        return {"type": self.name, **asdict(self.params), "lock_angle": self._phi_stick}


@dataclass(frozen=True)
class WallParameters:
    """A frictionless, elastically compliant wall, thesis (2.50).

    ``f = k max(0, n . (p_ee - p_wall)) n``: the end-effector pushes on the
    wall only while it is past it; moving back past the wall is loss of
    contact (zero force), not an error.

    Attributes:
        k: Stiffness [N/m]. Spec §6: 20.
        point: A point of the wall, the valve position [m]. Spec §6: origin.
        normal: Direction in which the end-effector pushes the wall
            (normalised). Spec §6: +x.
    """

    k: float = 20.0
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "k", positive_number("wall stiffness k [N/m]", self.k, allow_zero=True))
        p = np.asarray(self.point, dtype=float).reshape(-1)
        if p.size != 3 or not np.all(np.isfinite(p)):
            raise ParameterError(f"wall point: expected 3 finite coordinates [m], got {self.point!r}")
        object.__setattr__(self, "point", tuple(p.tolist()))
        object.__setattr__(self, "normal", tuple(_unit("wall normal", self.normal).tolist()))


class Wall(ContactTerm):
    """The compliant wall of thesis (2.50)."""

    name = "wall"

    def __init__(self, params: WallParameters | None = None):
        self.params = params or WallParameters()
        self._point = np.array(self.params.point)
        self._normal = np.array(self.params.normal)

    def penetration(self, motion: EndEffectorMotion) -> float:
        """How far the end-effector is past the wall [m] (negative: not in contact)."""
        return float(self._normal @ (motion.position - self._point))

    def wrench(self, t, motion):
        out = np.zeros(6)
        out[:3] = self.params.k * max(0.0, self.penetration(motion)) * self._normal
        return out

    def signals(self, motion):
        return {"wall_penetration": self.penetration(motion)}

    def describe(self) -> dict:
        return {"type": self.name, **asdict(self.params)}


class Contact:
    """The sum of contact terms: what the environment does to the end-effector.

    Args:
        terms: Contact terms (distinct names).
    """

    def __init__(self, terms):
        self.terms = tuple(terms)
        names = [term.name for term in self.terms]
        if len(set(names)) != len(names):
            raise ParameterError(f"contact terms must have distinct names, got {names}")
        self._inertia = sum((term.inertia() for term in self.terms), np.zeros((6, 6)))
        self._has_inertia = bool(np.any(self._inertia))

    @property
    def inertia(self) -> np.ndarray | None:
        """Sum of the terms' inertias, or ``None`` when there is none
        (the ``ee_inertia`` argument of the model)."""
        return self._inertia if self._has_inertia else None

    def wrench(self, t: float, motion: EndEffectorMotion) -> np.ndarray:
        """Non-inertial part of ``h_ee`` [N, N m] (6,)."""
        return sum((term.wrench(t, motion) for term in self.terms), np.zeros(6))

    def true_wrench(self, wrench: np.ndarray, a_ee: np.ndarray) -> np.ndarray:
        """``h_ee = Lambda a_ee + wrench`` once the acceleration ``a_ee`` (6,)
        [m/s^2, rad/s^2] of the end-effector is known."""
        return wrench if not self._has_inertia else wrench + self._inertia @ a_ee

    def signals(self, motion: EndEffectorMotion) -> dict[str, float]:
        """Every term's recorded values."""
        return {k: v for term in self.terms for k, v in term.signals(motion).items()}

    def term(self, name: str) -> ContactTerm:
        for term in self.terms:
            if term.name == name:
                return term
        raise ParameterError(f"no contact term {name!r}; have {[t.name for t in self.terms]}")

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(sorted({b for term in self.terms for b in term.breakpoints}))

    def on_breakpoint(self, t: float, motion: EndEffectorMotion) -> None:
        """Every term's :meth:`ContactTerm.on_breakpoint`."""
        for term in self.terms:
            term.on_breakpoint(t, motion)

    def reset(self) -> None:
        """Every term's :meth:`ContactTerm.reset`."""
        for term in self.terms:
            term.reset()

    def describe(self) -> list[dict]:
        return [term.describe() for term in self.terms]


def thesis_valve_contact(stuck_time: float | None = None, **valve) -> Contact:
    """The valve and wall of spec §6 (valve at the origin, axis and wall
    normal along inertial x), optionally sticking from ``stuck_time`` [s]."""
    return Contact([Valve(ValveParameters(stuck_time=stuck_time, **valve)), Wall()])

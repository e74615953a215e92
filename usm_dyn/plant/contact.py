"""The environment at the end-effector: a gripped valve and a compliant wall
(thesis 2.5-2.6, spec §6).

Every contact term gives part of ``h_ee``, the wrench the end-effector
*exerts on* its environment, in the inertial frame ``[f (3) N; mu (3) N m]``
(thesis 2.47). The robot feels ``-J_w^T h_ee`` (thesis 2.48). A term may add
a rotational inertia ``Lambda_o`` (3x3, inertial frame) about the
end-effector: its share of the wrench is then the moment ``Lambda_o
omega_ee_dot``, ``Lambda = blockdiag(0, Lambda_o)`` acts on ``a_ee = J_w
zeta_dot + J_w_dot zeta``, and :meth:`UsmModel.forward_dynamics
<usm_dyn.plant.model.UsmModel.forward_dynamics>` puts ``J_w^T Lambda J_w`` into the
mass matrix (``ee_inertia``), so the valve's inertia needs neither a
finite-difference acceleration nor an algebraic loop.

Each term writes its wrench once, against :mod:`usm_dyn.ops`, from a
dictionary of its parameters (:meth:`ContactTerm.law_parameters`) and of
what it latched at its last breakpoint (:meth:`ContactTerm.time_inputs`):
numpy evaluates it here, casadi in the generated closed loops
(:mod:`usm_dyn.codegen.generators.closed_loop`). A contact is a constant
model: what a term latches during a run (a stuck valve's lock angle) lives
in that run's state, a dictionary by term (:meth:`Contact.new_state`), so
that one contact serves several runs at once.

:class:`Contact` sums the terms; :func:`thesis_valve_contact` is spec §6.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np

from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.ops import NUMPY, Ops, vee_skew
from usm_dyn.plant.parameters import positive_number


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


def axial_damping(k_mu: float, axis) -> np.ndarray:
    """``[[0, 0], [0, k_mu a a^T]]`` (6x6): a viscous moment ``k_mu`` [N m s/rad] about the unit
    ``axis`` ``a``, as a :meth:`ContactTerm.damping`."""
    out = np.zeros((6, 6))
    out[3:, 3:] = k_mu * np.outer(axis, axis)
    return out


class ContactTerm(ABC):
    """One part of the end-effector wrench ``h_ee`` (inertial frame).

    Subclasses write the velocity- and position-dependent wrench once, in
    :meth:`wrench_expression`; the inertial part, if any, is
    :meth:`angular_inertia_expression` (none by default). Between breakpoints
    terms are memoryless: what they report (:meth:`signals_expression`)
    follows from the end-effector's motion. At a breakpoint, where the
    integration restarts, a term may latch what it needs of the motion there
    (:meth:`on_breakpoint`) into the run's state, and hands it to its law
    through :meth:`time_inputs`. The term itself never changes.
    """

    #: Short name used in metadata and in the generated loops' names.
    name: ClassVar[str]
    #: Size of the term's own continuous state (a body it couples to the end-effector); 0: none.
    n_states: ClassVar[int] = 0

    @abstractmethod
    def law_parameters(self) -> dict[str, np.ndarray]:
        """The numbers the law reads, by name, as float arrays (the generated loop's inputs)."""

    @cached_property
    def parameters(self) -> dict[str, np.ndarray]:
        """:meth:`law_parameters`, made once (the parameters are frozen)."""
        return self.law_parameters()

    def time_inputs(self, t: float, state: dict) -> dict[str, np.ndarray]:
        """The law's inputs that change at breakpoints only, at time ``t`` [s],
        from what the run latched (``state``, this term's part of the run's state; default none)."""
        return {}

    def input_names(self) -> tuple[str, ...]:
        """The names of :meth:`time_inputs` (the generated loop's inputs)."""
        return ()

    @classmethod
    @abstractmethod
    def wrench_expression(cls, p: dict, motion: EndEffectorMotion, inputs: dict, ops: Ops, xs=None):
        """Wrench exerted by the end-effector, without the inertial part, (6,)
        [N, N m], from the parameters ``p``, the :meth:`time_inputs` and the term's
        own states ``xs`` (:attr:`n_states`; None without), for numpy or casadi."""

    def initial_state(self, motion: EndEffectorMotion) -> np.ndarray:
        """The term's own states at the start, from the end-effector's motion (default none)."""
        return np.zeros(self.n_states)

    @classmethod
    def rates_expression(cls, p: dict, motion: EndEffectorMotion, inputs: dict, xs, ops: Ops):
        """The rates of the term's own states (default none), for numpy or casadi."""
        return ops.empty()

    def events(self, t: float, state: dict, observe, now) -> tuple:
        """The state events armed from ``t`` [s] (:class:`~usm_dyn.plant.events.StateEvent`;
        default none): switches such as a grip that opens, whose actions update the run's
        ``state``. ``observe(z) -> (motion, xs)`` reads the end-effector's motion and the term's
        states off the loop's state ``z``; ``now`` is that pair at ``t``."""
        return ()

    @classmethod
    def angular_inertia_expression(cls, p: dict, ops: Ops):
        """Rotational inertia the term adds about the end-effector, 3x3,
        inertial frame [kg m^2]; None: none."""
        return None

    def wrench_channels(self) -> np.ndarray:
        """Which of the six wrench components ``[f (3), m (3)]`` (inertial frame) the term can
        make non-zero: where the environment pushes back, so that a force law has something to
        regulate (default all six)."""
        return np.ones(6, dtype=bool)

    def damping(self) -> np.ndarray:
        """``D`` (6x6, inertial frame) [N s/m, N m s/rad]: the wrench per end-effector twist
        ``[v, w]`` with which the term resists a slow motion (default none). A loop's gains
        must move this load, not only the robot's inertia
        (:func:`~usm_dyn.controllers.gain_sets.contact_damping_gain`)."""
        return np.zeros((6, 6))

    @classmethod
    def signals_expression(cls, p: dict, motion: EndEffectorMotion, ops: Ops, xs=None, inputs=None) -> dict:
        """Named values to record (e.g. the valve angle), for numpy or casadi."""
        return {}

    def inertia(self) -> np.ndarray:
        """Inertia the term adds at the end-effector, 6x6 [kg, kg m^2]: its
        rotational inertia on the angular block."""
        out = np.zeros((6, 6))
        angular = self.angular_inertia_expression(self.parameters, NUMPY)
        if angular is not None:
            out[3:, 3:] = angular
        return out

    def wrench(self, t: float, motion: EndEffectorMotion, state: dict | None = None, xs=None) -> np.ndarray:
        """:meth:`wrench_expression` with numpy at time ``t`` [s], with what the run latched (``state``)
        and the term's own states ``xs``."""
        return self.wrench_expression(self.parameters, motion, self.time_inputs(t, state or {}), NUMPY, xs)

    def signals(self, motion: EndEffectorMotion, xs=None, inputs=None) -> dict[str, float]:
        """:meth:`signals_expression` with numpy."""
        return {k: float(v) for k, v in self.signals_expression(self.parameters, motion, NUMPY, xs, inputs).items()}

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times at which the term changes discontinuously [s]."""
        return ()

    def on_breakpoint(self, t: float, motion: EndEffectorMotion, state: dict, xs=None) -> None:
        """Called when the integration restarts at a breakpoint ``t`` [s] (and at 0):
        latch into ``state`` (this term's part of the run's state) what the law needs,
        from the motion and the term's own states ``xs``."""

    @abstractmethod
    def describe(self, state: dict | None = None) -> dict:
        """JSON-ready parameters (and what a run latched, from its ``state``)."""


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
    5.2), in (-pi, pi] [rad] (:func:`valve_angle`). Its rate is ``w`` up to terms of second order in
    the swing (the end-effector's small rotation about the other axes).
    It needs no state of its own: an integrated ``int w dt`` would be a state
    nothing depends on, which drives the finite-difference Jacobian of an
    implicit integrator's Newton iteration (scipy ``num_jac``) to overflow.
    """

    name = "valve"

    def __init__(self, params: ValveParameters | None = None):
        self.params = params or ValveParameters()
        self._axis = np.array(self.params.axis)

    def law_parameters(self):
        v = self.params
        return {
            "J_v": np.array(v.J_v),
            "k_mu": np.array(v.k_mu),
            "axis": self._axis.copy(),
            "k_lock": np.array(v.k_lock),
        }

    def wrench_channels(self) -> np.ndarray:
        """The moment along the valve axis."""
        return np.concatenate([np.zeros(3, dtype=bool), self._axis != 0])

    def locked(self, t: float) -> bool:
        """Whether the shaft is locked at time ``t`` [s]: after the stuck time.
        At the stuck time itself the lock's moment is zero (``phi =
        phi_stick``), so the segment that ends there needs no lock angle."""
        return self.params.stuck_time is not None and t > self.params.stuck_time

    @staticmethod
    def lock_angle(state: dict) -> float | None:
        """``phi_stick`` [rad] that a run latched in its ``state`` (None before)."""
        return state.get("phi_stick")

    @staticmethod
    def locked_at(angle: float) -> dict:
        """A run's state of this term with ``phi_stick`` [rad] latched by hand (e.g. to linearise
        a locked valve at rest)."""
        return {"phi_stick": float(angle)}

    def on_breakpoint(self, t, motion, state, xs=None):
        if self.params.stuck_time is not None and t >= self.params.stuck_time and "phi_stick" not in state:
            state["phi_stick"] = self.angle(motion)

    def input_names(self):
        return ("lock_on", "phi_stick")

    def time_inputs(self, t, state):
        """``lock_on`` (1 once locked, else 0) and ``phi_stick`` [rad] (0 until latched)."""
        if not self.locked(t):
            return {"lock_on": np.array(0.0), "phi_stick": np.array(0.0)}
        if "phi_stick" not in state:
            raise UsmError(
                f"the valve is locked at t = {t:g} s but its lock angle was never latched: run it through "
                "ClosedLoop (which latches it at the stuck time), or give a state from Valve.locked_at(angle)"
            )
        return {"lock_on": np.array(1.0), "phi_stick": np.array(state["phi_stick"])}

    @classmethod
    def wrench_expression(cls, p, motion, inputs, ops, xs=None):
        """``(k_mu w + lock_on k_lock (phi - phi_stick)) a`` as a moment, the
        angle difference wrapped to (-pi, pi]."""
        turn = valve_angle(p["axis"], motion.R_ee_to_world, ops) - inputs["phi_stick"]
        lock = inputs["lock_on"] * p["k_lock"] * ops.atan2(ops.sin(turn), ops.cos(turn))
        moment = p["k_mu"] * ops.dot(p["axis"], motion.twist_world[3:]) + lock
        return ops.concat([0.0 * p["axis"], moment * p["axis"]])

    def damping(self) -> np.ndarray:
        """Thesis (2.49)'s viscous friction (:func:`axial_damping`)."""
        return axial_damping(self.params.k_mu, self._axis)

    @classmethod
    def angular_inertia_expression(cls, p, ops):
        """``J_v a a^T``."""
        return p["J_v"] * ops.outer(p["axis"], p["axis"])

    @classmethod
    def signals_expression(cls, p, motion, ops, xs=None, inputs=None):
        return {"valve_angle": valve_angle(p["axis"], motion.R_ee_to_world, ops)}

    def lock_moment(self, t: float, motion: EndEffectorMotion, state: dict) -> float:
        """``k_lock (phi - phi_stick)`` about the axis once locked, else 0 [N m]
        (the angle difference wrapped to (-pi, pi]), with the run's ``state``."""
        return float(self._axis @ self.wrench(t, motion, state)[3:] - self.params.k_mu * self.angular_rate(motion))

    def angular_rate(self, motion: EndEffectorMotion) -> float:
        """``w``: the end-effector's angular velocity about the axis [rad/s]."""
        return float(self._axis @ motion.twist_world[3:])

    def angle(self, motion: EndEffectorMotion) -> float:
        """Valve angle [rad] (see the class docstring)."""
        return float(valve_angle(self._axis, motion.R_ee_to_world))

    def kinetic_energy(self, motion: EndEffectorMotion) -> float:
        """``1/2 J_v w^2`` [J]."""
        return 0.5 * self.params.J_v * self.angular_rate(motion) ** 2

    @property
    def breakpoints(self):
        return () if self.params.stuck_time is None else (self.params.stuck_time,)

    def describe(self, state: dict | None = None) -> dict:
        return {"type": self.name, **asdict(self.params), "lock_angle": (state or {}).get("phi_stick")}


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

    def law_parameters(self):
        w = self.params
        return {"k": np.array(w.k), "point": np.array(w.point), "normal": np.array(w.normal)}

    def wrench_channels(self) -> np.ndarray:
        """The force along the wall's normal."""
        return np.concatenate([np.array(self.params.normal) != 0, np.zeros(3, dtype=bool)])

    @staticmethod
    def penetration_expression(p, motion, ops: Ops = NUMPY):
        """How far the end-effector is past the wall [m] (negative: not in contact)."""
        return ops.dot(p["normal"], motion.position - p["point"])

    def penetration(self, motion: EndEffectorMotion) -> float:
        """How far the end-effector is past the wall [m] (negative: not in contact)."""
        return float(self.penetration_expression(self.parameters, motion))

    @classmethod
    def wrench_expression(cls, p, motion, inputs, ops, xs=None):
        force = p["k"] * ops.fmax(0.0, cls.penetration_expression(p, motion, ops)) * p["normal"]
        return ops.concat([force, 0.0 * p["normal"]])

    @classmethod
    def signals_expression(cls, p, motion, ops, xs=None, inputs=None):
        return {"wall_penetration": cls.penetration_expression(p, motion, ops)}

    def describe(self, state: dict | None = None) -> dict:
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

    def wrench_channels(self) -> np.ndarray:
        """Which wrench components any term can make non-zero (:meth:`ContactTerm.wrench_channels`;
        free motion: none)."""
        out = np.zeros(6, dtype=bool)
        for term in self.terms:
            out |= term.wrench_channels()
        return out

    def damping(self) -> np.ndarray:
        """The sum of the terms' :meth:`~ContactTerm.damping` (6x6) [N s/m, N m s/rad]."""
        return sum((term.damping() for term in self.terms), np.zeros((6, 6)))

    @property
    def key(self) -> str:
        """The terms' names joined by ``_`` (``"valve_wall"``; ``""`` for free motion):
        the contact's part of a generated loop's name."""
        return "_".join(term.name for term in self.terms)

    def parameters(self) -> dict[str, np.ndarray]:
        """Every term's :meth:`~ContactTerm.parameters`, keys prefixed ``<term>_``."""
        return {f"{term.name}_{k}": v for term in self.terms for k, v in term.parameters.items()}

    def new_state(self) -> dict[str, dict]:
        """An empty run state: what each term latches during a run, by term name."""
        return {term.name: {} for term in self.terms}

    def time_inputs(self, t: float, state: dict[str, dict]) -> dict[str, np.ndarray]:
        """Every term's :meth:`~ContactTerm.time_inputs` at ``t`` [s] from the run's ``state``,
        keys prefixed ``<term>_``."""
        return {
            f"{term.name}_{k}": v
            for term in self.terms
            for k, v in term.time_inputs(t, state.get(term.name, {})).items()
        }

    def input_names(self) -> tuple[str, ...]:
        """The names of :meth:`time_inputs`."""
        return tuple(f"{term.name}_{k}" for term in self.terms for k in term.input_names())

    def _own(self, term: ContactTerm, p: dict) -> dict:
        prefix = term.name + "_"
        return {k[len(prefix) :]: v for k, v in p.items() if k.startswith(prefix)}

    @property
    def n_states(self) -> int:
        """Size of the terms' own states, in the terms' order."""
        return sum(term.n_states for term in self.terms)

    def _states(self, xs) -> list:
        """Each term's slice of the contact's states ``xs`` (None for a term without)."""
        out, start = [], 0
        for term in self.terms:
            out.append(None if not term.n_states else xs[start : start + term.n_states])
            start += term.n_states
        return out

    def initial_state(self, motion: EndEffectorMotion) -> np.ndarray:
        """Every term's own states at the start."""
        return np.concatenate([term.initial_state(motion) for term in self.terms] + [np.zeros(0)])

    def rates_expression(self, p: dict, motion: EndEffectorMotion, inputs: dict, xs, ops: Ops):
        """The rates of the terms' own states, for numpy or casadi."""
        parts = [
            term.rates_expression(self._own(term, p), motion, self._own(term, inputs), x, ops)
            for term, x in zip(self.terms, self._states(xs))
            if term.n_states
        ]
        return ops.concat(parts) if parts else ops.empty()

    @property
    def switches(self) -> bool:
        """Whether a term switches on the state (has :meth:`ContactTerm.events`): the run then
        locates its events, in scipy's solvers."""
        return any(type(term).events is not ContactTerm.events for term in self.terms)

    def events(self, t: float, z, state: dict[str, dict], observe) -> tuple:
        """Every term's armed state events at ``t`` [s] and the loop's state ``z``
        (:meth:`ContactTerm.events`); ``observe(z) -> (motion, xs)`` with ``xs`` the contact's states."""
        out = []
        for k, term in enumerate(self.terms):
            if type(term).events is not ContactTerm.events:

                def own(z, k=k):
                    motion, xs = observe(z)
                    return motion, self._states(xs)[k]

                out += term.events(t, state.setdefault(term.name, {}), own, own(z))
        return tuple(out)

    def wrench_expression(self, p: dict, motion: EndEffectorMotion, inputs: dict, ops: Ops, xs=None):
        """The sum of the terms' wrenches (6,) [N, N m], from :meth:`parameters`,
        :meth:`time_inputs` and the terms' own states ``xs``, for numpy or casadi."""
        total = ops.concat([0.0 * motion.position, 0.0 * motion.position])
        for term, x in zip(self.terms, self._states(xs)):
            total = total + term.wrench_expression(self._own(term, p), motion, self._own(term, inputs), ops, x)
        return total

    def angular_inertia_expression(self, p: dict, ops: Ops):
        """The sum of the terms' rotational inertias (3x3) [kg m^2], or None when none has one."""
        parts = [term.angular_inertia_expression(self._own(term, p), ops) for term in self.terms]
        parts = [a for a in parts if a is not None]
        return None if not parts else sum(parts[1:], parts[0])

    def signals_expression(self, p: dict, motion: EndEffectorMotion, ops: Ops, xs=None, inputs=None) -> dict:
        """Every term's recorded values, for numpy or casadi."""
        inputs = inputs or {}
        return {
            k: v
            for term, x in zip(self.terms, self._states(xs))
            for k, v in term.signals_expression(self._own(term, p), motion, ops, x, self._own(term, inputs)).items()
        }

    @property
    def inertia(self) -> np.ndarray | None:
        """Sum of the terms' inertias, or ``None`` when there is none
        (the ``ee_inertia`` argument of the model)."""
        return self._inertia if self._has_inertia else None

    def wrench(self, t: float, motion: EndEffectorMotion, state: dict[str, dict] | None = None, xs=None) -> np.ndarray:
        """Non-inertial part of ``h_ee`` [N, N m] (6,), with the run's ``state`` and the terms' own states ``xs``."""
        return self.wrench_expression(self.parameters(), motion, self.time_inputs(t, state or {}), NUMPY, xs)

    def true_wrench(self, wrench: np.ndarray, a_ee: np.ndarray) -> np.ndarray:
        """``h_ee = Lambda a_ee + wrench`` once the acceleration ``a_ee`` (6,)
        [m/s^2, rad/s^2] of the end-effector is known."""
        return self.true_wrench_expression(self.parameters(), wrench, a_ee[3:], NUMPY)

    def true_wrench_expression(self, p: dict, wrench, omega_dot, ops: Ops):
        """``wrench + [0; Lambda_o omega_dot]`` from the end-effector's angular
        acceleration ``omega_dot`` (inertial frame) [rad/s^2], for numpy or casadi."""
        angular = self.angular_inertia_expression(p, ops)
        return wrench if angular is None else wrench + ops.concat([0.0 * omega_dot, angular @ omega_dot])

    def signals(self, motion: EndEffectorMotion, xs=None, inputs=None) -> dict[str, float]:
        """Every term's recorded values."""
        inputs = inputs or {}
        return {
            k: v
            for term, x in zip(self.terms, self._states(xs))
            for k, v in term.signals(motion, x, self._own(term, inputs)).items()
        }

    def term(self, name: str) -> ContactTerm:
        for term in self.terms:
            if term.name == name:
                return term
        raise ParameterError(f"no contact term {name!r}; have {[t.name for t in self.terms]}")

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(sorted({b for term in self.terms for b in term.breakpoints}))

    def on_breakpoint(self, t: float, motion: EndEffectorMotion, state: dict[str, dict], xs=None) -> None:
        """Every term's :meth:`ContactTerm.on_breakpoint`, into the run's ``state``."""
        for term, x in zip(self.terms, self._states(xs)):
            term.on_breakpoint(t, motion, state.setdefault(term.name, {}), x)

    def describe(self, state: dict[str, dict] | None = None) -> list[dict]:
        return [term.describe((state or {}).get(term.name)) for term in self.terms]


def valve_angle(axis, R_ee_to_world, ops: Ops = NUMPY):
    """Twist angle of ``R_ee_to_world`` about the unit ``axis`` [rad], in (-pi, pi]:
    ``2 atan2(a . v, w)`` of its quaternion ``(w, v)`` with ``w >= 0``, which is
    ``2 atan2(a . vee(R - R^T), 1 + tr R)`` (both arguments scaled by ``4 w``), for numpy or casadi."""
    R = R_ee_to_world
    return 2.0 * ops.atan2(ops.dot(axis, vee_skew(R, ops)), 1.0 + R[0, 0] + R[1, 1] + R[2, 2])


def twist_rate_gradient(axis, R_ee_to_world, ops: Ops = NUMPY):
    """``g`` with ``d/dt valve_angle = g . omega`` (``omega`` the angular velocity, inertial frame) [-].

    From the quaternion ``(w, v)`` of ``R`` (``W = 4 w^2 = 1 + tr R``, ``V = 4 w v = vee(R - R^T)``,
    the same scaling as :func:`valve_angle`):
    ``g = (W^2 a + W (V x a) + (a . V) V) / (W^2 + (a . V)^2)``. It is ``a`` when ``R`` turns about
    ``a`` only; a moment ``m g`` is then the exact gradient of a potential in the twist angle, so a
    torsional spring on it stores what it takes (the grasp's, :mod:`usm_dyn.plant.grasp`)."""
    R = R_ee_to_world
    W = 1.0 + R[0, 0] + R[1, 1] + R[2, 2]
    V = vee_skew(R, ops)
    s = ops.dot(axis, V)
    return (W * W * axis + W * ops.cross(V, axis) + s * V) / (W * W + s * s)


def thesis_valve_contact(stuck_time: float | None = None, **valve) -> Contact:
    """The valve and wall of spec §6 (valve at the origin, axis and wall
    normal along inertial x), optionally sticking from ``stuck_time`` [s]."""
    return Contact([Valve(ValveParameters(stuck_time=stuck_time, **valve)), Wall()])

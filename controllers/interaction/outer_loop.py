"""Outer (interaction) loops around the motion loop, thesis figures 5.2-5.3.

An outer loop turns what it is given (the filtered pose reference, the
measured wrench) into the end-effector pose ``eta_ee_d`` that the inner loop
(IK, motion controller, allocation; thesis fig. 3.4) tracks.

**Why a command filter.** The inner loop needs ``eta_ee_d_dot`` for the IK
and ``eta_ee_d_ddot`` for ``zeta_d_dot``. The impedance law (5.2) is
algebraic in the *actual* pose and velocity, so its first derivative holds
the end-effector acceleration and its second the jerk: differentiating it
directly makes an algebraic loop through the plant. Here the law's output
``u`` drives a critically damped third-order filter::

    c''' = w_c^3 (u - c) - 3 w_c^2 c' - 3 w_c c''

whose states ``(c, c', c'')`` are the inner loop's ``(eta_ee_d,
eta_ee_d_dot, eta_ee_d_ddot)``: exact derivatives of one smooth signal.
With relative degree three the inner loop's whole input is state, so the law
is evaluated once per instant, after the plant, from what a controller
measures (the pose, the twist and the sensor's wrench). As ``w_c`` grows
it tends to (5.2) differentiated, as the thesis's Simulink derivative block
computed it; its cost is a lag of ``3 / w_c``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.interaction.supervisor import ContactSupervisor
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.contact import EndEffectorMotion
from usm_dyn.plant.parameters import positive_number


@dataclass(frozen=True)
class FilteredPose:
    """The reference filter's output (thesis 3.1): pose, rate, acceleration
    ``[m, rad; m/s, rad/s; m/s^2, rad/s^2]``, Euler angles XYZ."""

    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


@dataclass(frozen=True)
class InteractionFeedback:
    """What an outer loop measures at one instant.

    Attributes:
        motion: End-effector pose and twist (inertial frame).
        h_m: Measured wrench ``h_ee_m`` [N, N m] (the sensor's output). Its
            rate is not part of it: no law may use it (thesis 5.4.1, and
            :mod:`~usm_dyn.controllers.interaction.force`), and an embedded
            controller does not measure it.
    """

    motion: EndEffectorMotion
    h_m: np.ndarray


@dataclass(frozen=True)
class CommandFilterGains:
    """Gains of the command filter.

    Attributes:
        bandwidth: ``w_c`` of the command filter [rad/s]. Default 10 rad/s: 25
            times faster than the reference filter (3.1) and a lag of 0.3 s;
            ``docs/thesis-valve.md`` shows the results change by less than
            its stated amount from 10 to 20 rad/s.
    """

    bandwidth: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "bandwidth", positive_number("command filter bandwidth [rad/s]", self.bandwidth))


def command_filter_rates(w, s, u, ops: Ops = NUMPY):
    """The rate of the filter state ``s = (c, c', c'')`` driven by ``u`` at
    bandwidth ``w`` [rad/s] (see the module docstring), for numpy or casadi."""
    c, c1, c2 = s[:6], s[6:12], s[12:18]
    return ops.concat([c1, c2, w**3 * (u - c) - 3 * w**2 * c1 - 3 * w * c2])


class CommandFilter:
    """The third-order filter of this module on the 6 pose coordinates; 18 states ``(c, c', c'')``."""

    n_states = 18

    def __init__(self, gains: CommandFilterGains | None = None):
        self.gains = gains or CommandFilterGains()

    @staticmethod
    def outputs(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, c', c'')`` from the filter state."""
        return s[:6], s[6:12], s[12:18]

    def rates(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        return command_filter_rates(self.gains.bandwidth, s, u)

    @staticmethod
    def initial_state(c0: np.ndarray) -> np.ndarray:
        """At rest at ``c0``."""
        return np.concatenate([c0, np.zeros(12)])


class OuterLoop(ABC):
    """An interaction controller: a law whose output ``u`` (a pose) reaches
    the inner loop through the :class:`CommandFilter`.

    The law is written once, in :meth:`law_expression`, against
    :mod:`usm_dyn.ops` and a dictionary of its parameters
    (:meth:`parameters`) and of its time-dependent inputs (:meth:`exogenous`):
    numpy evaluates it here, and the generated closed loop with casadi
    (:mod:`usm_dyn.codegen.generators.closed_loop`).

    A loop may have a :class:`~usm_dyn.controllers.interaction.supervisor.ContactSupervisor`
    (spec §12: a grasp that can be lost): its states sit between the law's and the command
    filter's, and its latched inputs (``mode``, ``hold``) are among the loop's exogenous ones.
    Out of the task mode the law's states stop and the output is the supervisor's hold pose.

    State layout: ``[law states, supervisor states (0 without), command filter (18)]``.
    """

    #: Command-line name.
    name: ClassVar[str]
    #: Human-readable name.
    label: ClassVar[str]
    #: Number of the law's own states.
    n_law_states: ClassVar[int]
    #: The law's part of a generated loop's name (:mod:`usm_dyn.codegen.generators.closed_loop`):
    #: its ``name``, and the form's where a law has several (``fc_rate``).
    key: ClassVar[str]

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__ or "law_name" in cls.__dict__:
            form = getattr(cls, "law_name", None)
            cls.key = cls.name if form is None else f"{cls.name}_{form}"

    @classmethod
    def with_default_gains(cls, supervised: bool = False) -> "OuterLoop":
        """The loop with its default (spec §6) gains (and, if ``supervised``, the default
        supervisor): what codegen builds a loop's shapes from."""
        return cls(supervisor=ContactSupervisor() if supervised else None)

    def __init__(self, command_filter: CommandFilterGains | None = None, supervisor: ContactSupervisor | None = None):
        self.command_filter = CommandFilter(command_filter)
        self.supervisor = supervisor
        if supervisor is not None:
            # a generated loop of its own: the supervisor's states and inputs change the loop's shape
            self.key = f"{type(self).key}_supervised"

    @property
    def n_supervisor_states(self) -> int:
        """Size of the supervisor's state (0 without one)."""
        return 0 if self.supervisor is None else self.supervisor.n_states

    @property
    def n_states(self) -> int:
        """Size of the outer loop's state: its law's, its supervisor's and the command filter's."""
        return self.n_law_states + self.n_supervisor_states + CommandFilter.n_states

    def split_state(self, s):
        """``(law, supervisor, command filter)`` parts of the outer loop's state ``s``."""
        a, b = self.n_law_states, self.n_law_states + self.n_supervisor_states
        return s[:a], s[a:b], s[b:]

    def initial_state(self, eta_ee0: np.ndarray) -> np.ndarray:
        """Bumpless start at the end-effector pose ``eta_ee0``: the law's
        output and the filter both start there."""
        supervisor = () if self.supervisor is None else (self.supervisor.initial_state(eta_ee0),)
        return np.concatenate([self.initial_law_state(eta_ee0), *supervisor, CommandFilter.initial_state(eta_ee0)])

    def command(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(eta_ee_d, eta_ee_d_dot, eta_ee_d_ddot)`` for the inner loop, from the state alone."""
        return CommandFilter.outputs(self.split_state(s)[2])

    def rates(self, t: float, s: np.ndarray, ref: FilteredPose, fb: InteractionFeedback):
        """``(s_dot, signals)`` once the plant has been evaluated."""
        return self.rates_expression(self.parameters(), s, ref, fb, self.exogenous(t), NUMPY)

    def freeze_expression(self, exo: dict, ops: Ops):
        """1 while the supervisor holds (the laws' states stop), else 0 (none: 0)."""
        return 0 if self.supervisor is None else self.supervisor.freeze_expression(exo, ops)

    def rates_expression(self, p: dict, s, ref: FilteredPose, fb: InteractionFeedback, exo: dict, ops: Ops, windup=0):
        """``(s_dot, signals)`` of the law, the supervisor and the command filter, for numpy or
        casadi. While ``windup`` (an actuator's command at its limit, spec §11) the law's own
        states (its integrators) stop: conditional integration; the command filter runs on. So
        they do while the supervisor holds, and the law's output is then its hold pose."""
        law, sup, filt = self.split_state(s)
        u, law_dot, signals = self.law_expression(p, law, ref, fb, exo, ops)
        sup_dot = ops.empty()
        if self.supervisor is not None:
            freeze = self.supervisor.freeze_expression(exo, ops)
            windup = ops.fmax(windup, freeze)
            u = ops.where(freeze, exo["hold"], u)
            sup_dot = self.supervisor.rates_expression(p, sup, fb.motion, fb.h_m, ops, ops.where(freeze, 0.0, 1.0))
            signals.update(self.supervisor.signals_expression(sup, exo))
        law_dot = ops.where(windup, 0 * law_dot, law_dot) if self.n_law_states else law_dot
        signals["eta_ee_outer"] = u
        return ops.concat([law_dot, sup_dot, command_filter_rates(p["w_c"], filt, u, ops)]), signals

    def law(self, t: float, law_state: np.ndarray, ref: FilteredPose, fb: InteractionFeedback):
        """``(u, law_state_dot, signals)``: the output pose [m, rad] (6,) at time ``t`` [s]."""
        return self.law_expression(self.parameters(), law_state, ref, fb, self.exogenous(t), NUMPY)

    def parameters(self) -> dict:
        """The numbers the law reads, by name (the generated loop's inputs):
        the command filter's bandwidth ``w_c`` and the law's gains (made once:
        the gains are frozen, and this runs at every evaluation)."""
        return self._parameters

    @cached_property
    def _parameters(self) -> dict:
        supervisor = {} if self.supervisor is None else self.supervisor.parameters()
        return {"w_c": np.array(self.command_filter.gains.bandwidth), **self.law_parameters(), **supervisor}

    def exogenous(self, t: float, run_state: dict | None = None) -> dict:
        """The loop's time-dependent inputs at ``t`` [s]: the law's (:meth:`law_exogenous`, on the
        task's clock :meth:`task_time`) and the supervisor's latched ``mode``, ``hold`` and
        ``task_time``, from the run's ``run_state`` (its ``"supervisor"`` part; default: none latched yet)."""
        if self.supervisor is None:
            return self.law_exogenous(t)
        return self.supervisor.exogenous(t, (run_state or {}).get("supervisor", {}), self.law_exogenous)

    def task_time(self, t: float, run_state: dict | None = None) -> float:
        """The task's clock at ``t`` [s]: ``t``, or with a supervisor ``t`` less the time it held
        (:meth:`~usm_dyn.controllers.interaction.supervisor.ContactSupervisor.task_time`)."""
        if self.supervisor is None:
            return t
        return self.supervisor.task_time(t, (run_state or {}).get("supervisor", {}))

    def law_exogenous(self, t: float) -> dict:
        """The law's inputs that depend on time alone (e.g. a desired wrench) at ``t`` [s]."""
        return {}

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times at which the law's inputs change discontinuously [s]."""
        return ()

    @property
    def piecewise_constant_inputs(self) -> bool:
        """Whether :meth:`exogenous` is constant between breakpoints."""
        return True

    def rebased_law_state(self, p: dict, law_state: np.ndarray, u: np.ndarray, u_target: np.ndarray) -> np.ndarray:
        """The law's states changed so that its output ``u`` [m, rad] becomes ``u_target``: a
        bumpless return from the supervisor's hold (default: a law without an integral cannot,
        and keeps them)."""
        return law_state

    @abstractmethod
    def initial_law_state(self, eta_ee0: np.ndarray) -> np.ndarray:
        """The law's states at t = 0 such that its output is ``eta_ee0``."""

    @abstractmethod
    def law_parameters(self) -> dict:
        """The law's gains, by name, as float arrays."""

    @classmethod
    @abstractmethod
    def law_expression(cls, p: dict, law_state, ref: FilteredPose, fb: InteractionFeedback, exo: dict, ops: Ops):
        """``(u, law_state_dot, signals)`` from the parameters ``p``, the
        time-dependent inputs ``exo`` and ``ops`` (numpy or casadi)."""

    @abstractmethod
    def describe(self) -> dict:
        """JSON-ready gains."""

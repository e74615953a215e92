"""Thrusters and joint motors between the commands and the robot (spec §9).

The thesis applies every command at once and without limit (its 4.1); its
6.2 asks for actuator dynamics, saturation and power. Each thruster here

1. ignores a command inside its dead band (``|u| < dead_band``: no thrust),
2. saturates at its asymmetric limits ``thrust_min <= T <= thrust_max``
   (forward along its direction ``beta``, positive ``u_T``), and
3. follows the result through a first-order lag ``tau_T T_dot = T* - T``;

each joint motor saturates at ``+-joint_torque_max`` and lags with
``tau_J``. A lagged thrust or torque is a state of the plant, integrated with
the rest (:class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`); without a lag
the applied value is the shaped command itself. The plant's forward dynamics
sees the applied values, never the commands.

Power: a thruster draws ``P = c |T|^e`` [W] (``c`` forward or reverse, the
T200 fit of spec §9), a joint delivers ``|u_J q_dot|`` [W] mechanical.

:meth:`Actuators.of` makes the set of a robot from ``[actuators.<name>]`` in
``urdf/usm_params.toml`` (:class:`usm_dyn.plant.parameters.ActuatorSet`): ``ideal``
(the thesis, the default) or ``t200``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.parameters import ActuatorSet


class Actuators:
    """The thrusters and joint motors of one robot.

    Args:
        spec: The set's parameters (every thruster gets the thruster values,
            every joint the joint values).
        n_thrusters: ``m``.
        n_joints: ``n``.
    """

    def __init__(self, spec: ActuatorSet, n_thrusters: int, n_joints: int):
        self.spec = spec
        self.n_thrusters, self.n_joints = int(n_thrusters), int(n_joints)
        m, n = self.n_thrusters, self.n_joints
        self.thrust_min = np.full(m, spec.thrust_min)
        self.thrust_max = np.full(m, spec.thrust_max)
        self.dead_band = np.full(m, spec.dead_band)
        self.torque_max = np.full(n, spec.joint_torque_max)
        self._lag_T, self._lag_J = spec.thrust_time_constant > 0, spec.joint_time_constant > 0
        self._limited = bool(np.isfinite([spec.thrust_max, spec.thrust_min, spec.joint_torque_max]).any())
        # The QP's constant inputs (controllers.allocation), made once.
        self.qp_constants = (np.eye(m), np.zeros((0, m)), np.zeros(m, dtype=np.intc))

    @classmethod
    def of(cls, usm, name: str = "ideal") -> "Actuators":
        """The set ``name`` of the parameter file, for ``usm``'s thrusters and joints."""
        return cls(usm.params.actuator_set(name), usm.n_thrusters, usm.n_joints)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def ideal(self) -> bool:
        """Whether every command is applied at once and without limit (the thesis's actuators)."""
        s = self.spec
        return (
            s.thrust_max == np.inf
            and s.thrust_min == -np.inf
            and s.dead_band == 0
            and not self._lag_T
            and s.joint_torque_max == np.inf
            and not self._lag_J
        )

    @property
    def limited(self) -> bool:
        """Whether any thrust or torque limit is finite."""
        return self._limited

    @property
    def n_states(self) -> int:
        """The lagged thrusts (m, if lagged) then the lagged torques (n, if lagged)."""
        return self.n_thrusters * self._lag_T + self.n_joints * self._lag_J

    def initial_state(self) -> np.ndarray:
        """At rest: no thrust, no torque."""
        return np.zeros(self.n_states)

    # ------------------------------------------------------------ shaping
    def parameters(self) -> dict:
        """The set's numbers by name, as the laws below read them (and a generated
        plant takes them as inputs, :mod:`usm_dyn.codegen.generators.sil`):
        ``dead_band``, ``thrust_min``, ``thrust_max`` [N] (m), ``torque_max`` [N m] (n),
        and the lags' ``tau_T``, ``tau_J`` [s] of the lagged actuators. Made once (the
        numpy loop reads it at every evaluation of its right-hand side); not to be changed."""
        return self._parameters

    @cached_property
    def _parameters(self) -> dict:
        out = {
            "dead_band": self.dead_band,
            "thrust_min": self.thrust_min,
            "thrust_max": self.thrust_max,
            "torque_max": self.torque_max,
        }
        if self._lag_T:
            out["tau_T"] = np.array(self.spec.thrust_time_constant)
        if self._lag_J:
            out["tau_J"] = np.array(self.spec.joint_time_constant)
        return out

    def thrust_target(self, u_T_cmd, ops: Ops = NUMPY, p: dict | None = None):
        """``T*``: the command through the dead band and the limits [N] (``p``: :meth:`parameters`)."""
        p = self.parameters() if p is None else p
        u = ops.where(ops.abs(u_T_cmd) < p["dead_band"], 0.0 * u_T_cmd, u_T_cmd)
        return ops.fmin(ops.fmax(u, p["thrust_min"]), p["thrust_max"])

    def torque_target(self, u_J_cmd, ops: Ops = NUMPY, p: dict | None = None):
        """The joint command through its limits [N m]."""
        p = self.parameters() if p is None else p
        return ops.fmin(ops.fmax(u_J_cmd, -p["torque_max"]), p["torque_max"])

    def clip(self, u_T: np.ndarray, u_J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Thrusts and torques clipped to the limits (no dead band): what
        allocation may command (:class:`~usm_dyn.controllers.loop.allocation.ThrustAllocation`)."""
        return np.clip(u_T, self.thrust_min, self.thrust_max), self.torque_target(u_J)

    def saturated(self, u_T_cmd: np.ndarray, u_J_cmd: np.ndarray) -> np.ndarray:
        """Per actuator (m thrusters, then n joints; rows of commands too): whether its
        command lies at or beyond its limits (:func:`limits_reached`)."""
        over_T, over_J = limits_reached(u_T_cmd, u_J_cmd, self.parameters())
        return np.concatenate([over_T, over_J], axis=-1)

    # ----------------------------------------------------------- dynamics
    def _split(self, state):
        m = self.n_thrusters * self._lag_T
        return state[:m], state[m:]

    def applied(self, state, u_T_cmd, u_J_cmd, ops: Ops = NUMPY, p: dict | None = None):
        """``(u_T, u_J)`` that the robot receives [N, N m]: the lag states, or
        the shaped commands where there is no lag."""
        s_T, s_J = self._split(state)
        return (
            (s_T.copy() if ops is NUMPY else s_T) if self._lag_T else self.thrust_target(u_T_cmd, ops, p),
            (s_J.copy() if ops is NUMPY else s_J) if self._lag_J else self.torque_target(u_J_cmd, ops, p),
        )

    def rates(self, state, u_T_cmd, u_J_cmd, ops: Ops = NUMPY, p: dict | None = None):
        """Derivative of the lag states [N/s, N m/s]: ``(T* - T) / tau_T``, ``(tau* - tau) / tau_J``."""
        p = self.parameters() if p is None else p
        s_T, s_J = self._split(state)
        parts = []
        if self._lag_T:
            parts.append((self.thrust_target(u_T_cmd, ops, p) - s_T) / p["tau_T"])
        if self._lag_J:
            parts.append((self.torque_target(u_J_cmd, ops, p) - s_J) / p["tau_J"])
        return ops.concat(parts) if parts else ops.empty()

    # -------------------------------------------------------------- power
    def thruster_power(self, u_T: np.ndarray) -> np.ndarray:
        """Electrical power of each thruster at thrust ``u_T`` [W], spec §9:
        ``c_f |T|^e`` forward, ``c_r |T|^e`` reverse (``u_T`` may be a batch)."""
        s = self.spec
        coefficient = np.where(u_T >= 0, s.power_forward, s.power_reverse)
        return coefficient * np.abs(u_T) ** s.power_exponent

    @staticmethod
    def joint_power(u_J: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """Mechanical power of each joint motor, ``|u_J q_dot|`` [W]."""
        return np.abs(u_J * q_dot)

    def power(self, u_T: np.ndarray, u_J: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        """Total power, electrical plus mechanical [W] (one value, or one per row of a batch)."""
        return self.thruster_power(u_T).sum(axis=-1) + self.joint_power(u_J, q_dot).sum(axis=-1)

    def describe(self) -> dict:
        from dataclasses import asdict

        return {**asdict(self.spec), "states": self.n_states}


#: How close to a limit a command counts as at it [-, relative]: a command the
#: allocation puts exactly at a limit is saturated.
LIMIT_TOLERANCE = 1e-9


def limits_reached(u_T_cmd, u_J_cmd, p: dict, ops: Ops = NUMPY):
    """``(thrusters, joints)``: 1 (True) where a command lies at or beyond its limit
    (within :data:`LIMIT_TOLERANCE`), 0 elsewhere; ``p`` holds ``thrust_min``,
    ``thrust_max`` [N] and ``torque_max`` [N m] (:meth:`Actuators.parameters`)."""
    keep = 1 - LIMIT_TOLERANCE
    over_T = ops.fmax(u_T_cmd >= p["thrust_max"] * keep, u_T_cmd <= p["thrust_min"] * keep)
    return over_T, ops.abs(u_J_cmd) >= p["torque_max"] * keep


def any_limit_reached(u_T_cmd, u_J_cmd, p: dict, ops: Ops = NUMPY):
    """1 (True) when any command lies at or beyond its limit (:func:`limits_reached`): what
    stops a controller's integrators and adaptation (spec §11, conditional integration)."""
    over_T, over_J = limits_reached(u_T_cmd, u_J_cmd, p, ops)
    return ops.fmax(ops.largest(over_T), ops.largest(over_J))

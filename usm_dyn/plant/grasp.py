"""A grasp that can be lost: the valve as a body of its own, held by a gripper that slips and opens (spec §12).

The thesis's grip never slips and never lets go (:class:`~usm_dyn.plant.contact.Valve`:
the valve turns with the end-effector's roll). Spec §12 replaces it, with
``--grasp realistic``, by :class:`Grasp`:

- **The valve is a body**: its angle ``phi_v`` and rate ``w_v`` are states,
  ``J_v w_v_dot = -k_mu w_v - lock_on k_lock (phi_v - phi_stick) + m_g`` with
  ``m_g`` the moment the grip transmits (the stuck valve's elastic lock of
  spec §6, latched from the valve's own angle).
- **The grip, while engaged**, is a torsional spring-damper about the valve
  axis between the end-effector's roll and the valve, and a translational one
  that holds the end-effector frame's origin on the handle (all three axes;
  it replaces the one-sided wall):

  ``m* = k_g e + d_g (phi_ee_dot - w_v)``, ``e = phi_ee - phi_v - delta - delta_0``,
  ``m_g = clip(m*, -m_max, m_max)``, ``f_g = k_p (p_ee - p_h) + d_p v_ee``,

  ``phi_ee`` the end-effector's twist angle about the axis
  (:func:`~usm_dyn.plant.contact.valve_angle`), ``phi_ee_dot = g . omega_ee``
  its exact rate, and ``m_g g`` the moment the end-effector exerts
  (:func:`~usm_dyn.plant.contact.twist_rate_gradient`: ``g`` is the axis while
  the end-effector turns about it only, and the spring then stores exactly
  the work done on it), ``p_h`` the handle. **Slip** is
  Coulomb's: where ``|m*|`` would exceed ``m_max`` the transmitted moment stays
  at ``m_max`` and the grip's rest angle ``delta`` (a state) moves, at
  ``delta_dot = (m* - m_g) / d_g``: the moment the damper would add beyond
  ``m_max`` is spent sliding, so ``m_g`` is continuous and never above
  ``m_max``. ``delta_0`` is the relative angle latched when the grip closes
  (so closing gives no jump).
- **Loss of contact**: when the handle's offset ``|p_ee - p_h|`` reaches
  ``d_max`` the grip opens (a state event, located by the integrator) and
  transmits nothing. It closes again (re-grasp) once the end-effector has
  stayed within ``regrasp_distance`` and ``regrasp_angle`` of the handle at a
  speed below ``regrasp_speed`` for ``regrasp_hold`` [s]: an event starts the
  timer, another one stops it, and a third, the timer running out, closes the grip.
- **A gripper fault** (``fault_time``) opens the grip whatever the controller
  does, and lets it close again from ``fault_time + fault_duration``.

The wrench is written once against :mod:`usm_dyn.ops`; the switching is a
latched input (``grip_on``, ``delta_0``) that changes only where the
integration restarts. What a run latched lives in the run's contact state.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.contact import ContactTerm, EndEffectorMotion, _unit, axial_damping, twist_rate_gradient, valve_angle
from usm_dyn.plant.events import StateEvent, held_condition, latched_at
from usm_dyn.plant.parameters import point3, positive_number, set_positive_fields

#: The grasps of thesis-valve (``--grasp``): the thesis's grip and wall, or spec §12's.
GRASPS: tuple[str, ...] = ("ideal", "realistic")

#: Spec §12's gripper fault: the grip opens at this time [s] (``--grip-fault``).
FAULT_TIME = 40.0

#: Recorded grip state: the grip transmits nothing.
GRIP_OPEN = 0
#: Recorded grip state: the grip holds the handle.
GRIP_ENGAGED = 1
#: Recorded grip state: the grip holds the handle, its moment at ``m_max``.
GRIP_SLIPPING = 2


def _wrap(angle, ops: Ops = NUMPY):
    """``angle`` wrapped to (-pi, pi] [rad]."""
    return ops.atan2(ops.sin(angle), ops.cos(angle))


@dataclass(frozen=True)
class GraspParameters:
    """The realistic grasp of spec §12 and the valve it holds (spec §6).

    Attributes:
        J_v: Valve inertia about its axis [kg m^2]. Spec §6: 3.
        k_mu: Valve viscous friction [N m s/rad]. Spec §6: 450.
        axis: Valve axis, inertial frame (normalised). Spec §6: x.
        handle: The handle: where the grip holds the end-effector frame's origin [m]. Spec §6: the origin.
        stuck_time: From this time the valve's shaft locks elastically (None: never) [s].
        k_lock: Stiffness of the lock [N m/rad]. Spec §6: 1000.
        k_g: Torsional stiffness of the grip [N m/rad]. Spec §12: 200.
        d_g: Torsional damping of the grip [N m s/rad]. Spec §12: 20.
        k_p: Translational stiffness of the grip [N/m]. Spec §12: 2000.
        d_p: Translational damping of the grip [N s/m]. Spec §12: 200.
        m_max: Largest moment the grip transmits before it slips [N m]. Spec §12: 10.
        d_max: Handle offset at which the grip opens [m]. Spec §12: 0.03.
        regrasp_distance: Re-grasp: largest offset from the handle [m]. Spec §12: 0.005.
        regrasp_angle: Re-grasp: largest relative roll [rad]. Spec §12: 0.02.
        regrasp_speed: Re-grasp: largest speed of the end-effector [m/s]. Spec §12: 0.02.
        regrasp_hold: Re-grasp: how long the three must hold [s]. Spec §12: 0.2.
        fault_time: A gripper fault opens the grip at this time (None: no fault) [s]. Spec §12: 40.
        fault_duration: The grip may close again this long after the fault [s]. Spec §12: 1.
    """

    J_v: float = 3.0
    k_mu: float = 450.0
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    handle: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stuck_time: float | None = None
    k_lock: float = 1000.0
    k_g: float = 200.0
    d_g: float = 20.0
    k_p: float = 2000.0
    d_p: float = 200.0
    m_max: float = 10.0
    d_max: float = 0.03
    regrasp_distance: float = 0.005
    regrasp_angle: float = 0.02
    regrasp_speed: float = 0.02
    regrasp_hold: float = 0.2
    fault_time: float | None = None
    fault_duration: float = 1.0

    def __post_init__(self) -> None:
        units = {
            "J_v": "kg m^2",
            "k_mu": "N m s/rad",
            "k_lock": "N m/rad",
            "k_g": "N m/rad",
            "d_g": "N m s/rad",
            "k_p": "N/m",
            "d_p": "N s/m",
            "regrasp_hold": "s",
            "fault_duration": "s",
        }
        set_positive_fields(self, "grasp", units, allow_zero=True)
        for name, unit in (
            ("m_max", "N m"),
            ("d_max", "m"),
            ("regrasp_distance", "m"),
            ("regrasp_angle", "rad"),
            ("regrasp_speed", "m/s"),
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):  # inf allowed: a grip that never slips or opens
                raise ParameterError(f"grasp {name} [{unit}]: expected a number > 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.d_g == 0 and math.isfinite(self.m_max):
            raise ParameterError("grasp d_g: a grip that slips (finite m_max) needs d_g > 0 [N m s/rad]")
        if self.d_max <= self.regrasp_distance:
            raise ParameterError(
                f"grasp d_max = {self.d_max:g} m: expected more than the re-grasp distance "
                f"({self.regrasp_distance:g} m), or the grip would open where it closes"
            )
        object.__setattr__(self, "axis", tuple(_unit("grasp axis", self.axis).tolist()))
        object.__setattr__(self, "handle", point3("grasp handle", self.handle))
        for name in ("stuck_time", "fault_time"):
            if getattr(self, name) is not None:
                object.__setattr__(
                    self, name, positive_number(f"grasp {name} [s]", getattr(self, name), allow_zero=True)
                )


class Grasp(ContactTerm):
    """The valve as a body, held by the grasp of spec §12 (see the module docstring).

    Its states are ``[phi_v, w_v, delta]``: the valve's angle [rad] and rate
    [rad/s], and the grip's rest angle, moved by slip [rad].
    """

    name = "grasp"
    n_states = 3

    def __init__(self, params: GraspParameters | None = None):
        self.params = params or GraspParameters()
        self._axis = np.array(self.params.axis)
        self._handle = np.array(self.params.handle)

    def law_parameters(self):
        g = self.params
        scalars = ("J_v", "k_mu", "k_lock", "k_g", "d_g", "k_p", "d_p", "m_max")
        return {
            **{k: np.array(getattr(g, k)) for k in scalars},
            "axis": self._axis.copy(),
            "handle": self._handle.copy(),
        }

    def wrench_channels(self) -> np.ndarray:
        """The handle's spring-damper pushes back along every axis; the grip's moment acts
        about the valve axis (along the twist angle's gradient, which the axis is at rest)."""
        return np.concatenate([np.ones(3, dtype=bool), self._axis != 0])

    def damping(self) -> np.ndarray:
        """``k_mu a a^T`` in the moment block: the valve's viscosity, which a slow turn meets
        through the engaged grip (its springs are stiff against it; :func:`~usm_dyn.plant.contact.axial_damping`)."""
        return axial_damping(self.params.k_mu, self._axis)

    # ------------------------------------------------------------ the law
    def input_names(self):
        return ("grip_on", "delta_0", "lock_on", "phi_stick")

    @staticmethod
    def grip_at(state: dict, t: float) -> tuple[float, float]:
        """``(grip_on, delta_0)`` in force at ``t`` [s]: the last switch of the run's ``state`` at or
        before ``t`` (a switch's own time belongs to it). The history, not the last switch, so
        that a run's signals, recorded after it, see the grip as it was at each output time."""
        return latched_at(state.get("switches", ()), t, (1.0, 0.0))

    @staticmethod
    def _switch(state: dict, t: float, grip_on: float, delta_0: float = 0.0) -> None:
        state.setdefault("switches", []).append((float(t), float(grip_on), float(delta_0)))
        state["grip_on"] = float(grip_on)
        state.setdefault("openings" if grip_on == 0 else "closings", []).append(float(t))

    def time_inputs(self, t, state):
        """``grip_on`` (1 engaged, 0 open) and ``delta_0`` [rad] (the relative roll latched at the
        last closing) in force at ``t``, ``lock_on`` and ``phi_stick`` [rad] (the stuck valve's lock)."""
        locked = self.params.stuck_time is not None and t > self.params.stuck_time
        grip_on, delta_0 = self.grip_at(state, t)
        return {
            "grip_on": np.array(grip_on),
            "delta_0": np.array(delta_0),
            "lock_on": np.array(1.0 if locked else 0.0),
            "phi_stick": np.array(float(state.get("phi_stick", 0.0)) if locked else 0.0),
        }

    @staticmethod
    def _transmitted(p, motion, inputs, xs, ops):
        """``(m*, m_g, g)``: the trial moment and the one the grip transmits [N m], and the
        gradient of the end-effector's roll (:func:`~usm_dyn.plant.contact.twist_rate_gradient`)."""
        R = motion.R_ee_to_world
        gradient = twist_rate_gradient(p["axis"], R, ops)
        e = _wrap(valve_angle(p["axis"], R, ops) - xs[0] - xs[2] - inputs["delta_0"], ops)
        trial = p["k_g"] * e + p["d_g"] * (ops.dot(gradient, motion.twist_world[3:]) - xs[1])
        return trial, inputs["grip_on"] * ops.fmin(ops.fmax(trial, -p["m_max"]), p["m_max"]), gradient

    @classmethod
    def wrench_expression(cls, p, motion, inputs, ops, xs=None):
        """``[grip_on (k_p (p_ee - p_h) + d_p v_ee); m_g g]``: what the end-effector exerts on the
        handle (``g`` is the valve axis while the end-effector turns about it only)."""
        _, m_g, gradient = cls._transmitted(p, motion, inputs, xs, ops)
        force = inputs["grip_on"] * (p["k_p"] * (motion.position - p["handle"]) + p["d_p"] * motion.twist_world[:3])
        return ops.concat([force, m_g * gradient])

    @classmethod
    def rates_expression(cls, p, motion, inputs, xs, ops):
        """``[w_v, w_v_dot, delta_dot]`` (the module docstring)."""
        trial, m_g, _ = cls._transmitted(p, motion, inputs, xs, ops)
        lock = inputs["lock_on"] * p["k_lock"] * _wrap(xs[0] - inputs["phi_stick"], ops)
        w_v_dot = (-p["k_mu"] * xs[1] - lock + m_g) / p["J_v"]
        slip = inputs["grip_on"] * (trial - m_g) / ops.fmax(p["d_g"], 1e-300)
        return ops.concat([xs[1], w_v_dot, slip])

    @classmethod
    def signals_expression(cls, p, motion, ops, xs=None, inputs=None):
        """The valve's angle and rate, the transmitted moment, the handle's offset and the grip's
        state (:data:`GRIP_OPEN`, :data:`GRIP_ENGAGED`, :data:`GRIP_SLIPPING`)."""
        trial, m_g, _ = cls._transmitted(p, motion, inputs, xs, ops)
        offset = motion.position - p["handle"]
        slipping = ops.abs(trial) > p["m_max"]
        return {
            "valve_angle": xs[0],
            "valve_rate": xs[1],
            "grip_moment": m_g,
            "grip_offset": ops.sqrt(ops.dot(offset, offset)),
            "grip_state": inputs["grip_on"] * (1.0 + slipping),
        }

    # -------------------------------------------------------- the run's state
    def initial_state(self, motion: EndEffectorMotion) -> np.ndarray:
        """The valve at the end-effector's roll and rate, the grip at rest (no slip yet)."""
        return np.array(
            [float(valve_angle(self._axis, motion.R_ee_to_world)), float(self._axis @ motion.twist_world[3:]), 0.0]
        )

    @property
    def breakpoints(self):
        g = self.params
        out = [] if g.stuck_time is None else [g.stuck_time]
        if g.fault_time is not None:
            out += [g.fault_time, g.fault_time + g.fault_duration]
        return tuple(out)

    def _relative_roll(self, motion: EndEffectorMotion, xs) -> float:
        return float(_wrap(valve_angle(self._axis, motion.R_ee_to_world) - xs[0]))

    def on_breakpoint(self, t, motion, state, xs=None):
        """Latch the stuck valve's lock angle, and open the grip at a gripper fault."""
        g = self.params
        state.setdefault("grip_on", 1.0)
        if g.stuck_time is not None and t >= g.stuck_time and "phi_stick" not in state:
            state["phi_stick"] = float(xs[0])
        if g.fault_time is not None and t >= g.fault_time and not state.get("faulted"):
            state.update(faulted=True, regrasp_from=None)
            self._switch(state, t, 0.0)

    def regrasp_margin(self, motion: EndEffectorMotion, xs) -> float:
        """``max(offset / distance, |relative roll| / angle, speed / speed limit) - 1``:
        negative where the end-effector may re-grasp the handle (spec §12) [-]."""
        g = self.params
        offset = float(np.linalg.norm(motion.position - self._handle))
        speed = float(np.linalg.norm(motion.twist_world[:3]))
        ratios = (
            offset / g.regrasp_distance,
            abs(self._relative_roll(motion, xs)) / g.regrasp_angle,
            speed / g.regrasp_speed,
        )
        return max(ratios) - 1.0

    def events(self, t, state, observe, now):
        """While engaged: the handle's offset reaching ``d_max`` opens the grip. While open (and
        past a fault's duration): the re-grasp condition (:meth:`regrasp_margin`) starting or
        breaking starts or stops a timer, and the timer running out closes the grip, with the
        relative roll latched as ``delta_0`` so that the moment does not jump."""
        g = self.params
        if state.get("grip_on", 1.0):
            if not math.isfinite(g.d_max):
                return ()

            def offset(t, z):
                motion, _ = observe(z)
                return float(np.linalg.norm(motion.position - self._handle)) - g.d_max

            def open_grip(t, z):
                state["regrasp_from"] = None
                self._switch(state, t, 0.0)
                return z, ()

            return (StateEvent(offset, +1, open_grip, "the grip opens"),)
        if g.fault_time is not None and t < g.fault_time + g.fault_duration:
            return ()  # the faulty gripper cannot close yet (its breakpoint re-arms this)

        def margin(t, z):
            return self.regrasp_margin(*observe(z))

        def close_grip(t, z):
            motion, xs = observe(z)
            self._switch(state, t, 1.0, self._relative_roll(motion, xs) - float(xs[2]))
            return z, ()

        return held_condition(
            t,
            state,
            "regrasp_from",
            margin,
            self.regrasp_margin(*now),
            g.regrasp_hold,
            close_grip,
            "the re-grasp condition",
        )

    def kinetic_energy(self, xs) -> float:
        """``1/2 J_v w_v^2`` [J]."""
        return 0.5 * self.params.J_v * float(xs[1]) ** 2

    def potential_energy(self, t: float, motion: EndEffectorMotion, state: dict, xs) -> float:
        """The grip's springs ``1/2 k_g e^2 + 1/2 k_p |p_ee - p_h|^2`` while engaged, and the lock's [J]."""
        g, inputs = self.params, self.time_inputs(t, state)
        e = float(_wrap(valve_angle(self._axis, motion.R_ee_to_world) - xs[0] - xs[2] - inputs["delta_0"]))
        d = motion.position - self._handle
        grip = float(inputs["grip_on"]) * (0.5 * g.k_g * e**2 + 0.5 * g.k_p * float(d @ d))
        lock = float(inputs["lock_on"]) * 0.5 * g.k_lock * float(_wrap(xs[0] - inputs["phi_stick"])) ** 2
        return grip + lock

    def describe(self, state: dict | None = None) -> dict:
        state = state or {}
        return {
            "type": self.name,
            **asdict(self.params),
            "lock_angle": state.get("phi_stick"),
            "openings": list(state.get("openings", [])),
            "closings": list(state.get("closings", [])),
        }

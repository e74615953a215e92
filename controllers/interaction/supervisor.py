"""A supervisor for interaction control on a grasp that can be lost (spec §12).

An interaction controller (IC, FC) that turns a valve through a gripper must notice when
the grip lets go or slips, stop what integrates an effect it no longer has, hold still at
the handle, and take the task up again once the gripper holds. :class:`ContactSupervisor`
does it from the controller's own signals: the measured wrench ``h_m`` (the sensor's, with
its noise), the end-effector's pose and twist, and what the controller knows of the
gripper and the valve (their data-sheet values, :class:`SupervisorParameters`).

**What it expects.** While the grip holds, it transmits the force of its translational
spring-damper, ``k_p (p_ee - p_h) + d_p v_ee``, and a moment about the valve axis that
the torsional spring-damper ``(k_g, d_g)`` in series with the viscous valve ``k_mu``
makes of the end-effector's rate ``w_ee`` about the axis: with the valve's inertia left
out (``J_v / k_mu`` = 7 ms), ``m = k_mu w_ee (1 + (d_g / k_g) s) / (1 + T_g s)``,
``T_g = (k_mu + d_g) / k_g`` (2.35 s: the spring winds up before the valve turns), that
is ``k_mu (r w_ee + (1 - r) y)`` with ``r = d_g / (k_mu + d_g)`` and ``T_g y_dot = w_ee - y``
(one state). The supervisor passes this expected wrench ``h_e`` through the sensor's own
low-pass filter (six states), so that it compares like with like.

**Its modes** are switched by state events that the integrator locates
(:mod:`usm_dyn.plant.events`, as the grip's own), and latched as inputs of the outer loop
(``mode``, ``hold``, ``task_time``):

- :data:`MODE_TASK`: the law runs on a grip that has proved it holds.
- :data:`MODE_LOST`, the grip has let go: the measured wrench has fallen to the noise
  level, ``|h_m| < theta``, while the expected one is well above it, ``|h_e| > 2 theta``,
  and it fell abruptly: its recent level ``q`` (one state, the measured wrench's norm
  through a low-pass of 0.2 s: ``0.2 q_dot = |h_m| - q``) is still above ``2 theta``
  (a wrench that falls slowly, at ``c`` N/s, keeps ``q`` within ``0.2 c`` of itself). A
  grip that holds cannot measure nothing while the end-effector pulls on the handle or
  turns the valve; one that opens drops its wrench within the sensor's constant. The last condition keeps a stuck valve,
  which the expected (free-valve) moment does not know, from looking lost when a force
  law's commanded moment returns slowly to zero. (At rest, both grips measure nothing: a
  loss is then undetectable, and harmless.)
- :data:`MODE_SLIPPING`: the measured moment about the axis is at the grip's limit,
  ``|m_m| > m_max - theta``.
- :data:`MODE_RESUMING`: the law runs again on a grip that has not yet proved it holds
  (``|h_m| > 2 theta``, which makes it :data:`MODE_TASK`): the loss rule then does
  without its last condition, since nothing was there to fall.
- :data:`MODE_ABANDONED`: the grip slipped ``1 + slip_retries`` times: the valve resists
  more than the grip transmits; the supervisor holds to the end of the run (what to do
  next is the operator's).

While lost, slipping or abandoned, the task's clock stops (the reference and a force
law's desired wrench are read at ``task_time``, and the reference filter's states stop),
so do the law's own states (IC's integral, FC's desired pose and force integral) and the
motion law's (AIDC's update, :func:`~usm_dyn.controllers.loop.wiring.controller_side`),
and the outer loop's output is the **hold pose**, which reaches the motion loop through
the command filter: it starts at the command the motion loop tracks at the switch (so
nothing jumps) and re-approaches, along a half cosine over ``approach_time`` (1 s), its
target: the handle's position, and the end-effector's orientation turned about the axis
to the valve's angle. After a loss that angle is a model valve's, driven by the measured
moment (two states,
``J_v w_hat_dot = -k_mu w_hat + m_m``, ``phi_hat_dot = w_hat``): with the grip open the
measured moment is zero and the model valve stops where the true one does (in
``J_v / k_mu`` = 7 ms). While the grip is believed to hold (the task, resuming), the angle also
follows the held grip's, the end-effector's roll less the grip's twist ``m_m / k_g``, at
:data:`GRIP_TRACKING_RATE`: a valve that stops (a stuck valve, whose lock the measured moment
would otherwise explain as a turning rate) does not carry it away. After a slip it is the
relaxed grip, the end-effector turned back by ``m_m / k_g``, so that the controller stops pushing.

**Resuming.** From lost or slipping: once the end-effector has stayed within the
gripper's re-grasp tolerances of the hold pose for ``resume_hold`` [s] (twice the
gripper's own 0.2 s, so that it has closed), the task resumes where its clock stopped,
the law's states going on from where they stopped, but for its integral, set so that its
output is the hold pose (a bumpless return,
:meth:`~usm_dyn.controllers.interaction.outer_loop.OuterLoop.rebased_law_state`), and a
force law's command rises again from the measured wrench over ``approach_time``
(:meth:`ContactSupervisor.resumed_wrench`): the force law restarts without a jump. If the
gripper has not closed (a fault that lasts), the loss is detected again as soon as the law pulls.

**The threshold rule.** ``theta = max(threshold_min, noise_factor sigma_f)``, with
``sigma_f`` the largest stationary standard deviation of the sensor's output noise
(:func:`filtered_noise_std`: exact for the sensor's model, white samples linearly
interpolated through its first-order filter). With ``noise_factor = 10`` the norm of the
six noise components exceeds ``theta`` with a probability of about 1e-19 per sample (chi
squared, six degrees of freedom, at 100), so the noise alone triggers neither rule. For
the spec sensor (0.05 s, 100 Hz samples) ``sigma_f = 0.30 sigma``: ``theta = 1.5`` N, N m
at ``--sensor-noise 0.5``. Without noise ``theta = threshold_min = 0.5`` N, N m, which
bounds what the expected wrench leaves out (the grip's torsional damper, the valve's inertia).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY, Ops, euler_xyz, rotation_xyz
from usm_dyn.plant.contact import EndEffectorMotion, _unit, valve_angle
from usm_dyn.plant.events import StateEvent, held_condition, latched_at
from usm_dyn.plant.grasp import GraspParameters
from usm_dyn.plant.parameters import point3, positive_number, set_positive_fields
from usm_dyn.plant.sensor import SensorParameters

#: The supervisor's mode: the task runs, on a grip that has proved it holds.
MODE_TASK = 0
#: The supervisor's mode: the task runs again, on a grip that has not yet proved it holds.
MODE_RESUMING = 1
#: The supervisor's mode: the grip has let go; holding at the handle.
MODE_LOST = 2
#: The supervisor's mode: the grip slipped; holding the relaxed grip.
MODE_SLIPPING = 3
#: The supervisor's mode: the grip slipped once more than its retries; holding to the end.
MODE_ABANDONED = 4
#: The modes by value, as the run's metadata names them.
MODE_NAMES: dict[int, str] = {
    MODE_TASK: "task",
    MODE_RESUMING: "resuming",
    MODE_LOST: "lost",
    MODE_SLIPPING: "slipping",
    MODE_ABANDONED: "abandoned",
}
#: The time constant of the measured wrench's recent level [s] (the loss rule's last condition).
LEVEL_MEMORY = 0.2

#: The rate at which the model valve's angle follows the held grip's while the grip is believed
#: to hold (the task, resuming) [1/s]. Its bias on a stuck valve is ``m_m / (k_mu rate)`` (0.013 rad
#: at 6 N m), where the moment-driven model alone drifts without bound; slow against the 0.1 s a
#: loss takes to detect, in which the end-effector, let go, turns away from the valve (at 10 /s the
#: estimate followed it beyond the 0.02 rad re-grasp tolerance and the grip never closed again).
GRIP_TRACKING_RATE = 1.0


@dataclass(frozen=True)
class _Latched:
    """A switch's latched values (:meth:`ContactSupervisor._latched`): the mode, the switch's time
    (-1 before any) [s], the clock's offset and stop [s], the hold's start and target and the
    measured wrench [m, rad; N, N m]."""

    mode: int
    since: float
    offset: float
    stop: float
    start: np.ndarray
    target: np.ndarray
    wrench: np.ndarray


def _half_cosine(s: float) -> tuple[float, float]:
    """``(0.5 (1 - cos(pi s)), d/ds)`` with ``s`` clipped to [0, 1]."""
    if s <= 0.0 or s >= 1.0:
        return (0.0 if s <= 0.0 else 1.0), 0.0
    return 0.5 * (1.0 - math.cos(math.pi * s)), 0.5 * math.pi * math.sin(math.pi * s)


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def filtered_noise_std(noise_std, time_constant: float, sample_period: float) -> np.ndarray:
    """Stationary standard deviation of the sensor's output noise [N, N m] (6,), at its samples.

    The sensor (:mod:`usm_dyn.plant.sensor`) filters white samples of standard deviation
    ``sigma`` at ``T`` linearly interpolated, through ``tau h_dot = n - h``. Over one period the
    filter is exact: ``h_{k+1} = a h_k + b0 n_k + b1 n_{k+1}``, ``a = exp(-T/tau)``,
    ``b1 = 1 - (tau/T)(1 - a)``, ``b0 = 1 - a - b1``, whose stationary variance is
    ``sigma^2 (b0^2 + b1^2 + 2 a b0 b1) / (1 - a^2)``.

    Args:
        noise_std: ``sigma``, one or six values [N, N m].
        time_constant: ``tau`` [s].
        sample_period: ``T`` [s].
    """
    tau = positive_number("sensor time constant [s]", time_constant)
    T = positive_number("sensor sample period [s]", sample_period)
    a = math.exp(-T / tau)
    b1 = 1.0 - (tau / T) * (1.0 - a)
    b0 = 1.0 - a - b1
    gain = math.sqrt((b0 * b0 + b1 * b1 + 2.0 * a * b0 * b1) / (1.0 - a * a))
    return gain * np.broadcast_to(np.asarray(noise_std, dtype=float), (6,)).copy()


@dataclass(frozen=True)
class SupervisorParameters:
    """What the supervisor knows of the gripper, the valve and the sensor, and its rule.

    Attributes:
        handle: The handle's position [m] (the task's).
        axis: The valve axis, inertial frame (normalised) [-].
        k_p: The grip's translational stiffness [N/m].
        d_p: The grip's translational damping [N s/m].
        k_g: The grip's torsional stiffness [N m/rad].
        d_g: The grip's torsional damping [N m s/rad].
        k_mu: The valve's viscous friction [N m s/rad].
        J_v: The valve's inertia about its axis [kg m^2].
        m_max: The moment at which the grip slips [N m].
        regrasp_distance: The gripper's re-grasp tolerance on the handle's offset [m].
        regrasp_angle: Its tolerance on the relative roll [rad].
        regrasp_speed: Its tolerance on the end-effector's speed [m/s].
        resume_hold: How long the end-effector must stay within them before the task resumes [s].
        approach_time: How long the hold pose takes from the command at a switch to its target [s].
        slip_retries: How many times the task resumes after a slip before it is abandoned [-].
        sensor_time_constant: The sensor's filter constant [s].
        threshold: ``theta`` of the detection rules [N, N m] (:meth:`for_grasp` derives it).
    """

    handle: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    k_p: float = 2000.0
    d_p: float = 200.0
    k_g: float = 200.0
    d_g: float = 20.0
    k_mu: float = 450.0
    J_v: float = 3.0
    m_max: float = 10.0
    regrasp_distance: float = 0.005
    regrasp_angle: float = 0.02
    regrasp_speed: float = 0.02
    resume_hold: float = 0.4
    approach_time: float = 1.0
    slip_retries: int = 2
    sensor_time_constant: float = 0.05
    threshold: float = 0.5

    def __post_init__(self) -> None:
        units = {
            "k_p": "N/m",
            "k_g": "N m/rad",
            "k_mu": "N m s/rad",
            "J_v": "kg m^2",
            "m_max": "N m",
            "regrasp_distance": "m",
            "regrasp_angle": "rad",
            "regrasp_speed": "m/s",
            "resume_hold": "s",
            "approach_time": "s",
            "sensor_time_constant": "s",
            "threshold": "N, N m",
        }
        set_positive_fields(self, "supervisor", units)
        set_positive_fields(self, "supervisor", {"d_p": "N s/m", "d_g": "N m s/rad"}, allow_zero=True)
        retries = self.slip_retries
        if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
            raise ParameterError(f"supervisor slip_retries: expected an integer >= 0, got {retries!r}")
        if not self.m_max > 2.0 * self.threshold:
            raise ParameterError(
                f"supervisor threshold {self.threshold:g} N m: expected below half the grip's m_max "
                f"({self.m_max:g} N m), or a slip could not be told from a loss"
            )
        object.__setattr__(self, "handle", point3("supervisor handle", self.handle))
        object.__setattr__(self, "axis", tuple(_unit("supervisor axis", self.axis).tolist()))

    @classmethod
    def for_grasp(
        cls,
        grasp: GraspParameters,
        sensor: SensorParameters,
        threshold_min: float = 0.5,
        noise_factor: float = 10.0,
    ) -> "SupervisorParameters":
        """The supervisor of a grasp (spec §12) measured by ``sensor`` (spec §6), with the
        threshold of the module docstring's rule.

        Args:
            grasp: The gripper and the valve (their data-sheet values).
            sensor: The force/torque sensor (its filter constant, its noise).
            threshold_min: The threshold without noise [N, N m].
            noise_factor: Times the largest filtered noise standard deviation [-].
        """
        threshold_min = positive_number("supervisor threshold_min [N, N m]", threshold_min)
        noise_factor = positive_number("supervisor noise_factor [-]", noise_factor)
        sigma_f = filtered_noise_std(sensor.noise_std, sensor.time_constant, sensor.sample_period)
        # what the supervisor knows of the gripper and the valve is the grasp's own values, by name
        known = {f.name for f in fields(cls)} & {f.name for f in fields(GraspParameters)}
        return cls(
            **{name: getattr(grasp, name) for name in known},
            resume_hold=2.0 * grasp.regrasp_hold if grasp.regrasp_hold > 0 else 0.4,
            sensor_time_constant=sensor.time_constant,
            threshold=max(threshold_min, noise_factor * float(sigma_f.max())),
        )


def expected_wrench(p: dict, motion: EndEffectorMotion, y, ops: Ops = NUMPY):
    """``h_e* = [k_p (p_ee - p_h) + d_p v_ee; k_mu (r w_ee + (1 - r) y) a]``: what a holding
    grip transmits (the module docstring) [N, N m], with ``y`` the lag state [rad/s], for numpy
    or casadi (``p``: :meth:`ContactSupervisor.parameters`)."""
    axis, r = p["sup_axis"], p["sup_d_g"] / (p["sup_k_mu"] + p["sup_d_g"])
    force = p["sup_k_p"] * (motion.position - p["sup_handle"]) + p["sup_d_p"] * motion.twist_world[:3]
    w_ee = ops.dot(axis, motion.twist_world[3:])
    return ops.concat([force, p["sup_k_mu"] * (r * w_ee + (1.0 - r) * y) * axis])


class ContactSupervisor:
    """The supervisor of the module docstring, for an outer loop
    (:class:`~usm_dyn.controllers.interaction.outer_loop.OuterLoop`'s ``supervisor``).

    Its states are ``[h_e (6), y, q, phi_hat, w_hat]``: the expected wrench through the sensor's
    filter [N, N m], the lag state of the expected moment [rad/s], the recent level of the
    measured wrench [N, N m], and the model valve's angle [rad] and rate [rad/s]. Its inputs,
    latched by its events, are ``mode`` (:data:`MODE_NAMES`), ``hold``, the hold pose [m, rad]
    (6, Euler XYZ), and ``task_time``, the task's clock [s] (:meth:`task_time`).
    What a run latched lives in the run's state (its ``"supervisor"`` part): the history of
    switches ``(t, t, mode, clock offset, clock stop, *start (6), *target (6), *wrench (6))``: the
    hold pose moves from ``start`` (the command at the switch) to ``target`` over
    ``approach_time``; ``wrench`` is the measured one where the task resumed.
    """

    n_states = 10

    def __init__(self, params: SupervisorParameters | None = None):
        self.params = params or SupervisorParameters()
        self._axis = np.array(self.params.axis)
        self._handle = np.array(self.params.handle)

    # ------------------------------------------------------------ the law
    def parameters(self) -> dict:
        """The numbers its rates read, by name (prefixed ``sup_``, beside the law's gains)."""
        g = self.params
        scalars = ("k_p", "d_p", "k_g", "d_g", "k_mu", "J_v", "sensor_time_constant")
        return {
            **{"sup_" + k: np.array(getattr(g, k)) for k in scalars},
            "sup_axis": self._axis.copy(),
            "sup_handle": self._handle.copy(),
        }

    @staticmethod
    def _latched(state: dict, t: float) -> tuple:
        """``(mode, clock offset, clock stop, hold (6))`` in force at ``t`` [s]."""
        values = latched_at(state.get("switches", ()), t, (-1.0, float(MODE_TASK), 0.0, -1.0, *[0.0] * 18))
        return _Latched(
            int(values[1]), values[0], values[2], values[3], *(np.array(values[k : k + 6]) for k in (4, 10, 16))
        )

    @staticmethod
    def holding(mode: int) -> bool:
        """Whether the supervisor holds in ``mode`` (the laws' states and the task's clock stop)."""
        return mode >= MODE_LOST

    def task_time(self, t: float, state: dict, now: _Latched | None = None) -> float:
        """The task's clock at ``t`` [s]: ``t`` less the time spent holding, stopped while holding
        (``now``: the switches latched at ``t``, if already looked up)."""
        now = now or self._latched(state, t)
        return (now.stop if self.holding(now.mode) else t) - now.offset

    def hold_pose(self, t: float, state: dict, now: _Latched | None = None) -> np.ndarray:
        """The hold pose at ``t`` [s] [m, rad]: from the command at the switch to the target over
        ``approach_time``, along a half cosine (so that it leaves and reaches at rest)."""
        now = now or self._latched(state, t)
        if not self.holding(now.mode):
            return now.target
        s, _ = _half_cosine((t - now.stop) / self.params.approach_time)
        return now.start + s * (now.target - now.start)

    def resumed_wrench(self, t: float, state: dict, h_d: np.ndarray, h_d_dot: np.ndarray, now: _Latched | None = None):
        """A force law's desired wrench ``(h_d, h_d_dot)`` [N, N m; N/s, N m/s] at ``t`` [s], which
        after a resumption rises from the wrench measured there to the task's over ``approach_time``
        (half cosine): the moment a freshly closed grip transmits is nothing, and a step of the
        command to the task's plateau would wind it past its slip."""
        now = now or self._latched(state, t)
        if now.mode not in (MODE_RESUMING, MODE_TASK) or now.since < 0:
            return h_d, h_d_dot  # holding, or never switched
        resumed = [sw for sw in state.get("switches", ()) if sw[0] <= t and sw[2] == MODE_RESUMING]
        if not resumed:
            return h_d, h_d_dot
        T = self.params.approach_time
        s, s_dot = _half_cosine((t - resumed[-1][0]) / T)
        h_at = np.array(resumed[-1][17:23])
        return h_at + s * (h_d - h_at), s * h_d_dot + (s_dot / T) * (h_d - h_at)

    def inputs(self, t: float, state: dict, now: _Latched | None = None) -> dict:
        """``mode``, ``hold`` [m, rad] and ``task_time`` [s] in force at ``t`` [s] from the run's ``state``."""
        now = now or self._latched(state, t)
        return {
            "mode": np.array(float(now.mode)),
            "hold": self.hold_pose(t, state, now),
            "task_time": np.array(self.task_time(t, state, now)),
        }

    def exogenous(self, t: float, state: dict, law_exogenous) -> dict:
        """An outer loop's time-dependent inputs at ``t`` [s] from the run's ``state``: its law's,
        ``law_exogenous(task_time)`` (a force law's command resumed, :meth:`resumed_wrench`), and
        :meth:`inputs`, from one look-up of the latched switches (this runs at every evaluation)."""
        now = self._latched(state, t)
        law = law_exogenous(self.task_time(t, state, now))
        if "h_d" in law:
            law["h_d"], law["h_d_dot"] = self.resumed_wrench(t, state, law["h_d"], law["h_d_dot"], now)
        return {**law, **self.inputs(t, state, now)}

    @staticmethod
    def freeze_expression(inputs: dict, ops: Ops = NUMPY):
        """1 while holding (lost, slipping, abandoned: the laws' states stop), else 0."""
        return inputs["mode"] > MODE_LOST - 0.5

    @staticmethod
    def rates_expression(p: dict, xs, motion: EndEffectorMotion, h_m, ops: Ops = NUMPY, engaged=1.0):
        """``[h_e_dot (6), y_dot, q_dot, phi_hat_dot, w_hat_dot]`` (the module docstring), for numpy or casadi;
        ``engaged`` (1 in the task and resuming, 0 while holding) turns on the model valve's tracking
        of the held grip's angle (:data:`GRIP_TRACKING_RATE`)."""
        tau = p["sup_sensor_time_constant"]
        h_e_dot = (expected_wrench(p, motion, xs[6], ops) - xs[:6]) / tau
        T_g = (p["sup_k_mu"] + p["sup_d_g"]) / p["sup_k_g"]
        y_dot = (ops.dot(p["sup_axis"], motion.twist_world[3:]) - xs[6]) / T_g
        # smooth (a peak detector's max would kink the rate at every noise sample)
        level_dot = (ops.sqrt(ops.dot(h_m, h_m)) - xs[7]) / LEVEL_MEMORY
        m_axis = ops.dot(p["sup_axis"], h_m[3:])
        w_hat_dot = (m_axis - p["sup_k_mu"] * xs[9]) / p["sup_J_v"]
        # the valve under a holding grip: the end-effector's roll less the grip's twist
        miss = valve_angle(p["sup_axis"], motion.R_ee_to_world, ops) - m_axis / p["sup_k_g"] - xs[8]
        phi_hat_dot = xs[9] + engaged * GRIP_TRACKING_RATE * ops.atan2(ops.sin(miss), ops.cos(miss))
        return ops.concat([h_e_dot, ops.concat([y_dot, level_dot, phi_hat_dot]), ops.concat([w_hat_dot])])

    @staticmethod
    def signals_expression(xs, inputs: dict) -> dict:
        """What a run records: the mode (:data:`MODE_NAMES`), the task's clock [s], the
        expected wrench through the sensor's filter [N, N m] and the model valve's angle [rad]."""
        return {
            "contact_mode": inputs["mode"],
            "task_time": inputs["task_time"],
            "h_ee_expected": xs[:6],
            "valve_angle_estimate": xs[8],
        }

    # -------------------------------------------------------- the run's state
    def initial_state(self, eta_ee0: np.ndarray) -> np.ndarray:
        """Nothing expected or measured yet, the model valve at the end-effector's roll and at rest."""
        phi0 = float(valve_angle(self._axis, rotation_xyz(np.asarray(eta_ee0[3:], dtype=float))))
        return np.concatenate([np.zeros(8), [phi0, 0.0]])

    def resumed_state(self, xs: np.ndarray, motion: EndEffectorMotion, h_m: np.ndarray) -> np.ndarray:
        """The supervisor's states where the task resumes: the expectation restarted from what is
        measured, and the lag state at zero: the valve stopped when the grip let go, and a grip
        that has just closed is relaxed (its moment is its damper's, ``r k_mu w_ee`` with ``y = 0``),
        which the expected moment of a grip that held all along is not."""
        out = np.array(xs, dtype=float)
        out[:6] = h_m
        out[6] = 0.0
        return out

    def _hold_pose(self, motion: EndEffectorMotion, valve: float) -> np.ndarray:
        """The handle's position, and the end-effector's orientation turned about the axis to ``valve`` [rad]."""
        turn = _wrap(valve - float(valve_angle(self._axis, motion.R_ee_to_world)))
        a = self._axis
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        R_turn = np.eye(3) + math.sin(turn) * K + (1.0 - math.cos(turn)) * (K @ K)
        return np.concatenate([self._handle, euler_xyz(R_turn @ motion.R_ee_to_world)])

    def _switch(self, state: dict, t: float, mode: int, hold=None, wrench=None) -> None:
        """Latch ``mode`` from ``t`` [s]: the task's clock stops on entering a holding mode and
        runs again, less the time held, on leaving it; ``hold = (start, target)`` [m, rad]
        (default: the last target, reached); ``wrench`` the measured one [N, N m] (default: the last)."""
        last = self._latched(state, t)
        offset, stop = last.offset, last.stop
        if self.holding(last.mode) and not self.holding(mode):
            offset += t - stop
        if self.holding(mode) and not self.holding(last.mode):
            stop = float(t)
        start, target = (last.target, last.target) if hold is None else hold
        wrench = last.wrench if wrench is None else wrench
        values = (float(t), float(t), float(mode), float(offset), float(stop))  # t twice: a latched value too
        record = (*values, *(float(v) for part in (start, target, wrench) for v in np.asarray(part, dtype=float)))
        state.setdefault("switches", []).append(record)
        state["mode"] = mode
        state.setdefault("detections", []).append((float(t), MODE_NAMES[mode]))

    def resume_margin(self, motion: EndEffectorMotion, hold: np.ndarray) -> float:
        """``max(offset / distance, |roll error| / angle, speed / speed limit) - 1`` against the
        hold pose: negative where the gripper can hold the handle [-]."""
        g = self.params
        roll = float(valve_angle(self._axis, motion.R_ee_to_world))
        target = float(valve_angle(self._axis, rotation_xyz(hold[3:])))
        ratios = (
            float(np.linalg.norm(motion.position - hold[:3])) / g.regrasp_distance,
            abs(_wrap(roll - target)) / g.regrasp_angle,
            float(np.linalg.norm(motion.twist_world[:3])) / g.regrasp_speed,
        )
        return max(ratios) - 1.0

    def loss_margin(self, h_m: np.ndarray, xs: np.ndarray, abrupt: bool = True) -> float:
        """``min(|h_e| - 2 theta, theta - |h_m|, q - 2 theta)``: positive where the grip has let go
        [N, N m] (without the last term unless ``abrupt``: a grip that has not proved it holds)."""
        theta = self.params.threshold
        out = min(float(np.linalg.norm(xs[:6])) - 2.0 * theta, theta - float(np.linalg.norm(h_m)))
        return min(out, float(xs[7]) - 2.0 * theta) if abrupt else out

    def slip_margin(self, h_m: np.ndarray) -> float:
        """``|m_m| - (m_max - theta)``: positive where the grip slips [N m]."""
        g = self.params
        return abs(float(self._axis @ h_m[3:])) - (g.m_max - g.threshold)

    def events(self, t: float, state: dict, observe, now, rebase) -> tuple:
        """The switches armed from ``t`` [s] (the module docstring).

        Args:
            observe: ``observe(z) -> (motion, h_m, xs, command)``: the end-effector's motion,
                the measured wrench, the supervisor's states and the command the motion loop
                tracks (the command filter's pose), off the loop's state ``z``.
            now: That at ``t``.
            rebase: ``rebase(t, z) -> z``: the loop's state with the law's states set so that
                its output equals the hold pose (a bumpless return to the task).
        """
        mode = state.get("mode", MODE_TASK)
        theta = self.params.threshold

        def switch_to(new: int, hold_of=None):
            def action(t, z):
                seen = observe(z)
                self._switch(state, t, new, None if hold_of is None else hold_of(*seen), seen[1])
                return (rebase(t, z) if new == MODE_RESUMING else z), ()

            return action

        def after_loss(motion, h_m, xs, command):
            return command, self._hold_pose(motion, float(xs[8]))

        def after_slip(motion, h_m, xs, command):
            relaxed = (
                float(valve_angle(self._axis, motion.R_ee_to_world)) - float(self._axis @ h_m[3:]) / self.params.k_g
            )
            return command, self._hold_pose(motion, relaxed)

        if mode in (MODE_TASK, MODE_RESUMING):
            abrupt = mode == MODE_TASK
            slips = sum(1 for _, name in state.get("detections", ()) if name == "slipping")
            on_slip = MODE_SLIPPING if slips < self.params.slip_retries + 1 else MODE_ABANDONED
            out = [
                StateEvent(
                    lambda t, z: self.loss_margin(*observe(z)[1:3], abrupt=abrupt),
                    +1,
                    switch_to(MODE_LOST, after_loss),
                    "the supervisor detects a loss",
                ),
                StateEvent(
                    lambda t, z: self.slip_margin(observe(z)[1]),
                    +1,
                    switch_to(on_slip, after_slip),
                    "the supervisor detects a slip",
                ),
            ]
            if not abrupt:
                if float(np.linalg.norm(now[1])) > 2.0 * theta:  # it already holds where the law resumed
                    self._switch(state, t, MODE_TASK)
                    return self.events(t, state, observe, now, rebase)
                proved = StateEvent(
                    lambda t, z: float(np.linalg.norm(observe(z)[1])) - 2.0 * theta,
                    +1,
                    switch_to(MODE_TASK),
                    "the grip proves it holds",
                )
                out.append(proved)
            return tuple(out)
        if mode not in (MODE_LOST, MODE_SLIPPING):
            return ()
        hold = self._latched(state, t).target
        return held_condition(
            t,
            state,
            "resume_from",
            lambda t, z: self.resume_margin(observe(z)[0], hold),
            self.resume_margin(now[0], hold),
            self.params.resume_hold,
            switch_to(MODE_RESUMING),
            "the end-effector at the hold pose",
        )

    def describe(self, state: dict | None = None) -> dict:
        """JSON-ready parameters, and a run's switches ``[t, mode]`` (from its ``state``)."""
        state = state or {}
        return {**asdict(self.params), "detections": [list(d) for d in state.get("detections", [])]}

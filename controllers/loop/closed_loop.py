"""The control framework of thesis figure 3.4, closed around the plant.

reference r(t) -> filter (3.1) -> differential IK (3.2-3.4) -> desired states
(4.1.1) -> dynamic controller -> thrust allocation (4.3) -> plant (2.48).

For interaction (thesis ch. 5, figures 5.2-5.3) an outer loop
(:mod:`usm_dyn.controllers.interaction.outer_loop`) sits between the filter and the IK, the
end-effector touches a :class:`~usm_dyn.plant.contact.Contact`, and a
:class:`~usm_dyn.plant.sensor.ForceTorqueSensor` measures the wrench.

Everything with memory is integrated in one ODE (spec: "integrated together
with the plant")::

    z = [x (plant), eta_f, eta_f_dot (filter), eta1_d, p_d, q_d, xc (controller),
         outer loop, sensor (h_ee_m)]

(the last three only when present). The IK is evaluated at the *desired*
configuration by default: the desired configuration then moves exactly as
the end-effector reference asks (``J(x_d) zeta_d = eta_ee_d_dot``),
``zeta_d`` does not depend on tracking errors, and ``zeta_d_dot`` is exact
(the reference's acceleration and Pinocchio's Jacobian time variation).
``ik_at="actual"`` evaluates it at the plant's configuration instead, as the
thesis's block diagram can also be read.

On the compiled backend the whole right-hand side, motion or interaction
loop alike, runs as one generated function (:attr:`ClosedLoop.compiled`;
:mod:`usm_dyn.codegen.generators.closed_loop`), evaluated from the same law, contact,
sensor and outer-loop methods as this module's Python path. The inputs that
depend on time (the reference, a desired wrench, a valve's lock) are
evaluated here at each call (:func:`time_input_values`).
"""

from __future__ import annotations

import bisect
import time
from contextlib import nullcontext
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import cumulative_trapezoid

from usm_dyn.controllers.base import ControlContext, Controller, parameter_shape
from usm_dyn.controllers.interaction.outer_loop import FilteredPose, InteractionFeedback, OuterLoop
from usm_dyn.controllers.loop.allocation import ThrustAllocation, achieved_force
from usm_dyn.controllers.loop.kinematics import DifferentialIK, IKOptions
from usm_dyn.controllers.loop.reference import ReferenceFilter, StepReference
from usm_dyn.controllers.loop.tracking import tracking_errors
from usm_dyn.controllers.motion.aidc import AIDC
from usm_dyn.errors import ParameterError, UsmError, require_finite
from usm_dyn.plant.actuators import Actuators
from usm_dyn.plant.contact import Contact, EndEffectorMotion
from usm_dyn.plant.model import QUATERNION_GAIN, UsmModel
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.sensor import ForceTorqueSensor
from usm_dyn.plant.state import quaternion_rate
from usm_dyn.simulation.integrators import IMPLICIT_METHODS, check_solver_options, integrate, output_times
from usm_dyn.simulation.native import native_stepping
from usm_dyn.simulation.observers import RunObserver, check_observers, step_callback
from usm_dyn.simulation.progress import RunProgress
from usm_dyn.simulation.result import SimulationResult, run_metadata


@dataclass(eq=False)
class ClosedLoop:
    """Plant, reference, IK, controller and allocation; optionally an outer
    interaction loop, a contact and a force/torque sensor.

    Attributes:
        plant: The true robot.
        controller: The dynamic motion controller (it holds the model it knows).
        reference: Reference ``r(t)`` of the end-effector pose (e.g.
            :class:`~usm_dyn.controllers.loop.reference.StepReference`), with ``breakpoints``.
        ref_filter: Reference filter (3.1).
        ik: IK options.
        allocation: Thrust allocation.
        ik_at: ``"desired"`` or ``"actual"`` configuration for the IK.
        quaternion_gain: Norm feedback of thesis (2.19) for p and p_d [1/s].
        outer: Interaction controller between the filter and the IK (None:
            the inner loop tracks the filtered reference).
        contact: What the end-effector touches (None: free motion).
        sensor: Force/torque sensor; default :class:`ForceTorqueSensor` with
            its default parameters whenever there is a contact.
        exact_jacobian: On a compiled loop, give the implicit solvers the
            generated exact Jacobian of the right-hand side
            (``<loop>_jacobian``) instead of scipy's finite differences of the
            generated right-hand side. Its library is large (AIDC on thesis:
            12.9 MB of C, minutes to compile on first use), hence off by default.
        actuators: Thrusters and joint motors between the commands and the
            plant (:class:`usm_dyn.plant.actuators.Actuators`; default the plant's
            ``ideal`` set, the thesis's).
        control_rate: Sample rate of the controller and the allocation [Hz],
            with a zero-order hold (:mod:`usm_dyn.controllers.loop.actuation`);
            None: continuous control.
        delay_samples: Samples of computational delay of the held command.
    """

    plant: UsmModel
    controller: Controller
    reference: StepReference
    ref_filter: ReferenceFilter = field(default_factory=ReferenceFilter)
    ik: IKOptions = field(default_factory=IKOptions)
    allocation: ThrustAllocation = field(default_factory=ThrustAllocation)
    ik_at: str = "desired"
    quaternion_gain: float = QUATERNION_GAIN
    outer: OuterLoop | None = None
    contact: Contact | None = None
    sensor: ForceTorqueSensor | None = None
    exact_jacobian: bool = False
    actuators: Actuators | None = None
    control_rate: float | None = None
    delay_samples: int = 0

    def __post_init__(self) -> None:
        if self.control_rate is not None:
            self.control_rate = positive_number("control_rate [Hz]", self.control_rate)
        if (
            isinstance(self.delay_samples, bool)
            or not isinstance(self.delay_samples, (int, np.integer))
            or self.delay_samples < 0
        ):
            raise ParameterError(f"delay_samples: expected an integer >= 0, got {self.delay_samples!r}")
        if self.delay_samples and self.control_rate is None:
            raise ParameterError("delay_samples: a delay counts samples, so it needs a control_rate")
        self._holds, self._hold_times, self._commands = [], [], []
        if self.actuators is None:
            self.actuators = Actuators.of(self.plant, "ideal")
        if not isinstance(self.actuators, Actuators):
            raise ParameterError(
                f"actuators: expected usm_dyn.plant.actuators.Actuators, got {type(self.actuators).__name__}"
            )
        if (self.actuators.n_thrusters, self.actuators.n_joints) != (self.plant.n_thrusters, self.plant.n_joints):
            raise ParameterError(
                f"actuators: made for {self.actuators.n_thrusters} thrusters and "
                f"{self.actuators.n_joints} joints, the plant has {self.plant.n_thrusters} and "
                f"{self.plant.n_joints}"
            )
        if self.ik_at not in ("desired", "actual"):
            raise ParameterError(f"ik_at: expected 'desired' or 'actual', got {self.ik_at!r}")
        if self.controller.usm.nv != self.plant.nv:
            raise ParameterError("controller and plant models have different sizes")
        if self.sensor is not None and self.contact is None:
            raise ParameterError("a force/torque sensor needs a contact to measure")
        if self.contact is not None and self.sensor is None:
            self.sensor = ForceTorqueSensor()
        if self.outer is not None and self.contact is None:
            self.contact = Contact([])  # free motion, measured as zero
            self.sensor = ForceTorqueSensor()
        # A second model object for the desired configuration keeps the
        # plant's one-state cache from thrashing between x and x_d.
        self._kin = self.plant.replace()
        self._ik = DifferentialIK(self._kin, self.ik)
        L = self.plant.layout
        self._sizes = (
            L.size,
            ReferenceFilter.n_states,
            L.nq,
            self.controller.n_states,
            0 if self.outer is None else self.outer.n_states,
            0 if self.sensor is None else ForceTorqueSensor.n_states,
            self.actuators.n_states,
        )
        self._splits = np.cumsum(self._sizes)[:-1]
        self._compiled = _CompiledLoop.of(self)

    @property
    def compiled(self) -> bool:
        """Whether the right-hand side, its Jacobian and the recorded signals run
        as generated functions: compiled backend, a controller with a ``loop``
        and its parameters of the generated shapes (not AIDC with a modelled
        valve), IK at the desired configuration, and, with an interaction
        loop, a generated outer loop and contact
        (:data:`usm_dyn.codegen.generators.groups.INTERACTION_LOOPS`) and a
        noise-free sensor; ideal actuators and continuous control; see
        :mod:`usm_dyn.codegen.generators.closed_loop`."""
        return self._compiled is not None

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Every time at which the right-hand side changes discontinuously [s]."""
        parts = [self.reference.breakpoints]
        parts += [part.breakpoints for part in (self.outer, self.contact) if part is not None]
        return tuple(sorted({b for part in parts for b in part}))

    # ---------------------------------------------------------------- state
    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """Augmented initial state: filter (and outer loop) at the current
        end-effector pose at rest, desired configuration equal to the actual
        one, sensor at zero, lagged actuators at zero thrust and torque."""
        x0 = self.plant.layout.check(x0, "x0")
        eta_ee = self.plant.ee_pose(x0)
        parts = [x0, eta_ee, np.zeros(6), x0[: self.plant.layout.nq], self.controller.initial_state()]
        if self.outer is not None:
            parts.append(self.outer.initial_state(eta_ee))
        if self.sensor is not None:
            parts.append(self.sensor.initial_state())
        parts.append(self.actuators.initial_state())
        return np.concatenate(parts)

    def plant_state(self, z: np.ndarray) -> np.ndarray:
        """The plant's state(s) ``x`` in ``z`` (one state or rows of them), unit quaternions."""
        L = self.plant.layout
        x = z[..., : L.size].copy()
        x[..., L.p] /= np.linalg.norm(x[..., L.p], axis=-1, keepdims=True)
        return x

    def split(self, z: np.ndarray):
        """``[x, filter, desired configuration, controller, outer, sensor, actuators]``."""
        return np.split(z, self._splits)

    # ------------------------------------------------------------ evaluation
    def evaluate(self, t: float, z: np.ndarray, hold: "_Hold | None" = None):
        """Derivative of ``z`` and every signal at one instant.

        With ``hold`` (sampled control, :attr:`control_rate`), the controller
        side is not evaluated: its states advance with the derivatives held
        from the last sample, and the actuators receive the held (and
        delayed) command; the plant, the contact, the sensor and the
        actuators stay continuous.
        """
        L = self.plant.layout
        x_raw, f, xd_cfg, xc, s_outer, h_m, s_act = self.split(z)
        for name, part in (
            ("state", x_raw),
            ("reference filter", f),
            ("desired configuration", xd_cfg),
            ("controller state", xc),
            ("outer loop state", s_outer),
            ("sensor state", h_m),
            ("actuator state", s_act),
        ):
            require_finite(part, name, t)
        # Solver iterates (and implicit methods' Jacobian probes) leave the
        # quaternions slightly off unit norm: the controller and the IK see
        # them normalised; the plant and p_d derivatives keep the raw ones so
        # that the norm feedback of thesis (2.19) acts.
        x = x_raw.copy()
        x[L.p] /= np.linalg.norm(x[L.p])
        if hold is None:
            ctx, ref, controller_rates, u_cmd, signals = self._controller(t, x, f, xd_cfg, xc, s_outer)
        else:  # the outer loop's rates are held too: they are part of hold.rates
            ctx, ref, controller_rates, u_cmd = hold.ctx, None, hold.rates, hold.command
            signals = dict(hold.signals)
        # The plant receives what the actuators apply, never the commands (spec §9).
        u_T, u_J = self.actuators.applied(s_act, *u_cmd)
        signals.update(u_T=u_T, u_J=u_J)
        # The dynamics see only the normalised quaternion, so evaluating them at x
        # reuses the terms the controller just computed (one Pinocchio pass per
        # call); only p_dot needs the raw quaternion, for the norm feedback (2.19).
        if self.contact is None:
            x_dot = self.plant.state_derivative_unchecked(x, u_T, u_J, None, self.quaternion_gain, t)
            outer_rates, sensor_rates = [], []
        else:
            x_dot, outer_rates, sensor_rates = self._interaction(
                t, x, u_T, u_J, ref, s_outer, h_m, signals, outer=hold is None
            )
        x_dot[L.p] = quaternion_rate(x_raw[L.p], x[L.zeta][3:6], self.quaternion_gain)
        z_dot = np.concatenate(
            [x_dot, controller_rates, *outer_rates, *sensor_rates, self.actuators.rates(s_act, *u_cmd)]
        )
        return z_dot, ctx, signals

    def _controller(self, t, x, f, xd_cfg, xc, s_outer):
        """The controller side at one instant: ``(ctx, filtered reference,
        rates of [filter, desired configuration, controller], (u_T_cmd, u_J_cmd), signals)``."""
        L = self.plant.layout
        xd_unit = xd_cfg.copy()
        xd_unit[L.p] /= np.linalg.norm(xd_unit[L.p])
        ref = FilteredPose(f[:6], f[6:], self.ref_filter.acceleration(f[:6], f[6:], self.reference(t)))
        eta_d, eta_d_dot, eta_d_ddot = (
            (ref.eta, ref.eta_dot, ref.eta_ddot) if self.outer is None else self.outer.command(s_outer)
        )

        x_d = np.concatenate([xd_unit, np.zeros(L.nv)])
        if self.ik_at == "desired":
            zeta_d, zeta_d_dot = self._ik.solve(x_d, eta_d_dot, eta_d_ddot)
        else:  # the IK's configuration moves with the plant
            zeta_d, zeta_d_dot = self._ik.solve(x, eta_d_dot, eta_d_ddot, motion=x[L.zeta])
        x_d[L.zeta] = zeta_d
        # As for the plant: the cached IK state, and the raw p_d for (2.19).
        xd_dot = self._kin.configuration_rate_unchecked(x_d, self.quaternion_gain)
        xd_dot[L.p] = quaternion_rate(xd_cfg[L.p], zeta_d[3:6], self.quaternion_gain)

        errors = tracking_errors(L, x, x_d, zeta_d_dot)
        ctx = ControlContext(t=t, x=x, x_d=x_d, zeta_d_dot=zeta_d_dot, errors=errors)
        out = self.controller.control(ctx, xc)
        require_finite(out.tau, f"{self.controller.name} control force", t)
        alloc = self.allocation.allocate(self.plant.thrust_matrix(x), out.tau, self.actuators)
        signals = {
            "eta_ee_d": eta_d,
            "zeta_d": zeta_d,
            "s": out.s,
            "y_tilde": errors.y_tilde,
            "tau_c": alloc.tau_c,
            "cond_B_b": alloc.cond,
            **out.signals,
            "u_T_cmd": alloc.u_T,
            "u_J_cmd": alloc.u_J,
            "tau_achieved": alloc.achieved,
            "allocation_slack": alloc.slack,
            "saturated": alloc.active,
        }
        rates = np.concatenate([ref.eta_dot, ref.eta_ddot, xd_dot, out.xc_dot])
        return ctx, ref, rates, (alloc.u_T, alloc.u_J), signals

    def _interaction(self, t, x, u_T, u_J, ref, s_outer, h_m, signals, outer: bool = True):
        """Plant with contact, sensor and (``outer``: evaluated here) outer loop:
        ``(x_dot, [outer loop rates], [sensor rates])``."""
        plant, contact = self.plant, self.contact
        motion = EndEffectorMotion.of(plant, x)
        wrench = contact.wrench(t, motion)
        x_dot = plant.state_derivative_unchecked(x, u_T, u_J, wrench, self.quaternion_gain, t, contact.inertia)
        a_ee = plant.ee_jacobian_world(x) @ x_dot[plant.layout.zeta] + plant.ee_bias_acceleration(x)
        h_ee = contact.true_wrench(wrench, a_ee)
        h_m_dot = self.sensor.rate(t, h_ee, h_m)
        rates = []
        if outer and self.outer is not None:
            outer_dot, outer_signals = self.outer.rates(t, s_outer, ref, InteractionFeedback(motion, h_m, h_m_dot))
            rates.append(outer_dot)
            signals.update(outer_signals)
        elif outer:
            signals["eta_ee_d_star"] = ref.eta
        signals["h_ee"] = h_ee
        signals["h_ee_m"] = h_m.copy()
        signals.update(contact.signals(motion))
        return x_dot, rates, [h_m_dot]

    def begin_segment(self, t: float, z: np.ndarray) -> None:
        """Let the contact latch what it needs at ``t`` [s], where the integration
        (re)starts: 0 or a breakpoint (e.g. the lock angle of a stuck valve);
        with sampled control, take the controller's sample there."""
        if self.contact is not None:
            self.contact.on_breakpoint(t, EndEffectorMotion.of(self.plant, self.plant_state(z)))
        if self.control_rate is not None and abs(t * self.control_rate - round(t * self.control_rate)) < 1e-6:
            self._take_sample(t, z)

    # ------------------------------------------------------- sampled control
    def sample_times(self, t_final: float) -> np.ndarray:
        """The controller's sample times ``k / control_rate`` in ``[0, t_final)`` [s] (empty: continuous control)."""
        if self.control_rate is None:
            return np.zeros(0)
        k = np.arange(int(np.ceil(t_final * self.control_rate - 1e-9)))
        return k / self.control_rate

    def _take_sample(self, t: float, z: np.ndarray) -> None:
        """Evaluate the controller at the sample ``t`` and hold its outputs until the next."""
        z_dot, ctx, signals = self.evaluate(t, z)
        L = self.plant.layout
        self._commands.append((signals["u_T_cmd"].copy(), signals["u_J_cmd"].copy()))
        d = self.delay_samples
        # Before the first command has passed the delay, the actuators receive nothing.
        command = (
            self._commands[-1 - d]
            if len(self._commands) > d
            else (np.zeros(self.plant.n_thrusters), np.zeros(self.plant.n_joints))
        )
        self._commands = self._commands[-(d + 1) :]
        signals.update(u_T_cmd=command[0], u_J_cmd=command[1])
        n_controller = sum(self._sizes[1:5])  # filter, desired configuration, controller, outer loop
        hold = _Hold(t, ctx, z_dot[L.size : L.size + n_controller].copy(), command, signals)
        self._holds.append(hold)
        self._hold_times.append(t)

    def _hold_at(self, t: float) -> "_Hold":
        """The hold in force at ``t`` (a sample's own time belongs to it)."""
        k = bisect.bisect_right(self._hold_times, t + 1e-9) - 1
        if k < 0:
            raise UsmError(f"sampled control: no sample taken at or before t = {t:g} s (run the loop through run())")
        return self._holds[k]

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        if self.control_rate is not None:
            return self.evaluate(t, z, self._holds[-1])[0]
        if self._compiled is not None:
            z_dot = self._compiled.rhs(t, z)
            if np.all(np.isfinite(z_dot)):
                return z_dot
        return self.evaluate(t, z)[0]  # also the path that names a non-finite term

    def signals(self, t: float, z: np.ndarray) -> dict:
        """The recorded signals at one instant (see :meth:`run`)."""
        x = self.plant_state(z)
        if self._compiled is not None:
            sig = self._ideal_actuator_signals(self._compiled.signals(t, z), x)
        else:
            _, _, sig = self.evaluate(t, z, None if self.control_rate is None else self._hold_at(t))
            sig.update(recorded_extras(self.controller, self.plant, x, sig))
        # Recorded only, so not evaluated on the integrator's calls of the right-hand side.
        sig["power"] = self.actuators.power(sig["u_T"], sig["u_J"], x[self.plant.layout.zeta][6:])
        return sig

    def _ideal_actuator_signals(self, sig: dict, x: np.ndarray) -> dict:
        """The actuator signals of a compiled loop, whose actuators are ideal:
        the commands are applied as they are (:meth:`evaluate` records the same)."""
        u_T, u_J = sig["u_T"], sig["u_J"]
        achieved = achieved_force(self.plant.thrust_matrix(x), u_T, u_J)
        sig.update(
            u_T_cmd=u_T.copy(),
            u_J_cmd=u_J.copy(),
            tau_achieved=achieved,
            allocation_slack=achieved[:6] - sig["tau_c"][:6],
            saturated=np.zeros(u_T.size + u_J.size, bool),
        )
        return sig

    # ---------------------------------------------------------------- run
    def run(
        self,
        x0,
        t_final: float,
        method: str = "BDF",
        rtol: float = 1e-6,
        atol: float = 1e-8,
        max_step: float = np.inf,
        dt_out: float = 0.05,
        fixed_step: float | None = None,
        atol_velocity: float | None = None,
        progress: bool = False,
        observers: tuple[RunObserver, ...] = (),
    ) -> SimulationResult:
        """Integrate the closed loop and record every signal at the output times.

        Args:
            x0: Plant initial state.
            t_final: Duration [s].
            method, rtol, atol, max_step: Solver options (:func:`usm_dyn.simulation.integrators.integrate`);
                ``"CVODES"`` on a compiled loop integrates the generated
                right-hand side in C (:mod:`usm_dyn.simulation.native`), and so
                does ``"RK23"`` at a ``fixed_step`` on which the output times fall.
            atol_velocity: Absolute tolerance of the plant's velocities ``zeta``
                [m/s, rad/s]; default ``atol``. At rest, ``zeta_dot`` carries a
                rounding floor of about 1e-10 (forces of hundreds of newtons
                balance on links of 5e-4 kg m^2), and an implicit method whose
                Newton iteration must resolve ``zeta`` to ``atol`` = 1e-8 over
                steps of seconds cannot converge: BDF then drops to order 1 and
                crawls (measured: thesis-motion AIDC, from t = 74 s, 4000
                evaluations per simulated second, in some processes only,
                because the floor is rounding). 1e-6 clears it.
            dt_out: Output spacing [s].
            fixed_step: Constant step [s] for switching laws (see
                :func:`usm_dyn.simulation.integrators.integrate`); rtol and atol are then unused.
            progress: Show a progress bar on a terminal (:mod:`usm_dyn.simulation.progress`).
            observers: Called after every accepted step with the plant state
                and the signals below (:mod:`usm_dyn.simulation.observers`; e.g. a live
                :class:`usm_dyn.viewer.meshcat_viewer.LiveView`).

        Returns:
            A result whose ``signals`` hold, with time first: ``eta_ee``,
            ``eta_ee_d``, ``zeta_d``, ``s``, ``y_tilde``, ``u_T``, ``u_J``,
            ``tau_c``, ``cond_B_b`` and the controller's own (``theta_hat``,
            ``D_hat`` and ``D_true`` for AIDC; ``alpha``, ``beta`` for STA).
            With a contact also: ``h_ee`` (the true wrench the end-effector
            exerts, inertial frame), ``h_ee_m`` (the sensor's output),
            ``eta_ee_d_star`` (the desired pose eta*_ee_d: the filtered
            reference, or the force controller's output), the contact's own
            (``valve_angle``, ``wall_penetration``) and, with an outer loop,
            ``eta_ee_outer`` (its law's output before the command filter) and
            ``h_ee_d`` for force control. ``eta_ee_d`` is always what the
            motion loop tracks.
        """
        check_solver_options(method, t_final, rtol, atol, max_step, dt_out, self.quaternion_gain, fixed_step)
        observers = check_observers(observers)
        if atol_velocity is not None:
            check_solver_options(method, t_final, rtol, atol_velocity, max_step, dt_out)
        z0 = self.initial_state(x0)
        if self.contact is not None:
            self.contact.reset()
        self._holds, self._hold_times, self._commands = [], [], []
        L = self.plant.layout
        atol_z = np.full(z0.size, float(atol))
        atol_z[L.zeta] = atol if atol_velocity is None else atol_velocity
        with (
            RunProgress(t_final, self.controller.name if self.outer is None else self.outer.name)
            if progress
            else nullcontext() as bar
        ):
            on_step = step_callback((bar, *observers), self.plant_state, self.signals)
            jac = self._compiled.jacobian if self._compiled is not None and self._compiled.has_jacobian else None
            ode = None
            if method == "CVODES" and self._compiled is not None and not self._compiled.piecewise_constant:
                raise ParameterError(
                    "method CVODES holds the loop's time-dependent inputs constant between breakpoints, but this "
                    "loop's reference or desired wrench moves between them (a ramp): use an implicit scipy method "
                    "(BDF), which steps the same generated loop"
                )
            if (
                self._compiled is not None
                and self._compiled.piecewise_constant
                and (method == "CVODES" or (method == "RK23" and fixed_step is not None))
            ):
                ode = (self._compiled.ode_function(), self._compiled.time_parameter)
            t, Z, nfev, wall = integrate(
                self.rhs,
                z0,
                t_final,
                method,
                rtol,
                atol_z,
                max_step,
                dt_out,
                breakpoints=tuple(sorted({*self.breakpoints, *self.sample_times(t_final)[1:]})),
                fixed_step=fixed_step,
                on_step=on_step,
                on_segment=self.begin_segment,
                jac=jac,
                ode=ode,
            )
        X = self.plant_state(Z)
        record_start = time.perf_counter()
        rows = [self.signals(float(tk), zk) for tk, zk in zip(t, Z)]
        signals = {k: np.array([row[k] for row in rows]) for k in rows[0]}
        # The energy from the power at the output times (trapezoidal rule).
        signals["energy"] = cumulative_trapezoid(signals["power"], t, initial=0.0)
        meta = run_metadata(
            self.plant,
            t_final,
            wall,
            method=method,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            dt_out=dt_out,
            quaternion_gain=self.quaternion_gain,
            nfev=nfev,
            fixed_step=fixed_step,
        )
        meta["solver"]["atol_velocity"] = atol if atol_velocity is None else atol_velocity
        meta["compiled_loop"] = self.compiled
        meta["solver"]["exact_jacobian"] = jac is not None and method in IMPLICIT_METHODS and fixed_step is None
        # Where the stepping ran: in C / casadi over the generated loop, or in scipy.
        native = ode is not None and native_stepping(
            method, fixed_step, output_times(t_final, dt_out), self.breakpoints
        )
        meta["solver"]["stepping"] = "native" if native else "scipy"
        meta["record_time_s"] = time.perf_counter() - record_start
        meta["controller"] = self.controller.describe()
        meta["reference"] = self.reference.describe()
        if self.outer is not None:
            meta["outer_loop"] = self.outer.describe()
        if self.contact is not None:
            meta["contact"] = self.contact.describe()
            meta["sensor"] = self.sensor.describe()
        meta["ik"] = {"method": self.ik.method, "evaluated_at": self.ik_at}
        meta["actuators"] = self.actuators.describe()
        meta["control"] = (
            {"sampled": False}
            if self.control_rate is None
            else {
                "sampled": True,
                "rate_hz": self.control_rate,
                "delay_samples": self.delay_samples,
                "hold": "zero-order on the commands; the controller's states by forward Euler",
            }
        )
        meta["allocation"] = {"method": self.allocation.method, "slack_weight": self.allocation.slack_weight}
        return SimulationResult(t=t, x=X, layout=L, meta=meta, signals=signals)


def compose_loop_name(controller_loop: str, outer_key: str | None = None, contact_key: str | None = None) -> str:
    """``aidc_loop`` + ``ic`` + ``valve_wall`` -> ``aidc_ic_valve_wall_loop``:
    the name of a generated loop from its parts (no parts: the motion loop's own)."""
    if outer_key is None and contact_key is None:
        return controller_loop
    parts = [controller_loop.removesuffix("_loop"), outer_key, contact_key]
    return "_".join(p for p in parts if p) + "_loop"


def loop_name(controller: Controller, outer: OuterLoop | None = None, contact: Contact | None = None) -> str | None:
    """The generated loop of a controller inside an outer loop, with a contact
    (None: the controller has none)."""
    if controller.loop is None:
        return None
    return compose_loop_name(
        controller.loop, None if outer is None else outer.key, None if contact is None else contact.key
    )


def time_input_values(reference, outer: OuterLoop | None, contact: Contact | None, t: float) -> dict:
    """The time-dependent inputs of a loop at ``t`` [s], by input name, in the
    generated functions' order: ``r``, the outer loop's exogenous inputs
    (prefixed ``outer_``) and the contact's time inputs."""
    out = {"r": reference(t)}
    if outer is not None:
        out.update({"outer_" + k: v for k, v in outer.exogenous(t).items()})
    if contact is not None:
        out.update(contact.time_inputs(t))
    return out


def interaction_constants(outer: OuterLoop | None, contact: Contact | None, sensor) -> dict:
    """The constant inputs of an interaction loop, by name: the sensor's
    ``tau_s`` [s], the contact's parameters and the outer loop's (prefixed ``outer_``)."""
    if contact is None:
        return {}
    out = {"tau_s": sensor.params.time_constant, **contact.parameters()}
    if outer is not None:
        out.update({"outer_" + k: v for k, v in outer.parameters().items()})
    return out


@dataclass(frozen=True, eq=False)
class _Hold:
    """What a sampled controller holds from one sample to the next (zero-order hold).

    Attributes:
        t: The sample's time [s].
        ctx: What the controller saw there.
        rates: The derivatives of the controller's states (filter, desired
            configuration, controller, outer loop) there: held, they advance
            the states by forward Euler over the sample period.
        command: ``(u_T_cmd, u_J_cmd)`` that the actuators receive until the
            next sample (that of ``delay_samples`` samples before).
        signals: The controller's signals there.
    """

    t: float
    ctx: ControlContext
    rates: np.ndarray
    command: tuple
    signals: dict


def recorded_extras(controller: Controller, plant, x, signals: dict) -> dict:
    """What a run records beyond the law's signals: the end-effector pose
    ``eta_ee`` [m, rad] and, for AIDC, the plant's true damping ``D_true =
    D(q, zeta) zeta_r`` that ``D_hat`` estimates. ``plant`` is the plant's
    model (numpy) or its symbolic terms (:mod:`usm_dyn.codegen.generators.closed_loop`)."""
    out = {"eta_ee": plant.ee_pose(x)}
    if isinstance(controller, AIDC):
        out["D_true"] = plant.damping(x, signals["zeta_r"])
    return out


def _same_model(ctrl, plant) -> bool:
    """Whether the generated loop of ``plant`` computes ``ctrl``'s law: its model
    is the plant's library, or it reads its model's values only from its own
    state (``model_values_in_state``, e.g. the complete AIDC, whose regressor
    has the plant's structure) and shares the plant's chain."""
    if getattr(ctrl.usm, "library", None) is plant.library:
        return True
    return (
        ctrl.model_values_in_state and ctrl.usm.chain == plant.chain and ctrl.usm.hydrodynamics == plant.hydrodynamics
    )


class _CompiledLoop:
    """The generated ``<loop>_rhs``, ``<loop>_signals`` and ``<loop>_jacobian``
    of a loop (:mod:`usm_dyn.codegen.generators.closed_loop`), with every constant input
    bound once; the time-dependent inputs (:func:`time_input_values`) are
    evaluated at each call."""

    @classmethod
    def of(cls, loop: ClosedLoop) -> "_CompiledLoop | None":
        """The compiled loop of ``loop``, or None where it does not apply."""
        plant, ctrl = loop.plant, loop.controller
        if (
            not hasattr(plant, "library_of")
            or ctrl.loop is None
            or loop.ik_at != "desired"
            or not loop.actuators.ideal
            or loop.control_rate is not None
            or (loop.sensor is not None and loop.sensor.noisy)
            or not _same_model(ctrl, plant)
        ):
            return None
        name = loop_name(ctrl, loop.outer, loop.contact)
        if name not in plant.function_groups():  # e.g. a contact of other terms
            return None
        fg = loop.ref_filter.gains
        M_inv = np.linalg.inv(fg.M_d)
        w_inv = np.ones(plant.nv) if loop.ik.weights is None else 1.0 / np.array(loop.ik.weights)
        constants = {
            "theta": plant.theta,
            "current": plant.current,
            "theta_model": ctrl.usm.theta,
            "current_model": ctrl.usm.current,
            "gamma": loop.quaternion_gain,
            "A_f": M_inv @ fg.G_d,
            "B_f": M_inv @ fg.D_d,
            "w_inv": w_inv,
            "mu": loop.ik.damping,
            **interaction_constants(loop.outer, loop.contact, loop.sensor),
            **ctrl.parameters,
        }
        times = time_input_values(loop.reference, loop.outer, loop.contact, 0.0)
        # The generated constants must be these, by name and shape (e.g. AIDC
        # with a modelled valve has more: it stays in Python).
        lib = plant.library_of(name)
        generated = lib.function(name + "_rhs").inputs[1 + len(times) :]
        if {n: (r, c) for n, r, c in generated} != {k: parameter_shape(v) for k, v in constants.items()}:
            return None
        jacobian_lib = plant.library_of(name + "_jacobian") if loop.exact_jacobian else None
        return cls(loop, name, lib, tuple(constants[n] for n, _, _ in generated), jacobian_lib)

    def __init__(self, loop: ClosedLoop, name: str, lib, constants: tuple, jacobian_lib=None):
        self._lib, self._name, self._constants = lib, name, constants
        self._nz = sum(loop._sizes)
        self._rhs = lib.function(name + "_rhs").bind(*constants)
        self._signals = lib.function(name + "_signals").bind(*constants)
        self.has_jacobian = jacobian_lib is not None
        self._jac = jacobian_lib.function(name + "_jacobian").bind(*constants) if self.has_jacobian else None
        self._names = [n for n, _, _ in self._signals.outputs]
        self._scalars = [n for n, r, c in self._signals.outputs if (r, c) == (1, 1)]  # recorded as floats, as numpy's
        self._parts = (loop.reference, loop.outer, loop.contact)
        self._sizes = [int(np.size(v)) for v in self._time_inputs(0.0)]
        #: Whether the time-dependent inputs are constant between breakpoints,
        #: so that a native stepper may hold them there (:func:`usm_dyn.simulation.native`).
        self.piecewise_constant = getattr(loop.reference, "piecewise_constant", False) and (
            loop.outer is None or loop.outer.piecewise_constant_inputs
        )

    @property
    def name(self) -> str:
        """The generated loop's name (:func:`loop_name`)."""
        return self._name

    def _time_inputs(self, t: float) -> list:
        return list(time_input_values(*self._parts, t).values())

    def time_parameter(self, t: float) -> np.ndarray:
        """The time-dependent inputs at ``t`` [s], flattened into one vector (the ``p`` of :meth:`ode_function`)."""
        return np.concatenate([np.ravel(v) for v in self._time_inputs(t)])

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        return self._rhs(z, *self._time_inputs(t))[0]

    def ode_function(self) -> ca.Function:
        """``(z, p) -> z_dot`` with ``p`` the :meth:`time_parameter`: the
        generated right-hand side as a casadi Function calling the library in C,
        for CVODES (:mod:`usm_dyn.simulation.native`). Its Jacobian is casadi's
        forward differences, in C."""
        ext = ca.external(
            self._lib.manifest["prefix"] + self._name + "_rhs",
            self._lib.path,
            {"enable_fd": True, "fd_method": "forward"},
        )
        z, p = ca.MX.sym("z", self._nz), ca.MX.sym("p", sum(self._sizes))
        parts = ca.vertsplit(p, np.cumsum([0, *self._sizes]).tolist())
        constants = [ca.DM(np.asarray(c, dtype=float)) for c in self._constants]
        return ca.Function("loop_ode", [z, p], [ext(z, *parts, *constants)])

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        inputs = self._time_inputs(t)
        J = self._jac(z, *inputs)[0]
        if np.all(np.isfinite(J)):
            return J
        # A law's norm at exactly zero (NRAC's |s| at rest) has no derivative
        # there: forward differences of the generated right-hand side instead.
        f0 = self._rhs(z, *inputs)[0]
        J = np.empty((f0.size, z.size))
        for k in range(z.size):
            h = 1e-7 * max(1.0, abs(z[k]))
            zk = z.copy()
            zk[k] += h
            J[:, k] = (self._rhs(zk, *inputs)[0] - f0) / h
        return J

    def signals(self, t: float, z: np.ndarray) -> dict:
        out = dict(zip(self._names, self._signals(z, *self._time_inputs(t)), strict=True))
        for k in self._scalars:
            out[k] = float(out[k][0])
        sv = np.linalg.svd(out.pop("B_b"), compute_uv=False)
        out["cond_B_b"] = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        return out

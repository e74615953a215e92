"""The closed loop of thesis figure 3.4 around the plant, and its runs.

:class:`ClosedLoop` is the constant system: the plant, the reference, the
filter, the IK, the controller, the allocation, the actuators and, for
interaction (thesis ch. 5, figs. 5.2-5.3), an outer loop, a contact and a
force/torque sensor. Its right-hand side is the one wiring of
:mod:`usm_dyn.controllers.loop.wiring`, evaluated here with numpy on the
plant's Pinocchio terms (:class:`_NumpyTerms`); the generated loop evaluates
the same wiring with casadi (:mod:`usm_dyn.controllers.loop.compiled`).

A run's own state (what a contact latched, a sampled controller's holds and
its delayed commands) lives in a :class:`LoopRun` (``loop.new_run()``), made
anew by every :meth:`ClosedLoop.run`; the loop object itself never changes,
so that one loop serves several runs at once.

The IK is evaluated at the *desired* configuration by default: the desired
configuration then moves exactly as the end-effector reference asks
(``J(x_d) zeta_d = eta_ee_d_dot``), ``zeta_d`` does not depend on tracking
errors, and ``zeta_d_dot`` is exact (the reference's acceleration and
Pinocchio's Jacobian time variation). ``ik_at="actual"`` evaluates it at the
plant's configuration instead, as the thesis's block diagram can also be read.
"""

from __future__ import annotations

import bisect
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_trapezoid

from usm_dyn.controllers.base import ControlContext, Controller
from usm_dyn.controllers.interaction.outer_loop import InteractionFeedback, OuterLoop
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.controllers.loop.kinematics import DifferentialIK, IKOptions
from usm_dyn.controllers.loop.reference import ReferenceFilter, StepReference
from usm_dyn.controllers.loop.wiring import (
    SENSOR_STATES,
    ControllerSample,
    LoopLayout,
    constant_inputs,
    controller_update,
    filtered_reference,
    loop_rates,
    planner_update,
    recorded_extras,
    time_inputs,
)
from usm_dyn.errors import (
    DivergedError,
    IntegrationError,
    NonFiniteError,
    ParameterError,
    StateError,
    UsmError,
    require_finite,
)
from usm_dyn.ops import NUMPY
from usm_dyn.plant.actuators import Actuators, any_limit_reached
from usm_dyn.plant.contact import Contact, EndEffectorMotion
from usm_dyn.plant.model import QUATERNION_GAIN, UsmModel
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.sensor import ForceTorqueSensor
from usm_dyn.plant.state import STATE_BOUNDS, quaternion_rate
from usm_dyn.plant.water import CurrentGust
from usm_dyn.simulation.integrators import (
    IMPLICIT_METHODS,
    check_solver_options,
    forward_difference_jacobian,
    integrate,
    output_times,
)
from usm_dyn.simulation.native import native_stepping
from usm_dyn.simulation.observers import RunObserver, check_observers, step_callback
from usm_dyn.simulation.progress import RunProgress
from usm_dyn.simulation.result import SimulationResult, run_metadata

#: The most controller samples one run may take (100 s at 100 kHz): each is a
#: breakpoint of the integration, and their times are held in memory.
MAX_CONTROL_SAMPLES = 10_000_000

#: The longest fixed step of the plant in the compiled sampled loop [s] (:attr:`ClosedLoop.sampled_fixed_step`):
#: well inside the stability bound of RK23 on the plant's and the actuators' fastest modes
#: under a held command (the joint motors' 0.02 s lag of spec §9 among them).
SAMPLED_MAX_STEP = 1e-3


def control_samples(t_final: float, control_rate: float) -> int:
    """The number of controller samples in ``[0, t_final)`` at ``control_rate`` [Hz],
    or a ParameterError beyond :data:`MAX_CONTROL_SAMPLES` (checked before anything
    is allocated)."""
    n = float(t_final) * float(control_rate)
    if not n <= MAX_CONTROL_SAMPLES:
        raise ParameterError(
            f"--control-rate {control_rate:g} Hz for {t_final:g} s is {n:.3g} controller samples; at most "
            f"{MAX_CONTROL_SAMPLES:.0e} in one run: lower the rate or the duration"
        )
    return int(np.ceil(n - 1e-9))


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
        gust: A change of the water current for a time window, which the plant meets and
            the controller's model does not (:class:`~usm_dyn.plant.water.CurrentGust`,
            spec §12); None: the plant's current throughout.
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
    gust: CurrentGust | None = None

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
        if self.outer is not None and self.outer.supervisor is not None and self.control_rate is not None:
            raise ParameterError(
                "an outer loop's supervisor (spec §12) switches on state events, which a sampled "
                "controller would test at its samples: run it with continuous control (no control_rate)"
            )
        if self.controller.plans:
            if self.control_rate is None:
                raise ParameterError(
                    f"{self.controller.name} plans its commands at its samples: give it a control_rate [Hz] "
                    f"(the command line's default: {type(self.controller).default_control_rate:g} Hz)"
                )
            if self.outer is not None or self.contact is not None:
                raise ParameterError(
                    f"{self.controller.name} runs free motion (thesis-motion): it has no interaction loop "
                    "or contact yet"
                )
        if self.gust is not None and not isinstance(self.gust, CurrentGust):
            raise ParameterError(f"gust: expected usm_dyn.plant.water.CurrentGust, got {type(self.gust).__name__}")
        #: The plant in the gust (its own model object: the current is a parameter of the model).
        self._gust_plant = (
            None
            if self.gust is None
            else self.plant.replace(current=self.gust.current(self.plant.current, self.gust.t_start))
        )
        # A second model object for the desired configuration keeps the
        # plant's one-state memo from thrashing between x and x_d.
        self._kin = self.plant.replace()
        self._ik = DifferentialIK(self._kin, self.ik)
        self.layout = LoopLayout(
            self.plant.layout,
            self.controller.n_states,
            0 if self.outer is None else self.outer.n_states,
            0 if self.sensor is None else SENSOR_STATES,
            self.actuators.n_states,
            0 if self.contact is None else self.contact.n_states,
        )
        #: The constant inputs of the wiring (the generated loop's, by the same names).
        self.constants = constant_inputs(self)
        self._compiled_loop = None
        self._compile_lock = threading.Lock()

    # ------------------------------------------------------- the compiled loop
    @property
    def compiled(self) -> bool:
        """Whether the runs step the generated loop (:mod:`usm_dyn.controllers.loop.compiled`):
        the compiled backend, a controller that codegen generates with the
        parameters of the generated shapes (not AIDC with a modelled valve), the
        IK at the desired configuration, and, with an interaction loop, an outer
        loop and a contact that codegen generates
        (:data:`usm_dyn.codegen.generators.groups.INTERACTION_LOOPS`); ideal
        actuators and continuous control. Nothing is built to tell: the build
        is :meth:`compile`'s."""
        if "_applies" not in self.__dict__:
            from usm_dyn.controllers.loop.compiled import applies

            self.__dict__["_applies"] = applies(self)
        return self.__dict__["_applies"]

    def compile(self, progress: bool = True):
        """The :class:`~usm_dyn.controllers.loop.compiled.CompiledLoop` of this loop,
        generated and compiled on first use (a line on standard error says so
        while it builds), or None where :attr:`compiled` is False."""
        if not self.compiled:
            return None
        with self._compile_lock:
            if self._compiled_loop is None:
                from usm_dyn.controllers.loop.compiled import CompiledLoop

                self._compiled_loop = CompiledLoop(self, progress=progress)
        return self._compiled_loop

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Every time at which the right-hand side changes discontinuously [s]."""
        parts = [self.reference.breakpoints]
        parts += [part.breakpoints for part in (self.outer, self.contact, self.gust) if part is not None]
        return tuple(sorted({b for part in parts for b in part}))

    # ---------------------------------------------------------------- state
    def plant_at(self, t: float) -> UsmModel:
        """The plant as it is at ``t`` [s]: in the gust's window, with the gust's current."""
        return self._gust_plant if self.gust is not None and self.gust.active(t) else self.plant

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """Augmented initial state: filter (and outer loop) at the current
        end-effector pose at rest, desired configuration equal to the actual
        one, sensor at zero, lagged actuators at zero thrust and torque, the
        contact's own states (a valve body) where the end-effector is."""
        x0 = self.plant.layout.check(x0, "x0")
        eta_ee = self.plant.ee_pose(x0)
        parts = [x0, eta_ee, np.zeros(6), x0[: self.plant.layout.nq], self.controller.initial_state()]
        if self.outer is not None:
            parts.append(self.outer.initial_state(eta_ee))
        if self.sensor is not None:
            parts.append(self.sensor.initial_state())
        parts.append(self.actuators.initial_state())
        if self.contact is not None:
            parts.append(self.contact.initial_state(EndEffectorMotion.of(self.plant, x0)))
        return np.concatenate(parts)

    def plant_state(self, z: np.ndarray) -> np.ndarray:
        """The plant's state(s) ``x`` in ``z`` (one state or rows of them), unit quaternions."""
        L = self.plant.layout
        x = z[..., : L.size].copy()
        x[..., L.p] /= np.linalg.norm(x[..., L.p], axis=-1, keepdims=True)
        return x

    def split(self, z: np.ndarray):
        """``[x, filter, desired configuration, controller, outer, sensor, actuators, contact]``."""
        parts = self.layout.split(z)
        return [parts.x, parts.filter, parts.q_d, parts.xc, parts.outer, parts.h_m, parts.actuators, parts.contact]

    def new_run(self, contact_state: dict | None = None) -> "LoopRun":
        """A run's own state (:class:`LoopRun`), stepping the compiled loop where it
        applies (built on first use), with what the contact latched (default nothing)."""
        return LoopRun(self, self.compile(), contact_state)

    # ------------------------------------------------------------ evaluation
    def time_inputs(self, t: float, contact_state: dict | None = None) -> dict:
        """The time-dependent inputs of the wiring at ``t`` [s] (:func:`time_inputs`)."""
        return time_inputs(self, t, contact_state)

    def evaluate(
        self, t: float, z: np.ndarray, hold: ControllerSample | None = None, contact_state: dict | None = None
    ):
        """``(z_dot, sample, signals)`` at one instant, with numpy: the wiring of
        :func:`~usm_dyn.controllers.loop.wiring.loop_rates`.

        Args:
            t: Time [s].
            z: The augmented state.
            hold: With sampled control, the controller side held from the last
                sample (:meth:`LoopRun.hold_at`); None: evaluate it.
            contact_state: What the contact latched in the run (default nothing).
        """
        E = self._checked_terms(t, z)
        u = time_inputs(self, t, contact_state)
        return loop_rates(
            E,
            self.controller,
            self.outer,
            self.contact,
            self.layout,
            z,
            u,
            self.constants,
            self.controller.parameters,
            hold,
        )

    def _checked_terms(self, t: float, z: np.ndarray) -> "_NumpyTerms":
        """The numpy terms at ``t``, once every part of ``z`` is known to be finite."""
        parts = self.layout.split(z)
        for name, part in (
            ("state", parts.x),
            ("reference filter", parts.filter),
            ("desired configuration", parts.q_d),
            ("controller state", parts.xc),
            ("outer loop state", parts.outer),
            ("sensor state", parts.h_m),
            ("actuator state", parts.actuators),
            ("contact state", parts.contact),
        ):
            require_finite(part, name, t)
        return _NumpyTerms(self, t)

    def controller_update(self, t: float, z: np.ndarray, u: dict | None = None, plan_memory=None, pending: tuple = ()):
        """One sample of the discrete-time controller at ``t`` [s] from the loop's
        state ``z`` (:func:`~usm_dyn.controllers.loop.wiring.controller_update`, or for a
        controller that plans :func:`~usm_dyn.controllers.loop.wiring.planner_update`):
        ``(sample, state_next, signals)``. It reads of the plant only what a
        controller measures: the state ``x`` and the sensor's ``h_m``.

        Args:
            t: The sample's time [s].
            z: The augmented state.
            u: The time-dependent inputs (default :meth:`time_inputs` at ``t``).
            plan_memory: A planning controller's memory of the run (default: a new one, a cold start).
            pending: The commands issued and not yet applied (a planning controller starts its
                plan from where they take the robot).
        """
        if self.control_rate is None:
            raise ParameterError("controller_update: a discrete-time controller needs a control_rate")
        E = self._checked_terms(t, z)
        parts = self.layout.split(z)
        if self.controller.plans:
            return planner_update(
                E,
                self.controller,
                self.layout,
                parts.x,
                z[self.layout.controller],
                self.time_inputs(t) if u is None else u,
                self.constants,
                1.0 / self.control_rate,
                self.controller.new_memory() if plan_memory is None else plan_memory,
                self.actuators,
                pending,
            )
        return controller_update(
            E,
            self.controller,
            self.outer,
            self.layout,
            parts.x,
            parts.h_m if self.sensor is not None else None,
            z[self.layout.controller],
            self.time_inputs(t) if u is None else u,
            self.constants,
            self.controller.parameters,
            1.0 / self.control_rate,
        )

    def rhs(self, t: float, z: np.ndarray, run: "LoopRun | None" = None) -> np.ndarray:
        """``z_dot`` of continuous control at ``t`` [s] (the compiled loop's where it applies)."""
        return (run if run is not None else self.new_run()).rhs(t, z)

    def signals(self, t: float, z: np.ndarray, run: "LoopRun | None" = None) -> dict:
        """The recorded signals at one instant (see :meth:`run`)."""
        return (run if run is not None else self.new_run()).signals(t, z)

    def record(self, sample: ControllerSample, signals: dict, x: np.ndarray, t: float = 0.0) -> dict:
        """What a run records beyond the wiring's signals: the allocation's
        records (the condition of ``B_b``, the achieved wrench, the slack, which
        limits are active), the end-effector pose ``eta_ee`` [m, rad] and the
        controller's extras (AIDC's ``D_true``), and the actuators' power [W]."""
        alloc = sample.record
        signals.update(
            cond_B_b=alloc.cond,
            u_T_cmd=signals.get("u_T_cmd", alloc.u_T),
            u_J_cmd=signals.get("u_J_cmd", alloc.u_J),
            tau_achieved=alloc.achieved,
            allocation_slack=alloc.slack,
            saturated=alloc.active,
        )
        signals.update(recorded_extras(self.controller, self.plant_at(t), x, signals))
        return signals

    def sample_times(self, t_final: float) -> np.ndarray:
        """The controller's sample times ``k / control_rate`` in ``[0, t_final)`` [s] (empty: continuous control)."""
        if self.control_rate is None:
            return np.zeros(0)
        k = np.arange(control_samples(t_final, self.control_rate))
        return k / self.control_rate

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
            progress: Show a progress bar on a terminal (:mod:`usm_dyn.simulation.progress`);
                a first compilation of the generated loop says so on standard error.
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
        if self._sampled_natively(method, fixed_step, t_final, dt_out, observers):
            return self._run_sampled_compiled(x0, t_final, fixed_step, dt_out, progress)
        z0 = self.initial_state(x0)
        compiled = self.compile(progress=True)
        run = LoopRun(self, compiled)
        L = self.plant.layout
        atol_z = np.full(z0.size, float(atol))
        atol_z[L.zeta] = atol if atol_velocity is None else atol_velocity
        with (
            RunProgress(t_final, self.controller.name if self.outer is None else self.outer.name)
            if progress
            else nullcontext() as bar
        ):
            on_step = step_callback((bar, *observers), self.plant_state, run.signals)
            last = _LastStep(on_step, z0, self)
            jac = None if compiled is None else (run.jacobian if compiled.has_jacobian else run.difference_jacobian)
            ode = None
            switching = (self.contact is not None and self.contact.switches) or (
                self.outer is not None and self.outer.supervisor is not None
            )
            if method == "CVODES" and self.gust is not None:
                raise ParameterError(
                    "method CVODES holds the plant's current between breakpoints as the generated loop's "
                    "constant, which a gust changes: use a scipy method (BDF), which steps the same generated loop"
                )
            if method == "CVODES" and switching:
                raise ParameterError(
                    "method CVODES cannot locate the contact's state events (a grip that opens and closes): "
                    "use a scipy method (BDF), which steps the same generated loop and locates them"
                )
            if method == "CVODES" and compiled is not None and not compiled.piecewise_constant:
                raise ParameterError(
                    "method CVODES holds the loop's time-dependent inputs constant between breakpoints, but this "
                    "loop's reference, desired wrench or sensor noise moves between them (a ramp): use an implicit "
                    "scipy method (BDF), which steps the same generated loop"
                )
            if (
                compiled is not None
                and compiled.piecewise_constant
                and not switching
                and self.gust is None
                and (method == "CVODES" or (method == "RK23" and fixed_step is not None))
            ):
                ode = (compiled.ode_function(), run.time_parameter)
            try:
                t, Z, nfev, wall = integrate(
                    run.rhs,
                    z0,
                    t_final,
                    method,
                    rtol,
                    atol_z,
                    max_step,
                    dt_out,
                    breakpoints=tuple(sorted({*self.breakpoints, *self.sample_times(t_final)[1:]})),
                    fixed_step=fixed_step,
                    # CVODES is cut into chunks for an observer: without one, it runs uncut.
                    on_step=last if on_step is not None or method != "CVODES" else None,
                    on_segment=run.begin_segment,
                    jac=jac,
                    ode=ode,
                    events=run.events if switching else None,
                )
            except (StateError, NonFiniteError, IntegrationError) as exc:
                # The inputs were checked before the run: a state the model refuses now is the loop's own.
                t_bad = max(last.t, getattr(exc, "t", None) or 0.0)
                raise diverged(self.plant.layout, t_bad, self.plant_state(last.z), exc) from exc
        X = self.plant_state(Z)
        record_start = time.perf_counter()
        rows = [run.signals(float(tk), zk) for tk, zk in zip(t, Z)]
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
        meta["compiled_loop"] = compiled is not None
        exact = compiled is not None and compiled.has_jacobian
        meta["solver"]["exact_jacobian"] = exact and method in IMPLICIT_METHODS and fixed_step is None
        # Where the stepping ran: in C / casadi over the generated loop, or in scipy.
        native = ode is not None and native_stepping(
            method, fixed_step, output_times(t_final, dt_out), self.breakpoints
        )
        meta["solver"]["stepping"] = "native" if native else "scipy"
        meta["record_time_s"] = time.perf_counter() - record_start
        meta.update(self._describe(run.contact_state))
        return SimulationResult(t=t, x=X, layout=L, meta=meta, signals=signals)

    def _describe(self, contact_state=None) -> dict:
        """The run metadata that describes the loop (its parts, actuators, sampling, allocation)."""
        meta = {"controller": self.controller.describe(), "reference": self.reference.describe()}
        if self.outer is not None:
            meta["outer_loop"] = self.outer.describe()
        if self.outer is not None and self.outer.supervisor is not None:
            meta["supervisor"] = self.outer.supervisor.describe((contact_state or {}).get("supervisor"))
        if self.contact is not None:
            meta["contact"] = self.contact.describe(contact_state)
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
        meta["gust"] = None if self.gust is None else self.gust.describe()
        return meta

    # ------------------------------------------------------ the compiled sampled loop
    @property
    def sampled_compiled(self) -> bool:
        """Whether a sampled run steps the compiled sampled loop, the whole run in C
        (:func:`~usm_dyn.controllers.loop.compiled.sampled_applies`; method RK23 at a
        :attr:`sampled_fixed_step`-like fixed step that divides the period, output
        spacing and duration whole numbers of samples, no observer). Nothing is built to tell."""
        if "_sampled_applies" not in self.__dict__:
            from usm_dyn.controllers.loop.compiled import sampled_applies

            self.__dict__["_sampled_applies"] = sampled_applies(self)
        return self.__dict__["_sampled_applies"]

    @property
    def sampled_fixed_step(self) -> float | None:
        """The plant's default fixed step of the compiled sampled loop [s]: the period cut into
        whole steps of at most :data:`SAMPLED_MAX_STEP` (None: continuous control)."""
        if self.control_rate is None:
            return None
        period = 1.0 / self.control_rate
        return period / max(1, int(np.ceil(period / SAMPLED_MAX_STEP - 1e-9)))

    def _sampled_natively(self, method, fixed_step, t_final, dt_out, observers) -> bool:
        if not self.sampled_compiled or method != "RK23" or fixed_step is None or observers:
            return False
        rate = self.control_rate
        whole = [t_final * rate, dt_out * rate, 1.0 / (rate * fixed_step)]
        return all(abs(v - round(v)) < 1e-9 * max(1.0, v) and round(v) >= 1 for v in whole) and (
            round(t_final * rate) % round(dt_out * rate) == 0
        )

    def _run_sampled_compiled(self, x0, t_final, fixed_step, dt_out, progress) -> SimulationResult:
        outcome = self.plant.sampled_run(self, x0, t_final, fixed_step, dt_out, progress)
        return self.sampled_result(x0, t_final, fixed_step, dt_out, outcome, "native")

    def sampled_result(self, x0, t_final, fixed_step, dt_out, outcome, stepping: str) -> SimulationResult:
        """The result of a sampled run made in C (the compiled sampled loop, software or
        processor in the loop: :mod:`usm_dyn.codegen.sil`) from its ``outcome``
        ``(t, x, signals, nfev, wall_time_s, failure)``; a failure raises the DivergedError
        the Python loop raises. ``stepping`` says where it ran (the metadata's ``solver.stepping``)."""
        t, X, signals, nfev, wall, failure = outcome
        if failure is not None:
            t_bad, status = failure
            raise diverged(
                self.plant.layout,
                t_bad,
                X[-1] if len(X) else self.plant.layout.check(x0, "x0"),
                NonFiniteError(f"the compiled sampled loop stopped, {status}", t_bad),
            )
        signals["power"] = self.actuators.power(signals["u_T"], signals["u_J"], X[:, self.plant.layout.zeta][:, 6:])
        signals["energy"] = cumulative_trapezoid(signals["power"], t, initial=0.0)
        meta = run_metadata(
            self.plant,
            t_final,
            wall,
            method="RK23",
            rtol=None,
            atol=None,
            max_step=fixed_step,
            dt_out=dt_out,
            quaternion_gain=self.quaternion_gain,
            nfev=nfev,
            fixed_step=fixed_step,
        )
        meta["compiled_loop"] = True
        meta["solver"].update(atol_velocity=None, exact_jacobian=False, stepping=stepping)
        meta["record_time_s"] = 0.0
        meta.update(self._describe())
        return SimulationResult(t=t, x=X, layout=self.plant.layout, meta=meta, signals=signals)


class _LastStep:
    """The last accepted step of a run (``t`` [s], ``z``) within the state's bounds,
    passed on to ``on_step``. A step beyond them raises the layout's StateError,
    so that a fixed-step run stops where it leaves the bounds, as an adaptive one
    does (whose evaluations check them), not when its numbers overflow."""

    def __init__(self, on_step, z0, loop: "ClosedLoop"):
        self.on_step, self.t, self.z = on_step, 0.0, np.asarray(z0, dtype=float)
        self._loop = loop

    def __call__(self, t, z):
        self._loop.plant.layout.check(self._loop.plant_state(z))
        self.t, self.z = float(t), z
        if self.on_step is not None:
            self.on_step(t, z)


def diverged(layout, t: float, x: np.ndarray, cause: Exception) -> DivergedError:
    """The DivergedError of a run whose last accepted step was at ``t`` [s] with plant state ``x``:
    it names the state entry furthest beyond its scale (:data:`usm_dyn.plant.state.STATE_BOUNDS`)."""
    worst, ratio, value = None, -1.0, float("nan")
    for part, bound in STATE_BOUNDS.items():
        values = np.asarray(x[getattr(layout, part)], dtype=float)
        if values.size:
            scaled = np.where(np.isfinite(values), np.abs(values) / bound, np.inf)
            i = int(np.argmax(scaled))
            if scaled[i] > ratio:
                worst, ratio, value = f"{part}[{i}]", float(scaled[i]), float(values[i])
    reason = str(cause).splitlines()[0] if str(cause) else type(cause).__name__
    return DivergedError(
        f"the closed loop diverged at t = {t:.6g} s (its last accepted step): {worst} = {value:.6g} there, "
        f"the state furthest beyond its scale; then {reason[:200]}",
        t,
        worst,
    )


class LoopRun:
    """One run's own state of a :class:`ClosedLoop`: what the contact latched,
    and with sampled control the holds and the delayed commands.

    Made by :meth:`ClosedLoop.run` (and :meth:`ClosedLoop.new_run`); never
    shared between runs, so that one loop object serves several at once.

    Args:
        loop: The closed loop.
        compiled: Its compiled loop, or None (numpy).
        contact_state: What the contact latched (default: nothing yet; e.g.
            ``{"valve": Valve.locked_at(0.05)}`` to linearise a locked valve).
    """

    def __init__(self, loop: ClosedLoop, compiled=None, contact_state: dict | None = None):
        self.loop = loop
        self.compiled = compiled
        self.contact_state = (
            loop.contact.new_state()
            if contact_state is None and loop.contact is not None
            else dict(contact_state or {})
        )
        self._motion_memo = None
        self.holds: list[ControllerSample] = []
        self.hold_times: list[float] = []
        self._commands: list[tuple] = []
        #: A planning controller's memory of this run (its warm start and statistics), or None.
        self.plan_memory = loop.controller.new_memory() if loop.controller.plans else None

    def begin_segment(self, t: float, z: np.ndarray) -> None:
        """Let the contact latch what it needs at ``t`` [s], where the integration
        (re)starts: 0 or a breakpoint (e.g. the lock angle of a stuck valve);
        with sampled control, take the controller's sample there."""
        loop = self.loop
        if loop.contact is not None:
            motion, xs = self.observe(z)
            loop.contact.on_breakpoint(t, motion, self.contact_state, xs)
        if loop.control_rate is not None and abs(t * loop.control_rate - round(t * loop.control_rate)) < 1e-6:
            self._take_sample(t, z)

    def _motion(self, z: np.ndarray) -> EndEffectorMotion:
        """The end-effector's motion at ``z``; the last one is kept, since every armed event reads
        the same accepted step's state."""
        memo = self._motion_memo
        if memo is None or not np.array_equal(memo[0], z):
            memo = self._motion_memo = (
                np.array(z, dtype=float),
                EndEffectorMotion.of(self.loop.plant, self.loop.plant_state(z)),
            )
        return memo[1]

    def observe(self, z: np.ndarray):
        """``(motion, xs)``: the end-effector's motion and the contact's own states in ``z``."""
        return self._motion(z), self.loop.layout.split(z).contact

    def events(self, t: float, z: np.ndarray) -> tuple:
        """The state events armed from ``t`` [s]: the contact's (a grip that opens or closes) and
        the outer loop's supervisor's (a loss or a slip detected, the task resumed)."""
        loop = self.loop
        out = () if loop.contact is None else loop.contact.events(t, z, self.contact_state, self.observe)
        supervisor = None if loop.outer is None else loop.outer.supervisor
        if supervisor is not None:
            state = self.contact_state.setdefault("supervisor", {})
            observe = self.observe_supervisor
            out = (*out, *supervisor.events(t, state, observe, observe(z), self.rebase_outer))
        return out

    def observe_supervisor(self, z: np.ndarray):
        """``(motion, h_m, xs, command)``: what the outer loop's supervisor reads off ``z`` (the
        end-effector's motion, the measured wrench, the supervisor's own states, the command
        filter's pose)."""
        loop = self.loop
        parts = loop.layout.split(z)
        _, xs, command = loop.outer.split_state(parts.outer)
        return self._motion(z), np.asarray(parts.h_m), np.asarray(xs), np.array(command[:6])

    def rebase_outer(self, t: float, z: np.ndarray) -> np.ndarray:
        """``z`` with the outer loop's law states rebased (:meth:`~usm_dyn.controllers.interaction.
        outer_loop.OuterLoop.rebased_law_state`) so that at ``t`` [s] its output is its
        supervisor's hold pose, and the supervisor's own restarted
        (:meth:`~usm_dyn.controllers.interaction.supervisor.ContactSupervisor.resumed_state`):
        the task resumes without a jump."""
        loop, outer = self.loop, self.loop.outer
        parts = loop.layout.split(z)
        u = time_inputs(loop, t, self.contact_state)
        ref = filtered_reference(parts.filter, u, loop.constants)
        fb = InteractionFeedback(self._motion(z), np.asarray(parts.h_m))
        p = outer.parameters()
        exo = {k: u["outer_" + k] for k in outer.exogenous(0.0)}
        law, xs, _ = outer.split_state(parts.outer)
        u_law, _, _ = outer.law_expression(p, law, ref, fb, exo, NUMPY)
        out = np.array(z, dtype=float)
        start = loop.plant.layout.size + sum(loop.layout.sizes[1:4])
        out[start : start + outer.n_law_states] = outer.rebased_law_state(p, law, u_law, exo["hold"])
        start += outer.n_law_states
        out[start : start + xs.size] = outer.supervisor.resumed_state(xs, fb.motion, fb.h_m)
        return out

    def _take_sample(self, t: float, z: np.ndarray) -> None:
        """Evaluate the controller at the sample ``t`` and hold its outputs until the next."""
        loop = self.loop
        d = loop.delay_samples
        # the commands the actuators receive before this sample's: the last d (zeros before the first)
        issued = [np.concatenate(c) for c in self._commands[max(0, len(self._commands) - d) :]] if d else []
        nothing = np.zeros(loop.plant.n_thrusters + loop.plant.n_joints)
        pending = (*[nothing] * (d - len(issued)), *issued)
        sample, _, _ = loop.controller_update(t, z, time_inputs(loop, t, self.contact_state), self.plan_memory, pending)
        self._commands.append((sample.command[0].copy(), sample.command[1].copy()))
        # Before the first command has passed the delay, the actuators receive nothing.
        command = (
            self._commands[-1 - d]
            if len(self._commands) > d
            else (np.zeros(loop.plant.n_thrusters), np.zeros(loop.plant.n_joints))
        )
        self._commands = self._commands[-(d + 1) :]
        signals = {**sample.signals, "u_T_cmd": command[0], "u_J_cmd": command[1]}
        hold = ControllerSample(
            sample.x_d,
            sample.zeta_d_dot,
            sample.errors,
            sample.ref,
            sample.rates,
            command,
            sample.record,
            signals,
            sample.windup,
        )
        self.holds.append(hold)
        self.hold_times.append(t)

    def hold_at(self, t: float) -> ControllerSample:
        """The hold in force at ``t`` (a sample's own time belongs to it)."""
        k = bisect.bisect_right(self.hold_times, t + 1e-9) - 1
        if k < 0:
            raise UsmError(f"sampled control: no sample taken at or before t = {t:g} s (run the loop through run())")
        return self.holds[k]

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """``z_dot`` at ``t`` [s]: the compiled loop's where it applies, else numpy's.

        A trial point of the solver beyond the state's bounds (a Newton iterate
        of an implicit method, a stage of a step it will reject) gives NaN, which
        makes the solver reject the step and retry a smaller one, instead of
        ending the run: only an accepted step beyond them ends it, as a
        divergence (:class:`_LastStep`)."""
        loop = self.loop
        try:
            if loop.control_rate is not None:
                return loop.evaluate(t, z, self.holds[-1], self.contact_state)[0]
            if self.compiled is not None:
                z_dot = self.compiled.rhs(t, z, self.contact_state)
                if np.all(np.isfinite(z_dot)):
                    return z_dot
            # numpy's is also the path that names a non-finite term
            return loop.evaluate(t, z, contact_state=self.contact_state)[0]
        except StateError:
            return np.full(np.shape(z), np.nan)

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        return self.compiled.jacobian(t, z, self.contact_state)

    def difference_jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        """The compiled loop's forward-difference Jacobian; where it is not finite, that of :meth:`rhs`."""
        J = self.compiled.difference_jacobian(t, z, self.contact_state)
        return J if np.all(np.isfinite(J)) else forward_difference_jacobian(self.rhs)(t, z)

    def time_parameter(self, t: float) -> np.ndarray:
        """The time-dependent inputs at ``t`` [s] as one vector (the native steppers' ``p``)."""
        return self.compiled.time_parameter(t, self.contact_state)

    def signals(self, t: float, z: np.ndarray) -> dict:
        """The recorded signals at one instant (see :meth:`ClosedLoop.run`)."""
        loop = self.loop
        x = loop.plant_state(z)
        if self.compiled is not None:
            sig = self.compiled.signals(t, z, self.contact_state)
        else:
            hold = None if loop.control_rate is None else self.hold_at(t)
            _, sample, sig = loop.evaluate(t, z, hold, self.contact_state)
            sig = loop.record(sample, sig, x, t)
        # Recorded only, so not evaluated on the integrator's calls of the right-hand side.
        sig["power"] = loop.actuators.power(sig["u_T"], sig["u_J"], x[loop.plant.layout.zeta][6:])
        return sig


@dataclass(frozen=True, eq=False)
class _NumpyTerms:
    """The model terms of the wiring with numpy (:class:`~usm_dyn.controllers.loop.wiring.LoopTerms`):
    the plant's Pinocchio terms, the IK on the desired configuration's own
    model object, the allocation and the actuators of the loop, at time ``t``
    (which labels a non-finite term)."""

    loop: ClosedLoop
    t: float
    ops = NUMPY

    @property
    def layout(self):
        return self.loop.plant.layout

    @property
    def controller_model(self):
        return self.loop.controller.usm

    @property
    def plant_model(self):
        return self.loop.plant_at(self.t)

    def normalised(self, x):
        x = np.array(x, dtype=float)
        p = self.layout.p
        x[p] /= np.linalg.norm(x[p])
        return x

    def ik(self, x_d, eta_dot, eta_ddot, x):
        loop = self.loop
        if loop.ik_at == "desired":
            return loop._ik.solve(x_d, eta_dot, eta_ddot)
        return loop._ik.solve(x, eta_dot, eta_ddot, motion=x[self.layout.zeta])

    def _configuration_rate(self, model, x_raw):
        # The rates at the unit quaternion (the terms the controller just
        # computed); p_dot from the raw one, for the norm feedback of (2.19).
        L, gamma = self.layout, self.loop.quaternion_gain
        rates = model.configuration_rate_unchecked(self.normalised(x_raw), gamma)
        rates[L.p] = quaternion_rate(x_raw[L.p], x_raw[L.zeta][3:6], gamma)
        return rates

    def configuration_rate(self, x_raw):
        return self._configuration_rate(self.loop.plant, x_raw)

    def desired_configuration_rate(self, x_d_raw):
        return self._configuration_rate(self.loop._kin, x_d_raw)

    def thrust_matrix(self, x):
        return self.loop.plant.thrust_matrix(x)

    def allocate(self, B, tau):
        alloc = self.loop.allocation.allocate(B, tau, self.loop.actuators)
        return alloc.u_T, alloc.u_J, alloc.tau_c, alloc

    def windup_hold(self, u_T, u_J):
        act = self.loop.actuators
        return bool(any_limit_reached(u_T, u_J, act.parameters())) if act.limited else False

    def actuate(self, state, u_T_cmd, u_J_cmd):
        actuators = self.loop.actuators
        u_T, u_J = actuators.applied(state, u_T_cmd, u_J_cmd)
        return u_T, u_J, actuators.rates(state, u_T_cmd, u_J_cmd)

    def forward_dynamics(self, x, u_T, u_J, wrench=None, inertia=None):
        t = self.t
        plant = self.loop.plant_at(t)
        if wrench is None:
            return plant._forward_dynamics(x, u_T, u_J, None, t), None
        ee_inertia = self.loop.contact.inertia
        zeta_dot = plant._forward_dynamics(x, u_T, u_J, wrench, t, ee_inertia)
        a_ee = plant.ee_jacobian_world(x) @ zeta_dot + plant.ee_bias_acceleration(x)
        return zeta_dot, a_ee[3:]

    def ee_motion(self, x):
        return EndEffectorMotion.of(self.loop.plant, x)

    def check(self, value, name: str):
        return require_finite(value, name, self.t)


def context_of(sample: ControllerSample, t: float, x) -> ControlContext:
    """The :class:`~usm_dyn.controllers.base.ControlContext` of a controller sample."""
    return ControlContext(t=t, x=x, x_d=sample.x_d, zeta_d_dot=sample.zeta_d_dot, errors=sample.errors)

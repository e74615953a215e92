"""Scenario ``thesis-valve`` (spec §6, thesis 5.5): turn a gripped valve.

The gripper variant starts at rest in the thesis-motion shape with its
end-effector frame at the origin, gripping a valve whose axis is inertial x,
against a compliant wall (:func:`usm_dyn.plant.contact.thesis_valve_contact`).
The motion loop is the AIDC of spec §5 with the weighted IK of thesis (5.6).

Controllers (``--controller``):

- ``aidc``: AIDC alone, tracking the filtered roll ramp (thesis fig. 5.8);
- ``ic``: impedance control (5.2) on the filtered roll ramp (thesis 5.5.1);
- ``fc``: PI force control around impedance control, on a desired roll
  moment (thesis 5.5.2): the rate form of spec §6 by default, or the pose
  form (5.5) as printed with the gains (5.8) (``fc_law="position"``).

The roll reference ``r(t)`` ramps from 0 at 10 s to pi/4 at 70 s and holds
(spec §6), through the reference filter (3.1) as in thesis 5.5.1. The
desired moment of ``fc`` rises over 10-20 s to 6 N m (the thesis's peak),
holds, and falls over 10 s, ending at the time that makes
``int h_d dt / k_mu = 0.85 rad``, the thesis's final valve angle: a moment
tracked exactly turns the valve by that much, so the measured final angle
checks the force tracking.

``stuck=True`` locks the valve's shaft elastically from ``ValveTask.stuck_time``
(:class:`usm_dyn.plant.contact.ValveParameters`). The motion loop's AIDC update is
projected onto the box of spec §6 (:data:`~usm_dyn.controllers.motion.aidc.DRAG_BOX`)
unless ``projection=None``. Every time and target is a field of
:class:`ValveTask`; the tests run compressed timelines of the same task.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from usm_dyn.api import load
from usm_dyn.controllers.gain_sets import GAIN_SETS, contact_damping_gain
from usm_dyn.controllers.interaction.force import FC_LAWS, ForceGains, WrenchProfile, rate_form_gains
from usm_dyn.controllers.interaction.impedance import ImpedanceControl, ImpedanceGains
from usm_dyn.controllers.interaction.outer_loop import CommandFilterGains
from usm_dyn.controllers.interaction.supervisor import ContactSupervisor, SupervisorParameters
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.kinematics import IKOptions
from usm_dyn.controllers.loop.reference import RampReference, ReferenceFilter, ReferenceFilterGains
from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains, ValveAdaptation
from usm_dyn.controllers.registry import OUTER_NAMES
from usm_dyn.errors import ParameterError, VariantError
from usm_dyn.experiments.scenario import ClosedLoopScenario, run_closed_loop
from usm_dyn.experiments.thesis_motion import plant_and_model
from usm_dyn.plant.contact import Contact, ValveParameters, thesis_valve_contact
from usm_dyn.plant.grasp import FAULT_TIME, GRASPS, Grasp, GraspParameters
from usm_dyn.plant.model_error import ModelMismatch
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.plant.sensor import ForceTorqueSensor, SensorParameters
from usm_dyn.plant.water import CurrentGust
from usm_dyn.simulation.result import SimulationResult

#: The motion loop of every thesis-valve run (spec §6: the AIDC of spec §5); alone, it is the ``aidc`` run.
MOTION = AIDC

#: The controllers of thesis-valve: the motion loop alone, then the outer loops of thesis ch. 5.
CONTROLLERS = (MOTION.name, *OUTER_NAMES)


@dataclass(frozen=True)
class ValveTask:
    """Timeline and targets of thesis-valve; the defaults are spec §6.

    Attributes:
        target_angle: Valve angle the task asks for [rad]; thesis 5.2: pi/4.
        ramp_start, ramp_end: The roll reference ramps from 0 to
            ``target_angle`` between these times [s]; spec §6: 10 and 70.
        reference_filter: Gains of the reference filter (3.1); spec §4.
        fc_peak_moment: Plateau of ``fc``'s desired roll moment [N m]; 6,
            the thesis's peak.
        fc_final_angle: Valve angle an exactly tracked desired moment
            produces, ``int h_d dt / k_mu`` [rad]; 0.85, thesis fig. 5.11.
        fc_rise_start, fc_ramp_time: Start of the rise and duration of the
            rise and of the fall of the desired moment [s]; 10 and 10.
        stuck_time: When ``stuck`` runs lock the valve [s]; spec §6: 30, a
            third into the ramp.
        fc_law: ``"rate"`` (spec §6, the default) or ``"position"`` (thesis
            (5.5) as printed; unstable on this valve with (5.8)), see
            :mod:`usm_dyn.controllers.interaction.force`.
        fc_gains: Force gains; default the law's own
            (:data:`~usm_dyn.controllers.interaction.force.RATE_FORM_GAINS`, or (5.8)).
        fc_channels: ``"all"`` (spec §6: the force law in all six channels) or ``"contact"``
            (only where the contact pushes back, :meth:`~usm_dyn.plant.contact.Contact.wrench_channels`:
            the wall's force and the valve's moment, the grip's forces and moment; the other
            channels keep the impedance controller's pose); None: :func:`fc_channels_for` the
            grasp. Without sensor noise the two are the same run on the ideal valve: what the
            law sees in a free channel is zero.
    """

    target_angle: float = np.pi / 4
    ramp_start: float = 10.0
    ramp_end: float = 70.0
    reference_filter: ReferenceFilterGains = field(default_factory=ReferenceFilterGains)
    fc_peak_moment: float = 6.0
    fc_final_angle: float = 0.85
    fc_rise_start: float = 10.0
    fc_ramp_time: float = 10.0
    stuck_time: float = 30.0
    fc_law: str = "rate"
    fc_gains: ForceGains | None = None
    fc_channels: str | None = None

    def __post_init__(self) -> None:
        if self.fc_law not in FC_LAWS:
            raise ParameterError(f"fc_law: expected one of {list(FC_LAWS)}, got {self.fc_law!r}")
        if self.fc_channels is not None and self.fc_channels not in FC_CHANNELS:
            raise ParameterError(f"fc_channels: expected one of {list(FC_CHANNELS)}, got {self.fc_channels!r}")
        if self.fc_gains is not None and not isinstance(self.fc_gains, ForceGains):
            raise ParameterError(f"fc_gains: expected ForceGains or None, got {type(self.fc_gains).__name__}")
        for name in (
            "target_angle",
            "ramp_start",
            "ramp_end",
            "fc_peak_moment",
            "fc_final_angle",
            "fc_rise_start",
            "fc_ramp_time",
            "stuck_time",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value)):
                raise ParameterError(f"valve task {name}: expected a finite number, got {value!r}")
        if not 0 <= self.ramp_start < self.ramp_end:
            raise ParameterError(
                f"valve task: expected 0 <= ramp_start < ramp_end [s], got {self.ramp_start}, {self.ramp_end}"
            )
        if self.fc_peak_moment == 0 or self.fc_ramp_time <= 0 or self.fc_rise_start < 0 or self.stuck_time < 0:
            raise ParameterError(
                "valve task: expected a non-zero fc_peak_moment, fc_ramp_time > 0, "
                "fc_rise_start >= 0 and stuck_time >= 0"
            )

    def force_gains(self) -> ForceGains:
        """The force gains ``fc`` runs with."""
        return self.fc_gains or FC_LAWS[self.fc_law].default_gains()

    def reference(self) -> RampReference:
        """The roll ramp ``r(t)``."""
        return RampReference((0.0, 0.0, 0.0, self.target_angle, 0.0, 0.0), self.ramp_start, self.ramp_end)

    def desired_wrench(self, valve: ValveParameters | None = None) -> WrenchProfile:
        """``fc``'s desired wrench: zero force and a roll moment lasting so that
        ``int h_d dt = k_mu fc_final_angle``."""
        k_mu = (valve or ValveParameters()).k_mu
        # impulse = peak (rise/2 + plateau + fall/2) = peak (t_fall - t_rise) for equal ramps
        t_fall = self.fc_rise_start + k_mu * self.fc_final_angle / self.fc_peak_moment
        if t_fall < self.fc_rise_start + self.fc_ramp_time:
            raise ParameterError(
                f"valve task: a {self.fc_peak_moment:g} N m plateau reaches {self.fc_final_angle:g} rad before its "
                f"{self.fc_ramp_time:g} s rise ends; lower fc_peak_moment or shorten fc_ramp_time"
            )
        return WrenchProfile(
            (0.0, 0.0, 0.0, self.fc_peak_moment, 0.0, 0.0),
            self.fc_rise_start,
            self.fc_ramp_time,
            t_fall,
            self.fc_ramp_time,
        )

    def describe(self) -> dict:
        out = {
            k: getattr(self, k)
            for k in (
                "target_angle",
                "ramp_start",
                "ramp_end",
                "fc_peak_moment",
                "fc_final_angle",
                "fc_rise_start",
                "fc_ramp_time",
                "stuck_time",
                "fc_law",
                "fc_channels",
            )
        }
        out["fc_gains"] = {k: getattr(self.force_gains(), k).tolist() for k in ("K_P", "K_I")}
        g = self.reference_filter
        out["reference_filter"] = {"M_d": g.M_d.tolist(), "D_d": g.D_d.tolist(), "G_d": g.G_d.tolist()}
        return out


#: ``--fc-channels``: where the force law acts (:class:`ValveTask`).
FC_CHANNELS = ("all", "contact")


def fc_channels_for(task: ValveTask, grasp: str) -> str:
    """Where FC's force law acts: the task's choice, else ``contact`` on spec §12's realistic
    grasp (its free rotations would integrate the sensor's noise into a drifting pose; measured
    in ``docs/contact-loss.md``) and spec §6's ``all`` on the thesis's ideal one."""
    return task.fc_channels or ("contact" if grasp == "realistic" else "all")


def ik_weights(n_joints: int) -> tuple[float, ...]:
    """``W = blockdiag(I3, I3, I_{n-1}, 0.1)`` of thesis (5.6): the gripper joint is cheap."""
    return (1.0,) * (6 + n_joints - 1) + (0.1,)


def valve_gain_set(gain_set: str | None, actuation: Actuation | None, plant) -> str:
    """The gain set a thesis-valve run uses: ``gain_set``, or by default ``thesis`` with
    ideal actuators and continuous control and ``realistic`` otherwise (spec §9).

    Raises:
        ParameterError: a name not in :data:`~usm_dyn.controllers.gain_sets.GAIN_SETS`.
    """
    if gain_set is None:
        return (actuation or Actuation()).timing(plant).default_set
    if gain_set not in GAIN_SETS:
        raise ParameterError(f"thesis-valve --gains: expected one of {list(GAIN_SETS)}, got {gain_set!r}")
    return gain_set


def check_grasp(
    grasp: str,
    grip_fault: bool,
    with_valve: bool = True,
    adapt_valve: bool = False,
    t_final: float | None = None,
    gust: bool = False,
    supervised: bool | None = None,
) -> None:
    """Raise :class:`~usm_dyn.errors.ParameterError` unless the grasp options fit together (spec §12).

    Args:
        grasp: ``ideal`` or ``realistic`` (:data:`~usm_dyn.plant.grasp.GRASPS`).
        grip_fault: Whether the gripper fails at :data:`~usm_dyn.plant.grasp.FAULT_TIME`.
        with_valve, adapt_valve: The run's other valve options.
        t_final: The run's duration [s] (None: not checked): a fault or a gust must start inside it.
        gust: Whether the run has spec §12's gust.
        supervised: Whether IC and FC have spec §12's supervisor (None: the default, with the
            realistic grasp only).
    """
    if grasp not in GRASPS:
        raise ParameterError(f"--grasp: expected one of {list(GRASPS)}, got {grasp!r}")
    if grasp != "realistic" and grip_fault:
        raise ParameterError("--grip-fault opens the realistic grasp: it needs --grasp realistic")
    if grasp != "realistic" and supervised is not None:
        raise ParameterError(
            "--without-supervisor: the supervisor (spec §12) watches the realistic grasp; it applies to "
            "--grasp realistic only"
        )
    if grasp == "realistic" and (not with_valve or adapt_valve):
        raise ParameterError(
            "--grasp realistic holds the valve: it cannot be combined with --without-valve or --adapt-valve"
        )
    if gust and t_final is not None and t_final <= CurrentGust().t_start:
        raise ParameterError(
            f"--gust blows from t = {CurrentGust().t_start:g} s: the run must last longer, got --t-final {t_final:g}"
        )
    if grip_fault and t_final is not None and t_final <= FAULT_TIME:
        raise ParameterError(
            f"--grip-fault opens the grip at t = {FAULT_TIME:g} s: the run must last longer, got --t-final {t_final:g}"
        )


def valve_loop(
    controller: str = "ic",
    *,
    task: ValveTask | None = None,
    stuck: bool = False,
    with_valve: bool = True,
    sensor: SensorParameters | None = None,
    command_filter: CommandFilterGains | None = None,
    theta=None,
    backend: str = "numpy",
    projection=DRAG_BOX,
    adapt_valve: ValveAdaptation | bool = False,
    actuation: Actuation | None = None,
    model_error: ModelMismatch | None = None,
    current=None,
    gain_set: str | None = None,
    grasp: str = "ideal",
    grip_fault: bool = False,
    gust: bool = False,
    supervised: bool | None = None,
) -> tuple[ClosedLoop, np.ndarray]:
    """The closed loop of spec §6 and its initial plant state.

    Args:
        controller: ``aidc``, ``ic`` or ``fc``.
        task: Timeline and targets (default spec §6).
        stuck: Stick the valve from ``task.stuck_time``.
        with_valve: False drops the valve and the wall (the "without the
            external moment" runs of thesis figs. 5.6-5.7).
        sensor: Force/torque sensor parameters (noise, filter constant).
        command_filter: Command filter of the outer loop.
        theta: The plant's true drag coefficients (default spec §3).
        backend: ``"numpy"`` or ``"compiled"`` for the plant and the AIDC's model.
        projection: Box of the AIDC update (spec §6: :data:`DRAG_BOX`); None
            runs the thesis's unprojected update.
        adapt_valve: Put the valve in AIDC's model, its viscosity adapted
            (:class:`~usm_dyn.controllers.motion.aidc.ValveAdaptation`; True: the
            default weights for the spec valve). Default off, as spec §6.
        model_error: The controller's model differs from the plant (spec §10,
            :class:`~usm_dyn.plant.model_error.ModelMismatch`); default none.
        actuation: Actuators, allocation and sampled control (default: the
            thesis's ideal actuators, ``pinv``, continuous control).
        current: Constant water velocity in the inertial frame [m/s] (default
            none, as spec §6); the plant meets it, the controller's model does not know it.
        gain_set: ``thesis`` (spec §6) or ``realistic`` (spec §11's rule for the run's lags, rate
            and delay, with the contact's damping in AIDC's derivative gain, and IC's and FC's sets
            below the inner loop: :mod:`usm_dyn.controllers.gain_sets`); default :func:`valve_gain_set`.
            FC's force gains given in ``task`` are kept.
        grasp: ``ideal`` (the thesis's grip, which never slips or lets go, and the wall) or
            ``realistic`` (spec §12: the valve as a body, held by a grip that slips and opens,
            :class:`~usm_dyn.plant.grasp.Grasp`).
        grip_fault: With the realistic grasp, the gripper opens at
            :data:`~usm_dyn.plant.grasp.FAULT_TIME` whatever the controller does (spec §12).
        gust: Spec §12's current gust (:class:`~usm_dyn.plant.water.CurrentGust`: 0.6 m/s along
            inertial -x from 40 s to 46 s), which the plant meets and the controller's model does not.
        supervised: Whether IC and FC have spec §12's supervisor
            (:class:`~usm_dyn.controllers.interaction.supervisor.ContactSupervisor`, its threshold from
            the sensor's noise); default: with the realistic grasp. AIDC alone has no outer loop to supervise.
    """
    if controller not in CONTROLLERS:
        raise VariantError(f"unknown controller {controller!r} for thesis-valve; expected one of {list(CONTROLLERS)}")
    if stuck and not with_valve:
        raise ParameterError("--stuck applies to the valve; it cannot be combined with --without-valve")
    check_grasp(grasp, grip_fault, with_valve, bool(adapt_valve), supervised=supervised)
    task = task or ValveTask()
    plant, model = plant_and_model(load("gripper", theta=theta, backend=backend), model_error, current)
    n = plant.n_joints
    stuck_time = task.stuck_time if stuck else None
    if grasp == "realistic":
        contact = Contact(
            [Grasp(GraspParameters(stuck_time=stuck_time, fault_time=FAULT_TIME if grip_fault else None))]
        )
    else:
        contact = thesis_valve_contact(stuck_time) if with_valve else None
    if adapt_valve is True:
        if contact is None:
            raise ParameterError("adapt_valve needs the valve (with_valve=True)")
        adapt_valve = ValveAdaptation.of(contact.term("valve").params)
    timing = (actuation or Actuation()).timing(plant)
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    realistic = valve_gain_set(gain_set, actuation, plant) == "realistic"
    if not realistic:
        gains = AIDCGains.thesis(n, projection=projection)
    else:
        gains = AIDCGains.realistic(n, timing, projection=projection)
        if contact is not None and gains.k_s > 0:  # the contact's load on the derivative gain (gain_sets)
            gains = dataclasses.replace(gains, K_D=gains.K_D + contact_damping_gain(model, x0, contact.damping()))
    aidc = AIDC(model, gains, valve=adapt_valve or None)
    impedance = ImpedanceGains.realistic(timing) if realistic else None
    outer = None
    supervisor = None
    if grasp == "realistic" and supervised is not False:
        supervisor = ContactSupervisor(
            SupervisorParameters.for_grasp(contact.terms[0].params, sensor or SensorParameters())
        )
    if controller == "ic":
        outer = ImpedanceControl(impedance, command_filter=command_filter, supervisor=supervisor)
    elif controller == "fc":
        valve = contact.terms[0].params if contact is not None else None  # the valve's, or the grasp's k_mu
        gains = task.force_gains()
        if task.fc_gains is None and task.fc_law == "rate" and (grasp == "realistic" or realistic):
            # spec §6's rule on what the end-effector pushes against (the grip's stiffness is 100
            # times the wall's), its moment integral below the inner loop for a realistic set
            stiffness = valve.k_p if grasp == "realistic" else contact.term("wall").params.k
            gains = rate_form_gains(stiffness, valve.k_mu, timing if realistic else None)
        if fc_channels_for(task, grasp) == "contact" and contact is not None:
            gains = dataclasses.replace(gains, channels=tuple(contact.wrench_channels()))
        outer = FC_LAWS[task.fc_law](
            task.desired_wrench(valve), gains, impedance, command_filter=command_filter, supervisor=supervisor
        )
    loop = ClosedLoop(
        plant,
        aidc,
        task.reference(),
        ref_filter=ReferenceFilter(task.reference_filter),
        ik=IKOptions(weights=ik_weights(n)),
        outer=outer,
        contact=contact,
        sensor=None if contact is None else ForceTorqueSensor(sensor),
        gust=CurrentGust() if gust else None,
        **(actuation or Actuation()).loop_options(plant),
    )
    return loop, x0


def thesis_valve(
    controller: str = "ic",
    *,
    task: ValveTask | None = None,
    stuck: bool = False,
    sensor_noise: float = 0.0,
    seed: int = 0,
    t_final: float = 100.0,
    with_valve: bool = True,
    command_bandwidth: float | None = None,
    method: str | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    dt_out: float = 0.05,
    max_step: float = np.inf,
    theta=None,
    backend: str = "numpy",
    projection=DRAG_BOX,
    adapt_valve: ValveAdaptation | bool = False,
    actuation: Actuation | None = None,
    model_error: ModelMismatch | None = None,
    current=None,
    gain_set: str | None = None,
    grasp: str = "ideal",
    grip_fault: bool = False,
    gust: bool = False,
    supervised: bool | None = None,
    progress: bool = False,
    observers: tuple = (),
) -> SimulationResult:
    """Run spec §6 with one controller (see :func:`valve_loop`).

    Args:
        sensor_noise: Standard deviation of the sensor's white noise [N, N m].
        seed: Seed of the sensor noise.
        t_final: Duration [s].
        command_bandwidth: Command filter bandwidth [rad/s] (default
            :class:`~usm_dyn.controllers.interaction.outer_loop.CommandFilterGains`).
        method, rtol, atol, max_step, dt_out: Integrator; default AIDC's ``solver``
            (:func:`~usm_dyn.experiments.scenario.run_closed_loop`).
        actuation: Actuators, allocation and sampled control (:class:`~usm_dyn.controllers.loop.actuation.Actuation`).
        model_error: The controller's model differs from the plant (spec §10).
        current: Water velocity in the inertial frame [m/s] (see :func:`valve_loop`).
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).
    """
    check_grasp(grasp, grip_fault, with_valve, bool(adapt_valve), t_final, gust, supervised)
    task = task or ValveTask()
    task = dataclasses.replace(task, fc_channels=fc_channels_for(task, grasp))
    loop, x0 = valve_loop(
        controller,
        task=task,
        stuck=stuck,
        with_valve=with_valve,
        sensor=SensorParameters(noise_std=sensor_noise, seed=seed),
        command_filter=None if command_bandwidth is None else CommandFilterGains(command_bandwidth),
        theta=theta,
        backend=backend,
        projection=projection,
        adapt_valve=adapt_valve,
        actuation=actuation,
        model_error=model_error,
        current=current,
        gain_set=gain_set,
        grasp=grasp,
        grip_fault=grip_fault,
        gust=gust,
        supervised=supervised,
    )
    # The interaction loops' reference ramps change between breakpoints, which CVODES's
    # constant inputs cannot hold: the compiled loop steps in scipy's BDF, as the Python one.
    # rtol 1e-6, the tolerance docs/thesis-valve.md was measured at (thesis-motion's AIDC
    # runs at 5e-7, chosen against its own summary metrics).
    solver = dataclasses.replace(MOTION.solver, rtol=1e-6, compiled_method=None)
    result = run_closed_loop(
        loop,
        x0,
        t_final,
        solver,
        method=method,
        rtol=rtol,
        atol=atol,
        dt_out=dt_out,
        max_step=max_step,
        progress=progress,
        observers=observers,
    )
    meta = {
        **result.meta,
        "scenario": "thesis-valve",
        "task": task.describe(),
        "stuck": stuck,
        "with_valve": with_valve,
        "current": loop.plant.current.tolist(),
        "model_error": None if model_error is None else model_error.describe(),
        "gain_set": valve_gain_set(gain_set, actuation, loop.plant),
        "grasp": grasp,
        "grip_fault": grip_fault,
        "gust": loop.gust.describe() if loop.gust is not None else None,
        "supervised": loop.outer is not None and loop.outer.supervisor is not None,
    }
    return SimulationResult(result.t, result.x, result.layout, meta, result.signals)


class ThesisValve(ClosedLoopScenario):
    """Spec §6 (thesis 5.5): the gripper turns a valve by pi/4 against a wall, with AIDC alone, IC or FC."""

    name = "thesis-valve"
    summary = "spec 6 / thesis 5.5: gripper variant turns a valve by pi/4 against a wall (AIDC alone, IC or FC), 100 s"
    variant = "gripper"
    t_final = 100.0
    controllers = CONTROLLERS
    default_controller = "ic"
    main_metrics = (
        "final_valve_angle_rad",
        "peak_moment_Nm",
        "rms_moment_tracking_error_Nm",
        "rms_position_error_m",
        "max_abs_u_T_N",
        "energy_J",
    )

    def initial_state(self, usm) -> np.ndarray:
        return state_with_ee_at(usm, thesis_initial_joints(usm))

    def check_own(self, options, controller) -> None:
        if options.gain_set is not None:
            valve_gain_set(options.gain_set, None, None)  # a set's name, before anything runs
        check_grasp(
            options.grasp or "ideal",
            options.grip_fault,
            not options.without_valve,
            options.adapt_valve,
            self.duration(options),
            options.gust,
            False if options.without_supervisor else None,
        )

    def run(self, options, *, progress: bool = False, observers: tuple = ()) -> SimulationResult:
        return thesis_valve(
            options.controller or self.default_controller,
            task=ValveTask(fc_law=options.fc_law or "rate", fc_channels=options.fc_channels),
            stuck=options.stuck,
            with_valve=not options.without_valve,
            sensor_noise=options.sensor_noise or 0.0,
            seed=options.seed or 0,
            t_final=self.duration(options),
            theta=options.theta,
            projection=None if options.projection is False else DRAG_BOX,
            adapt_valve=options.adapt_valve,
            gain_set=options.gain_set,
            grasp=options.grasp or "ideal",
            grip_fault=options.grip_fault,
            gust=options.gust,
            supervised=False if options.without_supervisor else None,
            progress=progress,
            observers=observers,
            **self.solver_options(options),
        )

    def tag(self, options) -> str:
        return super().tag(options) + ("_stuck" if options.stuck else "")

    def title(self, options) -> str:
        return super().title(options) + (" (stuck valve)" if options.stuck else "")

    def surroundings(self):
        return thesis_valve_contact().describe()

    @property
    def metrics_type(self):
        from usm_dyn.experiments.metrics import ValveMetrics

        return ValveMetrics

    def metrics_function(self, label, result):
        from usm_dyn.experiments.metrics import valve_metrics

        return valve_metrics(label, result)

    def figures(self, result, out_dir, tag):
        from usm_dyn.experiments.figures.valve import plot_valve_run

        return plot_valve_run(result, out_dir, tag=tag)

    def write_tables(self, rows, out_dir, stem):
        from usm_dyn.experiments.metrics import write_valve_tables

        return write_valve_tables(rows, out_dir, stem=stem)

    def markdown(self, rows):
        from usm_dyn.experiments.metrics import valve_markdown

        return valve_markdown(rows)

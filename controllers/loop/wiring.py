"""The closed loop of thesis fig. 3.4 (and figs. 5.2-5.3), wired once: numpy and casadi evaluate this one wiring.

reference r(t) -> filter (3.1) -> [outer loop] -> differential IK (3.2-3.4) at the
desired configuration -> desired states (4.1.1) -> the controller's law ->
allocation (4.3) -> actuators -> plant (2.48) [-> contact, sensor, outer loop].

Everything with memory is one state vector (:class:`LoopLayout`)::

    z = [x (plant), eta_f, eta_f_dot (filter), q_d (desired configuration), xc (controller),
         outer loop, h_m (sensor), actuators, contact (a body the contact couples, e.g. the valve)]

The wiring is written against :mod:`usm_dyn.ops` and an evaluator of the
model terms (:class:`LoopTerms`): :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`
gives it Pinocchio's terms on numpy arrays, :mod:`usm_dyn.codegen.generators.closed_loop`
the symbolic model on casadi expressions, from which the C is generated.
The laws it calls are the laws' own methods (:meth:`Controller.law
<usm_dyn.controllers.base.Controller.law>`, :meth:`OuterLoop.rates_expression
<usm_dyn.controllers.interaction.outer_loop.OuterLoop.rates_expression>`, the
contact's ``*_expression`` methods, :func:`~usm_dyn.plant.sensor.filter_rate`).

The constant inputs ``p`` (the gains, the filter matrices, the IK's weights,
the contact's and the outer loop's parameters) and the time-dependent inputs
``u`` (the reference ``r``, the outer loop's exogenous inputs, what the
contact latched, the sensor's noise) are dictionaries by name: the generated
loops' inputs are the same names (:func:`constant_inputs`, :func:`time_inputs`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from usm_dyn.controllers.base import Controller
from usm_dyn.controllers.interaction.outer_loop import FilteredPose, InteractionFeedback, OuterLoop
from usm_dyn.controllers.loop.reference import filter_acceleration
from usm_dyn.controllers.loop.tracking import TrackingErrors, tracking_errors
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.contact import Contact, EndEffectorMotion
from usm_dyn.plant.sensor import filter_rate
from usm_dyn.plant.state import StateLayout

#: Size of the reference filter's state ``(eta_f, eta_f_dot)``.
FILTER_STATES = 12
#: Size of the sensor's state ``h_m``.
SENSOR_STATES = 6


@dataclass(frozen=True)
class LoopLayout:
    """Where each part sits in ``z`` (see the module docstring).

    Attributes:
        plant: The plant's state layout.
        n_controller: The law's own states (estimates, integrators).
        n_outer: The outer loop's states (0: none).
        n_sensor: The sensor's states (6 with a contact, else 0).
        n_actuators: The lagged actuators' states (0: ideal).
        n_contact: The contact's own states (0: none; the realistic grasp's valve and slip, spec §12).
    """

    plant: StateLayout
    n_controller: int
    n_outer: int = 0
    n_sensor: int = 0
    n_actuators: int = 0
    n_contact: int = 0

    @property
    def sizes(self) -> tuple[int, ...]:
        """The sizes of ``[x, filter, q_d, xc, outer, sensor, actuators, contact]``."""
        P = self.plant
        return (
            P.size,
            FILTER_STATES,
            P.nq,
            self.n_controller,
            self.n_outer,
            self.n_sensor,
            self.n_actuators,
            self.n_contact,
        )

    @property
    def size(self) -> int:
        return sum(self.sizes)

    @property
    def controller(self) -> slice:
        """The states a sampled controller advances by its own update: filter, ``q_d``, ``xc``, outer loop."""
        start = self.plant.size
        return slice(start, start + sum(self.sizes[1:5]))

    def split(self, z) -> "LoopParts":
        """The parts of ``z`` (numpy array or casadi column; slices, no copies)."""
        return LoopParts(*_pieces(z, self.sizes))

    def split_controller(self, state) -> tuple:
        """``(filter, q_d, xc, outer)`` of the controller's states ``z[self.controller]``."""
        return tuple(_pieces(state, self.sizes[1:5]))


def _pieces(v, sizes) -> list:
    """``v`` cut into consecutive slices of ``sizes``."""
    out, start = [], 0
    for size in sizes:
        out.append(v[start : start + size])
        start += size
    return out


@dataclass(frozen=True)
class LoopParts:
    """The parts of ``z``: plant state, filter, desired configuration, controller, outer loop, sensor,
    actuators, the contact's own states."""

    x: Any
    filter: Any
    q_d: Any
    xc: Any
    outer: Any
    h_m: Any
    actuators: Any
    contact: Any = None


class LoopTerms(Protocol):
    """What the wiring needs of the model, evaluated by numpy or by casadi.

    Attributes:
        ops: The operations the laws are written against.
        layout: The plant's state layout.
        controller_model: The model the controller's law reads (its own).
        plant_model: The plant's model terms (what a signal such as AIDC's ``D_true`` reads).
    """

    ops: Ops
    layout: StateLayout
    controller_model: Any
    plant_model: Any

    def normalised(self, x):
        """``x`` with its quaternion of unit norm."""

    def ik(self, x_d, eta_dot, eta_ddot, x):
        """``(zeta_d, zeta_d_dot)`` of the differential IK at the desired state ``x_d`` (its
        ``zeta`` unused; ``x`` the plant's, for an IK at the actual configuration)."""

    def configuration_rate(self, x_raw):
        """The plant's ``[eta1_dot, p_dot, q_dot]`` with the norm feedback of thesis (2.19) on the raw quaternion."""

    def desired_configuration_rate(self, x_d_raw):
        """The same for the desired configuration ``[eta1_d, p_d, q_d, zeta_d]``."""

    def thrust_matrix(self, x):
        """``B(q)`` (nv, m)."""

    def allocate(self, B, tau):
        """``(u_T_cmd, u_J_cmd, tau_c, record)``: thesis (4.3) (``record``: the allocation's records, or None)."""

    def windup_hold(self, u_T_cmd, u_J_cmd):
        """1 (True) while a command lies at or beyond its actuator's limit
        (:func:`~usm_dyn.plant.actuators.any_limit_reached`; 0 without limits)."""

    def actuate(self, state, u_T_cmd, u_J_cmd):
        """``(u_T, u_J, state_dot)``: what the actuators apply, and their states' rates."""

    def forward_dynamics(self, x, u_T, u_J, wrench=None, inertia=None):
        """``(zeta_dot, omega_ee_dot)``: thesis (2.48) with an end-effector wrench and
        rotational inertia (the end-effector's angular acceleration with a wrench, else None)."""

    def ee_motion(self, x) -> EndEffectorMotion:
        """The end-effector's pose and twist (inertial frame)."""

    def check(self, value, name: str):
        """``value``, or an error naming ``name`` where it is not finite (numpy; casadi passes it)."""


@dataclass(frozen=True)
class ControllerSample:
    """What the controller side gives at one instant (a sampled controller holds it).

    Attributes:
        x_d: The desired state ``[eta1_d, p_d, q_d, zeta_d]``.
        zeta_d_dot: Its acceleration.
        errors: The tracking errors (thesis 4.1.1).
        ref: The filtered reference (3.1).
        rates: The rates of ``[filter, q_d, xc]``.
        command: ``(u_T_cmd, u_J_cmd)``.
        record: The allocation's records (numpy), or None.
        signals: What it records.
        windup: 1 (True) while a command lies at or beyond its limit: the law's
            states and the outer loop's own stop (spec §11, conditional integration).
    """

    x_d: Any
    zeta_d_dot: Any
    errors: TrackingErrors
    ref: FilteredPose
    rates: Any
    command: tuple
    record: Any
    signals: dict = field(default_factory=dict)
    windup: Any = 0


def filtered_reference(f, u: dict, p: dict, ops: Ops = NUMPY) -> FilteredPose:
    """The reference filter's output (3.1) from its state ``f = (eta_f, eta_f_dot)``, the
    reference ``u["r"]`` and the filter's constants ``p`` (``A_f``, ``B_f``, ``a_max``)."""
    acceleration = filter_acceleration(p["A_f"], p["B_f"], f[:6], f[6:], u["r"], p["a_max"], ops)
    return FilteredPose(f[:6], f[6:], acceleration)


def controller_side(
    E: LoopTerms, controller: Controller, outer: OuterLoop | None, parts: LoopParts, x, u: dict, p: dict, law_p: dict
) -> ControllerSample:
    """The controller at one instant: filter, outer loop's command, IK, errors, law, allocation.

    Args:
        E: The model terms.
        controller: The motion law.
        outer: The outer loop (None: the motion loop tracks the filtered reference).
        parts: The parts of ``z``.
        x: The plant state, unit quaternion.
        u: The time-dependent inputs (``r``).
        p: The constant inputs (``A_f``, ``B_f``).
        law_p: The law's parameters (:meth:`~usm_dyn.controllers.base.Controller.law_parameters`).
    """
    ops, L = E.ops, E.layout
    ref = filtered_reference(parts.filter, u, p, ops)
    eta_d, eta_d_dot, eta_d_ddot = (ref.eta, ref.eta_dot, ref.eta_ddot) if outer is None else outer.command(parts.outer)
    at_rest = ops.zeros(L.nv)
    cfg = E.normalised(ops.concat([parts.q_d, at_rest]))[: L.nq]
    zeta_d, zeta_d_dot = E.ik(ops.concat([cfg, at_rest]), eta_d_dot, eta_d_ddot, x)
    x_d = ops.concat([cfg, zeta_d])
    xd_dot = E.desired_configuration_rate(ops.concat([parts.q_d, zeta_d]))
    errors = tracking_errors(L, x, x_d, zeta_d_dot, ops)
    out = controller.law(E.controller_model, x, errors, parts.xc, law_p, ops)
    E.check(out.tau, f"{controller.name} control force")
    u_T, u_J, tau_c, record = E.allocate(E.thrust_matrix(x), out.tau)
    # spec §11, no wind-up: the law's states (estimates, integrators) stop while a command is at a limit
    # (conditional integration: the update that the saturated command cannot carry out is not made)
    hold = E.windup_hold(u_T, u_J)
    filter_rates = ops.concat([ref.eta_dot, ref.eta_ddot])
    if outer is not None and outer.supervisor is not None:
        # spec §12: while the supervisor holds (contact lost or slipping) the update stops too, and
        # so does the reference filter, whose input is read on the task's stopped clock
        freeze = outer.freeze_expression({"mode": u["outer_mode"]}, ops)
        hold = ops.fmax(hold, freeze)
        filter_rates = ops.where(freeze, 0 * filter_rates, filter_rates)
    xc_dot = ops.where(hold, 0 * out.xc_dot, out.xc_dot) if out.xc_dot.shape[0] else out.xc_dot
    signals = {
        "eta_ee_d": eta_d,
        "zeta_d": zeta_d,
        "s": out.s,
        "y_tilde": errors.y_tilde,
        "tau_c": tau_c,
        **out.signals,
    }
    rates = ops.concat([filter_rates, xd_dot, xc_dot])
    return ControllerSample(x_d, zeta_d_dot, errors, ref, rates, (u_T, u_J), record, signals, hold)


def plant_side(
    E: LoopTerms,
    outer: OuterLoop | None,
    contact: Contact | None,
    parts: LoopParts,
    x_raw,
    x,
    command: tuple,
    ref: FilteredPose | None,
    u: dict,
    p: dict,
    signals: dict,
    windup=0,
):
    """The actuators, the plant and, with a contact, the wrench, the sensor and the outer loop.

    Args:
        command: ``(u_T_cmd, u_J_cmd)`` the actuators receive.
        ref: The filtered reference, or None when the outer loop is not to be
            evaluated (a sampled controller holds its rates).
        u: The time-dependent inputs (the contact's ``<term>_<name>``, the
            outer loop's ``outer_<name>``, the sensor's ``noise``).
        p: The constant inputs (``gamma``, ``tau_s``, the contact's and the outer loop's parameters).
        signals: Updated with what the plant side records.

    Returns:
        ``(x_dot, outer_dot, h_m_dot, actuator_dot, contact_dot)`` (the last four empty where absent).
    """
    ops = E.ops
    u_T, u_J, act_dot = E.actuate(parts.actuators, *command)
    signals.update(u_T=u_T, u_J=u_J)
    outer_dot, h_m_dot, contact_dot = ops.empty(), ops.empty(), ops.empty()
    if contact is None:
        zeta_dot, _ = E.forward_dynamics(x, u_T, u_J)
    else:
        motion = E.ee_motion(x)
        p_contact = {k: p[k] for k in contact.parameters()}
        u_contact = {k: u[k] for k in contact.input_names()}
        xs = parts.contact if contact.n_states else None
        wrench = contact.wrench_expression(p_contact, motion, u_contact, ops, xs)
        if xs is not None:
            contact_dot = contact.rates_expression(p_contact, motion, u_contact, xs, ops)
        inertia = contact.angular_inertia_expression(p_contact, ops)
        zeta_dot, omega_dot = E.forward_dynamics(x, u_T, u_J, wrench, inertia)
        h_ee = contact.true_wrench_expression(p_contact, wrench, omega_dot, ops)
        h_m = parts.h_m
        h_m_dot = filter_rate(h_ee + u["noise"], h_m, p["tau_s"])
        if ref is not None:
            fb = InteractionFeedback(motion, h_m)
            outer_dot = outer_rates(ops, outer, parts.outer, ref, fb, u, p, signals, windup)
        signals.update(h_ee=h_ee, h_ee_m=h_m, **contact.signals_expression(p_contact, motion, ops, xs, u_contact))
    x_dot = ops.concat([E.configuration_rate(x_raw), zeta_dot])
    return x_dot, outer_dot, h_m_dot, act_dot, contact_dot


def outer_rates(
    ops: Ops, outer: OuterLoop | None, state, ref: FilteredPose, fb: InteractionFeedback, u, p, signals, windup=0
):
    """The outer loop's rates (empty without one) from what the controller
    measures (``fb``), its exogenous inputs ``u["outer_<name>"]`` and its
    parameters ``p["outer_<name>"]``; ``signals`` gains what it records. While
    ``windup`` (a command at its limit) the law's own states stop (spec §11)."""
    if outer is None:
        signals["eta_ee_d_star"] = ref.eta
        return ops.empty()
    p_outer = {k: p["outer_" + k] for k in outer.parameters()}
    exo = {k: u["outer_" + k] for k in outer.exogenous(0.0)}
    outer_dot, outer_signals = outer.rates_expression(p_outer, state, ref, fb, exo, ops, windup)
    signals.update(outer_signals)
    return outer_dot


def controller_update(
    E: LoopTerms,
    controller: Controller,
    outer: OuterLoop | None,
    layout: LoopLayout,
    x_raw,
    h_m,
    state,
    u: dict,
    p: dict,
    law_p: dict,
    period: float,
):
    """One sample of the discrete-time controller (spec §11): what
    :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop` holds at each
    sample of sampled control, and what the generated controller step computes.

    The controller side (:func:`controller_side`) and the outer loop's rates
    at the sample, then every controller state (filter, desired configuration,
    the law's, the outer loop's) advanced by its rate held over the period: a
    zero-order hold of the rates, which is the sampled loop's between samples.

    Args:
        E: The model terms (the controller's own model: no plant term is read).
        layout: The loop's layout (its controller part: :attr:`LoopLayout.controller`).
        x_raw: The measured plant state (its quaternion of any norm).
        h_m: The measured wrench [N, N m] (6; None without a sensor, which an outer loop needs).
        state: The controller's states (``z[layout.controller]``).
        u: The time-dependent inputs (``r``; the outer loop's ``outer_<name>``).
        p: The constant inputs (:func:`constant_inputs`; no contact's).
        law_p: The law's parameters.
        period: The sample period [s].

    Returns:
        ``(sample, state_next, signals)``: the sample (``sample.rates`` then
        holds the outer loop's rates too), the states at the next sample and
        what it records.
    """
    ops = E.ops
    parts = LoopParts(x_raw, *layout.split_controller(state), h_m, ops.empty())
    x = E.normalised(x_raw)
    sample = controller_side(E, controller, outer, parts, x, u, p, law_p)
    signals = dict(sample.signals)
    rates = sample.rates
    if h_m is not None:  # with a sensor: the outer loop's rates, or what the motion loop is given
        fb = None if outer is None else InteractionFeedback(E.ee_motion(x), h_m)
        rates = ops.concat([rates, outer_rates(ops, outer, parts.outer, sample.ref, fb, u, p, signals, sample.windup)])
    box = controller.state_box(law_p)
    if box is not None:
        # spec §11: the estimate stays in its box in discrete time: the update is clipped to it, and the
        # rate held over the period is the clipped update's (so the loop's hold and state_next agree)
        f_dot, q_d_dot, xc_dot, outer_dot = layout.split_controller(rates)
        xc = parts.xc
        xc_dot = (ops.fmin(ops.fmax(xc + period * xc_dot, box[0]), box[1]) - xc) / period
        rates = ops.concat([f_dot, q_d_dot, xc_dot, outer_dot])
    held = ControllerSample(
        sample.x_d,
        sample.zeta_d_dot,
        sample.errors,
        sample.ref,
        rates,
        sample.command,
        sample.record,
        signals,
        sample.windup,
    )
    return held, state + period * rates, signals


def planner_update(
    E: LoopTerms,
    controller,
    layout: LoopLayout,
    x_raw,
    state,
    u: dict,
    p: dict,
    period: float,
    memory,
    actuators,
    pending,
):
    """One sample of a controller that plans its commands (``controller.plans``: the NMPC of
    :mod:`~usm_dyn.controllers.predictive.nmpc`), with numpy only: its plan from the measured
    state and the reference filter's state (``controller.sample``), the first commands held over the period.

    There is no IK and no allocation: the plan is of the commands themselves, within the
    actuators' limits, so the generalized force it asks for is the one its commands give
    (``tau_c = B u``; the recorded slack is what clipping the commands to the limits would take
    away: zero while the plan keeps them). There is no desired configuration either:
    the recorded tracking errors are the end-effector's (``eta_ee_d`` is the filtered reference).

    Args:
        E: The model terms (numpy).
        controller: The planning controller.
        layout: The loop's layout.
        x_raw: The measured plant state.
        state: The controller's states (``z[layout.controller]``: the filter's, and a desired
            configuration that stays where it is).
        u: The time-dependent inputs (``r``).
        p: The constant inputs (the filter's ``A_f``, ``B_f``, ``a_max``).
        period: The sample period [s].
        memory: The run's memory of the planner (``controller.new_memory()``).
        actuators: The run's actuators (their limits bound the plan).
        pending: The commands issued and not yet applied (a delay of that many samples).

    Returns:
        ``(sample, state_next, signals)`` as :func:`controller_update`.
    """
    from usm_dyn.controllers.loop.allocation import Allocation, achieved_force

    parts = LoopParts(x_raw, *layout.split_controller(state), None, np.zeros(0))
    x = E.normalised(x_raw)
    ref = filtered_reference(parts.filter, u, p)
    command, planned = controller.sample(memory, x, parts.filter, u["r"], p, period, actuators, pending)
    n_T = controller.usm.n_thrusters
    u_T, u_J = command[:n_T].copy(), command[n_T:].copy()
    B = E.thrust_matrix(x)
    # the slack is then what clipping to the limits would take away: zero while the plan keeps them
    record = Allocation(u_T, u_J, achieved_force(B, u_T, u_J), B, actuators)
    L = E.layout
    errors = tracking_errors(L, x, x, np.zeros(L.nv))
    signals = {
        "eta_ee_d": ref.eta,
        "zeta_d": np.zeros(L.nv),
        "s": np.zeros(L.nv),
        "y_tilde": np.zeros(L.nv),
        "tau_c": record.tau_c,
        **planned,
    }
    rates = np.concatenate([ref.eta_dot, ref.eta_ddot, np.zeros(parts.q_d.size), np.zeros(parts.xc.size)])
    sample = ControllerSample(x, np.zeros(L.nv), errors, ref, rates, (u_T, u_J), record, signals, 0)
    return sample, state + period * rates, signals


def loop_rates(
    E: LoopTerms,
    controller: Controller,
    outer: OuterLoop | None,
    contact: Contact | None,
    layout: LoopLayout,
    z,
    u: dict,
    p: dict,
    law_p: dict,
    hold: ControllerSample | None = None,
):
    """``(z_dot, sample, signals)`` of the closed loop at one instant.

    With ``hold`` (sampled control) the controller side is not evaluated: its
    states advance with the rates held from the sample, and the actuators
    receive the held (and delayed) command; the plant, the contact, the sensor
    and the actuators stay continuous.
    """
    ops = E.ops
    parts = layout.split(z)
    x_raw = parts.x
    x = E.normalised(x_raw)
    if hold is None:
        sample = controller_side(E, controller, outer, parts, x, u, p, law_p)
        signals, rates, command, ref = dict(sample.signals), sample.rates, sample.command, sample.ref
    else:  # the outer loop's rates are held too: they are part of hold.rates
        sample, signals, rates, command, ref = hold, dict(hold.signals), hold.rates, hold.command, None
    windup = sample.windup
    x_dot, outer_dot, h_m_dot, act_dot, contact_dot = plant_side(
        E, outer, contact, parts, x_raw, x, command, ref, u, p, signals, windup
    )
    z_dot = ops.concat([x_dot, rates, outer_dot, h_m_dot, act_dot, contact_dot])
    return z_dot, sample, signals


def constant_inputs(loop) -> dict:
    """The constant inputs of a loop's wiring by name (the generated loop's
    constants but the plant's and the model's drag and current): ``gamma``
    [1/s], the filter's ``A_f``, ``B_f`` and ``a_max`` [m/s^2, rad/s^2], the IK's ``w_inv`` and ``mu``, and
    with a contact the sensor's ``tau_s`` [s], the contact's parameters and the
    outer loop's (prefixed ``outer_``)."""
    fg = loop.ref_filter.gains
    M_inv = np.linalg.inv(fg.M_d)
    nv = loop.plant.nv
    out = {
        "gamma": loop.quaternion_gain,
        "A_f": M_inv @ fg.G_d,
        "B_f": M_inv @ fg.D_d,
        "a_max": np.array(fg.acceleration_limit),
        "w_inv": np.ones(nv) if loop.ik.weights is None else 1.0 / np.array(loop.ik.weights),
        "mu": loop.ik.damping,
    }
    if loop.contact is not None:
        out.update({"tau_s": loop.sensor.params.time_constant, **loop.contact.parameters()})
        if loop.outer is not None:
            out.update({"outer_" + k: v for k, v in loop.outer.parameters().items()})
    return out


def time_inputs(loop, t: float, contact_state: dict | None = None) -> dict:
    """The time-dependent inputs of a loop at ``t`` [s], by input name, in the
    generated functions' order: the reference ``r``; with a contact the outer
    loop's exogenous inputs (prefixed ``outer_``; its supervisor's from the run's
    ``contact_state``), the contact's time inputs (from the same) and the sensor's ``noise`` [N, N m].
    With a supervisor the reference and the law's inputs are read on the task's clock."""
    # the task's clock: t, or with a supervisor t less the time it held (spec §12)
    t_task = t if loop.outer is None else loop.outer.task_time(t, contact_state)
    out = {"r": np.asarray(loop.reference(t_task), dtype=float)}
    if loop.contact is not None:
        if loop.outer is not None:
            out.update({"outer_" + k: v for k, v in loop.outer.exogenous(t, contact_state).items()})
        out.update(loop.contact.time_inputs(t, contact_state if contact_state is not None else {}))
        out["noise"] = loop.sensor.noise(t)
    return out


def recorded_extras(controller: Controller, plant, x, signals: dict) -> dict:
    """What a run records beyond the law's signals: the end-effector pose
    ``eta_ee`` [m, rad] and, for a law that estimates the damping (AIDC's
    ``D_hat``), the plant's true ``D_true = D(q, zeta) zeta_r``. ``plant`` is
    the plant's model (numpy) or its symbolic terms (:mod:`usm_dyn.codegen.generators.closed_loop`)."""
    out = {"eta_ee": plant.ee_pose(x)}
    if "D_hat" in signals:
        out["D_true"] = plant.damping(x, signals["zeta_r"])
    return out

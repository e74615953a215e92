"""The closed loops as generated functions: the one wiring of :mod:`usm_dyn.controllers.loop.wiring`, on casadi symbols.

For a controller the registry marks ``generated`` (ID, AIDC, the complete
AIDC, STA, NRAC), ``<loop>_rhs(z, <time inputs>, <constants>) -> z_dot`` is the
whole right-hand side of the augmented ODE
(:class:`~usm_dyn.controllers.loop.wiring.LoopLayout`) with the IK at the
desired configuration, ``<loop>_signals`` returns the recorded signals, and
``<loop>_jacobian -> dz_dot/dz`` (for the implicit solvers) is the exact
Jacobian of the right-hand side, by casadi's algorithmic differentiation.
With an interaction loop (thesis ch. 5: an outer loop, a contact and the
force/torque sensor) the loop's name says what it holds
(:func:`~usm_dyn.controllers.loop.compiled.loop_name`: ``aidc_ic_valve_wall_loop``
is AIDC inside impedance control on the valve and the wall).

Nothing of the loop is written here: :func:`~usm_dyn.controllers.loop.wiring.loop_rates`,
the laws, the contact's and the sensor's terms are the numpy loop's own. What
is here is how the model terms the wiring asks for (:class:`SymbolicTerms`)
are evaluated on the symbolic model: the IK with the world Jacobian's time
variation as casadi's directional derivative (``jtimes``) of ``J_w(q)``
along the configuration rate, and the allocation (4.3) of
:func:`~usm_dyn.controllers.loop.allocation.allocate_full_rank` (equal to the
SVD pseudo-inverse while ``B_b`` has full rank; its rank truncation is not
reproduced). The IK's singularity checks (Euler pitch, condition number)
are not compiled; the Python loop keeps them. The actuators are ideal, or,
in an actuated loop (``<loop>_actuated_loop``), spec §9's lagged thrusters and
joint motors with their dead band and limits (:class:`~usm_dyn.plant.actuators.Actuators`,
written against ``ops``), their lagged thrusts and torques states of the loop
and their numbers inputs; there the signals hold the commands too (``u_T_cmd``, ``u_J_cmd``).
``<loop>_qp_actuated_loop`` allocates by spec §9's QP instead, solved by DAQP's
C through casadi's DAQP interface (a call in the generated C, linked with the
DAQP that casadi bundles: :func:`~usm_dyn.codegen.generators.groups.needs_daqp`);
it has no exact Jacobian.

Inputs, in order: ``z``; the time-dependent inputs
(:func:`~usm_dyn.controllers.loop.wiring.time_inputs`: ``r``, the outer
loop's ``outer_*``, the contact's latched values, the sensor's ``noise``);
``theta`` (4) and ``current`` (3) of the plant; ``theta_model``,
``current_model`` and ``pi_model``, those the controller's model assumes
(``pi_model`` its masses, inertias, added masses and restoring terms,
:meth:`~usm_dyn.plant.model.UsmModel.dynamic_parameters`: a controller whose
model is wrong, spec §10, runs on the plant's library, whatever the draw); then the wiring's
constants (:func:`~usm_dyn.controllers.loop.wiring.constant_inputs`:
``gamma``, ``A_f``, ``B_f``, ``a_max``, ``w_inv``, ``mu`` and, with a contact,
``tau_s``, the contact's and the outer loop's parameters), in an actuated loop the
actuators' :meth:`~usm_dyn.plant.actuators.Actuators.parameters` (and the QP's
slack weight ``q_s``), and the
controller's :meth:`~usm_dyn.controllers.base.Controller.law_parameters`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.base import Controller, parameter_shape
from usm_dyn.controllers.interaction.outer_loop import OuterLoop
from usm_dyn.controllers.loop.allocation import allocate_full_rank, qp_data
from usm_dyn.controllers.loop.compiled import compose_loop_name
from usm_dyn.controllers.loop.kinematics import ik_law, ik_rate, task_jacobian_expression
from usm_dyn.controllers.loop.wiring import SENSOR_STATES, LoopLayout, loop_rates, recorded_extras
from usm_dyn.errors import CodegenError
from usm_dyn.ops import euler_xyz
from usm_dyn.plant.actuators import Actuators, any_limit_reached
from usm_dyn.plant.contact import Contact, EndEffectorMotion
from usm_dyn.plant.sensor import ForceTorqueSensor


def _normalised(x):
    p = x[3:7]
    return ca.vertcat(x[:3], p / ca.norm_2(p), x[7:])


class SymbolicTerms:
    """The model terms of the wiring on the symbolic model
    (:class:`~usm_dyn.controllers.loop.wiring.LoopTerms`)."""

    ops = CASADI

    def __init__(
        self,
        sym: SymbolicUsm,
        layout,
        plant: SymbolicModel,
        model: SymbolicModel,
        inputs: dict,
        actuators=None,
        allocation: str = "pinv",
    ):
        self.sym, self.layout, self.inputs, self.actuators = sym, layout, inputs, actuators
        self.plant_model, self.controller_model = plant, model
        self.allocation = allocation

    def normalised(self, x):
        return _normalised(x)

    def ik(self, x_d, eta_dot, eta_ddot, x):
        """``(zeta_d, zeta_d_dot)`` at the desired configuration: the laws of
        :mod:`usm_dyn.controllers.loop.kinematics` (the Python loop's) on the controller's model."""
        model, i = self.controller_model, self.inputs
        _, R_ee, J_w = self.sym.ee_pose_jacobian(self.sym.kinematics(x_d))
        euler = euler_xyz(R_ee, CASADI)
        J = task_jacobian_expression(J_w, euler, CASADI)
        zeta_d, A, w = ik_law(J, eta_dot, i["w_inv"], i["mu"], CASADI)
        moving = ca.vertcat(x_d[: self.sym.nq], zeta_d)
        return zeta_d, ik_rate(model, moving, J, A, w, zeta_d, euler, eta_ddot, i["w_inv"], CASADI)

    def configuration_rate(self, x_raw):
        return self.sym.configuration_rate(x_raw, self.inputs["gamma"])

    desired_configuration_rate = configuration_rate

    def thrust_matrix(self, x):
        return self.sym.thrust_matrix(x)

    def allocate(self, B, tau):
        """(4.3), or spec §9's QP read lexicographically as
        :meth:`~usm_dyn.controllers.loop.allocation.ThrustAllocation.allocate` reads it: the
        least-norm thrusts where they lie within the limits, else DAQP's solution of the QP
        (casadi's DAQP interface, called in the generated C), clipped to the limits; then the
        joints' torques, clipped."""
        u_T, u_J, tau_c = allocate_full_rank(B, tau, CASADI)
        if self.allocation != "qp":
            return u_T, u_J, tau_c, None
        i, m = self.inputs, B.shape[1]
        lo, hi = i["thrust_min"], i["thrust_max"]
        H, f = qp_data(B[:6, :], tau[:6], i["q_s"], ca.SX.eye(m))
        solver = ca.conic(
            "allocation_qp", "daqp", {"h": ca.Sparsity.dense(m, m), "a": ca.Sparsity(0, m)}, {"error_on_fail": False}
        )
        u_qp = solver(h=H, g=f, lbx=lo, ubx=hi)["x"]
        outside = ca.sum1(ca.logic_or(u_T < lo, u_T > hi))
        u_T = ca.if_else(outside > 0, ca.fmin(ca.fmax(u_qp, lo), hi), u_T)
        u_J = self.actuators.torque_target(tau[6:] - B[6:, :] @ u_T, CASADI, {"torque_max": i["torque_max"]})
        return u_T, u_J, ca.vertcat(tau[:6], u_J), None

    def windup_hold(self, u_T, u_J):
        """Whether a command is at a limit, for inputs that hold the limits (a controller step's); else 0."""
        i = self.inputs
        return any_limit_reached(u_T, u_J, i, CASADI) if "thrust_max" in i else ca.SX(0)

    def actuate(self, state, u_T_cmd, u_J_cmd):
        """Ideal actuators, or, where the inputs hold their numbers, the loop's own (``actuators``)."""
        act = self.actuators
        if act is None:
            return u_T_cmd, u_J_cmd, CASADI.empty()
        p = {k: self.inputs[k] for k in act.parameters()}
        u_T, u_J = act.applied(state, u_T_cmd, u_J_cmd, CASADI, p)
        return u_T, u_J, act.rates(state, u_T_cmd, u_J_cmd, CASADI, p)

    def forward_dynamics(self, x, u_T, u_J, wrench=None, inertia=None):
        i = self.inputs
        if wrench is None:
            return self.sym.forward_dynamics(x, u_T, u_J, ca.SX.zeros(6), i["theta"], i["current"]), None
        return self.sym.forward_dynamics(x, u_T, u_J, wrench, i["theta"], i["current"], inertia, True)

    def ee_motion(self, x):
        pos, R_ee, J_w = self.sym.ee_pose_jacobian(self.sym.kinematics(x))
        return EndEffectorMotion(pos, R_ee, J_w @ x[self.sym.nq :])

    def check(self, value, name: str):
        return value


def _symbols(values: dict) -> dict[str, ca.SX]:
    """A symbol for each value, by its name, of its shape (:func:`~usm_dyn.controllers.base.parameter_shape`)."""
    return {k: ca.SX.sym(k, *parameter_shape(v)) for k, v in values.items()}


def law_symbols(controller) -> dict[str, ca.SX]:
    """A symbol for each of the controller's ``law_parameters()``, of its shape."""
    return _symbols(controller.law_parameters())


def _time_values(outer: OuterLoop | None, contact: Contact | None) -> dict:
    """Values of the loop's time-dependent inputs, for their names and shapes
    (:func:`~usm_dyn.controllers.loop.wiring.time_inputs`)."""
    out = {"r": np.zeros(6)}
    if contact is not None:
        if outer is not None:
            out.update({"outer_" + k: v for k, v in outer.exogenous(0.0).items()})
        out.update(dict.fromkeys(contact.input_names(), 0.0))
        out["noise"] = np.zeros(6)
    return out


def _constant_values(outer: OuterLoop | None, contact: Contact | None, sensor: ForceTorqueSensor, nv: int) -> dict:
    """Values of the wiring's constants, for their names and shapes
    (:func:`~usm_dyn.controllers.loop.wiring.constant_inputs`)."""
    out = {"gamma": 0.0, "A_f": np.zeros((6, 6)), "B_f": np.zeros((6, 6)), "a_max": np.zeros(6)}
    out.update(w_inv=np.zeros(nv), mu=0.0)
    if contact is not None:
        out.update({"tau_s": sensor.params.time_constant, **contact.parameters()})
        if outer is not None:
            out.update({"outer_" + k: v for k, v in outer.parameters().items()})
    return out


def loop_functions(
    sym: SymbolicUsm,
    controller: Controller,
    prefix: str,
    part: str = "loop",
    outer: OuterLoop | None = None,
    contact: Contact | None = None,
    actuators: Actuators | None = None,
    allocation: str = "pinv",
) -> list[ca.Function]:
    """``<loop>_rhs`` and ``<loop>_signals`` (``part="loop"``) or ``<loop>_jacobian``
    (``part="jacobian"``) of ``controller``'s class (its ``loop`` name), for
    its law's parameter shapes; with ``outer`` and/or ``contact``, of that
    interaction loop (:func:`~usm_dyn.controllers.loop.compiled.loop_name`),
    for their parameters' shapes; with ``actuators`` (not ideal), the actuated loop
    for their lags and their parameters' shapes, with ``allocation`` (``pinv`` or ``qp``).
    Inputs: the module docstring.
    """
    if actuators is not None and actuators.ideal:
        actuators = None
    if allocation == "qp" and actuators is None:
        raise CodegenError("the qp allocation is generated with limited actuators only (with none it is pinv's)")
    usm = controller.usm
    if outer is not None and contact is None:
        contact = Contact([])  # as ClosedLoop: free motion, measured as zero
    layout = LoopLayout(
        usm.layout,
        controller.n_states,
        0 if outer is None else outer.n_states,
        0 if contact is None else SENSOR_STATES,
        0 if actuators is None else actuators.n_states,
        0 if contact is None else contact.n_states,
    )
    z = ca.SX.sym("z", layout.size)
    inputs = {"z": z, **_symbols(_time_values(outer, contact))}
    inputs.update(
        {
            "theta": ca.SX.sym("theta", 4),
            "current": ca.SX.sym("current", 3),
            "theta_model": ca.SX.sym("theta_model", 4),
            "current_model": ca.SX.sym("current_model", 3),
            "pi_model": ca.SX.sym("pi_model", sym.parameters.size),
        }
    )
    inputs.update(_symbols(_constant_values(outer, contact, ForceTorqueSensor(), sym.nv)))
    if actuators is not None:
        inputs.update(_symbols(actuators.parameters()))
    if allocation == "qp":
        inputs["q_s"] = ca.SX.sym("q_s")
    params = law_symbols(controller)
    if set(params) & set(inputs):
        raise CodegenError(f"law parameters {sorted(set(params) & set(inputs))} clash with the loop's inputs")
    inputs.update(params)
    i = inputs
    plant = SymbolicModel(sym, i["theta"], i["current"])
    model = SymbolicModel(sym, i["theta_model"], i["current_model"], i["pi_model"])
    E = SymbolicTerms(sym, usm.layout, plant, model, i, actuators, allocation)
    z_dot, sample, signals = loop_rates(E, controller, outer, contact, layout, z, i, i, params)
    x = _normalised(z[: sym.nx])
    signals.update(recorded_extras(controller, plant, x, signals), B_b=sym.thrust_matrix(x)[:6, :])
    if actuators is not None:
        signals.update(u_T_cmd=sample.command[0], u_J_cmd=sample.command[1])

    # The law, the allocation, the plant and the signals each pass over the same
    # kinematics; casadi's common-subexpression elimination evaluates it once.
    name = compose_loop_name(
        controller.loop,
        None if outer is None else outer.key,
        None if contact is None else contact.key,
        None if actuators is None else allocation,
    )

    def fn(suffix, outputs):
        return ca.Function(
            prefix + name + suffix,
            list(inputs.values()),
            [ca.densify(ca.SX(v)) for v in outputs.values()],
            list(inputs),
            list(outputs),
            {"cse": True},
        )

    if part == "jacobian":
        return [fn("_jacobian", {"dz_dot_dz": ca.jacobian(z_dot, z)})]
    return [fn("_rhs", {"z_dot": z_dot}), fn("_signals", signals)]

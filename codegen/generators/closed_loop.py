"""The closed loops of :class:`usm_dyn.controllers.loop.closed_loop.ClosedLoop` as generated functions.

For a controller whose class names a ``loop`` (ID, AIDC, STA, NRAC),
``<loop>_rhs(z, r, ...) -> z_dot`` is the whole right-hand side of the
augmented ODE ``z = [x, eta_ee_d, eta_ee_d_dot, eta1_d, p_d, q_d, xc]`` with
the IK at the desired configuration, ``<loop>_signals(z, r, ...)`` returns the
recorded signals, and ``<loop>_jacobian(z, r, ...) -> dz_dot/dz`` (for the
implicit solvers) is the exact Jacobian of the right-hand side, by casadi's
algorithmic differentiation.

With an interaction loop (thesis ch. 5: an outer loop of
:mod:`usm_dyn.controllers.interaction.outer_loop`, a :class:`~usm_dyn.plant.contact.Contact`
and the force/torque sensor) ``z`` continues with the outer loop's states
and the sensor's ``h_ee_m``, and the loop's name says what it holds
(:func:`loop_name`: ``aidc_ic_valve_wall_loop`` is AIDC inside impedance
control on the valve and the wall). Such a loop evaluates, after the plant,
the contact's wrench (:meth:`Contact.wrench_expression
<usm_dyn.plant.contact.Contact.wrench_expression>`), the valve's inertia in the
articulated-body pass and its moment from the end-effector's angular
acceleration, the sensor's low-pass filter (noise-free:
:func:`usm_dyn.plant.sensor.filter_rate`) and the outer loop's
:meth:`~usm_dyn.controllers.interaction.outer_loop.OuterLoop.rates_expression`, each
the method the Python loop runs.

Inputs are ordered: ``z``; the inputs that depend on time, evaluated by the
caller at each call (the reference ``r``, the outer loop's
:meth:`~usm_dyn.controllers.interaction.outer_loop.OuterLoop.exogenous` prefixed
``outer_``, the contact's :meth:`~usm_dyn.plant.contact.Contact.time_inputs`);
then the constants (:func:`loop_functions`). They evaluate the chain of the
Python loop:

1. the reference filter (3.1): ``eta_ddot = A_f (r - eta) - B_f eta_dot`` with
   ``A_f = M_d^-1 G_d`` and ``B_f = M_d^-1 D_d``;
2. the differential IK at the desired configuration,
   ``zeta_d = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1 eta_dot``, and its exact time
   derivative: the laws of :mod:`usm_dyn.controllers.loop.kinematics`, the Python
   loop's, with the world Jacobian's time variation that the Python loop takes
   from Pinocchio here the directional derivative (casadi ``jtimes``) of
   ``J_w(q)`` along the configuration rate;
3. the tracking errors of :func:`usm_dyn.controllers.loop.tracking.tracking_errors`
   and the controller's own :meth:`~usm_dyn.controllers.base.Controller.law`,
   the same methods the Python loop runs, here on casadi symbols, with the
   law's :meth:`~usm_dyn.controllers.base.Controller.law_parameters` as inputs;
4. the allocation (4.3) of :func:`~usm_dyn.controllers.loop.allocation.allocate_full_rank`
   (equal to the SVD pseudo-inverse of
   :class:`~usm_dyn.controllers.loop.allocation.ThrustAllocation` while ``B_b``
   has full rank; its rank truncation is not reproduced);
5. the plant (2.48) and the norm feedback (2.19) for ``p`` and ``p_d``.

The IK's singularity checks (Euler pitch, condition number) are not
compiled; the Python loop keeps them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.base import Controller, parameter_shape
from usm_dyn.controllers.interaction.outer_loop import FilteredPose, InteractionFeedback, OuterLoop
from usm_dyn.controllers.loop.allocation import allocate_full_rank
from usm_dyn.controllers.loop.closed_loop import interaction_constants, loop_name, recorded_extras, time_input_values
from usm_dyn.controllers.loop.kinematics import ik_law, ik_rate, task_jacobian_expression
from usm_dyn.controllers.loop.tracking import tracking_errors
from usm_dyn.errors import CodegenError
from usm_dyn.ops import euler_xyz
from usm_dyn.plant.contact import Contact, EndEffectorMotion
from usm_dyn.plant.sensor import ForceTorqueSensor, filter_rate


def _normalised(x):
    p = x[3:7]
    return ca.vertcat(x[:3], p / ca.norm_2(p), x[7:])


def _ik(model: SymbolicModel, cfg, eta_dot, eta_ddot, w_inv, mu):
    """``(zeta_d, zeta_d_dot)`` at a unit-quaternion configuration: the laws of
    :mod:`usm_dyn.controllers.loop.kinematics` (the Python loop's) on the symbolic model."""
    x = ca.vertcat(cfg, ca.SX.zeros(model.sym.nv))
    _, R_ee, J_w = model.sym.ee_pose_jacobian(model.sym.kinematics(x))
    euler = euler_xyz(R_ee, CASADI)
    J = task_jacobian_expression(J_w, euler, CASADI)
    zeta_d, A, w = ik_law(J, eta_dot, w_inv, mu, CASADI)
    return zeta_d, ik_rate(model, ca.vertcat(cfg, zeta_d), J, A, w, zeta_d, euler, eta_ddot, w_inv, CASADI)


def _symbols(values: dict) -> dict[str, ca.SX]:
    """A symbol for each value, by its name, of its shape (:func:`~usm_dyn.controllers.base.parameter_shape`)."""
    return {k: ca.SX.sym(k, *parameter_shape(v)) for k, v in values.items()}


def law_symbols(controller) -> dict[str, ca.SX]:
    """A symbol for each of the controller's ``law_parameters()``, of its shape."""
    return _symbols(controller.law_parameters())


def loop_functions(
    sym: SymbolicUsm,
    controller: Controller,
    prefix: str,
    part: str = "loop",
    outer: OuterLoop | None = None,
    contact: Contact | None = None,
) -> list[ca.Function]:
    """``<loop>_rhs`` and ``<loop>_signals`` (``part="loop"``) or ``<loop>_jacobian``
    (``part="jacobian"``) of ``controller``'s class (its ``loop`` name), for
    its law's parameter shapes; with ``outer`` and/or ``contact``, of that
    interaction loop (:func:`loop_name`), for their parameters' shapes.

    Inputs of each: ``z``; ``r`` (6) the reference pose [m, rad]; with an
    interaction loop the other time-dependent inputs (see the module
    docstring); ``theta`` (4) and ``current`` (3) of the plant;
    ``theta_model`` and ``current_model``, those the controller's model
    assumes; ``gamma`` (1) the norm feedback gain [1/s]; ``A_f``, ``B_f`` (6,
    6) the filter matrices; ``w_inv`` (nv) and ``mu`` (1) the IK weights and
    damping; with a contact :func:`interaction_constants`; then the
    controller's :meth:`~usm_dyn.controllers.base.Controller.law_parameters` by name.
    """
    usm = controller.usm
    nx, nq, nv = sym.nx, sym.nq, sym.nv
    if outer is not None and contact is None:
        contact = Contact([])  # as ClosedLoop: free motion, measured as zero
    n_outer = 0 if outer is None else outer.n_states
    n_sensor = 0 if contact is None else 6
    z = ca.SX.sym("z", nx + 12 + nq + controller.n_states + n_outer + n_sensor)
    inputs = {"z": z, **_symbols(time_input_values(lambda t: np.zeros(6), outer, contact, 0.0))}
    inputs.update(
        {
            "theta": ca.SX.sym("theta", 4),
            "current": ca.SX.sym("current", 3),
            "theta_model": ca.SX.sym("theta_model", 4),
            "current_model": ca.SX.sym("current_model", 3),
            "gamma": ca.SX.sym("gamma"),
            "A_f": ca.SX.sym("A_f", 6, 6),
            "B_f": ca.SX.sym("B_f", 6, 6),
            "w_inv": ca.SX.sym("w_inv", nv),
            "mu": ca.SX.sym("mu"),
        }
    )
    if contact is not None:
        inputs.update(_symbols(interaction_constants(outer, contact, ForceTorqueSensor())))
    params = law_symbols(controller)
    if set(params) & set(inputs):
        raise CodegenError(f"law parameters {sorted(set(params) & set(inputs))} clash with the loop's inputs")
    inputs.update(params)
    i = inputs
    plant = SymbolicModel(sym, i["theta"], i["current"])
    model = SymbolicModel(sym, i["theta_model"], i["current_model"])

    x_raw, eta_f, eta_f_dot = z[:nx], z[nx : nx + 6], z[nx + 6 : nx + 12]
    k = nx + 12 + nq + controller.n_states
    xd_cfg, xc = z[nx + 12 : nx + 12 + nq], z[nx + 12 + nq : k]
    s_outer, h_m = z[k : k + n_outer], z[k + n_outer :]
    x = _normalised(x_raw)
    ref = FilteredPose(eta_f, eta_f_dot, i["A_f"] @ (i["r"] - eta_f) - i["B_f"] @ eta_f_dot)
    eta_d, eta_d_dot, eta_d_ddot = (ref.eta, ref.eta_dot, ref.eta_ddot) if outer is None else outer.command(s_outer)
    xd_unit = _normalised(ca.vertcat(xd_cfg, ca.SX.zeros(nv)))[:nq]
    zeta_d, zeta_d_dot = _ik(model, xd_unit, eta_d_dot, eta_d_ddot, i["w_inv"], i["mu"])
    errors = tracking_errors(usm.layout, x, ca.vertcat(xd_unit, zeta_d), zeta_d_dot, CASADI)
    out = controller.law(model, x, errors, xc, params, CASADI)
    B = sym.thrust_matrix(x)
    u_T, u_J, tau_c = allocate_full_rank(B, out.tau, CASADI)
    signals = {
        "eta_ee_d": eta_d,
        "zeta_d": zeta_d,
        "s": out.s,
        "y_tilde": errors.y_tilde,
        "u_T": u_T,
        "u_J": u_J,
        "tau_c": tau_c,
        **out.signals,
    }
    if contact is None:
        zeta_dot = sym.forward_dynamics(x, u_T, u_J, ca.SX.zeros(6), i["theta"], i["current"])
        interaction = []
    else:
        zeta_dot, interaction = _interaction(sym, x, u_T, u_J, ref, s_outer, h_m, outer, contact, i, signals)
    x_dot = ca.vertcat(sym.configuration_rate(x_raw, i["gamma"]), zeta_dot)
    xd_dot = sym.configuration_rate(ca.vertcat(xd_cfg, zeta_d), i["gamma"])
    z_dot = ca.vertcat(x_dot, ref.eta_dot, ref.eta_ddot, xd_dot, out.xc_dot, *interaction)
    signals.update(recorded_extras(controller, plant, x, signals), B_b=B[:6, :])

    # The law, the allocation, the plant and the signals each pass over the same
    # kinematics; casadi's common-subexpression elimination evaluates it once.
    name = loop_name(controller, outer, contact)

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


def _interaction(sym: SymbolicUsm, x, u_T, u_J, ref, s_outer, h_m, outer, contact: Contact, i: dict, signals: dict):
    """Plant with contact, sensor and outer loop: ``(zeta_dot, [outer, sensor rates])``,
    as ``ClosedLoop._interaction``."""
    pos, R_ee, J_w = sym.ee_pose_jacobian(sym.kinematics(x))
    motion = EndEffectorMotion(pos, R_ee, J_w @ x[sym.nq :])
    p_contact = {k: i[k] for k in contact.parameters()}
    wrench = contact.wrench_expression(p_contact, motion, {k: i[k] for k in contact.time_inputs(0.0)}, CASADI)
    inertia = contact.angular_inertia_expression(p_contact, CASADI)
    zeta_dot, omega_dot = sym.forward_dynamics(x, u_T, u_J, wrench, i["theta"], i["current"], inertia, True)
    h_ee = contact.true_wrench_expression(p_contact, wrench, omega_dot, CASADI)
    h_m_dot = filter_rate(h_ee, h_m, i["tau_s"])
    rates = []
    if outer is not None:
        p_outer = {k: i["outer_" + k] for k in outer.parameters()}
        exo = {k: i["outer_" + k] for k in outer.exogenous(0.0)}
        feedback = InteractionFeedback(motion, h_m, h_m_dot)
        outer_dot, outer_signals = outer.rates_expression(p_outer, s_outer, ref, feedback, exo, CASADI)
        rates.append(outer_dot)
        signals.update(outer_signals)
    else:
        signals["eta_ee_d_star"] = ref.eta
    signals.update(h_ee=h_ee, h_ee_m=h_m, **contact.signals_expression(p_contact, motion, CASADI))
    return zeta_dot, rates + [h_m_dot]

"""The AIDC closed loop of :class:`usm_dyn.controllers.closed_loop.ClosedLoop` as generated functions.

``aidc_loop_rhs(z, r, ...) -> z_dot`` is the whole right-hand side of the
augmented ODE ``z = [x, eta_ee_d, eta_ee_d_dot, eta1_d, p_d, q_d, theta_hat]``
for AIDC with the IK at the desired configuration, and
``aidc_loop_signals(z, r, ...)`` returns the recorded signals. They evaluate
the same chain as the Python loop:

1. the reference filter (3.1): ``eta_ddot = A_f (r - eta) - B_f eta_dot`` with
   ``A_f = M_d^-1 G_d`` and ``B_f = M_d^-1 D_d``;
2. the differential IK at the desired configuration,
   ``zeta_d = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1 eta_dot`` with the task
   Jacobian of :mod:`usm_dyn.controllers.kinematics`. Its exact time derivative is
   the directional derivative (casadi ``jtimes``) along the configuration
   rate and the filter acceleration; the Python loop uses Pinocchio's
   Jacobian time variation for the same quantity.
3. the AIDC step of :mod:`usm_dyn.codegen.aidc_step`;
4. the plant (2.48) and the norm feedback (2.19) for ``p`` and ``p_d``.

The IK's singularity checks (Euler pitch, condition number) are not
compiled; the Python loop keeps them.
"""

from __future__ import annotations

import casadi as ca

from usm_dyn.codegen.aidc_step import aidc_step_expressions
from usm_dyn.codegen.symbolic import SymbolicUsm, quaternion_rate, quaternion_rotation, solve_spd
from usm_dyn.model import UsmModel


def _normalised(x):
    p = x[3:7]
    return ca.vertcat(x[:3], p / ca.norm_2(p), x[7:])


def _euler_xyz(R):
    """As :func:`usm_dyn.state.euler_xyz`."""
    return ca.vertcat(
        ca.atan2(-R[1, 2], R[2, 2]), ca.asin(ca.fmin(1, ca.fmax(-1, R[0, 2]))), ca.atan2(-R[0, 1], R[0, 0])
    )


def _euler_rate_matrix(euler):
    """As :func:`usm_dyn.controllers.kinematics.euler_rate_matrix`."""
    sf, cf, st, ct = ca.sin(euler[0]), ca.cos(euler[0]), ca.sin(euler[1]), ca.cos(euler[1])
    return ca.vertcat(ca.horzcat(1, 0, st), ca.horzcat(0, cf, -ct * sf), ca.horzcat(0, sf, ct * cf))


def _ik_function(sym: SymbolicUsm) -> ca.Function:
    """``(cfg, eta_dot, eta_ddot, w_inv, mu) -> (zeta_d, zeta_d_dot, eta_ee)`` at a unit-quaternion configuration."""
    nq, nv = sym.nq, sym.nv
    cfg, eta_dot, eta_ddot = ca.SX.sym("cfg", nq), ca.SX.sym("eta_dot", 6), ca.SX.sym("eta_ddot", 6)
    w_inv, mu = ca.SX.sym("w_inv", nv), ca.SX.sym("mu")
    kin = sym.kinematics(ca.vertcat(cfg, ca.SX.zeros(nv)))
    pos, R_ee, J_w = sym.ee_pose_jacobian(kin)
    euler = _euler_xyz(R_ee)
    J = ca.vertcat(J_w[:3, :], ca.solve(_euler_rate_matrix(euler), J_w[3:, :]))
    JW = J * ca.repmat(w_inv.T, 6, 1)
    zeta_d = w_inv * (J.T @ solve_spd(JW @ J.T + mu * mu * ca.SX.eye(6), eta_dot))
    # Configuration rate of a motion with zeta_d (2.3, 2.17), on the unit quaternion.
    rate = ca.vertcat(quaternion_rotation(cfg[3:7]) @ zeta_d[:3], quaternion_rate(cfg[3:7], zeta_d[3:6], 0), zeta_d[6:])
    zeta_d_dot = ca.jtimes(zeta_d, ca.vertcat(cfg, eta_dot), ca.vertcat(rate, eta_ddot))
    return ca.Function("ik", [cfg, eta_dot, eta_ddot, w_inv, mu], [zeta_d, zeta_d_dot, ca.vertcat(pos, euler)])


def closed_loop_functions(usm: UsmModel, sym: SymbolicUsm, prefix: str) -> list[ca.Function]:
    """``aidc_loop_rhs`` and ``aidc_loop_signals``.

    Inputs of both: ``z``; ``r`` (6) the reference pose [m, rad]; ``theta``
    (4) and ``current`` (3) of the plant; ``current_model`` (3) the current
    the controller's model assumes; ``gamma`` (1) the norm feedback gain
    [1/s]; ``A_f``, ``B_f`` (6, 6) the filter matrices; ``w_inv`` (nv) and
    ``mu`` (1) the IK weights and damping; ``K_D``, ``K_P``, ``Lambda``
    (nv, nv), ``K_theta_inv`` (4, 4) and the projection box ``theta_lower``,
    ``theta_upper`` (4; +-inf for none) and its boundary layer ``theta_width``.
    """
    nx, nq, nv = sym.nx, sym.nq, sym.nv
    z = ca.SX.sym("z", nx + 12 + nq + 4)
    r, theta, current, current_model = ca.SX.sym("r", 6), ca.SX.sym("theta", 4), ca.SX.sym("current", 3), ca.SX.sym(
        "current_model", 3)
    gamma, mu = ca.SX.sym("gamma"), ca.SX.sym("mu")
    A_f, B_f = ca.SX.sym("A_f", 6, 6), ca.SX.sym("B_f", 6, 6)
    w_inv = ca.SX.sym("w_inv", nv)
    K_D, K_P, Lam = (ca.SX.sym(n, nv, nv) for n in ("K_D", "K_P", "Lambda"))
    K_theta_inv = ca.SX.sym("K_theta_inv", 4, 4)
    lower, upper, width = (ca.SX.sym(n, 4) for n in ("theta_lower", "theta_upper", "theta_width"))

    x_raw, eta_d, eta_d_dot = z[:nx], z[nx : nx + 6], z[nx + 6 : nx + 12]
    xd_cfg, theta_hat = z[nx + 12 : nx + 12 + nq], z[nx + 12 + nq :]
    x = _normalised(x_raw)
    eta_d_ddot = A_f @ (r - eta_d) - B_f @ eta_d_dot
    xd_unit = _normalised(ca.vertcat(xd_cfg, ca.SX.zeros(nv)))[:nq]
    zeta_d, zeta_d_dot, _ = _ik_function(sym)(xd_unit, eta_d_dot, eta_d_ddot, w_inv, mu)
    x_d = ca.vertcat(xd_unit, zeta_d)
    step = aidc_step_expressions(usm, sym, x, x_d, zeta_d_dot, theta_hat, current_model, K_D, K_P, Lam, K_theta_inv,
                                 lower, upper, width)
    zero_wrench = ca.SX.zeros(6)
    x_dot = ca.vertcat(sym.configuration_rate(x_raw, gamma),
                       sym.forward_dynamics(x, step["u_T"], step["u_J"], zero_wrench, theta, current))
    xd_dot = sym.configuration_rate(ca.vertcat(xd_cfg, zeta_d), gamma)
    z_dot = ca.vertcat(x_dot, eta_d_dot, eta_d_ddot, xd_dot, step["theta_hat_dot"])

    kin = sym.kinematics(x)
    pos, R_ee, _ = sym.ee_pose_jacobian(kin)
    W, _ = sym.link_motion(kin, step["zeta_r"])
    D_true = sym.generalized_force(kin, sym._drag_regressors(kin, W, current), k=4) @ theta
    signals = {"eta_ee_d": eta_d, "zeta_d": zeta_d, "s": step["s"], "y_tilde": step["y_tilde"], "u_T": step["u_T"],
               "u_J": step["u_J"], "tau_c": step["tau_c"], "theta_hat": theta_hat, "D_hat": step["D_hat"],
               "zeta_r": step["zeta_r"], "eta_ee": ca.vertcat(pos, _euler_xyz(R_ee)), "D_true": D_true,
               "B_b": step["B_b"]}
    inputs = {"z": z, "r": r, "theta": theta, "current": current, "current_model": current_model, "gamma": gamma,
              "A_f": A_f, "B_f": B_f, "w_inv": w_inv, "mu": mu, "K_D": K_D, "K_P": K_P, "Lambda": Lam,
              "K_theta_inv": K_theta_inv, "theta_lower": lower, "theta_upper": upper,
              "theta_width": width}

    def fn(name, outputs):
        return ca.Function(prefix + name, list(inputs.values()), [ca.densify(v) for v in outputs.values()],
                           list(inputs), list(outputs))

    return [fn("aidc_loop_rhs", {"z_dot": z_dot}), fn("aidc_loop_signals", signals)]

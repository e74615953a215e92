"""Exact derivatives of the dynamics (for MPC and implicit integrators) and fixed-step integrator steps.

All are casadi expressions of :class:`~usm_dyn.codegen.generators.symbolic.SymbolicUsm`'s
forward dynamics, so they are exact (automatic differentiation of the same
articulated-body pass that the compiled backend evaluates):

- ``fd_derivatives(x, u_T, u_J, h_ee, theta, current) -> d_q, d_v, d_u_T, d_u_J``:
  the Jacobians of ``zeta_dot`` with respect to the configuration in the
  tangent space (a perturbation ``delta`` (nv,) of the base pose in its own
  frame and of the joints, as Pinocchio's ``integrate`` and
  ``computeABADerivatives``), the velocity ``zeta`` and the inputs;
- ``xdot_jacobian(x, u_T, u_J, h_ee, gamma, theta, current) -> d_x, d_u``:
  the Jacobians of ``x_dot`` (with the norm feedback of thesis 2.19) with
  respect to the state in its own coordinates (the 4 quaternion entries
  included) and to ``u = [u_T, u_J]``: what an implicit integrator needs;
- ``ee_output(x) -> y, d_x``: what a predictive controller tracks, the
  end-effector's pose ``eta_ee = [p_ee, Theta_ee]`` (XYZ Euler angles, thesis
  2.5), its rate ``eta_ee_dot = [p_ee_dot, J_k,o(Theta_ee)^-1 omega_ee]``
  (thesis 2.9) and the velocity ``zeta``: ``y`` (12 + nv), and its Jacobian
  with respect to the state in its own coordinates;
- ``rk4_step(x, u, dt, gamma, theta, current) -> x_next``: one classical
  Runge-Kutta step of ``x_dot`` with the inputs held;
- ``euler_step(x, u, dt, theta, current) -> x_next``: one semi-implicit
  (symplectic) Euler step: ``zeta`` first, then the configuration moved with
  the new velocity, the base orientation by the exact exponential map (the
  quaternion stays unit). One dynamics evaluation a step, as MuJoCo's default.
"""

from __future__ import annotations

import casadi as ca

from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicUsm, quaternion_rotation
from usm_dyn.ops import euler_rate_matrix, euler_xyz


def quaternion_product(a, b):
    """Hamilton product of scalar-first quaternions (thesis 2.15)."""
    return ca.vertcat(a[0] * b[0] - ca.dot(a[1:], b[1:]), a[0] * b[1:] + b[0] * a[1:] + ca.cross(a[1:], b[1:]))


def retract(sym: SymbolicUsm, x, delta):
    """``x`` with its configuration moved by the tangent vector ``delta`` (nv,)
    to first order, which is all a Jacobian at ``delta = 0`` sees: the base by
    ``exp(delta_base)`` on the right (Pinocchio's LOCAL free-flyer ``integrate``:
    position ``+ R delta_v``, quaternion ``p (x) [1, delta_w / 2]``), the joints
    by addition; the velocity unchanged."""
    p = x[3:7]
    R = quaternion_rotation(p)
    turned = quaternion_product(p, ca.vertcat(1, 0.5 * delta[3:6]))
    return ca.vertcat(x[:3] + R @ delta[:3], turned, x[7 : sym.nq] + delta[6:], x[sym.nq :])


def ee_output(sym: SymbolicUsm, x) -> ca.SX:
    """``y = [eta_ee, eta_ee_dot, zeta]`` at ``x`` (see the module docstring)."""
    position, R_ee, J_w = sym.ee_pose_jacobian(sym.kinematics(x))
    euler = euler_xyz(R_ee, CASADI)
    twist = J_w @ x[sym.nq :]
    euler_dot = ca.solve(euler_rate_matrix(euler, CASADI), twist[3:])
    return ca.vertcat(position, euler, twist[:3], euler_dot, x[sym.nq :])


def derivative_functions(sym: SymbolicUsm, prefix: str) -> list[ca.Function]:
    """``fd_derivatives``, ``xdot_jacobian`` and ``ee_output`` (see the module docstring)."""
    s = sym.symbols()
    x, uT, uJ, h, theta, cur = (s[k] for k in ("x", "u_T", "u_J", "h_ee", "theta", "current"))
    gamma = ca.SX.sym("gamma")
    delta = ca.SX.sym("delta", sym.nv)
    zeta_dot = sym.forward_dynamics(x, uT, uJ, h, theta, cur)
    moved = sym.forward_dynamics(retract(sym, x, delta), uT, uJ, h, theta, cur)
    d_q = ca.substitute(ca.jacobian(moved, delta), delta, ca.SX.zeros(sym.nv))
    d_v = ca.jacobian(zeta_dot, x)[:, sym.nq :]
    x_dot = ca.vertcat(sym.configuration_rate(x, gamma), zeta_dot)
    u = ca.vertcat(uT, uJ)
    inputs = {"x": x, "u_T": uT, "u_J": uJ, "h_ee": h}
    fd = ca.Function(
        prefix + "fd_derivatives",
        [*inputs.values(), theta, cur],
        [ca.densify(d) for d in (d_q, d_v, ca.jacobian(zeta_dot, uT), ca.jacobian(zeta_dot, uJ))],
        [*inputs, "theta", "current"],
        ["d_q", "d_v", "d_u_T", "d_u_J"],
    )
    jac = ca.Function(
        prefix + "xdot_jacobian",
        [*inputs.values(), gamma, theta, cur],
        [ca.densify(ca.jacobian(x_dot, x)), ca.densify(ca.jacobian(x_dot, u))],
        [*inputs, "gamma", "theta", "current"],
        ["d_x", "d_u"],
    )
    y = ee_output(sym, x)
    out = ca.Function(prefix + "ee_output", [x], [y, ca.densify(ca.jacobian(y, x))], ["x"], ["y", "d_x"])
    return [fd, jac, out]


def step_functions(sym: SymbolicUsm, prefix: str) -> list[ca.Function]:
    """``rk4_step`` and ``euler_step`` (see the module docstring)."""
    s = sym.symbols()
    x, theta, cur = s["x"], s["theta"], s["current"]
    n_T, n = sym.usm.n_thrusters, sym.usm.n_joints
    u = ca.SX.sym("u", n_T + n)
    dt, gamma = ca.SX.sym("dt"), ca.SX.sym("gamma")
    no_wrench = ca.SX.zeros(6)

    def zeta_dot(state):
        return sym.forward_dynamics(state, u[:n_T], u[n_T:], no_wrench, theta, cur)

    def f(state):
        return ca.vertcat(sym.configuration_rate(state, gamma), zeta_dot(state))

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    rk4 = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    nq = sym.nq
    zeta_next = x[nq:] + dt * zeta_dot(x)
    p = x[3:7]
    R = quaternion_rotation(p)
    w = zeta_next[3:6] * dt
    angle = ca.norm_2(w)
    # exp of the body rotation w: [cos(|w|/2), sin(|w|/2) w/|w|], with its series near 0
    half = 0.5 * angle
    scale = ca.if_else(angle > 1e-8, ca.sin(half) / (angle + 1e-300), 0.5 - angle**2 / 48)
    turn = ca.vertcat(ca.cos(half), scale * w)
    p_next = quaternion_product(p, turn)
    euler = ca.vertcat(
        x[:3] + dt * (R @ zeta_next[:3]), p_next / ca.norm_2(p_next), x[7:nq] + dt * zeta_next[6:], zeta_next
    )
    return [
        ca.Function(
            prefix + "rk4_step",
            [x, u, dt, gamma, theta, cur],
            [rk4],
            ["x", "u", "dt", "gamma", "theta", "current"],
            ["x_next"],
        ),
        ca.Function(
            prefix + "euler_step", [x, u, dt, theta, cur], [euler], ["x", "u", "dt", "theta", "current"], ["x_next"]
        ),
    ]

"""One AIDC controller step as a casadi Function, for embedded use.

``(x, x_d, zeta_d_dot, theta_hat, current, K_D, K_P, Lambda, K_theta_inv, theta_lower, theta_upper,
theta_width)
-> (tau_c, u_T, u_J, theta_hat_dot, s, zeta_r)``

It evaluates the same formulas as the Python controller: the tracking errors
of :func:`usm_dyn.controllers.tracking.tracking_errors`, the law of
:func:`usm_dyn.controllers.inverse_dynamics.control_law` and the (projected)
update of :func:`usm_dyn.controllers.aidc.adaptation_law`, with casadi
operations, then allocates thesis (4.3). ``theta_lower = -inf`` and
``theta_upper = inf`` (with any positive ``theta_width``, the boundary
layer of the projection) give the thesis's unprojected update. The allocation uses ``B_b^+ = B_b^T (B_b
B_b^T)^-1`` (a 6x6 LDL^T solve), which equals the SVD pseudo-inverse of
:class:`usm_dyn.controllers.allocation.ThrustAllocation` whenever ``B_b`` has full
row rank (cond(B_b) stays below 10 in thesis-motion); the SVD's rank
truncation is not reproduced.
"""

from __future__ import annotations

import casadi as ca

from usm_dyn.codegen.symbolic import CASADI, SymbolicUsm, solve_spd
from usm_dyn.controllers.aidc import adaptation_law
from usm_dyn.controllers.inverse_dynamics import control_law
from usm_dyn.controllers.tracking import tracking_errors
from usm_dyn.model import UsmModel


def aidc_step_expressions(usm: UsmModel, sym: SymbolicUsm, x, x_d, zeta_d_dot, theta_hat, current,
                          K_D, K_P, Lam, K_theta_inv, theta_lower, theta_upper, theta_width) -> dict:
    """The AIDC step's outputs as expressions of its inputs (see :func:`aidc_step_function`)."""
    errors = tracking_errors(usm.layout, x, x_d, zeta_d_dot, CASADI)

    def damping(zeta_r, s):
        phi = sym.drag_regressor(x, zeta_r, current)
        return phi @ theta_hat, (adaptation_law(theta_hat, phi, s, K_theta_inv, theta_lower, theta_upper,
                                                theta_width, CASADI),
                                 phi @ theta_hat)

    tau, s, zeta_r, (theta_hat_dot, D_hat) = control_law(
        K_D, K_P, Lam, errors, lambda zr, zrd: sym.inverse_dynamics(x, zr, zrd), damping
    )
    B = sym.thrust_matrix(x)
    B_b, B_J = B[:6, :], B[6:, :]
    u_T = B_b.T @ solve_spd(B_b @ B_b.T, tau[:6])
    u_J = tau[6:] - B_J @ u_T
    return {"tau_c": ca.vertcat(tau[:6], u_J), "u_T": u_T, "u_J": u_J, "theta_hat_dot": theta_hat_dot,
            "s": s, "zeta_r": zeta_r, "y_tilde": errors.y_tilde, "D_hat": D_hat, "B_b": B_b}


def aidc_step_function(usm: UsmModel, sym: SymbolicUsm, name: str) -> ca.Function:
    """The AIDC step of ``usm`` (thesis 4.10-4.11, 4.3) named ``name``.

    Inputs: ``x``, ``x_d`` (desired state, with ``zeta_d``), ``zeta_d_dot``,
    ``theta_hat`` (4), ``current`` (3, the water velocity the controller's
    model assumes), gains ``K_D``, ``K_P``, ``Lambda`` (nv, nv) and
    ``K_theta_inv`` (4, 4), and the projection box ``theta_lower``,
    ``theta_upper`` (4; +-inf for none) and its boundary layer ``theta_width`` (4).
    Outputs: ``tau_c`` (nv), ``u_T`` (m), ``u_J`` (n),
    ``theta_hat_dot`` (4), ``s`` and ``zeta_r`` (nv).
    """
    nv = sym.nv
    x, x_d = ca.SX.sym("x", sym.nx), ca.SX.sym("x_d", sym.nx)
    zeta_d_dot, theta_hat, current = ca.SX.sym("zeta_d_dot", nv), ca.SX.sym("theta_hat", 4), ca.SX.sym("current", 3)
    K_D, K_P, Lam = (ca.SX.sym(n, nv, nv) for n in ("K_D", "K_P", "Lambda"))
    K_theta_inv = ca.SX.sym("K_theta_inv", 4, 4)
    lower, upper, width = (ca.SX.sym(n, 4) for n in ("theta_lower", "theta_upper", "theta_width"))
    out = aidc_step_expressions(usm, sym, x, x_d, zeta_d_dot, theta_hat, current, K_D, K_P, Lam, K_theta_inv,
                                lower, upper, width)
    inputs = {"x": x, "x_d": x_d, "zeta_d_dot": zeta_d_dot, "theta_hat": theta_hat, "current": current,
              "K_D": K_D, "K_P": K_P, "Lambda": Lam, "K_theta_inv": K_theta_inv, "theta_lower": lower,
              "theta_upper": upper, "theta_width": width}
    names = ("tau_c", "u_T", "u_J", "theta_hat_dot", "s", "zeta_r")
    return ca.Function(name, list(inputs.values()), [ca.densify(out[k]) for k in names], list(inputs), list(names))

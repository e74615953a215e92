"""One AIDC controller step as a casadi Function, for embedded use.

``(x, x_d, zeta_d_dot, theta_hat, current, K_D, K_P, Lambda, k_s, K_theta_inv, theta_lower,
theta_upper, theta_width)
-> (tau_c, u_T, u_J, theta_hat_dot, s, zeta_r)``

It evaluates the Python controller's own law, :meth:`usm_dyn.controllers.motion.aidc.AIDC.law`
(the tracking errors of :func:`usm_dyn.controllers.loop.tracking.tracking_errors`,
the law (4.10) and the (projected) update (4.11)), on casadi symbols, then
allocates thesis (4.3) with :func:`usm_dyn.controllers.loop.allocation.allocate_full_rank`,
which equals the SVD pseudo-inverse of
:class:`usm_dyn.controllers.loop.allocation.ThrustAllocation` whenever ``B_b`` has
full rank (cond(B_b) stays below 10 in thesis-motion); the SVD's rank
truncation is not reproduced. ``theta_lower = -inf`` and ``theta_upper =
inf`` (with any positive ``theta_width``, the boundary layer of the
projection) give the thesis's unprojected update.
"""

from __future__ import annotations

import casadi as ca

from usm_dyn.codegen.generators.closed_loop import law_symbols
from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.loop.allocation import allocate_full_rank
from usm_dyn.controllers.loop.tracking import tracking_errors
from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains
from usm_dyn.plant.model import UsmModel


def aidc_step_function(usm: UsmModel, sym: SymbolicUsm, name: str) -> ca.Function:
    """The AIDC step of ``usm`` (thesis 4.10-4.11, 4.3) named ``name``.

    Inputs: ``x``, ``x_d`` (desired state, with ``zeta_d``), ``zeta_d_dot``,
    ``theta_hat`` (4), ``current`` (3, the water velocity the controller's
    model assumes), gains ``K_D``, ``K_P``, ``Lambda`` (nv, nv), ``k_s`` [1/s] (spec §11's
    inertia-scaled derivative gain, 0 in the thesis's set) and
    ``K_theta_inv`` (4, 4), and the projection box ``theta_lower``,
    ``theta_upper`` (4; +-inf for none) and its boundary layer ``theta_width`` (4).
    Outputs: ``tau_c`` (nv), ``u_T`` (m), ``u_J`` (n),
    ``theta_hat_dot`` (4), ``s`` and ``zeta_r`` (nv).
    """
    nv = sym.nv
    x, x_d = ca.SX.sym("x", sym.nx), ca.SX.sym("x_d", sym.nx)
    zeta_d_dot, theta_hat, current = ca.SX.sym("zeta_d_dot", nv), ca.SX.sym("theta_hat", 4), ca.SX.sym("current", 3)
    aidc = AIDC(usm, AIDCGains.thesis(usm.n_joints))
    params = law_symbols(aidc)
    errors = tracking_errors(usm.layout, x, x_d, zeta_d_dot, CASADI)
    out = aidc.law(SymbolicModel(sym, ca.SX.zeros(4), current), x, errors, theta_hat, params, CASADI)
    u_T, u_J, tau_c = allocate_full_rank(sym.thrust_matrix(x), out.tau, CASADI)
    inputs = {"x": x, "x_d": x_d, "zeta_d_dot": zeta_d_dot, "theta_hat": theta_hat, "current": current, **params}
    outputs = {
        "tau_c": tau_c,
        "u_T": u_T,
        "u_J": u_J,
        "theta_hat_dot": out.xc_dot,
        "s": out.s,
        "zeta_r": out.signals["zeta_r"],
    }
    return ca.Function(
        name, list(inputs.values()), [ca.densify(v) for v in outputs.values()], list(inputs), list(outputs)
    )

"""Desired states and tracking errors (thesis 4.1.1, 4.1.3, 4.12, 4.73).

The orientation error is the **body-frame** quaternion error
``p_tilde = p^-1 (x) p_d``::

    eta_t = eta eta_d + eps^T eps_d
    eps_t = eta eps_d - eta_d eps - S(eps) eps_d

Thesis (4.5) prints ``+ S(eps) eps_d``. With the Hamilton product that the
propagation equation (2.15) implies, that is ``p_d (x) p^-1``, the error in
the *inertial* frame, equal to ``R eps_t``. The controllers add it to the
body-frame ``nu2_tilde``, and the thesis's own kinematics (4.6) and Lyapunov
step (4.29) hold for the body-frame error only. In thesis-motion the base yaw
is about pi, so the printed form would flip the sign of the roll and pitch
feedback.

The linear velocity error is ``nu1_tilde = R^T R_d nu1_d - nu1``: the desired
velocity expressed in the actual base frame, which is what makes
``d/dt eta1_tilde = R nu1_tilde`` (used in thesis 4.24) exact. The angular
error ``nu2_d - nu2`` is exact as printed. ``y_tilde`` and every derivative
here are analytic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.state import StateLayout


def quaternion_error(p, p_d, ops: Ops = NUMPY):
    """Body-frame quaternion error ``p^-1 (x) p_d`` as ``(eta_t, eps_t)``."""
    eta, eps = p[0], p[1:]
    eta_d, eps_d = p_d[0], p_d[1:]
    return eta * eta_d + ops.dot(eps, eps_d), eta * eps_d - eta_d * eps - ops.cross(eps, eps_d)


@dataclass(frozen=True, eq=False)
class TrackingErrors:
    """Errors between the state and the desired state, with derivatives.

    Attributes:
        y_tilde: ``[R^T (eta1_d - eta1); eps_t; q_d - q]`` (thesis 4.73) [m, -, rad].
        y_tilde_dot: Its exact time derivative.
        zeta_d_star: Desired velocity in the actual frames
            ``[R^T R_d nu1_d; nu2_d; qdot_d]``.
        zeta_d_star_dot: Its exact time derivative (uses ``zeta_d_dot``).
        zeta_tilde: ``zeta_d_star - zeta``.
        eta_t: Scalar part of the quaternion error.
        eta1_tilde: Position error in the inertial frame [m].
    """

    y_tilde: np.ndarray
    y_tilde_dot: np.ndarray
    zeta_d_star: np.ndarray
    zeta_d_star_dot: np.ndarray
    zeta_tilde: np.ndarray
    eta_t: float
    eta1_tilde: np.ndarray


def tracking_errors(layout: StateLayout, x, x_d, zeta_d_dot, ops: Ops = NUMPY) -> TrackingErrors:
    """Errors of state ``x`` against desired state ``x_d`` (whose ``zeta`` is ``zeta_d``).

    Args:
        layout: State layout.
        x: Actual state.
        x_d: Desired state ``[eta1_d, p_d, q_d, zeta_d]``.
        zeta_d_dot: Time derivative of ``zeta_d``.
        ops: Vector operations (numpy by default).
    """
    L = layout
    p, p_d = x[L.p] / ops.norm(x[L.p]), x_d[L.p] / ops.norm(x_d[L.p])
    R, R_d = ops.rotation(p), ops.rotation(p_d)
    zeta, zeta_d = x[L.zeta], x_d[L.zeta]
    nu2, nu1_d, nu2_d = zeta[3:6], zeta_d[:3], zeta_d[3:6]
    cross = ops.cross

    eta1_tilde = x_d[L.eta1] - x[L.eta1]
    eta_t, eps_t = quaternion_error(p, p_d, ops)
    R_rel = R.T @ R_d
    lin = R_rel @ nu1_d
    zeta_d_star = ops.concat([lin, nu2_d, zeta_d[6:]])
    zeta_tilde = zeta_d_star - zeta

    pos = R.T @ eta1_tilde
    y_tilde = ops.concat([pos, eps_t, x_d[L.q] - x[L.q]])
    nu2_tilde = zeta_tilde[3:6]
    y_tilde_dot = ops.concat(
        [
            -cross(nu2, pos) + zeta_tilde[:3],
            0.5 * eta_t * nu2_tilde + 0.5 * cross(eps_t, nu2_d + nu2),
            zeta_tilde[6:],
        ]
    )
    # d/dt (R^T R_d nu1_d) = -S(nu2) R^T R_d nu1_d + R^T R_d (S(nu2_d) nu1_d + nu1_d_dot)
    lin_dot = -cross(nu2, lin) + R_rel @ (cross(nu2_d, nu1_d) + zeta_d_dot[:3])
    zeta_d_star_dot = ops.concat([lin_dot, zeta_d_dot[3:]])
    return TrackingErrors(y_tilde, y_tilde_dot, zeta_d_star, zeta_d_star_dot, zeta_tilde, eta_t, eta1_tilde)

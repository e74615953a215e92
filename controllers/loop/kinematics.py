"""Differential inverse kinematics (thesis 3.4.2) with an analytic derivative.

The task Jacobian maps ``zeta`` to the end-effector pose rate
``eta_ee_dot = [p_dot (inertial), euler_dot (XYZ)]`` (thesis 2.22):

    J(R_ee, q) = blockdiag(I_3, J_k,o^-1(eta_2,ee)) J_w(q, R_ee)

with ``J_w`` of thesis (2.26). Thesis (2.25) prints ``J_k,o^-1`` applied to the
*body* angular velocity; for ``R = Rx Ry Rz`` (2.5), the matrix (2.9) maps
Euler rates to the angular velocity in the *inertial* frame, so the rotation
``R_ee`` belongs in front of it (checked against finite differences of the
Euler angles in the tests).

``zeta_d = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1 eta_dot`` covers the
pseudo-inverse (3.2), the weighted pseudo-inverse (3.4) and damped least
squares (``mu > 0``). Its time derivative is exact: it uses the reference
filter's acceleration and the Jacobian's time variation (spec §7), never
finite differences.

The task Jacobian, its derivative and the least-squares law are written once
(:func:`task_jacobian_expression`, :func:`task_jacobian_derivative_expression`,
:func:`ik_law`) against :mod:`usm_dyn.ops` and a model that offers
``ee_pose``, ``ee_jacobian_world`` and ``ee_jacobian_world_derivative``: the
numpy path runs them on :class:`~usm_dyn.UsmModel` (Pinocchio's Jacobian and
its time variation), the generated closed loops on the symbolic model
(:mod:`usm_dyn.codegen.generators.closed_loop`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usm_dyn.errors import NonFiniteError, ParameterError
from usm_dyn.ops import NUMPY, Ops, euler_rate_matrix
from usm_dyn.plant.model import UsmModel


def euler_rate_matrix_derivative(euler, euler_dot, ops: Ops = NUMPY):
    """Time derivative of :func:`euler_rate_matrix`, for numpy or casadi."""
    phi, theta = euler[0], euler[1]
    dphi, dtheta = euler_dot[0], euler_dot[1]
    sf, cf, st, ct = ops.sin(phi), ops.cos(phi), ops.sin(theta), ops.cos(theta)
    return ops.matrix(
        [
            [0.0, 0.0, ct * dtheta],
            [0.0, -sf * dphi, st * sf * dtheta - ct * cf * dphi],
            [0.0, cf * dphi, -st * cf * dtheta - ct * sf * dphi],
        ]
    )


def task_jacobian_expression(J_w, euler, ops: Ops = NUMPY):
    """``J = blockdiag(I_3, J_k,o^-1(euler)) J_w`` (6, nv) from the world Jacobian and the Euler angles."""
    return ops.concat_rows([J_w[:3, :], ops.solve(euler_rate_matrix(euler, ops), J_w[3:, :])])


def task_jacobian_derivative_expression(J_w, J_w_dot, euler, euler_dot, ops: Ops = NUMPY):
    """Time derivative of :func:`task_jacobian_expression` along a motion with
    Euler rates ``euler_dot`` and world-Jacobian rate ``J_w_dot``."""
    E = euler_rate_matrix(euler, ops)
    # d(E^-1 J_o) = E^-1 (J_o_dot - E_dot E^-1 J_o)
    E_inv_J_o = ops.solve(E, J_w[3:, :])
    angular = ops.solve(E, J_w_dot[3:, :] - euler_rate_matrix_derivative(euler, euler_dot, ops) @ E_inv_J_o)
    return ops.concat_rows([J_w_dot[:3, :], angular])


def ik_law(J, eta_dot, w_inv, mu, ops: Ops = NUMPY):
    """``(zeta_d, A, w)``: ``zeta_d = W^-1 J^T A^-1 eta_dot`` with ``A = J W^-1 J^T + mu^2 I``
    and ``w = A^-1 eta_dot`` (thesis 3.2-3.4), for numpy or casadi."""
    A = ops.scale_columns(J, w_inv) @ J.T + mu**2 * ops.eye(6)
    w = ops.solve(A, eta_dot)
    return w_inv * (J.T @ w), A, w


def ik_rate(model, moving, J, A, w, zeta_d, euler, eta_ddot, w_inv, ops: Ops = NUMPY):
    """``zeta_d_dot`` of :func:`ik_law` at the configuration of ``moving``,
    which moves with its ``zeta`` (``zeta_d`` on the desired configuration),
    from the model's ``ee_jacobian_world`` and ``ee_jacobian_world_derivative``."""
    nq = moving.shape[0] - zeta_d.shape[0]
    J_dot = task_jacobian_derivative_expression(
        model.ee_jacobian_world(moving), model.ee_jacobian_world_derivative(moving), euler, J[3:, :] @ moving[nq:], ops
    )
    return ik_law_derivative(J, J_dot, A, w, zeta_d, eta_ddot, w_inv, ops)


def ik_law_derivative(J, J_dot, A, w, zeta_d, eta_ddot, w_inv, ops: Ops = NUMPY):
    """``zeta_d_dot``: the time derivative of :func:`ik_law`,
    ``W^-1 J_dot^T w + W^-1 J^T A^-1 (eta_ddot - A_dot w)`` with
    ``A_dot w = J_dot zeta_d + J W^-1 J_dot^T w``."""
    wJdw = w_inv * (J_dot.T @ w)
    return wJdw + w_inv * (J.T @ ops.solve(A, eta_ddot - J_dot @ zeta_d - J @ wJdw))


#: Smallest |cos(pitch)| of the end-effector before the XYZ Euler rates are
#: declared singular (representation singularity, thesis 2.1.2.1).
EULER_SINGULARITY_TOL = 1e-6


def task_jacobian(usm: UsmModel, x: np.ndarray):
    """``J(R_ee, q)`` (6, nv) and the end-effector pose ``eta_ee`` [m, rad] (numpy;
    the Euler singularity raises)."""
    eta_ee = usm.ee_pose(x)
    euler = eta_ee[3:]
    if abs(np.cos(euler[1])) < EULER_SINGULARITY_TOL:
        raise NonFiniteError(
            f"end-effector pitch {euler[1]:.6f} rad is at the XYZ Euler singularity "
            f"(|cos| < {EULER_SINGULARITY_TOL:g})",
            term="euler rates",
        )
    return task_jacobian_expression(usm.ee_jacobian_world(x), euler), eta_ee


@dataclass(frozen=True, eq=False)
class IKOptions:
    """Differential inverse kinematics options (thesis 3.2-3.4).

    Attributes:
        weights: Diagonal of W (6 + n,), > 0, or None for the plain
            pseudo-inverse (3.2). Thesis (3.4) minimises ``1/2 zeta^T W zeta``.
        damping: mu >= 0 [-] of damped least squares; 0 is the exact
            (weighted) pseudo-inverse. Use > 0 near kinematic singularities.
        max_condition: Largest accepted condition number of
            ``J W^-1 J^T + mu^2 I``; beyond it the solve raises.
    """

    weights: tuple[float, ...] | None = None
    damping: float = 0.0
    max_condition: float = 1e10

    def __post_init__(self) -> None:
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float).reshape(-1)
            if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ParameterError(
                    f"IK weights: expected positive finite diagonal entries of W, got {self.weights!r}"
                )
            object.__setattr__(self, "weights", tuple(float(v) for v in w))
        if not (np.isfinite(self.damping) and self.damping >= 0):
            raise ParameterError(f"IK damping: expected mu >= 0, got {self.damping!r}")
        if not (np.isfinite(self.max_condition) and self.max_condition > 1):
            raise ParameterError(f"IK max_condition: expected a number > 1, got {self.max_condition!r}")

    @property
    def method(self) -> str:
        """How the IK inverts the task Jacobian, in words (for the run's metadata)."""
        kind = "weighted pseudo-inverse" if self.weights is not None else "pseudo-inverse"
        return f"damped least squares ({kind}, mu = {self.damping:g})" if self.damping > 0 else kind


@dataclass(eq=False)
class DifferentialIK:
    """``zeta_d`` and ``zeta_d_dot`` from the end-effector pose rate and acceleration."""

    usm: UsmModel
    options: IKOptions = field(default_factory=IKOptions)

    def __post_init__(self) -> None:
        nv = self.usm.nv
        if self.options.weights is not None and len(self.options.weights) != nv:
            raise ParameterError(f"IK weights: expected {nv} diagonal entries of W, got {len(self.options.weights)}")
        self._w_inv = np.ones(nv) if self.options.weights is None else 1.0 / np.array(self.options.weights)
        self._memo_key: bytes | None = None
        self._memo = None

    def solve(self, x: np.ndarray, eta_dot: np.ndarray, eta_ddot: np.ndarray | None = None, motion=None):
        """Desired generalized velocity at configuration ``x``.

        Args:
            x: State whose configuration the IK is evaluated at; its ``zeta``
                is ignored.
            eta_dot: Desired end-effector pose rate ``[m/s, rad/s]`` (6,).
            eta_ddot: Its derivative [m/s^2, rad/s^2]; when given, the exact
                ``zeta_d_dot`` is returned too.
            motion: Generalized velocity with which the configuration ``x``
                moves; default the solution ``zeta_d`` itself (IK on the
                desired configuration).

        Returns:
            ``zeta_d`` or ``(zeta_d, zeta_d_dot)``.
        """
        L = self.usm.layout
        # An implicit integrator's finite-difference Jacobian probes the
        # closed loop one state at a time; most probes leave the IK's inputs
        # unchanged, so the last solution is kept.
        key = b"".join(
            np.ascontiguousarray(a, dtype=float).tobytes()
            for a in (
                x[: L.nq],
                eta_dot,
                np.zeros(0) if eta_ddot is None else eta_ddot,
                np.zeros(0) if motion is None else motion,
            )
        )
        if key == self._memo_key:
            return self._memo
        out = self._solve(x, eta_dot, eta_ddot, motion)
        for a in (out,) if eta_ddot is None else out:
            a.flags.writeable = False  # shared by every caller that hits the memo
        self._memo_key, self._memo = key, out
        return out

    def _solve(self, x, eta_dot, eta_ddot, motion):
        L = self.usm.layout
        Wi = self._w_inv
        J, eta_ee = task_jacobian(self.usm, x)
        zeta_d, A, w = ik_law(J, eta_dot, Wi, self.options.damping)
        cond = np.linalg.cond(A)
        if not np.isfinite(cond) or cond > self.options.max_condition:
            raise NonFiniteError(
                f"inverse kinematics is singular (cond(J W^-1 J^T) = {cond:.3g} > {self.options.max_condition:g}); "
                "use damped least squares (IKOptions(damping > 0))",
                term="inverse kinematics",
            )
        if eta_ddot is None:
            return zeta_d
        moving = x.copy()
        moving[L.zeta] = zeta_d if motion is None else motion
        return zeta_d, ik_rate(self.usm, moving, J, A, w, zeta_d, eta_ee[3:], eta_ddot, Wi)

"""Thrust allocation (thesis 3.4.3, 4.3), without and with actuator limits (spec §9).

The controllers compute a desired generalized force ``tau``; with
``B = [B_b; B_J]`` and ``B_tot = [[I, 0], [B_J B_b^+, I]]`` (thesis 4.3), the
commanded torque is ``tau_c = B_tot^-1 tau`` (``B_tot`` is block lower
triangular with identity blocks, so its pseudo-inverse is its inverse), and

    u_T = B_b^+ tau_c,T,        u_J = tau_c,J = tau_J - B_J u_T.

The applied force ``B u_T + [0; u_J]`` then equals ``tau`` whenever ``B_b``
has full row rank. ``B_b^+`` is an SVD pseudo-inverse with relative tolerance
``rcond``; the condition number of ``B_b`` is reported with every sample.

Two methods (``ThrustAllocation.method``):

- ``pinv``, the thesis's (4.3). It ignores the limits; the actuators clip
  what exceeds them (:class:`usm_dyn.actuators.Actuators`), so its achieved
  wrench is that of the clipped thrusts.
- ``qp``, spec §9: ``min |u_T|^2 + q_s |s|^2`` subject to
  ``B_b u_T = tau_c,b + s`` and the thrust limits, solved by DAQP (a dual
  active-set solver in C, the ``daqp`` package); then ``u_J = tau_c,J -
  B_J u_T`` clipped to the torque limits. Where ``B_b^+ tau_c,b`` lies within
  the limits it is returned as it is: it solves the QP in the limit of a large
  ``q_s`` (no slack, least norm), exactly; DAQP's solution at ``q_s = 1e6``
  differs from it by about ``1e-6`` relative (measured in the tests).
  Otherwise the slack is the least-squares remainder of the wrench, to
  ``O(1/q_s)``.

:class:`Allocation` records, besides the commands, the achieved generalized
force, the slack ``B_b u_T - tau_c,b`` and which limits are active.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.parameters import positive_number

#: The allocation methods (``--allocation``).
ALLOCATION_METHODS = ("pinv", "qp")


@dataclass(frozen=True, eq=False)
class Allocation:
    """One allocation.

    Attributes:
        u_T: Thruster commands [N] (m,).
        u_J: Joint torque commands [N m] (n,).
        tau_c: Commanded ``[tau_c,b; u_J]`` of (4.3) [N, N m] (nv,).
        cond: Condition number of ``B_b``.
        achieved: ``B u_T + [0; u_J]`` with the commands clipped to the
            actuators' limits: what the actuators can deliver [N, N m] (nv,).
        slack: ``B_b u_T - tau_c,b`` with the clipped thrusts: the base
            wrench not met [N, N m] (6,).
        active: Per actuator (m, then n), whether its command sits at or beyond a limit.
    """

    u_T: np.ndarray
    u_J: np.ndarray
    tau_c: np.ndarray
    cond: float
    achieved: np.ndarray
    slack: np.ndarray
    active: np.ndarray


def achieved_force(B: np.ndarray, u_T: np.ndarray, u_J: np.ndarray) -> np.ndarray:
    """``B u_T + [0; u_J]``, the generalized force of thrusts and torques [N, N m]."""
    out = B @ u_T
    out[6:] += u_J
    return out


@dataclass(frozen=True)
class ThrustAllocation:
    """Attributes:
    rcond: Singular values below ``rcond * sigma_max`` of ``B_b`` are
        treated as zero by the pseudo-inverse [-].
    method: ``"pinv"`` or ``"qp"`` (see the module docstring).
    slack_weight: ``q_s`` of the QP [-]; spec §9: 1e6.
    """

    rcond: float = 1e-10
    method: str = "pinv"
    slack_weight: float = 1e6

    def __post_init__(self) -> None:
        positive_number("allocation rcond", self.rcond)
        positive_number("allocation slack_weight", self.slack_weight)
        if self.method not in ALLOCATION_METHODS:
            raise ParameterError(f"allocation method: expected one of {list(ALLOCATION_METHODS)}, got {self.method!r}")

    def allocate(self, B: np.ndarray, tau: np.ndarray, actuators=None) -> Allocation:
        """Split ``tau`` (nv,) into thruster and joint commands.

        Args:
            B: ``B(q)`` (nv, m) of (2.30)-(2.33).
            tau: The desired generalized force [N, N m] (nv,).
            actuators: The robot's :class:`~usm_dyn.actuators.Actuators`
                (their limits); None: none.
        """
        B_b, B_J = B[:6], B[6:]
        U, sv, Vt = np.linalg.svd(B_b, full_matrices=False)
        keep = sv > self.rcond * sv[0]
        u_T = Vt[keep].T @ ((U[:, keep].T @ tau[:6]) / sv[keep])
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        limited = actuators is not None and actuators.limited
        if self.method == "qp" and limited and not np.all((u_T >= actuators.thrust_min)
                                                          & (u_T <= actuators.thrust_max)):
            u_T = self._qp(B_b, tau[:6], actuators)
        u_J = tau[6:] - B_J @ u_T
        if self.method == "qp" and limited:
            u_J = actuators.torque_target(u_J)
        tau_c = np.concatenate([tau[:6], u_J])
        u_T_lim, u_J_lim = (u_T, u_J) if not limited else actuators.clip(u_T, u_J)
        achieved = achieved_force(B, u_T_lim, u_J_lim)
        active = (actuators.saturated(u_T, u_J) if limited
                  else np.zeros(u_T.size + u_J.size, dtype=bool))
        return Allocation(u_T, u_J, tau_c, cond, achieved, achieved[:6] - tau[:6], active)

    def _qp(self, B_b: np.ndarray, tau_b: np.ndarray, actuators) -> np.ndarray:
        """The QP of spec §9 with the slack eliminated (``s = B_b u - tau_b``):
        ``min 1/2 u^T 2 (I + q_s B_b^T B_b) u - 2 q_s tau_b^T B_b u`` on the thrust limits."""
        import daqp  # imported where used: the default allocation needs no QP solver

        q_s = self.slack_weight
        eye, no_rows, sense = actuators.qp_constants
        H = 2.0 * (eye + q_s * B_b.T @ B_b)
        f = -2.0 * q_s * (B_b.T @ tau_b)
        u, _, flag, _ = daqp.solve(H, f, no_rows, actuators.thrust_max, actuators.thrust_min, sense)
        if flag < 1:
            raise UsmError(f"thrust allocation: DAQP failed (exit flag {flag}) on tau_b = {np.round(tau_b, 6)}")
        # DAQP meets the bounds to its tolerance (about 1e-9); the actuators see them exactly.
        return np.clip(u, actuators.thrust_min, actuators.thrust_max)


def allocate_full_rank(B, tau, ops: Ops = NUMPY):
    """Thesis (4.3) with the pseudo-inverse of a full-rank ``B_b`` in closed
    form, for numpy or casadi: ``B_b^T (B_b B_b^T)^-1`` with six thrusters or
    more (full row rank), ``(B_b^T B_b)^-1 B_b^T`` with fewer (full column
    rank; the least-squares base wrench). It equals
    :meth:`ThrustAllocation.allocate` (``pinv``) whenever ``B_b`` has full rank; the
    generated closed loops use it (no SVD in the generated code).

    Returns:
        ``(u_T [N], u_J [N m], tau_c)``.
    """
    B_b, B_J = B[:6, :], B[6:, :]
    if B_b.shape[1] >= 6:
        u_T = B_b.T @ ops.solve(B_b @ B_b.T, tau[:6])
    else:
        u_T = ops.solve(B_b.T @ B_b, B_b.T @ tau[:6])
    u_J = tau[6:] - B_J @ u_T
    return u_T, u_J, ops.concat([tau[:6], u_J])

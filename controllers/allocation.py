"""Thrust allocation (thesis 3.4.3, 4.3).

The controllers compute a desired generalized force ``tau``; with
``B = [B_b; B_J]`` and ``B_tot = [[I, 0], [B_J B_b^+, I]]`` (thesis 4.3), the
commanded torque is ``tau_c = B_tot^-1 tau`` (``B_tot`` is block lower
triangular with identity blocks, so its pseudo-inverse is its inverse), and

    u_T = B_b^+ tau_c,T,        u_J = tau_c,J = tau_J - B_J u_T.

The applied force ``B u_T + [0; u_J]`` then equals ``tau`` whenever ``B_b``
has full row rank. ``B_b^+`` is an SVD pseudo-inverse with relative tolerance
``rcond``; the condition number of ``B_b`` is reported with every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.ops import NUMPY, Ops
from usm_dyn.parameters import positive_number


@dataclass(frozen=True)
class ThrustAllocation:
    """Attributes:
    rcond: Singular values below ``rcond * sigma_max`` of ``B_b`` are
        treated as zero by the pseudo-inverse [-].
    """

    rcond: float = 1e-10

    def __post_init__(self) -> None:
        positive_number("allocation rcond", self.rcond)

    def allocate(self, B: np.ndarray, tau: np.ndarray):
        """Split ``tau`` (nv,) into thruster and joint inputs.

        Returns:
            ``(u_T [N], u_J [N m], tau_c, cond(B_b))``.
        """
        B_b, B_J = B[:6], B[6:]
        U, sv, Vt = np.linalg.svd(B_b, full_matrices=False)
        keep = sv > self.rcond * sv[0]
        u_T = Vt[keep].T @ ((U[:, keep].T @ tau[:6]) / sv[keep])
        u_J = tau[6:] - B_J @ u_T
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        return u_T, u_J, np.concatenate([tau[:6], u_J]), cond


def allocate_full_rank(B, tau, ops: Ops = NUMPY):
    """Thesis (4.3) with the pseudo-inverse of a full-rank ``B_b`` in closed
    form, for numpy or casadi: ``B_b^T (B_b B_b^T)^-1`` with six thrusters or
    more (full row rank), ``(B_b^T B_b)^-1 B_b^T`` with fewer (full column
    rank; the least-squares base wrench). It equals
    :meth:`ThrustAllocation.allocate` whenever ``B_b`` has full rank; the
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

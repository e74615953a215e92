"""Thrust allocation (thesis 3.4.3, 4.3), without and with actuator limits (spec §9).

The controllers compute a desired generalized force ``tau``; with
``B = [B_b; B_J]`` and ``B_tot = [[I, 0], [B_J B_b^+, I]]`` (thesis 4.3), the
commanded torque is ``tau_c = B_tot^-1 tau`` (``B_tot`` is block lower
triangular with identity blocks, so its pseudo-inverse is its inverse), and

    u_T = B_b^+ tau_c,T,        u_J = tau_c,J = tau_J - B_J u_T.

The applied force ``B u_T + [0; u_J]`` then equals ``tau`` whenever ``B_b``
has full row rank. ``B_b^+`` comes from the normal equations where ``B_b``
is well conditioned and otherwise from an SVD with relative tolerance
``rcond``; the condition number of ``B_b`` is reported with every sample.

Two methods (``ThrustAllocation.method``):

- ``pinv``, the thesis's (4.3). It ignores the limits; the actuators clip
  what exceeds them (:class:`usm_dyn.plant.actuators.Actuators`), so its achieved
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
force, the slack ``B_b u_T - tau_c,b`` and which limits are active,
computed when they are read.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from usm_dyn.errors import ParameterError, UsmError, summarize
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.parameters import positive_number

#: Largest bound on cond(B_b B_b^T) for which the pseudo-inverse is taken
#: from the normal equations (:meth:`ThrustAllocation.allocate`).
_GRAM_COND_MAX = 1e6

#: DAQP's exit flags below 1 (its documentation, ``daqp.h``).
_DAQP_FLAGS = {
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "non-convex problem",
    -6: "initial working set overdetermined",
}

#: The allocation methods (``--allocation``).
ALLOCATION_METHODS = ("pinv", "qp")


@dataclass(frozen=True, eq=False)
class Allocation:
    """One allocation: the commands, and the records derived from them.

    The records (``cond``, ``achieved``, ``slack``, ``active``) are computed
    on first access, so a closed loop pays for them only at the samples it
    records, not at every right-hand-side evaluation of its integrator.

    Attributes:
        u_T: Thruster commands [N] (m,).
        u_J: Joint torque commands [N m] (n,).
        tau_c: Commanded ``[tau_c,b; u_J]`` of (4.3) [N, N m] (nv,).
        B: ``B(q)`` the allocation was made for (nv, m).
        actuators: The limits it was made within (None: none).
    """

    u_T: np.ndarray
    u_J: np.ndarray
    tau_c: np.ndarray
    B: np.ndarray
    actuators: object = None

    @property
    def _limited(self) -> bool:
        return self.actuators is not None and self.actuators.limited

    @cached_property
    def cond(self) -> float:
        """Condition number of ``B_b`` (inf where it is rank deficient)."""
        sv = np.linalg.svd(self.B[:6], compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    @cached_property
    def achieved(self) -> np.ndarray:
        """``B u_T + [0; u_J]`` with the commands clipped to the actuators'
        limits: what the actuators can deliver [N, N m] (nv,)."""
        u_T, u_J = self.actuators.clip(self.u_T, self.u_J) if self._limited else (self.u_T, self.u_J)
        return achieved_force(self.B, u_T, u_J)

    @cached_property
    def slack(self) -> np.ndarray:
        """``B_b u_T - tau_c,b`` with the clipped thrusts: the base wrench not met [N, N m] (6,)."""
        return self.achieved[:6] - self.tau_c[:6]

    @cached_property
    def active(self) -> np.ndarray:
        """Per actuator (m, then n): whether its command sits at or beyond a limit."""
        if self._limited:
            return self.actuators.saturated(self.u_T, self.u_J)
        return np.zeros(self.u_T.size + self.u_J.size, dtype=bool)


def achieved_force(B: np.ndarray, u_T: np.ndarray, u_J: np.ndarray) -> np.ndarray:
    """``B u_T + [0; u_J]``, the generalized force of thrusts and torques [N, N m]."""
    out = B @ u_T
    out[6:] += u_J
    return out


@dataclass(frozen=True)
class ThrustAllocation:
    """How the desired wrench is shared among the thrusters and the joints (thesis (4.3), spec §9).

    Attributes:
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
            actuators: The robot's :class:`~usm_dyn.plant.actuators.Actuators`
                (their limits); None: none.
        """
        B_b, B_J = B[:6], B[6:]
        tau_b = tau[:6]
        u_T = self._pinv(B_b, tau_b)
        limited = actuators is not None and actuators.limited
        if (
            self.method == "qp"
            and limited
            and ((u_T < actuators.thrust_min).any() or (u_T > actuators.thrust_max).any())
        ):
            u_T = self._qp(B_b, tau_b, actuators)
        u_J = tau[6:] - B_J @ u_T
        if self.method == "qp" and limited:
            u_J = actuators.torque_target(u_J)
        return Allocation(u_T, u_J, np.concatenate([tau_b, u_J]), B, actuators)

    def _pinv(self, B_b: np.ndarray, tau_b: np.ndarray) -> np.ndarray:
        """``B_b^+ tau_b``: through the 6 x 6 normal equations where ``B_b``
        is well conditioned (the robot's usual case, and several times
        cheaper than an SVD), else by the SVD with tolerance ``rcond``."""
        if B_b.shape[1] >= 6:
            G = B_b @ B_b.T
            try:
                G_inv = np.linalg.inv(G)
            except np.linalg.LinAlgError:
                G_inv = None
            # |G|_F |G^-1|_F bounds cond(G) = cond(B_b)^2 from above: below
            # 1e6 the normal equations lose at most about 1e-10 relative, so
            # they agree with the SVD; a worse conditioned B_b takes the SVD.
            if G_inv is not None and np.linalg.norm(G) * np.linalg.norm(G_inv) < _GRAM_COND_MAX:
                return B_b.T @ (G_inv @ tau_b)
        U, sv, Vt = np.linalg.svd(B_b, full_matrices=False)
        keep = sv > self.rcond * sv[0]
        return Vt[keep].T @ ((U[:, keep].T @ tau_b) / sv[keep])

    def _qp(self, B_b: np.ndarray, tau_b: np.ndarray, actuators) -> np.ndarray:
        """The QP of spec §9 with the slack eliminated (``s = B_b u - tau_b``):
        ``min 1/2 u^T 2 (I + q_s B_b^T B_b) u - 2 q_s tau_b^T B_b u`` on the thrust limits."""
        import daqp  # imported where used: the default allocation needs no QP solver

        if not np.all(np.isfinite(tau_b)) or not np.all(np.isfinite(B_b)):
            raise UsmError(
                f"thrust allocation (qp): the commanded base wrench tau_c,b = {summarize(tau_b)} [N, N m] or B_b is "
                "not finite: the controller upstream diverged"
            )
        q_s = self.slack_weight
        eye, no_rows, sense = actuators.qp_constants
        H, f = qp_data(B_b, tau_b, q_s, eye)
        u, _, flag, _ = daqp.solve(H, f, no_rows, actuators.thrust_max, actuators.thrust_min, sense)
        if flag < 1:
            # With the slack eliminated the QP is feasible and strictly convex: a failure is numerical.
            raise UsmError(
                f"thrust allocation (qp): DAQP stopped with exit flag {flag} ({_DAQP_FLAGS.get(flag, 'unknown')}) "
                f"for tau_c,b = {summarize(tau_b)} [N, N m], cond(B_b) = {np.linalg.cond(B_b):.3g}, "
                f"q_s = {q_s:g}"
            )
        # DAQP meets the bounds to its tolerance (about 1e-9); the actuators see them exactly.
        return np.clip(u, actuators.thrust_min, actuators.thrust_max)


def qp_data(B_b, tau_b, q_s, eye):
    """``(H, f)`` of spec §9's QP with the slack eliminated (``s = B_b u - tau_b``):
    ``min 1/2 u^T H u + f^T u``, ``H = 2 (I + q_s B_b^T B_b)``, ``f = -2 q_s B_b^T tau_b``,
    for numpy or casadi (``eye``: the m x m identity of either)."""
    return 2.0 * (eye + q_s * (B_b.T @ B_b)), -2.0 * q_s * (B_b.T @ tau_b)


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

"""Adaptive inverse dynamics control (AIDC), thesis (4.10)-(4.11).

``tau = K_D s' + M zeta_r_dot + C zeta_r + g + phi(q, zeta, zeta_r) theta_hat``
with ``theta_hat_dot = K_theta^-1 phi^T s``: M, C and g are known, the drag
coefficients ``theta = [C_d1, C_d4, C_dC, C_dL]`` are estimated through the
regressor of thesis (4.18)-(4.21). Lyapunov function (4.22) is
:func:`lyapunov`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.base import ControlContext
from usm_dyn.controllers.gains import positive_definite
from usm_dyn.controllers.inverse_dynamics import InverseDynamicsBase, InverseDynamicsGains
from usm_dyn.errors import ParameterError


@dataclass(frozen=True, eq=False)
class AIDCGains(InverseDynamicsGains):
    """Gains of thesis (4.90); K_D, K_P, Lambda as :class:`InverseDynamicsGains`.

    Attributes:
        K_theta: 4x4 positive definite adaptation weight of (4.11) (the
            update is ``K_theta^-1 phi^T s``). Thesis (4.90):
            ``1e-3 diag(1, 0.01, 0.1, 100)``.
        theta_hat0: Initial estimate ``[C_d1, C_d4, C_dC, C_dL]``; spec §5: zeros.
    """

    K_theta: np.ndarray = None
    theta_hat0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.K_theta is None:
            raise ParameterError("K_theta: required (4x4 positive definite)")
        object.__setattr__(self, "K_theta", positive_definite("K_theta", self.K_theta, 4))
        th = np.asarray(self.theta_hat0, dtype=float).reshape(-1)
        if th.size != 4 or not np.all(np.isfinite(th)):
            raise ParameterError(
                f"theta_hat0: expected 4 finite values [C_d1, C_d4, C_dC, C_dL], got {self.theta_hat0!r}"
            )
        object.__setattr__(self, "theta_hat0", tuple(th.tolist()))

    @classmethod
    def thesis(cls, n_joints: int, theta_hat0=(0.0, 0.0, 0.0, 0.0)) -> "AIDCGains":
        base = InverseDynamicsGains.thesis(n_joints)
        return cls(
            K_D=base.K_D, K_P=base.K_P, Lambda=base.Lambda,
            K_theta=1e-3 * np.diag([1.0, 0.01, 0.1, 100.0]), theta_hat0=theta_hat0,
        )


class AIDC(InverseDynamicsBase):
    """Adaptive inverse dynamics control, thesis (4.10)-(4.11)."""

    name = "aidc"
    label = "Adaptive inverse dynamics (AIDC)"

    def __init__(self, usm, gains: AIDCGains):
        super().__init__(usm, gains)
        self._K_theta_inv = np.linalg.inv(gains.K_theta)

    def initial_state(self) -> np.ndarray:
        return np.array(self.gains.theta_hat0)

    def damping_term(self, ctx: ControlContext, zeta_r, s, theta_hat):
        phi = self.usm.drag_regressor(ctx.x, zeta_r)
        D_hat = phi @ theta_hat
        signals = {"theta_hat": theta_hat.copy(), "D_hat": D_hat}
        return D_hat, self._K_theta_inv @ (phi.T @ s), signals


def lyapunov(usm, gains: AIDCGains, x, s, y_tilde, theta_hat, theta) -> float:
    """Lyapunov function (4.22) at one sample of a run:
    ``1/2 s^T M s + 1/2 theta_t^T K_theta theta_t + 1/2 k_p |eta1_t|^2
    + k_o z_t^T z_t + 1/2 q_t^T K_q q_t``, with ``z_t^T z_t = (1 - eta_t)^2 + |eps_t|^2``,
    ``|eta1_t| = |y_tilde[:3]|`` (a rotation keeps the norm) and ``eta_t >= 0``.

    Along an AIDC closed loop its derivative is (4.32), <= 0.
    """
    th = np.asarray(theta) - np.asarray(theta_hat)
    k_p, k_o = gains.K_P[0, 0], gains.K_P[3, 3]
    pos, eps, q_t = y_tilde[:3], y_tilde[3:6], y_tilde[6:]
    eta_t = np.sqrt(max(0.0, 1.0 - eps @ eps))
    return float(
        0.5 * s @ usm.mass_matrix(x) @ s
        + 0.5 * th @ gains.K_theta @ th
        + 0.5 * k_p * pos @ pos
        + k_o * ((1.0 - eta_t) ** 2 + eps @ eps)
        + 0.5 * q_t @ gains.K_P[6:, 6:] @ q_t
    )

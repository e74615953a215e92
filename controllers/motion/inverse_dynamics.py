"""Inverse dynamics control with the exact model, thesis (4.7).

``tau = K_D s' + M zeta_r_dot + C(q, zeta) zeta_r + D(q, zeta) zeta_r + g``
with ``s = zeta_tilde + Lambda y_tilde`` (4.12), ``s' = s + K_D^-1 K_P y_tilde``
(4.13) and ``zeta_r = zeta_d + Lambda y_tilde`` (4.14). The closed loop is
``M s_dot = -(K_D + C + D) s - K_P y_tilde``. The AIDC (:mod:`usm_dyn.controllers.motion.aidc`)
replaces the damping term by an estimate and shares the rest.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from usm_dyn.controllers.base import Controller, ControlOutput, SolverChoice
from usm_dyn.controllers.gains import check_size, positive_definite
from usm_dyn.ops import Ops


@dataclass(frozen=True, eq=False)
class InverseDynamicsGains:
    """Gains of thesis (4.7)/(4.10), each (6+n)x(6+n) positive definite.

    Attributes:
        K_D: Velocity-error gain [N s/m, N m s/rad]. Thesis (4.90): ``500 I``.
        K_P: Pose-error gain, ``blockdiag(k_p I3, k_o I3, K_q)`` (4.16).
            Thesis (4.90): ``blockdiag(I3, I3, 30 I_n)``.
        Lambda: ``blockdiag(lambda_p I3, lambda_o I3, Lambda_q)`` (4.15) [1/s].
            Thesis (4.90): ``40 I``.
    """

    K_D: np.ndarray
    K_P: np.ndarray
    Lambda: np.ndarray

    def __post_init__(self) -> None:
        for name in ("K_D", "K_P", "Lambda"):
            object.__setattr__(self, name, positive_definite(name, getattr(self, name)))

    def check_for(self, nv: int) -> None:
        for name in ("K_D", "K_P", "Lambda"):
            check_size(name, getattr(self, name), nv)

    @classmethod
    def thesis(cls, n_joints: int) -> "InverseDynamicsGains":
        """The gains of thesis (4.90) / spec §5."""
        nv = 6 + n_joints
        return cls(K_D=500.0 * np.eye(nv), K_P=block_diag(np.eye(6), 30.0 * np.eye(n_joints)), Lambda=40.0 * np.eye(nv))


def reference_velocity(errors, Lambda):
    """``(s, zeta_r, zeta_r_dot)`` of thesis (4.12)-(4.14) from tracking errors."""
    s = errors.zeta_tilde + Lambda @ errors.y_tilde
    zeta_r = errors.zeta_d_star + Lambda @ errors.y_tilde
    zeta_r_dot = errors.zeta_d_star_dot + Lambda @ errors.y_tilde_dot
    return s, zeta_r, zeta_r_dot


def control_law(K_D, K_P, Lambda, errors, model_terms, damping_term):
    """Thesis (4.7)/(4.10) for numpy arrays or casadi expressions.

    Args:
        K_D, K_P, Lambda: Gains, (nv, nv).
        errors: :class:`~usm_dyn.controllers.loop.tracking.TrackingErrors`.
        model_terms: ``(zeta_r, zeta_r_dot) -> M zeta_r_dot + C zeta_r + g``.
        damping_term: ``(zeta_r, s) -> (D_hat zeta_r, extra)``.

    Returns:
        ``(tau, s, zeta_r, extra)``.
    """
    s, zeta_r, zeta_r_dot = reference_velocity(errors, Lambda)
    D_hat, extra = damping_term(zeta_r, s)
    tau = K_D @ s + K_P @ errors.y_tilde + model_terms(zeta_r, zeta_r_dot) + D_hat
    return tau, s, zeta_r, extra


class InverseDynamicsBase(Controller):
    """Shared law of thesis (4.7) and (4.10); subclasses supply the damping term."""

    def law_parameters(self) -> dict[str, np.ndarray]:
        g = self.gains
        return {"K_D": g.K_D, "K_P": g.K_P, "Lambda": g.Lambda}

    @abstractmethod
    def damping_term(self, model, x, zeta_r, s, xc, p: dict, ops: Ops):
        """``(D_hat zeta_r, xc_dot, signals)``, for numpy or casadi (see :meth:`law`)."""

    def model_terms(self, model, x, zeta_r, zeta_r_dot, p: dict, ops: Ops):
        """The known part ``M zeta_r_dot + C zeta_r + g`` [N, N m] (the model's inverse dynamics)."""
        return model.inverse_dynamics(x, zeta_r, zeta_r_dot)

    def law(self, model, x, errors, xc, p, ops):
        tau, s, zeta_r, (xc_dot, signals) = control_law(
            p["K_D"],
            p["K_P"],
            p["Lambda"],
            errors,
            lambda zr, zrd: self.model_terms(model, x, zr, zrd, p, ops),
            lambda zr, s_: _split(self.damping_term(model, x, zr, s_, xc, p, ops)),
        )
        return ControlOutput(tau=tau, xc_dot=xc_dot, s=s, signals={"zeta_r": zeta_r, **signals})


def _split(out):
    D_hat, xc_dot, signals = out
    return D_hat, (xc_dot, signals)


class InverseDynamics(InverseDynamicsBase):
    """Inverse dynamics with the exact model, thesis (4.7): the baseline."""

    name = "id"
    label = "Inverse dynamics (exact model)"
    generated = True
    #: Stiff (K_D = 500 against the smallest inertia): BDF, as the thesis's ode15s.
    solver = SolverChoice("BDF", 1e-6, 1e-8, atol_velocity=1e-6, compiled_method="CVODES")

    @classmethod
    def with_thesis_gains(cls, usm):
        return cls(usm, InverseDynamicsGains.thesis(usm.n_joints))

    def damping_term(self, model, x, zeta_r, s, xc, p, ops):
        return model.damping(x, zeta_r), ops.empty(), {}

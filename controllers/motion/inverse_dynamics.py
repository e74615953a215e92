"""Inverse dynamics control with the exact model, thesis (4.7).

``tau = K_D s' + M zeta_r_dot + C(q, zeta) zeta_r + D(q, zeta) zeta_r + g``
with ``s = zeta_tilde + Lambda y_tilde`` (4.12), ``s' = s + K_D^-1 K_P y_tilde``
(4.13) and ``zeta_r = zeta_d + Lambda y_tilde`` (4.14). The closed loop is
``M s_dot = -(K_D + C + D) s - K_P y_tilde``.

The derivative gain may scale with the model's inertia (spec §11):
``K_D(q) = K_D + k_s M(q)``, which gives every mode of ``s`` the rate ``k_s``
however the inertia spans its decades. The law evaluates ``k_s M s`` through
the model's own inverse dynamics (its acceleration ``zeta_r_dot + k_s s``), so
no mass matrix is formed. The Lyapunov argument of thesis (4.22) holds as it
stands: ``K_D`` enters ``V_dot`` only as ``-s^T K_D(q) s``, and ``M(q)`` is
positive definite at every ``q``, so ``V_dot <= -s^T (K_D + k_s M(q)) s - ...``
stays negative semidefinite (``V`` itself does not contain ``K_D``). The AIDC (:mod:`usm_dyn.controllers.motion.aidc`)
replaces the damping term by an estimate and shares the rest.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from usm_dyn.controllers.base import Controller, ControlOutput, SolverChoice
from usm_dyn.controllers.gain_sets import POSE_RATIO, LoopTiming, crossover_rate
from usm_dyn.controllers.gains import check_size, positive_definite
from usm_dyn.ops import Ops
from usm_dyn.plant.parameters import positive_number


@dataclass(frozen=True, eq=False)
class InverseDynamicsGains:
    """Gains of thesis (4.7)/(4.10), each (6+n)x(6+n) positive definite.

    Attributes:
        K_D: Velocity-error gain [N s/m, N m s/rad]. Thesis (4.90): ``500 I``.
            With ``k_s > 0`` it may be positive semidefinite (zero: all of the
            derivative gain scales with the inertia).
        K_P: Pose-error gain, ``blockdiag(k_p I3, k_o I3, K_q)`` (4.16), positive
            semidefinite. Thesis (4.90): ``blockdiag(I3, I3, 30 I_n)``.
        Lambda: ``blockdiag(lambda_p I3, lambda_o I3, Lambda_q)`` (4.15) [1/s].
            Thesis (4.90): ``40 I``.
        k_s: The inertia-scaled derivative gain [1/s]: ``K_D(q) = K_D + k_s M(q)``
            (spec §11, the module docstring). Thesis: 0.
    """

    K_D: np.ndarray
    K_P: np.ndarray
    Lambda: np.ndarray
    k_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_s", positive_number("k_s [1/s]", self.k_s, allow_zero=True))
        object.__setattr__(self, "Lambda", positive_definite("Lambda", self.Lambda))
        # V of (4.22) needs K_P >= 0 only; K_D may be zero where k_s M(q) carries the damping
        object.__setattr__(self, "K_P", positive_definite("K_P", self.K_P, semidefinite=True))
        object.__setattr__(self, "K_D", positive_definite("K_D", self.K_D, semidefinite=self.k_s > 0))

    def check_for(self, nv: int) -> None:
        """Raise :class:`~usm_dyn.errors.ParameterError` unless every matrix gain is ``nv x nv``."""
        for name in ("K_D", "K_P", "Lambda"):
            check_size(name, getattr(self, name), nv)

    @classmethod
    def thesis(cls, n_joints: int) -> "InverseDynamicsGains":
        """The gains of thesis (4.90) / spec §5."""
        nv = 6 + n_joints
        return cls(K_D=500.0 * np.eye(nv), K_P=block_diag(np.eye(6), 30.0 * np.eye(n_joints)), Lambda=40.0 * np.eye(nv))

    @classmethod
    def realistic(cls, n_joints: int, timing: LoopTiming) -> "InverseDynamicsGains":
        """The rule of :mod:`usm_dyn.controllers.gain_sets` for ``timing``: ``K_D = 0``,
        ``k_s`` the crossover, ``Lambda = k_s / POSE_RATIO I``, ``K_P = 0`` (the
        thesis's set where nothing bounds the gains)."""
        k = crossover_rate(timing)
        if k is None:
            return cls.thesis(n_joints)
        nv = 6 + n_joints
        zero = np.zeros((nv, nv))
        return cls(K_D=zero, K_P=zero, Lambda=k / POSE_RATIO * np.eye(nv), k_s=k)


def reference_velocity(errors, Lambda):
    """``(s, zeta_r, zeta_r_dot)`` of thesis (4.12)-(4.14) from tracking errors."""
    s = errors.zeta_tilde + Lambda @ errors.y_tilde
    zeta_r = errors.zeta_d_star + Lambda @ errors.y_tilde
    zeta_r_dot = errors.zeta_d_star_dot + Lambda @ errors.y_tilde_dot
    return s, zeta_r, zeta_r_dot


def control_law(K_D, K_P, Lambda, k_s, errors, model_terms, damping_term):
    """Thesis (4.7)/(4.10) for numpy arrays or casadi expressions, with
    ``K_D(q) = K_D + k_s M(q)`` (the module docstring).

    Args:
        K_D, K_P, Lambda: Gains, (nv, nv).
        k_s: The inertia-scaled derivative gain [1/s].
        errors: :class:`~usm_dyn.controllers.loop.tracking.TrackingErrors`.
        model_terms: ``(zeta_r, zeta_r_dot) -> M zeta_r_dot + C zeta_r + g``.
        damping_term: ``(zeta_r, s) -> (D_hat zeta_r, extra)``.

    Returns:
        ``(tau, s, zeta_r, extra)``.
    """
    s, zeta_r, zeta_r_dot = reference_velocity(errors, Lambda)
    D_hat, extra = damping_term(zeta_r, s)
    # M (zeta_r_dot + k_s s) = M zeta_r_dot + k_s M s: the inertia-scaled gain without forming M
    tau = K_D @ s + K_P @ errors.y_tilde + model_terms(zeta_r, zeta_r_dot + k_s * s) + D_hat
    return tau, s, zeta_r, extra


class InverseDynamicsBase(Controller):
    """Shared law of thesis (4.7) and (4.10); subclasses supply the damping term."""

    def law_parameters(self) -> dict[str, np.ndarray]:
        g = self.gains
        return {"K_D": g.K_D, "K_P": g.K_P, "Lambda": g.Lambda, "k_s": np.array(g.k_s)}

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
            p["k_s"],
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

    @classmethod
    def realistic_gains(cls, usm, timing):
        return InverseDynamicsGains.realistic(usm.n_joints, timing)

    def damping_term(self, model, x, zeta_r, s, xc, p, ops):
        return model.damping(x, zeta_r), ops.empty(), {}

"""Impedance control of the end-effector, thesis (5.2)-(5.4) (Cataldi and Antonelli 2015).

``eta_ee_d = K_S eta_tilde + K_D v_tilde + K_I int eta_tilde dt``  (5.2)

with the errors against the desired pose ``eta*_ee_d`` (the filtered
reference in thesis 5.5.1, the force controller's output in 5.5.2)::

    eta_tilde = [eta*_1 - eta_1,ee;  eps_tilde]                 (5.3)
    v_tilde   = [eta*_1_dot - eta_1,ee_dot;  omega_d - omega_ee]  (5.4)

``eps_tilde`` is the vector part of the quaternion error of (4.5) as the
thesis prints it, ``p_d (x) p^-1``: the error in the inertial frame, which is
the frame of ``omega_ee`` in (5.4) (``p`` is the end-effector's quaternion,
``p_d`` that of the Euler angles of ``eta*_2``; its sign is chosen so that
the scalar part is >= 0, the short way round). ``omega_d = J_k,o(eta*_2)
eta*_2_dot`` (thesis 2.9). The output reaches the inner loop through the
command filter of :mod:`usm_dyn.controllers.interaction.outer_loop`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.gain_sets import IMPEDANCE_RATIO, LoopTiming, crossover_rate
from usm_dyn.controllers.gains import positive_definite
from usm_dyn.controllers.interaction.outer_loop import FilteredPose, InteractionFeedback, OuterLoop
from usm_dyn.ops import NUMPY, Ops, euler_rate_matrix, rotation_error_vector, rotation_xyz
from usm_dyn.plant.contact import EndEffectorMotion


@dataclass(frozen=True, eq=False)
class ImpedanceGains:
    """Gains of (5.2), each 6x6 positive definite (a vector means a diagonal).

    Attributes:
        K_S: Stiffness [-]. Thesis (5.7): ``diag(30, 30, 30, 6, 6, 6)``.
        K_D: Damping [s]. Thesis (5.7): ``diag(1, 1, 1, 0.2, 0.2, 0.2)``.
        K_I: Integral gain [1/s]. Thesis (5.7): ``diag(4, 4, 4, 3, 3, 3)``.
    """

    K_S: np.ndarray = (30.0, 30.0, 30.0, 6.0, 6.0, 6.0)
    K_D: np.ndarray = (1.0, 1.0, 1.0, 0.2, 0.2, 0.2)
    K_I: np.ndarray = (4.0, 4.0, 4.0, 3.0, 3.0, 3.0)

    def __post_init__(self) -> None:
        for name in ("K_S", "K_D", "K_I"):
            object.__setattr__(self, name, positive_definite(name, getattr(self, name), 6))

    @classmethod
    def realistic(cls, timing: LoopTiming) -> "ImpedanceGains":
        """The ``realistic`` set for ``timing`` (:mod:`usm_dyn.controllers.gain_sets`, interaction):
        ``K_I = IMPEDANCE_RATIO k_s I`` [1/s], ``K_S = K_I / k_s``, ``K_D = K_I / k_s^2`` [s], with
        ``k_s`` the inner loop's :func:`~usm_dyn.controllers.gain_sets.crossover_rate`; (5.7)
        where nothing bounds the gains."""
        k_s = crossover_rate(timing)
        if k_s is None:
            return cls()
        k_i = IMPEDANCE_RATIO * k_s
        return cls(K_S=(k_i / k_s,) * 6, K_D=(k_i / k_s**2,) * 6, K_I=(k_i,) * 6)


def impedance_errors(eta_star, eta_star_dot, motion: EndEffectorMotion, ops: Ops = NUMPY):
    """``(eta_tilde, v_tilde)`` of (5.3)-(5.4) [m, -; m/s, rad/s], for numpy or casadi.

    ``eps_tilde`` is the vector part of ``p_d (x) p^-1``, the quaternion of
    ``R_d R_ee^T`` with its scalar part >= 0 (:func:`usm_dyn.ops.rotation_error_vector`).
    """
    R_d = rotation_xyz(eta_star[3:], ops)
    eps_tilde = rotation_error_vector(R_d @ motion.R_ee_to_world.T, ops)
    omega_d = euler_rate_matrix(eta_star[3:], ops) @ eta_star_dot[3:]
    eta_tilde = ops.concat([eta_star[:3] - motion.position, eps_tilde])
    v_tilde = ops.concat([eta_star_dot[:3] - motion.twist_world[:3], omega_d - motion.twist_world[3:]])
    return eta_tilde, v_tilde


class ImpedanceControl(OuterLoop):
    """Impedance control (5.2) on the filtered pose reference (thesis 5.5.1).

    Law state: ``int eta_tilde dt`` (6), started at ``K_I^-1 eta_ee(0)`` so that
    the output starts at the end-effector's pose.
    """

    name = "ic"
    label = "Impedance control (IC)"
    n_law_states = 6

    def __init__(self, gains: ImpedanceGains | None = None, command_filter=None, supervisor=None):
        super().__init__(command_filter, supervisor)
        self.gains = gains or ImpedanceGains()

    @classmethod
    def target(cls, p: dict, state, ref: FilteredPose, fb: InteractionFeedback, exo: dict, ops: Ops):
        """``(eta*, eta*_dot, state_dot, signals)``: the desired pose and its rate,
        and the rates of any states the target has (after the 6 of the integral)."""
        return ref.eta, ref.eta_dot, ops.empty(), {}

    def initial_law_state(self, eta_ee0):
        return np.linalg.solve(self.gains.K_I, eta_ee0)

    def law_parameters(self) -> dict:
        return {k: getattr(self.gains, k) for k in ("K_S", "K_D", "K_I")}

    def rebased_law_state(self, p, law_state, u, u_target):
        """The integral moved by ``K_I^-1 (u_target - u)``: (5.2) is linear in it."""
        out = np.array(law_state, dtype=float)
        out[:6] += np.linalg.solve(p["K_I"], np.asarray(u_target) - np.asarray(u))
        return out

    @classmethod
    def law_expression(cls, p, law_state, ref, fb, exo, ops):
        eta_star, eta_star_dot, target_dot, signals = cls.target(p, law_state[6:], ref, fb, exo, ops)
        eta_tilde, v_tilde = impedance_errors(eta_star, eta_star_dot, fb.motion, ops)
        u = p["K_S"] @ eta_tilde + p["K_D"] @ v_tilde + p["K_I"] @ law_state[:6]
        signals["eta_ee_d_star"] = eta_star
        return u, ops.concat([eta_tilde, target_dot]), signals

    def describe(self) -> dict:
        return {
            "name": self.name,
            "label": self.label,
            "impedance": {k: getattr(self.gains, k).tolist() for k in ("K_S", "K_D", "K_I")},
            "command_filter_bandwidth": self.command_filter.gains.bandwidth,
        }

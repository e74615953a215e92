"""Non-regressor-based adaptive control (NRAC), thesis (4.72)-(4.79).

``tau = sum_i K_i phi_i`` with ``phi = (zeta_d_dot, zeta, kappa, y_tilde_dot, y_tilde)``,
``K_i = theta_hat_i s phi_i^T / max(|s| |phi_i|, delta_i)`` (4.75, 4.79) and
``theta_hat_i_dot = f_i |s| |phi_i|`` (4.77), ``s = zeta_tilde + sigma y_tilde``
(4.76). No model term is used: only bounds are adapted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.base import Controller, ControlOutput, SolverChoice
from usm_dyn.controllers.gains import positive_vector
from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import positive_number


@dataclass(frozen=True)
class NRACGains:
    """Gains of thesis (4.92) and the thresholds spec §7 leaves to us.

    Attributes:
        sigma: sigma > 0 of (4.76) [1/s]. Thesis: 30.
        f: Adaptation rates f_1..f_5 > 0 of (4.77). Thesis: [100, 50, 50, 200, 100].
        kappa: Constant regressor phi_3 > 0 of (4.72). Thesis: 0.15.
        delta: Thresholds delta_1..delta_5 > 0 of (4.79), not printed in the
            thesis (spec §7). Our choice: 1e-3 each, small against the
            ``|s| |phi_i|`` of the transient (order 1e-1..1e1) so the
            regularisation only acts near convergence.
        theta_hat0: Initial estimates (5,) >= 0. Spec §5: zeros, or [1, 2, 50, 2, 2].
    """

    sigma: float = 30.0
    f: tuple[float, ...] = (100.0, 50.0, 50.0, 200.0, 100.0)
    kappa: float = 0.15
    delta: tuple[float, ...] = (1e-3,) * 5
    theta_hat0: tuple[float, ...] = (0.0,) * 5

    def __post_init__(self) -> None:
        positive_number("sigma", self.sigma)
        positive_number("kappa", self.kappa)
        object.__setattr__(self, "f", tuple(positive_vector("f", self.f, 5).tolist()))
        object.__setattr__(self, "delta", tuple(positive_vector("delta", self.delta, 5).tolist()))
        try:
            th = positive_vector("theta_hat0", self.theta_hat0, 5, allow_zero=True)
        except ParameterError:
            raise ParameterError(f"theta_hat0: expected 5 values >= 0, got {self.theta_hat0!r}") from None
        object.__setattr__(self, "theta_hat0", tuple(th.tolist()))

    def check_for(self, nv: int) -> None:
        """The NRAC's gains do not depend on the robot's size."""


class NRAC(Controller):
    """Non-regressor-based adaptive controller, thesis (4.72)-(4.79)."""

    name = "nrac"
    label = "Non-regressor-based adaptive (NRAC)"
    generated = True
    #: Smooth thanks to the thresholds of (4.79), but its gains grow large: BDF
    #: (an explicit 5 ms step goes unstable near t = 17 s).
    solver = SolverChoice("BDF", 1e-4, 1e-6, compiled_method="CVODES")

    @classmethod
    def with_thesis_gains(cls, usm):
        return cls(usm, NRACGains())

    def initial_state(self) -> np.ndarray:
        return np.array(self.gains.theta_hat0)

    def law_parameters(self) -> dict[str, np.ndarray]:
        g = self.gains
        return {"sigma": g.sigma, "kappa": g.kappa, "f": np.array(g.f), "delta": np.array(g.delta)}

    def law(self, model, x, errors, theta_hat, p, ops):
        e = errors
        s = e.zeta_tilde + p["sigma"] * e.y_tilde
        phis = (e.zeta_d_star_dot, x[self.usm.layout.zeta], ops.concat([p["kappa"]]), e.y_tilde_dot, e.y_tilde)
        s_norm = ops.norm(s)
        tau, rates = 0.0 * s, []
        for i, phi in enumerate(phis):
            phi_norm = ops.norm(phi)
            # K_i phi_i = theta_i s (phi_i . phi_i) / max(|s||phi_i|, delta_i)   (4.79)
            tau = tau + theta_hat[i] * s * ops.dot(phi, phi) / ops.fmax(s_norm * phi_norm, p["delta"][i])
            rates.append(p["f"][i] * s_norm * phi_norm)
        return ControlOutput(tau=tau, xc_dot=ops.concat(rates), s=s, signals={"theta_hat": theta_hat})

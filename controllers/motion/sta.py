"""Super-twisting algorithm with adaptive gains (STA), thesis (4.33)-(4.44).

Sliding surface ``s = y_tilde + lambda zeta_tilde`` (4.33). Per component::

    u_ST,i = -alpha_i |s_i|^(1/2) sgn(s_i) + v_i,   v_i_dot = -beta_i / 2 sgn(s_i)   (4.39)
    alpha_i_dot = omega sqrt(gamma / 2) if |s_i| > alpha_m else 0                  (4.41)
    beta_i = 2 epsilon alpha_i + lambda + 4 epsilon^2                               (4.40)

(``lambda`` in ``beta`` is spec §7's reading, ``beta0`` of the gains: the
``realistic`` set gives it its own value.)

and ``tau = M (zeta_d_dot + lambda^-1 (y_tilde_dot - u_ST)) + C zeta + g``
(4.44): the damping is left to the super-twisting terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.base import Controller, ControlOutput, SolverChoice
from usm_dyn.controllers.gain_sets import LoopTiming, crossover_rate
from usm_dyn.plant.parameters import positive_number

#: ``k_s lambda`` of the realistic set: the sliding surface's time constant ``lambda`` is this many
#: times the inverse-dynamics family's crossover ``1 / k_s`` (:meth:`STAGains.realistic`) [-].
STA_SURFACE_RATIO = 10.0


@dataclass(frozen=True)
class STAGains:
    """Gains of thesis (4.91) and the choices spec §7 leaves to us.

    Attributes:
        lambda_: lambda > 0 of the surface (4.33) and of beta (4.40) [s]
            (spec §7: one value for both). Thesis: 15.
        gamma: gamma_1 > 0 of (4.40) [-]. Thesis: 1.
        omega: omega_1 > 0 of (4.40) [1/s]. Thesis: 0.5.
        epsilon: epsilon > 0 of (4.40) [-]. Thesis: 1, kept although (4.68)
            would give 0.5 for equal omegas and gammas (spec §7).
        alpha_m: Boundary of (4.41): alpha grows only while ``|s_i| > alpha_m``. Thesis: 0.02.
        alpha0: alpha_i(0), not printed in the thesis (spec §7). Our choice:
            1.0, so that beta(0) = 2 + 15 + 4 = 21 already dominates the
            disturbance when the reference starts (chosen by simulation,
            recorded in docs/thesis-motion.md).
        beta0: The constant term of beta (4.40). None (the ``thesis`` set):
            ``lambda``, as spec §7 reads the thesis. The ``realistic`` set
            gives it its own value (:meth:`realistic`): with ``beta >= lambda``
            the sign integral alone chatters by more than ``M`` times one
            unit of acceleration behind a thruster's lag.
    """

    lambda_: float = 15.0
    gamma: float = 1.0
    omega: float = 0.5
    epsilon: float = 1.0
    alpha_m: float = 0.02
    alpha0: float = 1.0
    beta0: float | None = None

    def __post_init__(self) -> None:
        for name in ("lambda_", "gamma", "omega", "epsilon", "alpha_m"):
            positive_number(name, getattr(self, name))
        positive_number("alpha0", self.alpha0, allow_zero=True)
        if self.beta0 is not None:
            positive_number("beta0", self.beta0, allow_zero=True)

    def check_for(self, nv: int) -> None:
        """Scalar gains fit any robot."""

    @classmethod
    def realistic(cls, timing: LoopTiming) -> "STAGains":
        """The set for a lagged, sampled loop with delay (spec §11; ``docs/embedded-rate.md``).

        Behind a lag ``tau`` the relay terms cycle: the sign integral ``v`` acts with ``beta / 2``
        on ``s_dot``, so the commanded acceleration ``u_ST / lambda`` chatters by about
        ``beta tau / lambda``. Hence:

        - ``beta0 = 0`` and ``epsilon = 0.2``: ``beta`` (4.40) keeps only ``2 eps alpha + 4 eps^2``
          (0.36 at ``alpha = 0.5``, against the thesis's ``>= 19``), which still meets
          (4.40)'s form with a positive constant;
        - ``lambda = STA_SURFACE_RATIO / k_s`` with ``k_s`` the family's crossover
          (:func:`~usm_dyn.controllers.gain_sets.crossover_rate`): the surface's own rate
          ``1 / lambda`` a tenth of the rate the lag and the dead time allow;
        - ``alpha0 = 0.5``, ``omega = 0.05 /s`` (alpha grows a tenth as fast as the thesis's),
          ``alpha_m = 0.1`` (the band the cycle stays within, so that alpha stops growing).

        Measured on thesis-motion (``t200`` + ``qp``, one sample of delay, with ``--reference-limit``;
        without it the step saturates the thrusters and alpha winds the cycle up): within 1 cm
        and 0.01 rad after 60 s at 100 Hz and 1 kHz for ratios 9 to 11, not at 8 or 12 (1 kHz);
        ``docs/embedded-rate.md`` has the runs. Where nothing bounds the gains, the thesis's set.
        """
        k = crossover_rate(timing)
        if k is None:
            return cls()
        return cls(lambda_=STA_SURFACE_RATIO / k, epsilon=0.2, alpha0=0.5, omega=0.05, alpha_m=0.1, beta0=0.0)

    @property
    def alpha_rate(self) -> float:
        """``omega sqrt(gamma / 2)`` [1/s]."""
        return self.omega * np.sqrt(self.gamma / 2)


class STA(Controller):
    """Super-twisting algorithm with adaptive gains, thesis (4.39)-(4.44)."""

    name = "sta"
    label = "Adaptive super-twisting (STA)"
    generated = True
    #: A switching law (sgn): an adaptive step collapses at the sliding surface
    #: (about 6e5 evaluations per simulated second with RK45), so a fixed step.
    #: Its tracking error is the step's (it falls as h^2: 4.0e-5 m at 5 ms,
    #: 1.6e-6 m at 1 ms, 1.6e-8 m at 0.1 ms); 1 ms keeps every summary metric
    #: within 1 % (errors within 2e-6 m, rad) of a 0.1 ms run
    #: (``tests/experiments/test_tolerances.py``), where 5 ms left TV(u_T) 25 % high.
    solver = SolverChoice("RK23", 1e-4, 1e-6, fixed_step=1e-3)

    @classmethod
    def with_thesis_gains(cls, usm):
        return cls(usm, STAGains())

    @classmethod
    def realistic_gains(cls, usm, timing):
        return STAGains.realistic(timing)

    def initial_state(self) -> np.ndarray:
        nv = self.usm.nv
        return np.concatenate([np.zeros(nv), np.full(nv, self.gains.alpha0)])

    def law_parameters(self) -> dict[str, np.ndarray]:
        g = self.gains
        beta0 = g.lambda_ if g.beta0 is None else g.beta0
        return {
            "lambda": g.lambda_,
            "beta0": beta0,
            "epsilon": g.epsilon,
            "alpha_m": g.alpha_m,
            "alpha_rate": float(g.alpha_rate),
        }

    def law(self, model, x, errors, xc, p, ops):
        e, nv, lam, eps = errors, self.usm.nv, p["lambda"], p["epsilon"]
        v, alpha = xc[:nv], xc[nv:]
        s = e.y_tilde + lam * e.zeta_tilde
        sgn = ops.sign(s)
        beta = 2 * eps * alpha + p["beta0"] + 4 * eps * eps  # (4.40)
        u_st = -alpha * ops.sqrt(ops.abs(s)) * sgn + v
        alpha_dot = p["alpha_rate"] * (ops.abs(s) > p["alpha_m"])  # (4.41)
        # M a + C zeta + g (4.44): the inverse dynamics at zeta_r = zeta.
        tau = model.inverse_dynamics(x, x[self.usm.layout.zeta], e.zeta_d_star_dot + (e.y_tilde_dot - u_st) / lam)
        xc_dot = ops.concat([-0.5 * beta * sgn, alpha_dot])
        return ControlOutput(tau=tau, xc_dot=xc_dot, s=s, signals={"alpha": alpha, "beta": beta, "u_ST": u_st})

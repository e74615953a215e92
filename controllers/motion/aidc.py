"""Adaptive inverse dynamics control (AIDC), thesis (4.10)-(4.11).

``tau = K_D s' + M zeta_r_dot + C zeta_r + g + phi(q, zeta, zeta_r) theta_hat``
with ``theta_hat_dot = K_theta^-1 phi^T s``: M, C and g are known, the drag
coefficients ``theta = [C_d1, C_d4, C_dC, C_dL]`` are estimated through the
regressor of thesis (4.18)-(4.21). Lyapunov function (4.22) is
:func:`lyapunov`.

Optionally the update is projected onto a box of bounds
(:mod:`usm_dyn.controllers.projection`, spec §6): ``AIDCGains(projection=...)``.
The thesis's update is unprojected, the default.

Optionally, too, the controller models a gripped valve (:class:`ValveAdaptation`):
it knows the valve's inertia and adapts its viscosity as a fifth parameter.
Its model is then exact again on the valve, and (4.22) with that parameter is a
Lyapunov function of the valve task (``docs/thesis-valve.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.base import SolverChoice
from usm_dyn.controllers.gain_sets import adaptation_scale
from usm_dyn.controllers.gains import positive_definite
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamicsBase, InverseDynamicsGains
from usm_dyn.controllers.projection import ParameterBox, project_update
from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.parameters import positive_number

#: The box of spec §6 for thesis-valve: a slender cylinder's drag
#: coefficients stay in [0, 1.2] at this robot's Reynolds numbers.
DRAG_BOX = ParameterBox.uniform(0.0, 1.2, 4)


@dataclass(frozen=True, eq=False)
class AIDCGains(InverseDynamicsGains):
    """Gains of thesis (4.90); K_D, K_P, Lambda as :class:`InverseDynamicsGains`.

    Attributes:
        K_theta: 4x4 positive definite adaptation weight of (4.11) (the
            update is ``K_theta^-1 phi^T s``). Thesis (4.90):
            ``1e-3 diag(1, 0.01, 0.1, 100)``.
        theta_hat0: Initial estimate ``[C_d1, C_d4, C_dC, C_dL]``; spec §5: zeros.
        projection: Box the update (4.11) is projected onto (None: the
            thesis's unprojected update). It needs a diagonal ``K_theta``
            (see :mod:`usm_dyn.controllers.projection`) and must hold
            ``theta_hat0``. Spec §6: :data:`DRAG_BOX` in thesis-valve.
    """

    K_theta: np.ndarray = None
    theta_hat0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    projection: ParameterBox | None = None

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
        if self.projection is not None:
            if not isinstance(self.projection, ParameterBox):
                raise ParameterError(f"projection: expected a ParameterBox or None, got {self.projection!r}")
            if self.projection.size != 4:
                raise ParameterError(f"projection: expected a box of 4 drag coefficients, got {self.projection.size}")
            if np.any(self.K_theta != np.diag(np.diag(self.K_theta))):
                raise ParameterError("projection: the box projection needs a diagonal K_theta")
            self.projection.check("theta_hat0", th)

    @classmethod
    def thesis(
        cls, n_joints: int, theta_hat0=(0.0, 0.0, 0.0, 0.0), projection: ParameterBox | None = None
    ) -> "AIDCGains":
        """The gains of thesis (4.90) / spec §5, optionally with a projection."""
        base = InverseDynamicsGains.thesis(n_joints)
        return cls(
            K_D=base.K_D,
            K_P=base.K_P,
            Lambda=base.Lambda,
            k_s=base.k_s,
            K_theta=1e-3 * np.diag([1.0, 0.01, 0.1, 100.0]),
            theta_hat0=theta_hat0,
            projection=projection,
        )

    @classmethod
    def realistic(
        cls, n_joints: int, timing, theta_hat0=(0.0, 0.0, 0.0, 0.0), projection: ParameterBox | None = None
    ) -> "AIDCGains":
        """:meth:`InverseDynamicsGains.realistic` for ``timing``, and the thesis's ``K_theta``
        times :func:`~usm_dyn.controllers.gain_sets.adaptation_scale` (the thesis's set where
        nothing bounds the gains)."""
        base = InverseDynamicsGains.realistic(n_joints, timing)
        thesis = cls.thesis(n_joints, theta_hat0, projection)
        if base.k_s == 0:
            return thesis
        K_theta = thesis.K_theta * adaptation_scale(base.k_s)
        return dataclasses.replace(
            thesis, K_D=base.K_D, K_P=base.K_P, Lambda=base.Lambda, k_s=base.k_s, K_theta=K_theta
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lower, upper, width)`` of the projection; +-inf (and a width of 1) without one."""
        if self.projection is None:
            return ParameterBox.open_bounds(4)
        return np.array(self.projection.lower), np.array(self.projection.upper), self.projection.width


@dataclass(frozen=True)
class ValveAdaptation:
    """A gripped valve in AIDC's model (thesis (2.49)): ``h_v = J_v w_dot + k_mu w``.

    The inertia is known: ``J_w^T Lambda (J_w zeta_r_dot + J_w_dot zeta_r)``
    with ``Lambda = J_v a a^T`` joins ``M zeta_r_dot + C zeta_r`` (its
    ``M_dot - 2 C`` is skew, as the rigid body's). The viscosity is adapted:
    ``k_mu_hat`` multiplies the regressor column ``J_w^T [0; a a^T (J_w zeta_r)_omega]``
    and follows ``k_mu_hat_dot = K_k^-1 column^T s`` on ``[0, k_mu_max]``.

    Attributes:
        J_v: Valve inertia about its axis [kg m^2].
        axis: Valve axis in the inertial frame (normalised).
        K_k: Adaptation weight [(N m s/rad)^-2 J]: the update is ``K_k^-1 column^T s``.
        k_mu_hat0: Initial estimate [N m s/rad].
        k_mu_max: Upper bound of the estimate's box [N m s/rad] (lower 0).
    """

    J_v: float
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    K_k: float = 1e-6
    k_mu_hat0: float = 0.0
    k_mu_max: float = 1.0e4

    def __post_init__(self) -> None:
        object.__setattr__(self, "J_v", positive_number("valve adaptation J_v [kg m^2]", self.J_v, allow_zero=True))
        a = np.asarray(self.axis, dtype=float).reshape(-1)
        if a.size != 3 or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
            raise ParameterError(f"valve adaptation axis: expected a non-zero 3-vector, got {self.axis!r}")
        object.__setattr__(self, "axis", tuple((a / np.linalg.norm(a)).tolist()))
        object.__setattr__(self, "K_k", positive_number("valve adaptation K_k", self.K_k))
        object.__setattr__(self, "k_mu_max", positive_number("valve adaptation k_mu_max", self.k_mu_max))
        k0 = positive_number("valve adaptation k_mu_hat0", self.k_mu_hat0, allow_zero=True)
        if k0 > self.k_mu_max:
            raise ParameterError(f"valve adaptation k_mu_hat0: {k0:g} lies above k_mu_max {self.k_mu_max:g}")
        object.__setattr__(self, "k_mu_hat0", k0)

    @classmethod
    def of(cls, valve, **options) -> "ValveAdaptation":
        """For a :class:`~usm_dyn.plant.contact.ValveParameters` (its inertia and axis)."""
        return cls(J_v=valve.J_v, axis=valve.axis, **options)

    def load_inertia(self) -> np.ndarray:
        """``Lambda`` (6, 6): ``J_v a a^T`` on the angular block [kg m^2]."""
        out = np.zeros((6, 6))
        a = np.array(self.axis)
        out[3:, 3:] = self.J_v * np.outer(a, a)
        return out

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {
            "J_v": self.J_v,
            "axis": list(self.axis),
            "K_k": self.K_k,
            "k_mu_hat0": self.k_mu_hat0,
            "k_mu_max": self.k_mu_max,
        }


class AIDC(InverseDynamicsBase):
    """Adaptive inverse dynamics control, thesis (4.10)-(4.11).

    Args:
        usm: The model the controller knows.
        gains: :class:`AIDCGains`.
        valve: A gripped valve in the model, its viscosity adapted
            (:class:`ValveAdaptation`); default none, as the thesis.
    """

    name = "aidc"
    label = "Adaptive inverse dynamics (AIDC)"
    generated = True
    #: Stiff (K_D = 500 against the smallest inertia): BDF, as the thesis's ode15s.
    #: rtol 5e-7 keeps every summary metric within 1 % of a run at rtol 1e-10
    #: (at 1e-6, TV(u_T) over 20 s was 1.0006 % off; ``tests/experiments/test_tolerances.py``).
    solver = SolverChoice("BDF", 5e-7, 1e-8, atol_velocity=1e-6, compiled_method="CVODES")

    @classmethod
    def with_thesis_gains(cls, usm):
        return cls(usm, AIDCGains.thesis(usm.n_joints))

    @classmethod
    def realistic_gains(cls, usm, timing):
        return AIDCGains.realistic(usm.n_joints, timing)

    def __init__(self, usm, gains: AIDCGains, valve: ValveAdaptation | None = None):
        super().__init__(usm, gains)
        self.valve = valve

    def initial_state(self) -> np.ndarray:
        th = np.array(self.gains.theta_hat0)
        return th if self.valve is None else np.append(th, self.valve.k_mu_hat0)

    def law_parameters(self) -> dict[str, np.ndarray]:
        """The gains; ``K_theta_inv`` and the box ``theta_lower``, ``theta_upper``,
        ``theta_width`` (5 entries with a modelled valve, whose ``valve_load``
        and ``valve_axis`` join)."""
        K_inv, (lower, upper, width) = np.linalg.inv(self.gains.K_theta), self.gains.bounds()
        p = {**super().law_parameters()}
        if self.valve is not None:
            v = self.valve
            K_inv = np.diag(np.append(np.diag(K_inv), 1.0 / v.K_k))
            lower, upper = np.append(lower, 0.0), np.append(upper, v.k_mu_max)
            width = np.append(width, 1e-3 * v.k_mu_max)
            p.update(valve_load=v.load_inertia(), valve_axis=np.array(v.axis))
        return {**p, "K_theta_inv": K_inv, "theta_lower": lower, "theta_upper": upper, "theta_width": width}

    def state_box(self, p):
        return p["theta_lower"], p["theta_upper"]

    def model_terms(self, model, x, zeta_r, zeta_r_dot, p, ops):
        tau = super().model_terms(model, x, zeta_r, zeta_r_dot, p, ops)
        if "valve_load" not in p:
            return tau
        J, J_dot = model.ee_jacobian_world(x), model.ee_jacobian_world_derivative(x)
        return tau + J.T @ (p["valve_load"] @ (J @ zeta_r_dot + J_dot @ zeta_r))

    def regressor(self, x, zeta_r, model=None, p: dict | None = None, ops: Ops = NUMPY):
        """``phi`` (nv, 4) of (4.18)-(4.21), with the valve's column appended (nv, 5) when modelled."""
        model = self.usm if model is None else model
        p = self.parameters if p is None else p
        phi = model.drag_regressor(x, zeta_r)
        if "valve_axis" not in p:
            return phi
        J, a = model.ee_jacobian_world(x), p["valve_axis"]
        wrench = ops.concat([0.0 * a, a * ops.dot(a, J[3:, :] @ zeta_r)])
        return ops.columns(phi, J.T @ wrench)

    def damping_term(self, model, x, zeta_r, s, theta_hat, p, ops):
        phi = self.regressor(x, zeta_r, model, p, ops)
        D_hat = phi @ theta_hat
        signals = {"theta_hat": theta_hat[:4], "D_hat": phi[:, :4] @ theta_hat[:4]}
        if "valve_axis" in p:
            signals["k_mu_hat"] = theta_hat[4]
        return (
            D_hat,
            adaptation_law(
                theta_hat, phi, s, p["K_theta_inv"], p["theta_lower"], p["theta_upper"], p["theta_width"], ops
            ),
            signals,
        )

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        out = super().describe()
        out["valve_adaptation"] = None if self.valve is None else self.valve.describe()
        return out


def adaptation_law(theta_hat, phi, s, K_theta_inv, lower, upper, width, ops: Ops = NUMPY):
    """``theta_hat_dot`` of (4.11), projected onto ``[lower, upper]`` with the
    boundary layer ``width`` (``+-inf``: the unprojected update), for numpy
    arrays or (with casadi's ``ops``) casadi expressions."""
    return project_update(theta_hat, K_theta_inv @ (phi.T @ s), lower, upper, width, ops)


def lyapunov(
    usm,
    gains: AIDCGains,
    x,
    s,
    y_tilde,
    theta_hat,
    theta,
    valve: ValveAdaptation | None = None,
    k_mu_hat: float | None = None,
    k_mu: float | None = None,
) -> float:
    """Lyapunov function (4.22) at one sample of a run:
    ``1/2 s^T M s + 1/2 theta_t^T K_theta theta_t + 1/2 k_p |eta1_t|^2
    + k_o z_t^T z_t + 1/2 q_t^T K_q q_t``, with ``z_t^T z_t = (1 - eta_t)^2 + |eps_t|^2``,
    ``|eta1_t| = |y_tilde[:3]|`` (a rotation keeps the norm) and ``eta_t >= 0``.

    Along an AIDC closed loop its derivative is (4.32), <= 0. With a modelled
    valve (``valve``, its estimate ``k_mu_hat`` and true ``k_mu``), ``M``
    holds the valve's inertia and ``1/2 K_k (k_mu - k_mu_hat)^2`` joins.
    """
    extra = 0.0
    ee_inertia = None
    if valve is not None:
        if k_mu_hat is None or k_mu is None:
            raise ParameterError("lyapunov: a modelled valve needs k_mu_hat and the true k_mu")
        extra = 0.5 * valve.K_k * (k_mu - k_mu_hat) ** 2
        ee_inertia = valve.load_inertia()
    th = np.asarray(theta) - np.asarray(theta_hat)
    return float(
        0.5 * s @ usm.mass_matrix(x, ee_inertia) @ s
        + 0.5 * th @ gains.K_theta @ th
        + extra
        + pose_terms(gains, y_tilde)
    )


def pose_terms(gains: InverseDynamicsGains, y_tilde) -> float:
    """The pose part of (4.22): ``1/2 k_p |eta1_t|^2 + k_o z_t^T z_t + 1/2 q_t^T K_q q_t``
    with ``z_t^T z_t = (1 - eta_t)^2 + |eps_t|^2`` and ``eta_t >= 0``."""
    k_p, k_o = gains.K_P[0, 0], gains.K_P[3, 3]
    pos, eps, q_t = y_tilde[:3], y_tilde[3:6], y_tilde[6:]
    eta_t = np.sqrt(max(0.0, 1.0 - eps @ eps))
    return float(0.5 * k_p * pos @ pos + k_o * ((1.0 - eta_t) ** 2 + eps @ eps) + 0.5 * q_t @ gains.K_P[6:, 6:] @ q_t)

"""The complete AIDC: the Slotine-Li law (4.10)-(4.11) on every dynamic parameter (spec §10).

The thesis's AIDC knows M, C and g and adapts four drag coefficients; its
6.2 asks for the complete controller of Antonelli and Chiaverini. With the
regressor of the whole model (:meth:`usm_dyn.UsmModel.dynamics_regressor`,
``Y pi = M zeta_r_dot + C zeta_r + D zeta_r + g``)::

    tau = K_D s + K_P y_tilde + Y(q, zeta, zeta_r, zeta_r_dot + k_s s) pi_hat
    pi_hat_dot = K_pi^-1 Y^T s            (projected, below; the same Y)

with ``s``, ``zeta_r`` of (4.12)-(4.14), ``K_pi`` diagonal, and the
inertia-scaled derivative gain ``k_s`` of spec §11 (zero in the thesis's set):
the acceleration ``k_s s`` in the regressor gives ``k_s M s`` with the true
``M`` once the estimate's error is cancelled by the update on that same
regressor, so ``V_dot`` gains ``-k_s s^T M s``. Its Lyapunov
function is (4.22) with ``1/2 pi_tilde^T K_pi pi_tilde`` for the drag term
(:func:`lyapunov`): along the loop ``V_dot = -s^T (K_D + D) s - (pose terms)
<= 0`` whenever the plant's parameters are the ``pi`` of the regressor, as
for the thesis's AIDC (4.32).

**Initial estimate.** The controller's own model (:mod:`usm_dyn.plant.model_error`:
the wrong one of spec §10 when there is one): its rigid, added-mass and
restoring parameters, and AIDC's ``theta_hat(0)`` (zeros, spec §5) for every
link's drag.

**Projection** (:func:`usm_dyn.controllers.projection.project_update`,
the box projection that keeps ``V_dot <= 0`` when the true parameters lie in
the box): the bounds are the physically meaningful ones and nothing else:

- masses ``m >= 1e-3 kg`` (positive);
- the diagonal inertias about the link origin ``I_xx, I_yy, I_zz >= 0`` and the
  diagonal added masses ``MA_ii >= 0`` (a body's kinetic energy is positive in
  every direction);
- every drag coefficient in ``[0, 1.2]`` (spec §6's box: a slender
  cylinder's coefficients stay below about 1.2 here);
- the first moments ``m c``, the products of inertia, the off-diagonal added
  masses and the restoring parameters are open: their sign follows the
  regressor's structure (a shifted centre, a coupled added mass), not physics.

The boundary layer of a bound is ``1e-3`` of the parameter's initial size
(``1e-3`` of 1 for a parameter that starts at zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.base import Controller, ControlOutput, SolverChoice
from usm_dyn.controllers.gain_sets import adaptation_scale
from usm_dyn.controllers.motion.aidc import DRAG_BOX, AIDCGains, pose_terms
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamicsGains, reference_velocity
from usm_dyn.controllers.projection import project_update
from usm_dyn.errors import ParameterError, summarize
from usm_dyn.plant.parameters import positive_number

#: Smallest mass the projection allows [kg].
MASS_FLOOR = 1e-3


@dataclass(frozen=True, eq=False)
class AIDCFullGains(InverseDynamicsGains):
    """Gains of the complete AIDC; K_D, K_P, Lambda as :class:`InverseDynamicsGains`.

    Attributes:
        k_rigid: Adaptation weight of every rigid-body parameter (``K_pi``
            entry) [units of ``pi_j^-2`` J, i.e. the update of ``pi_j`` is
            ``Y_j^T s / k``].
        k_added: The same for the added-mass parameters.
        k_restoring: The same for the restoring parameters.
        K_theta: Weights of each link's four drag coefficients (4x4 diagonal);
            default the thesis's (4.90), ``1e-3 diag(1, 0.01, 0.1, 100)``.
        projection: Project the update onto the bounds of the module docstring.
    """

    k_rigid: float = 1e-2
    k_added: float = 1e-2
    k_restoring: float = 1e-2
    K_theta: np.ndarray = None
    projection: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("k_rigid", "k_added", "k_restoring"):
            object.__setattr__(self, name, positive_number(f"aidc-full {name}", getattr(self, name)))
        K = AIDCGains.thesis(0).K_theta if self.K_theta is None else np.asarray(self.K_theta, dtype=float)
        if K.shape != (4, 4) or np.any(K != np.diag(np.diag(K))) or np.any(np.diag(K) <= 0):
            raise ParameterError(f"aidc-full K_theta: expected a 4x4 positive diagonal matrix, got {summarize(K)}")
        object.__setattr__(self, "K_theta", K)
        if not isinstance(self.projection, bool):
            raise ParameterError(f"aidc-full projection: expected True or False, got {self.projection!r}")

    @classmethod
    def thesis(cls, n_joints: int, **options) -> "AIDCFullGains":
        """The thesis's K_D, K_P, Lambda (4.90) and K_theta, the defaults above for the rest."""
        base = InverseDynamicsGains.thesis(n_joints)
        return cls(K_D=base.K_D, K_P=base.K_P, Lambda=base.Lambda, k_s=base.k_s, **options)

    @classmethod
    def realistic(cls, n_joints: int, timing, **options) -> "AIDCFullGains":
        """:meth:`InverseDynamicsGains.realistic` for ``timing``, and the defaults above for the
        weights times :func:`~usm_dyn.controllers.gain_sets.adaptation_scale` (the thesis's
        set where nothing bounds the gains)."""
        base = InverseDynamicsGains.realistic(n_joints, timing)
        if base.k_s == 0:
            return cls.thesis(n_joints, **options)
        r2 = adaptation_scale(base.k_s)
        weights = {k: getattr(cls, k) * r2 for k in ("k_rigid", "k_added", "k_restoring")}
        weights["K_theta"] = AIDCGains.thesis(0).K_theta * r2
        return cls(K_D=base.K_D, K_P=base.K_P, Lambda=base.Lambda, k_s=base.k_s, **{**weights, **options})


class AIDCFull(Controller):
    """The complete AIDC (module docstring).

    Args:
        usm: The model the controller knows: its regressor, and its
            parameters as the initial estimate.
        gains: :class:`AIDCFullGains`.
    """

    name = "aidc-full"
    label = "Complete adaptive inverse dynamics (AIDC, every parameter)"
    generated = True
    #: Stiff as AIDC: BDF.
    solver = SolverChoice("BDF", 1e-6, 1e-8, atol_velocity=1e-6, compiled_method="CVODES")
    #: The law reads its model only through the regressor, whose structure is
    #: the plant's; the model's values enter as the initial estimate. So the
    #: generated loop of the plant serves a controller whose model is wrong.
    model_values_in_state = True

    @classmethod
    def with_thesis_gains(cls, usm):
        return cls(usm, AIDCFullGains.thesis(usm.n_joints))

    @classmethod
    def realistic_gains(cls, usm, timing):
        return AIDCFullGains.realistic(usm.n_joints, timing)

    def __init__(self, usm, gains: AIDCFullGains):
        super().__init__(usm, gains)
        layout = usm.parameter_layout
        self.layout = layout
        pi0 = layout.values.copy()
        pi0[layout.indices("drag")] = 0.0  # AIDC's theta_hat(0) of spec §5
        self.pi_hat0 = pi0
        self._weights = self._weight_vector()
        self._bounds = self._box()
        lower, upper, _ = self._bounds
        if np.any(pi0 < lower) or np.any(pi0 > upper):
            bad = int(np.flatnonzero((pi0 < lower) | (pi0 > upper))[0])
            raise ParameterError(
                f"aidc-full: the initial estimate of {layout.names[bad]} ({pi0[bad]:g}) lies "
                f"outside its bounds [{lower[bad]:g}, {upper[bad]:g}]"
            )

    def _weight_vector(self) -> np.ndarray:
        g, layout = self.gains, self.layout
        K = np.empty(layout.size)
        for kind, k in (("rigid", g.k_rigid), ("added", g.k_added), ("restoring", g.k_restoring)):
            K[layout.indices(kind)] = k
        drag = layout.indices("drag").reshape(-1, 4)
        K[drag] = np.diag(g.K_theta)[None, :]
        return K

    def _box(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        layout, P = self.layout, self.layout.size
        lower, upper = np.full(P, -np.inf), np.full(P, np.inf)
        if self.gains.projection:
            names = [n.split(".", 1)[1] for n in layout.names]
            for j, name in enumerate(names):
                if name == "m":
                    lower[j] = MASS_FLOOR
                elif name in ("I_xx", "I_yy", "I_zz") or (name.startswith("MA_") and name[3] == name[4]):
                    lower[j] = 0.0
            drag = layout.indices("drag")
            lower[drag] = np.tile(DRAG_BOX.lower, drag.size // 4)
            upper[drag] = np.tile(DRAG_BOX.upper, drag.size // 4)
        width = 1e-3 * np.where(np.abs(self.pi_hat0) > 0, np.abs(self.pi_hat0), 1.0)
        return lower, upper, width

    def initial_state(self) -> np.ndarray:
        return self.pi_hat0.copy()

    def law_parameters(self) -> dict[str, np.ndarray]:
        g, (lower, upper, width) = self.gains, self._bounds
        return {
            "K_D": g.K_D,
            "K_P": g.K_P,
            "Lambda": g.Lambda,
            "k_s": np.array(g.k_s),
            "K_pi_inv": 1.0 / self._weights,
            "pi_lower": lower,
            "pi_upper": upper,
            "pi_width": width,
        }

    def state_box(self, p):
        return p["pi_lower"], p["pi_upper"]

    def law(self, model, x, errors, xc, p, ops):
        s, zeta_r, zeta_r_dot = reference_velocity(errors, p["Lambda"])
        # K_D(q) = K_D + k_s M(q) through the regressor's acceleration: with the update on the
        # same regressor, (4.22)'s V_dot holds -k_s s^T M s with the true M (module docstring)
        Y = model.dynamics_regressor(x, zeta_r, zeta_r_dot + p["k_s"] * s)[0]
        tau = p["K_D"] @ s + p["K_P"] @ errors.y_tilde + Y @ xc
        update = p["K_pi_inv"] * (Y.T @ s)
        xc_dot = project_update(xc, update, p["pi_lower"], p["pi_upper"], p["pi_width"], ops)
        return ControlOutput(tau=tau, xc_dot=xc_dot, s=s, signals={"zeta_r": zeta_r, "pi_hat": xc})

    @property
    def weights(self) -> np.ndarray:
        """The diagonal of ``K_pi`` (P,)."""
        return self._weights.copy()

    def contains(self, pi_hat, tol: float = 0.0) -> bool:
        """Whether ``pi_hat`` lies within the projection's bounds (to ``tol`` plus one boundary layer)."""
        lower, upper, width = self._bounds
        pi_hat = np.asarray(pi_hat)
        return bool(np.all(pi_hat >= lower - width - tol) and np.all(pi_hat <= upper + width + tol))

    def describe(self) -> dict:
        out = super().describe()
        out["parameters"] = self.layout.size
        return out


def lyapunov(plant, controller: AIDCFull, x, s, y_tilde, pi_hat) -> float:
    """The analogue of (4.22): ``1/2 s^T M s + 1/2 pi_tilde^T K_pi pi_tilde`` plus
    the pose terms of (4.22), with ``pi_tilde = pi - pi_hat`` and ``pi`` the
    plant's parameters (:meth:`usm_dyn.UsmModel.dynamic_parameters`)."""
    pi_t = plant.dynamic_parameters() - np.asarray(pi_hat)
    return float(
        0.5 * s @ plant.mass_matrix(x) @ s
        + 0.5 * pi_t @ (controller.weights * pi_t)
        + pose_terms(controller.gains, y_tilde)
    )

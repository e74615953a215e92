"""A controller's model that differs from the plant, reproducibly (spec §10).

The thesis's controllers know M, C and g exactly. :class:`ModelMismatch` makes
the plant and the controller's model differ, for every model-based
controller alike:

- the **plant** carries a payload the controller does not know: a point mass
  (2 kg by default) at the end-effector frame's origin, with no buoyancy;
- the **controller's model** has each link's rigid mass scaled by a factor
  drawn from ``U(1 - e, 1 + e)``, its rotational inertia about its centre of
  gravity by another, its added mass (the ``C_a`` of spec §3) by a third, and
  its centre of gravity shifted by ``U(-e r, e r)`` per axis, ``r`` the link's
  radius [m]. The displaced volumes, hence buoyancy, stay true, as do drag
  (which AIDC adapts), the thrusters and the kinematics.

The draws come from ``numpy.random.default_rng(seed)`` in a fixed order: per
link from the tail, ``[mass, inertia, added mass, shift x, shift y, shift z]``,
so the same seed gives the same models on every backend and machine. ``e =
0`` keeps the payload and no other error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import InertialOverride, positive_number

#: The payload of spec §10 [kg].
PAYLOAD_MASS = 2.0


@dataclass(frozen=True)
class ModelMismatch:
    """Attributes:
    error: ``e`` of spec §10 [-], in [0, 1).
    seed: Seed of the draws.
    payload_mass: The plant's unknown payload at the end-effector [kg].
    """

    error: float
    seed: int = 0
    payload_mass: float = PAYLOAD_MASS

    def __post_init__(self):
        e = positive_number("model error", self.error, allow_zero=True)
        if e >= 1.0:
            raise ParameterError(f"model error: expected 0 <= e < 1 (factors 1 +- e stay positive), got {e}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"model error seed: expected a whole number >= 0, got {self.seed!r}")
        object.__setattr__(self, "error", e)
        object.__setattr__(self, "payload_mass", positive_number("payload mass", self.payload_mass, allow_zero=True))

    def factors(self, n_links: int) -> dict[str, np.ndarray]:
        """The draws: ``mass``, ``inertia``, ``added_mass`` (n_links,) factors [-] and
        ``cg_shift_over_r`` (n_links, 3) in units of the link radius [-]."""
        e = self.error
        draws = np.random.default_rng(self.seed).uniform(-1.0, 1.0, size=(n_links, 6)) * e
        return {
            "mass": 1.0 + draws[:, 0],
            "inertia": 1.0 + draws[:, 1],
            "added_mass": 1.0 + draws[:, 2],
            "cg_shift_over_r": draws[:, 3:],
        }

    def plant(self, usm):
        """``usm`` carrying the payload: a point mass at the end-effector frame's
        origin added to the last link's rigid body (no buoyancy)."""
        model = usm.pin_model
        dp = _link_parameters(usm)
        ee = model.frames[usm.ee_frame_id]
        link = [int(j) for j in usm.link_joint_ids].index(int(ee.parentJoint))
        payload = pin.Inertia(self.payload_mass, ee.placement.translation, np.zeros((3, 3)))
        dp[link] = (pin.Inertia.FromDynamicParameters(dp[link]) + payload).toDynamicParameters()
        return usm.with_inertial(InertialOverride(dp, _added_scale(usm)))

    def controller_model(self, usm):
        """``usm`` as the controller believes it: every link's mass, inertia,
        added mass and centre of gravity drawn off (module docstring)."""
        f = self.factors(usm.n_links)
        dp = []
        for i, jid in enumerate(int(j) for j in usm.link_joint_ids):
            inertia = usm.pin_model.inertias[jid]
            shift = f["cg_shift_over_r"][i] * usm.kinds[i].radius
            dp.append(
                pin.Inertia(
                    f["mass"][i] * inertia.mass, inertia.lever + shift, f["inertia"][i] * inertia.inertia
                ).toDynamicParameters()
            )
        return usm.with_inertial(InertialOverride(np.array(dp), _added_scale(usm) * f["added_mass"]))

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {"error": self.error, "seed": int(self.seed), "payload_mass_kg": self.payload_mass}


def _link_parameters(usm) -> np.ndarray:
    return np.array([usm.pin_model.inertias[int(j)].toDynamicParameters() for j in usm.link_joint_ids])


def _added_scale(usm) -> np.ndarray:
    return np.ones(usm.n_links) if usm.inertial is None else usm.inertial.added_mass_scale.copy()

"""States placed by their end-effector: :func:`state_with_ee_at`, and the initial shape of spec §5."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.state import rotation_to_quaternion


def thesis_initial_joints(usm: UsmModel) -> np.ndarray:
    """Initial joint angles of spec §5: z joints at pi/4, x and y joints at 0 [rad]."""
    return np.array([np.pi / 4 if axis == "z" else 0.0 for axis in usm.chain.joint_axes])


def state_with_ee_at(usm: UsmModel, q, ee_world: pin.SE3 | None = None, zeta=None) -> np.ndarray:
    """State whose end-effector frame sits at ``ee_world`` (default: origin,
    identity orientation) with joint angles ``q`` [rad] and velocity ``zeta``
    (default rest), spec §5.

    The base placement follows from ``T_world_base = T_world_ee T_base_ee^-1``.
    """
    L = usm.layout
    q = np.asarray(q, dtype=float)
    at_identity = L.pack(np.zeros(3), [1, 0, 0, 0], q, np.zeros(usm.nv))
    base_to_ee = usm.ee_placement(at_identity)
    world_base = (ee_world or pin.SE3.Identity()) * base_to_ee.inverse()
    return L.pack(
        world_base.translation,
        rotation_to_quaternion(world_base.rotation),
        q,
        np.zeros(usm.nv) if zeta is None else zeta,
    )

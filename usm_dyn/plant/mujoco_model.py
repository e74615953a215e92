"""The same robot in MuJoCo, built from our URDF: the second engine.

MuJoCo is an optional dependency (the ``test`` extra): ``tests/test_mujoco.py``
checks the generated URDF against it independently of our own code, and the
benchmarks compare costs with it. Nothing in the package imports this module.

MuJoCo's free joint differs from spec §1 in two ways: its ``qpos`` quaternion
is scalar first (as ours), and its linear velocity ``qvel[:3]`` is in the
inertial frame, where ours (Pinocchio's LOCAL) is in the base frame. So
``qvel = blockdiag(R, I) zeta`` with ``R`` the base rotation.
"""

from __future__ import annotations

from usm_dyn.errors import UsmError
from usm_dyn.plant.model import UsmModel

# Keep every body (the massless end-effector too), the visual cylinders as
# geoms, and the inertias exactly as the URDF gives them.
_COMPILER = '<mujoco><compiler discardvisual="false" fusestatic="false" balanceinertia="false"/></mujoco>'


def available() -> bool:
    """Whether the mujoco package is installed."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def mujoco_model(usm: UsmModel, fluid: bool = False):
    """``(MjModel, MjData)`` of ``usm``'s URDF with a free root joint and our gravity.

    Args:
        usm: The model whose URDF to load.
        fluid: Water density and MuJoCo's ellipsoid fluid model on every geom
            (the link cylinders). It is not the thesis's hydrodynamics (no
            strip-theory crossflow, its own added mass): it makes a comparable
            evaluation for the benchmarks, not the same numbers.

    Raises:
        UsmError: mujoco is not installed.
    """
    try:
        import mujoco
    except ImportError as exc:
        raise UsmError("the MuJoCo peer needs the mujoco package: pip install -e '.[test]'") from exc
    text = usm.urdf_text
    head = text.index(">", text.index("<robot")) + 1
    spec = mujoco.MjSpec.from_string(text[:head] + _COMPILER + text[head:])
    spec.worldbody.first_body().add_freejoint()
    spec.option.gravity = list(usm.params.environment.gravity)
    if fluid:
        spec.option.density = usm.params.environment.rho
        for geom in spec.geoms:
            geom.fluid_ellipsoid = 1.0
    model = spec.compile()
    return model, mujoco.MjData(model)

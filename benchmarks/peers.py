"""MuJoCo, the peer: the same chain loaded from our URDF (optional dependency).

``pip install -e '.[bench]'`` installs mujoco. The URDF gets a free joint at
its root and, for the fluid variant, water density with MuJoCo's ellipsoid
fluid model on every geom (the link cylinders). MuJoCo's fluid model is not
the thesis's hydrodynamics (no strip-theory crossflow, its own added mass),
so this compares the cost of a comparable evaluation, not its numbers.
"""

from __future__ import annotations

_COMPILER = '<mujoco><compiler discardvisual="false" fusestatic="false" balanceinertia="false"/></mujoco>'


def available() -> bool:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def mujoco_model(usm, fluid: bool):
    """``(MjModel, MjData)`` of ``usm``'s URDF with a free root joint."""
    import mujoco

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


def forward_us(usm, fluid: bool, number: int = 2000, repeat: int = 5) -> tuple[float, str]:
    """Best time per ``mj_forward`` [us] at a random velocity, and the version."""
    import timeit

    import mujoco
    import numpy as np

    model, data = mujoco_model(usm, fluid)
    data.qvel[:] = 0.5 * np.random.default_rng(0).normal(size=model.nv)
    best = min(timeit.repeat(lambda: mujoco.mj_forward(model, data), number=number, repeat=repeat))
    return best / number * 1e6, mujoco.__version__

"""MuJoCo, the peer, on the same URDF (:mod:`usm_dyn.plant.mujoco_model`)."""

from __future__ import annotations

import timeit

import numpy as np

from usm_dyn.plant.mujoco_model import available, mujoco_model

__all__ = ["available", "forward_us"]


def forward_us(usm, fluid: bool, number: int = 2000, repeat: int = 5) -> tuple[float, str]:
    """Best time per ``mj_forward`` [us] at a random velocity, and the version."""
    import mujoco

    model, data = mujoco_model(usm, fluid)
    data.qvel[:] = 0.5 * np.random.default_rng(0).normal(size=model.nv)
    best = min(timeit.repeat(lambda: mujoco.mj_forward(model, data), number=number, repeat=repeat))
    return best / number * 1e6, mujoco.__version__

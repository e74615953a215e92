"""Shared fixtures. Every random draw comes from a seeded generator."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import usm_dyn
from usm_dyn import state


@pytest.fixture(scope="session")
def thesis():
    return usm_dyn.load("thesis")


@pytest.fixture(scope="session")
def gripper():
    return usm_dyn.load("gripper")


@pytest.fixture
def rng():
    return np.random.default_rng(20180601)


def random_state(usm, rng, speed: float = 0.5) -> np.ndarray:
    """A random state of ``usm`` (:func:`usm_dyn.state.random_state`)."""
    return state.random_state(usm.layout, rng, speed)


def advance(usm, x, direction, h):
    """``x`` with its configuration moved by ``h * direction`` (a generalized
    velocity) on the configuration manifold, with ``pin.integrate``."""
    L = usm.layout
    q_pin, v = L.to_pinocchio(x)
    q_new = pin.integrate(usm.pin_model, q_pin, h * np.asarray(direction))
    return L.from_pinocchio(q_new, v)

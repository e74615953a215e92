"""The generated URDF checked by a second engine: MuJoCo against Pinocchio, in vacuum.

MuJoCo parses the URDF itself and runs its own rigid-body algorithms, so an
error in the URDF generator that Pinocchio happened to share with our code
(a misplaced inertia, a wrong joint axis or origin) shows up here. Its free
joint takes the linear velocity in the inertial frame, where spec §1 (and
Pinocchio's LOCAL convention) takes it in the base frame:
``qvel = T zeta`` with ``T = blockdiag(R, I3, I_n)``. Then
``M_pin = T^T M_mj T`` (the kinetic energy is the same), and the bias forces
satisfy ``b_pin = T^T (b_mj + M_mj T_dot zeta)`` with
``T_dot = blockdiag(R S(nu2), 0, 0)`` (the same accelerations).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import usm_dyn
from usm_dyn.plant.mujoco_model import mujoco_model
from usm_dyn.plant.state import quaternion_to_rotation, random_state


@pytest.fixture(scope="module", params=["thesis", "gripper"])
def engines(request):
    usm = usm_dyn.load(request.param)
    model, data = mujoco_model(usm, fluid=False)
    assert model.opt.density == 0 and model.opt.viscosity == 0  # vacuum: no fluid forces
    return usm, model, data


def _set_mujoco_state(usm, model, data, x):
    L = usm.layout
    R = quaternion_to_rotation(x[L.p])
    zeta = x[L.zeta]
    data.qpos[:] = np.concatenate([x[L.eta1], x[L.p], x[L.q]])  # both scalar-first quaternions
    T = np.eye(usm.nv)
    T[:3, :3] = R
    data.qvel[:] = T @ zeta
    mujoco.mj_forward(model, data)
    T_dot = np.zeros_like(T)
    T_dot[:3, :3] = R @ pin.skew(zeta[3:6])
    return T, T_dot


def _mujoco_mass_matrix(model, data):
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return M


def test_the_two_engines_have_the_same_structure(engines):
    usm, model, _ = engines
    assert (model.nq, model.nv) == (usm.layout.nq, usm.nv)
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert all(model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(1, model.njnt))
    assert mujoco.mj_getTotalmass(model) == pytest.approx(pin.computeTotalMass(usm.pin_model), rel=1e-12)


def test_mass_matrix_equals_pinocchio_crba(engines, rng):
    usm, model, data = engines
    for _ in range(5):
        x = random_state(usm.layout, rng, 0.5)
        T, _ = _set_mujoco_state(usm, model, data, x)
        M_pin = pin.crba(usm.pin_model, usm.pin_model.createData(), usm.layout.to_pinocchio(x)[0])
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # Pinocchio fills the upper triangle
        np.testing.assert_allclose(
            T.T @ _mujoco_mass_matrix(model, data) @ T, M_pin, rtol=0, atol=1e-10 * np.abs(M_pin).max()
        )


def test_centre_of_mass_equals_pinocchio(engines, rng):
    usm, model, data = engines
    for _ in range(5):
        x = random_state(usm.layout, rng, 0.5)
        _set_mujoco_state(usm, model, data, x)
        com = pin.centerOfMass(usm.pin_model, usm.pin_model.createData(), usm.layout.to_pinocchio(x)[0])
        root = model.body("link_0").id
        np.testing.assert_allclose(data.subtree_com[root], com, rtol=0, atol=1e-12)


def test_bias_forces_in_vacuum_equal_pinocchio(engines, rng):
    """MuJoCo's ``qfrc_bias`` (Coriolis, centrifugal and weight) against
    Pinocchio's ``nonLinearEffects`` with the model's gravity."""
    usm, model, data = engines
    for _ in range(5):
        x = random_state(usm.layout, rng, 0.8)
        T, T_dot = _set_mujoco_state(usm, model, data, x)
        q_pin, v = usm.layout.to_pinocchio(x)
        nle = pin.nonLinearEffects(usm.pin_model, usm.pin_model.createData(), q_pin, v)
        bias = T.T @ (data.qfrc_bias + _mujoco_mass_matrix(model, data) @ T_dot @ x[usm.layout.zeta])
        np.testing.assert_allclose(bias, nle, rtol=0, atol=1e-10 * np.abs(nle).max())


def test_the_velocity_map_matters(engines, rng):
    """Without the frame change of the free joint's linear velocity the mass
    matrices differ: the check above is not blind to the convention."""
    usm, model, data = engines
    x = random_state(usm.layout, rng, 0.5)
    _set_mujoco_state(usm, model, data, x)
    M_pin = pin.crba(usm.pin_model, usm.pin_model.createData(), usm.layout.to_pinocchio(x)[0])
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    assert np.abs(_mujoco_mass_matrix(model, data) - M_pin).max() > 1.0

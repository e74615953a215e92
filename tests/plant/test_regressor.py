"""The regressor of every dynamic parameter and the base parameters (thesis 6.2).

Every check compares with something the regressor does not produce: the
numpy backend's M, C, D, g (Pinocchio's CRBA and Coriolis matrix, the
per-link hydrodynamics), Pinocchio's own joint-torque regressor, Pinocchio's
body regressors mapped through its Jacobians (the other way to the
Slotine-Li form), and the rank of a fresh stack of regressors.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import usm_dyn
from usm_dyn.codegen.build import load_library
from usm_dyn.plant.dynamic_parameters import RIGID_NAMES


def _inputs(usm, rng):
    return random_state(usm, rng), rng.normal(size=usm.nv), rng.normal(size=usm.nv)


def _model_sum(usm, x, zeta_r, zeta_r_dot):
    return usm.mass_matrix(x) @ zeta_r_dot + usm.coriolis_matrix(x) @ zeta_r + usm.damping(x, zeta_r) + usm.restoring(x)


def _rigid_pinocchio(usm):
    """A copy of the Pinocchio model without gravity (weight belongs to g, spec §2)."""
    model = usm.pin_model.copy()
    model.gravity = pin.Motion.Zero()
    return model, model.createData()


def _generated_regressor(usm):
    """The regressor's generated C alone (its library, not the whole compiled
    model's: the gripper's model library is not otherwise built by the suite)."""
    fn = load_library(usm, group="regressor").function("dynamics_regressor").bind(usm.current)
    return lambda x, zr, zrd: (fn(x, zr, zrd)[0], usm.parameter_layout.names)


@pytest.mark.parametrize("variant", ["thesis", "gripper"])
def test_the_regressor_times_the_parameters_is_the_model_on_both_backends(variant, rng):
    """``Y pi = M zeta_r_dot + C zeta_r + D zeta_r + g`` to 1e-9 relative, with a
    current too, on the numpy backend (casadi's VM) and in the generated C
    (thesis: through the compiled backend's public method)."""
    for current in (None, np.array([0.3, -0.2, 0.1])):
        model = usm_dyn.load(variant, current=current)
        compiled = (
            usm_dyn.load(variant, backend="compiled", current=current).dynamics_regressor
            if variant == "thesis"
            else _generated_regressor(model)
        )
        pi = model.dynamic_parameters()
        for regressor in (model.dynamics_regressor, compiled):
            for _ in range(3):
                x, zr, zrd = _inputs(model, rng)
                Y, names = regressor(x, zr, zrd)
                assert Y.shape == (model.nv, len(pi)) and len(names) == len(pi)
                expected = _model_sum(model, x, zr, zrd)
                assert np.abs(Y @ pi - expected).max() <= 1e-9 * np.abs(expected).max()


def test_each_kind_of_column_is_its_own_term(thesis, rng):
    """Rigid columns give Pinocchio's rigid M zeta_r_dot + C zeta_r (no gravity),
    the restoring columns g, the drag columns D zeta_r, and the added-mass
    columns what remains of the numpy model: the added mass's own terms."""
    layout = thesis.parameter_layout
    pi = thesis.dynamic_parameters()
    model, data = _rigid_pinocchio(thesis)
    for _ in range(3):
        x, zr, zrd = _inputs(thesis, rng)
        Y, _ = thesis.dynamics_regressor(x, zr, zrd)
        part = {k: Y[:, layout.indices(k)] @ pi[layout.indices(k)] for k in ("rigid", "added", "restoring", "drag")}
        q_pin, v = thesis.layout.to_pinocchio(x)
        M_rb = pin.crba(model, data, q_pin)
        M_rb = np.triu(M_rb) + np.triu(M_rb, 1).T
        rigid = M_rb @ zrd + pin.computeCoriolisMatrix(model, data, q_pin, v) @ zr
        np.testing.assert_allclose(part["rigid"], rigid, atol=1e-9 * np.abs(rigid).max())
        np.testing.assert_allclose(part["restoring"], thesis.restoring(x), atol=1e-10)
        np.testing.assert_allclose(part["drag"], thesis.damping(x, zr), atol=1e-10)
        added = _model_sum(thesis, x, zr, zrd) - rigid - thesis.restoring(x) - thesis.damping(x, zr)
        np.testing.assert_allclose(part["added"], added, atol=1e-9 * np.abs(added).max())


def test_at_zeta_r_equal_zeta_the_rigid_columns_are_pinocchios_regressor(gripper, rng):
    """``computeJointTorqueRegressor(q, v, a)`` (gravity off) gives ``M a + C(q, v) v``:
    the Slotine-Li regressor at ``zeta_r = zeta``, column for column."""
    layout = gripper.parameter_layout
    model, data = _rigid_pinocchio(gripper)
    rigid = layout.indices("rigid")
    # Pinocchio's columns: 10 per joint, by joint index (1 the free flyer).
    pin_columns = np.concatenate([np.arange(10) + 10 * (int(j) - 1) for j in np.asarray(gripper.link_joint_ids)])
    for _ in range(3):
        x, _, a = _inputs(gripper, rng)
        q_pin, v = gripper.layout.to_pinocchio(x)
        Y, names = gripper.dynamics_regressor(x, x[gripper.layout.zeta], a)
        Y_pin = pin.computeJointTorqueRegressor(model, data, q_pin, v, a)
        np.testing.assert_allclose(Y[:, rigid], Y_pin[:, pin_columns], atol=1e-10 * np.abs(Y_pin).max())
    assert [names[i].split(".")[1] for i in rigid[:10]] == list(RIGID_NAMES)


def test_the_rigid_columns_are_pinocchios_body_regressors_mapped_by_its_jacobians(thesis, rng):
    """The other way to the Slotine-Li form: per link, ``J_i^T`` of
    ``Y_b(a_i) + 1/2 [Q(nu + w) - Q(nu) - Q(w)] + 1/2 Y_b(nu x w)`` with
    Pinocchio's ``bodyRegressor`` ``Y_b(v, a) pi = I a + v x* I v``, ``Q(v) =
    Y_b(v, 0)``, ``nu = J_i zeta``, ``w = J_i zeta_r``, ``a_i = J_i zeta_r_dot +
    J_dot_i zeta_r``, Jacobians and their time variation from Pinocchio."""
    layout = thesis.parameter_layout
    model, data = _rigid_pinocchio(thesis)
    x, zr, zrd = _inputs(thesis, rng)
    q_pin, v = thesis.layout.to_pinocchio(x)
    pin.computeJointJacobians(model, data, q_pin)
    pin.computeJointJacobiansTimeVariation(model, data, q_pin, v)
    Y, _ = thesis.dynamics_regressor(x, zr, zrd)
    frame = pin.ReferenceFrame.LOCAL
    zero = np.zeros(6)
    for block, jid in zip(layout.blocks, np.asarray(thesis.link_joint_ids)):
        J = pin.getJointJacobian(model, data, int(jid), frame)
        dJ = pin.getJointJacobianTimeVariation(model, data, int(jid), frame)
        nu, w, a = J @ v, J @ zr, J @ zrd + dJ @ zr

        def body(vel, acc):
            return pin.bodyRegressor(pin.Motion(vel), pin.Motion(acc))

        cross = pin.Motion(nu).cross(pin.Motion(w)).vector
        link = body(zero, a) + 0.5 * (body(nu + w, zero) - body(nu, zero) - body(w, zero)) + 0.5 * body(zero, cross)
        np.testing.assert_allclose(Y[:, block.rigid], J.T @ link, atol=1e-10 * max(1.0, np.abs(Y).max()))


@pytest.mark.parametrize("variant", ["thesis", "gripper"])
def test_the_rank_of_a_fresh_stack_is_the_base_parameter_count(variant, rng):
    usm = usm_dyn.load(variant)
    base = usm.base_parameters()
    W = np.vstack([usm.dynamics_regressor(*_inputs(usm, rng))[0] for _ in range(2 * base.n_states)])
    W /= np.linalg.norm(W, axis=0)
    assert np.linalg.matrix_rank(W, tol=1e-9 * np.linalg.norm(W, 2)) == base.count
    # The base parameters reproduce the full regressor's force at a new state.
    x, zr, zrd = _inputs(usm, rng)
    Y, _ = usm.dynamics_regressor(x, zr, zrd)
    pi = usm.dynamic_parameters()
    np.testing.assert_allclose(Y[:, base.independent] @ (base.beta @ pi), Y @ pi, atol=1e-9 * np.abs(Y @ pi).max())
    assert {"thesis": 136, "gripper": 145}[variant] == base.count  # the counts the docs report


def test_bad_regressor_inputs_are_refused(thesis):
    x = random_state(thesis, np.random.default_rng(0))
    with pytest.raises(usm_dyn.UsmError, match="zeta_r"):
        thesis.dynamics_regressor(x, np.zeros(3), np.zeros(thesis.nv))
    with pytest.raises(usm_dyn.UsmError, match="zeta_r_dot"):
        thesis.dynamics_regressor(x, np.zeros(thesis.nv), np.full(thesis.nv, np.nan))

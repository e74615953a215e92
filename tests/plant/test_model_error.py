"""The controller's wrong model of spec §10.

Checked against closed forms (a point mass's inertia and weight through the
end-effector Jacobian), against the untouched model (buoyancy, kinematics),
and against the draws' own bounds.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import usm_dyn
from usm_dyn.experiments.thesis_motion import thesis_motion
from usm_dyn.plant.model_error import ModelMismatch
from usm_dyn.plant.parameters import InertialOverride


def test_the_payload_is_a_point_mass_at_the_end_effector(thesis, rng):
    """``M`` gains ``m_p J_v^T J_v`` and ``g`` gains ``-m_p J_v^T g_vec``, with
    ``J_v`` the end-effector's linear Jacobian: a 2 kg mass without buoyancy."""
    plant = ModelMismatch(0.3, seed=4).plant(thesis)
    gravity = thesis.pin_model.gravity.linear
    for _ in range(3):
        x = random_state(thesis, rng)
        J_v = thesis.ee_jacobian_world(x)[:3]
        np.testing.assert_allclose(plant.mass_matrix(x) - thesis.mass_matrix(x), 2.0 * J_v.T @ J_v, atol=1e-10)
        np.testing.assert_allclose(plant.restoring(x) - thesis.restoring(x), -2.0 * J_v.T @ gravity, atol=1e-10)
    # Only the rigid body changed: drag, thrusters and kinematics are the plant's.
    np.testing.assert_allclose(plant.thrust_matrix(x), thesis.thrust_matrix(x), atol=1e-12)
    np.testing.assert_allclose(plant.damping(x), thesis.damping(x), atol=1e-12)


def test_the_controller_model_is_reproducible_and_keeps_buoyancy(thesis, rng):
    a = ModelMismatch(0.3, seed=7).controller_model(thesis)
    b = ModelMismatch(0.3, seed=7).controller_model(thesis)
    c = ModelMismatch(0.3, seed=8).controller_model(thesis)
    np.testing.assert_array_equal(a.dynamic_parameters(), b.dynamic_parameters())
    assert np.abs(a.dynamic_parameters() - c.dynamic_parameters()).max() > 1e-3
    x = random_state(thesis, rng)
    # Buoyancy stays: the volumes' generalized force is the true model's.
    q_pin, _ = thesis.layout.to_pinocchio(x)
    buoyancy = [
        pin.computeGeneralizedGravity(m.buoyancy_model, m.buoyancy_model.createData(), q_pin) for m in (thesis, a)
    ]
    np.testing.assert_allclose(buoyancy[1], buoyancy[0], atol=1e-12)
    assert not np.allclose(a.mass_matrix(x), thesis.mass_matrix(x))


def test_the_draws_stay_in_their_bounds_and_zero_error_is_the_payload_alone(thesis):
    e = 0.3
    f = ModelMismatch(e, seed=1).factors(thesis.n_links)
    for key in ("mass", "inertia", "added_mass"):
        assert np.all(np.abs(f[key] - 1.0) <= e) and np.ptp(f[key]) > 0
    assert np.all(np.abs(f["cg_shift_over_r"]) <= e)
    model = ModelMismatch(e, seed=1).controller_model(thesis)
    for i, jid in enumerate(int(j) for j in thesis.link_joint_ids):
        true, wrong = thesis.pin_model.inertias[jid], model.pin_model.inertias[jid]
        assert wrong.mass == pytest.approx(f["mass"][i] * true.mass, rel=1e-12)
        np.testing.assert_allclose(
            wrong.lever - true.lever, f["cg_shift_over_r"][i] * thesis.kinds[i].radius, atol=1e-12
        )
        np.testing.assert_allclose(wrong.inertia, f["inertia"][i] * true.inertia, atol=1e-12)
    np.testing.assert_allclose(
        model.added_mass.matrices,
        thesis.added_mass.matrices * f["added_mass"][thesis.hydro_links][:, None, None],
        atol=1e-12,
    )
    exact = ModelMismatch(0.0, seed=3)
    np.testing.assert_allclose(
        exact.controller_model(thesis).dynamic_parameters(), thesis.dynamic_parameters(), atol=1e-12
    )
    assert exact.plant(thesis).dynamic_parameters()[thesis.parameter_layout.blocks[-1].rigid][0] == pytest.approx(
        thesis.kinds[-1].mass + 2.0
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"error": -0.1}, "model error"),
        ({"error": 1.0}, "model error"),
        ({"error": 0.1, "seed": -1}, "seed"),
        ({"error": 0.1, "payload_mass": -2.0}, "payload mass"),
    ],
)
def test_bad_model_errors_are_refused(kwargs, match):
    with pytest.raises(usm_dyn.UsmError, match=match):
        ModelMismatch(**kwargs)


def test_bad_inertial_overrides_are_refused(thesis):
    dp = np.array([thesis.pin_model.inertias[int(j)].toDynamicParameters() for j in thesis.link_joint_ids])
    with pytest.raises(usm_dyn.UsmError, match="n_links, 10"):
        InertialOverride(dp[:, :9], np.ones(len(dp)))
    bad = dp.copy()
    bad[0, 4] = -1.0  # a negative moment of inertia
    with pytest.raises(usm_dyn.UsmError, match="link 0's rigid body is not physical"):
        InertialOverride(bad, np.ones(len(dp)))
    with pytest.raises(usm_dyn.UsmError, match="added_mass_scale"):
        InertialOverride(dp, np.zeros(len(dp)))
    with pytest.raises(usm_dyn.UsmError, match="links given"):
        thesis.with_inertial(InertialOverride(dp[:3], np.ones(3)))


def test_a_run_with_model_error_uses_the_wrong_model_in_the_controller():
    """The plant carries the payload and the controller knows it not: at rest
    the ID law's gravity compensation misses the payload's weight."""
    me = ModelMismatch(0.3, seed=0)
    result = thesis_motion("id", t_final=0.2, model_error=me)
    assert result.meta["model_error"] == {"error": 0.3, "seed": 0, "payload_mass_kg": 2.0}
    exact = thesis_motion("id", t_final=0.2)
    # Both start at rest at the same state; the wrong model commands other forces.
    assert np.abs(result.signals["tau_c"][0] - exact.signals["tau_c"][0]).max() > 1.0

"""Exact derivatives of the dynamics against finite differences on the
configuration manifold, and against Pinocchio's ABA derivatives with the
hydrodynamics off; both backends."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import usm_dyn
from usm_dyn.errors import ModelError
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints


@pytest.fixture(scope="module", params=["numpy", "compiled"])
def backend(request):
    return request.param


@pytest.fixture(scope="module")
def chain_model(backend):
    """Every link kind (L, S, M) and both joint axes, with hydrodynamics: the
    generator's every path, and a derivative library that builds in seconds."""
    return usm_dyn.from_chain(("LSMSL", "yzyz"), backend=backend)


def _inputs(usm, rng):
    return rng.normal(size=usm.n_thrusters), rng.normal(size=usm.n_joints), rng.normal(size=6)


def test_forward_dynamics_derivatives_match_finite_differences_on_the_manifold(chain_model, rng):
    usm = chain_model
    L = usm.layout
    for _ in range(2):
        x = random_state(usm, rng, speed=0.8)
        u_T, u_J, h = _inputs(usm, rng)
        d = usm.forward_dynamics_derivatives(x, u_T, u_J, h)
        q_pin, v = L.to_pinocchio(x)
        eps = 1e-6

        def fd_at(q, zeta, uT=u_T, uJ=u_J):
            return usm.forward_dynamics(L.from_pinocchio(q, zeta), uT, uJ, h)

        def moved(h):
            return pin.integrate(usm.pin_model, q_pin, h)

        num_q = np.column_stack(
            [(fd_at(moved(eps * e), v) - fd_at(moved(-eps * e), v)) / (2 * eps) for e in np.eye(usm.nv)]
        )
        num_v = np.column_stack(
            [(fd_at(q_pin, v + eps * e) - fd_at(q_pin, v - eps * e)) / (2 * eps) for e in np.eye(usm.nv)]
        )
        num_uT = np.column_stack(
            [
                (fd_at(q_pin, v, u_T + eps * e) - fd_at(q_pin, v, u_T - eps * e)) / (2 * eps)
                for e in np.eye(usm.n_thrusters)
            ]
        )
        for exact, numeric in ((d.d_q, num_q), (d.d_v, num_v), (d.d_u_T, num_uT)):
            np.testing.assert_allclose(exact, numeric, rtol=0, atol=2e-6 * max(1.0, np.abs(numeric).max()))
        np.testing.assert_allclose(
            d.d_u_J,
            np.linalg.solve(usm.mass_matrix(x), np.vstack([np.zeros((6, usm.n_joints)), np.eye(usm.n_joints)])),
            rtol=1e-9,
            atol=1e-12,
        )


def test_state_derivative_jacobian_matches_finite_differences(chain_model, rng):
    usm = chain_model
    x = random_state(usm, rng, speed=0.8)
    u = rng.normal(size=usm.n_thrusters + usm.n_joints)
    jac = usm.state_derivative_jacobian(x, u, gamma=2.0)
    assert jac.d_x.shape == (usm.layout.size, usm.layout.size) and jac.d_u.shape == (usm.layout.size, u.size)
    m = usm.n_thrusters

    def xdot(x_, u_):
        return usm.state_derivative_unchecked(x_, u_[:m], u_[m:], None, 2.0)

    eps = 1e-5  # x_dot reaches 1e3 on light links: a smaller step drowns in rounding
    num_x = np.column_stack([(xdot(x + eps * e, u) - xdot(x - eps * e, u)) / (2 * eps) for e in np.eye(x.size)])
    num_u = np.column_stack([(xdot(x, u + eps * e) - xdot(x, u - eps * e)) / (2 * eps) for e in np.eye(u.size)])
    np.testing.assert_allclose(jac.d_x, num_x, rtol=0, atol=2e-5 * np.abs(num_x).max())
    np.testing.assert_allclose(jac.d_u, num_u, rtol=0, atol=2e-6 * np.abs(num_u).max())


def test_rigid_derivatives_equal_pinocchio_aba_derivatives(backend, rng):
    """With the hydrodynamics switched off the model is Pinocchio's rigid body
    under its weight, and its derivatives must be ``computeABADerivatives``'
    (joint torques only, which do not depend on the configuration as thrust does)."""
    # the compiled check on a short chain: its build takes seconds, not the gripper's minute
    usm = (
        usm_dyn.load("gripper", hydrodynamics=False)
        if backend == "numpy"
        else usm_dyn.from_chain(("LSLSL", "yzyz"), backend="compiled", hydrodynamics=False)
    )
    data = usm.pin_model.createData()
    for _ in range(2):
        x = random_state(usm, rng, speed=0.8)
        u_J = rng.normal(size=usm.n_joints)
        d = usm.forward_dynamics_derivatives(x, np.zeros(usm.n_thrusters), u_J)
        q_pin, v = usm.layout.to_pinocchio(x)
        pin.computeABADerivatives(usm.pin_model, data, q_pin, v, np.concatenate([np.zeros(6), u_J]))
        scale = np.abs(data.ddq_dq).max()
        np.testing.assert_allclose(d.d_q, data.ddq_dq, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(d.d_v, data.ddq_dv, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(d.d_u_J, data.Minv[:, 6:], rtol=0, atol=1e-10 * np.abs(data.Minv).max())


def test_hydrodynamics_off_is_the_rigid_body_in_vacuum(rng):
    usm = usm_dyn.load("thesis", hydrodynamics=False)
    x = random_state(usm, rng)
    q_pin, v = usm.layout.to_pinocchio(x)
    a = pin.aba(usm.pin_model, usm.pin_model.createData(), q_pin, v, np.zeros(usm.nv))
    np.testing.assert_allclose(usm.forward_dynamics(x), a, rtol=1e-10, atol=1e-10)
    assert np.all(usm.damping(x) == 0) and usm.describe()["hydrodynamics"] is False
    assert usm.replace(theta=[0.5, 0.5, 0.5, 0.5]).hydrodynamics is False


def test_a_plain_model_object_says_how_to_get_derivatives(rng):
    with pytest.warns(DeprecationWarning, match="usm_dyn.from_chain"):
        usm = usm_dyn.UsmModel.from_chain(("LSL", "yz"))
    with pytest.raises(ModelError, match="usm_dyn.load or usm_dyn.from_chain"):
        usm.forward_dynamics_derivatives(random_state(usm, rng))
    assert usm_dyn.from_chain(("LSL", "yz")).forward_dynamics_derivatives(random_state(usm, rng)).d_q.shape == (8, 8)


@pytest.mark.parametrize("case", ["rest", "surge", "current", "tiny"])
def test_the_derivatives_at_rest_and_near_it_are_finite_and_equal_central_differences(backend, case):
    """The drag's ``|w_n| w_n`` is smooth at zero relative velocity (its derivative is 0 there), and so are the
    exact derivatives: at rest (the README's state), at a pure surge, with a current, and at ``zeta = 1e-300``;
    the forward dynamics' and the state derivative's Jacobians, on numpy (casadi's VM) and in the generated C."""
    chain = ("LSMSL", "yzyz")
    usm = usm_dyn.from_chain(chain, backend=backend, current=(0.2, -0.1, 0.05) if case == "current" else None)
    L = usm.layout
    x = state_with_ee_at(usm, thesis_initial_joints(usm))
    if case == "surge":
        x[L.zeta.start] = 0.3
    elif case == "tiny":
        x[L.zeta] = 1e-300
    d = usm.forward_dynamics_derivatives(x)
    jac = usm.state_derivative_jacobian(x)
    for value in (*d, *jac):
        assert np.all(np.isfinite(value)), f"{case}: not finite"
    eps = 1e-7  # |v| v differs from 0 by eps^2 at +-eps: central differences of it are eps off
    q_pin, v = L.to_pinocchio(x)
    fd = usm.forward_dynamics
    num_v = np.column_stack(
        [
            (fd(L.from_pinocchio(q_pin, v + eps * e)) - fd(L.from_pinocchio(q_pin, v - eps * e))) / (2 * eps)
            for e in np.eye(usm.nv)
        ]
    )
    num_q = np.column_stack(
        [
            (
                fd(L.from_pinocchio(pin.integrate(usm.pin_model, q_pin, eps * e), v))
                - fd(L.from_pinocchio(pin.integrate(usm.pin_model, q_pin, -eps * e), v))
            )
            / (2 * eps)
            for e in np.eye(usm.nv)
        ]
    )
    scale = max(1.0, np.abs(num_v).max(), np.abs(num_q).max())
    np.testing.assert_allclose(d.d_v, num_v, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(d.d_q, num_q, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(jac.d_x[L.nq :, L.nq :], d.d_v, rtol=0, atol=1e-9 * scale)

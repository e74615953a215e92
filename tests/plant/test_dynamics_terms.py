"""Equations-of-motion terms against Pinocchio, finite differences, virtual
power, and a spec-literal reference implementation of the drag."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from conftest import advance, random_state
from scipy.integrate import quad

import usm_dyn

VARIANTS = ["thesis", "gripper"]


@pytest.fixture(scope="module", params=VARIANTS)
def usm(request):
    return usm_dyn.load(request.param)


# ----------------------------------------------------------- reference helpers
def link_placements(usm, x):
    """Placement of every link frame, from a fresh Pinocchio pass."""
    q_pin, _ = usm.layout.to_pinocchio(x)
    data = usm.pin_model.createData()
    pin.forwardKinematics(usm.pin_model, data, q_pin)
    return [data.oMi[int(j)].copy() for j in usm._joint_ids]


def ee_world(usm, x):
    return usm.ee_placement(x)


def spec_added_mass(kind, rho, C_a, alpha_A):
    """M_A of spec §3, written out."""
    l, r = kind.length, kind.radius
    A = np.array(
        [
            [alpha_A * l, 0, 0, 0, 0, 0],
            [0, l, 0, 0, 0, l**2 / 2],
            [0, 0, l, 0, -(l**2) / 2, 0],
            [0, 0, 0, 0, 0, 0],
            [0, 0, -(l**2) / 2, 0, l**3 / 3, 0],
            [0, l**2 / 2, 0, 0, 0, l**3 / 3],
        ]
    )
    return rho * np.pi * r**2 * C_a * A


def spec_drag(kind, hydro, rho, nu_mag, nu_r, theta):
    """Drag wrench of one link, spec §3, one formula at a time."""
    Cd1, Cd4, CdC, CdL = theta
    l, r = kind.length, kind.radius
    u, v, w, p, q, rr = nu_r
    um, vm, wm, pm, qm, rm = nu_mag
    DL = np.array(
        [
            [hydro.alpha_L, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, l / 2],
            [0, 0, 1, 0, -l / 2, 0],
            [0, 0, 0, hydro.gamma_L * r**2, 0, 0],
            [0, 0, -l / 2, 0, l**2 / 3, 0],
            [0, l / 2, 0, 0, 0, l**2 / 3],
        ]
    )
    d = rho * np.pi * r * l * CdL * hydro.v_ref * DL @ np.asarray(nu_r)
    d[0] += 0.5 * rho * np.pi * r**2 * Cd1 * abs(um) * u
    d[3] += 0.5 * rho * np.pi * r**4 * l * Cd4 * abs(pm) * p
    xs, ws = np.polynomial.legendre.leggauss(hydro.quadrature_nodes)
    for xi, wi in zip(xs, ws):
        x = l / 2 * (xi + 1)
        weight = l / 2 * wi
        speed = np.hypot(vm + x * rm, wm - x * qm)
        wy, wz = v + x * rr, w - x * q
        d[1] += rho * r * CdC * weight * speed * wy
        d[2] += rho * r * CdC * weight * speed * wz
        d[4] += -rho * r * CdC * weight * x * speed * wz
        d[5] += rho * r * CdC * weight * x * speed * wy
    return d


# ------------------------------------------------------------------- M and C
def test_mass_matrix_is_symmetric_positive_definite(usm, rng):
    for _ in range(5):
        M = usm.mass_matrix(random_state(usm, rng))
        assert np.array_equal(M, M.T)
        np.linalg.cholesky(M)  # raises unless positive definite
        # The gripper's x joint carries only m r^2 / 2 = 5e-4 kg m^2 (spec §2).
        eig = np.linalg.eigvalsh(M)
        assert eig.min() > 1e-7 * eig.max()


def test_mass_matrix_is_rigid_crba_plus_added_mass(usm, rng):
    x = random_state(usm, rng)
    q_pin, _ = usm.layout.to_pinocchio(x)
    data = usm.pin_model.createData()
    M_rb = pin.crba(usm.pin_model, data, q_pin)
    M_rb = np.triu(M_rb) + np.triu(M_rb, 1).T
    h = usm.params.hydro
    expected = M_rb.copy()
    for i, kind in enumerate(usm.kinds):
        if kind.hydrodynamic:
            J = usm.link_jacobian(x, i)
            expected += J.T @ spec_added_mass(kind, usm.params.environment.rho, h.C_a, h.alpha_A) @ J
    np.testing.assert_allclose(usm.mass_matrix(x), expected, rtol=1e-12, atol=1e-10)


def test_mdot_minus_2c_is_skew(usm, rng):
    """Property 2.2, with M_dot from central differences along the motion."""
    for _ in range(3):
        x = random_state(usm, rng)
        zeta = x[usm.layout.zeta]
        h = 1e-6
        M_dot = (usm.mass_matrix(advance(usm, x, zeta, h)) - usm.mass_matrix(advance(usm, x, zeta, -h))) / (2 * h)
        N = M_dot - 2 * usm.coriolis_matrix(x)
        scale = np.abs(M_dot).max()
        assert np.abs(N + N.T).max() < 1e-6 * scale
        z = rng.normal(size=usm.nv)
        assert abs(z @ N @ z) < 1e-6 * scale * (z @ z)


def test_coriolis_is_rnea_bias_plus_added_mass_bias(usm, rng):
    """``C(q, zeta) zeta`` = Pinocchio's RNEA bias with zero gravity plus the
    added-mass bias ``sum J_i^T (M_A a_i + nu_i x* M_A nu_i)`` (spec §3), built
    here with Pinocchio's spatial algebra."""
    model0 = pin.Model(usm.pin_model)
    model0.gravity = pin.Motion.Zero()
    data0 = model0.createData()
    h = usm.params.hydro
    for _ in range(3):
        x = random_state(usm, rng)
        q_pin, v = usm.layout.to_pinocchio(x)
        expected = pin.rnea(model0, data0, q_pin, v, np.zeros(usm.nv)).copy()
        pin.forwardKinematics(model0, data0, q_pin, v, np.zeros(usm.nv))
        pin.computeJointJacobians(model0, data0, q_pin)
        for i, kind in enumerate(usm.kinds):
            if not kind.hydrodynamic:
                continue
            j = int(usm._joint_ids[i])
            MA = spec_added_mass(kind, usm.params.environment.rho, h.C_a, h.alpha_A)
            nu, a = data0.v[j], data0.a[j]
            f = pin.Force(MA @ a.vector) + nu.cross(pin.Force(MA @ nu.vector))
            expected += pin.getJointJacobian(model0, data0, j, pin.ReferenceFrame.LOCAL).T @ f.vector
        np.testing.assert_allclose(usm.coriolis(x), expected, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(usm.coriolis_matrix(x) @ x[usm.layout.zeta], expected, rtol=1e-10, atol=1e-9)


def test_forward_dynamics_matches_pinocchio_aba_without_hydrodynamics(rng):
    """With no added mass and no drag, zeta_dot must be Pinocchio's ABA with
    the buoyancy, thrust and joint torques as the applied generalized force."""
    base = usm_dyn.load_parameters()
    hydro = dataclasses.replace(base.hydro, C_a=0.0, C_d1=0.0, C_d4=0.0, C_dC=0.0, C_dL=0.0)
    usm = usm_dyn.load("thesis", params=dataclasses.replace(base, hydro=hydro))
    for _ in range(3):
        x = random_state(usm, rng)
        u_T, u_J = rng.normal(size=usm.n_thrusters), rng.normal(size=usm.n_joints)
        q_pin, v = usm.layout.to_pinocchio(x)
        tau = usm.thrust_matrix(x) @ u_T + np.concatenate([np.zeros(6), u_J]) - (usm.restoring(x) - _weight(usm, q_pin))
        expected = pin.aba(usm.pin_model, usm.pin_model.createData(), q_pin, v, tau)
        np.testing.assert_allclose(usm.forward_dynamics(x, u_T, u_J), expected, rtol=1e-9, atol=1e-9)


def _weight(usm, q_pin):
    return pin.computeGeneralizedGravity(usm.pin_model, usm.pin_model.createData(), q_pin)


# ---------------------------------------------------------------- Jacobians
def _body_twist_fd(placement_of, x, zeta, usm, h=1e-6):
    minus, plus = placement_of(advance(usm, x, zeta, -h)), placement_of(advance(usm, x, zeta, h))
    return pin.log6(minus.inverse() * plus).vector / (2 * h)


def test_link_jacobians_match_finite_differences(usm, rng):
    x = random_state(usm, rng)
    zeta = x[usm.layout.zeta]
    for i in range(usm.n_links):
        fd = _body_twist_fd(lambda y: link_placements(usm, y)[i], x, zeta, usm)
        np.testing.assert_allclose(usm.link_jacobian(x, i) @ zeta, fd, atol=1e-7)


def test_ee_jacobians_match_finite_differences(usm, rng):
    x = random_state(usm, rng)
    zeta = x[usm.layout.zeta]
    fd_body = _body_twist_fd(lambda y: ee_world(usm, y), x, zeta, usm)
    np.testing.assert_allclose(usm.ee_jacobian(x) @ zeta, fd_body, atol=1e-7)
    # J_w (thesis 2.26): inertial linear velocity and angular velocity.
    R = ee_world(usm, x).rotation
    h = 1e-6
    v_world = (
        ee_world(usm, advance(usm, x, zeta, h)).translation - ee_world(usm, advance(usm, x, zeta, -h)).translation
    ) / (2 * h)
    np.testing.assert_allclose(usm.ee_jacobian_world(x) @ zeta, np.concatenate([v_world, R @ fd_body[3:]]), atol=1e-7)


def test_ee_frame_is_at_the_head_of_the_last_link(usm, rng):
    x = random_state(usm, rng)
    p_last, R_last = usm.link_pose(x, usm.n_links - 1)
    ee = usm.ee_placement(x)
    np.testing.assert_allclose(ee.translation, p_last + R_last @ [usm.kinds[-1].length, 0, 0], atol=1e-12)
    np.testing.assert_allclose(ee.rotation, R_last, atol=1e-12)


def test_ee_pose_euler_angles_follow_thesis_2_5(usm, rng):
    x = random_state(usm, rng)
    phi, th, psi = usm.ee_pose(x)[3:]
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    Ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(Rx @ Ry @ Rz, ee_world(usm, x).rotation, atol=1e-12)


# --------------------------------------------------------- g and B by power
def reference_potential(usm, x):
    """Weight at r_g and buoyancy at r_b of every link (spec §2), from placements."""
    g = np.array(usm.params.environment.gravity)
    V = 0.0
    for M, kind in zip(link_placements(usm, x), usm.kinds):
        V -= kind.mass * g @ M.act(kind.com)  # weight
        V += kind.mass * g @ M.act(kind.cob)  # buoyancy of rho V = m, upwards
    return V


def test_restoring_is_the_gradient_of_the_potential(usm, rng):
    for _ in range(3):
        x = random_state(usm, rng)
        d = rng.normal(size=usm.nv)
        h = 1e-6
        dV = (reference_potential(usm, advance(usm, x, d, h)) - reference_potential(usm, advance(usm, x, d, -h))) / (
            2 * h
        )
        assert usm.restoring(x) @ d == pytest.approx(dV, rel=1e-6, abs=1e-7)
    assert usm.potential_energy(x) == pytest.approx(reference_potential(usm, x), rel=1e-12, abs=1e-9)


def test_restoring_vanishes_when_level(usm):
    # Level straight body: every centre of gravity right below its centre of buoyancy.
    x = usm.layout.pack([1, 2, 3], [1, 0, 0, 0], np.zeros(usm.n_joints), np.zeros(usm.nv))
    np.testing.assert_allclose(usm.restoring(x), 0, atol=1e-12)


def test_thrust_matrix_by_virtual_power(usm, rng):
    """``zeta^T B u_T`` equals the power of the thruster forces at the velocity
    of their points, both in the inertial frame, by finite differences."""
    x = random_state(usm, rng)
    zeta = x[usm.layout.zeta]
    u = rng.normal(size=usm.n_thrusters)
    points = [(i, t) for i, k in enumerate(usm.kinds) for t in k.thrusters]
    h = 1e-6
    plus, minus, here = (link_placements(usm, y) for y in (advance(usm, x, zeta, h), advance(usm, x, zeta, -h), x))
    power = 0.0
    for ui, (i, t) in zip(u, points):
        velocity = (plus[i].act(np.array(t.point)) - minus[i].act(np.array(t.point))) / (2 * h)
        power += ui * (here[i].rotation @ np.array(t.direction)) @ velocity
    assert zeta @ usm.thrust_matrix(x) @ u == pytest.approx(power, rel=1e-7)


# ---------------------------------------------------------------- drag
def spec_generalized_drag(usm, x, zeta_r, theta) -> np.ndarray:
    """``sum_i J_i^T d_i`` with each link's drag from :func:`spec_drag` (spec §3)."""
    rho, zeta, out = usm.params.environment.rho, x[usm.layout.zeta], np.zeros(usm.nv)
    for i, kind in enumerate(usm.kinds):
        if kind.hydrodynamic:
            J = usm.link_jacobian(x, i)
            out += J.T @ spec_drag(kind, usm.hydro, rho, J @ zeta, J @ zeta_r, theta)
    return out


def test_regressor_times_theta_is_the_spec_literal_drag(usm, rng):
    """``phi(x, zeta_r) theta`` (thesis 4.18-4.21) against the drag formulas of
    spec §3 written out above, for random drag coefficients: the regressor is
    linear in theta with the right columns, independently of ``damping``."""
    for _ in range(5):
        theta = rng.uniform(0, 2, 4)
        x = random_state(usm, rng, speed=1.0)
        for zr in (x[usm.layout.zeta], rng.normal(size=usm.nv)):
            expected = spec_generalized_drag(usm, x, zr, theta)
            np.testing.assert_allclose(
                usm.drag_regressor(x, zr) @ theta, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max()
            )


def test_damping_matches_spec_literal_reference(usm, rng):
    x = random_state(usm, rng, speed=1.0)
    for zr in (x[usm.layout.zeta], rng.normal(size=usm.nv)):
        np.testing.assert_allclose(
            usm.damping(x, zr), spec_generalized_drag(usm, x, zr, usm.theta), rtol=1e-12, atol=1e-10
        )


def test_drag_dissipates(usm, rng):
    for _ in range(10):
        x = random_state(usm, rng, speed=2.0)
        assert x[usm.layout.zeta] @ usm.damping(x) > 0


def test_crossflow_quadrature_converges_to_the_integral():
    """Gauss-Legendre strip integrals against adaptive quadrature of the same
    integrand, for a link turning about its mid-point: the normal velocity
    vanishes at s = l/2, where ``|w_n|`` has a kink, the hardest case."""
    base = usm_dyn.load_parameters()
    l = base.link_kinds["L"].length
    v, w, q, r = 0.3, -0.2, -0.2 / (l / 2), -0.3 / (l / 2)  # w_n(l/2) = 0
    zeta = [0.1, v, w, 0.0, q, r]
    k = base.environment.rho * base.link_kinds["L"].radius

    def integral(f):
        return quad(f, 0, l, epsabs=1e-13, limit=200, points=[l / 2])[0]

    speed = lambda s: np.hypot(v + s * r, w - s * q)  # noqa: E731
    exact = k * np.array(
        [
            integral(lambda s: speed(s) * (v + s * r)),
            integral(lambda s: speed(s) * (w - s * q)),
            -integral(lambda s: s * speed(s) * (w - s * q)),
            integral(lambda s: s * speed(s) * (v + s * r)),
        ]
    )
    errors = {}
    for nodes in (10, 40, 160):
        params = dataclasses.replace(base, hydro=dataclasses.replace(base.hydro, quadrature_nodes=nodes))
        model = usm_dyn.from_chain(("L", ""), theta=[0, 0, 1.0, 0], params=params)
        x = model.layout.pack([0, 0, 0], [1, 0, 0, 0], [], zeta)
        errors[nodes] = np.abs(model.damping(x)[[1, 2, 4, 5]] - exact).max() / np.abs(exact).max()
    # Measured relative errors: 2.4e-4 (10 nodes), 1.1e-6 (40), 4.3e-9 (160),
    # about h^4 despite the kink.
    assert errors[10] < 1e-3
    assert errors[160] < errors[40] < errors[10]
    assert errors[160] < 1e-7


def test_current_enters_through_relative_velocity(rng):
    """A link at rest in a current c feels the drag of the same link moving at
    -c in still water (spec §1)."""
    current = np.array([0.3, -0.2, 0.4])
    p = rng.normal(size=4)
    p /= np.linalg.norm(p)
    in_current = usm_dyn.from_chain(("L", ""), current=current)
    still = usm_dyn.from_chain(("L", ""))
    L = still.layout
    R = usm_dyn.plant.state.quaternion_to_rotation(p)
    at_rest = L.pack([0, 0, 0], p, [], np.zeros(6))
    moving = L.pack([0, 0, 0], p, [], np.concatenate([R.T @ -current, np.zeros(3)]))
    np.testing.assert_allclose(in_current.damping(at_rest), still.damping(moving), rtol=1e-12, atol=1e-14)
    assert np.abs(in_current.damping(at_rest)).max() > 1.0

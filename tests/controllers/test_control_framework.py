"""Control-framework blocks against finite differences, numpy's linear algebra
and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import advance, random_state

import usm_dyn
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.controllers.loop.kinematics import DifferentialIK, IKOptions, task_jacobian
from usm_dyn.controllers.loop.reference import ReferenceFilter, StepReference
from usm_dyn.controllers.loop.tracking import quaternion_error, tracking_errors
from usm_dyn.controllers.motion.aidc import AIDCGains
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamicsGains
from usm_dyn.controllers.motion.nrac import NRACGains
from usm_dyn.controllers.motion.sta import STA, STAGains
from usm_dyn.plant.state import euler_xyz, quaternion_from_euler_xyz, quaternion_to_rotation, rotation_to_quaternion


def moderate_state(usm, rng):
    """A random state whose end-effector pitch is far from the Euler singularity."""
    while True:
        x = random_state(usm, rng)
        if abs(usm.ee_pose(x)[4]) < 1.2:
            return x


def test_euler_closed_form_matches_scipy(rng):
    from scipy.spatial.transform import Rotation

    for R in Rotation.random(20, random_state=1).as_matrix():
        np.testing.assert_allclose(euler_xyz(R), Rotation.from_matrix(R).as_euler("XYZ"), atol=1e-12)
    for angles in np.random.default_rng(2).uniform(-3, 3, (20, 3)):
        x, y, z, w = Rotation.from_euler("XYZ", angles).as_quat()
        expected = np.sign(w) * np.array([w, x, y, z])
        np.testing.assert_allclose(quaternion_from_euler_xyz(angles), expected, atol=1e-12)


def test_task_jacobian_gives_euler_rates(thesis, rng):
    """``J(R_ee, q) zeta`` equals the finite-difference rate of ``eta_ee``: this
    fails if J_k,o^-1 is applied to the body angular velocity as thesis (2.25) prints."""
    for _ in range(3):
        x = moderate_state(thesis, rng)
        zeta = x[thesis.layout.zeta]
        h = 1e-6
        fd = (thesis.ee_pose(advance(thesis, x, zeta, h)) - thesis.ee_pose(advance(thesis, x, zeta, -h))) / (2 * h)
        J, _ = task_jacobian(thesis, x)
        np.testing.assert_allclose(J @ zeta, fd, atol=1e-7)


def test_ik_solutions_against_numpy(thesis, rng):
    x = moderate_state(thesis, rng)
    eta_dot = rng.normal(size=6)
    J, _ = task_jacobian(thesis, x)
    # Pseudo-inverse (3.2): the minimum-norm exact solution.
    zeta = DifferentialIK(thesis).solve(x, eta_dot)
    np.testing.assert_allclose(zeta, np.linalg.pinv(J) @ eta_dot, atol=1e-10)
    np.testing.assert_allclose(J @ zeta, eta_dot, atol=1e-10)
    # Weighted (3.4): minimises zeta^T W zeta, i.e. W^-1/2 pinv(J W^-1/2).
    w = rng.uniform(0.1, 5.0, thesis.nv)
    zeta_w = DifferentialIK(thesis, IKOptions(weights=w)).solve(x, eta_dot)
    Wm = np.diag(w**-0.5)
    np.testing.assert_allclose(zeta_w, Wm @ np.linalg.pinv(J @ Wm) @ eta_dot, atol=1e-10)
    # Damped least squares: argmin |J zeta - eta_dot|^2 + mu^2 |zeta|^2.
    mu = 0.3
    zeta_dls = DifferentialIK(thesis, IKOptions(damping=mu)).solve(x, eta_dot)
    lstsq = np.linalg.lstsq(
        np.vstack([J, mu * np.eye(thesis.nv)]), np.concatenate([eta_dot, np.zeros(thesis.nv)]), rcond=None
    )[0]
    np.testing.assert_allclose(zeta_dls, lstsq, atol=1e-10)


@pytest.mark.parametrize(
    "options", [IKOptions(), IKOptions(weights=tuple(np.linspace(0.5, 2, 14))), IKOptions(damping=0.2)]
)
def test_ik_derivative_matches_finite_differences(thesis, rng, options):
    """zeta_d(t) = IK(c(t), eta_dot(t)) along c_dot = zeta_d and eta_dot(t) = eta_dot + t eta_ddot."""
    ik = DifferentialIK(thesis, options)
    x = moderate_state(thesis, rng)
    eta_dot, eta_ddot = rng.normal(size=6), rng.normal(size=6)
    zeta_d, zeta_d_dot = ik.solve(x, eta_dot, eta_ddot)
    h = 1e-6

    def at(sign):
        xs = advance(thesis, x, zeta_d, sign * h)  # the configuration moves with the solution
        return ik.solve(xs, eta_dot + sign * h * eta_ddot)

    np.testing.assert_allclose(zeta_d_dot, (at(1) - at(-1)) / (2 * h), rtol=1e-6, atol=1e-6)


def test_quaternion_error_is_the_body_frame_rotation_error(rng):
    for _ in range(5):
        p, p_d = rng.normal(size=4), rng.normal(size=4)
        p, p_d = p / np.linalg.norm(p), p_d / np.linalg.norm(p_d)
        eta_t, eps_t = quaternion_error(p, p_d)
        R_err = quaternion_to_rotation(p).T @ quaternion_to_rotation(p_d)
        expected = rotation_to_quaternion(R_err)
        sign = 1.0 if eta_t >= 0 else -1.0
        np.testing.assert_allclose(sign * np.concatenate([[eta_t], eps_t]), expected, atol=1e-12)


def test_tracking_error_derivatives_match_finite_differences(thesis, rng):
    """y_tilde_dot and zeta_d_star_dot along x (moving with zeta) and x_d
    (moving with zeta_d, accelerating with zeta_d_dot)."""
    L = thesis.layout
    x, x_d = random_state(thesis, rng), random_state(thesis, rng)
    zeta_d_dot = rng.normal(size=thesis.nv)
    e = tracking_errors(L, x, x_d, zeta_d_dot)
    h = 1e-6

    def at(sign):
        xs = advance(thesis, x, x[L.zeta], sign * h)
        xds = advance(thesis, x_d, x_d[L.zeta], sign * h)
        xds[L.zeta] = x_d[L.zeta] + sign * h * zeta_d_dot
        return tracking_errors(L, xs, xds, zeta_d_dot)

    plus, minus = at(1), at(-1)
    np.testing.assert_allclose(e.y_tilde_dot, (plus.y_tilde - minus.y_tilde) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(e.zeta_d_star_dot, (plus.zeta_d_star - minus.zeta_d_star) / (2 * h), atol=1e-7)


def test_reference_filter_matches_closed_form_step_response():
    """4 eta'' + 3 eta' + 0.5 eta = 0.5 r has roots -1/4 and -1/2:
    eta(t) = r (1 - 2 e^{-t/4} + e^{-t/2}) from rest."""
    from scipy.integrate import solve_ivp

    filt = ReferenceFilter()
    r = np.array([2.0, 0, 3.0, 0, 0, -0.5])
    sol = solve_ivp(
        lambda t, f: np.concatenate([f[6:], filt.acceleration(f[:6], f[6:], r)]),
        (0, 20),
        np.zeros(12),
        t_eval=[5.0, 10.0, 20.0],
        rtol=1e-11,
        atol=1e-13,
    )
    for t, eta in zip(sol.t, sol.y[:6].T):
        np.testing.assert_allclose(eta, r * (1 - 2 * np.exp(-t / 4) + np.exp(-t / 2)), atol=1e-9)


def test_step_reference():
    ref = StepReference((2, 0, 3, 0, 0, -0.5), t_step=10.0)
    np.testing.assert_array_equal(ref(9.999), np.zeros(6))
    np.testing.assert_array_equal(ref(10.0), [2, 0, 3, 0, 0, -0.5])
    assert ref.breakpoints == (10.0,)


def test_allocation_reproduces_the_generalized_force(thesis, rng):
    alloc = ThrustAllocation()
    for _ in range(5):
        x = random_state(thesis, rng)
        B = thesis.thrust_matrix(x)
        tau = rng.normal(size=thesis.nv)
        a = alloc.allocate(B, tau)
        u_T, u_J, tau_c, cond = a.u_T, a.u_J, a.tau_c, a.cond
        np.testing.assert_allclose(B @ u_T + np.concatenate([np.zeros(6), u_J]), tau, atol=1e-9)
        np.testing.assert_allclose(u_T, np.linalg.pinv(B[:6]) @ tau[:6], atol=1e-10)  # minimum norm (3.7)
        assert cond == pytest.approx(np.linalg.cond(B[:6]), rel=1e-10)
        np.testing.assert_allclose(tau_c, np.concatenate([tau[:6], u_J]))


def test_sta_alpha_grows_only_outside_the_boundary(thesis, rng):
    from usm_dyn.controllers.base import ControlContext

    sta = STA(thesis, STAGains())
    L = thesis.layout
    x = random_state(thesis, rng)
    xc = sta.initial_state()
    for scale, grows in ((1e-4, False), (1.0, True)):
        x_d = x.copy()
        x_d[L.zeta] = x[L.zeta] + scale * rng.normal(size=thesis.nv) / 15.0  # s = lambda zeta_tilde
        e = tracking_errors(L, x, x_d, np.zeros(thesis.nv))
        out = sta.control(ControlContext(0.0, x, x_d, np.zeros(thesis.nv), e), xc)
        alpha_dot = out.xc_dot[thesis.nv :]
        inside = np.abs(out.s) <= sta.gains.alpha_m
        assert np.all(alpha_dot[inside] == 0.0)
        assert np.all(alpha_dot[~inside] == pytest.approx(0.5 * np.sqrt(0.5)))
        assert inside.all() != grows


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: InverseDynamicsGains(K_D=-np.eye(14), K_P=np.eye(14), Lambda=np.eye(14)),
            "K_D: expected a positive definite",
        ),
        (
            lambda: InverseDynamicsGains(K_D=np.eye(14), K_P=np.ones((14, 13)), Lambda=np.eye(14)),
            r"K_P: expected a square matrix",
        ),
        (
            lambda: InverseDynamicsGains(K_D=np.eye(14), K_P=np.eye(14), Lambda=np.triu(np.ones((14, 14)))),
            "Lambda: expected a symmetric",
        ),
        (
            lambda: AIDCGains.thesis(8).__class__(
                K_D=np.eye(14), K_P=np.eye(14), Lambda=np.eye(14), K_theta=np.diag([1, 1, 0, 1])
            ),
            "K_theta: expected a positive definite",
        ),
        (lambda: STAGains(lambda_=-15.0), r"lambda_: expected a number > 0"),
        (lambda: STAGains(alpha_m=0.0), r"alpha_m: expected a number > 0"),
        (lambda: NRACGains(f=(1, 2, 3)), r"f: expected 5 values, got 3"),
        (lambda: NRACGains(delta=(1e-3, 1e-3, 0, 1e-3, 1e-3)), r"delta: expected positive"),
    ],
)
def test_bad_gains_are_rejected_naming_the_gain(make, match):
    with pytest.raises(usm_dyn.ParameterError, match=match):
        make()


def test_gains_of_the_wrong_size_for_the_robot(thesis, gripper):
    from usm_dyn.controllers.motion.aidc import AIDC

    with pytest.raises(usm_dyn.ParameterError, match=r"K_D: expected a 15x15 matrix for this robot \(nv = 15\)"):
        AIDC(gripper, AIDCGains.thesis(8))


def test_the_limited_reference_starts_at_its_limit_in_closed_form_and_ends_where_the_thesis_does():
    """With an acceleration limit a (spec §11) the filter starts from rest at +-a exactly:
    eta = a t^2 / 2 while 0.5 r / 4 > a; it still settles at r (the limit acts only early)."""
    from scipy.integrate import solve_ivp

    from usm_dyn.controllers.loop.reference import THRUSTER_FOLLOWABLE, ReferenceFilterGains

    a = np.array(THRUSTER_FOLLOWABLE)
    filt = ReferenceFilter(ReferenceFilterGains(acceleration_limit=a))
    r = np.array([2.0, 0, 3.0, 0, 0, -0.5])
    sol = solve_ivp(
        lambda t, f: np.concatenate([f[6:], filt.acceleration(f[:6], f[6:], r)]),
        (0, 100),
        np.zeros(12),
        t_eval=[0.5, 100.0],
        rtol=1e-11,
        atol=1e-13,
        max_step=0.05,
    )
    moving = np.array([0, 2, 5])  # x, z and yaw ask more than the limit at the start
    np.testing.assert_allclose(sol.y[moving, 0], np.sign(r[moving]) * a[moving] * 0.5**2 / 2, rtol=1e-9)
    np.testing.assert_allclose(sol.y[:6, 1], r, atol=1e-6)
    accelerations = [filt.acceleration(f[:6], f[6:], r) for f in sol.y.T]
    assert np.all(np.abs(accelerations) <= a + 1e-15)

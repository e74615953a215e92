"""Interaction controllers (thesis ch. 5) against closed forms and finite
differences: the command filter, the impedance errors, the force law's
exact derivative and the desired wrench."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from usm_dyn.controllers.interaction.force import (
    ConstantWrench,
    ForceGains,
    PositionForceControl,
    RateForceControl,
    WrenchProfile,
)
from usm_dyn.controllers.interaction.impedance import ImpedanceControl, ImpedanceGains, impedance_errors
from usm_dyn.controllers.interaction.outer_loop import (
    CommandFilter,
    CommandFilterGains,
    FilteredPose,
    InteractionFeedback,
)
from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY
from usm_dyn.plant.contact import EndEffectorMotion
from usm_dyn.plant.state import rotation_from_euler_xyz


def test_command_filter_step_response_is_the_triple_pole_closed_form():
    """``(s + w)^-3 w^3``: ``c(t) = 1 - exp(-w t) (1 + w t + (w t)^2 / 2)``, and
    its states are the exact first and second derivatives."""
    w = 10.0
    f = CommandFilter(CommandFilterGains(w))
    u = np.array([1.0, -2.0, 0.5, 0.1, 0.0, 3.0])
    t_eval = np.array([0.05, 0.2, 0.6])
    sol = solve_ivp(
        lambda t, s: f.rates(s, u), (0, 0.6), f.initial_state(np.zeros(6)), rtol=1e-11, atol=1e-12, t_eval=t_eval
    )
    wt = w * t_eval
    shape = 1 - np.exp(-wt) * (1 + wt + wt**2 / 2)
    shape_dot = w * np.exp(-wt) * wt**2 / 2
    shape_ddot = w**2 * np.exp(-wt) * (wt - wt**2 / 2)
    c, c1, c2 = (sol.y[k * 6 : (k + 1) * 6] for k in range(3))
    np.testing.assert_allclose(c, np.outer(u, shape), atol=1e-8)
    np.testing.assert_allclose(c1, np.outer(u, shape_dot), atol=1e-7)
    np.testing.assert_allclose(c2, np.outer(u, shape_ddot), atol=1e-6)


def test_impedance_errors_for_a_pure_roll_offset():
    """A roll error delta gives the quaternion error ``sin(delta/2)`` about x,
    both ways round, and ``v_tilde`` is the plain velocity difference."""
    delta = 0.3
    motion = EndEffectorMotion(
        np.array([0.1, 0.0, -0.2]), rotation_from_euler_xyz([0.2, 0, 0]), np.array([0.01, 0.0, 0.0, 0.05, 0.0, 0.0])
    )
    eta_star = np.array([0.0, 0.0, 0.0, 0.2 + delta, 0.0, 0.0])
    eta_star_dot = np.array([0.0, 0.02, 0.0, 0.1, 0.0, 0.0])
    eta_tilde, v_tilde = impedance_errors(eta_star, eta_star_dot, motion)
    np.testing.assert_allclose(eta_tilde, [-0.1, 0.0, 0.2, np.sin(delta / 2), 0, 0], atol=1e-14)
    np.testing.assert_allclose(v_tilde, [-0.01, 0.02, 0.0, 0.05, 0, 0], atol=1e-14)
    eta_star[3] = 0.2 - delta
    assert impedance_errors(eta_star, eta_star_dot, motion)[0][3] == pytest.approx(-np.sin(delta / 2))


def test_impedance_orientation_error_is_in_the_inertial_frame():
    """For small errors ``eps_tilde`` is half the rotation vector that takes
    the end-effector to the target, expressed in the inertial frame."""
    R = rotation_from_euler_xyz([0.4, -0.3, 1.1])
    small = np.array([1e-4, -2e-4, 3e-4])
    from scipy.spatial.transform import Rotation

    R_target = Rotation.from_rotvec(small).as_matrix() @ R  # rotated about inertial axes
    eta_star = np.concatenate([np.zeros(3), Rotation.from_matrix(R_target).as_euler("XYZ")])
    eta_tilde, _ = impedance_errors(eta_star, np.zeros(6), EndEffectorMotion(np.zeros(3), R, np.zeros(6)))
    np.testing.assert_allclose(eta_tilde[3:], small / 2, rtol=1e-6, atol=1e-12)


def feedback(eta_ee, h_m=None):
    R = rotation_from_euler_xyz(eta_ee[3:])
    return InteractionFeedback(
        EndEffectorMotion(eta_ee[:3].copy(), R, np.zeros(6)), np.zeros(6) if h_m is None else h_m
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: ImpedanceControl(),
        lambda: PositionForceControl(WrenchProfile((0, 0, 0, 6, 0, 0), 1, 1, 3, 1)),
        lambda: RateForceControl(WrenchProfile((0, 0, 0, 6, 0, 0), 1, 1, 3, 1)),
    ],
    ids=["ic", "fc-position", "fc-rate"],
)
def test_outer_loops_start_bumpless(make):
    """At t = 0, at rest, with the reference (or zero wrench) where the
    end-effector is, the law's output is the end-effector pose."""
    outer = make()
    eta0 = np.array([0.3, -0.2, 0.1, 0.05, -0.02, 0.4])
    s0 = outer.initial_state(eta0)
    ref = FilteredPose(eta0, np.zeros(6), np.zeros(6))
    _, signals = outer.rates(0.0, s0, ref, feedback(eta0))
    np.testing.assert_allclose(signals["eta_ee_outer"], eta0, atol=1e-12)
    np.testing.assert_allclose(outer.command(s0)[0], eta0)


def test_pose_form_rate_is_the_derivative_of_its_output_at_a_steady_measurement(rng):
    """``eta*_dot = K_P h_d_dot + K_I h_tilde`` against central differences of
    ``eta*`` along the command and the integral state, with the measurement
    held (its own rate is left out on purpose, thesis 5.4.1)."""
    fc = PositionForceControl(WrenchProfile((1, 0, 0, 6, 0, 0), 1.0, 2.0, 4.0, 2.0))
    assert fc.force_gains.K_P[3, 3] == 0.15 and fc.force_gains.K_I[0, 0] == 0.48  # (5.8)
    chi = rng.normal(size=6)
    h_m = rng.normal(size=6)
    eta_ee = np.zeros(6)
    t, dt = 1.7, 1e-6

    def target(t, chi):
        return fc.target(fc.parameters(), chi, None, feedback(eta_ee, h_m), fc.exogenous(t), NUMPY)

    _, rate, chi_dot, _ = target(t, chi)
    plus = target(t + dt, chi + dt * chi_dot)[0]
    minus = target(t - dt, chi - dt * chi_dot)[0]
    np.testing.assert_allclose(rate, (plus - minus) / (2 * dt), rtol=1e-6, atol=1e-8)


def test_rate_form_integrates_to_the_closed_form_under_a_constant_error():
    """Spec §6: ``d/dt eta* = K_P h_tilde + K_I int h_tilde``. With the
    measurement held, h_tilde is constant and ``eta*(t) = eta*(0) + K_P
    h_tilde t + K_I h_tilde t^2 / 2``; the law's own states, integrated,
    must give exactly that, and its rate output must be the derivative."""
    from scipy.integrate import solve_ivp

    fc = RateForceControl(ConstantWrench((1.0, 0, -2.0, 6.0, 0, 0.5)))
    g = fc.force_gains
    eta0 = np.array([0.3, -0.2, 0.1, 0.05, -0.02, 0.4])
    h_m = np.array([0.5, 0.1, 0.0, 2.0, -1.0, 0.0])
    h_tilde = np.array(fc.wrench(0.0)[0]) - h_m
    fb = feedback(eta0, h_m)
    state0 = fc.initial_law_state(eta0)[6:]

    def rates(t, s):
        return fc.target(fc.parameters(), s, None, fb, fc.exogenous(t), NUMPY)[2]

    T = 3.0
    sol = solve_ivp(rates, (0, T), state0, rtol=1e-12, atol=1e-14)
    eta_T, rate_T, _, _ = fc.target(fc.parameters(), sol.y[:, -1], None, fb, fc.exogenous(T), NUMPY)
    np.testing.assert_allclose(eta_T, eta0 + g.K_P @ h_tilde * T + g.K_I @ h_tilde * T**2 / 2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rate_T, g.K_P @ h_tilde + g.K_I @ h_tilde * T, rtol=1e-9, atol=1e-12)


def test_wrench_profile_is_smooth_and_its_impulse_is_its_integral():
    w = WrenchProfile((0, 0, 0, 6.0, 0, 0), t_rise=10.0, rise_time=10.0, t_fall=73.75, fall_time=10.0)
    value = lambda t: w(t)[0][3]  # noqa: E731
    total = sum(quad(value, a, b)[0] for a, b in zip((0, 10, 20, 73.75, 83.75), (10, 20, 73.75, 83.75, 100)))
    assert w.impulse()[3] == pytest.approx(total, rel=1e-10)
    assert w.impulse()[3] == pytest.approx(450 * 0.85)
    for t in (12.0, 15.0, 78.0, 80.0):
        fd = (value(t + 1e-6) - value(t - 1e-6)) / 2e-6
        assert w(t)[1][3] == pytest.approx(fd, rel=1e-6)
    for t in w.breakpoints:  # continuous value and rate at every breakpoint (C1)
        assert value(t - 1e-9) == pytest.approx(value(t + 1e-9), abs=1e-7)
        assert w(t - 1e-9)[1][3] == pytest.approx(w(t + 1e-9)[1][3], abs=1e-6)
    assert value(50.0) == 6.0 and value(5.0) == 0.0 and value(90.0) == 0.0


def test_interaction_gains_are_validated():
    with pytest.raises(ParameterError, match="K_S"):
        ImpedanceGains(K_S=(1, 1, 1, 1, 1, -1))
    with pytest.raises(ParameterError, match="K_I"):
        ForceGains(K_P=np.ones(6), K_I=np.ones((3, 3)))
    with pytest.raises(ParameterError, match="bandwidth"):
        CommandFilterGains(0.0)
    with pytest.raises(ParameterError, match="t_fall"):
        WrenchProfile((0, 0, 0, 1, 0, 0), t_rise=5.0, rise_time=2.0, t_fall=6.0, fall_time=1.0)


def test_ramp_reference_values():
    """Spec §6's roll ramp: 0 up to 10 s, linear to pi/4 at 70 s, then held."""
    from usm_dyn.controllers.loop.reference import RampReference

    r = RampReference((0, 0, 0, np.pi / 4, 0, 0), 10.0, 70.0, before=(0.1, 0, 0, 0, 0, 0))
    np.testing.assert_array_equal(r(0.0), [0.1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(r(10.0), [0.1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(r(25.0), [0.075, 0, 0, np.pi / 16, 0, 0], rtol=1e-15)
    np.testing.assert_allclose(r(70.0), [0, 0, 0, np.pi / 4, 0, 0], atol=1e-16)
    np.testing.assert_allclose(r(1e6), [0, 0, 0, np.pi / 4, 0, 0], atol=1e-16)
    assert r.breakpoints == (10.0, 70.0)
    with pytest.raises(ParameterError, match="t_start < t_end"):
        RampReference((0,) * 6, 5.0, 5.0)


def test_impedance_law_is_5_2_on_its_own(rng):
    """``u = K_S eta_tilde + K_D v_tilde + K_I int eta_tilde`` with the errors of
    (5.3)-(5.4), and the law's state derivative is ``eta_tilde``."""
    gains = ImpedanceGains()
    ic = ImpedanceControl(gains)
    motion = EndEffectorMotion(
        rng.normal(size=3) * 0.1, rotation_from_euler_xyz([0.1, -0.2, 0.3]), rng.normal(size=6) * 0.1
    )
    ref = FilteredPose(np.array([0.2, 0.0, -0.1, 0.15, -0.25, 0.35]), rng.normal(size=6) * 0.1, np.zeros(6))
    integral = rng.normal(size=6) * 0.01
    fb = InteractionFeedback(motion, np.zeros(6))
    u, state_dot, signals = ic.law(0.0, integral, ref, fb)
    eta_tilde, v_tilde = impedance_errors(ref.eta, ref.eta_dot, motion)
    np.testing.assert_allclose(
        u, np.diag(gains.K_S) * eta_tilde + np.diag(gains.K_D) * v_tilde + np.diag(gains.K_I) * integral, rtol=1e-14
    )
    np.testing.assert_allclose(state_dot, eta_tilde, rtol=1e-15)
    np.testing.assert_array_equal(signals["eta_ee_d_star"], ref.eta)

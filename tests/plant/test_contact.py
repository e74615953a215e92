"""The valve, the wall and the force/torque sensor (thesis 2.48-2.50, spec §6)
against finite differences, energy conservation and closed forms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state
from scipy.integrate import solve_ivp

from usm_dyn.errors import ParameterError, StateError, UsmError
from usm_dyn.plant.contact import (
    Contact,
    EndEffectorMotion,
    Valve,
    ValveParameters,
    Wall,
    WallParameters,
    thesis_valve_contact,
)
from usm_dyn.plant.sensor import ForceTorqueSensor, SensorParameters


def ee_angular_velocity(usm, x) -> np.ndarray:
    """The end-effector's angular velocity in the inertial frame from a fresh
    Pinocchio pass (``getFrameVelocity``), not through the model's Jacobian."""
    q_pin, v = usm.layout.to_pinocchio(x)
    data = usm.pin_model.createData()
    pin.forwardKinematics(usm.pin_model, data, q_pin, v)
    pin.updateFramePlacements(usm.pin_model, data)
    return pin.getFrameVelocity(usm.pin_model, data, usm.ee_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).angular


def with_zeta(usm, x, zeta):
    y = x.copy()
    y[usm.layout.zeta] = zeta
    return y


def test_valve_inertia_in_mass_matrix_is_the_hessian_of_its_kinetic_energy(gripper, rng):
    """``J_w^T Lambda J_w`` against central second differences of
    ``1/2 J_v w^2`` over zeta, with ``w`` from Pinocchio's frame velocity."""
    valve = Valve()
    J_v, axis = valve.params.J_v, np.array(valve.params.axis)
    for _ in range(3):
        x = random_state(gripper, rng)
        added = gripper.mass_matrix(x, ee_inertia=valve.inertia()) - gripper.mass_matrix(x)

        def energy(zeta):
            return 0.5 * J_v * (axis @ ee_angular_velocity(gripper, with_zeta(gripper, x, zeta))) ** 2

        zeta, h, nv = x[gripper.layout.zeta], 1e-3, gripper.nv
        H = np.zeros((nv, nv))
        E = np.eye(nv) * h
        for i in range(nv):
            for j in range(nv):
                H[i, j] = (
                    energy(zeta + E[i] + E[j])
                    - energy(zeta + E[i] - E[j])
                    - energy(zeta - E[i] + E[j])
                    + energy(zeta - E[i] - E[j])
                ) / (4 * h * h)
        np.testing.assert_allclose(added, H, atol=1e-7 * np.abs(H).max())
        assert np.abs(added).max() > 0.1  # the valve is felt: 3 kg m^2 on the gripper joint
        # ... and the energy it stores is the model's own valve term
        assert valve.kinetic_energy(EndEffectorMotion.of(gripper, x)) == pytest.approx(energy(zeta), rel=1e-12)


def test_valve_forward_dynamics_satisfies_2_48_with_the_valve_moment(gripper, rng):
    """The acceleration with the valve inertia in M must satisfy thesis (2.48)
    with ``h_ee = Lambda a_ee + wrench``, where ``a_ee`` is the finite-difference
    rate of the end-effector twist along that very motion (no inertia in M then)."""
    contact = thesis_valve_contact()
    L = gripper.layout
    for _ in range(3):
        x = random_state(gripper, rng)
        u_T, u_J = rng.normal(0, 20, gripper.n_thrusters), rng.normal(0, 5, gripper.n_joints)
        motion = EndEffectorMotion.of(gripper, x)
        wrench = contact.wrench(0.0, motion)
        x_dot = gripper.state_derivative(x, u_T, u_J, wrench, contact.inertia, gamma=0.0)
        h = 1e-6
        twists = []
        for sign in (1, -1):
            y = x + sign * h * x_dot
            y[L.p] /= np.linalg.norm(y[L.p])
            twists.append(gripper.ee_velocity_world(y))
        a_ee = (twists[0] - twists[1]) / (2 * h)
        h_true = contact.true_wrench(wrench, a_ee)
        zeta_dot_plain = gripper.forward_dynamics(x, u_T, u_J, h_true)
        np.testing.assert_allclose(x_dot[L.zeta], zeta_dot_plain, atol=1e-6 * np.abs(zeta_dot_plain).max())


def test_energy_is_conserved_with_a_frictionless_valve(gripper, rng):
    """No drag, no valve friction, no wall: robot energy plus the valve's
    ``1/2 J_v w^2`` stays constant along a passive run."""
    usm = gripper.replace(theta=[0.0, 0.0, 0.0, 0.0])
    valve = Valve(ValveParameters(k_mu=0.0))
    x0 = random_state(usm, rng, speed=0.3)
    zeros = (np.zeros(usm.n_thrusters), np.zeros(usm.n_joints))

    def unit(x):
        x = x.copy()
        x[usm.layout.p] /= np.linalg.norm(x[usm.layout.p])
        return x

    def rhs(t, x):
        x = unit(x)
        w = valve.wrench(t, EndEffectorMotion.of(usm, x))
        return usm.state_derivative(x, *zeros, w, valve.inertia(), gamma=0.0)

    sol = solve_ivp(rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    robot = np.array([usm.kinetic_energy(unit(x)) + usm.potential_energy(unit(x)) for x in sol.y.T])
    valve_ke = np.array([valve.kinetic_energy(EndEffectorMotion.of(usm, unit(x))) for x in sol.y.T])
    scale = usm.kinetic_energy(x0)
    total = robot + valve_ke
    assert np.abs(total - total[0]).max() < 1e-7 * scale
    # the robot alone exchanges energy with the valve: the valve's inertia is really there
    assert np.abs(robot - robot[0]).max() > 100 * 1e-7 * scale


def test_wall_is_unilateral_and_pushes_the_robot_back():
    wall = Wall(WallParameters(k=20.0))
    R = np.eye(3)
    past = EndEffectorMotion(np.array([0.01, 0.3, -0.2]), R, np.zeros(6))
    back = EndEffectorMotion(np.array([-0.01, 0.0, 0.0]), R, np.zeros(6))
    np.testing.assert_allclose(wall.wrench(0.0, past), [0.2, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(wall.wrench(0.0, back), np.zeros(6))
    assert wall.penetration(back) == pytest.approx(-0.01)


def test_end_effector_wrench_enters_2_48_in_the_inertial_frame(gripper, rng):
    """At a state whose end-effector is rotated (so an inertial and a body-frame
    wrench differ), a wrench h_ee changes the acceleration by exactly
    ``-M^-1 J_w^T h`` with ``J_w`` Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian."""
    x = random_state(gripper, rng)
    R_ee = gripper.ee_placement(x).rotation
    assert np.abs(R_ee - np.eye(3)).max() > 0.3
    q_pin, _ = gripper.layout.to_pinocchio(x)
    data = gripper.pin_model.createData()
    pin.computeJointJacobians(gripper.pin_model, data, q_pin)
    pin.updateFramePlacements(gripper.pin_model, data)
    J_w = pin.getFrameJacobian(gripper.pin_model, data, gripper.ee_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    h = np.array([5.0, -2.0, 1.0, 0.5, 3.0, -1.0])
    delta = gripper.forward_dynamics(x, h_ee=h) - gripper.forward_dynamics(x)
    expected = -np.linalg.solve(gripper.mass_matrix(x), J_w.T @ h)
    np.testing.assert_allclose(delta, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
    # the same numbers read as a body-frame wrench would give another answer
    body = np.concatenate([R_ee @ h[:3], R_ee @ h[3:]])
    assert np.abs(-np.linalg.solve(gripper.mass_matrix(x), J_w.T @ body) - delta).max() > 1e-3 * np.abs(delta).max()


def test_stuck_valve_locks_elastically_at_the_angle_it_had_when_it_stuck():
    """Spec §6: from the stuck time, h_v = J_v w_dot + k_mu w + k_lock (phi - phi_stick)."""
    from scipy.spatial.transform import Rotation

    valve = Valve(ValveParameters(stuck_time=30.0))
    assert valve.params.k_lock == 1000.0 and valve.breakpoints == (30.0,)

    def at(roll, rate=0.0):
        R = Rotation.from_rotvec([roll, 0.0, 0.0]).as_matrix()
        return EndEffectorMotion(np.zeros(3), R, np.array([0, 0, 0, rate, 0.5, 0.5]))

    state = {}  # a run's: the valve itself never changes
    valve.on_breakpoint(0.0, at(0.1), state)  # not stuck yet: nothing latched
    assert Valve.lock_angle(state) is None
    np.testing.assert_allclose(valve.wrench(29.999, at(0.3, 0.01), state), [0, 0, 0, 4.5, 0, 0])
    valve.on_breakpoint(30.0, at(0.3), state)
    assert Valve.lock_angle(state) == pytest.approx(0.3)
    # at rest, the lock alone: 1000 N m/rad times the turn past the lock angle
    np.testing.assert_allclose(valve.wrench(50.0, at(0.302), state), [0, 0, 0, 2.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(valve.wrench(50.0, at(0.297, 0.01), state), [0, 0, 0, 4.5 - 3.0, 0, 0], atol=1e-9)
    valve.on_breakpoint(60.0, at(0.5), state)  # latched once
    assert Valve.lock_angle(state) == pytest.approx(0.3)
    with pytest.raises(UsmError, match="never latched"):
        valve.wrench(31.0, at(0.3), {})  # another run's state: nothing latched there


def test_a_stuck_valve_run_latches_the_lock_angle_at_the_stuck_time():
    """The lock moment at rest equals k_lock (phi - phi_stick) along a run:
    the integration restarts at the stuck time and the valve latches there."""
    from usm_dyn.experiments.thesis_valve import ValveTask, valve_loop

    loop, x0 = valve_loop("ic", task=ValveTask(ramp_start=0.0, ramp_end=1.0, stuck_time=0.5), stuck=True)
    run = loop.run(x0, 1.0, method="BDF", rtol=1e-6, atol=1e-8, dt_out=0.002)
    angle = run.signals["valve_angle"]
    lock_angle = run.meta["contact"][0]["lock_angle"]
    np.testing.assert_allclose(lock_angle, angle[np.argmin(np.abs(run.t - 0.5))], atol=1e-12)
    # the recorded moment less its inertial and viscous parts (w from the
    # end-effector's twist, w_dot by differences) is the lock's
    w = np.array([EndEffectorMotion.of(loop.plant, x).twist_world[3] for x in run.x])
    lock = run.signals["h_ee"][:, 3] - 3.0 * np.gradient(w, run.t) - 450.0 * w
    late = (run.t > 0.6) & (run.t < 0.99)
    expected = 1000.0 * (angle[late] - lock_angle)
    assert np.abs(expected).max() > 1e-3  # the lock is loaded
    np.testing.assert_allclose(lock[late], expected, atol=0.02 * np.abs(expected).max())
    np.testing.assert_allclose(lock[(run.t > 0.01) & (run.t < 0.49)], 0.0, atol=0.02 * np.abs(expected).max())


def test_contact_parameters_are_validated():
    with pytest.raises(ParameterError, match="J_v"):
        ValveParameters(J_v=-1.0)
    with pytest.raises(ParameterError, match="axis"):
        ValveParameters(axis=(0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="stiffness"):
        WallParameters(k=float("nan"))
    with pytest.raises(ParameterError, match="distinct"):
        Contact([Wall(), Wall()])
    with pytest.raises(ParameterError, match="noise_std"):
        SensorParameters(noise_std=(1.0, 2.0))
    with pytest.raises(ParameterError, match="time_constant"):
        SensorParameters(time_constant=0.0)


def test_ee_inertia_is_validated(gripper, rng):
    x = random_state(gripper, rng)
    with pytest.raises(StateError, match="6x6"):
        gripper.forward_dynamics(x, ee_inertia=np.eye(3))
    with pytest.raises(StateError, match="semi-definite"):
        gripper.forward_dynamics(x, ee_inertia=-np.eye(6))


# ------------------------------------------------------------------ sensor
def test_sensor_low_pass_matches_the_first_order_step_response():
    """A constant true wrench: ``h_m(t) = h (1 - exp(-t / tau_s))``."""
    sensor = ForceTorqueSensor(SensorParameters(time_constant=0.05))
    h = np.array([1.0, -2.0, 0.5, 6.0, 0.0, -1.0])
    sol = solve_ivp(
        lambda t, s: sensor.rate(t, h, s),
        (0.0, 0.2),
        sensor.initial_state(),
        rtol=1e-10,
        atol=1e-12,
        t_eval=[0.05, 0.2],
    )
    expected = np.outer(1 - np.exp(-sol.t / 0.05), h).T
    np.testing.assert_allclose(sol.y, expected, atol=1e-8)


def test_sensor_noise_is_seeded_white_and_reproducible():
    params = SensorParameters(noise_std=(0.1, 0.1, 0.1, 0.05, 0.05, 0.05), seed=7)
    a, b = ForceTorqueSensor(params), ForceTorqueSensor(params)
    other = ForceTorqueSensor(SensorParameters(noise_std=params.noise_std, seed=8))
    times = np.linspace(0.0, 50.0, 5001)  # the sample times, period 0.01 s
    # read b backwards: the samples do not depend on the order of the calls
    na = np.array([a.noise(t) for t in times])
    nb = np.array([b.noise(t) for t in times[::-1]])[::-1]
    np.testing.assert_array_equal(na, nb)
    assert np.abs(na - np.array([other.noise(t) for t in times])).max() > 0.1
    # white at the sample times: the given standard deviation, no lag-1 correlation
    np.testing.assert_allclose(na.std(axis=0), params.noise_std, rtol=0.05)
    lag1 = np.mean(na[1:] * na[:-1], axis=0) / na.var(axis=0)
    assert np.abs(lag1).max() < 0.05
    # continuous between the samples (linear interpolation), so an adaptive solver can step
    assert np.allclose(a.noise(0.015), 0.5 * (a.noise(0.01) + a.noise(0.02)))
    np.testing.assert_array_equal(ForceTorqueSensor().noise(3.3), np.zeros(6))


def test_valve_angle_is_the_end_effector_rotation_about_the_valve_axis():
    """Twist angle about x: exact for a pure roll, insensitive to a small swing
    to first order, and its rate is ``w`` (finite differences along a motion)."""
    from usm_dyn.plant.state import rotation_from_euler_xyz

    valve = Valve()
    at = lambda R, omega=np.zeros(3): EndEffectorMotion(np.zeros(3), R, np.r_[np.zeros(3), omega])  # noqa: E731
    assert valve.angle(at(rotation_from_euler_xyz([0.7, 0, 0]))) == pytest.approx(0.7, abs=1e-14)
    assert valve.angle(at(rotation_from_euler_xyz([-2.5, 0, 0]))) == pytest.approx(-2.5, abs=1e-14)
    swung = rotation_from_euler_xyz([0.7, 1e-4, -2e-4])
    assert valve.angle(at(swung)) == pytest.approx(0.7, abs=1e-7)
    omega = np.array([0.3, 1e-4, -1e-4])
    from scipy.spatial.transform import Rotation

    step = lambda h: Rotation.from_rotvec(h * omega).as_matrix() @ swung  # noqa: E731  (inertial-frame omega)
    rate = (valve.angle(at(step(1e-6))) - valve.angle(at(step(-1e-6)))) / 2e-6
    assert rate == pytest.approx(valve.angular_rate(at(swung, omega)), rel=1e-3)

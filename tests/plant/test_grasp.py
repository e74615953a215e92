"""The realistic grasp of spec §12 against closed forms, the integrator's event times and energy
conservation: the grip's wrench at rest, its slip exactly at ``m_max``, its opening exactly at
``d_max``, a re-grasp only once its condition has held for 0.2 s, and no energy made or lost by
a frictionless valve held by an undamped grip."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_state
from scipy.integrate import solve_ivp

from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY
from usm_dyn.plant.contact import EndEffectorMotion, twist_rate_gradient, valve_angle
from usm_dyn.plant.grasp import GRIP_ENGAGED, GRIP_OPEN, GRIP_SLIPPING, Grasp, GraspParameters
from usm_dyn.simulation.integrators import integrate


def _rolled(angle: float) -> np.ndarray:
    """The rotation by ``angle`` [rad] about inertial x (the valve axis)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _motion(position=(0.0, 0.0, 0.0), roll=0.0, velocity=(0.0, 0.0, 0.0), roll_rate=0.0) -> EndEffectorMotion:
    return EndEffectorMotion(np.array(position, float), _rolled(roll), np.array([*velocity, roll_rate, 0.0, 0.0]))


ENGAGED = {"grip_on": 1.0}


def _open() -> dict:
    """A run's grasp state with the grip open from t = 0."""
    return {"grip_on": 0.0, "switches": [(0.0, 0.0, 0.0)]}


def test_at_rest_the_grip_is_two_springs_between_the_end_effector_and_the_handle():
    grasp = Grasp()
    g = grasp.params
    offset, roll, valve = np.array([0.004, -0.002, 0.001]), 0.03, 0.01  # [m], [rad], [rad]
    w = grasp.wrench(0.0, _motion(offset, roll), ENGAGED, np.array([valve, 0.0, 0.0]))
    np.testing.assert_allclose(w[:3], g.k_p * offset, rtol=1e-12)
    np.testing.assert_allclose(w[3:], [g.k_g * (roll - valve), 0, 0], rtol=1e-12)  # 4 N m < m_max
    # and the valve feels that moment: J_v w_v_dot = m_g (at rest, no friction, no lock)
    rates = grasp.rates_expression(
        grasp.parameters,
        _motion(offset, roll),
        grasp.time_inputs(0, ENGAGED),
        np.array([valve, 0, 0]),
        NUMPY,
    )
    np.testing.assert_allclose(rates, [0.0, g.k_g * (roll - valve) / g.J_v, 0.0], rtol=1e-12)
    # an open grip transmits nothing
    assert not np.any(grasp.wrench(0.0, _motion(offset, roll), _open(), np.array([valve, 0.0, 0.0])))


def test_the_roll_rate_gradient_is_the_derivative_of_the_valve_angle(rng):
    """``d/dt valve_angle(R) = g . omega`` against a central difference along ``R(t) = exp(omega t) R``,
    at rotations far from a pure roll (where ``g`` differs from the axis)."""
    from scipy.spatial.transform import Rotation

    axis = np.array([1.0, 0.0, 0.0])
    for _ in range(5):
        R = Rotation.from_rotvec(rng.normal(scale=0.8, size=3)).as_matrix()
        omega, h = rng.normal(size=3), 1e-6
        step = Rotation.from_rotvec(omega * h).as_matrix()
        numeric = (valve_angle(axis, step @ R) - valve_angle(axis, step.T @ R)) / (2 * h)
        assert twist_rate_gradient(axis, R) @ omega == pytest.approx(numeric, rel=1e-7, abs=1e-9)
    np.testing.assert_allclose(twist_rate_gradient(axis, _rolled(0.7)), axis, atol=1e-15)


def test_the_grip_slips_exactly_at_m_max():
    grasp = Grasp()
    g = grasp.params
    below = (g.m_max - 1e-9) / g.k_g  # a relative roll just short of the limit [rad]
    for rel, slipping in ((below, False), (2 * below, True), (-3 * below, True)):
        motion, xs = _motion(roll=rel), np.zeros(3)
        moment = grasp.wrench(0.0, motion, ENGAGED, xs)[3]
        signals = grasp.signals(motion, xs, grasp.time_inputs(0.0, ENGAGED))
        rates = grasp.rates_expression(
            grasp.parameters,
            motion,
            grasp.time_inputs(0, ENGAGED),
            xs,
            NUMPY,
        )
        if slipping:
            assert moment == pytest.approx(np.sign(rel) * g.m_max, rel=1e-15)
            assert rates[2] == pytest.approx((g.k_g * rel - np.sign(rel) * g.m_max) / g.d_g, rel=1e-12)
            assert signals["grip_state"] == GRIP_SLIPPING
        else:
            assert moment == pytest.approx(g.k_g * rel, rel=1e-12) and rates[2] == 0.0
            assert signals["grip_state"] == GRIP_ENGAGED


def _sliding(grasp, velocity, turn_at=None):
    """A run of the end-effector alone at ``velocity`` [m/s] along x from ``position``, the valve
    still: ``z = [p_x, phi_v, w_v, delta]``; it reverses at ``turn_at`` [s]."""
    state = {}

    def observe(z):
        return _motion((z[0], 0.0, 0.0), velocity=(velocity[0], 0.0, 0.0)), z[1:]

    def rhs(t, z):
        v = velocity[0]
        return np.array([v, 0.0, 0.0, 0.0])

    def on_segment(t, z):
        if turn_at is not None and t >= turn_at - 1e-12:
            velocity[0] = abs(velocity[0])
        grasp.on_breakpoint(t, observe(z)[0], state, z[1:])

    return state, observe, rhs, on_segment


def test_the_grip_opens_exactly_at_d_max():
    grasp = Grasp()
    velocity = [0.01]
    state, observe, rhs, on_segment = _sliding(grasp, velocity)
    integrate(
        rhs,
        np.zeros(4),
        5.0,
        "RK45",
        1e-10,
        1e-12,
        np.inf,
        0.1,
        on_segment=on_segment,
        events=lambda t, z: grasp.events(t, state, observe, observe(z)),
    )
    assert state["grip_on"] == 0.0
    assert state["openings"] == [pytest.approx(grasp.params.d_max / 0.01, abs=1e-9)]


@pytest.mark.parametrize("turn_at, closes", [(1.55, False), (1.8, True)])
def test_the_grip_closes_only_once_its_condition_has_held_for_its_hold_time(turn_at, closes):
    """Open, 2 cm off, approaching at 1 cm/s: within 5 mm from t = 1.5 s. Turning back at
    1.55 s leaves the window at 1.6 s (held 0.1 s): no closing; turning at 1.8 s, it closes at 1.7 s."""
    grasp = Grasp()
    velocity = [-0.01]
    state, observe, rhs, on_segment = _sliding(grasp, velocity, turn_at)
    state.update(_open())
    z0 = np.array([0.02, 0.0, 0.0, 0.0])
    integrate(
        rhs,
        z0,
        3.0,
        "RK45",
        1e-10,
        1e-12,
        np.inf,
        0.1,
        breakpoints=(turn_at,),
        on_segment=on_segment,
        events=lambda t, z: grasp.events(t, state, observe, observe(z)),
    )
    if closes:
        assert state["closings"] == [pytest.approx(1.5 + grasp.params.regrasp_hold, abs=1e-9)]
        assert Grasp.grip_at(state, 3.0) == (1.0, pytest.approx(0.0)) and Grasp.grip_at(state, 1.6) == (0.0, 0.0)
    else:
        assert "closings" not in state and Grasp.grip_at(state, 3.0) == (0.0, 0.0)


def test_a_frictionless_valve_in_an_undamped_grip_conserves_energy(gripper, rng):
    """No drag, no valve friction, an undamped grip that neither slips nor opens, no inputs: the
    robot's energy, the valve's ``1/2 J_v w_v^2`` and the grip's springs sum to a constant."""
    usm = gripper.replace(theta=[0.0, 0.0, 0.0, 0.0])
    grasp = Grasp(GraspParameters(k_mu=0.0, d_g=0.0, d_p=0.0, m_max=np.inf, d_max=np.inf))
    x0 = random_state(usm, rng, speed=0.2)
    start = EndEffectorMotion.of(usm, x0)
    grasp = Grasp(
        GraspParameters(k_mu=0.0, d_g=0.0, d_p=0.0, m_max=np.inf, d_max=np.inf, handle=tuple(start.position + 0.01))
    )
    z0 = np.concatenate([x0, grasp.initial_state(start) + [0.05, 0.0, 0.0]])
    zeros = (np.zeros(usm.n_thrusters), np.zeros(usm.n_joints))
    nx = usm.layout.size

    def unit(z):
        x = z[:nx].copy()
        x[usm.layout.p] /= np.linalg.norm(x[usm.layout.p])
        return x

    def rhs(t, z):
        x = unit(z)
        motion = EndEffectorMotion.of(usm, x)
        xs = z[nx:]
        w = grasp.wrench(t, motion, ENGAGED, xs)
        inputs = grasp.time_inputs(t, ENGAGED)
        return np.concatenate(
            [
                usm.state_derivative(x, *zeros, w, gamma=0.0),
                grasp.rates_expression(grasp.parameters, motion, inputs, xs, NUMPY),
            ]
        )

    sol = solve_ivp(rhs, (0.0, 0.25), z0, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success

    def energies(z):
        x, xs = unit(z), z[nx:]
        motion = EndEffectorMotion.of(usm, x)
        return usm.kinetic_energy(x) + usm.potential_energy(x), grasp.kinetic_energy(xs) + grasp.potential_energy(
            0.0, motion, ENGAGED, xs
        )

    robot, held = np.array([energies(z) for z in sol.y.T]).T
    scale = usm.kinetic_energy(x0)
    total = robot + held
    assert np.abs(total - total[0]).max() < 1e-7 * scale
    assert np.abs(held - held[0]).max() > 100 * 1e-7 * scale  # the grip and the valve do exchange energy


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"k_g": -1.0}, "k_g"),
        ({"d_max": 0.004}, "re-grasp distance"),
        ({"m_max": 0.0}, "m_max"),
        ({"d_g": 0.0}, "needs d_g > 0"),
        ({"handle": (0.0, np.nan, 0.0)}, "handle"),
    ],
)
def test_bad_grasp_parameters_are_one_line_errors(fields, message):
    with pytest.raises(ParameterError, match=message) as info:
        GraspParameters(**fields)
    assert "\n" not in str(info.value)


def test_the_recorded_grip_state_distinguishes_open_engaged_and_slipping():
    assert (GRIP_OPEN, GRIP_ENGAGED, GRIP_SLIPPING) == (0, 1, 2)

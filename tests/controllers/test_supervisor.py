"""The contact supervisor of spec §12 (usm_dyn.controllers.interaction.supervisor): its
threshold against the sensor's simulated noise, its expected moment against the grasp's own
dynamics, its detection on a synthetic noisy wrench, its model valve on a stuck valve (closed
form), and its one-line errors."""

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from usm_dyn.controllers.interaction.supervisor import (
    ContactSupervisor,
    SupervisorParameters,
    expected_wrench,
    filtered_noise_std,
)
from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY
from usm_dyn.plant.contact import EndEffectorMotion
from usm_dyn.plant.grasp import Grasp, GraspParameters
from usm_dyn.plant.sensor import ForceTorqueSensor, SensorParameters

SENSOR = SensorParameters(noise_std=0.5, seed=3)


def _filtered(sensor_params: SensorParameters, t: np.ndarray, h_true: np.ndarray) -> np.ndarray:
    """The sensor's output on the grid ``t`` (its sample times): ``h_true`` plus the sensor's own
    noise, through its filter, by scipy's exact discretisation of a linearly interpolated input."""
    sensor = ForceTorqueSensor(sensor_params)
    noise = np.array([sensor.noise(tk) for tk in t])
    lag = signal.lti([1.0], [sensor_params.time_constant, 1.0])
    return np.column_stack([signal.lsim(lag, h_true[:, i] + noise[:, i], t, interp=True)[1] for i in range(6)])


def test_the_threshold_rule_reads_the_noise_that_the_sensor_puts_out():
    """The stationary standard deviation of the filtered noise (the rule's ``sigma_f``) equals the
    one measured on 300 s of the sensor's own noise through its filter, within 4 %."""
    T = SENSOR.sample_period
    t = np.arange(0.0, 300.0, T)
    h_m = _filtered(SENSOR, t, np.zeros((t.size, 6)))[t > 1.0]
    expected = filtered_noise_std(SENSOR.noise_std, SENSOR.time_constant, T)
    np.testing.assert_allclose(h_m.std(axis=0), expected, rtol=0.04)
    sup = SupervisorParameters.for_grasp(GraspParameters(), SENSOR)
    assert sup.threshold == pytest.approx(10.0 * expected.max())
    assert SupervisorParameters.for_grasp(GraspParameters(), SensorParameters()).threshold == 0.5


def test_the_expected_moment_is_what_the_grasp_transmits_to_a_free_valve():
    """The end-effector turning about the valve axis from rest at an accelerating rate: the moment
    that spec §12's grasp transmits to the viscous valve (its own dynamics, integrated here)
    against the supervisor's expectation (the series spring-damper and valve as one lag),
    within the valve's inertia's share (2 % of the peak)."""
    grasp = Grasp(GraspParameters())
    p_grasp = {k: np.asarray(v) for k, v in grasp.parameters.items()}
    sup = ContactSupervisor()
    p_sup = sup.parameters()
    inputs = {"grip_on": 1.0, "delta_0": 0.0, "lock_on": 0.0, "phi_stick": 0.0}

    def motion(t):
        phi, w = 0.002 * t**2, 0.004 * t  # rad, rad/s: a ramp of the roll rate
        c, s = np.cos(phi), np.sin(phi)
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        return EndEffectorMotion(np.zeros(3), R, np.array([0.0, 0.0, 0.0, w, 0.0, 0.0]))

    def rates(t, z):
        m = motion(t)
        valve = grasp.rates_expression(p_grasp, m, inputs, z[:3], NUMPY)
        y_dot = (m.twist_world[3] - z[3]) / ((450.0 + 20.0) / 200.0)
        return np.concatenate([valve, [y_dot]])

    times = np.linspace(0.0, 6.0, 61)
    sol = solve_ivp(rates, (0.0, 6.0), np.zeros(4), t_eval=times, rtol=1e-10, atol=1e-12, method="LSODA")
    true = np.array(
        [grasp.wrench_expression(p_grasp, motion(t), inputs, NUMPY, z[:3])[3] for t, z in zip(times, sol.y.T)]
    )
    expected = np.array([expected_wrench(p_sup, motion(t), z[3])[3] for t, z in zip(times, sol.y.T)])
    assert 5.0 < true.max() < GraspParameters().m_max  # N m: a moment of the task's size, short of a slip
    np.testing.assert_allclose(expected, true, atol=0.02 * true.max())


def test_the_supervisor_detects_a_loss_within_0_2_s_and_never_in_100_s_of_noise():
    """A synthetic run at the rule's threshold (noise 0.5 N, N m): a grip holding 6 N m about the
    valve axis and 5 N across it for 100 s, then letting go. The expected wrench is the held one
    through the sensor's filter (a supervisor whose model is right). Over the 100 s of noise
    neither the loss rule (without its abrupt-fall condition, so at its most sensitive) nor the
    slip rule fires; after the loss the loss rule fires within 0.2 s."""
    sup = ContactSupervisor(SupervisorParameters.for_grasp(GraspParameters(), SENSOR))
    t_loss = 100.0
    t = np.arange(0.0, 101.0, SENSOR.sample_period)
    held = np.array([0.0, 5.0, 0.0, 6.0, 0.0, 0.0])
    ramp = held * np.clip(t / 5.0, 0.0, 1.0)[:, None]
    h_m = _filtered(SENSOR, t, np.where((t < t_loss)[:, None], ramp, 0.0))
    lag = signal.lti([1.0], [SENSOR.time_constant, 1.0])
    h_e = np.column_stack([signal.lsim(lag, ramp[:, i], t, interp=True)[1] for i in range(6)])
    xs = np.column_stack([h_e, np.zeros((t.size, 4))])
    loss = np.array([sup.loss_margin(h, x, abrupt=False) for h, x in zip(h_m, xs)])
    slip = np.array([sup.slip_margin(h) for h in h_m])
    before = t < t_loss
    assert loss[before].max() < 0 and slip.max() < 0
    detected = t[~before][loss[~before] > 0][0]
    assert detected - t_loss < 0.2


def test_on_a_stuck_valve_the_model_valve_stays_at_the_valve_while_the_grip_holds():
    """The end-effector at rest, turned 0.02 rad against a valve locked at 0: the grip transmits
    ``k_g 0.02`` (its twist) for 60 s. The model valve (the supervisor's states alone, integrated)
    stays at the locked angle within the bias ``m / (k_mu GRIP_TRACKING_RATE)`` while the grip holds;
    without the tracking (the holding modes) the measured moment drives it at ``m / k_mu``."""
    from usm_dyn.controllers.interaction.supervisor import GRIP_TRACKING_RATE

    sup = ContactSupervisor()
    p = sup.parameters()
    k_g, k_mu = float(p["sup_k_g"]), float(p["sup_k_mu"])
    turn = 0.02
    c, s_ = np.cos(turn), np.sin(turn)
    motion = EndEffectorMotion(np.zeros(3), np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]]), np.zeros(6))
    h_m = np.array([0.0, 0.0, 0.0, k_g * turn, 0.0, 0.0])
    x0 = np.concatenate([np.zeros(8), [0.0, 0.0]])
    final = {}
    for engaged in (1.0, 0.0):
        sol = solve_ivp(
            lambda t, xs: sup.rates_expression(p, xs, motion, h_m, NUMPY, engaged),
            (0.0, 60.0),
            x0,
            rtol=1e-9,
            atol=1e-12,
            method="LSODA",
        )
        final[engaged] = sol.y[8, -1]
    bias = k_g * turn / k_mu / GRIP_TRACKING_RATE
    assert abs(final[1.0]) < 1.05 * bias < 0.02  # within the gripper's re-grasp tolerance
    assert final[0.0] == pytest.approx(60.0 * k_g * turn / k_mu, rel=1e-3)  # the drift the tracking removes


def test_the_recent_level_tells_a_grip_that_opens_from_a_moment_that_returns_slowly_to_zero():
    """The supervisor's recent level, integrated with the measured moment given: after a fall from
    6 N m to nothing within the sensor's constant (a grip that opens) it is still above twice the
    threshold 0.1 s later; on a fall at 0.6 N m/s (FC's desired moment returning to zero on a stuck
    valve) it is below twice the threshold where the moment crosses the threshold."""
    sup = ContactSupervisor(SupervisorParameters.for_grasp(GraspParameters(), SensorParameters()))
    p, theta = sup.parameters(), sup.params.threshold
    rest = EndEffectorMotion(np.zeros(3), np.eye(3), np.zeros(6))

    def level_after(moment, t_end, max_step):
        def rates(t, xs):
            return sup.rates_expression(p, xs, rest, np.array([0.0, 0.0, 0.0, moment(t), 0.0, 0.0]), NUMPY)

        xs0 = np.concatenate([np.zeros(7), [6.0, 0.0, 0.0]])
        return solve_ivp(rates, (0.0, t_end), xs0, rtol=1e-8, atol=1e-10, max_step=max_step).y[7, -1]

    opened = level_after(lambda t: 6.0 * np.exp(-t / 0.05), 0.1, 1e-3)
    t_cross = (6.0 - theta) / 0.6
    declined = level_after(lambda t: max(6.0 - 0.6 * t, 0.0), t_cross, 0.05)
    assert opened > 2.0 * theta > declined


def test_bad_supervisor_options_give_one_line_errors():
    with pytest.raises(ParameterError, match="k_p"):
        SupervisorParameters(k_p=-1.0)
    with pytest.raises(ParameterError, match="half the grip's m_max"):
        SupervisorParameters(threshold=6.0)
    with pytest.raises(ParameterError, match="noise_factor"):
        SupervisorParameters.for_grasp(GraspParameters(), SENSOR, noise_factor=0.0)
    with pytest.raises(ParameterError, match="axis"):
        SupervisorParameters(axis=(0.0, 0.0, 0.0))

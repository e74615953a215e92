"""Actuators, constrained allocation and sampled control (spec §9).

Each check compares with something the code under test does not produce: the
closed-form lag response, the T200 data points, numpy's pseudo-inverse,
scipy's bounded least squares, and the sample grid itself.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import random_state
from scipy.integrate import solve_ivp
from scipy.optimize import lsq_linear

import usm_dyn
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamics, InverseDynamicsGains
from usm_dyn.experiments.thesis_motion import make_controller
from usm_dyn.plant.actuators import Actuators
from usm_dyn.plant.parameters import ActuatorSet, load_parameters
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.simulation.result import load_result

SMALL = ("LSL", "yz")


@pytest.fixture(scope="module")
def t200(thesis):
    return Actuators.of(thesis, "t200")


def test_the_parameter_file_holds_spec_9(thesis):
    s = thesis.params.actuator_set("t200")
    assert (s.thrust_max, s.thrust_min, s.dead_band, s.thrust_time_constant) == (51.4, -39.9, 0.4, 0.1)
    assert (s.power_forward, s.power_reverse, s.power_exponent) == (1.0, 1.45, 1.5)
    assert (s.joint_torque_max, s.joint_time_constant) == (60.0, 0.02)
    assert Actuators.of(thesis, "ideal").ideal and not Actuators.of(thesis, "t200").ideal


def test_dead_band_and_asymmetric_limits():
    t200 = Actuators(load_parameters().actuator_set("t200"), n_thrusters=10, n_joints=4)
    u = np.array([0.3, -0.39, 0.4, -0.5, 60.0, -50.0, 51.4, -39.9, 10.0, -10.0])
    np.testing.assert_array_equal(t200.thrust_target(u), [0.0, 0.0, 0.4, -0.5, 51.4, -39.9, 51.4, -39.9, 10.0, -10.0])
    np.testing.assert_array_equal(t200.torque_target(np.array([70.0, -61.0, 59.0, -1.0])), [60.0, -60.0, 59.0, -1.0])
    sat = t200.saturated(u, np.array([70.0, 0.0, -60.0, 1.0]))
    np.testing.assert_array_equal(sat, [0, 0, 0, 0, 1, 1, 1, 1, 0, 0, 1, 0, 1, 0])


def test_lag_step_response_is_the_first_order_closed_form(t200):
    """From rest, a constant command: ``T(t) = T* (1 - exp(-t / tau))``."""
    m, n = t200.n_thrusters, t200.n_joints
    u_T, u_J = np.linspace(-45.0, 55.0, m), np.linspace(-80.0, 80.0, n)
    sol = solve_ivp(
        lambda t, s: t200.rates(s, u_T, u_J), (0, 0.3), t200.initial_state(), rtol=1e-10, atol=1e-12, dense_output=True
    )
    for t in (0.01, 0.05, 0.2, 0.3):
        T, tau_J = t200.applied(sol.sol(t), u_T, u_J)
        np.testing.assert_allclose(T, t200.thrust_target(u_T) * (1 - np.exp(-t / 0.1)), atol=1e-7)
        np.testing.assert_allclose(tau_J, t200.torque_target(u_J) * (1 - np.exp(-t / 0.02)), atol=1e-7)


def test_power_at_the_data_points(t200):
    """Spec §9: 1.00 |T|^1.5 W forward, 1.45 |T|^1.5 W reverse; joints |u_J q_dot|."""
    m = t200.n_thrusters
    T = np.zeros(m)
    T[:4] = [4.0, -4.0, 51.4, -39.9]
    np.testing.assert_allclose(t200.thruster_power(T)[:4], [8.0, 11.6, 51.4**1.5, 1.45 * 39.9**1.5])
    rest = [0.0] * (t200.n_joints - 2)
    u_J, q_dot = np.array([2.0, -3.0, *rest]), np.array([-1.5, -2.0, *rest])
    assert t200.power(T, u_J, q_dot) == pytest.approx(8.0 + 11.6 + 51.4**1.5 + 1.45 * 39.9**1.5 + 3.0 + 6.0)


def test_qp_equals_pinv_when_no_limit_is_active(thesis, t200, rng):
    qp, pinv = ThrustAllocation(method="qp"), ThrustAllocation()
    for _ in range(5):
        x = random_state(thesis, rng)
        B = thesis.thrust_matrix(x)
        tau = rng.normal(0.0, 5.0, thesis.nv)
        a = qp.allocate(B, tau, t200)
        np.testing.assert_allclose(a.u_T, np.linalg.pinv(B[:6]) @ tau[:6], atol=1e-9)
        np.testing.assert_allclose(a.u_T, pinv.allocate(B, tau).u_T, atol=1e-9)
        assert not a.active.any() and np.abs(a.slack).max() < 1e-9
        np.testing.assert_allclose(a.achieved, tau, atol=1e-9)


def test_the_pseudo_inverse_is_numpys_on_well_and_ill_conditioned_thrust_matrices(thesis, rng):
    """The normal-equation pseudo-inverse of the usual case and the SVD of a
    rank-deficient ``B_b`` (ten thrusters pushing in a 3-dimensional subspace)
    both give numpy's ``pinv`` with the same tolerance, and the recorded
    condition number is numpy's."""
    alloc = ThrustAllocation()
    for _ in range(5):
        B = thesis.thrust_matrix(random_state(thesis, rng))
        tau = rng.normal(0.0, 5.0, thesis.nv)
        a = alloc.allocate(B, tau)
        np.testing.assert_allclose(a.u_T, np.linalg.pinv(B[:6]) @ tau[:6], rtol=1e-12, atol=1e-12)
        assert a.cond == pytest.approx(np.linalg.cond(B[:6]), rel=1e-12)
    B = thesis.thrust_matrix(random_state(thesis, rng))
    B[:6] = rng.normal(size=(6, 3)) @ rng.normal(size=(3, B.shape[1]))
    tau = rng.normal(0.0, 5.0, thesis.nv)
    a = alloc.allocate(B, tau)
    np.testing.assert_allclose(a.u_T, np.linalg.pinv(B[:6], rcond=alloc.rcond) @ tau[:6], rtol=1e-9, atol=1e-9)
    assert a.cond > 1e12


def test_qp_respects_the_limits_and_its_slack_is_the_least_squares_remainder(thesis, t200, rng):
    """Beyond the limits the QP's thrusts stay within them, and its slack is
    the bounded least-squares remainder (scipy's ``lsq_linear``) to O(1/q_s);
    pinv with clipping misses the wrench by more, on every draw."""
    qp, pinv = ThrustAllocation(method="qp"), ThrustAllocation()
    worse = []
    for _ in range(20):
        x = random_state(thesis, rng)
        B = thesis.thrust_matrix(x)
        tau = rng.normal(0.0, 150.0, thesis.nv)
        a = qp.allocate(B, tau, t200)
        assert np.all(a.u_T <= 51.4) and np.all(a.u_T >= -39.9) and a.active.any()
        best = lsq_linear(B[:6], tau[:6], bounds=(t200.thrust_min, t200.thrust_max), tol=1e-12)
        assert np.linalg.norm(a.slack) == pytest.approx(np.linalg.norm(B[:6] @ best.x - tau[:6]), rel=1e-5)
        clipped = pinv.allocate(B, tau, t200)
        worse.append(np.linalg.norm(clipped.slack) - np.linalg.norm(a.slack))
        np.testing.assert_allclose(a.achieved, B @ a.u_T + np.concatenate([np.zeros(6), a.u_J]), atol=1e-9)
    assert min(worse) > 0


def test_the_spec_qp_at_q_s_1e6_is_pinv_to_1e_6_only(thesis, t200, rng):
    """Why the QP returns ``B_b^+ tau_b`` as it is when it lies within the
    limits: DAQP's solution of the weighted QP differs from it by about 1/q_s."""
    x = random_state(thesis, rng)
    B = thesis.thrust_matrix(x)
    tau_b = rng.normal(0.0, 5.0, 6)
    u = ThrustAllocation(method="qp")._qp(B[:6], tau_b, t200)
    err = np.abs(u - np.linalg.pinv(B[:6]) @ tau_b).max()
    assert 1e-9 < err < 1e-5


def _small_loop(actuation: Actuation, soft: bool = False):
    """Inverse dynamics on a small chain; ``soft``: gains slow enough for a
    20 Hz sample rate (the thesis's K_D = 500, Lambda = 40 need a rate of kHz
    on the light joint modules, ``docs/actuators.md``)."""
    plant = usm_dyn.from_chain(SMALL)
    if soft:
        nv = plant.nv
        controller = InverseDynamics(
            plant, InverseDynamicsGains(K_D=2.0 * np.eye(nv), K_P=np.eye(nv), Lambda=np.eye(nv))
        )
    else:
        controller = make_controller("id", plant)
    loop = ClosedLoop(
        plant, controller, StepReference((0.3, 0.0, 0.2, 0.0, 0.0, 0.2), 0.0), **actuation.loop_options(plant)
    )
    return loop, state_with_ee_at(plant, thesis_initial_joints(plant))


def test_zero_order_hold_keeps_the_commands_constant_between_samples():
    loop, x0 = _small_loop(Actuation(control_rate=20.0), soft=True)
    r = loop.run(x0, 0.5, dt_out=0.01)
    cmd = r.signals["u_T_cmd"]
    sample = np.floor(r.t * 20.0 + 1e-9).astype(int)  # a sample's own time belongs to it
    for k in np.unique(sample):
        rows = cmd[sample == k]
        np.testing.assert_array_equal(rows, np.broadcast_to(rows[0], rows.shape))
    assert np.abs(np.diff(cmd[::5], axis=0)).max() > 1e-3  # and they change from sample to sample
    np.testing.assert_array_equal(r.signals["u_T"], cmd)  # ideal actuators apply the held command
    assert r.meta["control"] == {
        "sampled": True,
        "rate_hz": 20.0,
        "delay_samples": 0,
        "hold": "zero-order on the commands; the controller's states by forward Euler",
    }


def test_one_sample_of_delay_shifts_the_command_by_one_sample():
    runs = {}
    for d in (0, 1):
        loop, x0 = _small_loop(Actuation(control_rate=20.0, delay_samples=d), soft=True)
        runs[d] = loop.run(x0, 0.2, dt_out=0.01)
    first = runs[0].t < 0.05 - 1e-9
    second = (runs[1].t >= 0.05 - 1e-9) & (runs[1].t < 0.1 - 1e-9)
    np.testing.assert_array_equal(runs[1].signals["u_T_cmd"][first], 0.0)  # nothing before the delayed command
    np.testing.assert_array_equal(runs[1].signals["u_T_cmd"][second][0], runs[0].signals["u_T_cmd"][first][0])
    assert np.abs(runs[0].signals["u_T_cmd"][first][0]).max() > 1e-3


def test_the_plant_receives_the_applied_thrust_within_the_limits():
    """With t200 and qp the commands stay within the thrust limits, the
    applied thrust lags behind them, and the recorded power and energy follow."""
    loop, x0 = _small_loop(Actuation("t200", "qp"))
    r = loop.run(x0, 0.4, dt_out=0.01)
    S = r.signals
    assert np.all(S["u_T"] <= 51.4) and np.all(S["u_T"] >= -39.9)
    assert np.all(S["u_T_cmd"] <= 51.4 + 1e-12) and np.all(S["u_T_cmd"] >= -39.9 - 1e-12)
    assert np.abs(S["u_T"] - S["u_T_cmd"]).max() > 1e-2  # the lag
    np.testing.assert_allclose(S["u_T"][0], 0.0)  # from rest
    power = loop.actuators.power(S["u_T"], S["u_J"], r.x[:, loop.plant.layout.zeta][:, 6:])
    np.testing.assert_allclose(S["power"], power)
    np.testing.assert_allclose(S["energy"][-1], np.trapezoid(power, r.t))
    assert r.meta["actuators"]["name"] == "t200" and r.meta["allocation"]["method"] == "qp"


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("thrust_min", 60.0, "thrust_min"),
        ("thrust_time_constant", -0.1, "thrust_time_constant"),
        ("joint_torque_max", -1.0, "joint_torque_max"),
        ("dead_band", 100.0, "dead_band"),
    ],
)
def test_bad_actuator_parameters_name_the_field(field, value, match):
    base = load_parameters().actuator_set("t200")
    with pytest.raises(usm_dyn.UsmError, match=match):
        ActuatorSet(**{**dataclasses.asdict(base), field: value})


def test_bad_actuator_parameters_in_the_file_name_the_table(tmp_path):
    from usm_dyn.plant.parameters import data_dir

    text = (
        (data_dir() / "usm_params.toml")
        .read_text()
        .replace("joint_time_constant = 0.02", "joint_time_constant = -0.02")
    )
    path = tmp_path / "params.toml"
    path.write_text(text)
    with pytest.raises(usm_dyn.UsmError, match=r"actuators\.t200.*joint_time_constant"):
        load_parameters(path)


def test_unknown_actuator_set_and_allocation_are_refused(thesis):
    with pytest.raises(usm_dyn.UsmError, match="unknown set 't300'.*'ideal', 't200'"):
        Actuators.of(thesis, "t300")
    with pytest.raises(usm_dyn.UsmError, match="allocation method"):
        ThrustAllocation(method="lsq")
    with pytest.raises(usm_dyn.UsmError, match="control_rate"):
        _small_loop(Actuation(control_rate=-5.0))
    with pytest.raises(usm_dyn.UsmError, match="needs a control_rate"):
        _small_loop(Actuation(delay_samples=1))


def test_cli_records_the_actuation_signals(tmp_path, capsys):
    from usm_dyn.cli import main

    out = tmp_path / "run.npz"
    assert (
        main(
            [
                "simulate",
                "thesis-motion",
                "--controller",
                "id",
                "--t-final",
                "0.2",
                "--actuators",
                "t200",
                "--allocation",
                "qp",
                "--control-rate",
                "50",
                "--delay-samples",
                "1",
                "--quiet",
                "--save",
                str(out),
                "--plot",
                str(tmp_path / "plots"),
            ]
        )
        == 0
    )
    result = load_result(out)
    assert (tmp_path / "plots" / "id_actuation.png").stat().st_size > 10_000
    summary = (tmp_path / "plots" / "id_summary.csv").read_text().splitlines()
    row = dict(zip(summary[0].split(","), summary[1].split(",")))
    assert float(row["energy_J"]) == pytest.approx(result.signals["energy"][-1])
    assert float(row["time_saturated_s"]) >= 0
    for key in ("u_T", "u_J", "u_T_cmd", "u_J_cmd", "tau_achieved", "allocation_slack", "saturated", "power", "energy"):
        assert key in result.signals, key
    assert result.signals["saturated"].dtype == bool
    assert result.meta["control"]["delay_samples"] == 1


def test_the_sampled_loop_tends_to_the_continuous_one_as_the_rate_grows():
    """Zero-order hold and forward Euler are first order in the sample period:
    the end state's distance to the continuous run shrinks about fourfold
    from 50 to 200 Hz (an independent check of the hold's bookkeeping)."""
    loop, x0 = _small_loop(Actuation(), soft=True)
    reference = loop.run(x0, 0.4, dt_out=0.1, rtol=1e-9, atol=1e-11).x[-1]
    errors = []
    for rate in (50.0, 200.0):
        sampled, _ = _small_loop(Actuation(control_rate=rate), soft=True)
        errors.append(np.abs(sampled.run(x0, 0.4, dt_out=0.1, rtol=1e-9, atol=1e-11).x[-1] - reference).max())
    assert errors[1] < errors[0] / 3 and errors[0] > 1e-6

"""The NMPC (docs/nmpc.md): against the discrete LQR, the model's own integrator step, finite
differences, the actuators' limits; its warm start and its refusals.

Short horizons, the numpy backend (casadi's virtual machine: no C build) and a short chain where
the chain does not matter."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

import usm_dyn
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.controllers.predictive.nmpc import NMPC, NMPCGains, NMPCMemory, UsmPrediction, predicted_references
from usm_dyn.controllers.predictive.shooting import MultipleShooting, ShootingCost
from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.plant.actuators import Actuators
from usm_dyn.plant.model import QUATERNION_GAIN
from usm_dyn.plant.poses import state_with_ee_at

FILTER = {"A_f": np.eye(6) / 8.0, "B_f": 0.75 * np.eye(6), "a_max": np.full(6, np.inf)}


class DoubleIntegrator:
    """``p_next = p + h v + h^2/2 u``, ``v_next = v + h u``: the zero-order-hold discretisation."""

    n_x, n_u, n_y = 2, 1, 2

    def __init__(self, h: float):
        self.A = np.array([[1.0, h], [0.0, 1.0]])
        self.B = np.array([[0.5 * h * h], [h]])

    def step(self, x, u, sensitivities=True):
        return self.A @ x + self.B @ u, self.A, self.B

    def output(self, x):
        return np.array(x, dtype=float), np.eye(2)

    def symbolic_step(self, x, u):
        return ca.DM(self.A) @ x + ca.DM(self.B) @ u

    def symbolic_output(self, x):
        return x


@pytest.fixture(scope="module")
def chain():
    return usm_dyn.from_chain(("LSL", "yz"))


def _at_rest(usm):
    joints = np.zeros(usm.n_joints)
    return state_with_ee_at(usm, joints)


@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
def test_unconstrained_plan_is_the_discrete_lqr(solver):
    """With the terminal weight the Riccati solution P, the finite-horizon plan is the
    infinite-horizon LQR: u_k = -K x_k along the whole horizon (Bellman's principle)."""
    model = DoubleIntegrator(0.1)
    Q, R = np.diag([1.0, 0.5]), np.array([[0.2]])
    P = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
    K = np.linalg.solve(R + model.B.T @ P @ model.B, model.B.T @ P @ model.A)
    cost = ShootingCost(8, Q, R, np.zeros((1, 1)), P, np.array([-np.inf]), np.array([np.inf]))
    ms = MultipleShooting(model, cost)
    x0, u_prev = np.array([1.0, -0.5]), np.zeros(1)
    w0 = ms.cold_start(x0, u_prev)
    y_ref = np.zeros((9, 2))
    plan = ms.sqp(w0, x0, u_prev, y_ref) if solver == "sqp" else ms.ipopt(w0, x0, u_prev, y_ref)
    assert not plan.status
    x = x0
    for k in range(8):
        np.testing.assert_allclose(plan.inputs[k], -K @ x, atol=1e-6)
        x = model.A @ x + model.B @ (-K @ x)


def test_constrained_plans_agree_and_keep_the_limits():
    """With the input and input-rate limits active, HPIPM's SQP and ipopt find the same plan, and it keeps both."""
    model = DoubleIntegrator(0.1)
    cost = ShootingCost(10, np.eye(2), np.array([[0.2]]), np.array([[0.1]]), np.eye(2), [-0.3], [0.3], [0.05])
    ms = MultipleShooting(model, cost)
    x0, u_prev = np.array([1.0, 0.0]), np.zeros(1)
    w0 = ms.cold_start(x0, u_prev)
    sqp = ms.sqp(w0, x0, u_prev, np.zeros((11, 2)), max_iterations=5)
    ipopt = ms.ipopt(w0, x0, u_prev, np.zeros((11, 2)))
    # to the solvers' tolerances: HPIPM stops at residuals of 1e-6, ipopt at 1e-8
    np.testing.assert_allclose(sqp.inputs, ipopt.inputs, atol=1e-4)
    steps = np.diff(np.r_[0.0, sqp.inputs.ravel()])
    assert np.all(np.abs(sqp.inputs) <= 0.3 + 1e-8) and np.all(np.abs(steps) <= 0.05 + 1e-8)
    assert np.isclose(np.abs(steps).max(), 0.05)  # the rate limit binds: the test tests something


def test_prediction_is_the_models_rk4_step_with_exact_sensitivities(chain, rng):
    """The NMPC's step is the generated ``rk4_step`` (a separate casadi expression of the same
    dynamics), and its Jacobians equal central differences of that step."""
    h = 0.05
    model = UsmPrediction(chain, h)
    rk4 = chain.generated_functions("steps")["rk4_step"]

    def reference(x, u):
        return np.asarray(rk4(x, u, h, QUATERNION_GAIN, chain.theta, chain.current)).ravel()

    x = _at_rest(chain)
    x[chain.layout.size - chain.nv :] = rng.normal(scale=0.3, size=chain.nv)
    u = rng.normal(scale=5.0, size=model.n_u)
    x_next, A, B = model.step(x, u)
    np.testing.assert_allclose(x_next, reference(x, u), rtol=1e-12, atol=1e-12)
    eps = 1e-6
    A_fd = np.column_stack(
        [(reference(x + eps * e, u) - reference(x - eps * e, u)) / (2 * eps) for e in np.eye(x.size)]
    )
    B_fd = np.column_stack(
        [(reference(x, u + eps * e) - reference(x, u - eps * e)) / (2 * eps) for e in np.eye(u.size)]
    )
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-9)


def _plan(usm, gains, x, r, actuators, memory=None, period=0.05):
    nmpc = NMPC(usm, gains)
    memory = memory or nmpc.new_memory()
    refs = predicted_references(np.r_[usm.ee_pose(x), np.zeros(6)], np.asarray(r, float), FILTER, period, gains.horizon)
    return nmpc, memory, nmpc.plan(memory, x, refs, period, actuators)


def test_first_predicted_step_is_the_models_integrator_step(chain):
    """The dynamics constraint is the model's: the converged plan's first predicted state is the
    model's RK4 step from the measured state with the first planned input."""
    x = _at_rest(chain)
    gains = NMPCGains(horizon=3, mode="sqp")
    nmpc, _, plan = _plan(chain, gains, x, chain.ee_pose(x) + [0.3, 0, 0, 0, 0, 0], Actuators.of(chain, "t200"))
    rk4 = chain.generated_functions("steps")["rk4_step"]
    step = np.asarray(rk4(x, plan.u, 0.05, QUATERNION_GAIN, chain.theta, chain.current)).ravel()
    assert plan.converged
    np.testing.assert_allclose(plan.x[1], step, atol=1e-10)


def test_every_planned_thrust_keeps_the_t200_limits(chain):
    """A reference that asks for more than the thrusters give: the plan rides the limits, never beyond."""
    act = Actuators.of(chain, "t200")
    x = _at_rest(chain)
    gains = NMPCGains(horizon=4, mode="sqp", max_iterations=5)
    _, _, plan = _plan(chain, gains, x, chain.ee_pose(x) + [20.0, 0, -20.0, 0, 0, 1.0], act)
    thrust = plan.inputs[:, : chain.n_thrusters]
    spec = act.spec
    assert np.all(thrust <= spec.thrust_max + 1e-6) and np.all(thrust >= spec.thrust_min - 1e-6)
    # it rides a limit, to the interior-point QP's distance from an active bound
    assert np.isclose(thrust.max(), spec.thrust_max, atol=0.5) or np.isclose(thrust.min(), spec.thrust_min, atol=0.5)
    assert np.all(np.abs(plan.inputs[:, chain.n_thrusters :]) <= spec.joint_torque_max + 1e-6)


def test_closed_loop_commands_stay_within_the_limits_with_no_slack(chain):
    """A short sampled run on t200: every command within its limit, the recorded slack zero."""
    x0 = _at_rest(chain)
    target = chain.ee_pose(x0) + [1.0, 0.0, -1.0, 0.0, 0.0, 0.5]
    loop = ClosedLoop(
        chain,
        NMPC(chain, NMPCGains(horizon=4)),
        StepReference(target, 0.0),
        **Actuation("t200", "qp", 10.0).loop_options(chain),
    )
    result = loop.run(x0, 0.5, dt_out=0.1, method="RK45", rtol=1e-6, atol=1e-8)
    spec = loop.actuators.spec
    u_T = result.signals["u_T_cmd"]
    assert np.all(u_T <= spec.thrust_max + 1e-6) and np.all(u_T >= spec.thrust_min - 1e-6)
    assert np.abs(u_T).max() > 1.0  # it does push
    np.testing.assert_allclose(result.signals["allocation_slack"], 0.0, atol=1e-9)


def test_warm_start_takes_fewer_iterations_than_a_cold_one(chain):
    """The second sample's solve from the first's plan shifted, against the same problem from a cold start."""
    x = _at_rest(chain)
    act = Actuators.of(chain, "ideal")
    r = chain.ee_pose(x) + [0.5, 0.0, 0.3, 0.0, 0.0, 0.2]
    nmpc = NMPC(chain, NMPCGains(horizon=10, mode="sqp", max_iterations=60))
    memory = nmpc.new_memory()
    refs = predicted_references(np.r_[chain.ee_pose(x), np.zeros(6)], r, FILTER, 0.05, 10)
    first = nmpc.plan(memory, x, refs, 0.05, act)
    refs = predicted_references(refs[1], r, FILTER, 0.05, 10)
    problem = nmpc.problem(0.05, act)
    shifted, cold_start = problem.shifted(first.w), problem.cold_start(first.x[1], first.u)
    warm = nmpc.plan(memory, first.x[1], refs, 0.05, act)
    cold = nmpc.plan(NMPCMemory(command=first.u), first.x[1], refs, 0.05, act)
    assert first.converged and warm.converged and cold.converged
    np.testing.assert_allclose(warm.u, cold.u, atol=1e-6)  # one problem, two starts
    assert np.abs(shifted - warm.w).max() < 0.5 * np.abs(cold_start - warm.w).max()
    assert warm.iterations < cold.iterations


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"horizon": 0}, "horizon: expected a whole number >= 1"),
        ({"pose_weight": -1.0}, "pose_weight: expected a number or 6 finite values >= 0"),
        ({"thrust_rate_weight": -0.1}, "thrust_rate_weight: expected a number or 1 finite values >= 0"),
        ({"mode": "newton"}, "mode: expected one of ['rti', 'sqp', 'ipopt']"),
    ],
)
def test_bad_gains_are_refused_in_one_line(fields, message):
    with pytest.raises(ParameterError) as error:
        NMPCGains(**fields)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_rate_the_solve_cannot_keep_fails_when_asked(chain):
    x = _at_rest(chain)
    with pytest.raises(UsmError, match="over the sample period of 0.001 ms") as error:
        _plan(
            chain,
            NMPCGains(horizon=2, fail_on_overrun=True),
            x,
            chain.ee_pose(x),
            Actuators.of(chain, "ideal"),
            period=1e-6,
        )
    assert "\n" not in str(error.value)


def test_a_loop_without_a_rate_is_refused(chain):
    with pytest.raises(ParameterError, match="plans its commands at its samples: give it a control_rate"):
        ClosedLoop(chain, NMPC(chain, NMPCGains(horizon=2)), StepReference(np.zeros(6), 0.0))


def test_the_nmpc_is_refused_on_the_embedded_target_in_one_line():
    from usm_dyn.experiments.options import RunOptions
    from usm_dyn.experiments.registry import SCENARIOS

    options = RunOptions(controller="nmpc", control_rate=20.0, controller_on="sil")
    with pytest.raises(UsmError, match="runs the generated controller step, and nmpc has none") as error:
        SCENARIOS["thesis-motion"].check(options)
    assert "\n" not in str(error.value)


def test_the_rules_horizon_is_a_second_of_samples_and_at_most_forty():
    assert NMPCGains.rule(20.0).horizon == 20 and NMPCGains.rule(10.0).horizon == 10
    assert NMPCGains.rule(1000.0).horizon == 40
    assert NMPCGains.rule(20.0, lagged=True).limit_thrust_rate and not NMPCGains.rule(20.0).limit_thrust_rate

"""Batches of states in one call, rollouts of many robots, and the thin
binding's checks: each against the single calls and `simulate`."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_state

import usm_dyn
from usm_dyn.errors import InputCheckError, NonFiniteError, ParameterError, StateError
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.plant.model import BATCHED_METHODS


@pytest.fixture(scope="module", params=["numpy", "compiled"])
def model(request):
    # A small chain: a batch is a batch at any size, and its derivative library builds in seconds.
    return usm_dyn.from_chain(("LSL", "yz"), backend=request.param)


def _args(usm, name, rng, n):
    """Per-state arguments of a batched method (beyond x), as rows."""
    m, j, nv = usm.n_thrusters, usm.n_joints, usm.nv
    return {
        "damping": (rng.normal(size=(n, nv)),),
        "drag_regressor": (rng.normal(size=(n, nv)),),
        "inverse_dynamics": (rng.normal(size=(n, nv)), rng.normal(size=(n, nv))),
        "forward_dynamics": (rng.normal(size=(n, m)), rng.normal(size=(n, j))),
        "state_derivative": (rng.normal(size=(n, m)), rng.normal(size=(n, j))),
        "forward_dynamics_derivatives": (rng.normal(size=(n, m)),),
        "state_derivative_jacobian": (rng.normal(size=(n, m + j)),),
    }.get(name, ())


@pytest.mark.parametrize("name", BATCHED_METHODS)
def test_a_batch_equals_the_loop_of_single_calls(model, rng, name):
    n = 5
    X = np.array([random_state(model, rng) for _ in range(n)])
    args = _args(model, name, rng, n)
    batch = getattr(model, name)(X, *args)
    for i in range(n):
        single = getattr(model, name)(X[i], *(a[i] for a in args))
        if isinstance(single, tuple):
            for b, s in zip(batch, single):
                np.testing.assert_allclose(b[i], s, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(s).max()))
        else:
            np.testing.assert_allclose(batch[i], single, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(single).max()))


def test_shared_and_per_state_arguments_mix(model, rng):
    X = np.array([random_state(model, rng) for _ in range(4)])
    u_T = rng.normal(size=model.n_thrusters)  # shared by every state
    u_J = rng.normal(size=(4, model.n_joints))  # one per state
    batch = model.forward_dynamics(X, u_T, u_J)
    for i in range(4):
        np.testing.assert_allclose(batch[i], model.forward_dynamics(X[i], u_T, u_J[i]), rtol=1e-13, atol=1e-12)


def test_a_bad_state_in_a_batch_is_named(model, rng):
    X = np.array([random_state(model, rng) for _ in range(4)])
    X[2, 3] = 2.0  # not a unit quaternion
    with pytest.raises(StateError, match="state 2 of the batch: x: quaternion"):
        model.forward_dynamics(X)
    X = np.array([random_state(model, rng) for _ in range(4)])
    X[1, -1] = np.nan
    with pytest.raises(StateError, match="state 1 of the batch"):
        model.mass_matrix(X)
    with pytest.raises(StateError, match="u_T"):
        model.forward_dynamics(X[:2], np.ones((3, model.n_thrusters)))


def test_the_binding_rejects_wrong_shapes_and_non_finite_inputs(rng):
    usm = usm_dyn.load("thesis", backend="compiled")
    fd = usm.library.function("forward_dynamics").bind(usm.theta, usm.current).check("x").check("u_T")
    x = random_state(usm, rng)
    zeros = np.zeros(usm.n_thrusters), np.zeros(usm.n_joints), np.zeros(6)
    np.testing.assert_allclose(fd(x, *zeros)[0], usm.forward_dynamics(x), rtol=1e-13, atol=1e-12)
    for bad, reason in (
        (x[:-1], "wrong size"),
        (np.where(np.arange(x.size) == 0, np.inf, x), "not finite"),
        ("x", "not a contiguous float64 array"),
    ):
        with pytest.raises(InputCheckError, match=reason):
            fd(bad, *zeros)
    with pytest.raises(InputCheckError, match="u_T: not finite"):
        fd(x, np.full(usm.n_thrusters, np.nan), *zeros[1:])
    X = np.array([x, x])
    X[1, 0] = np.nan
    with pytest.raises(InputCheckError, match="x: not finite"):
        fd.batch(X, *zeros)
    with pytest.raises(InputCheckError, match="a batch of 3"):
        fd.batch(np.array([x, x]), np.zeros((3, usm.n_thrusters)), *zeros[1:])


# ---------------------------------------------------------------- rollouts
@pytest.fixture(scope="module")
def held_input_run():
    usm = usm_dyn.load("thesis")
    x0 = get_scenario("passive").initial_state(usm)
    u = 2.0 * np.random.default_rng(3).normal(size=usm.n_thrusters + usm.n_joints)
    ref = usm_dyn.simulate(
        usm,
        x0,
        0.2,
        inputs=lambda t, x: (u[: usm.n_thrusters], u[usm.n_thrusters :]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-13,
        dt_out=0.05,
    )
    return x0, u, ref


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_rollout_agrees_with_simulate_at_a_small_step(backend, held_input_run):
    """RK4 at 1 ms agrees with the adaptive DOP853 run to 1e-9; the
    semi-implicit Euler step is first order (its error halves with the step)."""
    usm = usm_dyn.load("thesis", backend=backend)
    x0, u, ref = held_input_run
    X = usm_dyn.rollout(usm, np.array([x0, x0, x0]), u, 1e-3, steps=200)
    assert X.shape == (3, 201, usm.layout.size)
    np.testing.assert_allclose(X[:, ::50], np.broadcast_to(ref.x, (3, *ref.x.shape)), rtol=0, atol=1e-9)
    errors = [
        np.abs(usm_dyn.rollout(usm, x0, u, dt, steps=round(0.2 / dt), method="euler")[0, -1] - ref.x[-1]).max()
        for dt in (1e-3, 5e-4)
    ]
    assert errors[1] == pytest.approx(errors[0] / 2, rel=0.05)


def test_rollout_takes_per_robot_and_per_step_inputs(held_input_run):
    usm = usm_dyn.load("thesis", backend="compiled")
    x0, u, _ = held_input_run
    U = np.zeros((2, 50, u.size))
    U[1] = u  # robot 1 thrusts, robot 0 drifts
    X = usm_dyn.rollout(usm, np.array([x0, x0]), U, 2e-3)
    drift = usm_dyn.rollout(usm, x0, np.zeros(u.size), 2e-3, steps=50)
    np.testing.assert_allclose(X[0], drift[0], rtol=0, atol=1e-12)
    held = usm_dyn.rollout(usm, x0, u, 2e-3, steps=50)
    np.testing.assert_allclose(X[1], held[0], rtol=0, atol=1e-12)


def test_rollout_refuses_bad_arguments_and_names_a_diverging_robot(held_input_run):
    usm = usm_dyn.load("thesis", backend="compiled")
    x0, u, _ = held_input_run
    with pytest.raises(ParameterError, match="method"):
        usm_dyn.rollout(usm, x0, u, 1e-3, steps=2, method="leapfrog")
    with pytest.raises(ParameterError, match="dt"):
        usm_dyn.rollout(usm, x0, u, 0.0, steps=2)
    with pytest.raises(ParameterError, match="steps: needed"):
        usm_dyn.rollout(usm, x0, u[None, :], 1e-3)
    bad = np.array([x0, x0])
    bad[1, 3] = 3.0
    with pytest.raises(StateError, match="robot 1"):
        usm_dyn.rollout(usm, bad, u, 1e-3, steps=2)
    with pytest.raises(StateError, match="shape"):
        usm_dyn.rollout(usm, x0, u[:-1], 1e-3, steps=2)
    with pytest.raises(NonFiniteError, match="robot 0 went non-finite"):
        usm_dyn.rollout(usm, x0, 1e300 * np.ones(u.size), 10.0, steps=50)

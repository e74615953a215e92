"""Closed-loop motion control against the thesis's stability results (short horizons)."""

from __future__ import annotations

import numpy as np
import pytest

import usm_dyn
from controllers.aidc import AIDC, AIDCGains, lyapunov
from controllers.closed_loop import ClosedLoop
from controllers.inverse_dynamics import InverseDynamics, InverseDynamicsGains
from controllers.reference import StepReference
from controllers.scenario import THESIS_TARGET
from usm_dyn.scenarios import state_with_ee_at, thesis_initial_joints


@pytest.fixture(scope="module")
def plant():
    return usm_dyn.load("thesis")


@pytest.fixture(scope="module")
def x0(plant):
    return state_with_ee_at(plant, thesis_initial_joints(plant))


def test_inverse_dynamics_drives_s_to_zero_exponentially(plant, x0):
    """Exact-model ID from a velocity perturbation, reference held: ``s`` decays
    at least as fast as ``e^{-t}`` after the first 0.2 s (measured: rate 1.15 /s)."""
    x_start = x0.copy()
    x_start[plant.layout.zeta] = 0.05 * np.random.default_rng(5).normal(size=plant.nv)
    loop = ClosedLoop(plant, InverseDynamics(plant, InverseDynamicsGains.thesis(8)), StepReference((0.0,) * 6, t_step=0.0))
    result = loop.run(x_start, 3.0, dt_out=0.1)
    norm_s = np.linalg.norm(result.signals["s"], axis=1)
    t = result.t
    late = t >= 0.2
    envelope = norm_s[t == 0.2][0] * np.exp(-(t[late] - 0.2))
    assert np.all(norm_s[late] <= envelope * (1 + 1e-9))
    assert np.all(np.diff(norm_s) < 0)
    assert norm_s[-1] < 0.02 * norm_s[0]


def test_aidc_lyapunov_function_is_non_increasing(plant, x0):
    """V of thesis (4.22) along an AIDC closed loop with a reference step: it
    starts at 1/2 theta^T K_theta theta (rest, theta_hat = 0) and may not grow,
    to numerical accuracy, although the robot starts moving towards [2, 0, 3]."""
    gains = AIDCGains.thesis(8)
    loop = ClosedLoop(plant, AIDC(plant, gains), StepReference(THESIS_TARGET, t_step=0.2))
    result = loop.run(x0, 1.5, dt_out=0.02, rtol=1e-8, atol=1e-10)
    S, theta = result.signals, plant.theta
    V = np.array([lyapunov(plant, gains, x, s, y, th, theta) for x, s, y, th in zip(result.x, S["s"], S["y_tilde"], S["theta_hat"])])
    assert V[0] == pytest.approx(0.5 * theta @ gains.K_theta @ theta, rel=1e-12)
    assert np.abs(S["eta_ee_d"][-1] - S["eta_ee_d"][0]).max() > 0.05  # the reference really moved
    assert np.all(np.diff(V) <= 1e-8 * V[0])
    assert V[-1] < V[0]


@pytest.mark.parametrize("name", ["id", "aidc"])
def test_controller_reaches_the_reference_in_a_short_scenario(plant, x0, name):
    """The thesis-motion step, moved to t = 1 s and run for 25 s: the end-effector
    tracks the filtered reference to 1e-4 m / 1e-4 rad and ends within 3 cm /
    0.01 rad of [2, 0, 3, 0, 0, -0.5] (the filter itself is 1.5 cm short at 25 s)."""
    controller = (
        InverseDynamics(plant, InverseDynamicsGains.thesis(8)) if name == "id" else AIDC(plant, AIDCGains.thesis(8))
    )
    loop = ClosedLoop(plant, controller, StepReference(THESIS_TARGET, t_step=1.0))
    result = loop.run(x0, 25.0, dt_out=0.25)
    S = result.signals
    err = np.abs(S["eta_ee"] - S["eta_ee_d"])
    assert err[:, :3].max() < 1e-4 and err[:, 3:].max() < 1e-4
    final = np.abs(S["eta_ee"][-1] - np.array(THESIS_TARGET))
    assert final[:3].max() < 0.03 and final[3:].max() < 0.01
    assert np.all(np.isfinite(S["u_T"])) and S["cond_B_b"].max() < 50

"""Closed-loop motion control against the thesis's stability results (short horizons)."""

from __future__ import annotations

import numpy as np
import pytest

import usm_dyn
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains, lyapunov
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamics, InverseDynamicsGains
from usm_dyn.controllers.motion.nrac import NRAC, NRACGains
from usm_dyn.controllers.motion.sta import STA, STAGains
from usm_dyn.controllers.registry import motion_controller
from usm_dyn.experiments.thesis_motion import THESIS_TARGET, make_controller
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints


@pytest.fixture(scope="module")
def plant():
    return usm_dyn.load("thesis")


@pytest.fixture(scope="module")
def compiled_plant():
    return usm_dyn.load("thesis", backend="compiled")


@pytest.fixture(scope="module")
def x0(plant):
    return state_with_ee_at(plant, thesis_initial_joints(plant))


def test_inverse_dynamics_drives_s_to_zero_exponentially(plant, x0):
    """Exact-model ID from a velocity perturbation, reference held: ``s`` decays
    at least as fast as ``e^{-t}`` after the first 0.2 s (measured: rate 1.15 /s)."""
    x_start = x0.copy()
    x_start[plant.layout.zeta] = 0.05 * np.random.default_rng(5).normal(size=plant.nv)
    loop = ClosedLoop(
        plant, InverseDynamics(plant, InverseDynamicsGains.thesis(8)), StepReference((0.0,) * 6, t_step=0.0)
    )
    result = loop.run(x_start, 3.0, dt_out=0.1)
    norm_s = np.linalg.norm(result.signals["s"], axis=1)
    t = result.t
    late = t >= 0.2
    envelope = norm_s[t == 0.2][0] * np.exp(-(t[late] - 0.2))
    assert np.all(norm_s[late] <= envelope * (1 + 1e-9))
    assert np.all(np.diff(norm_s) < 0)
    assert norm_s[-1] < 0.02 * norm_s[0]


def test_aidc_lyapunov_function_is_non_increasing(compiled_plant, x0):
    """V of thesis (4.22) along an AIDC closed loop with a reference step: it
    starts at 1/2 theta^T K_theta theta (rest, theta_hat = 0) and may not grow,
    to numerical accuracy, although the robot starts moving towards [2, 0, 3].
    V itself is evaluated by numpy, from the recorded signals of the generated
    loop (the same law as numpy's, checked against it in test_codegen)."""
    plant, gains = compiled_plant, AIDCGains.thesis(8)
    loop = ClosedLoop(plant, AIDC(plant, gains), StepReference(THESIS_TARGET, t_step=0.2))
    result = loop.run(x0, 1.5, dt_out=0.02, rtol=1e-8, atol=1e-10)
    S, theta = result.signals, plant.theta
    V = np.array(
        [
            lyapunov(plant, gains, x, s, y, th, theta)
            for x, s, y, th in zip(result.x, S["s"], S["y_tilde"], S["theta_hat"])
        ]
    )
    assert V[0] == pytest.approx(0.5 * theta @ gains.K_theta @ theta, rel=1e-12)
    assert np.abs(S["eta_ee_d"][-1] - S["eta_ee_d"][0]).max() > 0.05  # the reference really moved
    assert np.all(np.diff(V) <= 1e-8 * V[0])
    assert V[-1] < V[0]


#: Largest |eta_ee - eta_ee_d| over the last 5 s of the short scenario [m, rad]
#: (measured: id 7e-7, aidc 2e-7, sta 5e-5, nrac 8e-4).
TRACKING_TOL = {"id": 1e-4, "aidc": 1e-4, "sta": 1e-3, "nrac": 5e-3}


@pytest.mark.parametrize("name", ["id", "aidc", "sta", "nrac"])
def test_controller_reaches_the_reference_in_a_short_scenario(compiled_plant, x0, name):
    """The thesis-motion step, moved to t = 1 s and run for 25 s, each with its
    scenario solver on the compiled backend (the same laws as numpy's, checked
    against them in test_codegen; 25 s on numpy cost 2.5 min of the suite):
    the end-effector tracks the filtered reference within TRACKING_TOL and ends
    within 3 cm / 0.01 rad of [2, 0, 3, 0, 0, -0.5] (the filter itself is
    1.5 cm short of it at 25 s)."""
    plant, solver = compiled_plant, motion_controller(name).solver
    loop = ClosedLoop(plant, make_controller(name, plant), StepReference(THESIS_TARGET, t_step=1.0))
    assert loop.compiled
    result = loop.run(
        x0,
        25.0,
        method=solver.compiled_method or solver.method,
        rtol=solver.rtol,
        atol=solver.atol,
        dt_out=0.25,
        fixed_step=solver.fixed_step,
    )
    S = result.signals
    err = np.abs(S["eta_ee"] - S["eta_ee_d"])[result.t >= 20.0]
    assert err.max() < TRACKING_TOL[name]
    final = np.abs(S["eta_ee"][-1] - np.array(THESIS_TARGET))
    assert final[:3].max() < 0.03 and final[3:].max() < 0.01
    assert np.all(np.isfinite(S["u_T"])) and S["cond_B_b"].max() < 50


def test_sta_gains_are_constant_inside_the_boundary(plant, x0):
    """(4.41) in closed loop: with alpha_m = 0.02 every sampled |s_i| stays
    inside and alpha never moves; with alpha_m = 1e-7 the same run leaves the
    band and alpha grows at omega sqrt(gamma/2). (4.40)'s constant term is
    lambda (spec §7), or ``beta0`` when the gains give one."""
    runs = {}
    for alpha_m, beta0 in ((0.02, 17.0), (1e-7, None)):
        gains = STAGains(alpha_m=alpha_m, beta0=beta0)
        loop = ClosedLoop(plant, STA(plant, gains), StepReference(THESIS_TARGET, t_step=0.2))
        runs[alpha_m] = loop.run(x0, 2.0, method="RK23", dt_out=0.05, fixed_step=5e-3).signals
    inside, outside = runs[0.02], runs[1e-7]
    assert np.abs(inside["s"]).max() <= 0.02
    assert np.all(inside["alpha"] == STAGains().alpha0)
    grown = outside["alpha"][-1] - STAGains().alpha0
    assert np.all(grown > 0) and np.all(grown <= 2.0 * 0.5 * np.sqrt(0.5) + 1e-12)
    np.testing.assert_allclose(outside["beta"], 2 * outside["alpha"] + 15 + 4)  # (4.40)
    np.testing.assert_allclose(inside["beta"], 2 * inside["alpha"] + 17 + 4)


def test_nrac_warm_start_lowers_the_peak_thrust(compiled_plant, x0):
    """Thesis 4.5.3: starting NRAC from theta_hat(0) = [1, 2, 50, 2, 2] instead
    of zeros gives a smaller peak |u_T| and smoother inputs (measured: 52.6 N
    vs 55.6 N peak, total variation 1710 N vs 2418 N over 10 s, on either backend)."""
    plant, peaks, variation = compiled_plant, {}, {}
    for theta0 in ((0.0,) * 5, (1.0, 2.0, 50.0, 2.0, 2.0)):
        loop = ClosedLoop(plant, NRAC(plant, NRACGains(theta_hat0=theta0)), StepReference(THESIS_TARGET, t_step=0.5))
        u_T = loop.run(x0, 10.0, method="BDF", rtol=1e-4, atol=1e-6, dt_out=0.05).signals["u_T"]
        peaks[theta0], variation[theta0] = np.abs(u_T).max(), np.abs(np.diff(u_T, axis=0)).sum()
    cold, warm = (0.0,) * 5, (1.0, 2.0, 50.0, 2.0, 2.0)
    assert peaks[warm] < peaks[cold]
    assert variation[warm] < variation[cold]

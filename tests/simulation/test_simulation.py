"""Simulated motion against conservation laws and a closed-form solution."""

from __future__ import annotations

import json

import numpy as np
import pytest

import usm_dyn
from usm_dyn.cli import main as cli_main
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.plant.state import quaternion_rate, quaternion_to_rotation


def mechanical_energy(usm, result):
    return np.array([usm.kinetic_energy(x) + usm.potential_energy(x) for x in result.x])


def test_energy_is_conserved_without_drag(rng):
    """theta = 0, no inputs: kinetic (with added mass) plus potential energy
    (weight and buoyancy) is constant. Kirchhoff's added-mass form conserves
    energy, so this checks M, C and g together. Measured drift: 5e-9 of K(0)."""
    usm = usm_dyn.load("thesis", theta=[0, 0, 0, 0])
    x0 = get_scenario("passive").initial_state(usm)
    x0[usm.layout.zeta] += 0.3 * rng.normal(size=usm.nv)
    result = usm_dyn.simulate(usm, x0, 20.0, method="DOP853", rtol=1e-9, atol=1e-11, dt_out=0.1)
    E = mechanical_energy(usm, result)
    K0 = usm.kinetic_energy(x0)
    assert K0 > 10.0
    assert np.abs(E - E[0]).max() < 1e-6 * K0


def test_energy_decreases_monotonically_with_drag():
    usm = usm_dyn.load("thesis")
    x0 = get_scenario("passive").initial_state(usm)
    result = usm_dyn.simulate(usm, x0, 10.0, rtol=1e-9, atol=1e-11, dt_out=0.05)
    E = mechanical_energy(usm, result)
    K0 = usm.kinetic_energy(x0)
    assert np.all(np.diff(E) <= 1e-9 * K0)
    assert E[-1] < E[0] - 0.5 * K0  # most of it is gone after 10 s


def test_single_link_heave_decays_as_closed_form():
    """One level L link with pure heave w0: the drag resultant passes through
    the centre of gravity, so it stays in heave and obeys
    ``(m + m_A) w_dot = -(k_L w + k_N |w| w)`` with
    ``k_L = rho pi r l C_dL v_ref`` and ``k_N = rho r C_dC l``."""
    usm = usm_dyn.from_chain(("L", ""))
    kind, h, rho = usm.kinds[0], usm.hydro, usm.params.environment.rho
    r, l = kind.radius, kind.length
    m_e = kind.mass + rho * np.pi * r**2 * h.C_a * l
    a = rho * np.pi * r * l * h.C_dL * h.v_ref
    b = rho * r * h.C_dC * l
    w0 = 0.5
    x0 = usm.layout.pack([0, 0, 0], [1, 0, 0, 0], [], [0, 0, w0, 0, 0, 0])
    result = usm_dyn.simulate(usm, x0, 10.0, method="DOP853", rtol=1e-11, atol=1e-13, dt_out=0.1)
    t = result.t
    e = np.exp(-a * t / m_e)
    w_exact = a * w0 * e / (a + b * w0 * (1 - e))
    z_exact = m_e / b * np.log1p(b * w0 * (1 - e) / a)
    np.testing.assert_allclose(result.velocities[:, 2], w_exact, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(result.positions[:, 2], z_exact, rtol=1e-6, atol=1e-9)
    others = np.delete(result.velocities, 2, axis=1)
    assert np.abs(others).max() < 1e-9
    assert w_exact[-1] < 0.5 * w0  # the test covers real decay


def test_quaternion_feedback_restores_the_norm():
    """Thesis (2.19): the kinematic part is orthogonal to p, so
    ``d|p|^2/dt = gamma (1 - |p|^2) |p|^2`` exactly."""
    p = np.array([0.8, 0.3, -0.5, 0.2]) * 1.01
    omega = np.array([0.4, -1.2, 0.7])
    gamma = 3.0
    rate = quaternion_rate(p, omega, gamma)
    assert 2 * p @ rate == pytest.approx(gamma * (1 - p @ p) * (p @ p), rel=1e-12)


def test_quaternion_rate_matches_body_angular_velocity():
    """R(p + h p_dot) = R(p) exp(h S(omega_body)) to first order."""
    from scipy.spatial.transform import Rotation

    p = np.array([0.8, 0.3, -0.5, 0.2])
    p /= np.linalg.norm(p)
    omega = np.array([0.4, -1.2, 0.7])
    h = 1e-7
    R1 = quaternion_to_rotation(p + h * quaternion_rate(p, omega, 0.0))
    R_expected = quaternion_to_rotation(p) @ Rotation.from_rotvec(h * omega).as_matrix()
    np.testing.assert_allclose(R1, R_expected, atol=1e-12)


@pytest.mark.parametrize("gamma", [0.0, 2.0])
def test_integrated_quaternion_norm_follows_the_feedback_of_2_19(gamma):
    """The raw integrated state (before the result's normalisation), started
    with |p|^2 = 1.0201 on a moving robot: the kinematic part of (2.17) keeps
    the norm, and the feedback of (2.19) makes n = |p|^2 obey
    ``n_dot = gamma (1 - n) n``, so ``n(t) = 1 / (1 + (1/n0 - 1) e^(-gamma t))``.
    With gamma = 0 the perturbation stays (it drifts with the integration error)."""
    from usm_dyn.simulation.integrators import integrate

    usm = usm_dyn.load("thesis")
    x0 = get_scenario("passive").initial_state(usm)
    x0[usm.layout.zeta][3:6] = [0.3, -0.4, 0.5]  # the base spins, so the kinematic part is not zero
    x0[usm.layout.p] *= 1.01
    n0 = 1.01**2
    zeros = np.zeros(usm.n_thrusters), np.zeros(usm.n_joints)
    t, z, _, _ = integrate(
        lambda t, x: usm.state_derivative_unchecked(x, *zeros, None, gamma),
        x0,
        2.0,
        "DOP853",
        1e-10,
        1e-12,
        np.inf,
        0.1,
    )
    n = np.sum(z[:, usm.layout.p] ** 2, axis=1)
    if gamma == 0:
        np.testing.assert_allclose(n, n0, rtol=1e-8)
    else:
        np.testing.assert_allclose(n, 1 / (1 + (1 / n0 - 1) * np.exp(-gamma * t)), rtol=1e-8)
        assert abs(n[-1] - 1) < 0.1 * (n0 - 1)


def test_solver_methods_agree():
    usm = usm_dyn.load("thesis")
    x0 = get_scenario("passive").initial_state(usm)
    finals = {}
    for method in ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"):
        result = usm_dyn.simulate(usm, x0, 0.3, method=method, rtol=1e-8, atol=1e-10, dt_out=0.1)
        finals[method] = result.x[-1]
    for method, xf in finals.items():
        np.testing.assert_allclose(xf, finals["DOP853"], atol=1e-5, err_msg=method)


def test_initial_state_puts_the_ee_at_the_origin():
    usm = usm_dyn.load("thesis")
    x0 = state_with_ee_at(usm, thesis_initial_joints(usm))
    np.testing.assert_allclose(usm.ee_pose(x0), 0, atol=1e-12)
    np.testing.assert_allclose(x0[usm.layout.q], [0, np.pi / 4, 0, np.pi / 4, np.pi / 4, 0, np.pi / 4, 0])


def test_non_finite_input_stops_the_run_naming_time_and_term():
    usm = usm_dyn.load("thesis")
    x0 = get_scenario("passive").initial_state(usm)

    def inputs(t, x):
        u_T = np.zeros(usm.n_thrusters)
        if t > 0.25:
            u_T[3] = np.nan
        return u_T, np.zeros(usm.n_joints)

    with pytest.raises(usm_dyn.NonFiniteError) as info:
        usm_dyn.simulate(usm, x0, 1.0, inputs=inputs)
    assert info.value.term == "input u_T"
    assert 0.25 < info.value.t < 0.5
    assert "t = 0.2" in str(info.value) or "t = 0.3" in str(info.value) or "t = 0.4" in str(info.value)


def test_result_round_trips_through_npz(tmp_path):
    usm = usm_dyn.load("thesis")
    result = usm_dyn.simulate(usm, get_scenario("passive").initial_state(usm), 0.2, dt_out=0.05)
    path = result.save(tmp_path / "run.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no temporary left
    back = usm_dyn.load_result(path)
    np.testing.assert_array_equal(back.x, result.x)
    np.testing.assert_allclose(back.t, [0, 0.05, 0.1, 0.15, 0.2], rtol=0, atol=1e-15)
    assert back.joints.shape == (5, 8) and back.velocities.shape == (5, 14)
    assert back.meta["model"]["variant"] == "thesis"


def test_cli_simulate_passive_writes_npz_with_meta(tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert cli_main(["simulate", "passive", "--t-final", "0.5", "--save", str(out), "--plot", str(tmp_path)]) == 0
    assert f"saved {out}" in capsys.readouterr().out
    with np.load(out) as npz:
        assert {"t", "x", "meta"} <= set(npz.files)
        assert npz["x"].shape == (npz["t"].size, 13 + 2 * 8)
        meta = json.loads(str(npz["meta"]))
    assert meta["scenario"] == "passive"
    assert meta["model"]["variant"] == "thesis"
    assert meta["model"]["theta"] == [0.2, 0.1, 0.8, 0.1]
    assert meta["solver"]["method"] == "RK45"
    assert {"pin", "numpy", "scipy", "python"} <= set(meta["versions"])
    assert (tmp_path / "passive.png").stat().st_size > 10_000


def test_cli_errors_are_one_line(capsys):
    assert cli_main(["simulate", "no-such-scenario"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown scenario 'no-such-scenario'") and "\n" not in err
    assert cli_main(["simulate", "passive", "--theta", "1,2", "--t-final", "0.1"]) == 2
    assert "theta" in capsys.readouterr().err


def test_cli_closed_loop_errors_are_one_line(capsys):
    assert cli_main(["simulate", "thesis-motion", "--controller", "pid"]) == 2
    assert (
        "unknown controller 'pid' for thesis-motion; expected one of ['id', 'aidc', 'sta', 'nrac', 'aidc-full', 'nmpc']"
        in capsys.readouterr().err
    )
    assert cli_main(["simulate", "thesis-motion", "--controller", "aidc", "--theta0", "1,2,3"]) == 2
    assert "--theta0: expected 4 values for aidc, got 3" in capsys.readouterr().err
    assert cli_main(["simulate", "thesis-motion", "--controller", "sta", "--theta0", "1,2,3,4"]) == 2
    assert "--theta0: applies to aidc, nrac, not" in capsys.readouterr().err
    assert cli_main(["simulate", "passive", "--controller", "aidc"]) == 2
    assert "--controller: for thesis-motion, thesis-valve only, not 'passive'" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_integrate_matches_solve_ivp_and_shows_observers_every_accepted_step(method):
    """A forced, damped oscillator with a step in its forcing at a breakpoint:
    the samples equal ``solve_ivp``'s (restarted at the breakpoint; BDF given the Jacobian that
    ``integrate`` steps with), and ``on_step`` sees exactly ``solve_ivp``'s accepted steps, in order."""
    from scipy.integrate import solve_ivp

    from usm_dyn.simulation.integrators import forward_difference_jacobian, integrate

    def rhs(t, z):
        return np.array([z[1], -4.0 * z[0] - 0.3 * z[1] + (1.0 if t >= 0.7 else 0.0)])

    steps = []
    t, z, nfev, _ = integrate(
        rhs, [1.0, 0.0], 2.0, method, 1e-9, 1e-11, np.inf, 0.1, breakpoints=(0.7,), on_step=lambda s, y: steps.append(s)
    )
    options = dict(method=method, rtol=1e-9, atol=1e-11, dense_output=True)
    if method == "BDF":
        options["jac"] = forward_difference_jacobian(rhs)
    first = solve_ivp(rhs, (0.0, 0.7), [1.0, 0.0], **options)
    second = solve_ivp(rhs, (0.7, 2.0), first.y[:, -1], **options)
    np.testing.assert_allclose(steps, np.concatenate([first.t[1:], second.t[1:]]), rtol=0, atol=1e-14)
    assert nfev == first.nfev + second.nfev
    expected = np.concatenate([first.sol(t[t < 0.7]).T, second.sol(t[t >= 0.7]).T])
    np.testing.assert_allclose(z, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(t, np.round(np.arange(0.0, 2.0 + 1e-9, 0.1), 12), atol=1e-12)


def test_a_passive_body_drifts_with_the_current_at_the_linear_drag_time_constant():
    """One level, neutrally buoyant L link in a vertical current w_c, linear
    drag only. The drag resultant passes through the centre of gravity (as in
    the heave test above), so the relative heave velocity decays as
    ``(m + m_A) w_dot = -k_L (w - w_c)``: ``w = w_c (1 - e^(-t/tau))`` with
    ``tau = (m + rho pi r^2 C_a l) / (rho pi r l C_dL v_ref)``, and
    ``z = w_c (t - tau (1 - e^(-t/tau)))``; nothing else moves."""
    w_c = 0.2
    usm = usm_dyn.from_chain(("L", ""), theta=[0.0, 0.0, 0.0, 0.1], current=[0.0, 0.0, w_c])
    kind, h, rho = usm.kinds[0], usm.hydro, usm.params.environment.rho
    r, l = kind.radius, kind.length
    tau = (kind.mass + rho * np.pi * r**2 * h.C_a * l) / (rho * np.pi * r * l * 0.1 * h.v_ref)
    x0 = usm.layout.pack([0, 0, 0], [1, 0, 0, 0], [], np.zeros(6))
    run = usm_dyn.simulate(usm, x0, 2 * tau, method="DOP853", rtol=1e-11, atol=1e-13, dt_out=tau / 20)
    t = run.t
    np.testing.assert_allclose(run.velocities[:, 2], w_c * (1 - np.exp(-t / tau)), rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(run.positions[:, 2], w_c * (t - tau * (1 - np.exp(-t / tau))), rtol=1e-7, atol=1e-10)
    assert np.abs(np.delete(run.velocities, 2, axis=1)).max() < 1e-9 and run.velocities[-1, 2] > 0.8 * w_c


def test_inputs_of_every_kind_do_the_work_the_energy_balance_says():
    """Constant thrust, joint torques and an end-effector wrench on a drag-free
    robot: the change of kinetic plus potential energy equals the work of the
    inputs, ``int zeta . (B u_T + [0; u_J] - J_w^T h_ee) dt``, which checks that
    ``simulate`` hands each input to the dynamics with its sign. A non-default
    quaternion gain is recorded and changes nothing on a unit quaternion."""
    usm = usm_dyn.load("thesis", theta=[0.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(11)
    u_T, u_J, h_ee = rng.normal(size=usm.n_thrusters), rng.normal(size=usm.n_joints), rng.normal(size=6)
    x0 = state_with_ee_at(usm, thesis_initial_joints(usm))
    runs = {
        gamma: usm_dyn.simulate(
            usm,
            x0,
            1.0,
            inputs=lambda t, x: (u_T, u_J, h_ee),
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
            dt_out=0.005,
            quaternion_gain=gamma,
        )
        for gamma in (1.0, 5.0)
    }
    run = runs[5.0]
    assert run.meta["solver"]["quaternion_gain"] == 5.0
    np.testing.assert_allclose(run.x, runs[1.0].x, atol=1e-8)
    energy = np.array([usm.kinetic_energy(x) + usm.potential_energy(x) for x in run.x])
    tau = np.array(
        [
            usm.thrust_matrix(x) @ u_T + np.concatenate([np.zeros(6), u_J]) - usm.ee_jacobian_world(x).T @ h_ee
            for x in run.x
        ]
    )
    power = np.einsum("ij,ij->i", run.velocities, tau)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(run.t))])
    assert np.abs(energy[-1] - energy[0]) > 0.1  # the inputs really do work
    np.testing.assert_allclose(energy - energy[0], work, atol=1e-4 * np.abs(work).max())


def test_a_signal_inside_cvodes_interrupts_the_run_and_is_no_failed_integration():
    """casadi turns the KeyboardInterrupt of a Ctrl-C (or of the command line's
    SIGTERM) inside CVODES into a failed right-hand side; the run raises the
    KeyboardInterrupt, not an integration error, and the handlers are restored."""
    import os
    import signal
    import threading

    import casadi as ca

    from usm_dyn.errors import UsmError
    from usm_dyn.simulation.native import integrate_cvodes

    z, p = ca.MX.sym("z", 2), ca.MX.sym("p", 1)
    oscillator = ca.Function("oscillator", [z, p], [ca.vertcat(z[1], -p[0] * z[0])])
    run = lambda: integrate_cvodes(oscillator, lambda t: [1e6], [1.0, 0.0], [0.0, 1e4], 1e-12, 1e-14)  # noqa: E731
    armed = threading.Event()

    def terminate(signum, frame):  # the command line's SIGTERM handler, disarmed outside the block below
        if armed.is_set():
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        armed.set()
        timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGTERM))
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            run()  # 1e4 s of a 1000 rad/s oscillator at rtol 1e-12: minutes of CVODES
        armed.clear()
        timer.join()
        assert signal.getsignal(signal.SIGTERM) is terminate
    finally:
        armed.clear()
        signal.signal(signal.SIGTERM, previous)
    # without a signal, a failing integration is still an integration error: sqrt(z_0) is NaN after t = 1 s
    past_its_domain = ca.Function("past_its_domain", [z, p], [ca.vertcat(-1.0, ca.sqrt(z[0]))])
    with pytest.raises(UsmError, match="integration failed between t = 0 s and 2 s"):
        integrate_cvodes(past_its_domain, lambda t: [0.0], [1.0, 1.0], [0.0, 2.0], 1e-8, 1e-10)


def test_the_difference_jacobian_is_the_closed_form_one_and_survives_a_state_nothing_reads():
    """The forward-difference Jacobian equals the closed form of a nonlinear rate to 1e-6, and
    a stiff run with a state that no rate reads (its column zero: scipy's own finite differences
    raise their step for it without bound) finishes on the closed-form solution."""
    from usm_dyn.simulation.integrators import forward_difference_jacobian, integrate

    def rates(t, z):
        return np.array([np.sin(z[0]) * z[1], z[0] ** 2 - 3.0 * z[1], 0.0])

    z = np.array([0.4, -1.3, 7.0])
    exact = np.array(
        [[np.cos(z[0]) * z[1], np.sin(z[0]), 0.0], [2.0 * z[0], -3.0, 0.0], [0.0, 0.0, 0.0]],
    )
    np.testing.assert_allclose(forward_difference_jacobian(rates)(0.0, z), exact, atol=1e-6)

    def stiff(t, z):  # x follows cos(t) at 1e3 1/s; the second state is read by nothing
        return np.array([-1e3 * (z[0] - np.cos(t)), 0.0])

    t, Z, _, _ = integrate(stiff, [1.0, 5.0], 200.0, "BDF", 1e-8, 1e-10, 0.05, 1.0)
    lag = np.cos(t) + 1e-3 * np.sin(t)  # the forced response to first order in 1/1e3
    np.testing.assert_allclose(Z[:, 0], lag, atol=1e-5)
    np.testing.assert_array_equal(Z[:, 1], 5.0)

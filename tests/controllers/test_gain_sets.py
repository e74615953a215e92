"""Spec §11: the named gain sets, the rule behind ``realistic``, no wind-up and the discrete projection.

References: the loop's phase in closed form (the rule), the continuous
closed loop's own linearisation (the sampled one at a high rate), the
thesis's gains' known failure at 100 Hz with a delay (spec §9), and the
box itself (the projection).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from conftest import one_error_line
from scipy.optimize import brentq

from usm_dyn import cli
from usm_dyn.controllers.gain_sets import PHASE_MARGIN_DEG, LoopTiming, adaptation_scale, crossover_rate
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.linearization import closed_loop_jacobian, sampled_spectrum
from usm_dyn.controllers.loop.step import ControllerStep
from usm_dyn.controllers.motion.aidc import DRAG_BOX
from usm_dyn.errors import ParameterError
from usm_dyn.experiments.thesis_motion import controller_gains, thesis_motion_loop
from usm_dyn.ops import NUMPY

T200_100HZ = LoopTiming(lag=0.1, rate=100.0, delay_samples=1)


@pytest.mark.parametrize(
    "timing", [T200_100HZ, LoopTiming(0.1, 1000.0, 1), LoopTiming(0.0, 100.0, 1), LoopTiming(0.02, None, 0)]
)
def test_the_rule_leaves_its_phase_margin_at_the_rate_it_picks(timing):
    """``k_s / p`` behind the lag and the dead time, in closed form: its phase at
    ``omega = k_s`` is -180 deg + the margin, and the true crossover (where the lag
    lowers the gain below 1) lies below ``k_s``, so the true margin is larger."""
    k = crossover_rate(timing)

    def loop(w):
        p = 1j * w
        return k / p / (1 + p * timing.lag) * cmath.exp(-p * timing.dead_time)

    assert math.degrees(cmath.phase(loop(k))) == pytest.approx(-180.0 + PHASE_MARGIN_DEG, abs=1e-9)
    w_c = brentq(lambda w: abs(loop(w)) - 1.0, 1e-6, k * (1 + 1e-12))
    assert math.degrees(cmath.phase(loop(w_c))) + 180.0 >= PHASE_MARGIN_DEG - 1e-9
    assert crossover_rate(LoopTiming()) is None  # ideal and continuous: nothing bounds the gains


def test_the_realistic_set_follows_the_rule_and_the_thesis_set_is_spec_5():
    g = controller_gains("aidc", gain_set="realistic", timing=T200_100HZ)
    k = crossover_rate(T200_100HZ)
    assert g.k_s == pytest.approx(k) and np.allclose(g.Lambda, k / 4 * np.eye(14))
    assert not g.K_D.any() and not g.K_P.any()
    thesis = controller_gains("aidc")
    assert np.allclose(g.K_theta, thesis.K_theta * (500.0 / k) ** 2) and adaptation_scale(500.0) == 1.0
    assert thesis.k_s == 0 and np.allclose(thesis.K_D, 500 * np.eye(14))
    # ideal actuators and continuous control: the realistic set is the thesis's
    assert np.allclose(controller_gains("id", gain_set="realistic").K_D, thesis.K_D)
    with pytest.raises(ParameterError, match="nrac has no realistic set yet"):
        controller_gains("nrac", gain_set="realistic", timing=T200_100HZ)
    # STA's: the surface ten times slower than the crossover, the relay's constant untied (STAGains.realistic)
    sta = controller_gains("sta", gain_set="realistic", timing=T200_100HZ)
    assert sta.lambda_ == pytest.approx(10.0 / k) and sta.beta0 == 0.0 and sta.epsilon == 0.2


def test_the_sampled_linearisation_at_a_high_rate_is_the_continuous_one():
    """At 2 kHz with no delay the period map's eigenvalues ``mu`` give the continuous
    loop's own (``log(mu) f``) to O(h lambda), for the modes the gains set (the
    continuous Jacobian: ``closed_loop_jacobian``, the loop without a sample)."""
    gains = {"K_D": 0.0, "k_s": 6.0, "Lambda": 1.5, "K_P": 0.0}
    sampled, x0 = thesis_motion_loop("id", actuation=Actuation("ideal", "pinv", 2000.0, 0), gains=gains)
    continuous, _ = thesis_motion_loop("id", gains=gains)
    z = continuous.initial_state(x0)
    lam = np.linalg.eigvals(closed_loop_jacobian(continuous, 0.0, z))
    mu = sampled_spectrum(sampled, x0, 0.0).continuous_rates
    slow = lam[(np.abs(lam) > 0.05) & (np.abs(lam) < 20)]
    assert slow.size >= 10
    for value in slow:
        assert np.min(np.abs(mu - value)) < 1e-2 * abs(value), value


def test_at_100_hz_with_a_delay_the_realistic_set_is_stable_and_the_thesis_set_is_not():
    """Spec §9: the thesis's K_D = 500 I is far beyond a 100 Hz loop with a delay; the rule's set holds."""
    radius = {}
    for name in ("thesis", "realistic"):
        loop, x0 = thesis_motion_loop("id", actuation=Actuation("t200", "qp", 100.0, 1), gain_set=name)
        spectrum = sampled_spectrum(loop, x0, 0.0)
        radius[name] = spectrum.radius
        # the reference filter's own modes, 4 p^2 + 3 p + 0.5 = 0 (p = -1/4, -1/2), six of each, advanced
        # by forward Euler at the sample (1 + p T), are the loop's
        for p in (-0.25, -0.5):
            assert np.sum(np.abs(spectrum.eigenvalues - (1 + p / 100.0)) < 1e-8) >= 6
    assert radius["realistic"] < 1.0 < radius["thesis"]


def test_a_command_at_its_limit_stops_the_adaptation_and_a_free_one_does_not():
    """Conditional integration (spec §11): the same state with a large velocity error gives
    AIDC's update on ideal actuators, and none where t200's limits cut the command; the
    generated step (casadi) holds it the same way."""
    from usm_dyn.codegen.generators.controller_step import step_core_function

    x_error = None
    rates = {}
    for actuators in ("ideal", "t200"):
        loop, x0 = thesis_motion_loop("aidc", actuation=Actuation(actuators, "pinv", 100.0, 0), gain_set="thesis")
        z = loop.initial_state(x0)
        if x_error is None:
            x_error = np.random.default_rng(3).normal(scale=0.3, size=loop.plant.nv)
        nx = loop.plant.layout.size  # the plant's state leads z, then the filter [eta, eta_dot]
        z[:nx][loop.plant.layout.zeta] = x_error
        z[nx + 6 : nx + 12] = 0.5  # a moving reference: zeta_r, and so the regressor, not zero
        sample, state_next, _ = loop.controller_update(12.0, z)
        xc = loop.layout.split_controller(sample.rates)[2]
        rates[actuators] = xc
        saturated = loop.actuators.saturated(*sample.command) if loop.actuators.limited else np.zeros(1, bool)
        step = ControllerStep(loop)
        core = step_core_function(step, "core")
        *_, generated = core(
            step.measurement(z), step.reference(12.0), z[loop.layout.controller], step.packed_parameters()
        )
        np.testing.assert_allclose(np.asarray(generated).ravel(), state_next, rtol=1e-9, atol=1e-12)
        assert saturated.any() == (actuators == "t200"), actuators
    assert np.abs(rates["ideal"]).max() > 1e-6
    assert not rates["t200"].any()


def test_the_discrete_projection_never_leaves_the_box_at_any_step():
    """AIDC projected onto spec §6's box, sampled at 5 Hz with a large velocity error: each
    update is clipped to the box, with no boundary layer past its faces."""
    loop, x0 = thesis_motion_loop(
        "aidc", actuation=Actuation("ideal", "pinv", 5.0, 0), projection=DRAG_BOX, gain_set="thesis"
    )
    step = ControllerStep(loop)
    state = step.initial_state(x0)
    xc = next(e for e in step.state_layout if e.name == "xc")
    rng = np.random.default_rng(1)
    reached = set()
    for _ in range(40):
        x = x0.copy()
        x[loop.plant.layout.zeta] = rng.normal(scale=2.0, size=loop.plant.nv)
        state = step.step(x, step.reference(12.0), state).state_next
        theta = state[xc.offset : xc.offset + xc.size]
        assert DRAG_BOX.contains(theta), theta
        reached |= {i for i in range(4) if theta[i] in (DRAG_BOX.lower[i], DRAG_BOX.upper[i])}
    assert reached  # the faces were reached, and held


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--gains", "fast"], "--gains: expected one of ['thesis', 'realistic'] or a .toml file, got 'fast'"),
        (["--gains", "missing.toml"], "--gains missing.toml: cannot read it"),
        (["--gain", "K_Q=3"], "gains of id: unknown ['K_Q']"),
        (["--gain", "k_s=-1"], "k_s [1/s]"),
        (["--gain", "Lambda=1,2,3"], "Lambda: expected a 14x14 matrix"),
        (["--controller", "nrac", "--gains", "realistic"], "nrac has no realistic set yet"),
    ],
)
def test_the_gains_flags_are_checked_before_the_run(capsys, argv, expected):
    base = ["simulate", "thesis-motion", "--controller", "id", "--t-final", "0.1", "--quiet"]
    if "--controller" in argv:
        base = base[:2] + base[4:]
    one_error_line(capsys, [*base, *argv], expected)


def test_a_gains_file_and_a_gain_flag_reach_the_controller_and_the_metadata(tmp_path, capsys):
    import usm_dyn

    path = tmp_path / "mine.toml"
    path.write_text('set = "realistic"\nLambda = 2.0\n')
    out = tmp_path / "run.npz"
    argv = ["simulate", "thesis-motion", "--controller", "id", "--actuators", "t200", "--control-rate", "100"]
    argv += ["--gains", str(path), "--gain", "k_s=3.5", "--t-final", "0.05", "--save", str(out)]
    assert cli.main([*argv, "--reference-limit"]) == 0
    assert "(realistic gains, Lambda, k_s replaced)" in capsys.readouterr().out
    meta = usm_dyn.load_result(out).meta
    g = meta["controller"]["gains"]
    assert meta["gain_set"] == "realistic" and meta["gain_file"] == str(path)
    assert meta["gain_overrides"] == ["Lambda", "k_s"] and meta["reference_limit"] == [0.07] * 3 + [0.03] * 3
    assert g["k_s"] == 3.5 and np.allclose(g["Lambda"], 2.0 * np.eye(14)) and not np.any(g["K_D"])
    # without --gains the run on t200 gets the realistic set, an ideal continuous one the thesis's
    assert cli.main([*argv[:8], "--t-final", "0.05", "--save", str(out)]) == 0
    meta = usm_dyn.load_result(out).meta
    assert meta["gain_set"] == "realistic" and meta["reference_limit"] is None


def test_a_sampled_run_converges_to_the_continuous_run_as_the_rate_grows():
    """One set of gains (the rule's for t200 at 100 Hz, fixed), no delay, from a velocity
    error: the sampled loop's end-effector pose after 0.3 s approaches the continuous
    loop's at first order in the period (a zero-order hold is O(h) off)."""
    gains = {"K_D": 0.0, "k_s": 4.84, "Lambda": 1.21, "K_P": 0.0}

    def pose(rate):
        loop, x0 = thesis_motion_loop("id", actuation=Actuation("ideal", "pinv", rate, 0), gains=gains)
        x0[loop.plant.layout.zeta] = 0.05 * np.linspace(-1.0, 1.0, loop.plant.nv)
        result = loop.run(x0, 0.3, method="RK23", fixed_step=5e-4, dt_out=0.3)
        return result.signals["eta_ee"][-1]

    reference = pose(None)
    errors = [np.abs(pose(rate) - reference).max() for rate in (50.0, 200.0, 800.0)]
    # first order: four times the rate, four times closer (measured 4.06 and 4.02)
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)
    assert errors[1] / errors[2] == pytest.approx(4.0, rel=0.05)


@pytest.mark.parametrize("controller", ["ic", "fc"])
def test_a_command_at_its_limit_stops_the_outer_loops_integrators(controller):
    """IC's and FC's own states (their integrators) stop while a command is at its limit,
    and move with free actuators; the command filter runs on in both (spec §11)."""
    from usm_dyn.experiments.thesis_valve import valve_loop

    rates = {}
    for actuators in ("ideal", "t200"):
        loop, x0 = valve_loop(controller, actuation=Actuation(actuators, "pinv"))
        z = loop.initial_state(x0)
        nx = loop.plant.layout.size
        z[:nx][loop.plant.layout.zeta] = np.random.default_rng(5).normal(scale=0.5, size=loop.plant.nv)
        z[:3] += 0.05  # the end-effector off its command: an error for the integrators
        run = loop.new_run()
        run.begin_segment(50.0, z)  # in contact, the outer loop acting
        z_dot = run.rhs(50.0, z)
        outer = z_dot[loop.layout.split(np.arange(z.size)).outer]
        rates[actuators] = outer
    n_law = loop.outer.n_law_states
    assert np.abs(rates["ideal"][:n_law]).max() > 1e-9
    assert not rates["t200"][:n_law].any()
    assert np.abs(rates["t200"][n_law:]).max() > 1e-9  # the command filter is not held


def test_thesis_valve_runs_aidc_with_the_set_of_its_timing(capsys):
    """Inside IC and FC, AIDC gets the realistic set on t200 at 100 Hz with a delay (its
    k_s the rule's), the thesis's with ideal actuators; a set's name is checked first."""
    from usm_dyn.experiments.thesis_valve import valve_loop

    realistic, _ = valve_loop("fc", actuation=Actuation("t200", "qp", 100.0, 1))
    assert realistic.controller.gains.k_s == pytest.approx(crossover_rate(LoopTiming(0.1, 100.0, 1)))
    thesis, _ = valve_loop("fc")
    assert thesis.controller.gains.k_s == 0 and np.allclose(np.diag(thesis.controller.gains.K_D), 500.0)
    forced, _ = valve_loop("ic", actuation=Actuation("t200", "qp", 100.0, 1), gain_set="thesis")
    assert forced.controller.gains.k_s == 0
    one_error_line(
        capsys,
        ["simulate", "thesis-valve", "--gains", "fast", "--t-final", "0.1", "--quiet"],
        "thesis-valve --gains: expected one of ['thesis', 'realistic'], got 'fast'",
    )


def test_a_contact_damping_is_the_wrench_rate_and_its_gain_the_generalised_force_rate():
    """The valve's damping is the derivative of its wrench by the end-effector's twist (central
    differences of thesis (2.49)), and ``gamma J^T D J`` the derivative of the generalised force
    ``gamma J^T h(J zeta)`` by the velocities (Pinocchio's Jacobian, differenced)."""
    from usm_dyn.controllers.gain_sets import CONTACT_DAMPING_RATIO, contact_damping_gain
    from usm_dyn.experiments.thesis_valve import valve_loop
    from usm_dyn.plant.contact import EndEffectorMotion

    loop, x0 = valve_loop("ic", actuation=Actuation("t200", "qp", 100.0, 1))
    contact, model = loop.contact, loop.controller.usm
    motion = EndEffectorMotion.of(loop.plant, x0)
    p, u = contact.parameters(), contact.time_inputs(0.0, contact.new_state())

    def wrench(twist):
        return contact.wrench_expression(p, EndEffectorMotion(motion.position, motion.R_ee_to_world, twist), u, NUMPY)

    h = 1e-6
    D = np.column_stack([(wrench(h * e) - wrench(-h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(contact.damping(), D, atol=1e-6)
    J = model.ee_jacobian_world(x0)
    K = contact_damping_gain(model, x0, contact.damping())
    force = [CONTACT_DAMPING_RATIO * J.T @ wrench(J @ (h * e)) for e in np.eye(model.nv)]
    np.testing.assert_allclose(K, np.column_stack(force) / h, atol=1e-6 * np.abs(K).max())
    assert np.abs(K).max() > 100.0  # the valve's 450 N m s/rad, not the gripper's grams


def test_thesis_valve_realistic_sets_follow_the_interaction_rule():
    """On t200 at 100 Hz with a delay: AIDC's derivative gain carries the valve's damping, IC's
    integral is half the inner crossover, FC's moment integral a third of it; the thesis's
    sets with ideal actuators (gain_sets, interaction)."""
    from usm_dyn.controllers.gain_sets import contact_damping_gain
    from usm_dyn.experiments.thesis_valve import valve_loop

    k = crossover_rate(T200_100HZ)
    ic, x0 = valve_loop("ic", actuation=Actuation("t200", "qp", 100.0, 1))
    np.testing.assert_allclose(
        ic.controller.gains.K_D, contact_damping_gain(ic.controller.usm, x0, ic.contact.damping())
    )
    g = ic.outer.gains
    np.testing.assert_allclose(np.diag(g.K_I), k / 2)
    np.testing.assert_allclose(np.diag(g.K_S), 0.5)
    np.testing.assert_allclose(np.diag(g.K_D), 0.5 / k)
    fc, _ = valve_loop("fc", actuation=Actuation("t200", "qp", 100.0, 1))
    np.testing.assert_allclose(np.diag(fc.outer.force_gains.K_I), [1 / 20] * 3 + [k / 3 / 450] * 3)
    np.testing.assert_allclose(np.diag(fc.outer.gains.K_I), k / 2)
    thesis, _ = valve_loop("fc")
    np.testing.assert_allclose(np.diag(thesis.outer.gains.K_S), [30, 30, 30, 6, 6, 6])
    np.testing.assert_allclose(np.diag(thesis.outer.force_gains.K_I), [1 / 20] * 3 + [4.5 / 450] * 3)


def test_at_100_hz_with_a_delay_impedance_control_is_stable_with_its_realistic_set_only():
    """thesis-valve IC linearised at rest in contact (t200 + qp, 100 Hz, one sample of delay):
    spec §6's (5.7) inside the realistic AIDC is unstable (a loop gain of 30 around the inner
    loop); the realistic IC set is inside the unit circle."""
    from usm_dyn.experiments.studies.embedded_rate import measure_valve_radius

    radius = measure_valve_radius()
    assert radius["realistic"] < 1.0 < radius["thesis"]

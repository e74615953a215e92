"""thesis-valve (spec §6) closed loops on compressed timelines: the thesis's
stated results of 5.5 that this model reproduces, the ones it does not (as
linear-stability facts), the stuck valve, loss of contact and seeded noise.

The 100 s scenario is ``usm report thesis-valve`` (docs/thesis-valve.md). Here
the same task runs faster: a 4 s ramp through a critically damped reference
filter of 2 rad/s, and for FC a larger desired moment held for a shorter
time. Every other parameter is spec §6. Integration at rtol 1e-4 (the
thesis used 1e-3): the valve angle agrees with rtol 1e-6 to 4e-5 rad.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import FAST_VALVE_TASK
from scipy.spatial.transform import Rotation

from usm_dyn.controllers.interaction.force import ConstantWrench, ForceGains, PositionForceControl
from usm_dyn.controllers.loop.linearization import eigenvalues_at_rest
from usm_dyn.errors import ParameterError, VariantError
from usm_dyn.experiments.thesis_valve import ValveTask, thesis_valve, valve_loop
from usm_dyn.ops import NUMPY
from usm_dyn.plant.contact import Contact

#: On one worker, so that the module's fixtures (the IC run) are computed once.
pytestmark = pytest.mark.xdist_group("valve-runs")

#: Compressed timeline: ramp 1-5 s, filter settling in ~3 s, the valve sticks at 2 s (conftest's).
FAST = FAST_VALVE_TASK
SOLVER = dict(rtol=1e-4, atol=1e-6)


@pytest.fixture(scope="module")
def ic_run():
    return thesis_valve("ic", task=FAST, t_final=11.0, dt_out=0.05, **SOLVER)


def test_ic_turns_the_valve_to_pi_over_4_and_holds_it(ic_run):
    S, t = ic_run.signals, ic_run.t
    assert np.abs(S["valve_angle"][t >= 10.5] - np.pi / 4).max() < 0.02
    assert S["valve_angle"].max() < np.pi / 4 + 0.02  # no overshoot past the target
    # the valve resists: the end-effector exerts a positive moment while turning it
    assert S["h_ee"][:, 3].max() > 10.0


def test_aidc_alone_also_turns_the_valve_here():
    """Not thesis fig. 5.8: on this model AIDC alone tracks the filtered roll
    ramp and turns the valve (docs/thesis-valve.md explains why)."""
    run = thesis_valve("aidc", task=FAST, t_final=11.0, dt_out=0.05, **SOLVER)
    assert abs(run.signals["valve_angle"][-1] - np.pi / 4) < 1e-3


@pytest.mark.parametrize("C_dL_hat, unstable", [(1.4, False), (1.8, True)])
def test_ic_loop_goes_unstable_once_aidc_overestimates_linear_drag(C_dL_hat, unstable):
    """The cause of the IC run's oscillation (docs/thesis-valve.md): AIDC's
    linear drag estimate absorbs the valve's viscous moment, and past about
    1.55 (true 0.1) the IC loop has an unstable mode near 36 rad/s, even at rest."""
    from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains

    loop, x0 = valve_loop("ic")
    g = loop.controller.gains
    loop.controller = AIDC(
        loop.controller.usm,
        AIDCGains(K_D=g.K_D, K_P=g.K_P, Lambda=g.Lambda, K_theta=g.K_theta, theta_hat0=(0.0, 0.0046, 0.075, C_dL_hat)),
    )
    top = eigenvalues_at_rest(loop, x0, 0.0)[0]
    if unstable:
        assert top.real > 0.2 and abs(top.imag) == pytest.approx(36.5, abs=1.0)
    else:
        assert top.real < 1e-2


def test_the_box_keeps_the_ic_loop_stable_where_the_drift_made_it_unstable():
    """With the projection, C_dL_hat stops at 1.2: the estimate the 100 s IC run
    ends with (docs/thesis-valve.md) leaves the IC loop stable at rest, where
    1.8 (the drift's) is not (test above)."""
    from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains

    loop, x0 = valve_loop("ic")
    assert loop.controller.gains.projection == DRAG_BOX
    g = loop.controller.gains
    loop.controller = AIDC(
        loop.controller.usm,
        AIDCGains(
            K_D=g.K_D,
            K_P=g.K_P,
            Lambda=g.Lambda,
            K_theta=g.K_theta,
            theta_hat0=(0.0, 0.039, 0.64, 1.2),
            projection=DRAG_BOX,
        ),
    )
    assert eigenvalues_at_rest(loop, x0, 0.0)[0].real < 1e-6


@pytest.mark.parametrize("stuck", [False, True], ids=["free", "locked"])
def test_rate_form_fc_is_stable_at_rest_and_the_pose_form_with_5_8_is_not(stuck):
    """Spec §6's rule for the rate-form gains, first half: no eigenvalue of the
    loop linearised at rest with a positive real part (beyond rounding), on the
    free valve and on the lock. The printed pose form (5.5) with (5.8) has an
    unstable pair near 51 +- 125j rad/s on either."""
    t = 40.0 if stuck else 25.0  # on the plateau; after the lock engages at 30 s
    loop, x0 = valve_loop("fc", stuck=stuck)
    assert eigenvalues_at_rest(loop, x0, t)[0].real < 1e-6
    loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(fc_law="position"))
    top = eigenvalues_at_rest(loop, x0, t)[0]
    assert top.real > 40.0 and abs(top.imag) == pytest.approx(125.0, abs=10.0)


def test_on_the_realistic_grasp_the_rule_gives_fc_stable_gains_where_the_walls_are_not():
    """Spec §6's rule on the stiffness the end-effector pushes against (``rate_form_gains``): the
    wall's gains (20 N/m) on spec §12's grip (2000 N/m) put a pair near +26 +- 62j 1/s at rest;
    the rule on the grip's stiffness leaves no eigenvalue with a positive real part. IC is stable
    on the grip with its own gains."""
    from usm_dyn.controllers.interaction.force import RATE_FORM_GAINS

    loop, x0 = valve_loop("fc", grasp="realistic")
    assert eigenvalues_at_rest(loop, x0, 25.0)[0].real < 1e-6
    loop, x0 = valve_loop("fc", grasp="realistic", task=ValveTask(fc_gains=RATE_FORM_GAINS))
    top = eigenvalues_at_rest(loop, x0, 25.0)[0]
    assert top.real > 10.0 and abs(top.imag) == pytest.approx(62.0, abs=10.0)
    loop, x0 = valve_loop("ic", grasp="realistic")
    assert eigenvalues_at_rest(loop, x0, 25.0)[0].real < 1e-6


@pytest.mark.parametrize("stuck", [False, True], ids=["free", "locked"])
def test_rate_form_fc_tracks_a_constant_moment_within_2_percent(stuck):
    """Spec §6's rule, second half: a constant 6 N m command, from rest, is
    tracked within 2 % after at most 10 s (measured: 1.9 s on the free valve,
    2.0 s on the lock, with 29 % overshoot on the lock)."""
    loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(stuck_time=0.0))
    loop.outer.wrench = ConstantWrench((0.0, 0.0, 0.0, 6.0, 0.0, 0.0))
    run = loop.run(x0, 4.0, method="BDF", dt_out=0.05, **SOLVER)
    moment = run.signals["h_ee"][:, 3]
    late = run.t >= 3.0
    assert np.abs(moment[late] - 6.0).max() < 0.02 * 6.0
    turned = run.signals["valve_angle"][-1] - run.signals["valve_angle"][0]
    if stuck:  # the lock holds the valve at the angle its spring allows
        assert turned == pytest.approx(6.0 / 1000.0, rel=0.05)
    else:  # the free valve turns at h / k_mu
        assert turned > 0.8 * 6.0 / 450.0 * 3.0


def test_locked_valve_ic_moment_builds_up():
    """Thesis 5.4.1: on a stuck valve IC's integral action keeps pushing; the
    elastic lock (spec §6) lets the valve turn only by moment / k_lock."""
    run = thesis_valve("ic", task=FAST, stuck=True, t_final=3.0, dt_out=0.05, **SOLVER)
    moment, t = run.signals["h_ee"][:, 3], run.t
    before = moment[t < FAST.stuck_time].max()
    assert moment[-1] > 3 * before  # far past anything the free valve needed
    late = t >= t[-1] - 0.25
    assert np.polyfit(t[late], moment[late], 1)[0] > 0  # still rising at the end
    angle = run.signals["valve_angle"][t >= FAST.stuck_time]
    assert angle.max() - angle.min() < 1.2 * np.abs(moment).max() / 1000.0


def test_loss_of_contact_runs_through():
    """The end-effector is pulled back 5 cm past the wall and returns: the
    wall force drops to zero and comes back without the integration failing."""
    from usm_dyn.controllers.loop.reference import RampReference

    loop, x0 = valve_loop("ic", task=FAST)
    loop.reference = RampReference((-0.05, 0.0, 0.0, 0.0, 0.0, 0.0), 0.5, 1.5)
    result = loop.run(x0, 3.0, method="BDF", dt_out=0.05, **SOLVER)
    S = result.signals
    out_of_contact = S["wall_penetration"] < 0
    assert out_of_contact.any() and S["wall_penetration"].min() < -0.03
    np.testing.assert_array_equal(S["h_ee"][out_of_contact, 0], 0.0)
    assert np.all(np.isfinite(result.x))


def test_sensor_noise_with_a_fixed_seed_is_reproducible():
    runs = [
        thesis_valve("fc", task=FAST, t_final=0.1, sensor_noise=0.5, seed=seed, dt_out=0.05, **SOLVER)
        for seed in (3, 3, 4)
    ]
    np.testing.assert_array_equal(runs[0].signals["h_ee_m"], runs[1].signals["h_ee_m"])
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    assert np.abs(runs[0].signals["h_ee_m"] - runs[2].signals["h_ee_m"]).max() > 1e-3
    assert runs[0].meta["sensor"]["seed"] == 3 and runs[0].meta["sensor"]["noise_std"] == [0.5] * 6


def test_npz_has_the_interaction_keys(tmp_path):
    from usm_dyn.simulation.result import load_result

    run = thesis_valve("fc", task=FAST, t_final=0.2, dt_out=0.1, **SOLVER)
    back = load_result(run.save(tmp_path / "run.npz"))
    for key in ("valve_angle", "h_ee", "h_ee_m", "h_ee_d", "eta_ee_d_star", "eta_ee", "eta_ee_d", "u_T", "u_J"):
        assert key in back.signals, key
    assert back.meta["scenario"] == "thesis-valve" and back.meta["outer_loop"]["name"] == "fc"


def test_bad_valve_options_are_refused():
    with pytest.raises(VariantError, match="expected one of"):
        valve_loop("sta")
    with pytest.raises(ParameterError, match="--without-valve"):
        valve_loop("ic", stuck=True, with_valve=False)
    with pytest.raises(ParameterError, match="ramp_start"):
        ValveTask(ramp_start=5.0, ramp_end=1.0)
    with pytest.raises(ParameterError, match="before its"):
        ValveTask(fc_peak_moment=1e4).desired_wrench()
    with pytest.raises(ParameterError, match="fc_law: expected one of"):
        ValveTask(fc_law="pid")
    from usm_dyn.plant.contact import ValveParameters

    with pytest.raises(ParameterError, match="k_lock"):
        ValveParameters(k_lock=-1.0)


def test_cli_simulate_thesis_valve_writes_run_figures_and_table(tmp_path, capsys):
    from usm_dyn.cli import main

    out = tmp_path / "run.npz"
    argv = [
        "simulate",
        "thesis-valve",
        "--controller",
        "fc",
        "--stuck",
        "--sensor-noise",
        "0.1",
        "--seed",
        "5",
        "--t-final",
        "0.3",
        "--save",
        str(out),
        "--plot",
        str(tmp_path),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"saved {out}" in printed and "final angle [rad]" in printed
    with np.load(out) as npz:
        assert {"valve_angle", "h_ee", "h_ee_m", "h_ee_d", "eta_ee_d_star"} <= set(npz.files)
    for name in (
        "fc_stuck_eta_ee.png",
        "fc_stuck_valve_angle.png",
        "fc_stuck_wrench.png",
        "fc_stuck_wrench_tracking.png",
        "fc_stuck_summary.md",
        "fc_stuck_summary.csv",
    ):
        assert (tmp_path / name).stat().st_size > 200, name


def test_cli_valve_errors_are_one_line(capsys):
    from usm_dyn.cli import main

    assert main(["simulate", "thesis-valve", "--controller", "sta"]) == 2
    assert "unknown controller 'sta' for thesis-valve; expected one of ['aidc', 'ic', 'fc']" in capsys.readouterr().err
    assert main(["simulate", "thesis-motion", "--stuck"]) == 2
    assert "--stuck: for thesis-valve only" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--sensor-noise", "-1", "--t-final", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--sensor-noise: expected a value >= 0" in err and "\n" not in err
    assert main(["report", "thesis-valve", "--out", "x", "--controllers", "ic"]) == 2
    assert "--controllers applies to thesis-motion only" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "thesis-valve", "--controller", "fc", "--fc-law", "pid"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: argument --fc-law: invalid choice: 'pid'") and "\n" not in err
    assert main(["simulate", "thesis-valve", "--controller", "ic", "--fc-law", "rate"]) == 2
    assert "--fc-law: applies to fc, not 'ic'" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--grip-fault"]) == 2
    assert "--grip-fault opens the realistic grasp: it needs --grasp realistic" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--grasp", "realistic", "--grip-fault", "--t-final", "30"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--grip-fault opens the grip at t = 40 s: the run must last longer" in err and "\n" not in err
    assert main(["simulate", "thesis-valve", "--gust", "--t-final", "20"]) == 2
    assert "--gust blows from t = 40 s: the run must last longer" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--grasp", "realistic", "--without-valve"]) == 2
    assert "--grasp realistic holds the valve" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--without-supervisor"]) == 2
    assert "--without-supervisor: the supervisor (spec §12) watches the realistic grasp" in capsys.readouterr().err
    assert main(["simulate", "thesis-valve", "--grasp", "realistic", "--control-rate", "100"]) == 2
    err = capsys.readouterr().err.strip()
    assert "supervisor (spec §12) switches on state events" in err and "\n" not in err


def test_cli_lists_every_scenario_on_one_line(capsys):
    from usm_dyn.cli import main
    from usm_dyn.experiments.registry import SCENARIOS

    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(SCENARIOS)
    valve = next(line for line in lines if line.startswith("thesis-valve"))
    assert "gripper" in valve and "aidc, ic*, fc" in valve


def test_cli_valve_options_reach_the_loop(tmp_path, capsys):
    """--fc-law, --no-projection and --adapt-valve end up in the run's metadata."""
    import json

    from usm_dyn.cli import main

    cases = {
        "position": (
            ["--controller", "fc", "--fc-law", "position"],
            lambda m: m["outer_loop"]["force_law"] == "position",
        ),
        "unprojected": (
            ["--controller", "ic", "--no-projection"],
            lambda m: m["controller"]["gains"]["projection"] is None,
        ),
        "projected": (["--controller", "ic"], lambda m: m["controller"]["gains"]["projection"]["upper"] == [1.2] * 4),
        "valve": (["--controller", "ic", "--adapt-valve"], lambda m: m["controller"]["valve_adaptation"]["J_v"] == 3.0),
    }
    for name, (options, check) in cases.items():
        out = tmp_path / f"{name}.npz"
        assert main(["simulate", "thesis-valve", *options, "--t-final", "0.1", "--quiet", "--save", str(out)]) == 0
        with np.load(out) as npz:
            assert check(json.loads(str(npz["meta"]))), name
    out = tmp_path / "motion.npz"
    assert main(["simulate", "thesis-motion", "--projection", "--t-final", "0.1", "--quiet", "--save", str(out)]) == 0
    with np.load(out) as npz:
        assert json.loads(str(npz["meta"]))["controller"]["gains"]["projection"]["lower"] == [0.0] * 4
    assert main(["simulate", "thesis-motion", "--controller", "sta", "--projection", "--t-final", "0.1"]) == 2
    assert "--projection: applies to aidc, ic, fc, not" in capsys.readouterr().err


def test_the_force_law_left_out_of_the_free_channels_holds_their_pose_against_the_noise():
    """``fc_channels="contact"`` (the wall's force and the valve's moment): without noise the
    same run as spec §6's six channels, to the last bit (what the law sees in a free channel is
    zero); with the sensor's noise the free channels of FC's desired pose stay where they
    started, where the six-channel law integrates the noise into a drift."""
    runs = {
        (channels, noise): thesis_valve(
            "fc",
            task=dataclasses.replace(FAST, fc_channels=channels),
            t_final=0.4,
            sensor_noise=noise,
            seed=1,
            dt_out=0.05,
            **SOLVER,
        )
        for channels, noise in (("all", 0.0), ("contact", 0.0), ("all", 0.5), ("contact", 0.5))
    }
    assert np.array_equal(runs["all", 0.0].x, runs["contact", 0.0].x)
    free = [1, 2, 4, 5]  # y, z, pitch, yaw: nothing pushes back there
    drift = {
        channels: np.abs(
            runs[channels, 0.5].signals["eta_ee_d_star"][:, free]
            - runs[channels, 0.5].signals["eta_ee_d_star"][0, free]
        ).max()
        for channels in ("all", "contact")
    }
    assert drift["contact"] < 1e-15 < 1e-4 < drift["all"]
    assert runs["contact", 0.5].meta["task"]["fc_channels"] == "contact"


def test_the_contact_says_where_it_pushes_back():
    """The channels of :meth:`Contact.wrench_channels` are those in which the contact resists
    the end-effector's motion: at the grip (or against the wall), moving the end-effector along
    or about each axis, or at a rate, changes the wrench of spec §6's valve and wall and of
    spec §12's grasp in those channels only, to first order (central differences of the
    wrench expressions themselves)."""
    from usm_dyn.plant.contact import EndEffectorMotion, Wall, thesis_valve_contact
    from usm_dyn.plant.grasp import Grasp

    def wrench(term, offset, twist, xs):
        R = Rotation.from_rotvec(offset[3:]).as_matrix()
        motion = EndEffectorMotion(np.array([0.01, 0.0, 0.0]) + offset[:3], R, twist)
        inputs = term.time_inputs(0.0, {})  # an engaged grip, a free valve
        return np.asarray(term.wrench_expression(term.parameters, motion, inputs, NUMPY, xs), dtype=float)

    eps = 1e-6
    for contact in (thesis_valve_contact(), Contact([Grasp()]), Contact([Wall()])):
        free, reached = ~contact.wrench_channels(), np.zeros(6)
        for term in contact.terms:
            rest = EndEffectorMotion(np.array([0.01, 0.0, 0.0]), np.eye(3), np.zeros(6))
            xs = term.initial_state(rest) if term.n_states else None
            for i in range(12):
                e = np.zeros(12)
                e[i] = eps
                change = (wrench(term, e[:6], e[6:], xs) - wrench(term, -e[:6], -e[6:], xs)) / (2 * eps)
                assert np.abs(change[free]).max() < 1e-6, (term.name, i, change)
                reached = np.maximum(reached, np.abs(change))
        assert np.all(reached[~free] > 1.0)  # and each channel said to push back does
    assert thesis_valve_contact().wrench_channels().tolist() == [True, False, False, True, False, False]
    assert Contact([Grasp()]).wrench_channels().tolist() == [True, True, True, True, False, False]
    with pytest.raises(ParameterError, match="six booleans"):
        ForceGains(K_P=np.ones(6), K_I=np.ones(6), channels=(False,) * 6)
    with pytest.raises(ParameterError, match="pose form"):
        PositionForceControl(
            FAST.desired_wrench(), ForceGains(K_P=np.ones(6), K_I=np.ones(6), channels=(True,) * 3 + (False,) * 3)
        )

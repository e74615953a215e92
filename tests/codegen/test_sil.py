"""Software in the loop: the generated controller step against the generated robot, in C, equals the
Python sampled loop (spec §9 actuators, the QP, the hold and a delay of one sample; free motion and
an interaction loop) to 1e-9."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import usm_dyn
from usm_dyn.controllers.interaction.impedance import ImpedanceControl
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.compiled import sil_unsupported
from usm_dyn.controllers.loop.reference import RampReference, StepReference
from usm_dyn.experiments.thesis_motion import make_controller
from usm_dyn.plant.contact import thesis_valve_contact
from usm_dyn.plant.poses import state_with_ee_at

#: On one worker, so that the sampled loop's libraries are built and loaded once.
pytestmark = pytest.mark.xdist_group("sil")

#: A small chain (its libraries build in seconds) with eight thrusters, bent where B_b has full rank
#: (the generated allocation has no SVD fallback, :func:`~usm_dyn.controllers.loop.allocation.allocate_full_rank`).
CHAIN, JOINTS = ("LSLSMSL", "yzyzzy"), (0.4, 0.2, 0.3, -0.2, 0.1, 0.3)
#: 0.3 s at 100 Hz with a delay of one sample, the reference stepping at 0.1 s: the thrusts saturate
#: (the QP runs) from about 0.15 s. The thesis's gains do not hold at this rate (spec §11), so a
#: longer run grows any difference of rounding; 0.3 s keeps it below 1e-10.
T_FINAL, RATE, STEP, DT_OUT = 0.3, 100.0, 1e-3, 0.01
TARGET = (0.3, 0.0, 0.2, 0.0, 0.0, -0.2)


def relative(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


def sampled_loop(backend: str) -> ClosedLoop:
    plant = usm_dyn.from_chain(CHAIN, backend=backend)
    return ClosedLoop(
        plant,
        make_controller("id", plant),
        StepReference(TARGET, 0.1),
        **Actuation("t200", "qp", RATE, 1).loop_options(plant),
    )


@pytest.fixture(scope="module")
def loop():
    return sampled_loop("compiled")


@pytest.fixture(scope="module")
def x0(loop):
    return state_with_ee_at(loop.plant, np.array(JOINTS))


@pytest.fixture(scope="module")
def python_run(x0):
    """The Python sampled loop (the reference): scipy's RK23 at the fixed step, Pinocchio's plant."""
    reference = sampled_loop("numpy")
    assert not reference.sampled_compiled
    run = reference.run(x0, T_FINAL, method="RK23", fixed_step=STEP, dt_out=DT_OUT)
    assert run.meta["solver"]["stepping"] == "scipy"
    assert run.signals["saturated"].any() and np.abs(run.signals["u_T_cmd"]).max() == pytest.approx(51.4)
    return run


def test_the_compiled_sampled_loop_equals_the_python_loop(loop, x0, python_run):
    """Dead band, limits, lags, the QP, the hold and one sample of delay, the whole run in C."""
    assert loop.sampled_compiled
    native = loop.run(x0, T_FINAL, method="RK23", fixed_step=STEP, dt_out=DT_OUT)
    assert native.meta["solver"]["stepping"] == "native" and native.meta["compiled_loop"]
    np.testing.assert_array_equal(native.t, python_run.t)
    assert relative(native.x, python_run.x) < 1e-9
    errors = {}
    for name, expected in python_run.signals.items():
        assert name in native.signals, name
        got = np.asarray(native.signals[name], float)
        assert got.shape == np.shape(expected), name
        errors[name] = relative(got, expected)
    # The QP's commands, and the lagged thrusts and torques that follow them, agree to DAQP's own
    # tolerance (its C and its Python binding stop a few 1e-9 apart; measured 4.4e-9 at most); the
    # plant's state and every other signal to 1e-9.
    qp = {"u_T_cmd", "u_J_cmd", "u_T", "u_J", "tau_c", "tau_achieved", "allocation_slack"}
    assert {k: e for k, e in errors.items() if e >= (1e-8 if k in qp else 1e-9)} == {}


def valve_loop_on(backend: str) -> ClosedLoop:
    """The small chain turning spec §6's valve against its wall under impedance control (5.2), the
    roll reference ramping from the start, sampled as above."""
    plant = usm_dyn.from_chain(CHAIN, backend=backend)
    return ClosedLoop(
        plant,
        make_controller("id", plant),
        RampReference((0.0, 0.0, 0.0, 0.3, 0.0, 0.0), 0.0, 0.3),
        outer=ImpedanceControl(),
        contact=thesis_valve_contact(),
        **Actuation("t200", "qp", RATE, 1).loop_options(plant),
    )


def test_the_compiled_sampled_interaction_loop_equals_the_python_loop(x0):
    """An outer loop, the valve and the wall, the sensor's filter: the robot's side of the contact
    and the step's outer loop in C, every recorded signal the Python loop's to 1e-9 (the QP's 1e-8)."""
    native_loop = valve_loop_on("compiled")
    assert native_loop.sampled_compiled
    native = native_loop.run(x0, T_FINAL, method="RK23", fixed_step=STEP, dt_out=DT_OUT)
    assert native.meta["solver"]["stepping"] == "native"
    python = valve_loop_on("numpy").run(x0, T_FINAL, method="RK23", fixed_step=STEP, dt_out=DT_OUT)
    assert np.abs(python.signals["h_ee"][:, 3]).max() > 1.0  # the valve resists the turn
    assert relative(native.x, python.x) < 1e-9
    qp = {"u_T_cmd", "u_J_cmd", "u_T", "u_J", "tau_c", "tau_achieved", "allocation_slack"}
    errors = {k: relative(native.signals[k], v) for k, v in python.signals.items()}
    assert {k: e for k, e in errors.items() if e >= (1e-8 if k in qp else 1e-9)} == {}
    # what the C robot does not simulate runs in Python, said before anything is built
    stuck = dataclasses.replace(native_loop, contact=thesis_valve_contact(stuck_time=0.1))
    assert not stuck.sampled_compiled and "sticks" in sil_unsupported(stuck)


def test_the_sil_program_equals_the_python_loop_and_writes_a_csv_usm_reads(loop, x0, python_run, tmp_path):
    """Software in the loop as an embedded team runs it: a C program of its own, file in, CSV out."""
    from usm_dyn.codegen.sil import read_sil_csv
    from usm_dyn.experiments.in_the_loop import run_in_the_loop

    sil = run_in_the_loop(loop, x0, T_FINAL, "sil", DT_OUT, STEP, folder=tmp_path)
    assert sil.meta["controller_on"] == "sil" and sil.meta["solver"]["stepping"] == "SIL program (C)"
    np.testing.assert_array_equal(sil.t, python_run.t)
    assert relative(sil.x, python_run.x) < 1e-9
    assert relative(sil.signals["s"], python_run.signals["s"]) < 1e-9
    assert relative(sil.signals["u_T_cmd"], python_run.signals["u_T_cmd"]) < 1e-8  # the QP's, as above
    t, records = read_sil_csv(tmp_path / "run.csv")  # what the program wrote, every digit
    np.testing.assert_allclose(t, python_run.t, rtol=0, atol=1e-12)
    x = records["xa"][:, : loop.plant.layout.size]
    x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)  # the raw quaternion, as integrated
    assert relative(x, python_run.x) < 1e-9


def test_the_processor_in_the_loop_run_equals_the_sil_run(embedded_tools, loop, x0, tmp_path):
    """The step on QEMU's Cortex-M7, the robot on the host, over the serial port: the SIL run's to 1e-9."""
    from usm_dyn.experiments.in_the_loop import run_in_the_loop

    t_final = 0.3
    sil = run_in_the_loop(loop, x0, t_final, "sil", DT_OUT, STEP)
    pil = run_in_the_loop(loop, x0, t_final, "qemu", DT_OUT, STEP, folder=tmp_path)
    assert pil.meta["controller_on"] == "qemu"
    np.testing.assert_array_equal(pil.t, sil.t)
    assert relative(pil.x, sil.x) < 1e-9
    for name in ("u_T_cmd", "u_J_cmd", "u_T", "s", "tau_c"):
        assert relative(pil.signals[name], sil.signals[name]) < 1e-9, name


def test_the_command_line_refuses_what_software_in_the_loop_does_not_simulate(tmp_path, capsys):
    from usm_dyn.cli import main

    base = ["codegen", "--controller", "id", "--rate", "100", "--sil", "--out", str(tmp_path / "sil")]
    assert main([*base, "--outer", "ic"]) == 2
    assert main([*base, "--precision", "float"]) == 2
    assert capsys.readouterr().err.count("--sil: software in the loop simulates thesis-motion in double") == 2
    assert main(["codegen", "--variant", "thesis", "--sil", "--out", str(tmp_path / "x")]) == 2
    assert "--sil belongs to an embedded controller step" in capsys.readouterr().err
    # a run that needs a rate says so before anything is built
    args = ["simulate", "thesis-motion", "--controller", "id", "--controller-on", "sil", "--t-final", "0.1"]
    assert main(args) == 2
    assert "--controller-on sil: a controller step runs at a rate" in capsys.readouterr().err
    assert not (tmp_path / "sil").exists()
